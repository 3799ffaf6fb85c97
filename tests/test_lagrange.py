"""Symbolic Lagrange-Euler (course_lib.lagrange, Son 1993 ch. 3) against definitions, Newton-Euler and the numeric library.

* pseudo-inertia (eq 3.10) = sum of m r r^T over a cloud of point masses;
* the Q-matrix shortcut (eq 3.23-3.26) equals differentiating the transforms;
* the model equals the Newton-Euler model symbolically (the difference reduces to zero modulo
  c^2 + s^2 = 1, course_lib.symbolic.TrigReducer) for 2 joints with every parameter symbolic and
  for 3 joints with symbolic lengths, masses, centres of mass, inertias and gravity;
* both routes equal course_lib.dynamics to 1e-10 relative at seeded random states, 6 joints too;
* Son's properties of c_ikm (section 3.3.1): c_ikm = c_imk, c_iii = 0, c_ikm = -c_mki for k <= min(i, m).
"""
import numpy as np
import pytest
import sympy as sp

from course_lib import dynamics, lagrange, load_robot, newton_euler
from course_lib.symbolic import Program, TrigReducer, from_robot, generic_robot, to_trig_functions

RTOL = 1e-10


def _rel(a, b):
    return np.max(np.abs(np.asarray(a) - b)) / max(np.max(np.abs(b)), 1e-300)


