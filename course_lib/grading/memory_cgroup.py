"""One memory cgroup per grading kernel: a cap on all the memory its sandbox holds, whatever holds it.

RLIMIT_AS counts a process's address space only; the pages of a memfd, of a System V shared memory
segment or of a tmpfs file are memory that no process's address space holds.  A memory cgroup counts
all of them, for every process in it.  :class:`MemoryCgroup` is a fresh cgroup per kernel, below the
cgroup the grader itself runs in (so whatever limits the grader also limits its kernels), with the
kernel's memory limit, which the kernel (bubblewrap and everything below it) joins before any code of
the notebook runs: :meth:`MemoryCgroup.wrap` runs the command through ``/bin/sh``, which writes its own
pid into the cgroup and then becomes the command.  When the cgroup is full the kernel's out-of-memory
killer stops a process in it (the kernel), which :meth:`MemoryCgroup.oom_kills` counts.

The routes tried, in order (:func:`route`):

* **cgroup v2** (the unified hierarchy), when the grader's own cgroup offers the ``memory``
  controller to its children, or ``+memory`` may be written into its ``cgroup.subtree_control``
  (version 2 allows it only for the root or a cgroup holding no process itself: in practice a grader
  in the root cgroup): ``memory.max`` and ``memory.swap.max = 0``;
* **cgroup v1**'s ``memory`` controller, when the grader's cgroup in it is writable (root, usually):
  ``memory.limit_in_bytes`` and, where swap is accounted, ``memory.memsw.limit_in_bytes``.

Each is tried by creating and removing a probe cgroup.  Where neither works (no cgroup filesystem, not
writable, another operating system) :func:`status` says why and the kernels run without one: the caps
of :mod:`.sandbox` (RLIMIT_AS, capped tmpfs, RLIMIT_FSIZE per file) still hold, the total of many files
does not.

A cgroup is named ``course-lib-grading-<uid>-<run>-<n>``, ``<run>`` being the grader's run name
(:func:`.lifetime.run_name`): :meth:`MemoryCgroup.remove` removes it when its kernel ends, and
:func:`sweep` (called by :func:`.lifetime.run_folder`) removes those of a grader that was killed, in the
cgroup this grader runs in.

Only the standard library is used, and Linux's cgroup filesystem.
"""
from __future__ import annotations

import functools
import itertools
import os
import re
import signal
import time
from dataclasses import dataclass
from pathlib import Path

from .lifetime import run_alive, run_name

__all__ = ["Route", "MemoryCgroup", "route", "status", "sweep", "candidates", "PREFIX"]

#: The start of every kernel cgroup's name, before the uid.
PREFIX = "course-lib-grading-"
_NAME = re.compile(r"^course-lib-grading-(\d+)-(\d+-\d+)-\d+$")
_counter = itertools.count()


@dataclass(frozen=True)
class Route:
    """Where kernel cgroups are made: ``version`` 1 or 2, ``parent`` the grader's own memory cgroup."""
    version: int
    parent: Path


def _read(path) -> str:
    with open(path) as f:
        return f.read()


def _write(path, text: str) -> None:
    with open(path, "w") as f:
        f.write(text)


def _own_cgroups(text: str) -> dict:
    """/proc/self/cgroup as {controller: path}, the unified hierarchy's path under ""."""
    out = {}
    for line in text.splitlines():
        parts = line.split(":", 2)
        if len(parts) == 3:
            for controller in parts[1].split(",") if parts[1] else [""]:
                out.setdefault(controller, parts[2])
    return out


def _unescape(field: str) -> str:
    """A path of /proc/self/mountinfo, whose spaces and backslashes are written as octal escapes."""
    return re.sub(r"\\([0-7]{3})", lambda m: chr(int(m.group(1), 8)), field)


def _mounts(text: str) -> list:
    """/proc/self/mountinfo as (mount point, root of the mount, file system type, super options)."""
    out = []
    for line in text.splitlines():
        left, sep, right = line.partition(" - ")
        fields, tail = left.split(), right.split()
        if sep and len(fields) >= 5 and len(tail) >= 3:
            out.append((_unescape(fields[4]), _unescape(fields[3]), tail[0], tail[2].split(",")))
    return out


def _below(mount_point: str, mount_root: str, path: str) -> Path | None:
    """The folder of cgroup ``path`` in a mount of its hierarchy whose root is ``mount_root``."""
    root = mount_root.rstrip("/")
    if path != root and not path.startswith(root + "/"):
        return None
    return Path(mount_point, path[len(root):].lstrip("/"))


def candidates(cgroup_text: str, mountinfo_text: str) -> list:
    """The routes to try, v2 first, from the texts of /proc/self/cgroup and /proc/self/mountinfo."""
    own = _own_cgroups(cgroup_text)
    out = []
    for point, root, fstype, opts in _mounts(mountinfo_text):
        if fstype == "cgroup2" and "" in own:
            folder = _below(point, root, own[""])
            if folder is not None:
                out.append(Route(2, folder))
    for point, root, fstype, opts in _mounts(mountinfo_text):
        if fstype == "cgroup" and "memory" in opts and "memory" in own:
            folder = _below(point, root, own["memory"])
            if folder is not None:
                out.append(Route(1, folder))
    return list(dict.fromkeys(out))


