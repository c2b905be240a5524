r"""Soak runs: many randomised human approaches, closed loop, with the safety layer and faults.

Each scenario (seeded by ``(seed, index)``) is drawn by :func:`hrica.scenarios.soak_scenario`
(walk, task, faults) and run by :func:`hrica.runner.run` with the safety profile:

* **Sensing** — by default (for speed) :class:`~hrica.runner.CapsuleSensing`: the person's
  ground-truth body capsules as obstacles, sampled at the sensor rate and delivered after the
  perception latency — the timing of the real pipeline without rendering. Every
  ``kinect_every``-th scenario instead uses :class:`~hrica.runner.KinectSensing` (the
  synthetic Kinect, noise on, and the full perception pipeline).
* **Clock** — simulated time only: a cycle is an overrun only under an injected ``overrun``
  fault (the measured compute time is reported beside, ``compute_time_ms_*``), so the same
  seed gives the same counts on any machine.
* **Checks per cycle** — the command is finite and within the velocity limits, θ stays within
  its limits (the simulated robot's hard stops are counted as violations), and the ground-truth
  capsule distance between robot and person (``≤ 0``: a collision).
* **Who moved** (:mod:`hrica.runner.contact`) — per cycle in contact or within 1 cm, the rate of
  the true distance caused by the robot's own motion: ``robot_approach_contacts`` (cycles where
  the robot reduced it by more than 1 mm/s: must be 0), ``contacts_robot_still_or_retreating``,
  ``contact_time_s``. A collision is the person's doing or the robot's; only the second is a
  controller's fault.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from ..control.avoidance import AvoidanceController
from ..exceptions import InvalidParameterError
from ..robots.robot import Robot
from ..runner import CapsuleSensing, KinectSensing, SafetyLogObserver, capsule_obstacle, run
from ..runner.contact import contact_keys, contact_rates
from ..runner.metrics import command_violations
from ..runner.profiles import (
    perception_settings,
    resolve_background,
    resolve_occlusion,
    safety_profile,
)
from ..scenarios.random import soak_scenario
from ..scenarios.timing import Timing
from ..scene import paper_environment
from ..state import RobotState
from .deceleration import CommandRamp
from .layer import SafetyLayer
from .ssm import SSMParameters
from .watchdog import PerceptionWatchdog

__all__ = [
    "MUST_BE_ZERO",
    "ScenarioResult",
    "SoakConfig",
    "capsule_obstacle",
    "run_scenario",
    "run_soak",
    "summarise",
]

SAFETY_MODES = ("ssm", "evade", "watchdog", "off")
#: The JSON counts that must be zero.
MUST_BE_ZERO = (
    "collisions",
    "robot_approach_contacts",
    "nonfinite_commands",
    "velocity_limit_violations",
    "joint_limit_violations",
)


@dataclass(frozen=True)
class SoakConfig(Timing):
    """Parameters of a soak run (see the module docstring); the timing of each scenario is a
    :class:`~hrica.scenarios.Timing` (``seed``: the base seed S; ``duration_s`` default 2.5 s).

    Attributes:
        scenarios: Number of scenarios N.
        human_speed: Range of walking speeds [m/s].
        start_distance, stop_distance: Ranges of the start and stop distance from the base [m].
        kinect_every: Every k-th scenario uses the synthetic Kinect + perception (0: none).
        fault_probability: Chance of each of up to two faults per scenario.
        safety: ``"ssm"`` (watchdog + SSM + ramp), ``"evade"`` (``ssm`` + the velocity
            dampers of :class:`~hrica.safety.EvasionLayer`), ``"watchdog"`` (no SSM) or ``"off"``
            (the paper's controller alone; faults still injected).
        ssm: The SSM terms.
        watchdog_max_age_s: Watchdog max age [s].
        log_dir: Write each scenario's safety log there (``None``: keep only the counts).
        path_clearance: Smallest horizontal distance [m] of the person's straight walking
            paths from the task point p0 (0: any path, the person may walk through the arm).
        occlusion: The Kinect scenarios' perception treats the shadow behind every depth point
            as occupied (issue 13); None: the profile's (:func:`~hrica.runner.resolve_occlusion`),
            the setting used is the JSON's ``details.parameters.occlusion``.
        background: The Kinect scenarios learn each camera's static background at start-up;
            None: the profile's (:func:`~hrica.runner.resolve_background`), reported as
            ``details.parameters.background``.
        cameras: The Kinect scenarios' cameras as presets (``"front,side"``,
            :func:`~hrica.scene.camera_presets`); empty: the scenario's own Kinect.
        unseen: What no camera sees in the Kinect scenarios, ``"free"`` or ``"occupied"``;
            None: the profile's (:func:`~hrica.runner.resolve_unseen`).
    """

    scenarios: int = 200
    duration_s: float = field(default=2.5, kw_only=True)
    human_speed: tuple[float, float] = (0.5, 1.6)
    start_distance: tuple[float, float] = (1.8, 2.2)
    stop_distance: tuple[float, float] = (1.3, 1.8)
    kinect_every: int = 10
    fault_probability: float = 0.5
    safety: str = "ssm"
    ssm: SSMParameters = field(default_factory=SSMParameters)
    watchdog_max_age_s: float = 0.1
    log_dir: str | None = None
    path_clearance: float = 0.0
    occlusion: bool | None = None
    background: bool | None = None
    cameras: str = ""
    unseen: str | None = None

    def __post_init__(self) -> None:
        if int(self.scenarios) < 1:
            raise InvalidParameterError(f"scenarios must be ≥ 1, got {self.scenarios!r}")
        if self.safety not in SAFETY_MODES:
            raise InvalidParameterError(
                f"safety must be one of {SAFETY_MODES}, got {self.safety!r}"
            )
        for name in ("human_speed", "start_distance", "stop_distance"):
            lo, hi = getattr(self, name)
            if not 0 < lo <= hi:
                raise InvalidParameterError(f"{name} must be a range 0 < lo ≤ hi, got {(lo, hi)}")
        if self.stop_distance[1] > self.start_distance[0]:
            raise InvalidParameterError("stop_distance must lie inside start_distance")
        # raises for a setting that is neither None nor valid
        perception_settings(self.safety, self.occlusion, self.background, self.unseen)
        self.check_timing()

    def resolved_occlusion(self) -> bool:
        """The occlusion setting the Kinect scenarios use (``occlusion``, or the profile's)."""
        return resolve_occlusion(self.safety, self.occlusion)

    def resolved_background(self) -> bool:
        """The static-background setting of the Kinect scenarios (``background``, or the
        profile's)."""
        return resolve_background(self.safety, self.background)


class ScenarioResult(NamedTuple):
    """Counts of one scenario (the soak JSON sums them); the compute times are measured."""

    index: int
    kinect: bool
    faults: list[str]
    human_speed: float
    cycles: int
    collisions: int
    min_distance_m: float
    nonfinite_commands: int
    velocity_limit_violations: int
    joint_limit_violations: int
    watchdog_stops: int
    overruns: int
    log_records: int
    incidents: int
    min_ssm_scale: float
    compute_time_ms_median: float = float("nan")
    compute_time_ms_p99: float = float("nan")
    #: Time the ground-truth distance was below 10 cm [s] (cycles × dt).
    time_below_10cm_s: float = 0.0
    #: Task-space position error ‖e_p‖ over the scenario: rms and max [m].
    position_error_rms_m: float = float("nan")
    position_error_max_m: float = float("nan")
    #: Perceived − true closest distance, max over the cycles within η_lim [m] (Kinect
    #: scenarios; −inf: a max over no cycle — a capsule scenario, or never within η_lim).
    perceived_distance_error_max_m: float = -np.inf
    #: Who moved (issue #12): contact cycles where the robot's own motion reduced the true
    #: distance by > 1 mm/s, the other contact cycles, and the time in contact [s].
    robot_approach_contacts: int = 0
    contacts_robot_still_or_retreating: int = 0
    contact_time_s: float = 0.0
    #: Kinect scenarios: the unseen share of the influence region at the start and the
    #: smallest link distance to the unseen cells [m] (:mod:`hrica.perception.coverage`);
    #: −inf and inf in a capsule scenario (nothing measured).
    unseen_influence_fraction: float = -np.inf
    unseen_min_distance_m: float = np.inf


def safety_layer(robot: Robot, cfg: SoakConfig) -> SafetyLayer:
    """The soak's layer: :func:`~hrica.runner.safety_profile` ``cfg.safety`` with the
    watchdog (``"watchdog"``: no SSM), or for ``off`` the paper's controller alone (no
    watchdog, SSM or ramp; the fallbacks still catch)."""
    dt = cfg.dt
    controller = AvoidanceController(robot, dt=dt)
    if cfg.safety == "off":
        return SafetyLayer(controller, ramp=CommandRamp(np.full(robot.nv, np.inf), dt))
    watchdog = PerceptionWatchdog(cfg.watchdog_max_age_s, detect_frozen=True)
    return safety_profile(cfg.safety, controller, fixtures=paper_environment(), watchdog=watchdog,
                          ssm_parameters=cfg.ssm)  # fmt: skip


def run_scenario(robot: Robot, cfg: SoakConfig, index: int) -> ScenarioResult:
    """Simulate scenario ``index`` of ``cfg`` closed loop; return its counts."""
    scenario, speed, kinect = soak_scenario(robot, cfg, index)
    layer = safety_layer(robot, cfg)
    controller = layer.controller
    if kinect:
        if cfg.cameras:
            from ..scene.cameras import camera_presets

            scenario = scenario.with_(cameras=tuple(camera_presets(cfg.cameras)))
        settings = perception_settings(cfg.safety, cfg.occlusion, cfg.background, cfg.unseen)
        sensing: Any = KinectSensing(scenario, **settings._asdict())
    else:
        sensing = CapsuleSensing(scenario, controller.field.eta_lim)
    links = [li.name for li in controller.field.calculator(RobotState(robot)).links]
    path = None if cfg.log_dir is None else Path(cfg.log_dir) / f"scenario_{index:04d}.npz"
    log_obs = SafetyLogObserver(robot.nq, links, path)
    res = run(scenario, sensing=sensing, safety=layer, observers=[log_obs])
    log, m = res.log, res.metrics
    nonfinite, too_fast = command_violations(log.u, robot.velocity_limit)
    hd = log.human_distance
    # who moved: the robot-induced rate of the true distance in contact (issue #12)
    who = contact_keys(contact_rates(robot, scenario.people, log.t, log.q))
    error = m.get("perceived_distance_error_max_m", np.nan) if kinect else np.nan
    return ScenarioResult(
        index, kinect, scenario.faults.kinds, speed, len(log.t), int(np.sum(hd <= 0.0)),
        float(np.min(hd)), nonfinite, too_fast,
        int(log.joint_limit_violation.sum()), layer.stops, layer.overruns, log_obs.log.count,
        len(layer.incidents), res.ssm_scale_min, m["compute_time_ms_median"],
        m["compute_time_ms_p99"], float(np.sum(hd < 0.1) / cfg.control_rate_hz),
        m["position_error_rms_m"], m["position_error_max_m"],
        float(error) if np.isfinite(error) else -np.inf,  # −inf: no cycle counted
        who["robot_approach_contacts"], who["contacts_robot_still_or_retreating"],
        who["contact_time_s"], m.get("unseen_influence_fraction", -np.inf),
        m.get("unseen_min_distance_m", np.inf),
    )  # fmt: skip


def run_soak(
    cfg: SoakConfig,
    *,
    progress: bool | None = None,
    first: int = 0,
    partial: str | Path | None = None,
) -> dict[str, Any]:
    """Run every scenario of ``cfg`` in this process; return the soak JSON document
    (:func:`hrica.cluster.run_soak_parallel` with ``ray=False``: Ctrl-C returns what finished).

    Keys (the issue's, exactly): ``scenarios``, ``collisions``, ``min_distance_m``,
    ``nonfinite_commands``, ``velocity_limit_violations``, ``joint_limit_violations``,
    ``watchdog_stops``, ``overruns``, ``log_records``, ``cycles``; plus ``details``
    (parameters, wall time, per-fault and per-path counts, ``scenario_results``, ``backend``).

    Args:
        cfg: The soak parameters.
        progress: Draw a progress bar (default: on a terminal).
        first: Index of the first scenario (to split a soak over processes: the scenarios
            ``first … first + cfg.scenarios − 1`` are the same in any split).
        partial: Rewrite the JSON document there after every scenario.
    """
    from ..cluster.soak import run_soak_parallel

    return run_soak_parallel(cfg, ray=False, first=first, progress=progress, partial=partial)


def summarise(results: list[ScenarioResult], cfg: SoakConfig, wall: float) -> dict[str, Any]:
    """The soak JSON document of ``results`` (see :func:`run_soak`)."""
    faults: dict[str, int] = {}
    for r in results:
        for f in r.faults:
            faults[f] = faults.get(f, 0) + 1
    collided = [r.index for r in results if r.collisions]
    used = perception_settings(cfg.safety, cfg.occlusion, cfg.background, cfg.unseen)
    params = {**asdict(cfg), "occlusion": used.occlusion, "background": used.background,
              "unseen": used.unseen}  # the settings used  # fmt: skip
    errors = [e for r in results if np.isfinite(e := r.perceived_distance_error_max_m)]
    unseen = min((r.unseen_min_distance_m for r in results if r.kinect), default=np.inf)

    def total(*keys: str) -> dict[str, int]:
        return {k: int(sum(getattr(r, k) for r in results)) for k in keys}

    return {
        "scenarios": len(results),
        **total("collisions", "robot_approach_contacts", "contacts_robot_still_or_retreating"),
        "contact_time_s": float(sum(r.contact_time_s for r in results)),
        "min_distance_m": float(min(r.min_distance_m for r in results)),
        **total(*MUST_BE_ZERO[2:], "watchdog_stops", "overruns", "log_records", "cycles"),
        "compute_time_ms_median": float(np.median([r.compute_time_ms_median for r in results])),
        "compute_time_ms_p99": float(max(r.compute_time_ms_p99 for r in results)),
        "details": {
            "wall_time_s": wall,
            "parameters": params,
            "kinect_scenarios": int(sum(r.kinect for r in results)),
            "scenarios_with_collision": collided,
            "scenarios_with_robot_approach": [
                r.index for r in results if r.robot_approach_contacts
            ],
            "faults_injected": faults,
            **total("incidents"),
            "min_ssm_scale": float(min(r.min_ssm_scale for r in results)),
            "max_human_speed_m_s": float(max(r.human_speed for r in results)),
            # perceived − true closest distance while within η_lim, Kinect scenarios only
            "perceived_distance_error_max_m": float(max(errors)) if errors else None,
            "unseen_min_distance_m": unseen if np.isfinite(unseen) else None,
        },
    }
