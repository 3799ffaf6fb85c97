"""Orders of accuracy and geometric properties of the fixed-step integrators.

Measured on the planar_2r double pendulum (gravity in the plane) against a
tight DOP853 reference.
"""
import numpy as np
import pytest

from course_lib import dynamics as dyn
from course_lib import load_robot
from course_lib.integrators import ORDERS, son_step
from course_lib.simulate import simulate

Q0 = np.array([2.0, 0.5])        # a large swing: all dynamic terms matter
T = 1.0
STEPS = {"euler": [1e-2, 5e-3, 2.5e-3], "son": [1e-2, 5e-3, 2.5e-3], "semi_implicit": [1e-2, 5e-3, 2.5e-3],
         "midpoint": [1e-2, 5e-3, 2.5e-3], "rk4": [4e-2, 2e-2, 1e-2]}


@pytest.fixture(scope="module")
def pendulum():
    return load_robot("planar_2r")


@pytest.fixture(scope="module")
def reference(pendulum):
    res = simulate(pendulum, Q0, np.zeros(2), T, method="DOP853", rtol=1e-13, atol=1e-13)
    assert res.success
    return np.concatenate([res.q[-1], res.qd[-1]])


@pytest.mark.parametrize("method", sorted(ORDERS))
def test_order_of_accuracy(pendulum, reference, method):
    hs = np.array(STEPS[method])
    errors = []
    for h in hs:
        res = simulate(pendulum, Q0, np.zeros(2), T, method=method, dt=h)
        assert res.success, res.message
        errors.append(np.max(np.abs(np.concatenate([res.q[-1], res.qd[-1]]) - reference)))
    slope = np.polyfit(np.log(hs), np.log(errors), 1)[0]
    assert abs(slope - ORDERS[method]) < 0.2, f"{method}: measured order {slope:.3f}, expected {ORDERS[method]}"


def test_son_step_is_eq_5_2_5_3():
    """One step: qd + a T and q + qd T + a T^2 / 2 with the acceleration at the start (Son 1993)."""
    a = np.array([3.0, -1.0])
    q1, qd1, nfev = son_step(lambda t, q, qd: a, 0.0, np.array([0.1, 0.2]), np.array([1.0, -2.0]), 0.01)
    np.testing.assert_array_equal(qd1, [1.0 + 0.03, -2.0 - 0.01])
    np.testing.assert_allclose(q1, [0.1 + 0.01 + 0.5 * 3.0e-4, 0.2 - 0.02 - 0.5 * 1.0e-4], rtol=0, atol=1e-16)
    assert nfev == 1


def test_midpoint_energy_error_stays_bounded(pendulum):
    """Implicit midpoint on (q, p): the energy error oscillates without drift, RK4's grows (100 s, 2000 steps).

    A regular swing about the hanging pose (q1 = -pi/2 hangs down for planar_2r).
    """
    q0 = np.array([-np.pi / 2 + 0.8, 0.5])

    def quarters(method):
        res = simulate(pendulum, q0, np.zeros(2), 100.0, method=method, dt=0.05)
        assert res.success, res.message
        err = np.abs(res.energy - res.energy[0])
        return [np.max(part) for part in np.array_split(err[1:], 4)]

    mid = quarters("midpoint")
    assert max(mid) < 1.2 * min(mid), f"midpoint energy error by quarter: {mid}"
    rk4 = quarters("rk4")
    assert rk4[3] > 2.0 * rk4[0], f"RK4 energy error by quarter: {rk4}"
    assert mid[3] < rk4[3]


def test_midpoint_is_symplectic_on_the_flow_map(pendulum):
    """det of the one-step map's Jacobian in (q, p) is 1 (area preservation), checked by finite differences."""
    robot = pendulum
    q0, qd0, h = np.array([0.7, -0.3]), np.array([0.4, 1.1]), 0.05

    def step_qp(z):
        q, p = z[:2], z[2:]
        qd = np.linalg.solve(dyn.mass_matrix(robot, q), p)
        res = simulate(robot, q, qd, h, method="midpoint", dt=h)
        return np.concatenate([res.q[-1], dyn.mass_matrix(robot, res.q[-1]) @ res.qd[-1]])

    z0 = np.concatenate([q0, dyn.mass_matrix(robot, q0) @ qd0])
    eps = 1e-6
    J = np.column_stack([(step_qp(z0 + eps * e) - step_qp(z0 - eps * e)) / (2 * eps) for e in np.eye(4)])
    Omega = np.block([[np.zeros((2, 2)), np.eye(2)], [-np.eye(2), np.zeros((2, 2))]])
    np.testing.assert_allclose(J.T @ Omega @ J, Omega, atol=1e-7)