def _offer_memory(parent: Path) -> None:
    """cgroup v2: make the memory controller available to the children of ``parent`` (OSError if it cannot be)."""
    if "memory" not in _read(parent / "cgroup.controllers").split():
        raise OSError(f"{parent}: the memory controller is not delegated to this cgroup")
    if "memory" not in _read(parent / "cgroup.subtree_control").split():
        _write(parent / "cgroup.subtree_control", "+memory")


class MemoryCgroup:
    """A fresh memory cgroup of ``limit`` bytes below ``route.parent``; :meth:`remove` when its kernel ends."""

    def __init__(self, route_: Route, limit: int):
        if limit <= 0:
            raise ValueError(f"MemoryCgroup: limit must be > 0 bytes, got {limit}")
        self.route, self.limit = route_, int(limit)
        uid = os.getuid() if hasattr(os, "getuid") else 0
        self.path = route_.parent / f"{PREFIX}{uid}-{run_name()}-{next(_counter)}"
        if route_.version == 2:
            _offer_memory(route_.parent)
        os.mkdir(self.path)
        try:
            if route_.version == 2:
                _write(self.path / "memory.max", str(self.limit))
                if (self.path / "memory.swap.max").exists():
                    _write(self.path / "memory.swap.max", "0")
            else:
                _write(self.path / "memory.limit_in_bytes", str(self.limit))
                if (self.path / "memory.memsw.limit_in_bytes").exists():
                    _write(self.path / "memory.memsw.limit_in_bytes", str(self.limit))
        except OSError:
            self.remove()
            raise

    @property
    def procs_file(self) -> Path:
        return self.path / "cgroup.procs"

    def wrap(self, cmd: list) -> list:
        """``cmd`` run so that its first process joins this cgroup before it starts (it fails if it cannot)."""
        return ["/bin/sh", "-c", 'echo $$ > "$0" && exec "$@"', str(self.procs_file), *cmd]

    def oom_kills(self) -> int:
        """How many processes of this cgroup the out-of-memory killer stopped (0 if it cannot tell)."""
        name = "memory.events" if self.route.version == 2 else "memory.oom_control"
        try:
            for line in _read(self.path / name).splitlines():
                key, _, value = line.partition(" ")
                if key == "oom_kill":
                    return int(value)
        except (OSError, ValueError):
            pass
        return 0

    def remove(self, timeout: float = 10.0) -> None:
        """Kill whatever is still in the cgroup and remove it (OSError if it cannot be removed in ``timeout`` s)."""
        _remove(self.path, self.route.version, timeout)


def _pids(path: Path) -> list:
    try:
        return [int(p) for p in _read(path / "cgroup.procs").split()]
    except (OSError, ValueError):
        return []


def _remove(path: Path, version: int, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while True:
        if version == 2 and (path / "cgroup.kill").exists():
            try:
                _write(path / "cgroup.kill", "1")
            except OSError:
                pass
        for pid in _pids(path):
            try:
                os.kill(pid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass
        try:
            os.rmdir(path)
            return
        except FileNotFoundError:
            return
        except OSError:
            if time.monotonic() > deadline:
                raise
        time.sleep(0.02)


@functools.lru_cache(maxsize=1)
def route() -> tuple:
    """(the :class:`Route` kernel cgroups are made by, or None; one line saying which, or why none)."""
    import sys

    if not sys.platform.startswith("linux"):
        return None, f"memory cgroups need Linux (this is {sys.platform})"
    try:
        found = candidates(_read("/proc/self/cgroup"), _read("/proc/self/mountinfo"))
    except OSError as exc:
        return None, f"cannot read this process's cgroups ({exc})"
    if not found:
        return None, "no cgroup file system with the memory controller is mounted"
    problems = []
    for r in found:
        try:
            MemoryCgroup(r, 2**30).remove()
        except OSError as exc:
            problems.append(f"cgroup v{r.version} at {r.parent}: {exc.strerror or exc}")
            continue
        return r, f"a memory cgroup per kernel (cgroup v{r.version}, below {r.parent})"
    return None, "no memory cgroup can be created here (" + "; ".join(problems) + ")"


def status() -> tuple:
    """(usable, reason): whether each kernel gets a memory cgroup here."""
    r, why = route()
    return r is not None, why


def sweep() -> list:
    """Remove this user's kernel cgroups of grading runs that are gone (a killed grader's); return them."""
    r, _ = route()
    if r is None:
        return []
    uid = str(os.getuid())
    removed = []
    try:
        entries = sorted(r.parent.iterdir())
    except OSError:
        return removed
    for entry in entries:
        m = _NAME.match(entry.name)
        if m and m.group(1) == uid and entry.is_dir() and not run_alive(m.group(2)):
            try:
                _remove(entry, r.version, 5.0)
            except OSError:
                continue
            removed.append(entry)
    return removed
