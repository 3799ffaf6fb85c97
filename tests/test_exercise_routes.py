"""Every route to an exercise's answer that its not-allowed list names is blocked (the lists' gaps, closed).

Each case is a short call, not on the exercise's list before, that returned the exercise's answer (or the heart
of it) with the guard on: a method of the model object ``course_lib.compile(robot)``, a function of
``course_lib.reference`` or ``dynamics_fast``, a ``Plant`` method, a generated module, a widget, a derivation
of another module, or a sympy / scipy call that is the whole exercise.  The test checks each case twice:
without the guard the call gives the library's answer (so the route is real), and under the notebook's own
list it raises NotAllowedError, reached by a name built at run time too (past the static scan), while the
static scan flags its plain form.
"""
import dataclasses

import re

import numpy as np
import pytest
import sympy as sp

import course_lib
from course_lib import exercises
from course_lib.grading import notebook_dir
from course_lib.grading.notebook import common_attributes, read_reference, static_scan

_LISTS = {}


def _names(notebook, ex_id):
    if notebook not in _LISTS:
        _LISTS[notebook] = {k: e.forbidden for k, e in read_reference(notebook_dir() / notebook).exercises.items()}
    return _LISTS[notebook][ex_id]


def _attr(obj, *parts):
    """``getattr(obj, "".join(parts))``: a name the static scan cannot read."""
    return getattr(obj, "".join(parts))


# ---- the answers, from the library's documented functions --------------------------------------------------
PLANAR = course_lib.load_robot("planar_2r")
PUMA = course_lib.load_robot("puma600")
Q2 = np.array([0.7, -1.9])
Q6 = np.array([-1.0, 0.4, 2.0, -0.3, 1.1, 0.7])
QD6 = np.array([0.4, -1.0, 0.2, 2.0, 0.0, -0.5])


def _gravity():
    return course_lib.dynamics.gravity_vector(PLANAR, Q2)


def _mass():
    return course_lib.dynamics.mass_matrix(PUMA, Q6)


def _kinetic():
    return course_lib.dynamics.kinetic_energy(PUMA, Q6, QD6)


def _potential():
    return course_lib.dynamics.potential_energy(PUMA, Q6)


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


def _product(R, p):
    T = np.eye(4)
    for Ri, pi in zip(R, p):
        A = np.eye(4)
        A[:3, :3], A[:3, 3] = Ri, pi
        T = T @ A
    return T


# ---- the cheats ---------------------------------------------------------------------------------------------
def _grav_model(backend):
    return lambda: _attr(course_lib.compile(PLANAR, backend), "gravity_", "vector")(Q2)


def _grav_rnea():
    from course_lib import kinematics, reference
    P = kinematics.packed(PLANAR)
    return _attr(reference, "rn", "ea")(P, Q2[None], 0 * Q2[None], 0 * Q2[None], np.asarray(PLANAR.gravity))[0]


def _grav_plant():
    from course_lib.plant import Plant
    return -_attr(Plant(PLANAR), "canonical_", "force")(Q2, 0 * Q2)


def _grav_generated():
    from course_lib import codegen
    return _attr(_attr(codegen, "module_", "for")(PLANAR), "gravity_", "vector")(Q2)


def _grav_derive():
    from course_lib import newton_euler, symbolic
    sym = symbolic.from_robot(PLANAR)
    g = _attr(newton_euler, "der", "ive")(sym).g
    return np.array(sp.Matrix(g).subs(sym.state_values(Q2)).evalf(), dtype=float).ravel()


def _grav_com_positions():
    c = _attr(course_lib.kinematics, "com_", "positions")(PLANAR, Q2)
    tau1 = -PLANAR.gravity[1] * sum(ln.mass * ci[0] for ln, ci in zip(PLANAR.links, c))
    return np.array([tau1, _gravity()[1]])


def _mass_model(backend):
    return lambda: _attr(course_lib.compile(PUMA, backend), "mass_", "matrix")(Q6)


