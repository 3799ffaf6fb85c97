"""Numeric dynamics: invariants that can fail, closed forms, and Pinocchio as an independent reference."""
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from course_lib import load_robot
from course_lib import dynamics as D

from conftest import H_FD, RTOL_ALGEBRA, rel_err
from pinocchio_ref import pin_mass_matrix, random_robot

IMPLS = ["reference", "numpy"] + (["numba"] if D.fast_available() else [])


def random_states(rng, n, N, speed=2.0):
    return rng.uniform(-np.pi, np.pi, (N, n)), rng.uniform(-speed, speed, (N, n)), rng.uniform(-3, 3, (N, n))


@pytest.fixture(params=["planar_2r", "puma600", "irb140", "random standard", "random modified",
                        "prismatic+base standard", "prismatic+base modified"])
def any_robot(request):
    if request.param.startswith("random"):
        return random_robot(7, convention=request.param.split()[1])
    if request.param.startswith("prismatic+base"):
        return random_robot(8, n=5, convention=request.param.split()[1], prismatic=[0, 2], base=True, tool=True)
    return load_robot(request.param)


# ---- invariants ----
@pytest.mark.parametrize("impl", IMPLS)
def test_mass_matrix_symmetric_positive_definite(any_robot, rng, impl):
    q, _, _ = random_states(rng, any_robot.n, 200)
    M = D.mass_matrix(any_robot, q, impl=impl)
    np.testing.assert_allclose(M, np.swapaxes(M, 1, 2), rtol=0, atol=1e-13 * np.max(np.abs(M)))
    assert np.min(np.linalg.eigvalsh(M)) > 0


@pytest.mark.parametrize("impl", IMPLS)
def test_equation_of_motion_assembles_inverse_dynamics(any_robot, rng, impl):
    q, qd, qdd = random_states(rng, any_robot.n, 20)
    tau = D.inverse_dynamics(any_robot, q, qd, qdd, impl=impl)
    M = D.mass_matrix(any_robot, q, impl=impl)
    C = D.coriolis_matrix(any_robot, q, qd)
    g = D.gravity_vector(any_robot, q, impl=impl)
    assembled = np.einsum("Sij,Sj->Si", M, qdd) + np.einsum("Sij,Sj->Si", C, qd) + g
    assert rel_err(assembled, tau) < RTOL_ALGEBRA
    assert rel_err(np.einsum("Sij,Sj->Si", C, qd), D.coriolis_vector(any_robot, q, qd, impl=impl)) < RTOL_ALGEBRA


def test_mdot_minus_2c_is_skew(any_robot, rng):
    q, qd, _ = random_states(rng, any_robot.n, 10)
    for k in range(10):
        Mdot = (D.mass_matrix(any_robot, q[k] + H_FD * qd[k]) - D.mass_matrix(any_robot, q[k] - H_FD * qd[k])) / (2 * H_FD)
        S = Mdot - 2 * D.coriolis_matrix(any_robot, q[k], qd[k])
        scale = np.max(np.abs(Mdot)) + 1e-12
        np.testing.assert_allclose(S + S.T, 0.0, atol=1e-6 * scale)
        x = rng.normal(size=any_robot.n)
        assert abs(x @ S @ x) < 1e-6 * scale * (x @ x)
        # exact Mdot from the complex-step derivatives: skew to round-off
        Mdot_exact = np.einsum("kij,k->ij", D.mass_matrix_derivatives(any_robot, q[k]), qd[k])
        np.testing.assert_allclose(Mdot_exact, Mdot, atol=1e-6 * scale)
        S = Mdot_exact - 2 * D.coriolis_matrix(any_robot, q[k], qd[k])
        np.testing.assert_allclose(S + S.T, 0.0, atol=1e-12 * scale)


def test_gravity_is_gradient_of_potential(any_robot, rng):
    q, _, _ = random_states(rng, any_robot.n, 10)
    for qk in q:
        grad = np.array([(D.potential_energy(any_robot, qk + H_FD * e) - D.potential_energy(any_robot, qk - H_FD * e))
                         / (2 * H_FD) for e in np.eye(any_robot.n)])
        g = D.gravity_vector(any_robot, qk)
        np.testing.assert_allclose(g, grad, atol=1e-6 * (np.max(np.abs(g)) + 1))


