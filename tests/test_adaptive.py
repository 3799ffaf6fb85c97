"""Recursive least squares, Son's SIMO control law and the self-tuning controller (Son 1993 ch. 4-5)."""
import math

import numpy as np
import pytest

from course_lib import dynamics as dyn
from course_lib import load_robot
from course_lib.adaptive import (READY, RecursiveLeastSquares, SelfTuningController, decoupled_control_law,
                                 rls_update, simo_control_law)
from course_lib.theses.son_stc import (READINGS, SonReading, read_seed_table, run_son_baseline, run_son_test,
                                       seed_table, son_reference, summarize, write_seed_table)


def _arx_data(rng, N, theta_of_k, sigma=0.05):
    """y(k) = a y(k-1) + b u(k-1) + g + e(k): regressors phi(k-1) = [y(k-1), u(k-1), 1]."""
    y, phis, ys = 0.0, [], []
    for k in range(N):
        u = rng.standard_normal()
        phi = np.array([y, u, 1.0])
        y = theta_of_k(k) @ phi + sigma * rng.standard_normal()
        phis.append(phi)
        ys.append(y)
    return np.array(phis), np.array(ys)


def test_rls_equals_weighted_batch_least_squares(rng):
    """RLS minimises sum gamma^(N-k) e_k^2 + gamma^N (theta - theta0)' P0^-1 (theta - theta0) exactly."""
    true = np.array([0.8, 0.5, -0.2])
    Phi, Y = _arx_data(rng, 300, lambda k: true)
    for gamma in (1.0, 0.99):
        theta0, P0 = np.array([0.1, 0.1, 0.1]), np.diag([10.0, 5.0, 2.0])
        est = RecursiveLeastSquares(theta0, P0, forgetting=gamma)
        for phi, y in zip(Phi, Y):
            est.update(phi, y)
        N = len(Y)
        w = gamma ** (N - 1 - np.arange(N))
        A = gamma ** N * np.linalg.inv(P0) + Phi.T @ (w[:, None] * Phi)
        rhs = gamma ** N * np.linalg.inv(P0) @ theta0 + Phi.T @ (w * Y)
        np.testing.assert_allclose(est.theta, np.linalg.solve(A, rhs), rtol=1e-9)
        np.testing.assert_allclose(est.P, np.linalg.inv(A), rtol=1e-8)


def test_rls_converges_with_gamma_one(rng):
    true = np.array([0.8, 0.5, -0.2])
    Phi, Y = _arx_data(rng, 5000, lambda k: true, sigma=0.05)
    est = RecursiveLeastSquares(np.zeros(3), 1e4, forgetting=1.0)
    errs = []
    for k, (phi, y) in enumerate(zip(Phi, Y)):
        est.update(phi, y)
        if k + 1 in (100, 5000):
            errs.append(np.max(np.abs(est.theta - true)))
    assert errs[1] < 0.01 and errs[1] < errs[0]           # ~ sigma / sqrt(N) shrinking


def test_rls_tracks_a_jump_with_forgetting(rng):
    before, after = np.array([0.8, 0.5, -0.2]), np.array([0.6, 1.0, 0.3])
    Phi, Y = _arx_data(rng, 2000, lambda k: before if k < 1000 else after, sigma=0.02)
    results = {}
    for gamma in (1.0, 0.99):
        est = RecursiveLeastSquares(np.zeros(3), 1e4, forgetting=gamma)
        for phi, y in zip(Phi, Y):
            est.update(phi, y)
        results[gamma] = np.max(np.abs(est.theta - after))
    assert results[0.99] < 0.02                            # window ~ 1 / (1 - gamma) = 100 samples
    assert results[1.0] > 10 * results[0.99]              # ordinary least squares averages the two regimes


def test_batched_rls_rows_are_independent(rng):
    theta = rng.standard_normal((3, 4))
    P = np.stack([np.eye(4) * s for s in (1.0, 2.0, 3.0)])
    phi, y = rng.standard_normal((3, 4)), rng.standard_normal(3)
    th_b, P_b, e_b = rls_update(theta, P, phi, y, 0.97)
    for i in range(3):
        est = RecursiveLeastSquares(theta[i], P[i], 0.97)
        e = est.update(phi[i], y[i])
        np.testing.assert_allclose(est.theta, th_b[i], rtol=1e-14)
        np.testing.assert_allclose(est.P, P_b[i], rtol=1e-14)
        assert e == pytest.approx(e_b[i], rel=1e-14)


