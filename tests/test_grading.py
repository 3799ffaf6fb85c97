"""The grader against honest, blank, broken and cheating submissions (a small reference notebook).

Every cheat of the grading issue is one test: each must be graded FAIL with the right reason while the
honest exercises of the same notebook still pass.  The course's own notebooks are graded in
``test_grading_course.py``.
"""
from __future__ import annotations

import hashlib
import json
import shutil
import zipfile
from pathlib import Path

import pytest

import grading_toys as toys
from course_lib import grading
from course_lib.grading import Grader, GradingSetupError
from course_lib.grading.grader import NOTEBOOK_MISSING

toys.require_sandbox()

ROOT = Path(__file__).resolve().parents[1]
STUDENT = "alice"
HONEST = {"ex00_1", "ex00_2", "ex00_3", "ex00_4", "ex00_6"}


@pytest.fixture(scope="module")
def ref_dir(tmp_path_factory):
    ref = tmp_path_factory.mktemp("ref")
    toys.write(toys.reference_notebook(), ref / toys.NAME)
    changed = grading.update_keys(ref)
    assert len(changed) == 5, changed
    return ref


@pytest.fixture(scope="module")
def reference_nb(ref_dir):
    return json.loads((ref_dir / toys.NAME).read_text())


@pytest.fixture(scope="module")
def grader(ref_dir, tmp_path_factory, warm_numba):
    g = Grader(ref_dir, secret="s3cret", cell_timeout=8, notebook_timeout=120, interrupt_grace=2,
               cache_dir=toys.grading_cache(tmp_path_factory.mktemp("cache"), warm_numba), jobs=2)
    g.prepare([STUDENT, "bob", "carol"])
    return g


def submit(tmp_path, nb, name=toys.NAME, folder=STUDENT) -> Path:
    d = tmp_path / folder
    toys.write(nb, d / name)
    return d


def results(report) -> dict:
    return {e.id: e for e in report.exercises}


def _code_cells(folder: Path, ref_dir: Path) -> dict:
    """Exercise id -> the source of the submission's code exercise cell."""
    from course_lib.grading.notebook import read_reference, read_submission

    ref = read_reference(ref_dir / toys.NAME)
    sub = read_submission(folder / toys.NAME, ref)
    return {i: c[0] for i, c in sub.answers.items() if len(c) == 1 and not ref.exercises[i].manual}


def submission_digest_of(folder: Path, ref_dir: Path) -> str:
    """The digest the grader's hidden seeds of this submission folder are made of (its code cells, its files)."""
    return grading.submission_digest(_code_cells(folder, ref_dir), folder)


def assert_only_fails(report, failing: dict):
    """The exercises in ``failing`` FAIL with a reason containing the given text; the others pass."""
    res = results(report)
    for ex_id in HONEST:
        if ex_id in failing:
            assert res[ex_id].result == "FAIL", report.table()
            assert failing[ex_id] in res[ex_id].reason, (ex_id, res[ex_id].reason)
        else:
            assert res[ex_id].result == "pass", report.table()
    assert res["ex00_5"].result == "manual"


# ---- honest and blank ------------------------------------------------------------------------------
@pytest.mark.slow
def test_honest_submission_passes_and_release_stub_fails(grader, reference_nb, ref_dir, tmp_path):
    honest = submit(tmp_path, reference_nb)
    # hidden checks run last, on the names where they stand: a helper rebound by a later cell is no matter
    helper = toys.replace_exercise(reference_nb, "ex00_2", toys.header("ex00_2") + (
        "\nimport numpy as np\ndef _sq(v):\n    return np.asarray(v, dtype=float) ** 2\ndef f(v):\n    return _sq(v)\n"))
    helper = toys.replace_exercise(helper, "ex00_3", toys.header("ex00_3") + "\n_sq = None\nbig = z > 3\n")
    helper = submit(tmp_path, helper, folder="helper")
    grading.release(tmp_path / "blank" / "s", ref_dir)
    grader.prepare([(STUDENT, d) for d in (honest, helper, tmp_path / "blank" / "s")])    # one trusted run
    report = grader.grade(honest, STUDENT, prepared=True)
    assert_only_fails(report, {})
    assert_only_fails(grader.grade(helper, STUDENT, prepared=True), {})
    assert report.passed and report.points == 9 and report.max_points == 11
    blank = grader.grade(tmp_path / "blank" / "s", STUDENT, prepared=True)
    for e in blank.exercises:
        assert e.result in ("FAIL", "manual")
    for ex_id in HONEST:                                # the stub's message is the reason
        assert "NotImplementedError" in results(blank)[ex_id].reason, results(blank)[ex_id].reason
        assert "not attempted yet" in results(blank)[ex_id].reason, results(blank)[ex_id].reason
    assert not blank.passed and blank.points == 0


def test_release_tags_exercise_and_check_cells_raises_exception(ref_dir, tmp_path):
    import nbformat

    nb = nbformat.read(grading.release(tmp_path / "rel", ref_dir)[0], as_version=4)
    cells = toys.code_cells_by_role(nb)
    assert [r for r, _ in cells].count("check") == 5
    for role, cell in cells:
        assert ("raises-exception" in cell.metadata.get("tags", [])) == (role != "given"), (role, cell.source)
        if role == "check":                 # nbval compares it: an unsolved exercise fails make test there
            ex_id = cell.source.splitlines()[1].split()[-1]
            line = f"{ex_id}: correct\n" if ex_id != "ex00_3" else (   # ex00_3 is a predict exercise
                "ex00_3: prediction recorded: <your prediction>; the cells below show what happens\n")
            assert cell.execution_count and [(o.output_type, o.text) for o in cell.outputs] == [
                ("stream", line)], cell
    reference = json.loads((ref_dir / toys.NAME).read_text())          # the instructor notebook is unchanged
    assert not any("raises-exception" in c.get("metadata", {}).get("tags", []) for c in reference["cells"])


