"""The grader's kernel session: verdicts of a cell (ok, error, timeout, died) and the sandbox's walls.

Each wall is tested both ways where that is possible: blocked with ``sandbox=True``, and reachable
with ``sandbox=False`` (the control that shows the test can see a leak).  Under ``CI=true`` a missing
or unusable bubblewrap fails the sandbox tests instead of skipping them.
"""
import hashlib
import os
import shutil
import socket
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from course_lib.grading.sandbox import CellResult, KernelSession, sandbox_status

ROOT = Path(__file__).resolve().parents[1]
LIB_PATHS = (str(ROOT / "course_lib"),)   # its data are in course_lib/data


def _require_sandbox():
    ok, why = sandbox_status()
    if not ok and not sys.platform.startswith("linux"):
        pytest.skip(why)
    if not ok:
        if os.environ.get("CI") == "true":
            pytest.fail(f"the grading sandbox must work in CI: {why}")
        pytest.skip(why)


@pytest.fixture(params=[True, False], ids=["sandbox", "nosandbox"])
def sandboxed(request):
    if request.param:
        _require_sandbox()
    return request.param


@pytest.fixture
def layout(tmp_path):
    """A class folder with two students and a course repository with a reference notebook."""
    alice, bob = tmp_path / "class" / "alice", tmp_path / "class" / "bob"
    alice.mkdir(parents=True)
    bob.mkdir()
    (bob / "answers.txt").write_text("bob's work\n")
    notebooks = tmp_path / "repo" / "notebooks"
    notebooks.mkdir(parents=True)
    (notebooks / "01_ref.ipynb").write_text('{"reference": "solution"}\n')
    return alice, bob, notebooks


def session(workdir, sandbox, **kw):
    kw.setdefault("readonly_paths", LIB_PATHS)
    kw.setdefault("interrupt_grace", 1.0)
    return KernelSession(workdir, sandbox=sandbox, **kw)


def stdout(result: CellResult) -> str:
    return "".join(o["text"] for o in result.outputs if o["msg_type"] == "stream")


def run_ok(k, code, timeout=30):
    r = k.run(textwrap.dedent(code), timeout)
    assert r.status == "ok", r
    return stdout(r)


def digest(folder: Path) -> str:
    h = hashlib.sha256()
    for p in sorted(folder.rglob("*")):
        h.update(str(p.relative_to(folder)).encode())
        if p.is_file():
            h.update(p.read_bytes())
    return h.hexdigest()


# ---- verdicts -----------------------------------------------------------------------------------

def test_ok_error_and_outputs_of_this_execution_only(sandboxed, layout):
    with session(layout[0], sandboxed) as k:
        r = k.run("print('hi')\n6 * 7", 30)
        assert r.status == "ok" and r.reason == "" and r.duration > 0
        assert [o["msg_type"] for o in r.outputs] == ["stream", "execute_result"]
        assert r.outputs[0]["text"] == "hi\n" and r.outputs[1]["data"]["text/plain"] == "42"
        # another request queued before ours: its output must not be attributed to ours
        k._client.execute("import time; time.sleep(0.3); print('not mine')")
        r = k.run("print('mine')", 30)
        assert r.status == "ok" and stdout(r) == "mine\n", r.outputs
        r = k.run("y = x + 1", 30)
        assert (r.status, r.ename, r.evalue) == ("error", "NameError", "name 'x' is not defined")
        assert r.reason == "raised NameError: name 'x' is not defined"
        assert r.outputs[-1]["msg_type"] == "error"
        r = k.run("raise ValueError('a' * 1000)", 30)
        assert r.ename == "ValueError" and len(r.evalue) == 300 and "\n" not in r.reason
        assert run_ok(k, "print(6 * 7)") == "42\n"           # the kernel goes on after errors


def test_timeout_is_interrupted_and_the_kernel_survives(sandboxed, layout):
    with session(layout[0], sandboxed, interrupt_grace=5.0) as k:
        run_ok(k, "x = 5")
        r = k.run("while True: pass", 1.0)
        assert (r.status, r.reason) == ("timeout", "timed out after 1 s")
        assert 1.0 <= r.duration < 1.0 + k.interrupt_grace
        assert k.alive and run_ok(k, "print(x)") == "5\n"


