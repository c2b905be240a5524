"""ROS bags and depth folders: write a synthetic run, replay it in shadow mode, bad recordings."""

from __future__ import annotations

import dataclasses
import json
from types import SimpleNamespace

import numpy as np
import pinocchio as pin
import pytest

pytest.importorskip("rosbags")

import hrica
from hrica import AvoidanceController
from hrica.perception import DepthCamera, JointHistory, Perception
from hrica.references.constant_pose import ConstantPose
from hrica.replay import (
    BagError,
    DepthImage,
    JointStates,
    Recording,
    Transform,
    read_bag,
    read_folder,
    record_sim,
    replay,
    write_bag,
    write_folder,
)
from hrica.replay.bag import BagFrames, decode_depth
from hrica.replay.tf import lookup

DEPTH = "/camera/depth/image_raw"


@pytest.fixture(scope="module")
def robot():
    return hrica.load_robot("dia10_left")


@pytest.fixture(scope="module")
def runs(robot):
    """One synthetic run per encoding: (recording, true camera pose)."""
    return {
        enc: record_sim(robot, duration=0.6, frame_rate=10, joint_rate=100, encoding=enc)
        for enc in ("16UC1", "32FC1")
    }


def _in_memory(robot, rec: Recording, pose: pin.SE3):
    """The pipeline run by hand on the recording's own arrays: no bag, no replay module."""
    n = robot.nq
    t0 = min(rec.frames[0].stamp_ns, int(rec.joints.stamps_ns.min()))
    q = rec.joints.positions[:, :n][:, ::-1]  # record_sim writes the names reversed + a gripper
    assert list(rec.joints.names[:n][::-1]) == robot.joint_names
    history = JointHistory(n, capacity=len(q))
    for t, qi in zip((rec.joints.stamps_ns - t0) * 1e-9, q, strict=True):
        history.append(t, qi)
    info = rec.camera
    cam = DepthCamera(info.width, info.height, info.fx, info.fy, info.cx, info.cy, pose)
    perception = Perception(robot, cam, method="exact")
    dt = float(np.median(np.diff(rec.joints.stamps_ns))) * 1e-9
    ctrl = AvoidanceController(robot, dt=dt)
    state = hrica.RobotState(robot)
    out = []
    for img in rec.frames:
        t = (img.stamp_ns - t0) * 1e-9
        perception.depth_scale = 1000.0 if img.depth.dtype == np.uint16 else None
        res = perception.process(img.depth, t, history)
        state.update(res.q)
        ref = ConstantPose(state.ee_position, state.ee_rotation).sample(0.0)
        out.append((res, ctrl.step(state, ref, res.obstacles)))
    return out


@pytest.mark.parametrize(
    ("fmt", "encoding", "name"),
    [("ros1", "16UC1", "run.bag"), ("ros2", "32FC1", "run2"), ("ros2-mcap", "16UC1", "run3")],
)
def test_bag_replay_gives_the_obstacles_and_commands_of_the_in_memory_pipeline(
    robot, runs, tmp_path, fmt, encoding, name
):
    rec, pose = runs[encoding]
    bag = write_bag(tmp_path / name, rec, format=fmt)
    back = read_bag(bag, DEPTH)
    assert isinstance(back.frames, BagFrames)  # read one image at a time, not all at once
    assert len(back.frames) == len(rec.frames)
    assert back.frames[-1].stamp_ns == rec.frames[-1].stamp_ns
    assert [f.stamp_ns for f in back.frames] == [f.stamp_ns for f in rec.frames]
    for a, b in zip(rec.frames, back.frames, strict=True):
        assert a.depth.dtype == b.depth.dtype
        np.testing.assert_array_equal(a.depth, b.depth)
    result = replay(back, robot)
    expected = _in_memory(robot, rec, pose)
    assert len(result.frames) == len(expected) == len(rec.frames)
    assert sum(f.obstacles for f in result.frames) > 0  # the operator is seen
    assert max(np.abs(f.u).max() for f in result.frames) > 1e-4  # and avoided
    for got, (res, step) in zip(result.frames, expected, strict=True):
        assert got.obstacles == len(res.obstacles)
        np.testing.assert_array_equal(got.q, res.q)
        np.testing.assert_array_equal(got.sizes, [len(o.points) for o in res.obstacles])
        np.testing.assert_allclose(got.centroids, [o.centroid for o in res.obstacles], atol=1e-12)
        np.testing.assert_allclose(got.u, step.u, rtol=0, atol=1e-12)
        np.testing.assert_allclose(got.sigma, step.field.sigma, rtol=0, atol=1e-12)
        np.testing.assert_allclose(got.f_r, step.repulsion.f_r, rtol=0, atol=1e-12)
        d = step.field.distances.nearest_in_range()
        np.testing.assert_allclose(got.link_distances, d, rtol=0, atol=1e-12)


