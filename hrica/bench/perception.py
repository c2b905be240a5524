r"""``hrica bench perception``: speed and accuracy of the perception pipeline (paper §V).

The frames come from the synthetic Kinect v1 (:mod:`hrica.scene`) at the paper's placement
(2.25 m in front of the robot, 0.96 m high), with the DIA10 at home and a person walking to
the working area in front of it and standing there (:class:`~hrica.scene.WalkToward`), the
noise model on. Per resolution:

* **Speed** — every stage of :class:`~hrica.perception.Perception` (the headline uses the
  paper's spheres, the pipeline's default and its costliest filter; η_lim = 0.6 m, 2 cm
  octrees) over ``repeats`` distinct frames: medians and p99 [ms]; the totals and stages of
  every filter (``"exact"`` is the experiments' default) are in ``by_method_*``. Each result
  is dropped before the next frame, as in the control loop. With the compiled kernels the
  workspace test runs inside the back-projection pass, so ``back_project`` includes it and
  ``workspace_crop`` is only the bookkeeping. The same frames through the numpy paths
  (compiled kernels off; and without the tile culling of the body filter) are the same-run
  baselines. The 1-minute load average is recorded: the machine is shared.
  Targets on the 2-core machine: total median ≤ 5 ms at 320×240, ≤ 15 ms at 640×480.
* **Accuracy** of each self-filter (spheres, capsules, exact Coal geometry) from the
  per-pixel ground truth: the fraction of robot-labelled points that are not removed as the
  robot (*leaked*), and the fraction of human-labelled points removed as the robot. Three
  cases: the arm at rest; every joint moving at 1 rad/s with the configuration interpolated
  at the capture time (*aligned*); and the same motion filtered with the latest
  configuration, one frame period (33 ms) after the capture (*latest*); and a person
  reaching a hand to ≈ 1 cm of the robot's arm (*reach*: human points at risk).

The JSON contract: ``{"perception": {"320x240": {"total_median_ms", "stages_median_ms":
{stage: ms}, "filters": {"spheres" | "capsules" | "exact": {"robot_points_leaked_fraction",
"human_points_removed_fraction", ...}}, ...}, "640x480": {...}}}``.
"""

from __future__ import annotations

import os
import time
from collections.abc import Sequence

import numpy as np

from .. import fast
from .._realtime import keep_freed_memory, limit_blas_threads
from .._validation import positive_int
from ..exceptions import InvalidParameterError
from ..perception.camera import DepthCamera
from ..perception.joint_history import JointHistory
from ..perception.pipeline import ROBOT_REMOVED, STAGES, Perception
from ..robots.registry import load_robot
from ..scene.kinect import KinectNoise, SyntheticKinect
from ..scene.labels import HUMAN, ROBOT
from ..scene.motions import ReachArm, WalkToward
from ..scene.scene import Scene

__all__ = ["PERCEPTION_TARGETS_MS", "format_perception_table", "run_perception_bench"]

#: Total median targets [ms] per resolution (the issue's, for this 2-core machine).
PERCEPTION_TARGETS_MS = {"320x240": 5.0, "640x480": 15.0}

_METHODS = ("spheres", "capsules", "exact")
_JOINT_RATE = 500.0  # joint history sampling [Hz], the paper's control rate
_WARM_UP_FRAMES = 10  # untimed frames before each timed run (the allocator settles)


def _frame_times(walk: WalkToward, n: int) -> np.ndarray:
    """``n`` capture times from the last second of the approach to the end of the dwell."""
    t_arrive, t_leave = walk.keyframes[1].t, walk.keyframes[2].t
    return np.linspace(t_arrive - 1.0, t_leave, n)


def _filter_stats(result, labels: np.ndarray) -> dict[str, float]:
    lab = labels.reshape(-1)[result.pixels]
    rob, hum = lab == ROBOT, lab == HUMAN
    removed = result.fate == ROBOT_REMOVED
    return {
        "robot_points": int(rob.sum()),
        "human_points": int(hum.sum()),
        "robot_leaked": int((rob & ~removed).sum()),
        "human_removed": int((hum & removed).sum()),
    }


def _fractions(acc: dict[str, int]) -> dict[str, float]:
    return {
        "robot_points_leaked_fraction": acc["robot_leaked"] / max(acc["robot_points"], 1),
        "human_points_removed_fraction": acc["human_removed"] / max(acc["human_points"], 1),
        "robot_points": acc["robot_points"],
        "human_points": acc["human_points"],
    }


def _accumulate(stats: list[dict[str, int]]) -> dict[str, int]:
    return {k: int(sum(s[k] for s in stats)) for k in stats[0]}