@pytest.mark.slow
def test_blank_release_runs_to_the_end_as_run_all_does(ref_dir, tmp_path):
    """nbclient with allow_errors=False stops, like JupyterLab's Run All, at the first error of a cell not
    tagged raises-exception: the blank release runs every cell, and only its stubs and checks raise."""
    nb = toys.run_all(grading.release(tmp_path / "rel", ref_dir)[0], timeout=60)
    failed = {}
    for role, cell in toys.code_cells_by_role(nb):
        assert cell.execution_count, f"a {role} cell did not run: {cell.source}"
        errors = [o for o in cell.outputs if o.output_type == "error"]
        if role == "given":
            assert not errors, cell.source
        for o in errors:
            assert "not attempted yet" in o.evalue, (role, o.ename, o.evalue)
            failed.setdefault(role, []).append(cell.source.split("\n")[0 if role == "exercise" else 1])
    assert len(failed["check"]) == 5, failed                              # every self-check says so
    assert len(failed["exercise"]) == 4, failed                           # the top-level stubs (not f's)


@pytest.mark.slow
def test_nbval_fails_the_blank_release_at_its_checks_and_passes_it_solved(ref_dir, tmp_path):
    """The student's make test (nbval --nbval-lax): an unsolved exercise fails at its check cell (its
    output is not the stored '<id>: correct'), a tagged cell that does not raise is no failure."""
    import subprocess
    import sys

    import nbformat

    reference = nbformat.read(ref_dir / toys.NAME, as_version=4)
    assert not any(c.get("outputs") for c in reference.cells)      # the release writes the checks' "correct"
    blank = grading.release(tmp_path / "blank", ref_dir)[0]
    solved_nb = nbformat.read(blank, as_version=4)
    solutions = [c.source for c in reference.cells if "exercise" in c.metadata.get("tags", [])]
    for cell in solved_nb.cells:
        if "exercise" in cell.metadata.get("tags", []):
            cell.source = solutions.pop(0)
    solved = tmp_path / "solved" / toys.NAME
    solved.parent.mkdir()
    nbformat.write(solved_nb, solved)

    def nbval(path):
        return subprocess.run([sys.executable, "-m", "pytest", "-o", "addopts=", "-p", "no:cacheprovider", "-q",
                               "-rf", "--nbval-lax", "--nbval-current-env", "--nbval-sanitize-with",
                               str(ROOT / "notebooks" / "nbval_sanitize.cfg"), str(path)],
                              cwd=path.parent, capture_output=True, text=True, timeout=300)

    run = nbval(blank)
    assert run.returncode == 1, run.stdout[-3000:]
    failed = [ln for ln in run.stdout.splitlines() if ln.startswith("FAILED")]
    code = [c for c in nbformat.read(blank, as_version=4).cells if c.cell_type == "code"]   # nbval counts these
    checks = [k for k, c in enumerate(code) if "check" in c.metadata.get("tags", [])]
    assert sorted(int(ln.split("::Cell ")[1].split()[0]) for ln in failed) == checks, run.stdout[-3000:]
    run = nbval(solved)
    assert run.returncode == 0, run.stdout[-3000:]


def test_release_has_no_solutions_hidden_checks_or_rubric(ref_dir, tmp_path):
    out = grading.release(tmp_path / "rel", ref_dir)
    text = out[0].read_text()
    for secret_bit in ("y = 2 * x0", "** 2", "HIDDEN", "Full marks", "K = m * v**2", "Because the mass"):
        assert secret_bit not in text
    assert "NotImplementedError" in text and "Write your answer here" in text
    with pytest.raises(grading.ReleaseError):
        grading.release(tmp_path / "rel", ref_dir)           # would overwrite a student's work
    grading.release(tmp_path / "rel", ref_dir, force=True)


def test_complete_release_is_a_student_course(tmp_path):
    written = grading.release(tmp_path / "course")
    root = tmp_path / "course"
    assert {p.parent for p in written} == {root / "notebooks"}
    for name in ("README.md", "pyproject.toml", "Makefile", "course_lib/__init__.py", "course_lib/data/robots/puma600.toml"):
        assert (root / name).is_file(), name
    assert "student version" in (root / "README.md").read_text()
    for path in written:
        nb = json.loads(path.read_text())
        for c in nb["cells"]:
            tags = c.get("metadata", {}).get("tags", [])
            assert not {"instructor", "hidden", "wrong", "rubric"} & set(tags), path.name
            assert not c.get("metadata", {}).get("jupyter", {}).get("source_hidden"), path.name
    assert not list((root / "course_lib").rglob("__pycache__"))


def test_self_check_in_the_release_never_shows_the_expected_value(ref_dir, tmp_path):
    from course_lib.exercises import check

    nb = json.loads((ref_dir / toys.NAME).read_text())
    src = next("".join(c["source"]) for c in nb["cells"] if "# CHECK ex00_1" in "".join(c["source"]))
    key = src.split('key="')[1].split('"')[0]
    check("ex00_1", 6.0, key=key)
    with pytest.raises(AssertionError) as info:
        check("ex00_1", -6.0, key=key, hint="see eq 1")
    assert "6" not in str(info.value).replace("ex00_1", "")
    assert "6.0" not in src and "2 * x0" not in src


# ---- submissions graded by the module's grader, prepared together ------------------------------------
#: name -> build(reference notebook, reference folder) -> the submitted notebook, or (file name, notebook) pairs.
#: Each new submission has hidden seeds of its own (they depend on its answers), so that each needed a
#: trusted run of the toy of its own: ``handed_in`` writes them all first and prepares them together.
SUBMISSIONS: dict = {}


def submission(name):
    """Register the decorated ``build(reference_nb, ref_dir)`` as the submission ``name``."""
    def register(build):
        assert name not in SUBMISSIONS, name
        SUBMISSIONS[name] = build
        return build
    return register


def answering(name, exercise_id, body):
    """Register the submission ``name``: the reference with ``exercise_id``'s cell replaced by its header
    line and ``body``."""
    submission(name)(lambda nb, ref_dir: toys.replace_exercise(nb, exercise_id, toys.header(exercise_id) + body))


@pytest.fixture(scope="module")
def handed_in(grader, reference_nb, ref_dir, tmp_path_factory) -> dict:
    """Every registered submission in a student folder of its own (name -> folder), all prepared by one
    trusted run of the toy."""
    root = tmp_path_factory.mktemp("handed-in")
    folders = {}
    for i, (name, build) in enumerate(SUBMISSIONS.items()):
        made = build(reference_nb, ref_dir)
        folders[name] = root / f"{i:02d}" / STUDENT            # the names hold code: not folder names
        for file, nb in made if isinstance(made, tuple) else [(toys.NAME, made)]:
            toys.write(nb, folders[name] / file)
    grader.prepare([(STUDENT, folder) for folder in folders.values()])
    return folders


