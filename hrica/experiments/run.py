"""The paper's experiments (§VI) as configurations of the one runner (:func:`hrica.runner.run`).

:class:`ExperimentConfig` → the :class:`~hrica.scenarios.Scenario` of Experiment 1 or 2
(:func:`experiment_scenario`), the synthetic Kinect + perception as the sensing strategy, the
paper's controller (or the safe profile around it), the simulated robot; the runner's cycle
is described in :mod:`hrica.runner.run`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .._cli_checks import write_json
from .._validation import at_least_one_period, positive
from ..control.avoidance import AvoidanceController
from ..exceptions import InvalidParameterError
from ..robots.registry import RobotSpec, load_robot
from ..runner import CycleInfo, KinectSensing, ProgressObserver, RunLog, SafetyLogObserver, run
from ..runner.profiles import (
    SAFETY_PROFILES,
    perception_settings,
    resolve_occlusion,
    resolve_unseen,
    safety_profile,
)
from ..runner.run import json_number
from ..scenarios import Scenario, experiment
from ..scenarios.timing import Timing
from ..state import RobotState

__all__ = [
    "CycleInfo",
    "ExperimentConfig",
    "ExperimentResult",
    "ExperimentSetup",
    "build_controller",
    "experiment_scenario",
    "experiment_sensing",
    "experiment_setup",
    "run_experiment",
    "safety_layer",
    "validate_config",
]

FILTERS = ("spheres", "capsules", "cylinders", "exact")
DISTANCES = ("exact", "spheres")


@dataclass(frozen=True)
class ExperimentConfig(Timing):
    """Settings of one run; the defaults are the paper's (§VI). The timing (``seed`` of every
    random draw, 500 Hz control, 30 Hz frames, one frame latency) is a
    :class:`~hrica.scenarios.Timing`; ``duration_s`` defaults to 20 s for Experiment 1, 24 s
    for 2 (two loops), :func:`~hrica.scenarios.tool_approach_duration` for 3.

    Attributes:
        number: 1 (regulation at p0 while the operator walks toward the robot and away),
            2 (rectangle of four waypoints while the operator approaches repeatedly) or
            3 (Experiment 1's task while a person comes to the tool:
            :func:`~hrica.scenarios.tool_approach`, ``approach`` at ``human_speed``).
        robot: Robot name or path for :func:`hrica.load_robot`, or a
            :class:`~hrica.robots.RobotSpec` (a URDF path with its SRDF, locks, …).
        human: Simulate the operator and the synthetic Kinect.
        avoidance: Use the link potential and the end-effector repulsion.
        filter: Robot-body filter of the perception (``spheres``, ``capsules``, ``cylinders``,
            ``exact``). distance: Link–obstacle distances (``exact`` or the paper's ``spheres``).
        resolution: Kinect resolution, ``"320x240"`` (the paper's) or ``"640x480"``.
        noise: Kinect v1 depth noise on or off.
        velocity_aware: Use the velocity-aware end-effector escape.
        kp, ko, alpha: Gains of the kinematic controller.
        safety: ``"off"`` (the paper's controller, default), ``"ssm"`` or ``"evade"``: the
            profiles of :func:`~hrica.runner.safety_profile` (watchdog, ISO/TS 15066 SSM and
            stop ramp; ``evade`` adds the velocity dampers, the table as a fixture).
        watchdog_max_age_s: Max age of obstacle data in the safe profile [s].
        occlusion: The shadow behind every depth point is occupied (issue 13); None: the safety
            profile's default (:func:`~hrica.runner.resolve_occlusion`: off for ``off``).
        background: Learn each camera's static background at start-up (issue 13,
            :class:`~hrica.perception.Background`); None: the safety profile's default
            (:func:`~hrica.runner.resolve_background`: off for ``off``).
        unseen: What no camera sees, ``"free"`` or ``"occupied"``; None: the safety profile's
            default (:func:`~hrica.runner.resolve_unseen`).
        cameras: Comma-separated camera presets (:func:`~hrica.scene.camera_presets`):
            ``"front"`` (the paper's Kinect, aimed at the robot's working area: the default),
            ``"front,side"``, ``"front,top"``.
        approach: Experiment 3's operator: ``walk_across``, ``walk_at`` or ``reach``.
        human_speed: Experiment 3's walking speed V [m/s].
        crossing_distance: Experiment 3's X [m] (None: the approach's default).
    """

    number: int = 1
    robot: str | RobotSpec = "dia10_left"
    duration_s: float | None = field(default=None, kw_only=True)
    human: bool = True
    avoidance: bool = True
    filter: str = "exact"
    distance: str = "exact"
    resolution: str = "320x240"
    noise: bool = True
    velocity_aware: bool = False
    kp: float = 70.0
    ko: float = 70.0
    alpha: float = -1e-2
    safety: str = "off"
    watchdog_max_age_s: float = 0.1
    occlusion: bool | None = None
    background: bool | None = None
    unseen: str | None = None
    cameras: str = "front"
    approach: str = "walk_across"
    human_speed: float = 0.5
    crossing_distance: float | None = None

    def resolved_duration(self) -> float:
        """The duration [s], with the per-experiment default filled in."""
        if self.duration_s is not None:
            return float(self.duration_s)
        if self.number == 3:
            from ..scenarios.tool import tool_approach_duration

            return tool_approach_duration(self.approach, self.human_speed)
        return 20.0 if self.number == 1 else 24.0

    def resolved_occlusion(self) -> bool:
        """The occlusion setting the run uses (``occlusion``, or the profile's default)."""
        return resolve_occlusion(self.safety, self.occlusion)

    def resolved_background(self) -> bool:
        """The static-background setting the run uses (``background``, or the profile's)."""
        from ..runner.profiles import resolve_background

        return resolve_background(self.safety, self.background)

    def resolved_unseen(self) -> str:
        """What no camera sees in the run (``unseen``, or the profile's default)."""
        return resolve_unseen(self.safety, self.unseen)


@dataclass
class ExperimentResult:
    """A finished run: its configuration, metrics (the JSON contract) and the full log."""

    config: ExperimentConfig
    metrics: dict[str, float | int]
    log: RunLog

    def to_json_dict(self) -> dict[str, Any]:
        """The stable JSON document (see the README)."""
        c = self.config
        rate = c.control_rate_hz
        doc: dict[str, Any] = {
            "experiment": c.number,
            "robot": str(c.robot),
            "avoidance": c.avoidance,
            "human": c.human,
            "duration_s": c.resolved_duration(),
            "control_rate_hz": int(rate) if float(rate).is_integer() else rate,
            "seed": c.seed,
        }
        options = c.robot.options() if isinstance(c.robot, RobotSpec) else {}
        if options:  # a URDF with --srdf / --lock ...: how it was loaded
            doc["robot_options"] = options
        if c.human:
            doc.update(filter=c.filter, distance=c.distance, sensor_rate_hz=c.sensor_rate_hz)
            occlusion = c.resolved_occlusion()  # the paper's document is unchanged
            background = c.resolved_background()
            if occlusion or background or c.cameras != "front" or c.safety != "off":
                doc.update(occlusion=occlusion, cameras=c.cameras, background=background)
            if c.resolved_unseen() != "free":
                doc["unseen"] = c.resolved_unseen()
        if c.number == 3:
            doc.update(approach=c.approach, human_speed=c.human_speed,
                       crossing_distance=c.crossing_distance)  # fmt: skip
        doc["metrics"] = {k: json_number(v) for k, v in self.metrics.items()}
        return doc

    def write_json(self, path: str | Path) -> Path:
        """Write :meth:`to_json_dict` to ``path``."""
        return write_json(path, self.to_json_dict())


def validate_config(config: ExperimentConfig) -> None:
    """Raise :class:`~hrica.InvalidParameterError` for a configuration no run can use."""
    if config.number not in (1, 2, 3):
        raise InvalidParameterError(f"experiment number must be 1, 2 or 3, got {config.number!r}")
    config.check_timing(config.resolved_duration())
    at_least_one_period(config.resolved_duration(), config.control_rate_hz, "duration_s")
    for name, valid in (("filter", FILTERS), ("distance", DISTANCES), ("safety", SAFETY_PROFILES)):
        if getattr(config, name) not in valid:
            raise InvalidParameterError(
                f"{name} must be one of {valid}, got {getattr(config, name)!r}"
            )
    if config.number == 3:
        from ..scenarios.tool import tool_approach_duration

        tool_approach_duration(config.approach, config.human_speed)  # raises if invalid
        if config.crossing_distance is not None:
            positive(config.crossing_distance, "crossing_distance")
    config.resolved_occlusion()  # raises for anything but None, True, False
    config.resolved_background()
    config.resolved_unseen()
    from ..scene.cameras import camera_presets

    camera_presets(config.cameras, config.resolution)  # raises for unknown names


def experiment_scenario(config: ExperimentConfig, robot: Any = None) -> Scenario:
    """The :class:`~hrica.scenarios.Scenario` of ``config`` (Experiment 1, 2 or 3 on its
    robot)."""
    robot = load_robot(config.robot) if robot is None else robot
    scenario = _experiment_scenario(config, robot)
    if config.cameras == "front" or not config.human:
        return scenario
    from ..scene.cameras import camera_preset

    own = scenario.camera()  # "front": the experiment's Kinect
    names = [n.strip() for n in config.cameras.split(",")]
    cams = tuple(own if n == "front" else camera_preset(n, config.resolution) for n in names)
    return scenario.with_(cameras=cams)


def _experiment_scenario(config: ExperimentConfig, robot: Any) -> Scenario:
    kw = config.timing(duration_s=config.resolved_duration(), resolution=config.resolution)
    if config.number != 3:
        return experiment(config.number, robot, human=config.human, **kw)
    from ..scenarios.tool import tool_approach

    scenario = tool_approach(robot, config.approach, human_speed=config.human_speed,
                             crossing_distance=config.crossing_distance, **kw)  # fmt: skip
    return scenario if config.human else scenario.with_(people=())


def experiment_sensing(config: ExperimentConfig, scenario: Scenario) -> KinectSensing | None:
    """The synthetic Kinect + perception of ``config`` (None without the operator)."""
    if not config.human:
        return None
    settings = perception_settings(config.safety, config.occlusion, config.background,
                                   config.unseen)  # fmt: skip
    return KinectSensing(scenario, config.filter, config.noise, **settings._asdict())


def safety_layer(config: ExperimentConfig, controller: AvoidanceController) -> Any:
    """The :func:`~hrica.runner.safety_profile` of ``config.safety`` (None for ``"off"``),
    the paper's table as the fixture of ``"evade"``."""
    from ..safety import PerceptionWatchdog
    from ..scene import paper_environment

    watchdog = None
    if config.human:
        watchdog = PerceptionWatchdog(config.watchdog_max_age_s, detect_frozen=config.noise)
    return safety_profile(config.safety, controller, fixtures=paper_environment(),
                          watchdog=watchdog)  # fmt: skip


def build_controller(config: ExperimentConfig, robot: Any) -> AvoidanceController:
    """The controller a run of ``config`` uses (the paper's gains unless overridden)."""
    return AvoidanceController(
        robot,
        avoidance=config.avoidance,
        distance=config.distance,  # type: ignore[arg-type]
        kp=config.kp,
        ko=config.ko,
        alpha=config.alpha,
        velocity_aware=config.velocity_aware,
        dt=config.dt,
    )


@dataclass(frozen=True)
class ExperimentSetup:
    """What a run of ``config`` is made of (:func:`experiment_setup`), local or remote."""

    config: ExperimentConfig
    robot: Any
    scenario: Scenario
    controller: AvoidanceController
    layer: Any

    def link_names(self) -> list[str]:
        """The robot links of the safety log's columns."""
        return [li.name for li in self.controller.field.calculator(RobotState(self.robot)).links]

    def run(self, sensing: Any, observers: list[Any], robot: Any = None) -> Any:
        """:func:`hrica.runner.run` of the scenario with these parts (``robot``: the driver)."""
        return run(self.scenario, controller=self.controller, sensing=sensing, safety=self.layer,
                   observers=observers, robot=robot, avoidance=self.config.avoidance)  # fmt: skip

    def result(self, res: Any, cls: type = ExperimentResult, **extra: Any) -> Any:
        """``cls`` (an :class:`ExperimentResult`) of the finished run ``res``."""
        return cls(self.config, res.metrics, res.log, **extra)


def experiment_setup(config: ExperimentConfig) -> ExperimentSetup:
    """Check ``config`` and build its robot, scenario, controller and safety layer."""
    validate_config(config)
    robot = load_robot(config.robot)
    controller = build_controller(config, robot)
    scenario = experiment_scenario(config, robot)
    return ExperimentSetup(config, robot, scenario, controller, safety_layer(config, controller))


def run_experiment(
    config: ExperimentConfig,
    *,
    progress: bool | None = None,
    observer: Callable[[CycleInfo], None] | None = None,
    safety_log: str | Path | None = None,
) -> ExperimentResult:
    """Run Experiment ``config.number`` closed loop and return its metrics and log.

    Args:
        config: The settings.
        progress: Draw a progress bar (default: when stderr is a terminal).
        observer: Called with a :class:`CycleInfo` at the end of every cycle (a viewer).
        safety_log: Write the per-cycle safety log (:class:`~hrica.safety.SafetyLog`) there.
    """
    setup = experiment_setup(config)
    observers: list[Any] = [
        ProgressObserver(setup.scenario.cycles, f"experiment {config.number}", enabled=progress)
    ]
    if observer is not None:
        observers.append(observer)
    if safety_log is not None:
        observers.append(SafetyLogObserver(setup.robot.nq, setup.link_names(), safety_log))
    res = setup.run(experiment_sensing(config, setup.scenario), observers)
    return setup.result(res)
