"""Export the course as an nbgrader course root (``python -m course_lib export-nbgrader OUT``).

One assignment per notebook, ``OUT/source/<NN_topic>/<NN_topic>.ipynb``, with nbgrader's cell
metadata (schema version 3):

* an exercise cell becomes a *solution* cell (grade id ``<id>``): nbgrader's ``generate_assignment``
  replaces the lines between ``# BEGIN SOLUTION`` and ``# END SOLUTION`` by its code stub;
* a check cell becomes an *autograded test* cell (``<id>_test``, read-only) worth the exercise's
  points; the exercise's hidden checks are appended to it between ``### BEGIN HIDDEN TESTS`` and
  ``### END HIDDEN TESTS``, on inputs from a fixed seed, with keys made from a trusted run;
* a written answer becomes a *manually graded* markdown cell (``<id>``) with its points, the model
  answer and the rubric inside the solution region (so ``generate_assignment`` strips both);
* every other cell is locked (``cell-<n>``); instructor cross-checks and typical wrong answers are left
  out.

nbgrader runs its tests in the student's kernel: the course grader's guarantees (answers compared
outside the kernel, the sandbox, only answer cells contributing as values) do not all carry over; see
docs/jupyterhub.md.
"""
from __future__ import annotations

import copy
import json
import re
import tempfile
from pathlib import Path

__all__ = ["export_nbgrader", "NBGRADER_CONFIG", "STUDENT_CONFIG", "EXPORT_STUDENT", "CONFIG_NAME",
           "STUDENT_CONFIG_NAME"]

EXPORT_STUDENT = "nbgrader-export"

NBGRADER_CONFIG = '''"""nbgrader configuration of the robot-dynamics course (written by python -m course_lib export-nbgrader).

The instructor's: read by nbgrader run in this folder, or copied to ~/.jupyter/nbgrader_config.py for the
formgrader (which reads no course folder's config unless the server was started in it).
"""
c = get_config()  # noqa: F821 - provided by nbgrader

c.CourseDirectory.course_id = {course_id!r}
# where the course is, wherever nbgrader is started (the formgrader lists nothing without it)
c.CourseDirectory.root = {root!r}
# the instructor's commands act on every student, even where a global configuration names one
c.CourseDirectory.student_id = "*"
# the stub of a solution cell, and of a written answer
c.ClearSolutions.code_stub = {{"python": 'raise NotImplementedError("write your solution here")'}}
c.ClearSolutions.text_stub = "_Write your answer here._"
# course cells may run longer than nbgrader's default of 30 s (simulations, symbolic derivations); nbgrader's
# Execute always runs on after a cell's error (its allow_errors is fixed, not a setting)
c.Execute.timeout = {timeout}
'''

#: The students' side: the hub's user name as nbgrader's student id (written beside the course's configuration).
STUDENT_CONFIG = '''"""nbgrader configuration of the students' servers of the robot-dynamics course (written by export-nbgrader).

Install it where every student's server reads it, /etc/jupyter/nbgrader_config.py on a JupyterHub
(with the exchange's c.Exchange.root if it is not the default).  nbgrader names a submission after the
unix user (jupyter-<name> on The Littlest JupyterHub, root in a container) unless that user is jovyan;
here the hub's user name, JUPYTERHUB_USER, is the student's id instead.
"""
import os

c = get_config()  # noqa: F821 - provided by nbgrader

c.CourseDirectory.course_id = {course_id!r}
if os.environ.get("JUPYTERHUB_USER"):
    c.CourseDirectory.student_id = os.environ["JUPYTERHUB_USER"]
'''

#: The file names of the two configurations in the export.
CONFIG_NAME, STUDENT_CONFIG_NAME = "nbgrader_config.py", "nbgrader_config_students.py"


def _meta(**kw) -> dict:
    return {"schema_version": 3, "grade": False, "solution": False, "locked": False, **kw}


def _lines(text: str) -> list:
    return text.splitlines(keepends=True)


