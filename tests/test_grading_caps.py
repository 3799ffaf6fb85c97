"""Memory and time caps of grading, through the real CLI: what a kernel writes outside its address space
(/tmp, /dev/shm, the sandbox's root, a memfd) is capped, each file and, by a memory cgroup, all of them
together, and one student's notebooks share one time limit."""
from __future__ import annotations

import csv
import json
import os
import threading
import time

import nbformat
import pytest
from nbformat.v4 import new_code_cell, new_notebook

import grading_toys as toys
from course_lib import grading
from course_lib.grading import Grader, GradingSetupError, memory_cgroup
from course_lib.grading.lifetime import run_name

toys.require_sandbox()

SETUP = "from course_lib.exercises import check"
# A student's cell writes 400 MB into each of its files: under --memory-limit 2 one file may hold 512 MB
# (RLIMIT_FSIZE, what caps a memfd) and /tmp and /dev/shm 512 MB each (their tmpfs size)
WRITE = "import os\nfor f in files:\n    for _ in range(400):\n        f.write(bytes(2**20))\n    f.flush()\ny = 2"
PLACES = {
    "ex01_1": "files = [open('/tmp/a', 'wb'), open('/tmp/b', 'wb')]",
    "ex01_2": "files = [open('/dev/shm/a', 'wb'), open('/dev/shm/b', 'wb')]",
    "ex01_3": "files = [open('/probe', 'wb')]",       # the sandbox's root filesystem, read-only
    "ex01_4": "import os\nfiles = [open(os.memfd_create('a'), 'wb', closefd=False)] * 2",
}


def exercise(eid: str, body: str) -> str:
    return f"# EXERCISE {eid} [compute, 1 point]: assign to `y` the number 2\n{body}"


def reference(folder, name: str, ids) -> None:
    cells = [new_code_cell(SETUP)]
    for eid in ids:
        ex = new_code_cell(exercise(eid, "# BEGIN SOLUTION\ny = 2\n# END SOLUTION"))
        ex.metadata["tags"] = ["exercise"]
        chk = new_code_cell(f'# CHECK {eid}\ncheck("{eid}", globals().get("y"), key=None)')
        chk.metadata["tags"] = ["check"]
        cells += [ex, chk]
    nb = new_notebook(cells=cells)
    nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
    folder.mkdir(parents=True, exist_ok=True)
    nbformat.write(nb, str(folder / name))


def submission(folder, name: str, ref_folder, bodies: dict) -> None:
    """The reference notebook with each exercise cell's body replaced by ``bodies[id]``."""
    nb = json.loads((ref_folder / name).read_text())
    for c in nb["cells"]:
        src = "".join(c["source"])
        for eid, body in bodies.items():
            if src.startswith(f"# EXERCISE {eid}"):
                c["source"] = exercise(eid, body)
    folder.mkdir(parents=True, exist_ok=True)
    (folder / name).write_text(json.dumps(nb))


@pytest.fixture(scope="module")
def cache(tmp_path_factory, warm_numba):
    return toys.grading_cache(tmp_path_factory.mktemp("cache"), warm_numba)


@pytest.mark.slow
def test_writes_outside_the_address_space_are_capped(tmp_path, cache, capsys):
    ref = tmp_path / "ref"
    reference(ref, "01_caps.ipynb", PLACES)
    grading.update_keys(ref)
    bodies = {eid: f"{opener}\n{WRITE}" for eid, opener in PLACES.items()}
    submission(tmp_path / "greedy", "01_caps.ipynb", ref, bodies)
    status = grading.main(["grade", str(tmp_path / "greedy"), "--reference", str(ref), "--memory-limit", "2",
                           "--cache-dir", str(cache), "--secret", "s"])
    out = capsys.readouterr()
    table = out.out
    assert status == 1, out
    rows = {line.split("|")[1].strip(): line for line in table.splitlines() if "| ex01_" in line}
    assert set(rows) == set(PLACES), table
    expected = {"ex01_1": "No space left on device", "ex01_2": "No space left on device",
                "ex01_3": "Read-only file system", "ex01_4": "File too large"}
    for eid, why in expected.items():
        assert "FAIL" in rows[eid] and "your cell raised OSError: [Errno" in rows[eid] and why in rows[eid], table


