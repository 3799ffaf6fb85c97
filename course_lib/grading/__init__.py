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
import sys
import tempfile
from pathlib import Path

from . import classroom
from .course import CourseFolder, CourseNotFoundError, course_folder, package_dir, staged_output
from .grader import Grader, GradingSetupError, StudentReport, escaped_id, hidden_seed, printable, submission_digest
from .notebook import NotebookError, read_reference, release_notebook

__all__ = ["notebook_dir", "course_folder", "CourseNotFoundError", "release", "grade", "update_keys", "Grader", "GradingSetupError", "StudentReport",
           "hidden_seed", "submission_digest", "add_commands", "main", "ReleaseError", "classroom"]


class ReleaseError(RuntimeError):
    """The release cannot be written (a folder holding other work, a reference that breaks the format)."""


def notebook_dir() -> Path:
    """The instructor notebooks of the course folder (:func:`~.course.course_folder`: found from the current
    folder, else the checkout the package belongs to); CourseNotFoundError when there is none."""
    return course_folder(option=None).notebooks


def _write_nb(path: Path, nb: dict) -> None:
    path.write_text(json.dumps(nb, indent=1, ensure_ascii=False) + "\n", encoding="utf-8")


_STUDENT_README = """# Robot dynamics course (student version)

The notebooks are in `notebooks/`; `course_lib/` is the library they call.

Open the course in JupyterLab (creates the virtual environment `.venv` when it is missing):

```sh
make lab
```

The first `make lab` installs the packages and compiles the course's numba kernels once (a few minutes);
later ones start in seconds. JupyterLab then opens in your browser. If it does not (a remote machine, no
default browser), the terminal shows the address to open, with its token, under "Or copy and paste one of
these URLs": `http://localhost:8888/lab?token=...` (the port may differ). From another
terminal in the course folder, `.venv/bin/jupyter server list` prints it again. Ctrl-C in that terminal stops the server.

Check your answers: run an exercise's check cell (it says whether your answer is right, with a hint,
never the answer), or check every notebook at once:

```sh
make test
```

Run All goes past an exercise you have not solved yet: its exercise and check cells carry the tag
`raises-exception`, so they show the error ("not attempted yet") and every cell after them still runs
(keep the tag when you edit the cell; the cells after an exercise never use your answer). `make test`
fails until every exercise is solved: the check cell of an unsolved or wrong exercise does not print
`<id>: correct` ("Cell outputs differ").

To hand in, submit the `notebooks/` folder (or a zip of it) as your instructor says; only your
exercise cells and written answers are graded, in a fresh kernel, against the instructor's notebooks.
Python 3.11 or newer is needed (`sudo apt-get install python3 python3-venv make` on Debian and
Ubuntu); see LICENSE for the licence.
"""


#: The build files of a student course, taken from the course folder (the first two are needed by ``make lab``).
BUILD_FILES = ("pyproject.toml", "Makefile", "environment.yml", "LICENSE")


def _copy_course(course: CourseFolder, out: Path) -> None:
    """Copy what the student notebooks need to run (the package, its data, the build files) into ``out``.

    The package is the course folder's own ``course_lib/`` when it has one (a checkout), else the
    running package (an installed one); either must hold no notebook (the solutions stay with the
    instructor).
    """
    missing = [name for name in BUILD_FILES[:2] if not (course.root / name).is_file()]
    if missing:
        raise ReleaseError(f"{course.root} has no {' or '.join(missing)} for the student course: give --source "
                           "the course repository (with pyproject.toml and Makefile beside notebooks/), or "
                           "--notebooks-only")
    pkg = course.root / "course_lib"
    if not (pkg / "__init__.py").is_file():
        pkg = package_dir()
    notebooks = sorted(str(p.relative_to(pkg)) for p in pkg.rglob("*.ipynb"))
    if notebooks:
        raise ReleaseError(f"the package {pkg} holds notebooks ({', '.join(notebooks[:3])}): it would hand "
                           "them to the students; remove them")
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc", "*.nbi", "*.nbc", "*.egg-info")
    shutil.copytree(pkg, out / "course_lib", ignore=ignore)         # with its data
    for name in BUILD_FILES:
        if (course.root / name).is_file():
            shutil.copy2(course.root / name, out / name)
    (out / "README.md").write_text(_STUDENT_README, encoding="utf-8")


