"""Reading reference and submitted notebooks, rebuilding a submission from the reference, the student release.

A reference (instructor) notebook's cells play one of these roles, by tag:

=============  ======  ============================================================================
role           tag     what the grader does with it
=============  ======  ============================================================================
exercise       exercise  code cell ``# EXERCISE <id> [...]``: replaced by the student's cell of that id
answer         answer  markdown cell ``<!-- EXERCISE <id> [explain, ...] -->``: the student's text, graded by hand
check          check   ``# CHECK <id>``: the reference's copy runs; its answer is handed over
hidden         hidden  ``# HIDDEN <id>``: instructor only; runs on inputs seeded per student
instructor     instructor  instructor only (a cross-check against the library): never run on a submission
rubric         rubric  markdown, instructor only: the marking notes of the answer above it
wrong          wrong   ``# WRONG <id>: <mistake>``, instructor only: a typical wrong answer (tests grade it)
given          (none)  everything else: the reference's copy runs, whatever the student's file holds
=============  ======  ============================================================================

A given code cell may also carry the tag ``demo`` (:data:`DEMO_TAG`): a plot, a viewer or a thesis
figure that no grade depends on.  The grader skips demo cells unless a cell it runs reads a name whose
latest binding is in one (:mod:`.dataflow`); then it runs them all (:func:`rebuild`).  A reference whose
own solutions or stubs read from a demo cell is refused, and every trusted run checks that each check of
the reference still answers as its key says (:func:`course_lib.exercises.check` with
``COURSE_LIB_GRADING_VERIFY=1``), so a tag on a cell a check depends on through a side effect is found
before anyone is graded.

Only the exercise and answer cells of a submission are used (nbgrader's rule).
"""
from __future__ import annotations

import copy
import functools
import json
import re
from dataclasses import dataclass, field
from pathlib import Path

from ..exercises import (RUN_PAST_TAG, guard_lists, parse_exercise, stored_check_output, strip_answer,
                         strip_solution)

__all__ = ["Exercise", "RefCell", "Reference", "Submission", "NotebookError", "read_reference",
           "read_submission", "rebuild", "release_notebook", "release_code_cell", "static_scan", "ROLE_TAGS",
           "DEMO_TAG"]

ROLE_TAGS = ("exercise", "answer", "check", "hidden", "instructor", "rubric", "wrong")
#: The tag of a given code cell that no grade depends on: the grader skips it (see the module's text).
DEMO_TAG = "demo"
_CHECK_RE = re.compile(r"^# CHECK (\S+)\s*$", re.M)
_HIDDEN_RE = re.compile(r"^# HIDDEN (\S+)\s*$", re.M)
_WRONG_RE = re.compile(r"^# WRONG (ex\d{2}_\d+): (.+)$", re.M)
_CODE_HEADER_RE = re.compile(r"^\s*#\s*EXERCISE\s+(ex\d{2}_\d+)\b")
_MD_HEADER_RE = re.compile(r"^\s*<!--\s*EXERCISE\s+(ex\d{2}_\d+)\b")


class NotebookError(ValueError):
    """A notebook that cannot be used: not JSON, not valid nbformat, or (a reference) breaking the format."""


def _source(cell) -> str:
    src = cell.get("source", "")
    return "".join(src) if isinstance(src, list) else str(src)


def _tags(cell) -> list:
    tags = cell.get("metadata", {}).get("tags", [])
    return list(tags) if isinstance(tags, list) else []


@dataclass
class Exercise:
    """One exercise of a reference notebook."""

    id: str
    kind: str
    points: float
    task: str
    notebook: str
    stub: str                      # the student version of its cell (what a missing answer becomes)
    checks: int = 0                # number of check cells
    hidden: int = 0                # number of hidden-check cells
    rubric: str = ""
    allowed: tuple = ()            # course_lib names its ALLOWED line names (relative dotted names)
    denied: tuple = ()             # other packages' names its NOT ALLOWED line refuses (absolute)
    wrong: list = field(default_factory=list)   # (mistake, source) of typical wrong answers

    @property
    def manual(self) -> bool:
        return self.kind == "explain"


