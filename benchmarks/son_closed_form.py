"""Time Son's translated closed form (D, C, G of one state) against course_lib.dynamics, side by side.

Son (1993, section 3.4) reports that his C closed form evaluates in under 1.8 ms on a
SUN workstation.  This prints the time per call of the same formulas translated to
Python (course_lib.theses.son_closed_form) and, measured in the same process, of the
library's dynamics (the readable reference, the pure-numpy backend, and the compiled path when
available), with the ratios.  Needs COURSE_SEEDS_DIR (the folder of Son's text).

    python benchmarks/son_closed_form.py
"""
from __future__ import annotations

import sys
import time

import numpy as np

from course_lib import dynamics, load_robot
from course_lib.theses import son_closed_form as scf


def per_call(fn, n_min=20, t_min=0.5):
    """Best-of-5 mean time of one call [s]."""
    fn()
    n, best = n_min, float("inf")
    while True:
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        dt = time.perf_counter() - t0
        if dt >= t_min / 5:
            break
        n *= 2
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        best = min(best, (time.perf_counter() - t0) / n)
    return best


def main() -> int:
    try:
        cf = scf.load()
    except FileNotFoundError as exc:
        print(f"skipped: {exc}")
        return 0
    robot = load_robot("puma600")
    rng = np.random.default_rng(0)
    q, qd = rng.uniform(-np.pi, np.pi, 6), rng.uniform(-3.5, 3.5, 6)
    qb, qdb = rng.uniform(-np.pi, np.pi, (1000, 6)), rng.uniform(-3.5, 3.5, (1000, 6))

    def son():
        cf.D(q), cf.C(q, qd), cf.G(q)

    def son_batch():
        cf.D(qb), cf.C(qb, qdb), cf.G(qb)

    def ref(impl):
        def f():
            dynamics.mass_matrix(robot, q, impl=impl)
            dynamics.coriolis_vector(robot, q, qd, impl=impl)
            dynamics.gravity_vector(robot, q, impl=impl)
        return f

    def ref_batch(impl):
        def f():
            dynamics.mass_matrix(robot, qb, impl=impl)
            dynamics.coriolis_vector(robot, qb, qdb, impl=impl)
            dynamics.gravity_vector(robot, qb, impl=impl)
        return f

    t_son = per_call(son)
    t_sonb = per_call(son_batch, n_min=1) / len(qb)
    rows = [("Son closed form, translated (math, one state)", t_son),
            ("Son closed form, translated (numpy, per state of 1000)", t_sonb)]
    impls = ["reference", "numpy"] + (["numba"] if dynamics.fast_available() else [])
    for impl in impls:
        rows.append((f"course_lib.dynamics M + C qd + g, impl={impl} (one state)", per_call(ref(impl))))
        rows.append((f"course_lib.dynamics M + C qd + g, impl={impl} (per state of 1000)",
                     per_call(ref_batch(impl), n_min=1) / len(qb)))
    print("D(q), C(q, qd), G(q) of the PUMA 600; Son (1993) section 3.4 claims < 1.8 ms per evaluation")
    for name, t in rows:
        print(f"  {name:66s} {t * 1e3:9.4f} ms   ratio to Son one-state: {t / t_son:7.3f}")
    print(f"  Son's claim / our one-state time: {1.8e-3 / t_son:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
