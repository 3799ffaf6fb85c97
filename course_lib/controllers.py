"""Model-based joint controllers as objects with explicit gains and explicit state.

Each controller follows the protocol of :func:`course_lib.simulate.simulate`
(the shape of python-control's ``NonlinearIOSystem``, reduced to an arm):

``dt``
    ``None``: continuous time, ``output`` is evaluated inside the integrator
    (Hoifodt's Simulink runs); a float ``Ts`` [s]: sampled every ``Ts`` with
    the torque held (zero-order hold).
``initial_state()``, ``update(t, q, qd, state)``
    These controllers are static (no internal state), so both return ``None``.
``output(t, q, qd, state) -> tau`` (n,) [N m]
``stiff``
    ``True`` when the closed loop is stiff, so that ``simulate`` picks an
    implicit method by default.

The ``robot`` a controller is built with is *its model* of the arm; the
simulated plant may differ (an unknown payload, wrong parameters).

* :class:`PDGravityCompensation`: ``tau = -Kp (q - q_ref) - Kd (qd - qd_ref) + g_model(q)``
  (Hoifodt 2011 eq 6.46-6.48 with the sign of 6.46 corrected; Spong et al. 2006 section 8.4).
* :class:`ComputedTorque`: ``tau = M(q) [qdd_r + Kd (qd_r - qd) + Kp (q_r - q)] + C(q, qd) qd + g(q)``
  (inverse dynamics control, Spong et al. 2006 section 8.3).

Helpers: :func:`closed_loop_jacobian` (numerical linearisation of any closed
loop), :func:`pd_equilibrium_jacobian` (the analytic ``A`` of PD at its
equilibrium), :func:`settling_time`, :func:`skew_defect`.

Examples
--------
>>> import numpy as np
>>> from course_lib import load_robot
>>> from course_lib.simulate import simulate
>>> robot = load_robot("planar_2r")
>>> pd = PDGravityCompensation(robot, Kp=[40.0, 30.0], Kd=[15.0, 10.0], reference=[0.3, -0.4])
>>> res = simulate(robot, [0.0, 0.0], [0.0, 0.0], 6.0, torque=pd)
>>> print(np.round(res.q[-1], 4))
[ 0.3 -0.4]
"""
from __future__ import annotations

import math

import numpy as np
import scipy.optimize as _opt

from . import dynamics as _dyn
from .model import model_for
from .trajectories import Constant, as_trajectory

__all__ = ["PDGravityCompensation", "ComputedTorque", "gain_matrix", "closed_loop_jacobian",
           "pd_equilibrium_jacobian", "settling_time", "skew_defect", "STIFFNESS_THRESHOLD"]

#: A closed loop whose fastest linearised eigenvalue exceeds this [1/s] is declared stiff.
STIFFNESS_THRESHOLD = 1.0e3


def gain_matrix(K, n, name="K", *, positive_definite=True):
    """A gain as an ``(n, n)`` matrix from a scalar, a length-n vector (diagonal) or a matrix.

    Parameters
    ----------
    K : float, array_like (n,) or (n, n)
    n : int
        Joint count.
    name : str
        Name used in error messages.
    positive_definite : bool
        Require a symmetric positive definite result.

    Returns
    -------
    ndarray (n, n)

    Raises
    ------
    ValueError
        Wrong shape, non-finite, non-symmetric or not positive definite (names the gain and value).
    """
    a = np.array(K, dtype=float)
    if a.ndim == 0:
        a = float(a) * np.eye(n)
    elif a.shape == (n,):
        a = np.diag(a)
    elif a.shape != (n, n):
        raise ValueError(f"{name} must be a scalar, a length-{n} vector or an ({n}, {n}) matrix; "
                         f"got shape {a.shape}: {K!r}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite; got {K!r}")
    if positive_definite:
        if not np.allclose(a, a.T, rtol=1e-12, atol=0.0):
            raise ValueError(f"{name} must be symmetric; got {K!r}")
        w = np.linalg.eigvalsh(0.5 * (a + a.T))
        if not np.all(w > 0):
            raise ValueError(f"{name} must be positive definite; its eigenvalues are {w!r}")
    return a