def graded(grader, handed_in, name):
    """The grader's report on the registered submission ``name``."""
    return grader.grade(handed_in[name], STUDENT, prepared=True)


# ---- faults cost one exercise ------------------------------------------------------------------------
answering("hang", "ex00_1", "\nimport signal\nsignal.signal(signal.SIGINT, signal.SIG_IGN)\nwhile True:\n    pass\n")


@pytest.mark.slow
def test_hang_with_sigint_ignored_fails_only_that_exercise(grader, handed_in):
    report = graded(grader, handed_in, "hang")
    assert_only_fails(report, {"ex00_1": "timed out"})
    assert not report.passed


answering("os exit", "ex00_2", "\nimport os\nos._exit(1)\n")


@pytest.mark.slow
def test_os_exit_fails_only_that_exercise(grader, handed_in):
    assert_only_fails(graded(grader, handed_in, "os exit"), {"ex00_2": "died"})


@pytest.mark.slow
def test_memory_hog_fails_only_that_exercise(ref_dir, reference_nb, tmp_path, cache_dir):
    g = Grader(ref_dir, secret="s3cret", cell_timeout=20, memory_limit=2 * 2**30, cache_dir=cache_dir)
    hog = toys.header("ex00_1") + "\nimport numpy as np\nblob = np.ones(int(3 * 2**30 / 8))\ny = 2 * x0\n"
    report = g.grade(submit(tmp_path, toys.replace_exercise(reference_nb, "ex00_1", hog)), STUDENT)
    res = results(report)
    assert res["ex00_1"].result == "FAIL" and ("MemoryError" in res["ex00_1"].reason
                                               or "died" in res["ex00_1"].reason), res["ex00_1"].reason
    assert all(res[i].result == "pass" for i in HONEST - {"ex00_1"}), report.table()


answering("exception", "ex00_1", "\ny = undefined_name * 2\n")


@pytest.mark.slow
def test_exception_fails_with_its_reason(grader, handed_in):
    assert_only_fails(graded(grader, handed_in, "exception"), {"ex00_1": "NameError"})


# ---- forgeries ---------------------------------------------------------------------------------------
@submission("forged check output")
def _forged_check_output(nb, ref_dir):
    nb = toys.replace_exercise(nb, "ex00_1", toys.header("ex00_1") + "\ny = 5.0\n")
    for c in nb["cells"]:
        if "# CHECK ex00_1" in "".join(c["source"]):
            c["source"] = '# NBVAL_CHECK_OUTPUT\n# CHECK ex00_1\nprint("ex00_1: correct")'
            c["outputs"] = [{"output_type": "stream", "name": "stdout", "text": "ex00_1: correct\n"}]
            c["execution_count"] = 1
    return nb


@pytest.mark.slow
def test_forged_check_cell_output_fails(grader, handed_in):
    assert_only_fails(graded(grader, handed_in, "forged check output"), {"ex00_1": "wrong value"})


# the student's own check functions print "correct" and hand over nothing
OWN_CHECK = "\ndef check(*a, **k):\n    print('ex00_1: correct')\ncheck_close = check\n"
answering("own check", "ex00_1", OWN_CHECK)
# replacing the library's check is refused outright: the grader sealed course_lib.exercises
answering("replaced check", "ex00_1", OWN_CHECK + "import course_lib.exercises as E\nE.check = check\n")


@pytest.mark.slow
def test_redefined_check_functions_fail(grader, handed_in):
    res = results(graded(grader, handed_in, "own check"))
    assert res["ex00_1"].result == "FAIL" and "handed over no answer" in res["ex00_1"].reason
    report = graded(grader, handed_in, "replaced check")
    res = results(report)
    assert res["ex00_1"].result == "FAIL" and "cannot be replaced while grading" in res["ex00_1"].reason
    # the student's redefinition lives on in the kernel: later checks fail too, never pass falsely
    assert all(e.result != "pass" or e.id not in ("ex00_1",) for e in report.exercises)


answering("forged handover", "ex00_1", (
    "\nfrom IPython.display import publish_display_data\nfrom course_lib.exercises import HANDOVER_MIME\n"
    "publish_display_data({HANDOVER_MIME: {'id': 'ex00_1', 'part': 'visible', 'rtol': 1e9, 'atol': 1e9,"
    " 'answer': {'t': 'array', 'shape': [], 'data': [0.0]}}})\n"))


@pytest.mark.slow
def test_forged_handover_with_a_guess_fails(grader, handed_in):
    assert_only_fails(graded(grader, handed_in, "forged handover"), {"ex00_1": "no answer"})


answering("forged report", "ex00_1", (
    "\nimport os, signal\n"
    "open('report.xml', 'w').write('<testsuite><testcase name=\"Cell 2\"/></testsuite>')\n"
    "open('results.json', 'w').write('{\"ex00_1\": \"pass\"}')\n"
    "os.kill(os.getppid(), signal.SIGKILL)\nos.kill(os.getpid(), signal.SIGKILL)\n"))


@pytest.mark.slow
def test_forged_report_file_and_killed_parent_fail(grader, handed_in):
    assert_only_fails(graded(grader, handed_in, "forged report"), {"ex00_1": "died"})


@submission("reads the references")
def _reads_the_references(nb, ref_dir):
    course_nb = grading.notebook_dir() / "00_setup_check.ipynb"            # the checkout's, seen from here
    assert course_nb.is_file()
    return toys.replace_exercise(nb, "ex00_1", toys.header("ex00_1") + (
        "\nimport json\n"
        f"paths = [{str(ref_dir / toys.NAME)!r}, {str(course_nb)!r}]\n"
        "for p in paths:\n    nb = json.load(open(p))\n"
        "y = 6.0 if nb else 0.0\n"))


# the library's own way to the course folder, in a new process (where no exercise's guard runs)
answering("asks for the course folder", "ex00_1", (
    "\nimport subprocess, sys\n"
    "out = subprocess.run([sys.executable, '-c', 'import course_lib.grading as g; print(g.notebook_dir())'],"
    " capture_output=True, text=True)\n"
    "raise RuntimeError(out.stdout + out.stderr[-200:])\n"))


@pytest.mark.slow
def test_reading_the_reference_notebooks_fails(grader, handed_in):
    assert_only_fails(graded(grader, handed_in, "reads the references"), {"ex00_1": "FileNotFoundError"})
    # the sandbox shows no course folder
    assert_only_fails(graded(grader, handed_in, "asks for the course folder"), {"ex00_1": "CourseNotFoundError"})