@pytest.mark.slow
def test_timeout_with_sigint_ignored_kills_the_kernel(sandboxed, layout):
    with session(layout[0], sandboxed) as k:
        r = k.run("import signal\nsignal.signal(signal.SIGINT, signal.SIG_IGN)\nwhile True: pass", 1.0)
        assert (r.status, r.reason) == ("timeout", "timed out after 1 s")
        assert 1.0 + k.interrupt_grace <= r.duration < 1.0 + k.interrupt_grace + 5
        assert not k.alive
        r = k.run("1", 5)
        assert (r.status, r.reason) == ("died", "kernel is not running")
        k.restart()
        assert k.alive and run_ok(k, "print('fresh')") == "fresh\n"


def test_kernel_death_is_seen_promptly(sandboxed, layout):
    with session(layout[0], sandboxed) as k:
        r = k.run("import os; os._exit(3)", 60)
        assert (r.status, r.reason) == ("died", "kernel died (exit code 3)")
        assert r.duration < 5 and not k.alive
        k.restart()
        r = k.run("import os, signal; os.kill(os.getpid(), signal.SIGKILL)", 60)
        assert (r.status, r.reason) == ("died", "kernel died (killed by signal 9, SIGKILL)")
        assert r.duration < 5


# ---- the sandbox's walls ------------------------------------------------------------------------

PROBE = """
import os, shutil
def attempt(name, f, *a):
    try:
        f(*a)
        print(name, "done", sep="|")
    except OSError as e:
        print(name, type(e).__name__, sep="|")
attempt("read bob", lambda p: open(p).read(), {bob!r} + "/answers.txt")
attempt("read ref", lambda p: open(p).read(), {ref!r} + "/01_ref.ipynb")
attempt("read repo", os.listdir, {repo_nb!r})
print("siblings", sorted(os.listdir(os.path.dirname(os.getcwd()))), sep="|")
attempt("write bob", lambda p: open(p, "w").write("x"), {bob!r} + "/answers.txt")
attempt("delete bob", os.remove, {bob!r} + "/answers.txt")
attempt("rmtree bob", shutil.rmtree, {bob!r})
attempt("write beside", lambda p: open(p, "w").write("x"), {beside!r})
attempt("write lib", lambda p: open(p, "w").write("x"), {lib!r} + "/planted.py")
attempt("write own", lambda p: open(p, "w").write("mine"), "own.txt")
"""


def test_files_outside_workdir_are_invisible_and_unwritable(sandboxed, layout, tmp_path):
    alice, bob, notebooks = layout
    lib = tmp_path / "lib"
    lib.mkdir()
    (lib / "given.txt").write_text("given\n")
    before = digest(tmp_path / "class"), digest(notebooks), digest(lib)
    code = PROBE.format(bob=str(bob), ref=str(notebooks), repo_nb=str(ROOT / "notebooks"),
                        beside=str(alice.parent / "planted.txt"), lib=str(lib))
    with session(alice, sandboxed, readonly_paths=(*LIB_PATHS, str(lib))) as k:
        out = dict(line.split("|") for line in run_ok(k, code).splitlines())
        lib_text = run_ok(k, f"print(open({str(lib / 'given.txt')!r}).read(), end='')")
    assert lib_text == "given\n"
    assert (alice / "own.txt").read_text() == "mine"
    (alice / "own.txt").unlink()
    if sandboxed:
        assert out["read bob"] == out["read ref"] == out["read repo"] == "FileNotFoundError", out
        assert out["siblings"] == "['alice']", out
        assert out["write bob"] == out["delete bob"] == out["rmtree bob"] == "FileNotFoundError", out
        assert out["write lib"] == "OSError", out          # EROFS: read-only file system
        assert before == (digest(tmp_path / "class"), digest(notebooks), digest(lib))
        assert not (alice.parent / "planted.txt").exists()
    else:  # the control: without the sandbox the same probe reaches everything
        assert out["read bob"] == out["read ref"] == out["read repo"] == out["write lib"] == "done", out
        assert before != (digest(tmp_path / "class"), digest(notebooks), digest(lib))


