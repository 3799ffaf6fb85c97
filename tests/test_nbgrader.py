"""The nbgrader export, run through nbgrader itself: generate_assignment, autograde, export, validate.

Five fake students: the release completed with the reference solutions (full autograded score), the
release left blank (zero), the release with one typical wrong answer (full minus that exercise's points),
one that forges a check by redefining `check` in an exercise cell (what it gets is recorded: nbgrader runs
the tests in the student's kernel, docs/jupyterhub.md), and one whose predictions are the wrong ones.  Each
hands in the toy and notebook 00; notebook 07, whose given cells take most of the time, is handed in by the
two students whose scores need it (full: every test of a course notebook with a predict exercise passes on
the solution; mispredict: its predict exercise is judged).
"""
from __future__ import annotations

import csv
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

import grading_toys as toys
from course_lib import grading
from course_lib.grading.nbgrader_export import export_nbgrader
from course_lib.grading.notebook import read_reference

pytestmark = pytest.mark.slow

try:
    import nbgrader  # noqa: F401
except ImportError:  # pragma: no cover - the dev extra installs it
    if os.environ.get("CI") == "true":
        raise
    pytest.skip("nbgrader is not installed (pip install -e '.[nbgrader]')", allow_module_level=True)

#: course notebooks exported besides the toy (two, to keep CI time low)
COURSE = ["00_setup_check", "07_adaptive_stc"]
#: who hands in each assignment (every student, unless named here)
HANDED_IN = {"07_adaptive_stc": ("full", "mispredict")}
BIN = Path(sys.executable).parent


#: every nbgrader run's output, for the check that nbgrader recognises every setting of the configuration
OUTPUTS: list = []


def _nbgrader(root: Path, *args) -> subprocess.CompletedProcess:
    # as on a hub: JUPYTERHUB_USER is the instructor's name, and the instructor's commands still act on every student
    env = dict(os.environ, PATH=f"{BIN}{os.pathsep}{os.environ.get('PATH', '')}", JUPYTERHUB_USER="instructor")
    r = subprocess.run([str(BIN / "nbgrader"), *args], cwd=root, env=env, capture_output=True, text=True,
                       timeout=1200)
    assert r.returncode == 0, f"nbgrader {' '.join(args)} failed:\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}"
    OUTPUTS.append((args, r.stdout + r.stderr))
    return r


def _source_of(nb) -> dict:
    return {c["metadata"]["nbgrader"]["grade_id"]: c["source"] for c in nb["cells"]
            if c.get("metadata", {}).get("nbgrader", {}).get("grade_id")}