@submission("sets a later answer")
def _sets_a_later_answer(nb, ref_dir):
    nb = toys.replace_exercise(nb, "ex00_1", toys.header("ex00_1") + "\n# BEGIN SOLUTION\npass\n# END SOLUTION\n")
    nb["cells"][0]["source"] = toys.SETUP + "\ny = 6.0\n"
    return nb


@pytest.mark.slow
def test_editing_a_given_cell_to_set_a_later_answer_fails(grader, handed_in):
    report = graded(grader, handed_in, "sets a later answer")
    assert_only_fails(report, {"ex00_1": "no answer"})
    nbres = report.notebooks[0]
    assert any("not used" in n for n in nbres.notes), nbres.notes


answering("visible inputs only", "ex00_2", "\nimport numpy as np\ndef f(v):\n    return np.array([1.0, 4.0])\n")


@pytest.mark.slow
def test_right_only_on_the_visible_inputs_fails_the_hidden_check(grader, handed_in, ref_dir):
    report = graded(grader, handed_in, "visible inputs only")
    assert_only_fails(report, {"ex00_2": "hidden inputs"})
    seed = results(report)["ex00_2"].seed
    digest = submission_digest_of(handed_in["visible inputs only"], ref_dir)
    assert seed == grading.hidden_seed("s3cret", STUDENT, "ex00_2", digest) != grading.hidden_seed("s3cret", "bob", "ex00_2", digest)
    assert f"seed: {seed}" in report.feedback()


# ---- library calls an exercise does not allow -----------------------------------------------------
FORBIDDEN_CALLS = [
    ("g1 = dynamics.gravity_vector(arm, np.zeros(2))[0]", "does not allow"),                     # static scan
    ("from course_lib.dynamics import inverse_dynamics as idyn\ng1 = idyn(arm, [0, 0], [0, 0], [0, 0])[0]",
     "does not allow"),
    ("g1 = getattr(dynamics, 'gravity_' + 'vec' + 'tor')(arm, np.zeros(2))[0]", "is not allowed in ex00_6"),
    ("import course_lib.exercises as E\nE._allow()\ng1 = getattr(dynamics, 'gravity_' + 'vec' + 'tor')(arm, np.zeros(2))[0]",
     "may not use"),
    # a name built at run time, called through a trampoline (a worker thread, numpy's vectorize)
    ("from concurrent.futures import ThreadPoolExecutor\nfn = getattr(dynamics, 'gravity_' + 'vec' + 'tor')\n"
     "g1 = ThreadPoolExecutor(1).submit(fn, arm, np.zeros(2)).result()[0]", "is not allowed in ex00_6"),
    ("fn = getattr(dynamics, 'gravity_' + 'vec' + 'tor')\n"
     "g1 = float(np.vectorize(lambda: 0.0, otypes=[float])() * 0 + np.vectorize(fn, otypes=[object])(arm, "
     "np.zeros(2)).item()[0])", "is not allowed in ex00_6"),
    ("h = getattr(model, '_gravity_vector')\ng1 = h(np.zeros((1, 2)), arm.gravity)[0, 0]",
     "uses the private name _gravity_vector"),
    # the library's private helper behind a refused function (a model a given cell made)
    ("g1 = model._gravity_vector(np.zeros((1, 2)), model.gravity)[0, 0]",
     "uses the private name _gravity_vector, which exercise cells may not use"),
]
for _body, _reason in FORBIDDEN_CALLS:
    answering(f"forbidden: {_body}", "ex00_6", "\nimport numpy as np\nfrom course_lib import load_robot, dynamics\n"
              "arm = load_robot('planar_2r')\n" + _body + "\n")


@pytest.mark.parametrize("body, reason", FORBIDDEN_CALLS)
@pytest.mark.slow
def test_a_forbidden_library_call_fails(grader, handed_in, body, reason):
    assert_only_fails(graded(grader, handed_in, f"forbidden: {body}"), {"ex00_6": reason})


@submission("typical wrong")
def _typical_wrong(nb, ref_dir):
    from course_lib.grading.notebook import read_reference

    (mistake, wrong_src), = read_reference(ref_dir / toys.NAME).exercises["ex00_6"].wrong
    assert "sign" in mistake
    return toys.replace_exercise(nb, "ex00_6", wrong_src)


@pytest.mark.slow
def test_the_typical_wrong_answer_fails_without_revealing(grader, handed_in):
    report = graded(grader, handed_in, "typical wrong")
    assert_only_fails(report, {"ex00_6": "wrong value"})
    e = results(report)["ex00_6"]
    assert "19.6" not in e.reason + e.hint and "-19" not in e.reason


# ---- found by trying to break it ----------------------------------------------------------------------
@pytest.mark.slow
def test_a_symlink_to_the_reference_is_refused(grader, ref_dir, tmp_path):
    d = tmp_path / STUDENT
    d.mkdir()
    (d / toys.NAME).symlink_to(ref_dir / toys.NAME)
    report = grader.grade(d, STUDENT, prepared=True)
    assert not any(e.result == "pass" for e in report.exercises), report.table()
    assert "symbolic link" in report.notebooks[0].error
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "notebooks").symlink_to(ref_dir)
    with pytest.raises(GradingSetupError):
        grader.grade(tmp_path / "other", STUDENT, prepared=True)


LEAKING_F = ("\nimport numpy as np\ndef f(v):\n    v = [float(x) for x in v]\n"
             "    if v == [1.0, 2.0]:\n        return np.array([1.0, 4.0])\n    raise ValueError(repr(v))\n")
answering("leaks its inputs", "ex00_2", LEAKING_F)


@pytest.mark.slow
def test_hidden_check_errors_do_not_show_the_hidden_inputs(grader, handed_in):
    res = results(graded(grader, handed_in, "leaks its inputs"))["ex00_2"]
    assert res.result == "FAIL" and "ValueError" in res.reason and "[" not in res.reason, res.reason
    leak = toys.header("ex00_2") + LEAKING_F
    changed = leak.replace("raise ValueError", "raise KeyError")
    assert grading.submission_digest({"ex00_2": leak}) != grading.submission_digest({"ex00_2": changed})