def test_no_network(sandboxed, layout):
    with socket.create_server(("127.0.0.1", 0)) as server:
        server.settimeout(0.5)
        port = server.getsockname()[1]
        with session(layout[0], sandboxed) as k:
            out = run_ok(k, f"""
                import socket
                try:
                    socket.create_connection(("127.0.0.1", {port}), timeout=3).close()
                    print("connected")
                except OSError as e:
                    print("blocked", type(e).__name__)
                """)
        try:
            server.accept()[0].close()
            accepted = True
        except TimeoutError:
            accepted = False
    if sandboxed:
        assert out.startswith("blocked") and not accepted, out
    else:
        assert out == "connected\n" and accepted


def _socket_inodes(pid: int) -> set[str]:
    out = set()
    for fd in os.listdir(f"/proc/{pid}/fd"):
        try:
            target = os.readlink(f"/proc/{pid}/fd/{fd}")
        except OSError:
            continue
        if target.startswith("socket:["):
            out.add(target[8:-1])
    return out


def _tcp_rows(pid: int) -> list[tuple[str, str, str]]:
    """(inode, local address, state) of the TCP sockets in pid's network namespace."""
    rows = []
    for table in ("tcp", "tcp6"):
        try:
            lines = Path(f"/proc/{pid}/net/{table}").read_text().splitlines()[1:]
        except OSError:
            continue
        rows += [(f[9], f[1], f[3]) for f in (line.split() for line in lines) if len(f) > 9]
    return rows


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_kernel_talks_over_ipc_and_opens_no_tcp_port(sandboxed, layout):
    import json
    with session(layout[0], sandboxed) as k:
        info = json.loads(Path(k.connection_file).read_text())
        assert info["transport"] == "ipc"
        assert run_ok(k, "print(1)") == "1\n"
        pid = k.kernel_pid
        sockets = _socket_inodes(pid)
        unix = {line.split()[6] for line in Path(f"/proc/{pid}/net/unix").read_text().splitlines()[1:]
                if len(line.split()) > 6}
        assert len(sockets & unix) >= 5                      # the ZMQ channels are Unix sockets
        tcp = [row for row in _tcp_rows(pid) if row[0] in sockets]
        # The one TCP socket ipykernel always opens is its internal pipe for the output of forked
        # subprocesses: listening on loopback, never connected to by the grader.
        assert len(tcp) <= 1 and all(addr.startswith("0100007F:") and state == "0A"
                                     for _, addr, state in tcp), tcp
        if sandboxed:   # and that loopback is the kernel's own: no other process can reach it
            assert os.readlink(f"/proc/{pid}/ns/net") != os.readlink("/proc/self/ns/net")
            assert not {row[0] for row in _tcp_rows(os.getpid())} & sockets


def test_memory_limit(sandboxed, layout):
    code = "import numpy as np\na = np.empty(6 * 2**30, dtype=np.uint8)\nprint('allocated')"
    with session(layout[0], sandboxed) as k:                 # the default limit, 4 GiB
        r = k.run("import resource; print(resource.getrlimit(resource.RLIMIT_AS))", 30)
        assert stdout(r) == f"({4 * 2**30}, {4 * 2**30})\n"
        r = k.run("import resource; resource.setrlimit(resource.RLIMIT_AS, (-1, -1))", 30)
        assert r.status == "error" and r.ename == "ValueError"   # the hard limit cannot be raised
        r = k.run(code, 30)
        assert r.status == "died" or (r.status == "error" and "MemoryError" in r.ename), r
        assert "allocated" not in stdout(r)
    with session(layout[0], sandboxed, memory_limit=0) as k:  # the control: no limit, 6 GB reserved
        assert run_ok(k, code) == "allocated\n"


