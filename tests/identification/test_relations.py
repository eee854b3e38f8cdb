"""Relational symbols: parsing, pairwise features, the relational design and the fitted model."""

from __future__ import annotations

import dataclasses
import hashlib
import json

import numpy as np
import pytest

from backend.identification.dataset import Dataset
from backend.identification.environment import (
    RAW_2D_FEATURES,
    Environment,
    InvalidEnvironmentError,
)
from backend.identification.evaluation import cross_validate
from backend.identification.lexicon import (
    DescriptionError,
    LexiconError,
    StructuredDescription,
    UnknownSymbolError,
    lexicon_from_mapping,
    load_lexicon,
)
from backend.identification.model import (
    IdentificationModel,
    ModelFileError,
    Objective,
    compile_design,
)
from backend.identification.relations import (
    PLANE_OFFSET_SCALE,
    PLANE_RANGE,
    expected_pair_features,
    fallback_groups,
    landmark_weights,
    pair_features,
    usable_groups,
)
from backend.identification.synthetic import (
    random_dataset,
    random_environment,
    random_relational_dataset,
    stack_objects,
)


@pytest.fixture(scope="module")
def dataset() -> Dataset:
    return random_relational_dataset(np.random.default_rng(3), 30)


@pytest.fixture(scope="module")
def fitted(dataset: Dataset) -> IdentificationModel:
    return IdentificationModel().fit(dataset)


# ----------------------------------------------------------------------------- language


def test_relational_description_parses_into_referent_relation_landmark() -> None:
    lexicon = load_lexicon()
    parsed = lexicon.parse_description("Red big next_to blue, blue")
    assert parsed == StructuredDescription(("red", "big"), "next_to", ("blue",))
    assert lexicon.parse("red big next_to blue") == ("red", "big", "next_to", "blue")
    assert lexicon.parse_description("on green").referent == ()
    # Plain descriptions keep their old parsed form.
    assert lexicon.parse("green left green") == ("green", "left")
    assert not lexicon.parse_description("green left").is_relational


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("red next_to", "needs landmark words"),
        ("red on blue left_of green", "2 relations"),
        ("red nextto blue", "Did you mean 'next_to'"),
    ],
)
def test_bad_relational_descriptions_say_what_is_wrong(text: str, message: str) -> None:
    with pytest.raises(DescriptionError, match=message):
        load_lexicon().parse_description(text)


def test_unknown_word_lists_the_relations_too() -> None:
    with pytest.raises(UnknownSymbolError, match="relations: next_to, left_of"):
        load_lexicon().parse("red besides blue")


def test_lexicon_file_relations_are_validated() -> None:
    with pytest.raises(LexiconError, match="pairwise groups"):
        lexicon_from_mapping({"red": "hue"}, relations={"near": ["hue"]})
    with pytest.raises(LexiconError, match="both a symbol and a relation"):
        lexicon_from_mapping({"red": "hue"}, relations={"red": ["distance_2d"]})
    assert load_lexicon().relations["on"] == ("stack_2d", "stack_3d")


# ----------------------------------------------------------------------------- features


def test_pair_offsets_are_antisymmetric_and_contextual() -> None:
    env = random_environment(np.random.default_rng(0), 6, "e")
    psi = pair_features(env, ["offset_2d", "distance_2d"])
    assert psi.shape == (6, 6, 4)
    np.testing.assert_allclose(psi[:, :, :2], -psi.transpose(1, 0, 2)[:, :, :2])
    np.testing.assert_allclose(psi[:, :, 2:], psi.transpose(1, 0, 2)[:, :, 2:])
    # Shrinking the scene around its centre leaves the contextual features unchanged.
    features = env.features.copy()
    for c in (0, 1):
        features[:, c] = 0.5 + 0.5 * (features[:, c] - 0.5)
    shrunk = Environment("s", env.object_ids, features, env.feature_names)
    np.testing.assert_allclose(pair_features(shrunk, ["offset_2d", "distance_2d"]), psi)


