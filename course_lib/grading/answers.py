"""Answers handed over by a kernel, read and compared in the grader's own process.

Nothing from a kernel is trusted: a hand-over is JSON data (numbers, yes/no, a sympy ``srepr`` string),
read by :func:`decode` with limits on size, and a sympy string is rebuilt by :func:`parse_sympy` from a
whitelist of node types (never ``eval`` or ``sympify`` on raw text).  :func:`compare` gives a verdict and
a reason that never contains the expected value; a symbolic answer is compared in the reference's symbols
(the student's assumptions such as ``positive=True`` dropped) at points of both signs.

A sympy expression can take any time to build or evaluate (``sin`` of a float with a million digits):
the grader compares through a :class:`Comparer`, a worker process (this file run as a script) with a
memory limit and a wall-clock limit per comparison, killed and replaced when it overruns.
"""
from __future__ import annotations

import ast
import hashlib
import json
import math
import os
import select
import subprocess
import sys
import threading
import weakref

import numpy as np

try:
    from ..answer_grid import match_entries
except ImportError:    # run as the comparison worker (python -I answers.py): the grid module beside the package
    import importlib.util as _util

    _spec = _util.spec_from_file_location(
        "course_lib_answer_grid", os.path.join(os.path.dirname(os.path.abspath(__file__)), os.pardir, "answer_grid.py"))
    _grid = _util.module_from_spec(_spec)
    _spec.loader.exec_module(_grid)
    match_entries = _grid.match_entries

__all__ = ["AnswerError", "ComparisonLimitError", "decode", "parse_sympy", "compare", "Comparer"]

_MAX_SREPR = 200_000
_MAX_NODES = 20_000
_MAX_INT = 10**12
_MAX_POW = 64
_MAX_BITS = 4096
_MAX_DEPTH = 200


class AnswerError(ValueError):
    """A hand-over that is not a readable answer."""


class ComparisonLimitError(RuntimeError):
    """A comparison that overran its time or memory limit (the message is the grader's own)."""


def decode(payload) -> tuple[str, object]:
    """Validate a hand-over's ``answer`` field: returns (kind, value).

    kind is ``"array"`` (a float64 ndarray), ``"bool"``, ``"sympy"`` (a sympy object), ``"none"`` or
    ``"other"`` (value: a description of what was given).
    """
    if not isinstance(payload, dict) or not isinstance(payload.get("t"), str):
        raise AnswerError("malformed hand-over")
    t = payload["t"]
    if t == "none":
        return "none", None
    if t == "bool":
        v = payload.get("v")
        if not isinstance(v, bool):
            raise AnswerError("malformed yes/no hand-over")
        return "bool", v
    if t == "array":
        shape, data = payload.get("shape"), payload.get("data")
        if (not isinstance(shape, list) or len(shape) > 8
                or not all(isinstance(s, int) and not isinstance(s, bool) and 0 <= s <= 1_000_000 for s in shape)):
            raise AnswerError("malformed array shape")
        n = math.prod(shape) if shape else 1
        if not isinstance(data, list) or len(data) != n or n > 1_000_000:
            raise AnswerError("array data does not match its shape")
        if not all(isinstance(x, float) or (isinstance(x, int) and not isinstance(x, bool) and abs(x) < 2**1000)
                   for x in data):
            raise AnswerError("array data holds non-numbers")
        return "array", np.array(data, dtype=float).reshape(shape)
    if t == "sympy":
        text = payload.get("srepr")
        if not isinstance(text, str):
            raise AnswerError("malformed symbolic hand-over")
        import sympy

        value = parse_sympy(text)
        if not isinstance(value, (sympy.Expr, sympy.MatrixBase)):
            raise AnswerError("symbolic answer: not an expression or a matrix")
        return "sympy", value
    if t == "other":
        why = payload.get("why", "")
        typ = payload.get("type", "")
        return "other", f"{str(typ)[:40]}: {str(why)[:80]}"
    raise AnswerError(f"unknown hand-over type {t[:20]!r}")


