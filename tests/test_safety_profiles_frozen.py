"""The ``ssm`` and ``evade`` profiles compute what they computed before their speed work.

``tests/data/safety_profiles_frozen.npz`` was recorded with hrica main at 05edcaf (issue #12,
session 2, before the per-pair Python loops of the SSM and of the evasion rows were replaced),
so that the optimised layers are proven result-identical and the soak sweep measured with that
code stays valid:

* two soak scenarios of the acceptance sweep's settings (with the SSM's check of the evasion
  command, :attr:`SafetyLayer.verify_evasion`, off: it came after the recording and changes
  the cycles where it binds — see ``test_safety_evasion_ssm_check.py``): seed 424242, people
  at 1.0–1.6 m/s, faults as drawn: scenario 1 with a phantom obstacle, scenario 11 without
  faults; each with both profiles, closed loop: every 4th command, the final θ and every count
  of the :class:`~hrica.safety.soak.ScenarioResult` but the measured compute times;
* per cycle on one 320×240 frame's octree (the ``hrica bench avoidance`` cloud, a person
  walking at the arm at 1 m/s): the SSM's command and report, and the evasion layer's command,
  rows and active set, at 40 configurations and random nominal commands (no closed loop: every
  cycle compared on its own).

Re-recorded for the soak keys of scenario 1 only (branch ssmfix, the contact guard of
:mod:`hrica.safety.layer` step 4d): there the phantom sphere inside the arm is among the last
obstacles when the watchdog stops the arm at t = 0.834 s, so the arm now holds still instead of
ramping down from 1.23 rad/s (136 of the 250 logged commands differ, all from 0.84 s on):

* ``ssm``: min_distance_m 0.24185 → 0.23757 m, min_ssm_scale 0.0015067 → 0.0013993,
  position_error_rms_m 0.020606 → 0.019484 m;
* ``evade``: min_distance_m 0.26018 → 0.25798 m, min_ssm_scale 0.0015607 → 0.0015745,
  position_error_rms_m 0.030329 → 0.028945 m.

Scenario 11 of both profiles and every per-cycle key are the 05edcaf recording.

Everything to 1e-9 (commands [rad/s], distances [m]); counts exactly. The closed loops run with
:mod:`hrica.fast` as the soak runs (on) — a change of another compiled path (distances,
kinematic step) by round-off can move the closed loop by more than 1e-9 over 1,000 cycles; the
per-cycle part is recorded with the definitions (:func:`hrica.fast.disabled`) *and* with the
compiled paths, and compares both.

Re-record (only when a change of the numbers is intended and explained)::

    PYTHONPATH=$PWD python tests/test_safety_profiles_frozen.py --record
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from hrica import fast
from hrica.obstacles import Obstacle
from hrica.robots import load_robot
from hrica.state import RobotState

DATA = Path(__file__).parent / "data" / "safety_profiles_frozen.npz"
SOAK = dict(seed=424242, duration_s=2.0, kinect_every=10, human_speed=(1.0, 1.6))
SCENARIOS = (1, 11)
PROFILES = ("ssm", "evade")
#: ScenarioResult fields that are measured wall-clock times (reported, never compared).
MEASURED = ("compute_time_ms_median", "compute_time_ms_p99")
#: Kinect-only fields (NaN / inf in these capsule scenarios): not in the frozen counts.
KINECT_ONLY = ("unseen_influence_fraction", "unseen_min_distance_m")
N_CYCLES = 40


def _soak_case(profile: str, index: int, tmp: Path, verify: bool = True) -> dict:
    from hrica.safety import soak
    from hrica.safety.log import load_safety_log

    robot = load_robot("dia10_left")
    cfg = soak.SoakConfig(scenarios=1, safety=profile, log_dir=str(tmp), **SOAK)
    make = soak.safety_layer

    def layer(robot, cfg):  # the frozen copy predates the SSM's check of the evasion command
        out = make(robot, cfg)
        out.verify_evasion = verify
        return out

    soak.safety_layer = layer
    try:
        res = soak.run_scenario(robot, cfg, index)
    finally:
        soak.safety_layer = make
    assert not res.kinect
    counts = np.array(
        [
            float(getattr(res, k))
            for k in res._fields
            if k not in (*MEASURED, *KINECT_ONLY, "faults")
        ]
    )
    log = load_safety_log(tmp / f"scenario_{index:04d}.npz")
    return {"counts": counts, "u": log.u[::4].copy(), "q_final": log.q[-1].copy()}


def _cycle_case() -> dict[str, np.ndarray]:
    from hrica.bench.avoidance import _person_positions, _trajectory, human_cloud
    from hrica.control.avoidance import AvoidanceController
    from hrica.references.sample import ReferenceSample
    from hrica.safety import EvasionLayer, SpeedSeparationMonitor
    from hrica.safety.evasion import scene_fixtures
    from hrica.scene import paper_environment

    robot = load_robot("dia10_left")
    rng = np.random.default_rng(20261217)
    cloud = human_cloud(76_800, _person_positions(1)[0], np.random.default_rng(0))
    obstacle = Obstacle.from_points(cloud, 0.02, label="person")
    obstacle.velocity[:] = (-1.0, 0.0, 0.0)
    obstacles = [obstacle]
    qs = _trajectory(robot, 250)[::6][:N_CYCLES]
    ctrl = AvoidanceController(robot)
    ssm = SpeedSeparationMonitor(robot)
    ev = EvasionLayer(robot, fixtures=scene_fixtures(paper_environment()))
    state = RobotState(robot)
    ref = ReferenceSample(state.ee_position, np.zeros(3), state.ee_quaternion, np.zeros(3))
    out: dict[str, list] = {
        k: [] for k in ("ssm_u", "ssm_v", "ssm_sp", "ssm_va", "ssm_x", "ev_u", "ev_b", "ev_a")
    }
    for q in qs:
        state.update(q)
        step = ctrl.step(state, ref, obstacles)
        dist = step.field.distances
        u_bar = step.u + rng.normal(0.0, 0.3, robot.nv)  # commands toward the person too
        s = ssm.compute(state, u_bar, dist, obstacles)
        out["ssm_u"].append(s.u)
        out["ssm_v"].append(s.directed_speed.ravel())
        out["ssm_sp"].append(s.protective.ravel())
        out["ssm_va"].append(s.allowed_speed.ravel())
        out["ssm_x"].append([s.scale, s.separation, s.protective_distance, s.stop_time])
        cap = np.where(dist.within, np.maximum(s.directed_speed, 0.0), np.inf)
        e = ev.compute(state, s.u, obstacles, dist, approach_cap=cap)
        out["ev_u"].append(e.u)
        out["ev_b"].append(np.sort(e.rows.b))
        out["ev_a"].append([e.constraints, int(e.active.sum()), e.solution.relaxation])
    return {k: np.array(v, dtype=np.float64) for k, v in out.items()}


def _record(tmp: Path) -> dict[str, np.ndarray]:
    data: dict[str, np.ndarray] = {}
    for profile in PROFILES:
        for index in SCENARIOS:
            for k, v in _soak_case(profile, index, tmp, verify=False).items():
                data[f"soak_{profile}_{index}_{k}"] = v
    for mode, ctx in (("fast", fast.enabled), ("definitions", fast.disabled)):
        if mode == "fast":
            vals = _cycle_case()
        else:
            with ctx():
                vals = _cycle_case()
        for k, v in vals.items():
            data[f"cycle_{mode}_{k}"] = v
    return data


@pytest.fixture(scope="module")
def frozen() -> dict[str, np.ndarray]:
    with np.load(DATA) as f:
        return dict(f)


@pytest.mark.parametrize("index", SCENARIOS)
@pytest.mark.parametrize("profile", PROFILES)
def test_soak_scenario_commands_and_counts_equal_the_frozen_copy(frozen, profile, index, tmp_path):
    got = _soak_case(profile, index, tmp_path, verify=False)
    key = f"soak_{profile}_{index}_"
    # counts exactly (as floats), distances and errors to 1e-9, -inf ("no cycle") as -inf
    np.testing.assert_allclose(got["counts"], frozen[key + "counts"], rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(got["u"], frozen[key + "u"], rtol=0, atol=1e-9)
    np.testing.assert_allclose(got["q_final"], frozen[key + "q_final"], rtol=0, atol=1e-9)


@pytest.mark.parametrize("mode", ["fast", "definitions"])
def test_each_cycle_on_a_frame_octree_equals_the_frozen_copy(frozen, mode):
    if mode == "fast":
        got = _cycle_case()
    else:
        with fast.disabled():
            got = _cycle_case()
    for k, v in got.items():
        want = frozen[f"cycle_{mode}_{k}"]
        finite = np.isfinite(want)
        np.testing.assert_array_equal(np.isfinite(v), finite, err_msg=k)
        np.testing.assert_allclose(v[finite], want[finite], rtol=1e-9, atol=1e-9, err_msg=k)


if __name__ == "__main__" and "--record" in sys.argv:
    import tempfile

    DATA.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        np.savez_compressed(DATA, **_record(Path(tmp)))
    print("wrote", DATA)
