"""Identification: the regressor identity, base parameters, and least squares on simulated measurements."""
import dataclasses

import numpy as np
import pytest

from course_lib import load_robot
from course_lib import dynamics as D
from course_lib import identification as I
from course_lib.resources import data_path
from course_lib.robot import RobotDataError

from conftest import RTOL_ALGEBRA, rel_err
from pinocchio_ref import random_robot


@pytest.fixture(params=["planar_2r", "puma600", "irb140", "random standard", "random modified"])
def any_robot(request):
    if request.param.startswith("random"):
        return random_robot(11, convention=request.param.split()[1])
    return load_robot(request.param)


def test_regressor_times_parameters_is_inverse_dynamics(any_robot, rng):
    q, qd, qdd = rng.uniform(-3, 3, (3, 40, any_robot.n))
    Y = I.regressor(any_robot, q, qd, qdd)
    assert Y.shape == (40, any_robot.n, 10 * any_robot.n)
    tau = D.inverse_dynamics(any_robot, q, qd, qdd)
    assert rel_err(Y @ I.inertial_parameters(any_robot), tau) < RTOL_ALGEBRA
    # single state, and gravity override
    np.testing.assert_allclose(I.regressor(any_robot, q[0], qd[0], qdd[0]), Y[0], rtol=1e-14, atol=1e-14)
    Y0 = I.regressor(any_robot, q, 0 * qd, 0 * qdd, gravity=(0, 0, 0))
    assert np.max(np.abs(Y0)) < 1e-14


def test_regressor_is_block_upper_triangular(any_robot, rng):
    """Joint i feels links i..n only."""
    q, qd, qdd = rng.uniform(-3, 3, (3, any_robot.n))
    Y = I.regressor(any_robot, q, qd, qdd)
    for i in range(any_robot.n):
        assert np.all(Y[i, :10 * i] == 0.0)


def test_parameters_round_trip(any_robot):
    phi = I.inertial_parameters(any_robot)
    assert np.array_equal(I.inertial_parameters(I.robot_from_parameters(any_robot, phi)), phi) or \
        rel_err(I.inertial_parameters(I.robot_from_parameters(any_robot, phi)), phi) < 1e-14


def test_base_parameters(any_robot, rng):
    B = I.base_parameters(any_robot)
    q, qd, qdd = rng.uniform(-3, 3, (3, 30, any_robot.n))
    Y = I.regressor(any_robot, q, qd, qdd)
    tau = D.inverse_dynamics(any_robot, q, qd, qdd)
    assert rel_err(B.base_regressor(Y) @ B.beta(I.inertial_parameters(any_robot)), tau) < RTOL_ALGEBRA
    # the base regressor has full column rank
    W = B.base_regressor(Y).reshape(-1, B.count)
    assert np.linalg.matrix_rank(W / np.linalg.norm(W, axis=0)) == B.count


def test_base_parameter_counts():
    """Planar 2R: ZZ1R, MX1R, MY1R, ZZ2, MX2, MY2 (Khalil and Dombre 2002, section 12.4).  The six-joint
    arms: 36 each when every link may carry mass; the IRB 140 has 26 once Hoifodt's massless links 3 and
    5 are known to be empty.  The count depends on the kinematics only, not on the inertial values."""
    assert I.base_parameters(load_robot("planar_2r")).count == 6
    expected = {"puma600": (36, 36), "irb140": (36, 26)}
    for name, (all_links, known) in expected.items():
        r = load_robot(name)
        assert I.base_parameters(r, known_massless=False).count == all_links
        assert I.base_parameters(r).count == known
        phi = I.inertial_parameters(r)
        massive = np.repeat([ln.mass > 0 for ln in r.links], 10)
        heavier = I.robot_from_parameters(r, np.where(massive, phi * 1.7 + 0.01, 0.0))
        assert I.base_parameters(heavier).count == known


