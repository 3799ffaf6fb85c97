"""Exercises in the course notebooks: the cell format, the students' self-checks, and the answer hand-over.

An exercise (the full format is in ``docs/exercises.md``) is

* an *exercise cell*, tagged ``exercise``, whose first line is the header
  ``# EXERCISE <id> [<kind>, <points> points]: <one-line task>`` (the bracket is optional and means
  ``[compute, 1 point]``) and whose reference solution sits between ``# BEGIN SOLUTION`` and
  ``# END SOLUTION``; a written answer (kind ``explain``) is a markdown cell tagged ``answer`` whose
  first line is the same header inside an HTML comment;
* a *check cell* after it, tagged ``check``, starting ``# NBVAL_CHECK_OUTPUT`` and ``# CHECK <id>``,
  which calls :func:`check` with the student's answer and a *key*;
* optionally *hidden checks*, cells tagged ``hidden`` starting ``# HIDDEN <id>``, which exist only in
  the instructor's notebook: they call :func:`check` with ``part="hidden"`` on inputs drawn from
  :func:`hidden_rng`, a generator the grader seeds per student.

The self-check never sees the expected value.  The key holds the expected shape, one bit per entry and a
slow salted hash of the expected entries' cells on one grid for every answer (``course_lib.answer_grid``:
a transform in which a cell is about four tolerances wide at any magnitude); :func:`check` finds the
student's cells the same way and compares hashes, and the grader compares by the same rule.  So the check
can say "correct" or "not yet", and what is wrong with the shape, but it cannot print the expected value,
the key tells nothing of its magnitude, and the cell shows no code computing it.  A predict exercise's
check records the prediction and judges nothing.  (What a key reveals, and what brute force on it costs,
is in docs/exercises.md.)

When the grader runs a notebook it sets ``COURSE_LIB_GRADING=1`` in the kernel; :func:`check` then
compares nothing and prints nothing: it hands the answer over as data (a display message of type
:data:`HANDOVER_MIME` holding numbers, a yes/no or a sympy ``srepr`` string), and the grader compares
it, outside the kernel, with the value the reference solution handed over in a trusted run.

Examples
--------
>>> key = make_key("ex00_1", 19.62, rtol=1e-6, atol=1e-9)
>>> check("ex00_1", 19.62 + 1e-8, key=key)
ex00_1: correct
>>> check("ex00_1", -19.62, key=key, hint="which way does gravity turn the arm?")
Traceback (most recent call last):
    ...
AssertionError: Exercise ex00_1: not correct yet (the shape is right, the value is not). Hint: which way does gravity turn the arm?
>>> parse_header("# EXERCISE ex03_2 [implement, 3 points]: write `rnea_3r(q, qd, qdd)`")
Header(id='ex03_2', kind='implement', points=3.0, task='write `rnea_3r(q, qd, qdd)`')
"""

from __future__ import annotations

import base64
import hashlib
import json
import os
import re
import struct
from dataclasses import dataclass

import numpy as np

from .answer_grid import cells as _grid_cells, grid_bits as _grid_bits

__all__ = [
    "EXERCISE_ID_RE",
    "HANDOVER_MIME",
    "KINDS",
    "ExerciseCell",
    "Header",
    "check",
    "check_close",
    "check_true",
    "encode_answer",
    "hidden_rng",
    "make_key",
    "PREDICTION_RECORDED",
    "STORED_PREDICTION",
    "stored_check_output",
    "read_key",
    "parse_exercise",
    "parse_header",
    "resolve_name",
    "qualified_name",
    "guard_lists",
    "NotAllowedError",
    "NOT_ATTEMPTED",
    "RUN_PAST_TAG",
    "strip_solution",
    "strip_answer",
]

#: An exercise id: ``ex`` + the two-digit notebook number + ``_`` + a counter.
EXERCISE_ID_RE = re.compile(r"ex(?P<notebook>\d{2})_(?P<number>\d+)")
#: The kinds of exercise (docs/exercises.md).
KINDS = ("implement", "derive", "compute", "predict", "explain")
#: MIME type of the display message in which a grading kernel hands an answer over.
HANDOVER_MIME = "application/vnd.course-lib.answer+json"
#: Environment variable the grader sets to ``1`` in the kernels it runs.
GRADING_ENV = "COURSE_LIB_GRADING"
#: Set to ``1`` as well in the grader's trusted runs: :func:`check` then also compares with the key.
VERIFY_ENV = "COURSE_LIB_GRADING_VERIFY"

