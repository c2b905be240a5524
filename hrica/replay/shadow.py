r"""Shadow-mode replay: perception and the controller on a recording, nothing commanded.

For a :class:`~hrica.replay.Recording` and a robot:

1. Joint states are matched to the model's joints **by name** (extra names are ignored and
   listed; a model joint missing from the messages is a :class:`BagError`). A joint state
   older than the one before it is dropped and counted (``joint_states_out_of_order``).
2. Each depth frame, in recording order, runs the perception pipeline at its header stamp
   t_c with θ(t_c) interpolated from the joint states (the capture-time self-filter). A frame
   stamped at or before the previous one is dropped (``out_of_order``); a frame with no joint
   state within ``max_joint_gap`` (50 ms) of t_c is dropped (``no_joint_state``). Both are
   counted and reported, never replayed with a guessed θ.
3. Per frame the controller is evaluated at θ(t_c) with the frame's obstacles: η per link,
   σ (eq 16), f_r (eq 21) and the command u it would have sent (eq 22). The reference is
   the end-effector pose at θ(t_c) itself (hold the pose): u is then the avoidance's reaction
   alone.
4. The controller also runs at every joint-state stamp t_j ≥ the first frame (as a control
   loop driven by the joint states would), with the obstacles of the newest frame captured at
   or before t_j; these commands are checked against u_max (``commands_over_limits`` must
   be 0) and give the minimum distance of each link over the run. This loop is
   :func:`hrica.runner.run` — the one runner of the simulated and remote runs — with the
   recording as its sensing strategy (:class:`RecordedSensing`) and a robot strategy that
   replays the recorded θ and commands nothing (:class:`ShadowDriver`).
"""

from __future__ import annotations

import itertools
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from ..control import AvoidanceController
from ..perception.camera import DepthCamera
from ..perception.joint_history import JointHistory
from ..perception.pipeline import Perception
from ..references.constant_pose import ConstantPose
from ..references.sample import ReferenceSample
from ..robots.robot import Robot
from ..runner.metrics import command_violations
from ..state import RobotState
from .recording import BagError, Recording
from .synthetic import base_frame_of
from .tf import lookup

__all__ = ["MAX_JOINT_GAP_S", "ReplayResult", "ShadowFrame", "camera_of", "replay"]

#: A frame needs a joint state this close to its stamp [s].
MAX_JOINT_GAP_S = 0.05


class ShadowFrame(NamedTuple):
    """What one replayed frame gave.

    Attributes:
        stamp_ns: Header stamp [ns]. t: Seconds since the recording's first stamp [s].
        q: θ(t_c), shape (n,) [rad]. obstacles: Number of obstacles.
        centroids: Obstacle centroids, shape (n_o, 3) [m]. sizes: Points per obstacle (n_o,).
        link_distances: Distance of each link to its nearest obstacle in range (n_l,) [m]
            (``inf``: none in range). sigma: σ, shape (n,). f_r: f_r, shape (3,) [m/s].
        u: The command the controller would have sent, shape (n,) [rad/s].
        perception_ms: Time of the perception pipeline [ms] (measured, not part of results).
    """

    stamp_ns: int
    t: float
    q: NDArray[np.float64]
    obstacles: int
    centroids: NDArray[np.float64]
    sizes: NDArray[np.int64]
    link_distances: NDArray[np.float64]
    sigma: NDArray[np.float64]
    f_r: NDArray[np.float64]
    u: NDArray[np.float64]
    perception_ms: float