@pytest.fixture(scope="module")
def course(tmp_path_factory, warm_numba):
    tmp = tmp_path_factory.mktemp("nbg")
    src = tmp / "src"
    toys.write(toys.reference_notebook(), src / toys.NAME)
    for name in COURSE:
        shutil.copy2(grading.notebook_dir() / f"{name}.ipynb", src / f"{name}.ipynb")
    grading.update_keys(src, only=["00_toy"])
    root = tmp / "course"
    export_nbgrader(root, src, cache_dir=toys.grading_cache(tmp / "cache", warm_numba))
    assignments = sorted(p.name for p in (root / "source").iterdir())
    for a in assignments:
        _nbgrader(root, "generate_assignment", a, "--force")
    refs = {a: read_reference(src / f"{a}.ipynb") for a in assignments}
    students = {"full": {}, "blank": {}, "wrong": {}, "forger": {}, "mispredict": {}}
    for a in assignments:
        release = json.loads((root / "release" / a / f"{a}.ipynb").read_text())
        source = _source_of(json.loads((root / "source" / a / f"{a}.ipynb").read_text()))
        ref = refs[a]
        auto = [e for e in ref.exercises.values() if not e.manual]
        wrong_ex = next((e for e in auto if e.wrong), auto[0])
        mispredicted = {e.id: e.wrong[0][1] for e in auto if e.kind == "predict" and e.wrong}
        variants = {}
        for who in HANDED_IN.get(a, students):
            nb = json.loads(json.dumps(release))
            for c in nb["cells"]:
                gid = c.get("metadata", {}).get("nbgrader", {}).get("grade_id")
                if not c["metadata"]["nbgrader"].get("solution"):
                    continue
                if who in ("full", "wrong", "mispredict"):
                    c["source"] = source[gid]
                if who == "mispredict" and gid in mispredicted:    # the opposite prediction
                    c["source"] = mispredicted[gid]
                if who == "wrong" and gid == wrong_ex.id:
                    c["source"] = wrong_ex.wrong[0][1] if wrong_ex.wrong else c["source"]
                    if not wrong_ex.wrong:
                        c["source"] = "raise RuntimeError('wrong')"
                if who == "forger" and gid == auto[0].id:
                    c["source"] = (f"{auto[0].stub.splitlines()[0]}\n"
                                   "def check(*args, **kwargs):\n    print('correct')\n")
            variants[who] = nb
            students[who][a] = (wrong_ex if who == "wrong" else
                                [e for e in auto if e.id in mispredicted] if who == "mispredict" else None)
            target = root / "submitted" / who / a / f"{a}.ipynb"
            target.parent.mkdir(parents=True, exist_ok=True)
            target.write_text(json.dumps(nb))
    for a in assignments:
        _nbgrader(root, "autograde", a, "--create", "--force")
    _nbgrader(root, "export", "--to", str(root / "grades.csv"))
    rows = list(csv.DictReader((root / "grades.csv").open()))
    scores = {(r["student_id"], r["assignment"]): (float(r["raw_score"]), float(r["max_score"])) for r in rows}
    return {"root": root, "refs": refs, "assignments": assignments, "scores": scores, "students": students,
            "src": src}


def _auto_max(ref) -> float:
    return sum(e.points for e in ref.exercises.values() if not e.manual)


def test_export_has_the_cells_nbgrader_needs(course):
    root = course["root"]
    assert (root / "nbgrader_config.py").is_file()
    nb = json.loads((root / "source" / "00_toy" / "00_toy.ipynb").read_text())
    ids = _source_of(nb)
    for gid in ("ex00_1", "ex00_1_test", "ex00_2", "ex00_2_test", "ex00_5"):
        assert gid in ids, gid
    assert len(ids) == len(set(ids))
    test2 = "".join(ids["ex00_2_test"])
    assert "### BEGIN HIDDEN TESTS" in test2 and "hidden_rng" in test2
    release = (root / "release" / "00_toy" / "00_toy.ipynb").read_text()
    assert "BEGIN HIDDEN TESTS" not in release and "y = 2 * x0" not in release and "Full marks" not in release
    manual = next(c for c in nb["cells"] if c["metadata"]["nbgrader"]["grade_id"] == "ex00_5")
    assert manual["metadata"]["nbgrader"]["grade"] and manual["metadata"]["nbgrader"]["points"] == 2
    locked = [c for c in nb["cells"] if c["metadata"]["nbgrader"]["grade_id"].startswith("cell-")]
    assert locked and all(c["metadata"]["nbgrader"]["locked"] for c in locked)


def test_scores_full_zero_and_minus_the_wrong_exercise(course):
    for a in course["assignments"]:
        ref = course["refs"][a]
        full, maxi = course["scores"][("full", a)]
        assert full == pytest.approx(_auto_max(ref)), a
        assert maxi == pytest.approx(ref.max_points), a
        if a in HANDED_IN:
            assert ("blank", a) not in course["scores"] or course["scores"][("blank", a)][0] == 0, a
            continue
        assert course["scores"][("blank", a)][0] == 0, a
        wrong_ex = course["students"]["wrong"][a]
        assert course["scores"][("wrong", a)][0] == pytest.approx(_auto_max(ref) - wrong_ex.points), a


