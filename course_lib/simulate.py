"""Simulating an arm: integrate ``M(q) qdd + C(q, qd) qd + g(q) = tau`` in time.

The model is the robot's (:mod:`course_lib.model`), drive terms included: with armature and
friction the run integrates ``(M + A) qdd + C qd + g + f(qd) = tau``, the energies include the
rotors' and the result reports the power put in and the power friction dissipates
(``docs/friction.md``).

This module is the driver: :func:`simulate` checks its arguments and hands them to a run object
(``_Run``), which cuts the run into segments at plant changes and controller samples, integrates
each (fixed step, or a scipy solver stepped by hand) and after every step asks its stop conditions,
event objects with ``.terminal`` and a status as in scipy's ``solve_ivp`` (:mod:`course_lib.events`:
non-finite state, runaway speed, energy bound, collapsed step size, step budget, wall clock, the
user's ``stop_when``), whether the run ends there.  The torque sources and the controller protocol are :mod:`course_lib.sources`, the
plant interface and shared input checks :mod:`course_lib.plant`, many starts at once
:mod:`course_lib.batch`.

:func:`simulate` runs one initial state and returns a frozen
:class:`SimulationResult` (time on axis 0, unlike scipy's ``OdeResult``: see there);
:func:`simulate_batch` runs many initial states at once with fixed-step RK4
on the batched dynamics and keeps final states and a divergence measure.

Torque sources
--------------
``torque`` may be

* ``None``: zero torque;
* an array of shape ``(n,)``: a constant torque [N m];
* a function ``f(t, q, qd) -> tau`` of shape ``(n,)``, evaluated inside the integrator;
* a *controller*: an object following the :class:`Controller` protocol
  (the shape of python-control's ``NonlinearIOSystem`` reduced to what an arm needs):

  ``dt``
      ``None`` for a continuous-time controller (``output`` is evaluated at
      every right-hand-side evaluation, its state stays ``None``), or a float
      sample period ``Ts`` [s]: the controller is sampled at ``t_k = k Ts``,
      the torque ``tau_k = output(t_k, q_k, qd_k, x_k)`` is held constant on
      ``[t_k, t_k + Ts)`` (zero-order hold), and ``x_{k+1} = update(t_k, q_k,
      qd_k, x_k)``.  Each interval is integrated with the chosen integrator.
      ``output`` is called exactly once per sample, ``ceil(t_final / Ts)``
      times in all; the states ``x_0, x_1, ...`` are kept in
      ``result.controller_states``.
  ``initial_state()``
      The state ``x_0`` (may be ``None``).
  ``output(t, q, qd, state)``
      The torque ``tau`` [N m], shape ``(n,)``.
  ``update(t, q, qd, state)``
      The next state (sampled controllers; a continuous controller may return ``None``).
  ``stiff`` (optional, default ``False``)
      ``True`` when the closed loop is stiff (for example PD control of light
      wrist links: eigenvalues near ``-1.5e4`` 1/s on the IRB 140); with
      ``method=None`` :func:`simulate` then picks the stiff method ``"Radau"``.

Integrators (``method``)
------------------------
Fixed step ``dt`` [s] (default ``1e-3``, or one step per sample period for a
sampled controller): ``"euler"``, ``"son"`` (Son 1993 eq 5.2-5.3),
``"semi_implicit"``, ``"rk4"``, ``"midpoint"`` (implicit midpoint on
``(q, p)``, symplectic); see :mod:`course_lib.integrators`.  Adaptive
(scipy.integrate): ``"RK23"``, ``"RK45"``, ``"DOP853"``, ``"Radau"``,
``"BDF"``, ``"LSODA"`` with ``rtol``/``atol``; for these ``dt`` is the spacing
of the output grid.  ``method=None`` means ``"LSODA"`` with
``rtol = atol = 1e-10``: it switches between Adams (non-stiff) and BDF
(stiff) by itself, keeps ``|E - E0| < 1e-8 E0`` on the 10 s zero-torque
IRB 140 run from ``q = 0`` (about 2e-10) and finishes a stiff PD loop in a
fraction of a second; a controller that declares itself stiff gets
``"Radau"`` with ``rtol = atol = 1e-8``.

Failures
--------
Wrong input raises :class:`ValueError` naming the argument before anything is
integrated (also a fixed-step run longer than ``max_steps``).  A run that blows up
(a non-finite state, a solver failure, the energy leaving ``energy_bound``, a joint
faster than ``runaway_speed``, the step budget used up, the step size collapsing)
stops there: the result keeps the part computed so far, with ``status = -1``,
``success=False``, the stop time in ``t_events["stop"]`` and a message saying when
and why.  An exception inside a torque function or controller comes out as
:class:`TorqueFunctionError` with the time and the state.  Status codes follow
``scipy.integrate.solve_ivp``: -1 failure, 0 ``t_final`` reached, 1 ended by
``stop_when``; ``success = status >= 0``.  Nothing depends on the wall clock unless
``wall_time_limit`` is given; a long run shows its progress and the time left.
"""
from __future__ import annotations

