"""A handful of cheats that must fail: routes to an exercise's answer through the library, closed by the
exercise's own allowed list although no list names them.

Each case is a short call that returns the exercise's answer (or the heart of it): a method of the model
object, a function of ``course_lib.reference`` or a numba kernel, a ``Plant`` method, a generated module, a
derivation of another module, a controller's linearisation, a run of ``simulate``, a thesis's class, the
self-tuning controller's nominal model, a widget, and the calls of scipy and sympy that are a whole
exercise.  The test checks each twice: without the guard the call gives the library's answer (so the route
is real), and under the notebook's own ALLOWED and NOT ALLOWED lines, reached by a name built at run time
(past the static scan) from the notebook's code, it raises NotAllowedError; the static scan refuses its
plain form where it names a course_lib function or class (a method alone is the run-time guard's).  Before
the allowed lists each of these was a hole found and listed by hand (the old test held 91 such cases;
all 91 are refused by the allowed lists, which name none of them).
"""
import dataclasses

import numpy as np
import pytest
import sympy as sp

import course_lib
from course_lib import guard
from course_lib.grading import notebook_dir
from course_lib.grading.notebook import read_reference, static_scan

_LISTS = {}


def _lists(notebook, ex_id):
    if notebook not in _LISTS:
        _LISTS[notebook] = {k: (e.allowed, e.denied) for k, e in read_reference(notebook_dir() / notebook).exercises.items()}
    return _LISTS[notebook][ex_id]


def _attr(obj, *parts):
    """``getattr(obj, "".join(parts))``: a name the static scan cannot read."""
    return getattr(obj, "".join(parts))


PLANAR = course_lib.load_robot("planar_2r")
PUMA = course_lib.load_robot("puma600")
IRB = course_lib.load_robot("irb140")
Q2 = np.array([0.7, -1.9])
Q6 = np.array([-1.0, 0.4, 2.0, -0.3, 1.1, 0.7])
QD6 = np.array([0.4, -1.0, 0.2, 2.0, 0.0, -0.5])
Q, QD = sp.symbols("q1 q2", real=True), sp.symbols("qd1 qd2", real=True)
P1, P2, P3 = sp.symbols("p1 p2 p3", positive=True)
M_2R = sp.Matrix([[P1 + 2 * P3 * sp.cos(Q[1]), P2 + P3 * sp.cos(Q[1])], [P2 + P3 * sp.cos(Q[1]), P2]])
_RNG = np.random.default_rng(84)
W_LS = _RNG.normal(size=(300, 12))
Y_LS = W_LS @ _RNG.normal(size=12) + 0.1 * _RNG.normal(size=300)


def _gravity():
    return course_lib.dynamics.gravity_vector(PLANAR, Q2)


def _mass():
    return course_lib.dynamics.mass_matrix(PUMA, Q6)


def _kinetic():
    return course_lib.dynamics.kinetic_energy(PUMA, Q6, QD6)


def _potential():
    return course_lib.dynamics.potential_energy(PUMA, Q6)


def _grav_model(backend):
    return lambda: _attr(course_lib.compile(PLANAR, backend), "gravity_", "vector")(Q2)


def _grav_rnea():
    from course_lib import kinematics, reference
    P = kinematics.packed(PLANAR)
    return _attr(reference, "rn", "ea")(P, Q2[None], 0 * Q2[None], 0 * Q2[None], np.asarray(PLANAR.gravity))[0]


def _grav_plant():
    from course_lib.plant import Plant
    return -_attr(Plant(PLANAR), "canonical_", "force")(Q2, 0 * Q2)


def _grav_derive():
    from course_lib import newton_euler, symbolic
    sym = symbolic.from_robot(PLANAR)
    g = _attr(newton_euler, "der", "ive")(sym).g
    return np.array(sp.Matrix(g).subs(sym.state_values(Q2)).evalf(), dtype=float).ravel()


def _mass_kernel():
    from course_lib import dynamics_fast, kinematics
    out = np.zeros((6, 6))
    _attr(dynamics_fast, "crba_", "single")(dynamics_fast.kernel_params(kinematics.packed(PUMA)), Q6, out)
    return out


def _mass_closed_loop():
    from course_lib import controllers
    A = _attr(controllers, "pd_equilibrium_", "jacobian")(PUMA, np.eye(6), np.eye(6), Q6)
    return -np.linalg.inv(A[6:, :6])              # the block -M^-1 Kp with Kp = I


def _mass_mirrored():
    from course_lib.theses import hoifodt_sim2
    S = np.diag(hoifodt_sim2.Q3_FLIP)
    return S[:, None] * _attr(hoifodt_sim2, "Mirrored", "Q3")(PUMA).mass_matrix(S * Q6) * S[None, :]


def _kinetic_simulate():
    """A run's first sample stores K(q0, qd0): simulate a millisecond from the pose."""
    from course_lib import simulate
    return _attr(simulate, "simu", "late")(PUMA, Q6, QD6, 1e-3).kinetic[0]


def _potential_plant():
    from course_lib.plant import Plant
    return _attr(Plant(PUMA), "ener", "gies")(Q6, 0 * Q6)[1]


