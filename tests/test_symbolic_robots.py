"""The symbolic layers beyond a revolute arm: prismatic joints, a base transform, drive terms.

* A prismatic q_i is a length: no pair (c_i, s_i), no cos/sin of it anywhere, and the Q matrix of
  Trans(z, q) equals differentiating the transforms (both DH conventions).
* Lagrange-Euler equals Newton-Euler symbolically (the difference reduces to zero modulo
  c^2 + s^2 = 1) on generic arms with prismatic joints: RP with every parameter symbolic (offsets
  too), PRR in both conventions, and the Stanford arm's RRPRRR pattern (M and g with every a_i, d_i
  symbolic; the full model with its zero link lengths); both Newton-Euler groupings
  agree.
* A planar RP arm equals its hand-derived closed form (derived in the test's docstring).
* Base: gravity is rotated into DH frame 0 exactly (R_base^T g, integer rotations stay integers);
  the tool transform changes nothing.
* Numbers: the symbolic routes and the generated modules of random arms with prismatic joints, a
  base and a tool equal the numeric reference (course_lib.dynamics, checked against Pinocchio in
  test_dynamics) to 1e-10 relative, potential energy in the base frame included.
* Drive terms: the symbolic layer refuses them by name unless told to omit them; a generated
  module is the rigid-body model and says so, and ``derive`` prints that the model adds them.
"""
import dataclasses

import numpy as np
import pytest
import sympy as sp

from course_lib import codegen, compile, dynamics, lagrange, newton_euler
from course_lib.__main__ import main
from course_lib.random_robot import random_robot
from course_lib.robot import IDENTITY4, load_robot, rpy_rotation
from course_lib.symbolic import Program, TrigReducer, from_robot, generic_robot, to_trig_functions

RTOL = 1e-10
H = np.pi / 2


def _rel(a, b):
    return np.max(np.abs(np.asarray(a) - b)) / max(np.max(np.abs(b)), 1e-300)


def _reducer(sr, *exprs):
    syms = set()
    for e in exprs:
        syms |= sp.sympify(e).free_symbols if not isinstance(e, (list, tuple)) else \
            set().union(*(sp.sympify(x).free_symbols for x in e))
    return TrigReducer(sr.trig_pairs, syms)


def _rigid(robot):
    """The robot without its drive terms."""
    return robot.replace(links=tuple(dataclasses.replace(ln, armature=0.0, viscous=0.0, coulomb=(0.0, 0.0))
                                     for ln in robot.links))


# --- a prismatic q is a length ------------------------------------------------------------------

def test_prismatic_joint_is_a_length_not_an_angle():
    sr = generic_robot(3, joints="RPR", alphas=[-H, H, 0.0], diagonal_inertia=True)
    c2, s2, q2 = sr.c[1], sr.s[1], sr.q[1]
    assert sr.prismatic == (False, True, False) and sr.name == "generic RPR"
    assert (c2, s2) not in sr.trig_pairs and (sr.c[0], sr.s[0]) in sr.trig_pairs
    A2 = sr.link_transform(1)
    assert A2[:3, :3].free_symbols == set() and q2 in A2[2, 3].free_symbols     # Trans(z, d2 + q2) ...
    le = lagrange.derive(sr)
    used = set().union(*(M.free_symbols for M in (le.M, le.Cqd, le.G)))
    assert c2 not in used and s2 not in used and q2 in used
    shown = to_trig_functions(le.M, sr)
    assert not any(q2 in f.free_symbols for f in shown.atoms(sp.sin, sp.cos))
    assert any(sr.q[0] in f.free_symbols for f in to_trig_functions(le.G, sr).atoms(sp.sin, sp.cos))
    assert set(sr.trig_values([0.1, 0.2, 0.3])) == {sr.c[0], sr.s[0], sr.c[2], sr.s[2]}
    with pytest.raises(ValueError, match='joints must be a string of 2 letters "R"'):
        generic_robot(2, joints="RX")


