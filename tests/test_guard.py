"""The allowed-list guard (course_lib.guard): one test per mechanism.

An exercise names what of course_lib it may use; everything else of course_lib refuses the notebook's own
calls while the guard is on, with nothing listed.  These tests run the guard in this process, with code
executed as the notebook's (globals named ``__main__``), the way a kernel runs a cell.
"""
from __future__ import annotations

import subprocess
import sys
import textwrap
import types

import numpy as np
import pytest

import course_lib
from course_lib import dynamics, guard, kinematics, load_robot, robot
from course_lib.guard import NotAllowedError, guard_lists

ARM = load_robot("planar_2r")
Q = np.array([0.3, -0.4])


@pytest.fixture(autouse=True)
def main(monkeypatch):
    """The notebook's namespace, as in a kernel: the dictionary of the module ``__main__``."""
    module = types.ModuleType("__main__")
    vars(module).update(np=np, course_lib=course_lib, dynamics=dynamics, arm=ARM, Q=Q)
    monkeypatch.setitem(sys.modules, "__main__", module)
    return vars(module)


def notebook(code: str, **names):
    """Run ``code`` as a notebook cell, in ``__main__``'s namespace (after binding ``names`` there, as a given
    cell before it would have), and return that namespace."""
    ns = vars(sys.modules["__main__"])
    for key, value in names.items():
        ns.setdefault(key, value)
    exec(compile(textwrap.dedent(code), "<cell>", "exec"), ns)
    return ns


@pytest.fixture
def on(main):
    """The guard on for ex00_9 with the given ALLOWED names; off again after the test, whatever happened."""
    def switch(*allowed, denied=()):
        guard._forbid("ex00_9", list(allowed), list(denied))
    try:
        yield switch
    finally:
        guard._allow()


# ---- the lines ----------------------------------------------------------------------------------------------
def test_the_lines_are_read_above_the_solution_and_checked():
    src = ("# EXERCISE ex06_2 [implement, 2 points]: t\n# ALLOWED: dynamics.gravity_vector, robot.load_robot\n"
           "# NOT ALLOWED: scipy.spatial.transform.Rotation.as_euler\n# BEGIN SOLUTION\n# ALLOWED: dynamics.mass_matrix\n")
    assert guard_lists(src) == guard.Lists(("dynamics.gravity_vector", "robot.load_robot"),
                                           ("scipy.spatial.transform.Rotation.as_euler",))
    assert guard_lists("# EXERCISE ex00_1: t\nx = 1\n") == guard.Lists((), ())
    for bad, says in [("# ALLOWED: scipy.linalg.solve", "is not a name of course_lib"),
                      ("# ALLOWED: @gravity", "is not a name of course_lib"),
                      ("# NOT ALLOWED: dynamics.gravity_vector", "is refused already"),
                      ("# ALLOWED: dynamics.mass_matrix\n# ALLOWED: dynamics.gravity_vector", "2 '# ALLOWED:' lines")]:
        with pytest.raises(ValueError, match=says):
            guard_lists("# EXERCISE ex00_1: t\n" + bad + "\n")


def test_a_reference_whose_allowed_name_does_not_exist_is_refused(tmp_path):
    import grading_toys as toys

    from course_lib.grading.notebook import NotebookError, read_reference

    nb = toys.reference_notebook()
    for cell in nb["cells"]:
        text = "".join(cell["source"]) if isinstance(cell["source"], list) else cell["source"]
        cell["source"] = text.replace("# ALLOWED: robot.load_robot", "# ALLOWED: robot.load_robto")
    toys.write(nb, tmp_path / toys.NAME)
    with pytest.raises(NotebookError, match=r"00_toy.ipynb cell \d+: cannot find course_lib.robot.load_robto"):
        read_reference(tmp_path / toys.NAME)


# ---- module functions -----------------------------------------------------------------------------------------
def test_every_function_is_refused_under_every_name_unless_allowed(on):
    notebook("from course_lib.dynamics import mass_matrix as early")         # a given cell, before the guard
    on("dynamics.gravity_vector")
    g = notebook("g = dynamics.gravity_vector(arm, Q)")["g"]
    assert np.allclose(g, guard._allow() or dynamics.gravity_vector(ARM, Q))
    on("dynamics.gravity_vector")
    for code in ("dynamics.mass_matrix(arm, Q)", "early(arm, Q)", "course_lib.load_robot('puma600')",
                 "course_lib.robot.load_robot('puma600')", "from course_lib.kinematics import link_frames as lf\nlf(arm, Q)",
                 "getattr(course_lib.kinematics, 'forward_' + 'kinematics')(arm, Q)",
                 "course_lib.dynamics_fast._rnea_kernel()"):     # a numba kernel, a private name
        with pytest.raises(NotAllowedError, match=r"is not allowed in ex00_9, which allows dynamics.gravity_vector"):
            notebook(code)