def _sample_period(dt):
    if dt is None:
        return None
    v = float(dt)
    if not (math.isfinite(v) and v > 0):
        raise ValueError(f"dt must be None (continuous time) or a positive sample period [s]; got {dt!r}")
    return v


class _StaticController:
    """Shared plumbing of the state-free controllers: the :class:`course_lib.sources.Controller` protocol."""

    dt = None
    stiff = False

    def initial_state(self):
        """No internal state: ``None``."""
        return None

    def update(self, t, q, qd, state):
        """No internal state: ``None``."""
        return None

    def __call__(self, t, q, qd):
        """``tau`` as a plain function ``f(t, q, qd)`` (the torque-function form of ``simulate``)."""
        return self.output(t, q, qd, None)


class PDGravityCompensation(_StaticController):
    """PD control with gravity compensation (Hoifodt 2011 section 6.5, eq 6.46-6.48).

    ``tau = -Kp (q - q_ref) - Kd (qd - qd_ref) + g_model(q)``

    Hoifodt prints ``u = -Kp q~ - Kd qd`` with ``q~ = q_ref - q`` (6.46): that is
    positive feedback, and his own proof (``dq~/dt = +qd``, 6.51-6.55) needs
    ``q~ = q - q_ref``.  This class uses the stable sign ``q~ = q - q_ref``.
    For a constant ``q_ref`` (``qd_ref = 0``) and an exact gravity model,
    ``V = 1/2 qd' M qd + 1/2 q~' Kp q~`` (6.50) has ``dV/dt = -qd' Kd qd`` (6.55).

    Parameters
    ----------
    robot : Robot
        The controller's model of the arm (used for ``g_model``; may differ from the plant).
    Kp, Kd : float, array_like (n,) or (n, n)
        Gains [N m/rad], [N m s/rad], symmetric positive definite
        (Hoifodt's (6.59)-(6.60): ``diag(50, 50, 50, 50, 50, 60)``, ``diag(20, 20, 20, 20, 20, 22)``).
    reference : array_like (n,) or Trajectory
        Set point [rad] (or a reference whose ``q`` and ``qd`` are used); the same argument as
        :class:`ComputedTorque`'s.
    gravity_compensation : bool
        Add ``g_model(q)`` (default); without it the arm settles with a steady-state error.
    dt : float, optional
        ``None`` (default): continuous time.  A float: sampled every ``dt`` [s], torque held.
    stiff : bool, optional
        Override the stiffness flag; default: ``True`` when the fastest eigenvalue of
        :meth:`linearization` at ``q_ref`` exceeds :data:`STIFFNESS_THRESHOLD`.
    impl : str, optional
        Backend of the model when ``robot`` is a robot (``"numba"``, ``"numpy"``, ``"reference"``,
        ``"generated"`` or None = default).
    """

    def __init__(self, robot, Kp, Kd, reference=None, *, gravity_compensation=True, dt=None, stiff=None,
                 impl=None):
        if reference is None:
            raise ValueError("PDGravityCompensation needs the reference (set point or trajectory)")
        self.model = model_for(robot, impl)
        self.robot = self.model.robot
        n = self.model.n
        self.Kp = gain_matrix(Kp, n, "Kp")
        self.Kd = gain_matrix(Kd, n, "Kd")
        self.reference = as_trajectory(reference, n, "reference")
        self._const = self.reference.q_ref if isinstance(self.reference, Constant) else None
        self.gravity_compensation = bool(gravity_compensation)
        self.dt = _sample_period(dt)
        self.impl = self.model.backend
        if stiff is None:
            q_eq = self.reference.evaluate(0.0)[0]
            lam = np.linalg.eigvals(pd_equilibrium_jacobian(self.model, self.Kp, self.Kd, q_eq))
            stiff = bool(np.max(np.abs(lam)) > STIFFNESS_THRESHOLD) and self.dt is None
        self.stiff = bool(stiff)

    def _ref(self, t):
        if self._const is not None:
            return self._const, 0.0
        q_r, qd_r, _ = self.reference.evaluate(t)
        return q_r, qd_r

    def pd_torque(self, t, q, qd):
        """The PD part ``-Kp (q - q_ref) - Kd (qd - qd_ref)`` [N m], shape (n,)."""
        q_r, qd_r = self._ref(t)
        return -self.Kp @ (np.asarray(q) - q_r) - self.Kd @ (np.asarray(qd) - qd_r)

    def output(self, t, q, qd, state=None):
        """Torque [N m], shape (n,): PD part plus ``g_model(q)`` when compensating."""
        tau = self.pd_torque(t, q, qd)
        if self.gravity_compensation:
            tau = tau + self.model.gravity_vector(q)
        return tau

    def lyapunov(self, q, qd, robot=None, t=0.0):
        """``V = 1/2 qd' M(q) qd + 1/2 (q - q_ref)' Kp (q - q_ref)`` [J] (Hoifodt eq 6.50).

        Parameters
        ----------
        q, qd : array_like (n,) or (N, n)
        robot : Robot, optional
            Whose ``M`` to use; default the controller's model (use the plant's along a run).
        t : float or array_like (N,)
            Time(s) of the reference.
        """
        robot = self.model if robot is None else robot
        q = np.asarray(q, dtype=float)
        e = q - self.reference.evaluate(t)[0]
        return _dyn.kinetic_energy(robot, q, qd) + 0.5 * np.einsum("...i,ij,...j->...", e, self.Kp, e)

    def lyapunov_rate(self, qd):
        """``dV/dt = -qd' Kd qd`` [W] (Hoifodt eq 6.55; exact for a constant ``q_ref`` and exact ``g``)."""
        qd = np.asarray(qd, dtype=float)
        return -np.einsum("...i,ij,...j->...", qd, self.Kd, qd)

    def linearization(self, plant=None, q_eq=None):
        """``A = [[0, I], [-M^-1 Kp, -M^-1 Kd]]`` at the equilibrium (see :func:`pd_equilibrium_jacobian`)."""
        plant = self.model if plant is None else plant
        q_eq = self.reference.evaluate(0.0)[0] if q_eq is None else q_eq
        return pd_equilibrium_jacobian(plant, self.Kp, self.Kd, q_eq)

    def equilibrium(self, plant=None, q_guess=None):
        """Rest posture ``q*`` of the closed loop with the plant: ``Kp (q_ref - q*) + g_model(q*) = g_plant(q*)``.

        Without gravity compensation (``g_model = 0``) or with a plant the model
        does not know (a payload), ``q* != q_ref``; ``q* - q_ref`` is the
        steady-state error [rad].  Solved by :func:`scipy.optimize.fsolve` from
        ``q_guess`` (default ``q_ref``); raises ``RuntimeError`` if it fails.
        """
        plant = self.model if plant is None else plant
        q_r = self.reference.evaluate(0.0)[0]

        def resid(q):
            tau = -self.Kp @ (q - q_r)
            if self.gravity_compensation:
                tau = tau + self.model.gravity_vector(q)
            return tau - _dyn.gravity_vector(plant, q)

        x0 = q_r if q_guess is None else np.asarray(q_guess, dtype=float)
        sol, info, ier, msg = _opt.fsolve(resid, x0, full_output=True, xtol=1e-13)
        if ier != 1 or np.max(np.abs(resid(sol))) > 1e-8 * max(1.0, np.max(np.abs(self.Kp))):
            raise RuntimeError(f"PD equilibrium not found from q_guess = {x0!r}: {msg}")
        return sol

    def __repr__(self):
        return (f"PDGravityCompensation(robot={self.robot.name!r}, Kp diag={np.diag(self.Kp).tolist()}, "
                f"Kd diag={np.diag(self.Kd).tolist()}, gravity_compensation={self.gravity_compensation}, "
                f"dt={self.dt}, stiff={self.stiff})")


