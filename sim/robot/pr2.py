"""The PR2: converted once from the model in ``robotic`` (rai) into a URDF, loaded into pybullet.

rai's own ``writeURDF`` output is not loadable, so :func:`export_urdf` writes links, joints,
limits and meshes itself from the rai frame tree: one URDF link per rai frame (names kept, so a
pybullet joint is named like the rai joint frame), meshes from the ``.h5`` files as OBJ (visual,
textured) and STL (collision). The planar base joint is dropped (the URDF root is
``base_footprint``, on the floor); the stray prismatic ``*_gripper_joint`` and the passive
``*_parallel_root_joint`` become fixed; the finger pads collide as boxes. The result is cached
under ``<data_dir>/cache/pr2/<key>/`` (see :func:`urdf_path`).

World frame = table frame (origin at the centre of the table top, +x right as seen from the
robot's head camera, +y away from the robot, floor at z = -0.74). The robot stands on the -y
side, facing +y.
"""

from __future__ import annotations

import contextlib
import math
import os
import shutil
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

#: Bump when the converter's output changes, so old caches are not reused.
CONVERTER_VERSION = 3
URDF_NAME = "pr2.urdf"
FLOOR_Z = -0.74
#: Base pose on the floor: x, y of base_footprint and yaw (pi/2 = facing +y). Its front edge
#: (0.34 m ahead of the centre) reaches 0.24 m under the table edge at y = -0.40; the torso
#: column stays just behind it.
BASE_XY = (0.0, -0.50)
BASE_YAW = math.pi / 2
#: Torso lift [m] while grasping (range 0..0.31): the shoulders 0.2 m above the table top.
TORSO_LIFT = 0.25
#: Gripper tool point: the pads' centre, this far along the palm (wrist roll link) x axis.
TOOL_OFFSET = 0.18
#: Finger angle [rad] with the gripper open (pad gap about 8.4 cm) and its upper limit.
FINGER_OPEN = 0.5
FINGER_MAX = 0.548
#: Head tilt [rad, down] while the robot looks at the table.
HEAD_TILT = 0.9

SIDES = ("right", "left")
_PREFIX = {"right": "r", "left": "l"}
ARM_JOINT_STEMS = (
    "shoulder_pan_joint",
    "shoulder_lift_joint",
    "upper_arm_roll_joint",
    "elbow_flex_joint",
    "forearm_roll_joint",
    "wrist_flex_joint",
    "wrist_roll_joint",
)
#: Ready pose of the right arm (the left arm mirrors the pan and roll joints): the gripper beside
#: the table (0.6 m right of its centre, 0.12 m above the top), pointing down, out of the camera's
#: view and clear of the table.
READY_RIGHT = (-1.793, -0.24, -1.811, -2.054, -1.462, -1.25, -1.357)
_MIRROR = np.array([-1.0, 1.0, -1.0, 1.0, -1.0, 1.0, -1.0])


def arm_joints(side: str) -> list[str]:
    """The seven arm joint names of ``side`` ("right" or "left"), shoulder to wrist."""
    return [f"{_PREFIX[side]}_{stem}" for stem in ARM_JOINT_STEMS]


def finger_joints(side: str) -> tuple[str, str]:
    """The two finger joints of a gripper; their angles are opposite (l = +theta, r = -theta)."""
    p = _PREFIX[side]
    return f"{p}_gripper_l_finger_joint", f"{p}_gripper_r_finger_joint"


def tip_joints(side: str) -> tuple[str, str]:
    """The two finger-tip joints of a gripper (l tip -theta, r tip +theta: pads stay parallel)."""
    p = _PREFIX[side]
    return f"{p}_gripper_l_finger_tip_joint", f"{p}_gripper_r_finger_tip_joint"


def palm_link(side: str) -> str:
    """The link whose frame is the palm: x = approach, y = closing axis, tool point at x = 0.18."""
    return f"{_PREFIX[side]}_wrist_roll_joint"


def rai_gripper_frame(side: str) -> str:
    """The rai frame at the tool point (z axis pointing back to the wrist, x the closing axis)."""
    return "pr2R" if side == "right" else "pr2L"


def ready_pose(side: str) -> np.ndarray:
    """The arm configuration of ``side`` at the start of every episode."""
    q = np.array(READY_RIGHT)
    return q if side == "right" else q * _MIRROR


