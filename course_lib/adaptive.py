"""Adaptive control: recursive least squares and Son's (1993) SIMO self-tuning controller.

* :func:`rls_update` / :class:`RecursiveLeastSquares`: exponentially weighted
  recursive least squares (Son eq 4.8-4.9 = 5.15-5.16), batched over independent
  estimators.
* :func:`simo_control_law`: the one-step quadratic-cost law (Son eq 4.35 = 5.17),
  ``U = [R + B0' Q B0]^-1 B0' Q w``, for any input matrix ``B0``.
* :class:`SelfTuningController`: the explicit self-tuning controller Son simulated
  on the PUMA 600 (section 5.2): per-joint ARX models in the *measured* joint
  velocity (eq 5.7-5.14), RLS with forgetting factor 0.99, law 5.17 with
  ``Q, rho, R`` of eq 5.18-5.20, noisy velocity measurement (5.4) and the
  trapezoid position (5.5), sampled every ``Ts = 0.01 s``; optionally the
  nominal precompensation ``U_n = C(q_d, qd_d) + G(q_d)`` of eq 5.21-5.22 and the
  robust variants below.  It follows the controller protocol of
  :func:`course_lib.simulate.simulate` (``dt = Ts``, explicit state).
* :func:`run_son_test`: Son's Test 1, 2, 3 on the six-joint PUMA 600 under a
  documented :class:`SonReading` of the thesis's gaps; :func:`seed_table` over seeds.

The thesis leaves many choices open (guide ``son1993.md`` A1-A19,
``stc-feasibility.md``); every one is a parameter here, and the defaults are the
reading R* that reproduces the thesis's claims (see :class:`SonReading`).

Deviations from the thesis's text, all documented where they occur:
``R = B0'B0`` (printed ``B0'B0'``); ``Theta_m(k+1)`` predicted as
``Theta_m(k) + Ts Thetadot_m(k)`` (unavailable at sample k); a guard
``|b_ii| >= 1e-6 b_nom,i`` against division by zero; the input scaled by the
nominal ``b_nom`` inside the estimator (equivalent to a scaled covariance).
"""
from __future__ import annotations

import dataclasses
import math
import time as _time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

import numpy as np

from . import dynamics as _dyn
from .resources import data_path
from .trajectories import SinusoidalVelocity, as_trajectory

__all__ = ["rls_update", "RecursiveLeastSquares", "simo_control_law", "decoupled_control_law",
           "STCState", "SelfTuningController", "SonReading", "READINGS", "READY", "SonRun",
           "run_son_test", "run_son_baseline", "son_reference", "son_controller", "seed_table",
           "write_seed_table", "read_seed_table", "summarize", "TABLE_READINGS", "SEED_TABLE_PATH", "SON_Q", "SON_RHO"]

#: Son eq 5.18: Q = diag(10, 10, 10, 3.5, 3.5, 3.5).
SON_Q = (10.0, 10.0, 10.0, 3.5, 3.5, 3.5)
#: Son eq 5.19: rho = diag(5.5, 5.5, 5.5, 6.5, 6.5, 6.5) [1/s].
SON_RHO = (5.5, 5.5, 5.5, 6.5, 6.5, 6.5)
#: A PUMA working posture (0, -90, 0, 0, 90, 0) deg: upper arm vertical, forearm horizontal, wrist pitched.
READY = (0.0, -math.pi / 2, 0.0, 0.0, math.pi / 2, 0.0)


# ----------------------------------------------------------------------------------------------
# Recursive least squares
# ----------------------------------------------------------------------------------------------

def rls_update(theta, P, phi, y, forgetting):
    """One step of exponentially weighted RLS for ``m`` independent estimators (Son eq 5.15-5.16).

    ``e = y - theta' phi``;  ``L = P phi / (gamma + phi' P phi)``  (``= P(k) phi``);
    ``theta <- theta + L e``;  ``P <- (P - P phi phi' P / (gamma + phi' P phi)) / gamma``.

    Parameters
    ----------
    theta : ndarray (m, p)
        Estimates before the step.
    P : ndarray (m, p, p)
        Covariances before the step (symmetric positive definite).
    phi : ndarray (m, p)
        Regressors ``phi(k-1)``.
    y : ndarray (m,)
        Outputs ``y(k)``.
    forgetting : float or ndarray (m,)
        Forgetting factor ``gamma`` in ``(0, 1]`` (Son: 0.99).

    Returns
    -------
    theta, P : ndarray (m, p), (m, p, p)
        Updated estimates and covariances (new arrays).
    err : ndarray (m,)
        Prediction errors ``y - theta' phi`` before the update.
    """
    gam = np.reshape(np.asarray(forgetting, dtype=float), (-1, 1, 1))
    Pphi = P @ phi[:, :, None]                                  # (m, p, 1)
    denom = gam + phi[:, None, :] @ Pphi                        # (m, 1, 1)
    err = y - (theta[:, None, :] @ phi[:, :, None])[:, 0, 0]
    theta = theta + (Pphi * (err[:, None, None] / denom))[:, :, 0]
    P = (P - Pphi @ np.swapaxes(Pphi, 1, 2) / denom) / gam
    P = 0.5 * (P + np.swapaxes(P, 1, 2))
    return theta, P, err


