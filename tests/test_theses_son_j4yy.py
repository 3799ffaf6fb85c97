"""Son (1993) header J4yy against Table 3.4 (course_lib.theses.son_j4yy, data/stc/j4yy_table.csv)."""
import numpy as np
import pytest

from course_lib import dynamics, load_robot
from course_lib.theses.son_stc import read_seed_table
from course_lib.theses import son_j4yy as sj


def test_the_variant_changes_j4yy_only():
    puma, table = load_robot("puma600"), sj.puma_with_table_j4yy()
    half_m4 = 0.5 * puma.links[3].mass * 1e-4                 # 1/2 m4 in kg, times cm^2 -> m^2
    np.testing.assert_allclose(sj.second_moments(puma.links[3]) / half_m4, [21.1, 31.6, 21.1], rtol=1e-6)
    np.testing.assert_allclose(sj.second_moments(table.links[3]) / half_m4, [21.1, 42.1, 21.1], rtol=1e-6)
    for j in (0, 1, 2, 4, 5):
        np.testing.assert_array_equal(puma.links[j].inertia, table.links[j].inertia)
    q = np.random.default_rng(4).uniform(-np.pi, np.pi, (50, 6))
    ratio = dynamics.mass_matrix(table, q) / dynamics.mass_matrix(puma, q) - 1
    assert np.median(ratio[:, 2, 2]) == pytest.approx(1e-3, rel=0.1)        # "D33 about 0.1 %"
    assert np.max(np.abs(ratio[:, 3, 3])) < 1e-12                          # D44 has no J4yy


def test_committed_table_regenerates_for_two_seeds():
    stored = {(r["reading"], r["test"], r["seed"]): r for r in sj.read_table()}
    assert len(stored) == len(sj.J4YY_READINGS) * 2 * 3 * len(sj.J4YY_SEEDS)
    rows = sj.j4yy_table(readings=("0.8Hz T12",), tests=(2,), seeds=(0, 1))
    assert {r["reading"] for r in rows} == {"0.8Hz T12", "0.8Hz T12 | J4yy table"}
    for row in rows:
        ref = stored[(row["reading"], row["test"], row["seed"])]
        assert row["bounded"] == ref["bounded"] and row["good"] == ref["good"]
        for j in range(1, 7):
            assert row[f"max_m_{j}"] == pytest.approx(ref[f"max_m_{j}"], rel=1e-6)


def test_header_rows_agree_with_the_seed_table():
    main = {(r["reading"], r["test"], r["seed"]): r for r in read_seed_table()}
    for row in sj.read_table():
        if row["seed"] < 20 and " | " not in row["reading"]:
            ref = main[(row["reading"], row["test"], row["seed"])]
            assert (row["bounded"], row["good"]) == (ref["bounded"], ref["good"])


def test_compare_counts_and_tests():
    rows = [{"reading": "X", "test": 1, "seed": s, "bounded": s < 10, "good": False} for s in range(20)]
    rows += [{"reading": "X | J4yy table", "test": 1, "seed": s, "bounded": s < 10, "good": s < 5} for s in range(20)]
    (entry,) = sj.compare(rows)
    assert entry["bounded_header"] == entry["bounded_table"] == 10 and entry["p_bounded"] == 1.0
    assert entry["good_table"] == 5 and entry["p_good"] < 0.05 and entry["same_outcome"] == 15
    assert sj.compare(rows, seeds=range(5))[0]["n_header"] == 5
