"""Son (1993) section 6.2: where in the sinusoid is the tracking error largest?

Son writes: "joint position tracking error is shown to have increased more at top and bottom of sinusoidal
function used for desired velocity profile. That is, a higher desired joint acceleration introduced a larger
position tracking error" (OCR text of the thesis, line 1619). For his desired velocity
``v_d = V0 + Vmax sin(2 pi f t)`` the two sentences point to opposite places: at the top and bottom of the
velocity, ``|v_d|`` is largest and the desired acceleration ``a_d = 2 pi f Vmax cos(2 pi f t)`` is zero; the
acceleration is largest where the velocity crosses zero. The data can support one reading, not both.

:func:`error_at_extremes` compares the mean measured position error ``|Theta_m - Theta_d|`` (what his figures plot)
over the samples near the velocity extremes (``|sin| >= threshold``) with that over the samples near the
acceleration extremes (``|cos| >= threshold``). :func:`phase_profile` folds the error over the phase of the
sinusoid for a figure. Both take a :class:`course_lib.theses.son_stc.SonRun`. Angles in rad, times in s.
"""
from __future__ import annotations

import math

import numpy as np

__all__ = ["error_at_extremes", "phase_profile"]


def _valid(run, skip):
    t = np.asarray(run.t, dtype=float)
    K = len(t)
    if not run.bounded and math.isfinite(run.t_div):
        K = int(np.searchsorted(t, run.t_div))
    keep = np.zeros(len(t), dtype=bool)
    keep[:K] = t[:K] >= skip
    return t, keep


def _error(run, joints):
    e = np.abs(np.asarray(run.e_m, dtype=float))
    if joints is not None:
        e = e[:, list(joints)]
    return e.mean(axis=1)


def error_at_extremes(run, *, joints=None, threshold: float = 0.9, skip: float = 1.0) -> dict:
    """Mean ``|Theta_m - Theta_d|`` [rad] near the velocity extremes and near the acceleration extremes.

    Parameters
    ----------
    run : SonRun
        A run of :func:`course_lib.theses.son_stc.run_son_test` (only samples before ``t_div`` count).
    joints : sequence of int, optional
        0-based joints to average over (default all).
    threshold : float
        ``|sin(2 pi f t)| >= threshold`` selects "top and bottom" of the velocity, ``|cos| >= threshold``
        the largest desired acceleration; in (0, 1).
    skip : float
        Leave out the first ``skip`` seconds (the estimator's start-up) [s].

    Returns
    -------
    dict
        ``e_top``, ``e_acc`` [rad], ``ratio = e_top / e_acc`` (> 1: larger error at the velocity extremes,
        Son's first sentence; < 1: at the acceleration extremes, his second), ``n_top``, ``n_acc`` (samples;
        ``nan`` values when a set is empty, e.g. a 20-s run at 0.008 Hz never reaches the velocity top).
    """
    if not 0 < threshold < 1:
        raise ValueError(f"threshold must be in (0, 1); got {threshold!r}")
    t, keep = _valid(run, skip)
    phase = 2 * np.pi * run.reading.freq_hz * t
    top = keep & (np.abs(np.sin(phase)) >= threshold)
    acc = keep & (np.abs(np.cos(phase)) >= threshold)
    e = _error(run, joints)
    e_top = float(e[top].mean()) if top.any() else float("nan")
    e_acc = float(e[acc].mean()) if acc.any() else float("nan")
    return {"e_top": e_top, "e_acc": e_acc, "ratio": e_top / e_acc if acc.any() and top.any() else float("nan"),
            "n_top": int(top.sum()), "n_acc": int(acc.sum())}


def phase_profile(run, bins: int = 24, *, joints=None, skip: float = 1.0):
    """Mean ``|Theta_m - Theta_d|`` [rad] in ``bins`` bins of the phase ``2 pi f t mod 2 pi``.

    Returns
    -------
    (centres, mean, count) : arrays (bins,)
        Bin centres [rad], mean error per bin (``nan`` if empty), samples per bin.
    """
    if int(bins) < 2:
        raise ValueError(f"bins must be >= 2; got {bins!r}")
    t, keep = _valid(run, skip)
    phase = np.mod(2 * np.pi * run.reading.freq_hz * t, 2 * np.pi)[keep]
    e = _error(run, joints)[keep]
    edges = np.linspace(0, 2 * np.pi, int(bins) + 1)
    idx = np.clip(np.digitize(phase, edges) - 1, 0, int(bins) - 1)
    count = np.bincount(idx, minlength=int(bins))
    total = np.bincount(idx, weights=e, minlength=int(bins))
    with np.errstate(invalid="ignore"):
        mean = np.where(count > 0, total / np.maximum(count, 1), np.nan)
    return 0.5 * (edges[1:] + edges[:-1]), mean, count
