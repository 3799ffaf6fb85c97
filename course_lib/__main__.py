"""Command line of the course library: ``python -m course_lib <command> ...``.

Commands
--------
derive ROBOT [--tip LINK] --method newton-euler|lagrange -o MODULE.py
    Derive the dynamics of a robot file (TOML, or a URDF's chain to ``--tip``) symbolically and write a
    standalone numpy module (:mod:`course_lib.codegen`); prints the operation counts and the time taken.  The module is the
    rigid-body model; a robot's drive terms (armature, friction) are added by the model object.

regenerate [WHAT ...]
    Rewrite the generated package data: ``derived`` (the generated dynamics modules and their
    summary), ``stc`` (Son's self-tuning-controller seed table), ``identification`` (the exciting
    trajectories), ``errata`` (the effect columns of Son's errata table; needs the thesis text in
    ``$COURSE_SEEDS_DIR``), ``keys`` (the answer keys of the check cells, from a trusted run of the
    instructor notebooks; ``--check`` only reports, ``--only NN`` limits it to some notebooks);
    default all of them.  The one way to regenerate them.  ``derived --check`` only reports what
    would change (exit status 1 if anything would).
warm [--from DIR] [--to DIR]
    Compile the numba kernels once into their on-disk cache (``make`` runs it after installing), so
    that a fresh kernel's first dynamics call takes milliseconds, not seconds.  ``--from`` (default
    ``$COURSE_LIB_NUMBA_CACHE``) first copies in a cache that ``--to`` wrote for another copy of the course
    on the same machine or image: numba stamps its entries with the source's contents, so they load there.

release DIR, grade DIR, grade-class CLASSDIR, export-nbgrader OUT
    The instructor's commands (:mod:`course_lib.grading`): they read the instructor notebooks of the
    course folder, given by ``--source``/``--reference`` or found from the current folder
    (:func:`course_lib.grading.course.course_folder`, docs/grading.md), and exit 2 when there is none.

Each command is a function ``_cmd_<name>(args)`` registered in :func:`build_parser`.  Errors print one
line ``error: ...`` on stderr and exit with status 2; so does a missing optional dependency, naming the
extra that installs it (:mod:`course_lib.extras`).
"""
from __future__ import annotations

import argparse
import os
import sys
import time

__all__ = ["build_parser", "main"]


#: A shared warmed numba cache that ``warm`` (and so ``make lab``) copies in first (``warm --to`` writes one).
SHARED_CACHE_ENV = "COURSE_LIB_NUMBA_CACHE"


class CommandError(Exception):
    """A user error: printed as ``error: <message>``, exit status 2."""


def _cmd_derive(args) -> int:
    from . import codegen
    from .robot import RobotDataError, load_robot

    try:
        robot = load_robot(args.robot, **({"tip": args.tip} if args.tip else {}))
    except RobotDataError as exc:
        raise CommandError(str(exc)) from None
    except TypeError as exc:                           # --tip given for a .toml robot
        raise CommandError(f"--tip: {exc}") from None
    try:
        codegen.check_writable(args.output)            # before the derivation, not after it
    except codegen.OutputError as exc:
        raise CommandError(str(exc)) from None
    t0 = time.perf_counter()
    module = codegen.generate(robot, args.method)
    try:
        path = codegen.write_module(module.source, args.output)
    except codegen.OutputError as exc:
        raise CommandError(str(exc)) from None
    elapsed = time.perf_counter() - t0
    print(f"wrote {path}: {robot.name}, {robot.n} joints, {args.method} route")
    if robot.has_drive:
        print("  rigid-body model: the drive terms (armature, viscous and Coulomb friction) of the robot file are "
              "added by the model, course_lib.compile(robot, \"generated\")")
    for name, ops in module.operations.items():
        parts = ", ".join(f"{k} {ops[k]}" for k in codegen.OPERATIONS)
        print(f"  {name}: {ops['total']} operations ({parts}); {ops['sincos']} sin/cos")
    print(f"  time: derivation {module.seconds['derivation']:.2f} s, "
          f"code generation {module.seconds['code generation']:.2f} s, total {elapsed:.2f} s")
    return 0


