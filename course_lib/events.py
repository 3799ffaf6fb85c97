"""The stop conditions of a simulation run, as event objects (scipy ``solve_ivp``'s pattern).

:func:`course_lib.simulate.simulate` checks a list of these after every integrator step.  Each has

``terminal``
    True: when it fires the run ends there (every stop condition here is terminal).
``status``
    The result's status when it fires: -1 (a failure: the run blew up or ran out of budget) or 1 (the
    user's ``stop_when``: a terminal event, ``success = True``), as in ``solve_ivp``.
``keeps_step``
    False: the step that fired is not kept (its state is the failure); True: the step is recorded
    first (the budget, the clock), or replaced by the located state (``stop_when``).
``check(step) -> Fired | None``
    ``step`` is a :class:`Step`: the step's start and end time, its end state, the plant, the step
    size of an adaptive method and ``state_at(s)``, the state at any ``s`` inside the step.

>>> import numpy as np
>>> ev = Runaway(speed=100.0)
>>> ev.terminal, ev.status
(True, -1)
>>> ev.check(Step(0.0, 0.5, np.zeros(2), np.array([0.0, -250.0]))).message
'runaway: joint 2 reached -250 rad/s at t = 0.5 s, beyond runaway_speed = 100 rad/s (a torque far too large for the arm?)'
>>> ev.check(Step(0.0, 0.5, np.zeros(2), np.zeros(2))) is None
True
"""
from __future__ import annotations

import time as _time
from dataclasses import dataclass
from typing import Callable, Optional

import numpy as np

__all__ = ["Step", "Fired", "StopEvent", "NonFinite", "Runaway", "EnergyBound", "StepCollapse", "StepBudget",
           "WallClock", "StopWhen", "LOCATE_ITERATIONS"]

#: Bisection steps that locate the time at which ``stop_when`` turns True inside a step (2^-50 of it).
LOCATE_ITERATIONS = 50


@dataclass
class Step:
    """One integrator step as the stop conditions see it."""

    t0: float                       # its start [s]
    t: float                        # its end [s]
    q: np.ndarray                   # the state at its end
    qd: np.ndarray
    plant: object = None            # the plant integrated (energies, the last failure's reason)
    step_size: Optional[float] = None   # an adaptive method's next step size
    more: bool = True               # the run needs more steps after this one
    state_at: Optional[Callable] = None  # s -> (q, qd) inside [t0, t]


@dataclass
class Fired:
    """A stop condition that fired: the message, and the located state when it replaces the step's end."""

    message: str
    t: float
    q: Optional[np.ndarray] = None
    qd: Optional[np.ndarray] = None


def failure_reason(plant) -> str:
    """`` (why)`` from the plant's last failure at a finite state, or nothing (a message's tail)."""
    return f" ({plant.last_error})" if plant is not None and getattr(plant, "last_error", None) else ""


class StopEvent:
    """A stop condition of a run (see the module's text)."""

    terminal = True
    status = -1
    keeps_step = False

    def check(self, step: Step) -> Fired | None:  # pragma: no cover - every event defines it
        raise NotImplementedError


class NonFinite(StopEvent):
    """A non-finite (nan or inf) angle or rate."""

    def check(self, step):
        if not (np.all(np.isfinite(step.q)) and np.all(np.isfinite(step.qd))):
            return Fired(f"the state became non-finite (nan or inf) at t = {step.t:.6g} s"
                         f"{failure_reason(step.plant)}", step.t)
        return None


class Runaway(StopEvent):
    """A joint turning faster than ``speed`` [rad/s]."""

    def __init__(self, speed: float):
        self.speed = float(speed)

    def check(self, step):
        k = int(np.argmax(np.abs(step.qd)))
        if abs(step.qd[k]) > self.speed:
            return Fired(f"runaway: joint {k + 1} reached {step.qd[k]:.4g} rad/s at t = {step.t:.6g} s, beyond "
                         f"runaway_speed = {self.speed:g} rad/s (a torque far too large for the arm?)", step.t)
        return None


class EnergyBound(StopEvent):
    """The energy ``K + P`` of the plant leaving ``bounds(E0) = (lo, hi)`` [J]."""

    def __init__(self, bounds: Callable, E0: float):
        self.bounds, self.E0 = bounds, float(E0)

    def check(self, step):
        K, P = step.plant.energies(step.q, step.qd)
        E = K + P
        lo, hi = self.bounds(self.E0)
        if not (lo <= E <= hi):
            return Fired(f"energy left energy_bound at t = {step.t:.6g} s: E = {E:.9g} J outside "
                         f"[{lo:.9g}, {hi:.9g}] J (E0 = {self.E0:.9g} J)", step.t)
        return None


class StepCollapse(StopEvent):
    """An adaptive method's step size below ``min_step`` [s] with the run unfinished."""

    def __init__(self, min_step: float, method: str):
        self.min_step, self.method = float(min_step), method

    def check(self, step):
        if step.more and step.step_size is not None and step.step_size < self.min_step:
            return Fired(f"the step size of {self.method} collapsed to {step.step_size:.3g} s at "
                         f"t = {step.t:.6g} s (a runaway or a singularity of the dynamics)", step.t)
        return None


class StepBudget(StopEvent):
    """More than ``max_steps`` steps (each step counts once, when checked)."""

    keeps_step = True

    def __init__(self, max_steps: int):
        self.max_steps, self.steps = int(max_steps), 0

    def check(self, step):
        self.steps += 1
        if self.steps >= self.max_steps and step.more:
            return Fired(f"the step budget max_steps = {self.max_steps} was used up at t = {step.t:.6g} s "
                         "(raise max_steps for a longer run)", step.t)
        return None


class WallClock(StopEvent):
    """More than ``limit`` seconds of computing since the event was made (read every 64 steps)."""

    keeps_step = True

    def __init__(self, limit: float):
        self.limit, self.steps, self.start = float(limit), 0, _time.perf_counter()

    def check(self, step):
        self.steps += 1
        if self.steps % 64 == 0 and _time.perf_counter() - self.start > self.limit:
            return Fired(f"wall_time_limit = {self.limit:g} s reached at t = {step.t:.6g} s", step.t)
        return None


class StopWhen(StopEvent):
    """The user's ``stop_when(t, q, qd) -> bool``, located inside the step by bisection: status 1."""

    status = 1
    keeps_step = True

    def __init__(self, fn: Callable):
        self.fn = fn

    def check(self, step):
        if not self.fn(step.t, step.q, step.qd):
            return None
        lo, hi, qh, qdh = step.t0, step.t, step.q, step.qd      # False at t0, else the run had stopped there
        for _ in range(LOCATE_ITERATIONS):
            if hi - lo <= 4.0 * np.finfo(float).eps * max(abs(hi), 1.0):
                break
            mid = 0.5 * (lo + hi)
            qm, qdm = step.state_at(mid)
            if self.fn(mid, qm, qdm):
                hi, qh, qdh = mid, qm, qdm
            else:
                lo = mid
        return Fired(f"stop_when returned True at t = {hi:.9g} s (located inside the step ending at "
                     f"{step.t:.6g} s)", hi, qh, qdh)
