"""A Jupyter kernel that runs untrusted code cell by cell, sandboxed with bubblewrap on Linux.

The grader executes a student's notebook through a :class:`KernelSession`: one IPython kernel (the
current interpreter's ``ipykernel``) whose working directory is a throwaway copy of the submission.
The grader talks to it over ZMQ's ``ipc`` transport (Unix socket files in a private folder), so the
kernel needs no network.  (ipykernel's one TCP socket is its internal pipe for the output of forked
subprocesses, listening on loopback: with the sandbox, the kernel's own loopback.)  A cell's
status and outputs are what the kernel sent for that execution (matched by parent message id);
code running in the kernel can forge them, so verdicts must rest on checks made outside.

With ``sandbox=True`` (Linux) the kernel runs under bubblewrap with new user, network, PID, IPC and
UTS namespaces, no capabilities, a fresh ``/dev``, ``/proc`` and a private ``/tmp`` (tmpfs, also
its ``HOME``).  It sees, read-only, only the system folders, the Python installation and its
site-packages, the given ``readonly_paths`` and the numba cache; read-write only ``workdir`` and
the socket folder.  Everything else (sibling submissions, the reference notebooks) does not exist
inside.  The numba cache is copied into the private ``/tmp`` at start (numba only uses a cache
folder it can write to), so the shared cache stays read-only and a kernel cannot poison it.

The memory limit is ``RLIMIT_AS`` (address space, hard limit, set before the kernel starts); the
kernel with numpy, numba and ``course_lib.dynamics_fast`` compiled reserves about 1.2 GB of it.
Memory that RLIMIT_AS does not count is capped too: the sandbox's root and ``/dev`` (bubblewrap's own
tmpfs) are read-only, ``/tmp`` and ``/dev/shm`` are tmpfs of :func:`tmpfs_bytes`, and no file (a memfd
included) may grow beyond that size (``RLIMIT_FSIZE``).  Their total (many memfds, System V shared
memory segments, tmpfs pages, and the processes' own memory) is capped by a memory cgroup of the
memory limit per kernel (:mod:`.memory_cgroup`), which the kernel joins before it starts; a kernel
stopped by that cgroup's out-of-memory killer "died" with the reason "memory limit of N GB reached".
Where no cgroup can be made (:func:`.memory_cgroup.status` says why) that total is not limited; nor,
anywhere, are the disk use in ``workdir`` and the number of processes.
With ``sandbox=False`` everything above holds except the namespaces and the hidden filesystem.

Whatever kills the grader kills the kernel and everything it started (:mod:`.lifetime`): bubblewrap's
``--die-with-parent`` and PID namespace, or, unsandboxed, a supervisor.  The throwaway folder (the
connection file with its key, the sockets, an unsandboxed kernel's home) is in the run's folder,
which the next run removes if the grader was killed.
"""
from __future__ import annotations

import functools
import os
import shutil
import signal
import site
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import zmq
from jupyter_client import BlockingKernelClient
from jupyter_client.connect import write_connection_file

from . import memory_cgroup
from .lifetime import argv, descendants, run_folder, running, supervised

__all__ = ["CellResult", "KernelSession", "sandbox_status"]

_OUTPUT_TYPES = ("stream", "display_data", "update_display_data", "execute_result", "error",
                 "clear_output")
_SYSTEM_DIRS = ("/usr", "/bin", "/sbin", "/lib", "/lib32", "/lib64")
_ETC_FILES = ("ld.so.cache", "ld.so.conf", "ld.so.conf.d", "localtime", "timezone", "nsswitch.conf",
              "passwd", "group", "hosts", "fonts", "mime.types", "matplotlibrc", "alternatives")
_PASS_ENV = ("PYTHONPATH", "LANG", "LC_ALL", "TZ", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS",
             "MKL_NUM_THREADS", "NUMBA_NUM_THREADS")
