"""Grading the course: the student release, a trusted grader for one student or a whole class, the keys.

* ``python -m course_lib release DIR`` writes the student version of every course notebook: solutions
  become stubs, written answers a prompt; hidden checks, instructor cross-checks and rubrics are left
  out; the check cells keep their keys (one-way fingerprints of the answers, see
  :mod:`course_lib.exercises`).
* ``python -m course_lib grade DIR`` grades one student's folder (:class:`~.grader.Grader`): each
  notebook is rebuilt from the reference with only the student's exercise cells taken, run in a
  sandboxed kernel that hands the answers over as data, and compared outside the kernel with a trusted
  run of the reference.  Exit status 0 when every autograded exercise passed, 1 when some failed,
  2 when the grader itself could not run.
* ``python -m course_lib grade-class CLASSDIR -o GRADEBOOK.csv`` grades every student folder or zip in
  parallel (:mod:`.classroom`), with one feedback file per student, resumable, and merges hand marks.
* :func:`update_keys` (``python -m course_lib regenerate keys``) recomputes the keys of the check cells
  of the instructor notebooks from a trusted run.

The threat model (what this defends against, and what it does not) is in ``docs/grading.md``.
"""
from __future__ import annotations

import json
import re
import shutil
import tempfile
from pathlib import Path

from . import classroom
from .grader import Grader, GradingSetupError, StudentReport, hidden_seed
from .notebook import NotebookError, read_reference, release_notebook

__all__ = ["notebook_dir", "release", "grade", "update_keys", "Grader", "GradingSetupError", "StudentReport",
           "hidden_seed", "add_commands", "main", "ReleaseError", "classroom"]


class ReleaseError(RuntimeError):
    """The release cannot be written (a folder holding other work, a reference that breaks the format)."""


def notebook_dir() -> Path:
    """The course's ``notebooks/`` folder (beside ``course_lib/`` in the repository)."""
    return Path(__file__).resolve().parent.parent.parent / "notebooks"


def _write_nb(path: Path, nb: dict) -> None:
    path.write_text(json.dumps(nb, indent=1, ensure_ascii=False) + "\n", encoding="utf-8")


_STUDENT_README = """# Robot dynamics course (student version)

The notebooks are in `notebooks/`; `course_lib/` is the library they call.

Open the course in JupyterLab (creates the virtual environment `.venv` when it is missing):

```sh
make lab
```

Check your answers: run an exercise's check cell (it says whether your answer is right, with a hint,
never the answer), or check every notebook at once:

```sh
make test
```

`make test` fails until every exercise is solved: an unsolved exercise raises `NotImplementedError` in
its check. To hand in, submit the `notebooks/` folder (or a zip of it) as your instructor says; only
your exercise cells and written answers are graded, in a fresh kernel, against the instructor's
notebooks. Python 3.11 or newer is needed (`sudo apt-get install python3 python3-venv make` on Debian
and Ubuntu); see LICENSE for the licence.
"""


def _copy_course(out: Path) -> None:
    """Copy what the student notebooks need to run (the package, its data, the build files) into ``out``."""
    root = Path(__file__).resolve().parent.parent.parent
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc", "*.nbi", "*.nbc", "*.egg-info")
    shutil.copytree(root / "course_lib", out / "course_lib", ignore=ignore, dirs_exist_ok=True)  # with its data
    for name in ("pyproject.toml", "environment.yml", "LICENSE", "Makefile"):
        if (root / name).is_file():
            shutil.copy2(root / name, out / name)
    (out / "README.md").write_text(_STUDENT_README, encoding="utf-8")


