"""The block world in pybullet: a table, a floor and the scene's blocks.

Every function takes the pybullet client id explicitly; nothing here keeps global client state.
World frame == table frame: origin at the centre of the table top (z = 0), +x to the right as
seen from the head camera, +y away from the robot, +z up, metres.
"""

from __future__ import annotations

import hashlib
import math
import os
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from types import ModuleType
from typing import NamedTuple

import numpy as np

from sim.scene import Block, Scene


def _import_pybullet_quietly() -> ModuleType:
    """Import pybullet without the "pybullet build time" banner it writes to stderr.

    Commands promise one line on stderr for bad input; the banner would be a second one.
    """
    if "pybullet" in sys.modules:
        return sys.modules["pybullet"]
    sys.stderr.flush()
    try:
        saved = os.dup(2)
    except OSError:  # no stderr to keep clean
        import pybullet

        return pybullet
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 2)
    try:
        import pybullet
    finally:
        os.dup2(saved, 2)
        os.close(saved)
        os.close(devnull)
    return pybullet


p = _import_pybullet_quietly()


#: Density of the wooden blocks, kg/m^3.
WOOD_DENSITY = 700.0
#: Contact parameters of the blocks (the robot's grasp recipe relies on them).
BLOCK_LATERAL_FRICTION = 1.0
BLOCK_SPINNING_FRICTION = 0.003
TABLE_LATERAL_FRICTION = 0.5
#: Natural colour variation of painted blocks: standard deviation per RGB channel (0..1).
PAINT_VARIATION = 0.025
#: Wood tones (light birch to darker beech) that unpainted blocks are drawn from.
WOOD_TONES = np.array(
    [[0.80, 0.63, 0.42], [0.74, 0.55, 0.36], [0.84, 0.70, 0.50], [0.70, 0.52, 0.33]]
)


class Pose(NamedTuple):
    """A rigid pose: position (x, y, z) and orientation quaternion (x, y, z, w)."""

    position: tuple[float, float, float]
    orientation: tuple[float, float, float, float]


@dataclass(frozen=True)
class TableSpec:
    """A table: a top slab centred on the origin, its upper face at z = 0, on four legs."""

    size_x: float = 1.0
    size_y: float = 0.8
    thickness: float = 0.04
    height: float = 0.74  # table top above the floor
    leg_width: float = 0.05
    leg_inset: float = 0.03  # legs' outer faces this far inside the slab's corners
    rgb: tuple[float, float, float] = (0.55, 0.56, 0.58)
    floor_rgb: tuple[float, float, float] = (0.35, 0.33, 0.31)

    @property
    def floor_z(self) -> float:
        """Height of the floor in the table frame (negative)."""
        return -self.height

    def leg_positions(self) -> np.ndarray:
        """Centres of the four legs in the table frame, shape (4, 3)."""
        dx = self.size_x / 2 - self.leg_inset - self.leg_width / 2
        dy = self.size_y / 2 - self.leg_inset - self.leg_width / 2
        z = (self.floor_z - self.thickness) / 2
        return np.array([[sx * dx, sy * dy, z] for sx in (-1, 1) for sy in (-1, 1)])


TABLE = TableSpec()


def connect() -> int:
    """A new headless (DIRECT) pybullet client with gravity set; returns its id."""
    client = p.connect(p.DIRECT)
    p.setGravity(0, 0, -9.81, physicsClientId=client)
    return client


@contextmanager
def physics_client() -> Iterator[int]:
    """Context manager: a fresh DIRECT client, disconnected on exit."""
    client = connect()
    try:
        yield client
    finally:
        p.disconnect(physicsClientId=client)


def _box(
    client: int,
    half_extents: tuple[float, float, float],
    position: tuple[float, float, float],
    rgb: tuple[float, float, float],
    mass: float = 0.0,
    orientation: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0),
) -> int:
    collision = p.createCollisionShape(p.GEOM_BOX, halfExtents=half_extents, physicsClientId=client)
    visual = p.createVisualShape(
        p.GEOM_BOX, halfExtents=half_extents, rgbaColor=(*rgb, 1.0), physicsClientId=client
    )
    return p.createMultiBody(
        baseMass=mass,
        baseCollisionShapeIndex=collision,
        baseVisualShapeIndex=visual,
        basePosition=position,
        baseOrientation=orientation,
        physicsClientId=client,
    )


