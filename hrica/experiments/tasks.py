"""Deprecated module: use ``hrica.scenarios.paper`` (the paper's experiments as Scenarios)."""

import warnings

from ..scenarios.paper import *  # noqa: F403

warnings.warn(
    "hrica.experiments.tasks is deprecated: import from hrica.scenarios.paper", DeprecationWarning,
    stacklevel=2,
)  # fmt: skip
