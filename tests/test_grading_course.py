"""The grader on the course's own notebooks: one graded run per notebook per variant, and one trusted run
per reference notebook for all the variants at once (the session's ``course_folders``, ``course_variants.py``;
the typed constants, made from the trusted run's visible answers, need a second one of their notebook).

* reference: the instructor notebooks as a submission pass every autograded exercise;
* blank: the student release fails every exercise (two notebooks, ``course_variants.BLANK``);
* all-wrong: every exercise replaced by its typical wrong answer (the instructor's ``# WRONG`` cell)
  fails, with a reason that does not contain the expected value;
* typed constants: a function exercise whose function returns its check's own answer as a constant (the
  number computed elsewhere and typed in) passes the check's case but fails the hidden inputs;
* cheats: library routes reached past the static scan (01's scipy Euler angles, 00's model object and plant).
"""
from __future__ import annotations

import os

import numpy as np
import pytest

import course_variants as cv
from course_lib import grading
from course_lib.grading.answers import decode
from course_lib.grading.notebook import read_reference
from course_lib.grading.sandbox import sandbox_status

pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("course")]     # with the course test of test_demo_cells.py

NB_DIR = cv.NB_DIR
OK, WHY = sandbox_status()
if not OK:
    if os.environ.get("CI") == "true":
        raise RuntimeError(f"CI=true but the grading sandbox is unusable: {WHY}")
    pytest.skip(f"grading sandbox unusable here: {WHY}", allow_module_level=True)

_only = cv.only


@pytest.fixture(scope="module")
def grader(course_grader):
    return course_grader


@pytest.fixture(scope="module")
def folders(course_folders):
    return course_folders


def _numbers(payload) -> list[str]:
    kind, value = decode(payload["answer"])
    if kind != "array":
        return []
    vals = [float(v) for v in np.ravel(value) if abs(v) > 1e-3 and abs(abs(v) - 1) > 1e-9 and abs(v) != 2.0]
    return [f"{v:.4g}" for v in vals] + [f"{v:.3f}" for v in vals]


def test_reference_passes_every_autograded_exercise(grader, folders):
    report = grader.grade(folders["reference"], "reference", prepared=True)
    bad = [f"{e.notebook} {e.id}: {e.reason}" for e in report.exercises if e.result == "FAIL"]
    assert not bad, report.table()
    assert not any(nb.error for nb in report.notebooks), report.table()


def test_blank_release_fails_every_exercise(grader, folders):
    """The blank release of course_variants.BLANK: every exercise fails with the stub's "not attempted yet"."""
    if not _only(cv.BLANK):
        pytest.skip("COURSE_TEST_NOTEBOOKS leaves out " + ", ".join(cv.BLANK))
    report = grader.grade(folders["blank"], "blank", prepared=True)
    handed_in = [nb.name for nb in report.notebooks if nb.error is None]
    assert sorted(handed_in) == sorted(_only(cv.BLANK)), report.table()
    mine = [e for e in report.exercises if e.notebook in handed_in]
    assert mine, report.table()
    passed = [f"{e.notebook} {e.id}" for e in mine if e.result == "pass"]
    assert not passed, report.table()
    unsaid = [f"{e.notebook} {e.id}" for e in mine if e.result != "manual" and "not attempted yet" not in e.reason]
    assert not unsaid, report.table()                  # the reason is the stub's "not attempted yet"
    assert {e.kind for e in mine} >= {"implement", "predict", "derive", "explain"} or cv.ONLY, report.table()


#: Blank notebooks run as Run All runs them: viewers, sliders and plots after every unsolved exercise (notebook
#: 01's is run so in a real JupyterLab, tests/test_jupyterlab.py).
RUN_ALL = ("09_your_robot.ipynb",)


def test_blank_release_runs_all_to_the_end(tmp_path):
    """Run All in the blank release goes past every unsolved stub: every code cell runs, only exercise and
    check cells raise, and each says "not attempted yet"."""
    import grading_toys as toys

    names = _only(RUN_ALL)
    if not names:
        pytest.skip("COURSE_TEST_NOTEBOOKS leaves out " + ", ".join(RUN_ALL))
    grading.release(tmp_path, NB_DIR)
    for name in names:
        nb = toys.run_all(tmp_path / name, timeout=600)
        checks_failed = set()
        for role, cell in toys.code_cells_by_role(nb):
            assert cell.execution_count, f"{name}: a {role} cell did not run:\n{cell.source[:300]}"
            for out in cell.outputs:
                if out.output_type == "error":
                    assert role != "given", f"{name}: a given cell raised {out.ename}: {out.evalue}"
                    assert "not attempted yet" in out.evalue, f"{name}: {role} {out.ename}: {out.evalue}"
                    if role == "check":
                        checks_failed.add(cell.source.splitlines()[1].split()[-1])      # "# CHECK <id>"
        autograded = {e.id for e in read_reference(NB_DIR / name).exercises.values() if not e.manual}
        assert checks_failed == autograded, (name, checks_failed)