def test_pseudo_inertia_of_point_masses():
    rng = np.random.default_rng(3)
    pts, ms = rng.normal(size=(7, 3)), rng.uniform(0.5, 2.0, 7)
    m = ms.sum()
    c = (ms[:, None] * pts).sum(0) / m
    d = pts - c
    I_com = sum(mk * (dk @ dk * np.eye(3) - np.outer(dk, dk)) for mk, dk in zip(ms, d))
    J = np.array(lagrange.pseudo_inertia(m, c.tolist(), I_com.tolist()), dtype=float)
    rh = np.hstack([pts, np.ones((7, 1))])
    J_ref = sum(mk * np.outer(r, r) for mk, r in zip(ms, rh))
    assert np.allclose(J, J_ref, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("convention", ["standard", "modified"])
def test_q_matrix_equals_differentiation(convention):
    sr = generic_robot(3, convention=convention)
    _, chain, Q = lagrange.transforms(sr)
    U, U2 = lagrange.u_matrices(sr, chain, Q)
    pairs = tuple(zip(sr.c, sr.s))
    back = {}
    for ci, si, qi in zip(sr.c, sr.s, sr.q):
        back[sp.cos(qi)], back[sp.sin(qi)] = ci, si
    red = TrigReducer(sr.trig_pairs, set().union(*(M.free_symbols for M in chain.values())))

    def d(M, j):
        return to_trig_functions(M, sr).diff(sr.q[j]).xreplace(back)

    for i in range(3):
        A0i = chain[(0, i + 1)]
        for j in range(3):
            dA = d(A0i, j)
            if j <= i:
                assert all(red.is_zero(x) for x in dA - U[(i, j)])
            else:
                assert all(x == 0 for x in dA)
            for k in range(3):
                if j <= i and k <= i:
                    assert all(red.is_zero(x) for x in d(U[(i, j)], k) - U2[(i, j, k)])
    del pairs


def _assert_equal_models(sr):
    le = lagrange.derive(sr)
    ne = newton_euler.derive(sr)
    syms = set()
    for m in (le.M, le.G, le.Cqd, ne.M, ne.g, ne.Cqd_direct):
        syms |= m.free_symbols
    red = TrigReducer(sr.trig_pairs, syms)
    n = sr.n
    assert all(red.is_zero(le.M[i, j] - ne.M[i, j]) for i in range(n) for j in range(n))
    assert all(red.is_zero(a - b) for a, b in zip(le.G, ne.g))
    assert all(red.is_zero(a - b) for a, b in zip(le.Cqd, ne.Cqd_direct))
    # and the difference of a wrong model does not reduce to zero (the test can fail)
    assert not red.is_zero(le.M[0, 0] - ne.M[0, 0] + sr.c[-1] ** 2 * sr.links[-1].mass)


def test_equal_routes_2_joints_all_symbolic():
    _assert_equal_models(generic_robot(2))


def test_equal_routes_3_joints_symbolic_parameters():
    _assert_equal_models(generic_robot(3, alphas=[-np.pi / 2, 0.0, np.pi / 2]))


def test_equal_routes_2_joints_modified_dh():
    _assert_equal_models(generic_robot(2, convention="modified"))


@pytest.mark.slow
def test_equal_routes_3_joints_all_symbolic():
    _assert_equal_models(generic_robot(3))


@pytest.mark.parametrize("name", ["planar_2r", "puma600", "irb140"])
def test_equals_newton_euler_and_numeric_library(name):
    robot = load_robot(name)
    sr = from_robot(robot)
    prog = Program()
    le = lagrange.derive(sr, let=prog.let)
    ne = newton_euler.derive(sr, gravity_as="base", let=prog.let)
    rng = np.random.default_rng(2026)
    for _ in range(2):
        q, qd, qdd = rng.uniform(-np.pi, np.pi, (3, robot.n))
        st = sr.state_values(q, qd, qdd)
        ref = {"tau": dynamics.inverse_dynamics(robot, q, qd, qdd, impl="reference"),
               "M": dynamics.mass_matrix(robot, q, impl="reference"),
               "g": dynamics.gravity_vector(robot, q, impl="reference"),
               "h": dynamics.coriolis_vector(robot, q, qd, impl="reference")}
        for key, a, b in (("tau", le.tau, ne.tau), ("M", le.M, ne.M), ("g", le.G, ne.g),
                          ("h", le.Cqd, ne.Cqd_direct)):
            va = prog.evaluate(a, st).reshape(ref[key].shape)
            vb = prog.evaluate(b, st).reshape(ref[key].shape)
            assert _rel(va, vb) < RTOL, key
            assert _rel(va, ref[key]) < RTOL, key


def test_coriolis_coefficient_properties():
    robot = load_robot("puma600")
    sr = from_robot(robot)
    prog = Program()
    le = lagrange.derive(sr, let=prog.let)
    n = robot.n
    keys = sorted(le.coriolis_coefficients)
    q = np.random.default_rng(5).uniform(-np.pi, np.pi, n)
    vals = prog.evaluate([le.coriolis_coefficients[k] for k in keys], sr.state_values(q))[:, 0]
    c = np.zeros((n, n, n))
    for (i, k, m), v in zip(keys, vals):
        c[i, k, m] = c[i, m, k] = v
    scale = np.max(np.abs(c))
    assert np.all(np.abs(c[np.arange(n), np.arange(n), np.arange(n)]) < 1e-12 * scale)     # c_iii = 0
    for i in range(n):
        for k in range(n):
            for m in range(n):
                if k <= min(i, m):
                    assert abs(c[i, k, m] + c[m, k, i]) < 1e-12 * scale
    # C qd from these coefficients is the library's C(q, qd) qd
    qd = np.random.default_rng(6).uniform(-2, 2, n)
    assert _rel(np.einsum("ikm,k,m->i", c, qd, qd), dynamics.coriolis_vector(robot, q, qd, impl="reference")) < RTOL


def test_program_helpers_agree_with_full_expressions():
    """Program.inline rebuilds the full trees; symbolic.evaluate (lambdify) and Program.evaluate agree."""
    from course_lib.symbolic import evaluate
    robot = load_robot("planar_2r")
    sr = from_robot(robot)
    prog = Program()
    le = lagrange.derive(sr, let=prog.let)
    full = prog.inline(le.tau)
    assert not (full.free_symbols & {sym for sym, _ in prog.assignments})
    q, qd, qdd = np.array([0.2, -0.7]), np.array([1.1, 0.4]), np.array([-0.3, 0.9])
    a = evaluate(full, sr, q, qd, qdd)[:, 0]
    b = prog.evaluate(le.tau, sr.state_values(q, qd, qdd))[:, 0]
    assert _rel(a, b) < RTOL and _rel(a, dynamics.inverse_dynamics(robot, q, qd, qdd, impl="reference")) < RTOL
    with pytest.raises(ValueError, match="no value"):
        evaluate(full, sr, q)


def test_program_evaluate_in_floats_matches_exact_value():
    """Program.evaluate walks the recorded trees in floats: every node kind a derivation records (sums,
    products, integer and negative powers, exact rationals, pi, square roots, functions) against sympy's
    exact value at 30 digits; a symbol without a value is named."""
    x, y, z = sp.symbols("x y z", real=True)
    prog = Program()
    a = prog.let(sp.Rational(44, 125) * x**2 - y / 3 + sp.pi * x * y)
    b = prog.let(a**-2 + sp.sqrt(2) * a - sp.sin(x) * sp.cos(y) + 7)
    c = prog.let(-a * b + sp.Integer(3) ** y)
    values = {x: 0.3, y: -1.7}
    got = prog.evaluate([a, b, c, b * c - 1], values)[:, 0]
    exact = prog.inline(sp.Matrix([a, b, c, b * c - 1])).xreplace({x: sp.Rational(3, 10), y: sp.Rational(-17, 10)})
    want = np.array([float(e.evalf(30)) for e in exact])
    assert np.max(np.abs(got - want) / np.abs(want)) < 1e-14
    with pytest.raises(ValueError, match=r"no value for the symbols \[y\]"):
        prog.evaluate([c], {x: 0.3})
    with pytest.raises(ValueError, match=r"no value for the symbols \[z\]"):
        prog.evaluate([a + z], values)
