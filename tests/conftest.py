"""Shared test set-up: one thread for numeric libraries, EGL for offscreen rendering, and the
``slow`` / ``hw`` markers skipped unless asked for (``--runslow``, ``--runhw``)."""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MUJOCO_GL", "egl")

import pytest


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addoption("--runslow", action="store_true", help="run tests marked slow")
    parser.addoption("--runhw", action="store_true", help="run tests that need a real robot")


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        if "slow" in item.keywords and not config.getoption("--runslow"):
            item.add_marker(pytest.mark.skip(reason="slow: run with --runslow"))
        if "hw" in item.keywords and not config.getoption("--runhw"):
            item.add_marker(pytest.mark.skip(reason="needs a real robot: run with --runhw"))
