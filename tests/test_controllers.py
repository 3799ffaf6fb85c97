"""PD with gravity compensation and computed torque (Hoifodt 2011 section 6.5)."""
import math

import numpy as np
import pytest

from course_lib import dynamics as dyn
from course_lib import load_robot
from course_lib.controllers import (STIFFNESS_THRESHOLD, ComputedTorque, PDGravityCompensation,
                                    closed_loop_jacobian, gain_matrix, pd_equilibrium_jacobian,
                                    settling_time, skew_defect)
from course_lib.simulate import simulate
from course_lib.trajectories import Quintic

PI = math.pi
KP = [50, 50, 50, 50, 50, 60]          # Hoifodt eq 6.59
KD = [20, 20, 20, 20, 20, 22]          # Hoifodt eq 6.60
RUNS = {                               # eq 6.61-6.69: (q_init, q_ref)
    1: ([0, 0, 0, 0, 0, 0], [PI / 2, 0, -PI / 2, PI, PI / 2, -PI]),
    2: ([0, PI, -PI / 2, 0, 0, 0], [PI, 0, 0, PI, -PI / 2, 0]),
    3: ([0, PI / 2, -PI / 2, 0, 0, 0], [-PI, PI, -PI, -PI, -PI / 2, PI]),
}


@pytest.fixture(scope="module")
def irb140():
    return load_robot("irb140")


@pytest.fixture(scope="module")
def pd_runs(irb140):
    out = {}
    for k, (q0, q_ref) in RUNS.items():
        ctrl = PDGravityCompensation(irb140, KP, KD, q_ref)
        out[k] = (ctrl, simulate(irb140, q0, np.zeros(6), 5.0, torque=ctrl))
    return out


def test_gain_matrix_forms():
    np.testing.assert_array_equal(gain_matrix(2.0, 3), 2 * np.eye(3))
    np.testing.assert_array_equal(gain_matrix([1, 2, 3], 3), np.diag([1.0, 2, 3]))
    K = np.array([[2.0, 0.5], [0.5, 1.0]])
    np.testing.assert_array_equal(gain_matrix(K, 2), K)
    with pytest.raises(ValueError, match="Kp must be positive definite"):
        gain_matrix([1.0, -1.0], 2, "Kp")
    with pytest.raises(ValueError, match="Kd must be symmetric"):
        gain_matrix([[1.0, 0.2], [0.0, 1.0]], 2, "Kd")
    with pytest.raises(ValueError, match=r"shape \(4,\)"):
        gain_matrix([1, 2, 3, 4], 3)


@pytest.mark.parametrize("run", [1, 2, 3])
def test_hoifodt_pd_runs_converge(pd_runs, run):
    ctrl, res = pd_runs[run]
    q_ref = np.array(RUNS[run][1])
    assert res.success and res.method == "Radau" and ctrl.stiff
    assert np.max(np.abs(res.q[-1] - q_ref)) < 0.03                  # the criterion at 5 s
    ts, _ = settling_time(res.t, res.q, q_ref, 0.02)
    assert 1.0 < ts < 3.0                                            # Hoifodt: "about 3 seconds"


@pytest.mark.parametrize("run", [1, 3])
def test_lyapunov_function_decreases_at_rate_qd_kd_qd(pd_runs, irb140, run):
    ctrl, res = pd_runs[run]
    V = ctrl.lyapunov(res.q, res.qd, robot=irb140)
    dV = np.diff(V)
    assert np.all(dV <= 1e-7 * V[0])                                 # non-increasing (solver tolerance)
    rate = ctrl.lyapunov_rate(res.qd)
    integral = np.concatenate([[0.0], np.cumsum(0.5 * (rate[1:] + rate[:-1]) * np.diff(res.t))])
    np.testing.assert_allclose(V - V[0], integral, rtol=0, atol=2e-3 * V[0])


