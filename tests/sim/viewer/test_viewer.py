"""The live view on a real viser server and a real pybullet world (no browser needed)."""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator

import numpy as np
import pybullet as p
import pytest
import viser

from backend.identification.model import IdentificationModel
from sim.generate import random_scene
from sim.scene import Scene, parse_scene
from sim.viewer import DemoViewer
from sim.viewer_draw import PROBABILITY_ANCHORS, xyzw_to_wxyz
from sim.world import block_pose

SCENE = parse_scene(
    {
        "name": "viewer_test",
        "blocks": [
            {"id": "a", "color": "red", "size": [0.04, 0.04, 0.10], "position": [-0.15, 0.05]},
            {"id": "b", "color": "blue", "size": [0.05] * 3, "position": [0.1, 0], "yaw": 30},
            {"id": "c", "color": "green", "size": [0.10, 0.04, 0.04], "position": [0.0, 0.15]},
        ],
    }
)


@pytest.fixture
def server(free_port: int) -> Iterator[viser.ViserServer]:
    srv = viser.ViserServer(host="127.0.0.1", port=free_port, verbose=False)
    yield srv
    srv.stop()


def _viewer(server: viser.ViserServer, with_robot: bool) -> Iterator[DemoViewer]:
    view = DemoViewer(server, SCENE, with_robot=with_robot, start_threads=False)
    yield view
    view.close()
    server.scene.reset()
    server.gui.reset()


@pytest.fixture
def viewer(server: viser.ViserServer) -> Iterator[DemoViewer]:
    """A viewer without the PR2 (loading its meshes takes seconds)."""
    yield from _viewer(server, with_robot=False)


@pytest.fixture
def robot_viewer(server: viser.ViserServer) -> Iterator[DemoViewer]:
    """A viewer with the PR2."""
    yield from _viewer(server, with_robot=True)


def test_a_scene_node_per_block_posed_from_pybullet(viewer: DemoViewer) -> None:
    assert sorted(viewer.block_nodes) == ["a", "b", "c"]
    for block_id, node in viewer.block_nodes.items():
        pose = block_pose(viewer.world.client, viewer.world.bodies[block_id])
        np.testing.assert_allclose(node.position, pose.position, atol=1e-4)
        np.testing.assert_allclose(node.wxyz, xyzw_to_wxyz(pose.orientation), atol=1e-4)
        assert tuple(node.dimensions) == pytest.approx(SCENE.block(block_id).size)


def test_render_frame_follows_a_block_moved_in_physics(viewer: DemoViewer) -> None:
    body = viewer.world.bodies["c"]
    p.resetBasePositionAndOrientation(
        body, (0.2, -0.1, 0.3), p.getQuaternionFromEuler((0.3, 0.0, 1.0)),
        physicsClientId=viewer.world.client,
    )
    viewer.render_frame()
    node = viewer.block_nodes["c"]
    np.testing.assert_allclose(node.position, (0.2, -0.1, 0.3), atol=1e-9)
    expected = xyzw_to_wxyz(p.getQuaternionFromEuler((0.3, 0.0, 1.0)))
    np.testing.assert_allclose(node.wxyz, expected, atol=1e-9)


def test_the_robot_is_drawn_with_its_pybullet_joint_angles(robot_viewer: DemoViewer) -> None:
    viewer = robot_viewer
    assert viewer.urdf is not None, "the PR2 model should load from sim.robot.pr2"
    robot = viewer.world.robot
    names = list(viewer.urdf.joint_names)
    angles = robot.joint_positions(names)
    np.testing.assert_allclose(viewer._sent_joints, angles, atol=1e-9)
    assert abs(angles[names.index("torso_lift_joint")]) > 0.1  # the initial pose, not all zeros
    for _ in range(240):  # one simulated second of idle physics
        p.stepSimulation(physicsClientId=viewer.world.client)
    viewer.render_frame()
    torso = names.index("torso_lift_joint")
    # The heavy torso holds; the tucked upper arms may be pushed a little by the table edge.
    assert abs(viewer._sent_joints[torso] - angles[torso]) < 2e-3
    np.testing.assert_allclose(viewer._sent_joints, angles, atol=0.2)


def test_the_lexicon_is_shown_under_the_description_box(viewer: DemoViewer) -> None:
    words, relations = viewer.lexicon_hint.content.split("  \n")
    shown = words.removeprefix("Words: ").replace("·", " ").split()
    assert sorted(shown) == sorted(viewer.lexicon.symbols)
    assert relations.split(" (e.g.")[0].split()[1:] == list(viewer.lexicon.relations)