# --------------------------------------------------------------------------------------- conversion


def robotic_version() -> str:
    """The installed ``robotic`` package version (keys the cache)."""
    return metadata.version("robotic")


def cache_key() -> str:
    """Folder name of the converted model: robotic version and converter version."""
    return f"robotic-{robotic_version()}-conv{CONVERTER_VERSION}"


def default_cache_root() -> Path:
    """``<data_dir>/cache/pr2`` (DEIXIS_DATA_DIR, default ./data)."""
    from backend.settings import get_settings

    return Path(get_settings().data_dir) / "cache" / "pr2"


def urdf_path(cache_root: Path | None = None) -> Path:
    """The converted URDF, converting the rai model first if it is not cached yet."""
    root = Path(cache_root) if cache_root is not None else default_cache_root()
    target = root / cache_key()
    urdf = target / URDF_NAME
    if urdf.is_file():
        return urdf
    root.mkdir(parents=True, exist_ok=True)
    # Build in a private folder, then rename into place: rename is atomic, so a concurrent
    # process either sees no model or a complete one; the loser of the race discards its copy.
    work = Path(tempfile.mkdtemp(prefix=".build-", dir=root))
    try:
        export_urdf(work)
        try:
            os.rename(work, target)
        except OSError:
            if not urdf.is_file():
                raise
    finally:
        if work.exists():
            shutil.rmtree(work, ignore_errors=True)
    return urdf


def _rai_model() -> Any:
    """The rai PR2 (``pr2/pr2.g``) with every joint at zero, so joint frames have identity pose."""
    import robotic as ry

    config = ry.Config()
    config.addFile(ry.raiPath("pr2/pr2.g"))
    config.setJointState(np.zeros(config.getJointDimension()))
    return config


def _velocity_effort_limits() -> dict[str, tuple[float, float]]:
    """Velocity and effort per joint from ``pr2_clean.g`` (``limits: [lo, hi, vel, -1, eff]``)."""
    import robotic as ry

    clean = ry.Config()
    clean.addFile(ry.raiPath("pr2/pr2_clean.g"))
    out = {}
    for frame in clean.getJoints():
        lim = frame.getAttributes().get("limits", [])
        if len(lim) == 5:
            out[frame.name] = (float(lim[2]), float(lim[4]))
        elif len(lim) == 6:
            out[frame.name] = (float(lim[3]), float(lim[5]))
    return out


def _fmt(values: Any) -> str:
    return " ".join(f"{float(v):.9g}" for v in values)


def _origin_xml(pose: np.ndarray) -> str:
    """URDF origin of a rai pose [x y z qw qx qy qz] (rpy = extrinsic x-y-z)."""
    import warnings

    from scipy.spatial.transform import Rotation

    qw, qx, qy, qz = pose[3:]
    with warnings.catch_warnings():  # gimbal lock still yields an rpy of the same rotation
        warnings.simplefilter("ignore", UserWarning)
        rpy = Rotation.from_quat([qx, qy, qz, qw]).as_euler("xyz")
    return f'<origin xyz="{_fmt(pose[:3])}" rpy="{_fmt(rpy)}"/>'