def release(out_dir, src_dir=None, *, force: bool = False, complete: bool | None = None) -> list[Path]:
    """Write the student release of the notebooks of ``src_dir`` (default the course's) into ``out_dir``.

    With ``complete`` (the default for the course's own notebooks) the release is a whole student
    course: ``out_dir/notebooks/`` with the student notebooks, plus the package, its data, the build
    files and a student README, so that the folder can be published as it is.  Otherwise (the default
    for another ``src_dir``) only the notebooks are written, into ``out_dir`` itself.  Refuses
    (ReleaseError) to write over notebooks already there unless ``force``: they could be a student's
    work.  Returns the notebooks written.
    """
    src = Path(src_dir) if src_dir else notebook_dir()
    if complete is None:
        complete = src_dir is None
    base = Path(out_dir)
    out = base / "notebooks" if complete else base
    if out.exists() and any(out.glob("*.ipynb")) and not force:
        raise ReleaseError(f"{out} already holds notebooks (a student's work?); use --force to overwrite")
    refs = []
    for path in sorted(src.glob("*.ipynb")):
        try:
            refs.append(read_reference(path))
        except NotebookError as exc:
            raise ReleaseError(str(exc)) from None
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for ref in refs:
        target = out / ref.name
        _write_nb(target, release_notebook(ref))
        written.append(target)
    for extra in ("nbval_sanitize.cfg",):
        if (src / extra).exists():
            shutil.copy2(src / extra, out / extra)
    if complete:
        _copy_course(base)
    return written


def grade(student_dir, reference_dir=None, **kwargs) -> StudentReport:
    """Grade one student's folder; keyword arguments as :class:`Grader` (plus ``student``)."""
    student = kwargs.pop("student", None)
    grader = Grader(reference_dir or notebook_dir(), **kwargs)
    return grader.grade(student_dir, student)


_KEY_ARG_RE = re.compile(r"key\s*=\s*(\"ck\d:[A-Za-z0-9_\-]*\"|'ck\d:[A-Za-z0-9_\-]*'|None)")


def update_keys(src_dir=None, *, sandbox: bool = False, check_only: bool = False, only=None) -> list[str]:
    """Recompute the key of every check cell from a trusted run of the instructor notebooks.

    Each check cell must hold a ``key=...`` argument (``key=None`` in a new cell).  Returns the list of
    ``notebook: exercise`` whose key changed; with ``check_only`` nothing is written; ``only``: notebook
    name prefixes (``["03", "04"]``) to limit the run.
    """
    from ..exercises import make_key
    from .answers import decode
    from .lifetime import run_folder
    from .runner import SessionConfig, fresh_workdir, run_notebook

    src = Path(src_dir) if src_dir else notebook_dir()
    changed = []
    for path in sorted(src.glob("*.ipynb")):
        if only and not any(path.name.startswith(p) for p in only):
            continue
        ref = read_reference(path)
        if not any(not e.manual for e in ref.exercises.values()):
            continue
        solutions = {c.exercise: c.source for c in ref.cells if c.role == "exercise"}
        with tempfile.TemporaryDirectory(prefix="course-keys-", dir=run_folder()) as tmp:
            run = run_notebook(ref, solutions, fresh_workdir(tmp),
                               SessionConfig(sandbox=sandbox, cell_timeout=600, notebook_timeout=1800))
        problems = [run.error] if run.error else []
        problems += [f"{i}: {w}" for i, w in {**run.cell_errors, **run.faults}.items()] + run.given_errors
        if problems:
            raise GradingSetupError(f"{path.name}: the instructor notebook does not run cleanly: " + "; ".join(problems[:5]))
        raw = json.loads(path.read_text(encoding="utf-8"))
        seen: dict = {}
        n_before = len(changed)
        for cell, rc in zip(raw["cells"], ref.cells):
            if rc.role != "check":
                continue
            k = seen.get(rc.exercise, 0)
            seen[rc.exercise] = k + 1
            got = run.handovers.get((rc.exercise, "visible", None), [])
            if k >= len(got):
                raise GradingSetupError(f"{path.name}: check cell of {rc.exercise} handed over no answer")
            payload = got[k]
            kind, value = decode(payload["answer"])
            if kind not in ("array", "bool", "sympy"):
                raise GradingSetupError(f"{path.name}: {rc.exercise}: the reference answer is {kind}, not a value")
            key = make_key(rc.exercise, value, rtol=payload["rtol"], atol=payload["atol"])
            src_text = rc.source
            matches = _KEY_ARG_RE.findall(src_text)
            if len(matches) != 1:
                raise GradingSetupError(f"{path.name}: the check cell of {rc.exercise} needs exactly one key=... argument")
            new = _KEY_ARG_RE.sub(f'key="{key}"', src_text)
            if new != src_text:
                old_key = matches[0].strip("\"'")
                if old_key == key:
                    continue
                changed.append(f"{path.name}: {rc.exercise}")
                cell["source"] = new.splitlines(keepends=True)
        if len(changed) > n_before and not check_only:
            _write_nb(path, raw)
    return changed