class ComputedTorque(_StaticController):
    """Computed-torque (inverse dynamics) control.

    ``tau = M(q) v + C(q, qd) qd + g(q)``, ``v = qdd_r + Kd (qd_r - qd) + Kp (q_r - q)``,

    all with the controller's model; one call of the model's inverse dynamics.
    With an exact model the error ``e = q - q_r`` obeys ``e'' + Kd e' + Kp e = 0``
    (eigenvalues from ``s^2 + kd s + kp``, independent of the posture, so the
    loop is not stiff).  With a wrong model (unknown payload) a residual error remains.

    Parameters
    ----------
    robot : Robot
        The controller's model.
    Kp, Kd : float, array_like (n,) or (n, n)
        Error-dynamics gains [1/s^2], [1/s], symmetric positive definite.
    reference : array_like (n,) or Trajectory
        Desired motion; a vector is a set point.
    dt : float, optional
        ``None``: continuous time; a float: sampled with the torque held.
    stiff : bool
        Stiffness flag for ``simulate`` (default ``False``).
    impl : str, optional
        Dynamics implementation.
    """

    def __init__(self, robot, Kp, Kd, reference, *, dt=None, stiff=False, impl=None):
        self.model = model_for(robot, impl)
        self.robot = self.model.robot
        n = self.model.n
        self.Kp = gain_matrix(Kp, n, "Kp")
        self.Kd = gain_matrix(Kd, n, "Kd")
        self.reference = as_trajectory(reference, n, "reference")
        self.dt = _sample_period(dt)
        self.stiff = bool(stiff)
        self.impl = self.model.backend

    def commanded_acceleration(self, t, q, qd):
        """``v = qdd_r + Kd (qd_r - qd) + Kp (q_r - q)`` [rad/s^2], shape (n,)."""
        q_r, qd_r, qdd_r = self.reference.evaluate(t)
        return qdd_r + self.Kd @ (qd_r - np.asarray(qd)) + self.Kp @ (q_r - np.asarray(q))

    def output(self, t, q, qd, state=None):
        """Torque [N m], shape (n,)."""
        v = self.commanded_acceleration(t, q, qd)
        return self.model.inverse_dynamics(q, qd, v)

    def __repr__(self):
        return (f"ComputedTorque(robot={self.robot.name!r}, Kp diag={np.diag(self.Kp).tolist()}, "
                f"Kd diag={np.diag(self.Kd).tolist()}, dt={self.dt})")


