"""Customised dynamics code: a standalone numpy module for one robot, from either symbolic route.

:func:`generate` derives the model of a :class:`~course_lib.robot.Robot` with its numbers
substituted before the derivation (so every zero and one of the DH table and every massless link
drops out on its own; the Newton-Euler route with the grouped inertial parameters of
:mod:`course_lib.grouping`, the same torques from fewer terms), eliminates common subexpressions
(``sympy.cse``: :data:`CSE_OPTIMIZATIONS`) and prints a Python module that imports only numpy and defines

``inverse_dynamics(q, qd, qdd)``, ``mass_matrix(q)``, ``gravity_vector(q)``,
``coriolis_vector(q, qd)`` (``C(q, qd) qd``), ``coriolis_matrix(q, qd)``, ``forward_dynamics(q, qd, tau)``,
``kinetic_energy(q, qd)`` and ``potential_energy(q)``,

the methods of the model object (:mod:`course_lib.model`) without the robot, each taking one state
``(n,)`` or a batch ``(N, n)``.  ``coriolis_matrix`` takes the Christoffel symbols of the generated
``M`` with complex-step derivatives (exact to round-off, no further derivation), ``kinetic_energy`` is
``1/2 qd' M qd`` and ``potential_energy`` is derived like the rest.  The module records the robot's
:attr:`~course_lib.robot.Robot.digest` (``ROBOT_DIGEST``) and gravity (``GRAVITY``), so a model never
uses it for another robot (:func:`module_for`).  ``python -m course_lib derive ROBOT.toml --method newton-euler -o mod.py``
runs it from the shell (:mod:`course_lib.__main__`).

Any robot file works: revolute and prismatic joints (a prismatic ``q_i`` [m] enters the code as
itself, never through a sine or cosine), a base transform (gravity rotated into DH frame 0, and the
potential energy measured in the base frame) and a tool transform (which the dynamics do not depend
on).  A module is the rigid-body model only: a robot's drive terms (armature, viscous and Coulomb
friction) are added once for every backend by the model object (:mod:`course_lib.model`), so a
module derived for a robot with drive terms says so in its docstring and leaves them out.

Operation count (the rule, exactly)
-----------------------------------
The count of a function is ``sympy.count_ops(expr, visual=True)`` summed over the right-hand side of
every assignment the function makes after elimination (the common subexpressions and the outputs),
keeping the arithmetic symbols ADD, SUB, MUL, DIV, POW and NEG.  sympy counts an n-ary sum as n-1
additions/subtractions, an n-ary product as n-1 multiplications (a coefficient -1 as a NEG or folded
into a SUB), ``x**-1`` as a DIV and ``x**k`` as one POW.  The ``n`` sines and ``n`` cosines of the
joint angles and the array bookkeeping are not counted; they are reported separately (``sincos``).
``inverse_dynamics`` calls no other generated function, so its count is its own.
"""
from __future__ import annotations

import os
import tempfile
import time
import types
from dataclasses import dataclass, field
from pathlib import Path

import sympy as sp
from sympy.printing.pycode import PythonCodePrinter

from . import grouping, lagrange, newton_euler
from .symbolic import Program, from_robot

__all__ = ["METHODS", "GeneratedModule", "generate", "count_operations", "write_module", "check_writable", "load_module",
           "module_for", "derived_dir", "check_derived"]

#: The two derivation routes ``generate`` accepts.
METHODS = ("newton-euler", "lagrange")
#: The arithmetic operations counted (module docstring).
OPERATIONS = ("ADD", "SUB", "MUL", "DIV", "POW", "NEG")
_OPS = OPERATIONS
#: The ``optimizations`` of ``sympy.cse`` per route: none.  Measured on the PUMA 600 inverse dynamics (Newton-Euler,
#: grouped parameters, U matrices): 289 operations with none, with sympy's negation pre-pass (``sub_pre``/``sub_post``)
#: and with ``"basic"`` (which adds ``factor_terms``) alike, none the fastest (0.6 s against 0.8 s); the IRB 140,
#: Stanford and SO-101 counts differ by one to nine either way.  On the Lagrange-Euler programs neither gains one
#: operation and ``"basic"`` took three quarters of the generation time (6 of 8 s).
CSE_OPTIMIZATIONS = {"newton-euler": None, "lagrange": None}