def test_a_stacked_block_overlaps_its_support() -> None:
    rng = np.random.default_rng(4)
    env = stack_objects(rng, random_environment(rng, 2, "e"), 1)
    top = int(np.argmin(env.column("y")))
    psi = pair_features(env, ["stack_2d"])
    assert psi[top, 1 - top, 0] > 0.85  # overlap_x
    # Its bottom edge lies in the support's upper face (0.2 of the support's height above its
    # centre), the support's bottom edge far below the top block's centre.
    assert psi[top, 1 - top, 2] == pytest.approx(0.2)
    assert psi[1 - top, top, 2] > 0.5


def _plane_environment(xy: list[tuple[float, float]], name: str = "plane") -> Environment:
    """Blocks at table-plane centroids ``xy`` (metres), with 2D features that follow them."""
    xy_array = np.asarray(xy, dtype=float)
    rng = np.random.default_rng(0)
    base = random_environment(rng, len(xy), name)
    names = (*base.feature_names, "centroid_x", "centroid_y")
    return Environment(name, base.object_ids, np.column_stack([base.features, xy_array]), names)


def _with_plane_centroids(env: Environment) -> Environment:
    """``env`` with table-plane centroids seen by a camera from the front: image x to the right
    is +x, image y downwards is towards the camera (-y); 0.6 m across the image."""
    cx, cy = 0.6 * (env.column("x") - 0.5), 0.6 * (0.5 - env.column("y"))
    names = (*env.feature_names, "centroid_x", "centroid_y")
    features = np.column_stack([env.features, cx, cy])
    return Environment(env.name, env.object_ids, features, names, env.category)


def test_table_plane_groups_on_a_hand_built_environment() -> None:
    # a at the origin, b 10 cm to its right, c 30 cm behind it (+y is away from the camera).
    env = _plane_environment([(0.0, 0.0), (0.10, 0.0), (0.0, 0.30)])
    psi = pair_features(env, ["offset_3d", "alignment_3d", "distance_3d"])
    assert psi.shape == (3, 3, 5)
    a, b, c = 0, 1, 2
    np.testing.assert_allclose(psi[b, a, :2], [np.tanh(0.10 / PLANE_OFFSET_SCALE), 0.0])
    np.testing.assert_allclose(psi[a, b, :2], -psi[b, a, :2])
    np.testing.assert_allclose(psi[c, a, :2], [0.0, np.tanh(0.30 / PLANE_OFFSET_SCALE)])
    assert psi[b, a, 2] == pytest.approx(1.0)  # side by side along x
    assert psi[c, a, 2] == pytest.approx(-1.0)  # one behind the other
    assert psi[b, a, 3] == pytest.approx(np.exp(-((0.10 / PLANE_RANGE) ** 2)))
    assert psi[c, a, 3] < psi[b, a, 3]  # farther, less within reach
    # a's nearest block is b: as near as that is 1, c three times farther is not near at all.
    assert psi[a, b, 4] == pytest.approx(1.0)
    assert psi[a, c, 4] == pytest.approx(np.exp(-4.0 / 0.25))
    assert psi[c, a, 4] == pytest.approx(1.0)  # c's nearest block is a
    np.testing.assert_allclose(
        np.diagonal(psi[:, :, 2:4], axis1=0, axis2=1), [[0.0] * 3, [1.0] * 3]
    )


def test_table_plane_groups_are_metric_and_translation_invariant() -> None:
    xy = [(0.0, 0.0), (0.10, 0.0), (0.0, 0.30), (-0.04, 0.12)]
    psi = pair_features(_plane_environment(xy), ["offset_3d", "alignment_3d", "distance_3d"])
    moved = pair_features(
        _plane_environment([(x + 0.2, y - 0.1) for x, y in xy]),
        ["offset_3d", "alignment_3d", "distance_3d"],
    )
    np.testing.assert_allclose(moved, psi, atol=1e-12)
    # Twice as far apart: the directions and the nearest-neighbour ratio stay, the offsets
    # grow towards saturation and fewer landmarks are within reach.
    doubled = pair_features(
        _plane_environment([(2 * x, 2 * y) for x, y in xy]),
        ["offset_3d", "alignment_3d", "distance_3d"],
    )
    off = ~np.eye(4, dtype=bool)
    np.testing.assert_allclose(doubled[:, :, 2], psi[:, :, 2])
    np.testing.assert_allclose(doubled[:, :, 4], psi[:, :, 4])
    assert np.all(np.abs(doubled[off][:, :2]) >= np.abs(psi[off][:, :2]) - 1e-12)
    assert np.all(doubled[off][:, 3] < psi[off][:, 3])