_HEADER_RE = re.compile(
    r"#\s*EXERCISE (?P<id>\S+?)(?: \[(?P<kind>[a-z]+), (?P<points>\d+(?:\.\d+)?) points?\])?: (?P<task>\S.*)"
)
_MD_HEADER_RE = re.compile(r"<!--\s*(?P<header>EXERCISE .*?)\s*-->\s*")
BEGIN_SOLUTION = "# BEGIN SOLUTION"
END_SOLUTION = "# END SOLUTION"
MD_BEGIN_SOLUTION = "<!-- BEGIN SOLUTION -->"
MD_END_SOLUTION = "<!-- END SOLUTION -->"
MD_ANSWER_STUB = "_Write your answer here._"
#: What the stub of an unsolved exercise, and its self-check, say (the grader's reason quotes it).
NOT_ATTEMPTED = "not attempted yet"
#: The cell tag that lets Run All go past a cell that raises: JupyterLab sends such a cell with
#: ``stop_on_error=False`` (the kernel keeps the cells queued after it), nbclient records the error and
#: goes on, and nbval does not fail on the error (it still compares a check cell's stored output, so an
#: unsolved exercise still fails there).  The release puts it on every exercise and check cell.
RUN_PAST_TAG = "raises-exception"

#: What the check of a predict exercise prints: it records the prediction and judges nothing (the grader does).
PREDICTION_RECORDED = "{id}: prediction recorded: {value}; the cells below show what happens"
#: The prediction as a check cell's stored output shows it (nbval_sanitize.cfg reads any recorded value so).
STORED_PREDICTION = "<your prediction>"

_KEY_PREFIX = "ck3:"
_KEY_ITERATIONS = 600_000


# ----------------------------------------------------------------------------------------------------
# Header and cell format
# ----------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Header:
    """An exercise header: id, kind, points and the one-line task."""

    id: str
    kind: str
    points: float
    task: str


def _validate_id(exercise_id: str) -> None:
    if not isinstance(exercise_id, str) or not EXERCISE_ID_RE.fullmatch(exercise_id):
        raise ValueError(
            f"exercise id must look like 'ex00_1' (ex, notebook number, _, counter), got {exercise_id!r}"
        )


def parse_header(line: str) -> Header:
    """Parse ``# EXERCISE <id> [<kind>, <points> points]: <task>`` (or its markdown form).

    The markdown form, for written answers, is the same text inside an HTML comment:
    ``<!-- EXERCISE ex04_5 [explain, 2 points]: <task> -->``.  Raises ValueError naming what is wrong.
    """
    text = line.strip()
    md = _MD_HEADER_RE.fullmatch(text)
    if md:
        text = "# " + md["header"]
    m = _HEADER_RE.fullmatch(text.rstrip())
    if m is None:
        raise ValueError("the first line must be '# EXERCISE <id> [<kind>, <points> points]: <one-line task>'")
    _validate_id(m["id"])
    kind = m["kind"] or "compute"
    if kind not in KINDS:
        raise ValueError(f"exercise {m['id']}: unknown kind {kind!r}; one of {', '.join(KINDS)}")
    points = float(m["points"]) if m["points"] else 1.0
    if points <= 0:
        raise ValueError(f"exercise {m['id']}: points must be positive, got {m['points']}")
    if kind == "predict" and points > 1:
        raise ValueError(f"exercise {m['id']}: a predict exercise is worth at most 1 point, got {points:g}")
    return Header(id=m["id"], kind=kind, points=points, task=m["task"].strip())


@dataclass(frozen=True)
class ExerciseCell:
    """The parsed parts of an exercise cell's source.

    ``begin`` and ``end`` are the 0-based line numbers of the ``# BEGIN SOLUTION`` and
    ``# END SOLUTION`` lines; ``kind`` and ``points`` come from the header's bracket.
    """

    id: str
    task: str
    begin: int
    end: int
    kind: str = "compute"
    points: float = 1.0


