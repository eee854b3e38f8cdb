"""``deixis demo --headless``: the simulated PR2 identifies and grasps the described block.

Runs perception, identification, the grasp heuristic, KOMO and physics without a viewer and
prints the result (``--json``: one JSON object on stdout, the headless contract).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from backend.cli import CommandError

NAME = "demo"
HELP = "the simulated PR2 grasps the described block (--headless: no viewer)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``deixis demo``."""
    parser.add_argument("--headless", action="store_true", help="run without the 3D viewer")
    parser.add_argument("--scene", metavar="FILE", help="scene JSON file (see the scene format)")
    parser.add_argument(
        "--description", metavar="TEXT", help='e.g. "tall red" or "yellow on green"'
    )
    parser.add_argument("--json", dest="as_json", action="store_true", help="print JSON")
    parser.add_argument(
        "--model", metavar="MODEL.json", help="model file (default: the store's active model)"
    )
    parser.add_argument("--seed", type=int, default=0, help="rendering seed (block colours)")


def run(args: argparse.Namespace) -> int:
    """Validate the input, run the pipeline once, print the result."""
    if not args.headless:
        raise CommandError("only --headless is available here; the live view is `make run`")
    scene = _load_scene(args.scene)
    model, _ = _load_model(args.model)
    symbols = _parse_description(args.description, model)
    from sim.robot.pipeline import run_headless

    with _stdout_to_stderr() as out:
        result = run_headless(scene, args.description, model, symbols, seed=args.seed)
        _print(result.to_dict(), args.as_json, out)
    return 0


def _load_scene(path: str | None) -> Any:
    from sim.scene import SceneError, load_scene

    if not path:
        raise CommandError("--scene FILE is required (a scene JSON file)")
    try:
        return load_scene(Path(path))
    except SceneError as exc:
        raise CommandError(str(exc)) from None


def _load_model(path: str | None) -> tuple[Any, Any]:
    """The model from ``path``, else the store's active model; and its lexicon."""
    from backend.identification.model import IdentificationModel, ModelFileError

    if path:
        if not Path(path).is_file():
            raise CommandError(f"model file {path} does not exist")
        try:
            model = IdentificationModel.load(path)
        except (ModelFileError, ValueError, OSError) as exc:
            raise CommandError(f"model file {path} cannot be used: {exc}") from None
    else:
        from backend.services.models import NoActiveModelError, current_model

        try:
            _, model = current_model()
        except NoActiveModelError as exc:
            raise CommandError(f"{exc} (--model MODEL.json)") from None
    return model, model.lexicon_


def _parse_description(text: str | None, model: Any) -> tuple[str, ...]:
    """The description's words as the model reads them (a relation it never learned says so)."""
    from backend.identification.lexicon import DescriptionError, load_lexicon
    from sim.robot.pipeline import model_words

    if not text or not text.strip():
        raise CommandError('--description TEXT is required, e.g. --description "tall red"')
    try:
        return model_words(model, load_lexicon(), text)
    except DescriptionError as exc:
        raise CommandError(str(exc)) from None


@contextlib.contextmanager
def _stdout_to_stderr() -> Iterator[Any]:
    """pybullet logs to C-level stdout: send that to stderr, keep stdout for the result."""
    sys.stdout.flush()
    saved = os.dup(1)
    try:
        os.dup2(2, 1)
        with os.fdopen(os.dup(saved), "w") as out:
            yield out
    finally:
        sys.stdout.flush()
        os.dup2(saved, 1)
        os.close(saved)


def _print(result: dict[str, Any], as_json: bool, out: Any) -> None:
    if as_json:
        out.write(json.dumps(result) + "\n")
        out.flush()
        return
    lines = [
        f"description: {' '.join(result['description'])}",
        f"identified:  {result['identified']}",
        "probabilities: "
        + ", ".join(f"{k} {v:.3f}" for k, v in sorted(result["probabilities"].items())),
        f"grasped:     {result['grasped']}",
        f"success:     {result['success']}",
    ]
    if result["plan"]:
        plan = result["plan"]
        lines.append(
            f"plan:        {plan['arm']} arm, KOMO {plan['solve_s']:.3f} s, "
            f"eq {plan['eq']:.4f}, ineq {plan['ineq']:.4f}"
        )
    if result.get("error"):
        lines.append(f"note:        {result['error']}")
    lines.append("timings:     " + ", ".join(f"{k} {v:.3f}" for k, v in result["timings"].items()))
    out.write("\n".join(lines) + "\n")
    out.flush()
