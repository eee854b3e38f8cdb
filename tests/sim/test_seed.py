"""The seed dataset: built from rendered, extracted scenes and the crowd; cached with a hash."""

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
from sim.scene import load_scene, paper_scene_paths


@pytest.fixture(scope="module")
def data_dir(seed_data_dir):
    """The session's seed cache (built once for every test that needs the seed data)."""
    return seed_data_dir


@pytest.fixture(scope="module")
def dataset(data_dir) -> Dataset:
    return seed.load_seed_dataset(data_dir, progress=False)


@pytest.mark.slow
def test_seed_dataset_has_6600_synthetic_identifications_of_22_environments(dataset) -> None:
    assert len(dataset.environments) == 22
    assert len(dataset) == 6600
    assert all(i.synthetic and i.annotator.startswith("sim-") for i in dataset.identifications)
    assert sorted(dataset.categories()) == [1, 2, 3, 4, 5]


@pytest.mark.slow
def test_features_come_from_the_camera_not_the_scene(dataset) -> None:
    for path in paper_scene_paths():
        scene = load_scene(path)
        env = dataset.environments[scene.name]
        assert env.feature_names == RAW_2D_FEATURES + RAW_3D_FEATURES
        assert set(env.object_ids) >= set(scene.block_ids)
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
    assert [o.name for o in observations] == [p.stem for p in paper_scene_paths()]
    for obs in observations:
        image = np.asarray(Image.open(io.BytesIO(obs.image_png)))
        assert image.ndim == 3 and image.shape[2] == 3
        assert len(obs.masks) == len(obs.object_ids) == obs.environment.n_objects
        for mask in obs.masks:
            assert mask.shape == image.shape[:2] and mask.dtype == bool and mask.any()
        assert obs.environment.object_ids == dataset.environments[obs.name].object_ids


def test_the_hash_changes_with_the_descriptions(tmp_path, monkeypatch) -> None:
    before = seed.content_hash()
    copy = tmp_path / "descriptions.json"
    shutil.copy(seed.DESCRIPTIONS_PATH, copy)
    monkeypatch.setattr(seed, "DESCRIPTIONS_PATH", copy)
    assert seed.content_hash() == before
    copy.write_text(copy.read_text().replace('"left"', '"right"', 1))
    assert seed.content_hash() != before


def test_a_stale_or_broken_cache_is_not_used(tmp_path) -> None:
    folder = tmp_path / "seed"
    folder.mkdir()
    (folder / "dataset.json").write_text(json.dumps({"content_hash": "old"}))
    assert seed._read_cache(folder, seed.content_hash()) is None
    (folder / "dataset.json").write_text("{not json")
    assert seed._read_cache(folder, seed.content_hash()) is None
