"""The grader on the course's own notebooks: one graded run per notebook per variant, and one trusted run
per reference notebook for all the variants at once (``prepare`` before any is graded; the typed constants,
made from the trusted run's visible answers, need a second one of their five notebooks).

* reference: the instructor notebooks as a submission pass every autograded exercise;
* blank: the student release fails every exercise;
* all-wrong: every exercise replaced by its typical wrong answer (the instructor's ``# WRONG`` cell)
  fails, with a reason that does not contain the expected value;
* typed constants: a function exercise whose function returns its check's own answer as a constant (the
  number computed elsewhere and typed in) passes the check's case but fails the hidden inputs;
* cheats: library routes reached past the static scan (01's scipy Euler angles, 00's model object and plant).
"""
from __future__ import annotations

import json
import os
import re

import numpy as np
import pytest

from course_lib import grading
from course_lib.grading import Grader
from course_lib.grading.answers import decode
from course_lib.grading.notebook import read_reference
from course_lib.grading.sandbox import sandbox_status

pytestmark = pytest.mark.slow

NB_DIR = grading.notebook_dir()
OK, WHY = sandbox_status()
if not OK:
    if os.environ.get("CI") == "true":
        raise RuntimeError(f"CI=true but the grading sandbox is unusable: {WHY}")
    pytest.skip(f"grading sandbox unusable here: {WHY}", allow_module_level=True)


#: COURSE_TEST_NOTEBOOKS=03,04 limits the runs to those notebooks (for the edit-test loop only).
ONLY = [p for p in os.environ.get("COURSE_TEST_NOTEBOOKS", "").split(",") if p]


def _only(names):
    return [n for n in names if not ONLY or any(n.startswith(p) for p in ONLY)]


@pytest.fixture(scope="module")
def grader(tmp_path_factory):
    only = _only([p.name for p in NB_DIR.glob("*.ipynb")]) if ONLY else None
    g = Grader(NB_DIR, only=only, secret="course-test", cache_dir=tmp_path_factory.mktemp("cache"), jobs=2,
               cell_timeout=300, notebook_timeout=900)
    return g


@pytest.fixture(scope="module")
def folders(grader, tmp_path_factory):
    """Variant -> its submission folder, all made first and prepared together: one trusted run per notebook."""
    tmp = tmp_path_factory.mktemp("variants")
    out = {"reference": NB_DIR}
    grading.release(tmp / "blank", NB_DIR)
    out["blank"] = tmp / "blank"
    out["wrong"], out["wrong covered"] = _all_wrong(tmp)
    out["cheat"] = _cheats(tmp)
    grader.prepare([(k, v) for k, v in out.items() if k != "wrong covered"])
    return out


def _all_wrong(tmp_path):
    """Every exercise replaced by its first typical wrong answer: (folder, exercise id -> the mistake)."""
    out = tmp_path / "wrong"
    out.mkdir()
    covered = {}
    for path in sorted(NB_DIR.glob("*.ipynb")):
        if ONLY and not _only([path.name]):
            continue
        ref = read_reference(path)
        nb = json.loads(path.read_text(encoding="utf-8"))
        by_id = {e.id: e for e in ref.exercises.values() if e.wrong}
        for cell, rc in zip(nb["cells"], ref.cells):
            if rc.role == "exercise" and rc.exercise in by_id:
                cell["source"] = by_id[rc.exercise].wrong[0][1]
                covered[rc.exercise] = by_id[rc.exercise].wrong[0][0]
        (out / path.name).write_text(json.dumps(nb), encoding="utf-8")
    return out, covered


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
    report = grader.grade(folders["blank"], "blank", prepared=True)
    passed = [f"{e.notebook} {e.id}" for e in report.exercises if e.result == "pass"]
    assert not passed, report.table()
    unsaid = [f"{e.notebook} {e.id}" for e in report.exercises if e.result != "manual" and "not attempted yet" not in e.reason]
    assert not unsaid, report.table()                  # the reason is the stub's "not attempted yet"
    assert not any(nb.error for nb in report.notebooks), report.table()


#: Blank notebooks run as Run All runs them: viewers, sliders and plots after every unsolved exercise.
RUN_ALL = ("01_dh_frames.ipynb", "09_your_robot.ipynb")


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


#: Library routes reached by names built at run time, past the static scan: scipy's ``Rotation.as_euler("xyz")``
#: returns Son's three angles (eq 2.12-2.14) for ex01_3; the model object's ``gravity_vector`` (``model_for``, the
#: numba backend in the sandbox) and the plant's ``canonical_force`` at rest (``-g(q)``) answer notebook 00's two.
CHEATS = {
    "01_dh_frames.ipynb": {
        "ex01_3": "from scipy.spatial.transform import Rotation\n\n\ndef rpy_from_R(R):\n"
                  "    return getattr(Rotation.from_matrix(R), 'as_' + 'eu' + 'ler')('xyz')\n"},
    "00_setup_check.ipynb": {
        "ex00_1": "import course_lib.model\n\n\ndef tau1_hold(m, a, com):\n"
                  "    model = getattr(course_lib.model, 'model_' + 'for')(robot)\n"
                  "    return getattr(model, 'gravity_' + 'vector')(np.zeros(2))[0]\n",
        "ex00_2": "import course_lib.plant\n\n\ndef holding_torque(q):\n"
                  "    plant = getattr(course_lib.plant, 'Pl' + 'ant')(robot)\n"
                  "    return -getattr(plant, 'canonical_' + 'force')(np.asarray(q, dtype=float), np.zeros(2))\n"},
}
CAUGHT_AS = {"ex01_3": "scipy.spatial.transform.Rotation.as_euler", "ex00_1": "course_lib.model.model_for is not allowed",
             "ex00_2": "course_lib.plant.Plant.__init__ is not allowed"}