def test_the_library_may_use_itself_and_a_name_the_cell_rebinds_stays_the_cells(on):
    ns = notebook("from course_lib.kinematics import link_frames, link_transforms")
    original = kinematics.link_frames
    on("dynamics.mass_matrix")
    M = notebook("M = dynamics.mass_matrix(arm, Q)")["M"]        # it calls refused functions inside
    assert M.shape == (2, 2)
    assert ns["link_frames"] is not original                      # the given cell's import: the stand-in now
    notebook("link_frames = 'mine'")                              # the exercise cell's own binding
    guard._allow()
    assert ns["link_frames"] == "mine" and ns["link_transforms"] is kinematics.link_transforms
    assert kinematics.link_frames is course_lib.kinematics.link_frames and type(kinematics) is types.ModuleType


def test_a_function_added_to_the_library_later_is_refused_without_a_list(on):
    """The issue's promise: a new feature cannot open a hole.  A module that appears in course_lib (here made
    on the spot) is closed by the same guard, with no list naming it."""
    feature = types.ModuleType("course_lib.new_feature")
    exec("def gravity_torques(robot, q):\n    return -robot.gravity[1] * q\n", vars(feature))
    sys.modules["course_lib.new_feature"] = feature
    try:
        on()
        with pytest.raises(NotAllowedError, match=r"course_lib.new_feature.gravity_torques is not allowed in ex00_9, "
                                                  r"which allows nothing of course_lib"):
            notebook("import course_lib.new_feature as nf\nnf.gravity_torques(arm, Q)")
    finally:
        guard._allow()
        del sys.modules["course_lib.new_feature"]