def release(out_dir, src_dir=None, *, force: bool = False, complete: bool | None = None) -> list[Path]:
    """Write the student release of the notebooks of ``src_dir`` (default the course folder's) into ``out_dir``.

    With ``complete`` (the default for the course folder found by :func:`~.course.course_folder`)
    the release is a whole student course: ``out_dir/notebooks/`` with the student notebooks, plus
    the package, its data, the build files and a student README, so that the folder can be published
    as it is.  Otherwise (the default for a ``src_dir`` given) only the notebooks are written, into
    ``out_dir`` itself.  Refuses (ReleaseError) to write over notebooks already there unless
    ``force``: they could be a student's work.  The release is built in a temporary folder and moved
    into ``out_dir`` only when complete (:func:`~.course.staged_output`): a failure writes nothing.
    Returns the notebooks written.
    """
    course = course_folder(src_dir)
    if complete is None:
        complete = src_dir is None
    src = course.notebooks
    if not src.is_dir():
        raise ReleaseError(f"the notebook folder {str(src)!r} does not exist")
    refs = []
    for path in sorted(src.glob("*.ipynb")):
        try:
            refs.append(read_reference(path))
        except NotebookError as exc:
            raise ReleaseError(str(exc)) from None
    if not refs:
        raise ReleaseError(f"no notebooks (*.ipynb) in {str(src)!r}: nothing to release")
    base = Path(out_dir)
    out = base / "notebooks" if complete else base
    if out.exists() and any(out.glob("*.ipynb")) and not force:
        raise ReleaseError(f"{out} already holds notebooks (a student's work?); use --force to overwrite")
    with staged_output(base, whole=("notebooks", "course_lib") if complete else ()) as stage:
        nb_out = stage / "notebooks" if complete else stage
        nb_out.mkdir(exist_ok=True)
        for ref in refs:
            _write_nb(nb_out / ref.name, release_notebook(ref))
        for extra in ("nbval_sanitize.cfg",):
            if (src / extra).exists():
                shutil.copy2(src / extra, nb_out / extra)
        if complete:
            _copy_course(course, stage)
    return [out / ref.name for ref in refs]


def grade(student_dir, reference_dir=None, **kwargs) -> StudentReport:
    """Grade one student's folder; keyword arguments as :class:`Grader` (plus ``student``)."""
    student = kwargs.pop("student", None)
    grader = Grader(course_folder(reference_dir, option="--reference").notebooks, **kwargs)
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
            run = run_notebook(ref, solutions, fresh_workdir(tmp),        # demo cells too: as students run it
                               SessionConfig(sandbox=sandbox, cell_timeout=600, notebook_timeout=1800),
                               keep_demos=True)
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
            key = make_key(rc.exercise, value, rtol=payload["rtol"], atol=payload["atol"],
                           predict=ref.exercises[rc.exercise].kind == "predict")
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
def _error(message) -> int:
    """Print the one line ``error: ...`` on stderr; exit status 2."""
    print(f"error: {message}", file=sys.stderr)
    return 2


def _cmd_release(args) -> int:
    try:
        course = course_folder(args.source)
        print(f"instructor notebooks: {course.notebooks} ({course.found})")
        for path in release(args.dir, course.notebooks, force=args.force, complete=not args.notebooks_only):
            print(f"wrote {path}")
    except (ReleaseError, GradingSetupError, OSError) as exc:
        return _error(exc)
    return 0


def _grader_kwargs(args) -> dict:
    return dict(secret=args.secret, sandbox=not args.no_sandbox, cell_timeout=args.cell_timeout,
                notebook_timeout=args.notebook_timeout, memory_limit=int(args.memory_limit * 2**30),
                cache_dir=args.cache_dir, student_timeout=args.student_timeout,
                compare_timeout=args.compare_timeout)


def _print_notes(notes) -> None:
    """What the grader says once about this machine (no memory cgroup, say), on stderr."""
    for note in notes:
        print(f"note: {note}", file=sys.stderr)


def _cmd_grade(args) -> int:
    try:
        course = course_folder(args.reference, option="--reference")
        grader = Grader(course.notebooks, only=args.only, jobs=args.jobs, **_grader_kwargs(args))
        _print_notes(grader.notes)
        report = grader.grade(args.dir, args.student)
    except GradingSetupError as exc:
        return _error(exc)
    except ImportError:       # an optional package is missing: the command line names it and its extra
        raise
    except Exception as exc:  # noqa: BLE001 - the grader's own fault: status 2 ("could not run"), never 1 ("failed")
        import traceback

        traceback.print_exc()
        return _error(f"the grader failed on this submission ({type(exc).__name__}: {str(exc)[:300]})")
    print(report.table())
    if args.feedback:
        Path(args.feedback).write_text(report.feedback(), encoding="utf-8")
    return 0 if report.passed else 1