import math
import time as _time
from dataclasses import dataclass, field
from typing import Optional

import numpy as np
import scipy.integrate as _si

from . import events
from .integrators import FIXED_STEP_METHODS, STEPPERS, MidpointDidNotConverge, midpoint_step
from .model import Model
from .plant import PROGRESS_AFTER, Plant, Progress, check_positive, check_vector
from .sources import Controller, TorqueFunctionError, TorqueShapeError, TorqueSource

__all__ = ["Controller", "SimulationResult", "BatchResult", "simulate", "simulate_batch", "METHODS",
           "ADAPTIVE_METHODS", "FIXED_STEP_METHODS", "DEFAULT_TOLERANCES", "ENERGY_DRIFT_BOUNDS",
           "TorqueFunctionError", "TorqueShapeError", "MAX_STEPS", "RUNAWAY_SPEED", "PROGRESS_AFTER"]

ADAPTIVE_METHODS = ("RK23", "RK45", "DOP853", "Radau", "BDF", "LSODA")
METHODS = FIXED_STEP_METHODS + ADAPTIVE_METHODS
#: ``(rtol, atol)`` used when they are not given.
DEFAULT_TOLERANCES = {"RK23": (1e-8, 1e-8), "RK45": (1e-10, 1e-10), "DOP853": (1e-10, 1e-10),
                      "Radau": (1e-8, 1e-8), "BDF": (1e-8, 1e-8), "LSODA": (1e-10, 1e-10)}
DEFAULT_DT = 1e-3
#: Stated accuracy of each method at its defaults: ``(duration [s], bound)`` with
#: ``max |E - E0| / |E0| < bound`` on the zero-torque IRB 140 run from ``q = qd = 0``
#: (E0 = 370.877 J, chaotic motion; measured values in the comments).  Radau is
#: stated over 5 s: near 9.99 s its Newton iterates leave the finite numbers and
#: the run stops (a stiff method is the wrong tool for this non-stiff chaos).
ENERGY_DRIFT_BOUNDS = {
    "LSODA": (10.0, 1e-8),          # 1.7e-10
    "DOP853": (10.0, 1e-8),         # 1.3e-11
    "RK45": (10.0, 1e-8),           # 5.4e-11
    "RK23": (10.0, 1e-7),           # 1.2e-8
    "BDF": (10.0, 1e-6),            # 2.7e-7
    "Radau": (5.0, 1e-8),
    "rk4": (10.0, 1e-7),            # 2.1e-8 at dt = 1e-3
    "midpoint": (10.0, 1e-4),       # 2.5e-5 at dt = 1e-3 (bounded, oscillating)
    "son": (10.0, 0.1),             # 0.040 (first order; grows)
    "semi_implicit": (10.0, 0.1),   # 0.030
    "euler": (10.0, 0.1),           # 0.069
}
#: Default bound on the integrator's steps: beyond it a run stops (status -1) instead of running on.
MAX_STEPS = 2_000_000
#: Default runaway speed [rad/s]: a joint faster than this (about 10,000 rpm) stops the run.
RUNAWAY_SPEED = 1.0e3
_STIFF_DEFAULT = "Radau"
_NONSTIFF_DEFAULT = "LSODA"