def count_operations(exprs) -> dict:
    """Arithmetic operations of a sequence of expressions by the module's rule, and their ``total``.

    Examples
    --------
    >>> x, y = sp.symbols("x y")
    >>> count_operations([x * y + 2 * x - y / 3, x**2])
    {'ADD': 1, 'SUB': 1, 'MUL': 2, 'DIV': 1, 'POW': 1, 'NEG': 0, 'total': 6}
    """
    counts = dict.fromkeys(_OPS, 0)
    for e in exprs:
        visual = sp.count_ops(sp.sympify(e), visual=True)
        if visual == 0:
            continue
        for term in sp.Add.make_args(visual):
            coeff, sym = term.as_coeff_Mul()
            name = str(sym)
            if name in counts:
                counts[name] += int(coeff)
    counts["total"] = sum(counts[k] for k in _OPS)
    return counts


def _to_floats(expr):
    """Non-integer rationals -> floats (so a coefficient costs one multiplication, not a division)."""
    expr = sp.sympify(expr)
    rats = [r for r in expr.atoms(sp.Rational) if not r.is_Integer]
    return expr.xreplace({r: sp.Float(r, 17) for r in rats}) if rats else expr


class _Printer(PythonCodePrinter):
    def _print_Float(self, expr):
        return repr(float(expr))


_printer = _Printer({"fully_qualified_modules": False})


@dataclass
class FunctionCode:
    """One generated function: its body lines and its operation counts."""

    name: str
    body: list
    ops: dict
    n_subexpressions: int


@dataclass
class GeneratedModule:
    """A generated module before it is written.

    Attributes
    ----------
    source : str
        The module text.
    method : str
        ``"newton-euler"`` or ``"lagrange"``.
    robot_name : str
    operations : dict
        ``{function name: counts}`` (:func:`count_operations`), plus ``"sincos"``: the number of
        sine and cosine evaluations of ``inverse_dynamics``.
    seconds : dict
        ``"derivation"`` and ``"code generation"`` wall times [s].
    expression_size : int
        Operations of ``inverse_dynamics`` as derived (the recorded program), before elimination.
    """

    source: str
    method: str
    robot_name: str
    operations: dict
    seconds: dict
    expression_size: int
    functions: dict = field(default_factory=dict)


def _derive(robot, method):
    """Derive with the numbers in; return the robot and, per function, (program, outputs)."""
    sr = from_robot(robot, drive="omit")         # the model object adds the drive terms
    n = sr.n
    zeros = [sp.Integer(0)] * n
    if method == "newton-euler":
        params = grouping.grouped_parameters(sr)          # the same torques, fewer terms

        def run(qd, qdd, gravity):
            prog = Program()
            u = newton_euler.recursion_origin(sr, qd, qdd, gravity, let=prog.let, parameters=params)
            return prog, u

        out = {"inverse_dynamics": run(sr.qd, sr.qdd, sr.gravity)}
        prog = Program()
        cols = [newton_euler.recursion_origin(sr, zeros, [sp.Integer(1 if k == j else 0) for k in range(n)],
                                              [0, 0, 0], let=prog.let, parameters=params) for j in range(n)]
        out["mass_matrix"] = (prog, [cols[j][i] for i in range(n) for j in range(i, n)])
        out["gravity_vector"] = run(zeros, zeros, sr.gravity)
        out["coriolis_vector"] = run(sr.qd, zeros, [0, 0, 0])
    elif method == "lagrange":
        prog = Program()
        model = lagrange.derive(sr, let=prog.let)
        out = {"inverse_dynamics": (prog, list(model.tau)),
               "mass_matrix": (prog, [model.M[i, j] for i in range(n) for j in range(i, n)]),
               "gravity_vector": (prog, list(model.G)),
               "coriolis_vector": (prog, list(model.Cqd))}
    else:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    out["potential_energy"] = _potential(sr)
    return sr, out


