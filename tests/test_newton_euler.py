"""Symbolic Newton-Euler (course_lib.newton_euler): Hoifodt's framework against closed forms and the numeric library.

* Spong's planar 2R example with Hoifodt's Appendix D corrections: M, C qd, g equal the textbook
  closed form exactly, and the intermediate a_c2 is (D.15) with qdd (not the printed qd).
* alpha_i = d(omega_i)/dt exactly (the "alpha_i != omegadot_i!" remark of eq 3.31 is not true for
  a frame's own angular velocity).
* The remainder C qd = tau - M qdd - g equals the direct recursion at qdd = 0 without gravity.
* Both gravity forms (Hoifodt's m_i g_i, the base acceleration) and both DH conventions agree with
  course_lib.dynamics to 1e-10 relative at seeded random states.
"""
import numpy as np
import pytest
import sympy as sp

from course_lib import dynamics, load_robot
from course_lib.newton_euler import derive, recursion
from course_lib.robot import Link, Robot
from course_lib.symbolic import Program, TrigReducer, from_robot, generic_robot

RTOL = 1e-10


def _rel(a, b):
    return np.max(np.abs(np.asarray(a) - b)) / max(np.max(np.abs(b)), 1e-300)


@pytest.fixture(scope="module")
def planar():
    """Spong's planar 2R (Hoifodt D.8-D.20): a_i = l_i, r_{i,ci} = (lc_i - l_i) i, gravity -g j."""
    l1, l2, lc1, lc2, m1, m2, I1, I2, g = sp.symbols("l1 l2 lc1 lc2 m1 m2 I1 I2 g", positive=True)
    base = generic_robot(2, alphas=[0.0, 0.0], diagonal_inertia=True)
    links = []
    for ln, l, lc, m, I in ((base.links[0], l1, lc1, m1, I1), (base.links[1], l2, lc2, m2, I2)):
        links.append(type(ln)(a=l, d=sp.Integer(0), cos_alpha=ln.cos_alpha, sin_alpha=ln.sin_alpha,
                              cos_theta=ln.cos_theta, sin_theta=ln.sin_theta, mass=m,
                              com=sp.Matrix([lc - l, 0, 0]), inertia=sp.diag(0, 0, I)))
    sr = type(base)(name="Spong planar 2R", convention="standard", links=tuple(links),
                    gravity=sp.Matrix([0, -g, 0]), q=base.q, qd=base.qd, qdd=base.qdd, c=base.c, s=base.s,
                    trig_pairs=tuple(zip(base.c, base.s)))
    return sr, (l1, l2, lc1, lc2, m1, m2, I1, I2, g)


def test_spong_planar_closed_form(planar):
    sr, (l1, l2, lc1, lc2, m1, m2, I1, I2, g) = planar
    model = derive(sr)
    c1, c2, s1, s2 = sr.c[0], sr.c[1], sr.s[0], sr.s[1]
    c12 = c1 * c2 - s1 * s2
    qd1, qd2 = sr.qd
    # Spong, Hutchinson and Vidyasagar (2006) eq 7.83-7.88 (the planar elbow manipulator)
    d11 = m1 * lc1**2 + m2 * (l1**2 + lc2**2 + 2 * l1 * lc2 * c2) + I1 + I2
    d12 = m2 * (lc2**2 + l1 * lc2 * c2) + I2
    d22 = m2 * lc2**2 + I2
    h = -m2 * l1 * lc2 * s2
    M_ref = sp.Matrix([[d11, d12], [d12, d22]])
    C_ref = sp.Matrix([2 * h * qd1 * qd2 + h * qd2**2, -h * qd1**2])
    g_ref = sp.Matrix([(m1 * lc1 + m2 * l1) * g * c1 + m2 * lc2 * g * c12, m2 * lc2 * g * c12])
    red = TrigReducer(sr.trig_pairs, set(sr.qd) | set(sr.qdd) | {l1, l2, lc1, lc2, m1, m2, I1, I2, g})
    for A, B in ((model.M, M_ref), (model.Cqd, C_ref), (model.Cqd_direct, C_ref), (model.g, g_ref)):
        assert all(red.is_zero(a - b) for a, b in zip(A, B))
    # the full torque is M qdd + C qd + g
    tau_ref = M_ref * sp.Matrix(sr.qdd) + C_ref + g_ref
    assert all(red.is_zero(a - b) for a, b in zip(model.tau, tau_ref))


