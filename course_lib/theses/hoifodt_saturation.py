"""Høifødt (2011) section 6.5.3: does PD control with gravity compensation still converge with saturated torques?

Høifødt proves global asymptotic stability of ``u = -Kp (q - q_ref) - Kd qd + g(q)`` (6.46-6.56) and then
claims, without a proof: "The mathematical proof gives no other bounds on the input torque, thus global
asymptotic stability is proved also for saturated inputs. The only difference in the simulations will be the
increased time to reach steady state" (OCR text of the thesis, line 1447). He gives no torque limits: "The data
sheets for the IRB 140 do not state any torque values or other motor characteristics" (same line).

The course tests the claim numerically on his three runs (6.61-6.69). Since the thesis has no limits, the limit
is the course's choice, stated as a multiple of the largest gravity torque the run meets: ``tau_max = c * max over
t and j of |g_j(q(t))|`` along the unsaturated run, the same on every joint, for ``c = 1.2`` and ``c = 2``
(:func:`gravity_scale`). :class:`Saturated` clips a controller's torque to ``[-tau_max, tau_max]``: either the
total torque (``clip="total"``, what a motor does) or only the PD part, with ``g(q)`` added after the clip
(``clip="pd"``): in Høifødt's Simulink model the gravity terms are removed "directly in the model (in the
*irb140* block) instead of adding it to the input" (lines 1390, 1397), so a saturation block on his input
would have clipped the PD part only.

Torques in N m, angles in rad, times in s.
"""
from __future__ import annotations

import numpy as np

from course_lib import dynamics as _dyn

__all__ = ["FACTORS", "Saturated", "gravity_scale", "saturation_share"]

#: The two limits tried, as multiples of the largest |g(q)| over the unsaturated run (the course's choice).
FACTORS = (1.2, 2.0)


class Saturated:
    """A controller whose torque is clipped to ``[-limit, limit]`` joint by joint.

    Parameters
    ----------
    controller : Controller
        Any controller of :mod:`course_lib.simulate` (e.g. ``PDGravityCompensation``); its sample period,
        state and stiffness flag are passed through.
    limit : float or array_like (n,)
        Torque limit(s) [N m], > 0.
    clip : {"total", "pd"}
        Clip the whole torque, or only ``controller.pd_torque`` and add the rest (gravity) unclipped.
    """

    def __init__(self, controller, limit, clip: str = "total"):
        lim = np.asarray(limit, dtype=float)
        if lim.ndim > 1 or not np.all(np.isfinite(lim)) or np.any(lim <= 0):
            raise ValueError(f"limit must be a positive torque [N m] or one per joint; got {limit!r}")
        if clip not in ("total", "pd"):
            raise ValueError(f"clip must be 'total' or 'pd'; got {clip!r}")
        if clip == "pd" and not callable(getattr(controller, "pd_torque", None)):
            raise ValueError(f"clip='pd' needs a controller with pd_torque(t, q, qd); got {controller!r}")
        self.clip = clip
        self.controller = controller
        self.limit = lim
        self.dt = getattr(controller, "dt", None)
        self.stiff = getattr(controller, "stiff", False)

    def initial_state(self):
        """The wrapped controller's initial state."""
        return self.controller.initial_state()

    def update(self, t, q, qd, state):
        """The wrapped controller's state update."""
        return self.controller.update(t, q, qd, state)

    def output(self, t, q, qd, state=None):
        """The wrapped torque [N m] with the total (or the PD part) clipped to ``[-limit, limit]``."""
        tau = self.controller.output(t, q, qd, state)
        if self.clip == "total":
            return np.clip(tau, -self.limit, self.limit)
        pd = self.controller.pd_torque(t, q, qd)
        return np.clip(pd, -self.limit, self.limit) + (tau - pd)

    def __call__(self, t, q, qd):
        """Torque-function form ``f(t, q, qd)``."""
        return self.output(t, q, qd, self.initial_state())

    def __repr__(self):
        return f"Saturated({self.controller!r}, limit={self.limit.tolist()}, clip={self.clip!r})"


def gravity_scale(robot, q) -> float:
    """The largest gravity torque ``max over samples and joints of |g_j(q)|`` [N m] along a path ``q`` (N, n)."""
    q = np.asarray(q, dtype=float)
    if q.ndim != 2 or q.shape[1] != robot.n or not np.all(np.isfinite(q)):
        raise ValueError(f"q must be a finite path of shape (N, {robot.n}) [rad]; got shape {q.shape}")
    return float(np.max(np.abs(_dyn.gravity_vector(robot, q))))


def saturation_share(tau, limit, tol: float = 1e-9) -> np.ndarray:
    """Per joint, the share of samples at which ``|tau|`` sits at the limit (within ``tol`` relative)."""
    tau = np.abs(np.asarray(tau, dtype=float))
    lim = np.broadcast_to(np.asarray(limit, dtype=float), tau.shape[-1:])
    return np.mean(tau >= lim * (1 - tol), axis=0)
