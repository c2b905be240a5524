"""The closest-point functions of :mod:`hrica.geometry.closest`, compiled (Numba), for kernels.

A kernel compiled from its Python source takes these as globals (``closest_segment_box`` etc.):
the same functions, so the same numbers as the numpy definitions that call them.
"""

from __future__ import annotations

__all__ = ["compiled_closest"]

_NAMES = ("closest_segment_point", "closest_segment_segment", "closest_segment_box")
_CACHE: dict = {}


def compiled_closest() -> dict:
    """name → the Numba compilation of ``closest_segment_point``, ``closest_segment_segment``
    and ``closest_segment_box`` (their helpers compiled too), once per process (from Numba's
    disk cache after the first run).

    Raises:
        ImportError: Numba is not installed.
    """
    if not _CACHE:
        import numba

        from . import closest as cl

        jit = numba.njit(cache=True)
        g = dict(vars(cl))
        g["_clamp01"], g["_slope"] = jit(cl._clamp01), jit(cl._slope)
        for name in _NAMES:
            f = getattr(cl, name)
            _CACHE[name] = jit(type(f)(f.__code__, g, name))
    return dict(_CACHE)
