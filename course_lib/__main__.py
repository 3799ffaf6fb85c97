"""Command line of the course library: ``python -m course_lib <command> ...``.

Commands
--------
derive ROBOT --method newton-euler|lagrange -o MODULE.py
    Derive the dynamics of a robot file symbolically and write a standalone numpy module
    (:mod:`course_lib.codegen`); prints the operation counts and the time taken.

release DIR
    Write the student release of the notebooks into DIR (:mod:`course_lib.grading`).
grade DIR
    Grade the student notebooks in DIR with nbval; a table of pass or fail per notebook and exercise,
    exit status 0 only when all passed.

Each command is a function ``_cmd_<name>(args)`` registered in :func:`build_parser`.  Errors print one
line ``error: ...`` on stderr and exit with status 2.
"""
from __future__ import annotations

import argparse
import sys
import time

__all__ = ["build_parser", "main"]


class CommandError(Exception):
    """A user error: printed as ``error: <message>``, exit status 2."""


def _cmd_derive(args) -> int:
    from . import codegen
    from .robot import RobotDataError, load_robot

    try:
        robot = load_robot(args.robot)
    except RobotDataError as exc:
        raise CommandError(str(exc)) from None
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
    for name, ops in module.operations.items():
        parts = ", ".join(f"{k} {ops[k]}" for k in codegen.OPERATIONS)
        print(f"  {name}: {ops['total']} operations ({parts}); {ops['sincos']} sin/cos")
    print(f"  time: derivation {module.seconds['derivation']:.2f} s, "
          f"code generation {module.seconds['code generation']:.2f} s, total {elapsed:.2f} s")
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
    d.add_argument("robot", help="robot file (.toml) or the name of a shipped robot (puma600, irb140, planar_2r)")
    d.add_argument("--method", choices=("newton-euler", "lagrange"), default="newton-euler",
                   help="derivation route (default: newton-euler)")
    d.add_argument("-o", "--output", required=True, help="path of the module to write (.py)")
    d.set_defaults(func=_cmd_derive)
    from .grading import add_commands
    add_commands(sub)
    return parser


def main(argv=None) -> int:
    """Run a command; return the exit status."""
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except CommandError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
