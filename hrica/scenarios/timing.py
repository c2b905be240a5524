"""The loop timing every run shares: simulated time, seed, controller and sensor rates, latency."""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from ..exceptions import InvalidParameterError

__all__ = ["Timing"]


@dataclass(frozen=True, kw_only=True)
class Timing:
    """The timing base of :class:`~hrica.scenarios.Scenario`,
    :class:`~hrica.experiments.ExperimentConfig` and :class:`~hrica.safety.soak.SoakConfig`
    (keyword-only fields; each class sets its own default duration).

    Attributes:
        duration_s: Simulated time [s].
        seed: Seed of every random draw of the run (sensor noise, the soak's draws).
        control_rate_hz: Controller rate [Hz] (dt = 1/rate).
        sensor_rate_hz: Depth frame rate [Hz].
        perception_latency_s: Capture → obstacles available [s] (default one frame).
    """

    duration_s: float = 10.0
    seed: int = 0
    control_rate_hz: float = 500.0
    sensor_rate_hz: float = 30.0
    perception_latency_s: float = 1.0 / 30.0

    @property
    def dt(self) -> float:
        """Control period [s]."""
        return 1.0 / self.control_rate_hz

    def timing(self, **changes: Any) -> dict[str, Any]:
        """The timing fields as keywords (of :class:`~hrica.scenarios.Scenario` and the
        scenario factories), with ``changes``."""
        return {f.name: getattr(self, f.name) for f in fields(Timing)} | changes

    def check_timing(self, duration_s: float | None = None) -> None:
        """Raise :class:`~hrica.InvalidParameterError` unless the duration (default
        ``duration_s``) and both rates are finite and > 0 and the latency is ≥ 0."""
        duration = self.duration_s if duration_s is None else duration_s
        values = {"duration_s": duration, "control_rate_hz": self.control_rate_hz,
                  "sensor_rate_hz": self.sensor_rate_hz}  # fmt: skip
        for key, v in values.items():
            if not (isinstance(v, int | float) and np.isfinite(v) and v > 0):
                raise InvalidParameterError(f"{key} must be a finite number > 0, got {v!r}")
        if not self.perception_latency_s >= 0:
            raise InvalidParameterError(
                f"perception_latency_s must be ≥ 0, got {self.perception_latency_s!r}"
            )
