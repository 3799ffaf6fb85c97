"""Start-up cost of the grader's kernel session, with and without the bubblewrap sandbox.

    python benchmarks/kernel_startup.py [--repeats 7]

For each setting: the median time from ``KernelSession.start()`` until the kernel answers, and the
median time of a first cell that imports course_lib and runs the compiled dynamics (warm numba
cache, handed to the kernel read-only; and, for comparison, an empty one).  Ratios are against the unsandboxed kernel.
"""
import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

try:
    from course_lib.grading.sandbox import KernelSession, sandbox_status
except ImportError:  # once it lives in the grading package
    from course_lib.grading.sandbox import KernelSession, sandbox_status

ROOT = Path(__file__).resolve().parents[1]
CELL = ("import numpy as np\nfrom course_lib import load_robot, dynamics as D\n"
        "r = load_robot('puma600'); q = np.full(6, 0.3)\n"
        "D.forward_dynamics(r, q, q, D.inverse_dynamics(r, q, q, q, impl='numba'), impl='numba')")


def measure(workdir, repeats, **kw):
    starts, cells = [], []
    for _ in range(repeats):
        with KernelSession(workdir, readonly_paths=[ROOT / "course_lib"], **kw) as k:
            starts.append(k.startup_time)
            t = time.perf_counter()
            r = k.run(CELL, 120)
            assert r.status == "ok", r
            cells.append(time.perf_counter() - t)
    return statistics.median(starts), statistics.median(cells)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7)
    args = ap.parse_args()
    ok, why = sandbox_status()
    print(f"sandbox: {why}")
    with tempfile.TemporaryDirectory() as tmp:
        cache, work = Path(tmp, "numba"), Path(tmp, "work")
        work.mkdir()
        env = dict(os.environ, NUMBA_CACHE_DIR=str(cache), PYTHONPATH=str(ROOT))
        subprocess.run([sys.executable, "-c", CELL], env=env, check=True)   # warm the cache
        rows = [("no sandbox", dict(sandbox=False, numba_cache_dir=cache))]
        if ok:
            rows.append(("bubblewrap", dict(sandbox=True, numba_cache_dir=cache)))
        empty = Path(tmp, "empty")
        empty.mkdir()
        rows.append(("no sandbox, cold numba", dict(sandbox=False, numba_cache_dir=empty)))
        base = None
        print(f"{'setting':26s} {'start (s)':>10s} {'ratio':>6s} {'first cell (s)':>15s} {'ratio':>6s}")
        for name, kw in rows:
            s, c = measure(work, args.repeats, **kw)
            base = base or (s, c)
            print(f"{name:26s} {s:10.3f} {s / base[0]:6.2f} {c:15.3f} {c / base[1]:6.2f}")


if __name__ == "__main__":
    main()
