"""Reliability and safety envelope: SSM (ISO/TS 15066), watchdog, stop ramp, safety log, soak."""

from .deceleration import DEFAULT_STOP_TIME_S, CommandRamp, deceleration_limits, stopping_time
from .evasion import EvasionLayer, EvasionParameters, EvasionResult, EvasionRows
from .layer import CycleMode, Incident, SafeStep, SafetyLayer
from .ssm import SpeedSeparationMonitor, SSMParameters, SSMResult
from .watchdog import FrameVerdict, PerceptionWatchdog, WatchdogState, WatchdogStatus

__all__ = [
    "DEFAULT_STOP_TIME_S",
    "CommandRamp",
    "CycleMode",
    "EvasionLayer",
    "EvasionParameters",
    "EvasionResult",
    "EvasionRows",
    "FrameVerdict",
    "Incident",
    "PerceptionWatchdog",
    "SSMParameters",
    "SSMResult",
    "SafeStep",
    "SafetyLayer",
    "SpeedSeparationMonitor",
    "WatchdogState",
    "WatchdogStatus",
    "deceleration_limits",
    "stopping_time",
]
