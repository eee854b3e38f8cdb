"""The seed dataset: the paper and relational scenes rendered and extracted, the crowd's answers;
cached with a hash."""

from __future__ import annotations

import io
import json
import shutil

import numpy as np
import pytest
from PIL import Image

import sim.seed as seed
from backend.identification.dataset import Dataset
from backend.identification.environment import RAW_2D_FEATURES, RAW_3D_FEATURES
from backend.identification.lexicon import load_lexicon
from sim.descriptions import relational_scene_paths
from sim.scene import load_scene, paper_scene_paths

SEED_SCENES = [*paper_scene_paths(), *relational_scene_paths()]


@pytest.fixture(scope="module")
def data_dir(seed_data_dir):
    """The session's seed cache (built once for every test that needs the seed data)."""
    return seed_data_dir


@pytest.fixture(scope="module")
def dataset(data_dir) -> Dataset:
    return seed.load_seed_dataset(data_dir, progress=False)


@pytest.mark.slow
def test_seed_dataset_has_6600_plain_and_520_relational_identifications(dataset) -> None:
    assert len(dataset.environments) == 28
    assert len(dataset) == 6600 + 520
    assert all(i.synthetic and i.annotator.startswith("sim-") for i in dataset.identifications)
    assert sorted(dataset.categories()) == [1, 2, 3, 4, 5, 6]
    paper, relational = seed.seed_subset(dataset, "paper"), seed.seed_subset(dataset, "relational")
    assert len(paper.environments) == 22 and len(paper) == 6600
    assert sorted(relational.environments) == ["r1", "r2", "r3", "r4", "r5", "r6"]
    assert {e.category for e in relational.environments.values()} == {6}
    assert len(relational) == 520
    relations = set(load_lexicon().relations)
    assert all(relations & set(i.description) for i in relational.identifications)
    assert not any(relations & set(i.description) for i in paper.identifications)


@pytest.mark.slow
def test_every_relational_block_is_extracted_stacks_included(data_dir) -> None:
    """The intended result once the extraction splits stacks (r2, r4, r6): 34 of 34 blocks."""
    report = json.loads((data_dir / "seed" / "dataset.json").read_text())["report"]
    assert report["sets"]["relational"]["blocks_missed"] == 0, report["sets"]["relational"]
    assert report["sets"]["relational"]["identifications"] == 520
    observations = seed.seed_observations(data_dir, progress=False)
    relational = {o.name: o for o in observations if o.seed_set == "relational"}
    blocks = 0
    for path in relational_scene_paths():
        scene = load_scene(path)
        blocks += len(scene.blocks)
        assert set(relational[path.stem].object_ids) == set(scene.block_ids), path.stem
    assert blocks == 34


@pytest.mark.slow
def test_the_report_counts_each_set_honestly(data_dir, dataset) -> None:
    report = json.loads((data_dir / "seed" / "dataset.json").read_text())["report"]
    paper, relational = report["sets"]["paper"], report["sets"]["relational"]
    assert (paper["environments"], paper["descriptions"]) == (22, 660)
    assert (relational["environments"], relational["descriptions"]) == (6, 52)
    assert paper["identifications_simulated"] == 6600
    assert relational["identifications_simulated"] == 520
    assert report["identifications"] == paper["identifications"] + relational["identifications"]
    assert report["identifications"] == len(dataset)
    for part in (paper, relational):
        kept_or_dropped = part["identifications"] + part["dropped_identifications"]
        assert kept_or_dropped == part["identifications_simulated"]


@pytest.mark.slow
def test_features_come_from_the_camera_not_the_scene(dataset) -> None:
    for path in SEED_SCENES:
        scene = load_scene(path)
        env = dataset.environments[scene.name]
        assert env.feature_names == RAW_2D_FEATURES + RAW_3D_FEATURES
        assert env.category == scene.category
        if scene.category == 1:  # side by side: the image's left-to-right order is the table's
            by_x = sorted(scene.blocks, key=lambda b: b.position[0])
            in_view = np.argsort(env.column("x"))
            assert [env.object_ids[i] for i in in_view] == [b.id for b in by_x]


@pytest.mark.slow
def test_the_cache_is_a_dataset_file_and_reloads_identically(data_dir, dataset) -> None:
    path = data_dir / "seed" / "dataset.json"
    raw = json.loads(path.read_text())
    assert raw["synthetic"] is True and raw["content_hash"] == seed.content_hash()
    assert raw["report"]["identifications"] == len(dataset)
    again = Dataset.load(path)
    assert again.identifications == dataset.identifications
    assert seed.load_seed_dataset(data_dir).identifications == dataset.identifications


@pytest.mark.slow
def test_observations_give_image_masks_and_ids(data_dir, dataset) -> None:
    observations = seed.seed_observations(data_dir, progress=False)
    assert [o.name for o in observations] == [p.stem for p in SEED_SCENES]
    assert [o.seed_set for o in observations] == ["paper"] * 22 + ["relational"] * 6
    for obs in observations:
        image = np.asarray(Image.open(io.BytesIO(obs.image_png)))
        assert image.ndim == 3 and image.shape[2] == 3
        assert len(obs.masks) == len(obs.object_ids) == obs.environment.n_objects
        for mask in obs.masks:
            assert mask.shape == image.shape[:2] and mask.dtype == bool and mask.any()
        assert obs.environment.object_ids == dataset.environments[obs.name].object_ids


@pytest.mark.parametrize("name", ["DESCRIPTIONS_PATH", "RELATIONAL_DESCRIPTIONS_PATH"])
def test_the_hash_changes_with_either_descriptions_file(tmp_path, monkeypatch, name) -> None:
    before = seed.content_hash()
    copy = tmp_path / getattr(seed, name).name
    shutil.copy(getattr(seed, name), copy)
    monkeypatch.setattr(seed, name, copy)
    assert seed.content_hash() == before
    copy.write_text(copy.read_text().replace('"blue"', '"green"', 1))
    assert seed.content_hash() != before


def test_the_hash_covers_the_relational_scenes(tmp_path, monkeypatch) -> None:
    before = seed.content_hash()
    folder = tmp_path / "relational"
    shutil.copytree(relational_scene_paths()[0].parent, folder)
    scenes = sorted(folder.glob("r*.json"))
    monkeypatch.setattr(seed, "relational_scene_paths", lambda: scenes)
    assert seed.content_hash() == before
    scenes[0].write_text(scenes[0].read_text().replace("0.21", "0.22", 1))
    assert seed.content_hash() != before


def test_seed_descriptions_hold_both_sets() -> None:
    descriptions = seed.seed_descriptions()
    assert len(descriptions) == 28
    assert sum(len(v) for v in descriptions.values()) == 660 + 52
    assert [d.text for d in descriptions["r1"][:1]] == ["left_of blue"]
    assert all(d.environment == name for name, items in descriptions.items() for d in items)


def test_a_stale_or_broken_cache_is_not_used(tmp_path) -> None:
    folder = tmp_path / "seed"
    folder.mkdir()
    (folder / "dataset.json").write_text(json.dumps({"content_hash": "old"}))
    assert seed._read_cache(folder, seed.content_hash()) is None
    (folder / "dataset.json").write_text("{not json")
    assert seed._read_cache(folder, seed.content_hash()) is None
