"""Benchmark: the model object (compiled, pure-numpy and reference backends) against Pinocchio.

Run with course_lib installed (``make test`` installs it into ``.venv``)::

    python benchmarks/dynamics.py            # full run (about a minute)
    python benchmarks/dynamics.py --quick    # fewer repetitions and N = 1000

For inverse dynamics (``pin.rnea``), the mass matrix (``pin.crba``) and forward
dynamics (``pin.aba``) it prints the time per call of

* ``single``: one state per call; the model's method
  (``model = course_lib.compile(robot); model.inverse_dynamics(q, qd, qdd)`` etc., shape
  checks included) against the Pinocchio Python call;
* ``batch``: time per sample; the model one call on an (N, n) batch, Pinocchio
  a Python loop over the N samples (what a Pinocchio user writes).

Every column is measured in this process, interleaved: each of ``--repeats``
rounds times a loop of course_lib calls (the default backend, numba where it is installed), then the
same loop of Pinocchio calls, then of the pure-numpy backend (``backend="numpy"``, what a core install
without numba gets), then (less often) the readable reference (``backend="reference"``).  A loop is
timed in CPU time of this process (``time.process_time``: on a shared 2-core machine a loop is often
descheduled, and wall time then measures the scheduler).  The table gives the minimum over the
rounds of each column (the round least disturbed, as the ``timeit`` documentation recommends) and, for
comparison, the ratios of the medians, with the load average before and after.  The
targets (the ratio course_lib / Pinocchio) are <= 2 for a single call and
<= 0.3 per sample batched, tightened by issue 23 to <= 1.5 for single inverse and forward dynamics and
<= 0.15 for batched inverse dynamics, and for the numpy backend 0.2 ms per single call of inverse
dynamics and of the mass matrix (issue 23; printed with its ratio to Pinocchio, which is the
load-tolerant number); a row prints PASS or FAIL against its targets.
See ``benchmarks/README.md``.
"""
from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import time

import numpy as np

import course_lib
from course_lib.pinocchio_model import pin_mass_matrix, to_pinocchio
from course_lib.random_robot import random_robot

TARGET = {"single": 2.0, "batch": 0.3}
#: Issue 23's tighter targets (the model's one door may add no Python per call): single inverse and forward
#: dynamics within 1.5x of Pinocchio, batched inverse dynamics within 0.15x.
ISSUE23_TARGET = {("inverse_dynamics", "single"): 1.5, ("forward_dynamics", "single"): 1.5,
                  ("inverse_dynamics", "batch"): 0.15}
#: The numpy backend's target [s per call] for one state's inverse dynamics and mass matrix (issue 23).
NUMPY_TARGET = {("inverse_dynamics", "single"): 2e-4, ("mass_matrix", "single"): 2e-4}


def environment() -> str:
    import pinocchio as pin
    try:
        import numba
    except ImportError:
        numba_version = "not installed (the default backend is then numpy)"
    else:
        numba_version = numba.__version__

    lines = [f"python {platform.python_version()} ({platform.python_implementation()}), {platform.platform()}",
             f"cpu: {platform.processor() or platform.machine()}, os.cpu_count() = {os.cpu_count()}",
             f"numpy {np.__version__}, numba {numba_version}, pinocchio {pin.__version__}, "
             f"course_lib {course_lib.__version__}",
             "threading env: " + ", ".join(f"{k}={os.environ.get(k, '-')}" for k in
                                           ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS",
                                            "NUMBA_NUM_THREADS"))]
    try:
        import threadpoolctl
        for info in threadpoolctl.threadpool_info():
            lines.append(f"threadpool: {info.get('internal_api')} {info.get('version')} "
                         f"threads={info.get('num_threads')} ({info.get('filepath')})")
    except ImportError:
        lines.append("threadpoolctl not installed (no BLAS thread-pool info)")
    return "\n".join(lines)


def timed(fn, loops: int) -> float:
    """CPU seconds of this process per loop iteration of ``fn()`` (one timed loop; both sides are
    single-threaded, so this is their compute time, not the time other processes held the core)."""
    t0 = time.process_time()
    for _ in range(loops):
        fn()
    return (time.process_time() - t0) / loops


def cases(fast, fast_numpy, ref, model, data, N: int, rng):
    """(function, mode) -> (course_lib callable, pinocchio callable, numpy-backend callable, reference callable,
    samples per call)."""
    import pinocchio as pin

    n = fast.n
    q1, qd1, qdd1 = rng.uniform(-np.pi, np.pi, size=(3, n))
    tau1 = ref.inverse_dynamics(q1, qd1, qdd1)
    Q, QD, QDD = rng.uniform(-np.pi, np.pi, size=(3, N, n))
    TAU = ref.inverse_dynamics(Q, QD, QDD)
    out = {}

    def pin_loop(f, *arrays):
        def run():
            for k in range(N):
                f(model, data, *(a[k] for a in arrays))
        return run

    def ours(m, func, *args):
        method = getattr(m, func)
        return lambda: method(*args)

    models = (fast, fast_numpy, ref)
    # single calls
    for func, pin_f, args in (("inverse_dynamics", pin.rnea, (q1, qd1, qdd1)), ("mass_matrix", pin.crba, (q1,)),
                              ("forward_dynamics", pin.aba, (q1, qd1, tau1))):
        a, b, c = (ours(m, func, *args) for m in models)
        out[func, "single"] = (a, lambda f=pin_f, args=args: f(model, data, *args), b, c, 1)
    # batches: course_lib one call on (N, n), Pinocchio a Python loop (rows of a C array, as a user has)
    for func, pin_f, args in (("inverse_dynamics", pin.rnea, (Q, QD, QDD)), ("mass_matrix", pin.crba, (Q,)),
                              ("forward_dynamics", pin.aba, (Q, QD, TAU))):
        a, b, c = (ours(m, func, *args) for m in models)
        out[func, "batch"] = (a, pin_loop(pin_f, *args), b, c, N)
    return out