class RecursiveLeastSquares:
    """A single RLS estimator ``y(k) = theta' phi(k-1) + e(k)`` (Son eq 4.6-4.9) with its state.

    Parameters
    ----------
    theta0 : array_like (p,)
        Initial estimate.
    P0 : float, array_like (p,) or (p, p)
        Initial covariance (a scalar or vector means a diagonal).
    forgetting : float
        ``gamma`` in ``(0, 1]``; 1 = ordinary least squares.

    Examples
    --------
    >>> import numpy as np
    >>> rng = np.random.default_rng(0)
    >>> est = RecursiveLeastSquares(np.zeros(2), 1e3, forgetting=1.0)
    >>> for _ in range(200):
    ...     phi = rng.standard_normal(2)
    ...     _ = est.update(phi, phi @ [0.5, -2.0])
    >>> print(np.round(est.theta, 6))
    [ 0.5 -2. ]
    """

    def __init__(self, theta0, P0, forgetting=1.0):
        theta0 = np.array(theta0, dtype=float).ravel()
        p = theta0.size
        P0 = np.array(P0, dtype=float)
        if P0.ndim == 0:
            P0 = float(P0) * np.eye(p)
        elif P0.shape == (p,):
            P0 = np.diag(P0)
        if P0.shape != (p, p) or not np.all(np.linalg.eigvalsh(0.5 * (P0 + P0.T)) > 0):
            raise ValueError(f"P0 must be a positive scalar, vector ({p},) or SPD matrix ({p}, {p}); got {P0!r}")
        g = float(forgetting)
        if not (0 < g <= 1):
            raise ValueError(f"forgetting must be in (0, 1]; got {forgetting!r}")
        self.forgetting = g
        self.theta = theta0
        self.P = P0

    def update(self, phi, y):
        """Update with regressor ``phi`` (p,) and output ``y``; returns the prediction error before it."""
        th, P, e = rls_update(self.theta[None], self.P[None], np.asarray(phi, float)[None],
                              np.atleast_1d(float(y)), self.forgetting)
        self.theta, self.P = th[0], P[0]
        return float(e[0])


# ----------------------------------------------------------------------------------------------
# Control law
# ----------------------------------------------------------------------------------------------

def simo_control_law(B0, Q, R, w):
    """Son eq 5.17 (= 4.35 with ``n = 1``): ``U = [R + B0' Q B0]^-1 B0' Q w``.

    Minimises ``||B0 U - w||_Q^2 + ||U||_R^2`` for the one-step prediction
    ``Thetadot(k+1) = A1 Thetadot(k) + B0 U(k) + G``, where
    ``w = Thetadot_d(k+1) - A1 Thetadot_m(k) - G + rho [Theta_d(k+1) - Theta_m(k+1)]``.

    Parameters
    ----------
    B0 : ndarray (m, m)
        Estimated input matrix [rad/s per N m].
    Q, R : ndarray (m, m)
        Weights.
    w : ndarray (m,)
        Target velocity increment [rad/s].
    """
    BtQ = B0.T @ Q
    try:
        return np.linalg.solve(R + BtQ @ B0, BtQ @ w)
    except np.linalg.LinAlgError:        # singular estimate: the minimum-norm minimiser
        return np.linalg.lstsq(R + BtQ @ B0, BtQ @ w, rcond=None)[0]


def decoupled_control_law(b, q_weight, w):
    """The law 5.17 for diagonal ``B0 = diag(b)``, ``Q = diag(q)`` and ``R = B0' B0``.

    ``u_i = beta_i / b_i * w_i`` with ``beta_i = q_i / (1 + q_i)`` (10/11 for
    joints 1-3 and 3.5/4.5 for 4-6 with Son's Q): a scaled one-step model
    inversion.  Equal to :func:`simo_control_law` with those matrices.
    """
    q_weight = np.asarray(q_weight, dtype=float)
    return q_weight / (1.0 + q_weight) * np.asarray(w) / np.asarray(b)


# ----------------------------------------------------------------------------------------------
# The self-tuning controller
# ----------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class STCState:
    """State of :class:`SelfTuningController` before sample ``k``.

    Attributes
    ----------
    k : int
        Index of the next sample.
    q_m, qd_m : ndarray (n,)
        Measured (trapezoid) angles [rad] and measured rates [rad/s] of sample ``k - 1``.
    theta : ndarray (n, p)
        Row i: ``[a_i1..a_in, b_i (scaled), g_i]`` (diagonal) or
        ``[a_i1..a_in, b_i1..b_in (scaled), g_i]`` (full input matrix).
    P : ndarray (n, p, p)
        Covariances (scaled input units).
    phi : ndarray (n, p) or None
        Regressors ``Phi_i(k-1)`` (None before the first sample).
    u_a, u : ndarray (n,)
        Adaptive part and total torque of sample ``k - 1`` [N m].
    """

    k: int
    q_m: np.ndarray
    qd_m: np.ndarray
    theta: np.ndarray
    P: np.ndarray
    phi: Optional[np.ndarray]
    u_a: np.ndarray
    u: np.ndarray


def _diag_weights(x, n, name):
    a = np.array(x, dtype=float)
    if a.ndim == 0:
        a = np.full(n, float(a))
    if a.shape != (n,) or not np.all(np.isfinite(a)) or np.any(a < 0):
        raise ValueError(f"{name} must be a non-negative scalar or length-{n} vector; got {x!r}")
    return a