@dataclass
class ReplayResult:
    """The replayed frames and the summary (see :meth:`summary`)."""

    frames: list[ShadowFrame]
    link_names: list[str]
    counts: dict[str, Any]
    camera: DepthCamera

    def summary(self) -> dict[str, Any]:
        """The JSON summary: frames, dropped frames, obstacle counts, min distance per link,
        commands over limits."""
        obs = [f.obstacles for f in self.frames]
        d = self.counts["min_link_distance"]
        pose = self.camera.pose
        q = pin.Quaternion(pose.rotation)
        return {
            "frames": self.counts["frames"],
            "replayed_frames": len(self.frames),
            "dropped_frames": dict(self.counts["dropped"]),
            "joint_states": self.counts["joint_states"],
            "joint_states_out_of_order": self.counts["joint_states_out_of_order"],
            "ignored_joint_names": self.counts["ignored_joint_names"],
            "obstacles_per_frame": {
                "max": max(obs, default=0),
                "mean": float(np.mean(obs)) if obs else 0.0,
                "frames_with_obstacles": int(sum(o > 0 for o in obs)),
            },
            "min_distance_per_link_m": {
                n: (float(v) if np.isfinite(v) else None)
                for n, v in zip(self.link_names, d, strict=True)
            },
            "min_distance_m": float(d.min()) if d.size and np.isfinite(d.min()) else None,
            "controller_steps": self.counts["steps"],
            "commands_over_limits": self.counts["over_limits"],
            "nonfinite_commands": self.counts["nonfinite"],
            "max_f_r_norm_m_s": self.counts["max_f_r"],
            "camera": {
                "width": self.camera.width,
                "height": self.camera.height,
                "fx": self.camera.fx,
                "fy": self.camera.fy,
                "cx": self.camera.cx,
                "cy": self.camera.cy,
                "pose_xyz_qwxyz": [*pose.translation.tolist(), q.w, q.x, q.y, q.z],
            },
            "perception_time_median_ms": float(np.median([f.perception_ms for f in self.frames]))
            if self.frames
            else None,
        }

    def to_json_dict(self) -> dict[str, Any]:
        """Summary plus every frame."""

        def num(x: NDArray) -> list:
            return [None if not np.isfinite(v) else float(v) for v in np.ravel(x)]

        doc = self.summary()
        doc["link_names"] = self.link_names
        doc["frames_detail"] = [
            {
                "stamp_ns": f.stamp_ns,
                "t": f.t,
                "q": num(f.q),
                "obstacles": f.obstacles,
                "centroids": f.centroids.tolist(),
                "points": f.sizes.tolist(),
                "link_distances_m": num(f.link_distances),
                "sigma": num(f.sigma),
                "f_r": num(f.f_r),
                "u": num(f.u),
            }
            for f in self.frames
        ]
        return doc

    def write_json(self, path: str | Path) -> Path:
        """Write :meth:`to_json_dict` to ``path``."""
        from .._cli_checks import write_json

        return write_json(path, self.to_json_dict(), indent=1)


def _columns(robot: Robot, names: tuple[str, ...]) -> tuple[list[int], list[str]]:
    where = {n: i for i, n in enumerate(names)}
    missing = [j for j in robot.joint_names if j not in where]
    if missing:
        raise BagError(
            f"the joint states have no position for {missing} of robot {robot.name!r}; their "
            f"names: {list(names)}; model joints: {robot.joint_names}"
        )
    return [where[j] for j in robot.joint_names], [n for n in names if n not in robot.joint_names]


def camera_of(
    recording: Recording,
    robot: Robot,
    *,
    camera_pose: pin.SE3 | None = None,
    camera_frame: str | None = None,
    base_frame: str | None = None,
    near: float = 0.8,
    far: float = 4.0,
) -> DepthCamera:
    """The :class:`DepthCamera` of a recording: its intrinsics and T_base_camera (given, or
    looked up in the recording's transforms from ``base_frame`` (default the robot's root
    link) to ``camera_frame`` (default the camera info's, else the images' frame id)).

    Raises:
        BagError: a distorted camera, frames of another size than the camera info, no
            transform chain.
    """
    info = recording.camera
    info.check_undistorted()
    if not len(recording.frames):
        raise BagError("the recording has no depth frame")
    first_two = list(itertools.islice(iter(recording.frames), 2))
    if camera_pose is None:
        frame = camera_frame or info.frame_id or first_two[0].frame_id
        if not frame:
            raise BagError("the recording names no camera frame; give --camera-frame or a pose")
        camera_pose = lookup(recording.transforms, base_frame or base_frame_of(robot), frame)
    dt = np.diff([float(f.stamp_ns) for f in first_two])
    rate = 1e9 / float(dt[0]) if len(dt) and dt[0] > 0 else 30.0
    return DepthCamera(info.width, info.height, info.fx, info.fy, info.cx, info.cy,
                       camera_pose, near, far, rate)  # fmt: skip


