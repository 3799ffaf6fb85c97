"""Grouped inertial parameters (course_lib.grouping): the same torques from fewer non-zero parameters.

* Exactly (modulo c^2 + s^2 = 1) the same torques as the plain parameters for arms whose every parameter
  is a symbol: both DH conventions, symbolic twists and offsets, a prismatic joint in the middle.
* Numerically the same torques for every shipped robot and seeded random arms (prismatic joints, both
  conventions), to round-off, and against the numeric library.
* What the grouping promises: no mass and no first moment along its axis behind each revolute joint,
  one moment of inertia zero, the total mass kept; a link behind a prismatic joint untouched.
"""
import dataclasses

import numpy as np
import pytest
import sympy as sp

from course_lib import compile, dynamics, load_robot
from course_lib.grouping import axis_rod, grouped_parameters
from course_lib.kinematics import packed
from course_lib.newton_euler import _symmetric_origin, geometry, origin_parameters, recursion_origin
from course_lib.random_robot import random_robot
from course_lib.robot import robot_files
from course_lib.symbolic import Program, TrigReducer, from_robot, generic_robot


def _free(exprs):
    return set().union(*(sp.sympify(x).free_symbols for x in exprs))


@pytest.mark.parametrize("convention", ["standard", "modified"])
@pytest.mark.parametrize("joints, alphas, thetas, masses", [
    ("RRR", [-np.pi / 2, 0.0, np.pi / 2], [0.0, 0.0, 0.0], ((0, 1, 2), (), ())),
    ("RPR", [np.pi / 2, 0.0, -np.pi / 2], [0.0, -np.pi / 2, 0.0], ((0,), (1, 2), ())),   # nothing crosses joint 2
    ("RR", None, [None, None], ((0, 1), ())),                                           # symbolic twists, offsets
])
@pytest.mark.slow
def test_grouped_torques_equal_plain_exactly(convention, joints, alphas, thetas, masses):
    sr = generic_robot(len(joints), alphas=alphas, convention=convention, joints=joints, thetas=thetas)
    params = grouped_parameters(sr)
    plain = recursion_origin(sr, sr.qd, sr.qdd, sr.gravity)
    grouped = recursion_origin(sr, sr.qd, sr.qdd, sr.gravity, parameters=params)
    red = TrigReducer(sr.trig_pairs, _free(plain + grouped))
    assert all(red.is_zero(a - b) for a, b in zip(plain, grouped))
    # the grouping is not the identity: the masses went where the joints let them
    for (m, _, _), which in zip(params, masses):
        assert sp.expand(m - sum(sr.links[k].mass for k in which)) == 0


def _check_structure(sr, tol=0):
    """The promises of grouped_parameters; ``tol`` for arms whose twists are not multiples of pi/2 (their
    cosine and sine are rationals of floats, so c^2 + s^2 = 1 and the axis's unit length hold to 1e-16 only)."""
    small = lambda x: abs(float(sp.expand(x))) <= tol
    geo = geometry(sr)
    plain, grouped = origin_parameters(sr), grouped_parameters(sr)
    assert small(sum(p[0] for p in grouped) - sum(p[0] for p in plain))           # no mass lost
    for j in range(1, sr.n):
        m, h, I_o = grouped[j]
        if geo[j].prismatic:
            continue
        assert m == 0, j
        assert small((geo[j].b.T * h)[0, 0]), j                                    # nothing along the axis
        _, post = sr.joint_split(j)
        y = post[:3, :3].T * sp.Matrix([0, 1, 0])
        assert small((y.T * I_o * y)[0, 0]), j
    return plain, grouped


@pytest.mark.parametrize("name", ["puma600", "irb140", "stanford", "planar_2r", "planar_rp"])
def test_grouped_structure(name):
    sr = from_robot(load_robot(name), drive="omit")
    plain, grouped = _check_structure(sr)
    geo = geometry(sr)
    for j in range(1, sr.n):
        if geo[j].prismatic and (j + 1 == sr.n or geo[j + 1].prismatic):
            assert grouped[j][0] == plain[j][0] and grouped[j][1] == plain[j][1] and grouped[j][2] == plain[j][2]
    nonzero = lambda ps: sum(1 for m, h, I in ps for x in [m, *h, *I] if x != 0)
    # links 2..n (what link 1 gains cannot cost: only its axial moment enters the torques)
    assert nonzero(grouped[1:]) < nonzero(plain[1:]) or name == "planar_rp"     # planar_rp: joint 2 prismatic