def test_camera_extrinsics_come_from_the_tf_static_chain(robot, runs):
    rec, pose = runs["16UC1"]
    base = robot.model.frames[1].name
    found = lookup(rec.transforms, base, rec.camera.frame_id)
    assert found.isApprox(pose, 1e-12)
    back = lookup(rec.transforms, rec.camera.frame_id, base)  # walked the other way
    assert (back * found).isApprox(pin.SE3.Identity(), 1e-12)


def test_summary_counts_frames_steps_and_no_command_over_the_limits(robot, runs):
    rec, _ = runs["16UC1"]
    s = replay(rec, robot).summary()
    first = rec.frames[0].stamp_ns
    assert s["frames"] == s["replayed_frames"] == len(rec.frames)
    assert s["dropped_frames"] == {"out_of_order": 0, "no_joint_state": 0}
    assert s["controller_steps"] == int(np.sum(rec.joints.stamps_ns >= first))
    assert s["commands_over_limits"] == 0 and s["nonfinite_commands"] == 0
    assert s["ignored_joint_names"] == ["gripper_joint"]
    assert s["obstacles_per_frame"]["max"] >= 1
    assert 0 < s["min_distance_m"] < 0.6


def test_depth_folder_replays_like_the_bag(robot, runs, tmp_path):
    rec, _ = runs["16UC1"]
    folder = write_folder(tmp_path / "run", rec)
    assert len(list((folder / "depth").glob("*.png"))) == len(rec.frames)
    back = read_folder(folder)
    assert [f.stamp_ns for f in back.frames] == [f.stamp_ns for f in rec.frames]
    a, b = replay(rec, robot), replay(back, robot)
    for fa, fb in zip(a.frames, b.frames, strict=True):
        np.testing.assert_array_equal(fa.u, fb.u)
        np.testing.assert_array_equal(fa.centroids, fb.centroids)


def test_decode_depth_handles_big_endian_and_padded_rows():
    depth = np.arange(12, dtype=np.uint16).reshape(3, 4) * 100
    rows = np.zeros((3, 10), dtype=np.uint8)  # 8 bytes of pixels + 2 of padding per row
    rows[:, :8] = depth.astype(">u2").view(np.uint8).reshape(3, 8)
    msg = SimpleNamespace(encoding="16UC1", height=3, width=4, step=10, is_bigendian=1,
                          data=rows.reshape(-1), header=SimpleNamespace(
                              stamp=SimpleNamespace(sec=1, nanosec=5), frame_id="cam"))  # fmt: skip
    img = decode_depth(msg, "/d")
    np.testing.assert_array_equal(img.depth, depth)
    assert img.stamp_ns == 1_000_000_005 and img.depth.dtype == np.uint16
    with pytest.raises(BagError, match="'rgb8' is not depth; valid: 16UC1"):
        decode_depth(SimpleNamespace(**{**vars(msg), "encoding": "rgb8"}), "/d")
    with pytest.raises(BagError, match="needs step"):
        decode_depth(SimpleNamespace(**{**vars(msg), "data": rows.reshape(-1)[:20]}), "/d")


# ------------------------------------------------------------------ bad recordings
def test_missing_topic_is_an_error_listing_the_topics(runs, tmp_path):
    bag = write_bag(tmp_path / "a.bag", runs["16UC1"][0], format="ros1")
    with pytest.raises(BagError, match=r"'/kinect/depth' is not in the bag; topics: .*joint"):
        read_bag(bag, "/kinect/depth")
    with pytest.raises(BagError, match="not in the bag"):
        read_bag(bag, DEPTH, joint_topic="/arm/joint_states")
    with pytest.raises(BagError, match="no such bag"):
        read_bag(tmp_path / "none.bag", DEPTH)


def test_unknown_encoding_in_a_bag_is_an_error(runs, tmp_path):
    rec = runs["16UC1"][0]
    frames = [DepthImage(f.stamp_ns, f.depth.astype(np.uint8), "mono8", f.frame_id)
              for f in rec.frames]  # fmt: skip
    bag = write_bag(tmp_path / "b", dataclasses.replace(rec, frames=frames), format="ros2")
    with pytest.raises(BagError, match="'mono8' is not depth"):
        read_bag(bag, DEPTH)


def test_out_of_order_frames_and_joint_states_are_counted_skips(robot, runs):
    rec = runs["16UC1"][0]
    frames = list(rec.frames)
    frames[2], frames[3] = frames[3], frames[2]
    js = rec.joints
    stamps = js.stamps_ns.copy()
    stamps[10], stamps[11] = stamps[11], stamps[10]
    bad = dataclasses.replace(rec, frames=frames, joints=JointStates(stamps, js.names,
                                                                     js.positions))  # fmt: skip
    s = replay(bad, robot).summary()
    assert s["dropped_frames"]["out_of_order"] == 1
    assert s["replayed_frames"] == len(frames) - 1
    assert s["joint_states_out_of_order"] == 1