# ----------------------------------------------------------------------------------------------------
# sympy from srepr, by whitelist
# ----------------------------------------------------------------------------------------------------
def _whitelist():
    import sympy

    names = {
        "Add": sympy.Add, "Mul": sympy.Mul, "Pow": sympy.Pow, "Symbol": sympy.Symbol,
        "Integer": sympy.Integer, "Rational": sympy.Rational, "Float": sympy.Float,
        "Half": lambda: sympy.S.Half, "One": lambda: sympy.S.One, "Zero": lambda: sympy.S.Zero,
        "NegativeOne": lambda: sympy.S.NegativeOne, "Pi": lambda: sympy.pi, "Exp1": lambda: sympy.E,
        "sin": sympy.sin, "cos": sympy.cos, "tan": sympy.tan, "exp": sympy.exp, "log": sympy.log,
        "sqrt": sympy.sqrt, "Abs": sympy.Abs, "sign": sympy.sign, "atan2": sympy.atan2,
        "asin": sympy.asin, "acos": sympy.acos, "atan": sympy.atan,
        "ImmutableDenseMatrix": sympy.ImmutableMatrix, "MutableDenseMatrix": sympy.ImmutableMatrix,
        "Matrix": sympy.ImmutableMatrix, "ImmutableMatrix": sympy.ImmutableMatrix,
        "Tuple": sympy.Tuple,
    }
    return names


_SYMBOL_KW = {"real", "positive", "negative", "nonnegative", "nonpositive", "integer", "commutative",
              "finite", "nonzero", "zero"}


def parse_sympy(text: str):
    """Rebuild a sympy object from its ``srepr`` text, allowing only whitelisted node types.

    Examples
    --------
    >>> parse_sympy("Add(Symbol('q1'), Mul(Integer(2), cos(Symbol('q2'))))")
    q1 + 2*cos(q2)
    >>> parse_sympy("__import__('os')")
    Traceback (most recent call last):
        ...
    course_lib.grading.answers.AnswerError: symbolic answer: '__import__' is not allowed
    """
    if len(text) > _MAX_SREPR:
        raise AnswerError(f"symbolic answer too long ({len(text)} characters)")
    try:
        tree = ast.parse(text, mode="eval")
    except (SyntaxError, RecursionError, MemoryError, ValueError):
        raise AnswerError("symbolic answer: not a sympy srepr") from None
    try:
        nodes = sum(1 for _ in ast.walk(tree))
    except RecursionError:
        raise AnswerError("symbolic answer nested too deeply") from None
    if nodes > _MAX_NODES:
        raise AnswerError(f"symbolic answer too large ({nodes} nodes)")
    allowed = _whitelist()
    allowed.pop("Tuple")

    def build(node, depth=0):
        if depth > _MAX_DEPTH:
            raise AnswerError("symbolic answer nested too deeply")
        if isinstance(node, ast.Constant):
            v = node.value
            if isinstance(v, bool) or v is None:
                raise AnswerError("symbolic answer: a bare constant where an expression belongs")
            if isinstance(v, int) and abs(v) > _MAX_INT:
                raise AnswerError("symbolic answer: an integer too large")
            if isinstance(v, (int, float, str)):
                if isinstance(v, str) and len(v) > 200:
                    raise AnswerError("symbolic answer: a name too long")
                return v
            raise AnswerError("symbolic answer: an unsupported constant")
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub) and isinstance(node.operand, ast.Constant):
            return -build(node.operand, depth + 1)
        if isinstance(node, (ast.List, ast.Tuple)):
            return [build(e, depth + 1) for e in node.elts]
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Name):
            name = node.func.id
            if name not in allowed:
                raise AnswerError(f"symbolic answer: {name!r} is not allowed")
            args = [build(a, depth + 1) for a in node.args]
            kwargs = {}
            for kw in node.keywords:
                if name == "Symbol" and kw.arg in _SYMBOL_KW and isinstance(kw.value, ast.Constant) \
                        and isinstance(kw.value.value, bool):
                    kwargs[kw.arg] = kw.value.value
                elif name == "Float" and kw.arg == "precision" and isinstance(kw.value, ast.Constant) \
                        and isinstance(kw.value.value, int) and 1 <= kw.value.value <= 200:
                    kwargs[kw.arg] = kw.value.value
                else:
                    raise AnswerError(f"symbolic answer: keyword {kw.arg!r} of {name} is not allowed")
            if name == "Symbol" and not (len(args) == 1 and isinstance(args[0], str)):
                raise AnswerError("symbolic answer: a Symbol needs one name")
            if name in ("Integer", "Rational") and not all(isinstance(a, int) for a in args):
                raise AnswerError(f"symbolic answer: {name} of non-integers")
            if name == "Float" and not (len(args) == 1 and isinstance(args[0], (str, float, int))):
                raise AnswerError("symbolic answer: malformed Float")
            if name == "Pow" and len(args) == 2:
                base, exp = args
                import sympy

                if isinstance(exp, sympy.Integer) and abs(int(exp)) > _MAX_POW:
                    raise AnswerError("symbolic answer: a power too large")
                if isinstance(base, sympy.Rational) and isinstance(exp, sympy.Integer):
                    bits = max(abs(base.p).bit_length(), abs(base.q).bit_length())
                    if bits * abs(int(exp)) > _MAX_BITS:
                        raise AnswerError("symbolic answer: a number too large")
            try:
                built = allowed[name](*args, **kwargs)
            except AnswerError:
                raise
            except Exception as exc:  # noqa: BLE001 - a malformed tree is the student's, report it
                raise AnswerError(f"symbolic answer: cannot build {name}: {type(exc).__name__}") from None
            if isinstance(built, _sympy().Rational) and max(abs(built.p).bit_length(),
                                                          abs(built.q).bit_length()) > _MAX_BITS:
                raise AnswerError("symbolic answer: a number too large")
            return built
        raise AnswerError(f"symbolic answer: {type(node).__name__} nodes are not allowed")

    try:
        return build(tree.body)
    except RecursionError:
        raise AnswerError("symbolic answer nested too deeply") from None