@dataclass
class RefCell:
    role: str
    cell_type: str
    source: str
    exercise: str | None = None
    demo: bool = False              # a given code cell tagged DEMO_TAG


@dataclass
class Reference:
    """A parsed reference notebook."""

    name: str
    path: Path
    nb: dict
    cells: list[RefCell]
    exercises: dict[str, Exercise]

    @property
    def max_points(self) -> float:
        return sum(e.points for e in self.exercises.values())


_MAX_NOTEBOOK_BYTES = 100 * 2**20


def _load_json(path: Path) -> dict:
    try:
        if path.stat().st_size > _MAX_NOTEBOOK_BYTES:
            raise NotebookError(f"not a valid notebook: larger than {_MAX_NOTEBOOK_BYTES // 2**20} MB")
        raw = path.read_bytes()
        text = raw.decode("utf-8-sig")
        nb = json.loads(text)
    except NotebookError:
        raise
    except Exception as exc:  # noqa: BLE001 - whatever a file holds, it is one FAIL line, never a crash
        raise NotebookError(f"not a valid notebook: {type(exc).__name__}: {str(exc)[:120]}") from None
    return nb


def _validate(nb, what: str) -> None:
    import nbformat

    if not isinstance(nb, dict):
        raise NotebookError(f"not a valid notebook: the top level is {type(nb).__name__}, not an object")
    if nb.get("nbformat") != 4:
        raise NotebookError(f"not a valid notebook: nbformat {nb.get('nbformat')!r}, expected 4")
    import warnings

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            nbformat.validate(copy.deepcopy(nb), version=4)
    except nbformat.ValidationError as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise NotebookError(f"not a valid notebook ({what}): {first[:160]}") from None
    except Exception as exc:  # noqa: BLE001 - e.g. RecursionError on absurdly nested metadata
        raise NotebookError(f"not a valid notebook ({what}): {type(exc).__name__}") from None