def test_matrix_law_equals_decoupled_form(rng):
    """eq 5.17 with diagonal B0 and R = B0'B0 is u_i = beta_i / b_ii w_i, beta = Q/(1+Q)."""
    b = rng.uniform(0.001, 5.0, 6) * rng.choice([-1, 1], 6)
    Q = np.array([10, 10, 10, 3.5, 3.5, 3.5])
    w = rng.standard_normal(6)
    B0 = np.diag(b)
    u_matrix = simo_control_law(B0, np.diag(Q), B0.T @ B0, w)
    np.testing.assert_allclose(decoupled_control_law(b, Q, w), u_matrix, rtol=1e-12)
    np.testing.assert_allclose(Q / (1 + Q), [10 / 11] * 3 + [3.5 / 4.5] * 3)
    # full B0 with R = B0'B0: U = B0^-1 beta w
    B = rng.standard_normal((6, 6)) + 3 * np.eye(6)
    np.testing.assert_allclose(simo_control_law(B, np.diag(Q), B.T @ B, w),
                               np.linalg.solve(B, Q / (1 + Q) * w), rtol=1e-10)


@pytest.fixture(scope="module")
def puma():
    return load_robot("puma600")


@pytest.mark.slow
def test_warm_start_is_the_nominal_discrete_model(puma):
    ref = son_reference(1)
    stc = SelfTuningController(puma, READY, ref)
    x0 = stc.initial_state()
    D = dyn.mass_matrix(puma, np.array(READY))
    np.testing.assert_allclose(stc.b_nom, 0.01 * np.diag(np.linalg.inv(D)), rtol=1e-12)
    np.testing.assert_allclose(x0.theta[:, :6], np.eye(6))
    np.testing.assert_allclose(x0.theta[:, 6], 1.0)                 # b scaled by b_nom
    np.testing.assert_allclose(x0.theta[:, 7], -0.01 * np.linalg.solve(D, dyn.gravity_vector(puma, np.array(READY))))
    assert x0.P.shape == (6, 8, 8) and stc.n_params == 8 and stc.dt == 0.01
    dii = SelfTuningController(puma, READY, ref, b_init="dii")
    np.testing.assert_allclose(dii.b_nom, 0.01 / np.diag(D), rtol=1e-12)
    assert np.all(dii.b_nom < stc.b_nom)                            # Ts/D_ii underestimates the gain
    full = SelfTuningController(puma, READY, ref, input_matrix="full", precompensation=True)
    xf = full.initial_state()
    assert xf.P.shape == (6, 13, 13) and not xf.theta[:, -1].any()
    np.testing.assert_allclose(full.input_matrix_estimate(xf.theta), 0.01 * np.linalg.inv(D), rtol=1e-10)


def test_noise_is_one_seeded_stream(puma):
    stc = SelfTuningController(puma, READY, son_reference(1), seed=7)
    k = np.array([0, 5, 1023, 1024, 3000])
    got = np.array([stc.noise(int(i)) for i in k])
    expected = 0.1 * np.random.default_rng(7).standard_normal((3001, 6))[k]
    np.testing.assert_array_equal(got, expected)


