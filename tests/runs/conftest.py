"""Fixtures of the run-store and runner tests: the fake solvers of ``fake_solvers.py``."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))

import fake_solvers


@pytest.fixture
def fakes(monkeypatch):
    """The fake solvers registered for this test (``engine.solver = "fake"`` ...)."""
    fake_solvers.register(monkeypatch)
    return fake_solvers


@pytest.fixture
def fake_scene(fakes):
    """The built-in dilation scene, run by a fake solver: ``fake_scene("fake-failing")``."""
    from granflow import load_scene

    def make(solver="fake", *overrides):
        return load_scene("dilation", [f"engine.solver={solver}", *overrides])

    return make