# ---- time-varying torques against known solutions ----
# One revolute link without gravity: M = I (constant), no Coriolis term, so qdd = tau(t) / I exactly
# and the motion has a closed form; the time at which each stage evaluates the torque matters.

def _rotor():
    from course_lib.robot import Link, Robot

    link = Link(a=0.0, alpha=0.0, d=0.0, theta=0.0, mass=2.0, com=(0.0, 0.0, 0.0),
                inertia=((0.25, 0.0, 0.0), (0.0, 0.25, 0.0), (0.0, 0.0, 0.5)))
    return Robot(name="rotor", source="a disc on a vertical axis (course test)", convention="standard",
                 gravity=(0.0, 0.0, -9.81), links=(link,))


OMEGA = 3.0     # rad/s of the torque tau(t) = I A cos(OMEGA t)
AMP = 2.0       # rad/s^2


def _exact(t, q0=0.1, qd0=-0.2):
    """q(t), qd(t) for qdd = AMP cos(OMEGA t)."""
    return (q0 + qd0 * t + AMP / OMEGA**2 * (1.0 - np.cos(OMEGA * t)),
            qd0 + AMP / OMEGA * np.sin(OMEGA * t))


@pytest.mark.parametrize("method", sorted(ORDERS))
def test_time_varying_torque_order_against_closed_form(method):
    """Every fixed-step method reaches its order with a torque that depends on time: a stage evaluated
    at the wrong time (RK4's third at t, the midpoint rule's torque at t_k) loses orders here."""
    rotor = _rotor()
    inertia = 0.5
    torque = lambda t, q, qd: np.array([inertia * AMP * np.cos(OMEGA * t)])  # noqa: E731
    hs = np.array([0.02, 0.01, 0.005]) if method != "rk4" else np.array([0.1, 0.05, 0.025])
    T_end = 2.0
    q_ex, qd_ex = _exact(T_end)
    errors = []
    for h in hs:
        res = simulate(rotor, [0.1], [-0.2], T_end, torque, method=method, dt=h)
        assert res.success, res.message
        errors.append(max(abs(res.q[-1, 0] - q_ex), abs(res.qd[-1, 0] - qd_ex)))
    slope = np.polyfit(np.log(hs), np.log(errors), 1)[0]
    assert abs(slope - ORDERS[method]) < 0.25, f"{method}: measured order {slope:.3f}, expected {ORDERS[method]}"


@pytest.mark.parametrize("method, sign", [("euler", -1.0), ("semi_implicit", +1.0), ("son", 0.0)])
def test_constant_acceleration_error_of_the_first_order_methods(method, sign):
    """Constant acceleration a from rest: explicit Euler lags by exactly h a t / 2 in q, semi-implicit
    Euler (velocity first) leads by h a t / 2, Son's eq 5.3 is exact; all three keep qd exact."""
    rotor = _rotor()
    a, h, T_end = 4.0, 0.01, 1.0
    res = simulate(rotor, [0.0], [0.0], T_end, [0.5 * a], method=method, dt=h)
    q_exact = 0.5 * a * T_end**2
    assert res.q[-1, 0] - q_exact == pytest.approx(sign * 0.5 * h * a * T_end, abs=1e-12)
    assert res.qd[-1, 0] == pytest.approx(a * T_end, abs=1e-12)


@pytest.mark.parametrize("name", ["planar_2r", "irb140"])
def test_canonical_force_against_mass_matrix_derivatives(name):
    """The midpoint rule's force dK/dq - g(q): one state and a batch agree bit for bit with each other and
    with 1/2 v' (dM/dq_k) v - g_k from the complex-step dM/dq of the reference; at rest it is -g."""
    from course_lib.plant import Plant
    robot = load_robot(name)
    plant = Plant(robot)
    rng = np.random.default_rng(41)
    Q, V = rng.uniform(-np.pi, np.pi, (2, 5, robot.n))
    batch = plant.canonical_force(Q, V)
    for q, v, row in zip(Q, V, batch):
        one = plant.canonical_force(q, v)
        assert np.array_equal(one, row)
        dM = dyn.mass_matrix_derivatives(robot, q, impl="reference")
        want = 0.5 * np.einsum("i,kij,j->k", v, dM, v) - dyn.gravity_vector(robot, q, impl="reference")
        assert np.max(np.abs(one - want)) < 1e-9 * np.max(np.abs(want))
    assert np.array_equal(plant.canonical_force(Q[0], np.zeros(robot.n)), -dyn.gravity_vector(robot, Q[0]))