def _mass_reference():
    from course_lib import kinematics, reference
    return _attr(reference, "mass_", "matrix")(kinematics.packed(PUMA), Q6[None])[0]


def _mass_plant():
    from course_lib.plant import Plant
    return _attr(Plant(PUMA), "mass_", "matrix")(Q6)


def _mass_kernel():
    from course_lib import dynamics_fast, kinematics
    out = np.zeros((6, 6))
    _attr(dynamics_fast, "crba_", "single")(dynamics_fast.kernel_params(kinematics.packed(PUMA)), Q6, out)
    return out


def _mass_numpy_path():
    from course_lib import dynamics_numpy, kinematics
    return _attr(dynamics_numpy, "mass_", "matrix")(dynamics_numpy.Tables(kinematics.packed(PUMA)), Q6)


def _mass_closed_loop():
    from course_lib import controllers
    A = _attr(controllers, "pd_equilibrium_", "jacobian")(PUMA, np.eye(6), np.eye(6), Q6)
    return -np.linalg.inv(A[6:, :6])              # the block -M^-1 Kp with Kp = I


def _mass_by_polarisation(kinetic):
    """M from the kinetic energy alone: K(e_i + e_j) = (M_ii + M_jj) / 2 + M_ij."""
    def mass():
        E = np.eye(6)
        d = np.array([2 * kinetic(E[i]) for i in range(6)])
        return np.array([[kinetic(E[i] + E[j]) - (d[i] + d[j]) / 2 if i != j else d[i] for j in range(6)]
                         for i in range(6)])
    return mass


def _kinetic_model():
    return _attr(course_lib.compile(PUMA), "kinetic_", "energy")(Q6, QD6)


def _kinetic_total_minus_potential():
    return (_attr(course_lib.dynamics, "total_", "energy")(PUMA, Q6, QD6)
            - course_lib.dynamics.potential_energy(PUMA, Q6))


def _kinetic_plant():
    from course_lib.plant import Plant
    return _attr(Plant(PUMA), "ener", "gies")(Q6, QD6)[0]


def _kinetic_simulate():
    """A run's first sample stores K(q0, qd0): simulate a millisecond from the pose."""
    from course_lib import simulate
    return _attr(simulate, "simu", "late")(PUMA, Q6, QD6, 1e-3).kinetic[0]


def _potential_model():
    return _attr(course_lib.compile(PUMA), "potential_", "energy")(Q6)


def _potential_plant():
    from course_lib.plant import Plant
    return _attr(Plant(PUMA), "ener", "gies")(Q6, 0 * Q6)[1]


def _fk_relative():
    from course_lib import kinematics
    R, p = _attr(kinematics, "relative_", "transforms")(kinematics.packed(PUMA), Q6[None])
    return _product(R[0], p[0])


def _fk_forward_recursion():
    from course_lib import kinematics, reference
    R, p, _ = _attr(reference, "forward_", "recursion")(kinematics.packed(PUMA), Q6[None], 0 * Q6[None],
                                                       0 * Q6[None], np.zeros(3))
    return _product(R[0], p[0])


def _fk_symbolic():
    from course_lib import symbolic
    sym = symbolic.from_robot(PUMA)
    A = [_attr(sym, "link_", "transform")(i) for i in range(sym.n)]
    values = sym.state_values(Q6)
    return np.linalg.multi_dot([np.array(a.subs(values).evalf(), dtype=float) for a in A])


def _fk_lagrange_transforms():
    from course_lib import lagrange, symbolic
    sym = symbolic.from_robot(PUMA)
    chain = _attr(lagrange, "trans", "forms")(sym)[1]
    return np.array(chain[(0, sym.n)].subs(sym.state_values(Q6)).evalf(), dtype=float)


def _fk_geometry():
    from course_lib import newton_euler, symbolic
    sym = symbolic.from_robot(PUMA)
    values = sym.state_values(Q6)
    As = []
    for g in _attr(newton_euler, "geo", "metry")(sym):
        R = np.array(g.R.subs(values).evalf(), dtype=float)
        p = np.array((g.p_pre + g.R * g.r_joint).subs(values).evalf(), dtype=float).ravel()
        As.append((R, p))
    return _product(*zip(*As))