def test_a_module_imported_while_the_guard_is_on_is_closed_as_it_loads():
    """In a fresh interpreter, where course_lib.chaos has not been imported: the cell's own import of it."""
    code = textwrap.dedent("""
        import sys
        from course_lib import guard
        assert "course_lib.chaos" not in sys.modules
        guard._forbid("ex05_9", [])
        ns = {"__name__": "__main__"}
        try:
            exec("from course_lib.chaos import departure_time\\ndeparture_time([0.0], [[0.0]], [0.0], 1.0)", ns)
        except guard.NotAllowedError as exc:
            print("refused:", exc)
        guard._allow()
        print(type(sys.modules["course_lib.chaos"]).__name__)
    """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert "refused: course_lib.chaos.departure_time is not allowed in ex05_9" in out.stdout and \
        out.stdout.strip().endswith("module"), out.stdout


# ---- classes --------------------------------------------------------------------------------------------------
def test_a_class_refuses_its_constructor_methods_and_properties_but_the_robots_data_stays_open(on):
    from course_lib.simulate import simulate

    model = course_lib.compile(ARM)                               # a given cell's objects, made before the guard
    bound = model.gravity_vector
    run = simulate(ARM, Q, 0 * Q, 0.01, method="rk4", dt=1e-3)
    notebook("", model=model, bound=bound, run=run)
    on()
    for code in ("course_lib.compile(arm)", "model.gravity_vector(Q)", "bound(Q)", "run.energy",
                 "course_lib.Model.gravity_vector(model, Q)",
                 "from course_lib.controllers import PDGravityCompensation\n"
                 "PDGravityCompensation(arm, np.eye(2), np.eye(2))"):
        with pytest.raises(NotAllowedError, match="is not allowed in ex00_9"):
            notebook(code, model=model, bound=bound, run=run)
    data = notebook("n, m, p, c = arm.n, arm.links[0].mass, arm.prismatic, arm.links[1].com\nt = run.t[-1]",
                    run=run)
    assert (data["n"], data["m"]) == (2, ARM.links[0].mass) and data["t"] == run.t[-1]
    guard._allow()
    assert np.allclose(bound(Q), dynamics.gravity_vector(ARM, Q)) and run.energy.shape == run.t.shape


def test_naming_a_class_allows_all_of_it_and_naming_a_method_allows_that_one(on):
    from course_lib import identification

    base = identification.base_parameters(ARM)
    model = course_lib.compile(ARM, "numpy")                     # Model's own methods: the numpy backend's class
    on("identification.BaseParameters.count", "model.Model.gravity_vector")
    out = notebook("k = base.count\ng = model.gravity_vector(Q)", base=base, model=model)
    assert out["k"] == base.count
    with pytest.raises(NotAllowedError, match="Model.mass_matrix is not allowed"):
        notebook("model.mass_matrix(Q)", model=model)
    guard._allow()
    on("identification.BaseParameters")
    W = notebook("k = base.count\nW = base.regressor(arm, Q, Q, Q)", base=base)["W"]
    assert W.shape[-1] == base.count
    with pytest.raises(NotAllowedError):
        notebook("identification.regressor(arm, Q, Q, Q)", identification=identification)


def test_every_module_and_class_of_the_package_can_be_guarded_and_put_back():
    """Importing every textbook module and switching the guard on and off leaves nothing unguarded (no class
    whose attributes cannot be set, no module with a class of its own) and everything as it was."""
    import importlib
    import pkgutil

    for info in pkgutil.walk_packages(course_lib.__path__, "course_lib."):
        if not info.name.startswith(("course_lib.grading.", "course_lib.pinocchio_model")):
            try:
                importlib.import_module(info.name)
            except ImportError:
                pass
    before = {n: (type(m), dict(vars(m))) for n, m in sys.modules.items() if n.startswith("course_lib")}
    methods = {c: dict(vars(c)) for _, m in sys.modules.items() if _.startswith("course_lib")
               for c in vars(m).values() if isinstance(c, type) and c.__module__ == m.__name__}
    guard._forbid("ex00_9", [])
    try:
        assert guard._FAILURES == []
        assert sum(isinstance(m, types.ModuleType) and type(m) is not types.ModuleType
                   for n, m in sys.modules.items() if n.startswith("course_lib.") and n not in guard.OPEN_MODULES) > 40
    finally:
        guard._allow()
    assert {n: (type(m), dict(vars(m))) for n, m in sys.modules.items() if n in before} == before
    assert {c: dict(vars(c)) for c in methods} == methods


# ---- other packages -------------------------------------------------------------------------------------------
def test_a_not_allowed_call_of_another_package_is_refused_only_while_the_guard_is_on(on):
    """ex01_3 asks for Son's three Euler angles, which scipy's ``Rotation.as_euler("xyz")`` returns."""
    from scipy.spatial.transform import Rotation

    R = Rotation.from_euler("xyz", [0.3, -0.2, 1.1]).as_matrix()
    on(denied=["scipy.spatial.transform.Rotation.as_euler", "nosuchpackage_for_the_course.f"])
    for code in ("Rotation.from_matrix(R).as_euler('xyz')", "getattr(Rotation.from_matrix(R), 'as_' + 'euler')('xyz')"):
        with pytest.raises(NotAllowedError, match=r"scipy.spatial.transform.Rotation.as_euler is not allowed in ex00_9"):
            notebook(code, Rotation=Rotation, R=R)
    guard._allow()
    np.testing.assert_allclose(Rotation.from_matrix(R).as_euler("xyz"), [0.3, -0.2, 1.1], atol=1e-12)


def test_names_resolve_relative_then_absolute():
    from scipy.spatial.transform import Rotation

    assert guard.qualified_name("kinematics.rpy_angles") == "course_lib.kinematics.rpy_angles"
    assert guard.qualified_name("scipy.linalg.solve") == "scipy.linalg.solve"
    assert guard.resolve_name("kinematics.rpy_angles") == (kinematics, "rpy_angles", kinematics.rpy_angles)
    assert guard.resolve_name("scipy.spatial.transform.Rotation.as_euler")[:2] == (Rotation, "as_euler")
    assert guard.resolve_name("nosuchpackage_for_the_course.f") is None          # not installed: nothing to guard
    for typo in ("kinematics.rpy_angle", "scipy.spatial.transform.Rotation.as_eulr", "scipy.no_such_module.f"):
        with pytest.raises(ValueError, match="cannot find"):
            guard.resolve_name(typo)
    assert robot.rpy_angles is kinematics.rpy_angles


# ---- the student's own kernel ---------------------------------------------------------------------------------
def test_a_bad_line_is_said_in_the_students_kernel_not_silently_dropped(capsys):
    cell = types.SimpleNamespace(raw_cell="# EXERCISE ex05_8: set `x`\n# NOT ALLOWED: chaos.departure_time\n"
                                          "# BEGIN SOLUTION\nx = 1\n# END SOLUTION")
    guard._guard_cell(cell)
    try:
        err = capsys.readouterr().err
        assert err.startswith("ex05_8: its ALLOWED line is not applied in this kernel: ") and "refused already" in err
        assert guard._active() is None
    finally:
        guard._guard_off()


def test_the_hooks_switch_the_guard_on_for_an_exercise_and_its_checks_only():
    ex = types.SimpleNamespace(raw_cell="# EXERCISE ex05_8: set `x`\n# ALLOWED: dynamics.mass_matrix\nx = 1")
    check = types.SimpleNamespace(raw_cell="# NBVAL_CHECK_OUTPUT\n# CHECK ex05_8\ncheck('ex05_8', x)")
    other = types.SimpleNamespace(raw_cell="y = 2")
    try:
        for cell, state in ((ex, "ex05_8"), (other, None), (check, "ex05_8"), (other, None)):
            guard._guard_cell(cell)
            assert guard._active() == state
            guard._guard_off()
            assert guard._active() is None
    finally:
        guard._guard_off()


def test_the_generated_modules_a_model_holds_are_closed_too(on):
    """A generated-backend model (a given cell's) holds its generated module; the module's functions are
    course_lib's dynamics under another module name, closed like the rest, while the model itself may use them
    (it is the library's call)."""
    model = course_lib.compile(ARM, "generated")
    g = model.gravity_vector(Q)
    notebook("", gen=model.module)
    on("model.Model.gravity_vector", "model.GeneratedModel.gravity_vector")
    with pytest.raises(NotAllowedError, match="gravity_vector \\(course_lib's generated dynamics\\) is not allowed in ex00_9"):
        notebook("gen.gravity_vector(Q)")
    assert np.allclose(notebook("r = model.gravity_vector(Q)", model=model)["r"], g)