def build_table(client: int, table: TableSpec = TABLE) -> int:
    """Create the static table (top face at z = 0, four legs); returns its body id."""
    slab_half = (table.size_x / 2, table.size_y / 2, table.thickness / 2)
    leg_half = (table.leg_width / 2, table.leg_width / 2, (table.height - table.thickness) / 2)
    slab_col = p.createCollisionShape(p.GEOM_BOX, halfExtents=slab_half, physicsClientId=client)
    slab_vis = p.createVisualShape(
        p.GEOM_BOX, halfExtents=slab_half, rgbaColor=(*table.rgb, 1.0), physicsClientId=client
    )
    leg_col = p.createCollisionShape(p.GEOM_BOX, halfExtents=leg_half, physicsClientId=client)
    leg_vis = p.createVisualShape(
        p.GEOM_BOX, halfExtents=leg_half, rgbaColor=(*table.rgb, 1.0), physicsClientId=client
    )
    # Legs are links of the slab's body, placed relative to the slab's centre (z = -thickness/2).
    legs = table.leg_positions() - np.array([0.0, 0.0, -table.thickness / 2])
    body = p.createMultiBody(
        baseMass=0.0,
        baseCollisionShapeIndex=slab_col,
        baseVisualShapeIndex=slab_vis,
        basePosition=(0.0, 0.0, -table.thickness / 2),
        linkMasses=[0.0] * 4,
        linkCollisionShapeIndices=[leg_col] * 4,
        linkVisualShapeIndices=[leg_vis] * 4,
        linkPositions=legs.tolist(),
        linkOrientations=[(0.0, 0.0, 0.0, 1.0)] * 4,
        linkInertialFramePositions=[(0.0, 0.0, 0.0)] * 4,
        linkInertialFrameOrientations=[(0.0, 0.0, 0.0, 1.0)] * 4,
        linkParentIndices=[0] * 4,
        linkJointTypes=[p.JOINT_FIXED] * 4,
        linkJointAxis=[(0.0, 0.0, 1.0)] * 4,
        physicsClientId=client,
    )
    p.changeDynamics(body, -1, lateralFriction=TABLE_LATERAL_FRICTION, physicsClientId=client)
    return body


def build_floor(client: int, table: TableSpec = TABLE) -> int:
    """Create a static 10 m x 10 m floor at the table's floor height; returns its body id."""
    return _box(client, (5.0, 5.0, 0.01), (0.0, 0.0, table.floor_z - 0.01), table.floor_rgb)


def _block_seed(seed: int, block_id: str) -> int:
    digest = hashlib.sha256(f"{seed}:{block_id}".encode()).digest()
    return int.from_bytes(digest[:8], "little")


def block_rgb(block: Block, seed: int = 0) -> tuple[float, float, float]:
    """The rendered colour of ``block``: seeded variation of a named colour; ``rgb`` exactly."""
    if block.rgb is not None:
        return block.rgb
    rng = np.random.default_rng(_block_seed(seed, block.id))
    base = (
        WOOD_TONES[rng.integers(len(WOOD_TONES))]
        if block.color == "wood"
        else np.array(block.nominal_rgb)
    )
    varied = np.clip(base + rng.normal(0.0, PAINT_VARIATION, 3), 0.0, 1.0)
    return (float(varied[0]), float(varied[1]), float(varied[2]))


def block_mass(block: Block) -> float:
    """Mass of a wooden block, kg."""
    sx, sy, sz = block.size
    return WOOD_DENSITY * sx * sy * sz


def add_block(client: int, block: Block, seed: int = 0, base_z: float = 0.0) -> int:
    """Create one block resting on the table top (z = 0), or at ``base_z`` above it (stacked on
    another block); returns its body id."""
    half = (block.size[0] / 2, block.size[1] / 2, block.size[2] / 2)
    orientation = p.getQuaternionFromEuler((0.0, 0.0, math.radians(block.yaw)))
    position = (block.position[0], block.position[1], base_z + half[2])
    body = _box(client, half, position, block_rgb(block, seed), block_mass(block), orientation)
    p.changeDynamics(
        body,
        -1,
        lateralFriction=BLOCK_LATERAL_FRICTION,
        spinningFriction=BLOCK_SPINNING_FRICTION,
        frictionAnchor=1,
        physicsClientId=client,
    )
    return body


def build_scene(
    client: int, scene: Scene, seed: int = 0, table: TableSpec = TABLE
) -> dict[str, int]:
    """Create the floor, the table and the scene's blocks; returns block id -> body id."""
    build_floor(client, table)
    build_table(client, table)
    return {
        block.id: add_block(client, block, seed, scene.base_height(block.id))
        for block in scene.blocks
    }


def block_pose(client: int, body: int) -> Pose:
    """The current pose of a body's base in the world frame."""
    (x, y, z), (qx, qy, qz, qw) = p.getBasePositionAndOrientation(body, physicsClientId=client)
    return Pose((x, y, z), (qx, qy, qz, qw))