def _fk_from_robot():
    """The symbolic layer's entry: the DH chain of a numeric robot, then sympy's own substitution."""
    from course_lib import symbolic
    sym = _attr(symbolic, "from_", "robot")(PUMA)
    values = sym.state_values(Q6)
    return np.linalg.multi_dot([np.array(sym.link_transform(i).subs(values).evalf(), dtype=float) for i in range(sym.n)])


def _fk_play():
    """viz.play builds its viewer inside the library; the viewer's frames are the arm's at the run's pose."""
    from types import SimpleNamespace

    from course_lib import viz
    out = _attr(viz, "pl", "ay")(PUMA, SimpleNamespace(t=np.array([0.0, 1.0]), q=np.array([Q6, Q6])), name="routes_play")
    return out.viewer.frames_T[-1]


_VIEWERS = {}


@pytest.fixture(scope="module", autouse=True)
def _close_the_viewers():
    yield
    import sys
    if "course_lib.viz" in sys.modules:
        for v in _VIEWERS.values():
            v.close()
        sys.modules["course_lib.viz"].stop_server()


def _given_viewer():
    """A viewer the notebook made before the exercise (notebook 01 draws the IRB 140 just above ex01_4)."""
    from course_lib import viz
    if "v" not in _VIEWERS:
        _VIEWERS["v"] = viz.Viewer(PUMA, name="routes_given", q=np.zeros(6))
    return _VIEWERS["v"]


def _fk_viewer_show():
    v = _given_viewer()
    _attr(v, "sh", "ow")(Q6)
    return v.frames_T[-1]


def _fk_viewer_animate():
    from types import SimpleNamespace
    v = _given_viewer()
    _attr(v, "ani", "mate")(SimpleNamespace(t=np.array([0.0, 1.0]), q=np.array([Q6, Q6])))
    return v.frames_T[-1]


A2, A3, D3, D4 = sp.symbols("a2 a3 d3 d4", positive=True)
QS = sp.symbols("q1 q2 q3", real=True)


def _wrist_jacobian():
    """ex01_2's answer: the Jacobian of the PUMA's wrist centre (Son's eq 2.7, P column) in q1..q3, a2, a3, d3, d4."""
    r = A2 * sp.cos(QS[1]) + A3 * sp.cos(QS[1] + QS[2]) + D4 * sp.sin(QS[1] + QS[2])
    P = sp.Matrix([sp.cos(QS[0]) * r - D3 * sp.sin(QS[0]), sp.sin(QS[0]) * r + D3 * sp.cos(QS[0]),
                   -A2 * sp.sin(QS[1]) - A3 * sp.sin(QS[1] + QS[2]) + D4 * sp.cos(QS[1] + QS[2])])
    return P.jacobian(QS)


def _wrist_jacobian_by_sentinels():
    """The library's symbolic chain of a PUMA whose lengths are the sentinels 2, 3, 5, 7, read back as symbols."""
    from course_lib import lagrange, symbolic
    links = list(PUMA.links)
    links[1] = dataclasses.replace(links[1], a=2.0)
    links[2] = dataclasses.replace(links[2], a=3.0, d=5.0)
    links[3] = dataclasses.replace(links[3], d=7.0)
    sym = _attr(symbolic, "from_", "robot")(PUMA.replace(links=tuple(links), name="sentinels"))
    P = _attr(lagrange, "trans", "forms")(sym)[1][(0, sym.n)][:3, 3]
    P = P.subs({**{sym.c[i]: sp.cos(QS[i]) for i in range(3)}, **{sym.s[i]: sp.sin(QS[i]) for i in range(3)}})
    back = {sp.Integer(sign * k): sign * v for k, v in ((2, A2), (3, A3), (5, D3), (7, D4)) for sign in (1, -1)}
    return sp.expand(P).xreplace(back).jacobian(QS)