def _potential(sr):
    """``P = -sum_i m_i gravity . c_i(q)`` (Hoifodt 2011 eq 6.32) from the link transforms.

    With the grouped parameters (:mod:`course_lib.grouping`: the same energy for every q),
    ``m_i c_i^0 = R_i h_i + m_i p_i`` from each link's first moment ``h_i`` and frame ``(R_i, p_i)``.
    ``c_i`` in the base frame: with DH frame 0 at ``p_b`` (rotation ``R_b``) in the base frame,
    ``g . (R_b c_i^0 + p_b) = (R_b^T g) . c_i^0 + g . p_b``, so a base adds ``-sum_i m_i g . p_b``.
    """
    prog = Program()
    T = sp.eye(4)
    P = sp.Integer(0)
    for i, (m, h, _) in enumerate(grouping.grouped_parameters(sr)):
        T = (T * sr.link_transform(i)).applyfunc(prog.let)
        if m == 0 and not any(h):
            continue
        mc = T[:3, :3] * h + m * T[:3, 3]
        P = P - sum(sr.gravity[k] * mc[k] for k in range(3))
    p_base = sr.base[:3, 3]
    if any(p_base):
        g_base = sr.base[:3, :3] * sr.gravity
        P = P - sp.Add(*[ln.mass for ln in sr.links]) * sum(g_base[k] * p_base[k] for k in range(3))
    return prog, [prog.let(sp.expand(P))]


def _function(name, sr, prog, outputs, shape, optimizations="basic"):
    """Eliminate common subexpressions of a program's outputs and return the body lines."""
    assignments, outputs = prog.outputs(outputs)
    n_stmt = len(assignments)
    exprs = [_to_floats(rhs) for _, rhs in assignments] + [_to_floats(e) for e in outputs]
    repl, reduced = sp.cse(exprs, symbols=sp.numbered_symbols("x"), optimizations=optimizations)
    repl_of = {sym: (k, rhs) for k, (sym, rhs) in enumerate(repl)}
    emitted, lines = set(), []

    def need(expr):
        for sym in sorted(sp.sympify(expr).free_symbols & repl_of.keys(), key=lambda x: repl_of[x][0]):
            if sym not in emitted:
                need(repl_of[sym][1])
                emitted.add(sym)
                lines.append(f"{sym} = {_printer.doprint(repl_of[sym][1])}")

    for (lhs, _), rhs in zip(assignments, reduced[:n_stmt]):
        need(rhs)
        lines.append(f"{lhs} = {_printer.doprint(rhs)}")
    finals = reduced[n_stmt:]
    for e in finals:
        need(e)
    used = set()
    for e in [rhs for _, rhs in repl] + list(reduced):
        used |= sp.sympify(e).free_symbols
    head = []
    for i in range(sr.n):
        if sr.s[i] in used:
            head.append(f"s{i + 1} = sin(q[{i}])")
        if sr.c[i] in used:
            head.append(f"c{i + 1} = cos(q[{i}])")
    n_sincos = len(head)
    for i, ln in enumerate(sr.links):
        if ln.prismatic and sr.q[i] in used:             # a length: used as itself
            head.append(f"{sr.q[i]} = q[{i}]")
    for arg, syms in (("qd", sr.qd), ("qdd", sr.qdd)):
        for i, sym in enumerate(syms):
            if sym in used:
                head.append(f"{sym} = {arg}[{i}]")
    body = head + lines
    body.append(f"out = np.empty(batch + {shape!r}, dtype)" if name == "mass_matrix"
                else f"out = np.empty(batch + {shape!r})")
    if len(shape) == 1:
        for i, e in enumerate(finals):
            body.append(f"out[..., {i}] = {_printer.doprint(e)}")
    else:
        n = shape[0]
        k = 0
        for i in range(n):
            for j in range(i, n):
                body.append(f"out[..., {i}, {j}] = {_printer.doprint(finals[k])}")
                if i != j:
                    body.append(f"out[..., {j}, {i}] = out[..., {i}, {j}]")
                k += 1
    ops = count_operations([rhs for _, rhs in repl] + list(reduced))
    ops["sincos"] = n_sincos
    return FunctionCode(name=name, body=body, ops=ops, n_subexpressions=len(repl) + n_stmt)


