"""The one switch for every compiled (Numba) path of hrica.

Each hot formula is defined once, as a readable numpy function in the paper's notation; where
a loop is too slow in numpy, a Numba kernel *tested equal to that function* runs instead. This
module decides, at every call, which of the two runs:

- environment variable ``HRICA_FAST``: ``0`` starts with the compiled paths off, ``1`` (or
  unset) on when Numba imports (read once, when hrica is imported);
- :func:`set_enabled` at run time, :func:`disabled` for a block of code;
- :func:`enabled` says which path runs now.

Numba is optional (extra ``hrica[fast]``). Without it the numpy paths run, which compute the
same numbers (to rounding; the tests compare both), and :func:`set_enabled` ``(True)`` keeps
them off.

Example::

    import hrica.fast

    with hrica.fast.disabled():  # the numpy definitions only, e.g. as a reference
        step = controller.step(state, sample)
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Iterator
from contextlib import contextmanager

from .exceptions import ConfigurationError

__all__ = ["available", "disabled", "enabled", "set_enabled"]

try:  # the import probe: numba is optional
    import numba  # noqa: F401
except ImportError:  # pragma: no cover - exercised where numba is absent
    _AVAILABLE = False
else:
    _AVAILABLE = True


def _from_environment() -> bool:
    value = os.environ.get("HRICA_FAST", "1").strip()
    if value not in ("0", "1", ""):
        raise ConfigurationError(
            f"HRICA_FAST must be 0 (compiled paths off) or 1 (on, the default), got {value!r}"
        )
    on = value != "0"
    if os.environ.get("HRICA_NO_NUMBA"):  # the variable of hrica ≤ 0.1
        warnings.warn(
            "HRICA_NO_NUMBA is deprecated: set HRICA_FAST=0", DeprecationWarning, stacklevel=3
        )
        on = False
    return on


_enabled = _AVAILABLE and _from_environment()


def available() -> bool:
    """True if Numba imports (the compiled paths can be switched on)."""
    return _AVAILABLE


def enabled() -> bool:
    """True if the compiled paths run now (Numba installed and the switch on)."""
    return _enabled


def set_enabled(flag: bool) -> None:
    """Switch the compiled paths on or off for the whole process.

    Switching on without Numba keeps them off (the numpy paths compute the same).
    """
    global _enabled
    _enabled = bool(flag) and _AVAILABLE


@contextmanager
def disabled() -> Iterator[None]:
    """Run a block with the compiled paths off; the previous state is restored after it."""
    before = _enabled
    set_enabled(False)
    try:
        yield
    finally:
        set_enabled(before)