def test_full_parameters_reproduce_the_torques(rng):
    """Any base-parameter vector can be turned into a robot whose inverse dynamics it gives exactly."""
    r = load_robot("irb140")
    B = I.base_parameters(r)
    beta = B.beta(I.inertial_parameters(r.with_payload(2.0, (0, 0, 0.05)))) * (1 + 0.1 * rng.normal(size=B.count))
    model = I.robot_from_parameters(r, B.full_parameters(beta, I.inertial_parameters(r)))
    assert [ln.mass == 0 for ln in model.links] == [ln.mass == 0 for ln in r.links]
    q, qd, qdd = rng.uniform(-2, 2, (3, 20, 6))
    Yb = B.base_regressor(I.regressor(r, q, qd, qdd))
    assert rel_err(D.inverse_dynamics(model, q, qd, qdd), Yb @ beta) < 1e-9


def test_fourier_trajectory_derivatives():
    traj = I.FourierTrajectory(q0=np.array([0.1, -0.2]), a=np.array([[0.5, 0.1], [0.2, -0.3]]),
                               b=np.array([[0.0, 0.2], [0.1, 0.05]]), f=0.2)
    t = np.linspace(0, 5, 101)
    h = 1e-6
    q, qd, qdd = traj(t)
    np.testing.assert_allclose(qd, (traj(t + h)[0] - traj(t - h)[0]) / (2 * h), atol=1e-8)
    np.testing.assert_allclose(qdd, (traj(t + h)[1] - traj(t - h)[1]) / (2 * h), atol=1e-8)
    np.testing.assert_allclose(traj(t + traj.period)[0], q, atol=1e-12)
    fit = I.fourier_fit(t[:-1], q[:-1], traj.f, 2)       # one whole period, exact data
    for a, b in zip(fit(t), traj(t)):
        np.testing.assert_allclose(a, b, atol=1e-10)


@pytest.fixture(scope="module")
def irb_identification():
    r = load_robot("irb140")
    B = I.base_parameters(r)
    lo, hi, vmax = I.joint_bounds(r)
    rng = np.random.default_rng(3)

    def random_traj():
        a, b = rng.uniform(-1, 1, (2, 6, 5)) * 0.5 * vmax[:, None] / 5
        return I.FourierTrajectory(q0=0.5 * (lo + hi), a=a, b=b, f=0.1)

    t = np.arange(0, 10, 0.002)          # one 10 s period at 500 Hz
    meas, truth = I.measure(r, random_traj(), t, seed=1)
    fresh_meas, fresh_truth = I.measure(r, random_traj(), t, seed=2)
    return r, B, meas, truth, fresh_meas, fresh_truth, I.least_squares(r, B, meas)


def test_least_squares_recovers_base_parameters(irb_identification):
    r, B, meas, truth, _, _, est = irb_identification
    beta = B.beta(I.inertial_parameters(r))
    err = est.beta - beta
    assert np.linalg.norm(err) / np.linalg.norm(beta) < 0.01
    assert est.sigma == pytest.approx(0.5, rel=0.05)       # the residual is the torque noise
    assert np.mean(np.abs(err) <= est.ci95) > 0.85          # 95 % intervals cover (most of) the truth


def test_identified_model_predicts_fresh_torques(irb_identification):
    r, B, _, _, fresh_meas, fresh_truth, est = irb_identification
    pred = B.base_regressor(I.regressor(r, fresh_truth.q, fresh_truth.qd, fresh_truth.qdd)) @ est.beta
    rms_measured = np.sqrt(np.mean((pred - fresh_meas.tau) ** 2))
    assert rms_measured < 2 * 0.5
    # the model error itself is below the measurement noise
    assert np.sqrt(np.mean((pred - fresh_truth.tau) ** 2)) < 0.5


def test_weighted_least_squares_with_unequal_joint_noise():
    """Wrist torques are small: with per-joint noise levels, weighting by them sharpens the estimate."""
    r = load_robot("irb140")
    B = I.base_parameters(r)
    traj = I.FourierTrajectory.from_toml(
        data_path("identification", "irb140_excitation.toml"))
    sigma = np.array([0.5, 0.5, 0.5, 0.05, 0.05, 0.005])
    meas, _ = I.measure(r, traj, np.arange(0, 10, 0.004), seed=4, sigma_tau=sigma)
    beta = B.beta(I.inertial_parameters(r))
    ols, wls = I.least_squares(r, B, meas), I.least_squares(r, B, meas, weighted=True)
    err = lambda e: np.linalg.norm((e.beta - beta) / np.sqrt(np.diag(wls.cov)))   # in units of the WLS std
    assert err(wls) < err(ols)
    assert wls.sigma == pytest.approx(1.0, abs=0.1)          # the weights are the noise levels


