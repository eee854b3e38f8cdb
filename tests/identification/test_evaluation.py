"""Cross-validation metrics against a direct, unvectorised computation; Table I layout."""

from __future__ import annotations

import numpy as np
import pytest

from backend.identification.dataset import Dataset, Identification, target_distribution
from backend.identification.environment import Environment
from backend.identification.evaluation import cross_validate, format_table, table_one
from backend.identification.model import IdentificationModel
from backend.identification.synthetic import random_dataset


@pytest.fixture(scope="module")
def dataset() -> Dataset:
    return random_dataset(
        np.random.default_rng(11), 6, descriptions_per_environment=8, annotators=3, n_categories=3
    )


def _direct_metrics(train: Dataset, test: Dataset) -> dict[str, list[float]]:
    model = IdentificationModel().fit(train)
    out: dict[str, list[float]] = {"t_lklh": [], "kl": [], "top1": []}
    for ident in test.identifications:
        env = test.environments[ident.environment]
        q = model.predict_proba(env, ident.description)
        p = target_distribution(env.object_ids, ident.selected)
        chosen = [env.object_ids.index(o) for o in ident.selected]
        out["t_lklh"].append(float(q[chosen].sum()))
        out["kl"].append(float(np.sum(p * np.log(p / q))))
        out["top1"].append(float(int(np.argmax(q)) in chosen))
    return out


def test_leave_one_environment_out_matches_direct_computation(dataset) -> None:
    result = cross_validate(dataset, "environment")
    assert result.folds == 6
    for name in dataset.environments:
        others = [n for n in dataset.environments if n != name]
        direct = _direct_metrics(dataset.subset(others), dataset.subset([name]))
        row = result.environments[name]
        assert row["n_identifications"] == len(direct["kl"])
        for metric in ("t_lklh", "kl", "top1"):
            assert row[metric] == pytest.approx(np.mean(direct[metric]), rel=1e-6, abs=1e-9)


def test_leave_one_category_out_matches_direct_computation(dataset) -> None:
    result = cross_validate(dataset, "category")
    categories = dataset.categories()
    assert result.folds == len(categories) == 3
    for category, members in categories.items():
        others = [n for n in dataset.environments if n not in members]
        direct = _direct_metrics(dataset.subset(others), dataset.subset(members))
        row = result.categories[str(category)]
        for metric in ("t_lklh", "kl", "top1"):
            assert row[metric] == pytest.approx(np.mean(direct[metric]), rel=1e-6, abs=1e-9)
    total = sum(r["n_identifications"] for r in result.environments.values())
    assert result.average["n_identifications"] == total == len(dataset)


def test_table_one_puts_paper_figures_beside_environments_of_the_same_name(dataset) -> None:
    renamed = {
        n: f"e{i + 1}_1" if i < 4 else f"e5_{i - 3}" for i, n in enumerate(dataset.environments)
    }
    envs = {
        renamed[n]: Environment(renamed[n], e.object_ids, e.features, category=e.category)
        for n, e in dataset.environments.items()
    }
    idents = [
        Identification(renamed[i.environment], i.description, i.selected)
        for i in dataset.identifications
    ]
    table = table_one(Dataset(envs, idents))
    rows = {r["name"]: r for r in table["environments"]}
    assert rows["e1_1"]["paper_t_lklh"] == 0.952 and rows["e1_1"]["paper_kl"] == 0.04
    assert rows["e5_2"]["paper_t_lklh"] == 0.784
    assert all(r["paper_t_lklh"] is None for r in table["categories"])  # not the paper's data
    assert set(table["protocols"]) == {"environment", "category"}
    category_table = {r["name"]: r for r in table["tables"]["category"]["environments"]}
    assert category_table["e1_1"]["paper_t_lklh"] is None  # the paper's rows are per environment
    text = format_table(table)
    assert "e1_1" in text and "95.2%" in text and "γ1" in text and "avg" in text
    assert "leave-one-environment-out" in text and "leave-one-category-out" in text


def test_category_protocol_needs_categories(dataset) -> None:
    envs = {n: Environment(n, e.object_ids, e.features) for n, e in dataset.environments.items()}
    with pytest.raises(ValueError, match="category"):
        cross_validate(Dataset(envs, dataset.identifications), "category")