@pytest.mark.parametrize("convention", ["standard", "modified"])
def test_prismatic_q_matrix_equals_differentiation(convention):
    """dA_0^i/dq_j = A_0^{j-1} Q_j A_{j-1}^i with Q of Trans(z, q) for the prismatic joint, and U_ijk."""
    sr = generic_robot(3, joints="PRP", convention=convention, thetas=[None, 0.0, None])
    _, chain, Q = lagrange.transforms(sr)
    U, U2 = lagrange.u_matrices(sr, chain, Q)
    back = {}
    for ci, si, qi in zip(sr.c, sr.s, sr.q):
        back[sp.cos(qi)], back[sp.sin(qi)] = ci, si
    red = TrigReducer(sr.trig_pairs, set().union(*(M.free_symbols for M in chain.values())))

    def d(M, j):
        return to_trig_functions(M, sr).diff(sr.q[j]).xreplace(back)

    for i in range(3):
        for j in range(3):
            dA = d(chain[(0, i + 1)], j)
            if j <= i:
                assert all(red.is_zero(x) for x in dA - U[(i, j)])
            else:
                assert all(x == 0 for x in dA)
            for k in range(3):
                if j <= i and k <= i:
                    assert all(red.is_zero(x) for x in d(U[(i, j)], k) - U2[(i, j, k)])
    assert all(x == 0 for x in U2[(2, 0, 0)]) and all(x == 0 for x in U2[(2, 2, 2)])   # Q_P^2 = 0


# --- Lagrange-Euler = Newton-Euler, symbolically ------------------------------------------------

def _assert_equal_models(sr, coriolis=True):
    le = lagrange.derive(sr, coriolis=coriolis)
    n = sr.n
    if coriolis:
        ne = newton_euler.derive(sr)
        ne_M, ne_g, ne_C = ne.M, ne.g, ne.Cqd_direct
    else:
        zeros = [sp.Integer(0)] * n
        ne_M = sp.Matrix.hstack(*[sp.Matrix(newton_euler.recursion(
            sr, zeros, [sp.Integer(int(k == j)) for k in range(n)], [0, 0, 0])) for j in range(n)])
        ne_g = sp.Matrix(newton_euler.recursion(sr, zeros, zeros, sr.gravity))
    red = _reducer(sr, list(le.M), list(le.G), list(ne_M), list(ne_g), sr.q)
    assert all(red.is_zero(le.M[i, j] - ne_M[i, j]) for i in range(n) for j in range(i, n))
    assert all(red.is_zero(a - b) for a, b in zip(le.G, ne_g))
    if coriolis:
        red_c = _reducer(sr, list(le.Cqd), list(ne_C))
        assert all(red_c.is_zero(a - b) for a, b in zip(le.Cqd, ne_C))
    # a wrong model does not reduce to zero (the comparison can fail)
    p = sr.prismatic.index(True)
    assert not red.is_zero(le.M[0, 0] - ne_M[0, 0] + sr.q[p] * sr.links[-1].mass)


def test_equal_routes_rp_all_symbolic():
    """RP, every parameter a symbol: twists and the prismatic joint's constant offset theta too."""
    _assert_equal_models(generic_robot(2, joints="RP", thetas=[0.0, None]))


@pytest.mark.parametrize("convention", ["standard", "modified"])
def test_equal_routes_prr(convention):
    _assert_equal_models(generic_robot(3, joints="PRR", alphas=[-H, 0.0, H], convention=convention))


def test_equal_routes_pr_modified_all_symbolic():
    _assert_equal_models(generic_robot(2, joints="PR", convention="modified"))


STANFORD = dict(joints="RRPRRR", alphas=[-H, H, 0.0, -H, H, 0.0], thetas=[0.0, 0.0, -H, 0.0, 0.0, 0.0],
                diagonal_inertia=True, symbolic_gravity=False)


@pytest.mark.slow
def test_equal_routes_stanford_pattern_mass_matrix_and_gravity():
    """The Stanford arm's joints and twists (Corke's DH model), symbolic a_i, d_i, masses, centres, inertias."""
    _assert_equal_models(generic_robot(6, **STANFORD), coriolis=False)


