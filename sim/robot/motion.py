"""Grasp motion by k-order Markov optimisation (KOMO, ``robotic``'s KOMO and NLP solver).

One KOMO problem over two phases: from the current configuration to a pre-grasp 10 cm back along
the approach (t = 0.7), straight in to the grasp pose aligned with the closing axis (t = 1), then
straight up by the lift height (t = 2). Smoothness (squared accelerations) is the cost; collision
avoidance (rai's collision proxies against the table and the other objects), joint limits and the
gripper poses are constraints. The solver's feasible flag is lenient, so :func:`plan_grasp` checks
the returned equality / inequality violations itself and falls back to the next candidate (pitch,
closing axis, then the other arm).
"""

from __future__ import annotations

import functools
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from sim.robot import pr2
from sim.robot.grasp import (
    RAISED_BOTTOM,
    GraspCandidate,
    GraspError,
    ObjectShape,
    grasp_candidates,
)

STEPS_PER_PHASE = 10
PRE_GRASP_DISTANCE = 0.10
LIFT_HEIGHT = 0.10
#: Accept a plan only if the summed violations stay below these (rai's own flag is lenient).
MAX_EQ = 0.03
MAX_INEQ = 0.03
#: Plan no more than this many candidates per arm before giving up on it.
MAX_TRIES_PER_ARM = 6
#: Points checked for collisions between two slices, and the penetration [m] tolerated there.
SWEEP_SUBSTEPS = 4
SWEEP_TOLERANCE = 0.004
#: Horizontal shoulder-to-object distance [m] the arms grasp from most easily.
COMFORT_REACH = 0.6
#: Give up on a KOMO problem after this many evaluations (feasible ones need 40-80).
STOP_EVALS = 100
TABLE_SIZE = (1.0, 0.8, 0.04)
#: Palm-only collision proxy (rai's coll_hand covers the open fingers, which must surround the
#: object at the grasp): box size and offset along the palm x axis.
PALM_PROXY = ([0.09, 0.12, 0.06, 0.02], 0.085)
#: Planning obstacles are inflated by this margin [m] per side.
OBSTACLE_MARGIN = 0.005
#: The waypoint check (pre-grasp, grasp and lift as three configurations, no path between them)
#: passes a candidate on to the path solve only with violations below these. It costs about a
#: tenth of a path solve and rejects most candidates whose path solve would fail.
WAYPOINT_MAX_EQ = 0.02
WAYPOINT_MAX_INEQ = 0.02


class PlanningError(RuntimeError):
    """No feasible grasp motion was found; the message lists what was tried."""


@dataclass
class Attempt:
    """One KOMO solve: which arm and grasp, how long, the violations, whether accepted."""

    side: str
    pitch_deg: float
    solve_s: float
    eq: float
    ineq: float
    accepted: bool
    swept_clear: bool = True
    stage: str = "path"  # "waypoints" (the cheap check) or "path" (the KOMO path solve)


@dataclass
class GraspPlan:
    """A joint-space path for one arm: approach (slices up to ``grasp_slice``), then the lift."""

    side: str
    joint_names: list[str]
    start: np.ndarray  # (7,) the configuration the path starts from
    path: np.ndarray  # (T, 7) one row per KOMO slice
    grasp_slice: int  # row at which the gripper is at the grasp pose (close here)
    slice_duration: float  # seconds of motion per slice when executed
    candidate: GraspCandidate
    solve_s: float
    eq: float
    ineq: float
    attempts: list[Attempt] = field(default_factory=list)

    @property
    def approach_path(self) -> np.ndarray:
        """Rows from the first slice to the grasp pose."""
        return self.path[: self.grasp_slice + 1]

    @property
    def lift_path(self) -> np.ndarray:
        """Rows from the grasp pose to the lifted pose."""
        return self.path[self.grasp_slice :]

    def summary(self) -> dict[str, float | str]:
        """The plan's figures for reports: arm, solve time, violations, pitch, path solves
        (``tries``) and waypoint checks (``checks``)."""
        return {
            "arm": self.side,
            "solve_s": round(self.solve_s, 4),
            "eq": round(self.eq, 5),
            "ineq": round(self.ineq, 5),
            "pitch_deg": self.candidate.pitch_deg,
            "tries": sum(a.stage == "path" for a in self.attempts),
            "checks": sum(a.stage == "waypoints" for a in self.attempts),
        }