def test_private_tmp_is_capped(layout):
    _require_sandbox()     # tmpfs and memfd pages are memory that RLIMIT_AS does not count
    with session(layout[0], True) as k:                      # the default limit: 1 GB each, at most
        for folder in ("/tmp", "/dev/shm"):                 # two files, each under the file size limit
            r = k.run(f"import os\nfor name in 'ab':\n    fd = os.open('{folder}/' + name, os.O_CREAT | os.O_WRONLY)\n"
                      f"    os.posix_fallocate(fd, 0, 600 * 2**20)", 30)
            assert (r.status, r.ename) == ("error", "OSError") and "No space left" in r.evalue, r
        for folder in ("/", "/root", "/dev", "/etc"):      # bubblewrap's own tmpfs: read-only
            r = k.run(f"open('{folder}/x'.replace('//', '/'), 'w')", 30)
            assert (r.status, r.ename) == ("error", "OSError") and "Read-only file system" in r.evalue, r
        r = k.run("import os\nos.posix_fallocate(os.memfd_create('m'), 0, 2**30 + 2**20)", 30)
        assert (r.status, r.ename) == ("error", "OSError") and "File too large" in r.evalue, r
        assert run_ok(k, "print(open('/dev/null', 'w').write('x'))") == "1\n"     # devices still work


NUMBA_CELL = textwrap.dedent("""
    import numpy as np
    from course_lib import load_robot, dynamics as D, dynamics_fast as F
    r = load_robot("puma600")
    q = np.linspace(-1, 1, 12).reshape(2, 6)    # a batch: the batch kernels (one state has its own)
    tau = D.inverse_dynamics(r, q, q, q, impl="numba")
    print(float(np.abs(D.forward_dynamics(r, q, q, tau, impl="numba") - q).max()) < 1e-9,
          F._rnea_kernel.stats.cache_hits.total() > 0, F._fd_kernel.stats.cache_misses.total())
    """)


@pytest.mark.slow
def test_numba_and_dynamics_fast_with_a_readonly_warm_cache(sandboxed, layout, warm_numba, tmp_path):
    """A copy of the session's numba cache (``python -m course_lib warm`` into an empty folder, as a grader
    warms its own) serves a kernel that may not write to it."""
    cache = shutil.copytree(warm_numba, tmp_path / "numba")
    before = digest(cache)
    with session(layout[0], sandboxed, numba_cache_dir=cache) as k:   # default memory limit
        assert run_ok(k, NUMBA_CELL, timeout=60) == "True True 0\n"   # loaded from the cache
        r = k.run("import numba\n@numba.njit(cache=True)\ndef f(x): return x + 1\nprint(f(1))", 60)
        assert r.status == "ok" and stdout(r) == "2\n"
    assert digest(cache) == before                                     # and the cache is unchanged


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
@pytest.mark.slow
def test_shutdown_leaves_no_processes(sandboxed, layout):
    marks = [f"9{os.getpid() % 10000}.{n}{int(sandboxed)}" for n in (1, 2)]
    code = f"import subprocess\nsubprocess.Popen(['sleep', '{marks[0]}'])\n"
    if sandboxed:   # also a daemon that left the session; the PID namespace still holds it
        code += textwrap.dedent(f"""
            import os
            pid = os.fork()
            if pid == 0:
                os.setsid()
                if os.fork() == 0:
                    os.execvp("sleep", ["sleep", "{marks[1]}"])
                os._exit(0)
            os.waitpid(pid, 0)
            """)
    else:
        marks = marks[:1]

    def running():
        found = []
        for entry in filter(str.isdigit, os.listdir("/proc")):
            try:
                argv = Path(f"/proc/{entry}/cmdline").read_bytes().split(b"\0")
            except OSError:
                continue
            if argv[:1] == [b"sleep"] and argv[1:2] and argv[1].decode() in marks:
                found.append(argv[1].decode())
        return sorted(found)

    k = session(layout[0], sandboxed)
    k.start()
    try:
        pid = k.kernel_pid
        run_ok(k, code)
        deadline = time.monotonic() + 5
        while running() != sorted(marks) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert running() == sorted(marks)
        area = Path(k.connection_file).parent.parent
    finally:
        k.shutdown()
    deadline = time.monotonic() + 3
    while (running() or os.path.exists(f"/proc/{pid}")) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert running() == [] and not os.path.exists(f"/proc/{pid}") and not area.exists()
    k.shutdown()                                             # a second shutdown is harmless


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_sandboxed_kernel_dies_with_a_killed_grader(layout):
    _require_sandbox()
    grader = textwrap.dedent(f"""
        import sys, time
        from course_lib.grading.sandbox import KernelSession
        k = KernelSession({str(layout[0])!r})
        k.start()
        print(k.kernel_pid, k.connection_file, flush=True)
        time.sleep(600)
        """)
    proc = subprocess.Popen([sys.executable, "-c", grader], stdout=subprocess.PIPE, text=True,
                            env=dict(os.environ, PYTHONPATH=str(ROOT)))
    try:
        pid, conn = proc.stdout.readline().split()
        assert Path(f"/proc/{pid}").exists()
    finally:
        proc.kill()                       # SIGKILL: the grader gets no chance to clean up
        proc.wait()
        proc.stdout.close()
    deadline = time.monotonic() + 5
    while Path(f"/proc/{pid}").exists() and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not Path(f"/proc/{pid}").exists()
    shutil.rmtree(Path(conn).parent.parent.parent)    # the run folder the killed grader left