def read_reference(path) -> Reference:
    """Parse an instructor notebook; NotebookError naming the notebook and cell if it breaks the format."""
    path = Path(path)
    nb = _load_json(path)
    _validate(nb, "reference")
    cells: list[RefCell] = []
    exercises: dict[str, Exercise] = {}
    for k, cell in enumerate(nb["cells"]):
        tags = [t for t in _tags(cell) if t in ROLE_TAGS]
        if len(tags) > 1:
            raise NotebookError(f"{path.name} cell {k}: more than one role tag {tags}")
        role = tags[0] if tags else "given"
        src = _source(cell)
        ctype = cell.get("cell_type")
        ex_id = None
        where = f"{path.name} cell {k}"
        try:
            if role == "exercise":
                if ctype != "code":
                    raise ValueError("an exercise cell is a code cell")
                parsed = parse_exercise(src)
                ex_id = parsed.id
                stub = strip_solution(src)
            elif role == "answer":
                if ctype != "markdown":
                    raise ValueError("a written-answer cell is a markdown cell")
                parsed = parse_exercise(src, markdown=True)
                ex_id = parsed.id
                stub = strip_answer(src)
            elif role in ("check", "hidden"):
                m = (_CHECK_RE if role == "check" else _HIDDEN_RE).search(src)
                if not m:
                    raise ValueError(f"a {role} cell needs a '# {role.upper()} <id>' line")
                ex_id = m.group(1)
                if ex_id not in exercises:
                    raise ValueError(f"{role} cell for {ex_id} before its exercise cell")
                if role == "check":
                    exercises[ex_id].checks += 1
                else:
                    exercises[ex_id].hidden += 1
            elif role == "wrong":
                m = _WRONG_RE.search(src)
                if not m or m.group(1) not in exercises:
                    raise ValueError("a wrong-answer cell starts '# WRONG <id>: <the mistake>' after its exercise")
                ex_id = m.group(1)
                body = src[m.end():].lstrip("\n")
                exercises[ex_id].wrong.append((m.group(2).strip(), body))
            elif role == "rubric":
                answers = [c for c in cells if c.role == "answer"]
                if not answers:
                    raise ValueError("a rubric cell must follow a written-answer cell")
                ex_id = answers[-1].exercise
                exercises[ex_id].rubric = (exercises[ex_id].rubric + "\n\n" + src).strip()
        except ValueError as exc:
            raise NotebookError(f"{where}: {exc}") from None
        if role in ("exercise", "answer"):
            if ex_id in exercises:
                raise NotebookError(f"{where}: duplicate exercise id {ex_id}")
            try:
                lists = guard_lists(src) if role == "exercise" else None
                if lists is not None:
                    from ..exercises import resolve_name

                    for name in lists.allowed + lists.denied:
                        resolve_name(name)
            except (ValueError, AttributeError) as exc:
                raise NotebookError(f"{where}: {exc}") from None
            exercises[ex_id] = Exercise(id=ex_id, kind=parsed.kind, points=parsed.points, task=parsed.task,
                                        notebook=path.name, stub=stub, allowed=lists.allowed if lists else (),
                                        denied=lists.denied if lists else ())
        demo = DEMO_TAG in _tags(cell)
        if demo and (role != "given" or ctype != "code"):
            raise NotebookError(f"{where}: the tag {DEMO_TAG!r} is for given code cells, not a {role} {ctype} cell")
        cells.append(RefCell(role=role, cell_type=ctype, source=src, exercise=ex_id, demo=demo))
    for ex in exercises.values():
        if not ex.manual and ex.checks == 0:
            raise NotebookError(f"{path.name}: exercise {ex.id} has no check cell")
    ref = Reference(name=path.name, path=path, nb=nb, cells=cells, exercises=exercises)
    _check_demos(ref)
    return ref


def _check_demos(ref: Reference) -> None:
    """NotebookError if a demo cell cannot be followed, or the reference's solutions or stubs read from one."""
    from .dataflow import cell_names

    for k, c in enumerate(ref.cells):
        if c.demo and cell_names(c.source) is None:
            raise NotebookError(f"{ref.name} cell {k}: a {DEMO_TAG!r} cell must be plain Python whose "
                                "names can be followed (no magic, star import, eval/exec or globals())")
    solutions = {c.exercise: c.source for c in ref.cells if c.role == "exercise"}
    for answers, what in ((solutions, "the reference solution"), ({}, "the stub")):
        cells = rebuild(ref, answers, keep_demos=True)
        reader = _demo_reader(cells)
        if reader is not None:
            k, name, j = reader
            role = cells[k].role + " cell" + (f" of {cells[k].exercise}" if cells[k].exercise else "")
            if name is None:
                raise NotebookError(f"{ref.name} cell {cells[k].index} ({role}, with {what}) cannot be followed "
                                    f"statically (magic, star import, eval/exec or globals()) and comes after cell "
                                    f"{cells[j].index}, tagged {DEMO_TAG!r}: it may read anything, so that demo "
                                    "would always run; make the cell plain Python or remove the tag")
            raise NotebookError(f"{ref.name} cell {cells[k].index} ({role}, with {what}) reads {name!r} "
                                f"from cell {cells[j].index}, tagged {DEMO_TAG!r}: a cell that a grade depends on "
                                "cannot be a demo")


@dataclass
class Submission:
    """What a submitted notebook contributes: its exercise cells by id, and what was left out."""

    name: str
    answers: dict[str, list[str]] = field(default_factory=dict)   # id -> sources of cells with that header
    unused: list[int] = field(default_factory=list)               # indexes of cells neither given nor answers
    unknown_ids: list[str] = field(default_factory=list)          # exercise headers the reference lacks


