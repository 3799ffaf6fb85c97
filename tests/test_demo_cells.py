"""Given cells tagged ``demo``: the grader skips them unless an answer reads from one, refuses a tag on a
cell a grade depends on, and every trusted run checks the reference against its keys (so a demo cell a
check depends on through a side effect is found before anyone is graded)."""
from __future__ import annotations

import pytest
from nbformat.v4 import new_code_cell, new_notebook

import grading_toys as toys
from course_lib import grading
from course_lib.grading import Grader, GradingSetupError
from course_lib.grading.dataflow import cell_names, reads_from
from course_lib.grading.notebook import DEMO_TAG, NotebookError, read_reference, rebuild

SETUP = "import numpy as np\nfrom course_lib.exercises import check, hidden_rng\ndata = [1.0, -2.0]"
DEMO = "scale = 10.0\nprint('scaled:', scale * np.array(data))"
EX = ("# EXERCISE ex00_1 [implement, 2 points]: write `f(v)` returning twice v, entry by entry\n"
      "def f(v):\n    # BEGIN SOLUTION\n    return 2 * np.asarray(v, dtype=float)\n    # END SOLUTION")
CHECK = '# NBVAL_CHECK_OUTPUT\n# CHECK ex00_1\ncheck("ex00_1", f(data), key=None)'
HIDDEN = '# HIDDEN ex00_1\ncheck("ex00_1", f(hidden_rng("ex00_1").uniform(-3, 3, 4)), part="hidden")'


def _cell(src, *tags):
    c = new_code_cell(src)
    if tags:
        c.metadata["tags"] = list(tags)
    return c


def _notebook(demo=DEMO, demo_tags=(DEMO_TAG,), check=CHECK):
    nb = new_notebook(cells=[_cell(SETUP), _cell(demo, *demo_tags), _cell(EX, "exercise"), _cell(check, "check"),
                             _cell(HIDDEN, "hidden")])
    nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
    return nb


# ---- the static data flow -------------------------------------------------------------------------------
@pytest.mark.parametrize("source, binds, reads", [
    ("x = 1\ny = x", {"x", "y"}, set()),                                    # bound before it is used
    ("y = x\nx = 1", {"x", "y"}, {"x"}),                                    # used before it is bound
    ("x = x + 1", {"x"}, {"x"}),
    ("def f(v):\n    return v + gain\ngain = 2", {"f", "gain"}, {"gain"}),  # a function reads at call time
    ("g = lambda v: v * k", {"g"}, {"k"}),
    ("for ax in axes:\n    ax.plot(t)", {"ax"}, {"axes", "ax", "t"}),        # a loop is not a definite binding
    ("out = [p * w for p in ps]", {"out"}, {"ps", "w"}),                   # the comprehension's own p is local
    ("check('ex', globals().get('u3'))", set(), {"check", "u3"}),
    ("import numpy as np\nfrom a.b import c as d", {"np", "d"}, set()),
    ("robot.links.append(x)", set(), {"robot", "x"}),                       # mutation binds nothing
])
def test_cell_names(source, binds, reads):
    got = cell_names(source)
    assert got is not None and set(got[0]) == binds and set(got[1]) == reads, got


@pytest.mark.parametrize("source", ["%timeit f()", "from numpy import *", "eval('x')", "exec(code)",
                                    "v = vars()", "g = globals()", "print(_)", "y = _3", "Out[2]",
                                    "get_ipython().user_ns['x']", "f.__globals__['x']", "import sys\nsys.modules['__main__'].x",
                                    "f = " + "lambda: " * 3000 + "x",            # MemoryError in the parser
                                    "x = y" + ".a" * 200000])                    # RecursionError in the parser
def test_cells_that_cannot_be_followed(source):
    assert cell_names(source) is None


def test_reads_from_names_the_latest_binding():
    names = [cell_names(s) for s in ("x = 1", "x = 2\ny = 3", "z = x + y")]
    assert reads_from(names)[2] == {"x": 1, "y": 1}


