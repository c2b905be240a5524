"""The background drawing worker: hand-over semantics, errors, and no orphan processes."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import hrica
from hrica.exceptions import ConfigurationError, InvalidParameterError
from hrica.viz import LiveView, ViewerError
from hrica.viz.background import _snapshot, portable_robot

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def view(robot):
    v = LiveView(robot, rate_hz=30.0)
    yield v
    v.close()


def _alive(pid: int) -> bool:
    """Whether ``pid`` is a live process (a zombie nobody reaped counts as dead)."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (FileNotFoundError, ProcessLookupError):
        return False
    return state not in ("Z", "X")


def _wait_dead(pids: list[int], timeout: float = 20.0) -> list[int]:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        alive = [p for p in pids if _alive(p)]
        if not alive:
            return []
        time.sleep(0.1)
    return [p for p in pids if _alive(p)]


def _cloud(n: int = 300) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(1)
    return rng.normal(size=(n, 3)) + np.array([1.0, 0.0, 1.0]), rng.integers(0, 2, n)


def test_view_draws_in_a_separate_process_by_default(view):
    assert view.background and view.vis is None
    assert view.worker_pid is not None and view.worker_pid != os.getpid()
    assert _alive(view.worker_pid) and _alive(view.server_pid)
    assert view.url.startswith("http://127.0.0.1:")


def test_update_copies_its_arrays_so_later_mutation_does_not_reach_the_worker(view, robot):
    points, labels = _cloud()
    view.update(robot.q_home, cloud=(points, labels), force=True)
    points[:] = np.nan  # the caller reuses its buffer at once
    view.flush()  # a NaN cloud would have failed to draw, and flush() would raise it
    assert "cloud/obstacle/points" in view.drawn_paths()


def test_layer_left_out_of_a_newer_frame_survives_the_merge(view, robot):
    view.show_cloud({})  # clear every cloud layer
    assert not any(p.startswith("cloud/") for p in view.drawn_paths())
    before = view.frame_counts
    q = robot.q_home.copy()
    view.update(q, cloud=_cloud(), force=True)
    for _ in range(50):  # frames without a cloud, faster than the worker draws
        q[0] += 0.001
        view.update(q, force=True)
    view.flush()
    after = view.frame_counts
    assert after.submitted - before.submitted == 51
    # every frame is either drawn or merged into a later one: none is lost
    assert (after.drawn - before.drawn) + (after.merged - before.merged) == 51
    assert after.failed == before.failed
    assert "cloud/obstacle/points" in view.drawn_paths()


def test_snapshot_is_a_deep_copy_of_arrays_capsules_and_poses():
    import pinocchio as pin

    a = np.zeros(3)
    cap = hrica.Capsule("c", 1, 0, a, np.ones(3), 0.1)
    pose = pin.SE3.Identity()
    snap = _snapshot({"x": [a, (a, 2.0)], "humans": [cap], "pose": pose, "n": None})
    a[:] = 5.0
    pose.translation = np.ones(3)
    assert np.all(snap["x"][0] == 0) and np.all(snap["x"][1][0] == 0)
    assert np.all(snap["humans"][0][0] == 0) and snap["humans"][0][2] == 0.1
    assert np.all(snap["pose"].translation == 0)


def test_errors_of_calls_are_raised_in_the_caller_and_of_frames_at_the_next_update(view, robot):
    with pytest.raises(ConfigurationError, match="8 entries"):
        view.show_robot(np.zeros(3))  # a call: raised at once
    assert view.update(np.zeros(3), force=True) is True  # a frame: handed over
    with pytest.raises(ConfigurationError, match="8 entries") as info:
        view.flush()
    assert any("drawing worker" in note for note in info.value.__notes__)
    view.update(robot.q_home, force=True)  # the error was raised once; the view still works
    view.flush()
    bad = dict(
        witness_link=np.zeros((1, 3)), witness_obstacle=np.ones((1, 3)),
        directions=[[0, 0, 1.0]], magnitudes=[-1.0], distances=[0.1], eta_lim=0.5,
    )  # fmt: skip
    failed = view.frame_counts.failed
    view.update(link_repulsion=bad, force=True)
    deadline = time.monotonic() + 30
    while view.frame_counts.failed == failed and time.monotonic() < deadline:
        time.sleep(0.01)  # wait for the worker to try the frame
    with pytest.raises(InvalidParameterError, match="magnitudes"):
        view.update(robot.q_home, force=True)


