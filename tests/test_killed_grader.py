"""A grader killed with SIGKILL leaves no process behind, and its next run removes its folders (the real CLI).

Each test starts ``python -m course_lib grade`` (or ``grade-class -j 2``) on the toy notebook with a given
cell that starts a ``sleep`` in a session of its own (as the meshcat viewer server is started) and then
sleeps, waits until that cell runs, SIGKILLs the grader's own pid only, and looks for the processes of
that run: the grader's descendants seen just before the kill (matched by pid and start time) and every
process whose command line or environment names the run's temporary folder, or that is one of its
sleeps (a unique duration).  Nothing else on the machine is looked at.
"""
from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest
from nbformat.v4 import new_code_cell

import grading_toys as toys
from course_lib.grading import memory_cgroup, release
from course_lib.grading.lifetime import BASE_PREFIX, argv, descendants, running, start_time
from course_lib.grading.sandbox import sandbox_status

ROOT = Path(__file__).resolve().parent.parent

pytestmark = [pytest.mark.slow,
              pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc, needs prctl")]

_SLOW_CELL = """import os, subprocess, time
if {condition}:
    subprocess.Popen(["sleep", "{mark}"], start_new_session=True)
    time.sleep(300)"""


def _mark(k: int) -> str:
    """A sleep duration no other process on the machine uses: the test's pid in its decimals."""
    return f"{700 + k}.{os.getpid()}"


def _reference(folder: Path, mark: str, *, always: bool) -> Path:
    """The toy reference with the slow cell after its setup: always, or only where ``slow.flag`` is
    (a submission holding it: the student's run is slow, the trusted run of the reference is not)."""
    nb = toys.reference_notebook()
    condition = "True" if always else 'os.path.exists("slow.flag")'
    nb.cells.insert(1, new_code_cell(_SLOW_CELL.format(condition=condition, mark=mark)))
    toys.write(nb, folder / toys.NAME)
    return folder


def _student(ref: Path, folder: Path) -> Path:
    release(folder, ref, force=True, complete=False)
    (folder / "slow.flag").write_text("sleep in the student's run\n")
    return folder


@pytest.fixture(scope="module")
def cache(tmp_path_factory, warm_numba):
    """One grading cache for the module, with the session's warm numba kernels."""
    return toys.grading_cache(tmp_path_factory.mktemp("cache"), warm_numba)


@pytest.fixture(scope="module")
def flagged(tmp_path_factory):
    """(reference, mark) of the tests that kill the student's run: one trusted run, cached, for all."""
    mark = _mark(1)
    return _reference(tmp_path_factory.mktemp("ref"), mark, always=False), mark


@pytest.fixture
def grader_tmp():
    """The grader's TMPDIR: short (the kernel's sockets live under it) and this test's own."""
    d = Path(tempfile.mkdtemp(prefix="kg-"))
    yield d
    shutil.rmtree(d, ignore_errors=True)


def _needs_sandbox(sandboxed: bool) -> list[str]:
    if not sandboxed:
        return ["--no-sandbox"]
    ok, why = sandbox_status()
    if not ok:
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail(f"bubblewrap must work in CI: {why}")
        pytest.skip(why)
    return []


def _env(tmpdir: Path) -> dict:
    return dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]).rstrip(os.pathsep),
                TMPDIR=str(tmpdir))


def _sleepers(mark: str) -> list[int]:
    return [int(e) for e in os.listdir("/proc") if e.isdigit() and argv(int(e)) == ["sleep", mark]
            and running(int(e))]


def _naming(tmpdir: Path) -> list[int]:
    """Live processes whose command line or environment names ``tmpdir``."""
    needle = os.fsencode(tmpdir)
    found = []
    for e in filter(str.isdigit, os.listdir("/proc")):
        for what in ("cmdline", "environ"):
            try:
                if needle in Path(f"/proc/{e}/{what}").read_bytes() and running(int(e)):
                    found.append(int(e))
                    break
            except OSError:
                pass
    return found


def _start(args: list[str], tmpdir: Path) -> subprocess.Popen:
    log = open(tmpdir / "grader.log", "wb")
    with log:
        return subprocess.Popen([sys.executable, "-m", "course_lib", *args], env=_env(tmpdir), cwd=ROOT,
                                stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT)


def _log(tmpdir: Path) -> str:
    return (tmpdir / "grader.log").read_text(errors="replace")[-3000:]


def _kill_when_sleeping(grader: subprocess.Popen, mark: str, n: int, tmpdir: Path) -> set:
    """Wait until ``n`` kernels of the grader run the slow cell, SIGKILL the grader; return its processes."""
    deadline = time.monotonic() + 300        # a first run warms the numba cache
    while True:
        below = descendants(grader.pid)
        sleepers = [p for p in _sleepers(mark) if p in below]
        if len(sleepers) >= n:
            break
        if grader.poll() is not None:
            pytest.fail(f"the grader exited ({grader.returncode}) before its kernels ran the slow cell:\n"
                        + _log(tmpdir))
        if time.monotonic() > deadline:
            grader.kill()
            grader.wait()
            pytest.fail("no kernel ran the slow cell within 300 s:\n" + _log(tmpdir))
        time.sleep(0.1)
    below = [p for p in descendants(grader.pid) if running(p)]
    kernels = [p for p in below if argv(p)[1:3] == ["-m", "ipykernel_launcher"]]
    assert len(kernels) >= n, [argv(p) for p in below]
    seen = {(p, start_time(p)) for p in below} | {(p, start_time(p)) for p in _naming(tmpdir)}
    os.kill(grader.pid, signal.SIGKILL)      # the grader's own pid only
    grader.wait()
    return seen


def _left(seen: set, mark: str, tmpdir: Path) -> set:
    alive = {p for p, t in seen if running(p) and start_time(p) == t}
    return alive | set(_sleepers(mark)) | set(_naming(tmpdir))