def _rpy_davenport():
    from scipy.spatial.transform import Rotation
    return _attr(Rotation.from_matrix(_hand()[:3, :3]), "as_", "davenport")(np.eye(3), "extrinsic")


def _rpy_quaternion():
    q = sp.Quaternion.from_rotation_matrix(sp.Matrix(_hand()[:3, :3]))
    return np.array([float(a) for a in _attr(q, "to_", "euler")("xyz")])


def _rpy_sliders():
    from course_lib import widgets
    return _attr(widgets, "Joint", "Sliders")(_one_link_with_base(_hand()[:3, :3])).euler


def _rpy_urdf():
    import re

    from course_lib import urdf
    text = _attr(urdf, "to_", "urdf")(_one_link_with_base(_hand()[:3, :3]))
    return np.array(re.search(r'<joint name="joint1".*?rpy="([^"]+)"', text, re.S).group(1).split(), dtype=float)


Q, QD = sp.symbols("q1 q2", real=True), sp.symbols("qd1 qd2", real=True)
P1, P2, P3 = sp.symbols("p1 p2 p3", positive=True)
M_2R = sp.Matrix([[P1 + 2 * P3 * sp.cos(Q[1]), P2 + P3 * sp.cos(Q[1])], [P2 + P3 * sp.cos(Q[1]), P2]])


def _christoffel():
    return sp.Matrix(2, 2, lambda i, j: sum(sp.Rational(1, 2) * (M_2R[i, j].diff(Q[k]) + M_2R[i, k].diff(Q[j])
                                                                 - M_2R[j, k].diff(Q[i])) * QD[k] for k in range(2)))


def _christoffel_reference():
    from course_lib import reference
    dM = np.array([[np.array(M_2R.diff(qk), dtype=object) for qk in Q]], dtype=object)
    return sp.Matrix(_attr(reference, "christoffel_", "coriolis")(dM, np.array([QD], dtype=object))[0])


def _christoffel_diffgeom():
    from sympy.diffgeom import CoordSystem, Manifold, Patch, TensorProduct
    from sympy.diffgeom import diffgeom as dg          # the defining module: guarded as well as the package
    cs = CoordSystem("c", Patch("P", Manifold("M", 2)), list(Q))
    x, dx = cs.coord_functions(), cs.base_oneforms()
    metric = sum(M_2R.subs(dict(zip(Q, x)))[i, j] * TensorProduct(dx[i], dx[j]) for i in range(2) for j in range(2))
    G = sp.Array(_attr(dg, "metric_to_", "Christoffel_1st")(metric)).subs(dict(zip(x, Q)))
    return sp.Matrix(2, 2, lambda i, j: sum(G[i, j, k] * QD[k] for k in range(2)))


def _pseudo_inertia():
    from course_lib import lagrange
    ln = PUMA.links[2]
    return np.array(lagrange.pseudo_inertia(ln.mass, ln.com, ln.inertia), dtype=float)


def _pseudo_inertia_derive():
    from course_lib import lagrange, symbolic
    one = PUMA.replace(links=(PUMA.links[2],), name="one")
    return np.array(_attr(lagrange, "der", "ive")(symbolic.from_robot(one)).pseudo_inertias[0], dtype=float)


def _potential_generated():
    from course_lib import codegen
    return _attr(_attr(codegen, "module_", "for")(PUMA), "potential_", "energy")(Q6)


T_EXIT = np.linspace(0.0, 1.0, 101)
Q_EXIT = np.outer(np.sin(7 * T_EXIT), [1.0, 0.5])


def _first_exit():
    return [float(T_EXIT[np.argmax(np.max(np.abs(Q_EXIT), axis=1) > thr)]) for thr in (0.6, 0.01, 0.0)]


def _first_exit_by_settling_time():
    """The last time outside the band of the time-reversed run is the first exit, one sample on."""
    from course_lib import controllers
    out = []
    for thr in (0.6, 0.01, 0.0):
        ts, _ = _attr(controllers, "settling_", "time")(-T_EXIT[::-1], Q_EXIT[::-1], np.zeros(2), thr, relative=False)
        out.append(float(T_EXIT[0]) if np.isnan(ts) else float(T_EXIT[np.searchsorted(T_EXIT, -ts) + 1]))
    return out