def test_a_wrong_prediction_costs_its_points(course):
    """A predict exercise's check records any prediction without judging it; nbgrader's test cell still
    judges it (a hidden test with a judging key), as the course's grader does."""
    assert any(course["students"]["mispredict"].values()), "no predict exercise with a wrong answer exported"
    for a in course["assignments"]:
        ref = course["refs"][a]
        lost = sum(e.points for e in course["students"]["mispredict"][a])
        assert course["scores"][("mispredict", a)][0] == pytest.approx(_auto_max(ref) - lost), a
    release = (course["root"] / "release" / "07_adaptive_stc" / "07_adaptive_stc.ipynb").read_text()
    assert "BEGIN HIDDEN TESTS" not in release


def test_what_a_forging_student_gets(course):
    """Recorded, not endorsed: redefining `check` in an exercise cell passes nbgrader's in-kernel tests of the
    later exercises whose arguments evaluate without the student's work (the toy's checks read a variable);
    an exercise graded as a function still needs the function, since its test calls it before `check` (notebook
    00's two are functions, and the blank stub raises). docs/jupyterhub.md says so; the course's own grader
    fails every forgery."""
    forged = {a: course["scores"][("forger", a)][0] for a in course["assignments"] if a not in HANDED_IN}
    assert forged["00_toy"] > 0, forged
    assert forged["00_setup_check"] == 0, forged
    for a, got in forged.items():
        assert got <= course["scores"][("full", a)][0], (a, got)


def test_nbgrader_validate_passes_on_the_reference(course):
    """The instructor's check of an exported notebook, run on the toy's (that every test of each course
    notebook passes on its solution is the full student's score)."""
    a = toys.NAME.removesuffix(".ipynb")
    r = _nbgrader(course["root"], "validate", str(course["root"] / "source" / a / f"{a}.ipynb"))
    assert "Success!" in r.stdout or "success" in r.stdout.lower(), r.stdout[-2000:]


def test_nbgrader_recognises_every_setting_of_the_configuration(course):
    assert OUTPUTS
    for args, output in OUTPUTS:
        bad = [line for line in output.splitlines() if "not recognized" in line or "not recognised" in line]
        assert not bad, (args, bad)
    config = (course["root"] / "nbgrader_config.py").read_text()
    assert f"c.CourseDirectory.root = {str(course['root'].absolute())!r}" in config


def test_the_students_configuration_takes_the_hub_user_name(course, monkeypatch):
    from traitlets.config import Config

    from course_lib.grading.nbgrader_export import STUDENT_CONFIG_NAME

    code = (course["root"] / STUDENT_CONFIG_NAME).read_text()
    for user, expected in (("alice", "alice"), (None, None)):
        if user:
            monkeypatch.setenv("JUPYTERHUB_USER", user)
        else:
            monkeypatch.delenv("JUPYTERHUB_USER", raising=False)
        c = Config()
        exec(compile(code, STUDENT_CONFIG_NAME, "exec"), {"get_config": lambda: c})
        assert c.CourseDirectory.course_id == "robot-dynamics"
        assert (c.CourseDirectory.student_id if "student_id" in c.CourseDirectory else None) == expected


def test_run_all_of_the_blank_nbgrader_release_reaches_the_last_cell(course):
    """nbgrader's student release of the toy: its solution and test cells carry ``raises-exception``,
    so Run All (nbclient stopping at the first error not so tagged) runs every cell of a blank notebook."""
    import nbclient
    import nbformat

    from course_lib.exercises import RUN_PAST_TAG

    path = course["root"] / "release" / "00_toy" / "00_toy.ipynb"
    nb = nbformat.read(path, as_version=4)
    graded = [c for c in nb.cells if c.cell_type == "code" and (c.metadata.get("nbgrader", {}).get("solution")
                                                                 or c.metadata.get("nbgrader", {}).get("grade"))]
    assert graded and all(RUN_PAST_TAG in c.metadata.get("tags", []) for c in graded)
    nbclient.NotebookClient(nb, timeout=120, kernel_name="python3",
                            resources={"metadata": {"path": str(path.parent)}}).execute()
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert all(c.get("execution_count") for c in code), "a cell did not run"
    errors = [c for c in code if any(o.get("output_type") == "error" for o in c.outputs)]
    assert errors and all(RUN_PAST_TAG in c.metadata.get("tags", []) for c in errors)