def test_recursive_least_squares_converges_to_batch(irb_identification):
    r, B, meas, _, _, _, est = irb_identification
    every = 10                                             # a thinned data set keeps the test quick
    sub = I.Measurements(*(np.asarray(x)[::every] for x in (meas.t, meas.q, meas.qd, meas.qdd, meas.tau)))
    hist = I.recursive_least_squares(r, B, sub, p0=1e8)
    batch = I.least_squares(r, B, sub)
    assert rel_err(hist[-1], batch.beta) < 1e-3


@pytest.mark.parametrize("name", ["irb140", "puma600"])
def test_stored_exciting_trajectories(name):
    """The stored optimised trajectories (python -m course_lib regenerate identification makes them):
    condition number of the stacked base regressor below 100, within the joint ranges and speeds, and the
    file's own record (the number of base parameters it was optimised for, the condition number reached) is
    what the robot's base parameters give today, as write_excitation computes them."""
    import tomllib
    path = data_path("identification", f"{name}_excitation.toml")
    robot = load_robot(name)
    base = I.base_parameters(robot)
    traj = I.FourierTrajectory.from_toml(path)
    t = np.arange(1000) / (1000 * traj.f)
    cond = I.condition_number(robot, base, traj, t)
    assert cond < 100
    with open(path, "rb") as fh:
        record = tomllib.load(fh)
    assert (record["robot"], record["base_parameters"], record["condition_number"]) == (name, base.count, round(cond, 3))
    lo, hi, vmax = I.joint_bounds(robot)
    q, qd, _ = traj(t)
    assert np.all((q >= lo) & (q <= hi)) and np.all(np.abs(qd) <= vmax)


@pytest.mark.parametrize("name", ["planar_2r", "puma600 joints 1-3", "planar_rp", "stanford joints 1-3"])
def test_symbolic_regressor_equals_numeric(name, rng):
    """Y from the symbolic Newton-Euler code (sympy, parameters as symbols) equals the numeric regressor;
    with prismatic joints too (the planar RP arm; the Stanford arm's R R P, with its armature)."""
    import sympy as sp
    from course_lib import Robot
    r = load_robot(name.split()[0])
    if "joints" in name:
        r = Robot(name=name, source=r.source, convention=r.convention, gravity=r.gravity, links=r.links[:3],
                  base=r.base)
    sr, phi, Y = I.symbolic_regressor(r)
    assert not (Y.free_symbols & set(phi))                   # linear in the parameters
    for _ in range(3):
        q, qd, qdd = rng.uniform(-2, 2, (3, r.n))
        vals = sr.state_values(q, qd, qdd)
        Yn = np.array(Y.xreplace({k: sp.Float(v, 30) for k, v in vals.items()}), dtype=float)
        np.testing.assert_allclose(Yn, I.regressor(r, q, qd, qdd), rtol=0, atol=1e-12)


# --- drive terms (armature, viscous, Coulomb), prismatic joints, base ---------------------------------------

def _friction_law(robot, qd, qdd):
    """armature qdd + viscous qd + c+ max(s, 0) + c- max(-s, 0), s = tanh(qd / v): the drive torques of the
    robot-file schema, written out here independently of the regressor."""
    Ia = np.array([ln.armature for ln in robot.links])
    fv = np.array([ln.viscous for ln in robot.links])
    cp, cn = np.array([ln.coulomb for ln in robot.links]).T
    s = np.tanh(qd / robot.coulomb_velocity)
    return Ia * qdd + fv * qd + cp * np.clip(s, 0, None) + cn * np.clip(-s, 0, None)