def test_puma600_grouped_values():
    """PUMA 600 (standard DH, all axes along frame axes): the rods of links 2-6 end in link 1, whose mass is the
    arm's; link 4's centre of mass lies on its joint axis (y4), so link 4 keeps neither mass nor first moment;
    link 6 (symmetric about its axis) keeps only its axial moment Izz6."""
    robot = load_robot("puma600")
    sr = from_robot(robot)
    grouped = grouped_parameters(sr)
    assert grouped[0][0] == sum(sp.Rational(repr(ln.mass)) for ln in robot.links)
    assert not any(grouped[3][1])
    m6, h6, I6 = grouped[5]
    assert m6 == 0 and not any(h6) and I6 == sp.diag(0, 0, sp.Rational(repr(robot.links[5].inertia[2][2])))


def _numeric(robot, seed):
    sr = from_robot(robot, drive="omit")
    prog = Program()
    plain = recursion_origin(sr, sr.qd, sr.qdd, sr.gravity, let=prog.let)
    grouped = recursion_origin(sr, sr.qd, sr.qdd, sr.gravity, let=prog.let, parameters=grouped_parameters(sr))
    rng = np.random.default_rng(seed)
    for _ in range(3):
        q, qd, qdd = rng.uniform(-np.pi, np.pi, (3, robot.n))
        st = sr.state_values(q, qd, qdd)
        a, b = prog.evaluate(plain, st)[:, 0], prog.evaluate(grouped, st)[:, 0]
        assert np.max(np.abs(a - b)) <= 1e-12 * np.max(np.abs(a)), (robot.name, a, b)
    return sr


@pytest.mark.parametrize("name", [p.stem for p in robot_files()] + ["so101"])
def test_grouped_torques_numeric_shipped_robots(name):
    _numeric(load_robot(name), 3)


@pytest.mark.parametrize("seed, convention, prismatic", [(1, "standard", ()), (2, "modified", ()),
                                                         (3, "standard", (2,)), (4, "modified", (1, 3))])
def test_grouped_torques_numeric_random_arms(seed, convention, prismatic):
    robot = random_robot(seed, n=4, convention=convention, prismatic=prismatic)
    sr = _numeric(robot, seed)
    _check_structure(sr, tol=1e-12)
    prog = Program()
    u = recursion_origin(sr, sr.qd, sr.qdd, sr.gravity, let=prog.let, parameters=grouped_parameters(sr))
    q, qd, qdd = np.random.default_rng(seed).uniform(-1, 1, (3, robot.n))
    ref = dynamics.inverse_dynamics(robot, q, qd, qdd, impl="reference")
    got = prog.evaluate(u, sr.state_values(q, qd, qdd))[:, 0]
    assert np.max(np.abs(got - ref)) <= 1e-10 * np.max(np.abs(ref))


def test_axis_rod_is_a_rod():
    """Point masses on a line: the rod's first moment and inertia from their sums (an independent route)."""
    rng = np.random.default_rng(5)
    P, b = rng.normal(size=3), rng.normal(size=3)
    b /= np.linalg.norm(b)
    z, w = rng.normal(size=4), rng.uniform(0.1, 1.0, size=4)
    pts = P + z[:, None] * b
    h_ref = (w[:, None] * pts).sum(0)
    I_ref = sum(wi * (p @ p * np.eye(3) - np.outer(p, p)) for wi, p in zip(w, pts))
    h, I = axis_rod(float(w.sum()), float(w @ z), float(w @ z**2), sp.Matrix(P), sp.Matrix(b))
    np.testing.assert_allclose(np.array(h, dtype=float)[:, 0], h_ref, rtol=1e-12)
    np.testing.assert_allclose(np.array(I, dtype=float), I_ref, rtol=1e-12, atol=1e-14)