@functools.lru_cache(maxsize=2)
def shoulder(side: str) -> np.ndarray:
    """World position of the shoulder pan joint of ``side`` (for choosing the arm by reach)."""
    config = pr2.rai_config()
    position = np.asarray(config.getFrame(f"{side[0]}_shoulder_pan_joint").getPosition())
    position.setflags(write=False)
    return position


def arms_by_reach(target: np.ndarray) -> list[str]:
    """Both arms, the one whose shoulder is nearer a comfortable reach of the target first.

    Close to the robot the arm on the same side cannot fold enough and the other one, reaching
    across, can; far away the nearer shoulder wins. Both follow from preferring the arm whose
    horizontal shoulder distance is closest to COMFORT_REACH.
    """

    def misfit(side: str) -> float:
        return abs(float(np.linalg.norm(shoulder(side)[:2] - target[:2])) - COMFORT_REACH)

    return sorted(pr2.SIDES, key=misfit)


def _add_box(config, name: str, centre, size, yaw: float, contact: int, parent: str = "") -> None:
    import robotic as ry

    half = yaw / 2
    frame = config.addFrame(name, parent).setShape(ry.ST.ssBox, [*size, 0.002])
    frame.setPosition(list(map(float, centre))).setQuaternion(
        [math.cos(half), 0.0, 0.0, math.sin(half)]
    )
    frame.setContact(contact)


def _standing_box(shape: ObjectShape, margin: float) -> tuple[np.ndarray, np.ndarray, float]:
    """An object's bounding box grown by ``margin``, standing just above the table top (or, for
    a block on another block, from its own bottom)."""
    centre, size, yaw = shape.box()
    top = shape.top + margin
    # clear of the table, which is collidable too; a block on another starts where it stands
    bottom = shape.bottom if shape.bottom >= RAISED_BOTTOM else 0.003
    size = np.array([size[0] + 2 * margin, size[1] + 2 * margin, max(top - bottom, 0.005)])
    return np.array([centre[0], centre[1], bottom + size[2] / 2]), size, yaw


def build_world(
    side: str,
    target: ObjectShape,
    obstacles: Sequence[ObjectShape],
    configuration: dict[str, float] | None = None,
):
    """The rai configuration for planning: PR2, table, target (not collidable) and obstacles."""
    config = pr2.rai_config(configuration)
    # one rigid group: its members (table, obstacles) never count as colliding with each other,
    # even where neighbours' inflated boxes overlap
    config.addFrame("static")
    _add_box(config, "table", (0.0, 0.0, -TABLE_SIZE[2] / 2), TABLE_SIZE, 0.0, 1, "static")
    for i, shape in enumerate(obstacles):
        centre, size, yaw = _standing_box(shape, OBSTACLE_MARGIN)
        _add_box(config, f"obstacle{i}", centre, size, yaw, 1, "static")
    centre, size, yaw = _standing_box(target, 0.0)
    _add_box(config, "target", centre, size, yaw, 0)
    import robotic as ry

    palm = config.addFrame("palm_proxy", pr2.palm_link(side))
    palm.setShape(ry.ST.ssBox, PALM_PROXY[0]).setRelativePosition([PALM_PROXY[1], 0.0, 0.0])
    config.selectJoints(pr2.arm_joints(side))
    return config


