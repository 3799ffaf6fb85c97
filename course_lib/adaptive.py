"""Adaptive control: recursive least squares and Son's (1993) SIMO self-tuning controller.

* :func:`rls_update` / :class:`RecursiveLeastSquares` (from :mod:`course_lib.estimation`):
  exponentially weighted recursive least squares (Son eq 4.8-4.9 = 5.15-5.16).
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
* Son's Test 1, 2, 3 on the six-joint PUMA 600 under a documented reading of the
  thesis's gaps (``run_son_test``, ``seed_table``) are a reproduction of the thesis:
  they live in :mod:`course_lib.theses.son_stc`, which imports this module (never the other way round).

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

import math
from dataclasses import dataclass
from typing import Optional

import numpy as np

from . import dynamics as _dyn
from .estimation import RecursiveLeastSquares, rls_update
from .trajectories import as_trajectory

__all__ = ["rls_update", "RecursiveLeastSquares", "simo_control_law", "decoupled_control_law",
           "STCState", "SelfTuningController", "READY", "SON_Q", "SON_RHO"]

#: Son eq 5.18: Q = diag(10, 10, 10, 3.5, 3.5, 3.5).
SON_Q = (10.0, 10.0, 10.0, 3.5, 3.5, 3.5)
#: Son eq 5.19: rho = diag(5.5, 5.5, 5.5, 6.5, 6.5, 6.5) [1/s].
SON_RHO = (5.5, 5.5, 5.5, 6.5, 6.5, 6.5)
#: A PUMA working posture (0, -90, 0, 0, 90, 0) deg: upper arm vertical, forearm horizontal, wrist pitched.
READY = (0.0, -math.pi / 2, 0.0, 0.0, math.pi / 2, 0.0)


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
