"""Live 3D demo view (viser): a simulated PR2 identifies and grasps the described block.

The view shows the table, the blocks and the PR2 as they move in pybullet physics. A physics thread
steps the world while nothing else does; a render thread reads the poses and pushes them to every
browser in one ``server.atomic()`` batch per frame (~30 Hz). A description typed in the GUI is
parsed with the lexicon (unknown words are refused with a message) and handed to a worker thread,
so the view stays responsive while perception, identification and planning run. The identification
distribution is drawn on the blocks (a coloured plate under each block and a label above it), then
the grasp direction, the planned gripper path, and the robot executes.

Run it with ``deixis viewer`` (see ``docs/viewer.md``) or :func:`main`.
"""

from __future__ import annotations

import threading
import time
import traceback
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pybullet as p
import viser

from backend.identification.environment import Environment
from backend.identification.lexicon import DescriptionError, Lexicon, load_lexicon
from backend.identification.model import IdentificationModel
from sim import world
from sim.robot.pipeline import model_words
from sim.scene import Scene, load_scene, paper_scene_paths
from sim.viewer_draw import (
    grasp_arrows,
    probability_colors,
    probability_label,
    xyzw_to_wxyz,
)

FRAME_RATE = 30.0
PHYSICS_DT = 1.0 / 240.0
#: Poses that moved less than this (metres, or quaternion components) are not re-sent.
POSE_EPSILON = 1e-5
PLATE_MARGIN = 0.025
PLATE_HEIGHT = 0.002
#: The scene dropdown's first entry (nothing chosen; the scene came from elsewhere).
CHOOSE_SCENE = "(choose)"
NO_BLOCK_CLICKED = "Click a block to see it here."
#: Colour of the grasp arrows and the planned gripper path (no block or plate has it).
PLAN_RGB = (0, 200, 255)
#: The initial camera: front right of the table, looking across it at the robot.
CAMERA_POSITION = (0.95, 0.85, 0.7)
CAMERA_LOOK_AT = (-0.05, -0.3, 0.05)

#: Where the viewer gets its identification model at each run: a fixed model, or a callable
#: returning the current one (e.g. the model registry's), or None when no model exists yet.
ModelSource = Callable[[], "IdentificationModel | None"]

#: Signature of a block-click hook: block id -> markdown shown in the GUI (issue 6 will plug in
#: generated descriptions here), or None to show nothing.
BlockClickHook = Callable[[str], "str | None"]


@dataclass
class SimWorld:
    """One pybullet client holding the table, the scene's blocks and, when available, the PR2."""

    client: int
    scene: Scene
    bodies: dict[str, int]
    robot: Any = None  # sim.robot.pr2.Pr2
    session: Any = None  # sim.robot.pipeline.DemoSession owning the client, with the robot
    lock: threading.RLock = field(default_factory=threading.RLock)

    @property
    def time_step(self) -> float:
        """The physics time step of this client, seconds."""
        params = p.getPhysicsEngineParameters(physicsClientId=self.client)
        return float(params["fixedTimeStep"])

    def close(self) -> None:
        """Disconnect the pybullet client."""
        with self.lock:
            if self.session is not None:
                self.session.close()
            else:
                p.disconnect(physicsClientId=self.client)


def build_world(scene: Scene, seed: int = 0, with_robot: bool = True) -> SimWorld:
    """A fresh pybullet world for ``scene``; with the robot it is a pipeline ``DemoSession``."""
    if with_robot:
        from sim.robot.pipeline import DemoSession

        session = DemoSession(scene, seed)
        return SimWorld(session.client, scene, session.bodies, session.robot, session)
    client = world.connect()
    p.setTimeStep(PHYSICS_DT, physicsClientId=client)
    return SimWorld(client, scene, world.build_scene(client, scene, seed=seed))


def default_scene() -> Scene:
    """The first paper environment, or a seeded random scene if the paper scenes are missing."""
    paths = paper_scene_paths()
    if paths:
        return load_scene(paths[0])
    return random_scene(seed=0)