def parse_exercise(source: str, *, markdown: bool = False) -> ExerciseCell:
    """Parse an exercise cell's source (a written answer's with ``markdown=True``); ValueError if malformed.

    Examples
    --------
    >>> parse_exercise("# EXERCISE ex01_2: set `T` to the transform\\n# BEGIN SOLUTION\\nT = 1\\n# END SOLUTION")
    ExerciseCell(id='ex01_2', task='set `T` to the transform', begin=1, end=3, kind='compute', points=1.0)
    """
    lines = source.splitlines()
    if not lines:
        raise ValueError("the cell is empty; its first line must be the exercise header")
    header = parse_header(lines[0])
    begin_mark, end_mark = (MD_BEGIN_SOLUTION, MD_END_SOLUTION) if markdown else (BEGIN_SOLUTION, END_SOLUTION)
    if markdown and header.kind != "explain":
        raise ValueError(f"exercise {header.id}: a written-answer cell must be of kind explain, not {header.kind}")
    if not markdown and header.kind == "explain":
        raise ValueError(f"exercise {header.id}: an explain exercise is a markdown cell tagged 'answer'")
    begins = [i for i, line in enumerate(lines) if line.strip() == begin_mark]
    ends = [i for i, line in enumerate(lines) if line.strip() == end_mark]
    if len(begins) != 1 or len(ends) != 1 or not begins[0] < ends[0]:
        raise ValueError(f"need exactly one '{begin_mark}' line followed by one '{end_mark}' line")
    if begins[0] + 1 == ends[0]:
        raise ValueError("the solution block is empty")
    return ExerciseCell(id=header.id, task=header.task, begin=begins[0], end=ends[0],
                        kind=header.kind, points=header.points)


def strip_solution(source: str) -> str:
    """Return the student version of an exercise cell's source.

    The lines between ``# BEGIN SOLUTION`` and ``# END SOLUTION`` are replaced by one
    ``raise NotImplementedError(...)`` line, indented like the ``# BEGIN SOLUTION`` line, whose message
    says the exercise is not attempted yet.  (The release tags the exercise and check cells
    ``raises-exception``, so that Run All goes past the stub: see :data:`RUN_PAST_TAG`.)

    Examples
    --------
    >>> print(strip_solution('''# EXERCISE ex00_1: set `x` to two
    ... # BEGIN SOLUTION
    ... x = 2
    ... # END SOLUTION'''))
    # EXERCISE ex00_1: set `x` to two
    # BEGIN SOLUTION
    raise NotImplementedError("Exercise ex00_1: not attempted yet (write your solution here)")
    # END SOLUTION
    """
    cell = parse_exercise(source)
    lines = source.splitlines()
    indent = lines[cell.begin][: len(lines[cell.begin]) - len(lines[cell.begin].lstrip())]
    stub = f'{indent}raise NotImplementedError("Exercise {cell.id}: {NOT_ATTEMPTED} (write your solution here)")'
    return "\n".join([*lines[: cell.begin + 1], stub, *lines[cell.end :]])


def strip_answer(source: str) -> str:
    """Return the student version of a written-answer (markdown) cell: the model answer becomes a prompt."""
    cell = parse_exercise(source, markdown=True)
    lines = source.splitlines()
    return "\n".join([*lines[: cell.begin + 1], MD_ANSWER_STUB, *lines[cell.end :]])


# ----------------------------------------------------------------------------------------------------
# Answers as data
# ----------------------------------------------------------------------------------------------------
_MAX_ENTRIES = 1_000_000


def _is_sympy(value) -> bool:
    mod = type(value).__module__ or ""
    return mod.startswith("sympy.")