def pd_equilibrium_jacobian(robot, Kp, Kd, q_eq):
    """Linearisation of PD + exact gravity compensation at its equilibrium ``(q_eq, 0)``.

    At rest the Coriolis terms are quadratic in ``qd`` and the gravity terms
    cancel, so ``d/dt (dq, dqd) = A (dq, dqd)`` with

    ``A = [[0, I], [-M(q_eq)^-1 Kp, -M(q_eq)^-1 Kd]]``  (2n, 2n) [1/s].

    Parameters
    ----------
    robot : Robot
        The plant (its ``M``).
    Kp, Kd : gains as in :func:`gain_matrix`
    q_eq : array_like (n,)
        Equilibrium angles [rad].
    """
    n = robot.n
    Kp, Kd = gain_matrix(Kp, n, "Kp"), gain_matrix(Kd, n, "Kd")
    M = _dyn.mass_matrix(robot, np.asarray(q_eq, dtype=float))
    A = np.zeros((2 * n, 2 * n))
    A[:n, n:] = np.eye(n)
    A[n:, :n] = -np.linalg.solve(M, Kp)
    A[n:, n:] = -np.linalg.solve(M, Kd)
    return A


def closed_loop_jacobian(plant, controller, q, qd, t=0.0, *, h=1e-6):
    """Jacobian of the closed-loop field ``f(x) = (qd, M^-1 (tau(t, q, qd) - C qd - g))`` at ``x = (q, qd)``.

    Central differences with relative step ``h`` on each of the ``2n`` state
    components (truncation error ``O(h^2)``).  ``controller`` is a controller
    object (its ``output`` is called with state ``None``) or a function
    ``f(t, q, qd)``.

    Returns
    -------
    ndarray (2n, 2n) [1/s]
    """
    n = plant.n
    tau = controller.output if hasattr(controller, "output") else (lambda t_, q_, qd_, s=None: controller(t_, q_, qd_))
    x0 = np.concatenate([np.asarray(q, dtype=float), np.asarray(qd, dtype=float)])

    def f(x):
        qq, vv = x[:n], x[n:]
        return np.concatenate([vv, _dyn.forward_dynamics(plant, qq, vv, tau(t, qq, vv, None))])

    J = np.empty((2 * n, 2 * n))
    for k in range(2 * n):
        step = h * max(1.0, abs(x0[k]))
        xp, xm = x0.copy(), x0.copy()
        xp[k] += step
        xm[k] -= step
        J[:, k] = (f(xp) - f(xm)) / (2 * step)
    return J