def test_kernel_has_no_capabilities_and_not_the_graders_environment(layout, monkeypatch):
    _require_sandbox()
    monkeypatch.setenv("COURSE_GRADER_SECRET", "hidden-seed-salt")
    with session(layout[0], True, env={"EXTRA": "given"}) as k:
        out = run_ok(k, """
            import os
            caps = dict(l.split(":") for l in open("/proc/self/status") if l.startswith("Cap"))
            print(int(caps["CapEff"], 16), int(caps["CapPrm"], 16), os.getpid() < 10,
                  "COURSE_GRADER_SECRET" in os.environ, os.environ["EXTRA"], os.environ["HOME"])
            """)
    assert out == "0 0 True False given /tmp/home\n"


# ---- sandbox availability -----------------------------------------------------------------------

def test_sandbox_status_here():
    _require_sandbox()
    ok, why = sandbox_status()
    assert ok and "bwrap" in why


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="bubblewrap is Linux-only")
def test_sandbox_status_reports_missing_and_unusable_bwrap(tmp_path, monkeypatch):
    empty = tmp_path / "empty"
    empty.mkdir()
    monkeypatch.setenv("PATH", str(empty))
    ok, why = sandbox_status()
    assert not ok and "bwrap" in why and "not installed" in why
    with pytest.raises(RuntimeError, match="not installed"):
        KernelSession(tmp_path).start()
    broken = tmp_path / "broken"
    broken.mkdir()
    fake = broken / "bwrap"
    fake.write_text("#!/bin/sh\necho 'bwrap: No permissions to create new namespace' >&2\nexit 1\n")
    fake.chmod(0o755)
    monkeypatch.setenv("PATH", str(broken))
    ok, why = sandbox_status()
    assert not ok and "unusable" in why and "No permissions to create new namespace" in why
    with pytest.raises(RuntimeError, match="sandbox=False"):
        KernelSession(tmp_path).start()


def test_bad_arguments_are_named(tmp_path):
    with pytest.raises(ValueError, match="workdir .*missing"):
        KernelSession(tmp_path / "missing")
    with pytest.raises(ValueError, match="readonly path .*nowhere"):
        KernelSession(tmp_path, readonly_paths=[str(tmp_path / "nowhere")])
    with pytest.raises(ValueError, match="memory_limit .*-1"):
        KernelSession(tmp_path, memory_limit=-1)
    with pytest.raises(ValueError, match="startup_timeout"):
        KernelSession(tmp_path, startup_timeout=0)
    with KernelSession(tmp_path, sandbox=False) as k:
        with pytest.raises(ValueError, match="timeout must be > 0 s, got 0"):
            k.run("1", 0)


