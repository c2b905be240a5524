r"""Is this depth frame a plausible depth image of this camera? (before it can mean "no obstacle")

A frame in the wrong units does not fail anywhere downstream: ``np.full((240, 320), 2000.0)``
(millimetres passed as float metres) back-projects to 76,800 pixels out of range and the
pipeline reports zero obstacles — the avoidance is off and nothing says so. The same holds for
all-NaN and all-zero frames. Hence two levels:

* **Not a depth image at all** → :class:`~hrica.exceptions.DepthFrameError` from
  :func:`check_depth_input`: a frame that is not 2-D, a non-numeric or boolean dtype, an
  integer dtype that cannot hold the camera's near limit at the depth scale (``int8`` holds at
  most 127 units = 0.127 m at 1000 units/m, below any depth camera's near limit: an 8-bit
  image), negative integer depths; a stamp that is not a finite time [s].
* **Implausible** (:func:`assess_depth_frame`, :class:`DepthPlausibility`): no pixel is
  finite, or no pixel has a measurement (every one 0); fewer than :data:`MIN_VALID_FRACTION`
  of the *measured* pixels (finite, > 0) have a depth z ∈ [near, far]; the median of the
  measured depths lies outside [near, far]; float values that look like millimetres (median
  > far, but median / 1000 within [near, far]). Only the pixels that hit something are
  judged: a scene without walls (a robot and a person in an open hall, a synthetic scene)
  leaves most pixels without a measurement (0) and is a plausible frame; a frame in the wrong
  units puts its measurements out of range, whatever their number. The paper profile warns
  (:class:`DepthPlausibilityWarning`, from :class:`~hrica.perception.Perception`); the safe
  profiles' :class:`~hrica.safety.PerceptionWatchdog` rejects such frames from their pixel
  counts (more than :data:`MAX_OUT_OF_RANGE_FRACTION` out of range, on top of its invalid and
  blank limits), which stops the robot once the data is stale.

The assessment looks at a fixed stride of ≈ 4096 pixels (the estimate of a fraction is within
±0.02 at 2σ): a few tens of µs per frame, against ≈ 2 ms for the pipeline.
"""

from __future__ import annotations

import math
import warnings
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from ..exceptions import DepthFrameError, HricaWarning

__all__ = [
    "MAX_OUT_OF_RANGE_FRACTION",
    "MIN_VALID_FRACTION",
    "DepthPlausibility",
    "DepthPlausibilityWarning",
    "assess_depth_frame",
    "check_depth_input",
    "warn_if_implausible",
]

#: Smallest fraction of the measured pixels (finite, > 0) with a depth in [near, far] of a
#: plausible frame.
MIN_VALID_FRACTION = 0.1
#: Largest fraction of out-of-range pixels of a frame the watchdog accepts (the median of a
#: frame with more lies outside the range).
MAX_OUT_OF_RANGE_FRACTION = 0.5
#: Pixels looked at by :func:`assess_depth_frame` (a fixed stride through the frame).
SAMPLE_PIXELS = 4096
#: Units per metre of a millimetre frame.
_MM = 1000.0


class DepthPlausibilityWarning(HricaWarning):
    """A depth frame that is a valid array but an implausible depth image of the camera."""


class DepthPlausibility(NamedTuple):
    """What :func:`assess_depth_frame` found (on a fixed stride of the pixels).

    Attributes:
        valid_fraction: Fraction of pixels with a finite depth z ∈ [near, far].
        median: Median of the measured (finite, > 0) depths [m] (NaN if none).
        reasons: Why the frame is implausible, in words (empty: plausible).
        measured_fraction: Fraction of pixels with a measurement (finite, > 0).
    """

    valid_fraction: float
    median: float
    reasons: tuple[str, ...]
    measured_fraction: float = math.nan

    @property
    def plausible(self) -> bool:
        """No reason to doubt the frame."""
        return not self.reasons


