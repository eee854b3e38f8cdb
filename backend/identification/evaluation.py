"""Cross-validation of the identification model (paper section IV-C, Table I).

Two protocols: leave-one-environment-out (train on every other environment, test on the held
out one) and leave-one-category-out. Metrics, each averaged over the held-out identifications:

* t_lklh: the model's probability mass on the objects the annotator selected, sum_{o in sel} q(o);
* kl: KL(p || q) in nats, p the identification's target distribution (0.005 floor);
* top1: whether the most probable object is among the selected ones.

The dataset is compiled once; each fold fits on a subset of the compiled pairs.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from tqdm import tqdm

from backend.identification.dataset import Dataset
from backend.identification.lexicon import load_lexicon
from backend.identification.model import (
    Design,
    IdentificationModel,
    Objective,
    compile_design,
)
from backend.identification.paper_results import (
    PAPER_AVERAGE,
    PAPER_CATEGORIES,
    PAPER_ENVIRONMENTS,
)

PROTOCOLS = ("environment", "category")
METRICS = ("t_lklh", "kl", "top1")


@dataclass(frozen=True)
class Scores:
    """Summed metrics over some identifications (divide by ``n`` for the means)."""

    n: np.ndarray
    t_lklh: np.ndarray
    kl: np.ndarray
    top1: np.ndarray

    def row(self, index: int) -> dict[str, float | int | None]:
        """The means of entry ``index`` (None where there were no identifications)."""
        n = int(self.n[index])
        if n == 0:
            return {"n_identifications": 0, "t_lklh": None, "kl": None, "top1": None}
        return {
            "n_identifications": n,
            "t_lklh": float(self.t_lklh[index] / n),
            "kl": float(self.kl[index] / n),
            "top1": float(self.top1[index] / n),
        }

    def total(self) -> dict[str, float | int | None]:
        """The means over all entries."""
        summed = Scores(
            *(np.atleast_1d(a.sum()) for a in (self.n, self.t_lklh, self.kl, self.top1))
        )
        return summed.row(0)


def pair_scores(design: Design, beta: np.ndarray) -> Scores:
    """Summed metrics per pair of ``design`` under parameters ``beta`` (vectorised)."""
    log_q = Objective(design).log_q(beta)
    q = np.exp(log_q)
    segments = design.segment_matrix()
    t_lklh = segments @ (design.selected_count * q)
    kl = design.neg_entropy - segments @ (design.target_sum * log_q)
    # The first most probable row of each pair (ties go to the first object).
    best = np.maximum.reduceat(log_q, design.pair_start[:-1]) if log_q.size else log_q
    candidates = np.flatnonzero(log_q >= best[design.row_pair])
    _, first = np.unique(design.row_pair[candidates], return_index=True)
    top1 = design.selected_count[candidates[first]]
    return Scores(design.count.copy(), t_lklh, kl, top1)


def _per_environment(design: Design, scores: Scores) -> Scores:
    n_env = len(design.environment_names)
    env = design.pair_environment

    def total(values: np.ndarray) -> np.ndarray:
        """Sum of ``values`` per environment."""
        return np.bincount(env, weights=values, minlength=n_env)

    return Scores(total(scores.n), total(scores.t_lklh), total(scores.kl), total(scores.top1))


@dataclass
class CrossValidation:
    """Per-environment and per-category results of one protocol."""

    protocol: str
    environments: dict[str, dict[str, Any]]
    categories: dict[str, dict[str, Any]]
    average: dict[str, Any]
    folds: int

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready results."""
        return {
            "protocol": self.protocol,
            "folds": self.folds,
            "environments": self.environments,
            "categories": self.categories,
            "average": self.average,
        }