def _sympy():
    import sympy

    return sympy


# ----------------------------------------------------------------------------------------------------
# Comparison
# ----------------------------------------------------------------------------------------------------
def _shape(shape) -> str:
    return f"shape {tuple(shape)}" if len(shape) else "a scalar"


def _points(exercise_id: str, names, k: int, seed_text: str) -> list[dict]:
    """k random points: magnitudes in [0.2, 2.5], every symbol negative at the first point, positive at
    the second and of a random sign at the others, whatever its assumptions."""
    h = hashlib.sha256(f"course_lib-compare:{exercise_id}:{seed_text}".encode()).digest()
    rng = np.random.default_rng(int.from_bytes(h[:8], "big"))
    out = []
    for j in range(k):
        point = {}
        for name in sorted(names):
            v = float(rng.uniform(0.2, 2.5))
            negative = rng.random() < 0.5
            if j == 0 or (j > 1 and negative):
                v = -v
            point[name] = v
        out.append(point)
    return out


def _in_reference_symbols(ref, got):
    """Both expressions with every symbol rebuilt from its name with the reference's assumptions: real
    if the reference's symbol of that name is real, none otherwise (never the student's)."""
    import sympy

    real = {s.name for s in ref.free_symbols if s.is_real}
    names = {s.name for s in (*ref.free_symbols, *got.free_symbols)}
    fresh = {n: sympy.Symbol(n, real=True) if n in real else sympy.Symbol(n) for n in names}

    def rebuilt(expr):
        return expr.xreplace({s: fresh[s.name] for s in expr.free_symbols if isinstance(s, sympy.Symbol)})

    return rebuilt(ref), rebuilt(got)


def _evaluate(expr, point: dict):
    import sympy

    sub = {s: sympy.Float(point[s.name], 30) for s in expr.free_symbols}
    val = expr.xreplace(sub).evalf(30)
    return np.array(val.tolist() if isinstance(val, sympy.MatrixBase) else val, dtype=complex)