def encode_answer(value) -> dict:
    """An answer as JSON-ready data: ``{"t": "none" | "bool" | "array" | "sympy" | "other", ...}``.

    Numbers and arrays become ``{"t": "array", "shape": [...], "data": [...]}`` (float64; ``nan`` and
    ``inf`` kept), yes/no answers (``bool`` or ``numpy.bool_``) ``{"t": "bool", "v": ...}``, sympy
    expressions and matrices ``{"t": "sympy", "srepr": ...}``; anything else is described, never pickled.

    Examples
    --------
    >>> encode_answer(np.True_)
    {'t': 'bool', 'v': True}
    >>> encode_answer([1, 2.5])
    {'t': 'array', 'shape': [2], 'data': [1.0, 2.5]}
    """
    if value is None:
        return {"t": "none"}
    if isinstance(value, (bool, np.bool_)):
        return {"t": "bool", "v": bool(value)}
    if _is_sympy(value):
        import sympy

        if isinstance(value, sympy.MatrixBase):
            value = sympy.ImmutableMatrix(value)
        if isinstance(value, sympy.Basic):
            if value.is_number and not value.free_symbols:
                try:
                    return encode_answer(float(value))
                except (TypeError, ValueError):
                    pass
            return {"t": "sympy", "srepr": sympy.srepr(value)}
    if callable(value) and not isinstance(value, np.ndarray):
        return {"t": "other", "type": type(value).__name__, "why": "a function, not its result"}
    if isinstance(value, (str, bytes)):
        return {"t": "other", "type": type(value).__name__, "why": "text, not a number"}
    try:
        arr = np.asarray(value)
    except Exception:  # noqa: BLE001 - any failure to read the value is reported as data
        return {"t": "other", "type": type(value).__name__, "why": "cannot be read as an array"}
    if arr.dtype == bool:
        if arr.ndim == 0:
            return {"t": "bool", "v": bool(arr)}
        arr = arr.astype(float)
    if arr.dtype.kind == "c":
        return {"t": "other", "type": type(value).__name__, "why": "complex numbers; the answer is real"}
    if arr.dtype.kind == "O" and any(_is_sympy(v) for v in arr.ravel()[:1000]):
        import sympy

        try:
            return encode_answer(sympy.ImmutableMatrix(arr.tolist()))
        except Exception:  # noqa: BLE001
            return {"t": "other", "type": type(value).__name__, "why": "a list of sympy objects that is not a matrix"}
    if arr.dtype.kind not in "biuf":
        try:
            arr = arr.astype(float)
        except (TypeError, ValueError):
            return {"t": "other", "type": type(value).__name__, "why": "cannot be read as numbers"}
    if arr.size > _MAX_ENTRIES:
        return {"t": "other", "type": type(value).__name__, "why": f"too large ({arr.size} entries)"}
    arr = arr.astype(float)
    return {"t": "array", "shape": list(arr.shape), "data": arr.ravel().tolist()}


def _describe_shape(shape) -> str:
    return f"shape {tuple(shape)}" if len(shape) else "a scalar (shape ())"


# ----------------------------------------------------------------------------------------------------
# Keys: a one-way fingerprint of the expected value
# ----------------------------------------------------------------------------------------------------
def _sympy_points(exercise_id: str, symbols) -> list[dict]:
    """Three deterministic evaluation points for a symbolic answer, per exercise: magnitudes in [0.3, 2.3],
    either sign unless the symbol is declared nonnegative (so |v| and v, or sqrt(1 - cos^2) and sin, differ)."""
    points = []
    for k in range(3):
        point = {}
        for s in sorted(symbols, key=lambda s: s.name):
            h = hashlib.sha256(f"course_lib-point:{exercise_id}:{s.name}:{k}".encode()).digest()
            v = 0.3 + 2.0 * int.from_bytes(h[:6], "big") / 2**48
            if not (s.is_nonnegative or s.is_positive) and h[6] & 1:
                v = -v
            point[s] = v
        points.append(point)
    return points


def _numeric_of(exercise_id: str, value):
    """The numeric array a key fingerprints: numbers as they are, sympy evaluated at three fixed points."""
    if _is_sympy(value):
        import sympy

        try:
            expr = sympy.ImmutableMatrix(value) if isinstance(value, sympy.MatrixBase) else sympy.sympify(value)
            evals = []
            for point in _sympy_points(exercise_id, expr.free_symbols):
                ev = expr.xreplace({s: sympy.Float(v, 30) for s, v in point.items()}).evalf(30)
                evals.append(np.array(ev.tolist() if isinstance(ev, sympy.MatrixBase) else ev, dtype=float))
            return np.array(evals), "sympy"
        except (TypeError, ValueError, AttributeError, OverflowError):
            return None, "sympy"
    enc = encode_answer(value)
    if enc["t"] == "bool":
        return enc["v"], "bool"
    if enc["t"] == "array":
        return np.array(enc["data"], dtype=float).reshape(enc["shape"]), "array"
    return None, enc["t"]


def _digest(exercise_id: str, kind: str, shape, cells) -> str:
    payload = json.dumps([kind, list(shape), cells], separators=(",", ":")).encode()
    return hashlib.pbkdf2_hmac("sha256", payload, f"course_lib-key:{exercise_id}".encode(), _KEY_ITERATIONS)[:16].hex()