class SelfTuningController:
    """Son's (1993) SIMO explicit self-tuning controller, sampled every ``Ts`` (section 5.2).

    Per sample ``k`` (``t_k = k Ts``):

    1. measure ``Thetadot_m(k) = Thetadot(k) + N(0, sigma^2 I)`` (eq 5.4; seeded);
    2. ``Theta_m(k) = Theta_m(k-1) + Ts/2 [Thetadot_m(k-1) + Thetadot_m(k)]`` (eq 5.5), ``Theta_m(0) = q0``;
    3. RLS (eq 5.15-5.16) per joint on ``Phi_i(k-1) = [Thetadot_m(k-1); u_i(k-1); 1]``, output ``thetadot_m,i(k)``;
    4. ``U_a(k)`` from eq 5.17 with ``R = B0'B0``, the reference at ``t_{k+1}`` and
       ``Theta_m(k+1)`` predicted (see ``predictor``);
    5. optionally ``U_n(k) = C(Theta_d, Thetadot_d) + G(Theta_d)`` at ``t_k`` (eq 5.21-5.22), model without payload;
    6. apply ``U = U_a + U_n``, held for ``Ts``.

    Parameters
    ----------
    model : Robot
        The controller's nominal model (warm start and ``U_n``); never the payload plant.
    q0 : array_like (n,)
        Starting posture [rad]: ``Theta_m(0)`` and the posture of the warm start.
    reference : Trajectory
        Desired motion (e.g. :class:`course_lib.trajectories.SinusoidalVelocity`).
    Ts : float
        Sample period [s] (Son: 0.01).
    Q, rho : float or array_like (n,)
        Diagonal weights of eq 5.18-5.19 (defaults :data:`SON_Q`, :data:`SON_RHO` for six joints,
        10 and 5.5 on every joint of another arm).
    forgetting : float
        ``gamma`` (Son: 0.99).
    noise_variance : float
        ``sigma^2`` of the velocity noise [(rad/s)^2] (Son: 0.01).
    seed : int or numpy.random.SeedSequence
        Seed of ``numpy.random.default_rng``; sample k uses the k-th row of one stream.
    b_init : {"dinv", "dii"}
        ``b_ii(0) = Ts [D^-1(q0)]_ii`` (the diagonal of the thesis's own discrete
        model ``Thetadot(k+1) = Thetadot(k) + Ts D^-1 (tau - C - G)``; default) or ``Ts / D_ii(q0)``.
        This is also ``b_nom``, the scale of the input inside the estimator.
    g_init : {"nominal", "zero"}
        ``g_i(0) = -Ts [D^-1 G(q0)]_i`` or 0 (with precompensation always 0: ``U_n`` holds gravity).
    p0 : (float, float, float)
        ``P_i(0) = diag(p_a I, p_b, p_g)`` in scaled units (``p_b`` multiplies ``b_nom^2``).
    predictor : {"euler", "none"}
        ``Theta_m(k+1) = Theta_m(k) + Ts Thetadot_m(k)``, or ``Theta_m(k)``.
    precompensation : bool
        Add ``U_n`` (Son's Test 3).
    regressor : {"ua", "u"}
        Input in ``Phi``: the STC's own ``U_a`` (default, guide A7) or the total ``U``.
    input_matrix : {"diagonal", "full"}
        Son's SIMO assumption (``B0`` diagonal, 8 parameters per joint) or the robust
        variant estimating the full ``B0`` (13 parameters per joint, every input in every regressor).
    b_bounds : (float, float) or None
        Parameter projection: after each update clip the diagonal ``b_ii / b_nom,i``
        into ``[lo, hi]`` (robust variant; default None = no projection).
    trace_max : float or None
        Covariance limiting: scale ``P_i`` down whenever ``trace P_i`` exceeds this (robust variant).
    b_guard : float
        ``|b_ii|`` is kept above ``b_guard * b_nom,i`` in the division of the law (only a zero-division guard).
    """

    def __init__(self, model, q0, reference, *, Ts=0.01, Q=None, rho=None, forgetting=0.99,
                 noise_variance=0.01, seed=0, b_init="dinv", g_init="nominal", p0=(1.0, 1.0, 1.0),
                 predictor="euler", precompensation=False, regressor="ua", input_matrix="diagonal",
                 b_bounds=None, trace_max=None, b_guard=1e-6, impl=None):
        n = model.n
        self.model = model
        self.n = n
        self.q0 = np.array(q0, dtype=float)
        if self.q0.shape != (n,) or not np.all(np.isfinite(self.q0)):
            raise ValueError(f"q0 must be a finite vector of shape ({n},); got {q0!r}")
        self.reference = as_trajectory(reference, n, "reference")
        Ts = float(Ts)
        if not (math.isfinite(Ts) and Ts > 0):
            raise ValueError(f"Ts must be a positive sample period [s]; got {Ts!r}")
        self.dt = self.Ts = Ts
        self.stiff = False
        self.Qw = _diag_weights(SON_Q if (Q is None and n == 6) else (10.0 if Q is None else Q), n, "Q")
        self.rho = _diag_weights(SON_RHO if (rho is None and n == 6) else (5.5 if rho is None else rho), n, "rho")
        if not np.all(self.Qw > 0):
            raise ValueError(f"Q must be positive; got {Q!r}")
        g = float(forgetting)
        if not (0 < g <= 1):
            raise ValueError(f"forgetting must be in (0, 1]; got {forgetting!r}")
        self.forgetting = g
        if not (float(noise_variance) >= 0):
            raise ValueError(f"noise_variance must be >= 0 [(rad/s)^2]; got {noise_variance!r}")
        self.noise_sd = math.sqrt(float(noise_variance))
        self.seed = seed
        for name, val, allowed in (("b_init", b_init, ("dinv", "dii")), ("g_init", g_init, ("nominal", "zero")),
                                   ("predictor", predictor, ("euler", "none")), ("regressor", regressor, ("ua", "u")),
                                   ("input_matrix", input_matrix, ("diagonal", "full"))):
            if val not in allowed:
                raise ValueError(f"{name} must be one of {allowed}; got {val!r}")
        self.b_init, self.g_init, self.predictor = b_init, g_init, predictor
        self.regressor, self.input_matrix = regressor, input_matrix
        self.precompensation = bool(precompensation)
        p0 = tuple(float(v) for v in p0)
        if len(p0) != 3 or not all(v > 0 for v in p0):
            raise ValueError(f"p0 must be three positive numbers (p_a, p_b, p_g); got {p0!r}")
        self.p0 = p0
        if b_bounds is not None:
            lo, hi = (float(v) for v in b_bounds)
            if not (0 < lo < hi):
                raise ValueError(f"b_bounds must be (lo, hi) with 0 < lo < hi; got {b_bounds!r}")
            b_bounds = (lo, hi)
        self.b_bounds = b_bounds
        if trace_max is not None and not float(trace_max) > 0:
            raise ValueError(f"trace_max must be positive or None; got {trace_max!r}")
        self.trace_max = None if trace_max is None else float(trace_max)
        self.b_guard = float(b_guard)
        self.impl = impl
        # nominal discrete model at q0: Thetadot(k+1) = Thetadot(k) + Ts D^-1 (tau - C - G)
        D = _dyn.mass_matrix(model, self.q0)
        Dinv = np.linalg.inv(D)
        self.B_nominal = Ts * Dinv
        self.b_nom = Ts * np.diag(Dinv) if b_init == "dinv" else Ts / np.diag(D)
        G = _dyn.gravity_vector(model, self.q0)
        self.g_nominal = -Ts * Dinv @ G
        self._noise = np.zeros((0, n))
        self._rng = np.random.default_rng(seed)
        self._cache = (None, None)

    # -- parameters -------------------------------------------------------------------------
    @property
    def n_params(self):
        """Parameters per joint: ``n + 2`` (diagonal ``B0``: 8 for six joints) or ``2n + 1`` (full)."""
        return self._layout()[2]

    def _layout(self):
        n = self.n
        nb = 1 if self.input_matrix == "diagonal" else n
        return n, nb, n + nb + 1

    def initial_state(self):
        """The warm start ``a = I``, ``b = b_nom``, ``g`` per ``g_init``; ``P = diag(p_a, p_b, p_g)``."""
        n, nb, p = self._layout()
        theta = np.zeros((n, p))
        theta[:, :n] = np.eye(n)
        if nb == 1:
            theta[:, n] = 1.0
        else:
            theta[:, n:2 * n] = self.B_nominal / self.b_nom[None, :]
        use_g = self.g_init == "nominal" and not self.precompensation
        theta[:, -1] = self.g_nominal if use_g else 0.0
        pa, pb, pg = self.p0
        P = np.tile(np.diag(np.concatenate([np.full(n, pa), np.full(nb, pb), [pg]])), (n, 1, 1))
        z = np.zeros(n)
        return STCState(k=0, q_m=self.q0.copy(), qd_m=z, theta=theta, P=P, phi=None, u_a=z, u=z)

    def input_matrix_estimate(self, theta):
        """``B0`` [rad/s per N m] from a state's ``theta`` (n, n): diagonal or full."""
        n = self.n
        if self.input_matrix == "diagonal":
            return np.diag(theta[:, n] * self.b_nom)
        return theta[:, n:2 * n] * self.b_nom[None, :]

    # -- measurement --------------------------------------------------------------------------
    def noise(self, k):
        """Velocity noise of sample ``k`` [rad/s], shape (n,): row k of one ``default_rng(seed)`` stream."""
        while k >= len(self._noise):
            extra = self._rng.standard_normal((max(1024, len(self._noise)), self.n))
            self._noise = np.vstack([self._noise, extra])
        return self.noise_sd * self._noise[k]

    # -- one sample -------------------------------------------------------------------------
    def step(self, t, q, qd, state):
        """Everything of one sample: ``(U, U_a, U_n, new_state)``; see the class docstring."""
        key = (state, float(t))              # output() and update() of one sample share the work
        if self._cache[0] is not None and self._cache[0][0] is state and self._cache[0][1] == key[1]:
            return self._cache[1]
        n, nb, p = self._layout()
        Ts = self.Ts
        k = state.k
        with np.errstate(all="ignore"):
            qd_m = np.asarray(qd, dtype=float) + self.noise(k)
            q_m = self.q0.copy() if k == 0 else state.q_m + 0.5 * Ts * (state.qd_m + qd_m)
            theta, P = state.theta, state.P
            if state.phi is not None:
                theta, P, _ = rls_update(theta, P, state.phi, qd_m, self.forgetting)
                if self.b_bounds is not None:
                    idx = np.arange(n)
                    col = n + (0 if nb == 1 else idx)
                    theta = theta.copy()
                    theta[idx, col] = np.clip(theta[idx, col], *self.b_bounds)
                if self.trace_max is not None:
                    tr = np.trace(P, axis1=1, axis2=2)
                    over = tr > self.trace_max
                    if np.any(over):
                        P = P.copy()
                        P[over] *= (self.trace_max / tr[over])[:, None, None]
            q_d1, qd_d1, _ = self.reference.evaluate(t + Ts)
            q_pred = q_m + Ts * qd_m if self.predictor == "euler" else q_m
            A1 = theta[:, :n]
            w = qd_d1 - A1 @ qd_m - theta[:, -1] + self.rho * (q_d1 - q_pred)
            if nb == 1:
                b = theta[:, n] * self.b_nom
                floor = self.b_guard * self.b_nom
                b = np.where(np.abs(b) < floor, np.where(b < 0, -floor, floor), b)
                u_a = decoupled_control_law(b, self.Qw, w)
            else:
                B = self.input_matrix_estimate(theta)
                u_a = simo_control_law(B, np.diag(self.Qw), B.T @ B, w)
            if self.precompensation:
                q_d, qd_d, _ = self.reference.evaluate(t)
                u_n = _dyn.inverse_dynamics(self.model, q_d, qd_d, np.zeros(n), impl=self.impl)
            else:
                u_n = np.zeros(n)
            u = u_a + u_n
            u_reg = (u_a if self.regressor == "ua" else u) * self.b_nom   # scaled input u_j b_nom,j
            phi = np.empty((n, p))
            phi[:, :n] = qd_m
            if nb == 1:
                phi[:, n] = u_reg
            else:
                phi[:, n:2 * n] = u_reg
            phi[:, -1] = 1.0
        new = STCState(k=k + 1, q_m=q_m, qd_m=qd_m, theta=theta, P=P, phi=phi, u_a=u_a, u=u)
        out = (u, u_a, u_n, new)
        self._cache = (key, out)
        return out

    def output(self, t, q, qd, state):
        """Torque ``U(k)`` [N m], shape (n,), held for ``Ts``."""
        return self.step(t, q, qd, state)[0]

    def update(self, t, q, qd, state):
        """State after sample ``k`` (measurement, estimates, regressor)."""
        return self.step(t, q, qd, state)[3]

    def __repr__(self):
        return (f"SelfTuningController(Ts={self.Ts}, forgetting={self.forgetting}, input_matrix="
                f"{self.input_matrix!r}, precompensation={self.precompensation}, seed={self.seed!r})")


