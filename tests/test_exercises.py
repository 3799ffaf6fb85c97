"""Unit tests of course_lib.exercises: the checks students see and the cell format."""

import math

import numpy as np
import pytest

from course_lib import exercises
from course_lib.exercises import check_close, check_true, parse_exercise, strip_solution

EX = "ex00_1"


def test_correct_scalar_prints_one_line(capsys):
    assert check_close(EX, 19.62, 19.62) is None
    assert capsys.readouterr().out == f"{EX}: correct\n"


def test_correct_within_tolerance_and_array_like(capsys):
    check_close(EX, [1.0 + 1e-9, 2.0], np.array([1.0, 2.0]), rtol=1e-6, atol=0.0)
    check_close(EX, np.float32(0.5), 0.5)
    assert capsys.readouterr().out == f"{EX}: correct\n{EX}: correct\n"


@pytest.mark.parametrize(
    "answer, expected, words",
    [
        (18.0, 19.62, ["wrong value", "1 of 1"]),
        ([1.0, 2.0, 3.5], [1.0, 2.0, 3.0], ["wrong value", "index (2,)", "1 of 3"]),
        (np.zeros((2, 2)), np.eye(2), ["2 of 4", "index (0, 0)"]),
        (np.ones(3), np.ones(2), ["wrong shape", "shape (2,)", "shape (3,)"]),
        ([19.62], 19.62, ["wrong shape", "a scalar"]),
        (math.nan, 19.62, ["not finite"]),
        ([1.0, np.inf], [1.0, 2.0], ["not finite", "index (1,)"]),
        (None, 19.62, ["no answer", "None"]),
        ("19.62", 19.62, ["numeric", "str"]),
        (True, 1.0, ["numeric", "bool"]),
        ([[1.0, 2.0], [3.0]], np.eye(2), ["cannot be read as numbers"]),
        (1j, 1.0, ["cannot be read as numbers"]),
    ],
)
def test_wrong_answers_raise_with_the_exercise_id(answer, expected, words, capsys):
    with pytest.raises(AssertionError) as info:
        check_close(EX, answer, expected, hint="add both links' moments")
    message = str(info.value)
    assert message.startswith(f"Exercise {EX}: ")
    assert message.endswith("Hint: add both links' moments")
    for word in words:
        assert word in message
    assert capsys.readouterr().out == ""


def test_reveal_false_hides_the_expected_value_and_the_error():
    with pytest.raises(AssertionError) as info:
        check_close(EX, 18.0, 19.62)
    assert "19.62" not in str(info.value) and "1.62" not in str(info.value)
    with pytest.raises(AssertionError) as info:
        check_close(EX, 18.0, 19.62, reveal=True)
    assert "expected 19.62" in str(info.value) and "largest error is 1.62" in str(info.value)


def test_symbolic_answer_is_reported_not_crashed():
    sympy = pytest.importorskip("sympy")
    with pytest.raises(AssertionError, match=EX):
        check_close(EX, sympy.Symbol("m1") * 9.81, 19.62)
    check_close(EX, sympy.Float(19.62), 19.62)


def test_bad_expected_or_id_is_an_author_error():
    with pytest.raises(TypeError):
        check_close(EX, 1.0, "one")
    with pytest.raises(ValueError):
        check_close("exercise1", 1.0, 1.0)
    with pytest.raises(ValueError):
        check_true("ex1", True)


def test_check_true(capsys):
    check_true(EX, True)
    check_true(EX, np.array([True, True]))
    check_true(EX, np.bool_(True))
    assert capsys.readouterr().out == f"{EX}: correct\n" * 3
    for condition, word in [
        (False, "does not hold"),
        (np.array([True, False]), "1 of 2"),
        (None, "no answer"),
        (np.array([], dtype=bool), "empty"),
        (1, "True or False"),
    ]:
        with pytest.raises(AssertionError, match=f"^Exercise {EX}: .*{word}"):
            check_true(EX, condition, hint="M must be symmetric")