def _with_drive(robot, seed):
    """The robot with seeded drive terms on every joint (asymmetric Coulomb pairs) and a coulomb_velocity."""
    g = np.random.default_rng(seed)
    links = tuple(dataclasses.replace(ln, armature=float(g.uniform(0.01, 0.5)), viscous=float(g.uniform(0.1, 5)),
                                      coulomb=(float(g.uniform(0.1, 3)), -float(g.uniform(0.1, 3))))
                  for ln in robot.links)
    return robot.replace(links=links, coulomb_velocity=0.05, name=robot.name + " with drive terms")


def test_drive_columns_are_the_friction_law(any_robot, rng):
    """The drive block of Y times the drive parameters is the joint-side law; the inertial block is unchanged."""
    n = any_robot.n
    q, qd, qdd = rng.uniform(-3, 3, (3, 40, n))
    qd[:10] *= 0.02                                  # inside the regularised sign's velocity scale too
    Y = I.regressor(any_robot, q, qd, qdd, drive=True)
    assert Y.shape == (40, n, 14 * n)
    np.testing.assert_array_equal(Y[..., :10 * n], I.regressor(any_robot, q, qd, qdd))
    driven = _with_drive(any_robot, 5)
    phi_d = I.inertial_parameters(driven, drive=True)[10 * n:]
    assert phi_d.shape == (4 * n,)
    law = _friction_law(driven.replace(coulomb_velocity=any_robot.coulomb_velocity), qd, qdd)
    assert rel_err(Y[..., 10 * n:] @ phi_d, law) < 1e-14
    # diagonal: joint i's drive torque depends on joint i's 4 parameters only
    for i in range(n):
        others = np.ones(4 * n, bool)
        others[4 * i:4 * i + 4] = False
        assert np.all(Y[:, i, 10 * n:][:, others] == 0.0)


def test_drive_parameters_round_trip():
    r = _with_drive(load_robot("irb140"), 7)
    phi = I.inertial_parameters(r, drive=True)
    assert phi.shape == (84,)
    np.testing.assert_array_equal(phi[:60], I.inertial_parameters(r))
    np.testing.assert_array_equal(phi[60:].reshape(6, 4)[:, 0], [ln.armature for ln in r.links])
    np.testing.assert_array_equal(phi[60:].reshape(6, 4)[:, 3], [ln.coulomb[1] for ln in r.links])
    assert I.parameter_names(6, drive=True)[60:64] == ("Ia_1", "Fv_1", "Fcp_1", "Fcn_1")
    back = I.robot_from_parameters(load_robot("irb140"), phi)
    assert rel_err(I.inertial_parameters(back, drive=True), phi) < 1e-14
    assert [ln.coulomb for ln in back.links] == [ln.coulomb for ln in r.links]
    # 10 n entries keep the robot's own drive terms; a wrong length or a wrong sign is named
    assert I.robot_from_parameters(r, phi[:60]).links[2].viscous == r.links[2].viscous
    with pytest.raises(ValueError, match="83 entries.*60 inertial parameters, 84 with the drive"):
        I.robot_from_parameters(r, phi[:-1])
    bad = phi.copy()
    bad[60 + 4 * 2 + 1] = -0.3                         # viscous of joint 3
    with pytest.raises(RobotDataError, match=r"link 3, field 'viscous': must be >= 0 \(got -0.3\)"):
        I.robot_from_parameters(r, bad)