@pytest.mark.slow
def test_equal_routes_stanford_geometry_full_model():
    """The full model, Coriolis and centrifugal vector too, with the Stanford arm's zero link lengths
    (stanford.toml: a_i = 0 but a_3; with all six a_i symbolic the comparison takes 35-45 s)."""
    sr = generic_robot(6, **STANFORD)
    links = tuple(ln if i == 2 else dataclasses.replace(ln, a=sp.Integer(0)) for i, ln in enumerate(sr.links))
    _assert_equal_models(dataclasses.replace(sr, links=links))


@pytest.mark.parametrize("convention", ["standard", "modified"])
def test_origin_grouping_equals_hoifodt_form_prismatic(convention):
    sr = generic_robot(3, joints="RPP", convention=convention, alphas=[H, -H, 0.0])
    a = newton_euler.recursion(sr, sr.qd, sr.qdd, sr.gravity)
    b = newton_euler.recursion_origin(sr, sr.qd, sr.qdd, sr.gravity)
    c = newton_euler.recursion(sr, sr.qd, sr.qdd, sr.gravity, gravity_as="base")
    red = _reducer(sr, a + b + c)
    assert all(red.is_zero(x - y) for x, y in zip(a, b)) and all(red.is_zero(x - y) for x, y in zip(a, c))


# --- a hand-derived closed form -----------------------------------------------------------------

def _planar_rp():
    """A planar RP arm in a vertical plane: standard DH
    link 1 revolute (a1 = d1 = 0, alpha1 = -pi/2, theta1 = -pi/2), link 2 prismatic (a2 = d2 = 0,
    alpha2 = theta2 = 0), gravity (0, -g, 0) in frame 0."""
    l1, l2, m1, m2, I1, I2, g = sp.symbols("l1 l2 m1 m2 I1 I2 g", positive=True)
    base = generic_robot(2, joints="RP", alphas=[-H, 0.0], thetas=[-H, 0.0], diagonal_inertia=True)
    links = []
    for k, (ln, l, m, I) in enumerate(((base.links[0], l1, m1, I1), (base.links[1], l2, m2, I2)), start=1):
        other = sp.symbols(f"Ixx{k} Izz{k}", positive=True)      # moments that do not enter a planar motion
        links.append(dataclasses.replace(ln, a=sp.Integer(0), d=sp.Integer(0), mass=m, com=sp.Matrix([0, 0, l]),
                                         inertia=sp.diag(other[0], I, other[1])))
    sr = dataclasses.replace(base, links=tuple(links), gravity=sp.Matrix([0, -g, 0]), name="planar RP")
    return sr, (l1, l2, m1, m2, I1, I2, g)