def _compare_sympy(exercise_id, ref, got, rtol, atol, secret: str) -> tuple[bool, str]:
    import sympy

    ref_m = isinstance(ref, sympy.MatrixBase)
    got_m = isinstance(got, sympy.MatrixBase)
    if ref_m != got_m or (ref_m and ref.shape != got.shape):
        want = f"a {ref.shape[0]}x{ref.shape[1]} matrix" if ref_m else "a scalar expression"
        have = f"a {got.shape[0]}x{got.shape[1]} matrix" if got_m else "a scalar expression"
        return False, f"wrong shape: expected {want}, got {have}"
    ref_names = {s.name for s in ref.free_symbols}
    got_names = {s.name for s in got.free_symbols}
    extra = sorted(got_names - ref_names)
    if extra:
        return False, f"the answer uses symbols the model does not have: {', '.join(extra[:5])}"
    ref, got = _in_reference_symbols(ref, got)
    for point in _points(exercise_id, ref_names | got_names, 8, secret):
        try:
            a, b = _evaluate(got, point), _evaluate(ref, point)
        except Exception:  # noqa: BLE001 - anything the student's expression does is a failure of the answer
            return False, "the answer cannot be evaluated at the test points"
        if not np.all(np.isfinite(a)):
            return False, "the answer is not finite at a test point"
        if not (np.all(match_entries(b.real, a.real, rtol=rtol, atol=atol))
                and np.all(np.abs(a.imag - b.imag) <= atol + rtol * np.abs(b))):
            return False, "not equal to the expected expression (compared at hidden random points)"
    return True, ""


def compare(exercise_id: str, ref_kind: str, ref, kind: str, got, *, rtol: float, atol: float,
            secret: str = "") -> tuple[bool, str]:
    """Compare a student's decoded answer with the reference's: (passed, reason without the expected value)."""
    if kind == "none":
        return False, "no answer (None): did the exercise cell run and assign the variable?"
    if kind == "other":
        return False, f"the answer cannot be read as the expected kind ({got})"
    if ref_kind == "bool":
        if kind != "bool":
            return False, "the answer must be True or False"
        return (got == ref), ("" if got == ref else "wrong yes/no answer")
    if ref_kind == "sympy":
        if kind != "sympy":
            return False, "the answer must be a sympy expression (or matrix) in the model's symbols"
        return _compare_sympy(exercise_id, ref, got, rtol, atol, secret)
    if ref_kind != "array":
        return False, "the reference answer is of an unknown kind"
    if kind == "bool":
        return False, "the answer must be a number or an array, not True/False"
    if kind == "sympy":
        return False, "the answer must be numbers, not a symbolic expression"
    if got.shape != ref.shape:
        return False, f"wrong shape: expected {_shape(ref.shape)}, got {_shape(got.shape)}"
    bad = ~np.isfinite(got)
    if bad.any():
        idx = tuple(int(i) for i in np.argwhere(bad)[0])
        return False, "the answer is not finite (nan or inf)" + (f" at index {idx}" if got.ndim else "")
    close = match_entries(ref, got, rtol=rtol, atol=atol)
    if close.all():
        return True, ""
    first = tuple(int(i) for i in np.argwhere(~close)[0]) if got.ndim else ()
    where = f", the first at index {first}" if got.ndim else ""
    return False, f"wrong value: {int((~close).sum())} of {close.size} entries differ{where} (rtol={rtol:g}, atol={atol:g})"


# ----------------------------------------------------------------------------------------------------
# Comparison in a worker process, with a memory and a time limit
# ----------------------------------------------------------------------------------------------------
def compare_payloads(request: dict) -> dict:
    """Decode and compare one request's hand-overs: {"ok", "why"}, or {"reference_error"} if the
    reference's own hand-over is unreadable."""
    try:
        rk, rv = decode(request["ref"])
    except AnswerError as exc:
        return {"reference_error": str(exc)}
    try:
        gk, gv = decode(request["got"])
    except AnswerError as exc:
        return {"ok": False, "why": f"your answer could not be read: {exc}"}
    ok, why = compare(request["id"], rk, rv, gk, gv, rtol=float(request["rtol"]), atol=float(request["atol"]),
                      secret=request["secret"])
    return {"ok": bool(ok), "why": why}


