"""Answers handed over by a kernel, read and compared in the grader's own process.

Nothing from a kernel is trusted: a hand-over is JSON data (numbers, yes/no, a sympy ``srepr`` string),
read by :func:`decode` with limits on size, and a sympy string is rebuilt by :func:`parse_sympy` from a
whitelist of node types (never ``eval`` or ``sympify`` on raw text).  :func:`compare` gives a verdict and
a reason that never contains the expected value.
"""
from __future__ import annotations

import ast
import hashlib
import math

import numpy as np

__all__ = ["AnswerError", "decode", "parse_sympy", "compare"]

_MAX_SREPR = 200_000
_MAX_NODES = 20_000
_MAX_INT = 10**12
_MAX_POW = 64


class AnswerError(ValueError):
    """A hand-over that is not a readable answer."""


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
                or not all(isinstance(s, int) and not isinstance(s, bool) and 0 <= s for s in shape)):
            raise AnswerError("malformed array shape")
        n = math.prod(shape) if shape else 1
        if not isinstance(data, list) or len(data) != n or n > 1_000_000:
            raise AnswerError("array data does not match its shape")
        if not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in data):
            raise AnswerError("array data holds non-numbers")
        return "array", np.array(data, dtype=float).reshape(shape)
    if t == "sympy":
        text = payload.get("srepr")
        if not isinstance(text, str):
            raise AnswerError("malformed symbolic hand-over")
        return "sympy", parse_sympy(text)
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
    except SyntaxError:
        raise AnswerError("symbolic answer: not a sympy srepr") from None
    nodes = sum(1 for _ in ast.walk(tree))
    if nodes > _MAX_NODES:
        raise AnswerError(f"symbolic answer too large ({nodes} nodes)")
    allowed = _whitelist()

    def build(node):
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
            return -build(node.operand)
        if isinstance(node, (ast.List, ast.Tuple)):
            return [build(e) for e in node.elts]
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Name):
            name = node.func.id
            if name not in allowed:
                raise AnswerError(f"symbolic answer: {name!r} is not allowed")
            args = [build(a) for a in node.args]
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
            try:
                return allowed[name](*args, **kwargs)
            except AnswerError:
                raise
            except Exception as exc:  # noqa: BLE001 - a malformed tree is the student's, report it
                raise AnswerError(f"symbolic answer: cannot build {name}: {type(exc).__name__}") from None
        raise AnswerError(f"symbolic answer: {type(node).__name__} nodes are not allowed")

    return build(tree.body)


# ----------------------------------------------------------------------------------------------------
# Comparison
# ----------------------------------------------------------------------------------------------------
def _shape(shape) -> str:
    return f"shape {tuple(shape)}" if len(shape) else "a scalar"


def _points(exercise_id: str, names, k: int, seed_text: str) -> list[dict]:
    h = hashlib.sha256(f"course_lib-compare:{exercise_id}:{seed_text}".encode()).digest()
    rng = np.random.default_rng(int.from_bytes(h[:8], "big"))
    return [{n: float(v) for n, v in zip(sorted(names), rng.uniform(0.2, 1.8, len(names)))} for _ in range(k)]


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
    names = ref_names | got_names
    for point in _points(exercise_id, names, 6, secret):
        try:
            a, b = _evaluate(got, point), _evaluate(ref, point)
        except (TypeError, ValueError, ZeroDivisionError):
            return False, "the answer cannot be evaluated at the test points"
        if not np.all(np.isfinite(a)):
            return False, "the answer is not finite at a test point"
        if not np.all(np.abs(a - b) <= atol + rtol * np.abs(b)):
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
    close = np.isclose(got, ref, rtol=rtol, atol=atol)
    if close.all():
        return True, ""
    first = tuple(int(i) for i in np.argwhere(~close)[0]) if got.ndim else ()
    where = f", the first at index {first}" if got.ndim else ""
    return False, f"wrong value: {int((~close).sum())} of {close.size} entries differ{where} (rtol={rtol:g}, atol={atol:g})"
