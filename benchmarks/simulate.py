"""Open-loop row of Hoifodt (2011) Table 7.1, and a 10,000-start batch, timed side by side.

Workload (Table 7.1, first row; the Fig 7.2 run): 10 s from
``q = [0, pi, pi/2, 0, 0, 0]``, ``qd = 0``, zero torque, ``simulate``'s default
settings (LSODA, rtol = atol = 1e-10).  Hoifodt's Newton-Euler model took 6 s of
wall time in Simulink (ode45, RelTol 1e-6) and his Euler-Lagrange model 7 min.

That start is an exact equilibrium: link 2 hangs down and links 3-6 stand up
above it (a double inverted pendulum), so ``g(q) = 0`` and nothing should move.
In floating point ``g(q)`` is not exactly zero (``cos(pi/2)`` and ``sin(pi)``
are about 1e-16, not 0), and those round-off torques of order 1e-16 N m,
amplified by the instability (growth rate of a few 1/s), bring the arm down
after a few seconds.  The script prints ``|g(q0)|`` and the time at which the
arm first leaves the pose by 0.1 rad: it is set by round-off, so it depends on
the dynamics implementation and on the integrator.

Timed in one process (median of ``--repeats`` runs, default 5):

* ``simulate`` on ``course_lib.dynamics`` (the compiled fast path when numba is
  installed), on the pure-numpy backend (``"numpy"``, a core install's default) and on the
  readable reference (``"reference"``);
* the same integrator on Pinocchio's ABA (``dynamics=`` wrapper around
  ``pinocchio.aba``; model from ``tests/pinocchio_ref.py``): the ratio
  course_lib / Pinocchio is the figure of merit (target: < 2);
* each generated dynamics module when ``python -m course_lib derive`` exists
  (``course_lib.codegen.generated_modules``), else "not available".

Target: under 1 s wall for each default run.  The batch part runs
``simulate_batch`` (fixed-step RK4) on ``-N`` random starts (default 10,000)
for 10 s and reports wall time and the peak resident memory from
``resource.getrusage`` (target: < 1 GB).

Usage: ``python benchmarks/simulate.py [--repeats 5] [-N 10000] [--batch-dt 0.01] [--no-batch]
[--skip-numpy] [--no-generated]``.
"""
from __future__ import annotations

import argparse
import math
import resource
import statistics
import sys
import time

import numpy as np

import course_lib
from course_lib import dynamics as dyn
from course_lib import load_robot
from course_lib.simulate import simulate, simulate_batch

Q0 = np.array([0.0, math.pi, math.pi / 2, 0.0, 0.0, 0.0])
THESIS = {"Newton-Euler (Hoifodt, Simulink)": 6.0, "Euler-Lagrange (Hoifodt, Simulink)": 7 * 60.0}


class PinocchioDynamics:
    """``forward_dynamics(q, qd, tau)`` by Pinocchio's articulated-body algorithm (single states)."""

    def __init__(self, robot):
        import pinocchio as pin

        from course_lib.pinocchio_model import to_pinocchio

        self._pin = pin
        self.model = to_pinocchio(robot)
        self.data = self.model.createData()

    def forward_dynamics(self, q, qd, tau):
        return self._pin.aba(self.model, self.data, np.asarray(q, float), np.asarray(qd, float),
                             np.asarray(tau, float)).copy()


def _generated_modules(robot):
    """The robot's generated dynamics modules of both routes (precomputed for the shipped robots)."""
    from course_lib import codegen

    return {method: codegen.module_for(robot, method) for method in codegen.METHODS}


def _time(fn, repeats):
    walls, out = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        walls.append(time.perf_counter() - t0)
    return statistics.median(walls), out


def _fall_time(res, tol=0.1):
    away = np.flatnonzero(np.max(np.abs(res.q - Q0), axis=1) > tol)
    return float(res.t[away[0]]) if away.size else float("nan")