_HEADER = '''\
"""Dynamics of {robot_name}: generated by ``python -m course_lib derive`` ({method} route).

Standalone: imports numpy (and the standard library's math) only.  Every function takes one state (arrays of shape ({n},)) or a
batch ((N, {n})); single states broadcast against batches.  Units: rad, rad/s, rad/s^2, N m, kg m^2.
Gravity, lengths, masses and inertias of the robot file are substituted as numbers (ROBOT_DIGEST:
the SHA-256 of those numbers, which the model object checks before it uses this module).
{extra}
    tau = inverse_dynamics(q, qd, qdd)      joint torques M(q) qdd + C(q, qd) qd + g(q)
    M = mass_matrix(q)                      joint-space inertia matrix ({n}, {n})
    g = gravity_vector(q)                   gravity torques
    h = coriolis_vector(q, qd)              Coriolis and centrifugal torques C(q, qd) qd
    C = coriolis_matrix(q, qd)              Christoffel C(q, qd) [N m s], dM/dq by complex steps
    qdd = forward_dynamics(q, qd, tau)      accelerations M^-1 (tau - C qd - g)
    K = kinetic_energy(q, qd)               1/2 qd' M(q) qd [J]
    P = potential_energy(q)                 -sum m_i gravity . c_i(q) [J]

Arithmetic operations after common-subexpression elimination (sympy.count_ops: additions,
subtractions, multiplications, divisions, powers, negations; the sines and cosines apart):
{op_lines}
"""
import math

import numpy as np

ROBOT_NAME = {robot_name!r}
ROBOT_DIGEST = {digest!r}
GRAVITY = {gravity!r}
METHOD = {method!r}
N_JOINTS = {n}
OPERATION_COUNTS = {operations!r}


def _states(*pairs):
    """Arrays of shape (N, {n}) broadcast to a common batch, and whether all inputs were single states."""
    out, single = [], True
    for name, value in pairs:
        a = np.asarray(value, dtype=float)
        if a.ndim == 1 and a.shape[0] == {n}:
            a = a[None, :]
        elif not (a.ndim == 2 and a.shape[1] == {n}):
            raise ValueError(f"{{name}} must have shape ({n},) or (N, {n}); got shape {{a.shape}}")
        else:
            single = False
        out.append(a)
    size = max(a.shape[0] for a in out)
    for (name, _), a in zip(pairs, out):
        if a.shape[0] not in (1, size):
            raise ValueError(f"{{name}} has {{a.shape[0]}} states but another argument has {{size}}")
    return [np.broadcast_to(a, (size, {n})) for a in out], single
'''

_FUNCS = {
    "inverse_dynamics": ("q, qd, qdd", "Joint torques [N m] for angles q [rad], rates qd [rad/s], accelerations qdd [rad/s^2]."),
    "mass_matrix": ("q", "Joint-space inertia matrix M(q) [kg m^2], symmetric, shape (n, n) or (N, n, n)."),
    "gravity_vector": ("q", "Gravity torques g(q) [N m]: the torques that hold the arm at rest."),
    "coriolis_vector": ("q, qd", "Coriolis and centrifugal torques C(q, qd) qd [N m]."),
    "potential_energy": ("q", "Potential energy P(q) = -sum m_i gravity . c_i(q) [J], zero at the base origin."),
}


def _emit_mass_matrix(fc: FunctionCode, n: int) -> str:
    """``mass_matrix(q)`` and ``_mass_matrix(q, sin, cos, batch, dtype)``: the body works for complex q."""
    lines = [
        "def mass_matrix(q):",
        f'    """{_FUNCS["mass_matrix"][1]}"""',
        "    (q,), single = _states(('q', q))",
        "    if single:  # Python floats: far less overhead than numpy for one state",
        "        return _mass_matrix(q[0].tolist(), math.sin, math.cos, (), float)",
        "    return _mass_matrix(q.T, np.sin, np.cos, q.shape[:1], float)",
        "",
        "",
        "def _mass_matrix(q, sin, cos, batch, dtype):",
        '    """M from the joint angles q indexed by joint (floats, or arrays over a batch; real or complex)."""']
    lines += ["    " + ln for ln in fc.body]
    lines.append("    return out")
    return "\n".join(lines) + "\n"



