"""A dependency-free progress bar for long runs (writes to stderr).

On a terminal the bar is redrawn in place (``\\r``, at most 10 times a second); on anything
else (a log file, a CI console, a pipe) it writes one line per 10 % instead, so logs hold no
``\\r`` redraws.
"""

from __future__ import annotations

import sys
import time
from typing import TextIO


class Progress:
    """``with Progress(total, "exp 1") as bar: bar.update(k)``.

    Args:
        total: Number of steps.
        label: Text before the bar.
        enabled: Report at all (default: only when ``stream`` is a terminal).
        stream: Where to write (default ``sys.stderr``).
    """

    def __init__(
        self, total: int, label: str = "", enabled: bool | None = None, stream: TextIO | None = None
    ) -> None:
        self.total = max(int(total), 1)
        self.label = label
        self.stream = stream or sys.stderr
        isatty = getattr(self.stream, "isatty", None)
        self.terminal = bool(isatty()) if callable(isatty) else False
        self.enabled = self.terminal if enabled is None else bool(enabled)
        self._last = 0.0
        self._decile = 0  # the last 10 % step written (non-terminal)
        self._start = time.perf_counter()

    def __enter__(self) -> Progress:
        return self

    def update(self, done: int) -> None:
        """Show ``done`` of ``total`` steps."""
        if not self.enabled:
            return
        frac = min(max(done / self.total, 0.0), 1.0)
        now = time.perf_counter()
        elapsed = now - self._start
        if not self.terminal:
            decile = int(frac * 10 + 1e-9)
            if decile > self._decile:
                self._decile = decile
                self.stream.write(f"{self.label} {decile * 10:3d}% {elapsed:6.1f}s\n")
                self.stream.flush()
            return
        if now - self._last < 0.1 and done < self.total:
            return
        self._last = now
        width = 30
        bar = "#" * int(frac * width) + "-" * (width - int(frac * width))
        self.stream.write(f"\r{self.label} [{bar}] {frac * 100:5.1f}% {elapsed:6.1f}s")
        self.stream.flush()

    def __exit__(self, *exc: object) -> None:
        if self.enabled:
            self.update(self.total)
            if self.terminal:
                self.stream.write("\n")
                self.stream.flush()
