"""``deixis evaluate``: leave-one-environment-out and leave-one-category-out cross-validation."""

from __future__ import annotations

import argparse
import json
import sys

from backend.cli import CommandError
from backend.commands.train import add_model_options, load_dataset, model_from_args
from backend.identification.evaluation import format_table, table_one
from backend.identification.lexicon import DescriptionError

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


def run(args: argparse.Namespace) -> int:
    """Cross-validate and print Table I (or JSON)."""
    model = model_from_args(args)
    dataset = load_dataset(args.data)
    protocols = ("environment", "category") if args.protocol == "both" else (args.protocol,)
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