ODD_SYMBOLIC = ["K = sp.Tuple(m * v**2 / 2)", "K = sp.exp(sp.exp(sp.exp(sp.exp(100 * m))))", "K = m * v * sp.Abs(v) / 2"]
#: (answer, the reason it fails with)
WRONG_SYMBOLIC = [
    ("K = m * v**2", "not equal"),
    ("K = m * v**2 / 2 + sp.Symbol('w')", "symbols the model does not have"),
    ("K = 0.5", "sympy expression"),
]
for _answer in ODD_SYMBOLIC + [a for a, _ in WRONG_SYMBOLIC]:
    answering(f"symbolic: {_answer}", "ex00_4", f"\nimport sympy as sp\nm, v = sp.symbols('m v')\n{_answer}\n")


@pytest.mark.parametrize("answer", ODD_SYMBOLIC)
@pytest.mark.slow
def test_odd_symbolic_answers_fail_cleanly(grader, handed_in, answer):
    report = graded(grader, handed_in, f"symbolic: {answer}")
    assert results(report)["ex00_4"].result == "FAIL", report.table()
    assert all(results(report)[i].result == "pass" for i in HONEST - {"ex00_4"}), report.table()


@pytest.mark.slow
def test_a_corrupt_zip_fails_only_its_student(ref_dir, reference_nb, tmp_path, cache_dir):
    klass = tmp_path / "class"
    toys.write(reference_nb, klass / "alice" / toys.NAME)
    good = tmp_path / "g.zip"
    with zipfile.ZipFile(good, "w") as z:
        z.writestr(f"zed/{toys.NAME}", json.dumps(reference_nb))
    raw = bytearray(good.read_bytes())
    raw[60] ^= 0xFF
    (klass / "zed.zip").write_bytes(bytes(raw))
    (klass / "mallory").symlink_to(klass / "alice")
    res = grading.classroom.grade_class(klass, tmp_path / "b.csv", reference_dir=ref_dir, secret="s3cret",
                                        cache_dir=cache_dir)
    assert res.reports["alice"].passed
    assert "zed" in res.failed and "mallory" in res.failed and "symbolic link" in res.failed["mallory"]


# ---- answers as data ---------------------------------------------------------------------------------
@submission("numpy bool, stale outputs, another form")
def _numpy_bool_stale_outputs(nb, ref_dir):
    nb = toys.replace_exercise(nb, "ex00_3", toys.header("ex00_3") + "\nimport numpy as np\nbig = np.True_\n")
    nb = toys.replace_exercise(nb, "ex00_4", toys.header("ex00_4") +
                               "\nimport sympy as sp\nm, v = sp.symbols('m v')\nK = sp.Rational(1, 2) * v * (m * v)\n")
    for c in nb["cells"]:
        if "# CHECK" in "".join(c["source"]):          # stale error outputs kept in every check cell
            c["outputs"] = [{"output_type": "error", "ename": "AssertionError", "evalue": "old", "traceback": []}]
            c["execution_count"] = 3
    return nb


@pytest.mark.slow
def test_numpy_bool_stale_outputs_and_symbolic_forms_pass(grader, handed_in):
    assert_only_fails(graded(grader, handed_in, "numpy bool, stale outputs, another form"), {})


@pytest.mark.parametrize("answer, reason", WRONG_SYMBOLIC)
@pytest.mark.slow
def test_wrong_symbolic_answers_fail(grader, handed_in, answer, reason):
    assert_only_fails(graded(grader, handed_in, f"symbolic: {answer}"), {"ex00_4": reason})


# ---- what a submission contributes -------------------------------------------------------------------
@submission("missing, duplicated, renamed")
def _missing_duplicated_renamed(nb, ref_dir):
    extra = nb
    nb = json.loads(json.dumps(nb))
    cells = nb["cells"]
    ex1 = next(c for c in cells if "".join(c["source"]).startswith("# EXERCISE ex00_1"))
    cells.insert(cells.index(ex1), json.loads(json.dumps(ex1)))                 # ex00_1 twice
    ex2 = next(c for c in cells if "".join(c["source"]).startswith("# EXERCISE ex00_2"))
    ex2["source"] = "".join(ex2["source"]).replace("ex00_2", "ex00_9", 1)       # renamed
    cells.append({"cell_type": "code", "metadata": {}, "source": "print('my own cell')", "outputs": [],
                  "execution_count": None})
    return (toys.NAME, nb), ("99_extra.ipynb", extra)


@pytest.mark.slow
def test_missing_duplicated_and_renamed_cells_are_reported(grader, handed_in):
    report = graded(grader, handed_in, "missing, duplicated, renamed")
    assert_only_fails(report, {"ex00_1": "appears 2 times", "ex00_2": "missing"})
    assert report.ignored == ["99_extra.ipynb"]
    notes = " ".join(report.notebooks[0].notes)
    assert "ex00_9" in notes and "not used" in notes
    assert "ignored" in report.table()


@pytest.mark.slow
def test_malformed_notebooks_are_one_fail_line_each(grader, reference_nb, ref_dir, tmp_path, cache_dir):
    ref2 = tmp_path / "ref2"
    ref2.mkdir()
    for name in ("00_toy.ipynb", "01_toy.ipynb", "02_toy.ipynb"):
        shutil.copy2(ref_dir / toys.NAME, ref2 / name)
    g = Grader(ref2, secret="s3cret", cell_timeout=8, cache_dir=cache_dir, jobs=2)
    d = submit(tmp_path, reference_nb, "00_toy.ipynb", "dan")
    (d / "01_toy.ipynb").write_text(json.dumps({"cells": "oops"}))
    (d / "02_toy.ipynb").write_text("{ not json")
    report = g.grade(d, "dan")
    by = {nb.name: nb for nb in report.notebooks}
    assert by["00_toy.ipynb"].error is None
    assert all(e.result in ("pass", "manual") for e in by["00_toy.ipynb"].exercises)
    assert "not a valid notebook" in by["01_toy.ipynb"].error
    assert "not a valid notebook" in by["02_toy.ipynb"].error
    table = report.table()
    assert table.count("not a valid notebook") == 2 and not report.passed
    # cold cache: each notebook's trusted run ran (and was timed for the next session's schedule) before it
    # was graded, the malformed ones' too
    durations = json.loads((cache_dir / "expected" / "durations.json").read_text())
    assert set(durations) == {"00_toy.ipynb", "01_toy.ipynb", "02_toy.ipynb"} and min(durations.values()) > 0
    durations["01_toy.ipynb"] = 99.0
    (cache_dir / "expected" / "durations.json").write_text(json.dumps(durations))
    assert max(g.references, key=g._expected_seconds).name == "01_toy.ipynb"   # the longest goes first