# ----------------------------------------------------------------------------------------------
# Son's Tests 1-3
# ----------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class SonReading:
    """One reading of what Son (1993) leaves open; the defaults are R* (``stc-feasibility.md`` row L2).

    Attributes
    ----------
    name : str
    freq_hz : float
        Desired-velocity frequency [Hz]: 0.008 (literal "0.008 (cycles/sec)") or 0.8
        (0.008 cycles per sample).  Not restated for Test 2/3: the same.
    t_final : float
        Run length [s] (not given; 20 s: 14 s after the 6-s pickup, the longest
        length for which Test 1 stays bounded in every seed tried).
    q0 : tuple of 6 float
        Starting posture [rad], ``Theta(0) = Theta_d(0) = Theta_m(0)`` (not given; default
        :data:`READY`; the least text-grounded and most consequential choice).
    vmax : tuple of 3 float
        ``Vmax`` [rad/s] of Tests 1, 2, 3 (the thesis: 2, 3.5, 3.5).
    v0 : float
        ``Initial_Velocity`` [rad/s] (not given; 0).
    payload_mass, payload_time : float
        The load of Tests 2 and 3 [kg] at link 6's centre of mass, picked up at [s] (thesis: 1 kg, 6 s).
    integrator : {"son", "rk4"}
        Plant: eq 5.2-5.3 one step per sample (thesis), or RK4 with ``substeps`` steps per sample.
    substeps : int
    b_init, g_init, p0, predictor, regressor, input_matrix, b_bounds, trace_max
        Passed to :class:`SelfTuningController`.
    Ts, forgetting, noise_variance : float
        Thesis values 0.01 s, 0.99, 0.01 (rad/s)^2.
    speed_limit : float
        "Bounded" means every true joint rate stays below this [rad/s] (and finite) for the whole run.
    good_threshold : float
        "Good" tracking: max over time of ``|Theta_m - Theta_d|`` below this [rad] on every joint
        (our threshold; the thesis gives no numbers).
    """

    name: str = "R*"
    freq_hz: float = 0.008
    t_final: float = 20.0
    q0: tuple = READY
    vmax: tuple = (2.0, 3.5, 3.5)
    v0: float = 0.0
    payload_mass: float = 1.0
    payload_time: float = 6.0
    integrator: str = "son"
    substeps: int = 5
    b_init: str = "dinv"
    g_init: str = "nominal"
    p0: tuple = (1.0, 1.0, 1.0)
    predictor: str = "euler"
    regressor: str = "ua"
    input_matrix: str = "diagonal"
    b_bounds: Optional[tuple] = None
    trace_max: Optional[float] = None
    Ts: float = 0.01
    forgetting: float = 0.99
    noise_variance: float = 0.01
    speed_limit: float = 100.0
    good_threshold: float = 0.1

    def replace(self, **changes) -> "SonReading":
        """A new reading with some fields changed."""
        return dataclasses.replace(self, **changes)


