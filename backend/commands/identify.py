"""``deixis identify``: which block of a scene does a description mean, as the robot sees it.

Builds the scene in pybullet, renders the PR2's head camera, extracts the objects (no ground
truth; stacked blocks are split) and prints the model's distribution over them for each
description, plain (``green left``) or relational (``yellow on green``) when the model has
that relation (the default seed model has all six). Heavy modules are
imported inside :func:`run` so that ``deixis --help`` stays fast.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import TYPE_CHECKING, Any

from backend.cli import CommandError

if TYPE_CHECKING:
    from backend.identification.model import IdentificationModel
    from sim.observe import Observation

NAME = "identify"
HELP = "identify the described object in a scene seen by the simulated head camera"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``deixis identify``."""
    parser.add_argument("--scene", required=True, metavar="FILE", help="a scene JSON file")
    parser.add_argument(
        "--description",
        required=True,
        action="append",
        metavar="TEXT",
        help='lexicon symbols, e.g. "green left", or referent words, one relation and landmark '
        'words, e.g. "yellow on green"; repeat for several descriptions',
    )
    parser.add_argument(
        "--json", action="store_true", help="one JSON object per description per line"
    )
    parser.add_argument(
        "--image",
        metavar="OUT.png",
        help="save the camera image with the probabilities drawn on it "
        "(several descriptions: OUT.png, OUT-2.png, ...)",
    )
    parser.add_argument(
        "--model",
        metavar="MODEL.json",
        help="a model file (default: the store's active model, the one `deixis serve` uses)",
    )
    parser.add_argument(
        "--seed", type=int, default=0, help="seed of the blocks' colour variation (default: 0)"
    )


def _load_model(path: str | None) -> tuple[str, IdentificationModel]:
    """The model and its version: from ``path``, else the store's active model version."""
    from backend.identification.model import IdentificationModel, ModelFileError

    if path is not None:
        try:
            model = IdentificationModel.load(path)
        except ModelFileError as exc:
            raise CommandError(str(exc)) from None
        return model.version_, model
    from backend.services.models import NoActiveModelError, current_model

    try:
        return current_model()
    except NoActiveModelError as exc:
        raise CommandError(str(exc)) from None


def _parse_descriptions(model: IdentificationModel, texts: list[str]) -> list[tuple[str, ...]]:
    from backend.identification.lexicon import DescriptionError

    parsed = []
    for text in texts:
        try:
            parsed.append(model.lexicon_.parse(text))
        except DescriptionError as exc:
            raise CommandError(f"description {text!r}: {exc}") from None
    return parsed


def _image_paths(out: str, count: int) -> list[Path]:
    path = Path(out)
    if path.suffix.lower() != ".png":
        raise CommandError(f"--image must name a .png file, got {out!r}")
    if not path.parent.is_dir():
        raise CommandError(f"--image: the folder {path.parent} does not exist")
    return [path] + [path.with_name(f"{path.stem}-{k}{path.suffix}") for k in range(2, count + 1)]


def _observe(scene_path: str, seed: int) -> Observation:
    from sim.observe import observe_scene
    from sim.scene import SceneError, load_scene

    try:
        scene = load_scene(scene_path)
    except SceneError as exc:
        raise CommandError(str(exc)) from None
    observation = observe_scene(scene, seed=seed)
    if observation.environment is None:
        raise CommandError(f"{scene_path}: the head camera sees no objects on the table")
    return observation


def _answer(
    model: IdentificationModel, version: str, observation: Observation, symbols: tuple[str, ...]
) -> dict[str, Any]:
    from backend.identification.environment import InvalidEnvironmentError

    env = observation.environment
    assert env is not None
    try:
        probabilities = model.predict_proba(env, symbols)
    except InvalidEnvironmentError as exc:
        raise CommandError(f"the model cannot use this scene's features: {exc}") from None
    ranked = sorted(
        zip(env.object_ids, probabilities.tolist(), strict=True), key=lambda item: -item[1]
    )
    return {
        "description": list(symbols),
        "objects": [{"id": oid, "probability": round(p, 6)} for oid, p in ranked],
        "missed": list(observation.missed),
        "model": {"version": version},
    }


def _table(answer: dict[str, Any]) -> str:
    lines = [f"description: {' '.join(answer['description'])}"]
    for obj in answer["objects"]:
        bar = "#" * round(obj["probability"] * 30)
        lines.append(f"  {obj['id']:<8} {obj['probability']:6.3f}  {bar}")
    missed = ", ".join(answer["missed"]) or "none"
    lines.append(f"  missed by extraction: {missed}; model {answer['model']['version']}")
    return "\n".join(lines)


def _save_image(path: Path, observation: Observation, answer: dict[str, Any]) -> None:
    import cv2

    from sim.overlay import draw_probabilities, save_png

    env = observation.environment
    assert env is not None
    by_id = {o["id"]: o["probability"] for o in answer["objects"]}
    image = draw_probabilities(
        observation.frame.rgb,
        observation.objects,
        [by_id[oid] for oid in env.object_ids],
        list(env.object_ids),
    )
    caption = '"' + " ".join(answer["description"]) + '"'
    cv2.putText(image, caption, (10, 24), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (0, 0, 0), 3, cv2.LINE_AA)
    cv2.putText(
        image, caption, (10, 24), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (255, 255, 255), 1, cv2.LINE_AA
    )
    try:
        save_png(str(path), image)
    except OSError as exc:
        raise CommandError(f"cannot write {path}: {exc}") from None


def run(args: argparse.Namespace) -> int:
    """Identify each description's object in the scene; print JSON lines or a table."""
    images = _image_paths(args.image, len(args.description)) if args.image else []
    version, model = _load_model(args.model)
    descriptions = _parse_descriptions(model, args.description)
    observation = _observe(args.scene, args.seed)
    for k, symbols in enumerate(descriptions):
        answer = _answer(model, version, observation, symbols)
        print(json.dumps(answer) if args.json else _table(answer))
        if images:
            _save_image(images[k], observation, answer)
    return 0
