"""The metrics of a closed-loop run (moved to :mod:`hrica.runner.metrics`; re-exported)."""

from ..runner.metrics import RunLog, compute_metrics, run_metrics

__all__ = ["RunLog", "compute_metrics", "run_metrics"]