def _header_id(source: str, cell_type) -> str | None:
    """The exercise id of a submitted cell's header, or None.

    A code cell's ``# EXERCISE <id>`` may be on any line of its leading comment block (a student's
    note above it); a markdown cell's ``<!-- EXERCISE <id> -->`` is its first non-blank line.
    """
    lines = source.splitlines()
    if cell_type == "markdown":
        m = _MD_HEADER_RE.match(next((ln for ln in lines if ln.strip()), ""))
        return m.group(1) if m else None
    if cell_type != "code":
        return None
    for ln in lines:
        ln = ln.strip()
        if not ln:
            continue
        if not ln.startswith("#"):
            return None
        m = _CODE_HEADER_RE.match(ln)
        if m:
            return m.group(1)
    return None


def read_submission(path, reference: Reference) -> Submission:
    """Read a student's notebook; NotebookError (with the reason) if it is not valid nbformat."""
    path = Path(path)
    nb = _load_json(path)
    _validate(nb, "submission")
    sub = Submission(name=path.name)
    known = {c.source for c in reference.cells}
    given = {c.source for c in reference.cells if c.role not in ("exercise", "answer")}
    for k, cell in enumerate(nb["cells"]):
        src = _source(cell).removeprefix("\ufeff")    # a cell pasted from a file saved with a byte order mark
        ctype = cell.get("cell_type")
        ex_id = _header_id(src, ctype) if src not in given else None   # a reference's own cell is no answer
        if ex_id:
            ref = reference.exercises.get(ex_id)
            if ref is None:
                sub.unknown_ids.append(ex_id)
                sub.unused.append(k)
                continue
            if (ctype == "markdown") != ref.manual:
                sub.unused.append(k)
                continue
            sub.answers.setdefault(ex_id, []).append(src)
        elif src not in known and src.strip():
            sub.unused.append(k)
    return sub


@dataclass
class RunCell:
    """One code cell of a rebuilt notebook, as the grader executes it."""

    role: str
    source: str
    exercise: str | None
    demo: bool = False
    index: int | None = None        # the cell's index in the reference notebook


def release_code_cell(reference: Reference, index: int) -> int:
    """The position (from 1) of the reference's cell ``index`` among the code cells of the student's release
    (its given, exercise and check cells, demo cells included): how a message names a given cell."""
    return sum(1 for c in reference.cells[:index + 1]
               if c.cell_type == "code" and c.role in ("given", "exercise", "check"))


def _demo_reader(cells: list) -> tuple | None:
    """The first (reader k, name, demo cell j) where a cell that runs reads a name last bound in a demo
    cell; (k, None, j) when a cell that runs cannot be followed and a demo cell precedes it; else None."""
    from .dataflow import cell_names, reads_from

    names = [cell_names(c.source) for c in cells]
    for k, (cell, entry) in enumerate(zip(cells, names)):
        if entry is None and not cell.demo:
            before = [j for j in range(k) if cells[j].demo]
            if before:
                return k, None, before[-1]
    for k, got in enumerate(reads_from(names)):
        if cells[k].demo:
            continue
        for name, j in sorted(got.items()):
            if cells[j].demo:
                return k, name, j
    return None


def rebuild(reference: Reference, answers: dict[str, str], stubbed=(), *, keep_demos: bool = False) -> list[RunCell]:
    """The code cells to run: the reference's given, check and hidden cells, the answers in their places.

    ``answers`` maps exercise id -> the source to use for its cell (the student's, or the reference
    solution for a trusted run); an exercise in ``stubbed`` or missing from ``answers`` gets its stub.
    Instructor-only and markdown cells are left out, and so are the given cells after the last exercise,
    check or hidden cell: a cell can only use what ran before it, so those cannot change a verdict (in
    the course they are the thesis reproductions that close notebooks 07 and 08).  The given cells tagged
    ``demo`` are left out too, unless ``keep_demos`` or a cell that runs reads a name whose latest binding
    is in one (an answer that uses a demo's variable): then every demo cell runs, as in the notebook.
    """
    out = []
    for k, cell in enumerate(reference.cells):
        if cell.cell_type != "code" or cell.role in ("instructor", "rubric", "answer", "wrong"):
            continue
        if cell.role == "exercise":
            ex = reference.exercises[cell.exercise]
            src = ex.stub if cell.exercise in stubbed else answers.get(cell.exercise, ex.stub)
            out.append(RunCell("exercise", src, cell.exercise, index=k))
        else:
            out.append(RunCell(cell.role, cell.source, cell.exercise, cell.demo, index=k))
    while out and out[-1].role == "given":
        out.pop()
    if keep_demos or not any(c.demo for c in out) or _demo_reader(out) is not None:
        return out
    return [c for c in out if not c.demo]


