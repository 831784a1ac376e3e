"""Shared test set-up: one thread for numeric libraries, EGL for offscreen rendering, the
``slow`` / ``hw`` markers skipped unless asked for (``--runslow``, ``--runhw``), and the
hypothesis profiles: ``ci`` (the default: derandomized) and ``deep`` (``--deep``: ten times the
examples, random)."""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MUJOCO_GL", "egl")

import pytest
from hypothesis import HealthCheck, settings

_QUIET = [HealthCheck.too_slow, HealthCheck.data_too_large]
settings.register_profile("ci", derandomize=True, deadline=None, suppress_health_check=_QUIET, print_blob=True)
settings.register_profile("deep", derandomize=False, deadline=None, suppress_health_check=_QUIET, print_blob=True)


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addoption("--runslow", action="store_true", help="run tests marked slow")
    parser.addoption("--runhw", action="store_true", help="run tests that need a real robot")
    parser.addoption("--deep", action="store_true", help="property tests: 10x the examples, random (not derandomized)")


def pytest_configure(config: pytest.Config) -> None:
    settings.load_profile("deep" if config.getoption("--deep") else "ci")


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        if "slow" in item.keywords and not config.getoption("--runslow"):
            item.add_marker(pytest.mark.skip(reason="slow: run with --runslow"))
        if "hw" in item.keywords and not config.getoption("--runhw"):
            item.add_marker(pytest.mark.skip(reason="needs a real robot: run with --runhw"))
