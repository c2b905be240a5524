"""The one closed loop of hrica: ``run(scenario, controller, sensing, safety, observers)``.

Strategies: :class:`Sensing` (:class:`CapsuleSensing`, :class:`KinectSensing`; a bag or a
camera later), :class:`RobotDriver` (:class:`SimulatedDriver`; Robot Raconteur in
:mod:`hrica.experiments.remote`). Observers: any callable of :class:`CycleInfo`
(:class:`ProgressObserver`, :class:`SafetyLogObserver`, the MeshCat viewer).
"""

from .contact import ContactRates, contact_keys, contact_rates
from .ground_truth import human_distances
from .metrics import RunLog, compute_metrics, run_metrics
from .observers import CycleInfo, Observer, ProgressObserver, SafetyLogObserver
from .profiles import (
    SAFETY_PROFILES,
    PerceptionSettings,
    perception_settings,
    resolve_background,
    resolve_occlusion,
    resolve_unseen,
    safety_profile,
)
from .robot import Loop, RobotDriver, SimulatedDriver
from .run import RunResult, run
from .sensing import CapsuleSensing, Frame, KinectSensing, Sensing, capsule_obstacle

__all__ = [
    "SAFETY_PROFILES",
    "CapsuleSensing",
    "ContactRates",
    "CycleInfo",
    "Frame",
    "KinectSensing",
    "Loop",
    "Observer",
    "PerceptionSettings",
    "ProgressObserver",
    "RobotDriver",
    "RunLog",
    "RunResult",
    "SafetyLogObserver",
    "Sensing",
    "SimulatedDriver",
    "capsule_obstacle",
    "compute_metrics",
    "contact_keys",
    "contact_rates",
    "human_distances",
    "perception_settings",
    "resolve_background",
    "resolve_occlusion",
    "resolve_unseen",
    "run",
    "run_metrics",
    "safety_profile",
]