#: Bare names that reach around the run-time guard (code built from text, the module table).
_ESCAPE_NAMES = {"reload", "exec", "eval", "compile", "__import__", "vars", "__builtins__", "breakpoint"}
#: Attributes (and strings naming them) that reach inside a function or module past the guard's stand-ins.
_ESCAPE_ATTRS = {"__wrapped__", "__closure__", "__kwdefaults__", "__defaults__", "__globals__", "__code__",
                 "__dict__", "__all__", "__builtins__", "__func__", "__self__", "f_globals", "f_back", "f_locals",
                 "tb_frame", "gi_frame", "cr_frame", "__loader__", "__spec__", "__subclasses__", "__mro__",
                 "__bases__", "__base__", "py_func", "__getattribute__", "__setattr__", "__delattr__", "__class__",
                 "__setstate__", "__getstate__", "__reduce__", "__reduce_ex__", "__new__", "__import__", "exec",
                 "eval", "reload"}
#: Modules that reach the interpreter's own tables (every object, every frame, raw memory, a module run afresh).
_ESCAPE_MODULES = {"importlib", "gc", "inspect", "ctypes", "runpy", "marshal", "code", "codeop", "imp", "zipimport"}
#: Names that start with an underscore and are public all the same (``os._exit``, namedtuple's methods).
_PUBLIC_UNDERSCORE = {"_exit", "_replace", "_asdict", "_fields", "_make", "_field_defaults"}


def _private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__")) \
        and name not in _PUBLIC_UNDERSCORE


@functools.lru_cache(maxsize=None)
def common_attributes() -> frozenset:
    """Names that the objects an honest cell uses all the time also have (builtins, containers, strings,
    numpy, math, scipy's optimize, linalg, integrate and interpolate, matplotlib's pyplot, axes and figures,
    sympy and its matrices): ``show``, ``solve``, ``least_squares``, ``jacobian``, ... A course_lib function
    of that name is left to the run-time guard, which knows the object called; the static scan would flag
    ``plt.show()`` or ``scipy.optimize.least_squares`` as well."""
    import builtins
    import math

    import numpy as np
    import scipy.integrate
    import scipy.interpolate
    import scipy.linalg
    import scipy.optimize
    import sympy as sp
    from matplotlib import axes, figure, pyplot

    return frozenset(name for obj in (builtins, dict, list, set, frozenset, str, bytes, tuple, int, float, complex,
                                      object, type(_private), np, np.ndarray, np.linalg, np.random.Generator, math,
                                      scipy.optimize, scipy.linalg, scipy.integrate, scipy.interpolate,
                                      pyplot, axes.Axes, figure.Figure, sp, sp.Matrix, sp.Expr, sp.Symbol)
                     for name in dir(obj))