def make_key(exercise_id: str, expected, *, rtol: float = 1e-9, atol: float = 1e-12, predict: bool = False) -> str:
    """The key of an expected answer, for :func:`check`; made by the course's key update from a trusted run.

    Every entry x goes through one transform for every answer, y = sign(x) log1p(|x| / c) / h with
    c = atol / rtol and h about 4.2 rtol, and is placed on one of two grids of unit cells in y (offset by
    half a cell): the one on which y lies at least a quarter cell from a boundary.  The key holds the
    shape, that one bit per entry, the tolerances and a slow salted hash of the cells: nothing that depends
    on the magnitude of the answer.  A yes/no answer is a hash of the answer; ``predict=True`` (an exercise
    of kind predict) keeps only the kind and shape of the answer, since that check records the prediction
    without judging it.

    Examples
    --------
    >>> make_key("ex00_1", True).startswith(_KEY_PREFIX)
    True
    """
    _validate_id(exercise_id)
    values, kind = _numeric_of(exercise_id, expected)
    if values is None:
        raise TypeError(f"make_key({exercise_id!r}): the expected value is not a number, array, yes/no or sympy object")
    if predict:
        meta = {"k": "predict", "t": kind}
        if kind != "bool":
            meta["s"] = list(np.shape(values))
    elif kind == "bool":
        meta = {"k": kind, "h": _digest(exercise_id, kind, [], [bool(values)])}
    else:
        if not np.all(np.isfinite(values)):
            raise ValueError(f"make_key({exercise_id!r}): the expected value is not finite")
        bits = _grid_bits(values, rtol, atol)
        meta = {"k": kind, "r": float(rtol), "a": float(atol), "s": list(values.shape), "g": bits,
                "h": _digest(exercise_id, kind, values.shape, _grid_cells(values, rtol, atol, bits))}
    packed = json.dumps(meta, separators=(",", ":")).encode()
    return _KEY_PREFIX + base64.urlsafe_b64encode(packed).decode().rstrip("=")


def read_key(exercise_id: str, key: str) -> dict:
    """The fields of a key (:func:`make_key`); a key of an older format is a ValueError saying to download
    the notebook again, any other malformed key a ValueError saying so."""
    version = re.match(r"ck(\d+):", key) if isinstance(key, str) else None
    if version and not key.startswith(_KEY_PREFIX):
        ours = int(_KEY_PREFIX[2:-1])
        what = (f"of an older format (ck{version[1]}) than this course_lib reads (ck{ours}), so the cell cannot "
                "check your answer. Download the current version of this notebook and copy your answers into it"
                if int(version[1]) < ours else
                f"of a newer format (ck{version[1]}) than this course_lib reads (ck{ours}), so the cell cannot "
                "check your answer. Update course_lib to the version the course gives out")
        raise ValueError(f"Exercise {exercise_id}: this check cell's key is {what} (the grader does not use the "
                         "key: your grade is not affected)")
    if not isinstance(key, str) or not key.startswith(_KEY_PREFIX):
        raise ValueError(f"check({exercise_id!r}): malformed key (a notebook bug: rerun the key update)")
    raw = key[len(_KEY_PREFIX):]
    try:
        meta = json.loads(base64.urlsafe_b64decode(raw + "=" * (-len(raw) % 4)))
    except (ValueError, struct.error) as err:
        raise ValueError(f"check({exercise_id!r}): malformed key: {err}") from None
    if not isinstance(meta, dict) or meta.get("k") not in ("array", "bool", "sympy", "predict"):
        raise ValueError(f"check({exercise_id!r}): malformed key: no known kind")
    return meta


def stored_check_output(exercise_id: str, kind: str) -> str:
    """The line a check cell keeps as its stored output (nbval compares the fresh one with it): ``<id>: correct``,
    or for a predict exercise the recorded-prediction line with :data:`STORED_PREDICTION` for the value."""
    if kind == "predict":
        return PREDICTION_RECORDED.format(id=exercise_id, value=STORED_PREDICTION) + "\n"
    return f"{exercise_id}: correct\n"


def _fail(exercise_id: str, what: str, hint: str) -> None:
    message = f"Exercise {exercise_id}: {what}"
    if hint:
        message += f" Hint: {hint}"
    raise AssertionError(message)


def _shown(values, kind: str) -> str:
    """A recorded prediction as the student gave it (short)."""
    if kind == "bool":
        return str(bool(values))
    if np.ndim(values) == 0:
        v = float(values)
        return str(int(v)) if v.is_integer() and abs(v) < 2**53 else _num(v)
    return np.array2string(np.asarray(values), precision=6, threshold=20)