def _regenerate_derived(check=False):
    from . import codegen

    if check:                              # compare only: the modules and summary.json stay as they are
        changed = codegen.check_derived(codegen.derived_dir())
        for line in changed:
            print("would update " + line)
        return changed
    summary = codegen.write_derived(codegen.derived_dir())
    return f"{len(summary)} modules and summary.json in {codegen.derived_dir()}"


def _regenerate_stc():
    from .theses.son_stc import SEED_TABLE_PATH, TABLE_READINGS, seed_table, write_seed_table

    rows = []
    for name in TABLE_READINGS:
        rows += seed_table(name, tests=(1, 2, 3), seeds=range(20))
    write_seed_table(rows, SEED_TABLE_PATH)
    return f"{len(rows)} rows in {SEED_TABLE_PATH}"


def _regenerate_identification():
    from .identification import write_excitation

    out = [write_excitation(name) for name in ("irb140", "puma600")]
    return "; ".join(f"{path.name} (condition number {cond:.1f})" for path, cond in out)


def _regenerate_errata():
    from .theses import son_closed_form

    try:
        return f"{son_closed_form.write_errata(None)}"
    except FileNotFoundError as exc:
        raise CommandError(str(exc)) from None


def _regenerate_keys(check=False, only=None):
    from .grading import GradingSetupError, update_keys

    try:
        changed = update_keys(check_only=check, only=only)
    except GradingSetupError as exc:
        raise CommandError(str(exc)) from None
    for line in changed:
        print(("would update " if check else "updated ") + line)
    return changed


#: What ``regenerate`` can rewrite, in its order (``keys``: the answer keys of the check cells).
def _regenerate_j4yy():
    from .theses import son_j4yy

    return f"{son_j4yy.main([])}"


def _regenerate_slow():
    from .theses import son_claims

    return f"{son_claims.main([])}"


REGENERATE = {"derived": _regenerate_derived, "stc": _regenerate_stc,
              "identification": _regenerate_identification, "errata": _regenerate_errata,
              "j4yy": _regenerate_j4yy, "slow": _regenerate_slow, "keys": _regenerate_keys}


def _cmd_regenerate(args) -> int:
    unknown = [w for w in args.what if w not in REGENERATE]
    if unknown:
        raise CommandError(f"regenerate: unknown {unknown}; choose from {', '.join(REGENERATE)}")
    what = args.what or list(REGENERATE)
    if args.only and what != ["keys"]:
        raise CommandError("regenerate: --only applies to 'keys' alone (python -m course_lib regenerate keys "
                           "--check --only 03)")
    if args.check and not set(what) <= {"keys", "derived"}:
        raise CommandError("regenerate: --check applies to 'keys' and 'derived' alone (python -m course_lib "
                           "regenerate derived --check)")
    status = 0
    for item in what:
        t0 = time.perf_counter()
        if item == "keys" or (item == "derived" and args.check):
            changed = (REGENERATE[item](check=args.check, only=args.only) if item == "keys"
                       else REGENERATE[item](check=True))
            done = f"{len(changed)} change(s)" if changed else "everything up to date"
            status = 1 if (args.check and changed) else status
        else:
            done = REGENERATE[item]()
        print(f"regenerated {item}: {done} ({time.perf_counter() - t0:.1f} s)", flush=True)
    return status


