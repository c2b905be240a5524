"""``hrica calibrate-camera BAG|FOLDER``: the camera pose from one frame of the robot."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import pinocchio as pin

from ..exceptions import InvalidParameterError

__all__ = ["add_calibrate_arguments", "calibrate_main"]


def add_calibrate_arguments(p: argparse.ArgumentParser) -> None:
    """Add the ``hrica calibrate-camera`` arguments."""
    from ..replay.cli import add_recording_options

    add_recording_options(p, "--initial-pose", "rough T_base_camera to start from [m]")
    p.add_argument("--frame", type=int, default=0, help="index of the depth frame to use")
    p.add_argument("--q", type=float, nargs="+", default=None,
                   help="θ at the frame [rad] (default: joint states at its stamp)")  # fmt: skip
    p.add_argument("--start-threshold", type=float, default=0.3,
                   help="first inlier distance [m] (≈ the initial pose's error)")  # fmt: skip
    p.add_argument("--json", type=Path, default=None)


def calibrate_main(args: argparse.Namespace) -> int:
    """Print the pose (and the ``--camera-pose`` argument for ``hrica replay``)."""
    from .._cli_checks import check_output_paths, write_json

    check_output_paths(args)  # a bad --json path fails before the work
    from ..replay.cli import load_recording, pose_from_args
    from ..replay.shadow import _columns, camera_of
    from ..robots.cli import robot_from_args
    from .icp import calibrate_camera

    robot = robot_from_args(args.robot, args)
    rec = load_recording(args)
    if not 0 <= args.frame < len(rec.frames):
        raise InvalidParameterError(f"--frame must be in [0, {len(rec.frames)}), got {args.frame}")
    cam = camera_of(rec, robot, camera_pose=pose_from_args(args.initial_pose),
                    camera_frame=args.camera_frame, base_frame=args.base_frame)  # fmt: skip
    img = rec.frames[args.frame]
    if args.q is not None:
        q = np.asarray(args.q, dtype=float)
    else:
        cols, _ = _columns(robot, rec.joints.names)
        ts = rec.joints.stamps_ns.astype(float)
        q = np.array([np.interp(float(img.stamp_ns), ts, rec.joints.positions[:, c])
                      for c in cols])  # fmt: skip
    res = calibrate_camera(robot, q, img.depth, cam, depth_scale=img.depth_scale,
                           start_threshold=args.start_threshold)  # fmt: skip
    quat = pin.Quaternion(res.pose.rotation)
    pose = [*res.pose.translation.tolist(), quat.w, quat.x, quat.y, quat.z]
    doc = {
        "pose_xyz_qwxyz": pose,
        "residual_rms_m": res.residual_rms,
        "inliers": res.inliers,
        "points": res.points,
        "iterations": res.iterations,
        "converged": res.converged,
        "correction_m": res.correction_m,
        "correction_deg": res.correction_deg,
        "replay_argument": "--camera-pose " + " ".join(f"{x:.6f}" for x in pose),
    }
    if args.json is not None:
        write_json(args.json, doc)
    print(json.dumps(doc, indent=2))
    return 0 if res.converged else 1