def _cmd_grade_class(args) -> int:
    from .classroom import grade_class

    try:
        course = course_folder(args.reference, option="--reference")
        result = grade_class(args.classdir, args.output, reference_dir=course.notebooks, jobs=args.jobs,
                             feedback_dir=args.feedback_dir, only=args.only, force=args.force, manual=args.manual,
                             layout=args.layout, student_ids=args.student_ids, strip_prefix=args.strip_prefix,
                             **_grader_kwargs(args))
    except GradingSetupError as exc:
        return _error(exc)
    _print_notes(result.notes)
    n = len(result.reports)
    print(f"reference: {course.notebooks} ({course.found}); students: {result.class_dir}"
          + (f" ({len(result.nbgrader_layout)} in nbgrader's layout)" if result.nbgrader_layout else ""))
    renamed = {name: sid for name, sid in result.ids.items() if name != sid}
    if renamed:
        print("student ids: " + ", ".join(f"{escaped_id(name)} -> {escaped_id(sid)}"
                                          for name, sid in sorted(renamed.items())))
    print(f"graded {n} students ({len(result.reused)} unchanged since the last run, reused); "
          f"gradebook {result.gradebook}; feedback in {result.feedback_dir}")
    for sid in sorted(result.reports):
        rep = result.reports[sid]
        print(f"  {escaped_id(sid)}: {rep.points:g} of {rep.max_points:g} autograded points"
              + (f" ({len(rep.warnings)} warnings)" if rep.warnings else "")
              + (f": {printable(result.unmatched[sid])}" if sid in result.unmatched else ""))
    for sid, why in sorted(result.failed.items()):
        print(f"  {escaped_id(sid)}: NOT GRADED: {printable(why)}")
    for name, why in sorted(result.ignored.items()):
        print(f"  {escaped_id(name)}: ignored, not graded: {why}")
    if result.crashed:
        names = ", ".join(map(escaped_id, sorted(result.crashed)))
        return _error(f"the grader failed on {len(result.crashed)} student(s) ({names}); the others were graded "
                      "and the gradebook written, with the reason in their rows")
    if result.nothing_matched:
        return _error(f"no student's notebooks matched the reference in {result.class_dir} (a wrong class "
                      "folder, --layout or --reference?); the gradebook lists every student with the reason")
    return 1 if (result.failed or result.unmatched) else 0


def _timeouts(p) -> None:
    p.add_argument("--reference", default=None,
                   help="the course repository or its folder of instructor notebooks (default: found from the "
                        "current folder, docs/grading.md)")
    p.add_argument("--cell-timeout", type=float, default=120.0, help="seconds per cell (default 120)")
    p.add_argument("--notebook-timeout", type=float, default=600.0, help="seconds per notebook (default 600)")
    p.add_argument("--student-timeout", type=float, default=None,
                   help="seconds for all of one student's notebooks, after which the rest fail (default: "
                        "4 times the reference's own runs, at least 300)")
    p.add_argument("--memory-limit", type=float, default=4.0,
                   help="GB of memory per kernel (default 4): its address space and, where a memory cgroup "
                        "can be made, all it holds (files in memory included); /tmp, /dev/shm and any one "
                        "file get a quarter of it, at most 1 GB")
    p.add_argument("--compare-timeout", type=float, default=30.0,
                   help="seconds to compare one answer with the reference's, after which that exercise fails "
                        "(default 30)")
    p.add_argument("--secret", default=None, help="instructor secret for the hidden inputs "
                                                  "(default: $COURSE_LIB_GRADING_SECRET)")
    p.add_argument("--no-sandbox", action="store_true",
                   help="run student code without bubblewrap (a warning goes into the report)")
    p.add_argument("--only", nargs="+", default=None, metavar="NOTEBOOK", help="grade only these notebooks")
    p.add_argument("--cache-dir", default=None,
                   help="where the trusted runs of the reference are cached (default ~/.cache/course_lib/grading)")
    p.add_argument("-j", "--jobs", type=int, default=None, help="parallel kernels (default: the number of cores)")