def test_portable_robot_keeps_mesh_files_but_not_their_triangles():
    import pickle

    panda = hrica.load_robot("panda")
    light = portable_robot(panda)
    assert len(pickle.dumps(light)) < 1_000_000
    for a, b in zip(
        panda.visual_model.geometryObjects, light.visual_model.geometryObjects, strict=True
    ):
        assert a.meshPath == b.meshPath and a.name == b.name
        assert np.allclose(a.placement.homogeneous, b.placement.homogeneous)


def test_mesh_robot_is_loaded_from_its_mesh_files_by_the_worker(view):
    panda = hrica.load_robot("panda")
    meshes = sum(Path(go.meshPath).stat().st_size for go in panda.visual_model.geometryObjects)
    with LiveView(panda) as v:
        assert len(v.visual_paths) == len(panda.visual_model.geometryObjects)
        v.update(panda.q_home, force=True)
        v.flush()
        grown = len(v.static_html()) - len(view.static_html())  # the DIA10 has no meshes
    assert grown > 0.5 * meshes, (grown, meshes)  # the mesh files reached the scene


def test_closed_view_stops_its_worker_and_server_and_refuses_frames(robot):
    v = LiveView(robot)
    pids = [v.worker_pid, v.server_pid]
    v.update(robot.q_home, force=True)
    v.close()
    v.close()  # idempotent
    assert _wait_dead(pids) == []
    with pytest.raises(ViewerError, match="closed"):
        v.update(robot.q_home, force=True)
    with pytest.raises(ViewerError, match="closed"):
        v.show_robot(robot.q_home)


_CHILD = """
import sys, hrica
from hrica.viz import LiveView
v = LiveView(hrica.load_robot("dia10_left"))
v.update(v.robot.q_home, force=True)
print(v.worker_pid, v.server_pid, flush=True)
if sys.argv[1] == "hang":
    import time; time.sleep(60)
"""


@pytest.mark.parametrize("how", ["exit", "kill"])
def test_no_orphan_processes_when_the_caller_exits_or_is_killed(how):
    env = {**os.environ, "PYTHONPATH": str(ROOT), "OPENBLAS_NUM_THREADS": "1"}
    child = subprocess.Popen(
        [sys.executable, "-c", _CHILD, "exit" if how == "exit" else "hang"],
        stdout=subprocess.PIPE, text=True, env=env,
    )  # fmt: skip
    assert child.stdout is not None
    pids = [int(p) for p in child.stdout.readline().split()]
    assert len(pids) == 2 and all(_alive(p) for p in pids)
    if how == "kill":
        child.send_signal(signal.SIGKILL)  # no atexit: the pipes closing must stop them
    assert child.wait(timeout=30) == (0 if how == "exit" else -signal.SIGKILL)
    assert _wait_dead(pids) == []


# ------------------------------------------------------------------ human meshes
def test_human_mesh_joints_sit_where_the_body_capsules_start():
    from hrica.scene import HumanPose, human_model, standing_placement
    from hrica.viz import HumanMeshes

    human = human_model()
    meshes = HumanMeshes(human)
    rng = np.random.default_rng(3)
    q = rng.uniform(-0.4, 0.4, human.nq)
    pose = HumanPose(standing_placement(1.4, -0.2, 2.5), human.configuration())
    pose = pose._replace(
        q=np.clip(q, human.model.lowerPositionLimit, human.model.upperPositionLimit)
    )
    placements = meshes.placements(pose)
    gos = list(meshes.visual_model.geometryObjects)
    names = list(human.model.names)
    checked = 0
    for cap, seg in zip(human.capsules(pose), hrica.scene.HUMAN_SEGMENTS, strict=True):
        if seg.joint == "universe" or any(seg.a):
            continue  # only segments that start at their joint's origin
        joint = names.index(seg.joint)
        for go, m in zip(gos, placements, strict=True):
            if go.parentJoint == joint:
                joint_origin = (m * go.placement.inverse()).translation
                assert np.allclose(joint_origin, cap.a, atol=1e-9), (seg.name, go.name)
                checked += 1
    assert checked >= 8
    t = meshes.transforms(pose)[0]
    assert np.allclose(np.linalg.norm(t[:3, :3], axis=0), gos[0].meshScale)


def test_human_mesh_poses_are_validated(view):
    import pinocchio as pin

    with pytest.raises(InvalidParameterError, match="SE3"):
        view.show_human_meshes([(np.eye(4), np.zeros(36))])
    with pytest.raises(ConfigurationError, match="36"):
        view.show_human_meshes([(pin.SE3.Identity(), np.zeros(5))])


