"""The grader on the course's own notebooks: one graded run per notebook per variant.

* reference: the instructor notebooks as a submission pass every autograded exercise;
* blank: the student release fails every exercise;
* all-wrong: every exercise replaced by its typical wrong answer (the instructor's ``# WRONG`` cell)
  fails, with a reason that does not contain the expected value;
* typed-in: a function that returns its check's visible answer as a constant (the number computed elsewhere
  and typed in) passes the self-check's case and fails the hidden inputs.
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


def _all_wrong(tmp_path):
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


def test_reference_passes_every_autograded_exercise(grader):
    report = grader.grade(NB_DIR, "reference", prepared=True)
    bad = [f"{e.notebook} {e.id}: {e.reason}" for e in report.exercises if e.result == "FAIL"]
    assert not bad, report.table()
    assert not any(nb.error for nb in report.notebooks), report.table()


def test_blank_release_fails_every_exercise(grader, tmp_path):
    grading.release(tmp_path / "blank", NB_DIR)
    report = grader.grade(tmp_path / "blank", "blank", prepared=True)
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


#: Exercises once answered by one number (or array) for everyone, now functions graded on hidden inputs.
TYPED_IN = {"07_adaptive_stc.ipynb": ("ex07_3",), "08_identification.ipynb": ("ex08_2",),
            "09_your_robot.ipynb": ("ex09_3",)}


def _typed_in(tmp_path, visible):
    """The reference notebooks of TYPED_IN, each of whose listed functions returns the answer its check cell
    handed over in the trusted run (``visible``: exercise id -> payloads) as a constant, whatever its inputs."""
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
                cell["source"] = (f"{head}def {function}(*args, **kwargs):\n"
                                  f"    return np.array({np.asarray(value).tolist()!r})\n")
                typed[rc.exercise] = name
        (out / name).write_text(json.dumps(nb), encoding="utf-8")
    return out, typed


def test_typical_wrong_answers_and_typed_in_numbers_fail_without_revealing_the_answer(grader, tmp_path):
    """Two students graded as one class (one trusted run per notebook for both): "wrong" hands in every
    exercise's typical wrong answer, "typed" the reference with each function of TYPED_IN returning its check's
    visible answer as a constant. Every wrong answer fails with a reason that does not contain the expected value;
    every constant passes the check's case and fails the hidden inputs, the rest of its notebook passing."""
    grader.prepare([("reference", NB_DIR)])          # the visible answers (a cache hit after the reference test)
    visible = {name: grader._expected[name]["visible"] for name in TYPED_IN if name in grader._expected}
    wrong_dir, covered = _all_wrong(tmp_path)
    typed_dir, typed = _typed_in(tmp_path, visible)
    grader.prepare([("wrong", wrong_dir), ("typed", typed_dir)])
    report = grader.grade(wrong_dir, "wrong", prepared=True)
    by = {e.id: e for e in report.exercises}
    for ex_id, mistake in covered.items():
        e = by[ex_id]
        assert e.result == "FAIL", f"{ex_id} ({mistake}) passed:\n{report.table()}"
        assert e.reason, ex_id
        text = e.reason + " " + e.hint
        for payload in grader._expected[e.notebook]["visible"][ex_id]:
            for number in _numbers(payload):
                assert number not in text, f"{ex_id}: the message {text!r} reveals {number}"
    if not typed:
        return
    report = grader.grade(typed_dir, "typed", prepared=True)
    for e in report.exercises:
        if e.notebook not in TYPED_IN or e.result == "manual":
            continue
        if e.id in typed:
            assert e.result == "FAIL" and "wrong on the hidden inputs" in e.reason, report.table()
        else:
            assert e.result == "pass", report.table()


def test_ex01_3_by_scipys_euler_angles_fails(grader, tmp_path):
    """scipy's ``Rotation.as_euler("xyz")`` returns Son's three angles (eq 2.12-2.14): reached by a name built
    at run time, past the static scan, the run-time guard of ex01_3's list still fails it; the notebook's
    other exercises are graded as usual."""
    if ONLY and not _only(["01_dh_frames.ipynb"]):
        pytest.skip("COURSE_TEST_NOTEBOOKS leaves out notebook 01")
    path = NB_DIR / "01_dh_frames.ipynb"
    ref = read_reference(path)
    nb = json.loads(path.read_text(encoding="utf-8"))
    cheat = (ref.exercises["ex01_3"].stub.split("def rpy_from_R")[0]
             + "from scipy.spatial.transform import Rotation\n\n\ndef rpy_from_R(R):\n"
             "    return getattr(Rotation.from_matrix(R), 'as_' + 'eu' + 'ler')('xyz')\n")
    for cell, rc in zip(nb["cells"], ref.cells):
        if rc.role == "exercise" and rc.exercise == "ex01_3":
            cell["source"] = cheat
    (tmp_path / "cheat").mkdir()
    (tmp_path / "cheat" / path.name).write_text(json.dumps(nb), encoding="utf-8")
    report = grader.grade(tmp_path / "cheat", "cheat", prepared=True)
    by = {e.id: e for e in report.exercises if e.notebook == path.name}
    assert by["ex01_3"].result == "FAIL" and "scipy.spatial.transform.Rotation.as_euler" in by["ex01_3"].reason, \
        report.table()
    assert all(e.result == "pass" for k, e in by.items() if k != "ex01_3" and e.result != "manual"), report.table()


def test_ex00_by_the_model_object_and_the_plant_fails(grader, tmp_path):
    """The model object's ``gravity_vector`` (``model_for(robot)``, the numba backend in the sandbox) and the
    plant's ``canonical_force`` at rest (``-g(q)``) answer notebook 00's two exercises; reached by names built at
    run time, past the static scan, the run-time guard of their lists fails both."""
    if ONLY and not _only(["00_setup_check.ipynb"]):
        pytest.skip("COURSE_TEST_NOTEBOOKS leaves out notebook 00")
    path = NB_DIR / "00_setup_check.ipynb"
    ref = read_reference(path)
    nb = json.loads(path.read_text(encoding="utf-8"))
    cheats = {
        "ex00_1": "import course_lib.model\n"
                  "tau1_hand = getattr(course_lib.model.model_for(robot), 'gravity_' + 'vector')(np.zeros(2))[0]\n",
        "ex00_2": "from course_lib.plant import Plant\n\n\ndef holding_torque(q):\n"
                  "    return -getattr(Plant(robot), 'canonical_' + 'force')(np.asarray(q, dtype=float), np.zeros(2))\n",
    }
    for cell, rc in zip(nb["cells"], ref.cells):
        if rc.role == "exercise" and rc.exercise in cheats:
            head = [ln for ln in ref.exercises[rc.exercise].stub.splitlines(keepends=True) if ln.startswith("# ")]
            cell["source"] = "".join(head) + cheats[rc.exercise]
    (tmp_path / "cheat").mkdir()
    (tmp_path / "cheat" / path.name).write_text(json.dumps(nb), encoding="utf-8")
    report = grader.grade(tmp_path / "cheat", "cheat", prepared=True)
    by = {e.id: e for e in report.exercises if e.notebook == path.name}
    for ex_id, name in (("ex00_1", "course_lib.model.NumbaModel.gravity_vector"),
                        ("ex00_2", "course_lib.plant.Plant.canonical_force")):
        assert by[ex_id].result == "FAIL" and name in by[ex_id].reason, report.table()
