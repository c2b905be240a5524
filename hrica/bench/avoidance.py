r"""Benchmark of one avoidance control cycle (``hrica bench avoidance``).

One cycle, at a configuration θ_t that moves slightly from cycle to cycle (a 500 Hz loop
whose obstacles are refreshed at 30 Hz, so the obstacles stay the same objects):

1. ``RobotState.update(θ_t)`` (FK, joint Jacobians, frame and geometry placements);
2. the distances of all movable dia10_left link capsules to the obstacles, with ∇η;
3. the link potential gradient σ (eq 16) and the end-effector repulsion f_r (eqs 19–21);
4. W from the joint limits (eqs 8–9), the damped J_w^† (eq 7) and
   u = J_w^† v_c + α (I − J_w^† J) W⁻¹ σ (eq 14) with v_c = [K_p e_p + ṗ_d + f_r; v_o]
   (eqs 13, 22), scaled into the joint limits.

Steps 2–4 are :meth:`hrica.control.AvoidanceController.step`, the call a user's loop makes
(regulation at the home pose).

Variants measured in the same run on the same cloud and trajectory:

- ``exact``: Coal octree distances, cutoff η_lim seeded and warm-started (the default);
- ``spheres``: the paper's sphere method (cKDTree of the points, built once per frame);
- ``ckdtree``: exact capsule distances over the raw points with a scipy ``cKDTree``
  (nearest points of samples along the capsule axis give an upper bound u; the points within
  u + δ/2 of the samples are the candidates; then exact point–segment distances);
- ``coal_unseeded``: Coal octree distances without the cutoff seed (:mod:`hrica.fast` off);
- ``exact_coal``: the ``exact`` cycle with :mod:`hrica.fast` off — every pair through Coal,
  as before the compiled cell search (the baseline of the speed-up, same run).

Timing: the four variants run in interleaved rounds (each round times a block of cycles of
every variant in turn, after an untimed warm-up of each), so that a disturbance of this shared
2-core machine falls on all of them and the ratios stay fair. Each round also times
``RobotState.update`` alone (pure Pinocchio C++, ≈ 4 µs in a tight loop on a quiet machine)
as a reference of the machine's speed during the run: a round whose reference is slow was
disturbed. Reported: median and p99 over all timed cycles, the
median of each round, and the targets of the issue (exact median ≤ 250 µs, p99 ≤ 1 ms, faster
than ``ckdtree``) with whether they were met.

The cloud is synthetic: 76,800 points (one 320×240 frame) sampled on the capsule surfaces of
a standing person about 0.4 m in front of the arm (not the perception module's Kinect model).
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Sequence

import numpy as np
from numpy.typing import NDArray

from .._realtime import limit_blas_threads
from .._validation import positive, positive_int
from ..exceptions import InvalidParameterError
from ..obstacles import Obstacle
from ..robots import load_robot
from ..robots.capsules import segment_of
from ..state import RobotState
from ._timing import interleaved_rounds, round_stats, stats_ns, time_each

__all__ = [
    "AVOIDANCE_TARGETS_US",
    "AVOIDANCE_TARGET_RATIOS",
    "format_avoidance_table",
    "human_cloud",
    "run_avoidance_bench",
]

# a standing person, feet at the origin, facing -x: (a, b, r) of each body capsule [m]
_BODY = (
    ((0.0, 0.0, 0.95), (0.0, 0.0, 1.45), 0.16),  # torso
    ((0.0, 0.0, 1.58), (0.0, 0.0, 1.70), 0.10),  # head
    ((0.0, 0.22, 1.42), (-0.25, 0.25, 1.15), 0.05),  # left arm, reaching forward
    ((0.0, -0.22, 1.42), (-0.05, -0.25, 1.00), 0.05),  # right arm
    ((0.0, 0.10, 0.05), (0.0, 0.10, 0.88), 0.07),  # left leg
    ((0.0, -0.10, 0.05), (0.0, -0.10, 0.88), 0.07),  # right leg
)
_ETA_LIM, _K, _ALPHA, _KP = 0.6, 5.0, -1e-2, 70.0

#: The targets of issue #15 for the exact cycle on this 2-core machine [µs], the speed-up over
#: the cKDTree baseline and the growth from 1 to 5 octree obstacles.
AVOIDANCE_TARGETS_US = {"exact_median_us": 150.0, "exact_p99_us": 600.0}
AVOIDANCE_TARGET_RATIOS = {"ckdtree_over_exact_min": 15.0, "obstacles_5_over_1_max": 2.5}


def human_cloud(n_points: int, position: Sequence[float], rng: np.random.Generator) -> NDArray:
    """``n_points`` points on the capsule surfaces of a standing person at ``position`` (feet).

    Points are spread over the body capsules in proportion to their lateral areas, shape
    (n_points, 3) [m].
    """
    if int(n_points) < len(_BODY):
        raise InvalidParameterError(f"n_points must be >= {len(_BODY)}, got {n_points!r}")
    pos = np.asarray(position, dtype=float)
    areas = np.array([np.linalg.norm(np.subtract(b, a)) * r for a, b, r in _BODY])
    counts = np.floor(areas / areas.sum() * n_points).astype(int)
    counts[0] += int(n_points) - counts.sum()
    out = []
    for (a, b, r), m in zip(_BODY, counts, strict=True):
        a, b = np.asarray(a) + pos, np.asarray(b) + pos
        axis = (b - a) / np.linalg.norm(b - a)
        d = rng.normal(size=(m, 3))
        d -= (d @ axis)[:, None] * axis
        d /= np.linalg.norm(d, axis=1)[:, None]
        out.append(a + rng.uniform(0.0, 1.0, (m, 1)) * (b - a) + r * d)
    return np.vstack(out)


def _ckdtree_distances(state, links, geoms, trees, obstacles, eta_lim):
    """Exact capsule–point distances with cKDTrees, as :class:`LinkDistances`."""
    from ..avoidance import LinkDistances

    n_l, n_o, n = len(links), len(obstacles), state.n
    dist = np.full((n_l, n_o), eta_lim)
    within = np.zeros((n_l, n_o), dtype=bool)
    p_l, p_o, nrm = np.zeros((n_l, n_o, 3)), np.zeros((n_l, n_o, 3)), np.zeros((n_l, n_o, 3))
    grads = np.zeros((n_l, n_o, n))
    for i, link in enumerate(links):
        a, b, r = segment_of(geoms[i], state.geometry_placement(link.geometry))
        ab = b - a
        den = float(ab @ ab)
        # samples s_j along the axis at spacing δ: every point within u of the segment is
        # within u + δ/2 of a sample, with u the smallest sample-to-point distance
        m = max(2, int(np.ceil(np.sqrt(den) / r)) + 1)
        samples = a + np.linspace(0.0, 1.0, m)[:, None] * ab
        half_step = 0.5 * np.sqrt(den) / (m - 1)
        for k, obs in enumerate(obstacles):
            near, _ = trees[k].query(samples, k=1, distance_upper_bound=eta_lim + r + half_step)
            u = float(near.min())
            if not np.isfinite(u):
                continue
            lists = trees[k].query_ball_point(samples, u + half_step)
            idx = np.unique(np.concatenate([np.asarray(c, dtype=np.intp) for c in lists]))
            pts = obs.points[idx]
            t = np.zeros(len(pts)) if den == 0 else np.clip((pts - a) @ ab / den, 0.0, 1.0)
            foot = a + t[:, None] * ab
            d = np.linalg.norm(pts - foot, axis=1)
            j = int(np.argmin(d))
            if d[j] - r >= eta_lim or d[j] == 0.0:
                continue
            n_vec = (foot[j] - pts[j]) / d[j]
            dist[i, k], within[i, k] = d[j] - r, True
            p_o[i, k], p_l[i, k], nrm[i, k] = pts[j], foot[j] - r * n_vec, n_vec
            grads[i, k] = state.point_jacobian(link.joint, p_l[i, k]).T @ n_vec
    methods = np.full((n_l, n_o), "ckdtree", dtype="<U7")
    return LinkDistances(
        links, (), tuple(o.label for o in obstacles), eta_lim, dist, within,
        within & (dist <= 0), p_l, p_o, nrm, grads, methods,
    )  # fmt: skip


def _make_cycle(robot, variant: str, obstacles: list[Obstacle]) -> Callable[[NDArray], NDArray]:
    """A closure running one full control cycle at θ for the given distance variant.

    The cycle is the product's own: ``RobotState.update`` then
    :meth:`hrica.control.AvoidanceController.step` (regulation at the home pose), or for
    ``ckdtree`` the same three parts of that step with the cKDTree distances in place of Coal.
    """
    from ..avoidance import LinkDistanceCalculator, LinkPotentialField
    from ..control.avoidance import AvoidanceController
    from ..references.sample import ReferenceSample

    state = RobotState(robot)
    ctrl = AvoidanceController(
        robot, distance="spheres" if variant == "spheres" else "exact", kp=_KP, alpha=_ALPHA,
        k=_K, eta_lim=_ETA_LIM,
    )  # fmt: skip
    if variant == "coal_unseeded":
        ctrl.field = LinkPotentialField(_K, _ETA_LIM, seed_cutoff=False)
    ref = ReferenceSample(state.ee_position, np.zeros(3), state.ee_quaternion, np.zeros(3))
    if variant in ("exact_coal", "coal_unseeded"):  # hrica.fast off: every pair by Coal
        from .. import fast

        def cycle_coal(q: NDArray) -> NDArray:
            with fast.disabled():
                state.update(q)
                return ctrl.step(state, ref, obstacles).u

        return cycle_coal
    if variant != "ckdtree":

        def cycle(q: NDArray) -> NDArray:
            state.update(q)
            return ctrl.step(state, ref, obstacles).u

        return cycle

    from scipy.spatial import cKDTree

    calc = LinkDistanceCalculator(robot, _ETA_LIM)
    geoms = [robot.collision_model.geometryObjects[li.geometry].geometry for li in calc.links]
    trees = [cKDTree(o.points) for o in obstacles]

    def cycle_ckdtree(q: NDArray) -> NDArray:
        state.update(q)
        dist = _ckdtree_distances(state, calc.links, geoms, trees, obstacles, _ETA_LIM)
        sigma = ctrl.field.from_distances(dist).sigma
        f_r = ctrl.repulsion.compute(state, obstacles).f_r
        return ctrl.kinematic.step(state, ref, sigma, f_r).u

    return cycle_ckdtree


def _finite(u: NDArray) -> None:
    if not np.all(np.isfinite(u)):
        raise InvalidParameterError("a benchmark cycle produced a non-finite command")


def _time_interleaved(
    cycles: dict[str, Callable[[NDArray], NDArray]],
    qs: NDArray,
    rounds: int,
    warmup: int,
    ref_state: RobotState,
) -> tuple[dict[str, list[list[int]]], list[list[int]]]:
    """:func:`~hrica.bench._timing.interleaved_rounds` over the configurations ``qs``.

    Returns the per-round times [ns] of each variant and of the reference
    (``RobotState.update`` alone on ``ref_state``). The warm-up runs the last ``warmup``
    configurations untimed (the trajectory is periodic, so the first timed cycle follows on).
    """
    for cycle in cycles.values():
        for q in qs[len(qs) - warmup :]:
            cycle(q)

    def timed(cycle):
        return lambda block: time_each(cycle, qs[block], check=_finite)

    return interleaved_rounds(
        {name: timed(cycle) for name, cycle in cycles.items()},
        len(qs),
        rounds,
        timed(lambda q: ref_state.update(q) or q),
    )


def _trajectory(robot, repeats: int) -> NDArray:
    """θ_t = θ_home + 0.05 sin(2π t / 250) · s: a slow 500 Hz motion, shape (repeats, n)."""
    t = np.arange(repeats)[:, None]
    s = np.linspace(1.0, -1.0, robot.nq)[None, :]
    return robot.q_home[None, :] + 0.05 * np.sin(2 * np.pi * t / 250.0) * s


def _person_positions(count: int) -> list[NDArray]:
    """Feet positions of ``count`` people around the DIA10's left arm, ≈ 0.4 m away."""
    base = [(1.35, 0.65), (0.85, 1.45), (1.25, 1.25), (1.30, 0.05), (0.30, 1.55)]
    return [np.array([x, y, 0.0]) for x, y in base[:count]]