class RecordedSensing:
    """The recording as a sensing strategy of :func:`hrica.runner.run` (step 2 of the module
    docstring): ``poll(t, q)`` processes the frames stamped up to t, each at its own stamp
    with θ(t_c) from the recorded joint states (the q the runner passes is not used), and
    evaluates the controller at θ(t_c) for the per-frame record."""

    def __init__(self, recording, robot, camera, js_t, js_q, *, t0_ns, max_joint_gap,
                 filter, distance, dt, progress=None) -> None:  # fmt: skip
        self.robot, self.js_t, self.js_q = robot, js_t, js_q
        self.t0_ns, self.max_joint_gap, self.progress = t0_ns, max_joint_gap, progress
        self.camera = camera
        self.total = len(recording.frames)
        self.images = iter(enumerate(recording.frames))
        self.next: tuple[int, Any] | None = next(self.images, None)
        self.perception = Perception(robot, camera, method=filter)
        # fed as the replay advances: every state up to the frame and the first one after it,
        # so θ(t_c) is interpolated between the same two states as with the whole history
        self.history = JointHistory(robot.nq, capacity=256)
        self.fed = 0
        self.controller = AvoidanceController(robot, distance=distance, dt=dt)  # type: ignore[arg-type]
        self.state = RobotState(robot)
        self.links = [li.name for li in self.controller.field.calculator(self.state).links]
        self.dropped = {"out_of_order": 0, "no_joint_state": 0}
        self.frames: list[ShadowFrame] = []
        self.last = -np.inf

    def seconds(self, stamp_ns: int) -> float:
        return (stamp_ns - self.t0_ns) * 1e-9

    def poll(self, t: float, q: NDArray[np.float64]) -> list[Any]:
        from ..runner import Frame

        out = []
        while self.next is not None and self.seconds(self.next[1].stamp_ns) <= t:
            k, img = self.next
            self.next = next(self.images, None)
            res = self._process(k, img)
            if res is not None:
                n_pix = int(np.prod(self.camera.shape))
                out.append(Frame(
                    res.stamp, list(res.obstacles), n_pixels=n_pix, n_invalid=res.n_invalid,
                    n_blank=res.n_no_measurement, n_out_of_range=res.n_out_of_range, result=res,
                ))  # fmt: skip
            if self.progress is not None:
                self.progress(k + 1, self.total)
        return out

    def _process(self, k: int, img: Any) -> Any:
        t, js_t = self.seconds(img.stamp_ns), self.js_t
        if t <= self.last:
            self.dropped["out_of_order"] += 1
            return None
        i = int(np.searchsorted(js_t, t))  # the joint states are in time order
        near = min(abs(js_t[i] - t) if i < len(js_t) else np.inf, t - js_t[i - 1] if i else np.inf)
        if near > self.max_joint_gap:
            self.dropped["no_joint_state"] += 1
            return None
        cam = self.camera
        if img.depth.shape != cam.shape:
            raise BagError(
                f"depth frame {k} (stamp {img.stamp_ns} ns) is {img.depth.shape[1]}×"
                f"{img.depth.shape[0]}; the camera info says {cam.width}×{cam.height}"
            )
        while self.fed < len(js_t) and (self.fed == 0 or js_t[self.fed - 1] <= t):
            self.history.append(js_t[self.fed], self.js_q[self.fed])
            self.fed += 1
        self.last = t
        t_start = time.perf_counter()
        self.perception.depth_scale = img.depth_scale  # uint16 mm or float metres
        res = self.perception.process(img.depth, t, self.history)
        ms = (time.perf_counter() - t_start) * 1e3
        obstacles = list(res.obstacles)
        self.state.update(res.q)
        step = self.controller.step(self.state, hold(self.state), obstacles)
        assert step.field is not None and step.repulsion is not None
        self.frames.append(ShadowFrame(
            img.stamp_ns, t, res.q.copy(), len(obstacles),
            np.array([o.centroid for o in obstacles]).reshape(-1, 3),
            np.array([len(o.points) for o in obstacles], dtype=np.int64),
            step.field.distances.nearest_in_range(), step.field.sigma.copy(),
            step.repulsion.f_r.copy(), step.u.copy(), ms,
        ))  # fmt: skip
        return res


def hold(state: RobotState) -> ReferenceSample:
    """The reference of shadow mode: the end-effector pose at the state's θ, at rest."""
    return ConstantPose(state.ee_position, state.ee_rotation).sample(0.0)


class _HoldRecorded:
    """``sample(t)``: the end-effector pose at the recorded θ(t) (a cycle's own θ)."""

    def __init__(self, robot: Robot, js_t: NDArray, js_q: NDArray) -> None:
        self.js_t, self.js_q = js_t, js_q
        self.state = RobotState(robot)

    def sample(self, t: float) -> ReferenceSample:
        i = min(int(np.searchsorted(self.js_t, t)), len(self.js_t) - 1)
        self.state.update(self.js_q[i])
        return hold(self.state)


class ShadowDriver:
    """The robot strategy of shadow mode: cycles at the recorded joint-state stamps with the
    recorded θ; the command is logged, never sent or integrated."""

    realtime = False

    def __init__(self, js_t: NDArray, js_q: NDArray) -> None:
        self.js_t, self.js_q = js_t, js_q

    def drive(self, scenario: Any, loop: Any) -> dict[str, float | int]:
        for k, (t, q) in enumerate(zip(self.js_t, self.js_q, strict=True)):
            loop.command(k, float(t), q)
            if loop.sent(k, float(t), False) is False:
                break
        return {}