def _bench_resolution(resolution: str, repeats: int, seed: int, accuracy_frames: int) -> dict:
    robot = load_robot("dia10_left")
    walk = WalkToward()
    scene = Scene.paper(robot, [walk])
    cam = DepthCamera.kinect_v1(resolution)
    kinect = SyntheticKinect(cam, KinectNoise(), seed=seed)

    times = _frame_times(walk, repeats)
    render_s, frames = [], []
    for t in times:
        t0 = time.perf_counter()
        frames.append(kinect.render(scene, float(t)))
        render_s.append(time.perf_counter() - t0)

    def run(per: Perception) -> tuple[list[dict[str, float]], list[tuple[int, int, int]]]:
        """Timings and (points, kept points, obstacles) per frame.

        Each result is dropped before the next frame, as in the control loop (keeping every
        result alive would time fresh-memory page faults, not the pipeline).
        """
        for f in frames[:_WARM_UP_FRAMES]:  # compiled kernels loaded, allocator in steady state
            per.process(f.depth, f.stamp, f.q)
        per.tracker.reset()
        timings, counts = [], []
        for f in frames:
            o = per.process(f.depth, f.stamp, f.q)
            timings.append(o.timings_ms)
            counts.append((len(o.points), int(o.kept.sum()), len(o.obstacles)))
            del o
        return timings, counts

    main_t, main_out = run(Perception(robot, cam, method="spheres"))
    compiled = fast.enabled()
    with fast.disabled():  # the same-run baseline: the numpy paths (same results)
        base_t, _ = run(Perception(robot, cam, method="spheres"))
        untiled_t, _ = run(Perception(robot, cam, method="spheres", tile=0))
    by_method, by_method_stages = {}, {}
    for m in _METHODS:
        tm, _ = run(Perception(robot, cam, method=m))
        by_method[m] = float(np.median([t["total"] for t in tm]))
        by_method_stages[m] = {s: float(np.median([t[s] for t in tm])) for s in STAGES}

    total = np.array([t["total"] for t in main_t])
    base_total = np.array([t["total"] for t in base_t])
    untiled_total = np.array([t["total"] for t in untiled_t])

    # accuracy: at rest (the frames above) and with the arm moving at 1 rad/s
    acc_idx = np.linspace(0, len(frames) - 1, min(accuracy_frames, len(frames))).astype(int)
    qdot = np.ones(robot.nq)
    latency = 1.0 / cam.rate
    moving = []
    for i in acc_idx:
        t = frames[i].stamp
        q_t = robot.q_home  # every joint at 1 rad/s, passing q_home at the capture time
        hist = JointHistory(robot.nq, capacity=int(_JOINT_RATE * 0.5))
        t_motion = np.arange(t - 0.2, t + latency + 1e-9, 1.0 / _JOINT_RATE)
        for tj in t_motion:
            hist.append(tj, q_t + qdot * (tj - t))
        frame = kinect.render(scene, t, hist.at(t))
        moving.append((frame, hist))
    # a person reaching a hand to ≈ 1 cm of the robot's arm (human points at risk)
    reach = ReachArm(position=(1.05, -0.1), arm="left", target=(0.816, 0.656))
    reach_scene = Scene.paper(robot, [reach])
    reach_frames = [
        kinect.render(reach_scene, float(t))
        for t in np.linspace(0.8, 2.0, min(accuracy_frames, len(frames)))
    ]
    filters: dict[str, dict] = {}
    for m in _METHODS:
        rest = Perception(robot, cam, method=m)
        aligned = Perception(robot, cam, method=m)
        latest = Perception(robot, cam, method=m, align_capture_time=False)
        s_rest = [
            _filter_stats(rest.process(frames[i].depth, frames[i].stamp, frames[i].q),
                          frames[i].labels)
            for i in acc_idx
        ]  # fmt: skip
        s_al = [_filter_stats(aligned.process(f.depth, f.stamp, h), f.labels) for f, h in moving]
        s_la = [_filter_stats(latest.process(f.depth, f.stamp, h), f.labels) for f, h in moving]
        entry = _fractions(_accumulate(s_rest))
        entry["moving_1rad_s_aligned"] = _fractions(_accumulate(s_al))
        entry["moving_1rad_s_latest"] = _fractions(_accumulate(s_la))
        per = Perception(robot, cam, method=m)
        entry["reach"] = _fractions(
            _accumulate([_filter_stats(per.process(f.depth, f.stamp, f.q), f.labels)
                         for f in reach_frames])
        )  # fmt: skip
        filters[m] = entry

    stages = {s: float(np.median([t[s] for t in main_t])) for s in STAGES}
    target = PERCEPTION_TARGETS_MS.get(resolution)
    med = float(np.median(total))
    return {
        "total_median_ms": med,
        "total_p99_ms": float(np.percentile(total, 99)),
        "stages_median_ms": stages,
        "stages_p99_ms": {s: float(np.percentile([t[s] for t in main_t], 99)) for s in STAGES},
        "filters": filters,
        "method": "spheres",
        "by_method_total_median_ms": by_method,
        "by_method_stages_median_ms": by_method_stages,
        "compiled_kernels": compiled,
        "numpy_total_median_ms": float(np.median(base_total)),
        "numpy_untiled_total_median_ms": float(np.median(untiled_total)),
        "speedup_vs_numpy": float(np.median(base_total) / med) if med > 0 else float("nan"),
        "load_average_1min": float(os.getloadavg()[0]) if hasattr(os, "getloadavg") else None,
        "render_median_ms": float(np.median(render_s) * 1e3),
        "frames": len(frames),
        "points_median": float(np.median([c[0] for c in main_out])),
        "kept_points_median": float(np.median([c[1] for c in main_out])),
        "obstacles_median": float(np.median([c[2] for c in main_out])),
        "target_total_median_ms": target,
        "meets_target": None if target is None else bool(med <= target),
    }


