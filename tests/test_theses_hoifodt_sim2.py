"""Høifødt (2011) Fig 7.2 / eq 7.7-7.12: the unstable rest of the IRB 140 (course_lib.theses.hoifodt_sim2)."""
import numpy as np
import pytest

from course_lib import dynamics, load_robot
from course_lib.theses import hoifodt_sim2 as h


@pytest.fixture(scope="module")
def irb():
    return load_robot("irb140")


def test_both_starts_are_rest_poses_and_only_eq_7_7_is_unstable(irb):
    for q in (h.POSE_NE, h.POSE_EL):
        assert np.max(np.abs(dynamics.gravity_vector(irb, q))) < 1e-12
    up = h.equilibrium_modes(irb, h.POSE_NE)
    down = h.equilibrium_modes(irb, h.POSE_EL)       # in the library's own q3 sense: Fig 7.1's hanging pose
    assert up.unstable and up.rates.size == 2 and not down.unstable
    # the fast mode is the wrist (joint 5) falling, the slow one the forearm (joint 3): a double inverted pendulum
    assert abs(up.modes[4, 0]) > 0.99 and abs(up.modes[2, 1]) > 0.99
    assert 12.0 < up.rates[0] < 12.7 and 4.5 < up.rates[1] < 4.9


def test_gravity_stiffness_is_a_symmetric_hessian(irb):
    rng = np.random.default_rng(72)
    for q in (np.array(h.POSE_NE), rng.uniform(-np.pi, np.pi, 6)):
        K = h.gravity_stiffness(irb, q)
        np.testing.assert_allclose(K, K.T, atol=1e-7 * np.abs(K).max())
        np.testing.assert_allclose(K, h.gravity_stiffness(irb, q, step=1e-4), rtol=1e-5, atol=1e-6)


def test_linear_growth_rate_predicts_the_nonlinear_departure(irb):
    modes = h.equilibrium_modes(irb, h.POSE_NE)
    size = 1e-6
    run = h.release(irb, perturbation=size * modes.modes[:, 0], t_end=1.2, rtol=1e-10, atol=1e-12, dt=0.001)
    t, joint = h.departure(run, h.POSE_NE, threshold=1e-3)
    assert joint == 5
    assert t == pytest.approx(h.predicted_departure(modes.rates[0], size, 1e-3), rel=0.01)


def test_predicted_departure_inverts_the_cosh_law():
    rate, size, accel = 3.0, 1e-5, 2e-4
    t = h.predicted_departure(rate, size, 0.2, accel)
    c = accel / rate**2
    assert (size + c) * np.cosh(rate * t) - c == pytest.approx(0.2, rel=1e-12)
    with pytest.raises(ValueError, match="rate"):
        h.predicted_departure(-1.0, 1e-3)


def test_reversing_q3_alone_gives_the_exact_mirror(irb):
    kick = np.array([0, 0, 1e-4, 0, 2e-4, 0])
    ne = h.release(irb, h.POSE_NE, 1.5, perturbation=kick)
    el = h.release(irb, h.POSE_EL, 1.5, dynamics=h.MirroredQ3(irb), perturbation=h.Q3_FLIP @ kick)
    assert np.array_equal(el.q @ h.Q3_FLIP, ne.q)
    mirror = h.MirroredQ3(irb)
    q = np.array(h.POSE_EL) + 0.3
    np.testing.assert_allclose(mirror.gravity_vector(q), h.Q3_FLIP @ dynamics.gravity_vector(irb, h.Q3_FLIP @ q))
    M = mirror.mass_matrix(q)
    assert M[0, 2] == pytest.approx(-dynamics.mass_matrix(irb, h.Q3_FLIP @ q)[0, 2])


def test_bad_input_is_named(irb):
    with pytest.raises(ValueError, match="pose must be 6"):
        h.release(irb, [0.0, 1.0])
    with pytest.raises(ValueError, match="not a rest pose"):
        h.equilibrium_modes(irb, np.zeros(6))
    with pytest.raises(ValueError, match="step"):
        h.gravity_stiffness(irb, np.zeros(6), step=0.0)