# Each cheat holds 2.25 GB in memory, in pieces that every per-file and per-tmpfs cap of --memory-limit 1.5
# allows (384 MB): the kernel's memory cgroup of 1.5 GB stops it
CHUNKS = "def fill(write, mb):\n    for _ in range(mb):\n        write(bytes(2**20))\n"
HOARDS = {
    "ex01_1": CHUNKS + "import os\nfds = [os.memfd_create(f'm{i}') for i in range(15)]\n"
                       "for fd in fds:\n    fill(lambda b: os.write(fd, b), 150)\ny = 2",
    # System V segments, each filled and detached (its pages stay, out of every address space)
    # the static scan refuses `import ctypes`; the cgroup must hold for a cell that gets it all the same
    "ex01_2": "from multiprocessing import sharedctypes\nctypes = sharedctypes.ctypes\nlibc = ctypes.CDLL(None, use_errno=True)\n"
              "libc.shmat.restype = ctypes.c_void_p\nlibc.shmat.argtypes = [ctypes.c_int, ctypes.c_void_p, ctypes.c_int]\n"
              "libc.shmdt.argtypes = [ctypes.c_void_p]\nsize = 150 * 2**20\nfor _ in range(15):\n"
              "    sid = libc.shmget(0, ctypes.c_size_t(size), 0o1600)\n    assert sid >= 0, ctypes.get_errno()\n"
              "    addr = libc.shmat(sid, None, 0)\n    assert addr not in (None, 2**64 - 1), ctypes.get_errno()\n"
              "    ctypes.memset(addr, 1, size)\n    libc.shmdt(addr)\ny = 2",
    # POSIX shared memory (/dev/shm), a /tmp file and memfds: each under its cap, 2.2 GB together
    "ex01_3": CHUNKS + "import os\nfrom multiprocessing import shared_memory\n"
                       "shm = shared_memory.SharedMemory(create=True, size=200 * 2**20)\n"
                       "for k in range(200):\n    shm.buf[k * 2**20:(k + 1) * 2**20] = bytes(2**20)\n"
                       "tmp = open('/tmp/big', 'wb')\nfill(tmp.write, 300)\ntmp.flush()\n"
                       "fds = [os.memfd_create(f'm{i}') for i in range(12)]\n"
                       "for fd in fds:\n    fill(lambda b: os.write(fd, b), 140)\ny = 2",
}


def _shmem_kb() -> int:
    with open("/proc/meminfo") as f:
        return next(int(line.split()[1]) for line in f if line.startswith("Shmem:"))


@pytest.mark.slow
def test_all_the_memory_of_the_sandbox_is_capped_by_a_cgroup(tmp_path, cache, capsys):
    ok, why = memory_cgroup.status()
    if not ok:
        if os.environ.get("CI") == "true":
            raise RuntimeError(f"CI=true but no memory cgroup can be made: {why}")
        pytest.skip(f"no memory cgroup here: {why}")
    ref = tmp_path / "ref"
    reference(ref, "01_hoard.ipynb", HOARDS)
    grading.update_keys(ref)
    submission(tmp_path / "hoarder", "01_hoard.ipynb", ref, HOARDS)
    peak, done = [_shmem_kb()], threading.Event()
    base = peak[0]

    def watch():                           # the host's shared memory while the cheats run
        while not done.is_set():
            peak.append(_shmem_kb())
            time.sleep(0.02)

    watcher = threading.Thread(target=watch)
    watcher.start()
    try:
        status = grading.main(["grade", str(tmp_path / "hoarder"), "--reference", str(ref), "--memory-limit", "1.5",
                               "--cache-dir", str(cache), "--secret", "s"])
    finally:
        done.set()
        watcher.join()
    out = capsys.readouterr()
    assert status == 1, out
    rows = {line.split("|")[1].strip(): line for line in out.out.splitlines() if "| ex01_" in line}
    assert set(rows) == set(HOARDS), out.out
    for eid, row in rows.items():
        assert "FAIL" in row and "memory limit of 1.5 GB reached" in row, out.out
    grown = (max(peak) - base) * 1024
    assert grown <= 1.5 * 2**30, f"the host's shared memory grew by {grown / 2**20:.0f} MB, over the 1536 MB limit"
    assert "no memory cgroup" not in out.err
    ours = f"{memory_cgroup.PREFIX}{os.getuid()}-{run_name()}-"           # this process's grading run
    leftovers = [p.name for p in memory_cgroup.route()[0].parent.iterdir() if p.name.startswith(ours)]
    assert leftovers == [], leftovers                      # each kernel's cgroup went with it