def cross_validate(
    dataset: Dataset,
    protocol: str = "environment",
    model: IdentificationModel | None = None,
    design: Design | None = None,
    progress: bool = False,
) -> CrossValidation:
    """Leave-one-environment-out (``"environment"``) or leave-one-category-out (``"category"``).

    ``model`` supplies the hyperparameters (default: ``IdentificationModel()``); it is left
    unfitted. Environments without a category always stay in training under ``"category"``.
    """
    if protocol not in PROTOCOLS:
        raise ValueError(f"protocol must be one of {', '.join(PROTOCOLS)}, got {protocol!r}")
    if len(dataset) == 0:
        raise ValueError("the dataset has no identifications to evaluate")
    template = model if model is not None else IdentificationModel()
    layout = template.layout_for(dataset)
    lexicon = template.lexicon if template.lexicon is not None else load_lexicon()
    if design is None:
        design = compile_design(dataset, layout, lexicon, template.target_floor)
    env_names = design.environment_names
    categories = [dataset.environments[n].category for n in env_names]
    fold_of_env = _fold_assignment(env_names, categories, protocol)
    fold_of_pair = fold_of_env[design.pair_environment]
    folds = [f for f in np.unique(fold_of_env) if f >= 0 and np.any(fold_of_pair == f)]
    held_out = Scores(*(np.zeros(design.n_pairs) for _ in range(4)))
    for fold in tqdm(folds, desc=f"leave-one-{protocol}-out", disable=not progress, leave=False):
        test = fold_of_pair == fold
        if np.all(test):
            raise ValueError(
                f"leave-one-{protocol}-out needs at least two {protocol}s with identifications"
            )
        fitted = _clone(template).fit_design(design.subset(~test), layout, lexicon)
        scores = pair_scores(design.subset(test), fitted.coef_)
        for name in ("n", "t_lklh", "kl", "top1"):
            getattr(held_out, name)[test] = getattr(scores, name)
    return _summarise(dataset, design, held_out, protocol, len(folds))


def _fold_assignment(
    env_names: Sequence[str], categories: Sequence[int | None], protocol: str
) -> np.ndarray:
    """Fold number of each environment (-1: never held out)."""
    if protocol == "environment":
        return np.arange(len(env_names))
    known = sorted({c for c in categories if c is not None})
    if not known:
        raise ValueError("leave-one-category-out needs environments with a category; none has one")
    index = {c: i for i, c in enumerate(known)}
    return np.array([index[c] if c is not None else -1 for c in categories])


def _clone(model: IdentificationModel) -> IdentificationModel:
    return IdentificationModel(lexicon=model.lexicon, **model.get_params())


def _summarise(
    dataset: Dataset, design: Design, held_out: Scores, protocol: str, n_folds: int
) -> CrossValidation:
    per_env = _per_environment(design, held_out)
    environments: dict[str, dict[str, Any]] = {}
    for i, name in enumerate(design.environment_names):
        if per_env.n[i] == 0:
            continue
        row = per_env.row(i)
        row["category"] = dataset.environments[name].category
        environments[name] = row
    categories: dict[str, dict[str, Any]] = {}
    by_category = dataset.categories()
    for category in sorted(c for c in by_category if c is not None):
        members = [design.environment_names.index(n) for n in by_category[category]]
        sub = Scores(*(a[members] for a in (per_env.n, per_env.t_lklh, per_env.kl, per_env.top1)))
        if sub.n.sum() > 0:
            categories[str(category)] = sub.total()
    return CrossValidation(protocol, environments, categories, held_out.total(), n_folds)


def table_one(
    dataset: Dataset,
    model: IdentificationModel | None = None,
    protocols: Sequence[str] = PROTOCOLS,
    progress: bool = False,
) -> dict[str, Any]:
    """Both protocols, laid out like the paper's Table I, with the paper's figures beside ours.

    ``environments`` rows come from leave-one-environment-out and ``categories`` rows from
    leave-one-category-out (when both are run); ``protocols`` holds each protocol in full.
    """
    template = model if model is not None else IdentificationModel()
    layout = template.layout_for(dataset)
    lexicon = template.lexicon if template.lexicon is not None else load_lexicon()
    design = compile_design(dataset, layout, lexicon, template.target_floor)
    results = {
        p: cross_validate(dataset, p, template, design=design, progress=progress) for p in protocols
    }
    paper = _is_paper(dataset)  # category and average figures only compare on the paper's data
    tables = {p: _table(r, paper) for p, r in results.items()}
    env_table = tables.get("environment") or next(iter(tables.values()))
    cat_table = tables.get("category") or env_table
    return {
        "hyperparameters": template.get_params(),
        "n_identifications": design.n_identifications,
        "n_pairs": design.n_pairs,
        # Table I as in the paper: environment rows from leave-one-environment-out, category
        # rows from leave-one-category-out.
        "environments": env_table["environments"],
        "categories": cat_table["categories"],
        "average": env_table["average"],
        "tables": tables,
        "protocols": {p: r.to_dict() for p, r in results.items()},
    }


