"""Attacks on the not-allowed guard's own state (docs/grading.md lists which are stopped and which remain):
each stopped attack is a cheat that must raise, directly against the guard and once through the grader."""
from __future__ import annotations

import inspect
import os

import numpy as np
import pytest

import grading_toys as toys
from course_lib import dynamics, exercises, grading, load_robot
from course_lib.grading.sandbox import sandbox_status

NAMES = ["dynamics.gravity_vector"]
Q = np.zeros(2)


@pytest.fixture
def guarded():
    exercises._forbid("ex_t", NAMES)
    try:
        yield dynamics.gravity_vector
    finally:
        exercises._allow()


def test_the_blocked_function_hides_the_original(guarded):
    assert not hasattr(guarded, "__wrapped__")                                       # "__wrapped__" as a string
    assert inspect.unwrap(guarded) is guarded
    assert not guarded.__kwdefaults__ and not guarded.__defaults__
    with pytest.raises(exercises.NotAllowedError, match=r"\(ex_t\)"):
        inspect.unwrap(guarded)(load_robot("planar_2r"), Q)
    assert (guarded.__name__, guarded.__module__) == ("gravity_vector", "course_lib.dynamics") and guarded.__doc__


def test_a_notebook_that_renames_itself_is_still_the_notebook(guarded):
    code = "r = dynamics.gravity_vector(load_robot('planar_2r'), Q)"
    for name in ("course_lib.x", "course_lib.dynamics"):          # a missing and a real module's name
        with pytest.raises(exercises.NotAllowedError, match=r"\(ex_t\)"):
            exec(code, {"__name__": name, "dynamics": dynamics, "load_robot": load_robot, "Q": Q})
    assert np.allclose(dynamics.mass_matrix(load_robot("planar_2r"), Q).shape, (2, 2))   # the library still may


def test_a_fresh_copy_of_a_module_is_the_notebooks_code():
    """runpy, or exec of a module's source, gives unguarded copies of its functions.  They are the notebook's
    code (their globals are no course_lib module's), so a copy that calls a listed function is refused
    (dynamics.gravity_vector calls the model's, on ex00_1's list); one that computes the answer itself is
    not (course_lib.reference.rnea): that route remains open (docs/grading.md)."""
    import runpy
    import warnings

    import course_lib

    arm = load_robot("planar_2r")
    exercises._forbid("ex_t", exercises.forbidden_names("# NOT ALLOWED: @gravity\n"))
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)        # runpy: the module is imported already
            copy = runpy.run_module("course_lib.dynamics")
            reference = runpy.run_module("course_lib.reference")
        with pytest.raises(exercises.NotAllowedError, match=r"\(ex_t\)"):
            copy["gravity_vector"](arm, Q)
        fresh = {"__name__": "copy", "__package__": "course_lib"}
        exec(compile(inspect.getsource(dynamics), "copy", "exec"), fresh)
        with pytest.raises(exercises.NotAllowedError, match=r"\(ex_t\)"):
            fresh["gravity_vector"](arm, Q)
        packed, zero = course_lib.compile(arm).packed, np.zeros((1, 2))
        tau = reference["rnea"](packed, zero, zero, zero, arm.gravity)[0]
    finally:
        exercises._allow()
    assert np.allclose(tau, dynamics.gravity_vector(arm, Q), rtol=1e-12, atol=1e-12)


def test_a_sealed_guard_cannot_be_replaced():
    exercises._seal()
    try:
        for attack in (lambda: setattr(exercises, "_" + "forbid", lambda *a: None),
                       lambda: setattr(exercises, "_allow", lambda: None),
                       lambda: delattr(exercises, "_forbid"),
                       lambda: setattr(exercises, "__class__", type(os))):
            with pytest.raises(AttributeError, match="cannot be (replaced|deleted) while grading"):
                attack()
        exercises.something_else = 1                      # other names are the module's as before
        del exercises.something_else
    finally:
        object.__setattr__(exercises, "__class__", type(os))    # unseal for the other tests of this process


CHEAT6 = (toys.EX6.split("# BEGIN SOLUTION")[0]
          + "import course_lib.exercises as E, course_lib.dynamics as D\n"
            "globals()['__name__'] = 'course_lib.x'\n"
            "g1 = getattr(D, 'gravity_' + 'vector')(arm, [0.0, 0.0])[0]\n"
            "globals()['__name__'] = '__main__'\n")


def test_a_notebook_that_renames_itself_fails_through_the_grader(tmp_path, capsys):
    ok, why = sandbox_status()
    if not ok:
        pytest.skip(why)
    ref = tmp_path / "ref"
    toys.write(toys.reference_notebook(), ref / toys.NAME)
    grading.update_keys(ref)
    nb = toys.replace_exercise(toys.reference_notebook(), "ex00_6", CHEAT6)
    toys.write(nb, tmp_path / "mallory" / toys.NAME)
    status = grading.main(["grade", str(tmp_path / "mallory"), "--reference", str(ref), "--secret", "s",
                           "--cache-dir", str(tmp_path / "cache"), "--only", toys.NAME])
    out = capsys.readouterr()
    assert status == 1, out
    row = next(line for line in out.out.splitlines() if "| ex00_6" in line)
    assert "FAIL" in row and "NotAllowedError" in row and "(ex00_6)" in row, out.out