@pytest.mark.parametrize("impl", IMPLS)
def test_forward_dynamics_inverts_inverse_dynamics(any_robot, rng, impl):
    q, qd, qdd = random_states(rng, any_robot.n, 50)
    tau = D.inverse_dynamics(any_robot, q, qd, qdd, impl=impl)
    assert rel_err(D.forward_dynamics(any_robot, q, qd, tau, impl=impl), qdd) < 1e-8
    # and the other way round, with a random torque
    tau = rng.normal(size=(50, any_robot.n))
    qdd2 = D.forward_dynamics(any_robot, q, qd, tau, impl=impl)
    assert rel_err(D.inverse_dynamics(any_robot, q, qd, qdd2, impl=impl), tau) < 1e-9


@pytest.mark.parametrize("impl", IMPLS)
def test_kinetic_energy_two_routes(any_robot, rng, impl):
    q, qd, _ = random_states(rng, any_robot.n, 30)
    K_links = D.kinetic_energy(any_robot, q, qd, impl="reference")          # sum over link velocities
    M = D.mass_matrix(any_robot, q, impl=impl)
    assert rel_err(0.5 * np.einsum("Si,Sij,Sj->S", qd, M, qd), K_links) < RTOL_ALGEBRA
    assert rel_err(D.kinetic_energy(any_robot, q, qd, impl=impl), K_links) < RTOL_ALGEBRA


def test_power_balance_along_a_run(any_robot):
    """E(t) - E(0) = int_0^t qd . tau dt along a driven run (dE/dt = qd . tau)."""
    r = any_robot
    n = r.n
    w = np.arange(1, n + 1, dtype=float)

    def torque(t, q):
        return 0.5 * np.sin(w * t) * (1 + 0.1 * np.cos(q)) + D.gravity_vector(r, q) * 0.3

    def rhs(t, x):
        q, qd = x[:n], x[n:2 * n]
        tau = torque(t, q)
        return np.concatenate([qd, D.forward_dynamics(r, q, qd, tau), [qd @ tau]])

    x0 = np.concatenate([np.linspace(-0.3, 0.4, n), np.linspace(0.5, -0.5, n), [0.0]])
    sol = solve_ivp(rhs, (0, 0.5), x0, method="DOP853", rtol=1e-11, atol=1e-11, dense_output=False)
    assert sol.success
    q, qd, work = sol.y[:n].T, sol.y[n:2 * n].T, sol.y[-1]
    E = D.total_energy(r, q, qd)
    scale = np.max(np.abs(E)) + np.max(np.abs(work)) + 1e-9
    np.testing.assert_allclose(E - E[0], work, atol=1e-8 * scale)


def test_batch_equals_loop_and_broadcasts(any_robot, rng):
    q, qd, qdd = random_states(rng, any_robot.n, 5)
    tau = D.inverse_dynamics(any_robot, q, qd, qdd)
    for k in range(5):
        np.testing.assert_allclose(D.inverse_dynamics(any_robot, q[k], qd[k], qdd[k]), tau[k], rtol=1e-13, atol=1e-13)
    one = D.inverse_dynamics(any_robot, q[0], qd, qdd)                   # single q against batches
    np.testing.assert_allclose(one[3], D.inverse_dynamics(any_robot, q[0], qd[3], qdd[3]), rtol=1e-13, atol=1e-13)
    assert D.mass_matrix(any_robot, q).shape == (5, any_robot.n, any_robot.n)
    assert D.kinetic_energy(any_robot, q, qd).shape == (5,) and np.ndim(D.potential_energy(any_robot, q[0])) == 0