def test_lyapunov_rate_identity_at_random_states(irb140, rng):
    """dV/dt along the closed-loop field equals -qd' Kd qd exactly (needs Mdot - 2C skew)."""
    ctrl = PDGravityCompensation(irb140, KP, KD, RUNS[1][1])
    for _ in range(5):
        q, qd = rng.uniform(-PI, PI, 6), rng.uniform(-2, 2, 6)
        qdd = dyn.forward_dynamics(irb140, q, qd, ctrl.output(0.0, q, qd, None))
        M = dyn.mass_matrix(irb140, q)
        Mdot = np.einsum("kij,k->ij", dyn.mass_matrix_derivatives(irb140, q), qd)
        e = q - np.asarray(RUNS[1][1])
        Vdot = qd @ M @ qdd + 0.5 * qd @ Mdot @ qd + qd @ ctrl.Kp @ e
        assert Vdot == pytest.approx(ctrl.lyapunov_rate(qd), rel=1e-9)
        x = rng.standard_normal(6)
        val, scale = skew_defect(irb140, q, qd, x)
        assert abs(val) < 1e-12 * max(scale, 1.0)


def test_linearisation_is_stiff(irb140):
    q_ref = RUNS[1][1]
    ctrl = PDGravityCompensation(irb140, KP, KD, q_ref)
    A = pd_equilibrium_jacobian(irb140, KP, KD, q_ref)
    J = closed_loop_jacobian(irb140, ctrl, q_ref, np.zeros(6))
    np.testing.assert_allclose(J, A, rtol=1e-5, atol=1e-5 * np.max(np.abs(A)))
    lam = np.linalg.eigvals(A)
    assert np.all(lam.real < 0)
    assert np.min(lam.real) < -1e4 and np.max(np.abs(lam)) > STIFFNESS_THRESHOLD
    assert -1.6e4 < np.min(lam.real) < -1.4e4                        # K_d on the wrist inertias M66, M55
    assert ctrl.stiff and not PDGravityCompensation(irb140, KP, KD, q_ref, stiff=False).stiff