class _MeshWriter:
    """Writes each rai ``.h5`` mesh once as a textured OBJ (visual) and an STL (collision)."""

    def __init__(self, out_dir: Path, model_dir: Path) -> None:
        self.mesh_dir = out_dir / "meshes"
        self.mesh_dir.mkdir(parents=True, exist_ok=True)
        self.model_dir = model_dir
        self.written: set[str] = set()

    def write(self, h5_file: str) -> str:
        """Export one mesh; returns its file stem inside ``meshes/``."""
        import h5py
        import trimesh

        stem = Path(h5_file).stem
        if stem in self.written:
            return stem
        with h5py.File(h5_file, "r") as h5:
            vertices = h5["mesh/vertices"][()].astype(np.float64)
            faces = h5["mesh/faces"][()].astype(np.int64)
            mesh = trimesh.Trimesh(vertices, faces, process=False)
            self._add_visual(mesh, h5)
        trimesh.Trimesh(vertices, faces, process=False).export(self.mesh_dir / f"{stem}.stl")
        if stem in SPLIT_COLLISION:
            self._write_split_hulls(vertices, stem, SPLIT_COLLISION[stem])
        self._write_obj(mesh, stem)
        self.written.add(stem)
        return stem

    def _write_split_hulls(self, vertices: np.ndarray, stem: str, z_split: float) -> None:
        """Two convex hulls, below and above ``z_split`` (pybullet collides a mesh's hull)."""
        import trimesh

        for part, keep in (
            ("lower", vertices[:, 2] < z_split),
            ("upper", vertices[:, 2] >= z_split),
        ):
            hull = trimesh.convex.convex_hull(vertices[keep])
            hull.export(self.mesh_dir / f"{stem}_{part}.stl")

    def _add_visual(self, mesh: Any, h5: Any) -> None:
        import trimesh
        from PIL import Image

        if "mesh/textureFile" in h5 and "mesh/textureCoords" in h5:
            texture = bytes(h5["mesh/textureFile"][()]).decode().strip("\x00 ").strip()
            image = Image.open(self.model_dir / "meshes" / texture)
            uv = h5["mesh/textureCoords"][()]
            mesh.visual = trimesh.visual.TextureVisuals(uv=uv, image=image)
        elif "mesh/colors" in h5:
            colors = h5["mesh/colors"][()]
            alpha = np.full((len(colors), 1), 255, np.uint8)
            rgba = np.hstack([colors, alpha])
            mesh.visual = trimesh.visual.ColorVisuals(mesh, vertex_colors=rgba)

    def _write_obj(self, mesh: Any, stem: str) -> None:
        import trimesh

        text, files = trimesh.exchange.obj.export_obj(
            mesh, include_texture=True, return_texture=True, mtl_name=f"{stem}.mtl"
        )
        (self.mesh_dir / f"{stem}.obj").write_text(text)
        # trimesh names every texture material_0.png: make the names unique per mesh.
        renamed = {n: f"{stem}_tex{Path(n).suffix}" for n in files if not n.endswith(".mtl")}
        for name, data in files.items():
            if name.endswith(".mtl"):
                mtl = data.decode()
                for old, new in renamed.items():
                    mtl = mtl.replace(old, new)
                data = mtl.encode()
            (self.mesh_dir / renamed.get(name, name)).write_bytes(data)


#: Meshes whose convex hull is far larger than the part: collide as two hulls split at this
#: height of the mesh frame. The shoulder's counterbalance column (radius 0.13 m) hangs below the
#: table top; one hull would join it to the lift housing and sweep it through the table edge.
SPLIT_COLLISION = {"shoulder_pan": -0.15}

#: Finger-pad collision box in the finger-tip frame (the pad face of l_finger_tip.stl).
_PAD_BOX = (
    '<collision><origin xyz="0.0133 -0.0105 0" rpy="0 0 0"/>'
    '<geometry><box size="0.034 0.010 0.021"/></geometry></collision>'
)


def _geometry_xml(frame: Any, meshes: _MeshWriter) -> tuple[str, str]:
    """(visual, collision) XML of a rai frame's shape; rai's planning proxies are left out."""
    import robotic as ry

    attrs = frame.getAttributes()
    if "shape" not in attrs or "contact" in attrs or "logical" in attrs:
        return "", ""  # no shape, a coll_* planning proxy, or a logical marker (pr2R / pr2L)
    shape, size = frame.getShapeType(), frame.getSize()
    if shape == ry.ST.mesh:
        stem = meshes.write(str(attrs["mesh"]).strip("<>"))
        visual = f'<visual><geometry><mesh filename="meshes/{stem}.obj"/></geometry></visual>'
        if stem == "l_finger_tip":
            return visual, _PAD_BOX
        if stem in SPLIT_COLLISION:
            parts = [
                f'<geometry><mesh filename="meshes/{stem}_{k}.stl"/></geometry>'
                for k in ("lower", "upper")
            ]
            return visual, "".join(f"<collision>{g}</collision>" for g in parts)
        mesh_xml = f'<geometry><mesh filename="meshes/{stem}.stl"/></geometry>'
        return visual, f"<collision>{mesh_xml}</collision>"
    if shape in (ry.ST.box, ry.ST.ssBox):
        geometry = f'<geometry><box size="{_fmt(size[:3])}"/></geometry>'
    elif shape == ry.ST.cylinder:
        geometry = f'<geometry><cylinder length="{size[0]:.9g}" radius="{size[1]:.9g}"/></geometry>'
    elif shape == ry.ST.sphere:
        geometry = f'<geometry><sphere radius="{size[-1]:.9g}"/></geometry>'
    else:  # markers and cameras have no geometry
        return "", ""
    color = [*list(attrs.get("color", [0.8, 0.8, 0.8])), 1.0, 1.0, 1.0][:4]
    material = f'<material name="mat_{frame.name}"><color rgba="{_fmt(color)}"/></material>'
    visual = f"<visual>{geometry}{material}</visual>"
    collides = max(size[:3]) > 0.015  # tiny boxes do not collide
    return visual, (f"<collision>{geometry}</collision>" if collides else "")


