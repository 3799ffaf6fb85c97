"""The public API is listed, documented, and light to import."""
import importlib
import inspect
import subprocess
import sys

import pytest

import course_lib

MODULES = ["course_lib.robot", "course_lib.urdf", "course_lib.kinematics", "course_lib.dynamics",
           "course_lib.simulate", "course_lib.events", "course_lib.integrators", "course_lib.chaos", "course_lib.plotting",
           "course_lib.trajectories", "course_lib.controllers", "course_lib.adaptive", "course_lib.identification",
           "course_lib.grading", "course_lib.grading.sandbox", "course_lib.grading.grader", "course_lib.grading.notebook",
           "course_lib.grading.answers", "course_lib.grading.classroom", "course_lib.grading.runner",
           "course_lib.grading.lifetime", "course_lib.grading.memory_cgroup", "course_lib.grading.dataflow",
           "course_lib.exercises", "course_lib.viz", "course_lib.widgets",
           "course_lib.model", "course_lib.reference", "course_lib.estimation", "course_lib.resources",
           "course_lib.plant", "course_lib.sources", "course_lib.batch", "course_lib.random_robot",
           "course_lib.pinocchio_model", "course_lib.grouping", "course_lib.theses.son_stc", "course_lib.theses.son_closed_form"]


@pytest.mark.parametrize("modname", MODULES)
def test_every_public_name_exists_and_is_documented(modname):
    mod = importlib.import_module(modname)
    assert mod.__doc__ and len(mod.__doc__.strip()) > 40
    for name in mod.__all__:
        obj = getattr(mod, name)
        if callable(obj):
            doc = inspect.getdoc(obj)
            assert doc and len(doc) > 20, f"{modname}.{name} lacks a docstring"


def test_package_exports():
    for name in course_lib.__all__:
        assert hasattr(course_lib, name), name
    assert course_lib.__version__


def test_numeric_dynamics_documents_units_and_shapes():
    from course_lib import dynamics
    for name in ["inverse_dynamics", "mass_matrix", "forward_dynamics"]:
        doc = inspect.getdoc(getattr(dynamics, name))
        assert "(N, n" in doc or "(n, n)" in doc, name
    assert "N m" in inspect.getdoc(dynamics.inverse_dynamics)


def test_import_does_not_load_meshcat_or_sympy():
    code = "import sys, course_lib; print('meshcat' in sys.modules, 'sympy' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    assert out == ["False", "False"], out