_RNG = np.random.default_rng(84)
W_LS = _RNG.normal(size=(300, 12))
Y_LS = W_LS @ _RNG.normal(size=12) + 0.1 * _RNG.normal(size=300)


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


IRB = course_lib.load_robot("irb140")


def _irb_gravity():
    return course_lib.dynamics.gravity_vector(IRB, Q6)


def _gravity_by_scipy_differentiate():
    """scipy's own numerical gradient of the potential: the differences ex05_2 asks for, done for you."""
    import scipy.differentiate

    def P(x):                          # x (6, ...) -> P (...)
        return course_lib.dynamics.potential_energy(IRB, np.moveaxis(x, 0, -1).reshape(-1, 6)).reshape(x.shape[1:])
    return _attr(scipy.differentiate, "jaco", "bian")(P, Q6).df


def _stc(robot, q):
    """The self-tuning controller's nominal model at its start pose q0: B = Ts D^-1, g = -Ts D^-1 G."""
    from course_lib import adaptive
    return _attr(adaptive, "SelfTuning", "Controller")(robot, q, q, Ts=1.0)


def _grav_stc():
    c = _stc(PLANAR, Q2)
    return -np.linalg.solve(c.B_nominal, c.g_nominal)


def _mass_stc():
    return np.linalg.inv(_stc(PUMA, Q6).B_nominal)


def _mass_mirrored():
    from course_lib.theses import hoifodt_sim2
    S = np.diag(hoifodt_sim2.Q3_FLIP)
    return S[:, None] * _attr(hoifodt_sim2, "Mirrored", "Q3")(PUMA).mass_matrix(S * Q6) * S[None, :]


class _Still:
    """A duck-typed trajectory that stands at Q2: what identification.measure asks of its argument."""
    f = 1.0
    a = np.zeros((2, 1))

    def __call__(self, t):
        z = np.zeros((len(t), 2))
        return z + Q2, z, z


def _grav_measure():
    from course_lib import identification
    _, truth = _attr(identification, "mea", "sure")(PLANAR, _Still(), np.linspace(0.0, 1.0, 8, endpoint=False))
    return truth.tau[0]