def _inertial_xml(frame: Any) -> str:
    mass, com, inertia = frame.getInertia()
    if mass <= 0:
        return (
            '<inertial><mass value="0.001"/>'
            '<inertia ixx="1e-6" ixy="0" ixz="0" iyy="1e-6" iyz="0" izz="1e-6"/></inertial>'
        )
    i = np.asarray(inertia)
    return (
        f'<inertial><origin xyz="{_fmt(com)}" rpy="0 0 0"/><mass value="{mass:.9g}"/>'
        f'<inertia ixx="{i[0, 0]:.9g}" ixy="{i[0, 1]:.9g}" ixz="{i[0, 2]:.9g}" '
        f'iyy="{i[1, 1]:.9g}" iyz="{i[1, 2]:.9g}" izz="{i[2, 2]:.9g}"/></inertial>'
    )


def _is_made_fixed(name: str) -> bool:
    """The stray prismatic gripper joint and the passive parallel-linkage roots become fixed."""
    return name in ("r_gripper_joint", "l_gripper_joint") or name.endswith("_parallel_root_joint")


def _joint_xml(frame: Any, parent: str, child: str, pose: np.ndarray, limits: dict) -> str:
    """URDF joint for a rai joint frame (revolute, continuous or prismatic) or a fixed joint."""
    import robotic as ry

    axes = {
        ry.JT.hingeX: "1 0 0", ry.JT.hingeY: "0 1 0", ry.JT.hingeZ: "0 0 1",
        ry.JT.transX: "1 0 0", ry.JT.transY: "0 1 0", ry.JT.transZ: "0 0 1",
    }  # fmt: skip
    kind = frame.getJointType()
    head = f'<parent link="{parent}"/><child link="{child}"/>{_origin_xml(pose)}'
    if kind not in axes or _is_made_fixed(frame.name):
        return f'<joint name="{child}_fixed" type="fixed">{head}</joint>'
    attrs = frame.getAttributes()
    lim = list(attrs.get("limits", []))
    scale = float(attrs.get("joint_scale", 1.0))
    if len(lim) >= 2 and scale != 1.0:
        # rai limits bound the leader's q; a mirrored joint's own angle is scale * q (sign-flipped)
        lim[:2] = sorted([scale * lim[0], scale * lim[1]])
    revolute = kind in (ry.JT.hingeX, ry.JT.hingeY, ry.JT.hingeZ)
    bounded = len(lim) >= 2 and lim[0] < lim[1]
    jtype = ("revolute" if bounded else "continuous") if revolute else "prismatic"
    velocity, effort = limits.get(frame.name, (1.0, 100.0))
    if jtype == "continuous":
        limit = f'<limit effort="{effort:.9g}" velocity="{velocity:.9g}"/>'
    else:
        limit = (
            f'<limit lower="{lim[0]:.9g}" upper="{lim[1]:.9g}" '
            f'effort="{effort:.9g}" velocity="{velocity:.9g}"/>'
        )
    axis = f'<axis xyz="{axes[kind]}"/>'
    return f'<joint name="{frame.name}" type="{jtype}">{head}{axis}{limit}</joint>'


