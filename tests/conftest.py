"""Shared fixtures: robots are loaded once per session."""

from __future__ import annotations

import numpy as np
import pytest

import hrica


@pytest.fixture(scope="session")
def dia10_left() -> hrica.Robot:
    return hrica.load_robot("dia10_left")


@pytest.fixture(scope="session")
def robot(dia10_left: hrica.Robot) -> hrica.Robot:
    """The default robot of the tests: the paper's n = 8 DIA10."""
    return dia10_left


@pytest.fixture(scope="session")
def dia10() -> hrica.Robot:
    return hrica.load_robot("dia10")


@pytest.fixture(scope="session")
def panda() -> hrica.Robot:
    return hrica.load_robot("panda")


@pytest.fixture()
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)
