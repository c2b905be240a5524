"""Shared parts of the fuzz harness (tests/test_fuzz_*.py): hypothesis profiles and tallies.

Profiles (``HRICA_FUZZ_PROFILE``): ``ci`` (default: few examples, derandomized, so CI runs
the same inputs on every machine) and ``deep`` (many random examples, for a local soak of
the API: ``HRICA_FUZZ_PROFILE=deep pytest tests/test_fuzz_*.py``).

Every fuzzed call is classified with :func:`outcome`: ``ok`` (a valid result), or the name
of the :class:`~hrica.HricaError` subclass it raised; anything else fails the test. The
tallies are printed at the end of each fuzz module (inputs tried, outcomes by type).
"""

from __future__ import annotations

import os
from collections import Counter
from collections.abc import Callable
from typing import Any

from hypothesis import HealthCheck, settings

import hrica

settings.register_profile(
    "ci",
    max_examples=int(os.environ.get("HRICA_FUZZ_EXAMPLES", "40")),
    derandomize=True,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
    database=None,
)
settings.register_profile(
    "deep",
    max_examples=int(os.environ.get("HRICA_FUZZ_EXAMPLES", "2000")),
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
PROFILE = os.environ.get("HRICA_FUZZ_PROFILE", "ci")
settings.load_profile(PROFILE)

#: (area, outcome) -> count, for the whole session.
TALLY: Counter[tuple[str, str]] = Counter()


def outcome(area: str, call: Callable[[], Any]) -> tuple[str, Any]:
    """Run ``call``: ``("ok", result)`` or ``(error type name, error)`` for a HricaError
    with a message. Any other exception propagates (the fuzz test fails on it)."""
    try:
        result = call()
    except hrica.HricaError as exc:
        assert str(exc).strip(), f"{type(exc).__name__} without a message"
        name = type(exc).__name__
        TALLY[area, name] += 1
        return name, exc
    TALLY[area, "ok"] += 1
    return "ok", result


def report(areas: tuple[str, ...]) -> list[str]:
    """Lines ``area: N inputs; ok k, ErrorType m, ...`` for ``areas``."""
    lines = []
    for area in areas:
        counts = {o: n for (a, o), n in TALLY.items() if a == area}
        total = sum(counts.values())
        parts = ", ".join(f"{o} {n}" for o, n in sorted(counts.items(), key=lambda x: -x[1]))
        lines.append(f"fuzz [{PROFILE}] {area}: {total} inputs; {parts}")
    return lines


def emit(request, areas: tuple[str, ...]) -> None:
    """Print the tallies of ``areas`` past pytest's capture (and append them, as lines, to the
    file named by ``HRICA_FUZZ_REPORT`` if set)."""
    lines = report(areas)
    capture = request.config.pluginmanager.getplugin("capturemanager")
    if capture is not None:
        with capture.global_and_fixture_disabled():
            print("\n" + "\n".join(lines))
    else:
        print("\n".join(lines))
    path = os.environ.get("HRICA_FUZZ_REPORT")
    if path:
        with open(path, "a") as f:
            f.write("\n".join(lines) + "\n")