def test_bad_parameters():
    sr = from_robot(load_robot("planar_2r"))
    with pytest.raises(ValueError, match=r"one \(m, h, I_o\) per link of .*2 links.*got 1"):
        grouped_parameters(sr, parameters=origin_parameters(sr)[:1])
    with pytest.raises(ValueError, match=r"parameters must hold one .* per link .*2 links.*got 3"):
        recursion_origin(sr, sr.qd, sr.qdd, sr.gravity, parameters=origin_parameters(sr) + origin_parameters(sr)[:1])
    bad = origin_parameters(sr)
    bad[1] = (bad[1][0], sp.Matrix([1, 2]), bad[1][2])
    with pytest.raises(ValueError, match=r"'planar_2r', link 2: h must be 3x1, got shape \(2, 1\)"):
        recursion_origin(sr, sr.qd, sr.qdd, sr.gravity, parameters=bad)


def _awkward_arm(convention):
    """A 4-joint random arm (base transform) with the links grouping must get right: one without mass but
    with a rotor's inertia, one whose centre of mass lies on its joint axis, and a last link symmetric about
    an axis through its centre of mass (modified DH: about its joint axis, so the q_n shortcut of
    recursion_origin applies; standard DH: about an axis parallel to the joint axis at a_n = 0.3 m, so it
    must not); in modified DH the first joint is prismatic."""
    base = random_robot(60 + (convention == "modified"), n=4, convention=convention, base=True,
                        prismatic=(0,) if convention == "modified" else ())
    P = packed(base)
    links = list(base.links)
    rotor = (0.02, 0.004, -0.001), (0.004, 0.03, 0.002), (-0.001, 0.002, 0.025)
    links[1] = dataclasses.replace(links[1], mass=0.0, com=(0.0, 0.0, 0.0), inertia=rotor, massless_inertia="a rotor")
    links[2] = dataclasses.replace(links[2], com=tuple(float(x) for x in P.p_joint[2] + 0.17 * P.axis[2]))
    symmetric = {"com": (0.0, 0.0, 0.1), "inertia": ((0.05, 0.0, 0.0), (0.0, 0.05, 0.0), (0.0, 0.0, 0.03))}
    links[3] = dataclasses.replace(links[3], alpha=0.0, **symmetric, **({"a": 0.3} if convention == "standard" else {}))
    return base.replace(links=tuple(links), name=f"awkward {convention} arm")


@pytest.mark.parametrize("convention", ["standard", "modified"])
@pytest.mark.slow
def test_generated_module_of_an_awkward_arm_equals_the_reference(convention):
    """The generated module (grouped parameters, U matrices, the symmetric-last-link shortcut where it holds)
    of :func:`_awkward_arm` against the reference, every function, a batch and one state; the recursion
    with the plain parameters (whose standard-DH last link has its centre of mass and inertia on an axis
    parallel to the joint's, so only its frame origin off the joint axis keeps the shortcut out) as well."""
    robot = _awkward_arm(convention)
    sr = _numeric(robot, 61)                 # the recursion with plain and with grouped parameters agree
    assert _symmetric_origin(grouped_parameters(sr)[-1], geometry(sr)[-1]) == (convention == "modified")
    gen, ref = compile(robot, "generated"), compile(robot, "reference")
    rng = np.random.default_rng(61)
    q, qd, qdd, tau = rng.uniform(-np.pi, np.pi, (4, 7, 4))
    for name, args in [("inverse_dynamics", (q, qd, qdd)), ("mass_matrix", (q,)), ("gravity_vector", (q,)),
                       ("coriolis_vector", (q, qd)), ("coriolis_matrix", (q, qd)), ("forward_dynamics", (q, qd, tau)),
                       ("kinetic_energy", (q, qd)), ("potential_energy", (q,))]:
        for a in (args, [x[3] for x in args]):
            want = getattr(ref, name)(*a)
            got = getattr(gen, name)(*a)
            assert np.shape(got) == np.shape(want), name
            assert np.linalg.norm(got - want) <= 1e-12 * np.linalg.norm(want), name
