"""Faults the loop survives: stale, frozen, invalid and implausible data, overruns, Coal errors."""

from __future__ import annotations

import coal
import numpy as np
import pinocchio as pin
import pytest

import hrica
from hrica import AvoidanceController
from hrica.obstacles import Obstacle
from hrica.references import ConstantPose, WaypointPath
from hrica.safety import (
    CommandRamp,
    CycleMode,
    PerceptionWatchdog,
    SafetyLayer,
    SpeedSeparationMonitor,
    WatchdogState,
    deceleration_limits,
    stopping_time,
)

DT = 1 / 500


def test_watchdog_stops_when_data_is_older_than_max_age_and_resumes_on_fresh_data():
    wd = PerceptionWatchdog(max_age=0.1)
    assert wd.status(0.0).state == WatchdogState.NO_DATA
    assert wd.observe(0.0).accepted
    assert not wd.status(0.1).stop
    assert wd.status(0.1001).state == WatchdogState.STALE
    assert wd.observe(0.2).accepted and not wd.status(0.25).stop


def test_frozen_frame_is_not_fresh_data():
    wd = PerceptionWatchdog(max_age=0.1)
    img = np.random.default_rng(0).uniform(0.5, 4.0, (240, 320))
    assert wd.observe(0.0, depth=img).accepted
    v = wd.observe(0.033, depth=img.copy())
    assert not v.accepted and v.reason == WatchdogState.FROZEN
    assert wd.status(0.12).state == WatchdogState.FROZEN
    assert wd.observe(0.066, depth=img + 1e-3).accepted


def test_obstacle_inside_the_arm_holds_the_robot_until_a_clean_frame():
    wd = PerceptionWatchdog()
    wd.observe(0.0)
    assert wd.observe(0.033, intrusion=True).reason == WatchdogState.INTRUSION
    assert wd.status(0.04).stop
    wd.observe(0.066)
    assert not wd.status(0.07).stop


def test_ramp_keeps_the_direction_and_stops_in_the_stopping_time(robot):
    a = deceleration_limits(robot)
    ramp = CommandRamp(a, DT, u0=0.8 * robot.velocity_limit * np.linspace(-1, 1, 8))
    u0 = ramp.u.copy()
    t_s = stopping_time(u0, a)
    k = 0
    while np.any(ramp.u != 0):
        u = ramp(np.zeros(8))
        assert np.all(np.abs(u - u0 * (u @ u0) / (u0 @ u0)) < 1e-9)  # parallel to u0
        k += 1
    assert k == pytest.approx(t_s / DT, abs=1.0)
    assert t_s == pytest.approx(0.8 * 0.25)


def _run_layer(robot, layer, obstacles_fn, seconds, q=None, fresh=lambda t: True, ref=None):
    q = robot.q_home.copy() if q is None else q
    state = hrica.RobotState(robot, q)
    if ref is None:
        ref = ConstantPose(state.ee_position + np.array([0.0, -0.15, 0.0]))
    out = []
    for k in range(round(seconds / DT)):
        t = k * DT
        if layer.watchdog is not None and k % 17 == 0 and fresh(t):
            layer.watchdog.observe(t)
        safe = layer.step(state, ref.sample(t), obstacles_fn(t), t, q=q)
        u = layer.finish_cycle(0.0)
        out.append((t, safe, u))
        q = pin.integrate(robot.model, q, u * DT)
    return out


def test_stale_perception_ramps_to_a_stop_within_the_bound_and_resumes(robot):
    layer = SafetyLayer(AvoidanceController(robot), watchdog=PerceptionWatchdog(0.1))
    t_drop, t_back = 0.3, 1.0
    p0 = hrica.RobotState(robot).ee_position
    moving = WaypointPath(p0 + np.array([[0, 0, 0], [0, -0.1, 0], [0, -0.1, -0.1]]), 0.4)
    run = _run_layer(robot, layer, lambda t: [], 1.5, fresh=lambda t: not t_drop <= t < t_back,
                     ref=moving)  # fmt: skip
    a = deceleration_limits(robot)
    bound = t_drop + 0.1 + float(np.max(robot.velocity_limit / a)) + 2 * DT
    for t, _safe, u in run:
        if bound <= t < t_back:
            assert np.all(u == 0.0)
    prev = None
    for t, _safe, u in run:  # the stop and the resume never exceed the deceleration limit
        if prev is not None and t_drop + 0.1 <= t < t_back + 0.5:
            assert np.all(np.abs(u - prev) <= a * DT * (1 + 1e-9))
        prev = u
    moving_before = any(np.abs(u).max() > 1e-3 for t, _, u in run if t < t_drop)
    resumed = [np.allclose(u, s.nominal, atol=1e-12) for t, s, u in run if t > t_back + 0.5]
    moving_after = any(np.abs(u).max() > 1e-3 for t, _, u in run if t_back < t < t_back + 0.5)
    assert moving_before and moving_after and all(resumed)  # back to the controller's command
    assert layer.stops == 1  # the drop (data arrived before the first cycle)