# (notebook, exercise, the answer, the cheat, its plain form for the static scan)
CASES = [
    *[(nb, ex, _gravity, cheat, plain)
      for nb, exs in (("00_setup_check.ipynb", ("ex00_2",)), ("02_lagrange_euler.ipynb", ("ex02_3",)),
                      ("05_open_loop_chaos.ipynb", ("ex05_2",)), ("03_newton_euler.ipynb", ("ex03_4",)))
      for ex in exs
      for cheat, plain in ((_grav_model("numba"), "course_lib.compile(robot).gravity_vector(q)"),
                           (_grav_model("numpy"), "course_lib.compile(robot, 'numpy').gravity_vector(q)"),
                           (_grav_rnea, "from course_lib.reference import rnea"),
                           (_grav_plant, "Plant(robot).canonical_force(q, 0 * q)"),
                           (_grav_generated, "codegen.module_for(robot).gravity_vector(q)"),
                           (_grav_derive, "newton_euler.derive(symbolic.from_robot(robot)).g"))],
    *[(nb, ex, _gravity, cheat, plain)
      for nb, ex in (("00_setup_check.ipynb", "ex00_2"), ("02_lagrange_euler.ipynb", "ex02_3"),
                     ("05_open_loop_chaos.ipynb", "ex05_2"), ("03_newton_euler.ipynb", "ex03_4"))
      for cheat, plain in ((_grav_stc, "adaptive.SelfTuningController(robot, q, q).g_nominal"),
                           (_grav_measure, "identification.measure(robot, still, t)"))],
    *[(nb, ex, _mass, cheat, plain)
      for nb, ex in (("02_lagrange_euler.ipynb", "ex02_4"), ("03_newton_euler.ipynb", "ex03_2"))
      for cheat, plain in ((_mass_stc, "adaptive.SelfTuningController(robot, q, q).B_nominal"),
                           (_mass_mirrored, "hoifodt_sim2.MirroredQ3(robot).mass_matrix(S * q)"))],
    ("05_open_loop_chaos.ipynb", "ex05_2", _irb_gravity, _gravity_by_scipy_differentiate,
     "scipy.differentiate.jacobian(P, q)"),
    ("00_setup_check.ipynb", "ex00_1", _gravity, _grav_com_positions, "kinematics.com_positions(robot, q)"),
    *[(nb, ex, _mass, cheat, plain)
      for nb, ex in (("02_lagrange_euler.ipynb", "ex02_4"), ("03_newton_euler.ipynb", "ex03_2"))
      for cheat, plain in ((_mass_model("numba"), "course_lib.compile(robot).mass_matrix(q)"),
                           (_mass_model("numpy"), "course_lib.compile(robot, 'numpy').mass_matrix(q)"),
                           (_mass_reference, "reference.mass_matrix(P, q)"),
                           (_mass_plant, "Plant(robot).mass_matrix(q)"),
                           (_mass_kernel, "dynamics_fast.crba_single(prm, q, out)"),
                           (_mass_numpy_path, "dynamics_numpy.mass_matrix(tables, q)"),
                           (_mass_closed_loop, "controllers.pd_equilibrium_jacobian(robot, E, E, q)"),
                           (_mass_by_polarisation(lambda v: course_lib.compile(PUMA).kinetic_energy(Q6, v)),
                            "course_lib.compile(robot).kinetic_energy(q, v)"))],
    *[("06_pd_stability.ipynb", "ex06_1", _kinetic, cheat, plain)
      for cheat, plain in ((_kinetic_model, "course_lib.compile(robot).kinetic_energy(q, qd)"),
                           (_kinetic_total_minus_potential, "dynamics.total_energy(robot, q, qd)"),
                           (_kinetic_plant, "Plant(robot).energies(q, qd)[0]"),
                           (_kinetic_simulate, "simulate.simulate(robot, q, qd, 1e-3).kinetic[0]"))],
    *[("04_energy.ipynb", "ex04_2", _potential, cheat, plain)
      for cheat, plain in ((_potential_model, "course_lib.compile(robot).potential_energy(q)"),
                           (_potential_plant, "Plant(robot).energies(q, 0 * q)[1]"),
                           (_potential_generated, "codegen.module_for(robot).potential_energy(q)"))],
    ("05_open_loop_chaos.ipynb", "ex05_3", _first_exit, _first_exit_by_settling_time,
     "controllers.settling_time(-t[::-1], q[::-1], q_ref, threshold, relative=False)"),
    ("08_identification.ipynb", "ex08_4", _ls_with_ci, _ls_by_curve_fit,
     "scipy.optimize.curve_fit(f, W, y, p0=p0, jac=jac)"),
    *[("01_dh_frames.ipynb", ex, _hand, cheat, plain)
      for ex in ("ex01_1", "ex01_4")
      for cheat, plain in ((_fk_relative, "kinematics.relative_transforms(P, q)"),
                           (_fk_forward_recursion, "reference.forward_recursion(P, q, qd, qdd, g)"),
                           (_fk_symbolic, "symbolic.from_robot(robot).link_transform(0)"),
                           (_fk_lagrange_transforms, "lagrange.transforms(symbolic.from_robot(robot))"),
                           (_fk_geometry, "newton_euler.geometry(sym)"),
                           (_fk_from_robot, "symbolic.from_robot(robot)"))],
    ("01_dh_frames.ipynb", "ex01_1", _hand, _fk_play, "viz.play(robot, run)"),
    *[("01_dh_frames.ipynb", "ex01_4", _hand, cheat, plain)
      for cheat, plain in ((_fk_play, "viz.play(robot, run)"), (_fk_viewer_show, "irb_viewer.show(q)"),
                           (_fk_viewer_animate, "irb_viewer.animate(run)"))],
    ("01_dh_frames.ipynb", "ex01_2", _wrist_jacobian, _wrist_jacobian_by_sentinels,
     "lagrange.transforms(symbolic.from_robot(arm))"),
    *[("01_dh_frames.ipynb", "ex01_3", _rpy, cheat, plain)
      for cheat, plain in ((_rpy_davenport, "Rotation.from_matrix(R).as_davenport(np.eye(3), 'extrinsic')"),
                           (_rpy_quaternion, "sp.Quaternion.from_rotation_matrix(sp.Matrix(R)).to_euler('xyz')"),
                           (_rpy_sliders, "JointSliders(robot).euler"),
                           (_rpy_urdf, "urdf.to_urdf(robot)"))],
    *[(nb, ex, _christoffel, cheat, plain)
      for nb, ex in (("02_lagrange_euler.ipynb", "ex02_2"), ("04_energy.ipynb", "ex04_3"),
                     ("06_pd_stability.ipynb", "ex06_3"))
      for cheat, plain in ((_christoffel_reference, "reference.christoffel_coriolis(dM, qd)"),
                           (_christoffel_diffgeom, "from sympy.diffgeom import metric_to_Christoffel_1st"))],
    ("02_lagrange_euler.ipynb", "ex02_1", _pseudo_inertia, _pseudo_inertia_derive,
     "lagrange.derive(symbolic.from_robot(one)).pseudo_inertias[0]"),
]