needs_chromium = pytest.mark.skipif(
    __import__("hrica.viz", fromlist=["find_chromium"]).find_chromium() is None,
    reason="Chromium is not installed (Debian: apt-get install -y chromium)",
)


def _skin(img: np.ndarray) -> int:
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    return int(((r > 120) & (r > g + 15) & (g > b + 15) & (r - b > 50)).sum())


@needs_chromium
def test_human_meshes_appear_in_chromium_and_hide_when_left_out(robot, tmp_path):
    from PIL import Image

    from hrica.scene import HumanPose, human_model, standing_placement
    from hrica.viz import HumanMeshes, meshcat_scene_ready_js, screenshot

    human = human_model()
    pose = HumanPose(
        standing_placement(1.3, 0.4, np.pi),
        human.configuration(left_shoulder_Z=1.2, left_elbow_Z=0.5),
    )
    n_meshes = len(HumanMeshes(human))  # wait for every mesh (≈ 3.5 MB), not just the first
    ready = meshcat_scene_ready_js(
        ["robot/visuals/torso_0", *(f"humans/meshes/0/{i}" for i in range(n_meshes))]
    )
    with LiveView(robot) as v:
        v.update(robot.q_home, human_poses=[pose], force=True)
        v.set_camera_view([3.2, -1.2, 1.6], [0.9, 0.3, 1.0])
        shown = np.asarray(Image.open(screenshot(v.url, tmp_path / "h.png", ready_js=ready)))
        v.update(human_poses=[], force=True)
        v.flush()
        hidden = np.asarray(Image.open(screenshot(v.url, tmp_path / "n.png", ready_js=ready)))
    shown, hidden = shown[..., :3].astype(int), hidden[..., :3].astype(int)
    assert _skin(shown) > 12_000, _skin(shown)  # the whole body (≈ 22 000 here), not a leg
    assert _skin(hidden) < 0.1 * _skin(shown), (_skin(hidden), _skin(shown))


def test_background_and_synchronous_views_draw_the_same_layers(view, robot):
    sync = LiveView(robot, zmq_url=view.zmq_url, background=False)
    try:
        assert not sync.background and sync.worker_pid is None and sync.vis is not None
        assert sync.visual_paths == view.visual_paths
        state = hrica.RobotState(robot)
        caps = state.capsules()
        n = len(caps)
        link = dict(
            witness_link=np.array([0.5 * (c.a + c.b) for c in caps]),
            witness_obstacle=np.tile([1.0, 0.0, 1.0], (n, 1)),
            directions=np.tile([0.0, 0.0, 1.0], (n, 1)),
            magnitudes=np.full(n, 0.5), distances=np.linspace(0.05, 0.6, n), eta_lim=0.5,
        )  # fmt: skip
        frame = dict(cloud=_cloud(), link_repulsion=link, humans=caps[:2], force=True)
        for v in (view, sync):
            v.show_cloud({})
            v.update(robot.q_home, **frame)
        view.flush()
        assert view.drawn_paths() == sync.drawn_paths()
        assert {"repulsion/links/arrows/geom", "humans/geom"} <= set(sync.drawn_paths())
        assert sync.frame_counts.drawn == sync.frame_counts.submitted
    finally:
        sync.close()


def test_the_viewer_modules_import_each_other_without_a_circle():
    import ast
    from pathlib import Path

    import hrica.viz

    root = Path(hrica.viz.__file__).parent
    graph = {}
    for path in root.glob("*.py"):
        deps = set()
        for node in ast.walk(ast.parse(path.read_text())):  # also imports inside functions
            if isinstance(node, ast.ImportFrom):
                if node.level == 1 and node.module:
                    deps.add(node.module.split(".")[0])
                elif node.level == 0 and (node.module or "").startswith("hrica.viz."):
                    deps.add(node.module.split(".")[2])
        graph[path.stem] = deps - {"__init__"}
    state = {}

    def visit(m, chain):
        if state.get(m) == "done":
            return
        assert state.get(m) != "open", f"import circle: {' -> '.join([*chain, m])}"
        state[m] = "open"
        for d in sorted(graph.get(m, ())):
            visit(d, [*chain, m])
        state[m] = "done"

    for m in sorted(graph):
        visit(m, [])
    assert "live_view" not in graph["background"]