#: Named readings: R* (recommended), the literal DH-zero start, the 0.8-Hz reading, the robust variants.
READINGS = {
    "R*": SonReading(),
    "q0=0 Dii": SonReading(name="q0=0 Dii", q0=(0.0,) * 6, b_init="dii"),
    "0.8Hz T12": SonReading(name="0.8Hz T12", freq_hz=0.8, t_final=12.0),
    "R* projection": SonReading(name="R* projection", b_bounds=(0.25, 10.0)),
    "R* full B0": SonReading(name="R* full B0", input_matrix="full"),
    "R* regressor U": SonReading(name="R* regressor U", regressor="u"),
    "R* no predictor": SonReading(name="R* no predictor", predictor="none"),
    "R* no payload": SonReading(name="R* no payload", payload_mass=0.0),
    "R* projection no payload": SonReading(name="R* projection no payload", b_bounds=(0.25, 10.0), payload_mass=0.0),
}


#: Readings in the committed seed table ``data/stc/seed_table.csv`` (Tests 1-3, seeds 0-19).
TABLE_READINGS = ("R*", "q0=0 Dii", "0.8Hz T12", "R* regressor U", "R* no predictor", "R* projection",
                  "R* full B0", "R* no payload", "R* projection no payload")


#: The committed seed table (``python -m course_lib regenerate stc`` rewrites it).
SEED_TABLE_PATH = data_path("stc", "seed_table.csv")