def test_table_plane_groups_stand_in_for_the_2d_ones_only_on_3d_data() -> None:
    groups = load_lexicon().relations["left_of"]
    flat = random_environment(np.random.default_rng(1), 4, "flat")
    assert usable_groups(groups, [flat]) == ("offset_2d", "distance_2d")
    planar = _with_plane_centroids(flat)
    assert usable_groups(groups, [planar]) == ("offset_3d", "alignment_3d", "distance_3d")
    # One 2D-only environment among the training environments drops the 3D groups for all.
    assert usable_groups(groups, [planar, flat]) == ("offset_2d", "distance_2d")
    assert usable_groups(load_lexicon().relations["next_to"], [planar]) == ("distance_3d",)
    assert usable_groups(["stack_2d", "stack_3d"], [planar]) == ("stack_2d",)


def test_landmark_weights_exclude_the_referent() -> None:
    p = np.array([0.7, 0.2, 0.1])
    w = landmark_weights(p)
    np.testing.assert_allclose(np.diag(w), 0.0)
    np.testing.assert_allclose(w.sum(axis=1), 1.0)
    np.testing.assert_allclose(w[0], [0.0, 2 / 3, 1 / 3])
    psi = np.arange(18, dtype=float).reshape(3, 3, 2)
    expected = 0.7 / 0.8 * psi[1, 0] + 0.1 / 0.8 * psi[1, 2]
    np.testing.assert_allclose(expected_pair_features(psi, p)[1], expected)
    assert expected_pair_features(np.ones((1, 1, 2)), np.ones(1)).tolist() == [[0.0, 0.0]]


# ----------------------------------------------------------------------------- design and fit


def _relational_objective(dataset: Dataset, l2: float) -> tuple[Objective, np.ndarray]:
    model = IdentificationModel(l2=l2)
    design = compile_design(dataset, model.layout_for(dataset), load_lexicon())
    assert design.relational is not None
    landmark_beta = np.random.default_rng(2).normal(0, 0.5, design.phi.shape[1])
    return Objective(design, l2, landmark_beta=landmark_beta), landmark_beta


@pytest.mark.parametrize("l2", [0.0, 0.1])
def test_relational_gradient_and_hessian_match_finite_differences(dataset, l2) -> None:
    obj, _ = _relational_objective(dataset.subset(["rel_0", "rel_1"]), l2)
    beta = np.random.default_rng(0).normal(0, 0.5, obj.design.phi.shape[1])
    eps = 1e-6
    basis = np.eye(beta.size)
    _, grad = obj.loss_grad(beta)
    numeric = np.array(
        [(obj.loss(beta + eps * e) - obj.loss(beta - eps * e)) / (2 * eps) for e in basis]
    )
    np.testing.assert_allclose(grad, numeric, rtol=1e-5, atol=1e-7)
    hess_numeric = np.array(
        [
            (obj.loss_grad(beta + eps * e)[1] - obj.loss_grad(beta - eps * e)[1]) / (2 * eps)
            for e in basis
        ]
    )
    np.testing.assert_allclose(obj.hessian(beta), hess_numeric, rtol=1e-4, atol=1e-6)


def test_live_landmark_scoring_equals_frozen_at_the_same_parameters(dataset) -> None:
    obj, landmark_beta = _relational_objective(dataset.subset(["rel_2", "rel_3"]), 0.0)
    beta = np.random.default_rng(5).normal(0, 0.5, obj.design.phi.shape[1])
    beta[: landmark_beta.size] = landmark_beta
    subset = dataset.subset(["rel_2", "rel_3"])
    live = Objective(
        compile_design(subset, IdentificationModel().layout_for(subset), load_lexicon())
    )
    np.testing.assert_allclose(live.log_q(beta), obj.log_q(beta), atol=1e-12)
    with pytest.raises(ValueError, match="frozen landmarks"):
        live.loss_grad(beta)