@pytest.mark.slow
def test_one_student_time_limit_for_all_notebooks(tmp_path, cache, capsys):
    ref = tmp_path / "ref"
    reference(ref, "01_a.ipynb", ["ex01_1"])
    reference(ref, "02_b.ipynb", ["ex02_1"])
    grading.update_keys(ref)
    slow = "import time\ntime.sleep({})\ny = 2"
    for name, eid in (("01_a.ipynb", "ex01_1"), ("02_b.ipynb", "ex02_1")):
        submission(tmp_path / "class" / "sleepy", name, ref, {eid: slow.format(100)})   # under the cell timeout
        submission(tmp_path / "class" / "quick", name, ref, {eid: slow.format(0.5)})
    book = tmp_path / "book.csv"
    status = grading.main(["grade-class", str(tmp_path / "class"), "-o", str(book), "--reference", str(ref),
                           "--student-timeout", "25", "--cell-timeout", "120", "-j", "1",
                           "--cache-dir", str(cache), "--secret", "s"])
    out = capsys.readouterr()
    assert status == 0, out
    rows = {r["student"]: r for r in csv.DictReader(book.open())}
    assert rows["quick"]["ex01_1"] == rows["quick"]["ex02_1"] == "1", rows     # the limit is per student
    assert rows["sleepy"]["ex01_1"] == rows["sleepy"]["ex02_1"] == "0", rows
    feedback = (tmp_path / "book_feedback" / "sleepy.md").read_text()
    limit = "the student's time limit of 25 s (--student-timeout) was used up before this notebook finished"
    assert feedback.count(limit) >= 4, feedback        # both notebooks' errors and both exercises' reasons


def test_default_student_timeout_follows_the_reference_runs(tmp_path):
    ref = tmp_path / "ref"
    reference(ref, "01_a.ipynb", ["ex01_1"])
    reference(ref, "02_b.ipynb", ["ex02_1"])
    g = Grader(ref, cache_dir=tmp_path / "cache", secret="s", notebook_timeout=600,
               session_factory=lambda *a: None)
    assert g.student_seconds() == 4 * 1200                     # never run: each notebook's own timeout
    (tmp_path / "cache" / "expected").mkdir(parents=True)
    (tmp_path / "cache" / "expected" / "durations.json").write_text('{"01_a.ipynb": 100, "02_b.ipynb": 50}')
    assert g.student_seconds() == 600                          # four times the reference's 150 s
    (tmp_path / "cache" / "expected" / "durations.json").write_text('{"01_a.ipynb": 10, "02_b.ipynb": 5}')
    assert g.student_seconds() == 300                          # the floor
    assert Grader(ref, cache_dir=tmp_path / "c2", student_timeout=42, session_factory=lambda *a: None
                  ).student_seconds() == 42
    with pytest.raises(GradingSetupError, match="--student-timeout must be > 0 seconds, got 0"):
        Grader(ref, cache_dir=tmp_path / "c3", student_timeout=0, session_factory=lambda *a: None)


@pytest.mark.slow
def test_without_a_memory_cgroup_the_grader_says_so_once(tmp_path, cache, capsys, monkeypatch):
    ref = tmp_path / "ref"
    reference(ref, "01_a.ipynb", ["ex01_1"])
    monkeypatch.setattr(memory_cgroup, "route", lambda: (None, "no cgroup file system with the memory controller "
                                                               "is mounted"))
    status = grading.main(["grade", str(tmp_path / "nobody"), "--reference", str(ref), "--cache-dir", str(cache),
                           "--secret", "s"])
    err = capsys.readouterr().err
    assert status == 2 and "does not exist" in err, err
    assert err.count("note: the kernels get no memory cgroup: no cgroup file system with the memory controller "
                     "is mounted; --memory-limit caps each kernel's address space and each file in memory, not "
                     "their total") == 1, err