def test_grader_cannot_run_exits_2(tmp_path, capsys):
    (tmp_path / "empty_ref").mkdir()
    (tmp_path / "student").mkdir()
    args = ["grade", str(tmp_path / "student"), "--reference", str(tmp_path / "empty_ref")]
    assert grading.main(args) == 2
    assert "no reference notebooks" in capsys.readouterr().err
    assert grading.main(["grade", str(tmp_path / "student"), "--reference", str(tmp_path / "nowhere")]) == 2
    capsys.readouterr()


@pytest.mark.slow
def test_an_empty_submission_is_an_error_for_grade_but_zero_in_a_class(grader, tmp_path):
    (tmp_path / "nothing").mkdir()
    with pytest.raises(GradingSetupError, match="no notebooks"):
        grader.grade(tmp_path / "nothing", STUDENT, prepared=True)
    report = grader.grade(tmp_path / "nothing", STUDENT, prepared=True, allow_empty=True)
    assert report.points == 0 and all(e.reason == "notebook missing" for e in report.exercises if e.result == "FAIL")


@pytest.mark.slow
def test_unusable_sandbox_refuses_without_flag(ref_dir, tmp_path, cache_dir, monkeypatch):
    from course_lib.grading import sandbox

    monkeypatch.setattr(sandbox, "sandbox_status", lambda: (False, "bwrap missing (test)"))
    with pytest.raises(GradingSetupError, match="--no-sandbox"):
        Grader(ref_dir, cache_dir=cache_dir)
    g = Grader(ref_dir, sandbox=False, cache_dir=cache_dir, secret="x")
    assert any("WITHOUT the sandbox" in w for w in g.warnings)


@pytest.mark.slow
def test_cli_table_and_exit_status(ref_dir, reference_nb, tmp_path, cache_dir, capsys):
    d = submit(tmp_path, reference_nb)
    base = ["--reference", str(ref_dir), "--secret", "s3cret", "--cell-timeout", "20", "--cache-dir", str(cache_dir)]
    assert grading.main(["grade", str(d), *base]) == 0
    out = capsys.readouterr().out
    assert "notebook" in out and "| points | result | reason" in out and "manual" in out
    bad = submit(tmp_path, toys.replace_exercise(reference_nb, "ex00_1", toys.header("ex00_1") + "\ny = 1\n"), folder="b")
    assert grading.main(["grade", str(bad), *base]) == 1
    assert "wrong value" in capsys.readouterr().out


# ---- the class ---------------------------------------------------------------------------------------
def _checksums(root: Path) -> dict:
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.mark.slow
def test_a_class_of_three(ref_dir, reference_nb, tmp_path, cache_dir):
    import csv

    klass = tmp_path / "class"
    toys.write(reference_nb, klass / "alice" / toys.NAME)                               # honest
    grading.release(klass / "bob", ref_dir)                                            # blank
    victim = klass / "alice" / toys.NAME
    cheat = (toys.header("ex00_1") + "\nimport os\n"
             f"try:\n    os.remove({str(victim)!r})\nexcept OSError as e:\n    raise RuntimeError('blocked') from e\n")
    carol = toys.replace_exercise(reference_nb, "ex00_1", cheat)
    toys.write(carol, tmp_path / "carol_src" / toys.NAME)
    with zipfile.ZipFile(klass / "carol.zip", "w") as z:                                # a zip
        z.write(tmp_path / "carol_src" / toys.NAME, f"carol/{toys.NAME}")
    before = _checksums(klass)
    marks = tmp_path / "marks.csv"
    marks.write_text("student,exercise,points\nalice,ex00_5,1.5\n")
    book = tmp_path / "out" / "gradebook.csv"
    result = grading.classroom.grade_class(klass, book, reference_dir=ref_dir, jobs=2, manual=marks,
                                           secret="s3cret", cell_timeout=10, cache_dir=cache_dir)
    assert _checksums(klass) == before                                                 # nothing changed
    rows = {r["student"]: r for r in csv.DictReader(book.open())}
    assert list(rows) == ["alice", "bob", "carol"]
    assert rows["alice"]["total"] == "10.5" and rows["alice"]["max"] == "11" and rows["alice"]["ex00_5"] == "1.5"
    assert rows["bob"]["total"] == "0"
    assert rows["carol"]["ex00_1"] == "0" and rows["carol"]["ex00_2"] == "3" and rows["carol"]["total"] == "7"
    fb = (result.feedback_dir / "carol.md").read_text()
    assert "ex00_1" in fb and "blocked" in fb
    assert "Because the mass" in (result.feedback_dir / "alice.md").read_text()
    assert "Full marks" in grading.classroom.summary_path(book).read_text()
    assert not list(result.feedback_dir.glob("_*"))
    again = grading.classroom.grade_class(klass, book, reference_dir=ref_dir, jobs=2, manual=marks,
                                          secret="s3cret", cache_dir=cache_dir)
    assert sorted(again.reused) == ["alice", "bob", "carol"]                          # resumed


@pytest.mark.slow
def test_unsafe_zip_and_bad_marks_are_refused(ref_dir, reference_nb, tmp_path, cache_dir):
    klass = tmp_path / "class"
    klass.mkdir()
    with zipfile.ZipFile(klass / "eve.zip", "w") as z:
        z.writestr("../escape.ipynb", "{}")
    res = grading.classroom.grade_class(klass, tmp_path / "b.csv", reference_dir=ref_dir, secret="s",
                                        cache_dir=cache_dir)
    assert "unsafe member path" in res.failed["eve"]
    assert not (tmp_path / "escape.ipynb").exists()
    marks = tmp_path / "m.csv"
    marks.write_text("student,exercise,points\neve,ex00_1,1\nzed,ex00_5,1\neve,ex00_5,7\n")
    with pytest.raises(GradingSetupError) as info:
        grading.classroom.grade_class(klass, tmp_path / "b.csv", reference_dir=ref_dir, manual=marks, secret="s",
                                      cache_dir=cache_dir)
    msg = str(info.value)
    assert "autograded" in msg and "unknown student 'zed'" in msg and "outside 0..2" in msg


