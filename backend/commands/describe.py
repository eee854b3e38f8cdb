"""``deixis describe``: the shortest descriptions under which the model picks a block of a scene.

Builds the scene in pybullet, renders the PR2's head camera, extracts the objects (as
``deixis identify`` does, with its helpers) and prints the ranked descriptions of the target.
Heavy modules are imported inside :func:`run` so that ``deixis --help`` stays fast.
"""

from __future__ import annotations

import argparse
import json
from typing import Any

from backend.cli import CommandError

NAME = "describe"
HELP = "generate the shortest descriptions of a block in a scene seen by the head camera"
METHODS = ("exact", "rsa", "incremental")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``deixis describe``."""
    parser.add_argument("--scene", required=True, metavar="FILE", help="a scene JSON file")
    parser.add_argument("--target", required=True, metavar="ID", help="the block to describe")
    parser.add_argument("--json", action="store_true", help="print the answer as JSON")
    parser.add_argument(
        "--max-symbols", type=int, default=3, metavar="N", help="at most N symbols (1-4, default 3)"
    )
    parser.add_argument(
        "--top", type=int, default=5, metavar="K", help="how many descriptions (default 5)"
    )
    parser.add_argument(
        "--method",
        choices=METHODS,
        default="exact",
        help="exact search (default), the RSA speaker, or the Incremental Algorithm "
        "(preference order learned from --data)",
    )
    parser.add_argument(
        "--listener",
        choices=("literal", "pragmatic"),
        default="literal",
        help="whose probability the exact search ranks by (default: literal)",
    )
    parser.add_argument(
        "--data",
        metavar="DATASET.json",
        help="identifications to learn the Incremental Algorithm's preference order from "
        "(default: the seed dataset)",
    )
    parser.add_argument(
        "--model",
        metavar="MODEL.json",
        help="a model file (default: the store's active model, the one `deixis serve` uses)",
    )
    parser.add_argument(
        "--seed", type=int, default=0, help="seed of the blocks' colour variation (default: 0)"
    )


def _check_bounds(args: argparse.Namespace) -> None:
    if not 1 <= args.max_symbols <= 4:
        raise CommandError(f"--max-symbols must be 1 to 4, got {args.max_symbols}")
    if not 1 <= args.top <= 100:
        raise CommandError(f"--top must be 1 to 100, got {args.top}")


def _preference(model: Any, data: str | None) -> tuple[str, ...]:
    from backend.identification.describe import learn_preference_order

    if data is not None:
        from backend.commands.train import load_dataset

        dataset = load_dataset(data)
    else:
        from sim.seed import load_seed_dataset

        dataset = load_seed_dataset(progress=False)
    try:
        return learn_preference_order(model, dataset)
    except (ValueError, KeyError) as exc:
        raise CommandError(f"cannot learn the preference order: {exc}") from None


def generate(model: Any, env: Any, args: argparse.Namespace) -> list[Any]:
    """The generated descriptions of ``args.target`` by ``args.method``, best first."""
    from backend.identification.describe import describe, incremental_describe
    from backend.identification.pragmatics import rsa_describe

    if args.method == "exact":
        return describe(model, env, args.target, args.max_symbols, args.top, listener=args.listener)
    if args.method == "rsa":
        return rsa_describe(model, env, args.target, args.max_symbols, args.top)
    return [incremental_describe(model, env, args.target, _preference(model, args.data))]


def _table(answer: dict[str, Any]) -> str:
    lines = [f"target: {answer['target']}"]
    for d in answer["descriptions"]:
        mark = "" if d["singles_out"] else "  (does not single it out)"
        lines.append(f"  {d['probability']:6.3f}  {d['description']}{mark}")
    missed = ", ".join(answer["missed"]) or "none"
    lines.append(f"  missed by extraction: {missed}; model {answer['model_version']}")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    """Describe the target block; print a table or JSON."""
    from backend.commands.identify import _load_model, _observe
    from backend.identification.describe import TargetError
    from backend.identification.environment import InvalidEnvironmentError

    _check_bounds(args)
    version, model = _load_model(args.model)
    observation = _observe(args.scene, args.seed)
    env = observation.environment
    assert env is not None
    if args.target not in env.object_ids:
        where = " (the extraction missed it)" if args.target in observation.missed else ""
        raise CommandError(
            f"target {args.target!r} is not a block the camera sees{where}; "
            f"seen: {', '.join(env.object_ids)}"
        )
    try:
        descriptions = generate(model, env, args)
    except (TargetError, InvalidEnvironmentError) as exc:
        raise CommandError(str(exc)) from None
    answer = {
        "target": args.target,
        "descriptions": [d.to_dict() for d in descriptions],
        "method": args.method,
        "missed": list(observation.missed),
        "model_version": version,
    }
    print(json.dumps(answer) if args.json else _table(answer))
    return 0