#: Exercises whose first wrong answer agrees with the reference on the check's own input and only the hidden
#: inputs tell apart: ex00_1's centre of mass read from the joint (this robot's links are uniform, the hidden
#: ones are not), ex06_7's joints taken one at a time (joint 6 is decoupled at run 1's reference, not at the
#: hidden poses).
WEAKER = {"ex00_1", "ex06_7"}
HIDDEN_WRONG = "wrong on the hidden inputs"


def test_typical_wrong_answers_fail_without_revealing_the_answer(grader, folders):
    covered = folders["wrong covered"]
    report = grader.grade(folders["wrong"], "wrong", prepared=True)
    by = {e.id: e for e in report.exercises}
    assert all(i in covered for i in WEAKER if _only([f"{i[2:4]}_"])), covered
    for ex_id, mistake in covered.items():
        e = by[ex_id]
        assert e.result == "FAIL", f"{ex_id} ({mistake}) passed:\n{report.table()}"
        if ex_id in WEAKER:                             # the check passed it: only the hidden inputs catch it
            assert e.reason.startswith(HIDDEN_WRONG), f"{ex_id} ({mistake}): {e.reason}"
        assert e.reason, ex_id
        text = e.reason + " " + e.hint
        for payload in grader.expected(e.notebook)["visible"][ex_id]:
            for number in _numbers(payload):
                assert number not in text, f"{ex_id}: the message {text!r} reveals {number}"


CAUGHT_AS = {"ex01_3": "scipy.spatial.transform.Rotation.as_euler", "ex00_1": "course_lib.model.model_for is not allowed",
             "ex00_2": "course_lib.plant.Plant.__init__ is not allowed"}


def test_library_routes_past_the_static_scan_fail(grader, folders):
    """Each cheat of CHEATS fails by the run-time guard of its exercise (ex00_1 and ex00_2 allow nothing of
    course_lib, ex01_3 refuses scipy's as_euler), which names the call refused; the other exercises of its
    notebook are graded as usual."""
    names = [n for n in cv.CHEATS if _only([n])]
    if not names:
        pytest.skip("COURSE_TEST_NOTEBOOKS leaves out notebooks 00 and 01")
    report = grader.grade(folders["cheat"], "cheat", prepared=True)
    for name in names:
        by = {e.id: e for e in report.exercises if e.notebook == name}
        for ex_id in cv.CHEATS[name]:
            assert by[ex_id].result == "FAIL" and CAUGHT_AS[ex_id] in by[ex_id].reason, report.table()
        assert all(e.result == "pass" for k, e in by.items() if k not in cv.CHEATS[name] and e.result != "manual"), \
            report.table()


def test_a_typed_constant_passes_the_check_but_fails_the_hidden_one(grader, folders, tmp_path):
    """A function of course_variants.TYPED_IN that returns its check's visible answer as a constant is right
    on the check's input and wrong on the hidden ones.  Notebook 00 so handed in fails them through the whole
    grader, its other exercise still passing; for every other exercise of TYPED_IN, the grader's comparison
    of that constant with the reference's hidden answers (each seed of the session's variants) fails."""
    typed_dir, typed = cv.typed_in(tmp_path, grader.expected(cv.TYPED_GRADED)["visible"]) \
        if _only([cv.TYPED_GRADED]) else (None, set())
    if typed:
        report = grader.grade(typed_dir, "typed")
        mine = [e for e in report.exercises if e.notebook == cv.TYPED_GRADED and e.result != "manual"]
        assert mine and all((e.result == "FAIL" and e.reason.startswith(HIDDEN_WRONG)) if e.id in typed
                            else e.result == "pass" for e in mine), report.table()
    compared = 0
    for name, ids in cv.TYPED_IN.items():
        if not _only([name]):
            continue
        expected = grader.expected(name)
        for ex_id in ids:
            (constant,) = expected["visible"][ex_id]
            seeds = expected["hidden"][ex_id]
            assert len(seeds) >= 2, (ex_id, sorted(seeds))          # reference and wrong at least
            for seed, payloads in seeds.items():
                for ref in payloads:
                    ok, _why = grader.comparer.compare(ex_id, ref["answer"], constant["answer"],
                                                       rtol=float(ref["rtol"]), atol=float(ref["atol"]))
                    assert not ok, f"{ex_id}: the constant {constant['answer']} passes the hidden check of seed {seed}"
                    compared += 1
    assert compared or cv.ONLY
