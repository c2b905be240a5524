"""The one closed loop of hrica: ``run(scenario, controller, sensing, safety, observers)``.

Strategies: :class:`Sensing` (:class:`CapsuleSensing`, :class:`KinectSensing`; a bag or a
camera later), :class:`RobotDriver` (:class:`SimulatedDriver`; Robot Raconteur in
:mod:`hrica.experiments.remote`). Observers: any callable of :class:`CycleInfo`
(:class:`ProgressObserver`, :class:`SafetyLogObserver`, the MeshCat viewer).
"""

from .ground_truth import human_distances
from .metrics import RunLog, compute_metrics, run_metrics
from .observers import CycleInfo, Observer, ProgressObserver, SafetyLogObserver
from .robot import Loop, RobotDriver, SimulatedDriver
from .run import RunResult, run
from .sensing import CapsuleSensing, Frame, KinectSensing, Sensing, capsule_obstacle

__all__ = [
    "CapsuleSensing",
    "CycleInfo",
    "Frame",
    "KinectSensing",
    "Loop",
    "Observer",
    "ProgressObserver",
    "RobotDriver",
    "RunLog",
    "RunResult",
    "SafetyLogObserver",
    "Sensing",
    "SimulatedDriver",
    "capsule_obstacle",
    "compute_metrics",
    "human_distances",
    "run",
    "run_metrics",
]
