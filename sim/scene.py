"""The scene format: a JSON contract for block worlds (see README, "Scene format").

A scene is ``{"name": str?, "category": int?, "blocks": [block, ...]}`` and a block is
``{"id": str, "color": str | "rgb": [r, g, b], "size": [sx, sy, sz], "position": [x, y],
"yaw": deg}``
in the table frame: origin at the centre of the table top, +x to the right as seen from the
robot's head camera, +y away from the robot, +z up, metres. ``size`` is the block's extent along
x, y, z before the yaw; blocks rest on the table.
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

#: Named block colours (painted wooden blocks) and their nominal RGB in 0..1.
COLORS: dict[str, tuple[float, float, float]] = {
    "red": (0.80, 0.12, 0.10),
    "green": (0.15, 0.60, 0.20),
    "blue": (0.12, 0.28, 0.75),
    "yellow": (0.95, 0.82, 0.12),
    "white": (0.93, 0.93, 0.90),
    "wood": (0.78, 0.60, 0.40),
}


@dataclass(frozen=True)
class Workspace:
    """The region of the table top where blocks may stand (table frame, metres)."""

    half_x: float = 0.35
    half_y: float = 0.25
    min_size: float = 0.01
    max_size: float = 0.30


WORKSPACE = Workspace()
_ID = re.compile(r"^[A-Za-z0-9_-]{1,32}$")
MAX_BLOCKS = 64


class SceneError(ValueError):
    """A scene is invalid; the message names the block and the problem."""


@dataclass(frozen=True)
class Block:
    """One box-shaped block resting on the table."""

    id: str
    size: tuple[float, float, float]
    position: tuple[float, float]
    yaw: float = 0.0
    color: str | None = None
    rgb: tuple[float, float, float] | None = None
    on: str | None = None  # id of the block it stands on (None: on the table)

    @property
    def nominal_rgb(self) -> tuple[float, float, float]:
        """The block's colour in 0..1 before rendering variation."""
        if self.rgb is not None:
            return self.rgb
        return COLORS[self.color or "wood"]

    def footprint(self) -> np.ndarray:
        """Corners of the block's footprint on the table, shape (4, 2)."""
        hx, hy = self.size[0] / 2, self.size[1] / 2
        corners = np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]])
        c, s = math.cos(math.radians(self.yaw)), math.sin(math.radians(self.yaw))
        return corners @ np.array([[c, s], [-s, c]]) + np.asarray(self.position)

    def to_dict(self) -> dict[str, Any]:
        """The block in the scene format."""
        out: dict[str, Any] = {"id": self.id}
        if self.rgb is not None:
            out["rgb"] = list(self.rgb)
        else:
            out["color"] = self.color
        out.update(size=list(self.size), position=list(self.position), yaw=self.yaw)
        if self.on is not None:
            out["on"] = self.on
        return out


@dataclass(frozen=True)
class Scene:
    """A validated block world."""

    blocks: tuple[Block, ...]
    name: str | None = None
    category: int | None = None

    def block(self, block_id: str) -> Block:
        """The block with id ``block_id``."""
        for b in self.blocks:
            if b.id == block_id:
                return b
        raise KeyError(block_id)

    def base_height(self, block_id: str) -> float:
        """Height of the block's bottom face above the table top (0 unless it is stacked), m."""
        block = self.block(block_id)
        if block.on is None:
            return 0.0
        support = self.block(block.on)
        return self.base_height(support.id) + support.size[2]

    @property
    def block_ids(self) -> tuple[str, ...]:
        """Block ids in scene order."""
        return tuple(b.id for b in self.blocks)

    def to_dict(self) -> dict[str, Any]:
        """The scene in the JSON format."""
        out: dict[str, Any] = {}
        if self.name is not None:
            out["name"] = self.name
        if self.category is not None:
            out["category"] = self.category
        out["blocks"] = [b.to_dict() for b in self.blocks]
        return out


