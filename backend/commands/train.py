"""``deixis train``: fit the identification model to a dataset file and save it as JSON."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from backend.cli import CommandError
from backend.identification.dataset import Dataset, DatasetError
from backend.identification.lexicon import DescriptionError, LexiconError, load_lexicon
from backend.identification.options import ASSOCIATIONS, SOLVERS
from backend.settings import get_settings

if TYPE_CHECKING:  # the model (scipy) is imported when a command runs, not for --help
    from backend.identification.model import IdentificationModel

NAME = "train"
HELP = "fit the identification model to a dataset (JSON) and save the model (JSON)"


def add_model_options(parser: argparse.ArgumentParser) -> None:
    """The hyperparameter options shared by ``train`` and ``evaluate``."""
    parser.add_argument(
        "--data",
        metavar="DATASET.json",
        help='dataset file: {"environments": [...], "identifications": [...]} '
        "(default: the synthetic seed dataset, 6,600 plain + 520 relational identifications, "
        "built in <data_dir>/seed on first use)",
    )
    parser.add_argument("--solver", choices=SOLVERS, default="newton", help="default: newton")
    parser.add_argument(
        "--l2", type=float, default=0.0, help="L2 penalty on the parameters (default: 0)"
    )
    parser.add_argument(
        "--association",
        choices=ASSOCIATIONS,
        default="manual",
        help="manual: each symbol uses its lexicon feature group (the paper); "
        "full: every symbol uses every group (use with --l2)",
    )
    parser.add_argument("--tol", type=float, default=1e-6, help="gradient tolerance (1e-6)")
    parser.add_argument("--max-iter", type=int, default=None, help="solver iteration limit")
    parser.add_argument(
        "--lexicon", metavar="LEXICON.toml", help="a lexicon file (default: bundled)"
    )


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``deixis train``."""
    add_model_options(parser)
    parser.add_argument(
        "--out",
        metavar="MODEL.json",
        help="where to write the model (default: <data_dir>/model.json)",
    )


def model_from_args(args: argparse.Namespace) -> IdentificationModel:
    """An unfitted model with the hyperparameters given on the command line (validated)."""
    if not args.l2 >= 0:
        raise CommandError(f"--l2 must be >= 0, got {args.l2}")
    if not args.tol > 0:
        raise CommandError(f"--tol must be > 0, got {args.tol}")
    if args.max_iter is not None and args.max_iter < 1:
        raise CommandError(f"--max-iter must be >= 1, got {args.max_iter}")
    try:
        lexicon = load_lexicon(args.lexicon) if args.lexicon else None
    except LexiconError as exc:
        raise CommandError(str(exc)) from None
    from backend.identification.model import IdentificationModel

    return IdentificationModel(
        lexicon=lexicon,
        association=args.association,
        l2=args.l2,
        solver=args.solver,
        tol=args.tol,
        max_iter=args.max_iter,
    )


def dataset_path(path: str | None) -> str:
    """``path``, or the synthetic seed dataset's file (built on first use) when None."""
    if path is not None:
        return path
    from sim.seed import seed_dataset_path

    return str(seed_dataset_path())


def load_dataset(path: str) -> Dataset:
    """The dataset at ``path``, or a one-line CommandError saying what is wrong."""
    try:
        dataset = Dataset.load(path)
    except DatasetError as exc:
        raise CommandError(str(exc)) from None
    if len(dataset) == 0:
        raise CommandError(f"{path} holds no identifications; nothing to train on")
    return dataset


def relational_count(dataset: Dataset) -> int:
    """How many identifications of ``dataset`` have a relation word (``red left_of blue``)."""
    relations = set(load_lexicon().relations)
    return sum(1 for i in dataset.identifications if relations.intersection(i.description))


def run(args: argparse.Namespace) -> int:
    """Fit, save, and print a one-screen summary."""
    model = model_from_args(args)
    args.data = dataset_path(args.data)
    dataset = load_dataset(args.data)
    out = Path(args.out) if args.out else get_settings().data_dir / "model.json"
    if out.is_dir():
        raise CommandError(f"--out {out} is a directory; give a file name such as {out}/model.json")
    print(
        f"fitting on {len(dataset)} identifications ({relational_count(dataset)} relational) in "
        f"{len(dataset.environments)} environments "
        f"(solver {model.solver}, association {model.association}, l2 {model.l2})",
        file=sys.stderr,
    )
    try:
        model.fit(dataset)
    except (DescriptionError, ValueError) as exc:
        raise CommandError(f"{args.data}: {exc}") from None
    out.parent.mkdir(parents=True, exist_ok=True)
    model.save(out)
    status = "converged" if model.converged_ else f"NOT converged ({model.solver_message_})"
    print(
        f"model {model.version_}: {model.n_identifications_} identifications "
        f"({model.n_pairs_} distinct environment/description pairs), {status} after "
        f"{model.n_iter_} iterations in {model.fit_seconds_ * 1000:.0f} ms, "
        f"mean KL {model.training_loss_:.4f} nats"
    )
    relations = ", ".join(model.relation_coef_) or "none"
    print(f"relations with parameters: {relations}")
    print(f"saved to {out}")
    return 0 if model.converged_ else 1
