"""Son (1993) §6.2, line 1619: error at the velocity extremes against the acceleration extremes."""
from types import SimpleNamespace

import numpy as np
import pytest

from course_lib.theses.son_stc import READINGS, run_son_test
from course_lib.theses import son_error_shape as ses


def fake_run(error_of_phase, freq=0.8, t_final=12.0, t_div=float("nan")):
    t = np.arange(0, t_final, 0.01)
    e = np.repeat(error_of_phase(2 * np.pi * freq * t)[:, None], 6, axis=1)
    return SimpleNamespace(t=t, e_m=e, reading=SimpleNamespace(freq_hz=freq), bounded=np.isnan(t_div), t_div=t_div)


def test_the_statistic_tells_the_two_readings_apart():
    at_top = ses.error_at_extremes(fake_run(lambda p: np.abs(np.sin(p))))
    at_acc = ses.error_at_extremes(fake_run(lambda p: np.abs(np.cos(p))))
    assert at_top["ratio"] > 1.5 and at_acc["ratio"] < 1 / 1.5
    flat = ses.error_at_extremes(fake_run(lambda p: np.ones_like(p)))
    assert flat["ratio"] == pytest.approx(1.0)
    centres, mean, count = ses.phase_profile(fake_run(lambda p: np.abs(np.sin(p))), bins=4)
    assert count.sum() == 1100
    np.testing.assert_allclose(mean[0], mean[1], rtol=0.05)         # |sin| is symmetric about pi/2


def test_only_samples_before_the_divergence_count():
    run = fake_run(lambda p: np.abs(np.sin(p)), t_div=3.0)
    assert ses.error_at_extremes(run, skip=0.0)["n_top"] + ses.error_at_extremes(run, skip=0.0)["n_acc"] < 300


def test_a_20_s_run_at_0_008_hz_never_reaches_the_velocity_top():
    out = ses.error_at_extremes(fake_run(lambda p: np.ones_like(p), freq=0.008, t_final=20.0))
    assert out["n_top"] == 0 and np.isnan(out["ratio"]) and out["n_acc"] > 0


def test_son_runs_support_different_readings_at_the_two_frequencies():
    literal = ses.error_at_extremes(run_son_test(3, 0, READINGS["R*"].replace(t_final=62.5)))
    fast = ses.error_at_extremes(run_son_test(3, 0, "0.8Hz T12"))
    assert literal["ratio"] > 2.0          # 0.008 Hz: the error peaks where the velocity does
    assert fast["ratio"] < 0.8             # 0.8 Hz: it peaks where the acceleration does


def test_bad_input_is_named():
    with pytest.raises(ValueError, match="threshold"):
        ses.error_at_extremes(fake_run(np.abs), threshold=1.0)
    with pytest.raises(ValueError, match="bins"):
        ses.phase_profile(fake_run(np.abs), bins=1)