# ---- what rebuild runs ----------------------------------------------------------------------------------
def test_demo_skipped_unless_an_answer_reads_from_it(tmp_path):
    ref = read_reference(toys.write(_notebook(), tmp_path / toys.NAME))
    assert ref.cells[1].demo and not ref.cells[0].demo
    solution = {"ex00_1": EX}
    assert DEMO not in [c.source for c in rebuild(ref, solution)]
    assert DEMO in [c.source for c in rebuild(ref, solution, keep_demos=True)]
    assert DEMO not in [c.source for c in rebuild(ref, {})]                 # the stub reads nothing from it
    uses = EX.replace("return 2 * np", "return scale / 5 * np")
    assert DEMO in [c.source for c in rebuild(ref, {"ex00_1": uses})]
    hidden_use = EX + "\nx = globals().get('scale')"
    assert DEMO in [c.source for c in rebuild(ref, {"ex00_1": hidden_use})]
    dynamic = EX + "\nx = eval('sca' + 'le')"                                # cannot be followed: run everything
    assert DEMO in [c.source for c in rebuild(ref, {"ex00_1": dynamic})]
    rebinds = "scale = 1.0\n" + EX                                           # its own scale: the demo is not needed
    assert DEMO not in [c.source for c in rebuild(ref, {"ex00_1": rebinds})]


def test_a_demo_tag_on_a_cell_a_grade_depends_on_is_refused(tmp_path):
    needed = _notebook(check='# NBVAL_CHECK_OUTPUT\n# CHECK ex00_1\ncheck("ex00_1", f(data) * scale, key=None)')
    with pytest.raises(NotebookError, match=r"00_toy.ipynb cell 3 \(check cell of ex00_1, with the reference solution\) "
                                          r"reads 'scale' from cell 1, tagged 'demo'"):
        read_reference(toys.write(needed, tmp_path / "a" / toys.NAME))
    with pytest.raises(NotebookError, match=r"cell 2: the tag 'demo' is for given code cells"):
        nb = _notebook()
        nb.cells[2].metadata["tags"].append(DEMO_TAG)
        read_reference(toys.write(nb, tmp_path / "b" / toys.NAME))
    with pytest.raises(NotebookError, match=r"cell 1: a 'demo' cell must be plain Python"):
        read_reference(toys.write(_notebook(demo="%matplotlib inline\nscale = 1"), tmp_path / "c" / toys.NAME))
    magic_after = _notebook()
    magic_after.cells.insert(2, _cell("%precision 3"))
    with pytest.raises(NotebookError, match=r"cell 2 \(given cell, with the reference solution\) cannot be followed "
                                            r"statically .* after cell 1, tagged 'demo'"):
        read_reference(toys.write(magic_after, tmp_path / "d" / toys.NAME))


# ---- grading --------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def cache(tmp_path_factory, warm_numba):
    """One grading cache for the module's graders, with the session's warm numba kernels."""
    return toys.grading_cache(tmp_path_factory.mktemp("cache"), warm_numba)


@pytest.fixture(scope="module")
def graded(tmp_path_factory, cache):
    """One class: an honest student, one whose answer uses the demo's `scale`, the blank release."""
    root = tmp_path_factory.mktemp("demo")
    ref_dir = root / "ref"
    toys.write(_notebook(), ref_dir / toys.NAME)
    assert grading.update_keys(ref_dir)
    ref_nb = read_reference(ref_dir / toys.NAME).nb
    subs = {"honest": ref_nb, "uses_scale": toys.replace_exercise(ref_nb, "ex00_1", EX.replace(
        "return 2 * np", "return scale / 5 * np")), "blank": toys.replace_exercise(
        ref_nb, "ex00_1", read_reference(ref_dir / toys.NAME).exercises["ex00_1"].stub)}
    for name, nb in subs.items():
        toys.write(nb, root / "class" / name / toys.NAME)
    g = Grader(ref_dir, secret="s3cret", sandbox=False, cache_dir=cache, cell_timeout=60)
    g.prepare([(name, root / "class" / name) for name in subs])          # one trusted run for the three
    return {name: g.grade(root / "class" / name, name, prepared=True) for name in subs}


@pytest.mark.slow
def test_an_answer_that_uses_a_demo_variable_passes(graded):
    # without running the demo for this student, `scale` is undefined: NameError, a false fail
    for name in ("honest", "uses_scale"):
        (ex,) = graded[name].exercises
        assert ex.result == "pass", (name, ex.reason)
    (blank,) = graded["blank"].exercises
    assert blank.result == "FAIL"


