"""What the integrators run on: a robot's model behind the integrator interface, the input checks
that :func:`course_lib.simulate.simulate` and :func:`course_lib.batch.simulate_batch` share, and the
progress display of long runs.
"""
from __future__ import annotations

import math
import sys
import time as _time

import numpy as np

from .model import GeneratedModel, Model, model_for

__all__ = ["Plant", "Progress", "check_vector", "check_positive", "PROGRESS_AFTER"]

#: A run shows its progress by itself once it has taken this long [s] (``progress=None``).
PROGRESS_AFTER = 5.0
#: The difference steps of :meth:`Plant.canonical_force`, in units of ``e``.
_STEPS = np.array([1.0, -1.0, 2.0, -2.0])
_NO_GRAVITY = np.zeros(3)
_STEPS.setflags(write=False)
_NO_GRAVITY.setflags(write=False)


class Plant:
    """The dynamics of one robot: its model (:func:`course_lib.compile`), or for the forward dynamics
    an object ``dynamics`` with ``forward_dynamics(q, qd, tau)`` without the robot argument."""

    def __init__(self, robot, module=None):
        if isinstance(module, Model):
            robot, module = module, None
        elif module is not None and hasattr(module, "ROBOT_DIGEST"):      # a generated module: checked
            robot, module = GeneratedModel(getattr(robot, "robot", robot), module=module), None
        self.model = model_for(robot)
        self.robot = self.model.robot
        self.module = module
        self.last_error = None
        if module is not None and not callable(getattr(module, "forward_dynamics", None)):
            raise ValueError(f"dynamics must be a model (course_lib.compile) or provide forward_dynamics(q, qd, tau); "
                             f"got {module!r}")

    def forward_dynamics(self, q, qd, tau):
        """``qdd`` [rad/s^2]; NaN where the dynamics are undefined (a non-finite input, M singular).

        NaN lets the run stop through the finite-state check with a partial
        result (its message says why), and lets an implicit solver reject a wild trial state.
        """
        try:
            if self.module is not None:
                return np.asarray(self.module.forward_dynamics(q, qd, tau), dtype=float)
            return self.model.forward_dynamics(q, qd, tau)
        except np.linalg.LinAlgError as err:
            # the reason a run stops with: a failure at a finite state is kept over the NaN it then spreads
            if self.last_error is None or bool(np.all(np.isfinite(q)) and np.all(np.isfinite(qd))):
                self.last_error = str(err)
            return np.full(np.shape(q), np.nan)

    def mass_matrix(self, q):
        return self.model.mass_matrix(q)

    def canonical_force(self, q, v):
        """``dK/dq - g(q) = Mdot(q, v) v - RNEA(q, v, 0)`` [N m], the force of the implicit midpoint rule.

        From Lagrange's equation ``RNEA(q, v, 0) = Mdot v - dK/dq + g``.
        ``Mdot v = d/ds [M(q + s v) v]`` at ``s = 0`` by the fourth-order central
        difference ``[8 (f(e) - f(-e)) - (f(2e) - f(-2e))] / (12 e)`` with
        ``f(s) = M(q + s v) v`` (the recursion with ``qd = 0``, ``qdd = v``, no
        gravity) and ``e |v|_inf = 1e-3 rad``: relative error near 1e-12, five
        batched recursions, no ``dM/dq`` tensor.  Always the model.
        """
        q = np.asarray(q, dtype=float)
        v = np.asarray(v, dtype=float)
        if q.ndim == 1 and v.ndim == 1:  # one state (what an integrator step asks for): fewer small arrays
            vmax = np.max(np.abs(v))
            e = 1e-3 / vmax if vmax > 0 else 0.0
            qq = q + (_STEPS[:, None] * e) * v                       # rows q + e v, q - e v, q + 2e v, q - 2e v
            vv = np.empty_like(qq)
            vv[:] = v
            f = self.model.inverse_dynamics(qq, np.zeros_like(qq), vv, _NO_GRAVITY)
            Mdot_v = (8.0 * (f[0] - f[1]) - (f[2] - f[3])) / (12.0 * e) if e > 0 else np.zeros_like(v)
            return Mdot_v - self.model.inverse_dynamics(q, v, np.zeros_like(v))
        qb = np.atleast_2d(q)
        vb = np.atleast_2d(v)
        S, n = qb.shape
        vmax = np.max(np.abs(vb), axis=1, keepdims=True)
        e = np.where(vmax > 0, 1e-3 / np.where(vmax > 0, vmax, 1.0), 0.0)
        qq = (qb[None] + _STEPS[:, None, None] * e[None] * vb[None]).reshape(4 * S, n)
        vv = np.broadcast_to(vb, (4, S, n)).reshape(4 * S, n)
        f = self.model.inverse_dynamics(qq, np.zeros_like(qq), vv, np.zeros(3)).reshape(4, S, n)
        with np.errstate(divide="ignore", invalid="ignore"):
            Mdot_v = np.where(e > 0, (8.0 * (f[0] - f[1]) - (f[2] - f[3])) / (12.0 * np.where(e > 0, e, 1.0)), 0.0)
        h = self.model.inverse_dynamics(qb, vb, np.zeros_like(vb))
        out = Mdot_v - h
        return out[0] if np.ndim(q) == 1 else out

    def energies(self, q, qd):
        return self.model.kinetic_energy(q, qd), self.model.potential_energy(q)