def _reading(reading):
    if isinstance(reading, SonReading):
        return reading
    try:
        return READINGS[reading]
    except KeyError:
        raise ValueError(f"reading must be a SonReading or one of {sorted(READINGS)}; got {reading!r}") from None


@dataclass(frozen=True)
class SonRun:
    """One run of :func:`run_son_test`; arrays have the sample index on axis 0 (``t_k = k Ts``).

    Attributes
    ----------
    test, seed : int
    reading : SonReading
    t : ndarray (K,)
        Sample instants [s].
    q, qd : ndarray (K, n)
        True angles [rad] and rates [rad/s] at the samples.
    q_m, qd_m : ndarray (K, n)
        Measured (trapezoid) angles and measured rates.
    q_d, qd_d : ndarray (K, n)
        Desired angles and rates.
    u, u_a : ndarray (K, n)
        Applied torque and its adaptive part [N m].
    b : ndarray (K, n)
        Estimated ``b_ii`` after sample k [rad/s per N m] (diagonal of ``B0``).
    theta : ndarray (K, n, p)
        All estimates after sample k (input entries scaled by ``b_nom``).
    bounded : bool
        Finite and ``|qd| <= speed_limit`` for the whole run.
    t_div : float
        First time the run left the bound [s] (nan if bounded).
    wall_time : float
        Seconds of the simulation.
    result : SimulationResult
    """

    test: int
    seed: int
    reading: SonReading
    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    q_m: np.ndarray
    qd_m: np.ndarray
    q_d: np.ndarray
    qd_d: np.ndarray
    u: np.ndarray
    u_a: np.ndarray
    b: np.ndarray
    theta: np.ndarray
    bounded: bool
    t_div: float
    wall_time: float
    result: object = field(repr=False, default=None)

    @property
    def e_m(self):
        """Measured position error ``Theta_m - Theta_d`` [rad] (what Son plots), (K, n)."""
        return self.q_m - self.q_d

    @property
    def e_true(self):
        """True position error ``Theta - Theta_d`` [rad] (includes the trapezoid's noise random walk)."""
        return self.q - self.q_d

    def metrics(self):
        """RMS and max |error| per joint [rad], measured and true, up to ``t_div`` for a diverged run."""
        K = len(self.t)
        if not self.bounded and math.isfinite(self.t_div):
            K = int(np.searchsorted(self.t, self.t_div))
        em, et = self.e_m[:K], self.e_true[:K]
        with np.errstate(all="ignore"):
            out = {"rms_m": np.sqrt(np.mean(em ** 2, axis=0)), "max_m": np.max(np.abs(em), axis=0),
                   "rms_t": np.sqrt(np.mean(et ** 2, axis=0)), "max_t": np.max(np.abs(et), axis=0)}
        out["good"] = bool(self.bounded and np.all(out["max_m"] < self.reading.good_threshold))
        return out


def son_reference(test, reading="R*"):
    """The desired trajectory of Test 1, 2 or 3: :class:`SinusoidalVelocity` from ``q0`` on every joint."""
    r = _reading(reading)
    if test not in (1, 2, 3):
        raise ValueError(f"test must be 1, 2 or 3; got {test!r}")
    return SinusoidalVelocity(r.q0, r.vmax[test - 1], r.freq_hz, v0=r.v0)


def son_controller(test, seed=0, reading="R*", model=None):
    """The :class:`SelfTuningController` of Test 1, 2 or 3 under a reading (``model`` default puma600)."""
    from .robot import load_robot
    r = _reading(reading)
    model = load_robot("puma600") if model is None else model
    return SelfTuningController(
        model, r.q0, son_reference(test, r), Ts=r.Ts, forgetting=r.forgetting, noise_variance=r.noise_variance,
        seed=seed, b_init=r.b_init, g_init=r.g_init, p0=r.p0, predictor=r.predictor,
        precompensation=(test == 3), regressor=r.regressor, input_matrix=r.input_matrix,
        b_bounds=r.b_bounds, trace_max=r.trace_max)