def test_coal_raising_inside_the_loop_falls_back_and_the_loop_goes_on(robot):
    state = hrica.RobotState(robot)
    p = state.ee_position
    good = Obstacle.from_points(
        p + np.random.default_rng(1).normal(0, 0.03, (300, 3)) + [0.3, 0, 0]
    )
    broken = Obstacle.from_points(good.points, label="bad")
    broken.geometry = object()  # corrupted after construction (the constructor refuses it)
    layer = SafetyLayer(AvoidanceController(robot), ssm=SpeedSeparationMonitor(robot))
    run = _run_layer(robot, layer, lambda t: [broken] if 0.1 <= t < 0.2 else [good], 0.4)
    kinds = {i.kind for i in layer.incidents}
    assert "controller" in kinds  # the EE repulsion has no sphere fallback: Coal's error
    assert {s.mode for t, s, u in run if 0.1 <= t < 0.2} <= {
        CycleMode.STOP,
        CycleMode.FALLBACK_SPHERES,
    }
    assert all(np.isfinite(u).all() for _, _, u in run)
    assert {s.mode for t, s, u in run if t >= 0.2} == {CycleMode.NOMINAL}


def test_fallback_to_spheres_when_only_the_link_distances_fail(robot, monkeypatch):
    ctrl = AvoidanceController(robot)
    layer = SafetyLayer(ctrl)
    state = hrica.RobotState(robot)
    calc = ctrl.field.calculator(state)

    def boom(*a, **k):
        raise RuntimeError("coal exploded")

    monkeypatch.setattr(calc, "compute", boom)
    ref = ConstantPose(state.ee_position)
    safe = layer.step(state, ref.sample(0.0), [], 0.0)
    assert safe.mode == CycleMode.FALLBACK_SPHERES and safe.step is not None
    assert (
        layer.incidents[-1].kind == "controller" and "coal exploded" in layer.incidents[-1].message
    )


def test_overrun_is_counted_and_the_held_command_is_the_previous_safe_one(robot):
    layer = SafetyLayer(AvoidanceController(robot))
    state = hrica.RobotState(robot)
    ref = ConstantPose(state.ee_position + np.array([0.0, -0.2, 0.0]))
    layer.step(state, ref.sample(0.0), [], 0.0)
    first = layer.finish_cycle(0.0)
    layer.step(state, ref.sample(DT), [], DT)
    held = layer.finish_cycle(10 * DT)
    assert layer.overruns == 1 and np.array_equal(held, first)
    assert np.all(np.abs(held) <= robot.velocity_limit)


def test_ssm_stops_an_approach_inside_the_protective_distance_but_lets_the_arm_retreat(robot):
    state = hrica.RobotState(robot)
    ctrl = AvoidanceController(robot)
    ssm = SpeedSeparationMonitor(robot)
    p = state.ee_position
    sphere = Obstacle.from_shape(
        coal.Sphere(0.05), pin.SE3(np.eye(3), p + np.array([0.3, 0, 0])), human=True
    )
    d = ctrl.field.compute(state, [sphere]).distances
    i = int(np.argmin(np.where(d.within, d.distances, np.inf)[:, 0]))
    g = d.gradients[i, 0]
    assert d.distances[i, 0] < ssm.params.protective_distance(0.0, 0.0)
    toward = ssm.compute(state, -g / np.linalg.norm(g), d, [sphere])
    away = ssm.compute(state, g / np.linalg.norm(g), d, [sphere])
    assert toward.scale == 0.0 and toward.allowed[i, 0] == 0.0
    assert away.allowed[i, 0] == np.inf and away.scale > 0.5  # others may still bind a bit


def test_obstacle_without_geometry_stops_the_cycle_instead_of_crashing_coal(robot):
    """coal.distance(None, ...) segfaults: the layer must never hand it a None geometry."""
    state = hrica.RobotState(robot)
    layer = SafetyLayer(AvoidanceController(robot))
    ghost = Obstacle.from_shape(coal.Sphere(0.1), pin.SE3(np.eye(3), state.ee_position))
    ghost.geometry = None  # corrupted after construction (the constructor refuses it)
    safe = layer.step(state, ConstantPose(state.ee_position).sample(0.0), [ghost], 0.0)
    assert safe.mode == CycleMode.STOP and layer.incidents[-1].kind == "obstacle"
