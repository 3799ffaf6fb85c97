"""Mutation check: each listed change to the library must make the test suite fail.

    python tests/mutations.py            # each mutation against the test files that guard it
    python tests/mutations.py --full     # each mutation against every fast test (slow: minutes each)

For every mutation the script edits one line of the library (the text must occur exactly once), runs
pytest, restores the file (also on Ctrl-C) and reports "killed" (the tests failed, as they must) or
"SURVIVED".  Exit status 1 when any mutation survived.  Run it from the repository root with the
course's environment (``.venv/bin/python tests/mutations.py``).
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

#: (name, file, original text, mutated text, guarding test files)
MUTATIONS = [
    ("guard: the classes left unguarded (methods, properties, __init__)", "course_lib/guard.py",
     "                guard_class(value, exempt)", "                pass",
     ["tests/test_guard.py"]),
    ("guard: a module imported while the guard is on left open", "course_lib/guard.py",
     "                        guard_module(module, state[\"exempt\"])", "                        pass",
     ["tests/test_guard.py"]),
    ("guard: names imported into the notebook before the guard left open", "course_lib/guard.py",
     "            guard_namespace(ns)", "            pass",
     ["tests/test_guard.py"]),
    ("guard: the robot's data classes' properties refused too", "course_lib/guard.py",
     "                if data:\n                    continue", "                if False:\n                    continue",
     ["tests/test_guard.py"]),
    ("guard: an allowed name refused like the others", "course_lib/guard.py",
     "            exempt.add(id(obj))", "            pass",
     ["tests/test_guard.py"]),
    ("scan: course_lib's names not refused", "course_lib/grading/notebook.py",
     "    refused = (functions | classes) - allowed_last - set(open_names)", "    refused = set()",
     ["tests/test_exercise_routes.py"]),
    ("RK4's third stage at t instead of t + h/2", "course_lib/integrators.py",
     "k3v = accel(t + 0.5 * h, q + 0.5 * h * k2q, k3q)", "k3v = accel(t, q + 0.5 * h * k2q, k3q)",
     ["tests/test_integrators.py"]),
    ("implicit midpoint's torque at t_k instead of the midpoint", "course_lib/integrators.py",
     "F = torque(tm, qm, v) + plant.canonical_force(qm, v)", "F = torque(t, qm, v) + plant.canonical_force(qm, v)",
     ["tests/test_integrators.py"]),
    ("semi-implicit Euler turned into explicit Euler", "course_lib/integrators.py",
     "    return q + h * qd1, qd1, 1", "    return q + h * qd, qd1, 1",
     ["tests/test_integrators.py"]),
    ("check_close with a 1000x looser rtol", "course_lib/exercises.py",
     "close = np.isclose(got, ref, rtol=rtol, atol=atol)", "close = np.isclose(got, ref, rtol=1000 * rtol, atol=atol)",
     ["tests/test_check_tolerance.py"]),
    ("PD ignoring the reference velocity", "course_lib/controllers.py",
     "- self.Kd @ (np.asarray(qd) - qd_r)", "- self.Kd @ np.asarray(qd)",
     ["tests/test_controllers.py"]),
    ("total_energy ignoring its gravity argument (model)", "course_lib/model.py",
     "return self.kinetic_energy(q, qd) + self.potential_energy(q, gravity)",
     "return self.kinetic_energy(q, qd) + self.potential_energy(q)",
     ["tests/test_dynamics.py", "tests/test_model.py"]),
    ("total_energy ignoring its gravity argument (functional API)", "course_lib/dynamics.py",
     "return _model(robot, impl).total_energy(q, qd, gravity)", "return _model(robot, impl).total_energy(q, qd)",
     ["tests/test_dynamics.py"]),
    ("numpy backend: the wd x r term of a frame origin's acceleration with the wrong sign (x only)",
     "course_lib/dynamics_numpy.py",
     "a = (aj[0] - wdo[0] - wwo[0],", "a = (aj[0] + wdo[0] - wwo[0],",
     ["tests/test_model.py"]),
    ("numpy backend: one cross term of a carried composite inertia with the wrong sign",
     "course_lib/dynamics_numpy.py",
     "s01 = T00 * R10 + T01 * R11 + T02 * R12 - m * p0 * p1 - p0 * h1 - h0 * p1",
     "s01 = T00 * R10 + T01 * R11 + T02 * R12 - m * p0 * p1 - p0 * h1 + h0 * p1",
     ["tests/test_model.py"]),
    ("numpy backend: a link's velocity carried to its frame origin with the wrong sign (z only)",
     "course_lib/dynamics_numpy.py",
     "v = (vj[0] - wo[0], vj[1] - wo[1], vj[2] - wo[2])", "v = (vj[0] - wo[0], vj[1] - wo[1], vj[2] + wo[2])",
     ["tests/test_model.py"]),
    ("numpy backend: the Coriolis term of a sliding joint's acceleration dropped", "course_lib/dynamics_numpy.py",
     "aj = (aj[0] + 2.0 * wz[0] + z[0] * qddi,", "aj = (aj[0] + z[0] * qddi,",
     ["tests/test_model.py"]),
    ("no pivot tolerance: a round-off-singular M passes as regular", "course_lib/model.py",
     "SINGULAR_PIVOT_RTOL = 1e-13", "SINGULAR_PIVOT_RTOL = 0.0",
     ["tests/test_model.py"]),
]


def run(mutation, full: bool) -> bool:
    """Apply one mutation, run the tests, restore; True when the tests failed (the mutation was killed)."""
    name, rel, old, new, tests = mutation
    path = ROOT / rel
    text = path.read_text(encoding="utf-8")
    if text.count(old) != 1:
        raise SystemExit(f"{rel}: the text of mutation {name!r} occurs {text.count(old)} times, not once: {old!r}")
    args = [sys.executable, "-m", "pytest", "-q", "-x", "-p", "no:cacheprovider", "-o", "addopts=", "-m", "not slow"]
    args += ["tests"] if full else tests
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    try:
        path.write_text(text.replace(old, new), encoding="utf-8")
        proc = subprocess.run(args, cwd=ROOT, env=env, capture_output=True, text=True)
    finally:
        path.write_text(text, encoding="utf-8")
    return proc.returncode != 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--full", action="store_true", help="run every fast test for each mutation")
    args = ap.parse_args(argv)
    survived = 0
    for m in MUTATIONS:
        killed = run(m, args.full)
        survived += not killed
        print(f"{'killed  ' if killed else 'SURVIVED'}  {m[0]}  ({m[1]})", flush=True)
    print(f"{len(MUTATIONS) - survived}/{len(MUTATIONS)} mutations killed")
    return 1 if survived else 0


if __name__ == "__main__":
    sys.exit(main())