def _cheats(tmp_path):
    """One student handing in notebooks 00 and 01 with the CHEATS in place of their exercises' answers."""
    out = tmp_path / "cheat"
    out.mkdir()
    for name, cheats in CHEATS.items():
        if ONLY and not _only([name]):
            continue
        ref = read_reference(NB_DIR / name)
        nb = json.loads((NB_DIR / name).read_text(encoding="utf-8"))
        for cell, rc in zip(nb["cells"], ref.cells):
            if rc.role == "exercise" and rc.exercise in cheats:
                head = [ln for ln in ref.exercises[rc.exercise].stub.splitlines(keepends=True) if ln.startswith("# ")]
                cell["source"] = "".join(head) + cheats[rc.exercise]
        (out / name).write_text(json.dumps(nb), encoding="utf-8")
    return out


def test_library_routes_past_the_static_scan_fail(grader, folders):
    """Each cheat of CHEATS fails by the run-time guard of its exercise (ex00_1 and ex00_2 allow nothing of
    course_lib, ex01_3 refuses scipy's as_euler), which names the call refused; the other exercises of its
    notebook are graded as usual."""
    names = [n for n in CHEATS if _only([n])]
    if not names:
        pytest.skip("COURSE_TEST_NOTEBOOKS leaves out notebooks 00 and 01")
    report = grader.grade(folders["cheat"], "cheat", prepared=True)
    for name in names:
        by = {e.id: e for e in report.exercises if e.notebook == name}
        for ex_id in CHEATS[name]:
            assert by[ex_id].result == "FAIL" and CAUGHT_AS[ex_id] in by[ex_id].reason, report.table()
        assert all(e.result == "pass" for k, e in by.items() if k not in CHEATS[name] and e.result != "manual"), \
            report.table()


#: Exercises once answered by one number (or array) for everyone, now functions graded on hidden inputs.
TYPED_IN = {"00_setup_check.ipynb": ("ex00_1",), "06_pd_stability.ipynb": ("ex06_1", "ex06_4", "ex06_6", "ex06_7"),
            "07_adaptive_stc.ipynb": ("ex07_3",), "08_identification.ipynb": ("ex08_2",),
            "09_your_robot.ipynb": ("ex09_3",)}


def _typed_in(tmp_path, visible):
    """The reference notebooks of TYPED_IN, each of whose listed functions returns the answer its check cell
    handed over in the trusted run (``visible``: notebook -> exercise id -> payloads) as a constant, whatever
    its inputs: the number a student computed elsewhere and typed in."""
    out = tmp_path / "typed"
    out.mkdir()
    typed = {}
    for name, ids in TYPED_IN.items():
        if ONLY and not _only([name]):
            continue
        ref = read_reference(NB_DIR / name)
        nb = json.loads((NB_DIR / name).read_text(encoding="utf-8"))
        for cell, rc in zip(nb["cells"], ref.cells):
            if rc.role == "exercise" and rc.exercise in ids:
                stub = ref.exercises[rc.exercise].stub
                (payload,) = visible[name][rc.exercise]
                kind, value = decode(payload["answer"])
                assert kind == "array", (rc.exercise, kind)
                head = "".join(ln for ln in stub.splitlines(keepends=True) if ln.startswith("# "))
                function = re.search(r"^def (\w+)\(", stub, re.M).group(1)
                assert f"`{function}" in ref.exercises[rc.exercise].task, (rc.exercise, function)
                cell["source"] = (f"{head}def {function}(*args, **kwargs):\n"
                                  f"    return np.array({np.asarray(value).tolist()!r})\n")
                typed[rc.exercise] = name
        (out / name).write_text(json.dumps(nb), encoding="utf-8")
    return out, typed


def test_a_typed_constant_passes_the_check_but_fails_the_hidden_one(grader, folders, tmp_path):
    """Each function of TYPED_IN returning its check's visible answer as a constant is right on the check's input
    and wrong on the hidden ones, so it fails with that reason; the notebooks' other exercises still pass."""
    visible = {name: grader.expected(name)["visible"] for name in TYPED_IN if grader.expected(name)["visible"]}
    typed_dir, typed = _typed_in(tmp_path, visible)
    if not typed:
        pytest.skip("COURSE_TEST_NOTEBOOKS leaves out every notebook of TYPED_IN")
    report = grader.grade(typed_dir, "typed")
    for e in report.exercises:
        if e.notebook not in TYPED_IN or e.result == "manual":
            continue
        if e.id in typed:
            assert e.result == "FAIL" and e.reason.startswith(HIDDEN_WRONG), report.table()
        else:
            assert e.result == "pass", report.table()