def test_base_parameters_with_drive_columns():
    """The inertial base parameters stay those without drive columns; every joint's viscous and Coulomb
    pair are base parameters of their own; an armature that acts like a link inertia is regrouped into
    it: joint 1 (fixed axis) always, joint 2 when its axis is perpendicular to joint 1's (Khalil and
    Dombre 2002, section 12.4), not in the planar arm."""
    counts = {"planar_2r": (6, 13, {"Ia_1"}), "irb140": (26, 48, {"Ia_1", "Ia_2"}),
              "puma600": (36, 58, {"Ia_1", "Ia_2"})}
    for name, (rigid, with_drive, regrouped) in counts.items():
        r = load_robot(name)
        B0, B = I.base_parameters(r), I.base_parameters(r, drive=True)
        assert (B0.count, B.count) == (rigid, with_drive)
        assert B.drive and B.n == r.n and not B0.drive
        np.testing.assert_array_equal(B.independent[:B0.count], B0.independent)
        for i in range(r.n):
            assert {f"Fv_{i + 1}", f"Fcp_{i + 1}", f"Fcn_{i + 1}"} <= set(B.names)
            ia = f"Ia_{i + 1}"
            assert (ia in B.names) == (ia not in regrouped)
            if ia in regrouped:
                assert sum(ia in B.combination(k) for k in range(B0.count)) == 1
        # the base parameters of a driven robot give its torques (the regressor is the kinematics' alone)
        phi = I.inertial_parameters(_with_drive(r, 3), drive=True)
        q, qd, qdd = np.random.default_rng(9).uniform(-2, 2, (3, 30, r.n))
        Y = I.regressor(r, q, qd, qdd, drive=True)
        assert rel_err(B.base_regressor(Y) @ B.beta(phi), Y @ phi) < RTOL_ALGEBRA
        np.testing.assert_array_equal(B.regressor(r, q, qd, qdd), B.base_regressor(Y))


GRAVITY_ROBOTS = [dict(convention="standard", base=True, tool=True), dict(convention="modified", base=True),
                  dict(convention="standard", prismatic=(1, 4), base=True),
                  dict(convention="modified", prismatic=(0, 2, 5), tool=True)]


def _ids(kw):
    return ", ".join(k if v is True else (v if k == "convention" else f"{k} {v}") for k, v in kw.items())


@pytest.mark.parametrize("kw", GRAVITY_ROBOTS, ids=_ids)
def test_gravity_columns_are_the_potential_energy_gradient(kw, rng):
    """Y(q, 0, 0) phi = dP/dq with P = -sum m_i g . c_i(q), the centres of mass in the base frame from the
    kinematics (an independent route: no recursion), for robots with a base transform and prismatic joints."""
    from course_lib.kinematics import com_positions
    r = random_robot(31, **kw)
    m, g = np.array([ln.mass for ln in r.links]), np.array(r.gravity)

    def P(q):
        return -np.einsum("i,...ij,j->...", m, com_positions(r, q), g)

    q = rng.uniform(-1, 1, (5, r.n))
    h = 1e-6
    E = np.eye(r.n) * h
    grad = np.stack([(P(q + E[k]) - P(q - E[k])) / (2 * h) for k in range(r.n)], axis=-1)
    Yg = I.regressor(r, q, np.zeros_like(q), np.zeros_like(q))
    assert rel_err(Yg @ I.inertial_parameters(r), grad) < 1e-8
    # the same robot without its base, gravity turned into DH frame 0 by hand: the same columns
    R0 = np.array(r.base)[:3, :3]
    plain = r.replace(base=np.eye(4).tolist(), tool=np.eye(4).tolist(), gravity=tuple(R0.T @ g))
    np.testing.assert_allclose(I.regressor(plain, q, q, q), I.regressor(r, q, q, q), rtol=0, atol=1e-12)


EVERYTHING_ROBOTS = [dict(convention="standard", prismatic=(1, 4), base=True, tool=True),
                     dict(convention="modified", prismatic=(0, 2, 5), base=True),
                     dict(convention="standard", n=3, prismatic=(0, 1, 2))]


@pytest.mark.parametrize("kw", EVERYTHING_ROBOTS, ids=_ids)
def test_regressor_with_prismatic_joints_and_base_is_inverse_dynamics(kw, rng):
    """Y phi == inverse dynamics (the reference, checked against Pinocchio) for random arms with
    prismatic joints and a base; the base parameters reproduce the torques too."""
    r = random_robot(41, **kw)
    q, qd, qdd = rng.uniform(-2, 2, (3, 30, r.n))
    Y = I.regressor(r, q, qd, qdd)
    tau = D.inverse_dynamics(r, q, qd, qdd)
    assert rel_err(Y @ I.inertial_parameters(r), tau) < RTOL_ALGEBRA
    for i in range(r.n):                               # still upper block-triangular
        assert np.all(Y[:, i, :10 * i] == 0.0)
    B = I.base_parameters(r, n_samples=200)
    assert rel_err(B.base_regressor(Y) @ B.beta(I.inertial_parameters(r)), tau) < RTOL_ALGEBRA


