"""The paper's experiments (§VI), run closed loop in simulation."""

from ..runner.metrics import RunLog, compute_metrics
from ..scenarios.paper import P0, R0, experiment_reference, experiment_start
from .run import ExperimentConfig, ExperimentResult, run_experiment

__all__ = [
    "P0",
    "R0",
    "ExperimentConfig",
    "ExperimentResult",
    "RunLog",
    "compute_metrics",
    "experiment_reference",
    "experiment_start",
    "run_experiment",
]
