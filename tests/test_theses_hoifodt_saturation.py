"""Høifødt (2011) §6.5.3, line 1447: PD + gravity compensation with saturated torques (course_lib.theses.hoifodt_saturation)."""
import math

import numpy as np
import pytest

from course_lib import dynamics, load_robot
from course_lib.controllers import PDGravityCompensation
from course_lib.simulate import simulate
from course_lib.theses import hoifodt_saturation as hs

PI = math.pi
KP = np.diag([50.0, 50, 50, 50, 50, 60])     # eq 6.59
KD = np.diag([20.0, 20, 20, 20, 20, 22])     # eq 6.60
Q0, QREF = np.zeros(6), np.array([PI / 2, 0, -PI / 2, PI, PI / 2, -PI])     # simulation 1, eq 6.61-6.63


@pytest.fixture(scope="module")
def irb():
    return load_robot("irb140")


@pytest.fixture(scope="module")
def run1(irb):
    ctrl = PDGravityCompensation(irb, KP, KD, QREF)
    return ctrl, simulate(irb, Q0, np.zeros(6), 5.0, torque=ctrl)


def test_clipping_of_the_total_and_of_the_pd_part(irb, run1):
    ctrl, _ = run1
    rng = np.random.default_rng(1447)
    for _ in range(5):
        q, qd = rng.uniform(-PI, PI, 6), rng.uniform(-2, 2, 6)
        tau, pd = ctrl.output(0.0, q, qd), ctrl.pd_torque(0.0, q, qd)
        g = dynamics.gravity_vector(irb, q)
        np.testing.assert_allclose(hs.Saturated(ctrl, 30.0)(0.0, q, qd), np.clip(tau, -30, 30))
        np.testing.assert_allclose(hs.Saturated(ctrl, 30.0, clip="pd")(0.0, q, qd), np.clip(pd, -30, 30) + g, atol=1e-12)
        np.testing.assert_allclose(hs.Saturated(ctrl, 1e6)(0.0, q, qd), tau)      # far limit: untouched
    sat = hs.Saturated(ctrl, [1.0] * 6)
    assert sat.stiff == ctrl.stiff and sat.dt is None
    assert list(hs.saturation_share(np.array([[1.0, 0.5], [-1.0, 0.2]]), 1.0)) == [1.0, 0.0]


def test_gravity_scale_is_the_largest_gravity_torque(irb, run1):
    _, res = run1
    G = hs.gravity_scale(irb, res.q)
    assert G == pytest.approx(np.max(np.abs([dynamics.gravity_vector(irb, q) for q in res.q])))
    assert 40.0 < G < 45.0        # simulation 1 folds the arm: little gravity along the unsaturated path


def test_run_1_fails_with_the_total_clipped_at_1_2_g_and_converges_at_2_g(irb, run1):
    ctrl, res = run1
    G = hs.gravity_scale(irb, res.q)
    low = simulate(irb, Q0, np.zeros(6), 10.0, torque=hs.Saturated(ctrl, 1.2 * G))
    high = simulate(irb, Q0, np.zeros(6), 10.0, torque=hs.Saturated(ctrl, 2.0 * G))
    pd_only = simulate(irb, Q0, np.zeros(6), 10.0, torque=hs.Saturated(ctrl, 1.2 * G, clip="pd"))
    assert np.max(np.abs(low.q[-1] - QREF)) > 0.5              # the shoulder cannot hold the arm it swings through
    assert hs.gravity_scale(irb, low.q) > 3 * G
    assert np.max(np.abs(high.q[-1] - QREF)) < 1e-4 and np.max(np.abs(pd_only.q[-1] - QREF)) < 1e-4


def test_bad_input_is_named(irb, run1):
    ctrl, _ = run1
    with pytest.raises(ValueError, match="limit must be a positive"):
        hs.Saturated(ctrl, 0.0)
    with pytest.raises(ValueError, match="clip must be"):
        hs.Saturated(ctrl, 1.0, clip="gravity")
    with pytest.raises(ValueError, match="shape"):
        hs.gravity_scale(irb, np.zeros(6))