def _komo_problem(config, side: str, grasp: GraspCandidate, steps: int = STEPS_PER_PHASE):
    import robotic as ry

    gripper = pr2.rai_gripper_frame(side)
    approach = grasp.approach
    g = grasp.position
    komo = ry.KOMO(config, 2.0, steps, 2, True)
    komo.addControlObjective([], 2, 1.0)
    komo.addControlObjective([], 0, 1e-2)
    komo.addObjective([], ry.FS.accumulatedCollisions, [], ry.OT.eq, [1e1])
    komo.addObjective([], ry.FS.jointLimits, [], ry.OT.ineq, [1e1])
    # the palm, wrist and upper arm keep off the target (the fingers may surround it)
    for proxy in ("palm_proxy", f"coll_wrist_{side[0]}", f"coll_arm_{side[0]}"):
        pair = [proxy, "target"]
        komo.addObjective([0.0, 1.0], ry.FS.negDistance, pair, ry.OT.ineq, [1e1], [-0.005])
    # the open fingers, too, until the pre-grasp (then they close in around the target)
    pair = [f"coll_hand_{side[0]}", "target"]
    komo.addObjective([0.0, 0.7], ry.FS.negDistance, pair, ry.OT.ineq, [1e1], [-0.005])
    pre_grasp = g - PRE_GRASP_DISTANCE * approach
    komo.addObjective([0.7], ry.FS.position, [gripper], ry.OT.eq, [1e1], pre_grasp)
    komo.addObjective([1.0], ry.FS.position, [gripper], ry.OT.eq, [1e1], g)
    # straight in: no offset across the approach during the last part of the approach
    across = _perpendicular_rows(approach)
    komo.addObjective([0.8, 1.0], ry.FS.position, [gripper], ry.OT.eq, 1e1 * across, g)
    # rai's gripper z axis points back to the wrist; its x axis is the closing axis
    komo.addObjective([0.7, 2.0], ry.FS.vectorZ, [gripper], ry.OT.eq, [1e1], -approach)
    normal_rows = np.stack([grasp.approach_xy, [0.0, 0.0, 1.0]])
    komo.addObjective([0.7, 2.0], ry.FS.vectorX, [gripper], ry.OT.eq, 1e1 * normal_rows)
    komo.addObjective([1.0], ry.FS.qItself, [], ry.OT.eq, [1e1], [], 1)
    lifted = g + np.array([0.0, 0.0, LIFT_HEIGHT])
    horizontal = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    komo.addObjective([1.0, 2.0], ry.FS.position, [gripper], ry.OT.eq, 1e1 * horizontal, g)
    komo.addObjective([2.0], ry.FS.position, [gripper], ry.OT.eq, [1e1], lifted)
    komo.addObjective([2.0], ry.FS.qItself, [], ry.OT.eq, [1e1], [], 1)
    return komo


def _waypoint_problem(config, side: str, grasp: GraspCandidate):
    """The grasp's three key configurations alone: pre-grasp (t = 1), grasp (t = 2) and lift
    (t = 3), under the path problem's pose, collision and joint-limit constraints."""
    import robotic as ry

    gripper = pr2.rai_gripper_frame(side)
    approach, g = grasp.approach, grasp.position
    komo = ry.KOMO(config, 3.0, 1, 1, True)
    komo.addControlObjective([], 1, 1e-1)
    komo.addObjective([], ry.FS.accumulatedCollisions, [], ry.OT.eq, [1e1])
    komo.addObjective([], ry.FS.jointLimits, [], ry.OT.ineq, [1e1])
    for proxy in ("palm_proxy", f"coll_wrist_{side[0]}", f"coll_arm_{side[0]}"):
        pair = [proxy, "target"]
        komo.addObjective([1.0, 2.0], ry.FS.negDistance, pair, ry.OT.ineq, [1e1], [-0.005])
    pair = [f"coll_hand_{side[0]}", "target"]
    komo.addObjective([1.0], ry.FS.negDistance, pair, ry.OT.ineq, [1e1], [-0.005])
    pre_grasp = g - PRE_GRASP_DISTANCE * approach
    komo.addObjective([1.0], ry.FS.position, [gripper], ry.OT.eq, [1e1], pre_grasp)
    komo.addObjective([2.0], ry.FS.position, [gripper], ry.OT.eq, [1e1], g)
    lifted = g + np.array([0.0, 0.0, LIFT_HEIGHT])
    komo.addObjective([3.0], ry.FS.position, [gripper], ry.OT.eq, [1e1], lifted)
    komo.addObjective([1.0, 3.0], ry.FS.vectorZ, [gripper], ry.OT.eq, [1e1], -approach)
    normal_rows = np.stack([grasp.approach_xy, [0.0, 0.0, 1.0]])
    komo.addObjective([1.0, 3.0], ry.FS.vectorX, [gripper], ry.OT.eq, 1e1 * normal_rows)
    return komo