def check_depth_input(depth: ArrayLike, stamp: float, near: float, depth_scale: float | None):
    """Refuse what cannot be a depth frame (see the module docstring); O(1) but for negative
    integer values. Returns the frame as an array.

    Raises:
        DepthFrameError: not 2-D, a non-numeric, boolean or too narrow integer dtype,
            negative integer depths, or a non-finite ``stamp``.
    """
    try:
        s = float(stamp)
    except (TypeError, ValueError) as exc:
        raise DepthFrameError(f"stamp must be a capture time [s], got {stamp!r}") from exc
    if not math.isfinite(s):
        raise DepthFrameError(f"stamp must be a finite capture time [s], got {stamp!r}")
    d = np.asarray(depth)
    if d.ndim != 2:
        raise DepthFrameError(f"a depth frame must be 2-D (H, W), got shape {d.shape}")
    kind = d.dtype.kind
    if kind not in "uif":
        raise DepthFrameError(
            f"depth dtype {d.dtype} cannot be a depth image; give uint16 (scaled, default "
            f"{_MM:g} units/m) or float metres"
        )
    if kind in "ui":
        scale = _MM if depth_scale is None else float(depth_scale)
        top = float(np.iinfo(d.dtype).max) / scale
        if top < near:
            raise DepthFrameError(
                f"depth dtype {d.dtype} holds at most {top:.3g} m at {scale:g} units/m, less "
                f"than the camera's near limit {near:g} m: not a depth image (an 8-bit "
                f"image?); give uint16 (scaled) or float metres"
            )
        if kind == "i" and d.size and d.min() < 0:
            raise DepthFrameError("integer depth must be ≥ 0 (0: no measurement), found < 0")
    return d


def assess_depth_frame(
    depth: ArrayLike, near: float, far: float, depth_scale: float | None = None
) -> DepthPlausibility:
    """Plausibility of a depth frame for a camera of range [near, far] [m].

    Args:
        depth: The frame (H, W): integers scaled by ``depth_scale`` (default 1000 units/m),
            floats in metres unless ``depth_scale`` is given.
        near, far: The camera's depth range [m].
        depth_scale: Units per metre, as for :meth:`~hrica.perception.DepthCamera.back_project`.
    """
    d = np.asarray(depth)
    flat = d.reshape(-1)
    stride = max(1, flat.size // SAMPLE_PIXELS)
    z = flat[::stride].astype(np.float64)
    is_int = d.dtype.kind in "ui"
    scale = (_MM if is_int else 1.0) if depth_scale is None else float(depth_scale)
    if scale != 1.0:
        z = z / scale
    n = max(z.size, 1)
    inside = np.count_nonzero((z >= near) & (z <= far))  # NaN compares False
    measured = z[np.isfinite(z) & (z > 0)]
    median = math.nan
    if measured.size:  # the (upper) median by a partial sort, ≈ 20x cheaper than np.median
        median = float(np.partition(measured, measured.size // 2)[measured.size // 2])
    valid = inside / n
    reasons = []
    if not measured.size:  # none in the sample: look at every pixel before saying so
        zf = flat.astype(np.float64)
        if not np.isfinite(zf).any():
            reasons.append("every pixel is NaN/inf")
        elif not np.count_nonzero(np.isfinite(zf) & (zf > 0)):
            reasons.append("every pixel is 0 (no measurement)")
    elif inside < MIN_VALID_FRACTION * measured.size:
        reasons.append(
            f"only {inside / measured.size:.0%} of the measured pixels have a depth in "
            f"[{near:g}, {far:g}] m"
        )
    if measured.size and not near <= median <= far:
        if not is_int and depth_scale is None and median > far and near <= median / _MM <= far:
            reasons.append(
                f"the median depth {median:g} looks like millimetres ({median / _MM:g} m in "
                f"metres): convert to metres or pass depth_scale={_MM:g}"
            )
        else:
            reasons.append(
                f"the median measured depth {median:.3g} m is outside the sensor range "
                f"[{near:g}, {far:g}] m (wrong depth_scale?)"
            )
    return DepthPlausibility(valid, median, tuple(reasons), measured.size / n)


def warn_if_implausible(
    depth: ArrayLike, stamp: float, camera, depth_scale: float | None, stacklevel: int = 3
) -> DepthPlausibility:
    """:func:`check_depth_input` and :func:`assess_depth_frame` for ``camera``; a
    :class:`DepthPlausibilityWarning` if the frame is implausible. The hook of
    :meth:`Perception.process <hrica.perception.Perception.process>`.

    Raises:
        DepthFrameError: the frame cannot be a depth image (see :func:`check_depth_input`),
            or not of this camera (its shape).
    """
    d = check_depth_input(depth, stamp, camera.near, depth_scale)
    if d.shape != camera.shape:
        raise DepthFrameError(
            f"depth frame has shape {d.shape}; this camera is {camera.width}×{camera.height}, "
            f"so the frame must have shape {camera.shape} (rows, columns)"
        )
    verdict = assess_depth_frame(d, camera.near, camera.far, depth_scale)
    if not verdict.plausible:
        warnings.warn(
            f"implausible depth frame at stamp {float(stamp):g} s: {'; '.join(verdict.reasons)}"
            " — the avoidance sees no obstacle in it",
            DepthPlausibilityWarning,
            stacklevel=stacklevel,
        )
    return verdict
