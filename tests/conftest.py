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


@pytest.fixture(scope="session")
def warm_numba(tmp_path_factory):
    """The course's numba kernels compiled once per test run (about 20 s) into a folder that every grading
    cache of the run links to (``grading_toys.grading_cache``), as a lecturer's graders share
    ``~/.cache/course_lib``: a cache made empty would compile them again for each test.  The parallel run's
    processes (pytest-xdist) share one folder beside their own: the first compiles, under a lock, and the
    others find its stamp."""
    import fcntl

    from course_lib.grading.grader import warm_numba_cache

    root = tmp_path_factory.getbasetemp()
    if os.environ.get("PYTEST_XDIST_WORKER"):
        root = root.parent                      # the run's folder, above each worker's own
    folder = root / "numba-warm"
    with open(root / "numba-warm.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        problem = warm_numba_cache(folder)
    assert problem is None, problem
    return folder


@pytest.fixture
def cache_dir(tmp_path, warm_numba):
    """A new, empty grading cache for this test (``tmp_path/cache``), with the session's warm numba kernels."""
    import grading_toys

    return grading_toys.grading_cache(tmp_path / "cache", warm_numba)


@pytest.fixture(scope="session")
def course_grader(tmp_path_factory, warm_numba):
    """A grader of the course's own notebooks (COURSE_TEST_NOTEBOOKS may limit them), for the whole session."""
    import course_variants as cv
    import grading_toys
    from course_lib.grading import Grader

    only = [p.name for p in cv.notebooks()] if cv.ONLY else None
    return Grader(cv.NB_DIR, only=only, secret="course-test", jobs=2, cell_timeout=300, notebook_timeout=900,
                  cache_dir=grading_toys.grading_cache(tmp_path_factory.mktemp("course-cache"), warm_numba))


@pytest.fixture(scope="session")
def course_folders(course_grader, tmp_path_factory):
    """The course's variants (``course_variants.variants``), all written first and prepared together: one
    trusted run per reference notebook for the session."""
    import course_variants as cv

    out = cv.variants(tmp_path_factory.mktemp("course-variants"))
    course_grader.prepare([(k, v) for k, v in out.items() if k != "wrong covered"])
    return out


#: Test files whose tests the parallel run (pytest-xdist, ``--dist loadgroup``) hands out one by one: each
#: test makes what it grades, and the module's fixtures are cheap to make once per worker.  Every other
#: file's tests stay together on one worker, so that its module and session fixtures (a JupyterHub, an
#: nbgrader course, the course's trusted runs) are made once.
SPLIT_FILES = {"test_grading.py", "test_jupyterlab.py", "test_guard_attacks.py"}
#: The files whose group takes longest (measured: 90-220 s each on two busy cores), started first.
LONGEST_FIRST = ("test_nbgrader.py", "test_jupyterhub.py", "test_grading_course.py", "test_killed_grader.py",
                 "test_wheel.py")


def pytest_collection_modifyitems(config, items):
    """Each file one xdist group (but SPLIT_FILES), LONGEST_FIRST first, then the other files with slow tests,
    so that a parallel run ends with the short ones (a run without xdist ignores the groups)."""
    for item in items:
        if item.path.name not in SPLIT_FILES and not item.get_closest_marker("xdist_group"):
            item.add_marker(pytest.mark.xdist_group(item.path.name))
    slow_files = {item.path for item in items if item.get_closest_marker("slow")}

    def order(item):        # a stable sort: each file's tests keep their order
        name = item.path.name
        return (LONGEST_FIRST.index(name) if name in LONGEST_FIRST else len(LONGEST_FIRST), item.path not in slow_files)

    items.sort(key=order)