@dataclass(frozen=True)
class SimulationResult:
    """The outcome of :func:`simulate`; every array has time on axis 0.

    How it differs from scipy's ``OdeResult`` (``solve_ivp``): there ``y`` has shape
    ``(n_states, n_times)``, time on axis 1, and stacks positions and rates; here ``q`` and ``qd``
    are separate arrays of shape ``(n_times, n)``, time on axis 0 (``res.q[k]`` is the posture at
    ``res.t[k]``), with the torques and energies beside them.  ``status``, ``message`` and
    ``success`` mean what they mean there; ``t_events`` is a dict of named arrays (a plant change,
    the stop) instead of a list per event function, and there is no ``sol`` (dense output).

    Attributes
    ----------
    t : ndarray (N,)
        Output times [s].
    q, qd, tau : ndarray (N, n)
        Joint angles [rad], rates [rad/s] and applied torques [N m] (a held
        torque is reported right-continuous: at a sample instant, the new value).
    kinetic, potential, energy : ndarray (N,)
        ``K``, ``P`` (zero level at the base frame origin) and ``K + P`` [J] of
        the plant active at each time, from :mod:`course_lib.dynamics` (``K`` with the rotors'
        armature).
    friction : ndarray (N, n)
        The joint friction torque ``f(qd)`` [N m] of the plant active at each time
        (:func:`course_lib.dynamics.friction_torque`; zero without drive terms).
    power, dissipation : ndarray (N,)
        ``qd . tau`` [W], the power the torques put in, and ``qd . f(qd)`` [W] >= 0, the power
        friction takes out: ``dE/dt = power - dissipation`` between plant changes.
    success : bool
        ``status >= 0``: the run reached ``t_final`` or ``stop_when`` ended it.
    status : int
        As scipy's ``solve_ivp``: 0 reached ``t_final``; 1 ended by ``stop_when`` (a terminal event);
        -1 failed (the integrator failed, or a check stopped the run: non-finite state, energy bound,
        runaway speed, step budget, collapsed step size); the message says when and why.
    message : str
    nfev : int
        Evaluations of the forward dynamics (midpoint: fixed-point iterations).
    method : str
        The integrator used.
    t_events : dict
        ``"plant_change"``: times at which the plant was switched;
        ``"stop"``: the time a run stopped early (failure or ``stop_when``; empty otherwise).
    plants : tuple of (float, Robot)
        ``(t_start, robot)`` of each plant used, in order.
    controller_states : list
        States ``x_0, x_1, ...`` of a sampled controller (empty otherwise).
    t_samples, tau_samples : ndarray
        Sample instants [s] and held torques [N m] of a sampled controller.
    rtol, atol, dt : float or None
        Settings used.
    wall_time : float
        Seconds spent integrating.
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    tau: np.ndarray
    kinetic: np.ndarray
    potential: np.ndarray
    success: bool
    status: int
    message: str
    nfev: int
    method: str
    t_events: dict = field(default_factory=dict)
    plants: tuple = ()
    controller_states: list = field(default_factory=list)
    t_samples: np.ndarray = field(default_factory=lambda: np.zeros(0))
    tau_samples: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    rtol: Optional[float] = None
    atol: Optional[float] = None
    dt: Optional[float] = None
    wall_time: float = 0.0
    friction: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))

    @property
    def energy(self) -> np.ndarray:
        """Total energy ``K + P`` [J], shape (N,)."""
        return self.kinetic + self.potential

    @property
    def power(self) -> np.ndarray:
        """Power of the applied torques ``qd . tau`` [W], shape (N,)."""
        return np.einsum("Si,Si->S", self.qd, self.tau)

    @property
    def dissipation(self) -> np.ndarray:
        """Power dissipated by joint friction ``qd . f(qd)`` [W] (>= 0), shape (N,)."""
        if self.friction.shape != self.qd.shape:
            return np.zeros(len(self.t))
        return np.einsum("Si,Si->S", self.qd, self.friction)

    @property
    def n(self) -> int:
        return self.q.shape[1]

    def __repr__(self) -> str:
        return (f"SimulationResult(method={self.method!r}, success={self.success}, t=[{self.t[0]:g} .. "
                f"{self.t[-1]:g}] s, {len(self.t)} rows, nfev={self.nfev}, message={self.message!r})")


# ----------------------------------------------------------------------------------------------
# Input checks
# ----------------------------------------------------------------------------------------------

def _method(method, stiff):
    if method is None:
        return _STIFF_DEFAULT if stiff else _NONSTIFF_DEFAULT
    if method == "symplectic_euler":
        return "semi_implicit"
    if method not in METHODS:
        raise ValueError(f"method must be one of {', '.join(METHODS)} (or None); got {method!r}")
    return method


def _plant_changes(plant_changes, robot, t_final, default_module):
    out = []
    last = 0.0
    for item in plant_changes:
        if not isinstance(item, (tuple, list)) or len(item) not in (2, 3):
            raise ValueError(f"plant_changes entries must be (t_switch, new_robot) or (t_switch, new_robot, "
                             f"dynamics); got {item!r}")
        ts = float(item[0])
        new = item[1]
        if not (math.isfinite(ts) and last < ts < t_final):
            raise ValueError(f"plant_changes: t_switch must increase strictly inside (0, t_final = {t_final:g}) s; "
                             f"got {item[0]!r}")
        if not isinstance(new, Model) and not hasattr(new, "memo") or getattr(new, "n", None) != robot.n:
            raise ValueError(f"plant_changes: the new plant at t = {ts:g} s must be a robot or a model with "
                             f"{robot.n} joints; got {new!r}")
        module = item[2] if len(item) == 3 else None
        out.append((ts, Plant(new, module)))
        last = ts
    return out


def _tolerances(method, rtol, atol):
    if method not in ADAPTIVE_METHODS:
        return None, None
    r0, a0 = DEFAULT_TOLERANCES[method]
    rtol = r0 if rtol is None else rtol
    atol = a0 if atol is None else atol
    for name, v in (("rtol", rtol), ("atol", atol)):
        if not (np.all(np.isfinite(v)) and np.all(np.asarray(v) > 0)):
            raise ValueError(f"{name} must be positive; got {v!r}")
    return rtol, atol


# ----------------------------------------------------------------------------------------------
# The driver
# ----------------------------------------------------------------------------------------------

class _Stop(Exception):
    """An integrator failure (not a stop condition): ends the run with ``status`` and ``message``."""

    def __init__(self, t, status, message):
        super().__init__(message)
        self.t, self.status, self.message = t, status, message


class _Recorder:
    def __init__(self):
        self.t, self.q, self.qd = [], [], []

    def add(self, t, q, qd):
        self.t.append(float(t))
        self.q.append(np.array(q, dtype=float))
        self.qd.append(np.array(qd, dtype=float))

    def replace_tail(self, t, q, qd):
        """Drop what was recorded after ``t`` and end the record at ``(t, q, qd)``."""
        while self.t and self.t[-1] > t:
            self.t.pop(), self.q.pop(), self.qd.pop()
        if not self.t or self.t[-1] < t:
            self.add(t, q, qd)


@dataclass
class _Options:
    """simulate's checked arguments."""

    q0: np.ndarray
    qd0: np.ndarray
    t_final: float
    method: str
    fixed: bool
    rtol: Optional[float]
    atol: Optional[float]
    dt: Optional[float]
    t_eval: Optional[np.ndarray]
    energy_bound: Optional[object]          # E0 -> (lo, hi), or None
    max_steps: int
    runaway_speed: Optional[float]
    wall_time_limit: Optional[float]