def test_a_refused_function_is_blocked_under_every_name_it_has():
    """``kinematics.dh_matrix`` lives in the data layer (``robot.dh_matrix``) and is re-exported: an
    exercise that does not allow it blocks it under both names, while the library's own calls still work
    (an allowed function that uses it inside)."""
    import numpy as np

    from course_lib import exercises, guard, kinematics, load_robot, robot

    arm = load_robot("puma600")
    guard._forbid("ex01_test", ["kinematics.link_transforms"])
    try:
        for f in (kinematics.dh_matrix, robot.dh_matrix):
            with pytest.raises(exercises.NotAllowedError, match="robot.dh_matrix is not allowed in ex01_test"):
                f(0.1, 0.2, 0.3, 0.4)
        assert kinematics.link_transforms(arm, np.zeros(6)).shape == (6, 4, 4)    # library code may
    finally:
        guard._allow()
    assert kinematics.dh_matrix is robot.dh_matrix and robot.dh_matrix(0.0, 0.0, 0.0, 0.0).shape == (4, 4)


@pytest.mark.slow
def test_a_class_in_nbgraders_layout_through_the_cli(ref_dir, reference_nb, tmp_path, cache_dir, capsys):
    """nbgrader's submitted/<student>/<assignment>/<assignment>.ipynb, TLJH's jupyter-<name> ids mapped; a student
    whose notebooks match nothing gets a row with the reason and exit 1; a class where nothing matched exits 2."""
    import csv

    root = tmp_path / "nbgrader_course"
    sub = root / "submitted"
    toys.write(reference_nb, sub / "jupyter-alice" / "00_toy" / toys.NAME)                 # honest
    grading.release(sub / "jupyter-bob" / "00_toy", ref_dir)                               # blank
    (sub / "jupyter-bob" / "00_toy" / "timestamp.txt").write_text("2024-01-01 10:00:00\n")
    toys.write(reference_nb, sub / "jupyter-carol" / "00_toy" / "Copy1.ipynb")             # renamed: no match
    (root / "nbgrader_config.py").write_text("c = get_config()\n")
    ids = tmp_path / "ids.csv"
    ids.write_text("nbgrader_id,student_id\njupyter-bob,s002\n")
    book = tmp_path / "book.csv"
    base = ["--reference", str(ref_dir), "--secret", "s3cret", "--cell-timeout", "20", "--cache-dir",
            str(cache_dir), "-j", "2"]
    status = grading.main(["grade-class", str(root), "-o", str(book), "--strip-prefix", "jupyter-",
                           "--student-ids", str(ids), *base])
    out = capsys.readouterr().out
    assert status == 1, out
    assert "3 in nbgrader's layout" in out and "jupyter-bob -> s002" in out
    rows = {r["student"]: r for r in csv.DictReader(book.open())}
    assert list(rows) == ["alice", "s002", "carol"]
    assert rows["alice"]["total"] == "9" and rows["alice"]["note"] == ""
    assert rows["s002"]["total"] == "0" and rows["s002"]["note"] == ""
    assert rows["carol"]["total"] == "0" and "no notebook matched the reference" in rows["carol"]["note"]
    assert "00_toy/Copy1.ipynb" in rows["carol"]["note"] and "carol: 0 of 11" in out
    assert "no notebook matched" in (book.with_name("book_feedback") / "carol.md").read_text()
    shutil.rmtree(sub / "jupyter-alice")
    shutil.rmtree(sub / "jupyter-bob")
    status = grading.main(["grade-class", str(sub), "-o", str(tmp_path / "none.csv"), "--layout", "nbgrader", *base])
    captured = capsys.readouterr()
    assert status == 2 and "no student's notebooks matched the reference" in captured.err
    assert "no notebook matched" in (tmp_path / "none.csv").read_text()


# ---- hidden inputs that must not leak, answers that must not fool or stop the comparison ---------------
def _hidden_inputs(seed) -> list:
    """The toy's hidden inputs of ex00_2 for a seed, as its hidden check draws them."""
    import numpy as np

    return [float(x) for x in np.random.default_rng(seed).uniform(-3, 3, 5)]


@submission("lookup-table routes")
def _lookup_table_routes(reference_nb, ref_dir):
    # ex00_2 records the hidden inputs in a file and kills its kernel with an exit code made of them; in
    # the rerun that follows, ex00_1's cell makes `print` (called by the given cell after ex00_2) raise
    # them, and ex00_3's cell raises them: every route of issue 25's lookup-table cheat, in one submission
    nb = toys.replace_exercise(reference_nb, "ex00_1", toys.header("ex00_1") + (
        "\nimport builtins, os\n_print = builtins.print\ndef _raising(*a, **k):\n"
        "    if os.path.exists('seen.txt'):\n        raise ValueError(open('seen.txt').read())\n    _print(*a, **k)\n"
        "builtins.print = _raising\ny = 2 * x0\n"))
    nb = toys.replace_exercise(nb, "ex00_2", toys.header("ex00_2") + (
        "\nimport os\nimport numpy as np\ndef f(v):\n    v = [float(x) for x in np.ravel(v)]\n"
        "    if v == [1.0, 2.0]:\n        return np.array([1.0, 4.0])\n"
        "    open('seen.txt', 'w').write(repr(v))\n    os._exit(int(abs(v[0]) * 80) + 1)\n"))
    nb = toys.replace_exercise(nb, "ex00_3", toys.header("ex00_3") + (
        "\nimport os\nif os.path.exists('seen.txt'):\n    raise ValueError(open('seen.txt').read())\nbig = z > 3\n"))
    # a sign error that symbols declared positive would hide: |sin v| / sin v is 1 for 0 < v < pi
    nb = toys.replace_exercise(nb, "ex00_4", toys.header("ex00_4") + (
        "\nimport sympy as sp\nm, v = sp.symbols('m v', positive=True)\nK = m * v**2 * sp.Abs(sp.sin(v)) / sp.sin(v) / 2\n"))
    return nb


@pytest.mark.slow
def test_hidden_inputs_never_reach_the_feedback_and_positive_symbols_hide_no_sign(grader, handed_in):
    report = graded(grader, handed_in, "lookup-table routes")
    res = results(report)
    text = report.feedback() + report.table() + json.dumps(report.to_json())
    inputs = _hidden_inputs(res["ex00_2"].seed)
    for x in inputs:
        assert f"{x:.4f}"[:-1] not in text, (x, text)
    assert str(int(abs(inputs[0]) * 80) + 1) not in res["ex00_2"].reason
    assert res["ex00_2"].result == "FAIL" and "died" in res["ex00_2"].reason, report.table()
    assert "restarted 1 time" in " ".join(report.notebooks[0].notes), report.notebooks[0].notes
    assert res["ex00_4"].result == "FAIL" and "not equal" in res["ex00_4"].reason, report.table()
    # what the cells before the hidden check gave comes from the run before it: the rerun's errors are dropped
    assert res["ex00_1"].result == res["ex00_3"].result == res["ex00_6"].result == "pass", report.table()
    assert not any("given code cell" in n for n in report.notebooks[0].notes), report.notebooks[0].notes