def random_scene(seed: int | None = None, n_blocks: int | None = None) -> Scene:
    """A random scene from ``sim.generate`` (3-10 blocks unless ``n_blocks`` is given)."""
    from sim import generate  # the scene generator is optional at import time of the viewer

    seed = int(np.random.default_rng().integers(1_000_000)) if seed is None else seed
    rng = np.random.default_rng(seed)
    count = int(rng.integers(3, 11)) if n_blocks is None else n_blocks
    return generate.random_scene(rng, count, name=f"random_{seed}")


class DemoViewer:
    """The live view: scene nodes mirroring a pybullet world, and the GUI that drives the demo."""

    def __init__(
        self,
        server: viser.ViserServer,
        scene: Scene,
        *,
        model: IdentificationModel | ModelSource | None = None,
        lexicon: Lexicon | None = None,
        with_robot: bool = True,
        shadows: bool = True,
        start_threads: bool = True,
    ) -> None:
        self.server = server
        self.lexicon = lexicon or load_lexicon()
        self.model_source: ModelSource = model if callable(model) else (lambda: model)
        self.with_robot = with_robot
        self.on_block_click: BlockClickHook | None = None
        self._observed: tuple[Scene, Environment | None] | None = None
        self.runs_started = 0
        #: Seconds from the last submit to each stage drawn (probabilities_s, plan_s, execution_s,
        #: done_s) and the pipeline's result (``result``), for the status, the bench and tests.
        self.last_run: dict[str, Any] = {}
        self._submitted = 0.0
        self.block_nodes: dict[str, viser.BoxHandle] = {}
        self._sent_poses: dict[str, np.ndarray] = {}
        self._sent_joints: np.ndarray | None = None
        self._overlay: list[Any] = []
        self._busy = threading.Lock()
        self._frame_lock = threading.Lock()
        self._stop = threading.Event()
        self._physics_on = threading.Event()
        self._worker = ThreadPoolExecutor(max_workers=1, thread_name_prefix="deixis-viewer-worker")
        self._threads: list[threading.Thread] = []
        self.world = build_world(scene, with_robot=with_robot)
        self.urdf = self._add_robot_model()
        self._set_up_camera()
        # Shadows cost a lot in software WebGL (headless browsers, machines without a GPU).
        server.scene.configure_default_lights(cast_shadow=shadows)
        self._add_table()
        self._build_gui()
        self._add_block_nodes()
        self.render_frame()
        self._physics_on.set()
        if start_threads:
            self._start_threads()
        self._worker.submit(self.look)  # the robot looks at the table before anyone types

    # ------------------------------------------------------------------------------ scene nodes

    def _set_up_camera(self) -> None:
        self.server.scene.set_up_direction("+z")
        self.server.initial_camera.position = CAMERA_POSITION
        self.server.initial_camera.look_at = CAMERA_LOOK_AT

    def _add_table(self) -> None:
        """Static nodes: the floor, the table top and its legs (from ``sim.world.TABLE``)."""
        table, scene = world.TABLE, self.server.scene
        scene.add_box(
            "/floor", color=_rgb255(table.floor_rgb), dimensions=(4.0, 4.0, 0.02),
            position=(0.0, 0.0, table.floor_z - 0.01), cast_shadow=False,
        )
        scene.add_box(
            "/table/top", color=_rgb255(table.rgb),
            dimensions=(table.size_x, table.size_y, table.thickness),
            position=(0.0, 0.0, -table.thickness / 2),
        )
        leg_height = table.height - table.thickness
        for i, leg in enumerate(table.leg_positions()):
            scene.add_box(
                f"/table/leg{i}", color=_rgb255(table.rgb),
                dimensions=(table.leg_width, table.leg_width, leg_height), position=tuple(leg),
            )

    def _add_block_nodes(self) -> None:
        """One box node per block, coloured like its pybullet body, clickable."""
        for block in self.world.scene.blocks:
            node = self.server.scene.add_box(
                f"/blocks/{block.id}", color=_rgb255(world.block_rgb(block)),
                dimensions=block.size,
            )
            node.on_click(self._click_handler(block.id))
            self.block_nodes[block.id] = node
        self._sent_poses.clear()

    def _remove_block_nodes(self) -> None:
        for node in self.block_nodes.values():
            node.remove()
        self.block_nodes.clear()

    def _add_robot_model(self) -> Any:
        """The PR2's meshes as a ViserUrdf under ``/robot``, or None if there is no robot."""
        if self.world.robot is None:
            return None
        from sim.robot import pr2
        from sim.viewer_robot import RobotModel

        frame = self.server.scene.add_frame("/robot", show_axes=False)
        base_position, base_orientation = p.getBasePositionAndOrientation(
            self.world.robot.body, physicsClientId=self.world.client
        )
        frame.position = base_position
        frame.wxyz = xyzw_to_wxyz(base_orientation)
        return RobotModel(self.server, pr2.urdf_path(), root="/robot")

    # ------------------------------------------------------------------------------ rendering

    def render_frame(self) -> None:
        """Read every pose from pybullet and push the changed ones in one atomic batch."""
        with self._frame_lock:
            self._render_locked()

    def _render_locked(self) -> None:
        with self.world.lock:
            poses = self._read_block_poses()
            joints = self._read_joint_angles()
        with self.server.atomic():
            for block_id, pose in poses.items():
                node = self.block_nodes.get(block_id)
                if node is None or not _changed(self._sent_poses.get(block_id), pose):
                    continue
                node.position = pose[:3]
                node.wxyz = xyzw_to_wxyz(pose[3:])
                self._sent_poses[block_id] = pose
            if joints is not None and _changed(self._sent_joints, joints):
                self.urdf.update(joints)
                self._sent_joints = joints

    def _read_block_poses(self) -> dict[str, np.ndarray]:
        """Block id -> [x, y, z, qx, qy, qz, qw] from pybullet."""
        out = {}
        for block_id, body in self.world.bodies.items():
            pose = world.block_pose(self.world.client, body)
            out[block_id] = np.array([*pose.position, *pose.orientation])
        return out

    def _read_joint_angles(self) -> np.ndarray | None:
        """The PR2's actuated joint angles in the URDF model's order, or None without a robot."""
        robot = self.world.robot
        if robot is None or self.urdf is None:
            return None
        return np.asarray(robot.joint_positions(list(self.urdf.joint_names)))

    def _start_threads(self) -> None:
        for target, name in ((self._physics_loop, "physics"), (self._render_loop, "render")):
            thread = threading.Thread(target=target, name=f"deixis-viewer-{name}", daemon=True)
            thread.start()
            self._threads.append(thread)

    def _physics_loop(self) -> None:
        """Step pybullet in real time whenever no pipeline run owns the world."""
        period = 1.0 / 60.0
        next_tick = time.perf_counter()
        while not self._stop.is_set():
            if self._physics_on.is_set():
                with self.world.lock:
                    steps = max(1, round(period / self.world.time_step))
                    for _ in range(steps):
                        p.stepSimulation(physicsClientId=self.world.client)
            next_tick = max(next_tick + period, time.perf_counter() - period)
            self._stop.wait(max(0.0, next_tick - time.perf_counter()))

    def _render_loop(self) -> None:
        period = 1.0 / FRAME_RATE
        while not self._stop.wait(period):
            try:
                self.render_frame()
            except Exception:  # a bad frame must not end the live view; the next one may work
                traceback.print_exc()

    # ------------------------------------------------------------------------------ GUI

    def _build_gui(self) -> None:
        gui = self.server.gui
        with gui.add_form("Describe a block") as self.form:
            self.description = gui.add_text(
                "Description", "", hint="lexicon symbols separated by spaces, e.g. 'tall red'"
            )
            self.lexicon_hint = gui.add_markdown(_lexicon_line(self.lexicon))
            self.go_button = gui.add_button("Go", hint="identify the block and grasp it")
            self.error = gui.add_markdown("", visible=False)
            self.status = gui.add_markdown("**Status:** idle")
        self.go_button.on_click(lambda _: self.form.submit())

        @self.form.on_submit
        def _(_: Any) -> None:  # the button or Enter; not every keystroke
            self.submit(self.description.value)

        with gui.add_folder("Identification"):
            self.probabilities = gui.add_markdown(_LEGEND)
        with gui.add_folder("Scene"):
            self._build_scene_gui()
        with gui.add_folder("Lexicon", expand_by_default=False):
            gui.add_markdown(_lexicon_markdown(self.lexicon))  # the words by feature group
        with gui.add_folder("Block"):
            self.block_info = gui.add_markdown(NO_BLOCK_CLICKED)

    def _build_scene_gui(self) -> None:
        gui = self.server.gui
        names = list(named_scene_paths())
        self.scene_dropdown = gui.add_dropdown(
            "Environment", [CHOOSE_SCENE, *names], disabled=not names,
            hint="the paper's environments e1_1 ... e5_2, and r1 ... r6 for relational "
            "descriptions (rows of alike blocks, stacks)",
        )
        self.random_button = gui.add_button("New random scene")
        self.reset_button = gui.add_button("Reset", hint="put the blocks and the robot back")
        self.scene_name = gui.add_markdown(self._scene_caption())

        @self.scene_dropdown.on_update
        def _(_: Any) -> None:
            name = self.scene_dropdown.value
            if name != CHOOSE_SCENE:
                self.request_scene(lambda: named_scene(name))

        @self.random_button.on_click
        def _(_: Any) -> None:
            self.request_scene(random_scene)

        @self.reset_button.on_click
        def _(_: Any) -> None:
            self.request_scene(lambda: self.world.scene)

    def _scene_caption(self) -> str:
        scene = self.world.scene
        return f"Scene **{scene.name or 'unnamed'}**: {len(scene.blocks)} blocks"

    def _click_handler(self, block_id: str) -> Callable[[Any], None]:
        def handle(_: Any) -> None:
            self.show_block_info(block_id)

        return handle

    def show_block_info(self, block_id: str) -> None:
        """Show a clicked block in the GUI: its generated descriptions, or ``on_block_click``'s."""
        hook = self.on_block_click or self.describe_block
        text = hook(block_id)
        if text is None:
            block = self.world.scene.block(block_id)
            size = " x ".join(f"{100 * s:.1f}" for s in block.size)
            text = f"Block **{block_id}**: {block.color or 'rgb'}, {size} cm"
        self.block_info.content = text

    # ------------------------------------------------------------------------------ actions

    def submit(self, text: str) -> bool:
        """Parse a description and start a run on the worker; False (with a message) if refused.

        The words must be in the lexicon and readable by the current model (a model trained on
        plain descriptions only has no relations: ``red left_of blue`` is refused, saying so).
        """
        try:
            symbols = self.lexicon.parse(text)
            model = self.model_source()
            if model is not None:
                symbols = model_words(model, self.lexicon, text)
        except DescriptionError as exc:
            self._show_error(str(exc))
            return False
        if not self._busy.acquire(blocking=False):
            self._show_error("the robot is still busy with the last description; wait for it")
            return False
        self._show_error(None)
        self.runs_started += 1
        self._submitted = time.perf_counter()
        self.last_run = {}
        self._set_status(f"identifying **{' '.join(symbols)}**")
        self._submit_job(lambda: self._run_description(symbols, model))
        return True

    def request_scene(self, make_scene: Callable[[], Scene]) -> bool:
        """Replace the world with ``make_scene()`` on the worker; False if a run is going on."""
        if not self._busy.acquire(blocking=False):
            self._show_error("wait until the current run is done before changing the scene")
            return False
        self._show_error(None)
        self._set_status("loading the scene")
        self._submit_job(lambda: self._load_scene(make_scene()))
        return True

    def _submit_job(self, job: Callable[[], None]) -> Future[None]:
        """Run ``job`` on the worker, then release the busy lock; failures are shown in the GUI."""

        def wrapped() -> None:
            self._set_controls_enabled(False)
            try:
                job()
            except ValueError as exc:  # bad input or an impossible request: say why
                self._set_status(f"failed: {exc}")
            except Exception as exc:  # a bug: the view survives it, says so and logs it
                self._set_status(f"failed: {type(exc).__name__}: {exc}")
                traceback.print_exc()
            finally:
                self._set_controls_enabled(True)
                self._busy.release()

        return self._worker.submit(wrapped)

    def _set_controls_enabled(self, enabled: bool) -> None:
        """Grey out the buttons while a run or a scene change is in progress (in every browser)."""
        for control in (self.go_button, self.random_button, self.reset_button):
            control.disabled = not enabled
        self.scene_dropdown.disabled = not enabled or not named_scene_paths()

    def look(self) -> None:
        """Let the robot's head camera observe the table now, so that the next description
        starts from that frame (if nothing moves in between) instead of rendering one."""
        session = self.world.session
        if session is None:
            return
        try:
            with self.world.lock:
                session.look()
        except Exception:  # the next run then observes the table itself
            traceback.print_exc()

    def _load_scene(self, scene: Scene) -> None:
        """Build a new pybullet world for ``scene`` and swap it in with fresh nodes."""
        new_world = build_world(scene, with_robot=self.with_robot)
        old = self.world
        self.clear_overlay()
        with self._frame_lock:  # the render thread never sees half a swap
            with old.lock:
                self.world = new_world
            with self.server.atomic():
                self._remove_block_nodes()
                self._add_block_nodes()
            self._sent_joints = None
        old.close()
        self.render_frame()
        self.look()
        self.scene_name.content = self._scene_caption()
        self.block_info.content = NO_BLOCK_CLICKED
        if self.scene_dropdown.value != scene.name:  # e.g. a random scene after a paper one
            # (the callback ignores this entry; viser's stubs type .value read-only, it is not)
            self.scene_dropdown.value = CHOOSE_SCENE  # type: ignore[misc]
        self._set_status("idle")

    def _run_description(
        self, symbols: tuple[str, ...], model: IdentificationModel | None
    ) -> None:
        """Perception, identification, grasp and motion for ``symbols`` (worker thread)."""
        self.clear_overlay()
        if model is None:
            self._set_status("no identification model yet: train one, or start with --model FILE")
            return
        if self.world.session is not None:
            self._run_pipeline(model, symbols)
            return
        self._set_status("perception: rendering the head camera")
        probabilities = self.identify(model, symbols)
        self.show_probabilities(probabilities)
        self._mark("probabilities_s")
        best = max(probabilities, key=probabilities.__getitem__)
        self._set_status(f"identified **{best}** (P = {probabilities[best]:.2f})")
        self._mark("done_s")

    def _mark(self, stage: str) -> None:
        """Record when ``stage`` was drawn, in seconds since the submit (first time only)."""
        self.last_run.setdefault(stage, time.perf_counter() - self._submitted)

    def _run_pipeline(self, model: IdentificationModel, symbols: tuple[str, ...]) -> None:
        """The robot's whole pipeline in the live world; physics is the pipeline's meanwhile."""
        self._set_status("perception: the head camera looks at the table")
        self._physics_on.clear()
        try:
            with self.world.lock:  # wait for the physics thread to finish its current batch
                pass
            result = self.world.session.run(symbols, model, symbols, self._pipeline_callbacks())
        finally:
            self._physics_on.set()
        self.last_run["result"] = result
        self._mark("done_s")
        self._set_status(_outcome(result))
        if result.execution is None:  # nothing moved (e.g. refused): look again for the next one
            self.look()

    def _pipeline_callbacks(self) -> Any:
        """Stage hooks drawing each stage's data; execution is paced to real time."""
        from sim.robot.pipeline import Callbacks

        started = time.perf_counter()
        session = self.world.session

        def on_identification(probabilities: dict[str, float]) -> None:
            self.show_probabilities(probabilities)
            self._mark("probabilities_s")
            best = max(probabilities, key=probabilities.__getitem__)
            self._set_status(f"identified **{best}**; planning the grasp (KOMO)")

        def on_grasp(candidate: Any) -> None:
            self.show_grasp(candidate.position, candidate.closing)

        def on_plan(plan: Any) -> None:
            self.clear_plan()
            self.show_grasp(plan.candidate.position, plan.candidate.closing)
            self.show_path(gripper_path(plan, session.robot_configuration()))
            self._mark("plan_s")
            self._set_status(f"executing with the {plan.side} arm")
            nonlocal started
            started = time.perf_counter()

        def on_frame(sim_time: float) -> None:
            self._mark("execution_s")
            ahead = sim_time - (time.perf_counter() - started)
            if ahead > 0:  # faster than real time: wait, so people see the motion
                time.sleep(ahead)

        return Callbacks(
            on_identification=on_identification, on_grasp=on_grasp, on_plan=on_plan,
            on_frame=on_frame,
        )

    def identify(self, model: IdentificationModel, symbols: tuple[str, ...]) -> dict[str, float]:
        """Render the head camera on the scene, extract objects, and return P(o | D; E).

        The camera sees the scene as loaded (a separate pybullet client without the robot, whose
        head would fill the view). Objects are named by the block they match (x1, x2, ... else).
        """
        from sim.observe import observe_scene

        observation = observe_scene(self.world.scene)
        environment = observation.environment
        if environment is None:
            raise ValueError("the head camera sees no objects on the table")
        values = model.predict_proba(environment, symbols)
        return {o: float(v) for o, v in zip(environment.object_ids, values, strict=True)}

    def describe_block(self, block_id: str) -> str | None:
        """Markdown with the model's best descriptions of a block (None without a model); with a
        relational model, also its best relational ones (``red left_of blue``)."""
        from backend.identification.describe import describe, relational_describe

        model = self.model_source()
        if model is None:
            return None
        environment = self._observed_environment()
        if environment is None or block_id not in environment.object_ids:
            return f"Block **{block_id}**: the head camera does not see it, so no description"
        found = describe(model, environment, block_id, top_k=3)
        lines = [f"Block **{block_id}**, described by the model:", *map(_description_line, found)]
        if model.lexicon_.relations:
            shown = {d.symbols for d in found}
            relational = relational_describe(model, environment, block_id, top_k=3)
            extra = [d for d in relational if d.symbols not in shown][:2]
            if extra:
                lines += ["", "With a relation:", *map(_description_line, extra)]
        return "\n".join(lines)

    def _observed_environment(self) -> Environment | None:
        """The head camera's view of the scene as loaded, observed once per scene."""
        from sim.observe import observe_scene

        scene = self.world.scene
        cached = self._observed
        if cached is None or cached[0] is not scene:
            cached = (scene, observe_scene(scene).environment)
            self._observed = cached
        return cached[1]

    # ------------------------------------------------------------------------------ overlays

    def show_probabilities(self, probabilities: dict[str, float]) -> None:
        """Draw a distribution over the scene's blocks: a coloured plate and a label per block."""
        ids = [b for b in probabilities if b in self.block_nodes]
        if not ids:
            raise ValueError(f"no probability names a block of this scene: {sorted(probabilities)}")
        values = np.array([probabilities[b] for b in ids])
        colors = probability_colors(values)
        with self.world.lock:
            poses = self._read_block_poses()
        with self.server.atomic():
            for block_id, value, color in zip(ids, values, colors, strict=True):
                self._add_plate(block_id, poses[block_id], color)
                block = self.world.scene.block(block_id)
                self._overlay.append(self.server.scene.add_label(
                    f"/blocks/{block_id}/probability", probability_label(block_id, value),
                    position=(0.0, 0.0, block.size[2] / 2 + 0.02), anchor="bottom-center",
                ))
        self.probabilities.content = _probability_table(ids, values) + "\n\n" + _LEGEND

    def _add_plate(self, block_id: str, pose: np.ndarray, color: np.ndarray) -> None:
        """A flat box under the block, wider than its footprint, in the probability colour."""
        block = self.world.scene.block(block_id)
        yaw = np.arctan2(*_yaw_sin_cos(pose[3:]))
        self._overlay.append(self.server.scene.add_box(
            f"/identification/{block_id}", color=np.asarray(color, dtype=np.uint8),
            dimensions=(*(np.asarray(block.size[:2]) + 2 * PLATE_MARGIN), PLATE_HEIGHT),
            position=(pose[0], pose[1], PLATE_HEIGHT / 2),
            wxyz=(np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)), cast_shadow=False,
        ))

    def show_grasp(self, position: np.ndarray, direction: np.ndarray) -> None:
        """Draw the grasp: two arrows closing on ``position`` along the horizontal ``direction``."""
        self._overlay.append(self.server.scene.add_arrows(
            "/plan/grasp", grasp_arrows(position, direction), colors=PLAN_RGB,
            shaft_radius=0.004, head_radius=0.01, head_length=0.02,
        ))

    def show_path(self, points: np.ndarray) -> None:
        """Draw the planned gripper path (tool point positions, shape (n, 3))."""
        pts = np.asarray(points, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) < 2:
            raise ValueError(f"a path needs at least 2 points of shape (n, 3), got {pts.shape}")
        self._overlay.append(self.server.scene.add_spline_catmull_rom(
            "/plan/path", pts, color=PLAN_RGB, thickness=0.01,
        ))

    def clear_plan(self) -> None:
        """Remove the grasp arrows and the path (the probabilities stay)."""
        with self.server.atomic():
            for node in [n for n in self._overlay if n.name.startswith("/plan/")]:
                node.remove()
                self._overlay.remove(node)

    def clear_overlay(self) -> None:
        """Remove the probabilities, the grasp and the path from the view."""
        with self.server.atomic():
            for node in self._overlay:
                node.remove()
        self._overlay.clear()
        self.probabilities.content = _LEGEND

    # ------------------------------------------------------------------------------ status

    def _set_status(self, text: str) -> None:
        self.status.content = f"**Status:** {text}"

    def _show_error(self, message: str | None) -> None:
        self.error.content = f"**Refused:** {message}" if message else ""
        self.error.visible = message is not None

    @property
    def error_message(self) -> str | None:
        """The message currently shown under the description box, if any."""
        return self.error.content if self.error.visible else None

    @property
    def busy(self) -> bool:
        """Whether a run or a scene change is in progress."""
        return self._busy.locked()

    def wait_idle(self, timeout: float = 60.0) -> bool:
        """Block until no run is in progress (for tests and scripts); False on timeout."""
        deadline = time.monotonic() + timeout
        while self.busy:
            if time.monotonic() > deadline:
                return False
            time.sleep(0.02)
        return True

    def serve_forever(self) -> None:
        """Keep the view running until Ctrl-C, then stop it and its server."""
        try:
            while not self._stop.wait(1.0):
                pass
        finally:
            self.close()
            self.server.stop()

    def close(self) -> None:
        """Stop the threads and disconnect pybullet (the server is left to its owner)."""
        self._stop.set()
        for thread in self._threads:
            thread.join(timeout=5.0)
        self._worker.shutdown(wait=True, cancel_futures=True)
        self.world.close()