# ----------------------------------------------------------------------------------------------------
# Command line
# ----------------------------------------------------------------------------------------------------
def _cmd_release(args) -> int:
    try:
        complete = False if args.notebooks_only else (None if args.source else True)
        for path in release(args.dir, args.source, force=args.force, complete=complete):
            print(f"wrote {path}")
    except ReleaseError as exc:
        print(f"error: {exc}")
        return 2
    return 0


def _grader_kwargs(args) -> dict:
    return dict(secret=args.secret, sandbox=not args.no_sandbox, cell_timeout=args.cell_timeout,
                notebook_timeout=args.notebook_timeout, memory_limit=int(args.memory_limit * 2**30),
                cache_dir=args.cache_dir)


def _cmd_grade(args) -> int:
    try:
        grader = Grader(args.reference or notebook_dir(), only=args.only, jobs=args.jobs, **_grader_kwargs(args))
        report = grader.grade(args.dir, args.student)
    except GradingSetupError as exc:
        print(f"error: {exc}")
        return 2
    print(report.table())
    if args.feedback:
        Path(args.feedback).write_text(report.feedback(), encoding="utf-8")
    return 0 if report.passed else 1


def _cmd_grade_class(args) -> int:
    from .classroom import grade_class

    try:
        result = grade_class(args.classdir, args.output, reference_dir=args.reference or notebook_dir(),
                             jobs=args.jobs, feedback_dir=args.feedback_dir, only=args.only, force=args.force,
                             manual=args.manual, **_grader_kwargs(args))
    except GradingSetupError as exc:
        print(f"error: {exc}")
        return 2
    n = len(result.reports)
    print(f"graded {n} students ({len(result.reused)} unchanged since the last run, reused); "
          f"gradebook {result.gradebook}; feedback in {result.feedback_dir}")
    for sid in sorted(result.reports):
        rep = result.reports[sid]
        print(f"  {sid}: {rep.points:g} of {rep.max_points:g} autograded points"
              + (f" ({len(rep.warnings)} warnings)" if rep.warnings else ""))
    for sid, why in sorted(result.failed.items()):
        print(f"  {sid}: NOT GRADED: {why}")
    return 0 if not result.failed else 1


def _timeouts(p) -> None:
    p.add_argument("--reference", default=None, help="folder of instructor notebooks (default: the course's)")
    p.add_argument("--cell-timeout", type=float, default=120.0, help="seconds per cell (default 120)")
    p.add_argument("--notebook-timeout", type=float, default=600.0, help="seconds per notebook (default 600)")
    p.add_argument("--memory-limit", type=float, default=4.0, help="GB of address space per kernel (default 4)")
    p.add_argument("--secret", default=None, help="instructor secret for the hidden inputs "
                                                  "(default: $COURSE_LIB_GRADING_SECRET)")
    p.add_argument("--no-sandbox", action="store_true",
                   help="run student code without bubblewrap (a warning goes into the report)")
    p.add_argument("--only", nargs="+", default=None, metavar="NOTEBOOK", help="grade only these notebooks")
    p.add_argument("--cache-dir", default=None,
                   help="where the trusted runs of the reference are cached (default ~/.cache/course_lib/grading)")
    p.add_argument("-j", "--jobs", type=int, default=None, help="parallel kernels (default: the number of cores)")