def _cmd_warm(args) -> int:
    import numpy as np

    from .model import compile, default_backend
    from .robot import load_robot

    if default_backend() != "numba":
        print("numba is not installed: nothing to compile (the numpy backend needs no warming)")
        return 0
    from . import dynamics_fast

    t0 = time.perf_counter()
    seed = args.seed if args.seed is not None else os.environ.get(SHARED_CACHE_ENV) or None
    if seed:
        try:
            n = dynamics_fast.seed_cache(seed)
        except OSError as exc:
            raise CommandError(f"warm --from: {exc}") from None
        print(f"{n} cache files copied from {seed}")
    model = compile(load_robot("puma600"), "numba")
    z = np.zeros(model.n)
    for q in (z, np.zeros((2, model.n))):
        model.inverse_dynamics(q, q, q)
        model.mass_matrix(q)
        model.forward_dynamics(q, q, q)
    loaded, compiled = dynamics_fast.cache_counts()
    print(f"numba kernels ready in {time.perf_counter() - t0:.1f} s: {loaded} loaded from the cache, {compiled} "
          f"compiled, cached in {dynamics_fast.cache_folder()}")
    if args.export:
        try:
            n = dynamics_fast.export_cache(args.export)
        except OSError as exc:
            raise CommandError(f"warm --to: {exc}") from None
        print(f"{n} cache files copied to {args.export} (other copies of the course: warm --from {args.export}, "
              f"or {SHARED_CACHE_ENV}={args.export})")
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with one sub-parser per command."""
    parser = argparse.ArgumentParser(prog="python -m course_lib",
                                     description="Tools of the robot-dynamics course.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    d = sub.add_parser("derive", help="derive a robot's dynamics and write a standalone numpy module",
                       description="Derive the dynamics of a robot file in sympy and write a standalone "
                                   "module (numpy and math only) with inverse_dynamics, mass_matrix, gravity_vector, "
                                   "coriolis_vector and forward_dynamics.")
    d.add_argument("robot", help="robot file (.toml or .urdf) or the name of a shipped robot (puma600, irb140, "
                                 "planar_2r, so101, ...)")
    d.add_argument("--tip", help="a URDF only: the link at the chain's end (course_lib.urdf.from_urdf's tip)")
    d.add_argument("--method", choices=("newton-euler", "lagrange"), default="newton-euler",
                   help="derivation route (default: newton-euler)")
    d.add_argument("-o", "--output", required=True, help="path of the module to write (.py)")
    d.set_defaults(func=_cmd_derive)
    r = sub.add_parser("regenerate", help="rewrite the generated files of the course",
                       description="Rewrite the generated files (default: all): the package data, and 'keys', the "
                                   "answer keys of the check cells of the instructor notebooks from a trusted run.")
    r.add_argument("what", nargs="*", metavar="WHAT", help=f"one or more of {', '.join(REGENERATE)} (default: all)")
    r.add_argument("--check", action="store_true",
                   help="keys, derived: only report what would change; exit 1 if anything would")
    r.add_argument("--only", nargs="+", default=None, metavar="NN", help="keys: only notebooks whose names start so")
    r.set_defaults(func=_cmd_regenerate)
    w = sub.add_parser("warm", help="compile the numba kernels into their cache",
                       description="Compile the numba kernels into their on-disk cache, first copying a shared "
                                   "warmed cache into it (--from, default $" + SHARED_CACHE_ENV + "), so that "
                                   "whatever matches this copy of the course loads instead of compiling.")
    w.add_argument("--from", dest="seed", default=None, metavar="DIR",
                   help="a cache written by warm --to (writable by its owner only; default $" + SHARED_CACHE_ENV + ")")
    w.add_argument("--to", dest="export", default=None, metavar="DIR",
                   help="afterwards copy the cache into DIR, for other copies of the course on this machine or image")
    w.set_defaults(func=_cmd_warm)
    from .grading import add_commands
    add_commands(sub)
    return parser


def main(argv=None) -> int:
    """Run a command; return the exit status."""
    from .extras import missing_dependency

    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except CommandError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except ImportError as exc:                 # an optional dependency: name it and its extra
        missing = missing_dependency(exc, f"python -m course_lib {args.command}")
        if missing is None:
            raise
        print(f"error: {missing}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