_LEGEND = (
    "Colour under each block: plasma scale, dark = unlikely, bright yellow = the most likely "
    "block; labels give the probability."
)


def gripper_path(plan: Any, configuration: dict[str, float]) -> np.ndarray:
    """Tool-point positions (n, 3) along a grasp plan's joint path, by rai forward kinematics."""
    from sim.robot import pr2

    config = pr2.rai_config(configuration)
    tool = config.getFrame(pr2.rai_gripper_frame(plan.side))
    points = []
    for q in np.vstack([plan.start[None, :], plan.path]):
        config.setJointState([float(v) for v in q], list(plan.joint_names))
        points.append(np.array(tool.getPosition(), dtype=np.float64))
    return np.stack(points)


def _outcome(result: Any) -> str:
    """The status line after a pipeline run."""
    if result.error is not None:
        target = f"identified **{result.identified}**, " if result.identified else ""
        return f"{target}not grasped: {result.error}"
    if result.success:
        first_motion = result.timings.get("to_first_motion_s")
        after = f" (arm moving {first_motion:.1f} s after Go)" if first_motion is not None else ""
        return f"grasped **{result.grasped}** and held it{after}; press Reset to put it back"
    held = f"lifted **{result.grasped}** instead" if result.grasped else "nothing is held"
    return f"identified **{result.identified}**, but the grasp failed ({held}); press Reset"


