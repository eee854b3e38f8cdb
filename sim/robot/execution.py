"""Execute a grasp plan in pybullet physics: follow the path, close the gripper, lift, hold.

The block is held by contact friction alone (no attachment constraint, no teleport). The recipe
that held blocks in 90 of 90 probe trials: the two fingers coupled by a gear constraint so their
angles sum to zero (the real linkage), closed by position control with a 2 Nm torque limit, the
tip joints following their fingers; box pads; 1/480 s steps with 150 solver iterations; friction
1.0, spinning friction 0.003 and friction anchors on pads and blocks; arm motors far stronger than
the URDF efforts (the real PR2's counterbalance is not modelled) and a very stiff torso.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
import pybullet as p

from sim.robot import pr2
from sim.robot.motion import GraspPlan

TIME_STEP = 1.0 / 480.0
SOLVER_ITERATIONS = 150
FINGER_FRICTION = 1.0
SPINNING_FRICTION = 0.003
GRIP_TORQUE = 2.0  # Nm, finger motors while closing and holding
OPEN_TORQUE = 50.0  # Nm, finger motors while holding the gripper open
TIP_TORQUE = 20.0
GEAR_FORCE = 200.0
ARM_FORCE = 300.0
WRIST_FORCE = 60.0
TORSO_FORCE = 1e5
#: Seconds of each stage.
APPROACH_S = 3.0
PAUSE_S = 0.25
CLOSE_S = 1.0
LIFT_S = 2.0
HOLD_S = 2.0
#: Success: lifted more than this above where it rested, for the whole hold, touching both pads.
MIN_LIFT = 0.05
#: Call ``on_frame`` every this many simulated seconds.
FRAME_INTERVAL_S = 1.0 / 30.0


def configure_physics(client: int) -> None:
    """Time step and solver iterations of the grasp recipe."""
    p.setTimeStep(TIME_STEP, physicsClientId=client)
    p.setPhysicsEngineParameter(numSolverIterations=SOLVER_ITERATIONS, physicsClientId=client)


@dataclass
class ExecutionResult:
    """What happened in physics: the lifted block (if any), heights, simulated and wall time."""

    grasped_body: int | None
    lift: dict[int, float]  # body -> height above its resting height at the end of the hold
    min_hold_lift: dict[int, float]  # body -> lowest height above rest during the hold
    sim_s: float
    wall_s: float
    motion_started: float  # time.perf_counter() when the arm was first commanded along the path
    stages: dict[str, float] = field(default_factory=dict)  # stage -> wall seconds


class Executor:
    """Drives one PR2 in one pybullet client through a grasp plan under physics."""

    def __init__(
        self,
        robot: pr2.Pr2,
        on_frame: Callable[[float], None] | None = None,
    ) -> None:
        self.robot = robot
        self.client = robot.client
        self.on_frame = on_frame
        self.sim_time = 0.0
        self._frame_every = max(1, round(FRAME_INTERVAL_S / TIME_STEP))
        self._steps = 0
        configure_physics(self.client)
        self._set_contact_properties()
        self._gears = [self._couple_fingers(side) for side in pr2.SIDES]
        self.hold_everything()

    # ----------------------------------------------------------------------------------- setup

    def _set_contact_properties(self) -> None:
        for j in range(p.getNumJoints(self.robot.body, physicsClientId=self.client)):
            p.changeDynamics(
                self.robot.body, j, lateralFriction=FINGER_FRICTION, physicsClientId=self.client
            )
        for side in pr2.SIDES:
            for j in self.robot.indices(pr2.tip_joints(side)):
                p.changeDynamics(
                    self.robot.body,
                    j,
                    lateralFriction=FINGER_FRICTION,
                    spinningFriction=SPINNING_FRICTION,
                    frictionAnchor=1,
                    physicsClientId=self.client,
                )

    def _couple_fingers(self, side: str) -> int:
        """Gear constraint between the two fingers: their angles sum to zero (ratio +1)."""
        left, right = self.robot.indices(pr2.finger_joints(side))
        body = self.robot.body
        gear = p.createConstraint(
            body, left, body, right, p.JOINT_GEAR, [0, 0, 1], [0, 0, 0], [0, 0, 0],
            physicsClientId=self.client,
        )  # fmt: skip
        p.changeConstraint(
            gear, gearRatio=1.0, maxForce=GEAR_FORCE, erp=0.2, physicsClientId=self.client
        )
        return gear

    def hold_everything(self) -> None:
        """Position motors on every movable joint, holding its current angle."""
        body = self.robot.body
        held = []
        for j in range(p.getNumJoints(body, physicsClientId=self.client)):
            if p.getJointInfo(body, j, physicsClientId=self.client)[2] != p.JOINT_FIXED:
                held.append(j)
        torso = self.robot.joint_index("torso_lift_joint")
        targets = [p.getJointState(body, j, physicsClientId=self.client)[0] for j in held]
        forces = [TORSO_FORCE if j == torso else ARM_FORCE for j in held]
        p.setJointMotorControlArray(
            body, held, p.POSITION_CONTROL, targetPositions=targets, forces=forces,
            physicsClientId=self.client,
        )  # fmt: skip

    # -------------------------------------------------------------------------------- commands

    def command_arm(self, side: str, q: np.ndarray) -> None:
        """Position targets for the seven arm joints (wrist motors weaker)."""
        forces = [ARM_FORCE] * 5 + [WRIST_FORCE] * 2
        p.setJointMotorControlArray(
            self.robot.body, self.robot.indices(pr2.arm_joints(side)), p.POSITION_CONTROL,
            targetPositions=[float(v) for v in q], forces=forces, physicsClientId=self.client,
        )  # fmt: skip

    def command_fingers(self, side: str, opening: float | None) -> None:
        """Open to ``opening`` [rad] firmly, or (None) close with the grip torque; tips follow."""
        fingers = self.robot.indices(pr2.finger_joints(side))
        target, force = (0.0, GRIP_TORQUE) if opening is None else (opening, OPEN_TORQUE)
        p.setJointMotorControlArray(
            self.robot.body, fingers, p.POSITION_CONTROL, targetPositions=[target, -target],
            forces=[force, force], physicsClientId=self.client,
        )  # fmt: skip
        # the tips mirror the actual finger angles (the four-bar linkage keeps the pads parallel)
        angles = self.robot.joint_positions(pr2.finger_joints(side))
        p.setJointMotorControlArray(
            self.robot.body, self.robot.indices(pr2.tip_joints(side)), p.POSITION_CONTROL,
            targetPositions=[-angles[0], -angles[1]], forces=[TIP_TORQUE, TIP_TORQUE],
            physicsClientId=self.client,
        )  # fmt: skip

    def run_for(self, seconds: float, each_step: Callable[[float], None]) -> None:
        """Step physics for ``seconds``, calling ``each_step(fraction done)`` before each step."""
        n = max(1, round(seconds / TIME_STEP))
        for i in range(n):
            each_step((i + 1) / n)
            p.stepSimulation(physicsClientId=self.client)
            self._steps += 1
            self.sim_time = self._steps * TIME_STEP
            if self.on_frame is not None and self._steps % self._frame_every == 0:
                self.on_frame(self.sim_time)

    def follow(self, side: str, start: np.ndarray, path: np.ndarray, seconds: float,
               opening: float | None) -> None:  # fmt: skip
        """Track ``start`` then the rows of ``path`` (linear in time), fingers held as given."""
        waypoints = np.vstack([start[None, :], path])

        def step(fraction: float) -> None:
            u = _min_jerk(fraction) * (len(waypoints) - 1)
            k = min(int(u), len(waypoints) - 2)
            f = u - k
            self.command_arm(side, waypoints[k] * (1 - f) + waypoints[k + 1] * f)
            self.command_fingers(side, opening)

        self.run_for(seconds, step)

    # ---------------------------------------------------------------------------------- grasp

    def execute(self, plan: GraspPlan, blocks: Sequence[int]) -> ExecutionResult:
        """Approach, close, lift and hold; judge which of ``blocks`` (body ids) is held."""
        side, opening = plan.side, pr2.FINGER_OPEN
        rest = {b: _height(self.client, b) for b in blocks}
        wall, stages = time.perf_counter(), {}

        def stage(name: str, started: float) -> None:
            stages[name] = round(time.perf_counter() - started, 4)

        # The arm starts at once; the fingers open on the way (the first quarter second of the
        # minimum-jerk approach barely moves the arm, so they are open well before the target).
        motion_started = time.perf_counter()
        self.follow(side, plan.start, plan.approach_path, APPROACH_S, opening)
        self.run_for(PAUSE_S, lambda _: self.command_fingers(side, opening))
        stage("approach", motion_started)
        t = time.perf_counter()
        self.run_for(CLOSE_S, lambda _: self.command_fingers(side, None))
        stage("close", t)
        t = time.perf_counter()
        self.follow(side, plan.lift_path[0], plan.lift_path[1:], LIFT_S, None)
        stage("lift", t)
        t = time.perf_counter()
        lowest = {b: np.inf for b in blocks}

        def hold(_: float) -> None:
            self.command_fingers(side, None)
            for b in blocks:
                lowest[b] = min(lowest[b], _height(self.client, b) - rest[b])

        self.run_for(HOLD_S, hold)
        stage("hold", t)
        lift = {b: _height(self.client, b) - rest[b] for b in blocks}
        grasped = self._held_block(side, blocks, lowest)
        return ExecutionResult(
            grasped, lift, lowest, self.sim_time, time.perf_counter() - wall, motion_started, stages
        )

    def _held_block(self, side: str, blocks: Sequence[int], lowest: dict[int, float]) -> int | None:
        """The block that stayed lifted through the hold while touching both pads, if any."""
        pads = set(self.robot.indices(pr2.tip_joints(side)))
        for b in blocks:
            touching = {
                c[3] for c in p.getContactPoints(self.robot.body, b, physicsClientId=self.client)
            }
            if lowest[b] > MIN_LIFT and pads <= touching:
                return b
        return None


def _height(client: int, body: int) -> float:
    return float(p.getBasePositionAndOrientation(body, physicsClientId=client)[0][2])


def _min_jerk(s: float) -> float:
    """Smooth 0..1 time scaling with zero velocity and acceleration at both ends."""
    return 10 * s**3 - 15 * s**4 + 6 * s**5
