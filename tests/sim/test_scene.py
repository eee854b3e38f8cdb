"""The scene JSON contract: valid scenes parse and round-trip; each error names its cause."""

from __future__ import annotations

import copy
import json
import math
from pathlib import Path
from typing import Any

import pytest

from sim.scene import SceneError, load_scene, parse_scene

VALID: dict[str, Any] = {
    "name": "s1",
    "category": 2,
    "blocks": [
        {"id": "a", "color": "red", "size": [0.05, 0.05, 0.10], "position": [-0.15, 0.0], "yaw": 0},
        {"id": "b", "rgb": [0.2, 0.4, 0.6], "size": [0.1, 0.04, 0.04], "position": [0.1, 0.1]},
    ],
}


def _with(path: list[Any], value: Any) -> dict[str, Any]:
    data = copy.deepcopy(VALID)
    target = data
    for key in path[:-1]:
        target = target[key]
    if value is _DELETE:
        del target[path[-1]]
    else:
        target[path[-1]] = value
    return data


_DELETE = object()


def test_valid_scene_parses_and_round_trips() -> None:
    scene = parse_scene(VALID)
    assert scene.block_ids == ("a", "b")
    assert scene.block("b").rgb == (0.2, 0.4, 0.6)
    assert scene.block("b").yaw == 0.0
    assert parse_scene(json.loads(json.dumps(scene.to_dict()))) == scene


@pytest.mark.parametrize(
    ("path", "value", "expected"),
    [
        (["blocks", 1, "position"], [-0.14, 0.01], "overlaps block 'a'"),
        (["blocks", 0, "position"], [0.34, 0.0], "outside the workspace"),
        (["blocks", 0, "position"], [0.0, -0.26], "outside the workspace"),
        (["blocks", 0, "size"], _DELETE, "missing field 'size'"),
        (["blocks", 0, "color"], _DELETE, "missing field 'color'"),
        (["blocks", 0, "size"], [0.05, "wide", 0.1], "must be a number"),
        (["blocks", 0, "size"], [0.05, 0.05], "list of 3 numbers"),
        (["blocks", 0, "position"], [math.nan, 0.0], "must be finite"),
        (["blocks", 0, "yaw"], math.inf, "must be finite"),
        (["blocks", 0, "yaw"], True, "must be a number"),
        (["blocks", 0, "color"], "purple", "'color' must be one of"),
        (["blocks", 1, "rgb"], [0.2, 1.4, 0.6], "in 0..1"),
        (["blocks", 1, "id"], "a", "used twice"),
        (["blocks", 1, "id"], "no spaces", "'id' must be"),
        (["blocks", 0, "size"], [0.005, 0.05, 0.1], "size along x"),
        (["blocks", 0, "weight"], 3, "unknown field"),
        (["blocks"], [], "non-empty list"),
        (["category"], "two", "'category' must be an integer"),
    ],
)
def test_invalid_scene_names_the_problem(path: list[Any], value: Any, expected: str) -> None:
    with pytest.raises(SceneError, match=expected):
        parse_scene(_with(path, value))


def test_error_names_the_block() -> None:
    with pytest.raises(SceneError, match="block 'b'"):
        parse_scene(_with(["blocks", 1, "size"], [0.1, 0.04, math.nan]))


def test_rotated_block_checked_by_its_footprint() -> None:
    # A 0.1 m bar at x = 0.30 fits unrotated (reaches 0.35) but sticks out at 45 degrees.
    scene = _with(
        ["blocks", 1],
        {"id": "b", "color": "blue", "size": [0.1, 0.02, 0.02], "position": [0.30, 0.1], "yaw": 0},
    )
    parse_scene(scene)
    scene["blocks"][1]["position"] = [0.31, 0.1]
    scene["blocks"][1]["yaw"] = 45
    with pytest.raises(SceneError, match="outside the workspace"):
        parse_scene(scene)


def test_load_scene_reports_file_problems(tmp_path: Path) -> None:
    with pytest.raises(SceneError, match="does not exist"):
        load_scene(tmp_path / "nope.json")
    broken = tmp_path / "broken.json"
    broken.write_text("{not json", encoding="utf-8")
    with pytest.raises(SceneError, match="not valid JSON"):
        load_scene(broken)
    unnamed = tmp_path / "kitchen_1.json"
    data = copy.deepcopy(VALID)
    del data["name"]
    unnamed.write_text(json.dumps(data), encoding="utf-8")
    assert load_scene(unnamed).name == "kitchen_1"
