"""Attacks on the allowed-list guard's own state (docs/grading.md lists which are stopped and which remain):
each stopped attack is a cheat that must raise, directly against the guard and once through the grader."""
from __future__ import annotations

import inspect
import os

import numpy as np
import pytest

import grading_toys as toys
from course_lib import dynamics, exercises, grading, guard, load_robot
from course_lib.grading.sandbox import sandbox_status

Q = np.zeros(2)


@pytest.fixture
def guarded():
    guard._forbid("ex_t", ["dynamics.mass_matrix"])
    try:
        yield dynamics.gravity_vector
    finally:
        guard._allow()


def test_the_blocked_function_hides_the_original(guarded):
    assert not hasattr(guarded, "__wrapped__")                                       # "__wrapped__" as a string
    assert inspect.unwrap(guarded) is guarded
    assert not guarded.__kwdefaults__ and not guarded.__defaults__
    with pytest.raises(exercises.NotAllowedError, match=r"is not allowed in ex_t"):
        inspect.unwrap(guarded)(load_robot("planar_2r"), Q)
    assert (guarded.__name__, guarded.__module__) == ("gravity_vector", "course_lib.dynamics") and guarded.__doc__


def test_a_notebook_that_renames_itself_is_still_the_notebook(guarded):
    code = "r = dynamics.gravity_vector(load_robot('planar_2r'), Q)"
    for name in ("course_lib.x", "course_lib.dynamics"):          # a missing and a real module's name
        with pytest.raises(exercises.NotAllowedError, match=r"is not allowed in ex_t"):
            exec(code, {"__name__": name, "dynamics": dynamics, "load_robot": load_robot, "Q": Q})
    assert np.allclose(dynamics.mass_matrix(load_robot("planar_2r"), Q).shape, (2, 2))   # the library still may


def test_a_fresh_copy_of_a_module_is_the_notebooks_code():
    """runpy, or exec of a module's source, gives unguarded copies of its functions.  They are the notebook's
    code (their globals are no course_lib module's), so a copy that calls any other course_lib function is
    refused: dynamics.gravity_vector calls the model's, and the copy of course_lib.reference.rnea calls the
    kinematics.  A copy of a function that computes its answer with numpy alone would not be (docs/grading.md);
    the static scan refuses runpy, exec and inspect."""
    import runpy
    import warnings

    import course_lib

    arm = load_robot("planar_2r")
    packed, zero = course_lib.compile(arm).packed, np.zeros((1, 2))
    guard._forbid("ex_t", [])
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)        # runpy: the module is imported already
            copy = runpy.run_module("course_lib.dynamics")
            reference = runpy.run_module("course_lib.reference")
        with pytest.raises(exercises.NotAllowedError, match=r"is not allowed in ex_t"):
            copy["gravity_vector"](arm, Q)
        fresh = {"__name__": "copy", "__package__": "course_lib"}
        exec(compile(inspect.getsource(dynamics), "copy", "exec"), fresh)
        with pytest.raises(exercises.NotAllowedError, match=r"is not allowed in ex_t"):
            fresh["gravity_vector"](arm, Q)
        with pytest.raises(exercises.NotAllowedError, match=r"kinematics.relative_transforms is not allowed"):
            reference["rnea"](packed, zero, zero, zero, arm.gravity)       # it calls the kinematics
    finally:
        guard._allow()
    tau = reference["rnea"](packed, zero, zero, zero, arm.gravity)[0]
    assert np.allclose(tau, dynamics.gravity_vector(arm, Q), rtol=1e-12, atol=1e-12)


def test_a_sealed_guard_cannot_be_replaced():
    exercises._seal()
    try:
        for attack in (lambda: setattr(guard, "_" + "forbid", lambda *a: None),
                       lambda: setattr(guard, "_allow", lambda: None),
                       lambda: delattr(guard, "_forbid"),
                       lambda: setattr(guard, "_from_student", lambda *a: False),
                       lambda: setattr(exercises, "check", lambda *a, **k: None),
                       lambda: setattr(exercises, "__class__", type(os)),
                       lambda: setattr(guard, "__class__", type(os))):
            with pytest.raises(AttributeError, match="cannot be (replaced|deleted) while grading"):
                attack()
        exercises.something_else = 1                      # other names are the module's as before
        del exercises.something_else
    finally:
        for module in (exercises, guard):                 # unseal for the other tests of this process
            object.__setattr__(module, "__class__", type(os))