def _emit(fc: FunctionCode) -> str:
    args, doc = _FUNCS[fc.name]
    names = [a.strip() for a in args.split(",")]
    lines = [f"def {fc.name}({args}):", f'    """{doc}"""',
             f"    ({', '.join(names)},), single = _states({', '.join(f'({a!r}, {a})' for a in names)})",
             "    if single:  # Python floats: far less overhead than numpy for one state",
             "        sin, cos, batch = math.sin, math.cos, ()",
             f"        {', '.join(names)} = {', '.join(f'{a}[0].tolist()' for a in names)}",
             "    else:  # one column array per joint",
             f"        sin, cos, batch = np.sin, np.cos, {names[0]}.shape[:1]",
             f"        {', '.join(names)} = {', '.join(f'{a}.T' for a in names)}"]
    lines += ["    " + ln for ln in fc.body]
    lines.append("    return out[..., 0]" if fc.name == "potential_energy" else "    return out")
    return "\n".join(lines) + "\n"


_FORWARD = '''
def forward_dynamics(q, qd, tau):
    """Joint accelerations qdd = M(q)^-1 (tau - C(q, qd) qd - g(q)) [rad/s^2]."""
    (q, qd, tau), single = _states(("q", q), ("qd", qd), ("tau", tau))
    if single:  # one state: stay on the Python-float paths of inverse_dynamics and mass_matrix
        q, qd, tau = q[0], qd[0], tau[0]
        return np.linalg.solve(mass_matrix(q), tau - inverse_dynamics(q, qd, np.zeros_like(q)))
    h = inverse_dynamics(q, qd, np.zeros_like(q))
    return np.linalg.solve(mass_matrix(q), (tau - h)[..., None])[..., 0]


def kinetic_energy(q, qd):
    """Kinetic energy K = 1/2 qd' M(q) qd [J], shape () or (N,)."""
    (q, qd), single = _states(("q", q), ("qd", qd))
    K = 0.5 * np.einsum("Si,Sij,Sj->S", qd, _mass_matrix(q.T, np.sin, np.cos, q.shape[:1], float), qd)
    return K[0] if single else K


def coriolis_matrix(q, qd):
    """Coriolis matrix C(q, qd) [N m s]: C_ij = sum_k 1/2 (dM_ij/dq_k + dM_ik/dq_j - dM_jk/dq_i) qd_k.

    dM/dq by complex steps, M(q + i h e_k) = M(q) + i h dM/dq_k + O(h^2) with h = 1e-30: exact to
    round-off (Squire and Trapp 1998).
    """
    (q, qd), single = _states(("q", q), ("qd", qd))
    N, n = q.shape
    h = 1e-30
    qc = np.repeat(q.astype(complex), n, axis=0) + 1j * h * np.tile(np.eye(n), (N, 1))
    dM = _mass_matrix(qc.T, np.sin, np.cos, qc.shape[:1], complex).imag.reshape(N, n, n, n) / h  # [S, k, i, j]
    dMk = np.transpose(dM, (0, 2, 3, 1))                                                           # [S, i, j, k]
    c = 0.5 * (dMk + np.transpose(dMk, (0, 1, 3, 2)) - np.transpose(dMk, (0, 3, 2, 1)))
    C = np.einsum("Sijk,Sk->Sij", c, qd)
    return C[0] if single else C
'''


def _extra_notes(robot) -> str:
    """Header paragraphs for what a robot has beyond a revolute arm (nothing for the theses' robots)."""
    from .robot import IDENTITY4

    notes = []
    joints = [str(i + 1) for i, p in enumerate(robot.prismatic) if p]
    if joints:
        several = len(joints) > 1
        notes.append(f"Joint{'s' if several else ''} {', '.join(joints)} {'are' if several else 'is'} prismatic: "
                     "there q [m], qd [m/s], qdd [m/s^2] and the joint force [N].")
    if robot.base != IDENTITY4:
        notes.append("The robot's base transform is built in: GRAVITY is in the base frame (rotated into DH frame "
                     "0 in the code) and the potential energy is measured in the base frame.")
    if robot.has_drive:
        notes.append("Rigid-body model only: the robot file's drive terms (armature, viscous and Coulomb friction) "
                     "are NOT in this module; the model object, course_lib.compile(robot, 'generated'), adds them.")
    if not notes:
        return ""
    import textwrap

    return "".join("\n" + textwrap.fill(t, 100) + "\n" for t in notes)