def export_urdf(out_dir: Path) -> Path:
    """Convert rai's PR2 into ``out_dir/pr2.urdf`` and ``out_dir/meshes/``; returns the URDF."""
    import robotic as ry

    out_dir = Path(out_dir)
    config = _rai_model()
    limits = _velocity_effort_limits()
    meshes = _MeshWriter(out_dir, Path(ry.raiPath("pr2")))
    skip = {"world", "worldTranslationRotation"}
    names = _unique_names(config)
    root = config.getFrame("base_footprint")
    lines = ['<?xml version="1.0"?>', '<robot name="pr2">']
    for frame in config.getFrames():
        if frame.name in skip:
            continue
        visual, collision = _geometry_xml(frame, meshes)
        inertial = _inertial_xml(frame)
        lines.append(f'<link name="{names[frame.ID]}">{inertial}{visual}{collision}</link>')
        parent = frame.getParent()
        if frame.ID == root.ID or parent is None:
            continue
        pose = frame.getRelativePose()
        if parent.name in skip:  # hung from the dropped base joint: re-attach to the root
            parent, pose = root, frame.getPose(root)
        lines.append(_joint_xml(frame, names[parent.ID], names[frame.ID], pose, limits))
    lines.append("</robot>")
    urdf = out_dir / URDF_NAME
    urdf.write_text("\n".join(lines) + "\n")
    return urdf


def _unique_names(config: Any) -> dict[int, str]:
    """Frame id -> URDF link name; rai allows duplicate frame names (a 2nd ``base_footprint``)."""
    seen: dict[str, int] = {}
    out = {}
    for frame in config.getFrames():
        k = seen.get(frame.name, 0)
        seen[frame.name] = k + 1
        out[frame.ID] = frame.name if k == 0 else f"{frame.name}_{k}"
    return out


# ------------------------------------------------------------------------------------ pybullet


@contextlib.contextmanager
def quiet_stdout() -> Iterator[None]:
    """Silence C-level stdout (pybullet's URDF merge log) while loading."""
    import sys

    sys.stdout.flush()
    saved = os.dup(1)
    try:
        with open(os.devnull, "wb") as null:
            os.dup2(null.fileno(), 1)
            yield
    finally:
        os.dup2(saved, 1)
        os.close(saved)


@dataclass
class Pr2:
    """A PR2 loaded into one pybullet client: body id and joint / link indices by name."""

    client: int
    body: int
    joints: dict[str, int]

    def joint_index(self, name: str) -> int:
        """pybullet joint index of a joint (its child link has the same index)."""
        return self.joints[name]

    def indices(self, names: list[str] | tuple[str, ...]) -> list[int]:
        """pybullet joint indices of several joints."""
        return [self.joints[n] for n in names]

    def joint_positions(self, names: list[str] | tuple[str, ...]) -> np.ndarray:
        """Current joint angles of ``names``."""
        import pybullet as p

        states = p.getJointStates(self.body, self.indices(names), physicsClientId=self.client)
        return np.array([s[0] for s in states])

    def reset_joints(self, values: dict[str, float]) -> None:
        """Teleport joints to ``values`` (setup only; never during a grasp)."""
        import pybullet as p

        for name, value in values.items():
            index = self.joints[name]
            p.resetJointState(self.body, index, float(value), physicsClientId=self.client)

    def link_pose(self, link: str) -> tuple[np.ndarray, np.ndarray]:
        """World position and 3x3 rotation of a link frame."""
        import pybullet as p

        state = p.getLinkState(
            self.body, self.joints[link], computeForwardKinematics=True, physicsClientId=self.client
        )
        rot = np.array(p.getMatrixFromQuaternion(state[5])).reshape(3, 3)
        return np.array(state[4]), rot

    def head_camera(self, **overrides: Any) -> Any:
        """The head's RGB-D camera (at rai's ``endeffKinect`` frame) looking along +y at the table.

        The view is kept aligned with the table (image x = world x), aiming at the table top
        straight ahead of the camera; ``overrides`` are passed to :class:`sim.camera.CameraSpec`.
        """
        from sim.camera import CameraSpec

        position, rotation = self.link_pose("head_tilt_joint")
        eye = position + rotation @ _kinect_offset()
        spec: dict[str, Any] = {"eye": tuple(map(float, eye)), "target": (float(eye[0]), 0.0, 0.0)}
        spec.update(overrides)
        return CameraSpec(**spec)

    def tool_pose(self, side: str) -> tuple[np.ndarray, np.ndarray]:
        """World position of the gripper tool point (pads' centre) and the palm rotation."""
        pos, rot = self.link_pose(palm_link(side))
        return pos + TOOL_OFFSET * rot[:, 0], rot


_KINECT: list[np.ndarray] = []