def _table(result: CrossValidation, paper: bool) -> dict[str, Any]:
    """One protocol's rows, with the paper's figures where they measured the same thing."""
    protocol = result.protocol
    compare_categories = paper and protocol == "category"
    return {
        "protocol": protocol,
        "folds": result.folds,
        "n_identifications": result.average["n_identifications"],
        "environments": [
            {
                "name": name,
                "kind": "environment",
                "protocol": protocol,
                **row,
                **_paper(PAPER_ENVIRONMENTS.get(name) if protocol == "environment" else None),
            }
            for name, row in result.environments.items()
        ],
        "categories": [
            {
                "name": name,
                "kind": "category",
                "protocol": protocol,
                **row,
                **_paper(
                    PAPER_CATEGORIES.get(int(name))
                    if compare_categories and name.isdigit()
                    else None
                ),
            }
            for name, row in result.categories.items()
        ],
        "average": {
            "name": "average",
            "kind": "average",
            "protocol": protocol,
            **result.average,
            **_paper(PAPER_AVERAGE if paper else None),
        },
    }


def _paper(figures: tuple[float, float] | None) -> dict[str, float | None]:
    if figures is None:
        return {"paper_t_lklh": None, "paper_kl": None}
    return {"paper_t_lklh": figures[0], "paper_kl": figures[1]}


def _is_paper(dataset: Dataset) -> bool:
    return set(PAPER_ENVIRONMENTS) <= set(dataset.environments)


# ----------------------------------------------------------------------------- text table


def _cell(row: dict[str, Any] | None, label: str) -> str:
    if row is None:
        return " " * 39
    ours = (
        f"{row['t_lklh'] * 100:5.1f}% {row['kl']:5.2f} {row['top1'] * 100:4.0f}%"
        if row.get("t_lklh") is not None
        else f"{'-':>6} {'-':>5} {'-':>5}"
    )
    paper = (
        f"{row['paper_t_lklh'] * 100:5.1f}% {row['paper_kl']:4.2f}"
        if row.get("paper_t_lklh") is not None
        else f"{'':>6} {'':>4}"
    )
    return f"{label:>8} {ours} {paper}"


def format_table(table: dict[str, Any], rows_per_column: int = 10) -> str:
    """Each protocol's results as text in the layout of the paper's Table I.

    Environment rows in columns of ten, then the categories (γ) and the average. Each cell:
    name, our t_lklh, KL and top-1, then the paper's t_lklh and KL where the paper measured the
    same thing (its environment rows are leave-one-environment-out, its γ rows
    leave-one-category-out).
    """
    parts = []
    for protocol, rows in table["tables"].items():
        cv = "per category pooled from the environment folds" if protocol == "environment" else ""
        title = (
            f"leave-one-{protocol}-out cross-validation ({rows['folds']} folds, "
            f"{rows['n_identifications']} identifications)"
        )
        note = f"γ rows: {cv}" if cv else "environment rows: from the fold of their category"
        parts.append("\n".join([title, _grid(rows, rows_per_column), note]))
    return "\n\n".join(parts)


def _grid(rows: dict[str, Any], rows_per_column: int) -> str:
    cells: list[dict[str, Any] | None] = list(rows["environments"])
    labels = [r["name"] for r in rows["environments"]]
    remainder = len(cells) % rows_per_column
    if remainder and remainder + len(rows["categories"]) + 3 <= rows_per_column:
        pad = 1  # categories share the last column, after one blank row, as in the paper
    else:
        pad = (rows_per_column - remainder) % rows_per_column
    cells += [None] * pad
    labels += [""] * pad
    cells += [*rows["categories"], None, rows["average"]]
    labels += [f"γ{r['name']}" for r in rows["categories"]] + ["", "avg"]
    n_columns = -(-len(cells) // rows_per_column)
    head = f"{'':>8} {'t_lklh':>6} {'KL':>5} {'top1':>5} {'paper':>6} {'KL':>4}"
    lines = [" | ".join([head] * n_columns), "-+-".join(["-" * len(head)] * n_columns)]
    for r in range(rows_per_column):
        parts = []
        for c in range(n_columns):
            i = c * rows_per_column + r
            parts.append(_cell(cells[i], labels[i]) if i < len(cells) else " " * len(head))
        lines.append(" | ".join(parts).rstrip())
    while lines and not lines[-1].strip(" |"):
        lines.pop()
    return "\n".join(lines)