@dataclass
class Waypoints:
    """The waypoint check of one candidate: the three configurations and their violations."""

    q: np.ndarray  # (3, 7) pre-grasp, grasp, lift
    solve_s: float
    eq: float
    ineq: float

    def passes(self) -> bool:
        """Whether the candidate goes on to the path solve."""
        return self.eq <= WAYPOINT_MAX_EQ and self.ineq <= WAYPOINT_MAX_INEQ


def check_waypoints(world: ArmWorld, grasp: GraspCandidate) -> Waypoints:
    """Solve the grasp's key configurations alone (a few hundredths of a second)."""
    import robotic as ry

    started = time.perf_counter()
    komo = _waypoint_problem(world.config, world.side, grasp)
    solver = ry.NLP_Solver(komo.nlp(), verbose=0)
    solver.setOptions(stopTolerance=1e-3, damping=1e-1, stopEvals=STOP_EVALS)
    result = solver.solve()
    q = np.asarray(komo.getPath(), dtype=np.float64)
    return Waypoints(q, time.perf_counter() - started, float(result.eq), float(result.ineq))


def _perpendicular_rows(direction: np.ndarray) -> np.ndarray:
    """Two unit rows spanning the plane perpendicular to ``direction``."""
    u = np.cross(direction, [0.0, 0.0, 1.0])
    if np.linalg.norm(u) < 1e-6:
        u = np.array([1.0, 0.0, 0.0])
    u /= np.linalg.norm(u)
    return np.stack([u, np.cross(direction, u)])


@dataclass
class Solution:
    """One solved KOMO problem and what the checks found."""

    path: np.ndarray
    start: np.ndarray
    joint_names: list[str]
    steps: int
    solve_s: float
    eq: float
    ineq: float
    swept_clear: bool

    def acceptable(self) -> bool:
        """Violations within tolerance and no collision between the slices either."""
        return self.eq <= MAX_EQ and self.ineq <= MAX_INEQ and self.swept_clear


class ArmWorld:
    """The rai planning world of one arm (PR2, table, target, obstacles).

    The waypoint checks of all of an arm's candidates share one (KOMO copies it and leaves it
    as it was). Each path solve builds its own: the collision sweep moves the arm, and a world
    moved that way carries rai's collision state into the next solve and changes its result
    (a copy made with ``addConfigurationCopy`` is no way out: its collision queries fail).
    """

    def __init__(
        self,
        side: str,
        target: ObjectShape,
        obstacles: Sequence[ObjectShape],
        configuration: dict[str, float] | None = None,
    ) -> None:
        self.side = side
        self.configuration = configuration
        self.config = build_world(side, target, obstacles, configuration)
        self.joint_names = list(self.config.getJointNames())
        self.start = np.asarray(self.config.getJointState(), dtype=np.float64)


def solve_candidate(
    side: str,
    grasp: GraspCandidate,
    target: ObjectShape,
    obstacles: Sequence[ObjectShape],
    configuration: dict[str, float] | None = None,
    steps: int = STEPS_PER_PHASE,
) -> Solution:
    """Solve one KOMO path problem (in a world of its own) and check the motion between its
    slices for collisions."""
    import robotic as ry

    world = ArmWorld(side, target, obstacles, configuration)
    started = time.perf_counter()
    komo = _komo_problem(world.config, side, grasp, steps)
    solver = ry.NLP_Solver(komo.nlp(), verbose=0)
    solver.setOptions(stopTolerance=1e-3, damping=1e-1, stopEvals=STOP_EVALS)
    result = solver.solve()
    elapsed = time.perf_counter() - started
    path = np.asarray(komo.getPath())
    pre_grasp = round(0.7 * steps) - 1
    clear = _sweep_is_clear(world.config, world.start, path, pre_grasp_slice=pre_grasp)
    eq, ineq = float(result.eq), float(result.ineq)
    return Solution(path, world.start, world.joint_names, steps, elapsed, eq, ineq, clear)