def test_unknown_word_sets_an_error_and_starts_nothing(viewer: DemoViewer) -> None:
    status = viewer.status.content
    assert viewer.submit("tall purple") is False
    assert viewer.error_message is not None and "'purple'" in viewer.error_message
    assert "lexicon" in viewer.error_message
    assert viewer.runs_started == 0 and not viewer.busy
    assert viewer.status.content == status
    assert viewer.submit("   ") is False
    assert "empty" in (viewer.error_message or "")


def test_without_a_model_a_run_says_so(viewer: DemoViewer) -> None:
    viewer.submit("tall purple")
    assert viewer.submit("Tall  RED") is True
    assert viewer.error_message is None
    assert viewer.runs_started == 1
    assert viewer.wait_idle(timeout=60)
    assert "no identification model" in viewer.status.content
    assert viewer._overlay == []


def test_a_run_draws_the_identification_of_the_described_block(
    viewer: DemoViewer, synthetic_model: IdentificationModel
) -> None:
    viewer.model_source = lambda: synthetic_model
    assert viewer.submit("tall red") is True
    assert viewer.wait_idle(timeout=60)
    assert "identified **a**" in viewer.status.content, viewer.status.content
    plates = [n.name for n in viewer._overlay if n.name.startswith("/identification/")]
    assert sorted(plates) == ["/identification/a", "/identification/b", "/identification/c"]
    assert "| a |" in viewer.probabilities.content


def test_probabilities_are_drawn_on_the_blocks(viewer: DemoViewer) -> None:
    viewer.show_probabilities({"a": 0.7, "b": 0.2, "c": 0.1})
    overlay = viewer._overlay
    plates = {n.name.split("/")[2]: n for n in overlay if n.name.startswith("/identification/")}
    labels = {n.name.split("/")[2]: n for n in overlay if n.name.endswith("/probability")}
    assert sorted(plates) == sorted(labels) == ["a", "b", "c"]
    assert tuple(plates["a"].color) == tuple(PROBABILITY_ANCHORS[-1].astype(int))
    assert labels["a"].text == "a 70%" and labels["c"].text == "c 10%"
    assert "| a | 0.700 |" in viewer.probabilities.content
    viewer.clear_overlay()
    assert viewer._overlay == [] and "| a |" not in viewer.probabilities.content


def test_probabilities_for_unknown_blocks_are_refused(viewer: DemoViewer) -> None:
    with pytest.raises(ValueError, match="no probability names a block"):
        viewer.show_probabilities({"zz": 1.0})


def test_a_new_scene_replaces_the_nodes_and_the_world(viewer: DemoViewer) -> None:
    new_scene: Scene = random_scene(np.random.default_rng(5), 4)
    old_client = viewer.world.client
    assert viewer.request_scene(lambda: new_scene) is True
    assert viewer.wait_idle(timeout=120)
    assert sorted(viewer.block_nodes) == sorted(new_scene.block_ids)
    assert viewer.world.client != old_client and viewer.world.scene is new_scene
    assert "4 blocks" in viewer.scene_name.content
    assert viewer.scene_dropdown.value == "(choose)"


def test_choosing_a_paper_environment_loads_it(viewer: DemoViewer) -> None:
    from sim.scene import paper_scene_paths

    name = paper_scene_paths()[3].stem
    viewer.scene_dropdown.value = name  # as a browser would; the callback loads it
    assert _wait_until(lambda: viewer.world.scene.name == name and not viewer.busy)
    assert sorted(viewer.block_nodes) == sorted(viewer.world.scene.block_ids)
    assert viewer.scene_dropdown.value == name


def _wait_until(condition: Callable[[], bool], timeout: float = 60.0) -> bool:
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.02)
    return True


def test_clicking_a_block_uses_the_hook(viewer: DemoViewer) -> None:
    viewer.show_block_info("a")
    assert "Block **a**" in viewer.block_info.content and "red" in viewer.block_info.content
    viewer.on_block_click = lambda block_id: f"the {block_id} one"
    viewer.show_block_info("b")
    assert viewer.block_info.content == "the b one"


def test_gripper_path_follows_the_tool_point_of_pybullet() -> None:
    from types import SimpleNamespace

    from sim import world
    from sim.robot import pr2
    from sim.viewer import gripper_path

    rng = np.random.default_rng(7)
    side = "right"
    names = pr2.arm_joints(side)
    start = pr2.ready_pose(side)
    path = start + rng.uniform(-0.3, 0.3, size=(3, len(names)))
    plan = SimpleNamespace(side=side, joint_names=names, start=start, path=path)
    points = gripper_path(plan, pr2.initial_configuration())
    assert points.shape == (4, 3)
    client = world.connect()
    try:
        robot = pr2.load_pr2(client)
        for q, point in zip(np.vstack([start, path]), points, strict=True):
            robot.reset_joints(dict(zip(names, q, strict=True)))
            np.testing.assert_allclose(point, robot.tool_pose(side)[0], atol=1e-5)
    finally:
        p.disconnect(physicsClientId=client)


