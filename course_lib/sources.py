"""Torque sources and the controller protocol: what drives a simulated arm.

``torque`` of :func:`course_lib.simulate.simulate` may be ``None`` (zero), a constant array, a
function ``f(t, q, qd) -> tau`` or a controller following :class:`Controller` (the shape of
python-control's ``NonlinearIOSystem`` reduced to what an arm needs; the controllers of
:mod:`course_lib.controllers` and :mod:`course_lib.adaptive` follow it).  :class:`TorqueSource`
makes any of them one object whose calls are checked: a result that is not ``n`` numbers raises
:class:`TorqueShapeError` naming which source and when, an exception inside raises
:class:`TorqueFunctionError` with the time and the state.
"""
from __future__ import annotations

from typing import Any, Optional, Protocol, runtime_checkable

import numpy as np

from .plant import check_positive

__all__ = ["Controller", "TorqueSource", "TorqueShapeError", "TorqueFunctionError"]


@runtime_checkable
class Controller(Protocol):
    """What :func:`simulate` needs from a controller (module docstring, "Torque sources")."""

    dt: Optional[float]

    def initial_state(self) -> Any: ...

    def output(self, t: float, q: np.ndarray, qd: np.ndarray, state: Any) -> np.ndarray: ...

    def update(self, t: float, q: np.ndarray, qd: np.ndarray, state: Any) -> Any: ...


class TorqueShapeError(ValueError):
    """A torque function or controller returned the wrong shape (bad input, never a blow-up)."""


class TorqueFunctionError(RuntimeError):
    """A torque function or a controller raised: the message gives the time and the state, the
    original exception is its ``__cause__``."""


class TorqueSource:
    """A torque source normalised to the controller protocol, with its calls checked."""

    def __init__(self, torque, n):
        self.n = n
        self.dt = None
        self.stiff = False
        self.controller = None
        if torque is None:
            self.kind = "zero"
            self._const = np.zeros(n)
        elif hasattr(torque, "output") and callable(torque.output):
            self.kind = "controller"
            self.controller = torque
            dt = getattr(torque, "dt", None)
            self.dt = None if dt is None else check_positive(dt, "controller dt (None: continuous time)")
            self.stiff = bool(getattr(torque, "stiff", False))
        elif callable(torque):
            self.kind = "function"
            self._f = torque
        else:
            c = np.asarray(torque, dtype=float)
            if c.shape != (n,) or not np.all(np.isfinite(c)):
                raise ValueError(f"torque must be None, a finite array of shape ({n},), a function "
                                 f"f(t, q, qd) or a controller; got an array of shape {c.shape}: {torque!r}")
            self.kind = "constant"
            self._const = c

    @property
    def constant(self) -> np.ndarray:
        """The torque [N m] of a zero or constant source."""
        return self._const

    def _what(self):
        return "controller output" if self.kind == "controller" else "torque function"

    def _check(self, tau, t):
        try:
            arr = np.asarray(tau, dtype=float)
        except (TypeError, ValueError):
            raise TorqueShapeError(f"torque: the {self._what()} returned {tau!r} ({type(tau).__name__}) at "
                                    f"t = {t:g} s; expected numbers, an array of shape ({self.n},) [N m]") from None
        if arr.shape != (self.n,):
            raise TorqueShapeError(f"torque: the {self._what()} returned shape {arr.shape} at t = {t:g} s; "
                                    f"expected ({self.n},)")
        return arr

    def call(self, fn, t, q, qd, *state):
        """``fn(t, q, qd[, state])`` checked; an exception inside it is wrapped with the time and state."""
        try:
            tau = fn(t, q, qd, *state)
        except Exception as exc:
            name = getattr(fn, "__qualname__", type(fn).__name__)
            raise TorqueFunctionError(
                f"torque: the {'controller' if self.kind == 'controller' else 'torque function'} {name} raised {type(exc).__name__}: {exc} at t = {t:.6g} s, "
                f"q = {np.asarray(q).tolist()} rad, qd = {np.asarray(qd).tolist()} rad/s") from exc
        return self._check(tau, t)

    def call_update(self, t, q, qd, state):
        """The sampled controller's next state; an exception inside is wrapped with the time and state."""
        try:
            return self.controller.update(t, q, qd, state)
        except Exception as exc:
            raise TorqueFunctionError(
                f"torque: the controller's update raised {type(exc).__name__}: {exc} at t = {t:.6g} s, "
                f"q = {np.asarray(q).tolist()} rad, qd = {np.asarray(qd).tolist()} rad/s") from exc

    def continuous(self, t, q, qd, state=None):
        if self.kind in ("zero", "constant"):
            return self._const
        if self.kind == "function":
            return self.call(self._f, t, q, qd)
        return self.call(self.controller.output, t, q, qd, state)
