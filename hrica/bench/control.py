"""``hrica bench control``: one controller step without obstacles, by path.

The step is timed two ways in interleaved rounds (so a change of the machine's load hits both
alike): :meth:`~hrica.control.KinematicController.step` with the compiled path on
(:mod:`hrica.fast`), and :meth:`~hrica.control.KinematicController.step_reference`, the
readable composition of the public formulas that defines the step (what ``step`` runs with the
switch off). Ratios are against ``step_reference`` of the same run.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .. import fast
from ..control import KinematicController
from ..robots.registry import load_robot
from ..scenarios.paper import experiment_reference
from ..state import RobotState
from ._timing import summarize, time_calls

__all__ = ["format_control_table", "run_control_bench"]

_ROUNDS = 5


def run_control_bench(
    robots: tuple[str, ...] = ("dia10_left", "panda"), repeats: int = 5000, seed: int = 0
) -> dict[str, Any]:
    """Median and p99 of one step (``state.update`` + J + the control law) per robot and path.

    Configurations are drawn at random (seeded) near the home pose, so the numbers include the
    work at varied joint weights. Returns ``{"control": {robot: {...}}}`` with ``median_us`` /
    ``p99_us`` of the default path (:meth:`step` as configured), ``paths`` → {``"compiled"``,
    ``"reference"``} → {``median_us``, ``p99_us``, ``ratio_over_reference``}
    (``compiled`` only with Numba), and ``numpy_pinv_us``: ``np.linalg.pinv(J)`` alone, a
    baseline measured in the same run.
    """
    rng = np.random.default_rng(seed)
    out: dict[str, Any] = {}
    default = fast.enabled()
    for name in robots:
        robot = load_robot(name)
        state = RobotState(robot)
        ctrl = KinematicController(robot)
        ref = experiment_reference(1, robot).sample(0.0)
        qs = robot.q_home + rng.normal(0.0, 0.05, size=(64, robot.nq))
        qs = np.clip(qs, robot.lower + 0.05, robot.upper - 0.05)
        paths = {"reference": (False, ctrl.step_reference)}
        if fast.available():
            paths = {"compiled": (True, ctrl.step), **paths}
        times: dict[str, list[np.ndarray]] = {p: [] for p in paths}
        per_round = max(1, repeats // _ROUNDS)
        try:
            for _ in range(_ROUNDS):
                for path, (on, method) in paths.items():
                    fast.set_enabled(on)
                    times[path].append(time_calls(_stepper(state, method, ref, qs), per_round))
        finally:
            fast.set_enabled(default)
        by_path = {p: summarize(np.concatenate(t)) for p, t in times.items()}
        for r in by_path.values():
            r["ratio_over_reference"] = r["median_us"] / by_path["reference"]["median_us"]
        res = dict(by_path["compiled" if default and "compiled" in by_path else "reference"])
        del res["ratio_over_reference"]
        res["paths"] = by_path
        J = state.jacobian()
        res["numpy_pinv_us"] = summarize(time_calls(lambda J=J: np.linalg.pinv(J), repeats))[
            "median_us"
        ]
        res["ratio_over_numpy_pinv"] = res["median_us"] / res["numpy_pinv_us"]
        out[name] = res
    return {"control": out}


def _stepper(state: RobotState, method: Any, ref: Any, qs: np.ndarray) -> Any:
    i = [0]

    def step() -> None:
        state.update(qs[i[0] % len(qs)])
        method(state, ref)
        i[0] += 1

    return step


def format_control_table(result: dict[str, Any]) -> str:
    """A text table of :func:`run_control_bench`'s result."""
    rows = ["robot         path        median [µs]   p99 [µs]   ×reference   np.pinv alone [µs]"]
    for name, r in result["control"].items():
        for path, p in r["paths"].items():
            rows.append(
                f"{name:<13} {path:<10} {p['median_us']:>12.1f} {p['p99_us']:>10.1f} "
                f"{p['ratio_over_reference']:>12.2f} {r['numpy_pinv_us']:>20.1f}"
            )
    return "\n".join(rows)