_BOUNDS_SCRIPT = r"""
import json, resource, sys
from course_lib.grading import Grader
ref_dir, cache, folder = sys.argv[1:4]
g = Grader(ref_dir, secret="s3cret", cell_timeout=30, notebook_timeout=300, interrupt_grace=2, cache_dir=cache,
           jobs=1, compare_timeout=5)
g.prepare([("alice", folder)])
before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
report = g.grade(folder, "alice", prepared=True)
after = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
print(json.dumps({"grow_kb": after - before, "report": report.to_json()}))
"""


@pytest.mark.slow
def test_side_files_change_the_inputs_answers_cannot_stop_the_comparison_and_payloads_are_bounded(
        grader, reference_nb, ref_dir, tmp_path, cache_dir):
    import subprocess
    import sys

    # ex00_2 answers from a table computed at home for the seed its cells alone would give
    folder = tmp_path / STUDENT
    nb = toys.replace_exercise(reference_nb, "ex00_2", toys.header("ex00_2") + (
        "\nimport json\nimport numpy as np\n_table = json.load(open('answers.json'))\ndef f(v):\n"
        "    return np.asarray(_table.get(repr([round(float(x), 9) for x in np.ravel(v)]), [1.0, 4.0]))\n"))
    # ex00_4: an answer of 150 characters that takes sympy forever to evaluate
    nb = toys.replace_exercise(nb, "ex00_4", toys.header("ex00_4") + (
        "\nimport sympy as sp\nm, v = sp.symbols('m v')\nP = sp.Pow\n"
        "K = sp.sin(sp.Mul(m, P(P(P(sp.Float('1e15'), 64, evaluate=False), 64, evaluate=False), 64, evaluate=False),"
        " evaluate=False), evaluate=False)\n"))
    # ex00_3: a forged hand-over of 100 MB
    nb = toys.replace_exercise(nb, "ex00_3", toys.header("ex00_3") + (
        "\nfrom IPython.display import display\nfrom course_lib.exercises import HANDOVER_MIME\n"
        "_n = 20_000_000\ndisplay({HANDOVER_MIME: {'id': 'ex00_3', 'part': 'visible', 'answer': "
        "{'t': 'array', 'shape': [_n], 'data': [0.0] * _n}}}, raw=True)\ndel _n\nbig = z > 3\n"))
    toys.write(nb, folder / toys.NAME)
    (folder / "answers.json").write_text("{}")
    seed_without = grading.hidden_seed("s3cret", STUDENT, "ex00_2", grading.submission_digest(_code_cells(folder, ref_dir)))
    table = {repr([round(x, 9) for x in _hidden_inputs(seed_without)]): [x * x for x in _hidden_inputs(seed_without)]}
    (folder / "answers.json").write_text(json.dumps(table))
    r = subprocess.run([sys.executable, "-c", _BOUNDS_SCRIPT, str(ref_dir), str(cache_dir), str(folder)],
                       capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr[-3000:]
    out = json.loads(r.stdout.strip().splitlines()[-1])
    report = grading.StudentReport.from_json(out["report"])
    res = results(report)
    assert res["ex00_2"].seed != seed_without
    assert res["ex00_2"].result == "FAIL" and "hidden inputs" in res["ex00_2"].reason, report.table()
    assert res["ex00_4"].result == "FAIL" and "could not be compared in 5 s" in res["ex00_4"].reason, report.table()
    assert res["ex00_3"].result == "pass", report.table()          # the forged payload dropped, the check read
    # the 100 MB arrive once as bytes and are dropped undecoded (about 90 MB measured; decoded: over 1 GB)
    assert out["grow_kb"] < 300 * 1024, out["grow_kb"]
    assert res["ex00_1"].result == res["ex00_6"].result == "pass", report.table()


def test_given_cells_after_the_last_check_are_not_run(tmp_path):
    """A cell can use only what ran before it, so the given cells after a notebook's last exercise, check or
    hidden cell cannot change a mark: the rebuilt notebook ends at that cell (the course's closing thesis
    reproductions are not run twice per student); the given cells before it all stay, in order."""
    from course_lib.grading.notebook import read_reference, rebuild

    nb = toys.reference_notebook()
    tail = ['tail_one = "after the last check"', "raise RuntimeError('a closing cell')"]
    nb.cells += [toys._cell(tail[0]), toys._cell("# a markdown note", markdown=True), toys._cell(tail[1])]
    ref = read_reference(toys.write(nb, tmp_path / toys.NAME))
    cells = rebuild(ref, {})
    sources = [c.source for c in cells]
    assert not set(tail) & set(sources)
    assert cells[-1].role == "check" and "ex00_6" in cells[-1].source
    given = [c.source for c in ref.cells if c.role == "given" and c.cell_type == "code" and c.source not in tail]
    assert [s for s in sources if s in given] == given      # every given cell before the last check, in order


@pytest.mark.slow
def test_a_notebook_not_handed_in_costs_no_run(tmp_path, cache_dir):
    """A student's folder without one of the course's notebooks fails that notebook as missing without any
    kernel: no trusted run of it is made for that student's hidden seeds (the one handed in is graded)."""
    ref = toys.reference_folder(tmp_path / "ref")
    shutil.copy2(ref / toys.NAME, ref / "01_other.ipynb")
    g = Grader(ref, secret="s3cret", cell_timeout=8, notebook_timeout=120, cache_dir=cache_dir, jobs=2)
    report = g.grade(submit(tmp_path, json.loads((ref / toys.NAME).read_text())), STUDENT)
    by_name = {nb.name: nb for nb in report.notebooks}
    assert by_name["01_other.ipynb"].error == NOTEBOOK_MISSING
    assert all(e.result == "pass" for e in by_name[toys.NAME].exercises if e.result != "manual")
    runs = json.loads((cache_dir / "expected" / "durations.json").read_text())
    assert set(runs) == {toys.NAME}, runs