def _self_check(exercise_id: str, answer, key: str, hint: str) -> str:
    """Compare ``answer`` with ``key``: the line to print, or AssertionError saying what is wrong."""
    meta = read_key(exercise_id, key)
    if answer is None:
        _fail(exercise_id, f"{NOT_ATTEMPTED}: no answer (got None). Did the exercise cell run and assign the "
                           "variable?", hint)
    kind = meta["k"] if meta["k"] != "predict" else meta.get("t")
    values, got_kind = _numeric_of(exercise_id, answer)
    if kind == "bool":
        if got_kind != "bool":
            _fail(exercise_id, f"the answer must be True or False, got {type(answer).__name__}.", hint)
        if meta["k"] == "predict":
            return PREDICTION_RECORDED.format(id=exercise_id, value=_shown(values, kind))
        if _digest(exercise_id, kind, [], [bool(values)]) != meta["h"]:
            _fail(exercise_id, "not correct.", hint)
        return f"{exercise_id}: correct"
    if values is None:
        what = {"sympy": "a sympy expression that does not evaluate to real numbers",
                "none": "None"}.get(got_kind, f"{type(answer).__name__}, which cannot be read as numbers")
        _fail(exercise_id, f"the answer is {what}.", hint)
    if kind == "sympy" and got_kind != "sympy":
        _fail(exercise_id, "the answer must be a sympy expression (or matrix) in the model's symbols, "
                           f"got {type(answer).__name__}.", hint)
    shape = tuple(meta["s"])
    if values.shape != shape:
        if kind == "sympy":
            _fail(exercise_id, f"wrong shape: expected {_describe_shape(shape[1:])}, got "
                               f"{_describe_shape(values.shape[1:])}.", hint)
        _fail(exercise_id, f"wrong shape: expected {_describe_shape(shape)}, got {_describe_shape(values.shape)}.", hint)
    bad = ~np.isfinite(values)
    if bad.any():
        index = tuple(int(i) for i in np.argwhere(bad)[0])
        where = f" at index {index}" if values.ndim else ""
        _fail(exercise_id, f"the answer is not finite (nan or inf){where}.", hint)
    if meta["k"] == "predict":
        return PREDICTION_RECORDED.format(id=exercise_id, value=_shown(values, kind))
    if _digest(exercise_id, kind, shape, _grid_cells(values, meta["r"], meta["a"], meta["g"])) != meta["h"]:
        _fail(exercise_id, "not correct yet (the shape is right, the value is not).", hint)
    return f"{exercise_id}: correct"


# ----------------------------------------------------------------------------------------------------
# The check students run, and the hand-over in a grading kernel
# ----------------------------------------------------------------------------------------------------
_HIDDEN_SEEDS: dict[str, int] = {}


def _grading() -> bool:
    return os.environ.get(GRADING_ENV) == "1"


def _set_hidden_seed(exercise_id: str, seed: int) -> None:
    """Set the seed of :func:`hidden_rng` for one exercise (the grader calls this before a hidden check)."""
    _HIDDEN_SEEDS[exercise_id] = int(seed)


def hidden_rng(exercise_id: str) -> np.random.Generator:
    """The random generator of an exercise's hidden check: seeded by the grader per student (0 otherwise)."""
    _validate_id(exercise_id)
    return np.random.default_rng(_HIDDEN_SEEDS.get(exercise_id, 0))