def _progress_stream():
    """Where a progress bar goes: stderr in a terminal, stdout in a notebook's kernel (JupyterLab shows
    stderr on red, as an error; a carriage return redraws the line in either)."""
    return sys.stdout if type(sys.stderr).__module__.startswith("ipykernel") else sys.stderr


class Progress:
    """A plain text progress bar with the time left, on stderr in a terminal and on stdout in a notebook.

    ``enabled``: True shows it from the start, False never, None (the default of :func:`simulate`)
    once a run has taken :data:`PROGRESS_AFTER` seconds.  The wall clock only decides what is
    shown, never what is computed.
    """

    def __init__(self, enabled, total, label="simulate"):
        self.mode = enabled
        self.enabled = bool(enabled)
        self.total = float(total)
        self.label = label
        self.last = -1
        self.start = _time.perf_counter()
        self.next_check = 0
        if self.enabled:
            self.update(0.0)

    def update(self, done):
        if not self.enabled:
            if self.mode is not None:
                return
            self.next_check -= 1
            if self.next_check > 0:
                return
            self.next_check = 200
            if _time.perf_counter() - self.start < PROGRESS_AFTER:
                return
            self.enabled = True
        frac = min(max(done / self.total, 0.0), 1.0)
        pct = int(100 * frac)
        if pct != self.last:
            self.last = pct
            bar = "#" * (pct // 4) + "-" * (25 - pct // 4)
            elapsed = _time.perf_counter() - self.start
            left = f", about {elapsed * (1 - frac) / frac:.0f} s left" if frac > 0 else ""
            stream = _progress_stream()
            stream.write(f"\r{self.label} [{bar}] {pct:3d}% ({elapsed:.0f} s{left})   ")
            stream.flush()

    def close(self):
        if self.enabled:
            stream = _progress_stream()
            stream.write("\n")
            stream.flush()


def check_vector(x, n, name):
    """``x`` as a finite float vector of shape (n,), or a ValueError naming ``name`` and the value."""
    a = np.asarray(x, dtype=float)
    if a.shape != (n,):
        raise ValueError(f"{name} must have shape ({n},) for this {n}-joint robot; got shape {a.shape}: {x!r}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite; got {x!r}")
    return a.copy()


def check_positive(x, name):
    """``x`` as a positive finite float, or a ValueError naming ``name`` and the value."""
    try:
        v = float(x)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a positive number [s]; got {x!r}") from None
    if not (math.isfinite(v) and v > 0):
        raise ValueError(f"{name} must be a positive number [s]; got {x!r}")
    return v