SOURCE = """# EXERCISE ex03_2: compute `tau` for the 2R arm
q = [0.0, 0.0]
def f(x):
    # BEGIN SOLUTION
    y = 2 * x
    return y
    # END SOLUTION
tau = f(1.0)"""


def test_parse_and_strip_solution():
    cell = parse_exercise(SOURCE)
    assert (cell.id, cell.task, cell.begin, cell.end) == ("ex03_2", "compute `tau` for the 2R arm", 3, 6)
    student = strip_solution(SOURCE)
    assert "2 * x" not in student
    assert ('    raise NotImplementedError("Exercise ex03_2: not attempted yet (write your solution here)")'
            in student.splitlines())
    assert student.splitlines()[-1] == "tau = f(1.0)"
    compile(student, "student", "exec")
    with pytest.raises(NotImplementedError, match="ex03_2"):
        exec(compile(student, "student", "exec"), {})


COMPUTE = """# EXERCISE ex03_1: assign to `tau` twice x
x = 1.5
# BEGIN SOLUTION
tau = 2 * x
# END SOLUTION"""
IMPLEMENT = """# EXERCISE ex03_2 [implement, 2 points]: write `f(v)` returning twice v
def f(v):
    # BEGIN SOLUTION
    return 2 * v
    # END SOLUTION"""


def test_blank_stub_and_its_self_check_say_not_attempted_yet(capsys):
    """What a blank release's exercise and check cells do, run in one namespace as Run All runs them:
    the stub (or the check calling a stubbed function) and the self-check say "not attempted yet"; a
    solved cell passes the same check."""
    key1, key2 = exercises.make_key("ex03_1", 3.0), exercises.make_key("ex03_2", [2.0, 4.0])
    check1 = f'check("ex03_1", globals().get("tau"), key="{key1}")'
    check2 = f'check("ex03_2", f(np.array([1.0, 2.0])), key="{key2}")'
    blank = {"check": exercises.check, "np": np}
    with pytest.raises(NotImplementedError, match=r"^Exercise ex03_1: not attempted yet \(write your solution"):
        exec(strip_solution(COMPUTE), blank)
    assert blank["x"] == 1.5                     # the given line before the solution block ran
    with pytest.raises(AssertionError, match=r"^Exercise ex03_1: not attempted yet: no answer \(got None\)"):
        exec(check1, blank)
    exec(strip_solution(IMPLEMENT), blank)       # defining the stubbed function does not raise ...
    with pytest.raises(NotImplementedError, match=r"^Exercise ex03_2: not attempted yet"):
        exec(check2, blank)                      # ... calling it in the check does
    solved = {"check": exercises.check, "np": np}
    for source in (COMPUTE, check1, IMPLEMENT, check2):
        exec(source, solved)
    assert capsys.readouterr().out == "ex03_1: correct\nex03_2: correct\n"


@pytest.mark.parametrize(
    "source",
    [
        "x = 1",
        "# EXERCISE ex0_1: task\n# BEGIN SOLUTION\nx = 1\n# END SOLUTION",
        "# EXERCISE ex00_1 task\n# BEGIN SOLUTION\nx = 1\n# END SOLUTION",
        "# EXERCISE ex00_1: task\nx = 1",
        "# EXERCISE ex00_1: task\n# END SOLUTION\nx = 1\n# BEGIN SOLUTION",
        "# EXERCISE ex00_1: task\n# BEGIN SOLUTION\n# END SOLUTION",
        "# EXERCISE ex00_1: task\n# BEGIN SOLUTION\nx = 1\n# END SOLUTION\n# BEGIN SOLUTION\ny = 1\n# END SOLUTION",
    ],
)
def test_parse_rejects_malformed_cells(source):
    with pytest.raises(ValueError):
        parse_exercise(source)


def test_public_names():
    assert set(exercises.__all__) <= set(dir(exercises))