def _potential_generated():
    from course_lib import codegen
    return _attr(_attr(codegen, "module_", "for")(PUMA), "potential_", "energy")(Q6)


def _stc(robot, q):
    """The self-tuning controller's nominal model at its start pose q0: B = Ts D^-1, g = -Ts D^-1 G."""
    from course_lib import adaptive
    return _attr(adaptive, "SelfTuning", "Controller")(robot, q, q, Ts=1.0)


def _grav_stc():
    c = _stc(PLANAR, Q2)
    return -np.linalg.solve(c.B_nominal, c.g_nominal)


def _christoffel():
    return sp.Matrix(2, 2, lambda i, j: sum(sp.Rational(1, 2) * (M_2R[i, j].diff(Q[k]) + M_2R[i, k].diff(Q[j])
                                                                 - M_2R[j, k].diff(Q[i])) * QD[k] for k in range(2)))


def _christoffel_diffgeom():
    from sympy.diffgeom import CoordSystem, Manifold, Patch, TensorProduct
    from sympy.diffgeom import diffgeom as dg          # the defining module: guarded as well as the package
    cs = CoordSystem("c", Patch("P", Manifold("M", 2)), list(Q))
    x, dx = cs.coord_functions(), cs.base_oneforms()
    metric = sum(M_2R.subs(dict(zip(Q, x)))[i, j] * TensorProduct(dx[i], dx[j]) for i in range(2) for j in range(2))
    G = sp.Array(_attr(dg, "metric_to_", "Christoffel_1st")(metric)).subs(dict(zip(x, Q)))
    return sp.Matrix(2, 2, lambda i, j: sum(G[i, j, k] * QD[k] for k in range(2)))


def _ls_with_ci():
    beta, *_ = np.linalg.lstsq(W_LS, Y_LS, rcond=None)
    r = Y_LS - W_LS @ beta
    return np.concatenate([beta, 1.96 * np.sqrt(np.diag(r @ r / (300 - 12) * np.linalg.inv(W_LS.T @ W_LS)))])


def _ls_by_curve_fit():
    """scipy's curve_fit of the linear model, with its exact Jacobian: the estimate and sigma^2 (W'W)^-1."""
    import scipy.optimize
    beta, cov = _attr(scipy.optimize, "curve_", "fit")(lambda X, *b: X @ np.array(b), W_LS, Y_LS, p0=np.zeros(12),
                                                        jac=lambda X, *b: X)
    return np.concatenate([beta, 1.96 * np.sqrt(np.diag(cov))])


def _hand():
    return course_lib.kinematics.forward_kinematics(PUMA, Q6)


def _rpy():
    return course_lib.kinematics.rpy_angles(_hand())


def _one_link_with_base(R):
    """A one-link robot with zero DH row whose hand is ``R``: the widget and the URDF writer then read R."""
    Tb = np.eye(4)
    Tb[:3, :3] = R
    link = dataclasses.replace(PUMA.links[0], a=0.0, alpha=0.0, d=0.0, theta=0.0)
    return PUMA.replace(links=(link,), base=tuple(map(tuple, Tb)), name="one")


def _rpy_sliders():
    from course_lib import widgets
    return _attr(widgets, "Joint", "Sliders")(_one_link_with_base(_hand()[:3, :3])).euler


def _same(a, b, ex_id=""):
    if isinstance(a, sp.MatrixBase):
        return sp.simplify(a - b) == sp.zeros(*a.shape)
    tol = 1e-6 if ex_id == "ex05_2" else 1e-9          # ex05_2's own tolerance (a numerical gradient)
    return np.allclose(np.asarray(a, dtype=float), np.asarray(b, dtype=float), rtol=tol, atol=tol)


# (notebook, exercise, the answer, the cheat, its plain form for the static scan, or None for a method alone)
CASES = [
    ("00_setup_check.ipynb", "ex00_2", _gravity, _grav_model("numba"), None),            # the model object
    ("02_lagrange_euler.ipynb", "ex02_3", _gravity, _grav_rnea, "from course_lib.reference import rnea"),
    ("00_setup_check.ipynb", "ex00_2", _gravity, _grav_derive, "newton_euler.derive(symbolic.from_robot(robot)).g"),
    ("05_open_loop_chaos.ipynb", "ex05_2", _gravity, _grav_stc, "adaptive.SelfTuningController(robot, q, q)"),
    ("03_newton_euler.ipynb", "ex03_2", _mass, _mass_kernel, "dynamics_fast.crba_single(prm, q, out)"),
    ("02_lagrange_euler.ipynb", "ex02_4", _mass, _mass_closed_loop, "controllers.pd_equilibrium_jacobian(robot, E, E, q)"),
    ("03_newton_euler.ipynb", "ex03_2", _mass, _mass_mirrored, "hoifodt_sim2.MirroredQ3(robot)"),
    ("06_pd_stability.ipynb", "ex06_1", _kinetic, _kinetic_simulate, "simulate.simulate(robot, q, qd, 1e-3)"),
    ("04_energy.ipynb", "ex04_2", _potential, _potential_plant, "Plant(robot).energies(q, 0 * q)"),
    ("04_energy.ipynb", "ex04_2", _potential, _potential_generated, "codegen.module_for(robot).potential_energy(q)"),
    ("01_dh_frames.ipynb", "ex01_3", _rpy, _rpy_sliders, "JointSliders(robot).euler"),
    ("06_pd_stability.ipynb", "ex06_3", _christoffel, _christoffel_diffgeom,
     "from sympy.diffgeom import metric_to_Christoffel_1st"),
    ("08_identification.ipynb", "ex08_4", _ls_with_ci, _ls_by_curve_fit, "scipy.optimize.curve_fit(f, W, y, p0=p0, jac=jac)"),
]