def test_gravity_override_and_errors():
    r = load_robot("irb140")
    q = np.array([0, np.pi / 2, -np.pi / 2, 0, 0, 0])
    np.testing.assert_allclose(D.gravity_vector(r, q, gravity=(0, 0, 0)), 0.0, atol=1e-15)
    np.testing.assert_allclose(D.gravity_vector(r, q, gravity=(0, 0, -2 * 9.81)), 2 * D.gravity_vector(r, q))
    with pytest.raises(ValueError, match="qd must have shape"):
        D.inverse_dynamics(r, q, np.zeros(5), np.zeros(6))
    with pytest.raises(ValueError, match="gravity must be a finite 3-vector"):
        D.gravity_vector(r, q, gravity=(0, np.nan, 1))
    with pytest.raises(ValueError, match="impl must be"):
        D.mass_matrix(r, q, impl="fortran")
    with pytest.raises(ValueError, match="3 states but another argument has 4"):
        D.inverse_dynamics(r, np.zeros((3, 6)), np.zeros((4, 6)), np.zeros(6))


# ---- textbook closed forms ----
def test_planar_2r_closed_forms(rng):
    """Spong, Hutchinson and Vidyasagar (2006) eq 7.81-7.87 with l = 1, lc = 0.5, m = 1, I = 1/12, g = 9.81."""
    r = load_robot("planar_2r")
    m1 = m2 = 1.0
    l1, lc1, lc2, I1, I2, g = 1.0, 0.5, 0.5, 1 / 12, 1 / 12, 9.81
    for q, qd, _ in zip(*random_states(rng, 2, 20)):
        c2, s2 = np.cos(q[1]), np.sin(q[1])
        d11 = m1 * lc1**2 + m2 * (l1**2 + lc2**2 + 2 * l1 * lc2 * c2) + I1 + I2
        d12 = m2 * (lc2**2 + l1 * lc2 * c2) + I2
        d22 = m2 * lc2**2 + I2
        np.testing.assert_allclose(D.mass_matrix(r, q), [[d11, d12], [d12, d22]], rtol=1e-13)
        h = -m2 * l1 * lc2 * s2
        C = np.array([[h * qd[1], h * qd[1] + h * qd[0]], [-h * qd[0], 0.0]])
        np.testing.assert_allclose(D.coriolis_matrix(r, q, qd), C, atol=1e-13)
        phi2 = m2 * lc2 * g * np.cos(q[0] + q[1])
        phi1 = (m1 * lc1 + m2 * l1) * g * np.cos(q[0]) + phi2
        np.testing.assert_allclose(D.gravity_vector(r, q), [phi1, phi2], rtol=1e-13, atol=1e-13)


# ---- Pinocchio, an independent implementation ----
@pytest.mark.parametrize("impl", IMPLS)
def test_agrees_with_pinocchio(any_robot, rng, impl):
    pin = pytest.importorskip("pinocchio")
    from pinocchio_ref import pinocchio_model
    model = pinocchio_model(any_robot)
    data = model.createData()
    q, qd, qdd = random_states(rng, any_robot.n, 20)
    tau = D.inverse_dynamics(any_robot, q, qd, qdd, impl=impl)
    M = D.mass_matrix(any_robot, q, impl=impl)
    qdd_f = D.forward_dynamics(any_robot, q, qd, tau, impl=impl)
    for k in range(20):
        assert rel_err(tau[k], pin.rnea(model, data, q[k], qd[k], qdd[k])) < RTOL_ALGEBRA
        assert rel_err(M[k], pin_mass_matrix(model, data, q[k])) < RTOL_ALGEBRA
        assert rel_err(qdd_f[k], pin.aba(model, data, q[k], qd[k], tau[k])) < 1e-9
        assert rel_err(D.gravity_vector(any_robot, q[k], impl=impl),
                       pin.computeGeneralizedGravity(model, data, q[k])) < RTOL_ALGEBRA
        assert D.kinetic_energy(any_robot, q[k], qd[k], impl=impl) == pytest.approx(
            pin.computeKineticEnergy(model, data, q[k], qd[k]), rel=RTOL_ALGEBRA)