def settling_time(t, q, q_ref, tol=0.02, *, relative=True, min_step=1e-9):
    """Time after which every joint stays within a band around its reference.

    Parameters
    ----------
    t : array_like (N,)
        Times [s], increasing.
    q : array_like (N, n)
        Joint angles [rad].
    q_ref : array_like (n,)
        Set point [rad].
    tol : float
        Band: a fraction of each joint's step ``|q_ref - q(0)|`` (``relative=True``,
        the usual 2 % criterion) or an absolute angle [rad].
    relative : bool
    min_step : float
        Joints whose step is smaller than this [rad] are left out of the relative criterion
        (a zero step has no 2 % band).

    Returns
    -------
    ts : float
        The first time after which all considered joints stay in their band
        (``nan`` if they are not in it at the end).
    per_joint : ndarray (n,)
        The same per joint (``nan`` for a left-out joint).
    """
    t = np.asarray(t, dtype=float)
    q = np.asarray(q, dtype=float)
    q_ref = np.asarray(q_ref, dtype=float)
    err = np.abs(q - q_ref)
    step = np.abs(q_ref - q[0])
    band = tol * step if relative else np.full(q.shape[1], float(tol))
    out = np.full(q.shape[1], np.nan)
    for j in range(q.shape[1]):
        if relative and step[j] < min_step:
            continue
        outside = np.nonzero(err[:, j] > band[j])[0]
        if outside.size == 0:
            out[j] = t[0]
        elif outside[-1] < len(t) - 1:
            out[j] = t[outside[-1] + 1]
    considered = ~(relative & (step < min_step))
    ts = float(np.max(out[considered])) if np.all(np.isfinite(out[considered])) else math.nan
    return ts, out


def skew_defect(robot, q, qd, x):
    """``x' (Mdot - 2 C) x`` [W s/rad^2 * rad^2]: zero for every ``x`` (Hoifodt eq 6.53-6.54).

    ``Mdot = sum_k dM/dq_k qd_k`` (exact complex-step derivatives) and ``C`` the
    Christoffel Coriolis matrix of :func:`course_lib.dynamics.coriolis_matrix`.
    Returns the scalar value and, for scale, ``|x' Mdot x|``.
    """
    q, qd, x = (np.asarray(a, dtype=float) for a in (q, qd, x))
    dM = _dyn.mass_matrix_derivatives(robot, q)           # [k, i, j]
    Mdot = np.einsum("kij,k->ij", dM, qd)
    C = _dyn.coriolis_matrix(robot, q, qd)
    return float(x @ (Mdot - 2 * C) @ x), float(abs(x @ Mdot @ x))