def test_frames_without_a_joint_state_within_50_ms_are_counted_skips(robot, runs):
    rec = runs["16UC1"][0]
    js = rec.joints
    t = (js.stamps_ns - js.stamps_ns[0]) * 1e-9
    keep = (t < 0.15) | (t > 0.45)  # frames at 0.2, 0.3 and 0.4 s are > 50 ms from any state
    gap = dataclasses.replace(rec, joints=JointStates(js.stamps_ns[keep], js.names,
                                                      js.positions[keep]))  # fmt: skip
    s = replay(gap, robot).summary()
    assert s["dropped_frames"]["no_joint_state"] == 3
    assert s["replayed_frames"] == len(rec.frames) - 3


def test_joint_names_that_do_not_match_the_model_are_an_error(robot, runs):
    rec = runs["16UC1"][0]
    names = tuple("elbow" if n == "left_e" else n for n in rec.joints.names)
    bad = dataclasses.replace(rec, joints=dataclasses.replace(rec.joints, names=names))
    with pytest.raises(BagError, match=r"no position for \['left_e'\]"):
        replay(bad, robot)


def test_distorted_camera_is_refused_and_extrinsics_must_be_found(robot, runs):
    rec, pose = runs["16UC1"]
    distorted = dataclasses.replace(rec.camera, distortion=(0.1, 0.0, 0.0, 0.0, 0.0))
    with pytest.raises(BagError, match=r"plumb_bob distortion.*rectified"):
        replay(dataclasses.replace(rec, camera=distorted), robot)
    no_tf = dataclasses.replace(rec, transforms=[])
    with pytest.raises(BagError, match=r"no transform chain.*--camera-pose"):
        replay(no_tf, robot)
    assert replay(no_tf, robot, camera_pose=pose).summary()["replayed_frames"] == len(rec.frames)
    moved = pin.SE3(np.eye(3), np.array([0.0, 0.0, 0.05])) * rec.transforms[0].pose
    tr = rec.transforms[0]
    late = Transform(rec.frames[-1].stamp_ns, tr.parent, tr.child, moved, False)
    moving = [*rec.transforms, late]
    with pytest.raises(BagError, match="moves during the recording"):
        replay(dataclasses.replace(rec, transforms=moving), robot)
    small = dataclasses.replace(rec.camera, width=160)
    with pytest.raises(BagError, match="is 320×240; the camera info says 160×240"):
        replay(dataclasses.replace(rec, camera=small), robot)


def test_a_base_frame_not_in_tf_is_an_error(robot, runs):
    rec = runs["16UC1"][0]
    with pytest.raises(BagError, match="no transform chain from 'world'"):
        replay(rec, robot, base_frame="world")


def test_record_sim_and_replay_commands(tmp_path, capsys):
    from hrica.cli import main

    bag = tmp_path / "run.bag"
    assert main(["record-sim", str(bag), "--duration", "0.3", "--frame-rate", "10"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["format"] == "ros1" and info["frames"] == 4
    out = tmp_path / "replay.json"
    page = tmp_path / "replay.html"
    argv = ["replay", str(bag), "--json", str(out), "--plot", str(tmp_path / "fig")]
    assert main([*argv, "--record", str(page)]) == 0
    assert page.stat().st_size > 100_000  # the standalone MeshCat page with its frames
    summary = json.loads(capsys.readouterr().out)
    assert summary["replayed_frames"] == 4 and summary["commands_over_limits"] == 0
    doc = json.loads(out.read_text())
    assert len(doc["frames_detail"]) == 4 and len(doc["frames_detail"][0]["u"]) == 8
    assert sorted(p.name for p in (tmp_path / "fig").iterdir()) == [
        "commands.png",
        "distances.png",
        "obstacles.png",
    ]
    assert main(["replay", str(bag), "--depth-topic", "/nope"]) == 2
    assert "not in the bag" in capsys.readouterr().err
    folder = tmp_path / "folder"
    assert main(["record-sim", str(folder), "--format", "folder", "--duration", "0.2"]) == 0
    capsys.readouterr()
    assert main(["replay", str(folder)]) == 0
    assert json.loads(capsys.readouterr().out)["replayed_frames"] == 4


def test_shadow_mode_is_the_one_runner_on_the_recorded_configurations(robot, runs, monkeypatch):
    import hrica.runner

    seen = []
    real = hrica.runner.run

    def spy(*args, **kwargs):
        seen.append(real(*args, **kwargs))
        return seen[-1]

    monkeypatch.setattr(hrica.runner, "run", spy)
    rec, _ = runs["16UC1"]
    summary = replay(rec, robot).summary()
    (result,) = seen
    first = rec.frames[0].stamp_ns
    recorded = rec.joints.positions[rec.joints.stamps_ns >= first][:, : robot.nq][:, ::-1]
    np.testing.assert_array_equal(result.log.q, recorded)  # θ replayed, never integrated
    assert summary["controller_steps"] == len(result.log.t) == len(recorded)
    assert np.all(np.abs(result.log.u) <= robot.velocity_limit * (1 + 1e-9))
    assert np.isfinite(result.log.link_distance).any()  # the operator was in range