def _cmd_export_nbgrader(args) -> int:
    from .nbgrader_export import export_nbgrader

    try:
        written = export_nbgrader(args.out, args.source, course_id=args.course_id, only=args.only)
    except GradingSetupError as exc:
        print(f"error: {exc}")
        return 2
    for path in written:
        print(f"wrote {path}")
    print(f"wrote {Path(args.out) / 'nbgrader_config.py'}; next: cd {args.out} && nbgrader generate_assignment "
          f"{written[0].parent.name if written else 'NN_topic'}")
    return 0


def add_commands(sub) -> None:
    """Add ``release``, ``grade``, ``grade-class`` and ``export-nbgrader`` to an argparse sub-parser collection."""
    r = sub.add_parser("release", help="write the student course (notebooks without solutions) into DIR",
                       description="Write a complete student course into DIR: DIR/notebooks/ holds every course "
                                   "notebook with the solutions replaced by stubs, written answers by a prompt, "
                                   "and hidden checks, instructor cells and rubrics removed; the package, its "
                                   "data, the build files and a student README are copied beside it.")
    r.add_argument("dir")
    r.add_argument("--source", default=None, help="folder of instructor notebooks (default: the course's)")
    r.add_argument("--force", action="store_true", help="write into a folder that already holds notebooks")
    r.add_argument("--notebooks-only", action="store_true",
                   help="write only the notebooks into DIR (default for --source: the whole student course)")
    r.set_defaults(func=_cmd_release)
    g = sub.add_parser("grade", help="grade one student's notebooks in DIR (exit 0 only if all pass)",
                       description="Rebuild each notebook of DIR from the reference with only the student's "
                                   "exercise cells, run it sandboxed, compare the answers outside the kernel "
                                   "and print notebook | exercise | points | result | reason. Exit status 0 "
                                   "when every autograded exercise passed, 1 otherwise, 2 when grading "
                                   "could not run.")
    g.add_argument("dir")
    g.add_argument("--student", default=None, help="student id (default: the folder name)")
    g.add_argument("--feedback", default=None, metavar="FILE.md", help="also write the feedback file")
    _timeouts(g)
    g.set_defaults(func=_cmd_grade)
    c = sub.add_parser("grade-class", help="grade every student folder (or zip) of CLASSDIR into a gradebook",
                       description="Grade one subfolder (or .zip) per student, the folder name being the "
                                   "student id, in parallel; write the gradebook CSV and one feedback file per "
                                   "student; resume where a previous run stopped unless --force.")
    c.add_argument("classdir")
    c.add_argument("-o", "--output", required=True, metavar="GRADEBOOK.csv")
    c.add_argument("--feedback-dir", default=None, help="feedback folder (default: GRADEBOOK_feedback/)")
    c.add_argument("--force", action="store_true", help="regrade students graded before")
    c.add_argument("--manual", default=None, metavar="MARKS.csv",
                   help="hand marks of written answers: columns student, exercise, points")
    _timeouts(c)
    c.set_defaults(func=_cmd_grade_class)
    e = sub.add_parser("export-nbgrader", help="write the course as an nbgrader course root into OUT",
                       description="Write OUT/nbgrader_config.py and OUT/source/<NN_topic>/<NN_topic>.ipynb, one "
                                   "assignment per notebook, with nbgrader's solution, autograded-test, "
                                   "hidden-test, manually graded and locked cells (docs/jupyterhub.md).")
    e.add_argument("out")
    e.add_argument("--source", default=None, help="folder of instructor notebooks (default: the course's)")
    e.add_argument("--course-id", default="robot-dynamics")
    e.add_argument("--only", nargs="+", default=None, metavar="NOTEBOOK", help="export only these notebooks")
    e.set_defaults(func=_cmd_export_nbgrader)


def main(argv=None) -> int:
    """``release`` / ``grade`` / ``grade-class``, as ``python -m course_lib`` runs them."""
    from ..__main__ import main as cli_main

    return cli_main(argv)
