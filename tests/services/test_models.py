"""current_model(): the store's active model, else the seed model on a fresh install."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from backend.identification.lexicon import load_lexicon
from backend.identification.model import IdentificationModel
from backend.services.models import SEED_VERSION_PREFIX, NoActiveModelError, current_model
from backend.settings import Settings
from sim.seed import load_seed_dataset


@pytest.mark.slow
def test_a_fresh_install_uses_the_seed_model_without_creating_the_store(
    seed_data_dir: Path, tmp_path: Path
) -> None:
    data_dir = tmp_path / "data"
    shutil.copytree(seed_data_dir, data_dir)
    settings = Settings(data_dir=data_dir, seed_source="sim")
    version, model = current_model(settings)
    assert version.startswith(SEED_VERSION_PREFIX)
    assert not (data_dir / "deixis.db").exists()
    cached = list((data_dir / "seed").glob("model-*.json"))
    assert len(cached) == 1
    # The cached file is the model fitted to the seed data, and a second call reads it back.
    dataset = load_seed_dataset(data_dir, progress=False)
    env = dataset.environments["e1_1"]
    expected = IdentificationModel().fit(dataset).predict_proba(env, "green")
    np.testing.assert_allclose(model.predict_proba(env, "green"), expected, atol=1e-9)
    # The seed data is plain + relational, so the seed model has the six relations.
    assert set(model.relation_coef_) == set(load_lexicon().relations)
    r1 = dataset.environments["r1"]  # a row of four red blocks, a blue one behind the third
    assert r1.object_ids[int(np.argmax(model.predict_proba(r1, "red left_of blue")))] == "b"
    again_version, again = current_model(settings)
    assert again_version == version
    np.testing.assert_array_equal(
        again.predict_proba(env, "green"), model.predict_proba(env, "green")
    )
    # A corrupted cache is retrained, not trusted.
    cached[0].write_text("{not json", encoding="utf-8")
    _, repaired = current_model(settings)
    np.testing.assert_allclose(repaired.predict_proba(env, "green"), expected, atol=1e-9)


def test_without_a_seed_source_there_is_no_fallback(tmp_path: Path) -> None:
    settings = Settings(data_dir=tmp_path, seed_source="none")
    with pytest.raises(NoActiveModelError, match="no active model"):
        current_model(settings)
    assert not (tmp_path / "deixis.db").exists()