def test_tool_kinematics_agree_with_pinocchio(any_robot, rng):
    """Forward kinematics of the tool frame and its Jacobian (base-frame components) against Pinocchio's
    operational frame "tool" (world = the robot's base frame)."""
    pin = pytest.importorskip("pinocchio")
    from course_lib.kinematics import forward_kinematics, geometric_jacobian
    from pinocchio_ref import pinocchio_model
    model = pinocchio_model(any_robot)
    data = model.createData()
    fid = model.getFrameId("tool")
    q, _, _ = random_states(rng, any_robot.n, 20)
    T, J = forward_kinematics(any_robot, q), geometric_jacobian(any_robot, q)
    for k in range(20):
        pin.framesForwardKinematics(model, data, q[k])
        assert rel_err(T[k], data.oMf[fid].homogeneous) < RTOL_ALGEBRA
        assert rel_err(J[k], pin.computeFrameJacobian(model, data, q[k], fid, pin.LOCAL_WORLD_ALIGNED)) \
            < RTOL_ALGEBRA


@pytest.mark.parametrize("impl", IMPLS)
def test_potential_energy_agrees_with_pinocchio(any_robot, rng, impl):
    pin = pytest.importorskip("pinocchio")
    from pinocchio_ref import pinocchio_model
    model = pinocchio_model(any_robot)
    data = model.createData()
    q, _, _ = random_states(rng, any_robot.n, 10)
    P = D.potential_energy(any_robot, q, impl=impl)
    for k in range(10):
        assert P[k] == pytest.approx(pin.computePotentialEnergy(model, data, q[k]), rel=RTOL_ALGEBRA, abs=1e-12)


@pytest.mark.parametrize("impl", IMPLS + ["generated"])
def test_gravity_argument_of_every_energy_function(impl):
    """P is linear in gravity and computed from the centres of mass: P(q, g) = -sum m_i g . c_i(q);
    total_energy passes its gravity on (zero gravity: the kinetic energy alone)."""
    from course_lib.kinematics import com_positions

    robot = load_robot("irb140")
    rng = np.random.default_rng(4)
    q, qd = rng.uniform(-np.pi, np.pi, (2, 5, 6))
    masses = np.array([ln.mass for ln in robot.links])
    g_robot = np.array(robot.gravity)
    P_own = -np.einsum("i,Sij,j->S", masses, com_positions(robot, q), g_robot)
    assert rel_err(D.potential_energy(robot, q, impl=impl), P_own) < RTOL_ALGEBRA
    assert rel_err(D.potential_energy(robot, q, g_robot, impl=impl), P_own) < RTOL_ALGEBRA
    assert np.all(D.potential_energy(robot, q, np.zeros(3), impl=impl) == 0.0)
    K = D.kinetic_energy(robot, q, qd, impl=impl)
    assert rel_err(D.total_energy(robot, q, qd, impl=impl), K + P_own) < RTOL_ALGEBRA
    assert rel_err(D.total_energy(robot, q, qd, np.zeros(3), impl=impl), K) < RTOL_ALGEBRA
    if impl != "generated":     # gravity is a number inside a generated module
        g = np.array([0.5, -1.0, 2.0])
        P_g = -np.einsum("i,Sij,j->S", masses, com_positions(robot, q), g)
        assert rel_err(D.potential_energy(robot, q, g, impl=impl), P_g) < RTOL_ALGEBRA
        assert rel_err(D.total_energy(robot, q, qd, g, impl=impl), K + P_g) < RTOL_ALGEBRA


# ---- drive terms: armature, viscous and Coulomb friction (issue 16) ----
DRIVE_CONVENTIONS = ["standard", "modified"]


def drive_robot(convention):
    return random_robot(9, n=4, convention=convention, prismatic=[1], base=True, drive=True)


def rigid_twin(robot):
    """The same robot without its drive terms."""
    import dataclasses
    return robot.replace(links=tuple(dataclasses.replace(ln, armature=0.0, viscous=0.0, coulomb=(0.0, 0.0))
                                     for ln in robot.links))


def friction_by_hand(robot, qd):
    """viscous qd + Coulomb: c+ tanh(qd/v) moving forwards, |c-| tanh(qd/v) (<= 0) backwards."""
    b = np.array([ln.viscous for ln in robot.links])
    cp = np.array([ln.coulomb[0] for ln in robot.links])
    cn = np.array([ln.coulomb[1] for ln in robot.links])
    s = np.tanh(qd / robot.coulomb_velocity)
    return b * qd + np.where(qd > 0, cp, -cn) * s