def _check_t_eval(t_eval, t_final, fixed, dt, method):
    if t_eval is not None:
        if not fixed and dt is not None:
            raise ValueError(f"give either dt (output spacing) or t_eval for method {method!r}, not both")
        t_eval = np.asarray(t_eval, dtype=float).ravel()
        if t_eval.size == 0 or not np.all(np.isfinite(t_eval)) or np.any(np.diff(t_eval) <= 0) \
                or t_eval[0] < 0 or t_eval[-1] > t_final * (1 + 1e-12):
            raise ValueError(f"t_eval must be strictly increasing inside [0, t_final = {t_final:g}] s; got {t_eval!r}")
    elif not fixed and dt is not None:
        t_eval = np.minimum(np.arange(0.0, t_final * (1 + 1e-12), dt), t_final)
    return t_eval


def _energy_bound(energy_bound):
    """E0 -> (lo, hi) [J] from ``energy_bound`` (a width b: E0 -+ b; a pair: itself), or None."""
    if energy_bound is None:
        return None
    if np.ndim(energy_bound) == 0:
        width = float(energy_bound)
        if not width > 0:
            raise ValueError(f"energy_bound must be a positive float [J] or a pair (lo, hi); got {energy_bound!r}")
        return lambda E0: (E0 - width, E0 + width)
    lo, hi = (float(v) for v in energy_bound)
    if not lo < hi:
        raise ValueError(f"energy_bound must be a positive float [J] or a pair (lo, hi); got {energy_bound!r}")
    return lambda E0: (lo, hi)


def _options(n, q0, qd0, t_final, torque, method, rtol, atol, dt, t_eval, energy_bound, max_steps, runaway_speed,
             wall_time_limit) -> tuple[_Options, TorqueSource]:
    """Check simulate's arguments (ValueError naming the argument and its value, the state and duration
    first) and fill in the defaults; the checked options and the torque source."""
    q0 = check_vector(q0, n, "q0")
    qd0 = check_vector(qd0, n, "qd0")
    t_final = check_positive(t_final, "t_final")
    src = TorqueSource(torque, n)
    method = _method(method, src.stiff)
    rtol, atol = _tolerances(method, rtol, atol)
    fixed = method in FIXED_STEP_METHODS
    if dt is not None:
        dt = check_positive(dt, "dt")
    t_eval = _check_t_eval(t_eval, t_final, fixed, dt, method)
    if fixed and dt is None:
        dt = src.dt if src.dt is not None else DEFAULT_DT
    max_steps = int(max_steps)
    if max_steps < 1:
        raise ValueError(f"max_steps must be a positive integer; got {max_steps!r}")
    if runaway_speed is not None:
        runaway_speed = check_positive(runaway_speed, "runaway_speed")
    if wall_time_limit is not None:
        wall_time_limit = check_positive(wall_time_limit, "wall_time_limit")
    if fixed and t_final / dt > max_steps:
        raise ValueError(f"t_final = {t_final:g} s at dt = {dt:g} s takes {t_final / dt:.3g} steps, more than "
                         f"max_steps = {max_steps}; raise max_steps (or dt) for such a run")
    if fixed and src.dt is not None:
        ratio = src.dt / dt
        if abs(ratio - round(ratio)) > 1e-9 * max(ratio, 1) or round(ratio) < 1:
            raise ValueError(f"dt = {dt!r} must divide the controller sample period {src.dt!r} s")
    return _Options(q0, qd0, t_final, method, fixed, rtol, atol, dt, t_eval, _energy_bound(energy_bound),
                    max_steps, runaway_speed, wall_time_limit), src