def check_agreement(fast, model, data, rng) -> float:
    """Largest relative difference of a course_lib model vs Pinocchio over rnea, crba, aba at 5 states."""
    import pinocchio as pin

    worst = 0.0
    for _ in range(5):
        q, qd, qdd = rng.uniform(-np.pi, np.pi, size=(3, fast.n))
        tau = fast.inverse_dynamics(q, qd, qdd)
        pairs = [(tau, pin.rnea(model, data, q, qd, qdd)), (fast.mass_matrix(q), pin_mass_matrix(model, data, q)),
                 (fast.forward_dynamics(q, qd, tau), pin.aba(model, data, q, qd, tau))]
        for a, b in pairs:
            worst = max(worst, float(np.linalg.norm(a - b) / np.linalg.norm(b)))
    return worst


def run(repeats: int, N: int, single_loops: int):
    robots = [course_lib.load_robot("puma600"), random_robot(seed=20261212, n=6, convention="standard")]
    rows = []
    for robot in robots:
        model = to_pinocchio(robot)
        data = model.createData()
        fast, fast_numpy = course_lib.compile(robot), course_lib.compile(robot, "numpy")
        ref = course_lib.compile(robot, "reference")
        rng = np.random.default_rng(0)
        for m in (fast, fast_numpy):
            worst = check_agreement(m, model, data, rng)  # also compiles the kernels
            print(f"{robot.name}: backend {m.backend}, max relative difference vs Pinocchio = {worst:.1e}")
        for (func, mode), (ours, theirs, numpy_, ref_, per) in cases(fast, fast_numpy, ref, model, data, N,
                                                                     rng).items():
            ours(); theirs(); numpy_(); ref_()  # warm up
            loops = single_loops if mode == "single" else 1
            t_ours, t_pin, t_np, t_ref = [], [], [], []
            for r in range(repeats):
                t_ours.append(timed(ours, loops) / per)
                t_pin.append(timed(theirs, loops) / per)
                t_np.append(timed(numpy_, max(1, loops // 20)) / per)
                if r < 5:  # the reference is slow; five interleaved repeats are enough
                    t_ref.append(timed(ref_, max(1, loops // 200)) / per)
            rows.append((robot.name, func, mode, min(t_ours), min(t_pin), min(t_np), min(t_ref),
                         statistics.median(t_ours) / statistics.median(t_pin),
                         statistics.median(t_np) / statistics.median(t_pin)))
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="5 repeats, N = 1000 (smoke test)")
    ap.add_argument("--repeats", type=int, default=None, help="timed repeats per row (>= 5; default 9)")
    ap.add_argument("-N", type=int, default=None, help="batch size (default 10000)")
    args = ap.parse_args(argv)
    repeats = max(5, args.repeats or (5 if args.quick else 9))
    N = args.N or (1000 if args.quick else 10_000)
    single_loops = 2000 if args.quick else 5000
    print(environment())
    print(f"repeats = {repeats} (minimum; medians for comparison), batch N = {N}, "
          f"single-call loop = {single_loops} calls\n")
    load_before = os.getloadavg()[0]
    rows = run(repeats, N, single_loops)
    head = (f"{'robot':<26} {'function':<17} {'mode':<6} {'course_lib':>11} {'pinocchio':>10} {'ratio':>6} "
            f"{'target':>6}  {'numpy':>10} {'np/pin':>7} {'np target':>9}  {'reference':>10} {'ref/pin':>8} "
            f"{'median ratios':>13}")
    print(head)
    print("-" * len(head))
    failed = 0
    for name, func, mode, t_ours, t_pin, t_np, t_ref, median_ratio, median_np in rows:
        ratio = t_ours / t_pin
        target = ISSUE23_TARGET.get((func, mode), TARGET[mode])
        ok = ratio <= target
        np_target = NUMPY_TARGET.get((func, mode))
        ok_np = np_target is None or t_np <= np_target
        failed += not (ok and ok_np)
        np_col = f"{np_target * 1e3:6.1f}ms" if np_target else "-"
        print(f"{name[:26]:<26} {func:<17} {mode:<6} {t_ours * 1e6:9.3f}us {t_pin * 1e6:8.3f}us {ratio:6.2f} "
              f"{target:5.2f}x  {t_np * 1e6:8.2f}us {t_np / t_pin:7.1f} {np_col:>9}  "
              f"{t_ref * 1e6:8.1f}us {t_ref / t_pin:8.1f} {median_ratio:6.2f} {median_np:6.1f}  "
              f"{'PASS' if ok and ok_np else 'FAIL'}")
    print("\ntimes are per call (single) or per sample (batch), minimum over the rounds, in CPU time of this "
          "process; ratio = course_lib (default backend) / pinocchio, np/pin = backend numpy / pinocchio, ref/pin = "
          "backend reference / pinocchio; median ratios: course_lib and numpy over pinocchio, from the medians; "
          f"load average (1 min) {load_before:.2f} before, {os.getloadavg()[0]:.2f} after")
    print(f"{len(rows) - failed}/{len(rows)} rows meet their targets")
    return 0


if __name__ == "__main__":
    sys.exit(main())
