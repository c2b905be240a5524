"""``hrica bench control``: one controller step without obstacles."""

from __future__ import annotations

from typing import Any

import numpy as np

from ..control import KinematicController
from ..experiments.tasks import experiment_reference
from ..robots.registry import load_robot
from ..state import RobotState
from ._timing import summarize, time_calls

__all__ = ["format_control_table", "run_control_bench"]


def run_control_bench(
    robots: tuple[str, ...] = ("dia10_left", "panda"), repeats: int = 5000, seed: int = 0
) -> dict[str, Any]:
    """Median and p99 of one step (``state.update`` + J + the control law) per robot.

    Configurations are drawn at random (seeded) near the home pose, so the numbers include the
    work at varied joint weights. Returns ``{"control": {robot: {"median_us", "p99_us"}}}``;
    ``numpy_pinv_us`` is a baseline measured in the same run: ``np.linalg.pinv(J)`` alone.
    """
    rng = np.random.default_rng(seed)
    out: dict[str, Any] = {}
    for name in robots:
        robot = load_robot(name)
        state = RobotState(robot)
        ctrl = KinematicController(robot)
        ref = experiment_reference(1, robot).sample(0.0)
        qs = robot.q_home + rng.normal(0.0, 0.05, size=(64, robot.nq))
        qs = np.clip(qs, robot.lower + 0.05, robot.upper - 0.05)
        res = summarize(time_calls(_stepper(state, ctrl, ref, qs), repeats))
        J = state.jacobian()
        res["numpy_pinv_us"] = summarize(time_calls(lambda J=J: np.linalg.pinv(J), repeats))[
            "median_us"
        ]
        res["ratio_over_numpy_pinv"] = res["median_us"] / res["numpy_pinv_us"]
        out[name] = res
    return {"control": out}


def _stepper(state: RobotState, ctrl: KinematicController, ref: Any, qs: np.ndarray) -> Any:
    i = [0]

    def step() -> None:
        state.update(qs[i[0] % len(qs)])
        ctrl.step(state, ref)
        i[0] += 1

    return step


def format_control_table(result: dict[str, Any]) -> str:
    """A text table of :func:`run_control_bench`'s result."""
    rows = ["robot         median [µs]   p99 [µs]   np.pinv alone [µs]   ratio"]
    for name, r in result["control"].items():
        rows.append(
            f"{name:<13} {r['median_us']:>11.1f} {r['p99_us']:>10.1f} "
            f"{r['numpy_pinv_us']:>20.1f} {r['ratio_over_numpy_pinv']:>7.2f}"
        )
    return "\n".join(rows)