def _number(value: Any, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise SceneError(f"{where} must be a number, got {type(value).__name__} {value!r}")
    if not math.isfinite(value):
        raise SceneError(f"{where} must be finite, got {value!r}")
    return float(value)


def _vector(value: Any, length: int, where: str) -> tuple[float, ...]:
    if not isinstance(value, list | tuple) or len(value) != length:
        raise SceneError(f"{where} must be a list of {length} numbers, got {value!r}")
    return tuple(_number(v, f"{where}[{i}]") for i, v in enumerate(value))


def _parse_block(raw: Any, index: int, ws: Workspace) -> Block:
    if not isinstance(raw, dict):
        raise SceneError(f"block #{index} must be an object, got {type(raw).__name__}")
    block_id = raw.get("id")
    if not isinstance(block_id, str) or not _ID.match(block_id):
        raise SceneError(
            f"block #{index}: 'id' must be a string of 1-32 letters, digits, '_' or '-', "
            f"got {block_id!r}"
        )
    name = f"block {block_id!r}"
    known = {"id", "color", "rgb", "size", "position", "yaw", "on"}
    unknown = sorted(set(raw) - known)
    if unknown:
        raise SceneError(
            f"{name}: unknown field(s) {', '.join(unknown)}; allowed: {', '.join(sorted(known))}"
        )
    for key in ("size", "position"):
        if key not in raw:
            raise SceneError(f"{name}: missing field {key!r}")
    color, rgb = _parse_color(raw, name)
    size = _vector(raw["size"], 3, f"{name}: 'size'")
    for axis, extent in zip("xyz", size, strict=True):
        if not ws.min_size <= extent <= ws.max_size:
            raise SceneError(
                f"{name}: size along {axis} is {extent} m; "
                f"it must be in [{ws.min_size}, {ws.max_size}] m"
            )
    position = _vector(raw["position"], 2, f"{name}: 'position'")
    yaw = _number(raw.get("yaw", 0.0), f"{name}: 'yaw'")
    on = raw.get("on")
    if on is not None and (not isinstance(on, str) or not _ID.match(on)):
        raise SceneError(f"{name}: 'on' must be the id of the block it stands on, got {on!r}")
    block = Block(block_id, size, position, yaw, color, rgb, on)  # type: ignore[arg-type]
    corners = block.footprint()
    if np.any(np.abs(corners[:, 0]) > ws.half_x + 1e-9) or np.any(
        np.abs(corners[:, 1]) > ws.half_y + 1e-9
    ):
        raise SceneError(
            f"{name}: lies outside the workspace |x| <= {ws.half_x} m, |y| <= {ws.half_y} m "
            f"(its footprint spans x {corners[:, 0].min():.3f}..{corners[:, 0].max():.3f}, "
            f"y {corners[:, 1].min():.3f}..{corners[:, 1].max():.3f})"
        )
    return block


def _parse_color(
    raw: dict[str, Any], name: str
) -> tuple[str | None, tuple[float, float, float] | None]:
    if "color" in raw and "rgb" in raw:
        raise SceneError(f"{name}: give either 'color' or 'rgb', not both")
    if "rgb" in raw:
        rgb = _vector(raw["rgb"], 3, f"{name}: 'rgb'")
        if any(not 0.0 <= c <= 1.0 for c in rgb):
            raise SceneError(f"{name}: 'rgb' components must be in 0..1, got {list(rgb)}")
        return None, rgb  # type: ignore[return-value]
    if "color" not in raw:
        raise SceneError(f"{name}: missing field 'color' (one of {', '.join(COLORS)}) or 'rgb'")
    color = raw["color"]
    if color not in COLORS:
        raise SceneError(f"{name}: 'color' must be one of {', '.join(COLORS)}, got {color!r}")
    return color, None


def _overlap(a: np.ndarray, b: np.ndarray) -> bool:
    """Separating-axis test for two convex quadrilaterals (touching does not count)."""
    for poly in (a, b):
        for i in range(4):
            edge = poly[(i + 1) % 4] - poly[i]
            axis = np.array([-edge[1], edge[0]])
            pa, pb = a @ axis, b @ axis
            if pa.max() <= pb.min() + 1e-9 or pb.max() <= pa.min() + 1e-9:
                return False
    return True


def parse_scene(data: Any, workspace: Workspace = WORKSPACE) -> Scene:
    """Validate a decoded JSON scene and return it as a :class:`Scene`."""
    if not isinstance(data, dict):
        raise SceneError(
            f"a scene must be a JSON object with a 'blocks' list, got {type(data).__name__}"
        )
    unknown = sorted(set(data) - {"name", "category", "blocks"})
    if unknown:
        raise SceneError(
            f"scene: unknown field(s) {', '.join(unknown)}; allowed: blocks, category, name"
        )
    name = data.get("name")
    if name is not None and (not isinstance(name, str) or not _ID.match(name)):
        raise SceneError(f"scene: 'name' must be 1-32 letters, digits, '_' or '-', got {name!r}")
    category = data.get("category")
    if category is not None and (isinstance(category, bool) or not isinstance(category, int)):
        raise SceneError(f"scene: 'category' must be an integer, got {category!r}")
    raw_blocks = data.get("blocks")
    if not isinstance(raw_blocks, list) or not raw_blocks:
        raise SceneError("scene: 'blocks' must be a non-empty list of blocks")
    if len(raw_blocks) > MAX_BLOCKS:
        raise SceneError(f"scene: at most {MAX_BLOCKS} blocks, got {len(raw_blocks)}")
    blocks = [_parse_block(raw, i, workspace) for i, raw in enumerate(raw_blocks)]
    _check_unique_and_apart(blocks)
    return Scene(tuple(blocks), name, category)


def _check_supports(blocks: list[Block]) -> None:
    """A stacked block names an earlier block (so stacks have no cycles) and its footprint lies
    inside that block's top face."""
    earlier: dict[str, Block] = {}
    for b in blocks:
        if b.on is not None:
            support = earlier.get(b.on)
            if support is None:
                raise SceneError(
                    f"block {b.id!r}: 'on' names {b.on!r}, which is not a block listed before it; "
                    "list the supporting block first"
                )
            if not _inside(b.footprint(), support):
                raise SceneError(
                    f"block {b.id!r}: its footprint is not inside the top of block {b.on!r}; "
                    "move it or make it smaller"
                )
        earlier[b.id] = b


def _inside(corners: np.ndarray, support: Block) -> bool:
    """Whether every corner lies in ``support``'s footprint (in the support's own frame)."""
    c, s = math.cos(math.radians(support.yaw)), math.sin(math.radians(support.yaw))
    local = (corners - np.asarray(support.position)) @ np.array([[c, -s], [s, c]])
    half = np.array(support.size[:2]) / 2 + 1e-9
    return bool(np.all(np.abs(local) <= half))


def _check_unique_and_apart(blocks: list[Block]) -> None:
    seen: set[str] = set()
    for b in blocks:
        if b.id in seen:
            raise SceneError(f"block {b.id!r}: the id is used twice")
        seen.add(b.id)
    _check_supports(blocks)
    footprints = [b.footprint() for b in blocks]
    for i in range(len(blocks)):
        for j in range(i + 1, len(blocks)):
            # Only blocks standing on the same surface can collide (a stacked block lies
            # inside its support's top, checked above).
            if blocks[i].on != blocks[j].on:
                continue
            if _overlap(footprints[i], footprints[j]):
                raise SceneError(f"block {blocks[j].id!r}: overlaps block {blocks[i].id!r}")


def load_scene(path: str | Path, workspace: Workspace = WORKSPACE) -> Scene:
    """Read and validate a scene JSON file."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise SceneError(f"scene file {path} does not exist") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise SceneError(f"scene file {path} cannot be read: {exc}") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise SceneError(f"scene file {path} is not valid JSON: {exc}") from None
    scene = parse_scene(data, workspace)
    if scene.name is None:
        return Scene(scene.blocks, path.stem if _ID.match(path.stem) else None, scene.category)
    return scene


PAPER_SCENES_DIR = Path(__file__).with_name("scenes") / "paper"


def paper_scene_paths() -> list[Path]:
    """The 22 paper environments, e1_1 ... e5_2, in order."""
    return sorted(PAPER_SCENES_DIR.glob("e*_*.json"))
