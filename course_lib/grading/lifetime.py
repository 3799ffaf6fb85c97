"""Whatever ends a grading run, its processes and temporary folders end with it.

A grader killed by SIGKILL (the OOM killer, a lost ssh session, a timeout) runs no clean-up code, so
nothing it started may depend on one:

* **Processes.**  A sandboxed kernel dies with its grader through bubblewrap (``--die-with-parent``
  and a PID namespace: when bubblewrap goes, every process inside goes).  Every other process the
  grader starts (the unsandboxed kernel of a trusted run or of ``--no-sandbox``, the numba warm-up)
  runs under :func:`supervised`: a small supervisor (this file run as a script) that becomes the
  subreaper of everything the command starts, asks for ``SIGTERM`` when the grader dies
  (``PR_SET_PDEATHSIG``, checked against the grader's pid after it is set, so a grader that died just
  before is noticed too), and then kills every process below it, a daemon that left the session
  included; the command itself gets ``SIGKILL`` when the supervisor dies.  The supervisor also kills
  what is left below it when the command exits, and exits with the command's status (128 + the signal
  number for a signal, as bubblewrap does).
* **Folders.**  Every temporary folder of a run is under one folder, :func:`run_folder`
  (``<tmp>/course-lib-grading-<uid>/<pid>-<start time>``), removed at a normal exit; the first call in
  a process removes the folders of runs whose process is gone (:func:`sweep`; a live run, recognised
  by its pid and the start time of that pid, is left alone), and the memory cgroups of the kernels of
  such runs (:func:`.memory_cgroup.sweep`).

The parent-death signal is sent when the *thread* that started the process ends: start and stop a
kernel in the same thread (the grader does, one task per kernel).

Only the standard library is imported here: the supervisor runs this file with ``python -I -S``.
"""
from __future__ import annotations

import atexit
import os
import re
import shutil
import signal
import sys
import tempfile
import threading
import time
from pathlib import Path

__all__ = ["supervised", "run_folder", "sweep", "descendants", "running", "start_time", "argv", "run_name",
           "run_alive", "BASE_PREFIX"]

#: The name of the folder (in the system's temporary folder) holding the run folders, before the uid.
BASE_PREFIX = "course-lib-grading-"
_RUN_NAME = re.compile(r"^(\d+)-(\d+)$")
_PR_SET_PDEATHSIG = 1
_PR_SET_CHILD_SUBREAPER = 36

_lock = threading.Lock()
_run_folder: Path | None = None