def run_avoidance_bench(
    repeats: int = 300,
    seed: int = 0,
    *,
    points: int = 76_800,
    resolution: float = 0.02,
    scaling_points: Sequence[int] = (76_800, 153_600, 307_200),
    scaling_obstacles: Sequence[int] = (1, 2, 3, 4, 5),
    rounds: int = 5,
) -> dict:
    """Time the full avoidance cycle; returns the ``{"avoidance": {...}}`` JSON dict.

    Args:
        repeats: Cycles timed per variant (> 0).
        seed: Seed of the synthetic cloud.
        points: Points of the main cloud (one 320×240 frame: 76,800).
        resolution: Octree cell size [m].
        scaling_points: Cloud sizes for the exact-cycle scaling with the number of points.
        scaling_obstacles: Obstacle counts for the scaling with the number of obstacles (the
            ``points`` points split over that many people).
        rounds: Interleaved rounds of the four variants (the cycles are split over them).

    Returns:
        ``{"avoidance": {"exact": {"median_us", "p99_us", ...}, "spheres": ..., "ckdtree": ...,
        "coal_unseeded": ..., "ratio_ckdtree_over_exact", "ratio_spheres_over_exact",
        "ratio_unseeded_over_exact", "scaling_points": [...], "scaling_obstacles": [...],
        "build_ms": {...}, "setup": {...}}}``.
    """
    positive_int(repeats, "repeats")
    positive(resolution, "resolution")
    positive_int(rounds, "rounds")
    blas = limit_blas_threads(1)  # at run time: numpy (and its OpenBLAS) is loaded already
    from scipy.spatial import cKDTree

    from ..avoidance import LinkDistanceCalculator

    robot = load_robot("dia10_left")
    rng = np.random.default_rng(seed)
    qs = _trajectory(robot, int(repeats))
    cloud = human_cloud(points, _person_positions(1)[0], rng)
    Obstacle.from_points(cloud[:1000], resolution)  # loads the compiled cell-grid builder
    t0 = time.perf_counter()
    human = Obstacle.from_points(cloud, resolution, label="person")  # octree + cell grid
    octree_ms = (time.perf_counter() - t0) * 1e3
    t0 = time.perf_counter()
    cKDTree(cloud)
    kdtree_ms = (time.perf_counter() - t0) * 1e3

    out: dict = {}
    variants = ("exact", "spheres", "ckdtree", "coal_unseeded", "exact_coal")
    cycles = {v: _make_cycle(robot, v, [human]) for v in variants}
    n_rounds = max(1, min(int(rounds), len(qs)))
    times, ref = _time_interleaved(cycles, qs, n_rounds, min(len(qs), 50), RobotState(robot))
    for v in variants:
        out[v] = round_stats(times[v])
    out["reference_update"] = round_stats(ref)
    ex = out["exact"]["median_us"]
    out["ratio_ckdtree_over_exact"] = out["ckdtree"]["median_us"] / ex
    out["ratio_spheres_over_exact"] = out["spheres"]["median_us"] / ex
    out["ratio_unseeded_over_exact"] = out["coal_unseeded"]["median_us"] / ex
    out["ratio_coal_over_exact"] = out["exact_coal"]["median_us"] / ex

    from .evasion import run_evasion_bench  # the evade rows: safe cycles and their QP

    out["evade"] = run_evasion_bench(qs, [cloud], resolution, n_rounds)

    scaling_p = []
    for n_pts in scaling_points:
        pts = human_cloud(int(n_pts), _person_positions(1)[0], rng)
        t0 = time.perf_counter()
        obs = Obstacle.from_points(pts, resolution, label="person")
        build = (time.perf_counter() - t0) * 1e3
        row = {"points": int(n_pts), "octree_build_ms": build}
        cycle = _make_cycle(robot, "exact", [obs])
        cycle(qs[0])  # builds the warm-start witnesses
        row.update(stats_ns(time_each(cycle, qs, check=_finite)))
        scaling_p.append(row)
    out["scaling_points"] = scaling_p

    scaling_o = []
    counts = [int(c) for c in scaling_obstacles]
    for count in counts:
        if not 1 <= count <= 5:
            raise InvalidParameterError(f"obstacle counts must be in 1..5, got {count!r}")
    # interleaved like the variants, so the growth is a same-load ratio
    by_count = {
        str(count): _make_cycle(robot, "exact", [
            Obstacle.from_points(human_cloud(points // count, p, rng), resolution)
            for p in _person_positions(count)
        ])
        for count in counts
    }  # fmt: skip
    t_o, _ = _time_interleaved(by_count, qs, n_rounds, min(len(qs), 50), RobotState(robot))
    for count in counts:
        row = {"obstacles": count, "points": int(points // count * count)}
        row.update(stats_ns([t for block in t_o[str(count)] for t in block]))
        scaling_o.append(row)
    out["scaling_obstacles"] = scaling_o
    med = {row["obstacles"]: row["median_us"] for row in scaling_o}
    growth = med[5] / med[1] if 1 in med and 5 in med else None
    out["ratio_obstacles_5_over_1"] = growth
    out["targets"] = {**AVOIDANCE_TARGETS_US, **AVOIDANCE_TARGET_RATIOS}
    out["meets_targets"] = {
        "exact_median": bool(ex <= AVOIDANCE_TARGETS_US["exact_median_us"]),
        "exact_p99": bool(out["exact"]["p99_us"] <= AVOIDANCE_TARGETS_US["exact_p99_us"]),
        "faster_than_ckdtree": bool(out["ratio_ckdtree_over_exact"] > 1.0),
        "ckdtree_over_exact": bool(
            out["ratio_ckdtree_over_exact"] >= AVOIDANCE_TARGET_RATIOS["ckdtree_over_exact_min"]
        ),
        "obstacles_5_over_1": None if growth is None else bool(
            growth <= AVOIDANCE_TARGET_RATIOS["obstacles_5_over_1_max"]
        ),
    }  # fmt: skip
    out["setup_load_average"] = list(os.getloadavg())

    state = RobotState(robot)
    d = LinkDistanceCalculator(robot, _ETA_LIM).compute(state, [human])
    out["build_ms"] = {"octree": octree_ms, "ckdtree": kdtree_ms}
    out["setup"] = {
        "robot": robot.name,
        "links": len(d.links),
        "points": int(points),
        "resolution_m": float(resolution),
        "eta_lim_m": _ETA_LIM,
        "repeats": int(repeats),
        "min_link_distance_m": d.min_distance,
        "links_within_eta_lim": int(d.within.sum()),
        "blas": blas,
    }
    return {"avoidance": out}


def format_avoidance_table(result: dict) -> str:
    """A plain-text table of :func:`run_avoidance_bench`'s result."""
    r = result["avoidance"] if "avoidance" in result else result
    s = r["setup"]
    lines = [
        f"avoidance cycle: {s['robot']}, {s['links']} links, {s['points']} points at "
        f"{s['resolution_m'] * 100:g} cm, eta_lim {s['eta_lim_m']} m, {s['repeats']} cycles "
        f"(closest link {s['min_link_distance_m']:.3f} m, {s['links_within_eta_lim']} in range)",
        f"{'variant':<16}{'median [us]':>13}{'p99 [us]':>11}{'/ exact':>10}",
    ]
    for v in ("exact", "spheres", "ckdtree", "coal_unseeded", "exact_coal"):
        if v not in r:
            continue
        ratio = r[v]["median_us"] / r["exact"]["median_us"]
        lines.append(f"{v:<16}{r[v]['median_us']:>13.1f}{r[v]['p99_us']:>11.1f}{ratio:>10.2f}")
    if "meets_targets" in r:
        t, m = r["targets"], r["meets_targets"]

        def ok(flag: bool | None) -> str:
            return "n/a" if flag is None else ("met" if flag else "NOT met")

        growth = r.get("ratio_obstacles_5_over_1")
        lines.append(
            f"targets: exact median <= {t['exact_median_us']:.0f} us {ok(m['exact_median'])}, "
            f"p99 <= {t['exact_p99_us']:.0f} us {ok(m['exact_p99'])}, ckdtree/exact >= "
            f"{t['ckdtree_over_exact_min']:g} {ok(m['ckdtree_over_exact'])}, 5/1 obstacles <= "
            f"{t['obstacles_5_over_1_max']:g} ({growth if growth is None else f'{growth:.2f}'}) "
            f"{ok(m['obstacles_5_over_1'])}"
        )
    if "setup_load_average" in r:
        lines.append(f"load average during the run: {r['setup_load_average'][0]:.2f}")
    if "reference_update" in r:
        ru = r["reference_update"]
        rounds = ", ".join(f"{x:.0f}" for x in r["exact"]["round_medians_us"])
        upd = ", ".join(f"{x:.1f}" for x in ru["round_medians_us"])
        lines.append(f"exact median per round [us]: {rounds}")
        lines.append(f"machine reference, RobotState.update alone per round [us]: {upd}")
    if "evade" in r:
        from .evasion import format_evasion_rows

        lines += format_evasion_rows(r["evade"])
    b = r["build_ms"]
    lines.append(f"per-frame build: octree {b['octree']:.1f} ms, cKDTree {b['ckdtree']:.1f} ms")
    lines.append("exact cycle vs points:     " + ", ".join(
        f"{row['points']}: {row['median_us']:.0f}/{row['p99_us']:.0f} us "
        f"(build {row['octree_build_ms']:.0f} ms)" for row in r["scaling_points"]
    ))  # fmt: skip
    lines.append("exact cycle vs obstacles:  " + ", ".join(
        f"{row['obstacles']}: {row['median_us']:.0f}/{row['p99_us']:.0f} us"
        for row in r["scaling_obstacles"]
    ))  # fmt: skip
    return "\n".join(lines)