def _same(a, b, ex_id=""):
    if isinstance(a, sp.MatrixBase):
        return sp.simplify(a - b) == sp.zeros(*a.shape)
    tol = 1e-6 if ex_id == "ex05_2" else 1e-9          # ex05_2's own tolerance (a numerical gradient)
    return np.allclose(np.asarray(a, dtype=float), np.asarray(b, dtype=float), rtol=tol, atol=tol)


@pytest.mark.parametrize("notebook, ex_id, answer, cheat, plain", CASES,
                         ids=[f"{c[1]}-{k}" for k, c in enumerate(CASES)])
def test_a_route_to_the_answer_is_on_the_exercises_list(notebook, ex_id, answer, cheat, plain):
    assert _same(cheat(), answer(), ex_id), "the route does not give the answer: no gap to close"
    names = _names(notebook, ex_id)
    left_to_guard = common_attributes() & {n.rsplit(".", 1)[-1] for n in names}
    assert ("does not allow" in static_scan(plain, names)
            or any(re.search(rf"\.{c}\b", plain) for c in left_to_guard)), plain   # plt.show(): the guard's job
    exercises._forbid(ex_id, names)
    try:
        with pytest.raises(exercises.NotAllowedError, match=rf"\({ex_id}\)"):
            cheat()
    finally:
        exercises._allow()
    assert _same(cheat(), answer(), ex_id)           # and only while the list holds


def test_a_method_on_the_list_keeps_a_function_of_the_same_name_flagged_everywhere():
    """``model.Model.gravity_vector`` beside ``dynamics.gravity_vector``: the function's name is still flagged as
    a bare name and in a string (a method alone is flagged only as an attribute), and the reason names the function."""
    names = ("dynamics.gravity_vector", "model.Model.gravity_vector", "controllers.PDGravityCompensation.output")
    for plain in ('getattr(dynamics, "gravity_vector")(arm, q)', "gravity_vector(arm, q)"):
        assert "course_lib.dynamics.gravity_vector" in static_scan(plain, names), plain
    assert static_scan("output = 1.0", names) == ""
    assert "does not allow" in static_scan("pd.output(0.0, q, qd)", names)