@pytest.mark.parametrize("route", ["lagrange", "newton-euler"])
def test_planar_rp_closed_form(route):
    """Closed form of the planar RP arm of ``_planar_rp``, derived by hand.

    Frame 1 is ``Rot(z, q1 - pi/2) Rot(x, -pi/2)``: its axes in frame 0 are x1 = (s1, -c1, 0),
    y1 = (0, 0, -1), z1 = u = (c1, s1, 0), so the slider axis z1 is the radial unit vector u, and the
    joint-1 axis z0 is -y1 (-y2: frame 2 is frame 1 moved by q2 along z1).  Centres of mass (0, 0, l_i)
    in their frames: c1 = l1 u, c2 = r u with r = q2 + l2.  With u' = (-s1, c1, 0):

        v1 = l1 qd1 u',   v2 = qd2 u + r qd1 u',   omega_1 = omega_2 = qd1 z0,

    so with I_i the moment about y_i through the centre of mass (Iyy_i),

        K = 1/2 (I1 + m1 l1^2 + I2 + m2 r^2) qd1^2 + 1/2 m2 qd2^2,
        M = [[I1 + I2 + m1 l1^2 + m2 r^2, 0], [0, m2]]     (the RP textbook form with l1 = l2 = 0),

    and the Christoffel symbols of M (only dM11/dq2 = 2 m2 r is non-zero) give

        C qd = [2 m2 r qd1 qd2, -m2 r qd1^2].

    The centres' heights (y in frame 0) are l1 s1 and r s1, so P = g s1 (m1 l1 + m2 r) and

        G = dP/dq = [g c1 (m1 l1 + m2 r), g m2 s1].
    """
    sr, (l1, l2, m1, m2, I1, I2, g) = _planar_rp()
    if route == "lagrange":
        model = lagrange.derive(sr)
        M, Cqd, G = model.M, model.Cqd, model.G
    else:
        model = newton_euler.derive(sr)
        M, Cqd, G = model.M, model.Cqd_direct, model.g
    c1, s1, q2 = sr.c[0], sr.s[0], sr.q[1]
    qd1, qd2 = sr.qd
    r = q2 + l2
    M_ref = sp.Matrix([[I1 + I2 + m1 * l1**2 + m2 * r**2, 0], [0, m2]])
    C_ref = sp.Matrix([2 * m2 * r * qd1 * qd2, -m2 * r * qd1**2])
    G_ref = sp.Matrix([g * c1 * (m1 * l1 + m2 * r), g * m2 * s1])
    red = _reducer(sr, list(M), list(Cqd), list(G), list(M_ref), list(C_ref), list(G_ref))
    for A, B in ((M, M_ref), (Cqd, C_ref), (G, G_ref)):
        assert all(red.is_zero(a - b) for a, b in zip(A, B))
    assert not red.is_zero(Cqd[0] - C_ref[0] / 2)                          # the Coriolis factor 2 matters


# --- base and tool ------------------------------------------------------------------------------

def test_base_rotates_gravity_exactly_and_tool_changes_nothing():
    robot = load_robot("planar_2r")
    base = {"xyz": [0.1, -0.2, 0.3], "rpy": [H, 0.0, np.pi]}
    sr = from_robot(robot.replace(base=base, tool={"xyz": [0.0, 0.0, 0.1], "rpy": [0.3, 0.2, 0.1]}))
    R = sp.Matrix(np.round(rpy_rotation([H, 0.0, np.pi])).astype(int))
    assert sr.base[:3, :3] == R and all(x.is_Integer for x in sr.base[:3, :3])    # 6e-17 -> exactly 0
    g = sp.Matrix([sp.Rational(repr(v)) for v in robot.gravity])
    assert sr.gravity == R.T * g
    plain = from_robot(robot.replace(gravity=tuple(float(x) for x in R.T * g)))
    assert plain.links == sr.links and plain.gravity == sr.gravity
    assert from_robot(robot.replace(tool={"xyz": [0.0, 0.0, 0.1], "rpy": [0.3, 0.2, 0.1]})).gravity == g


# --- numbers: symbolic routes and generated modules against the numeric reference ----------------

@pytest.mark.parametrize("convention, prismatic", [("standard", (1,)), ("modified", (0, 2))])
def test_symbolic_routes_equal_numeric_reference(convention, prismatic):
    robot = random_robot(11, n=3, convention=convention, prismatic=prismatic, base=True, tool=True)
    sr = from_robot(robot)
    q, qd, qdd = np.random.default_rng(12).uniform(-1.0, 1.0, (3, robot.n))
    ref = dynamics.inverse_dynamics(robot, q, qd, qdd, impl="reference")
    st = sr.state_values(q, qd, qdd)
    for gravity_as in ("link", "base"):
        prog = Program()
        u = newton_euler.recursion(sr, sr.qd, sr.qdd, sr.gravity, gravity_as, let=prog.let)
        assert _rel(prog.evaluate(u, st)[:, 0], ref) < RTOL, gravity_as
    prog = Program()
    le = lagrange.derive(sr, let=prog.let)
    assert _rel(prog.evaluate(le.tau, st)[:, 0], ref) < RTOL
    assert _rel(prog.evaluate(le.M, st), dynamics.mass_matrix(robot, q, impl="reference")) < RTOL


