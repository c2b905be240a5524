"""The one runner reproduces the paper's experiments exactly as the three old loops ran them.

``tests/data/frozen_experiments.json`` holds the metrics of Experiments 1 and 2, with and
without avoidance, for the seeds 0 and 4242 (and a run without the operator), recorded with
the loop of ``hrica/experiments/run.py`` *before* it was replaced by :func:`hrica.runner.run`
(hrica commit e7fdd3c). The durations are short (6 s) but cover the operator's approach and
reach (Experiment 1: near the arm from 2.5 s, full reach 3.7–5.1 s; Experiment 2: the first
approach, reach and retreat by 5.5 s). Every deterministic number must agree to 1e-9; only the
measured compute times (``MEASURED``) may differ.

The runs use the formulas' definitions (``hrica.fast.disabled()``: the numpy kinematic step and
Coal for every pair), which is what the old loop was recorded with up to round-off. The
compiled paths are tested equal to these definitions elsewhere (``test_control_frozen``,
``test_avoidance_frozen``, ``test_avoidance_primitives``); their ≈ 1e-12 differences (closed
forms instead of GJK) grow to ≈ 1e-8 over 3,000 closed-loop cycles of contact-rich avoidance,
so they are not compared here to 1e-9.

Re-record (only when a change of the numbers is intended and explained)::

    PYTHONPATH=$PWD python tests/test_runner_frozen.py --record
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from hrica import fast
from hrica.experiments import ExperimentConfig, run_experiment

DATA = Path(__file__).parent / "data" / "frozen_experiments.json"
#: Measured wall-clock times: reported beside the deterministic numbers, never compared.
MEASURED = {
    "cycle_time_median_us",
    "cycle_time_p99_us",
    "perception_time_median_ms",
    "compute_time_ms_median",
    "compute_time_ms_p99",
}
DURATION_S = 6.0
CASES = [
    dict(number=n, avoidance=a, seed=s, duration_s=DURATION_S)
    for s in (0, 4242)
    for n in (1, 2)
    for a in (False, True)
] + [dict(number=2, avoidance=True, human=False, seed=0, duration_s=DURATION_S)]


def _name(case: dict) -> str:
    return "_".join(f"{k}={v}" for k, v in sorted(case.items()))


def _record(case: dict) -> dict:
    res = run_experiment(ExperimentConfig(**case), progress=False)
    doc = res.to_json_dict()
    doc["metrics"] = {k: v for k, v in doc["metrics"].items() if k not in MEASURED}
    doc["q_final"] = res.log.q[-1].tolist()
    doc["u_final"] = res.log.u[-1].tolist()
    return doc


def _close(a, b) -> bool:
    if a is None or b is None:
        return a is b
    if isinstance(a, bool) or isinstance(a, str):
        return a == b
    return math.isclose(float(a), float(b), rel_tol=1e-9, abs_tol=1e-9)


@pytest.fixture(scope="module")
def frozen() -> dict:
    return json.loads(DATA.read_text())


@pytest.mark.parametrize("case", CASES, ids=_name)
def test_experiment_metrics_equal_the_frozen_copy_of_the_old_loop(frozen, case):
    want = frozen[_name(case)]
    with fast.disabled():
        got = _record(case)
    for key, value in want.items():
        if key == "metrics":
            continue
        if isinstance(value, list):
            np.testing.assert_allclose(got[key], value, rtol=1e-9, atol=1e-9, err_msg=key)
        else:
            assert got[key] == value, key
    # every frozen metric is still there (keys are added, never renamed) and equal
    missing = set(want["metrics"]) - set(got["metrics"])
    assert not missing, f"metrics renamed or dropped: {sorted(missing)}"
    bad = {
        k: (got["metrics"][k], v)
        for k, v in want["metrics"].items()
        if not _close(got["metrics"][k], v)
    }
    assert not bad, f"metrics changed (got, frozen): {bad}"


if __name__ == "__main__" and "--record" in sys.argv:
    DATA.parent.mkdir(parents=True, exist_ok=True)
    out = {}
    for c in CASES:
        out[_name(c)] = _record(c)
        print(_name(c), out[_name(c)]["metrics"].get("min_human_distance_m"), flush=True)
    DATA.write_text(json.dumps(out, indent=1, sort_keys=True) + "\n")