def _sweep_is_clear(config, start: np.ndarray, path: np.ndarray, pre_grasp_slice: int) -> bool:
    """No proxy penetrates the table, an obstacle or (before the pre-grasp) the target anywhere
    along the path, checked at SWEEP_SUBSTEPS points between consecutive slices: KOMO only
    constrains the slices themselves, and a fast arm can pass through a block between two."""
    rows = np.vstack([start[None, :], path])
    fractions = np.linspace(0.0, 1.0, SWEEP_SUBSTEPS, endpoint=False)
    target = config.getFrame("target")
    try:
        target.setContact(1)
        for k in range(len(rows) - 1):
            check_target = k <= pre_grasp_slice
            for f in fractions:
                config.setJointState(rows[k] * (1 - f) + rows[k + 1] * f)
                for a, b, _ in config.getCollisions(-SWEEP_TOLERANCE):
                    if check_target or "target" not in (a, b):
                        return False
    finally:
        target.setContact(0)
    return True


def plan_grasp(
    target_points: np.ndarray,
    obstacles: Sequence[np.ndarray] = (),
    configuration: dict[str, float] | None = None,
    sides: Sequence[str] | None = None,
) -> GraspPlan:
    """Plan a grasp of the object whose extracted cloud is ``target_points``, avoiding ``obstacles``
    (other objects' clouds). Arms by reach, candidates best first; raises PlanningError.

    Each candidate's waypoints are checked first; only those that pass get a path solve, and the
    first acceptable path is returned. If none is, the candidates
    whose waypoints failed get a path solve too, least violating first.
    """
    from sim.robot.grasp import object_shape

    target = object_shape(target_points)
    others = [object_shape(o) for o in obstacles if len(o) >= 3]
    attempts: list[Attempt] = []
    deferred: list[tuple[Waypoints, ArmWorld, GraspCandidate]] = []
    for side in sides or arms_by_reach(target.mean):
        try:
            candidates = grasp_candidates(target_points, shoulder(side))
        except GraspError as exc:
            raise PlanningError(str(exc)) from None
        world = ArmWorld(side, target, others, configuration)
        for grasp in candidates[:MAX_TRIES_PER_ARM]:
            waypoints = check_waypoints(world, grasp)
            attempts.append(
                Attempt(
                    side, grasp.pitch_deg, waypoints.solve_s, waypoints.eq, waypoints.ineq,
                    waypoints.passes(), stage="waypoints",
                )
            )  # fmt: skip
            if not waypoints.passes():
                deferred.append((waypoints, world, grasp))
                continue
            plan = _path_plan(world, grasp, target, others, attempts)
            if plan is not None:
                return plan
    deferred.sort(key=lambda item: item[0].eq + item[0].ineq)
    for _, world, grasp in deferred:
        plan = _path_plan(world, grasp, target, others, attempts)
        if plan is not None:
            return plan
    tried = ", ".join(
        f"{a.side} {a.pitch_deg:.0f} deg: eq {a.eq:.3f} ineq {a.ineq:.3f}"
        + ("" if a.swept_clear else " collides between slices")
        for a in attempts
        if a.stage == "path"
    )
    raise PlanningError(f"no feasible grasp motion ({tried or 'no candidate'})")


def _path_plan(
    world: ArmWorld,
    grasp: GraspCandidate,
    target: ObjectShape,
    others: Sequence[ObjectShape],
    attempts: list[Attempt],
) -> GraspPlan | None:
    """Solve one candidate's path (with finer slices once if it collides only between them);
    record the attempt; the plan if it is acceptable."""
    side, configuration = world.side, world.configuration
    solution = solve_candidate(side, grasp, target, others, configuration)
    if solution.eq <= MAX_EQ and solution.ineq <= MAX_INEQ and not solution.swept_clear:
        # feasible at the slices but not between them: finer slices, once
        slow = solve_candidate(side, grasp, target, others, configuration, 2 * solution.steps)
        slow.solve_s += solution.solve_s
        solution = slow
    ok = solution.acceptable()
    attempts.append(
        Attempt(
            side, grasp.pitch_deg, solution.solve_s, solution.eq, solution.ineq, ok,
            solution.swept_clear,
        )
    )  # fmt: skip
    if not ok:
        return None
    return GraspPlan(
        side, solution.joint_names, solution.start, solution.path, solution.steps - 1,
        2.0 / solution.steps, grasp, solution.solve_s, solution.eq, solution.ineq, attempts,
    )  # fmt: skip
