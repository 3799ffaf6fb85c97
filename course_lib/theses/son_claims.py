"""Two claims of Son (1993) that his thesis states but does not test, checked with the course's STC.

1. **Velocity control and position error** (section 5.3.1): "In case of controlling velocity variable for tracking
   desired joint velocity and position, the resulting measured position tracking error can become smaller than
   position error from directly controlling the position variable because the integration of the measured
   velocity for getting measured position may compensate the noises or measurement errors of white Gaussian
   zero-mean noise" (OCR text of the thesis, line 1360). No position controller is run in the thesis.
   The measured position ``Theta_m`` is the trapezoid of the noisy measured velocity (eq 5.5), so
   ``Theta_m - Theta`` is a random walk: for white noise of variance ``sigma^2`` sampled every ``Ts`` its standard
   deviation grows as ``sigma sqrt(Ts t)`` (:func:`drift_std`). :func:`measurement_drift` measures it on runs.
2. **Slowly varying references** (section 1.4): "Very often, a controller which works well on fast varying desired
   trajectory, does not perform well on slowly varying reference signal", and the thesis asks "How to make the
   controller more robust about both slowly and fast varying desired trajectories" (lines 348, 342). No slow run is
   shown. :func:`slow_reading` is reading R* with a smaller ``Vmax`` on all three tests; :func:`slow_table` runs
   them over seeds, and :func:`main` writes ``course_lib/data/stc/slow_table.csv``.

Angles in rad, times in s.
"""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from course_lib.theses.son_stc import READINGS, SEED_TABLE_PATH, seed_table, write_seed_table

__all__ = ["SLOW_SPEEDS", "SLOW_SEEDS", "SLOW_TABLE_PATH", "drift_std", "measurement_drift", "slow_reading",
           "slow_table", "main"]

#: Vmax [rad/s] of the slow-reference runs: Son's Test1 value, then 4, 20 and 100 times slower.
SLOW_SPEEDS = (2.0, 0.5, 0.1, 0.02)
#: Noise seeds of the committed table.
SLOW_SEEDS = tuple(range(20))
#: The committed table (same columns as ``seed_table.csv``).
SLOW_TABLE_PATH = SEED_TABLE_PATH.parent / "slow_table.csv"


def drift_std(t, noise_variance: float = 0.01, Ts: float = 0.01):
    """Standard deviation [rad] of the trapezoid integral of white velocity noise after ``t`` seconds.

    ``Theta_m(k) - Theta(k)`` collects ``Ts/2 (n_0 + 2 n_1 + ... + 2 n_(k-1) + n_k)`` of the noise samples
    ``n_i ~ N(0, noise_variance)``, of variance ``noise_variance Ts^2 (k - 1/2)``, about ``noise_variance Ts t``.
    """
    t = np.asarray(t, dtype=float)
    if noise_variance < 0 or not Ts > 0:
        raise ValueError(f"noise_variance must be >= 0 and Ts > 0; got {noise_variance!r}, {Ts!r}")
    k = np.round(t / Ts)
    return np.sqrt(noise_variance * Ts**2 * np.maximum(k - 0.5, 0.0))


def measurement_drift(runs):
    """``Theta_m - Theta`` [rad] of several bounded runs of equal length, shape (runs, K, n), and their times (K,)."""
    runs = list(runs)
    if not runs:
        raise ValueError("measurement_drift needs at least one run")
    bad = [i for i, r in enumerate(runs) if not r.bounded]
    if bad:
        raise ValueError(f"runs {bad} diverged; the drift is only defined over bounded runs")
    K = min(len(r.t) for r in runs)
    return np.stack([r.q_m[:K] - r.q[:K] for r in runs]), np.asarray(runs[0].t[:K])


def slow_reading(vmax: float):
    """Reading R* with ``Vmax = vmax`` [rad/s] on Tests 1, 2 and 3 (frequency, start, payload and all else as R*)."""
    v = float(vmax)
    if not v >= 0:
        raise ValueError(f"vmax must be >= 0 rad/s; got {vmax!r}")
    return READINGS["R*"].replace(name=f"R* Vmax {v:g}", vmax=(v, v, v))


def slow_table(speeds=SLOW_SPEEDS, tests=(1, 2, 3), seeds=SLOW_SEEDS, *, robot=None):
    """Rows of :func:`course_lib.theses.son_stc.seed_table` for :func:`slow_reading` of every speed."""
    rows = []
    for v in speeds:
        rows += seed_table(slow_reading(v), tests, seeds, robot=robot)
    return rows


def main(argv=None) -> Path:
    """Regenerate ``course_lib/data/stc/slow_table.csv`` (or ``--out PATH``); about two minutes on one core."""
    parser = argparse.ArgumentParser(description=main.__doc__)
    parser.add_argument("--out", type=Path, default=SLOW_TABLE_PATH)
    parser.add_argument("--seeds", type=int, default=len(SLOW_SEEDS), help="noise seeds 0..N-1")
    args = parser.parse_args(argv)
    rows = slow_table(seeds=range(args.seeds))
    write_seed_table(rows, args.out)
    print(f"wrote {len(rows)} rows to {args.out}")
    return args.out


if __name__ == "__main__":
    main()
