"""``deixis evaluate``: leave-one-environment-out and leave-one-category-out cross-validation."""

from __future__ import annotations

import argparse
import json
import sys
from typing import TYPE_CHECKING

from backend.cli import CommandError
from backend.commands.train import add_model_options, dataset_path, load_dataset, model_from_args
from backend.identification.lexicon import DescriptionError

if TYPE_CHECKING:  # the model (scipy) is imported when the command runs, not for --help
    from backend.identification.dataset import Dataset
    from backend.identification.model import IdentificationModel

NAME = "evaluate"
HELP = "cross-validate the model (paper Table I: t_lklh, KL, top-1 per environment and category)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``deixis evaluate``."""
    add_model_options(parser)
    parser.add_argument(
        "--protocol",
        choices=("environment", "category", "both"),
        default="both",
        help="leave-one-environment-out, leave-one-category-out, or both (default)",
    )
    parser.add_argument(
        "--json", action="store_true", help="print the results as JSON instead of the table"
    )
    parser.add_argument(
        "--describe",
        action="store_true",
        help="evaluate description generation (exact, RSA, Incremental Algorithm; relational "
        "descriptions too when the data has relational identifications) with the simulated "
        "crowd and held-out identifications, and the literal against the pragmatic listener, "
        "instead of Table I",
    )


def run(args: argparse.Namespace) -> int:
    """Cross-validate and print Table I (or JSON)."""
    from backend.identification.evaluation import format_table, table_one

    model = model_from_args(args)
    args.data = dataset_path(args.data)
    dataset = load_dataset(args.data)
    protocols = ("environment", "category") if args.protocol == "both" else (args.protocol,)
    if args.describe:
        return _run_describe(args, model, dataset, protocols)
    try:
        table = table_one(dataset, model, protocols, progress=sys.stderr.isatty())
    except (DescriptionError, ValueError) as exc:
        raise CommandError(f"{args.data}: {exc}") from None
    if args.json:
        json.dump(table, sys.stdout, indent=1)
        print()
    else:
        print(format_table(table))
    return 0


def _run_describe(
    args: argparse.Namespace,
    model: IdentificationModel,
    dataset: Dataset,
    protocols: tuple[str, ...],
) -> int:
    """Print the description-generation and listener tables (or JSON)."""
    from backend.identification.describe_evaluation import (
        evaluate_descriptions,
        format_describe_table,
    )
    from sim.crowd import paper_scenes, relational_scenes

    known = {**paper_scenes(), **relational_scenes()}
    scenes = {n: s for n, s in known.items() if n in dataset.environments}
    try:
        result = evaluate_descriptions(dataset, scenes, model, protocols)
    except (DescriptionError, ValueError) as exc:
        raise CommandError(f"{args.data}: {exc}") from None
    if args.json:
        json.dump(result, sys.stdout, indent=1)
        print()
    else:
        print(format_describe_table(result))
        if len(scenes) < len(dataset.environments):
            print(
                f"(simulated listener: {len(scenes)} of {len(dataset.environments)} "
                "environments have a paper or relational scene of the same name)"
            )
    return 0