@functools.lru_cache(maxsize=None)
def library_names() -> tuple[frozenset, frozenset]:
    """The public module-level function and class names of every course_lib module, read from the package's
    source (so a module whose optional dependency is missing counts too), but for the robot's data classes
    (``Robot``, ``Link``) and ``course_lib.exercises``: what the static scan refuses as an attribute or an
    import unless the exercise allows it.  Methods are left to the run-time guard (``x.update`` is too common
    a word to refuse)."""
    import ast

    from ..guard import DATA_CLASSES, OPEN_MODULES

    root = Path(__file__).resolve().parents[1]
    open_files = {root.joinpath(*m.split(".")[1:]).with_suffix(".py") for m in OPEN_MODULES}
    functions, classes = set(), set()
    for path in root.rglob("*.py"):
        if path in open_files:
            continue
        try:
            tree = _parse(path.read_text(encoding="utf-8"))
        except (OSError, SyntaxError, ValueError):
            continue
        for node in tree.body:
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)) and not node.name.startswith("_"):
                (classes if isinstance(node, ast.ClassDef) else functions).add(node.name)
    return frozenset(functions), frozenset(classes - {c.rsplit(".", 1)[-1] for c in DATA_CLASSES})


def _own_names(tree) -> tuple[set, set]:
    """Names a cell binds itself, as bare names (assigned: ``transforms = []``; defined: functions, classes,
    their arguments; caught; declared global) and as attributes (``self.output = x``, a method defined in a
    class of the cell): a use of one of these is the student's own."""
    import ast

    names, attrs = set(), set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Name) and isinstance(node.ctx, (ast.Store, ast.Del)):
            names.add(node.id)
        elif isinstance(node, ast.Attribute) and isinstance(node.ctx, ast.Store):
            attrs.add(node.attr)
        elif isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            names.add(node.name)
            if isinstance(node, ast.ClassDef):
                attrs.update(b.name for b in node.body if isinstance(b, (ast.FunctionDef, ast.AsyncFunctionDef)))
        elif isinstance(node, ast.arg):
            names.add(node.arg)
        elif isinstance(node, ast.ExceptHandler) and node.name:
            names.add(node.name)
        elif isinstance(node, (ast.Global, ast.Nonlocal)):
            names.update(node.names)
    return names, attrs


@functools.lru_cache(maxsize=None)
def _library_modules() -> frozenset:
    """``course_lib`` and the last name of each of its modules and packages (``dynamics``, ``viz``, ...): the
    names under which a notebook reads course_lib's functions as attributes."""
    root = Path(__file__).resolve().parents[1]
    names = {"course_lib"}
    for path in root.rglob("*.py"):
        rel = path.relative_to(root).with_suffix("")
        names.update(p for p in rel.parts if p.isidentifier() and not p.startswith("_"))
    return frozenset(names)


def _course_lib_aliases(tree) -> set:
    """Names the cell binds to course_lib or its modules (``import course_lib.dynamics as d``, ``from
    course_lib import dynamics as d``)."""
    import ast

    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(a.asname for a in node.names if a.asname and a.name.split(".")[0] == "course_lib")
        elif isinstance(node, ast.ImportFrom) and (node.module or "").split(".")[0] == "course_lib":
            out.update(a.asname or a.name for a in node.names)
    return out


def _generated_modules() -> frozenset:
    """Module names of the generated dynamics shipped as package data (``data/derived/*.py``): importing one
    by name (after putting its folder on ``sys.path``) gives the same functions as ``codegen.module_for``."""
    from ..resources import data_path

    return frozenset(p.stem for p in data_path("derived").glob("*.py"))