_PRIVATE_TMP = "/tmp"          # the sandbox's own tmpfs
_TMPFS_BYTES = 2**30           # tmpfs pages are memory outside RLIMIT_AS: /tmp and /dev/shm are capped,
                               # at this or a quarter of the memory limit, whichever is smaller
#: The largest message decoded from a kernel [bytes]: a larger one is dropped unread (a hand-over holds at
#: most 10**6 numbers), so that a forged payload cannot fill the grader's memory with its decoded form.
MAX_MESSAGE_BYTES = 32 * 2**20
#: The largest message part received at all: ZeroMQ resets a connection that sends a larger one before
#: allocating anything for it (that kernel's later messages may be lost: its exercises fail).
_MAX_FRAME_BYTES = 8 * MAX_MESSAGE_BYTES
#: How long a reply may wait for its "idle" status, which a reset connection can lose [s].
_IDLE_GRACE = 2.0
_MAX_SOCKET_DIR = 96           # the sockets are <this folder>/s-<n>: 107 bytes at most in all
# Runs as the first process (inside the sandbox when there is one): copy the numba cache to a
# writable private folder, set the memory limits (address space; the size of any one file, which is
# what caps a memfd), then become the kernel.
_LAUNCHER = (
    "import os, resource, shutil, sys\n"
    "limit, fsize, src, dst, conn = sys.argv[1:6]\n"
    "if src:\n"
    "    shutil.copytree(src, dst, dirs_exist_ok=True)\n"
    "if int(limit) > 0 and sys.platform.startswith('linux'):\n"
    "    resource.setrlimit(resource.RLIMIT_AS, (int(limit), int(limit)))\n"
    "    resource.setrlimit(resource.RLIMIT_FSIZE, (int(fsize), int(fsize)))\n"
    "os.execv(sys.executable, [sys.executable, '-m', 'ipykernel_launcher', '-f', conn])\n")


@dataclass
class CellResult:
    """What one :meth:`KernelSession.run` produced."""
    status: str                                   # "ok" | "error" | "timeout" | "died"
    ename: str = ""                               # exception class name when status == "error"
    evalue: str = ""                              # exception message (first 300 characters)
    outputs: list = field(default_factory=list)   # iopub contents of this execution, with "msg_type"
    duration: float = 0.0                         # seconds
    reason: str = ""                              # one human line saying what went wrong


def _bwrap_path() -> str | None:
    return shutil.which("bwrap")


@functools.lru_cache(maxsize=8)
def _trial(bwrap: str) -> tuple[bool, str]:
    cmd = [bwrap, *_namespace_args(), *_system_binds(), *_python_binds(),
           sys.executable, "-c", "import sys; print('sandbox-ok')"]
    try:
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=30,
                           env={"PATH": "/usr/bin:/bin", "HOME": _PRIVATE_TMP})
    except (OSError, subprocess.TimeoutExpired) as e:
        return False, f"{bwrap} could not run a trial sandbox: {e}"
    if r.returncode != 0 or "sandbox-ok" not in r.stdout:
        msg = (r.stderr.strip().splitlines() or ["no message"])[-1]
        return False, f"{bwrap} is present but unusable here (exit code {r.returncode}): {msg}"
    return True, f"bubblewrap sandbox available ({bwrap})"


def sandbox_status() -> tuple[bool, str]:
    """(usable, reason): bubblewrap is on PATH and a trial sandbox runs Python here."""
    if not sys.platform.startswith("linux"):
        return False, f"bubblewrap sandboxing needs Linux (this is {sys.platform})"
    bwrap = _bwrap_path()
    if bwrap is None:
        return False, "bubblewrap (bwrap) is not installed or not on PATH (Debian package bubblewrap)"
    return _trial(bwrap)