def _stop_events(opts: _Options, E0: float, stop_when) -> tuple[list, list]:
    """The run's stop conditions: (checked before a step is kept, checked after), in the order they are tried."""
    before = [events.NonFinite()]
    if opts.runaway_speed is not None:
        before.append(events.Runaway(opts.runaway_speed))
    if opts.energy_bound is not None:
        before.append(events.EnergyBound(opts.energy_bound, E0))
    if not opts.fixed:
        before.append(events.StepCollapse(1e-12 * max(opts.t_final, 1.0), opts.method))
    after = [events.StopWhen(stop_when)] if stop_when is not None else []
    after.append(events.StepBudget(opts.max_steps))
    if opts.wall_time_limit is not None:
        after.append(events.WallClock(opts.wall_time_limit))
    return before, after


def simulate(robot, q0, qd0, t_final, torque=None, *, method=None, rtol=None, atol=None, dt=None,
             t_eval=None, dynamics=None, plant_changes=(), energy_bound=None, progress=None,
             midpoint_tol=1e-13, stop_when=None, max_steps=MAX_STEPS, runaway_speed=RUNAWAY_SPEED,
             wall_time_limit=None) -> SimulationResult:
    """Integrate the arm from ``(q0, qd0)`` for ``t_final`` seconds.

    Parameters
    ----------
    robot : Robot or Model
        The plant at ``t = 0``: a model (:func:`course_lib.compile`), or a robot for its model on
        the default backend.
    q0, qd0 : array_like (n,)
        Initial joint angles [rad] and rates [rad/s].
    t_final : float
        Duration [s], > 0.
    torque : None, array (n,), callable or Controller
        Applied joint torque [N m]; see the module docstring.
    method : str, optional
        Integrator (module docstring); default ``"LSODA"``, or ``"Radau"``
        when the controller has ``stiff = True``.
    rtol, atol : float, optional
        Tolerances of the adaptive methods; defaults in ``DEFAULT_TOLERANCES``.
    dt : float, optional
        Fixed-step methods: the step [s] (default ``1e-3``; with a sampled
        controller, default one step per sample period, which must then be a
        multiple of ``dt``).  Adaptive methods: the spacing of the output grid
        ``0, dt, 2 dt, ...`` (default: the solver's own steps).
    t_eval : array_like, optional
        Output times in ``[0, t_final]``, increasing; fixed-step methods also
        end a step at each of them.  Not together with ``dt`` for adaptive methods.
    dynamics : Model or object, optional
        Instead of passing a model as ``robot``: a model, a generated module (checked to be this
        robot's), or any object with ``forward_dynamics(q, qd, tau)`` without the robot argument
        (an outside library, say), used for the forward dynamics only; energies, ``M`` and the
        canonical force of ``method="midpoint"`` then come from the robot's model.
    plant_changes : sequence of (t_switch, new_robot_or_model[, dynamics])
        At ``t_switch`` the integration restarts from the current state with
        the new plant (e.g. ``robot.with_payload(1.0)`` at 6 s, Son 1993 Test 2).
    energy_bound : float or (float, float), optional
        Stop when the energy leaves ``[E0 - b, E0 + b]`` (a float ``b`` [J]) or
        ``[lo, hi]`` [J]; checked after every step.  With friction the energy of an unforced run
        falls by what friction dissipates: bound it by a pair such as ``(-inf, E0 + b)``.
    progress : bool or None
        Show a text progress bar with the time left: True always, False never, None (default)
        once the run has taken ``PROGRESS_AFTER`` seconds.
    midpoint_tol : float
        Tolerance of the implicit-midpoint fixed-point iteration.
    stop_when : callable, optional
        ``stop_when(t, q, qd) -> bool``, checked after every step; when it
        returns True the run ends there with ``status = 1`` and
        ``success = True`` (e.g. stop once the arm has fallen, to skip the
        expensive whirling that follows).
    max_steps : int
        Step budget (default ``MAX_STEPS``): a fixed-step run that needs more is refused before it
        starts, an adaptive run that uses them up stops there (status -1, the time in the message).
    runaway_speed : float or None
        Stop (status -1) when a joint turns faster than this [rad/s] (default ``RUNAWAY_SPEED``,
        about 10,000 rpm); None: no bound.
    wall_time_limit : float or None
        Stop (status -1) after this many seconds of computing.  Off by default: a result must not
        depend on the machine's speed.

    Returns
    -------
    SimulationResult

    Raises
    ------
    ValueError
        Bad input (names the argument and value), before integrating; a torque function or
        controller output that is not ``n`` numbers (names which and when).
    TorqueFunctionError
        A torque function or controller raised; the message gives the time and the state, the
        original exception is chained.

    Examples
    --------
    >>> from course_lib import load_robot
    >>> robot = load_robot("planar_2r")
    >>> res = simulate(robot, [0.5, 0.0], [0.0, 0.0], 2.0, method="rk4", dt=1e-3)
    >>> res.success, res.q.shape
    (True, (2001, 2))
    >>> bool(abs(res.energy[-1] - res.energy[0]) < 1e-8)
    True
    """
    plant0 = Plant(robot, dynamics)
    robot = plant0.robot
    opts, src = _options(robot.n, q0, qd0, t_final, torque, method, rtol, atol, dt, t_eval, energy_bound,
                         max_steps, runaway_speed, wall_time_limit)
    changes = _plant_changes(plant_changes, robot, opts.t_final, dynamics)
    return _Run(plant0, src, opts, changes, stop_when, progress, midpoint_tol).run()


