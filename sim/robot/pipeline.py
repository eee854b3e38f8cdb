"""From a typed description to a grasped block: the paper's four components in one session.

1. Perception: render the robot's head camera and extract objects (no ground truth; the scene's
   block ids are attached to the extracted objects only to name them in the result).
2. Identification: the model's distribution over the extracted objects.
3. Grasp heuristic on the most probable object's point cloud (:mod:`sim.robot.grasp`).
4. KOMO motion (:mod:`sim.robot.motion`), executed in pybullet physics
   (:mod:`sim.robot.execution`).

A :class:`DemoSession` keeps one pybullet world (table, blocks, PR2) so a viewer can show it;
:class:`Callbacks` are called after each stage with its data, and on every few physics frames.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
import pybullet as p

from sim.robot import pr2
from sim.robot.execution import ExecutionResult, Executor
from sim.robot.grasp import GraspCandidate, GraspError, grasp_candidates, objects_on
from sim.robot.motion import GraspPlan, PlanningError, arms_by_reach, plan_grasp, shoulder
from sim.scene import Scene

#: Poses (metres, quaternion components, radians) that changed less than this since the last
#: look count as unchanged: the frame taken then still shows the table as it is.
STILL_TOLERANCE = 1e-4


class Identifier(Protocol):
    """What the pipeline needs of an identification model."""

    def predict_proba(self, environment: Any, description: str | Sequence[str]) -> np.ndarray:
        """P(o | D; E) over the environment's objects."""
        ...


@dataclass
class Callbacks:
    """Stage hooks for a viewer; each is optional and called on the pipeline's thread."""

    on_perception: Callable[[Any], None] | None = None  # sim.observe.Observation
    on_identification: Callable[[dict[str, float]], None] | None = None  # object id -> P
    on_grasp: Callable[[GraspCandidate], None] | None = None
    on_plan: Callable[[GraspPlan], None] | None = None
    on_frame: Callable[[float], None] | None = None  # simulated seconds, ~30 per second


@dataclass
class PipelineResult:
    """Every stage's data and the wall-clock timings of one description."""

    description: tuple[str, ...]
    probabilities: dict[str, float]  # extracted object id -> P(o | D; E)
    identified: str | None  # the most probable object's id
    grasped: str | None  # the block lifted and held, if any
    success: bool  # the identified block was lifted and held
    observation: Any = None
    grasp: GraspCandidate | None = None
    plan: GraspPlan | None = None
    execution: ExecutionResult | None = None
    error: str | None = None  # why the robot did not try (nothing seen, no motion, a block on it)
    blocked_by: list[str] = field(default_factory=list)  # objects standing on the identified one
    perception_reused: bool = False  # the frame of DemoSession.look() served (nothing had moved)
    timings: dict[str, float] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """The headless demo's JSON contract."""
        plan = self.plan.summary() if self.plan is not None else None
        out: dict[str, Any] = {
            "description": list(self.description),
            "identified": self.identified,
            "probabilities": {k: round(v, 6) for k, v in self.probabilities.items()},
            "grasped": self.grasped,
            "success": self.success,
            "plan": plan,
            "timings": {k: round(v, 4) for k, v in self.timings.items()},
            "perception_reused": self.perception_reused,
        }
        if self.error is not None:
            out["error"] = self.error
        if self.blocked_by:
            out["blocked_by"] = list(self.blocked_by)
        return out