def _description_line(found: Any) -> str:
    """One generated description as a markdown list item: words, P(target), singles it out."""
    note = "" if found.singles_out else " (does not single it out)"
    return f"- *{' '.join(found.symbols)}*: P = {found.probability:.2f}{note}"


def _probability_table(ids: list[str], values: np.ndarray) -> str:
    order = np.argsort(-values)
    rows = "\n".join(f"| {ids[i]} | {values[i]:.3f} |" for i in order)
    return "| block | P |\n|---|---|\n" + rows


def _lexicon_groups(lexicon: Lexicon) -> dict[str, list[str]]:
    groups: dict[str, list[str]] = {}
    for symbol in lexicon.symbols:
        groups.setdefault(lexicon.group(symbol), []).append(symbol)
    return groups


def _lexicon_markdown(lexicon: Lexicon) -> str:
    groups = _lexicon_groups(lexicon)
    lines = [f"- *{group}*: {', '.join(symbols)}" for group, symbols in groups.items()]
    if lexicon.relations:
        lines.append(f"- *relations*: {', '.join(lexicon.relations)}")
    return "\n".join(lines)


def _lexicon_line(lexicon: Lexicon) -> str:
    """The words a description may use, one feature group after the other, e.g. under the box;
    then the relation words, which go between the block's words and a landmark's."""
    groups = _lexicon_groups(lexicon).values()
    line = "Words: " + " · ".join(" ".join(symbols) for symbols in groups)
    if lexicon.relations:
        line += "  \nRelations: " + " ".join(lexicon.relations) + " (e.g. *red left_of blue*)"
    return line