def static_scan(source: str, allowed=(), denied=()) -> str:
    """What an exercise cell uses that its guard refuses: '' when clean, else the reason.

    The run-time guard (:mod:`course_lib.guard`) refuses every course_lib call the ALLOWED line does not
    name; this scan, run on the cell's text before it runs, refuses what the run-time guard cannot see:

    * a course_lib function or class the line does not allow, imported from course_lib or read as an
      attribute of course_lib, of one of its modules or of a name the cell imported from it
      (``dynamics.gravity_vector``, ``course_lib.model.compile``), and a class called by its bare name
      (``Plant(robot)``); a name that the objects of an honest cell also have
      (:func:`common_attributes`: ``plt.show``, ``scipy.optimize.least_squares``) only when imported from
      course_lib (``getattr(dynamics, "gravity_vector")`` meets the run-time guard);
    * an attribute, import or string of a NOT ALLOWED name of another package;
    * a private name (``urdf._common_normal``) that the cell does not define itself;
    * the ways around the run-time guard: code built from text (``exec``, ``eval``, ``compile``), the
      interpreter's tables (``vars``, ``gc``, ``inspect``, ``importlib``, ...), a function's or
      module's insides (``__wrapped__``, ``__closure__``, ``__globals__``, ``__dict__``, ...), and a
      generated module of ``data/derived`` imported by its name.
    """
    kept = ["" if ln.lstrip().startswith(("%", "!")) else ln for ln in source.splitlines()]
    try:
        tree = _parse("\n".join(kept))
    except SyntaxError:
        return ""                      # the run reports the syntax error itself
    except Exception as exc:  # noqa: BLE001 - RecursionError, MemoryError, ...: that exercise fails, nothing else
        return _unscannable(exc)
    try:
        return _scan(tree, tuple(allowed), tuple(denied))
    except Exception as exc:  # noqa: BLE001 - as above, for a tree too deep to walk
        return _unscannable(exc)


def _parse(text: str):
    """``ast.parse``, once more after a SystemError: Python 3.11.7 raised "AST constructor recursion depth
    mismatch (before=36, after=20)" on one small cell of the reference in a run of tests/test_grading_course.py
    whose earlier students' cells had hit the parser's recursion limit; the same text parses the next time."""
    import ast

    try:
        return ast.parse(text)
    except SystemError:
        return ast.parse(text)


def _unscannable(exc: BaseException) -> str:
    why = f"{type(exc).__name__}: {str(exc)[:120]}" if str(exc) else type(exc).__name__
    return f"your cell could not be scanned for what it uses ({why}): simplify it"


def _scan(tree, allowed: tuple, denied: tuple) -> str:
    """:func:`static_scan` on the parsed cell."""
    import ast

    from ..exercises import __all__ as open_names

    allowed_last = {n.rsplit(".", 1)[-1] for n in allowed} | {n.split(".")[-2] for n in allowed if n.count(".") >= 2}
    functions, classes = library_names()
    refused = (functions | classes) - allowed_last - set(open_names)
    common = common_attributes()
    denied_last = {n.rsplit(".", 1)[-1]: n for n in denied}
    own, own_attrs = _own_names(tree)
    generated = _generated_modules()
    found, escapes = [], []
    modules = _library_modules() | _course_lib_aliases(tree)

    def on_course_lib(node) -> bool:
        """Is an attribute read on course_lib, one of its modules, or a name the cell imported from it?"""
        base = node.value
        while isinstance(base, ast.Attribute):
            base = base.value
        return isinstance(base, ast.Name) and base.id in modules

    def word(name: str, *, from_course_lib: bool) -> None:
        """A name used as an attribute, a string or an import (from course_lib when ``from_course_lib``)."""
        if name in denied_last:
            found.append(denied_last[name])
        elif name in refused and (from_course_lib or name not in common):
            found.append(f"course_lib's {name}")

    for node in ast.walk(tree):
        if isinstance(node, ast.Name):
            if node.id in _ESCAPE_NAMES and node.id not in own:
                escapes.append(node.id)
        elif isinstance(node, ast.Call) and isinstance(node.func, ast.Name):
            if node.func.id in classes and node.func.id not in own:      # Plant(robot), a given cell's import
                word(node.func.id, from_course_lib=False)
        if isinstance(node, ast.Attribute):
            if node.attr in denied_last or (node.attr not in own_attrs and on_course_lib(node)):
                word(node.attr, from_course_lib=False)
            if node.attr in _ESCAPE_ATTRS:
                escapes.append(node.attr)
            if _private(node.attr) and node.attr not in own_attrs:
                escapes.append(f"the private name {node.attr}")
        elif isinstance(node, (ast.Import, ast.ImportFrom)):
            module = (node.module or "") if isinstance(node, ast.ImportFrom) else ""
            for a in node.names:
                full = f"{module}.{a.name}" if module else a.name
                parts = full.split(".")
                if parts[0] in generated:
                    escapes.append(f"the generated module {parts[0]}")
                if parts[0] in _ESCAPE_MODULES:
                    escapes.append(f"the module {parts[0]}")
                for part in parts[1:]:
                    word(part, from_course_lib=parts[0] == "course_lib")
                if isinstance(node, ast.ImportFrom) and node.level:
                    escapes.append("a relative import")
            escapes += [f"the private name {part}" for a in node.names for part in a.name.split(".") if _private(part)]
            escapes += [f"the private name {part}" for part in module.split(".") if _private(part)]
        elif isinstance(node, ast.Constant) and isinstance(node.value, str):
            text = node.value.strip()
            if text.isidentifier():
                if text in denied_last:            # getattr(Rotation, "as_euler"); a course_lib name by getattr
                    found.append(denied_last[text])    # meets the run-time guard's stand-in
                if text in _ESCAPE_ATTRS or text in _ESCAPE_NAMES or text in _ESCAPE_MODULES:
                    escapes.append(text)
                if _private(text):                 # getattr(m, "_helper")
                    escapes.append(f"the private name {text}")
            elif re.fullmatch(r"[A-Za-z_][\w.]*", text) and text.split(".")[0] in _ESCAPE_MODULES | generated:
                escapes.append(text)               # importlib.import_module-like text, __import__("gc")
    if found:
        uniq = ", ".join(dict.fromkeys(found))
        allows = ", ".join(allowed) if allowed else "nothing of course_lib"
        return f"your cell uses {uniq}, which this exercise does not allow (it allows {allows}): write it yourself"
    if escapes:
        return f"your cell uses {', '.join(dict.fromkeys(escapes))}, which exercise cells may not use"
    return ""


