"""The one compiled-path switch ``hrica.fast``: environment, runtime toggle, deprecated aliases."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from hrica import fast

ROOT = Path(__file__).resolve().parents[1]


def _enabled_in_subprocess(**env: str) -> str:
    full = {k: v for k, v in os.environ.items() if k not in ("HRICA_FAST", "HRICA_NO_NUMBA")}
    full.update(env, PYTHONPATH=str(ROOT))
    code = "import warnings; warnings.simplefilter('error'); import hrica.fast as f; "
    code += "print(f.enabled())"
    run = subprocess.run(
        [sys.executable, "-c", code], env=full, capture_output=True, text=True, check=False
    )
    return run.stdout.strip() or run.stderr.strip().splitlines()[-1]


def test_environment_variable_sets_the_initial_state():
    on = str(fast.available())
    assert _enabled_in_subprocess() == on
    assert _enabled_in_subprocess(HRICA_FAST="1") == on
    assert _enabled_in_subprocess(HRICA_FAST="0") == "False"


def test_a_bad_environment_value_is_a_configuration_error_naming_the_valid_ones():
    out = _enabled_in_subprocess(HRICA_FAST="yes")
    assert "ConfigurationError" in out and "HRICA_FAST must be 0" in out


def test_the_old_environment_variable_still_switches_off_with_a_deprecation_warning():
    out = _enabled_in_subprocess(HRICA_NO_NUMBA="1")
    assert "DeprecationWarning" in out and "HRICA_FAST=0" in out


def test_disabled_switches_off_and_restores_the_previous_state():
    before = fast.enabled()
    with fast.disabled():
        assert fast.enabled() is False
        with fast.disabled():
            assert fast.enabled() is False
        assert fast.enabled() is False
    assert fast.enabled() is before
    with pytest.raises(RuntimeError), fast.disabled():
        raise RuntimeError("restored even on error")
    assert fast.enabled() is before


def test_set_enabled_cannot_switch_on_without_numba(monkeypatch):
    before = fast.enabled()
    try:
        fast.set_enabled(False)
        assert not fast.enabled()
        fast.set_enabled(True)
        assert fast.enabled() is fast.available()
        monkeypatch.setattr(fast, "_AVAILABLE", False)
        fast.set_enabled(True)
        assert fast.enabled() is False
    finally:
        monkeypatch.undo()
        fast.set_enabled(before)


def test_perception_compiled_kernels_is_a_deprecated_alias_of_the_switch():
    from hrica.perception import compiled_kernels

    before = fast.enabled()
    try:
        with pytest.warns(DeprecationWarning, match="hrica.fast"):
            assert compiled_kernels(False) is False
        assert fast.enabled() is False
        with pytest.warns(DeprecationWarning):
            assert compiled_kernels() is False
    finally:
        fast.set_enabled(before)