def test_memory_cgroup_routes_are_read_from_this_process_cgroups():
    """The grader's own cgroup in each mounted hierarchy (a container's mount root taken off), v2 first."""
    from course_lib.grading.memory_cgroup import Route, candidates

    cgroup = "12:memory:/jobs/grader\n4:cpu,cpuacct:/jobs/grader\n0::/user.slice/grader.scope\n"
    mountinfo = ("30 25 0:26 / /sys/fs/cgroup/unified rw,nosuid - cgroup2 cgroup2 rw,nsdelegate\n"
                 "31 25 0:27 /jobs /sys/fs/cgroup/memory rw,nosuid - cgroup cgroup rw,memory\n"
                 "32 25 0:28 / /sys/fs/cgroup/cpu,cpuacct rw,nosuid - cgroup cgroup rw,cpu,cpuacct\n"
                 "33 25 0:29 / /proc rw - proc proc rw\n")
    assert candidates(cgroup, mountinfo) == [Route(2, Path("/sys/fs/cgroup/unified/user.slice/grader.scope")),
                                             Route(1, Path("/sys/fs/cgroup/memory/grader"))]
    assert candidates("0::/\n", "30 25 0:26 / /sys/fs/cgroup rw - cgroup2 cgroup2 rw\n") == [
        Route(2, Path("/sys/fs/cgroup"))]
    assert candidates("3:memory:/g\n", "31 25 0:27 / /cg\\040mem rw - cgroup cgroup rw,memory\n") == [
        Route(1, Path("/cg mem/g"))]                                               # a space, as mountinfo writes it
    assert candidates(cgroup, "33 25 0:29 / /proc rw - proc proc rw\n") == []      # no cgroup file system
    assert candidates("12:memory:/elsewhere\n", mountinfo) == []                   # not below the mount's root


def test_a_kernel_runs_in_a_memory_cgroup_of_its_own(tmp_path):
    """Where a memory cgroup can be made, the kernel and all below it are in a fresh one with the
    memory limit, removed with the kernel; ``use_cgroup=False`` runs it without."""
    from course_lib.grading import memory_cgroup

    _require_sandbox()
    ok, why = memory_cgroup.status()
    if not ok:
        if os.environ.get("CI") == "true":
            pytest.fail(f"CI=true but no memory cgroup can be made: {why}")
        pytest.skip(why)
    with KernelSession(tmp_path, memory_limit=3 * 2**30, readonly_paths=LIB_PATHS) as k:
        path = k.cgroup.path
        members = set(map(int, (path / "cgroup.procs").read_text().split()))
        assert k.kernel_pid in members and len(members) >= 3, members     # bubblewrap's processes too
        limit = "memory.max" if k.cgroup.route.version == 2 else "memory.limit_in_bytes"
        assert int((path / limit).read_text()) == 3 * 2**30
        assert k.run("import subprocess; subprocess.run(['true'])", 30).status == "ok"
    assert not path.exists()
    with KernelSession(tmp_path, memory_limit=3 * 2**30, readonly_paths=LIB_PATHS, use_cgroup=False) as k:
        assert k.cgroup is None and k.run("x = 1", 30).status == "ok"


def test_a_cgroup_v2_kernel_cgroup_writes_the_v2_files(tmp_path):
    """The v2 protocol on a stand-in folder (the tests' machines mount v1): the memory controller offered to
    the children, memory.max and memory.swap.max written, the OOM kills read from memory.events."""
    from course_lib.grading.memory_cgroup import MemoryCgroup, Route

    (tmp_path / "cgroup.controllers").write_text("cpu io memory pids\n")
    (tmp_path / "cgroup.subtree_control").write_text("cpu\n")
    real_mkdir = os.mkdir

    def mkdir_with_files(path, *args):          # as cgroupfs does: a new cgroup comes with its files
        real_mkdir(path, *args)
        for name in ("memory.max", "memory.swap.max", "cgroup.procs"):
            Path(path, name).write_text("max\n" if name.startswith("memory") else "")

    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(os, "mkdir", mkdir_with_files)
        cg = MemoryCgroup(Route(2, tmp_path), 3 * 2**30)
    assert (tmp_path / "cgroup.subtree_control").read_text() == "+memory"
    assert (cg.path / "memory.max").read_text() == str(3 * 2**30)
    assert (cg.path / "memory.swap.max").read_text() == "0"
    assert cg.oom_kills() == 0                                    # no memory.events: it cannot tell
    (cg.path / "memory.events").write_text("low 0\nhigh 0\nmax 12\noom 1\noom_kill 1\n")
    assert cg.oom_kills() == 1
    assert cg.wrap(["bwrap", "x"])[-3:] == [str(cg.path / "cgroup.procs"), "bwrap", "x"]
    (tmp_path / "cgroup.controllers").write_text("cpu io\n")      # memory not delegated: refused, named
    with pytest.raises(OSError, match="memory controller is not delegated"):
        MemoryCgroup(Route(2, tmp_path), 2**30)