def _worker(memory: int) -> None:
    """The comparison worker: JSON requests on stdin, one a line; a JSON answer a line on stdout.

    It ends when its grader does: at the end of its input, or (in a comparison) when a watchdog thread
    sees that its parent process is gone.
    """
    import resource
    import time

    resource.setrlimit(resource.RLIMIT_AS, (memory, memory))
    parent = os.getppid()

    def watchdog():
        while os.getppid() == parent:
            time.sleep(1.0)
        os._exit(1)

    threading.Thread(target=watchdog, daemon=True).start()
    import sympy  # noqa: F401 - imported before the first request, so that no comparison waits for it

    out = sys.stdout
    out.write("ready\n")
    out.flush()
    for line in sys.stdin:
        try:
            answer = compare_payloads(json.loads(line))
        except MemoryError:
            answer = {"ok": False, "why": "your answer is too large to compare"}
        except Exception as exc:  # noqa: BLE001 - whatever the student's answer does, it fails that answer
            answer = {"ok": False, "why": f"your answer could not be compared ({type(exc).__name__})"}
        out.write(json.dumps(answer) + "\n")
        out.flush()


class Comparer:
    """Compare hand-overs (:func:`compare_payloads`) in a worker process whose address space is at most
    ``memory`` bytes, ``timeout`` seconds per comparison.

    A comparison that overruns either limit kills the worker (the next comparison starts a new one) and
    fails that answer: "could not be compared in N s".  Thread-safe (one comparison at a time).
    """

    def __init__(self, timeout: float = 30.0, memory: int = 2 * 2**30, startup_timeout: float = 120.0):
        if not timeout > 0:
            raise ValueError(f"Comparer: timeout must be > 0 s, got {timeout!r}")
        self.timeout = float(timeout)
        self.memory = int(memory)
        self.startup_timeout = float(startup_timeout)
        self._proc = None
        self._lock = threading.Lock()
        self._finalizer = None

    def _start(self):
        env = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
        cmd = [sys.executable, "-I", os.path.abspath(__file__), "--compare-worker", str(self.memory)]
        proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                                env=env, text=True, bufsize=1)
        self._finalizer = weakref.finalize(self, _stop, proc)
        if self._read_line(proc, self.startup_timeout) != "ready":
            try:
                code = proc.wait(timeout=2)        # it closed its output: it is exiting
            except subprocess.TimeoutExpired:
                code = None
            self._finalizer()
            raise RuntimeError("the answer comparison worker did not start ("
                               + (f"exit code {code}" if code is not None else
                                  f"no answer within {self.startup_timeout:g} s") + ")")
        self._proc = proc

    @staticmethod
    def _read_line(proc, timeout: float):
        ready, _, _ = select.select([proc.stdout], [], [], timeout)
        if not ready:
            return None
        line = proc.stdout.readline()
        return line.strip() if line else None

    def close(self) -> None:
        with self._lock:
            if self._finalizer is not None:
                self._finalizer()
            self._proc = None

    def compare(self, exercise_id: str, ref_payload, got_payload, *, rtol: float, atol: float,
                secret: str = "") -> tuple[bool, str]:
        """(passed, reason); AnswerError if the reference's own hand-over is unreadable,
        ComparisonLimitError if the comparison overran the time or memory limit."""
        request = json.dumps({"id": exercise_id, "ref": ref_payload, "got": got_payload, "rtol": float(rtol),
                              "atol": float(atol), "secret": secret})
        with self._lock:
            if self._proc is None or self._proc.poll() is not None:
                self._start()
            line = None
            try:
                self._proc.stdin.write(request + "\n")
                self._proc.stdin.flush()
                line = self._read_line(self._proc, self.timeout)
            except (BrokenPipeError, OSError):
                pass
            if line is None:                       # over time, or the worker died (over memory)
                self._finalizer()
                self._proc = None
                raise ComparisonLimitError(f"your answer could not be compared in {self.timeout:g} s "
                                           "(or within its memory limit)")
        answer = json.loads(line)
        if "reference_error" in answer:
            raise AnswerError(answer["reference_error"])
        return bool(answer["ok"]), str(answer["why"])


def _stop(proc) -> None:
    try:
        proc.kill()
    except OSError:
        pass
    try:
        proc.wait(timeout=10)
    except subprocess.TimeoutExpired:
        pass
    for stream in (proc.stdin, proc.stdout):
        try:
            stream.close()
        except OSError:
            pass


if __name__ == "__main__" and sys.argv[1:2] == ["--compare-worker"]:
    _worker(int(sys.argv[2]))