def named_scene_paths() -> dict[str, Path]:
    """The scenes the dropdown offers by name: the 22 paper environments, then r1 ... r6."""
    from sim.descriptions import relational_scene_paths

    return {path.stem: path for path in [*paper_scene_paths(), *relational_scene_paths()]}


def named_scene(name: str) -> Scene:
    """A paper (``e1_1``) or relational (``r1``) scene by name."""
    path = named_scene_paths().get(name)
    if path is None:
        raise ValueError(f"no scene named {name!r}; choose one of {', '.join(named_scene_paths())}")
    return load_scene(path)


def _changed(sent: np.ndarray | None, current: np.ndarray) -> bool:
    """Whether ``current`` differs from what was last sent by more than POSE_EPSILON."""
    return sent is None or float(np.max(np.abs(sent - current))) > POSE_EPSILON


def _rgb255(rgb: tuple[float, float, float]) -> tuple[int, int, int]:
    r, g, b = (round(255 * c) for c in rgb)
    return (r, g, b)


def _yaw_sin_cos(xyzw: np.ndarray) -> tuple[float, float]:
    """(sin, cos) of the yaw of a pybullet quaternion, for rotating the plate like the block."""
    x, y, z, w = xyzw
    return 2 * (w * z + x * y), 1 - 2 * (y * y + z * z)


