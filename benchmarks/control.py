"""Closed-loop rows of Hoifodt (2011) Table 7.1, and the cost of Son's (1993) self-tuning runs.

Hoifodt's three PD runs (eq 6.61-6.69, gains 6.59-6.60, 5 s each) took 28, 32
and 27 minutes of wall time with his Newton-Euler model in Simulink (ode45,
RelTol 1e-6), and his Euler-Lagrange runs were stopped at 2.3 s after about
18 hours.  The closed loop is stiff (eigenvalues near -1.5e4 1/s from K_d on
the wrist inertias), so an explicit solver needs tens of thousands of steps.

This script times, in one process and side by side:

* each run with ``simulate``'s default settings (the PD controller declares
  itself stiff, so Radau at rtol = atol = 1e-8): the course's target is < 1 s;
* the same run with an explicit solver at the thesis's settings (RK45,
  rtol = 1e-6, atol = 1e-6): the reference of the ratio;
* the same run on each generated dynamics module, when ``python -m course_lib
  derive`` is available;
* Son's Test 1-3 under reading R* (2000 samples of 0.01 s on the PUMA 600).

Usage: ``python benchmarks/control.py [--explicit-all] [--no-stc]``.

``python -m course_lib regenerate stc`` rewrites the seed table
``course_lib/data/stc/seed_table.csv`` (every reading of ``course_lib.theses.son_stc.TABLE_READINGS``,
Tests 1-3, seeds 0-19; a few minutes) that notebook 07 loads;
``tests/test_adaptive.py`` recomputes some of its rows.
"""
from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import numpy as np

from course_lib import load_robot
from course_lib.theses.son_stc import run_son_test
from course_lib.controllers import PDGravityCompensation, settling_time
from course_lib.simulate import simulate

PI = math.pi
KP = [50, 50, 50, 50, 50, 60]
KD = [20, 20, 20, 20, 20, 22]
RUNS = {
    "Fig 6.11 / 7.3": ([0, 0, 0, 0, 0, 0], [PI / 2, 0, -PI / 2, PI, PI / 2, -PI], 28 * 60),
    "Fig 6.13 / 7.4": ([0, PI, -PI / 2, 0, 0, 0], [PI, 0, 0, PI, -PI / 2, 0], 32 * 60),
    "Fig 6.15 / 7.5": ([0, PI / 2, -PI / 2, 0, 0, 0], [-PI, PI, -PI, -PI, -PI / 2, PI], 27 * 60),
}
EL_THESIS = (2.3, 18 * 3600.0)   # simulated seconds, wall seconds (stopped)


def _run(robot, q0, q_ref, **kw):
    ctrl = PDGravityCompensation(robot, KP, KD, q_ref)
    t0 = time.perf_counter()
    res = simulate(robot, q0, np.zeros(6), 5.0, torque=ctrl, **kw)
    wall = time.perf_counter() - t0
    ts, _ = settling_time(res.t, res.q, q_ref, 0.02)
    return res, wall, ts


def _generated_modules():
    """The generated IRB 140 modules of both routes (precomputed in the package data)."""
    from course_lib import codegen

    robot = load_robot("irb140")
    return {method: codegen.module_for(robot, method) for method in codegen.METHODS}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--explicit-all", action="store_true", help="time the explicit solver on all three runs")
    ap.add_argument("--no-stc", action="store_true", help="skip Son's self-tuning runs")
    args = ap.parse_args(argv)
    robot = load_robot("irb140")
    simulate(robot, np.zeros(6), np.zeros(6), 0.01, torque=PDGravityCompensation(robot, KP, KD, np.zeros(6)))  # JIT warm-up
    print("Hoifodt 2011 Table 7.1, closed loop (PD + gravity compensation, 5 s simulated)")
    print(f"{'run':16s} {'thesis NE':>10s} {'default':>9s} {'method':>7s} {'steps':>6s} {'nfev':>6s} "
          f"{'settle':>7s} {'thesis/ours':>11s} {'RK45 1e-6':>10s} {'RK45 nfev':>10s} {'RK45/default':>12s}")
    for k, (name, (q0, q_ref, thesis)) in enumerate(RUNS.items()):
        res, wall, ts = _run(robot, q0, q_ref)
        line = (f"{name:16s} {thesis / 60:8.0f} m {wall:8.3f}s {res.method:>7s} {len(res.t) - 1:6d} {res.nfev:6d} "
                f"{ts:6.2f}s {thesis / wall:11.0f}")
        if k == 0 or args.explicit_all:
            res_x, wall_x, _ = _run(robot, q0, q_ref, method="RK45", rtol=1e-6, atol=1e-6)
            line += f" {wall_x:9.2f}s {res_x.nfev:10d} {wall_x / wall:12.1f}"
        print(line, flush=True)
    print(f"Euler-Lagrange (thesis): stopped at {EL_THESIS[0]} s simulated after ~{EL_THESIS[1] / 3600:.0f} h; "
          "ours: one model, the same dynamics (the EL and NE forms agree to round-off)")
    mods = _generated_modules()
    if not mods:
        print("generated modules: none (python -m course_lib derive not available); rows above use course_lib.dynamics")
    else:
        print("\nthe same runs with each generated module as the plant (default settings; controller: course_lib.dynamics)")
    for label, mod in mods.items():
        for name, (q0, q_ref, thesis) in RUNS.items():
            res, wall, ts = _run(robot, q0, q_ref, dynamics=mod)
            ref, wall_ref, _ = _run(robot, q0, q_ref)
            dq = np.max(np.abs(res.q[-1] - ref.q[-1]))
            print(f"{label:13s} {name:16s} {wall:8.3f}s nfev={res.nfev:5d} settle={ts:.2f}s "
                  f"thesis/ours={thesis / wall:6.0f}  vs course_lib.dynamics: {wall / wall_ref:5.1f}x, "
                  f"|dq(5 s)| = {dq:.1e} rad", flush=True)
    if not args.no_stc:
        print("\nSon 1993 Tests 1-3, reading R* (20 s, Ts = 0.01 s, 2000 samples, eq 5.2-5.3 plant)")
        for test in (1, 2, 3):
            run = run_son_test(test, seed=0, reading="R*")
            print(f"Test{test}: wall {run.wall_time:6.3f} s, {run.wall_time / len(run.t) * 1e6:6.1f} us/sample, "
                  f"bounded={run.bounded}", flush=True)


if __name__ == "__main__":
    main()