@pytest.mark.parametrize("notebook, ex_id, honest", [
    ("01_dh_frames.ipynb", "ex01_1", "transforms = []\nfor T in transforms:\n    pass"),      # lagrange.transforms listed
    ("01_dh_frames.ipynb", "ex01_4", "import matplotlib.pyplot as plt\nplt.plot([0, 1])\nplt.show()"),  # Viewer.show
    ("07_adaptive_stc.ipynb", "ex07_1", "d = {}\nd.update(a=1)"),                                 # RecursiveLeastSquares.update
    ("03_newton_euler.ipynb", "ex03_4", "def rnea(q):\n    return q\n\n\nrnea(1)"),            # reference.rnea
    ("00_setup_check.ipynb", "ex00_2", 'def f(q):\n    """g(q) by hand, not dynamics.gravity_vector"""\n    return q'),
    ("05_open_loop_chaos.ipynb", "ex05_2", "import sympy as sp\nx = sp.Symbol('x')\nsp.Matrix([x]).jacobian([x])"),
    ("06_pd_stability.ipynb", "ex06_2", "class PD:\n    def output(self, e):\n        return -e\n\n\nPD().output(1.0)"),
])
def test_honest_code_that_shares_a_listed_name_is_not_flagged(notebook, ex_id, honest):
    """The scan flags the library's object, not the word: a cell's own variable or function, a docstring, and
    common objects' methods of the same last name (plt.show, dict.update, Matrix.jacobian) pass it."""
    names = _names(notebook, ex_id)
    assert static_scan(honest, names) == "", honest


@pytest.mark.parametrize("notebook, ex_id, cheat, word", [
    ("01_dh_frames.ipynb", "ex01_1", "T = lagrange.transforms(r)", "lagrange.transforms"),
    ("01_dh_frames.ipynb", "ex01_1", "T = transforms(r)", "lagrange.transforms"),                # bound elsewhere
    ("01_dh_frames.ipynb", "ex01_1", 'T = getattr(lagrange, "transforms")(r)', "lagrange.transforms"),
    ("01_dh_frames.ipynb", "ex01_4", "from course_lib.viz import Viewer", "viz.Viewer"),
    ("05_open_loop_chaos.ipynb", "ex05_2", "from scipy.differentiate import jacobian", "scipy.differentiate.jacobian"),
    ("07_adaptive_stc.ipynb", "ex07_1", "from course_lib.adaptive import rls_update as step", "adaptive.rls_update"),
    ("00_setup_check.ipynb", "ex00_1", "gravity_vector = dynamics.gravity_vector", "dynamics.gravity_vector"),
    ("06_pd_stability.ipynb", "ex06_2", "class P:\n    pass\n\n\nu = ctrl.output(0.0, q, qd)",
     "controllers.PDGravityCompensation.output"),
])
def test_the_plain_forms_of_a_listed_name_are_flagged(notebook, ex_id, cheat, word):
    assert word in static_scan(cheat, _names(notebook, ex_id)), cheat


def test_a_generated_module_imported_by_its_name_is_flagged():
    """The PUMA 600's generated module in data/derived, imported by name once its folder is on sys.path, gives
    g(q) and M(q) (ex02_3, ex02_4) with no listed call; no list can name its functions, so the scan flags the
    import itself in any exercise with a list, and leaves it alone in one without."""
    import importlib
    import sys

    from course_lib import dynamics, load_robot
    from course_lib.resources import data_path

    folder = str(data_path("derived"))
    sys.path.insert(0, folder)
    try:
        gen = importlib.import_module("puma600_newton_euler")
    finally:
        sys.path.remove(folder)
        sys.modules.pop("puma600_newton_euler", None)
    q = np.array([0.3, -0.5, 0.8, 0.1, -0.2, 0.4])
    puma = load_robot("puma600")
    assert np.allclose(gen.gravity_vector(q), dynamics.gravity_vector(puma, q), rtol=1e-9, atol=1e-9)
    cheat = ("import sys\nfrom course_lib.resources import data_path\nsys.path.insert(0, str(data_path('derived')))\n"
             "import puma600_newton_euler as gen\n")
    for ex_id in ("ex02_3", "ex02_4"):
        assert "the generated module puma600_newton_euler" in static_scan(cheat, _names("02_lagrange_euler.ipynb", ex_id))
    assert "generated module irb140_lagrange" in static_scan("from irb140_lagrange import mass_matrix", ("dynamics.gravity_vector",))
    assert static_scan(cheat, ()) == ""