class DemoSession:
    """One pybullet world with a scene's blocks and the PR2, ready to take descriptions."""

    def __init__(self, scene: Scene, seed: int = 0, client: int | None = None) -> None:
        from sim import world

        self.scene = scene
        self.seed = seed
        self.client = world.connect() if client is None else client
        self._owns_client = client is None
        self.bodies = world.build_scene(self.client, scene, seed)
        self.robot = pr2.load_pr2(self.client)
        self.executor = Executor(self.robot)
        for side in pr2.SIDES:  # parses rai's model now, not after the description arrives
            shoulder(side)
        self._seen: tuple[np.ndarray, Any] | None = None  # (world state, observation)

    def close(self) -> None:
        """Disconnect the pybullet client (if this session created it)."""
        if self._owns_client:
            p.disconnect(physicsClientId=self.client)

    def __enter__(self) -> DemoSession:
        return self

    def __exit__(self, *_: object) -> None:
        self.close()

    def camera(self) -> Any:
        """The robot's head camera."""
        return self.robot.head_camera()

    def observe(self) -> Any:
        """Render the head camera and extract the objects on the table."""
        from sim.observe import observe

        return observe(self.client, self.scene, self.bodies, self.camera())

    def look(self) -> Any:
        """Observe the table now and keep the observation for the next description (a viewer
        calls this when a scene is loaded, before anyone types)."""
        observation = self.observe()
        self._seen = (self._world_state(), observation)
        return observation

    def current_observation(self) -> tuple[Any, bool]:
        """The last :meth:`look` if nothing has moved since, else a fresh observation; and
        whether it was reused.

        "Nothing moved" compares the blocks' and the robot's poses with those at the look: the
        simulator's state only decides whether a new frame would show the same thing, and never
        enters perception or identification.
        """
        seen = self._seen
        self._seen = None  # one description per look: the run may move the world
        if seen is not None and np.allclose(seen[0], self._world_state(), atol=STILL_TOLERANCE):
            return seen[1], True
        return self.observe(), False

    def _world_state(self) -> np.ndarray:
        """Every block's position and orientation and every robot joint angle, flattened."""
        poses = [
            np.concatenate(p.getBasePositionAndOrientation(body, physicsClientId=self.client))
            for body in self.bodies.values()
        ]
        joints = self.robot.joint_positions(sorted(self.robot.joints))
        return np.concatenate([*poses, joints])

    def run(
        self,
        description: str | Sequence[str],
        model: Identifier,
        symbols: tuple[str, ...],
        callbacks: Callbacks | None = None,
    ) -> PipelineResult:
        """Perceive, identify the described object, plan and execute its grasp."""
        cb = callbacks or Callbacks()
        self.executor.on_frame = cb.on_frame
        started = time.perf_counter()
        timings: dict[str, float] = {}
        observation, reused = self.current_observation()
        timings["perception_s"] = time.perf_counter() - started
        _call(cb.on_perception, observation)
        result = PipelineResult(symbols, {}, None, None, False, observation, timings=timings)
        result.perception_reused = reused
        if observation.environment is None or not observation.objects:
            result.error = "the head camera sees no object on the table"
            return result
        t = time.perf_counter()
        proba = model.predict_proba(observation.environment, description)
        ids = observation.environment.object_ids
        result.probabilities = {oid: float(q) for oid, q in zip(ids, proba, strict=True)}
        best = int(np.argmax(proba))
        result.identified = ids[best]
        timings["identification_s"] = time.perf_counter() - t
        _call(cb.on_identification, result.probabilities)
        self._grasp(result, best, cb, started)
        timings["total_s"] = time.perf_counter() - started
        return result

    def _grasp(self, result: PipelineResult, best: int, cb: Callbacks, started: float) -> None:
        objects = result.observation.objects
        target = objects[best].points
        others = [o.points for i, o in enumerate(objects) if i != best]
        t = time.perf_counter()
        if self._refuse_stack(result, best):
            result.timings["planning_s"] = time.perf_counter() - t
            return
        try:
            side = arms_by_reach(np.asarray(target).mean(axis=0))[0]
            result.grasp = grasp_candidates(target, shoulder(side))[0]
            _call(cb.on_grasp, result.grasp)
            result.plan = plan_grasp(target, others, self.robot_configuration())
        except (GraspError, PlanningError) as exc:
            result.error = str(exc)
            result.timings["planning_s"] = time.perf_counter() - t
            return
        result.grasp = result.plan.candidate
        result.timings["planning_s"] = time.perf_counter() - t
        _call(cb.on_plan, result.plan)
        bodies = list(self.bodies.values())
        execution = self.executor.execute(result.plan, bodies)
        result.execution = execution
        result.timings["to_first_motion_s"] = execution.motion_started - started
        result.timings["execution_s"] = execution.wall_s
        result.timings["simulated_s"] = execution.sim_s
        by_body = {body: block for block, body in self.bodies.items()}
        grasped = execution.grasped_body
        result.grasped = by_body.get(grasped) if grasped is not None else None
        result.success = result.grasped is not None and result.grasped == result.identified

    def _refuse_stack(self, result: PipelineResult, best: int) -> bool:
        """Refuse (with ``result.error``) to pull the identified block from under another one.

        What stands on it comes from perception: an extracted object whose cloud starts at the
        target's top, over its footprint (:func:`sim.robot.grasp.objects_on`).
        """
        objects = result.observation.objects
        ids = result.observation.object_ids
        others = [i for i in range(len(objects)) if i != best]
        on_top = objects_on(objects[best].points, [objects[i].points for i in others])
        if not on_top:
            return False
        result.blocked_by = [ids[others[k]] for k in on_top]
        loads = " and ".join(self._named(oid) for oid in result.blocked_by)
        that = "that" if len(on_top) == 1 else "those"
        result.error = f"{self._named(ids[best])} has {loads} on it; pick {that} first"
        return True

    def _named(self, object_id: str) -> str:
        """``the green block a`` (the scene's colour names the block, as its id does)."""
        if object_id not in self.scene.block_ids:
            return f"the object {object_id}"
        colour = self.scene.block(object_id).color
        return f"the {colour} block {object_id}" if colour else f"block {object_id}"

    def robot_configuration(self) -> dict[str, float]:
        """The PR2's current joint angles by name (the planner starts from them)."""
        names = [n for n in pr2.initial_configuration() if n in self.robot.joints]
        return dict(zip(names, self.robot.joint_positions(names), strict=True))


def _call(hook: Callable[[Any], None] | None, value: Any) -> None:
    if hook is not None:
        hook(value)


def model_words(model: Any, lexicon: Any, text: str) -> tuple[str, ...]:
    """The description's words as ``model`` reads them; DescriptionError if it cannot
    (``lexicon``: the full lexicon, relations included).

    A relation word the full lexicon knows but the model has no parameters for gets its own
    message (the model was trained without relational descriptions), not "unknown symbol".
    """
    from backend.identification.lexicon import DescriptionError, UnknownSymbolError

    try:
        return tuple(model.lexicon_.parse(text))
    except UnknownSymbolError as exc:
        if exc.word not in lexicon.relations:
            raise
        raise DescriptionError(
            f"the current model has not learned the relation '{exc.word}': it was trained on "
            "plain descriptions only. Describe the block with plain words (e.g. 'tall red'), "
            "or use a model trained with relational identifications"
        ) from None


def run_headless(
    scene: Scene,
    description: str,
    model: Identifier,
    symbols: tuple[str, ...],
    seed: int = 0,
) -> PipelineResult:
    """Build ``scene``, run one description through the whole pipeline, tear the world down."""
    with DemoSession(scene, seed) as session:
        return session.run(description, model, symbols)