@pytest.mark.parametrize("impl", IMPLS)
@pytest.mark.parametrize("convention", DRIVE_CONVENTIONS)
def test_drive_terms_assemble_on_the_rigid_body(impl, convention, rng):
    """M + diag(armature), tau + armature qdd + f(qd), K + 1/2 armature qd^2; g, C qd and C are the rigid body's."""
    r = drive_robot(convention)
    rigid = rigid_twin(r)
    assert r.has_drive and not rigid.has_drive
    arm = np.array([ln.armature for ln in r.links])
    q, qd, qdd = random_states(rng, r.n, 20)
    M, M0 = D.mass_matrix(r, q, impl=impl), D.mass_matrix(rigid, q, impl=impl)
    assert rel_err(M, M0 + np.diag(arm)) < 1e-14
    f = friction_by_hand(r, qd)
    assert rel_err(D.friction_torque(r, qd, impl=impl), f) < 1e-14
    assert rel_err(D.inverse_dynamics(r, q, qd, qdd, impl=impl),
                   D.inverse_dynamics(rigid, q, qd, qdd, impl=impl) + arm * qdd + f) < 1e-14
    assert rel_err(D.kinetic_energy(r, q, qd, impl=impl),
                   D.kinetic_energy(rigid, q, qd, impl=impl) + 0.5 * (qd**2) @ arm) < 1e-14
    for name, args in (("gravity_vector", (q,)), ("coriolis_vector", (q, qd)), ("coriolis_matrix", (q[:3], qd[:3]))):
        np.testing.assert_array_equal(getattr(D, name)(r, *args, impl=impl), getattr(D, name)(rigid, *args, impl=impl))
    # single states take the same route (the compiled one-state fast path)
    for k in range(3):
        assert rel_err(D.inverse_dynamics(r, q[k], qd[k], qdd[k], impl=impl),
                       D.inverse_dynamics(r, q, qd, qdd, impl=impl)[k]) < 1e-14
        assert rel_err(D.mass_matrix(r, q[k], impl=impl), M[k]) < 1e-14


@pytest.mark.parametrize("impl", IMPLS)
@pytest.mark.parametrize("convention", DRIVE_CONVENTIONS)
def test_forward_dynamics_inverts_inverse_dynamics_with_drive_terms(impl, convention, rng):
    r = drive_robot(convention)
    q, qd, qdd = random_states(rng, r.n, 20)
    tau = D.inverse_dynamics(r, q, qd, qdd, impl=impl)
    assert rel_err(D.forward_dynamics(r, q, qd, tau, impl=impl), qdd) < RTOL_ALGEBRA
    # one state (fresh float64 arrays, as a simulation passes them: the compiled one-state path),
    # with armature and with friction alone
    import dataclasses
    friction_only = r.replace(links=tuple(dataclasses.replace(ln, armature=0.0) for ln in r.links))
    for robot in (r, friction_only):
        tau = D.inverse_dynamics(robot, q, qd, qdd, impl=impl)
        assert rel_err(D.forward_dynamics(robot, q, qd, tau, impl=impl), qdd) < RTOL_ALGEBRA
        for k in range(3):
            one = [np.array(x[k].tolist()) for x in (q, qd, qdd)]
            tau_k = D.inverse_dynamics(robot, *one, impl=impl)
            assert rel_err(tau_k, tau[k]) < 1e-14
            assert rel_err(D.forward_dynamics(robot, one[0], one[1], tau_k, impl=impl), qdd[k]) < RTOL_ALGEBRA