def run_son_test(test=1, seed=0, reading="R*", *, robot=None, dynamics=None):
    """Run Son's Test 1, 2 or 3 on the six-joint PUMA 600 with :func:`course_lib.simulate.simulate`.

    Test 1: ``Vmax = 2 rad/s``, no payload.  Test 2: ``Vmax = 3.5 rad/s``, a 1 kg point
    mass at link 6's centre of mass from 6 s (``robot.with_payload``, a plant change the
    controller does not know).  Test 3: Test 2 plus ``U_n = C(q_d, qd_d) + G(q_d)``.
    The plant is integrated with eq 5.2-5.3 (``method="son"``, one step per sample) or RK4.

    Parameters
    ----------
    test : {1, 2, 3}
    seed : int
        Seed of the measurement noise.
    reading : SonReading or str
        A reading or a key of :data:`READINGS` (default ``"R*"``).
    robot : Robot, optional
        Plant and nominal model (default ``load_robot("puma600")``).
    dynamics : module, optional
        Passed to ``simulate`` (e.g. a generated dynamics module).

    Returns
    -------
    SonRun

    Examples
    --------
    >>> run = run_son_test(1, seed=0, reading=READINGS["R*"].replace(t_final=2.0))
    >>> run.bounded, run.q.shape
    (True, (200, 6))
    """
    from .robot import load_robot
    from .simulate import simulate
    r = _reading(reading)
    robot = load_robot("puma600") if robot is None else robot
    ctrl = son_controller(test, seed, r, model=robot)
    changes = []
    if test in (2, 3) and r.payload_mass > 0 and r.payload_time < r.t_final:
        changes = [(r.payload_time, robot.with_payload(r.payload_mass))]
    if r.integrator == "son":
        method, dt = "son", r.Ts
    elif r.integrator == "rk4":
        method, dt = "rk4", r.Ts / int(r.substeps)
    else:
        raise ValueError(f"integrator must be 'son' or 'rk4'; got {r.integrator!r}")
    wall0 = _time.perf_counter()
    res = simulate(robot, r.q0, np.zeros(robot.n), r.t_final, torque=ctrl, method=method, dt=dt,
                   plant_changes=changes, dynamics=dynamics)
    wall = _time.perf_counter() - wall0
    states = res.controller_states[1:]
    K = len(states)
    if r.integrator == "son":
        rows = np.arange(K)
    else:
        rows = np.arange(K) * int(r.substeps)
    K = min(K, int(np.sum(rows < len(res.t))))
    states, rows = states[:K], rows[:K]
    t = res.t[rows]
    q, qd = res.q[rows], res.qd[rows]
    q_d, qd_d, _ = ctrl.reference.evaluate(t)
    q_m = np.array([s.q_m for s in states]).reshape(K, -1)
    qd_m = np.array([s.qd_m for s in states]).reshape(K, -1)
    u = np.array([s.u for s in states]).reshape(K, -1)
    u_a = np.array([s.u_a for s in states]).reshape(K, -1)
    theta = np.array([s.theta for s in states]).reshape(K, robot.n, -1)
    b = theta[:, np.arange(robot.n), robot.n + (np.arange(robot.n) if r.input_matrix == "full" else 0)] * ctrl.b_nom
    with np.errstate(invalid="ignore"):
        speed = np.max(np.abs(res.qd), axis=1)
    bad = np.nonzero(~(speed <= r.speed_limit))[0]
    if bad.size:
        bounded, t_div = False, float(res.t[bad[0]])
    elif not res.success:
        bounded, t_div = False, float(res.t_events["stop"][0]) if len(res.t_events["stop"]) else float(res.t[-1])
    else:
        bounded, t_div = True, math.nan
    return SonRun(test=test, seed=seed, reading=r, t=t, q=q, qd=qd, q_m=q_m, qd_m=qd_m, q_d=q_d, qd_d=qd_d,
                  u=u, u_a=u_a, b=b, theta=theta, bounded=bounded, t_div=t_div, wall_time=wall, result=res)


#: Columns of a seed table (per-joint columns j1..j6 follow each metric name).
TABLE_METRICS = ("rms_m", "max_m", "rms_t", "max_t")


def seed_table(reading="R*", tests=(1, 2, 3), seeds=range(20), *, robot=None):
    """Run every (test, seed) and return one row (a dict) per run.

    Each row: ``reading, test, seed, bounded, good, t_div`` and, per joint
    ``j = 1..n``, ``rms_m_j, max_m_j, rms_t_j, max_t_j`` [rad] (measured and
    true position error, up to ``t_div`` for a diverged run).
    """
    r = _reading(reading)
    rows = []
    for test in tests:
        for seed in seeds:
            run = run_son_test(test, int(seed), r, robot=robot)
            m = run.metrics()
            row = {"reading": r.name, "test": test, "seed": int(seed), "bounded": run.bounded,
                   "good": m["good"], "t_div": run.t_div}
            for name in TABLE_METRICS:
                for j, v in enumerate(m[name], start=1):
                    row[f"{name}_{j}"] = float(v)
            rows.append(row)
    return rows