def generate(robot, method: str = "newton-euler") -> GeneratedModule:
    """Generate the standalone dynamics module of a robot.

    Parameters
    ----------
    robot : Robot
        A loaded robot (:func:`course_lib.load_robot`).
    method : {"newton-euler", "lagrange"}
        The derivation route: Hoifodt's recursion regrouped about the link origins with the
        base-acceleration gravity of Luh, Walker and Paul, a rotationally symmetric last link
        computed at ``q_n = 0`` (:func:`course_lib.newton_euler.recursion_origin`) and the grouped
        inertial parameters (:func:`course_lib.grouping.grouped_parameters`), or Son's
        Lagrange-Euler U-matrix form (:func:`course_lib.lagrange.derive`).

    Returns
    -------
    GeneratedModule
        The source text, operation counts (module docstring: the rule) and timings.
    """
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    t0 = time.perf_counter()
    sr, parts = _derive(robot, method)
    t1 = time.perf_counter()
    n = sr.n
    shapes = {"inverse_dynamics": (n,), "mass_matrix": (n, n), "gravity_vector": (n,), "coriolis_vector": (n,),
              "potential_energy": (1,)}
    funcs = {name: _function(name, sr, prog, outs, shapes[name], CSE_OPTIMIZATIONS[method])
             for name, (prog, outs) in parts.items()}
    prog, outs = parts["inverse_dynamics"]
    size = count_operations([rhs for _, rhs in prog.outputs(outs)[0]] + outs)["total"]
    operations = {name: fc.ops for name, fc in funcs.items()}
    op_lines = "\n".join(f"    {name}: {fc.ops['total']} ({', '.join(f'{k} {fc.ops[k]}' for k in _OPS)}), "
                         f"{fc.ops['sincos']} sin/cos, {fc.n_subexpressions} subexpressions"
                         for name, fc in funcs.items())
    header = _HEADER.format(robot_name=robot.name, method=method, n=n, op_lines=op_lines, extra=_extra_notes(robot),
                            operations={k: v["total"] for k, v in operations.items()},
                            digest=robot.digest, gravity=tuple(float(x) for x in robot.gravity))
    source = header + "".join("\n\n" + (_emit_mass_matrix(fc, n) if name == "mass_matrix" else _emit(fc))
                              for name, fc in funcs.items()) + "\n" + _FORWARD
    t2 = time.perf_counter()
    return GeneratedModule(source=source, method=method, robot_name=robot.name, operations=operations,
                           seconds={"derivation": t1 - t0, "code generation": t2 - t1},
                           expression_size=int(size), functions=funcs)


class OutputError(OSError):
    """The generated module cannot be written where asked; the message names the path and why."""


def _folder_of(path: Path) -> Path:
    """The existing directory a module at ``path`` goes into; OutputError if ``path`` is a directory or its
    directory is missing."""
    if path.is_dir():
        raise OutputError(f"cannot write the module to {path}: it is a directory")
    folder = path.parent if str(path.parent) else Path(".")
    if not folder.is_dir():
        raise OutputError(f"cannot write the module to {path}: directory {folder} does not exist")
    return folder


def check_writable(path) -> Path:
    """Raise :class:`OutputError` unless a module can be written to ``path`` (checked by creating and
    removing a temporary file beside it), so that a long derivation is not wasted on a bad path."""
    path = Path(path)
    folder = _folder_of(path)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=folder)
    except OSError as exc:
        raise OutputError(f"cannot write the module to {path}: {exc.strerror or exc}") from None
    os.close(fd)
    os.unlink(tmp)
    if path.exists() and not os.access(path, os.W_OK):
        raise OutputError(f"cannot write the module to {path}: the file exists and is not writable")
    return path


def write_module(source: str, path) -> Path:
    """Write ``source`` to ``path`` atomically: a temporary file beside it, then a rename.

    Raises
    ------
    OutputError
        When the directory is missing or not writable, or ``path`` is a directory; no file (and no
        partial file) is left behind.
    """
    path = Path(path)
    folder = _folder_of(path)
    tmp = None
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=folder)
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(source)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)                 # mkstemp makes 0600; a module is a normal file
        os.replace(tmp, path)
    except OSError as exc:
        if tmp is not None and os.path.exists(tmp):
            os.unlink(tmp)
        raise OutputError(f"cannot write the module to {path}: {exc.strerror or exc}") from None
    return path




#: The precomputed 6-joint results in ``data/derived`` (loaded by notebooks 02 and 03).
DERIVED_ROBOTS = ("puma600", "irb140")