def test_first_sample_is_the_law_with_the_warm_start(puma):
    """U(0) = beta_i / b_ii {qd_d(Ts) - qd_m(0) - g_i(0) + rho_i [q_d(Ts) - q0]} at rest, without noise."""
    ref = son_reference(1)
    stc = SelfTuningController(puma, READY, ref, noise_variance=0.0)
    q0 = np.array(READY)
    u, u_a, u_n, x1 = stc.step(0.0, q0, np.zeros(6), stc.initial_state())
    q_d1, qd_d1, _ = ref.evaluate(0.01)
    g0 = stc.initial_state().theta[:, 7]
    beta = np.array([10 / 11] * 3 + [3.5 / 4.5] * 3)
    rho = np.array([5.5] * 3 + [6.5] * 3)
    np.testing.assert_allclose(u_a, beta / stc.b_nom * (qd_d1 - g0 + rho * (q_d1 - q0)), rtol=1e-12)
    np.testing.assert_array_equal(u, u_a)
    assert not u_n.any()
    assert x1.k == 1 and np.array_equal(x1.q_m, q0)
    np.testing.assert_allclose(x1.phi[:, 6], u_a * stc.b_nom)       # scaled input in the regressor
    # the gravity part of U(0) is beta_i (D^-1 G)_i / [D^-1]_ii: about G where the coupling is weak
    D = dyn.mass_matrix(puma, q0)
    np.testing.assert_allclose(-beta / stc.b_nom * g0, beta * np.linalg.solve(D, dyn.gravity_vector(puma, q0))
                               / np.diag(np.linalg.inv(D)), rtol=1e-10)
    # Test 3 adds U_n = C(q_d, qd_d) qd_d + G(q_d) of the nominal model, at t_k
    stc3 = SelfTuningController(puma, READY, son_reference(3), noise_variance=0.0, precompensation=True)
    u3, ua3, un3, _ = stc3.step(0.0, q0, np.zeros(6), stc3.initial_state())
    np.testing.assert_allclose(un3, dyn.gravity_vector(puma, q0), rtol=1e-12)
    np.testing.assert_allclose(u3, ua3 + un3)


@pytest.mark.slow
def test_son_claims_under_reading_r_star():
    """R*: Test 1 tracks, Test 2 fails (seed 0 diverges late), Test 3 tracks (stc-feasibility.md L2)."""
    t1 = run_son_test(1, seed=0, reading="R*")
    t2 = run_son_test(2, seed=0, reading="R*")
    t3 = run_son_test(3, seed=0, reading="R*")
    assert t1.bounded and t1.metrics()["good"]
    assert not t2.bounded and 15.0 < t2.t_div < 20.0
    assert np.max(t2.metrics()["max_m"]) > 0.1
    assert t3.bounded and t3.metrics()["good"]
    assert np.max(t3.metrics()["max_m"]) < 0.06
    assert t3.q.shape == (2000, 6) and t3.t[-1] == pytest.approx(19.99)
    # the payload is a plant change at 6 s that the controller does not see
    assert t3.result.t_events["plant_change"].tolist() == [6.0]


def test_dh_zero_start_fails():
    """From the DH zero posture the coupled inertia breaks the diagonal-B0 inversion (feasibility L0)."""
    run = run_son_test(1, seed=0, reading="q0=0 Dii")
    assert not run.bounded and 3.0 < run.t_div < 10.0


def test_seed_table_round_trip(tmp_path):
    reading = READINGS["R*"].replace(name="short", t_final=1.0)
    rows = seed_table(reading, tests=(1, 3), seeds=range(2))
    path = tmp_path / "table.csv"
    write_seed_table(rows, path)
    back = read_seed_table(path)
    assert len(back) == 4 and back[0]["reading"] == "short" and back[0]["bounded"] is True
    for a, b in zip(rows, back):
        for key, v in a.items():
            if isinstance(v, float) and math.isfinite(v):
                assert b[key] == pytest.approx(v, rel=1e-8)
    summary = summarize(back)
    assert [s["test"] for s in summary] == [1, 3] and summary[0]["bounded"] == 1.0
    assert summary[0]["max_m"].shape == (6,)


def test_bad_input_is_named(puma):
    ref = son_reference(1)
    with pytest.raises(ValueError, match="forgetting"):
        SelfTuningController(puma, READY, ref, forgetting=1.5)
    with pytest.raises(ValueError, match="input_matrix"):
        SelfTuningController(puma, READY, ref, input_matrix="dense")
    with pytest.raises(ValueError, match="b_bounds"):
        SelfTuningController(puma, READY, ref, b_bounds=(2.0, 1.0))
    with pytest.raises(ValueError, match="q0"):
        SelfTuningController(puma, READY[:3], ref)
    with pytest.raises(ValueError, match="reading"):
        run_son_test(1, 0, reading="nonsense")
    with pytest.raises(ValueError, match="test must be"):
        son_reference(4)
    with pytest.raises(ValueError, match="P0"):
        RecursiveLeastSquares(np.zeros(2), -1.0)
    assert isinstance(READINGS["R*"], SonReading)