def test_predict_proba_agrees_with_the_design_scoring(fitted, dataset) -> None:
    design = compile_design(dataset, fitted.layout_, fitted.lexicon_)
    log_q = Objective(design).log_q(fitted.coef_)
    relational = [i for i, r in enumerate(design.pair_relation) if r is not None]
    assert len(relational) > 100
    for pair in relational[::15]:
        env = dataset.environments[design.environment_names[design.pair_environment[pair]]]
        relation, landmark = design.pair_relation[pair]
        words = (*design.pair_description[pair], relation, *landmark)
        rows = slice(design.pair_start[pair], design.pair_start[pair + 1])
        np.testing.assert_allclose(fitted.predict_proba(env, words), np.exp(log_q[rows]), atol=1e-9)


def test_relations_are_learned_with_the_expected_directions(fitted) -> None:
    assert fitted.converged_
    assert 1 <= fitted.relation_rounds_ < 6
    gamma = fitted.relation_coef_
    assert gamma["left_of"][0] < 0 < gamma["right_of"][0]  # dx_z
    assert gamma["behind"][1] < 0 < gamma["in_front_of"][1]  # dy_z (image y grows downwards)
    assert gamma["next_to"][0] < 0  # closer is better
    assert gamma["on"][0] > 0 > gamma["on"][2]  # overlapping, resting on the top face


def test_2d_only_data_is_fitted_with_the_2d_groups(fitted) -> None:
    assert fitted.relation_groups_["left_of"] == ("offset_2d", "distance_2d")
    assert fitted.relation_groups_["next_to"] == ("distance_2d",)


def test_table_plane_relations_are_learned_with_the_expected_directions(dataset) -> None:
    planar = Dataset(
        {n: _with_plane_centroids(e) for n, e in dataset.environments.items()},
        dataset.identifications,
    )
    model = IdentificationModel().fit(planar)
    assert model.converged_
    assert model.relation_groups_["behind"] == ("offset_3d", "alignment_3d", "distance_3d")
    gamma = model.relation_coef_
    assert gamma["left_of"][0] < 0 < gamma["right_of"][0]  # dx_plane
    assert gamma["in_front_of"][1] < 0 < gamma["behind"][1]  # dy_plane: +y away from the camera
    # (The synthetic annotators judge directions by the offset alone, not by its alignment.)
    assert gamma["next_to"][0] > 0  # within reach is better
    for relation in ("left_of", "right_of", "behind", "in_front_of"):
        assert gamma[relation][3] > 0  # within_range


def test_the_relation_singles_out_targets_the_referent_words_cannot(fitted) -> None:
    test = random_relational_dataset(np.random.default_rng(11), 15)
    relational = [
        i
        for i in test.identifications
        if fitted.lexicon_.parse_description(i.description).is_relational
    ]
    hits, referent_hits = 0.0, 0.0
    for ident in relational:
        env = test.environments[ident.environment]
        parsed = fitted.lexicon_.parse_description(ident.description)
        best = env.object_ids[int(np.argmax(fitted.predict_proba(env, parsed.words)))]
        hits += best in ident.selected
        if parsed.referent:
            p = fitted.predict_proba(env, parsed.referent)
            referent_hits += env.object_ids[int(np.argmax(p))] in ident.selected
        else:
            referent_hits += 1 / env.n_objects
    assert hits / len(relational) > 0.6
    assert hits / len(relational) > referent_hits / len(relational) + 0.25


def test_explain_gives_the_relation_its_own_part(fitted, dataset) -> None:
    env = dataset.environments["rel_4"]
    parts = fitted.explain(env, "red next_to blue")
    assert set(parts) == {"red", "next_to", "blue"}
    np.testing.assert_array_equal(parts["blue"], 0.0)
    np.testing.assert_allclose(
        sum(parts.values()), fitted.decision_function(env, "red next_to blue")
    )