def export_nbgrader(out_dir, src_dir=None, *, course_id: str = "robot-dynamics", only=None,
                    secret: str = "nbgrader-export", cell_timeout: float = 300.0, cache_dir=None) -> list[Path]:
    """Write an nbgrader course root into ``out_dir``; returns the source notebooks written.

    ``src_dir``: the instructor notebooks (default: the course folder's, :func:`~.course.course_folder`).
    The export is built in a temporary folder and moved into ``out_dir`` only when complete: each
    ``source/<assignment>/`` and the two configurations replace their earlier versions, and the rest of
    an existing course root (``release/``, ``submitted/``, the gradebook) is kept.
    """
    from ..exercises import RUN_PAST_TAG, make_key
    from .answers import decode
    from .course import course_folder, staged_output
    from .grader import Grader, hidden_seed
    from .lifetime import run_folder

    src = course_folder(src_dir).notebooks
    out = Path(out_dir).absolute()
    with tempfile.TemporaryDirectory(prefix="nbgrader-export-", dir=run_folder()) as tmp:
        grader = Grader(src, only=only, secret=secret, sandbox=False, cache_dir=cache_dir or tmp, jobs=2)
        if any(e.hidden for r in grader.references for e in r.exercises.values()):
            grader.prepare([EXPORT_STUDENT])
        notebooks = []
        for ref in grader.references:
            expected = grader.expected(ref.name)
            nb = copy.deepcopy(ref.nb)
            cells_out = []
            n_checks: dict = {}
            last_check: dict = {}
            for k, rc in enumerate(ref.cells):
                if rc.role == "check":
                    last_check[rc.exercise] = k
            for k, (cell, rc) in enumerate(zip(nb["cells"], ref.cells)):
                cell.setdefault("metadata", {})
                cell["metadata"].pop("jupyter", None)
                if rc.role in ("instructor", "wrong", "rubric", "hidden"):
                    continue
                ex = ref.exercises.get(rc.exercise) if rc.exercise else None
                if rc.role == "exercise":
                    cell["metadata"]["nbgrader"] = _meta(solution=True, grade_id=ex.id)
                elif rc.role == "answer":
                    body = rc.source
                    if ex.rubric:
                        body = body.replace("<!-- END SOLUTION -->",
                                            f"\n**Rubric (instructor):** {ex.rubric}\n<!-- END SOLUTION -->", 1)
                    cell["source"] = _lines(body)
                    cell["metadata"]["nbgrader"] = _meta(solution=True, grade=True, points=ex.points,
                                                         grade_id=ex.id)
                elif rc.role == "check":
                    n = n_checks.get(ex.id, 0) + 1
                    n_checks[ex.id] = n
                    grade_id = f"{ex.id}_test" if n == 1 else f"{ex.id}_test{n}"
                    points = ex.points / max(ex.checks, 1)
                    source = rc.source
                    if ex.hidden and last_check.get(ex.id) == k:
                        source = source.rstrip("\n") + "\n" + _hidden_block(ref, ex, expected, secret, make_key,
                                                                           decode, hidden_seed)
                    if ex.kind == "predict":
                        source = source.rstrip("\n") + "\n" + _judged_prediction(rc.source, ex, expected,
                                                                                make_key, decode, n - 1)
                    cell["source"] = _lines(source)
                    cell["outputs"] = []
                    cell["execution_count"] = None
                    cell["metadata"]["nbgrader"] = _meta(grade=True, locked=True, points=points, grade_id=grade_id)
                else:
                    cell["metadata"]["nbgrader"] = _meta(locked=True, grade_id=f"cell-{k}")
                if "tags" in cell["metadata"]:
                    cell["metadata"]["tags"] = [t for t in cell["metadata"]["tags"]
                                                if t not in ("exercise", "check", "answer")]
                    if not cell["metadata"]["tags"]:
                        del cell["metadata"]["tags"]
                if rc.role in ("exercise", "check"):     # Run All goes past an unsolved stub, as in the release
                    tags = cell["metadata"].setdefault("tags", [])
                    if RUN_PAST_TAG not in tags:
                        tags.append(RUN_PAST_TAG)
                cells_out.append(cell)
            nb["cells"] = cells_out
            notebooks.append((ref.path.stem, nb))
    stems = [stem for stem, _ in notebooks]
    with staged_output(out, whole=[f"source/{stem}" for stem in stems]) as stage:
        for stem, nb in notebooks:
            target = stage / "source" / stem / f"{stem}.ipynb"
            target.parent.mkdir(parents=True)
            target.write_text(json.dumps(nb, indent=1, ensure_ascii=False) + "\n", encoding="utf-8")
        (stage / CONFIG_NAME).write_text(NBGRADER_CONFIG.format(course_id=course_id, root=str(out),
                                                                timeout=int(cell_timeout)), encoding="utf-8")
        (stage / STUDENT_CONFIG_NAME).write_text(STUDENT_CONFIG.format(course_id=course_id), encoding="utf-8")
    return [out / "source" / stem / f"{stem}.ipynb" for stem in stems]


_PART_RE = re.compile(r"part\s*=\s*[\"']hidden[\"']")
_KEY_RE = re.compile(r"key\s*=\s*[\"']ck\d+:[A-Za-z0-9_\-]*[\"']")


def _judged_prediction(source, ex, expected, make_key, decode, index: int) -> str:
    """A predict exercise's check records the prediction and judges nothing, but nbgrader grades a test cell
    by whether it raises: the same call with a key that judges, made from the trusted run, as a hidden test
    (so the student's version keeps the key that tells nothing)."""
    payloads = expected["visible"].get(ex.id, [])
    if index >= len(payloads):
        from .grader import GradingSetupError

        raise GradingSetupError(f"{ex.id}: the trusted run handed over no prediction for check {index + 1}")
    kind, value = decode(payloads[index]["answer"])
    key = make_key(ex.id, value, rtol=payloads[index]["rtol"], atol=payloads[index]["atol"])
    body = "\n".join(line for line in source.splitlines() if not line.startswith(("# NBVAL_", "# CHECK ")))
    return "### BEGIN HIDDEN TESTS\n" + _KEY_RE.sub(f'key="{key}"', body) + "\n### END HIDDEN TESTS\n"


def _hidden_block(ref, ex, expected, secret, make_key, decode, hidden_seed) -> str:
    """The hidden checks of ``ex`` as nbgrader hidden tests: fixed seed, keys from the trusted run."""
    seed = hidden_seed(secret, EXPORT_STUDENT, ex.id)
    payloads = list(expected["hidden"].get(ex.id, {}).get(str(seed), []))
    lines = ["### BEGIN HIDDEN TESTS",
             "import course_lib.exercises as __cl_ex",
             f"__cl_ex._set_hidden_seed({ex.id!r}, {seed})"]
    for rc in ref.cells:
        if rc.role != "hidden" or rc.exercise != ex.id:
            continue

        def key_for(_match):
            payload = payloads.pop(0)
            kind, value = decode(payload["answer"])
            return f'key="{make_key(ex.id, value, rtol=payload["rtol"], atol=payload["atol"])}"'

        lines.append(_PART_RE.sub(key_for, rc.source))
    lines.append("### END HIDDEN TESTS")
    return "\n".join(lines) + "\n"