def replay(
    recording: Recording,
    robot: Robot,
    *,
    camera: DepthCamera | None = None,
    camera_pose: pin.SE3 | None = None,
    camera_frame: str | None = None,
    base_frame: str | None = None,
    max_joint_gap: float = MAX_JOINT_GAP_S,
    filter: str = "exact",
    distance: str = "exact",
    progress: Any = None,
    observer: Any = None,
) -> ReplayResult:
    """Replay ``recording`` in shadow mode (see the module docstring): the control loop is
    :func:`hrica.runner.run` with :class:`RecordedSensing` and :class:`ShadowDriver`.

    Args:
        recording: The recorded run.
        robot: The robot of the recording.
        camera: The camera to use as it is; default :func:`camera_of` the recording with
            ``camera_pose`` / ``camera_frame`` / ``base_frame``.
        max_joint_gap: A frame needs a joint state within this time of its stamp [s].
        filter: Robot-body filter of the perception. distance: Link distance method.
        progress: Called with (frames done, frames total), if given.
        observer: An observer of the runner's cycles (e.g. :class:`~hrica.viz.ExperimentView`
            for ``--meshcat`` / ``--record``).

    Raises:
        BagError: joint names that do not match the model, a distorted camera, no extrinsics.
    """
    from ..runner import run
    from ..scenarios import Scenario

    cols, ignored = _columns(robot, recording.joints.names)
    t0 = recording.t0_ns
    js_t = (recording.joints.stamps_ns.astype(np.int64) - t0) * 1e-9
    js_q = np.asarray(recording.joints.positions, dtype=float)[:, cols]
    keep = np.ones(len(js_t), dtype=bool)
    last = -np.inf
    for i, t in enumerate(js_t):
        if t < last:
            keep[i] = False
        else:
            last = t
    js_t, js_q = js_t[keep], js_q[keep]
    if not len(js_t):
        raise BagError("the recording has no joint state")
    cam = camera or camera_of(recording, robot, camera_pose=camera_pose,
                              camera_frame=camera_frame, base_frame=base_frame)  # fmt: skip
    dt = float(np.median(np.diff(js_t))) if len(js_t) > 1 else 1.0 / 500.0
    dt = dt if dt > 0 else 1.0 / 500.0
    sensing = RecordedSensing(recording, robot, cam, js_t, js_q, t0_ns=t0,
                              max_joint_gap=max_joint_gap, filter=filter, distance=distance,
                              dt=dt, progress=progress)  # fmt: skip
    first = sensing.seconds(recording.frames[0].stamp_ns)
    j0 = int(np.searchsorted(js_t, first, side="left"))  # the loop starts at the first frame
    steps = len(js_t) - j0
    u_max = robot.velocity_limit
    counts: dict[str, Any] = {"steps": steps, "over_limits": 0, "nonfinite": 0, "max_f_r": 0.0}
    min_d = np.full(len(sensing.links), np.inf)
    if steps:
        scenario = Scenario(
            robot, _HoldRecorded(robot, js_t, js_q), start=js_q[j0], fixtures=(),
            cameras=(cam,), duration_s=steps / (1.0 / dt), control_rate_hz=1.0 / dt,
            sensor_rate_hz=cam.rate, perception_latency_s=0.0, name="replay",
        )  # fmt: skip
        controller = AvoidanceController(robot, distance=distance, dt=dt)  # type: ignore[arg-type]
        result = run(scenario, controller=controller, sensing=sensing,
                     observers=() if observer is None else (observer,),
                     robot=ShadowDriver(js_t[j0:], js_q[j0:]))  # fmt: skip
        log = result.log
        counts["steps"] = len(log.t)
        counts["nonfinite"], counts["over_limits"] = command_violations(log.u, u_max)
        counts["max_f_r"] = float(np.nanmax(log.f_r_norm, initial=0.0))
        min_d = log.link_distance.min(axis=0, initial=np.inf)
    sensing.poll(np.inf, js_q[-1])  # frames after the last joint state (within the gap)
    counts.update(
        frames=sensing.total, dropped=sensing.dropped, joint_states=int(keep.size),
        joint_states_out_of_order=int((~keep).sum()), ignored_joint_names=ignored,
        min_link_distance=min_d,
    )  # fmt: skip
    return ReplayResult(sensing.frames, sensing.links, counts, cam)