def test_relational_model_round_trips_and_plain_models_refuse_relations(
    fitted, dataset, tmp_path
) -> None:
    path = tmp_path / "model.json"
    fitted.save(path)
    loaded = IdentificationModel.load(path)
    env = dataset.environments["rel_5"]
    for text in ("on blue", "big left_of red green", "green right"):
        np.testing.assert_allclose(loaded.predict_proba(env, text), fitted.predict_proba(env, text))
    assert loaded.version_ == fitted.version_
    plain = IdentificationModel().fit(
        random_dataset(np.random.default_rng(1), 6, descriptions_per_environment=10, annotators=3)
    )
    assert plain.layout_.relation_layout is None and plain.coef_.size == 40
    # A model reads only the relations it was trained on: others are unknown symbols.
    assert plain.lexicon_.relations == {}
    with pytest.raises(UnknownSymbolError, match="unknown symbol 'on'"):
        plain.predict_proba(env, "red on blue")
    only_on = [i for i in dataset.identifications if "left_of" not in i.description]
    partial = IdentificationModel().fit(Dataset(dataset.environments, only_on))
    assert "on" in partial.lexicon_.relations and "left_of" not in partial.lexicon_.relations
    with pytest.raises(UnknownSymbolError, match="relations: next_to, right_of"):
        partial.predict_proba(env, "red left_of blue")


def test_relational_dataset_round_trips_and_cross_validates(dataset, tmp_path) -> None:
    small = dataset.subset([f"rel_{i}" for i in range(10)])
    small.save(tmp_path / "d.json")
    again = Dataset.load(tmp_path / "d.json")
    assert [i.description for i in again.identifications] == [
        i.description for i in small.identifications
    ]
    relational = IdentificationModel()
    with_relations = cross_validate(small, "environment", relational)
    # The same identifications read without their relation (referent words only, the
    # landmark words dropped): held out, the relation must explain people's choices better.
    lexicon = load_lexicon()
    stripped = Dataset(
        small.environments,
        [
            dataclasses.replace(
                i, description=lexicon.parse_description(i.description).referent or ("left",)
            )
            for i in small.identifications
        ],
    )
    without = cross_validate(stripped, "environment", relational)
    assert with_relations.average["kl"] < without.average["kl"]


def test_the_identify_service_scores_relational_descriptions(fitted, dataset) -> None:
    from backend.services.identify import score_objects
    from backend.services.registry import ServedModel

    env = dataset.environments["rel_6"]
    lexicon = fitted.lexicon_
    symbols = lexicon.parse("Big on blue")  # what POST /identify does with the text
    ranked = score_objects(ServedModel("v", fitted), env, symbols)
    np.testing.assert_allclose(
        [r.probability for r in ranked], fitted.predict_proba(env, "big on blue"), atol=1e-12
    )


def test_describe_proposes_a_relational_description_only_when_it_is_shorter(fitted) -> None:
    from backend.identification.describe import (
        candidate_log_proba,
        candidate_set,
        describe,
        singles_out,
    )

    test = random_relational_dataset(np.random.default_rng(21), 20)
    relational_first = 0
    for env in test.environments.values():
        plain = candidate_set(fitted.lexicon_.symbols, 3)
        log_p = candidate_log_proba(fitted, env, plain)
        for t, target in enumerate(env.object_ids):
            found = describe(fitted, env, target, top_k=3)
            for d in found:  # every proposal's probability is the model's own
                p = fitted.predict_proba(env, d.symbols)[t]
                assert d.probability == pytest.approx(p, abs=1e-9)
            first = found[0]
            if fitted.lexicon_.parse_description(first.symbols).is_relational:
                relational_first += 1
                assert first.singles_out
                shorter = singles_out(log_p, t, 0.5) & (plain.lengths <= len(first.symbols))
                assert not shorter.any()
    assert relational_first >= 3


# ----------------------------------------------------------------------------- the 2D fallback

