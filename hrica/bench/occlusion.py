r"""The occlusion part of ``hrica bench perception``: shadows and several cameras (issue 13).

Scenario: the issue's walk-across — a person walking past the front of the DIA10 at
x = 1.15 m (:class:`~hrica.scene.KeyframedWalk` ``[(0, 1.15, −1.2), (6.4, 1.15, 2.0),
(7.4, 1.15, 2.0)]``), the arm still at the start of Experiment 1, the synthetic Kinect v1 at
320×240 (exact depth for the error, the noise model on for the cost) with the camera presets
of :mod:`hrica.scene.cameras`.

* **Error** — per frame (30 Hz over the walk), the perceived closest link–obstacle distance
  (Coal, η_lim = 0.6 m cutoff; η_lim when nothing is in range) minus the true closest
  distance between the robot's and the person's capsules, over the frames where the true
  distance is below η_lim: ``perceived_distance_error_max_m``, ``_p99_m`` and the fraction
  of frames optimistic by more than one octree cell (2 cm). Positive = optimistic.
* **Volume** — over those frames, means (and the max of the first) of: the occupied volume
  [m³] (distinct 2 cm cells of the kept points and of every shadow cell, the interior cells
  the octrees leave out included; all within η_lim + a half-diagonal of the robot, the same
  region for every camera set); the shadow alone (shadow cells without a measured point);
  the fraction of the person's cells in that region (centre inside the person's capsules)
  that are occupied (*covered*; 1 = nothing of the person is left free), mean and min; and
  the *excess*, the occupied volume outside the person.
* **Volume, like for like** (``"to_limit"``) — one camera against two is only a fair
  comparison when neither assumes a thickness: with the default 0.3 m shadow one camera
  leaves whatever is hidden deeper free (its shadow holds ≈ 2/3 of the person), and a second
  camera adds exactly that hidden space. So the comparison runs with every shadow to the
  workspace limit (``shadow_depth_m = inf``): then a cell is blocked only if it is hidden
  from every camera that has it in view (the second camera's free-space observations bound
  each shadow), and two cameras must block less than one. Reported per camera set: mean and
  max volume over the frames, coverage, and the fraction of frames in which the set blocks
  no more than one camera (``frames_not_above_one_camera_fraction``; < 1 where the person is
  at the edge of the first view: one camera treats what it cannot see as free). Per frame
  sound: in the region the first camera judges (cells it blocks or saw free, by the
  clearing rule) the fused set holds no shadow cell it saw free, so no more volume than
  one camera (``in_first_view_*``, with the shadow cells seen free: 0, and measured ones).
* **Cost** — total pipeline time per frame, medians over the frames of the second around
  the closest approach, for the paper's perception (one camera, no shadows: the baseline),
  shadows with one camera, and shadows with two; also without shadows but with the
  occlusion profile's workspace (reach + η_lim: the paper's crops this person), which isolates
  the shadows' own cost; and shadows with the static background learned as the ssm/evade
  profiles learn it (:class:`~hrica.perception.Background`, frames of the empty room: the
  room's points leave before the self-filter); all in the same run, interleaved frame by
  frame so that the machine's load hits each alike; ratios to the baseline. Beside the wall
  time, the process CPU time of the same calls (``cpu_median_ms``): on the loaded 2-core machine a
  frame waits for a CPU (tens of involuntary context switches per frame, no voluntary ones,
  no page faults, one thread), so the wall time there measures the load, the CPU time the
  work.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Sequence

import numpy as np

from ..avoidance.link_distances import LinkDistanceCalculator
from ..geometry import capsule_distances
from ..perception.accuracy import perceived_distance_error
from ..perception.background import Background
from ..perception.fusion import seen_free
from ..perception.pipeline import Perception
from ..perception.workspace import Workspace
from ..robots.registry import load_robot
from ..runner.sensing import BACKGROUND_FRAMES
from ..scenarios.paper import experiment_start
from ..scene.cameras import camera_presets
from ..scene.kinect import KinectNoise, SyntheticCameras
from ..scene.motions import KeyframedWalk
from ..scene.scene import Scene
from ..state import RobotState

__all__ = ["OCCLUSION_TARGETS_MS", "WALK_ACROSS", "format_occlusion_table", "run_occlusion_bench"]

#: The issue's walk-across keyframes (t [s], x [m], y [m]).
WALK_ACROSS = [(0.0, 1.15, -1.2), (6.4, 1.15, 2.0), (7.4, 1.15, 2.0)]

#: Cost targets [ms] (the issue's): one camera with shadows, two cameras with shadows.
OCCLUSION_TARGETS_MS = {"one_camera": 6.0, "two_cameras": 10.0}

_ETA = 0.6
_RES = 0.02


def _keys(cells: np.ndarray) -> np.ndarray:
    """One int64 key per integer cell (N, 3) (|k| < 2²⁰ per axis)."""
    c = cells.astype(np.int64) + (1 << 20)
    return (c[:, 0] << 42) | (c[:, 1] << 21) | c[:, 2]


def _cells(keys: np.ndarray) -> np.ndarray:
    """The integer cells (N, 3) of :func:`_keys`."""
    m = (1 << 21) - 1
    return np.stack([keys >> 42, (keys >> 21) & m, keys & m], axis=1) - (1 << 20)


def _in_first_view(occupied, shadow_only, first, per, frames) -> tuple[int, int, int]:
    """Cells of a fused set where the first camera judges (it blocks them: ``first``, or saw
    them free), and its shadow / measured cells the first camera saw free (shadow: none)."""
    extra = np.setdiff1d(occupied, first)
    dt = max(abs(f.stamp - frames[0].stamp) for f in frames[1:])
    cam = per.cameras[0]
    free = seen_free(
        (_cells(extra) + 0.5) * _RES, 0.5 * _RES + per.clear_speed * dt, cam,
        cam.depth_in_metres(frames[0].depth), per.clear_noise_m, per.clear_pixel_margin,
    )  # fmt: skip
    n_shadow_free = int(np.isin(extra[free], shadow_only).sum())
    in_view = len(occupied) - len(extra) + int(free.sum())
    return in_view, n_shadow_free, int(free.sum()) - n_shadow_free


def _occupied(res) -> tuple[np.ndarray, np.ndarray]:
    """Keys of the occupied cells of a frame: the kept points' cells and every shadow cell
    (also the interior ones the octrees leave out), and of the shadow cells alone."""
    kept = np.floor(res.points[res.kept] / _RES)
    shadow = np.floor(np.asarray(res.shadow).reshape(-1, 3) / _RES)
    k_kept, k_shadow = _keys(kept), _keys(shadow)
    return np.union1d(k_kept, k_shadow), np.setdiff1d(k_shadow, k_kept)


def _person_cells(walk: KeyframedWalk, t: float, per: Perception, q: np.ndarray) -> np.ndarray:
    """Keys of the 2 cm cells whose centre is inside the person's capsules and within
    η_lim + a half-diagonal of the robot (the region where shadow cells are kept)."""
    ha, hb = walk.model.segments(walk.pose(t))
    rad = np.asarray(walk.model.radii, dtype=np.float64)
    lo = np.floor((np.minimum(ha, hb).min(axis=0) - rad.max()) / _RES)
    hi = np.ceil((np.maximum(ha, hb).max(axis=0) + rad.max()) / _RES)
    axes = [np.arange(lo[j], hi[j] + 1) for j in range(3)]
    ks = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    c = (ks + 0.5) * _RES
    inside = np.zeros(len(c), dtype=bool)
    for a, b, r in zip(ha, hb, rad, strict=True):
        u = b - a
        s = np.clip(((c - a) @ u) / max(float(u @ u), 1e-12), 0.0, 1.0)
        inside |= np.linalg.norm(c - a - s[:, None] * u, axis=1) <= r
    near = per.body.classify(c, q, per.eta_lim + per.half_diagonal)[1]
    return _keys(ks[inside & near])


def _with_background(robot, rig: SyntheticCameras, q: np.ndarray) -> Perception:
    """The ssm/evade profiles' perception of ``rig``: shadows and the static background,
    learned from :data:`~hrica.runner.sensing.BACKGROUND_FRAMES` frames of the empty room
    (their own noise stream, as :class:`~hrica.runner.KinectSensing` learns it)."""
    per = Perception(robot, rig.cameras, method="exact", occlusion=True)
    empty = SyntheticCameras(rig.cameras, KinectNoise(), seed=7919)
    frames = [empty.render(Scene.paper(robot, []), 0.0, q) for _ in range(BACKGROUND_FRAMES)]
    per.background = tuple(
        Background.learn(cam, [f[k].depth for f in frames], per.body, q)
        for k, cam in enumerate(rig.cameras)
    )
    return per


def run_occlusion_bench(
    camera_sets: Sequence[str] = ("front", "front,side", "front,top"),
    *,
    rate_hz: float = 30.0,
    cost_frames: int = 30,
) -> dict:
    """Error, volume and cost of the occlusion-aware perception in the walk-across.

    Args:
        camera_sets: Camera preset lists (``"front,side"``); the first must be one camera.
        rate_hz: Frame rate of the error sweep [Hz].
        cost_frames: Frames timed per configuration (around the closest approach).

    Returns:
        ``{"error": {cameras: {"off" | "on" | "to_limit": {...}}}, "cost": {...}}``.
    """
    robot = load_robot("dia10_left")
    walk = KeyframedWalk(WALK_ACROSS)
    scene = Scene.paper(robot, [walk])
    q = experiment_start(1, robot)
    state = RobotState(robot, q)
    caps = state.capsules()
    ra = np.array([c.a for c in caps])[:, None]
    rb = np.array([c.b for c in caps])[:, None]
    rr = np.array([c.radius for c in caps])[:, None]
    times = np.arange(0.0, WALK_ACROSS[-1][0], 1.0 / rate_hz)
    true = []
    for t in times:
        ha, hb = walk.model.segments(walk.pose(float(t)))
        d = capsule_distances(ra, rb, rr, ha[None], hb[None], walk.model.radii[None])
        true.append(float(d.min()))
    true_a = np.array(true)
    near = true_a < _ETA

    error: dict[str, dict] = {}
    first_blocked: list[np.ndarray] = []  # the first set's cells per close frame, to limit
    for names in camera_sets:
        rig = SyntheticCameras(camera_presets(names), KinectNoise.off())
        frames = [rig.render(scene, float(t), q) for t in times]
        error[names] = {}
        for mode in ("off", "on", "to_limit"):
            occ = mode != "off"
            depth = math.inf if mode == "to_limit" else 0.3
            per = Perception(
                robot, rig.cameras, method="exact", occlusion=occ, shadow_depth_m=depth
            )
            calc = LinkDistanceCalculator(robot, _ETA)
            perceived, volume, shadow, covered, excess, view = [], [], [], [], [], []
            for t, fr, close in zip(times, frames, near, strict=True):
                res = per.process_views([(f.depth, f.stamp) for f in fr], q)
                perceived.append(calc.compute(state, res.obstacles).min_distance)
                if close:
                    occupied, shadow_only = _occupied(res)
                    if mode == "to_limit" and names == camera_sets[0]:
                        first_blocked.append(occupied)
                    elif mode == "to_limit" and first_blocked:
                        first = first_blocked[len(view)]
                        view.append(_in_first_view(occupied, shadow_only, first, per, fr))
                    person = _person_cells(walk, float(t), per, q)
                    volume.append(len(occupied) * _RES**3)
                    shadow.append(len(shadow_only) * _RES**3)
                    if len(person):
                        covered.append(np.isin(person, occupied).mean())
                    excess.append(len(np.setdiff1d(occupied, person)) * _RES**3)
            entry = perceived_distance_error(perceived, true_a, _ETA, _RES)
            entry["occupied_volume_mean_m3"] = float(np.mean(volume)) if volume else 0.0
            entry["occupied_volume_max_m3"] = float(np.max(volume)) if volume else 0.0
            entry["occupied_volume_per_frame_m3"] = [float(v) for v in volume]
            entry["shadow_volume_mean_m3"] = float(np.mean(shadow)) if shadow else 0.0
            entry["person_covered_fraction_mean"] = float(np.mean(covered)) if covered else 0.0
            entry["person_covered_fraction_min"] = float(np.min(covered)) if covered else 0.0
            entry["excess_volume_mean_m3"] = float(np.mean(excess)) if excess else 0.0
            if view:
                in_view, bad, measured = (np.array(c) for c in zip(*view, strict=True))
                entry["in_first_view_volume_per_frame_m3"] = (in_view * _RES**3).tolist()
                entry["in_first_view_volume_mean_m3"] = float(in_view.mean() * _RES**3)
                entry["in_first_view_shadow_cells_seen_free_max"] = int(bad.max())
                entry["in_first_view_measured_cells_seen_free_max"] = int(measured.max())
            error[names][mode] = entry
    one = error[camera_sets[0]]["to_limit"]["occupied_volume_per_frame_m3"]
    for names in camera_sets[1:]:
        entry = error[names]["to_limit"]
        two = entry["occupied_volume_per_frame_m3"]
        entry["frames_not_above_one_camera_fraction"] = float(
            np.mean(np.array(two) <= np.array(one) + 1e-12)
        )
        if "in_first_view_volume_per_frame_m3" in entry:  # one camera: all in its own view
            two = entry["in_first_view_volume_per_frame_m3"]
            entry["in_first_view_frames_not_above_one_camera_fraction"] = float(
                np.mean(np.array(two) <= np.array(one) + 1e-12)
            )

    # cost: noisy frames around the closest approach, configurations interleaved per frame
    t_close = float(times[int(np.argmin(true_a))])
    cost_times = np.linspace(t_close - 0.5, t_close + 0.5, cost_frames)
    two = next((c for c in camera_sets if "," in c), "front,side")
    rig1 = SyntheticCameras(camera_presets(camera_sets[0]), KinectNoise(), seed=1)
    rig2 = SyntheticCameras(camera_presets(two), KinectNoise(), seed=1)
    padded = Workspace.of_robot(robot, padding=_ETA)
    configs = {
        "baseline_no_shadows": (Perception(robot, rig1.cameras, method="exact"), rig1),
        "one_camera": (Perception(robot, rig1.cameras, method="exact", occlusion=True), rig1),
        "two_cameras": (Perception(robot, rig2.cameras, method="exact", occlusion=True), rig2),
        "two_cameras_no_shadows": (Perception(robot, rig2.cameras, method="exact"), rig2),
        "one_camera_background": (_with_background(robot, rig1, q), rig1),
        "two_cameras_background": (_with_background(robot, rig2, q), rig2),
        # the shadows' own cost: the same workspace (reach + η_lim), no shadows
        "one_camera_no_shadows_same_workspace": (
            Perception(robot, rig1.cameras, method="exact", workspace=padded),
            rig1,
        ),
    }
    rendered = {id(r): [r.render(scene, float(t), q) for t in cost_times] for r in (rig1, rig2)}
    ms: dict[str, list[float]] = {k: [] for k in configs}
    cpu: dict[str, list[float]] = {k: [] for k in configs}
    for per, rig in configs.values():  # warm up (compiled kernels loaded)
        for fr in rendered[id(rig)][:3]:
            per.process_views([(f.depth, f.stamp) for f in fr], q)
    for i in range(cost_frames):
        for k, (per, rig) in configs.items():
            fr = rendered[id(rig)][i]
            t0, c0 = time.perf_counter(), time.process_time()
            per.process_views([(f.depth, f.stamp) for f in fr], q)
            ms[k].append((time.perf_counter() - t0) * 1e3)
            cpu[k].append((time.process_time() - c0) * 1e3)
    med = {k: float(np.median(v)) for k, v in ms.items()}
    cpu_med = {k: float(np.median(v)) for k, v in cpu.items()}
    base = med["baseline_no_shadows"]
    cost = {
        "resolution": "320x240",
        "frames": cost_frames,
        "total_median_ms": med,
        "ratio_to_baseline": {k: v / base for k, v in med.items()},
        "cpu_median_ms": cpu_med,
        "cpu_ratio_to_baseline": {
            k: v / cpu_med["baseline_no_shadows"] for k, v in cpu_med.items()
        },
        "load_average_1min": float(os.getloadavg()[0]) if hasattr(os, "getloadavg") else None,
        "targets_ms": OCCLUSION_TARGETS_MS,
        "meets_target": {k: med[k] <= v for k, v in OCCLUSION_TARGETS_MS.items()},
        "two_cameras": two,
    }
    return {"error": error, "cost": cost}


def format_occlusion_table(result: dict) -> str:
    """Plain-text lines of :func:`run_occlusion_bench`'s result."""
    lines = ["occlusion (walk-across, exact depth): error = perceived − true, true < η_lim"]
    lines.append(
        "  cameras      shadows  err max m  err p99 m  optimistic>cell  volume m³  shadow m³"
        "  person covered mean/min  excess m³"
    )
    for cams, d in result["error"].items():
        for k, e in d.items():
            lines.append(
                f"  {cams:<12} {k:<7} {e['perceived_distance_error_max_m']:10.3f} "
                f"{e['perceived_distance_error_p99_m']:10.3f} "
                f"{e['perceived_distance_optimistic_fraction']:16.3f} "
                f"{e['occupied_volume_mean_m3']:10.4f} {e['shadow_volume_mean_m3']:10.4f} "
                f"{e['person_covered_fraction_mean']:14.3f}/{e['person_covered_fraction_min']:.3f}"
                f" {e['excess_volume_mean_m3']:10.4f}"
            )
    lines.append("  like for like, shadows to the workspace limit: volume mean / max m³, covered")
    for cams, d in result["error"].items():
        e = d["to_limit"]
        extra = e.get("frames_not_above_one_camera_fraction")
        lines.append(
            f"    {cams:<12} {e['occupied_volume_mean_m3']:.4f} / {e['occupied_volume_max_m3']:.4f}"
            f"  {e['person_covered_fraction_mean']:.3f}"
            + ("" if extra is None else f"  frames not above one camera {extra:.3f}")
        )
        if "in_first_view_volume_mean_m3" in e:
            lines.append(
                f"      in the first camera's view: {e['in_first_view_volume_mean_m3']:.4f} m³, "
                f"frames not above one camera "
                f"{e['in_first_view_frames_not_above_one_camera_fraction']:.3f}"
                f", shadow cells it saw free {e['in_first_view_shadow_cells_seen_free_max']} "
                f"(max), measured cells {e['in_first_view_measured_cells_seen_free_max']}"
            )
    c = result["cost"]
    lines.append(
        f"  cost {c['resolution']} (noise on, {c['frames']} frames, medians; load "
        f"{c.get('load_average_1min')}): wall ms ×ratio, CPU ms ×ratio"
    )
    for k, v in c["total_median_ms"].items():
        tgt = c["targets_ms"].get(k)
        ok = "" if tgt is None else f"  target ≤ {tgt:.0f} ms: {'met' if v <= tgt else 'NOT met'}"
        lines.append(
            f"    {k:<36} {v:7.2f} ×{c['ratio_to_baseline'][k]:.2f}   "
            f"{c['cpu_median_ms'][k]:7.2f} ×{c['cpu_ratio_to_baseline'][k]:.2f}{ok}"
        )
    return "\n".join(lines)