class _Run:
    """One run of :func:`simulate`: its segments (between plant changes and controller samples), what it
    records, and its stop conditions (:mod:`course_lib.events`), checked after every step."""

    def __init__(self, plant0, src, opts: _Options, changes, stop_when, progress, midpoint_tol):
        self.src, self.opts, self.changes, self.midpoint_tol = src, opts, list(changes), midpoint_tol
        self.plant, self.n = plant0, plant0.robot.n
        self.rec = _Recorder()
        if opts.t_eval is None or opts.t_eval[0] == 0.0:
            self.rec.add(0.0, opts.q0, opts.qd0)
        self.eval_pos = 1 if (opts.t_eval is not None and opts.t_eval[0] == 0.0) else 0
        self.E0 = float(sum(plant0.energies(opts.q0, opts.qd0)))
        controller = src.controller
        self.state = controller.initial_state() if (controller is not None and
                                                    hasattr(controller, "initial_state")) else None
        self.controller_states = [self.state] if src.dt is not None else []
        self.tau_samples, self.held, self.sample_k = [], None, 0
        self.nfev = 0                   # forward-dynamics evaluations, kept when a run stops early
        self.switch_times, self.plants, self.models = [], [(0.0, plant0.robot)], [plant0.model]
        self.q, self.qd = opts.q0.copy(), opts.qd0.copy()
        self.breaks, self.sample_times = self._breakpoints()
        self.bar = Progress(progress, opts.t_final)
        self.before, self.after = _stop_events(opts, self.E0, stop_when)

    def _breakpoints(self):
        """The segments' ends (plant switches, sample instants, a fixed-step run's t_eval) and the sample times."""
        opts, dt = self.opts, self.src.dt
        breaks = {0.0, opts.t_final}
        breaks.update(ts for ts, _ in self.changes)
        n_samples = max(1, math.ceil(opts.t_final / dt - 1e-9)) if dt is not None else 0
        breaks.update(k * dt for k in range(n_samples))
        if opts.fixed and opts.t_eval is not None:
            breaks.update(float(t) for t in opts.t_eval)
        breaks = np.array(sorted(breaks))
        breaks = breaks[np.concatenate([[True], np.diff(breaks) > 1e-12 * max(opts.t_final, 1.0)])]
        breaks[-1] = opts.t_final
        return breaks, (np.arange(n_samples) * dt if dt is not None else np.zeros(0))

    def run(self) -> SimulationResult:
        status, message, t_stop = 0, "reached t_final", None
        wall0 = _time.perf_counter()
        try:
            for a, b in zip(self.breaks[:-1], self.breaks[1:]):
                tau_fn = self._segment_start(a)
                if self.opts.fixed:
                    self._fixed_segment(tau_fn, a, b)
                else:
                    self._adaptive_segment(tau_fn, a, b)
        except _Stop as stop:
            status, message, t_stop = stop.status, stop.message, stop.t
        finally:
            self.bar.close()
        return self._result(status, message, t_stop, _time.perf_counter() - wall0)

    def _segment_start(self, a):
        """Switch the plant and sample the controller when due at ``a``; the torque function of the segment."""
        tol, src = 1e-12 * max(self.opts.t_final, 1.0), self.src
        while self.changes and abs(self.changes[0][0] - a) <= tol:
            ts, self.plant = self.changes.pop(0)
            self.switch_times.append(ts)
            self.plants.append((ts, self.plant.robot))
            self.models.append(self.plant.model)
        if self.sample_k < len(self.sample_times) and abs(self.sample_times[self.sample_k] - a) <= tol:
            self.held = src.call(src.controller.output, a, self.q, self.qd, self.state)
            self.tau_samples.append(self.held)
            self._check([events.NonFinite()], events.Step(a, a, self.held, self.held))
            if hasattr(src.controller, "update"):
                self.state = src.call_update(a, self.q, self.qd, self.state)
            self.controller_states.append(self.state)
            self.sample_k += 1
        if self.held is not None:
            held = self.held
            return lambda t, q_, qd_: held
        if src.kind == "controller":
            return lambda t, q_, qd_: src.continuous(t, q_, qd_, None)
        return src.continuous

    def _check(self, stop_events, step) -> None:
        """End the run (``_Stop``) at the first of ``stop_events`` that fires on ``step``."""
        for ev in stop_events:
            fired = ev.check(step)
            if fired is not None:
                if fired.q is not None:          # a located stop replaces the step's end in the record
                    self.rec.replace_tail(fired.t, fired.q, fired.qd)
                raise _Stop(fired.t, ev.status, fired.message)

    def _stepper(self, tau_fn, h):
        """``step(t, q, qd, h) -> (q, qd, nfev)`` of the fixed-step method on the current plant."""
        plant = self.plant
        if self.opts.method == "midpoint":
            def step(t, q_, qd_, h=h):
                return midpoint_step(plant, tau_fn, t, q_, qd_, h, tol=self.midpoint_tol)
            return step
        stepper = STEPPERS[self.opts.method]

        def accel(t, q_, qd_):
            return plant.forward_dynamics(q_, qd_, tau_fn(t, q_, qd_))

        def step(t, q_, qd_, h=h):
            return stepper(accel, t, q_, qd_, h)
        return step

    def _fixed_segment(self, tau_fn, a, b):
        opts = self.opts
        ratio = (b - a) / opts.dt
        nsteps = max(1, int(round(ratio)) if abs(ratio - round(ratio)) < 1e-6 else math.ceil(ratio))
        h = (b - a) / nsteps
        step = self._stepper(tau_fn, h)
        for k in range(nsteps):
            t = a + k * h
            t1 = b if k == nsteps - 1 else a + (k + 1) * h
            try:
                with np.errstate(all="ignore"):
                    q1, qd1, nf = step(t, self.q, self.qd)
            except (MidpointDidNotConverge, np.linalg.LinAlgError) as err:
                raise _Stop(t, -1, f"integrator failed at t = {t:.6g} s: {err}") from None
            self.nfev += nf

            def partial(s_, t=t, q0=self.q, qd0=self.qd):     # the same method, a shorter step from t
                with np.errstate(all="ignore"):
                    return step(t, q0, qd0, s_ - t)[:2] if s_ > t else (q0, qd0)
            done = events.Step(t, t1, q1, qd1, self.plant, None, t1 < opts.t_final, partial)
            self._check(self.before, done)
            self.q, self.qd = q1, qd1
            if opts.t_eval is None:
                self.rec.add(t1, q1, qd1)
            self.bar.update(t1)
            self._check(self.after, done)
        t_eval = opts.t_eval
        if t_eval is not None and self.eval_pos < len(t_eval) and \
                abs(t_eval[self.eval_pos] - b) <= 1e-9 * max(opts.dt, 1e-300) + 1e-12 * opts.t_final:
            self.rec.add(t_eval[self.eval_pos], self.q, self.qd)
            self.eval_pos += 1

    def _solver(self, tau_fn, a, b):
        """The scipy solver of one adaptive segment, started from the current state."""
        n, plant = self.n, self.plant

        def fun(t, y):
            self.nfev += 1
            qq, vv = y[:n], y[n:]
            return np.concatenate([vv, plant.forward_dynamics(qq, vv, tau_fn(t, qq, vv))])

        with np.errstate(all="ignore"):
            solver = getattr(_si, self.opts.method)(fun, a, np.concatenate([self.q, self.qd]), b,
                                                    rtol=self.opts.rtol, atol=self.opts.atol)
        f0 = getattr(solver, "f", None)
        if f0 is not None and not np.all(np.isfinite(f0)):
            # scipy's first step size from a non-finite derivative is NaN, and its step loop then never ends
            raise _Stop(a, -1, f"the dynamics are undefined at the start of the run or segment, t = {a:.6g} s"
                               f"{events.failure_reason(plant)}")
        return solver

    def _solver_step(self, solver):
        method, t_old = self.opts.method, solver.t
        with np.errstate(all="ignore"):
            try:
                msg = solver.step()
            except (TorqueShapeError, TorqueFunctionError):
                raise
            except (np.linalg.LinAlgError, ValueError) as err:   # e.g. a non-finite Jacobian in Radau/BDF
                raise _Stop(t_old, -1, f"integrator {method} failed at t = {t_old:.6g} s: "
                                       f"{err}{events.failure_reason(self.plant)}") from None
        if solver.status == "failed":
            raise _Stop(solver.t, -1, f"integrator {method} failed at t = {solver.t:.6g} s: "
                                      f"{msg}{events.failure_reason(self.plant)}")

    def _adaptive_segment(self, tau_fn, a, b):
        n, solver = self.n, self._solver(tau_fn, a, b)
        while solver.status == "running":
            t_old = solver.t
            self._solver_step(solver)
            y = solver.y
            done = events.Step(t_old, solver.t, y[:n], y[n:], self.plant,
                               solver.step_size if solver.status == "running" else None,
                               solver.t < self.opts.t_final, _dense_state(solver, n))
            self._check(self.before, done)
            self._record_adaptive(solver, y)
            self.bar.update(solver.t)
            self._check(self.after, done)
        self.q, self.qd = solver.y[:n].copy(), solver.y[n:].copy()

    def _record_adaptive(self, solver, y):
        """Record an adaptive step's end, or the output times it passed (from its dense output)."""
        n, t_eval = self.n, self.opts.t_eval
        if t_eval is None:
            self.rec.add(solver.t, y[:n], y[n:])
            return
        dense = None
        while self.eval_pos < len(t_eval) and t_eval[self.eval_pos] <= solver.t * (1 + 1e-14) + 1e-300:
            te = t_eval[self.eval_pos]
            if te >= solver.t:
                ye = y
            else:
                if dense is None:
                    dense = solver.dense_output()
                ye = dense(te)
            self.rec.add(te, ye[:n], ye[n:])
            self.eval_pos += 1

    def _torques(self, t_out, Q, QD):
        """The applied torque at each output time (a held torque right-continuous at its sample instant)."""
        src, n, t_final = self.src, self.n, self.opts.t_final
        tau_samples = np.array(self.tau_samples).reshape(-1, n)
        if len(t_out) == 0:
            return np.zeros((0, n))
        if src.dt is not None:
            k = np.clip(np.searchsorted(self.sample_times[:len(tau_samples)], t_out + 1e-12 * max(t_final, 1.0),
                                        side="right") - 1, 0, max(len(tau_samples) - 1, 0))
            return tau_samples[k] if len(tau_samples) else np.zeros((len(t_out), n))
        if src.kind in ("zero", "constant"):
            return np.tile(src.constant, (len(t_out), 1))
        return np.array([src.continuous(t_out[i], Q[i], QD[i], None) for i in range(len(t_out))]).reshape(-1, n)

    def _result(self, status, message, t_stop, wall) -> SimulationResult:
        n = self.n
        t_out = np.array(self.rec.t)
        Q = np.array(self.rec.q).reshape(-1, n)
        QD = np.array(self.rec.qd).reshape(-1, n)
        # energies and friction row by row with the plant active at each time (right-continuous)
        starts = np.array([p[0] for p in self.plants])
        idx = np.searchsorted(starts, t_out, side="right") - 1 if len(t_out) else np.zeros(0, int)
        K, P, FR = np.empty(len(t_out)), np.empty(len(t_out)), np.zeros((len(t_out), n))
        for j, model in enumerate(self.models):
            rows = idx == j
            if np.any(rows):
                K[rows] = model.kinetic_energy(Q[rows], QD[rows])
                P[rows] = model.potential_energy(Q[rows])
                FR[rows] = model.friction_torque(QD[rows])
        stops = np.array([] if t_stop is None else [t_stop])
        return SimulationResult(t=t_out, q=Q, qd=QD, tau=self._torques(t_out, Q, QD), kinetic=K, potential=P,
                                success=status >= 0, status=status, message=message, nfev=int(self.nfev),
                                method=self.opts.method,
                                t_events={"plant_change": np.array(self.switch_times), "stop": stops},
                                plants=tuple(self.plants), controller_states=self.controller_states,
                                t_samples=self.sample_times[:len(self.tau_samples)],
                                tau_samples=np.array(self.tau_samples).reshape(-1, n), rtol=self.opts.rtol,
                                atol=self.opts.atol, dt=self.opts.dt, wall_time=wall, friction=FR)


def _dense_state(solver, n):
    """``s -> (q, qd)`` inside the solver's last step, from its dense output (made on first use)."""
    made = []

    def state_at(s):
        if not made:
            made.append(solver.dense_output())
        ys = made[0](s)
        return ys[:n], ys[n:]
    return state_at


# Many initial states at once: course_lib.batch (kept importable from here).
from .batch import BatchResult, simulate_batch  # noqa: E402