SIDE_BY_SIDE = ("next_to", "left_of", "right_of", "behind", "in_front_of")
ALL_RELATIONS = (*SIDE_BY_SIDE, "on")
#: The checksummed keys of a relational model file written before the 2D fallback.
CONTENT_KEYS = (
    "lexicon",
    "symbol_groups",
    "feature_maps",
    "coef",
    "lexicon_relations",
    "relations",
)


def _planar(dataset: Dataset) -> Dataset:
    return Dataset(
        {n: _with_plane_centroids(e) for n, e in dataset.environments.items()},
        dataset.identifications,
    )


def _without_3d(env: Environment) -> Environment:
    """``env`` with only its 2D raw features, as an image without depth gives them."""
    keep = [env.feature_names.index(c) for c in RAW_2D_FEATURES]
    return Environment(env.name, env.object_ids, env.features[:, keep], RAW_2D_FEATURES)


@pytest.fixture(scope="module")
def seed_model(seed_data_dir) -> IdentificationModel:
    from sim.seed import load_seed_dataset

    return IdentificationModel().fit(load_seed_dataset(seed_data_dir, progress=False))


@pytest.fixture(scope="module")
def seed_r1(seed_data_dir) -> Environment:
    from sim.seed import load_seed_dataset

    return load_seed_dataset(seed_data_dir, progress=False).environments["r1"]


def test_fallback_groups_are_the_groups_of_a_relation_that_read_no_3d_column(seed_r1) -> None:
    flat = [_plane_environment([(0.0, 0.0), (0.1, 0.0)])]
    image_only = [random_environment(np.random.default_rng(0), 3, "image")]
    side = ("offset_3d", "alignment_3d", "distance_3d", "offset_2d", "distance_2d")
    assert fallback_groups(side, flat) == ("offset_2d", "distance_2d")
    assert fallback_groups(("distance_3d", "distance_2d"), flat) == ("distance_2d",)
    # On 2D data the 2D groups are the model's own: nothing to fall back from.
    assert fallback_groups(side, image_only) == ()
    assert fallback_groups(("stack_2d", "stack_3d"), [seed_r1]) == ("stack_2d",)
    assert fallback_groups(("stack_2d", "stack_3d"), image_only) == ()
    assert fallback_groups(("offset_3d",), flat) == ()  # no 2D group to fall back to


def test_a_3d_model_reads_side_by_side_relations_without_depth_with_its_fallback(
    seed_model, seed_r1
) -> None:
    assert set(seed_model.relation_fallback_) == set(ALL_RELATIONS)
    image = _without_3d(seed_r1)
    # r1: red a, b, c, d in a row from left to right; blue e behind c.
    for text, expected in (("red left_of blue", "b"), ("red right_of blue", "d")):
        p = seed_model.predict_proba(image, text)
        assert image.object_ids[int(np.argmax(p))] == expected and p.max() > 0.5
    groups, gamma = seed_model.relation_parameters(image, "left_of")
    assert groups == ("offset_2d", "distance_2d") and gamma[0] < 0  # dx_z: to the left
    assert seed_model.relation_parameters(seed_r1, "left_of")[0][0] == "offset_3d"
    parts = seed_model.explain(image, "red left_of blue")
    scores = parts["red"] + parts["left_of"]
    np.testing.assert_allclose(
        np.exp(scores - scores.max()) / np.exp(scores - scores.max()).sum(),
        seed_model.predict_proba(image, "red left_of blue"),
    )
    assert set(seed_model.readable_relations(image)) == set(ALL_RELATIONS)


def test_a_3d_model_reads_stacks_without_depth_with_the_2d_stack_features(seed_model) -> None:
    from sim.seed import load_seed_dataset

    r2 = load_seed_dataset(progress=False).environments["r2"]
    image = _without_3d(r2)
    assert seed_model.relation_parameters(image, "on")[0] == ("stack_2d",)
    # r2: yellow b stands on green a, yellow e on blue d.
    for text, expected in (("yellow on green", "b"), ("on blue", "e")):
        p = seed_model.predict_proba(image, text)
        assert image.object_ids[int(np.argmax(p))] == expected and p.max() > 0.5


