"""Høifødt (2011), chapter 7, simulation 2 (Fig 7.2, eq 7.7-7.12): the IRB 140 released from an unstable rest.

Høifødt starts both his models at rest with zero torque, the Newton-Euler model from
``q = [0, pi, pi/2, 0, 0, 0]`` (eq 7.7-7.9) and the Euler-Lagrange model, whose ``q3`` runs the other way,
from ``[0, pi, -pi/2, 0, 0, 0]`` (eq 7.10-7.12). In that posture link 2 hangs straight down "while link 4
and 6 represents a double inverted pendulum on top of link 2"; the two responses are "similar but not
identical", and "the combination of gravity and numerical error in the solver will eventually move the
manipulator out of the unstable equilibrium point" (OCR text of the thesis, line 1544). He ran 10 s
(Table 7.1) with ode45 at a relative tolerance of 1e-6 (section 6.1, line 1053: "ode45 with relative tolerance $1^{-6}$", meaning 1e-6).

This module makes that explanation measurable:

* :func:`equilibrium_modes` linearises ``M(q) dq'' = -K dq`` at the pose (``K = dg/dq``) and returns the
  growth rates of its unstable modes;
* :func:`release` runs the zero-torque simulation with any dynamics provider (the library, or a generated
  module such as ``course_lib/data/derived/irb140_lagrange.py``), optionally from a deliberate perturbation;
* :func:`departure` finds when and on which joint the arm leaves the pose;
* :func:`predicted_departure` is the linear theory's time for a perturbation to grow to a threshold;
* :class:`MirroredQ3` is a model written in the Euler-Lagrange model's sense of ``q3``.

Angles in rad, times in s, torques in N m.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from course_lib import dynamics as _dyn
from course_lib.chaos import departure_time
from course_lib.simulate import simulate

__all__ = ["POSE_NE", "POSE_EL", "Q3_FLIP", "T_END", "RTOL", "EquilibriumModes", "gravity_stiffness",
           "equilibrium_modes", "residual_acceleration", "release", "departure", "predicted_departure",
           "MirroredQ3"]

#: eq 7.7: the Newton-Euler model's start (link 2 down, links 4 and 6 up).
POSE_NE = (0.0, np.pi, np.pi / 2, 0.0, 0.0, 0.0)
#: eq 7.10: the same posture in the Euler-Lagrange model's coordinates (q3 reversed).
POSE_EL = (0.0, np.pi, -np.pi / 2, 0.0, 0.0, 0.0)
#: q_el = Q3_FLIP q_ne (section 7.1: "the direction of positive q3 in the Euler-Lagrange model is counter-clockwise").
Q3_FLIP = np.diag([1.0, 1.0, -1.0, 1.0, 1.0, 1.0])
#: Table 7.1: 10 s of simulated time for Fig 7.2.
T_END = 10.0
#: Section 6.1: ode45 with relative tolerance 1e-6.
RTOL = 1e-6


@dataclass(frozen=True)
class EquilibriumModes:
    """Linearisation ``dq'' = A dq`` with ``A = -M^-1 K`` at a rest pose.

    Attributes
    ----------
    eigenvalues : (n,) array
        Eigenvalues ``mu`` of ``A`` [1/s^2], sorted from the most unstable; ``mu > 0`` grows as
        ``cosh(sqrt(mu) t)``, ``mu < 0`` oscillates at ``sqrt(-mu)`` rad/s.
    modes : (n, n) array
        Column ``k`` is the unit eigenvector of ``eigenvalues[k]`` (joint-space direction).
    rates : (m,) array
        ``sqrt(mu)`` [1/s] of the unstable modes (``mu`` above ``tol``), largest first.
    """

    eigenvalues: np.ndarray
    modes: np.ndarray
    rates: np.ndarray

    @property
    def unstable(self) -> bool:
        """True when at least one mode grows."""
        return self.rates.size > 0


def _pose(q, n):
    q = np.asarray(q, dtype=float)
    if q.shape != (n,) or not np.all(np.isfinite(q)):
        raise ValueError(f"pose must be {n} finite joint angles [rad]; got {q!r}")
    return q


def gravity_stiffness(robot, q, step: float = 1e-6) -> np.ndarray:
    """``K = dg/dq`` [N m/rad] at ``q`` by central differences of ``dynamics.gravity_vector``.

    Parameters
    ----------
    robot : Robot
    q : array_like (n,)
        Pose [rad].
    step : float
        Difference step [rad], > 0; the error is O(step^2).
    """
    q = _pose(q, robot.n)
    if not step > 0:
        raise ValueError(f"step must be > 0 rad; got {step!r}")
    E = np.eye(robot.n) * step
    return (_dyn.gravity_vector(robot, q + E) - _dyn.gravity_vector(robot, q - E)).T / (2 * step)


def equilibrium_modes(robot, q, tol: float = 1e-6) -> EquilibriumModes:
    """Modes of the zero-torque linearisation at the rest pose ``q`` (which must have ``g(q) = 0``).

    Parameters
    ----------
    robot : Robot
    q : array_like (n,)
        A pose with vanishing gravity torque [rad]; otherwise there is no rest to linearise about.
    tol : float
        Eigenvalues below ``tol`` [1/s^2] (round-off of the neutral joints 1, 4, 6 ...) count as not growing.
    """
    q = _pose(q, robot.n)
    g = _dyn.gravity_vector(robot, q)
    if np.max(np.abs(g)) > 1e-9:
        raise ValueError(f"q = {np.round(q, 4)} is not a rest pose: |g(q)| = {np.max(np.abs(g)):.2e} N m")
    A = -np.linalg.solve(_dyn.mass_matrix(robot, q), gravity_stiffness(robot, q))
    mu, V = np.linalg.eig(A)
    if np.max(np.abs(mu.imag)) > 1e-9 * max(1.0, np.max(np.abs(mu))):
        raise ArithmeticError(f"complex eigenvalues {mu}: the linearisation is not that of a rest pose")
    mu, V = mu.real, V.real
    order = np.argsort(-mu)
    mu, V = mu[order], V[:, order] / np.linalg.norm(V[:, order], axis=0)
    return EquilibriumModes(eigenvalues=mu, modes=V, rates=np.sqrt(mu[mu > tol]))


def residual_acceleration(robot, q, dynamics=None) -> np.ndarray:
    """``qdd`` [rad/s^2] at rest with zero torque at ``q``: what the floating-point ``g(q)`` leaves of an exact rest.

    Parameters
    ----------
    robot : Robot
    q : array_like (n,)
    dynamics : object, optional
        A provider of ``forward_dynamics(q, qd, tau)``; default the library.
    """
    q = _pose(q, robot.n)
    z = np.zeros(robot.n)
    if dynamics is None:
        return np.asarray(_dyn.forward_dynamics(robot, q, z, z), dtype=float)
    return np.asarray(dynamics.forward_dynamics(q, z, z), dtype=float)


def release(robot, q0=POSE_NE, t_end: float = T_END, *, dynamics=None, perturbation=None, rtol: float = RTOL,
            atol: float = 1e-6, dt: float = 0.01):
    """Zero-torque run from rest at ``q0 + perturbation`` with RK45 (Dormand-Prince, as ode45).

    Parameters
    ----------
    robot : Robot
    q0 : array_like (n,)
        Start [rad]; default eq 7.7.
    t_end : float
        Duration [s]; default 10 s (Table 7.1).
    dynamics : object, optional
        A provider of ``forward_dynamics(q, qd, tau)`` (see :func:`course_lib.simulate.simulate`), e.g. a
        generated module or :class:`MirroredQ3`; default the library.
    perturbation : array_like (n,), optional
        Added to ``q0`` [rad].
    rtol, atol, dt : float
        Tolerances and output spacing [s].

    Returns
    -------
    SimulationResult
    """
    q0 = _pose(q0, robot.n)
    if perturbation is not None:
        q0 = q0 + _pose(perturbation, robot.n)
    result = simulate(robot, q0, np.zeros(robot.n), t_end, np.zeros(robot.n), method="RK45", rtol=rtol,
                      atol=atol, dt=dt, dynamics=dynamics)
    if not result.success:
        raise RuntimeError(f"zero-torque run from {np.round(q0, 4)} stopped: {result.message}")
    return result


def departure(result, q_ref, threshold: float = 0.1):
    """When, and on which joint, a run first leaves ``q_ref`` by more than ``threshold`` [rad].

    Returns
    -------
    (float, int or None)
        The time [s] (``nan`` if never) and the 1-based joint farthest from ``q_ref`` at the first sample past
        the crossing (``None`` if never).
    """
    q_ref = _pose(q_ref, result.q.shape[1])
    t = departure_time(result.t, result.q, q_ref, threshold)
    if np.isnan(t):
        return t, None
    k = int(np.searchsorted(result.t, t))
    return t, int(np.argmax(np.abs(result.q[k] - q_ref))) + 1


def predicted_departure(rate: float, size: float = 0.0, threshold: float = 0.1, accel: float = 0.0) -> float:
    """Linear theory: the time [s] at which one unstable mode, released at rest, reaches ``threshold`` [rad].

    A mode of growth rate ``rate`` [1/s] that starts with amplitude ``size`` [rad] and feels a constant
    acceleration ``accel`` [rad/s^2] (e.g. the round-off :func:`residual_acceleration` projected on it) grows as
    ``(size + accel/rate^2) cosh(rate t) - accel/rate^2``.
    """
    size, accel = abs(size), abs(accel)
    if not (rate > 0 and threshold > 0 and size + accel > 0):
        raise ValueError(f"rate, threshold and size + accel must be > 0; got {rate!r}, {threshold!r}, {size + accel!r}")
    c = accel / rate**2
    return float(np.arccosh(max((threshold + c) / (size + c), 1.0)) / rate)


class MirroredQ3:
    """The library's dynamics written in the Euler-Lagrange model's coordinates, ``q_el = Q3_FLIP q_ne``.

    It is a second correct model of the same arm: ``forward_dynamics(q_el, qd_el, tau_el)`` is
    ``S qdd_ne(S q_el, S qd_el, S tau_el)`` with ``S = Q3_FLIP``. Sign flips are exact in floating point, so
    its runs are the exact mirror of the library's: reversing ``q3`` alone cannot make two models differ.
    """

    def __init__(self, robot):
        self.robot = robot
        self._s = np.diag(Q3_FLIP)

    def forward_dynamics(self, q, qd, tau):
        """Accelerations [rad/s^2] in the mirrored coordinates; arrays (n,) or (N, n)."""
        s = self._s
        return s * _dyn.forward_dynamics(self.robot, s * np.asarray(q), s * np.asarray(qd), s * np.asarray(tau))

    def mass_matrix(self, q):
        """``S M(S q) S`` [kg m^2]."""
        s = self._s
        return s[:, None] * _dyn.mass_matrix(self.robot, s * np.asarray(q)) * s[None, :]

    def gravity_vector(self, q):
        """``S g(S q)`` [N m]."""
        s = self._s
        return s * _dyn.gravity_vector(self.robot, s * np.asarray(q))