def run_perception_bench(
    resolutions: Sequence[str] = ("320x240", "640x480"),
    repeats: int = 30,
    seed: int = 0,
    accuracy_frames: int = 5,
    occlusion: bool = False,
) -> dict:
    """Run the perception benchmark; return ``{"perception": {resolution: {...}}}``.

    With ``occlusion`` also ``{"occlusion": ...}``: the shadows and several cameras in the
    walk-across (:func:`~hrica.bench.occlusion.run_occlusion_bench`; ``hrica bench
    perception`` runs it).

    Args:
        resolutions: Kinect v1 modes (``"320x240"``, ``"640x480"``).
        repeats: Frames timed per resolution (distinct frames of the scenario).
        seed: Seed of the Kinect noise.
        accuracy_frames: Frames per case for the filter accuracy.

    Raises:
        InvalidParameterError: unknown resolution or repeats < 1.
    """
    positive_int(repeats, "repeats")
    for r in resolutions:
        if r not in PERCEPTION_TARGETS_MS:
            raise InvalidParameterError(
                f"unknown resolution {r!r}; valid: {', '.join(PERCEPTION_TARGETS_MS)}"
            )
    blas = limit_blas_threads(1)  # at run time: numpy (and its OpenBLAS) is loaded already
    heap = keep_freed_memory()
    out: dict = {
        "perception": {
            r: _bench_resolution(r, int(repeats), int(seed), int(accuracy_frames))
            for r in resolutions
        },
        "blas": blas,
        "heap": heap,
    }
    if occlusion:
        from .occlusion import run_occlusion_bench

        out["occlusion"] = run_occlusion_bench(cost_frames=int(repeats))
    return out


def format_perception_table(result: dict) -> str:
    """A plain-text table of :func:`run_perception_bench`'s result."""
    res = result["perception"]
    lines = [result[k] for k in ("blas", "heap") if k in result]
    for r, d in res.items():
        tgt = d.get("target_total_median_ms")
        ok = ""
        if tgt is not None:
            ok = f" (target ≤ {tgt:.0f} ms: {'met' if d['meets_target'] else 'NOT met'})"
        lines.append(
            f"perception {r}: total median {d['total_median_ms']:.2f} ms, "
            f"p99 {d['total_p99_ms']:.2f} ms{ok}"
        )
        lines.append(
            f"  {d['frames']} frames, {d['points_median']:.0f} points, "
            f"{d['kept_points_median']:.0f} kept, {d['obstacles_median']:.0f} obstacles; "
            f"compiled kernels {'on' if d['compiled_kernels'] else 'off'}; numpy path "
            f"{d['numpy_total_median_ms']:.2f} ms (×{d['speedup_vs_numpy']:.2f}), untiled "
            f"{d['numpy_untiled_total_median_ms']:.2f} ms; render {d['render_median_ms']:.1f} ms; "
            f"load {d['load_average_1min']}"
        )
        lines.append("  stage              median ms    p99 ms")
        for s, v in d["stages_median_ms"].items():
            lines.append(f"  {s:<18} {v:9.3f} {d['stages_p99_ms'][s]:9.3f}")
        lines.append(
            "  filter     total ms   leaked(rest)  human rm(rest)  "
            "leaked(1 rad/s aligned)  leaked(1 rad/s latest)  human rm(reach)"
        )
        for m, f in d["filters"].items():
            lines.append(
                f"  {m:<9} {d['by_method_total_median_ms'][m]:9.2f} "
                f"{f['robot_points_leaked_fraction']:13.5f} "
                f"{f['human_points_removed_fraction']:15.5f} "
                f"{f['moving_1rad_s_aligned']['robot_points_leaked_fraction']:24.5f} "
                f"{f['moving_1rad_s_latest']['robot_points_leaked_fraction']:23.5f} "
                f"{f['reach']['human_points_removed_fraction']:16.5f}"
            )
    if "occlusion" in result:
        from .occlusion import format_occlusion_table

        lines.append(format_occlusion_table(result["occlusion"]))
    return "\n".join(lines)
