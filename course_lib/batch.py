"""Many initial states at once: fixed-step RK4 on the batched dynamics (sensitivity and chaos sweeps).

:func:`simulate_batch` integrates ``N`` starts of one arm side by side with a reference trajectory
and keeps final states, a divergence measure and optional snapshots (:class:`BatchResult`); every
row evolves independently, so a row equals :func:`course_lib.simulate.simulate` with
``method="rk4"`` and the same step to round-off.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .integrators import rk4_step
from .plant import Plant, Progress, check_positive, check_vector

__all__ = ["BatchResult", "simulate_batch"]


@dataclass(frozen=True)
class BatchResult:
    """The outcome of :func:`simulate_batch` for ``N`` starts of an ``n``-joint arm.

    Attributes
    ----------
    q0, qd0 : ndarray (N, n)
        Initial states.
    q, qd : ndarray (N, n)
        Final states at ``t_final`` [rad, rad/s] (NaN where a start blew up).
    divergence : ndarray (N,)
        ``max_t max_j |q_j(t) - q_ref,j(t)|`` [rad] over the steps, the
        reference trajectory run side by side with the same integrator.
    t_diverge : ndarray (N,)
        First step time [s] with ``max_j |q_j - q_ref,j| > threshold`` (NaN if never).
    energy0, energy : ndarray (N,)
        Total energy at the start and at the end [J].
    t_saved, q_saved : ndarray (S,), (S, N, n)
        Snapshots every ``save_every`` steps (empty when not asked for).
    t_final, dt, threshold : float
    nfev : int
        Forward-dynamics evaluations per start (4 per RK4 step).
    """

    q0: np.ndarray
    qd0: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    divergence: np.ndarray
    t_diverge: np.ndarray
    energy0: np.ndarray
    energy: np.ndarray
    t_saved: np.ndarray
    q_saved: np.ndarray
    t_final: float
    dt: float
    threshold: float
    nfev: int


def simulate_batch(robot, Q0, QD0, t_final, dt, torque=None, *, reference=None, threshold=0.5,
                   save_every=None, chunk_size=2048, dynamics=None, progress=False) -> BatchResult:
    """Integrate ``N`` initial states at once with fixed-step RK4 on the batched dynamics.

    Parameters
    ----------
    robot : Robot or Model
    Q0, QD0 : array_like (N, n) or (n,)
        Initial angles [rad] and rates [rad/s]; a single row broadcasts.
    t_final, dt : float
        Duration and step [s]; ``t_final / dt`` is rounded to a whole number of steps.
    torque : None, array (n,), or callable ``f(t, Q, QD) -> (M, n)``
        Applied torque [N m]; a function receives a chunk of ``M`` states (the
        last row is the reference trajectory) and must treat rows independently.
    reference : (q_ref0, qd_ref0), optional
        Start of the reference trajectory for ``divergence``; default the first start.
    threshold : float
        Divergence threshold [rad] for ``t_diverge``.
    save_every : int, optional
        Keep ``q`` every this many steps (memory ``S N n`` floats).
    chunk_size : int
        Starts integrated together; bounds the memory of the batched dynamics.
    dynamics : object, optional
        As in :func:`simulate` (must accept batches).
    progress : bool
        Text progress bar.

    Returns
    -------
    BatchResult

    Notes
    -----
    Every row evolves independently, so the result equals :func:`simulate`
    with ``method="rk4"`` and the same ``dt`` to round-off.
    """
    plant = Plant(robot, dynamics)
    model = plant.model
    n = model.n
    Q0 = np.atleast_2d(np.asarray(Q0, dtype=float))
    QD0 = np.atleast_2d(np.asarray(QD0, dtype=float))
    for name, A in (("Q0", Q0), ("QD0", QD0)):
        if A.ndim != 2 or A.shape[1] != n or not np.all(np.isfinite(A)):
            raise ValueError(f"{name} must be finite with shape (N, {n}); got shape {A.shape}")
    N = max(Q0.shape[0], QD0.shape[0])
    if Q0.shape[0] not in (1, N) or QD0.shape[0] not in (1, N):
        raise ValueError(f"Q0 has {Q0.shape[0]} rows and QD0 {QD0.shape[0]}; they must match or be 1")
    Q0 = np.broadcast_to(Q0, (N, n)).copy()
    QD0 = np.broadcast_to(QD0, (N, n)).copy()
    t_final = check_positive(t_final, "t_final")
    dt = check_positive(dt, "dt")
    nsteps = max(1, int(round(t_final / dt)))
    h = t_final / nsteps
    chunk_size = int(chunk_size)
    if chunk_size < 1:
        raise ValueError(f"chunk_size must be >= 1; got {chunk_size!r}")
    if save_every is not None and int(save_every) < 1:
        raise ValueError(f"save_every must be a positive integer; got {save_every!r}")
    if reference is None:
        ref_q0, ref_qd0 = Q0[0], QD0[0]
    else:
        ref_q0, ref_qd0 = check_vector(reference[0], n, "reference q0"), check_vector(reference[1], n, "reference qd0")
    if torque is None:
        tau_of = lambda t, Q, QD, rows: np.zeros_like(Q)  # noqa: E731
    elif callable(torque):
        def tau_of(t, Q, QD, rows):
            tau = np.asarray(torque(t, Q, QD), dtype=float)
            if tau.shape != Q.shape:
                raise ValueError(f"torque: the function returned shape {tau.shape}; expected {Q.shape}")
            return tau
    else:
        c = np.asarray(torque, dtype=float)
        if c.shape == (n,):
            tau_of = lambda t, Q, QD, rows: np.broadcast_to(c, Q.shape)  # noqa: E731
        else:
            raise ValueError(f"torque must be None, shape ({n},) or a function f(t, Q, QD); got shape {c.shape}")

    Qf = np.empty((N, n))
    QDf = np.empty((N, n))
    div = np.zeros(N)
    tdiv = np.full(N, np.nan)
    n_saved = (nsteps // int(save_every) + 1) if save_every else 0
    q_saved = np.empty((n_saved, N, n)) if save_every else np.zeros((0, N, n))
    t_saved = (np.arange(n_saved) * int(save_every) * h) if save_every else np.zeros(0)
    nfev = 0
    bar = Progress(progress, nsteps * math.ceil(N / chunk_size), "simulate_batch")
    done = 0
    for start in range(0, N, chunk_size):
        rows = slice(start, min(start + chunk_size, N))
        # the reference rides along as the last row of every chunk
        q = np.vstack([Q0[rows], ref_q0])
        qd = np.vstack([QD0[rows], ref_qd0])
        m = q.shape[0] - 1
        def accel(t, Q, QD):
            return plant.forward_dynamics(Q, QD, tau_of(t, Q, QD, None))

        if save_every:
            q_saved[0, rows] = q[:m]
        with np.errstate(all="ignore"):
            for k in range(nsteps):
                q, qd, nf = rk4_step(accel, k * h, q, qd, h)
                if start == 0:
                    nfev += nf
                d = np.max(np.abs(q[:m] - q[m]), axis=1)
                d = np.where(np.isfinite(d), d, np.inf)
                newly = np.isnan(tdiv[rows]) & (d > threshold)
                if np.any(newly):
                    sub = tdiv[rows]
                    sub[newly] = (k + 1) * h
                    tdiv[rows] = sub
                div[rows] = np.maximum(div[rows], d)
                if save_every and (k + 1) % int(save_every) == 0:
                    q_saved[(k + 1) // int(save_every), rows] = q[:m]
                done += 1
                bar.update(done)
        Qf[rows] = q[:m]
        QDf[rows] = qd[:m]
    bar.close()
    E0 = model.total_energy(Q0, QD0)
    finite = np.all(np.isfinite(Qf), axis=1) & np.all(np.isfinite(QDf), axis=1)
    E = np.full(N, np.nan)
    if np.any(finite):
        E[finite] = model.total_energy(Qf[finite], QDf[finite])
    return BatchResult(q0=Q0, qd0=QD0, q=Qf, qd=QDf, divergence=div, t_diverge=tdiv, energy0=E0, energy=E,
                       t_saved=t_saved, q_saved=q_saved, t_final=t_final, dt=h, threshold=float(threshold),
                       nfev=nfev)
