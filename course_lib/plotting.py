"""Matplotlib plots of simulation results (the only plotting the notebooks need; matplotlib only).

Every function draws on a given ``ax`` (or a new figure, laid out so that no label is cut) and returns the axes,
so notebooks can compose panels.  Units on every axis label, a legend on every
plot of several curves.  :func:`describe_time` and :func:`describe_value` turn a
missing result (``nan``, ``inf``) into words, so that none reaches a student.

Examples
--------
>>> describe_time(1.234, missing="did not settle within 5 s")
'1.23 s'
>>> describe_time(float("nan"), missing="did not settle within 5 s")
'did not settle within 5 s'
"""
from __future__ import annotations

import numpy as np

__all__ = ["plot_joints", "plot_joint_errors", "plot_energy", "plot_convergence", "plot_separation", "describe_time",
           "describe_value"]


def describe_value(value, missing: str, fmt: str = ".3g", unit: str = "") -> str:
    """``value`` formatted with ``fmt`` and ``unit`` when it is a finite number, else the words ``missing``.

    ``missing`` says what happened instead, e.g. ``"did not settle within 5 s"`` or
    ``"bounded for the whole run"``; ``None`` counts as missing too.
    """
    if not isinstance(missing, str) or not missing:
        raise ValueError(f"missing must be a non-empty text saying what happened instead, got {missing!r}")
    try:
        x = float(value)
    except (TypeError, ValueError):
        return missing
    if not np.isfinite(x):
        return missing
    return f"{x:{fmt}}" + (f" {unit}" if unit else "")


def describe_time(value, missing: str, fmt: str = ".2f") -> str:
    """A time in seconds (``"1.23 s"``), or ``missing`` when there is none (``nan``, ``inf``, ``None``)."""
    return describe_value(value, missing, fmt=fmt, unit="s")


def _axes(ax):
    """``ax``, or the axes of a new figure laid out so that its labels stay whole (constrained layout)."""
    if ax is None:
        import matplotlib.pyplot as plt
        _, ax = plt.subplots(figsize=(7, 3.2), layout="constrained")
    return ax


def plot_joints(result, ax=None, joints=None, title=None):
    """Joint angles ``q_j(t)`` [rad] of a :class:`course_lib.simulate.SimulationResult`."""
    ax = _axes(ax)
    joints = range(result.q.shape[1]) if joints is None else joints
    for j in joints:
        ax.plot(result.t, result.q[:, j], label=f"q{j + 1}")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("q [rad]")
    ax.legend(loc="best", ncol=3, fontsize="small")
    if title:
        ax.set_title(title)
    return ax


def plot_joint_errors(t, error, ax=None, title=None, ylabel="q - q_ref [rad]"):
    """Per-joint errors ``error[:, j]`` against time ``t`` [s], one labelled curve per joint (e1..en)."""
    ax = _axes(ax)
    error = np.asarray(error, dtype=float)
    if error.ndim != 2 or error.shape[0] != np.size(t):
        raise ValueError(f"error must have shape ({np.size(t)}, n) to match t, got shape {error.shape}")
    for j in range(error.shape[1]):
        ax.plot(t, error[:, j], label=f"joint {j + 1}")
    ax.set_xlabel("t [s]")
    ax.set_ylabel(ylabel)
    ax.legend(loc="best", ncol=3, fontsize="small")
    if title:
        ax.set_title(title)
    return ax


def plot_energy(result, ax=None, title=None):
    """Kinetic, potential and total energy [J] against time."""
    ax = _axes(ax)
    ax.plot(result.t, result.kinetic, label="K")
    ax.plot(result.t, result.potential, label="P")
    ax.plot(result.t, result.energy, "k", lw=1.5, label="K + P")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("energy [J]")
    ax.legend(loc="best", fontsize="small")
    if title:
        ax.set_title(title)
    return ax


def plot_convergence(x, errors, ax=None, label=None, xlabel="step dt [s]", ylabel="max |E - E0| / E0"):
    """Log-log plot of errors against step (or tolerance), labelled with the fitted slope; returns the axes."""
    from .integrators import observed_order

    ax = _axes(ax)
    slope = observed_order(x, errors)
    ax.loglog(x, errors, "o-", label=f"{label}: slope {slope:.2f}" if label else f"slope {slope:.2f}")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.legend(loc="best", fontsize="small")
    return ax


def plot_separation(t, distance, ax=None, label=None, rate=None, t0=0.0):
    """``|dq(t)|`` [rad] on a log scale; with ``rate`` [1/s], a reference line ``~ exp(rate (t - t0))``."""
    ax = _axes(ax)
    d = np.asarray(distance, dtype=float)
    ax.semilogy(t, np.where(d > 0, d, np.nan), label=label)
    if rate is not None:
        pos = d[(np.asarray(t) >= t0) & (d > 0)]
        if pos.size:
            ax.semilogy(t, pos[0] * np.exp(rate * (np.asarray(t) - t0)), "k--", lw=1,
                        label=f"exp({rate:.2f} t)")
        ax.set_ylim(max(np.nanmin(np.where(d > 0, d, np.nan)) / 10, 1e-18), 10 * np.nanmax(d))
    ax.set_xlabel("t [s]")
    ax.set_ylabel("|dq| [rad]")
    ax.legend(loc="best", fontsize="small")
    return ax