def test_describe_reads_the_relations_through_the_fallback(seed_model, seed_r1) -> None:
    from backend.identification.describe import describe, relational_candidates

    image = _without_3d(seed_r1)
    candidates = relational_candidates(seed_model, image)
    relations = {candidates.parts_of(i)[1] for i in range(candidates.size)}
    assert relations == set(ALL_RELATIONS)
    for i in range(0, candidates.size, max(1, candidates.size // 40)):
        words = candidates.symbols_of(i)
        np.testing.assert_allclose(
            np.exp(candidates.log_proba[:, i]), seed_model.predict_proba(image, words), atol=1e-9
        )
    for target in image.object_ids:
        for d in describe(seed_model, image, target, top_k=3):
            p = seed_model.predict_proba(image, d.symbols)[image.object_ids.index(target)]
            assert d.probability == pytest.approx(p, abs=1e-9)


def test_the_fallback_minimises_the_model_objective_over_its_gamma() -> None:
    # The fallback keeps the fitted unary parameters; its gamma must be the optimum of the
    # same objective (same l2 and N) on the 2D version of the data, beta held fixed.
    data = random_relational_dataset(np.random.default_rng(5), 12, relations=SIDE_BY_SIDE)
    l2 = 0.01
    model = IdentificationModel(l2=l2).fit(_planar(data))
    assert model.converged_ and set(model.relation_fallback_) == set(SIDE_BY_SIDE)
    layout = IdentificationModel(l2=l2).layout_for(data)  # 2D data: the 2D groups
    rl = layout.relation_layout
    assert rl is not None and rl.groups == tuple(
        model.relation_fallback_[r][0] for r in rl.relations
    )
    beta = model.coef_[: layout.n_params]
    theta = np.concatenate([beta, *(model.relation_fallback_[r][1] for r in rl.relations)])
    objective = Objective(compile_design(data, layout, model.lexicon_), l2, landmark_beta=beta)
    _, grad = objective.loss_grad(theta)
    assert np.max(np.abs(grad[layout.n_params :])) < 1e-5
    assert np.max(np.abs(grad[: layout.n_params])) > 1e-4  # beta is not this problem's optimum


def test_the_fallback_round_trips_and_files_without_it_load_as_before(
    seed_model, seed_r1, tmp_path
) -> None:
    path = tmp_path / "model.json"
    seed_model.save(path)
    loaded = IdentificationModel.load(path)
    image = _without_3d(seed_r1)
    for relation, (groups, gamma) in seed_model.relation_fallback_.items():
        assert loaded.relation_fallback_[relation][0] == groups
        np.testing.assert_array_equal(loaded.relation_fallback_[relation][1], gamma)
    np.testing.assert_allclose(
        loaded.predict_proba(image, "red left_of blue"),
        seed_model.predict_proba(image, "red left_of blue"),
    )
    data = json.loads(path.read_text())
    assert set(data["relation_fallback"]) == set(ALL_RELATIONS)
    # The fallback is checksummed content.
    tampered = json.loads(path.read_text())
    tampered["relation_fallback"]["left_of"]["coef"][0] += 1.0
    path.write_text(json.dumps(tampered))
    with pytest.raises(ModelFileError, match="checksum"):
        IdentificationModel.load(path)
    # A file written before the fallback: the same content without the key.
    del data["relation_fallback"]
    content = {k: v for k, v in data.items() if k in CONTENT_KEYS}
    data["checksum"] = hashlib.sha256(
        json.dumps(content, sort_keys=True, separators=(",", ":")).encode()
    ).hexdigest()
    path.write_text(json.dumps(data))
    old = IdentificationModel.load(path)
    assert old.relation_fallback_ == {}
    np.testing.assert_allclose(
        old.predict_proba(seed_r1, "red left_of blue"),
        seed_model.predict_proba(seed_r1, "red left_of blue"),
    )
    with pytest.raises(InvalidEnvironmentError, match="lacks the raw features centroid_x"):
        old.predict_proba(image, "red left_of blue")


def test_a_2d_model_has_no_fallback_and_keeps_its_file_content(fitted) -> None:
    assert fitted.relation_fallback_ == {}
    assert "relation_fallback" not in fitted.to_dict()