def tmpfs_bytes(memory_limit: int) -> int:
    """The size of the sandbox's /tmp and of its /dev/shm, and the largest file (a memfd) a kernel may write."""
    return min(_TMPFS_BYTES, memory_limit // 4) if memory_limit > 0 else _TMPFS_BYTES


def _namespace_args(tmpfs: int = _TMPFS_BYTES) -> list[str]:
    return ["--unshare-user-try", "--unshare-net", "--unshare-pid", "--unshare-ipc", "--unshare-uts",
            "--unshare-cgroup-try", "--die-with-parent", "--new-session", "--cap-drop", "ALL",
            "--dev", "/dev", "--proc", "/proc", "--size", str(tmpfs), "--tmpfs", _PRIVATE_TMP,
            "--size", str(tmpfs), "--tmpfs", "/dev/shm"]


# bubblewrap's root and /dev are tmpfs of their own (uncapped memory): read-only once everything is mounted
_READ_ONLY_LAST = ["--remount-ro", "/dev", "--remount-ro", "/"]


def _system_binds() -> list[str]:
    args = []
    for d in _SYSTEM_DIRS:
        if os.path.islink(d):
            args += ["--symlink", os.readlink(d), d]
        elif os.path.isdir(d):
            args += ["--ro-bind", d, d]
    for name in _ETC_FILES:
        args += ["--ro-bind-try", f"/etc/{name}", f"/etc/{name}"]
    return args


def _python_dirs() -> list[str]:
    dirs = [sys.base_prefix, sys.prefix, *site.getsitepackages(),
            os.path.dirname(os.path.realpath(sys.executable))]
    user_site = site.getusersitepackages()
    if site.ENABLE_USER_SITE and os.path.isdir(user_site):
        dirs.append(user_site)
    return dirs


def _ro_args(paths) -> list[str]:
    """--ro-bind for each existing path (and its real target), parents before children."""
    real = set()
    for p in paths:
        for q in (os.path.abspath(p), os.path.realpath(p)):
            if os.path.exists(q) and not any(q == d or q.startswith(d + "/") for d in _SYSTEM_DIRS):
                real.add(q)
    args = []
    for p in sorted(real, key=lambda s: (s.count("/"), s)):
        if os.path.islink(p):
            args += ["--symlink", os.readlink(p), p]
        else:
            args += ["--ro-bind", p, p]
    return args


def _python_binds() -> list[str]:
    return _ro_args(_python_dirs())


class KernelSession:
    """One kernel, started in ``workdir``; :meth:`run` executes code there with a timeout.

    Use as a context manager (``with KernelSession(d) as k: k.run("x = 1", 30)``); :meth:`shutdown`
    kills the kernel and everything it started and removes the throwaway folder.

    * ``sandbox``: run under bubblewrap (start() raises RuntimeError with the reason when
      :func:`sandbox_status` says it is unusable); ``False`` runs the kernel as a plain child.
    * ``memory_limit``: bytes of address space (RLIMIT_AS, hard); 0 or None for none.
    * ``use_cgroup``: also cap all the memory of the kernel and everything it starts (files in
      memory included) at ``memory_limit`` by a cgroup of its own, where :func:`.memory_cgroup.route`
      finds one (RuntimeError from start() if that route then fails); False for none.
    * ``readonly_paths``: folders the kernel may read (course_lib's package folder, the course's
      data folder); the parent of a package folder (one with ``__init__.py``) goes on PYTHONPATH.
    * ``env``: extra environment variables.  The kernel does not inherit the grader's environment,
      only PYTHONPATH, locale, timezone and thread-count variables.
    * ``numba_cache_dir``: a warm numba cache, copied at start into the kernel's private space.
    * ``startup_timeout``, ``interrupt_grace``: seconds to wait for the first answer, and after
      a timeout's SIGINT before the kernel is killed.

    The kernel dies when the thread that started it ends (``PR_SET_PDEATHSIG`` follows the thread):
    start, use and shut down a session in one thread.
    """

    def __init__(self, workdir, *, sandbox: bool = True, memory_limit: int = 4 * 2**30,
                 readonly_paths=(), env: dict | None = None, numba_cache_dir=None,
                 startup_timeout: float = 60.0, interrupt_grace: float = 5.0, use_cgroup: bool = True):
        self.workdir = Path(workdir).resolve()
        if not self.workdir.is_dir():
            raise ValueError(f"KernelSession: workdir {str(workdir)!r} is not a folder")
        for p in readonly_paths:
            if not os.path.exists(p):
                raise ValueError(f"KernelSession: readonly path {str(p)!r} does not exist")
        if numba_cache_dir is not None and not os.path.isdir(numba_cache_dir):
            raise ValueError(f"KernelSession: numba_cache_dir {str(numba_cache_dir)!r} is not a folder")
        if memory_limit is not None and memory_limit < 0:
            raise ValueError(f"KernelSession: memory_limit must be >= 0 bytes, got {memory_limit}")
        if not startup_timeout > 0 or not interrupt_grace >= 0:
            raise ValueError(f"KernelSession: startup_timeout must be > 0 and interrupt_grace >= 0 s, "
                             f"got {startup_timeout} and {interrupt_grace}")
        self.sandbox = sandbox
        self.memory_limit = int(memory_limit or 0)
        self.use_cgroup = bool(use_cgroup)
        self._cgroup: memory_cgroup.MemoryCgroup | None = None
        self.readonly_paths = tuple(os.path.realpath(p) for p in readonly_paths)
        self.env = dict(env or {})
        self.numba_cache_dir = os.path.realpath(numba_cache_dir) if numba_cache_dir else None
        self.startup_timeout = float(startup_timeout)
        self.interrupt_grace = float(interrupt_grace)
        self.startup_time = 0.0          # seconds the last start() took
        self._proc: subprocess.Popen | None = None
        self._client: BlockingKernelClient | None = None
        self._context: zmq.Context | None = None
        self._area: str | None = None
        self._kernel_pid: int | None = None

    # ---- life cycle ---------------------------------------------------------------------------
    def __enter__(self):
        self.start()
        return self

    def __exit__(self, *exc):
        self.shutdown()

    @property
    def alive(self) -> bool:
        return self._proc is not None and self._proc.poll() is None

    @property
    def kernel_pid(self) -> int | None:
        """Host PID of the ipykernel process (inside the sandbox's namespaces when sandboxed)."""
        return self._kernel_pid if self.alive else None

    @property
    def cgroup(self) -> "memory_cgroup.MemoryCgroup | None":
        """The running kernel's memory cgroup (None without one)."""
        return self._cgroup

    @property
    def connection_file(self) -> str | None:
        return os.path.join(self._area, "ipc", "kernel.json") if self._area else None

    def _kernel_env(self, home: str, numba_dst: str) -> dict:
        env = {k: os.environ[k] for k in _PASS_ENV if k in os.environ}
        pkg_parents = [os.path.dirname(p) for p in self.readonly_paths
                       if os.path.isfile(os.path.join(p, "__init__.py"))]
        pythonpath = pkg_parents + [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p]
        env.update({"PATH": os.pathsep.join([os.path.dirname(sys.executable), "/usr/local/bin",
                                             "/usr/bin", "/bin"]),
                    "HOME": home, "TMPDIR": _PRIVATE_TMP if self.sandbox else home,
                    "IPYTHONDIR": os.path.join(home, ".ipython"),
                    "MPLCONFIGDIR": os.path.join(home, ".matplotlib"),
                    "JUPYTER_RUNTIME_DIR": os.path.join(home, ".jupyter-runtime"),
                    "PYDEVD_DISABLE_FILE_VALIDATION": "1", "LANG": env.get("LANG", "C.UTF-8")})
        if pythonpath:
            env["PYTHONPATH"] = os.pathsep.join(dict.fromkeys(pythonpath))
        if self.numba_cache_dir:
            env["NUMBA_CACHE_DIR"] = numba_dst
        env.update(self.env)
        return env

    def _command(self, conn: str) -> tuple[list[str], dict]:
        area = self._area
        if self.sandbox:
            home, numba_dst = f"{_PRIVATE_TMP}/home", f"{_PRIVATE_TMP}/numba-cache"
        else:
            home, numba_dst = os.path.join(area, "home"), os.path.join(area, "numba-cache")
            os.makedirs(home)
        launch = [sys.executable, "-c", _LAUNCHER, str(self.memory_limit),
                  str(tmpfs_bytes(self.memory_limit)), self.numba_cache_dir or "", numba_dst, conn]
        env = self._kernel_env(home, numba_dst)
        if not self.sandbox:              # no bubblewrap to end it with the grader: the supervisor does
            return supervised(launch), env
        ok, why = sandbox_status()
        if not ok:
            raise RuntimeError(f"KernelSession: cannot sandbox the kernel: {why} "
                               "(use sandbox=False to run it unsandboxed)")
        ro = [*_python_dirs(), *self.readonly_paths]
        if self.numba_cache_dir:
            ro.append(self.numba_cache_dir)
        ipc = os.path.join(area, "ipc")
        cmd = [_bwrap_path(), *_namespace_args(tmpfs_bytes(self.memory_limit)), *_system_binds(),
               *_ro_args(ro), "--dir", home, "--bind", str(self.workdir), str(self.workdir),
               "--bind", ipc, ipc, *_READ_ONLY_LAST, "--chdir", str(self.workdir), *launch]
        return cmd, env

    def start(self) -> None:
        """Start the kernel and wait until it answers on the shell and iopub channels."""
        if self._proc is not None:
            raise RuntimeError("KernelSession.start: the kernel is already started")
        t0 = time.monotonic()
        self._area = tempfile.mkdtemp(prefix="kernel-", dir=run_folder())
        ipc = os.path.join(self._area, "ipc")
        os.makedirs(ipc)
        if len(os.fsencode(ipc)) > _MAX_SOCKET_DIR:
            shutil.rmtree(self._area, ignore_errors=True)
            self._area = None
            raise RuntimeError(f"KernelSession.start: the socket folder {ipc!r} is longer than "
                               f"{_MAX_SOCKET_DIR} bytes (a Unix socket's path is at most 107): set "
                               "TMPDIR to a shorter folder")
        conn, _ = write_connection_file(self.connection_file, transport="ipc",
                                        ip=os.path.join(ipc, "s"), key=os.urandom(32).hex().encode())
        try:
            cmd, env = self._command(conn)
            route, _ = memory_cgroup.route() if self.use_cgroup and self.memory_limit > 0 else (None, "")
            if route is not None:
                try:
                    self._cgroup = memory_cgroup.MemoryCgroup(route, self.memory_limit)
                except OSError as exc:
                    raise RuntimeError(f"KernelSession.start: cannot create the kernel's memory cgroup "
                                       f"below {route.parent}: {exc}") from None
                cmd = self._cgroup.wrap(cmd)
            log = open(os.path.join(self._area, "kernel.log"), "wb")
            with log:
                self._proc = subprocess.Popen(cmd, cwd=self.workdir, env=env, stdin=subprocess.DEVNULL,
                                              stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
            self._context = zmq.Context()
            self._context.setsockopt(zmq.MAXMSGSIZE, _MAX_FRAME_BYTES)       # every socket of this client
            self._client = BlockingKernelClient(connection_file=conn, context=self._context)
            self._client.load_connection_file()
            self._client.start_channels(hb=False, stdin=False, control=False)
            self._wait_ready(t0 + self.startup_timeout)
            self._kernel_pid = self._find_kernel_pid()
        except BaseException:
            self.shutdown()
            raise
        self.startup_time = time.monotonic() - t0

    def _log_tail(self) -> str:
        try:
            text = Path(self._area, "kernel.log").read_text(errors="replace").strip()
        except OSError:
            return ""
        return text.splitlines()[-1][:300] if text else ""

    def _wait_ready(self, deadline: float) -> None:
        """Kernel info requests until one of them shows on iopub: then both channels are connected."""
        sent, next_send = set(), 0.0
        while True:
            now = time.monotonic()
            if self._proc.poll() is not None:
                raise RuntimeError(f"KernelSession.start: the kernel exited during startup (exit code "
                                   f"{self._proc.returncode}): {self._log_tail()}")
            if now > deadline:
                raise TimeoutError(f"KernelSession.start: the kernel did not answer within "
                                   f"{self.startup_timeout:g} s: {self._log_tail()}")
            if now >= next_send:
                sent.add(self._client.kernel_info())
                next_send = now + 0.5
            for msg in self._drain(self._client.iopub_channel, 0.05):
                if msg["parent_header"].get("msg_id") in sent:
                    while self._drain(self._client.shell_channel, 0.0):
                        pass
                    time.sleep(0.05)         # let the last status message arrive, then drop it
                    while self._drain(self._client.iopub_channel, 0.0):
                        pass
                    return
            self._drain(self._client.shell_channel, 0.0)

    @staticmethod
    def _drain(channel, timeout: float) -> list:
        """The messages waiting on a channel (those over MAX_MESSAGE_BYTES dropped before decoding)."""
        out = []
        if channel.socket.poll(int(timeout * 1000)):
            while channel.socket.poll(0):
                frames = channel.socket.recv_multipart(copy=False)
                if sum(len(f) for f in frames) > MAX_MESSAGE_BYTES:
                    continue
                _ident, parts = channel.session.feed_identities(frames, copy=False)
                out.append(channel.session.deserialize(parts, copy=False))
        return out

    def _find_kernel_pid(self) -> int:
        """Host PID of the ipykernel process (below bubblewrap, or below the supervisor without it)."""
        if not os.path.isdir("/proc"):
            return self._proc.pid
        for pid in [self._proc.pid, *descendants(self._proc.pid)]:
            if argv(pid)[1:3] == ["-m", "ipykernel_launcher"]:
                return pid
        raise RuntimeError("KernelSession.start: cannot find the kernel process below its "
                           + ("sandbox" if self.sandbox else "supervisor"))

    def restart(self) -> None:
        """A fresh kernel with the same settings (the old one is killed)."""
        self.shutdown()
        self.start()

    def shutdown(self) -> None:
        """Kill the kernel and every process it started; remove the throwaway folder."""
        if self._client is not None:
            self._client.stop_channels()
            self._client = None
        if self._context is not None:
            self._context.destroy(linger=0)
            self._context = None
        try:
            if self._proc is not None:
                self._kill()
        finally:
            self._proc = self._kernel_pid = None
            cgroup, self._cgroup = self._cgroup, None
            try:
                if cgroup is not None:
                    cgroup.remove()
            finally:
                if self._area is not None:
                    shutil.rmtree(self._area, ignore_errors=True)
                    self._area = None

    def _kill(self) -> None:
        proc = self._proc
        victims = descendants(proc.pid) if os.path.isdir("/proc") else []
        for kill in (lambda: os.killpg(proc.pid, signal.SIGKILL), proc.kill,
                     *[functools.partial(os.kill, p, signal.SIGKILL) for p in victims]):
            try:
                kill()
            except (ProcessLookupError, PermissionError):
                pass
        deadline = time.monotonic() + 10
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            raise RuntimeError(f"KernelSession: kernel process {proc.pid} survived SIGKILL") from None
        # the processes of a PID namespace are torn down asynchronously: wait until they are gone
        while (left := [p for p in victims if running(p)]) and time.monotonic() < deadline:
            time.sleep(0.02)
        if left:
            raise RuntimeError(f"KernelSession: processes {left} of the kernel survived SIGKILL")

    # ---- execution ----------------------------------------------------------------------------
    def _died_reason(self) -> str:
        rc = self._proc.returncode
        if rc is None:
            return "kernel is not running"
        if self._cgroup is not None and self._cgroup.oom_kills():
            return (f"memory limit of {self.memory_limit / 2**30:.3g} GB reached (--memory-limit: all the "
                    "memory of the kernel, files in memory included): the kernel was stopped")
        if rc > 128:      # bubblewrap and the supervisor exit with 128 + the signal that killed the kernel
            rc = 128 - rc
        if rc < 0:
            try:
                name = signal.Signals(-rc).name
            except ValueError:
                name = "unknown"
            return f"kernel died (killed by signal {-rc}, {name})"
        return f"kernel died (exit code {rc})"

    def run(self, code: str, timeout: float, output_filter=None) -> CellResult:
        """Execute code; wait for its reply up to timeout seconds, then interrupt, then kill.

        ``output_filter(content) -> bool`` keeps only the outputs it accepts (the grader keeps the
        answer hand-overs, so a cell flooding its output cannot fill the grader's memory)."""
        if not timeout > 0:
            raise ValueError(f"KernelSession.run: timeout must be > 0 s, got {timeout}")
        t0 = time.monotonic()
        if not self.alive:
            return CellResult("died", reason="kernel is not running")
        msg_id = self._client.execute(code, silent=False, store_history=True, allow_stdin=False,
                                      stop_on_error=False)
        outputs, reply, idle, replied = [], None, False, 0.0
        deadline, timed_out = t0 + timeout, False
        poller = zmq.Poller()
        for ch in (self._client.shell_channel, self._client.iopub_channel):
            poller.register(ch.socket, zmq.POLLIN)
        while not (reply is not None and (idle or time.monotonic() > replied + _IDLE_GRACE)):
            now = time.monotonic()
            if now >= deadline:
                if timed_out:                      # no answer to SIGINT within the grace time
                    self._kill()
                    break
                timed_out = True
                self._interrupt()
                deadline = now + self.interrupt_grace
            if self._proc.poll() is not None:
                break
            poller.poll(int(min(0.1, max(deadline - now, 0.0)) * 1000))
            for msg in self._drain(self._client.iopub_channel, 0.0):
                if msg["parent_header"].get("msg_id") != msg_id:
                    continue
                kind = msg["msg_type"]
                if kind == "status" and msg["content"].get("execution_state") == "idle":
                    idle = True
                elif kind in _OUTPUT_TYPES:
                    out = {"msg_type": kind, **msg["content"]}
                    if output_filter is None or output_filter(out):
                        outputs.append(out)
            for msg in self._drain(self._client.shell_channel, 0.0):
                if msg["parent_header"].get("msg_id") == msg_id:
                    reply, replied = msg["content"], time.monotonic()
        duration = time.monotonic() - t0
        if timed_out:
            return CellResult("timeout", outputs=outputs, duration=duration,
                              reason=f"timed out after {timeout:g} s")
        if reply is None:
            return CellResult("died", outputs=outputs, duration=duration, reason=self._died_reason())
        if reply.get("status") == "ok":
            return CellResult("ok", outputs=outputs, duration=duration)
        if reply.get("status") == "aborted":
            return CellResult("error", ename="Aborted", outputs=outputs, duration=duration,
                              reason="execution aborted by the kernel")
        ename, evalue = str(reply.get("ename", "")), str(reply.get("evalue", ""))[:300]
        line = " ".join(evalue.split())
        return CellResult("error", ename=ename, evalue=evalue, outputs=outputs, duration=duration,
                          reason=f"raised {ename}: {line[:200]}" if line else f"raised {ename}")

    def _interrupt(self) -> None:
        try:
            os.kill(self._kernel_pid, signal.SIGINT)
        except (ProcessLookupError, TypeError):
            pass