from course_lib.theses.son_stc import SEED_TABLE_PATH as TABLE  # noqa: E402


@pytest.mark.slow
def test_committed_seed_table_regenerates():
    """Rows of the stored seed table (written by python -m course_lib regenerate stc) recompute."""
    stored = {(r["reading"], r["test"], r["seed"]): r for r in read_seed_table(TABLE)}
    assert len(stored) == 540
    fresh = seed_table("R*", tests=(1, 2, 3), seeds=(0, 1))
    for row in fresh:
        old = stored[(row["reading"], row["test"], row["seed"])]
        assert old["bounded"] == row["bounded"] and old["good"] == row["good"]
        if row["bounded"]:
            for key in (k for k in row if k.startswith(("rms_", "max_"))):
                assert old[key] == pytest.approx(row[key], rel=1e-6), key
        else:
            assert old["t_div"] == pytest.approx(row["t_div"], abs=0.05)


def test_committed_table_shows_the_thesis_pattern_under_r_star():
    """Test1 bounded in every seed, Test2 fails in every seed, Test3 good in every seed (R*, 20 seeds)."""
    summary = {(s["reading"], s["test"]): s for s in summarize(read_seed_table(TABLE))}
    assert summary[("R*", 1)]["bounded"] == 1.0 and summary[("R*", 1)]["runs"] == 20
    assert summary[("R*", 2)]["good"] == 0.0 and summary[("R*", 2)]["bounded"] < 1.0
    assert summary[("R*", 3)]["good"] == 1.0
    assert summary[("q0=0 Dii", 1)]["bounded"] < 0.5              # the DH-zero start breaks Test1
    assert summary[("0.8Hz T12", 3)]["good"] == 0.0               # 0.8 Hz breaks Test3


def test_parameter_projection_keeps_b_in_its_box():
    reading = READINGS["R* projection"].replace(t_final=3.0)
    run = run_son_test(2, seed=3, reading=reading)
    lo, hi = reading.b_bounds
    ratio = run.theta[:, :, 6]                                      # b_ii / b_nom,i
    np.testing.assert_allclose(run.b, ratio * (run.b[0] / ratio[0]), rtol=1e-12)
    assert run.bounded and np.all(ratio >= lo) and np.all(ratio <= hi)
    assert np.any(ratio[1:] != ratio[0])                            # the estimates move inside the box


def test_full_input_matrix_variant_runs():
    run = run_son_test(1, seed=0, reading=READINGS["R* full B0"].replace(t_final=3.0))
    assert run.bounded and run.theta.shape == (300, 6, 13)
    assert np.max(np.abs(run.e_m)) < 0.1


def test_baselines_on_son_trajectory():
    short = READINGS["R*"].replace(t_final=3.0)
    ct = run_son_baseline("ct", 1, short)
    assert ct.bounded and np.max(np.abs(ct.e_true)) < 1e-2        # exact model, sampled at 0.01 s
    pd = run_son_baseline("pd", 1, short)
    assert pd.bounded and np.max(np.abs(pd.e_true)) > np.max(np.abs(ct.e_true))
    with pytest.raises(ValueError, match="kind"):
        run_son_baseline("lqr", 1, short)


def test_rk4_plant_option_samples_align():
    """integrator='rk4' (5 substeps per sample): the run still reports one row per sample at t_k = k Ts."""
    reading = READINGS["R*"].replace(t_final=2.0, integrator="rk4")
    run = run_son_test(1, seed=0, reading=reading)
    assert run.bounded and run.q.shape == (200, 6)
    np.testing.assert_allclose(np.diff(run.t), 0.01, atol=1e-12)
    np.testing.assert_allclose(run.q[0], READY)
    son = run_son_test(1, seed=0, reading=READINGS["R*"].replace(t_final=2.0))
    assert np.max(np.abs(run.q - son.q)) < 0.01                      # same controller, nearby plant solutions
    assert np.max(np.abs(run.q - son.q)) > 0.0
