"""The numba cache shared between copies of the course: ``warm --to`` writes it, ``warm --from`` (or
``$COURSE_LIB_NUMBA_CACHE``, which ``make lab``'s ``warm`` reads) seeds another copy, whose kernels then load
instead of compiling; a cache that others can write is refused."""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("numba")

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.slow


def _warm(pythonpath: Path, *args: str, env_extra: dict | None = None):
    env = {k: v for k, v in os.environ.items() if k not in ("NUMBA_CACHE_DIR", "COURSE_LIB_NUMBA_CACHE")}
    env.update({"PYTHONPATH": str(pythonpath), **(env_extra or {})})
    return subprocess.run([sys.executable, "-m", "course_lib", "warm", *args], capture_output=True, text=True,
                          env=env, cwd=pythonpath, timeout=900)


def _clone(tmp_path: Path) -> Path:
    """Another copy of the course's package, as a second clone has it: new file times, no __pycache__."""
    clone = tmp_path / "second_student"
    shutil.copytree(ROOT / "course_lib", clone / "course_lib", copy_function=shutil.copyfile,
                    ignore=shutil.ignore_patterns("__pycache__"))
    return clone


def test_a_second_copy_of_the_course_loads_the_shared_cache_instead_of_compiling(tmp_path):
    shared = tmp_path / "shared-cache"
    first = _warm(ROOT, "--to", str(shared))
    assert first.returncode == 0, first.stderr
    assert "cache files copied to" in first.stdout and any(shared.glob("dynamics_fast.*.nbi"))
    clone = _clone(tmp_path)
    second = _warm(clone, env_extra={"COURSE_LIB_NUMBA_CACHE": str(shared)})      # what make lab runs
    assert second.returncode == 0, second.stderr
    assert "cache files copied from" in second.stdout, second.stdout
    assert ", 0 compiled, cached in " + str(clone / "course_lib" / "__pycache__") in second.stdout, second.stdout
    assert " 0 loaded from the cache" not in second.stdout


def test_a_cache_that_others_can_write_is_refused(tmp_path):
    shared = tmp_path / "shared-cache"
    shared.mkdir()
    shared.chmod(0o777)
    run = _warm(_clone(tmp_path), "--from", str(shared))
    assert run.returncode == 2
    assert run.stderr.strip().splitlines() == [
        f"error: warm --from: {shared}: a numba cache must belong to you or root and be writable by its owner only "
        f"(owner uid {os.getuid()}, mode 777); not used"], run.stderr