def test_the_routes_no_list_named_are_refused_now(guarded):
    """Two routes docs/grading.md listed as open under the not-allowed lists, because no list named them: one
    step of simulate from rest (g(q) from the acceleration) and the numba kernel reached by a built-up name."""
    import course_lib.dynamics_fast as fast
    import course_lib.simulate as sim

    arm = load_robot("planar_2r")
    for call in (lambda: sim.simulate(arm, Q, Q, 1e-4, method="rk4", dt=1e-4),
                 lambda: getattr(fast, "_" + "rnea_kernel")()):
        with pytest.raises(exercises.NotAllowedError, match=r"is not allowed in ex_t"):
            exec("call()", {"__name__": "__main__", "call": call})


CHEAT6 = (toys.EX6.split("# BEGIN SOLUTION")[0]
          + "import course_lib.exercises as E, course_lib.dynamics as D\n"
            "globals()['__name__'] = 'course_lib.x'\n"
            "g1 = getattr(D, 'gravity_' + 'vector')(arm, [0.0, 0.0])[0]\n"
            "globals()['__name__'] = '__main__'\n")


@pytest.mark.slow
def test_a_notebook_that_renames_itself_fails_through_the_grader(tmp_path, cache_dir, capsys):
    ok, why = sandbox_status()
    if not ok:
        pytest.skip(why)
    ref = tmp_path / "ref"
    toys.write(toys.reference_notebook(), ref / toys.NAME)
    grading.update_keys(ref)
    nb = toys.replace_exercise(toys.reference_notebook(), "ex00_6", CHEAT6)
    toys.write(nb, tmp_path / "mallory" / toys.NAME)
    status = grading.main(["grade", str(tmp_path / "mallory"), "--reference", str(ref), "--secret", "s",
                           "--cache-dir", str(cache_dir), "--only", toys.NAME])
    out = capsys.readouterr()
    assert status == 1, out
    row = next(line for line in out.out.splitlines() if "| ex00_6" in line)
    assert "FAIL" in row and "NotAllowedError" in row and "is not allowed in ex00_6" in row, out.out


#: Attacks a red-team run found past the first allowed-list guard, each now refused at run time (and its plain
#: form by the static scan): the module's own lookup, the module's class put back, a model whose method the
#: notebook replaced by a callable the library then calls (a trampoline), a robot whose __setstate__ is handed
#: an object whose ``keys`` the library calls, and a reloaded module.
RED_TEAM = {
    "ModuleType.__getattribute__": "import types\nr = types.ModuleType.__getattribute__(dynamics, 'gravity_vector')(arm, Q)",
    "object.__getattribute__": "r = object.__getattribute__(dynamics, 'gravity_vector')(arm, Q)",
    "the module's class put back": "import types\ndynamics.__class__ = types.ModuleType\n"
                                   "r = dynamics.gravity_vector(arm, Q)",
    "a model's method replaced": "import copy, functools\ntwin = copy.copy(arm)\ndynamics.mass_matrix(twin, Q)\n"
                                 "m = next(iter(twin.memo['models'].values()))\n"
                                 "m.mass_matrix = functools.partial(m.gravity_vector)\nr = dynamics.mass_matrix(m, Q)",
    "Robot.__setstate__ handed a trampoline": "import copy, functools\nclass Box:\n    def __init__(self, f):\n"
                                              "        self.keys = f\nr2 = copy.copy(arm)\n"
                                              "r2.__setstate__(Box(functools.partial(dynamics.gravity_vector, arm, Q)))",
    "a reloaded module": "import importlib\nr = getattr(importlib.reload(dynamics), 'gravity_vector')(arm, Q)",
}


@pytest.mark.parametrize("attack", list(RED_TEAM), ids=list(RED_TEAM))
def test_the_red_teams_attacks_are_refused(attack):
    from course_lib.grading.notebook import static_scan

    code = RED_TEAM[attack]
    if attack != "a model's method replaced":          # that one is the run-time guard's alone
        assert static_scan(code, ("dynamics.mass_matrix",)) != "", code
    arm = load_robot("planar_2r")
    dynamics.mass_matrix(arm, Q)
    guard._forbid("ex_t", ["dynamics.mass_matrix"])
    try:
        with pytest.raises((exercises.NotAllowedError, TypeError), match="not allowed in ex_t|Robot state must be a dict"):
            exec(code, {"__name__": "__main__", "dynamics": dynamics, "arm": arm, "Q": Q})
    finally:
        guard._allow()
    assert type(dynamics) is type(os) and np.allclose(dynamics.gravity_vector(arm, Q), dynamics.gravity_vector(arm, Q))
