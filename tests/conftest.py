"""Shared test fixtures.

- numpy floating-point errors (overflow, invalid, divide) raise inside every test;
- ``rng``: a seeded numpy Generator;
- ``full_checks``: False by default. Tests marked ``slow`` run in a reduced form unless
  ``GRANFLOW_FULL=1`` (``GRANFLOW_FULL=1 pytest -m slow`` runs the long physics checks).
"""

from __future__ import annotations

import os

import numpy as np
import pytest


@pytest.fixture(autouse=True)
def _numpy_errors_raise():
    with np.errstate(over="raise", invalid="raise", divide="raise"):
        yield


@pytest.fixture
def rng():
    return np.random.default_rng(20261213)


@pytest.fixture(scope="session")
def full_checks() -> bool:
    return os.environ.get("GRANFLOW_FULL", "") not in ("", "0")