def check(exercise_id: str, answer, *, key: str | None = None, hint: str = "", rtol: float = 1e-9,
          atol: float = 1e-12, part: str = "visible") -> None:
    """Self-check an answer against its key; print ``<id>: correct`` or raise AssertionError.

    Parameters
    ----------
    exercise_id : str
        The exercise id, e.g. ``"ex00_1"``; it starts every message.
    answer : number, array_like, bool, sympy expression or matrix, or None
        The student's answer (pass ``globals().get("name")`` so that an unassigned name arrives as
        ``None`` and is reported as a missing answer).
    key : str
        The key of the expected answer (:func:`make_key`), written into the check cell by the course's
        key update; required for ``part="visible"``.
    hint : str
        Appended to every failure message: where to look (the equation, the section), never the code.
    rtol, atol : float
        Tolerances: an answer within ``atol + rtol |expected|`` in every entry passes, one more than about
        3.2 times that away fails, and between the two the self-check and the grader, which compare by one
        rule (``course_lib.answer_grid``), give the same verdict.
    part : str
        ``"visible"`` (the check cell) or ``"hidden"`` (an instructor-only hidden check: no key, nothing
        printed outside grading).

    In a grading kernel (``COURSE_LIB_GRADING=1``) nothing is printed: the answer is handed over to the
    grader as data (:func:`encode_answer`).  In the grader's trusted run of the reference
    (``COURSE_LIB_GRADING_VERIFY=1`` as well) the visible answer is also compared with its key, and a
    mismatch raises: the reference, as the grader runs it, no longer gives what its keys were made from.
    """
    _validate_id(exercise_id)
    if part not in ("visible", "hidden"):
        raise ValueError(f"check({exercise_id!r}): part must be 'visible' or 'hidden', got {part!r}")
    if _grading():
        from IPython.display import publish_display_data

        payload = {"id": exercise_id, "part": part, "rtol": float(rtol), "atol": float(atol),
                   "seed": _HIDDEN_SEEDS.get(exercise_id) if part == "hidden" else None, "hint": str(hint)[:500],
                   "answer": encode_answer(answer)}
        publish_display_data({HANDOVER_MIME: payload})
        if os.environ.get(VERIFY_ENV) == "1" and part == "visible" and key is not None:
            _self_check(exercise_id, answer, key, "the reference no longer matches its key")
        return
    if part == "hidden":
        encode_answer(answer)
        return
    if key is None:
        raise ValueError(f"check({exercise_id!r}): no key (a notebook bug: run the course's key update)")
    print(_self_check(exercise_id, answer, key, hint))


# ----------------------------------------------------------------------------------------------------
# Direct comparisons (for library users and tests; the notebooks use check with a key)
# ----------------------------------------------------------------------------------------------------
def _num(x: float) -> str:
    text = f"{float(x):.6g}"
    return text if any(c in text for c in ".ein") else text + ".0"


def _describe(value: np.ndarray) -> str:
    return f"shape {value.shape}" if value.ndim else "a scalar (shape ())"


def check_close(exercise_id: str, answer, expected, *, rtol: float = 1e-6, atol: float = 1e-9, hint: str = "",
                reveal: bool = False) -> None:
    """Compare a numeric answer with a known value; print ``<id>: correct`` or raise AssertionError.

    ``|answer - expected| <= atol + rtol * |expected|`` element-wise.  With ``reveal=False`` (the
    default) a failure gives the number and place of the wrong entries but neither the expected value
    nor the size of the error; ``reveal=True`` adds both (for worked examples, not for exercises).

    Examples
    --------
    >>> check_close("ex00_2", [[1.0, 0.0], [0.0, 1.0]], np.eye(2))
    ex00_2: correct
    >>> check_close("ex00_2", None, np.eye(2))
    Traceback (most recent call last):
        ...
    AssertionError: Exercise ex00_2: no answer (got None). Did the exercise cell run and assign the variable? Expected shape (2, 2).
    >>> check_close("ex00_2", np.ones(3), np.eye(2))
    Traceback (most recent call last):
        ...
    AssertionError: Exercise ex00_2: wrong shape: expected shape (2, 2), got shape (3,).
    >>> check_close("ex00_1", [1.0, 2.0], [1.0, 2.5], hint="look at joint 2")
    Traceback (most recent call last):
        ...
    AssertionError: Exercise ex00_1: wrong value. 1 of 2 entries differ, the first at index (1,) (rtol=1e-06, atol=1e-09). Hint: look at joint 2
    """
    _validate_id(exercise_id)
    try:
        ref = np.asarray(expected, dtype=float)
    except (TypeError, ValueError) as err:
        raise TypeError(f"check_close({exercise_id!r}): expected value is not numeric: {err}") from None
    if answer is None:
        _fail(exercise_id, "no answer (got None). Did the exercise cell run and assign the variable? "
                           f"Expected {_describe(ref)}.", hint)
    if isinstance(answer, (bool, np.bool_, str, bytes)):
        _fail(exercise_id, f"the answer must be numeric, got {type(answer).__name__} {answer!r}.", hint)
    try:
        got = np.asarray(answer, dtype=float)
    except (TypeError, ValueError):
        _fail(exercise_id, f"the answer of type {type(answer).__name__} cannot be read as numbers "
                           f"(a symbolic expression? a complex number?). Expected {_describe(ref)}.", hint)
    if got.shape != ref.shape:
        _fail(exercise_id, f"wrong shape: expected {_describe(ref)}, got {_describe(got)}.", hint)
    bad = ~np.isfinite(got)
    if bad.any():
        index = tuple(int(i) for i in np.argwhere(bad)[0])
        _fail(exercise_id, f"the answer is not finite (nan or inf) at index {index}.", hint)
    close = np.isclose(got, ref, rtol=rtol, atol=atol)
    if not close.all():
        first = tuple(int(i) for i in np.argwhere(~close)[0]) if ref.ndim else ()
        where = f", the first at index {first}" if ref.ndim else ""
        detail = ""
        if reveal:
            error = np.abs(got - ref)
            worst = np.unravel_index(int(np.argmax(error)), error.shape) if error.ndim else ()
            worst = tuple(int(i) for i in worst)
            detail = (f"; the largest error is {error[worst]:.3g}"
                      f"{f' at index {worst}' if ref.ndim else ''}: your answer {_num(got[worst])}, "
                      f"expected {_num(ref[worst])}")
        _fail(exercise_id, f"wrong value. {int((~close).sum())} of {close.size} entries differ{where}{detail} "
                           f"(rtol={rtol:g}, atol={atol:g}).", hint)
    print(f"{exercise_id}: correct")


