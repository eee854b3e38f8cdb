"""The identification model: loss, derivatives, solvers, prediction, persistence."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from backend.identification.dataset import Dataset, Identification, target_distribution
from backend.identification.environment import Environment, InvalidEnvironmentError
from backend.identification.lexicon import UnknownSymbolError, load_lexicon
from backend.identification.model import (
    IdentificationModel,
    ModelFileError,
    NotFittedError,
    Objective,
    compile_design,
)
from backend.identification.synthetic import random_dataset, random_environment


@pytest.fixture(scope="module")
def dataset() -> Dataset:
    return random_dataset(
        np.random.default_rng(7), 12, descriptions_per_environment=20, annotators=4
    )


@pytest.fixture(scope="module")
def fitted(dataset: Dataset) -> IdentificationModel:
    return IdentificationModel().fit(dataset)


def _objective(dataset: Dataset, association: str, l2: float, floor: float = 0.005) -> Objective:
    model = IdentificationModel(association=association, l2=l2)
    layout = model.layout_for(dataset)
    return Objective(compile_design(dataset, layout, load_lexicon(), floor), l2)


@pytest.mark.parametrize(("association", "l2"), [("manual", 0.0), ("full", 0.1)])
def test_gradient_matches_finite_differences(dataset, association, l2) -> None:
    obj = _objective(dataset.subset(["syn_0", "syn_1", "syn_2"]), association, l2)
    beta = np.random.default_rng(0).normal(0, 0.7, obj.design.phi.shape[1])
    _, grad = obj.loss_grad(beta)
    eps = 1e-6
    basis = np.eye(beta.size)
    numeric = np.array(
        [(obj.loss(beta + eps * e) - obj.loss(beta - eps * e)) / (2 * eps) for e in basis]
    )
    np.testing.assert_allclose(grad, numeric, rtol=1e-5, atol=1e-8)


@pytest.mark.parametrize(("association", "l2"), [("manual", 0.0), ("full", 0.1)])
def test_hessian_matches_finite_differences_of_gradient(dataset, association, l2) -> None:
    obj = _objective(dataset.subset(["syn_3", "syn_4"]), association, l2)
    beta = np.random.default_rng(1).normal(0, 0.7, obj.design.phi.shape[1])
    eps = 1e-6
    basis = np.eye(beta.size)
    numeric = np.column_stack(
        [
            (obj.loss_grad(beta + eps * e)[1] - obj.loss_grad(beta - eps * e)[1]) / (2 * eps)
            for e in basis
        ]
    )
    hessian = obj.hessian(beta)
    np.testing.assert_allclose(hessian, numeric, rtol=1e-4, atol=1e-7)
    np.testing.assert_allclose(hessian, hessian.T, atol=1e-12)


def _direct_kl_terms(
    dataset: Dataset, model: IdentificationModel, floor: float
) -> list[tuple[np.ndarray, np.ndarray]]:
    out = []
    for ident in dataset.identifications:
        env = dataset.environments[ident.environment]
        p = target_distribution(env.object_ids, ident.selected, floor)
        out.append((p, model.predict_proba(env, ident.description)))
    return out


def test_loss_is_mean_kl_equal_to_cross_entropy_minus_entropy(dataset) -> None:
    small = dataset.subset(["syn_5", "syn_6"])
    model = IdentificationModel(max_iter=2).fit(small)  # any parameters will do
    obj = _objective(small, "manual", 0.0)
    kls = []
    for p, q in _direct_kl_terms(small, model, 0.005):
        kl = float(np.sum(p * np.log(p / q)))
        cross_entropy, entropy = -float(p @ np.log(q)), -float(p @ np.log(p))
        assert kl == pytest.approx(cross_entropy - entropy, abs=1e-12)
        kls.append(kl)
    assert obj.loss(model.coef_) == pytest.approx(np.mean(kls), rel=1e-10)


def test_loss_is_negative_log_likelihood_for_one_hot_targets(dataset) -> None:
    small = dataset.subset(["syn_7"])
    one_each = Dataset(
        small.environments,
        [
            Identification(i.environment, i.description, i.selected[:1])
            for i in small.identifications
        ],
    )
    model = IdentificationModel(max_iter=3).fit(one_each)
    obj = _objective(one_each, "manual", 0.0, floor=0.0)
    nll = []
    for ident in one_each.identifications:
        env = one_each.environments[ident.environment]
        q = model.predict_proba(env, ident.description)
        nll.append(-np.log(q[env.object_ids.index(ident.selected[0])]))
    assert obj.loss(model.coef_) == pytest.approx(np.mean(nll), rel=1e-10)


def test_solvers_reach_the_same_optimum(dataset) -> None:
    losses = {}
    for solver in ("newton", "bfgs", "lbfgs"):
        model = IdentificationModel(solver=solver, tol=1e-7).fit(dataset)
        assert model.converged_, (solver, model.solver_message_)
        losses[solver] = model.training_loss_
    assert max(losses.values()) - min(losses.values()) < 1e-6


def test_l2_shrinks_parameters(dataset) -> None:
    free = IdentificationModel(association="full", l2=1e-4).fit(dataset)
    strong = IdentificationModel(association="full", l2=1.0).fit(dataset)
    assert np.linalg.norm(strong.coef_) < 0.5 * np.linalg.norm(free.coef_)
    assert len(free.coef_by_symbol_["left"]) == sum(free.layout_.n_features for _ in [0])


def test_left_puts_most_mass_on_leftmost_object_in_unseen_environments() -> None:
    rng = np.random.default_rng(3)
    train = random_dataset(rng, 15, descriptions_per_environment=4, annotators=5, symbols=["left"])
    model = IdentificationModel().fit(train)
    hits = 0
    for trial in range(30):
        n = int(rng.integers(3, 21))
        env = random_environment(rng, n, f"unseen{trial}")
        if trial % 2:  # a tight, narrow scene: only relative position can tell
            raw = env.features.copy()
            raw[:, 0] = 0.7 + 0.05 * rng.random(n)
            env = Environment(env.name, env.object_ids, raw)
        p = model.predict_proba(env, "left")
        assert p.sum() == pytest.approx(1.0)
        leftmost = int(np.argmin(env.column("x")))
        hits += int(np.argmax(p) == leftmost)
        assert p[leftmost] > 1.5 / n  # well above the uniform 1/n
    assert hits >= 28


def test_predict_proba_order_and_explain_sum_to_scores(fitted, dataset) -> None:
    env = dataset.environments["syn_0"]
    parts = fitted.explain(env, "Green, LEFT")
    assert set(parts) == {"green", "left"}
    scores = parts["green"] + parts["left"]
    expected = np.exp(scores - scores.max())
    np.testing.assert_allclose(fitted.predict_proba(env, "green left"), expected / expected.sum())
    reversed_env = Environment("rev", env.object_ids[::-1], env.features[::-1])
    np.testing.assert_allclose(
        fitted.predict_proba(reversed_env, ["left", "green"]),
        fitted.predict_proba(env, "left green")[::-1],
    )


def test_errors_are_clear(fitted, dataset) -> None:
    env = dataset.environments["syn_0"]
    with pytest.raises(NotFittedError, match="fit"):
        IdentificationModel().predict_proba(env, "left")
    with pytest.raises(UnknownSymbolError, match="Did you mean 'green'"):
        fitted.predict_proba(env, "grene")
    with pytest.raises(InvalidEnvironmentError, match="no objects"):
        Environment("empty", (), np.zeros((0, 8)))
    with pytest.raises(ValueError, match="no identifications"):
        IdentificationModel().fit(Dataset(dataset.environments, []))
    with pytest.raises(ValueError, match="solver"):
        IdentificationModel(solver="sgd").fit(dataset)


def test_save_load_round_trip_gives_identical_predictions(fitted, dataset, tmp_path) -> None:
    fitted.save(tmp_path / "m.json")
    loaded = IdentificationModel.load(tmp_path / "m.json")
    assert loaded.version_ == fitted.version_
    for env in dataset.environments.values():
        for description in ("left", "green big", "white top thin"):
            np.testing.assert_array_equal(
                loaded.predict_proba(env, description), fitted.predict_proba(env, description)
            )
    data = json.loads((tmp_path / "m.json").read_text())
    assert data["training"]["n_identifications"] == len(dataset)
    assert data["feature_maps"]["left"] == [
        {"group": "horizontal", "feature": "z_x"},
        {"group": "horizontal", "feature": "x_centred"},
    ]


def test_tampered_or_mismatched_model_file_is_refused(fitted, tmp_path) -> None:
    data = fitted.to_dict()
    data["coef"]["left"][0] += 0.5
    (tmp_path / "tampered.json").write_text(json.dumps(data))
    with pytest.raises(ModelFileError, match="checksum"):
        IdentificationModel.load(tmp_path / "tampered.json")
    data = fitted.to_dict()
    data["format_version"] = 99
    (tmp_path / "future.json").write_text(json.dumps(data))
    with pytest.raises(ModelFileError, match="not supported"):
        IdentificationModel.load(tmp_path / "future.json")
    (tmp_path / "truncated.json").write_text(json.dumps(fitted.to_dict())[:-40])
    with pytest.raises(ModelFileError, match="not valid JSON"):
        IdentificationModel.load(tmp_path / "truncated.json")


def test_hessian_is_the_same_without_explicit_zeros(dataset) -> None:
    obj = _objective(dataset.subset(["syn_8", "syn_9"]), "manual", 0.0)
    obj.design.phi.data[::7] = 0.0  # explicit zeros keep every pair's column pattern
    sparse_design = dataclasses.replace(obj.design, phi=obj.design.phi.copy())
    sparse_design.phi.eliminate_zeros()  # now rows of one pair differ: the general path
    assert sparse_design.phi.nnz < obj.design.phi.nnz
    beta = np.random.default_rng(2).normal(0, 0.5, obj.design.phi.shape[1])
    np.testing.assert_allclose(
        Objective(sparse_design).hessian(beta), obj.hessian(beta), atol=1e-12
    )


def test_a_user_extended_lexicon_trains_and_round_trips(dataset, tmp_path) -> None:
    lines = [f'{s} = "{g}"' for s, g in load_lexicon().groups.items()] + ['dark = "lightness"']
    (tmp_path / "lexicon.toml").write_text("[symbols]\n" + "\n".join(lines) + "\n")
    lexicon = load_lexicon(tmp_path / "lexicon.toml")
    env = dataset.environments["syn_0"]
    darkest = env.object_ids[int(np.argmin(env.column("lightness")))]
    idents = [
        *dataset.identifications,
        *[
            Identification(name, ("dark",), (e.object_ids[int(np.argmin(e.column("lightness")))],))
            for name, e in dataset.environments.items()
            for _ in range(5)
        ],
    ]
    model = IdentificationModel(lexicon=lexicon).fit(Dataset(dataset.environments, idents))
    assert model.symbol_groups_["dark"] == ("lightness",)
    assert env.object_ids[int(np.argmax(model.predict_proba(env, "dark")))] == darkest
    model.save(tmp_path / "m.json")
    loaded = IdentificationModel.load(tmp_path / "m.json")
    np.testing.assert_array_equal(
        loaded.predict_proba(env, "dark"), model.predict_proba(env, "dark")
    )


def test_batched_features_equal_per_environment_features(dataset) -> None:
    layout = IdentificationModel(association="full").layout_for(dataset)
    envs = list(dataset.environments.values())
    one = Environment("one", ("a",), envs[0].features[:1])  # a one-object scene: z-scores are 0
    stacked = layout.features_many([*envs, one])
    expected = np.vstack([layout.features(e) for e in [*envs, one]])
    np.testing.assert_allclose(stacked, expected, rtol=1e-12, atol=1e-12)
    assert np.all(layout.features(one)[:, 0] == 0.0)
