"""Shared simulated runs for the simulator tests (short durations keep the suite fast)."""

from __future__ import annotations

import pytest

from prism_ecu.sim import SimResult, simulate

POLE_SHORT = {"duration_s": 45.0}
TRACTOR_SHORT = {"duration_s": 80.0, "passes": 2}


@pytest.fixture(scope="session")
def pole_noisy() -> SimResult:
    """Default ("mixed") pole run, real sensor errors, seed 3."""
    return simulate("pole", 3, **POLE_SHORT)


@pytest.fixture(scope="session")
def pole_ideal() -> SimResult:
    """The same run as :func:`pole_noisy` with ideal sensors."""
    return simulate("pole", 3, ideal=True, **POLE_SHORT)


@pytest.fixture(scope="session")
def tractor_noisy() -> SimResult:
    """Two-pass tractor run with real sensor errors, seed 5."""
    return simulate("tractor", 5, **TRACTOR_SHORT)


@pytest.fixture(scope="session")
def tractor_ideal() -> SimResult:
    """The same run as :func:`tractor_noisy` with ideal sensors."""
    return simulate("tractor", 5, ideal=True, **TRACTOR_SHORT)
