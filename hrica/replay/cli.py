"""``hrica record-sim``, ``hrica replay`` and ``hrica calibrate-camera``.

Wired into ``hrica`` by :func:`register` (two lines in :mod:`hrica.cli`).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from ..exceptions import InvalidParameterError
from ..robots.cli import add_robot_options, robot_from_args

__all__ = ["pose_from_args", "record_sim_main", "register", "replay_main"]


def pose_from_args(values: list[float] | None) -> pin.SE3 | None:
    """``x y z qw qx qy qz`` → T_base_camera (``None`` when not given).

    Raises:
        InvalidParameterError: not 7 finite numbers or a zero quaternion.
    """
    if values is None:
        return None
    v = np.asarray(values, dtype=float)
    if v.shape != (7,) or not np.all(np.isfinite(v)) or np.linalg.norm(v[3:]) < 1e-9:
        raise InvalidParameterError(f"--camera-pose needs x y z qw qx qy qz, got {values}")
    q = pin.Quaternion(*(v[3:] / np.linalg.norm(v[3:])))
    return pin.SE3(q.matrix(), v[:3])


def _is_folder(path: Path) -> bool:
    return (
        path.is_dir() and (path / "depth.txt").is_file() and not (path / "metadata.yaml").exists()
    )


def add_record_sim_arguments(p: argparse.ArgumentParser) -> None:
    """Add the ``hrica record-sim`` arguments."""
    p.add_argument("bag", type=Path, help="output: a .bag (ROS 1), a folder (ROS 2 / depth)")
    add_robot_options(p)
    p.add_argument("--format", choices=("ros1", "ros2", "ros2-mcap", "folder"), default=None,
                   help="default: ros1 for .bag, else ros2")  # fmt: skip
    p.add_argument("--duration", type=float, default=2.0, help="length [s]")
    p.add_argument("--frame-rate", type=float, default=15.0, help="depth frames [Hz]")
    p.add_argument("--joint-rate", type=float, default=100.0, help="joint states [Hz]")
    p.add_argument("--encoding", choices=("16UC1", "32FC1"), default="16UC1")
    p.add_argument("--no-human", action="store_true", help="no operator in the scene")
    p.add_argument("--no-noise", action="store_true", help="exact depth")
    p.add_argument("--seed", type=int, default=0)


def record_sim_main(args: argparse.Namespace) -> int:
    """Write a synthetic Kinect run."""
    from .bag import write_bag
    from .folder import write_folder
    from .synthetic import record_sim

    robot = robot_from_args(args.robot, args)
    fmt = args.format or ("ros1" if args.bag.suffix == ".bag" else "ros2")
    rec, pose = record_sim(
        robot, duration=args.duration, frame_rate=args.frame_rate, joint_rate=args.joint_rate,
        encoding=args.encoding, human=not args.no_human, seed=args.seed,
        noise=not args.no_noise,
    )  # fmt: skip
    if fmt == "folder":
        out = write_folder(args.bag, rec)
    else:
        out = write_bag(args.bag, rec, format=fmt)
    q = pin.Quaternion(pose.rotation)
    print(json.dumps({
        "bag": str(out), "format": fmt, "robot": robot.name, "frames": len(rec.frames),
        "joint_states": len(rec.joints.stamps_ns), "encoding": args.encoding,
        "depth_topic": "/camera/depth/image_raw", "camera_info_topic": "/camera/depth/camera_info",
        "joint_topic": "/joint_states", "camera_frame": rec.camera.frame_id,
        "camera_pose_xyz_qwxyz": [*pose.translation.tolist(), q.w, q.x, q.y, q.z],
    }, indent=2))  # fmt: skip
    return 0


def add_recording_options(p: argparse.ArgumentParser, pose: str, pose_help: str) -> None:
    """The recording, robot, topic and camera options of ``replay`` and ``calibrate-camera``
    (``pose``: the option giving T_base_camera [m] instead of /tf)."""
    p.add_argument("bag", type=Path, help="a ROS 1 .bag, a ROS 2 bag folder or a depth folder")
    add_robot_options(p)
    p.add_argument("--depth-topic", default="/camera/depth/image_raw")
    p.add_argument("--camera-info-topic", default=None,
                   help="default: camera_info beside the depth topic")  # fmt: skip
    p.add_argument("--joint-topic", default="/joint_states")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--camera-frame", default=None, help="camera frame in /tf (default: header's)")
    g.add_argument(pose, type=float, nargs=7, default=None,
                   metavar=("X", "Y", "Z", "QW", "QX", "QY", "QZ"), help=pose_help)  # fmt: skip
    p.add_argument("--base-frame", default=None, help="robot base frame in /tf (URDF root link)")


def add_replay_arguments(p: argparse.ArgumentParser) -> None:
    """Add the ``hrica replay`` arguments."""
    add_recording_options(p, "--camera-pose", "T_base_camera instead of /tf [m]")
    p.add_argument("--near", type=float, default=0.8, help="nearest valid depth [m]")
    p.add_argument("--far", type=float, default=4.0, help="farthest valid depth [m]")
    p.add_argument("--max-joint-gap", type=float, default=0.05,
                   help="a frame needs a joint state this close [s]")  # fmt: skip
    p.add_argument("--filter", default="exact",
                   choices=("spheres", "capsules", "cylinders", "exact"))  # fmt: skip
    p.add_argument("--distance", default="exact", choices=("exact", "spheres"))
    p.add_argument("--json", type=Path, default=None, help="write summary + every frame here")
    p.add_argument("--plot", type=Path, default=None, help="write the figures into this folder")
    p.add_argument("--meshcat", action="store_true", help="open the live MeshCat view")
    p.add_argument("--record", type=Path, default=None, help="save the replay as an HTML page")


def load_recording(args: argparse.Namespace) -> Any:
    """The recording named by ``args.bag`` (bag or depth folder)."""
    from .bag import read_bag
    from .folder import read_folder

    if _is_folder(args.bag):
        return read_folder(args.bag)
    return read_bag(args.bag, args.depth_topic, camera_info_topic=args.camera_info_topic,
                    joint_topic=args.joint_topic)  # fmt: skip


def replay_main(args: argparse.Namespace) -> int:
    """Replay in shadow mode; print the summary; exit 1 if a command exceeded the limits."""
    from .._cli_checks import check_output_paths, viewer

    check_output_paths(args)  # a bad --json / --plot / --record fails before the run
    from .shadow import camera_of, replay

    robot = robot_from_args(args.robot, args)
    rec = load_recording(args)
    cam = camera_of(rec, robot, camera_pose=pose_from_args(args.camera_pose),
                    camera_frame=args.camera_frame, base_frame=args.base_frame,
                    near=args.near, far=args.far)  # fmt: skip
    with viewer(lambda: robot, args.meshcat, args.record, rate_hz=cam.rate,
                human_meshes=False) as observer:  # fmt: skip
        result = replay(rec, robot, camera=cam, max_joint_gap=args.max_joint_gap,
                        filter=args.filter, distance=args.distance, observer=observer)  # fmt: skip
    if args.json is not None:
        result.write_json(args.json)
    if args.plot is not None:
        from .plots import write_replay_plots

        for path in write_replay_plots(result, args.plot):
            print(f"figure: {path}", file=sys.stderr)
    summary = result.summary()
    print(json.dumps(summary, indent=2))
    return 1 if summary["commands_over_limits"] or summary["nonfinite_commands"] else 0


def register(sub: Any) -> None:
    """Add ``record-sim``, ``replay`` and ``calibrate-camera`` to the ``hrica`` sub-commands."""
    r = sub.add_parser("record-sim", help="write a synthetic Kinect run as a ROS bag")
    add_record_sim_arguments(r)
    r.set_defaults(func=record_sim_main)
    p = sub.add_parser("replay", help="replay a ROS bag / depth folder in shadow mode")
    add_replay_arguments(p)
    p.set_defaults(func=replay_main)
    from ..calibration.cli import add_calibrate_arguments, calibrate_main

    c = sub.add_parser("calibrate-camera", help="camera pose from one depth frame of the robot")
    add_calibrate_arguments(c)
    c.set_defaults(func=calibrate_main)