def _assert_nothing_left(seen: set, mark: str, tmpdir: Path) -> None:
    deadline = time.monotonic() + 15
    while (left := _left(seen, mark, tmpdir)) and time.monotonic() < deadline:
        time.sleep(0.1)
    described = sorted(" ".join(argv(p))[:160] for p in left)
    for p in left:                           # a failing test leaves nothing running either
        try:
            os.kill(p, signal.SIGKILL)
        except ProcessLookupError:
            pass
    assert described == [], f"processes of the killed grader still run 15 s later: {described}"


def _cgroups_of(pid: int) -> list:
    """The kernel memory cgroups of the grading run of ``pid`` (none where no cgroup can be made)."""
    route, _ = memory_cgroup.route()
    if route is None:
        return []
    return sorted(p.name for p in route.parent.iterdir()
                  if p.name.startswith(f"{memory_cgroup.PREFIX}{os.getuid()}-{pid}-"))


def _assert_rerun_sweeps(grader_pid: int, tmpdir: Path, ref: Path, cache: Path) -> None:
    """The killed run left its folder (with a connection key) and its kernels' memory cgroups; the next run
    removes them, not a live run's."""
    base = tmpdir / f"{BASE_PREFIX}{os.getuid()}"
    killed = [p for p in base.iterdir() if p.name.startswith(f"{grader_pid}-")]
    assert len(killed) == 1 and list(killed[0].glob("kernel-*/ipc/kernel.json")), sorted(base.rglob("*"))
    if memory_cgroup.status()[0]:
        assert _cgroups_of(grader_pid), "the killed grader's kernel had no memory cgroup"
        live_cgroup = memory_cgroup.MemoryCgroup(memory_cgroup.route()[0], 2**30)   # this test process's
    live = base / f"{os.getpid()}-{start_time(os.getpid())}"      # this test process is a live run
    live.mkdir()
    (live / "keep").write_text("a live run's file\n")
    r = subprocess.run([sys.executable, "-m", "course_lib", "grade", str(tmpdir / "nobody"), "--reference",
                        str(ref), "--cache-dir", str(cache), "--no-sandbox"], env=_env(tmpdir), cwd=ROOT,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 2 and "does not exist" in r.stderr, r.stdout + r.stderr
    assert sorted(p.name for p in base.iterdir()) == [live.name]    # and the rerun removed its own at exit
    assert (live / "keep").read_text() == "a live run's file\n"
    assert _cgroups_of(grader_pid) == []
    if memory_cgroup.status()[0]:
        assert live_cgroup.path.is_dir()
        live_cgroup.remove()


def test_grade_killed_during_the_trusted_run(cache, grader_tmp, tmp_path):
    """The issue's case: the reference's trusted run is unsandboxed whatever the grade's sandbox."""
    mark = _mark(0)
    ref = _reference(tmp_path / "ref", mark, always=True)
    stu = _student(ref, tmp_path / "stu")
    grader = _start(["grade", str(stu), "--reference", str(ref), "--cache-dir", str(cache),
                     "--cell-timeout", "600", *_needs_sandbox(True)], grader_tmp)
    seen = _kill_when_sleeping(grader, mark, 1, grader_tmp)
    _assert_nothing_left(seen, mark, grader_tmp)
    _assert_rerun_sweeps(grader.pid, grader_tmp, ref, cache)


@pytest.mark.parametrize("sandboxed", [True, False], ids=["sandboxed", "no-sandbox"])
def test_grade_killed_during_the_students_run(cache, flagged, grader_tmp, tmp_path, sandboxed):
    ref, mark = flagged
    stu = _student(ref, tmp_path / "stu")
    grader = _start(["grade", str(stu), "--reference", str(ref), "--cache-dir", str(cache),
                     "--cell-timeout", "600", *_needs_sandbox(sandboxed)], grader_tmp)
    seen = _kill_when_sleeping(grader, mark, 1, grader_tmp)
    _assert_nothing_left(seen, mark, grader_tmp)
    _assert_rerun_sweeps(grader.pid, grader_tmp, ref, cache)


@pytest.mark.parametrize("sandboxed", [True, False], ids=["sandboxed", "no-sandbox"])
def test_grade_class_with_two_jobs_killed(cache, flagged, grader_tmp, tmp_path, sandboxed):
    ref, mark = flagged
    stu = _student(ref, tmp_path / "class" / "s1")
    shutil.copytree(stu, tmp_path / "class" / "s2")
    grader = _start(["grade-class", str(tmp_path / "class"), "-o", str(tmp_path / "book.csv"), "-j", "2",
                     "--reference", str(ref), "--cache-dir", str(cache), "--cell-timeout", "600",
                     *_needs_sandbox(sandboxed)], grader_tmp)
    seen = _kill_when_sleeping(grader, mark, 2, grader_tmp)
    _assert_nothing_left(seen, mark, grader_tmp)
    _assert_rerun_sweeps(grader.pid, grader_tmp, ref, cache)


def test_a_run_folder_that_is_not_ours_is_refused(grader_tmp, tmp_path):
    """A link (or a file) where the runs' folder should be: the grader refuses, naming it, and writes nothing."""
    base = grader_tmp / f"{BASE_PREFIX}{os.getuid()}"
    (tmp_path / "elsewhere").mkdir()
    base.symlink_to(tmp_path / "elsewhere")
    r = subprocess.run([sys.executable, "-m", "course_lib", "grade", str(tmp_path), "--no-sandbox"],
                       env=_env(grader_tmp), cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and f"error: {str(base)!r} is not a folder of this user" in r.stderr, r.stdout + r.stderr
    assert list((tmp_path / "elsewhere").iterdir()) == []