@pytest.mark.slow
def test_a_demo_a_check_depends_on_by_a_side_effect_stops_the_trusted_run(tmp_path, cache):
    # the demo appends to `data`, which the check reads: nothing static sees it, the keys do
    side = _notebook(demo="data.append(3.0)\nprint(len(data))")
    ref_dir = tmp_path / "ref"
    toys.write(side, ref_dir / toys.NAME)
    read_reference(ref_dir / toys.NAME)                                      # accepted: mutation is not followed
    assert grading.update_keys(ref_dir)                                      # keys of the full run: 3 entries
    g = Grader(ref_dir, secret="s3cret", sandbox=False, cache_dir=cache, cell_timeout=60)
    with pytest.raises(GradingSetupError, match=r"trusted run of the reference 00_toy.ipynb failed: ex00_1: "
                                                r"the check raised AssertionError: Exercise ex00_1: wrong shape"):
        g.prepare(["anyone"])


@pytest.mark.slow
@pytest.mark.xdist_group("course")          # with test_grading_course.py: one course_grader for both
def test_course_demo_cells_change_no_answer(course_grader, course_folders, tmp_path):
    """Every course notebook run with its demo cells hands over the answers, visible and hidden (every seed of
    the session's variants), that its trusted run gave with them skipped: the tags are on cells no grade
    depends on."""
    import json
    from concurrent.futures import ThreadPoolExecutor

    from course_lib.grading.runner import SessionConfig, fresh_workdir, run_notebook

    refs = course_grader.references
    assert sum(c.demo for r in refs for c in r.cells) >= 50 or len(refs) < 10
    config = SessionConfig(sandbox=False, cell_timeout=600, notebook_timeout=1800)

    def one(ref):
        solutions = {c.exercise: c.source for c in ref.cells if c.role == "exercise"}
        assert len(rebuild(ref, solutions, keep_demos=True)) > len(rebuild(ref, solutions)), ref.name
        expected = course_grader.expected(ref.name)
        seeds = {i: sorted(int(s) for s in by_seed) for i, by_seed in expected["hidden"].items()}
        run = run_notebook(ref, solutions, fresh_workdir(tmp_path), config, seeds=seeds, keep_demos=True,
                           env={"COURSE_LIB_GRADING_VERIFY": "1"})
        assert not (run.error or run.cell_errors or run.faults or run.given_errors), (ref.name, run)
        kept = {"visible": {i: run.handovers.get((i, "visible", None), []) for i in expected["visible"]},
                "hidden": {i: {str(s): run.handovers.get((i, "hidden", s), []) for s in seeds[i]} for i in seeds}}
        return json.dumps(kept, sort_keys=True), json.dumps(expected, sort_keys=True)

    with ThreadPoolExecutor(2) as pool:
        got = list(pool.map(one, refs))
    for ref, (kept, skipped) in zip(refs, got):
        assert kept == skipped, f"{ref.name}: a demo cell changes an answer"
        assert '"hidden": {}' not in skipped or not any(e.hidden for e in ref.exercises.values()), ref.name


def test_a_given_cell_that_raises_is_named_by_its_place_in_the_release(tmp_path):
    """The demo cells are skipped, but the message counts them: it names the cell as the student's
    notebook has it (its code cells from 1: setup 1, demo 2, exercise 3, check 4, (the hidden check is not
    there), demo 5, the raising cell 6)."""
    nb = _notebook()
    nb.cells.append(_cell("print(np.mean(data))", DEMO_TAG))
    nb.cells.append(_cell("raise ValueError('a given cell failed')"))
    nb.cells.append(_cell(EX.replace("ex00_1", "ex00_2").replace("`f(v)`", "`f2(v)`").replace("def f(", "def f2("),
                          "exercise"))
    nb.cells.append(_cell(CHECK.replace("ex00_1", "ex00_2").replace("f(data)", "f2(data)"), "check"))
    ref_dir = tmp_path / "ref"
    toys.write(nb, ref_dir / toys.NAME)
    ref = read_reference(ref_dir / toys.NAME)
    from course_lib.grading.runner import SessionConfig, fresh_workdir, run_notebook

    run = run_notebook(ref, {c.exercise: c.source for c in ref.cells if c.role == "exercise"}, fresh_workdir(tmp_path),
                       SessionConfig(sandbox=False, cell_timeout=60))
    assert run.given_errors == ["given code cell 6 (after exercise ex00_1) raised ValueError: a given cell failed"]