def derived_name(robot_name: str, method: str) -> str:
    """File name of a precomputed module in ``data/derived``: ``<robot>_<method>.py``."""
    return f"{robot_name}_{method.replace('-', '_')}.py"


def derive_summary(robot_name: str, method: str, module: GeneratedModule) -> dict:
    """The deterministic facts of a generated module (operation counts, sizes, source hash) plus its timings."""
    import hashlib

    return {
        "robot": robot_name, "method": method, "sympy": sp.__version__,
        "operations": module.operations, "expression_size": module.expression_size,
        "subexpressions": {k: fc.n_subexpressions for k, fc in module.functions.items()},
        "source_lines": module.source.count("\n"),
        "sha256": hashlib.sha256(module.source.encode()).hexdigest(),
        "seconds_when_generated": {k: round(v, 3) for k, v in module.seconds.items()},
    }


def write_derived(folder, robots=DERIVED_ROBOTS, methods=METHODS) -> dict:
    """Regenerate ``data/derived``: one module per robot and route, and ``summary.json``.

    Returns the summary ``{"<robot>/<method>": derive_summary(...)}``.  The timings in it are
    those of this run (informational); everything else is deterministic for a given sympy version.
    """
    import json

    from .robot import load_robot

    folder = Path(folder)
    summary = {}
    for name in robots:
        robot = load_robot(name)
        for method in methods:
            module = generate(robot, method)
            write_module(module.source, folder / derived_name(name, method))
            summary[f"{name}/{method}"] = derive_summary(name, method, module)
    write_module(json.dumps(summary, indent=1, sort_keys=True) + "\n", folder / "summary.json")
    return summary


def check_derived(folder, robots=DERIVED_ROBOTS, methods=METHODS) -> list:
    """What :func:`write_derived` would change in ``folder``, without writing anything.

    Returns one line per module whose text, or whose entry in ``summary.json`` (all but the timings),
    differs from what this code generates now; an empty list when everything is up to date.
    """
    import json

    from .robot import load_robot

    folder = Path(folder)
    summary_path = folder / "summary.json"
    stored = json.loads(summary_path.read_text(encoding="utf-8")) if summary_path.is_file() else {}
    changed = []
    for name in robots:
        robot = load_robot(name)
        for method in methods:
            module = generate(robot, method)
            path = folder / derived_name(name, method)
            if not path.is_file() or path.read_text(encoding="utf-8") != module.source:
                changed.append(f"{path}: the generated text differs (sympy {sp.__version__})")
            fresh = derive_summary(name, method, module)
            old = stored.get(f"{name}/{method}", {})
            keys = [k for k in fresh if k != "seconds_when_generated" and fresh[k] != old.get(k)]
            if keys:
                changed.append(f"{summary_path} [{name}/{method}]: {', '.join(keys)} differ")
    return changed


def derived_dir() -> Path:
    """The folder of the precomputed modules (the package's ``data/derived``)."""
    from .resources import data_path

    return data_path("derived")


def load_module(source: str, name: str = "generated_dynamics", filename: str | None = None) -> types.ModuleType:
    """A module object made from generated source text (not entered in ``sys.modules``)."""
    module = types.ModuleType(name)
    module.__file__ = filename or f"<{name}>"
    exec(compile(source, module.__file__, "exec"), module.__dict__)
    return module


_MODULES: dict = {}  # (robot digest, method) -> module


def loaded_modules() -> tuple:
    """The generated modules :func:`module_for` has handed out in this session (the exercise guard closes
    their functions as it closes course_lib's)."""
    return tuple(_MODULES.values())


def module_for(robot, method: str = "newton-euler") -> types.ModuleType:
    """The generated module of exactly this robot: a precomputed one whose ``ROBOT_DIGEST`` matches,
    else one derived now (kept for the session)."""
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    key = (robot.digest, method)
    module = _MODULES.get(key)
    if module is not None:
        return module
    suffix = derived_name("", method)
    for path in sorted(derived_dir().glob(f"*{suffix}")):
        text = path.read_text(encoding="utf-8")
        if f"ROBOT_DIGEST = {robot.digest!r}" in text:
            module = load_module(text, f"derived_{path.stem}", str(path))
            break
    else:
        module = load_module(generate(robot, method).source, f"generated_{method.replace('-', '_')}")
    _MODULES[key] = module
    return module