GENERATED = [("standard", (1,), "newton-euler"), ("standard", (1,), "lagrange"), ("modified", (0, 2), "newton-euler")]


@pytest.mark.parametrize("convention, prismatic, method", GENERATED)
def test_generated_module_with_prismatic_joints_and_base(convention, prismatic, method):
    robot = random_robot(21, n=3, convention=convention, prismatic=prismatic, base=True, tool=True)
    gen = codegen.generate(robot, method)
    mod = codegen.load_module(gen.source)
    doc = " ".join(mod.__doc__.split())
    assert "is prismatic" in doc or "are prismatic" in doc
    assert "base transform is built in" in doc and "NOT in this module" not in doc
    for i in prismatic:                                  # a length enters as itself, never in a sine
        assert f"q{i + 1} = q[{i}]" in gen.source
        assert f"sin(q[{i}])" not in gen.source and f"cos(q[{i}])" not in gen.source
    ref = compile(robot, "reference")
    q, qd, qdd = np.random.default_rng(22).uniform(-1.0, 1.0, (3, 10, robot.n))
    for fname, args in [("inverse_dynamics", (q, qd, qdd)), ("mass_matrix", (q,)), ("gravity_vector", (q,)),
                        ("coriolis_vector", (q, qd)), ("coriolis_matrix", (q, qd)), ("forward_dynamics", (q, qd, qdd)),
                        ("kinetic_energy", (q, qd)), ("potential_energy", (q,))]:
        assert _rel(getattr(mod, fname)(*args), getattr(ref, fname)(*args)) < RTOL, fname
        assert _rel(getattr(mod, fname)(*[a[0] for a in args]), getattr(ref, fname)(*[a[0] for a in args])) < RTOL
    model = compile(robot, "generated", module=mod)
    assert _rel(model.inverse_dynamics(q, qd, qdd), ref.inverse_dynamics(q, qd, qdd)) < RTOL


# --- drive terms --------------------------------------------------------------------------------

def test_symbolic_layer_refuses_drive_terms_by_name():
    robot = random_robot(31, n=2, prismatic=(1,), drive=True)
    with pytest.raises(NotImplementedError, match=r"armature or friction.*drive='omit'"):
        from_robot(robot)
    with pytest.raises(ValueError, match="drive must be one of"):
        from_robot(robot, drive="ignore")
    assert from_robot(robot, drive="omit").links == from_robot(_rigid(robot)).links


def test_generated_module_of_a_robot_with_drive_terms_is_rigid_body(tmp_path, capsys):
    robot = random_robot(32, n=2, prismatic=(1,), drive=True)
    mod = codegen.load_module(codegen.generate(robot, "newton-euler").source)
    assert "drive terms (armature, viscous and Coulomb friction) are NOT in this module" in " ".join(mod.__doc__.split())
    assert mod.ROBOT_DIGEST == robot.digest
    q, qd, qdd = np.random.default_rng(33).uniform(-1.0, 1.0, (3, 5, 2))
    rigid = _rigid(robot)
    assert _rel(mod.inverse_dynamics(q, qd, qdd), dynamics.inverse_dynamics(rigid, q, qd, qdd, impl="reference")) < RTOL
    assert _rel(mod.mass_matrix(q), dynamics.mass_matrix(rigid, q, impl="reference")) < RTOL
    # the command line derives it and says who adds the drive terms
    path = tmp_path / "rp.toml"
    path.write_text('name = "RP with friction"\nsource = "test"\nconvention = "standard"\ngravity = [0, -9.81, 0]\n'
                    '[[links]]\na = 0.3\nalpha = 1.5707963267948966\nd = 0.0\ntheta = 0.0\nmass = 2.0\n'
                    'com = [-0.1, 0, 0]\ninertia = [[0.01, 0, 0], [0, 0.02, 0], [0, 0, 0.02]]\nviscous = 0.5\n'
                    '[[links]]\ntype = "prismatic"\na = 0.0\nalpha = 0.0\nd = 0.1\ntheta = 0.0\nmass = 1.0\n'
                    'com = [0, 0, -0.05]\ninertia = [[0.01, 0, 0], [0, 0.01, 0], [0, 0, 0.001]]\n'
                    'armature = 0.2\ncoulomb = [1.0, -0.5]\n')
    out = tmp_path / "rp.py"
    assert main(["derive", str(path), "-o", str(out)]) == 0
    text = capsys.readouterr().out
    assert "drive terms" in text and "added by the model" in text
    cli = codegen.load_module(out.read_text())
    rp = _rigid(load_robot(path))
    assert _rel(cli.inverse_dynamics(q, qd, qdd), dynamics.inverse_dynamics(rp, q, qd, qdd, impl="reference")) < RTOL
    assert np.min(np.abs(dynamics.gravity_vector(rp, q, impl="reference"))) > 0.1       # gravity acts on both joints