# ---- processes (Linux /proc) ------------------------------------------------------------------------
def _stat_fields(pid: int) -> list[str] | None:
    """The fields of /proc/pid/stat after the command name (field 3, the state, first), or None."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()
    except (OSError, IndexError):
        return None


def start_time(pid: int) -> int | None:
    """When the process started, in clock ticks since boot (with the pid, it names one process)."""
    fields = _stat_fields(pid)
    return int(fields[19]) if fields else None


def running(pid: int) -> bool:
    """pid exists and is not a zombie."""
    fields = _stat_fields(pid)
    return fields is not None and fields[0] != "Z"


def argv(pid: int) -> list[str]:
    """The command line of a process ([] if it is gone or a zombie)."""
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as f:
            return f.read().decode(errors="replace").split("\0")[:-1]
    except OSError:
        return []


def descendants(pid: int) -> list[int]:
    """Every descendant of pid (zombies included), children before grandchildren."""
    children: dict[int, list[int]] = {}
    for entry in os.listdir("/proc") if os.path.isdir("/proc") else ():
        if entry.isdigit():
            fields = _stat_fields(int(entry))
            if fields:
                children.setdefault(int(fields[1]), []).append(int(entry))
    out, todo = [], [pid]
    while todo:
        kids = children.get(todo.pop(0), [])
        out += kids
        todo += kids
    return out


# ---- the supervisor ---------------------------------------------------------------------------------
def supervised(cmd: list[str]) -> list[str]:
    """The command line running ``cmd`` under a supervisor that ends it, and all it starts, with this process.

    Linux only (it needs ``prctl``); elsewhere ``cmd`` is returned unchanged.
    """
    if not sys.platform.startswith("linux"):
        return list(cmd)
    return [sys.executable, "-I", "-S", os.path.abspath(__file__), str(os.getpid()), *cmd]


def _prctl(option: int, value: int) -> None:
    import ctypes

    libc = ctypes.CDLL(None, use_errno=True)
    if libc.prctl(option, value, 0, 0, 0) != 0:
        err = ctypes.get_errno()
        raise OSError(err, f"prctl({option}, {value}): {os.strerror(err)}")


def _kill_below() -> None:
    """SIGKILL every process below this one until none is left, and reap them (we are their subreaper)."""
    me = os.getpid()
    while True:
        victims = [p for p in descendants(me) if running(p)]
        for p in victims:
            try:
                os.kill(p, signal.SIGKILL)
            except ProcessLookupError:
                pass
        while True:
            try:
                pid, _ = os.waitpid(-1, os.WNOHANG)
            except ChildProcessError:
                pid = 0
            if pid == 0:
                break
        if not victims:
            return
        time.sleep(0.01)


def _supervise(parent: int, cmd: list[str]) -> int:
    _prctl(_PR_SET_CHILD_SUBREAPER, 1)

    def parent_died(signum, frame):
        _kill_below()
        os._exit(128 + signal.SIGTERM)

    signal.signal(signal.SIGTERM, parent_died)
    _prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)
    if os.getppid() != parent:               # the grader died before the line above: no signal comes
        return 128 + signal.SIGTERM
    me = os.getpid()
    child = os.fork()
    if child == 0:
        try:
            signal.signal(signal.SIGTERM, signal.SIG_DFL)
            _prctl(_PR_SET_PDEATHSIG, signal.SIGKILL)
            if os.getppid() != me:
                os._exit(128 + signal.SIGKILL)
            os.execvp(cmd[0], cmd)
        except BaseException as exc:  # noqa: BLE001 - the command could not start: say why, in its log
            print(f"supervisor: cannot run {cmd[0]!r}: {exc}", file=sys.stderr, flush=True)
        os._exit(127)
    while True:
        pid, status = os.waitpid(-1, 0)          # the command, or an orphan handed to us
        if pid == child:
            break
    code = os.waitstatus_to_exitcode(status)
    _kill_below()
    return 128 - code if code < 0 else code


# ---- the run folder ---------------------------------------------------------------------------------
def _base() -> Path:
    return Path(tempfile.gettempdir()) / f"{BASE_PREFIX}{os.getuid() if hasattr(os, 'getuid') else 0}"


def _own_folder(path: Path) -> None:
    """Create ``path`` (mode 700) or accept it if it is a folder of ours; RuntimeError otherwise."""
    try:
        path.mkdir(mode=0o700, exist_ok=True)
        st = path.lstat()
    except OSError as exc:
        raise RuntimeError(f"cannot create the grading run folder {str(path)!r}: {exc}") from None
    import stat

    if not stat.S_ISDIR(st.st_mode) or (hasattr(os, "getuid") and st.st_uid != os.getuid()):
        raise RuntimeError(f"{str(path)!r} is not a folder of this user (a link, a file or someone "
                           "else's): remove it, or set TMPDIR to another temporary folder")


def run_name(pid: int | None = None) -> str:
    """The name of a run: ``<pid>-<start time>`` of its process (default this one), unique while it runs."""
    pid = os.getpid() if pid is None else pid
    return f"{pid}-{start_time(pid) or 0}"


def run_alive(name: str) -> bool:
    """The run of that :func:`run_name` still runs (its pid runs and started at that time)."""
    m = _RUN_NAME.match(name)
    if not m:
        return False
    pid = int(m.group(1))
    if os.path.isdir("/proc"):
        return running(pid) and run_name(pid) == name
    return _pid_exists(pid)


def sweep(base=None) -> list[Path]:
    """Remove the run folders under ``base`` (default this user's) whose process is gone; return them."""
    base = Path(base) if base is not None else _base()
    removed = []
    try:
        entries = sorted(base.iterdir())
    except OSError:
        return removed
    for entry in entries:
        m = _RUN_NAME.match(entry.name)
        if not m or entry.is_symlink() or not entry.is_dir():
            continue
        if not run_alive(entry.name):
            shutil.rmtree(entry, ignore_errors=True)
            removed.append(entry)
    return removed


def _pid_exists(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def run_folder() -> Path:
    """This process's folder for every temporary file of its grading (created, and others swept, once).

    RuntimeError, naming the folder, if it cannot be created."""
    global _run_folder
    with _lock:
        if _run_folder is not None and _run_folder.is_dir():
            return _run_folder
        base = _base()
        _own_folder(base)
        sweep(base)
        from .memory_cgroup import sweep as sweep_cgroups      # not at the top: the supervisor runs this file alone

        sweep_cgroups()
        folder = base / run_name()
        _own_folder(folder)
        if _run_folder is None:
            atexit.register(_remove_run_folder, os.getpid(), folder)
        _run_folder = folder
        return folder


def _remove_run_folder(owner: int, folder: Path) -> None:
    if os.getpid() == owner:                 # not in a forked child that exits through atexit
        shutil.rmtree(folder, ignore_errors=True)


if __name__ == "__main__":
    if len(sys.argv) < 3 or not sys.argv[1].isdigit():
        print("usage: lifetime.py PARENT_PID COMMAND [ARG ...]", file=sys.stderr)
        sys.exit(2)
    sys.exit(_supervise(int(sys.argv[1]), sys.argv[2:]))
