"""Shared fixtures and named tolerances of the test suite."""
import os
from pathlib import Path

import numpy as np
import pytest

from course_lib import load_robot

#: Algebraic identities evaluated in float64 (two algorithms, one model): relative to the result's norm.
RTOL_ALGEBRA = 1e-10
#: Central finite differences with step H_FD on smooth functions of O(1) arguments: truncation ~ h^2.
H_FD = 1e-6
RTOL_FD = 1e-6

ROBOT_NAMES = ("planar_2r", "puma600", "irb140")


@pytest.fixture(params=ROBOT_NAMES)
def robot(request):
    """Every robot file the course ships."""
    return load_robot(request.param)


@pytest.fixture
def rng():
    """A seeded generator: every random draw in the tests is reproducible."""
    return np.random.default_rng(20261212)


def rel_err(a, b):
    """max |a - b| / max(max |b|, tiny): the relative error used throughout the tests."""
    a, b = np.asarray(a), np.asarray(b)
    return float(np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-300))


#: The environment variable naming the folder of the theses' OCR text (``000_...`` Son 1993,
#: ``001_...`` Hoifodt 2011).
SEEDS_ENV = "COURSE_SEEDS_DIR"


def seed_path(filename: str) -> Path:
    """The thesis text ``filename`` in the folder ``$COURSE_SEEDS_DIR``: every seed-dependent test
    finds it this way.  Missing: the test skips with the reason, except in CI (``CI=true``), where
    the text is provided and a missing one is a failure (as a missing Chromium is)."""
    folder = os.environ.get(SEEDS_ENV)
    if not folder:
        reason = f"{SEEDS_ENV} is unset: the thesis text {filename} is read from that folder"
    elif not (Path(folder) / filename).is_file():
        reason = f"{SEEDS_ENV}={folder!r} holds no {filename}"
    else:
        return Path(folder) / filename
    if os.environ.get("CI", "").lower() == "true":
        pytest.fail(reason + " -- in CI the seed-dependent tests must run")
    pytest.skip(reason)
