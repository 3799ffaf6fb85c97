"""Son (1993) §5.3.1 (line 1360) and §1.4 (lines 342, 348): course_lib.theses.son_claims."""
import numpy as np
import pytest

from course_lib.theses.son_stc import READINGS, read_seed_table, run_son_test
from course_lib.theses import son_claims as sc


def test_drift_std_matches_a_monte_carlo_trapezoid():
    rng = np.random.default_rng(1360)
    n = rng.normal(0.0, 0.1, (4000, 1001))                  # sigma^2 = 0.01 (rad/s)^2, 10 s at Ts = 0.01 s
    walk = np.concatenate([np.zeros((4000, 1)), np.cumsum(0.005 * (n[:, 1:] + n[:, :-1]), axis=1)], axis=1)
    for k in (10, 100, 1000):
        assert walk[:, k].std() == pytest.approx(float(sc.drift_std(k * 0.01)), rel=0.05)
    assert float(sc.drift_std(0.0)) == 0.0


def test_the_controller_tracks_the_drifting_measurement_not_the_arm():
    short = READINGS["R*"].replace(t_final=4.0)
    runs = [run_son_test(1, s, short) for s in range(2)]
    d, t = sc.measurement_drift(runs)
    assert d.shape == (2, len(t), 6) and np.all(d[:, 0] == 0)
    # the measured error is the true error minus the drift, sample by sample
    np.testing.assert_allclose(runs[0].e_m - runs[0].e_true, d[0], atol=1e-12)
    with pytest.raises(ValueError, match="at least one"):
        sc.measurement_drift([])


def test_committed_slow_table_regenerates_for_two_seeds():
    stored = {(r["reading"], r["test"], r["seed"]): r for r in read_seed_table(sc.SLOW_TABLE_PATH)}
    assert len(stored) == len(sc.SLOW_SPEEDS) * 3 * len(sc.SLOW_SEEDS)
    for row in sc.slow_table(speeds=(0.1,), tests=(1,), seeds=(0, 1)):
        ref = stored[(row["reading"], row["test"], row["seed"])]
        assert row["bounded"] == ref["bounded"] and row["good"] == ref["good"]
        for j in range(1, 7):
            assert row[f"max_m_{j}"] == pytest.approx(ref[f"max_m_{j}"], rel=1e-6)


def test_slow_reading_changes_only_the_speed():
    r = sc.slow_reading(0.1)
    assert r.vmax == (0.1, 0.1, 0.1) and r.replace(vmax=READINGS["R*"].vmax, name="R*") == READINGS["R*"]
    with pytest.raises(ValueError, match="vmax"):
        sc.slow_reading(-1.0)