# --- the shipped robots with prismatic joints ---------------------------------------------------

@pytest.mark.parametrize("method", codegen.METHODS)
def test_planar_rp_generated_module_equals_its_closed_form(method):
    """planar_rp.toml's notes: M = [[m1 l1^2 + I1 + I2 + m2 q2^2, 0], [0, m2]], tau1 = M11 qdd1 +
    2 m2 q2 qd1 qd2 + (m1 l1 + m2 q2) g cos q1, f2 = m2 qdd2 - m2 q2 qd1^2 + m2 g sin q1."""
    robot = load_robot("planar_rp")
    mod = codegen.load_module(codegen.generate(robot, method).source)
    m1, m2, l1, I1, I2, g = 2.0, 1.0, 0.25, 0.5**2 * 2.0 / 12, 0.01, 9.81
    q, qd, qdd = np.random.default_rng(41).uniform(0.1, 0.8, (3, 8, 2))
    q1, q2, qd1, qd2 = q[:, 0], q[:, 1], qd[:, 0], qd[:, 1]
    M11 = m1 * l1**2 + I1 + I2 + m2 * q2**2
    tau = np.stack([M11 * qdd[:, 0] + 2 * m2 * q2 * qd1 * qd2 + (m1 * l1 + m2 * q2) * g * np.cos(q1),
                    m2 * qdd[:, 1] - m2 * q2 * qd1**2 + m2 * g * np.sin(q1)], axis=1)
    assert _rel(mod.inverse_dynamics(q, qd, qdd), tau) < RTOL
    M = np.zeros((8, 2, 2))
    M[:, 0, 0], M[:, 1, 1] = M11, m2
    assert _rel(mod.mass_matrix(q), M) < RTOL
    assert _rel(mod.potential_energy(q), g * np.sin(q1) * (m1 * l1 + m2 * q2)) < RTOL


def test_stanford_arm_generated_model_with_armature():
    """The Stanford arm (RRPRRR, armature on every joint): compile(robot, "generated") derives its module,
    which is rigid-body; the model adds diag(armature) and equals the numeric model."""
    robot = load_robot("stanford")
    assert robot.prismatic == (False, False, True, False, False, False) and robot.has_drive
    model = compile(robot, "generated")
    ref = compile(robot, "reference")
    q, qd, qdd = np.random.default_rng(42).uniform(-1.0, 1.0, (3, 10, 6))
    q[:, 2] = np.random.default_rng(43).uniform(0.3048, 1.27, 10)             # q3 [m] within its limits
    armature = np.array([ln.armature for ln in robot.links])
    assert _rel(model.mass_matrix(q) - model.module.mass_matrix(q), np.broadcast_to(np.diag(armature), (10, 6, 6))) < RTOL
    for fname, args in [("inverse_dynamics", (q, qd, qdd)), ("mass_matrix", (q,)), ("forward_dynamics", (q, qd, qdd)),
                        ("gravity_vector", (q,)), ("kinetic_energy", (q, qd)), ("potential_energy", (q,))]:
        assert _rel(getattr(model, fname)(*args), getattr(ref, fname)(*args)) < RTOL, fname
