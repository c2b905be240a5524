"""The one switch of every compiled (Numba) path in hrica.

``enabled()`` is True when Numba imports and the environment variable ``HRICA_FAST`` is not
``0``; ``set_enabled(flag)`` changes it at run time and ``disabled()`` turns it off inside a
``with`` block. Each compiled kernel is tested equal to the readable function it is generated
from (or stands for); with the switch off that function (or Coal, for distances) runs instead.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager

from .exceptions import InvalidParameterError

try:  # the import probe: numba is optional (extra ``hrica[fast]``)
    import numba  # noqa: F401

    HAVE_NUMBA = True
except ImportError:  # pragma: no cover - exercised where numba is absent
    HAVE_NUMBA = False

__all__ = ["HAVE_NUMBA", "disabled", "enabled", "set_enabled"]

_state = {"on": HAVE_NUMBA and os.environ.get("HRICA_FAST", "1").strip() != "0"}


def enabled() -> bool:
    """True if the compiled paths are used."""
    return _state["on"]


def set_enabled(flag: bool) -> None:
    """Use the compiled paths (True) or the readable ones (False).

    Raises:
        InvalidParameterError: True without Numba installed, or not a bool.
    """
    if not isinstance(flag, bool):
        raise InvalidParameterError(f"flag must be True or False, got {flag!r}")
    if flag and not HAVE_NUMBA:
        raise InvalidParameterError(
            "compiled paths need numba (pip install 'hrica[fast]'); it is not installed"
        )
    _state["on"] = flag


@contextmanager
def disabled() -> Iterator[None]:
    """Run the readable (uncompiled) paths inside the ``with`` block."""
    before = _state["on"]
    _state["on"] = False
    try:
        yield
    finally:
        _state["on"] = before