def start_viewer(
    host: str = "127.0.0.1",
    port: int = 8080,
    scene: Scene | None = None,
    model: IdentificationModel | ModelSource | None = None,
    with_robot: bool = True,
    shadows: bool = True,
) -> DemoViewer:
    """Start a viser server and the live view on it; returns at once (threads keep it running).

    Raises OSError if ``port`` is taken (viser would silently move to the next free port).
    """
    server = viser.ViserServer(host=host, port=port, label="Deixis live demo", verbose=False)
    if server.get_port() != port:
        server.stop()
        raise OSError(f"port {port} is already in use; stop what uses it or pick another port")
    scene = scene or default_scene()
    return DemoViewer(server, scene, model=model, with_robot=with_robot, shadows=shadows)


def main(
    host: str = "127.0.0.1",
    port: int = 8080,
    scene_path: Path | None = None,
    model_path: Path | None = None,
) -> None:
    """Run the live view until interrupted."""
    scene = load_scene(scene_path) if scene_path is not None else None
    model = IdentificationModel.load(model_path) if model_path is not None else None
    viewer = start_viewer(host, port, scene, model)
    print(f"Deixis live view on http://{host}:{port} (Ctrl-C to stop)", flush=True)
    viewer.serve_forever()


if __name__ == "__main__":
    main()