def _kinect_offset() -> np.ndarray:
    """Position of rai's ``endeffKinect`` frame in the head tilt link frame (computed once)."""
    if not _KINECT:
        config = rai_config()
        pose = config.getFrame("endeffKinect").getPose(config.getFrame("head_tilt_joint"))
        _KINECT.append(np.asarray(pose[:3], dtype=np.float64))
    return _KINECT[0]


def base_position() -> tuple[float, float, float]:
    """World position of base_footprint (wheels 4 mm above the floor)."""
    return (BASE_XY[0], BASE_XY[1], FLOOR_Z + 0.004)


def initial_configuration() -> dict[str, float]:
    """Joint values at the start of every episode: torso up, arms ready, grippers open."""
    values = {"torso_lift_joint": TORSO_LIFT, "head_tilt_joint": HEAD_TILT, "head_pan_joint": 0.0}
    for side in SIDES:
        values.update(zip(arm_joints(side), ready_pose(side), strict=True))
        left, right = finger_joints(side)
        tip_l, tip_r = tip_joints(side)
        opening = FINGER_OPEN
        values.update({left: opening, right: -opening, tip_l: -opening, tip_r: opening})
    return values


def load_pr2(client: int, cache_root: Path | None = None) -> Pr2:
    """Load the PR2 (fixed base) at its place beside the table, in its initial pose."""
    import pybullet as p

    urdf = urdf_path(cache_root)
    with quiet_stdout():
        body = p.loadURDF(
            str(urdf),
            base_position(),
            p.getQuaternionFromEuler([0.0, 0.0, BASE_YAW]),
            useFixedBase=True,
            flags=p.URDF_USE_INERTIA_FROM_FILE | p.URDF_MERGE_FIXED_LINKS,
            physicsClientId=client,
        )
    joints = {}
    for j in range(p.getNumJoints(body, physicsClientId=client)):
        info = p.getJointInfo(body, j, physicsClientId=client)
        joints[info[1].decode()] = j
        joints.setdefault(info[12].decode(), j)
    robot = Pr2(client, body, joints)
    robot.reset_joints(initial_configuration())
    return robot


# ---------------------------------------------------------------------------------------------- rai


def rai_config(configuration: dict[str, float] | None = None) -> Any:
    """The rai PR2 placed like the pybullet one, in ``configuration`` (default: the initial one).

    rai puts ``base_footprint`` 5 cm above its root frame and drives it by the planar base joint, so
    the root is lowered and the base joint set to (x, y, yaw).
    """
    import robotic as ry

    config = ry.Config()
    config.addConfigurationCopy(_rai_template())
    config.setJointState([BASE_XY[0], BASE_XY[1], BASE_YAW], ["worldTranslationRotation"])
    values = initial_configuration() if configuration is None else configuration
    leaders = {n: v for n, v in values.items() if not _is_rai_follower(n)}
    config.setJointState(list(leaders.values()), list(leaders))
    return config


_RAI_TEMPLATE: list[Any] = []


def _rai_template() -> Any:
    """rai's PR2 with its root lowered to the floor, parsed once (copying is cheap, parsing not)."""
    if not _RAI_TEMPLATE:
        import robotic as ry

        config = ry.Config()
        config.addFile(ry.raiPath("pr2/pr2.g"))
        config.getFrame("world").setPosition([0.0, 0.0, base_position()[2] - 0.05])
        _RAI_TEMPLATE.append(config)
    return _RAI_TEMPLATE[0]


def _is_rai_follower(name: str) -> bool:
    """Gripper joints that rai drives from ``*_gripper_l_finger_joint`` (mimic) or holds rigid."""
    return "_gripper_" in name and not name.endswith("_gripper_l_finger_joint")


def rai_joint_values(config: Any) -> dict[str, float]:
    """Every rai joint's own angle (mimic joints included), read from its frame's relative pose."""
    import robotic as ry

    hinge = {ry.JT.hingeX: 1, ry.JT.hingeY: 2, ry.JT.hingeZ: 3}
    trans = {ry.JT.transX: 0, ry.JT.transY: 1, ry.JT.transZ: 2}
    out = {}
    for frame in config.getJoints():
        kind, pose = frame.getJointType(), frame.getRelativePose()
        if kind in hinge:
            out[frame.name] = float(2 * np.arctan2(pose[3 + hinge[kind]], pose[3]))
        elif kind in trans:
            out[frame.name] = float(pose[trans[kind]])
    return out
