"""``deixis train`` and ``deixis evaluate`` on a small generated dataset file."""

from __future__ import annotations

import json

import numpy as np
import pytest

from backend.cli import main
from backend.identification.model import IdentificationModel
from backend.identification.synthetic import random_dataset


@pytest.fixture(scope="module")
def dataset_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("cli") / "dataset.json"
    random_dataset(np.random.default_rng(5), 5, descriptions_per_environment=6, annotators=3).save(
        path
    )
    return path


def test_train_writes_a_loadable_model(dataset_file, tmp_path, capsys) -> None:
    out = tmp_path / "model.json"
    assert main(["train", "--data", str(dataset_file), "--out", str(out), "--solver", "lbfgs"]) == 0
    model = IdentificationModel.load(out)
    assert model.solver == "lbfgs" and model.n_identifications_ == 5 * 6 * 3
    assert f"model {model.version_}" in capsys.readouterr().out


def test_train_full_association_with_l2(dataset_file, tmp_path) -> None:
    out = tmp_path / "full.json"
    args = ["train", "--data", str(dataset_file), "--out", str(out), "--association", "full"]
    assert main([*args, "--l2", "0.01"]) == 0
    assert len(IdentificationModel.load(out).coef_by_symbol_["red"]) == 14


def test_evaluate_json_has_both_protocols(dataset_file, capsys) -> None:
    assert main(["evaluate", "--data", str(dataset_file), "--json"]) == 0
    table = json.loads(capsys.readouterr().out)
    for protocol in ("environment", "category"):
        part = table["protocols"][protocol]
        assert len(part["environments"]) == 5
        for row in [*part["environments"].values(), *part["categories"].values()]:
            assert 0 <= row["t_lklh"] <= 1 and row["kl"] >= 0 and 0 <= row["top1"] <= 1


def test_evaluate_prints_table(dataset_file, capsys) -> None:
    assert main(["evaluate", "--data", str(dataset_file), "--protocol", "environment"]) == 0
    out = capsys.readouterr().out
    assert "t_lklh" in out and "syn_4" in out
    assert "leave-one-environment-out cross-validation (5 folds" in out
    assert "leave-one-category-out" not in out


def test_bad_input_exits_2_with_one_line(tmp_path, capsys) -> None:
    assert main(["train", "--data", str(tmp_path / "none.json")]) == 2
    assert "does not exist" in capsys.readouterr().err
    (tmp_path / "bad.json").write_text('{"environments": [], "identifications": [{"x": 1}]}')
    assert main(["evaluate", "--data", str(tmp_path / "bad.json")]) == 2
    err = capsys.readouterr().err
    assert "missing environment" in err and len(err.strip().splitlines()) == 1


def test_benchmark_scale_measurement_reports_its_figures() -> None:
    from backend.bench.model import measure_scale

    figures = measure_scale(3, ("newton", "lbfgs"))
    assert figures["identifications"] == 3 * 30 * 10
    assert figures["fit_newton_converged"] and figures["fit_lbfgs_converged"]
    assert 0 < figures["distinct_pairs"] <= 3 * 30
    assert figures["peak_rss_after_lbfgs_mb"] >= figures["rss_before_fit_mb"] > 0


@pytest.mark.slow
def test_evaluate_defaults_to_the_seed_dataset(seed_data_dir, monkeypatch, capsys) -> None:
    from backend.settings import get_settings

    monkeypatch.setenv("DEIXIS_DATA_DIR", str(seed_data_dir))
    get_settings.cache_clear()
    try:
        assert main(["evaluate", "--json", "--protocol", "category"]) == 0
    finally:
        get_settings.cache_clear()
    table = json.loads(capsys.readouterr().out)
    part = table["protocols"]["category"]
    # The seed dataset: 22 paper environments (categories 1-5) and r1-r6 (category 6, relational).
    assert len(part["environments"]) == 28
    assert set(part["categories"]) == {"1", "2", "3", "4", "5", "6"}