def _cmd_export_nbgrader(args) -> int:
    from .nbgrader_export import CONFIG_NAME, STUDENT_CONFIG_NAME, export_nbgrader

    try:
        course = course_folder(args.source)
        print(f"instructor notebooks: {course.notebooks} ({course.found})")
        written = export_nbgrader(args.out, course.notebooks, course_id=args.course_id, only=args.only,
                                  cache_dir=args.cache_dir)
    except (GradingSetupError, OSError) as exc:
        return _error(exc)
    out = Path(args.out).absolute()
    for path in written:
        print(f"wrote {path}")
    print(f"wrote {out / CONFIG_NAME} (the instructor's) and {out / STUDENT_CONFIG_NAME} (for the students' "
          f"servers); next: cd {out} && nbgrader generate_assignment {written[0].parent.name}")
    return 0


def add_commands(sub) -> None:
    """Add ``release``, ``grade``, ``grade-class`` and ``export-nbgrader`` to an argparse sub-parser collection."""
    r = sub.add_parser("release", help="write the student course (notebooks without solutions) into DIR",
                       description="Write a complete student course into DIR: DIR/notebooks/ holds every course "
                                   "notebook with the solutions replaced by stubs, written answers by a prompt, "
                                   "and hidden checks, instructor cells and rubrics removed; the package, its "
                                   "data, the build files and a student README are copied beside it.")
    r.add_argument("dir")
    r.add_argument("--source", default=None,
                   help="the course repository or its folder of instructor notebooks (default: found from the "
                        "current folder, docs/grading.md)")
    r.add_argument("--force", action="store_true", help="write into a folder that already holds notebooks")
    r.add_argument("--notebooks-only", action="store_true",
                   help="write only the notebooks into DIR (default: the whole student course)")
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
                       description="Grade one subfolder (or .zip) per student, or nbgrader's submitted/ folder, "
                                   "the folder name being the student id, in parallel; write the gradebook CSV and "
                                   "one feedback file per student; resume where a previous run stopped unless "
                                   "--force. Exit status 0 when every student was graded, 1 when a student could "
                                   "not be graded or none of a student's notebooks matched the reference, 2 when "
                                   "nothing matched for anyone or grading could not run.")
    c.add_argument("classdir")
    c.add_argument("-o", "--output", required=True, metavar="GRADEBOOK.csv")
    c.add_argument("--feedback-dir", default=None, help="feedback folder (default: GRADEBOOK_feedback/)")
    c.add_argument("--force", action="store_true", help="regrade students graded before")
    c.add_argument("--manual", default=None, metavar="MARKS.csv",
                   help="hand marks of written answers: columns student, exercise, points")
    c.add_argument("--layout", choices=classroom.LAYOUTS, default="auto",
                   help="folders: CLASSDIR/<student>/ holds the notebooks (or a zip); nbgrader: CLASSDIR is "
                        "nbgrader's submitted/ (or its course root), <student>/<assignment>/<assignment>.ipynb; "
                        "auto (default): each student's folder as its shape shows")
    c.add_argument("--student-ids", default=None, metavar="MAP.csv",
                   help="gradebook ids: a CSV with columns nbgrader_id (the folder name), student_id")
    c.add_argument("--strip-prefix", default=None, metavar="PREFIX",
                   help="remove PREFIX from folder names not in --student-ids (jupyter- on The Littlest JupyterHub)")
    _timeouts(c)
    c.set_defaults(func=_cmd_grade_class)
    e = sub.add_parser("export-nbgrader", help="write the course as an nbgrader course root into OUT",
                       description="Write OUT/nbgrader_config.py and OUT/source/<NN_topic>/<NN_topic>.ipynb, one "
                                   "assignment per notebook, with nbgrader's solution, autograded-test, "
                                   "hidden-test, manually graded and locked cells (docs/jupyterhub.md).")
    e.add_argument("out")
    e.add_argument("--source", default=None,
                   help="the course repository or its folder of instructor notebooks (default: found from the "
                        "current folder, docs/grading.md)")
    e.add_argument("--course-id", default="robot-dynamics")
    e.add_argument("--only", nargs="+", default=None, metavar="NOTEBOOK", help="export only these notebooks")
    e.add_argument("--cache-dir", default=None,
                   help="a grading cache (as grade's --cache-dir) to take the numba kernels and the reference's "
                        "runs from and keep them in (default: a temporary one, compiled and run afresh)")
    e.set_defaults(func=_cmd_export_nbgrader)


def main(argv=None) -> int:
    """``release`` / ``grade`` / ``grade-class``, as ``python -m course_lib`` runs them."""
    from ..__main__ import main as cli_main

    return cli_main(argv)
