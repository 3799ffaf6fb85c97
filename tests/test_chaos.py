"""course_lib.chaos: departure times and the largest Lyapunov exponent (double pendulum sanity checks)."""
import numpy as np
import pytest

from course_lib import load_robot
from course_lib.chaos import departure_time, largest_lyapunov_exponent


@pytest.fixture(scope="module")
def pendulum():
    return load_robot("planar_2r")


def test_departure_time_interpolates_the_crossing():
    t = np.array([0.0, 1.0, 2.0, 3.0])
    q = np.array([[0.0, 0.0], [0.1, -0.2], [0.1, -0.6], [2.0, 0.0]])
    assert departure_time(t, q, [0.0, 0.0], 0.5) == pytest.approx(1.75)
    assert np.isnan(departure_time(t, q, [0.0, 0.0], 5.0))
    assert departure_time(t, q, np.zeros((4, 2)), 0.05) == pytest.approx(0.25)
    with pytest.raises(ValueError, match="threshold"):
        departure_time(t, q, [0.0, 0.0], 0.0)
    with pytest.raises(ValueError, match="q must"):
        departure_time(t, q[:3], [0.0, 0.0])


@pytest.mark.slow
def test_double_pendulum_exponents(pendulum):
    """Chaotic at high energy (released from horizontal), near zero in small oscillations about hanging."""
    high = largest_lyapunov_exponent(pendulum, [[0.0, 0.0], [0.3, 0.2]], [0.0, 0.0], 20.0, dt=2e-3, seed=1)
    small = largest_lyapunov_exponent(pendulum, [-np.pi / 2 + 0.05, 0.0], [0.0, 0.0], 20.0, dt=2e-3, seed=1)
    assert np.all(high.exponent > 0.5)
    assert abs(small.exponent[0]) < 0.1
    assert high.running.shape == (200, 2) and high.t[-1] == pytest.approx(20.0)
    assert high.spread > 0 and small.spread == 0.0


def test_lyapunov_is_reproducible_and_checks_input(pendulum):
    a = largest_lyapunov_exponent(pendulum, [0.1, 0.0], [0.0, 0.0], 2.0, dt=2e-3, seed=7)
    b = largest_lyapunov_exponent(pendulum, [0.1, 0.0], [0.0, 0.0], 2.0, dt=2e-3, seed=7)
    np.testing.assert_array_equal(a.exponent, b.exponent)
    with pytest.raises(ValueError, match="renorm_dt"):
        largest_lyapunov_exponent(pendulum, [0.1, 0.0], [0.0, 0.0], 2.0, dt=3e-3, renorm_dt=0.1)
    with pytest.raises(ValueError, match="q0"):
        largest_lyapunov_exponent(pendulum, [0.1, 0.0, 0.0], [0.0, 0.0], 2.0)
    with pytest.raises(ValueError, match="t_final"):
        largest_lyapunov_exponent(pendulum, [0.1, 0.0], [0.0, 0.0], -1.0)