def write_seed_table(rows, path):
    """Write rows of :func:`seed_table` as CSV (``%.9g``)."""
    import csv
    keys = list(rows[0])
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(keys)
        for row in rows:
            w.writerow([f"{row[k]:.9g}" if isinstance(row[k], float) else row[k] for k in keys])


def read_seed_table(path=None):
    """Read a CSV written by :func:`write_seed_table` back into rows (typed); default :data:`SEED_TABLE_PATH`."""
    path = SEED_TABLE_PATH if path is None else path
    import csv
    rows = []
    with open(path, newline="") as fh:
        for row in csv.DictReader(fh):
            out = {}
            for k, v in row.items():
                if k == "reading":
                    out[k] = v
                elif k in ("test", "seed"):
                    out[k] = int(v)
                elif k in ("bounded", "good"):
                    out[k] = v == "True"
                else:
                    out[k] = float(v)
            rows.append(out)
    return rows


def summarize(rows, n=6):
    """Per (reading, test): runs, share bounded, share good, median t_div of the diverged runs,
    and per joint the median over *bounded* runs of each metric (nan if none is bounded)."""
    groups = {}
    for row in rows:
        groups.setdefault((row["reading"], row["test"]), []).append(row)
    out = []
    for (name, test), rs in groups.items():
        b = [r for r in rs if r["bounded"]]
        tdiv = [r["t_div"] for r in rs if not r["bounded"]]
        s = {"reading": name, "test": test, "runs": len(rs), "bounded": len(b) / len(rs),
             "good": sum(r["good"] for r in rs) / len(rs),
             "t_div_median": float(np.median(tdiv)) if tdiv else math.nan}
        for m in TABLE_METRICS:
            s[m] = np.array([np.median([r[f"{m}_{j}"] for r in b]) if b else math.nan for j in range(1, n + 1)])
            s[m + "_worst"] = np.array([max(r[f"{m}_{j}"] for r in b) if b else math.nan for j in range(1, n + 1)])
        out.append(s)
    return out


def run_son_baseline(kind, test=1, reading="R*", *, omega_n=10.0, zeta=1.0, robot=None):
    """Son's Test 1/2 trajectory under a non-adaptive controller, for comparison with the STC.

    Both controllers are sampled every ``Ts`` with the torque held and see the *true*
    state (no measurement noise), on the same plant, integrator, trajectory and payload as
    :func:`run_son_test` (Test 3 is Test 2 for these controllers: they have no ``U_n``).

    * ``"pd"``: :class:`course_lib.controllers.PDGravityCompensation` tracking the reference,
      ``Kp = omega_n^2 diag D(q0)``, ``Kd = 2 zeta omega_n diag D(q0)`` (inertia-scaled, nominal model);
    * ``"ct"``: :class:`course_lib.controllers.ComputedTorque` with ``Kp = omega_n^2``, ``Kd = 2 zeta omega_n``.

    Returns
    -------
    SonRun
        With ``q_m = q`` and ``qd_m = qd`` (exact measurement) and empty estimates.
    """
    from .controllers import ComputedTorque, PDGravityCompensation
    from .robot import load_robot
    from .simulate import simulate
    r = _reading(reading)
    robot = load_robot("puma600") if robot is None else robot
    ref = son_reference(test, r)
    if kind == "pd":
        Dd = np.diag(_dyn.mass_matrix(robot, np.array(r.q0)))
        ctrl = PDGravityCompensation(robot, omega_n ** 2 * Dd, 2 * zeta * omega_n * Dd, ref, dt=r.Ts)
    elif kind == "ct":
        ctrl = ComputedTorque(robot, omega_n ** 2, 2 * zeta * omega_n, ref, dt=r.Ts)
    else:
        raise ValueError(f"kind must be 'pd' or 'ct'; got {kind!r}")
    changes = []
    if test in (2, 3) and r.payload_mass > 0 and r.payload_time < r.t_final:
        changes = [(r.payload_time, robot.with_payload(r.payload_mass))]
    method, dt = ("son", r.Ts) if r.integrator == "son" else ("rk4", r.Ts / int(r.substeps))
    wall0 = _time.perf_counter()
    res = simulate(robot, r.q0, np.zeros(robot.n), r.t_final, torque=ctrl, method=method, dt=dt,
                   plant_changes=changes)
    wall = _time.perf_counter() - wall0
    step = 1 if r.integrator == "son" else int(r.substeps)
    K = len(res.tau_samples)
    rows = np.arange(K) * step
    rows = rows[rows < len(res.t)]
    K = len(rows)
    t, q, qd = res.t[rows], res.q[rows], res.qd[rows]
    q_d, qd_d, _ = ref.evaluate(t)
    with np.errstate(invalid="ignore"):
        bad = np.nonzero(~(np.max(np.abs(res.qd), axis=1) <= r.speed_limit))[0]
    if bad.size:
        bounded, t_div = False, float(res.t[bad[0]])
    elif not res.success:
        bounded, t_div = False, float(res.t[-1])
    else:
        bounded, t_div = True, math.nan
    u = res.tau_samples[:K]
    return SonRun(test=test, seed=-1, reading=r, t=t, q=q, qd=qd, q_m=q, qd_m=qd, q_d=q_d, qd_d=qd_d, u=u,
                  u_a=u, b=np.zeros((K, robot.n)), theta=np.zeros((K, robot.n, 0)), bounded=bounded,
                  t_div=t_div, wall_time=wall, result=res)