@pytest.mark.parametrize("impl", IMPLS)
@pytest.mark.parametrize("convention", DRIVE_CONVENTIONS)
def test_drive_terms_against_pinocchio_armature(impl, convention, rng):
    """Pinocchio's Model.armature is in crba's M, rnea's torque and aba: our diag route must match it;
    Pinocchio has no friction, so tau - f(qd) is its rnea and aba gets tau - f(qd)."""
    pin = pytest.importorskip("pinocchio")
    from pinocchio_ref import pinocchio_model
    r = drive_robot(convention)
    model = pinocchio_model(r)
    assert np.array_equal(model.armature, [ln.armature for ln in r.links])
    data = model.createData()
    q, qd, qdd = random_states(rng, r.n, 20)
    tau = D.inverse_dynamics(r, q, qd, qdd, impl=impl)
    f = D.friction_torque(r, qd, impl=impl)
    M = D.mass_matrix(r, q, impl=impl)
    for k in range(20):
        assert rel_err(M[k], pin_mass_matrix(model, data, q[k])) < RTOL_ALGEBRA
        assert rel_err(tau[k] - f[k], pin.rnea(model, data, q[k], qd[k], qdd[k])) < RTOL_ALGEBRA
        assert rel_err(D.forward_dynamics(r, q[k], qd[k], tau[k], impl=impl),
                       pin.aba(model, data, q[k], qd[k], tau[k] - f[k])) < 1e-9


def test_friction_dissipates_and_saturates():
    r = drive_robot("standard")
    cp = np.array([ln.coulomb[0] for ln in r.links])
    cn = np.array([ln.coulomb[1] for ln in r.links])
    b = np.array([ln.viscous for ln in r.links])
    qd = np.random.default_rng(3).normal(scale=0.05, size=(200, r.n))
    f = D.friction_torque(r, qd)
    assert np.all(qd * f >= 0) and np.all(np.einsum("Si,Si->S", qd, f) > 0)
    np.testing.assert_array_equal(D.friction_torque(r, np.zeros(r.n)), 0.0)
    fast = 100 * r.coulomb_velocity            # tanh(100) = 1 to round-off
    np.testing.assert_allclose(D.friction_torque(r, np.full(r.n, fast)), b * fast + cp, rtol=1e-15)
    np.testing.assert_allclose(D.friction_torque(r, np.full(r.n, -fast)), -b * fast + cn, rtol=1e-15)
    v = r.coulomb_velocity                     # at the velocity scale: tanh(1) of the Coulomb level
    np.testing.assert_allclose(D.friction_torque(r, np.full(r.n, v)), b * v + np.tanh(1.0) * cp, rtol=1e-15)


@pytest.mark.parametrize("convention", DRIVE_CONVENTIONS)
def test_energy_balance_with_friction(convention):
    """E(t) - E(0) = int qd . tau dt - int qd . f(qd) dt along a driven run with friction and armature
    (E = K + P with the rotors' energy), each integral carried in the ODE's state."""
    r = drive_robot(convention).replace(coulomb_velocity=0.05)
    n = r.n
    w = np.arange(1, n + 1, dtype=float)

    def rhs(t, x):
        q, qd = x[:n], x[n:2 * n]
        tau = 3.0 * np.sin(w * t) + D.gravity_vector(r, q)
        return np.concatenate([qd, D.forward_dynamics(r, q, qd, tau), [qd @ tau, qd @ D.friction_torque(r, qd)]])

    x0 = np.concatenate([np.linspace(-0.3, 0.4, n), np.linspace(0.8, -0.8, n), [0.0, 0.0]])
    sol = solve_ivp(rhs, (0, 1.0), x0, method="DOP853", rtol=1e-11, atol=1e-11)
    assert sol.success
    q, qd, work, lost = sol.y[:n].T, sol.y[n:2 * n].T, sol.y[-2], sol.y[-1]
    assert np.all(np.diff(lost) >= 0) and lost[-1] > 0.1 * np.max(np.abs(work))   # friction matters here
    E = D.total_energy(r, q, qd)
    scale = np.max(np.abs(E)) + np.max(np.abs(work)) + lost[-1]
    np.testing.assert_allclose(E - E[0], work - lost, atol=1e-8 * scale)
    # without the dissipated energy the balance is far off: the check can fail
    assert np.max(np.abs(E - E[0] - work)) > 1e3 * 1e-8 * scale