def test_appendix_d_intermediates(planar):
    """(D.8) omega_2, (D.11) g_1, (D.15) a_c2 with qdd1 + qdd2 (the thesis prints qd in its last term)."""
    sr, (l1, l2, lc1, lc2, m1, m2, I1, I2, g) = planar
    rec = {}
    recursion(sr, sr.qd, sr.qdd, sr.gravity, record=rec)
    red = TrigReducer(sr.trig_pairs, set(sr.qd) | set(sr.qdd) | {l1, l2, lc1, lc2, g})
    qd1, qd2 = sr.qd
    qdd1, qdd2 = sr.qdd
    c2, s2, c1, s1 = sr.c[1], sr.s[1], sr.c[0], sr.s[0]
    assert list(rec["omega"][1]) == [0, 0, qd1 + qd2]                                  # (D.8)
    g1 = -g * sp.Matrix([s1, c1, 0])                                                  # (D.11)
    assert all(red.is_zero(a - b) for a, b in zip(rec["g"][0], g1))
    ac2 = sp.Matrix([-l1 * qd1**2 * c2 + l1 * qdd1 * s2 - lc2 * (qd1 + qd2)**2,
                     l1 * qd1**2 * s2 + l1 * qdd1 * c2 + lc2 * (qdd1 + qdd2), 0])      # (D.15) corrected
    assert all(red.is_zero(a - b) for a, b in zip(rec["a_c"][1], ac2))
    as_printed = ac2.copy()
    as_printed[1] = l1 * qd1**2 * s2 + l1 * qdd1 * c2 + lc2 * (qd1 + qd2)
    assert not red.is_zero(rec["a_c"][1][1] - as_printed[1])


def _time_derivative(expr, sr):
    """d/dt of an expression in c_i, s_i, qd_i: dc_i/dt = -s_i qd_i, ds_i/dt = c_i qd_i, dqd_i/dt = qdd_i."""
    out = 0
    for c, s, qd, qdd in zip(sr.c, sr.s, sr.qd, sr.qdd):
        out += sp.diff(expr, c) * (-s * qd) + sp.diff(expr, s) * (c * qd) + sp.diff(expr, qd) * qdd
    return out


def test_alpha_is_the_derivative_of_omega():
    """Hoifodt (3.31) remarks 'alpha_i != omegadot_i!'; for the frame's own omega they are equal."""
    sr = generic_robot(3)
    rec = {}
    recursion(sr, sr.qd, sr.qdd, [0, 0, 0], record=rec)
    red = TrigReducer(sr.trig_pairs, set(sr.qd) | set(sr.qdd))
    for w, alpha in zip(rec["omega"], rec["alpha"]):
        for k in range(3):
            assert red.is_zero(_time_derivative(w[k], sr) - alpha[k])


def test_remainder_equals_direct_coriolis():
    sr = generic_robot(2)
    model = derive(sr)
    red = TrigReducer(sr.trig_pairs, model.tau.free_symbols)
    assert all(red.is_zero(a - b) for a, b in zip(model.Cqd, model.Cqd_direct))
    assert all(red.is_zero(model.M[i, j] - model.M[j, i]) for i in range(2) for j in range(2))


def _modified_robot():
    """A 3R arm in modified DH with offsets, twists, products of inertia (numbers chosen freely)."""
    rows = [(0.0, 0.0, 0.3, 0.1), (0.2, -np.pi / 2, 0.05, -0.4), (0.45, 0.7, -0.1, 0.0)]
    links = []
    for k, (a, alpha, d, theta) in enumerate(rows):
        m = 2.0 + k
        I = np.array([[0.05, 0.004, -0.002], [0.004, 0.07, 0.001], [-0.002, 0.001, 0.03]]) * (1 + k)
        links.append(Link(a=a, alpha=alpha, d=d, theta=theta, mass=m, com=(0.1 * k, -0.05, 0.02 + 0.01 * k),
                          inertia=I.tolist()))
    return Robot(name="modified 3R", source="test arm", convention="modified", gravity=(0.3, -1.0, -9.81),
                 links=tuple(links))


@pytest.mark.parametrize("name", ["planar_2r", "puma600", "irb140", "modified"])
@pytest.mark.parametrize("gravity_as", ["link", "base"])
def test_equals_numeric_library(name, gravity_as):
    robot = _modified_robot() if name == "modified" else load_robot(name)
    sr = from_robot(robot)
    prog = Program()
    model = derive(sr, gravity_as=gravity_as, let=prog.let)
    rng = np.random.default_rng(11)
    for _ in range(2):
        q, qd, qdd = rng.uniform(-np.pi, np.pi, (3, robot.n))
        state = sr.state_values(q, qd, qdd)
        tau = prog.evaluate(model.tau, state)[:, 0]
        M = prog.evaluate(model.M, state)
        g = prog.evaluate(model.g, state)[:, 0]
        h = prog.evaluate(model.Cqd_direct, state)[:, 0]
        assert _rel(prog.evaluate(model.Cqd, state)[:, 0], h) < RTOL
        assert _rel(tau, dynamics.inverse_dynamics(robot, q, qd, qdd, impl="reference")) < RTOL
        assert _rel(M, dynamics.mass_matrix(robot, q, impl="reference")) < RTOL
        assert _rel(g, dynamics.gravity_vector(robot, q, impl="reference")) < RTOL
        assert _rel(h, dynamics.coriolis_vector(robot, q, qd, impl="reference")) < RTOL


