"""``with obj:`` closes ``obj``: the one context-manager behaviour of hrica's resources."""

from __future__ import annotations

from typing import Any, TypeVar

_T = TypeVar("_T", bound="ClosesOnExit")

__all__ = ["ClosesOnExit"]


class ClosesOnExit:
    """Mixin for objects with a ``close()``: leaving a ``with`` block calls it, on normal exit,
    on an exception and on Ctrl-C alike (servers stop, robots halt, workers end)."""

    def close(self) -> None:  # pragma: no cover - every user defines it
        raise NotImplementedError

    def __enter__(self: _T) -> _T:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()
