"""The relational held-out benchmark: the relation, not the referent words, singles blocks out."""

from __future__ import annotations

from pathlib import Path

from backend.bench.relations import held_out_relational


def test_held_out_relational_descriptions_beat_their_referent_words(seed_data_dir: Path) -> None:
    from sim.seed import load_seed_dataset

    dataset = load_seed_dataset(seed_data_dir, progress=False)
    figures = held_out_relational(dataset, ["r1"])  # a row of four red blocks and a blue one
    assert figures["n"] > 0 and set(figures["per_environment"]) == {"r1"}
    # In r1 `red` alone cannot tell the four red blocks apart; the relation can.
    assert figures["full"] > figures["referent"] + 0.3
    assert figures["referent"] <= 0.35 and figures["chance"] < 0.35
    assert figures["full_2d"] > figures["referent"]  # the 2D fallback still reads the relation