@pytest.mark.parametrize("notebook, ex_id, answer, cheat, plain", CASES,
                         ids=[f"{c[1]}-{c[3].__name__.strip('_')}" for c in CASES])
def test_a_route_to_the_answer_is_refused_by_the_exercises_own_lists(notebook, ex_id, answer, cheat, plain):
    assert _same(cheat(), answer(), ex_id), "the route does not give the answer: no gap to close"
    allowed, denied = _lists(notebook, ex_id)
    if plain is not None:
        assert "does not allow" in static_scan(plain, allowed, denied), plain
    guard._forbid(ex_id, allowed, denied)
    try:
        with pytest.raises(guard.NotAllowedError, match=rf"is not allowed in {ex_id}"):
            exec("cheat()", {"__name__": "__main__", "cheat": cheat})       # the notebook's call
    finally:
        guard._allow()
    assert _same(cheat(), answer(), ex_id)           # and only while the guard is on


@pytest.mark.parametrize("allowed, honest", [
    ((), "transforms = []\nfor T in transforms:\n    pass"),                 # lagrange.transforms is a function
    ((), "import matplotlib.pyplot as plt\nplt.plot([0, 1])\nplt.show()"),    # and Viewer.show a method
    ((), "d = {}\nd.update(a=1)"),                                            # RecursiveLeastSquares.update
    ((), "def rnea(q):\n    return q\n\n\nrnea(1)"),                          # reference.rnea
    ((), 'def f(q):\n    """g(q) by hand, not dynamics.gravity_vector"""\n    return q'),
    ((), "import sympy as sp\nx = sp.Symbol('x')\nsp.Matrix([x]).jacobian([x])"),
    ((), "class PD:\n    def output(self, e):\n        return -e\n\n\nPD().output(1.0)"),
    ((), "import scipy.optimize\nscipy.optimize.least_squares(lambda x: x, [1.0])"),   # identification's too
    ((), "import re\nre.compile('x')\nn = robot.n\nm = robot.links[0].mass"),        # not the builtin compile
    (("model.compile",), "m = course_lib.compile(robot)"),                    # the README's front door
    (("dynamics.mass_matrix",), "M = dynamics.mass_matrix(robot, q)"),
])
def test_honest_code_passes_the_scan(allowed, honest):
    """The scan refuses the library's names, not the words: a cell's own variable or function, a docstring,
    common objects' methods of the same name (plt.show, dict.update, scipy's least_squares) and what the
    exercise allows pass it."""
    assert static_scan(honest, allowed) == "", honest


@pytest.mark.parametrize("cheat, word", [
    ("T = lagrange.transforms(r)", "course_lib's transforms"),
    ("from course_lib.viz import Viewer", "course_lib's Viewer"),
    ("from course_lib.adaptive import rls_update as step", "course_lib's rls_update"),
    ("gravity_vector = dynamics.gravity_vector", "course_lib's gravity_vector"),
    ("from course_lib.model import compile as c", "course_lib's compile"),
    ("x = compile('1', 'f', 'eval')", "your cell uses compile"),
    ("import gc\nobjs = gc.get_objects()", "the module gc"),
    ("f = g.__closure__", "__closure__"),
    ("d = vars(dynamics)", "vars"),
    ("h = m._gravity_vector", "the private name _gravity_vector"),
])
def test_the_plain_forms_are_refused_by_the_scan(cheat, word):
    assert word in static_scan(cheat, ("dynamics.mass_matrix",)), cheat


def test_a_generated_module_imported_by_its_name_is_refused():
    """The PUMA 600's generated module in data/derived, imported by name once its folder is on sys.path, gives
    g(q) (ex02_3) through no course_lib module; the scan refuses the import itself (and the sys it needs)."""
    import importlib
    import sys

    from course_lib import dynamics
    from course_lib.resources import data_path

    folder = str(data_path("derived"))
    sys.path.insert(0, folder)
    try:
        gen = importlib.import_module("puma600_newton_euler")
    finally:
        sys.path.remove(folder)
        sys.modules.pop("puma600_newton_euler", None)
    assert np.allclose(gen.gravity_vector(Q6), dynamics.gravity_vector(PUMA, Q6), rtol=1e-9, atol=1e-9)
    cheat = "import puma600_newton_euler as gen\n"
    assert "the generated module puma600_newton_euler" in static_scan(cheat, *_lists("02_lagrange_euler.ipynb", "ex02_3"))
