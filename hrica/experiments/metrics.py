"""Deprecated module: use ``hrica.runner.metrics`` (one metrics module for every run)."""

import warnings

from ..runner.metrics import RunLog, compute_metrics, run_metrics  # noqa: F401

warnings.warn(
    "hrica.experiments.metrics is deprecated: import from hrica.runner.metrics",
    DeprecationWarning,
    stacklevel=2,
)