def _peak_rss_mb():
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return peak / 1024.0 if sys.platform != "darwin" else peak / 2 ** 20   # kB on Linux, bytes on macOS


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("-N", type=int, default=10_000, help="starts in the batch run")
    ap.add_argument("--batch-dt", type=float, default=0.01, help="RK4 step of the batch run [s]")
    ap.add_argument("--no-batch", action="store_true")
    ap.add_argument("--skip-numpy", action="store_true", help="skip the (slower) numpy and reference rows")
    ap.add_argument("--no-generated", action="store_true", help="skip deriving the generated modules")
    args = ap.parse_args(argv)

    robot = load_robot("irb140")
    g0 = dyn.gravity_vector(robot, Q0)
    print(f"IRB 140, 10 s, zero torque from q0 = [0, pi, pi/2, 0, 0, 0]: |g(q0)|_inf = {np.max(np.abs(g0)):.2e} N m "
          f"(an equilibrium up to round-off), P(q0) = {dyn.potential_energy(robot, Q0):.3f} J")
    print(f"dynamics: {'compiled (numba)' if dyn.fast_available() else 'pure numpy (numba not importable)'}")
    run = lambda **kw: simulate(robot, Q0, np.zeros(6), 10.0, **kw)  # noqa: E731
    run()                                                            # compile / warm caches
    rows = []
    wall, res = _time(run, args.repeats)
    rows.append(("course_lib.dynamics", wall, res))
    try:
        pin_dyn = PinocchioDynamics(robot)
    except ImportError as err:
        pin_dyn = None
        print(f"Pinocchio not available ({err}); no reference row")
    if pin_dyn is not None:
        wall_pin, res_pin = _time(lambda: run(dynamics=pin_dyn), args.repeats)
        rows.append(("Pinocchio aba (same integrator)", wall_pin, res_pin))
    if not args.skip_numpy:
        for backend in ("numpy", "reference"):
            wall_np, res_np = _time(lambda: run(dynamics=course_lib.compile(robot, backend)), 1)
            rows.append((f"course_lib backend {backend} (1 run)", wall_np, res_np))
    mods = {} if args.no_generated else _generated_modules(robot)
    for label, mod in mods.items():
        wall_m, res_m = _time(lambda: run(dynamics=mod), args.repeats)
        rows.append((f"generated: {label}", wall_m, res_m))

    print(f"\n{'dynamics':38s} {'wall [s]':>9s} {'nfev':>7s} {'us/eval':>8s} {'falls at [s]':>12s} {'|dE|/E0':>9s}")
    for label, wall, r in rows:
        dE = np.max(np.abs(r.energy - r.energy[0])) / abs(r.energy[0])
        print(f"{label:38s} {wall:9.3f} {r.nfev:7d} {1e6 * wall / max(r.nfev, 1):8.1f} {_fall_time(r):12.2f} "
              f"{dE:9.1e}")
    if not mods:
        print(f"{'generated Newton-Euler / Lagrange-Euler':38s} not available (python -m course_lib derive missing"
              f"{' or skipped' if args.no_generated else ''})")
    for label, secs in THESIS.items():
        print(f"{label:38s} {secs:9.1f}   (MATLAB 2010, unknown PC; ode45 RelTol 1e-6)")
    if pin_dyn is not None:
        print(f"\nratio course_lib / Pinocchio: {rows[0][1] / rows[1][1]:.2f} (target < 2); "
              f"course_lib default run: {rows[0][1]:.3f} s (target < 1 s)")
    print(f"ratio Hoifodt NE / course_lib: {THESIS['Newton-Euler (Hoifodt, Simulink)'] / rows[0][1]:.0f}x "
          "(different machine, solver and tolerance: indicative only)")

    if not args.no_batch:
        rng = np.random.default_rng(20261212)
        Q = rng.uniform(-np.pi, np.pi, size=(args.N, 6))
        rss0 = _peak_rss_mb()
        t0 = time.perf_counter()
        batch = simulate_batch(robot, Q, np.zeros(6), 10.0, args.batch_dt)
        wall_b = time.perf_counter() - t0
        finite = np.isfinite(batch.energy)
        drift = np.abs(batch.energy - batch.energy0)[finite]
        print(f"\nbatch: {args.N} starts x 10 s, RK4 dt = {args.batch_dt:g} s: {wall_b:.1f} s wall, "
              f"{1e6 * wall_b / (args.N * batch.nfev):.2f} us per state-evaluation, peak RSS {_peak_rss_mb():.0f} MB "
              f"(before: {rss0:.0f} MB; target < 1024 MB); finite {finite.sum()}/{args.N}, "
              f"median |dE| {np.median(drift):.2e} J, median divergence {np.median(batch.divergence):.2f} rad")


if __name__ == "__main__":
    main()
