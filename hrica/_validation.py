"""Input checks shared by the public functions (internal)."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .exceptions import ConfigurationError, InvalidParameterError


def as_vector(
    x: ArrayLike, size: int | None, name: str, error: type[Exception] = ConfigurationError
) -> NDArray[np.float64]:
    """Return ``x`` as a finite float64 vector of ``size`` entries, or raise ``error``."""
    try:
        v = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise error(f"{name} must be a numeric vector, got {x!r}") from exc
    if v.ndim != 1:
        v = v.reshape(-1) if v.size == (size or v.size) and v.ndim == 2 and 1 in v.shape else v
    if v.ndim != 1:
        raise error(f"{name} must be a vector of shape ({size},), got shape {v.shape}")
    if size is not None and v.shape[0] != size:
        raise error(f"{name} must have {size} entries, got {v.shape[0]}")
    if not np.all(np.isfinite(v)):
        bad = np.flatnonzero(~np.isfinite(v)).tolist()
        raise error(f"{name} has non-finite entries at indices {bad}: {v.tolist()}")
    return v


def positive(value: float, name: str, *, allow_zero: bool = False) -> float:
    """Return ``value`` as a float if it is finite and > 0 (>= 0 with ``allow_zero``)."""
    try:
        v = float(value)
    except (TypeError, ValueError) as exc:
        raise InvalidParameterError(f"{name} must be a number, got {value!r}") from exc
    if not np.isfinite(v) or v < 0 or (v == 0 and not allow_zero):
        bound = ">= 0" if allow_zero else "> 0"
        raise InvalidParameterError(f"{name} must be finite and {bound}, got {value!r}")
    return v