def test_joint_bounds_of_a_prismatic_joint_are_required():
    r = random_robot(5, n=3, prismatic=(1,))
    with pytest.raises(RobotDataError, match="link 2, field 'q_limits': a prismatic joint needs its range"):
        I.joint_bounds(r)
    links = list(r.links)
    links[1] = dataclasses.replace(links[1], q_limits=(0.1, 0.6))
    lo, hi, vmax = I.joint_bounds(r.replace(links=tuple(links)))
    assert (lo[1], hi[1], lo[0]) == (0.1, 0.6, -np.pi)


DRIVE_ROBOTS = [dict(convention="standard", drive=True), dict(convention="modified", prismatic=(1, 3), base=True, drive=True)]


@pytest.mark.parametrize("kw", DRIVE_ROBOTS, ids=_ids)
def test_regressor_with_drive_columns_is_inverse_dynamics(kw, rng):
    """Y phi == inverse dynamics with armature and friction (the model layer's drive terms), for random arms
    with prismatic joints and a base; without the drive columns, Y phi is the rigid-body part."""
    r = random_robot(43, **kw)
    q, qd, qdd = rng.uniform(-2, 2, (3, 30, r.n))
    qd[:5] *= 0.01                                     # inside the regularised sign's velocity scale too
    Y = I.regressor(r, q, qd, qdd, drive=True)
    tau = D.inverse_dynamics(r, q, qd, qdd)
    assert rel_err(Y @ I.inertial_parameters(r, drive=True), tau) < RTOL_ALGEBRA
    assert rel_err(Y[..., :10 * r.n] @ I.inertial_parameters(r), tau - _friction_law(r, qd, qdd)) < RTOL_ALGEBRA
    B = I.base_parameters(r, n_samples=200, drive=True)
    assert rel_err(B.base_regressor(Y) @ B.beta(I.inertial_parameters(r, drive=True)), tau) < RTOL_ALGEBRA


def test_least_squares_identifies_the_drive_terms():
    """The IRB 140 with drives from noisy data: the drive parameters within their intervals; ignoring them
    biases the inertial estimates (the claim of notebook 08, section 7, on another noise draw)."""
    r = _with_drive(load_robot("irb140"), 12).replace(coulomb_velocity=0.01)
    B0, B = I.base_parameters(r), I.base_parameters(r, drive=True)
    traj = I.FourierTrajectory.from_toml(data_path("identification", "irb140_excitation.toml"))
    meas, _ = I.measure(r, traj, np.arange(0, 10, 0.004), seed=13)
    est, rigid = I.least_squares(r, B, meas), I.least_squares(r, B0, meas)
    beta = B.beta(I.inertial_parameters(r, drive=True))
    off = np.abs(est.beta - beta) / est.ci95
    assert np.mean(off <= 1) > 0.85 and np.all(off < 2.5)
    assert est.sigma == pytest.approx(0.5, rel=0.05)
    nb = B0.count
    err = lambda b: np.linalg.norm(b[:nb] - beta[:nb]) / np.linalg.norm(beta[:nb])
    assert err(est.beta) < 0.01 and err(rigid.beta) > 10 * err(est.beta)


@pytest.mark.parametrize("name", ["stanford", "planar_rp"])
def test_shipped_prismatic_arms(name, rng):
    """The shipped arms with a prismatic joint (the Stanford arm carries armature): Y phi == inverse dynamics,
    and the base parameters reproduce the torques."""
    r = load_robot(name)
    q, qd, qdd = rng.uniform(-1, 1, (3, 30, r.n))
    Y = I.regressor(r, q, qd, qdd, drive=True)
    phi = I.inertial_parameters(r, drive=True)
    tau = D.inverse_dynamics(r, q, qd, qdd)
    assert rel_err(Y @ phi, tau) < RTOL_ALGEBRA
    B = I.base_parameters(r, n_samples=200, drive=True)
    assert rel_err(B.base_regressor(Y) @ B.beta(phi), tau) < RTOL_ALGEBRA
