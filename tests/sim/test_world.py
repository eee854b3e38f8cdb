"""The pybullet block world: table geometry, block bodies, their physics and colours."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.scene import parse_scene
from sim.world import (
    BLOCK_LATERAL_FRICTION,
    BLOCK_SPINNING_FRICTION,
    TABLE,
    WOOD_DENSITY,
    block_pose,
    block_rgb,
    build_scene,
    p,
    physics_client,
)

SCENE = parse_scene(
    {
        "blocks": [
            {"id": "a", "color": "red", "size": [0.05, 0.05, 0.10], "position": [-0.15, 0.0]},
            {
                "id": "b",
                "color": "wood",
                "size": [0.1, 0.04, 0.04],
                "position": [0.1, 0.1],
                "yaw": 30,
            },
            {"id": "c", "rgb": [0.1, 0.2, 0.3], "size": [0.03, 0.03, 0.03], "position": [0, -0.2]},
        ]
    }
)


def _ray_z(client: int, x: float, y: float) -> tuple[int, float]:
    hit = p.rayTest((x, y, 1.0), (x, y, -2.0), physicsClientId=client)[0]
    return hit[0], hit[3][2]


def test_table_top_is_at_zero_and_floor_below(pb_client: int) -> None:
    bodies = build_scene(pb_client, SCENE)
    body, z = _ray_z(pb_client, 0.45, 0.35)  # on the table top, away from the blocks
    assert body not in bodies.values()
    assert z == pytest.approx(0.0, abs=1e-6)
    _, z_floor = _ray_z(pb_client, 0.6, 0.0)  # beside the table
    assert z_floor == pytest.approx(-TABLE.height, abs=1e-6)
    _, z_under = _ray_z(pb_client, 0.0, -0.45)  # just past the near edge: floor, not table
    assert z_under == pytest.approx(-TABLE.height, abs=1e-6)


def test_legs_stand_at_the_corners_and_leave_room_under_the_edge(pb_client: int) -> None:
    build_scene(pb_client, SCENE)
    leg_x, leg_y, _ = TABLE.leg_positions().max(axis=0)
    along_legs = p.rayTest((-1.0, leg_y, -0.3), (1.0, leg_y, -0.3), physicsClientId=pb_client)[0]
    assert along_legs[0] >= 0
    assert along_legs[3][0] == pytest.approx(-leg_x - TABLE.leg_width / 2, abs=1e-6)
    # Under the near edge, between the legs, there is room for the robot's base.
    under = p.rayTest((-1.0, -0.3, -0.3), (1.0, -0.3, -0.3), physicsClientId=pb_client)[0]
    assert under[0] == -1


def test_blocks_rest_on_the_table_with_their_pose(pb_client: int) -> None:
    bodies = build_scene(pb_client, SCENE)
    for block in SCENE.blocks:
        pose = block_pose(pb_client, bodies[block.id])
        assert pose.position == pytest.approx((*block.position, block.size[2] / 2), abs=1e-9)
        yaw = p.getEulerFromQuaternion(pose.orientation)[2]
        assert math.degrees(yaw) == pytest.approx(block.yaw, abs=1e-6)
    for _ in range(240):
        p.stepSimulation(physicsClientId=pb_client)
    for block in SCENE.blocks:
        pose = block_pose(pb_client, bodies[block.id])
        assert pose.position == pytest.approx((*block.position, block.size[2] / 2), abs=2e-3)


def test_blocks_are_wood_with_the_grasp_friction(pb_client: int) -> None:
    bodies = build_scene(pb_client, SCENE)
    info = p.getDynamicsInfo(bodies["a"], -1, physicsClientId=pb_client)
    assert info[0] == pytest.approx(WOOD_DENSITY * 0.05 * 0.05 * 0.10)
    assert info[1] == pytest.approx(BLOCK_LATERAL_FRICTION)
    assert info[7] == pytest.approx(BLOCK_SPINNING_FRICTION)
    shape = p.getCollisionShapeData(bodies["b"], -1, physicsClientId=pb_client)[0]
    assert shape[2] == p.GEOM_BOX
    assert shape[3] == pytest.approx((0.1, 0.04, 0.04))


def test_colours_vary_a_little_seeded_and_rgb_is_exact() -> None:
    red = SCENE.block("a")
    assert block_rgb(red, seed=0) == block_rgb(red, seed=0)
    assert block_rgb(red, seed=0) != block_rgb(red, seed=1)
    assert np.abs(np.subtract(block_rgb(red, 0), red.nominal_rgb)).max() < 0.12
    wood = np.array(block_rgb(SCENE.block("b")))
    assert wood[0] > wood[1] > wood[2]  # a warm wood tone
    assert block_rgb(SCENE.block("c"), seed=5) == (0.1, 0.2, 0.3)


def test_physics_client_disconnects() -> None:
    with physics_client() as client:
        assert p.isConnected(physicsClientId=client)
    assert not p.isConnected(physicsClientId=client)