def check_true(exercise_id: str, condition, *, hint: str = "") -> None:
    """Check a yes/no condition about an answer; print ``<id>: correct``.

    ``numpy.bool_`` counts as a yes/no value like ``bool``.

    Examples
    --------
    >>> check_true("ex00_3", 2 > 1)
    ex00_3: correct
    >>> check_true("ex00_3", np.array([True, False]), hint="M must be symmetric")
    Traceback (most recent call last):
        ...
    AssertionError: Exercise ex00_3: the condition does not hold (1 of 2 entries are False). Hint: M must be symmetric
    """
    _validate_id(exercise_id)
    if condition is None:
        _fail(exercise_id, "no answer (got None). Did the exercise cell run and assign the variable?", hint)
    values = np.asarray(condition)
    if values.dtype != bool:
        _fail(exercise_id, f"the condition must be True or False, got {type(condition).__name__}.", hint)
    if values.size == 0:
        _fail(exercise_id, "the condition is an empty array.", hint)
    if not values.all():
        detail = "" if values.ndim == 0 else f" ({int((~values).sum())} of {values.size} entries are False)"
        _fail(exercise_id, f"the condition does not hold{detail}.", hint)
    print(f"{exercise_id}: correct")


# ----------------------------------------------------------------------------------------------------
# The guard (course_lib.guard) and its seal
# ----------------------------------------------------------------------------------------------------
from .guard import NotAllowedError, guard_lists, install_hooks, qualified_name, resolve_name  # noqa: E402

#: The names the grader's guard rests on, which :func:`_seal` makes impossible to replace or delete as module
#: attributes, here and in course_lib.guard.
_SEALED = frozenset({"__class__", "__dict__", "_forbid", "_allow", "_active", "_from_student", "_FAILURES",
                     "NotAllowedError", "resolve_name", "qualified_name", "_in_course_lib", "guard_lists",
                     "_make_guard", "_set_hidden_seed", "_HIDDEN_SEEDS", "hidden_rng", "check", "check_close",
                     "check_true", "_seal", "_SEALED", "_SealedModule", "OPEN_MODULES", "DATA_CLASSES",
                     "_home", "_guardable", "_course_modules", "_guard_cell", "_guard_off"})


class _SealedModule(type(os)):
    """This module's type once sealed (and course_lib.guard's): the guard's names cannot be assigned or deleted."""

    def __setattr__(self, name, value):
        if name in _SEALED:
            raise AttributeError(f"{self.__name__}.{name} cannot be replaced while grading")
        super().__setattr__(name, value)

    def __delattr__(self, name):
        if name in _SEALED:
            raise AttributeError(f"{self.__name__}.{name} cannot be deleted while grading")
        super().__delattr__(name)


def _seal() -> None:
    """Seal this module and course_lib.guard (the grader calls it in a fresh kernel before any of the
    notebook's code runs): ``course_lib.guard._forbid = lambda *a: None`` then raises AttributeError instead
    of switching the grader's guard off.  What this does not stop is in docs/grading.md."""
    import sys

    from . import guard

    sys.modules[__name__].__class__ = _SealedModule
    guard.__class__ = _SealedModule


install_hooks()