def test_scene_changes_while_the_threads_run(server: viser.ViserServer) -> None:
    view = DemoViewer(server, SCENE, with_robot=False, start_threads=True)
    try:
        for seed in range(5):
            scene = random_scene(np.random.default_rng(seed), 3 + seed)
            assert view.request_scene(lambda scene=scene: scene)
            assert view.wait_idle(timeout=60)
            time.sleep(0.1)  # a few rendered frames on the new world
            assert sorted(view.block_nodes) == sorted(scene.block_ids)
        assert all(thread.is_alive() for thread in view._threads)
        for block_id, node in view.block_nodes.items():
            pose = block_pose(view.world.client, view.world.bodies[block_id])
            np.testing.assert_allclose(node.position, pose.position, atol=1e-3)
    finally:
        view.close()


def test_clicking_a_block_shows_the_models_descriptions_of_it(
    server: viser.ViserServer, synthetic_model: IdentificationModel
) -> None:
    from sim.observe import observe_scene

    view = DemoViewer(server, SCENE, model=synthetic_model, with_robot=False, start_threads=False)
    try:
        view.show_block_info("b")
        text = view.block_info.content
        assert text.startswith("Block **b**, described by the model:")
        best = text.splitlines()[1].split("*")[1].split()  # "- *blue right*: P = 0.93"
        env = observe_scene(SCENE).environment
        probabilities = synthetic_model.predict_proba(env, best)
        assert env.object_ids[int(np.argmax(probabilities))] == "b"
    finally:
        view.close()
        server.scene.reset()
        server.gui.reset()


def _relational(name: str) -> Scene:
    from sim.viewer import named_scene

    return named_scene(name)


def test_the_scene_dropdown_offers_the_relational_scenes(viewer: DemoViewer) -> None:
    options = list(viewer.scene_dropdown.options)
    assert options[0] == "(choose)" and options[1] == "e1_1"
    assert options[-6:] == ["r1", "r2", "r3", "r4", "r5", "r6"]
    viewer.scene_dropdown.value = "r2"
    assert _wait_until(lambda: viewer.world.scene.name == "r2" and not viewer.busy)
    assert sorted(viewer.block_nodes) == ["a", "b", "c", "d", "e", "f"]
    stacked = viewer.block_nodes["b"].position[2]  # b stands on a: its centre is 5 + 2 cm up
    assert stacked == pytest.approx(0.07, abs=0.005)
    with pytest.raises(ValueError, match="no scene named 'r9'"):
        _relational("r9")


def test_a_plain_model_refuses_a_relation_and_says_why(
    viewer: DemoViewer, synthetic_model: IdentificationModel
) -> None:
    viewer.model_source = lambda: synthetic_model
    assert viewer.submit("red left_of blue") is False
    message = viewer.error_message or ""
    assert "has not learned the relation 'left_of'" in message and "plain words" in message
    assert viewer.runs_started == 0 and not viewer.busy


def test_a_relational_description_identifies_the_block_it_means(
    server: viser.ViserServer, relational_model: IdentificationModel
) -> None:
    view = DemoViewer(server, _relational("r1"), model=relational_model, with_robot=False,
                      start_threads=False)  # fmt: skip
    try:
        assert view.submit("red left_of blue") is True
        assert view.wait_idle(timeout=60)
        assert "identified **b**" in view.status.content, view.status.content
    finally:
        view.close()
        server.scene.reset()
        server.gui.reset()


def test_a_clicked_block_shows_relational_descriptions_of_it(
    server: viser.ViserServer, relational_model: IdentificationModel
) -> None:
    """r1's middle red blocks: the model names them with a relation to the blue block."""
    from backend.identification.describe import relational_describe

    scene = _relational("r1")
    view = DemoViewer(server, scene, model=relational_model, with_robot=False, start_threads=False)
    try:
        view.show_block_info("c")
        text = view.block_info.content
        assert text.startswith("Block **c**, described by the model:")
        words = [line.split("*")[1].split() for line in text.splitlines() if line.startswith("- *")]
        relations = [w for w in words if set(w) & set(relational_model.lexicon_.relations)]
        assert relations, text
        env = view._observed_environment()
        assert env is not None
        best = relational_describe(relational_model, env, "c", top_k=1)[0]
        assert list(best.symbols) in words
        probabilities = relational_model.predict_proba(env, relations[0])
        assert env.object_ids[int(np.argmax(probabilities))] == "c"
    finally:
        view.close()
        server.scene.reset()
        server.gui.reset()