def test_pd_without_gravity_compensation_settles_at_predicted_offset():
    robot = load_robot("planar_2r").with_gravity((0.0, -9.81, 0.0))
    q_ref = np.array([0.3, -0.4])
    ctrl = PDGravityCompensation(robot, [40.0, 30.0], [15.0, 10.0], q_ref, gravity_compensation=False)
    q_star = ctrl.equilibrium(robot)
    assert np.max(np.abs(q_star - q_ref)) > 1e-2                     # a real steady-state error
    res = simulate(robot, q_ref, np.zeros(2), 15.0, torque=ctrl, method="Radau", rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(res.q[-1], q_star, atol=1e-6)
    # with compensation and an exact model there is no offset ...
    exact = PDGravityCompensation(robot, [40.0, 30.0], [15.0, 10.0], q_ref)
    np.testing.assert_allclose(exact.equilibrium(robot), q_ref, atol=1e-12)
    # ... and an unknown payload leaves an offset that the simulation reaches
    plant = robot.with_payload(0.5)
    q_pay = exact.equilibrium(plant)
    assert np.max(np.abs(q_pay - q_ref)) > 1e-3
    res = simulate(plant, q_ref, np.zeros(2), 15.0, torque=exact, method="Radau", rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(res.q[-1], q_pay, atol=1e-6)


def test_computed_torque_error_dynamics_are_linear(irb140):
    """With an exact model, e = q - q_r obeys e'' + kd e' + kp e = 0 on each joint."""
    kp, kd = 25.0, 10.0                       # critically damped: e(t) = e0 (1 + 5 t) exp(-5 t)
    ref = Quintic(np.zeros(6), [0.5, -0.3, 0.4, 1.0, -0.8, 0.6], 0.0, 2.0)
    ctrl = ComputedTorque(irb140, kp, kd, ref)
    assert not ctrl.stiff and ctrl.dt is None
    e0 = np.array([0.05, -0.02, 0.03, 0.0, 0.04, -0.01])
    t_eval = np.linspace(0, 2.5, 11)
    res = simulate(irb140, e0, np.zeros(6), 2.5, torque=ctrl, method="DOP853", rtol=1e-11, atol=1e-11,
                   t_eval=t_eval)
    e = res.q - ref.evaluate(res.t)[0]
    expected = e0 * ((1 + 5 * res.t) * np.exp(-5 * res.t))[:, None]
    np.testing.assert_allclose(e, expected, atol=1e-8)


def test_computed_torque_with_unknown_payload_leaves_error(irb140):
    q_ref = np.array([0.3, 0.5, -0.4, 0.2, 0.6, 0.0])
    ctrl = ComputedTorque(irb140, 25.0, 10.0, q_ref)
    plant = irb140.with_payload(5.0)
    res = simulate(plant, q_ref, np.zeros(6), 4.0, torque=ctrl, method="Radau")
    err = np.abs(res.q[-1] - q_ref)
    assert res.success and np.max(err) > 1e-3


def test_sampled_pd_holds_torque_and_needs_a_short_period(irb140):
    """Sampled PD: the held torque; Ts * |lambda_max| (~ 1.5e4 1/s) must stay below ~2."""
    q0, q_ref = RUNS[1]
    ctrl = PDGravityCompensation(irb140, KP, KD, q_ref, dt=5e-5)
    assert ctrl.dt == 5e-5 and not ctrl.stiff
    res = simulate(irb140, q0, np.zeros(6), 0.02, torque=ctrl, method="rk4")
    assert res.success and len(res.tau_samples) == 400
    np.testing.assert_allclose(res.tau_samples[0], ctrl.output(0.0, np.zeros(6), np.zeros(6), None))
    slow = PDGravityCompensation(irb140, KP, KD, q_ref, dt=1e-3)      # Ts |lambda| = 15: unstable
    res = simulate(irb140, q0, np.zeros(6), 0.05, torque=slow, method="rk4", dt=1e-4)
    assert not res.success and res.status == -1 and "runaway: joint" in res.message    # caught before inf
    with pytest.raises(ValueError, match="dt must be None"):
        PDGravityCompensation(irb140, KP, KD, q_ref, dt=-1.0)


def test_settling_time_criterion():
    t = np.linspace(0, 5, 501)
    q = np.column_stack([1 - np.exp(-2 * t), np.zeros_like(t)])
    ts, per = settling_time(t, q, [1.0, 0.0], 0.02)
    assert ts == pytest.approx(-np.log(0.02) / 2, abs=0.011)
    assert math.isnan(per[1])                                        # zero step: left out
    ts_abs, _ = settling_time(t, q, [1.0, 0.0], 0.1, relative=False)
    assert ts_abs == pytest.approx(-np.log(0.1) / 2, abs=0.011)


def test_pd_tracks_a_moving_reference_with_the_predicted_lag():
    """A disc on a vertical axis (no gravity torque, M = I constant) tracking Son's sinusoidal velocity
    profile: the error obeys ``I e'' + Kd e' + Kp e = -I qdd_r``, so after the transient its amplitude
    is ``I Vmax w / |Kp - I w^2 + i Kd w|``; a PD that ignored the reference velocity would be driven
    by ``Kd qd_r`` too (ten times more here)."""
    from course_lib.robot import Link, Robot
    from course_lib.trajectories import SinusoidalVelocity

    disc = Link(a=0.0, alpha=0.0, d=0.0, theta=0.0, mass=2.0, com=(0.0, 0.0, 0.0),
                inertia=((0.25, 0.0, 0.0), (0.0, 0.25, 0.0), (0.0, 0.0, 0.5)))
    rotor = Robot(name="rotor", source="course test", convention="standard", gravity=(0.0, 0.0, -9.81),
                  links=(disc,))
    inertia, kp, kd, vmax, w = 0.5, 50.0, 10.0, 1.0, 2.0
    ref = SinusoidalVelocity([0.0], vmax, w / (2 * np.pi))
    ctrl = PDGravityCompensation(rotor, kp, kd, ref, stiff=False)
    q_r, qd_r, _ = ref.evaluate(0.7)
    assert np.allclose(ctrl.output(0.7, q_r, qd_r), 0.0, atol=1e-12)          # on the reference: no PD torque
    res = simulate(rotor, [0.0], [0.0], 20.0, torque=ctrl, method="DOP853", rtol=1e-10, atol=1e-10,
                   t_eval=np.linspace(0.0, 20.0, 4001))
    assert res.success
    e = res.q[:, 0] - ref.evaluate(res.t)[0][:, 0]
    steady = np.max(np.abs(e[res.t > 10.0]))                                   # transient: e^-10 t
    predicted = inertia * vmax * w / abs(kp - inertia * w**2 + 1j * kd * w)
    assert steady == pytest.approx(predicted, rel=1e-3)