def test_bad_gravity_form():
    sr = generic_robot(1)
    with pytest.raises(ValueError, match="gravity_as"):
        recursion(sr, sr.qd, sr.qdd, [0, 0, 0], gravity_as="fictitious")


@pytest.mark.parametrize("convention", ["standard", "modified"])
def test_origin_grouping_equals_hoifodt_form(convention):
    """recursion_origin (moments about the link origins, first moments) gives the same torques."""
    sr = generic_robot(2, convention=convention)
    a = recursion(sr, sr.qd, sr.qdd, sr.gravity)
    from course_lib.newton_euler import recursion_origin
    b = recursion_origin(sr, sr.qd, sr.qdd, sr.gravity)
    red = TrigReducer(sr.trig_pairs, set().union(*(sp.sympify(x).free_symbols for x in a + b)))
    assert all(red.is_zero(x - y) for x, y in zip(a, b))


def test_origin_grouping_numeric_modified_arm():
    from course_lib.newton_euler import recursion_origin
    robot = _modified_robot()
    sr = from_robot(robot)
    prog = Program()
    u = recursion_origin(sr, sr.qd, sr.qdd, sr.gravity, let=prog.let)
    q, qd, qdd = np.random.default_rng(4).uniform(-np.pi, np.pi, (3, 3))
    got = prog.evaluate(u, sr.state_values(q, qd, qdd))[:, 0]
    assert _rel(got, dynamics.inverse_dynamics(robot, q, qd, qdd, impl="reference")) < RTOL


@pytest.mark.parametrize("name", ["puma600", "irb140"])
def test_symmetric_last_link_shortcut(name):
    """Computing a symmetric last link in its frame at q_n = 0 changes no torque, and removes q_n."""
    from course_lib.newton_euler import _symmetric_about_axis, geometry, recursion_origin
    robot = load_robot(name)
    sr = from_robot(robot)
    assert _symmetric_about_axis(sr.links[-1], geometry(sr)[-1])
    assert not _symmetric_about_axis(from_robot(load_robot("planar_2r")).links[-1],
                                     geometry(from_robot(load_robot("planar_2r")))[-1])
    prog = Program()
    fast = recursion_origin(sr, sr.qd, sr.qdd, sr.gravity, let=prog.let)
    plain = recursion_origin(sr, sr.qd, sr.qdd, sr.gravity, let=prog.let, exploit_symmetry=False)
    assigned, _ = prog.outputs(fast)
    used = set().union(*(rhs.free_symbols for _, rhs in assigned)) | set().union(*(sp.sympify(u).free_symbols for u in fast))
    assert sr.c[-1] not in used and sr.s[-1] not in used
    q, qd, qdd = np.random.default_rng(9).uniform(-np.pi, np.pi, (3, robot.n))
    st = sr.state_values(q, qd, qdd)
    ref = dynamics.inverse_dynamics(robot, q, qd, qdd, impl="reference")
    assert _rel(prog.evaluate(fast, st)[:, 0], ref) < RTOL
    assert _rel(prog.evaluate(plain, st)[:, 0], ref) < RTOL


def test_u_matrix_is_the_double_cross_product():
    """recursion_origin's U = skew(alpha) + skew(omega)^2 (Khalil and Kleinfinger 1987): U r = alpha x r +
    omega x (omega x r) for every r, exactly, with or without a straight-line program."""
    from course_lib.newton_euler import _u_matrix
    from course_lib.symbolic import cross
    w, al, r = (sp.Matrix(sp.symbols(f"{p}1:4", real=True)) for p in ("w", "al", "r"))
    ref = cross(al, r) + cross(w, cross(w, r))
    assert (_u_matrix(w, al, None) * r - ref).applyfunc(sp.expand) == sp.zeros(3, 1)
    prog = Program()
    U = _u_matrix(w, al, prog.let)
    assert (prog.inline(U * r) - ref).applyfunc(sp.expand) == sp.zeros(3, 1)