def _lines(text: str) -> list[str]:
    return text.splitlines(keepends=True)


def release_notebook(reference: Reference) -> dict:
    """The student version of a reference notebook (a new nbformat dict).

    Solutions become stubs, written answers become a prompt, hidden checks, instructor cells and
    rubrics are removed; everything else (the check cells with their keys and stored ``<id>: correct``
    output, or a predict exercise's recorded-prediction line without a value) is kept as it is.  The exercise and check cells get the tag ``raises-exception``
    (:data:`~course_lib.exercises.RUN_PAST_TAG`): a blank notebook's Run All goes past every unsolved
    stub to the end (the cells after an exercise never read its answer), while nbval still fails the
    check cell of an unsolved exercise, whose output is not the stored ``<id>: correct`` (written here
    when the reference's cell lacks it: without a stored output nbval would compare nothing and pass it).
    """
    nb = copy.deepcopy(reference.nb)
    kept = []
    for cell, ref in zip(nb["cells"], reference.cells):
        if ref.role in ("hidden", "instructor", "rubric", "wrong"):
            continue
        if ref.role in ("exercise", "check"):
            tags = cell.setdefault("metadata", {}).setdefault("tags", [])
            if RUN_PAST_TAG not in tags:
                tags.append(RUN_PAST_TAG)
        if ref.role == "check":
            line = stored_check_output(ref.exercise, reference.exercises[ref.exercise].kind)
            cell["outputs"] = [{"output_type": "stream", "name": "stdout", "text": [line]}]
            cell["execution_count"] = cell.get("execution_count") or 1
        if ref.role in ("exercise", "answer"):
            cell["source"] = _lines(reference.exercises[ref.exercise].stub)
            meta = cell.setdefault("metadata", {})
            jup = meta.get("jupyter")
            if isinstance(jup, dict):
                jup.pop("source_hidden", None)
                if not jup:
                    meta.pop("jupyter")
        kept.append(cell)
    nb["cells"] = kept
    return nb
