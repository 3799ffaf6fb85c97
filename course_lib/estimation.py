"""Recursive least squares: the estimator shared by adaptive control and parameter identification.

:func:`rls_update` / :class:`RecursiveLeastSquares`: exponentially weighted recursive least squares
(Son 1993 eq 4.8-4.9 = 5.15-5.16), batched over independent estimators.  Son's self-tuning
controller (:mod:`course_lib.adaptive`) estimates its per-joint ARX models with it, and
:func:`course_lib.identification.recursive_least_squares` the base inertial parameters.
"""
from __future__ import annotations

import numpy as np

__all__ = ["rls_update", "RecursiveLeastSquares"]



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
