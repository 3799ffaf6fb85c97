"""The model object: one robot's dynamics behind one backend, ``model = course_lib.compile(robot)``.

A model owns what its backend needs, prepared once (the packed parameter arrays, the compiled
kernels' parameter table, a generated module), so a call only checks shapes and computes::

    model = course_lib.compile(robot, backend="numba")     # or "numpy", "reference", "generated"
    tau = model.inverse_dynamics(q, qd, qdd)               # M(q) qdd + C(q, qd) qd + g(q)

Every method takes one state (``q`` of shape ``(n,)``) or a batch (``(N, n)``); single states
broadcast against batches; vectors come back ``(n,)``/``(N, n)``, matrices ``(n, n)``/``(N, n, n)``,
energies ``()``/``(N,)``.  Units: rad, rad/s, rad/s^2, N m, kg m^2, J; ``gravity`` (base frame,
m/s^2) is the robot's unless given.

Backends (one class each, all tested against the reference through one parametrised suite,
``tests/test_model.py``):

``"numpy"`` (:class:`NumpyModel`, the default when numba is not installed)
    Pure numpy, fast (:mod:`course_lib.dynamics_numpy`): the recursions of the compiled kernels
    (recursive Newton-Euler, a composite-rigid-body ``M``, the kinetic energy from link velocities)
    written out on the robot's constants, Python floats for one state and one vectorised pass for a
    batch; ``dM/dq`` by complex steps through its ``M``.
``"reference"`` (:class:`ReferenceModel`)
    The readable reference (:mod:`course_lib.reference`), the one every other backend is tested
    against and the one to read for teaching: recursive Newton-Euler, ``M`` by unit accelerations,
    the kinetic energy from link velocities, in numpy arrays of 3-vectors (tens of times slower).
``"numba"`` (:class:`NumbaModel`, the default when numba is installed)
    Compiled kernels (:mod:`course_lib.dynamics_fast`): the same recursion, a composite-rigid-body
    ``M`` and a Cholesky forward dynamics, one loop over the batch.
``"generated"`` (:class:`GeneratedModel`)
    A standalone module derived symbolically for this robot with its numbers substituted
    (:mod:`course_lib.codegen`; the shipped robots' modules are precomputed).  Gravity is one of
    its numbers: another gravity than the robot's raises (zero gravity is allowed).

``"pinocchio"`` (:class:`course_lib.pinocchio_model.PinocchioModel`, needs the ``pin`` package)
    Pinocchio's ``rnea`` and ``crba``, one state at a time: an independent implementation.

Adding a backend is one subclass of :class:`Model` that defines ``_inverse_dynamics`` and
``_mass_matrix`` on batches (and overrides any other ``_method`` it computes faster), plus one
entry in :data:`BACKENDS`.

Drive terms (motor inertia and joint friction, per link in the robot file, zero by default) are
added here, once for every backend, on the joint side and never inside the rigid-body recursions
(the backends stay rigid-body only).  With ``armature`` ``A = diag(a_i)`` [kg m^2], ``viscous``
``b_i`` [N m s/rad] and the Coulomb pair ``(c+_i, c-_i)`` [N m] (``c- <= 0``)::

    sigma  = tanh(qd / coulomb_velocity)                       # the regularised sign of qd
    f(qd)  = b qd + c+ max(sigma, 0) + c- max(-sigma, 0)       # friction torque, elementwise
    tau    = (M(q) + A) qdd + C(q, qd) qd + g(q) + f(qd)       # inverse_dynamics
    qdd    = (M(q) + A)^-1 (tau - C(q, qd) qd - g(q) - f(qd))  # forward_dynamics
    K      = 1/2 qd' (M(q) + A) qd                             # kinetic_energy

``mass_matrix`` is ``M + A``; ``gravity_vector``, ``coriolis_vector``, ``coriolis_matrix`` and
``mass_matrix_derivatives`` are the rigid body's alone.  Friction dissipates: ``qd . f(qd) >= 0``, so
along a run ``dE/dt = qd . tau - qd . f(qd)``.  Why a regularised sign, its velocity scale and the
stiffness it brings: ``docs/friction.md``.  The Pinocchio backend gets the armature from
``pinocchio.Model.armature`` (an independent route to ``M + A``) and the friction from here.

A mass matrix that is singular to round-off (a massless or inertia-free wrist) makes forward
dynamics undefined: every backend raises :class:`SingularMassMatrixError` naming the robot and the
state instead of returning huge accelerations.
"""
from __future__ import annotations

import operator

import numpy as np

from . import dynamics_numpy, reference
from .kinematics import as_batch, com_positions, packed

try:  # the compiled path is optional (extra "fast")
    from . import dynamics_fast as _fast
except ImportError:  # pragma: no cover - exercised only without numba
    _fast = None
else:
    # numba's first call in a process sets up its code generator (about a second, even with every kernel
    # in the on-disk cache): do that in the background from import, so that a fresh kernel's first
    # dynamics call only loads its kernel.  Nothing is computed there, so no result depends on it.
    import os
    import threading

    _setup = threading.Thread(target=_fast.prewarm, name="course_lib numba set-up", daemon=True)
    _setup.start()
    # The set-up holds numba's compiler lock, and a process forked meanwhile (a multiprocessing pool's
    # default start on Linux, just after the import) would find it held for ever: its first kernel call
    # would hang.  So a fork waits for the set-up to end (a second, once; bounded against any deadlock).
    if hasattr(os, "register_at_fork"):
        os.register_at_fork(before=lambda: _setup.join(timeout=60.0))

__all__ = ["Model", "NumpyModel", "ReferenceModel", "NumbaModel", "GeneratedModel", "BACKENDS", "backend_class",
           "compile", "model_for", "as_robot",
           "default_backend", "SingularMassMatrixError", "SINGULAR_PIVOT_RTOL"]

#: Relative pivot tolerance of the Cholesky factorisation: ``M`` counts as singular when a pivot
#: ``d_j <= SINGULAR_PIVOT_RTOL * max_k M_kk``, i.e. fewer than 3 of the 16 digits survive.
SINGULAR_PIVOT_RTOL = 1e-13


class SingularMassMatrixError(np.linalg.LinAlgError):
    """The mass matrix of a state is singular (to round-off): forward dynamics is undefined there."""


_F64 = np.dtype(np.float64)
_ND = np.ndarray
_ROW = operator.itemgetter(None)  # a -> a[None]: one state as a batch of one, a view
_ZERO3 = np.zeros(3)
_ZERO3.setflags(write=False)


class Model:
    """The dynamics of one robot behind one backend (module docstring).

    Attributes
    ----------
    robot : Robot
    n : int
        Number of joints.
    backend : str
        The backend's name.
    gravity : ndarray (3,)
        The robot's gravity [m/s^2], read-only.
    packed : kinematics.Packed
        The robot's packed parameter arrays.
    armature, viscous : ndarray (n,)
        The links' drive terms [kg m^2], [N m s/rad] (zero for the theses' robots), read-only.
    coulomb : ndarray (n, 2)
        The Coulomb pairs ``(positive, negative)`` [N m], read-only.
    coulomb_velocity : float
        Velocity scale of the regularised sign [rad/s].
    """

    backend = "abstract"
    #: True when the backend's own M and inverse dynamics already hold the armature (Pinocchio's
    #: ``Model.armature``); otherwise this class adds ``diag(armature)``.
    backend_armature = False

    def __init__(self, robot):
        self.robot = robot
        self.n = robot.n
        self.packed = packed(robot)
        self.gravity = self.packed.gravity
        self.armature = np.array([ln.armature for ln in robot.links], dtype=float)
        self.viscous = np.array([ln.viscous for ln in robot.links], dtype=float)
        self.coulomb = np.array([ln.coulomb for ln in robot.links], dtype=float).reshape(self.n, 2)
        for a in (self.armature, self.viscous, self.coulomb):
            a.setflags(write=False)
        self.coulomb_velocity = float(robot.coulomb_velocity)
        self._add_armature = bool(np.any(self.armature)) and not self.backend_armature
        self._friction = bool(np.any(self.viscous) or np.any(self.coulomb))
        self._coulomb = bool(np.any(self.coulomb))
        self._drive = self._add_armature or self._friction

    def __repr__(self) -> str:
        return f"<{type(self).__name__} of {self.robot.name!r}, {self.n} joints, backend {self.backend!r}>"

    def __reduce__(self):
        """Pickled (sent to another process) or deep-copied, a model is its robot's model built again: its
        tables read-only as here and, for numba, of the types the kernels were compiled for (unpickled
        arrays are writable, which numba would compile a second time for).  A backend whose constructor
        takes more than the robot overrides this."""
        return type(self), (self.robot,)

    # ------------------------------------------------------------------ shapes and arguments

    def _states(self, *arrays, names):
        """Broadcast q-like arrays to a common (N, n) float batch; return them and the single flag."""
        n = self.n
        shape = (n,)
        for a in arrays:  # fast path (single calls): every argument one float64 state of shape (n,)
            if type(a) is not np.ndarray or a.dtype is not _F64 or a.shape != shape:
                break
        else:
            return list(map(_ROW, arrays)), True
        out, singles = [], []
        for a, name in zip(arrays, names):
            b, s = as_batch(a, n, name)
            out.append(b)
            singles.append(s)
        N = max(b.shape[0] for b in out)
        for b, name in zip(out, names):
            if b.shape[0] not in (1, N):
                raise ValueError(f"{name} has {b.shape[0]} states but another argument has {N}")
        out = [b if b.shape[0] == N else np.broadcast_to(b, (N, n)) for b in out]
        return out, all(singles)

    def _g(self, gravity):
        if gravity is None:
            return self.gravity
        g = np.asarray(gravity, dtype=float)
        if g.shape != (3,) or not np.all(np.isfinite(g)):
            raise ValueError(f"gravity must be a finite 3-vector [m/s^2]; got {gravity!r}")
        return g

    # ------------------------------------------------------------------ what a backend provides
    # Every hook takes float batches (N, n) and a gravity 3-vector and returns batches.

    def _inverse_dynamics(self, q, qd, qdd, g):
        raise NotImplementedError

    def _mass_matrix(self, q):
        raise NotImplementedError

    def _gravity_vector(self, q, g):
        z = np.zeros_like(q)
        return self._inverse_dynamics(q, z, z, g)

    def _coriolis_vector(self, q, qd):
        return self._inverse_dynamics(q, qd, np.zeros_like(q), _ZERO3)

    def _coriolis_matrix(self, q, qd):
        return reference.christoffel_coriolis(self._mass_matrix_derivatives(q), qd)

    def _mass_matrix_derivatives(self, q):
        return reference.mass_matrix_derivatives(self.packed, q)

    def _forward_dynamics(self, q, qd, tau, g):
        """``(qdd, bad)``: accelerations and the first sample with a singular M (-1: none)."""
        h = self._inverse_dynamics(q, qd, np.zeros_like(q), g)
        return cholesky_solve(self._mass_matrix(q), tau - h)

    def _kinetic_energy(self, q, qd):
        return 0.5 * np.einsum("Si,Sij,Sj->S", qd, self._mass_matrix(q), qd)

    def _potential_energy(self, q, g):
        c = com_positions(self.robot, q)
        return -np.einsum("i,Sij,j->S", self.packed.mass, c, g)

    # ------------------------------------------------------------------ drive terms (module docstring)

    def _friction_torque(self, qd):
        """``f(qd)`` of a batch (N, n): viscous plus Coulomb with the regularised sign."""
        f = qd * self.viscous
        if self._coulomb:
            sigma = np.tanh(qd / self.coulomb_velocity)
            f = f + self.coulomb[:, 0] * np.maximum(sigma, 0.0) + self.coulomb[:, 1] * np.maximum(-sigma, 0.0)
        return f

    def _drive_torque(self, qd, qdd):
        """``A qdd + f(qd)`` of a batch (the armature only where the backend does not hold it)."""
        out = self._friction_torque(qd) if self._friction else np.zeros(np.shape(qd))
        return out + qdd * self.armature if self._add_armature else out

    def friction_torque(self, qd):
        """Joint friction ``f(qd) = b qd + c+ max(sigma, 0) + c- max(-sigma, 0)`` [N m],
        ``sigma = tanh(qd / coulomb_velocity)`` (module docstring), ``(n,)`` or ``(N, n)``.

        The torque friction takes from the motors (it opposes the motion: ``qd . f(qd) >= 0``);
        zero for a robot without drive terms.
        """
        qdb, single = as_batch(qd, self.n, "qd")
        f = self._friction_torque(qdb)
        return f[0] if single else f

    # ------------------------------------------------------------------ the public methods

    def inverse_dynamics(self, q, qd, qdd, gravity=None):
        """Joint torques ``tau = (M(q) + A) qdd + C(q, qd) qd + g(q) + f(qd)`` [N m] (Hoifodt 2011
        eq 3.24-3.38 for the rigid body; ``A``, ``f`` the drive terms of the module docstring).

        q, qd, qdd: joint angles [rad], rates [rad/s], accelerations [rad/s^2], ``(n,)`` or ``(N, n)``.
        """
        (qb, qdb, qddb), single = self._states(q, qd, qdd, names=("q", "qd", "qdd"))
        tau = self._inverse_dynamics(qb, qdb, qddb, self._g(gravity))
        if self._drive:
            tau = tau + self._drive_torque(qdb, qddb)
        return tau[0] if single else tau

    def mass_matrix(self, q):
        """Joint-space inertia matrix ``M(q) + diag(armature)`` [kg m^2], symmetric positive definite,
        ``(n, n)`` or ``(N, n, n)``."""
        qb, single = as_batch(q, self.n)
        M = self._mass_matrix(qb)
        if self._add_armature:
            M = M + np.diag(self.armature)
        return M[0] if single else M

    def gravity_vector(self, q, gravity=None):
        """Gravity torques ``g(q) = dP/dq`` [N m]: the torques that hold the arm at rest at ``q``."""
        qb, single = as_batch(q, self.n)
        G = self._gravity_vector(qb, self._g(gravity))
        return G[0] if single else G

    def coriolis_vector(self, q, qd):
        """Coriolis and centrifugal torques ``C(q, qd) qd`` [N m]: inverse dynamics at ``qdd = 0``, no gravity."""
        (qb, qdb), single = self._states(q, qd, names=("q", "qd"))
        h = self._coriolis_vector(qb, qdb)
        return h[0] if single else h

    def coriolis_matrix(self, q, qd):
        """Coriolis matrix ``C(q, qd)`` [N m s] from the Christoffel symbols of ``M``.

        ``C_ij = sum_k c_ijk qd_k``, ``c_ijk = 1/2 (dM_ij/dq_k + dM_ik/dq_j - dM_jk/dq_i)``: the choice
        for which ``Mdot - 2C`` is skew-symmetric (Spong et al. 2006 eq 7.48-7.52; Son 1993 eq 3.29).
        """
        (qb, qdb), single = self._states(q, qd, names=("q", "qd"))
        C = self._coriolis_matrix(qb, qdb)
        return C[0] if single else C

    def mass_matrix_derivatives(self, q):
        """``dM/dq_k`` for every k [kg m^2/rad], entry ``[..., k, i, j]``, exact to round-off (complex steps)."""
        qb, single = as_batch(q, self.n)
        dM = self._mass_matrix_derivatives(qb)
        return dM[0] if single else dM

    def forward_dynamics(self, q, qd, tau, gravity=None):
        """Joint accelerations ``qdd = (M(q) + A)^-1 (tau - C(q, qd) qd - g(q) - f(qd))`` [rad/s^2] by Cholesky.

        Raises
        ------
        SingularMassMatrixError
            When ``M`` of some state is singular to round-off (:data:`SINGULAR_PIVOT_RTOL`); the message
            names the robot, the state and its index in the batch.
        """
        (qb, qdb, taub), single = self._states(q, qd, tau, names=("q", "qd", "tau"))
        g = self._g(gravity)
        if self._friction:
            taub = taub - self._friction_torque(qdb)
        if self._add_armature:
            h = self._inverse_dynamics(qb, qdb, np.zeros_like(qb), g)
            qdd, bad = cholesky_solve(self._mass_matrix(qb) + np.diag(self.armature), taub - h)
        else:
            qdd, bad = self._forward_dynamics(qb, qdb, taub, g)
        if bad >= 0:
            where = "" if single else f" (sample {bad} of {qb.shape[0]})"
            raise SingularMassMatrixError(
                f"{self.robot.name}: the mass matrix is singular at q = {qb[bad].tolist()} rad{where}, so "
                f"forward dynamics is undefined there (a link without mass or inertia at the end of the arm, "
                f"or a non-finite state); backend {self.backend!r}")
        return qdd[0] if single else qdd

    def kinetic_energy(self, q, qd):
        """Kinetic energy ``K = 1/2 qd' (M(q) + A) qd`` [J] (Hoifodt 2011 eq 6.31; ``A`` the armature:
        the rotors' energy), ``()`` or ``(N,)``."""
        (qb, qdb), single = self._states(q, qd, names=("q", "qd"))
        K = self._kinetic_energy(qb, qdb)
        if self._add_armature:
            K = K + 0.5 * (qdb * qdb) @ self.armature
        return K[0] if single else K

    def potential_energy(self, q, gravity=None):
        """Potential energy ``P = -sum_i m_i gravity . c_i(q)`` [J], zero at the base-frame origin.

        With gravity ``(0, 0, -g)`` this is Hoifodt's ``sum m_i g h_ci`` (eq 6.32), ``h_ci`` the height of
        link i's centre of mass above the base frame.
        """
        qb, single = as_batch(q, self.n)
        P = self._potential_energy(qb, self._g(gravity))
        return P[0] if single else P

    def total_energy(self, q, qd, gravity=None):
        """Total mechanical energy ``K + P`` [J]; constant along a zero-torque run without friction
        (with friction it falls at the rate ``qd . f(qd)``)."""
        return self.kinetic_energy(q, qd) + self.potential_energy(q, gravity)


def cholesky_solve(M, b, rtol=SINGULAR_PIVOT_RTOL):
    """Solve ``M x = b`` for batches M (N, n, n), b (N, n) by Cholesky; return ``(x, bad)``.

    ``bad`` is the first sample whose M is singular to the relative pivot tolerance ``rtol``
    (a pivot ``L_jj^2 <= rtol max_k M_kk``, or M not positive definite), -1 when there is none;
    the rows of such samples are NaN.
    """
    N, n = b.shape
    scale = np.max(np.diagonal(M, axis1=1, axis2=2), axis=1)
    try:
        L = np.linalg.cholesky(M)
        ok = np.all(np.diagonal(L, axis1=1, axis2=2) ** 2 > rtol * scale[:, None], axis=1)
    except np.linalg.LinAlgError:
        L = np.zeros_like(M)
        ok = np.zeros(N, dtype=bool)
        for s in range(N):
            try:
                L[s] = np.linalg.cholesky(M[s])
            except np.linalg.LinAlgError:
                continue
            ok[s] = np.all(np.diagonal(L[s]) ** 2 > rtol * scale[s])
    ok &= np.isfinite(scale)
    x = np.full((N, n), np.nan)
    if ok.any():
        Lk = L[ok]
        y = np.linalg.solve(Lk, b[ok][..., None])
        x[ok] = np.linalg.solve(np.swapaxes(Lk, -1, -2), y)[..., 0]
    bad = -1 if ok.all() else int(np.argmin(ok))
    return x, bad


class NumpyModel(Model):
    """The fast pure-numpy backend (:mod:`course_lib.dynamics_numpy`) on the robot's constants, prepared once."""

    backend = "numpy"

    def __init__(self, robot):
        super().__init__(robot)
        self.tables = dynamics_numpy.Tables(self.packed)
        self._g0 = self.packed.gravity0(self.gravity)

    def _inverse_dynamics(self, q, qd, qdd, g):
        g0 = self._g0 if g is self.gravity else self.packed.gravity0(g)
        return dynamics_numpy.inverse_dynamics(self.tables, q, qd, qdd, g0)

    def _mass_matrix(self, q):
        return dynamics_numpy.mass_matrix(self.tables, q)

    def _mass_matrix_derivatives(self, q):   # complex steps through this backend's M (analytic in q)
        return reference.complex_step_jacobian(self._mass_matrix, q, self.n)

    def _kinetic_energy(self, q, qd):        # link by link (eq 6.30): cheaper than M, and independent of it
        return dynamics_numpy.kinetic_energy(self.tables, q, qd)


class ReferenceModel(Model):
    """The readable reference backend (:mod:`course_lib.reference`)."""

    backend = "reference"

    def _inverse_dynamics(self, q, qd, qdd, g):
        return reference.rnea(self.packed, q, qd, qdd, g)

    def _mass_matrix(self, q):
        return reference.mass_matrix(self.packed, q)

    def _kinetic_energy(self, q, qd):  # link by link (eq 6.30): a route independent of M
        return reference.kinetic_energy(self.packed, q, qd)


class NumbaModel(Model):
    """Compiled kernels (:mod:`course_lib.dynamics_fast`) on a parameter table owned by the model."""

    backend = "numba"

    def __init__(self, robot):
        if _fast is None:
            raise RuntimeError("backend 'numba' needs numba: install the extra course_lib[fast]")
        super().__init__(robot)
        self.params = _fast.kernel_params(self.packed)
        self._g0 = np.array(self.packed.gravity0(self.gravity))   # DH frame 0; writable, C-contiguous
        self._shape = (self.n,)
        self._rest = np.zeros(self.n)             # qd = qdd = 0 of gravity_vector (the kernels only read it)
        _fast.seal_single_kernels(self.params, self._g0)

    # One state, the robot's gravity, float64 vectors of n entries: straight to the one-state kernels (what a
    # simulation or a controller calls thousands of times).  Their layout and writability need no test here:
    # the sealed kernels take any float64 vector (dynamics_fast.seal_single_kernels), and raise TypeError,
    # never compile, for anything else.  Any other argument takes the general path.

    def inverse_dynamics(self, q, qd, qdd, gravity=None):
        if (gravity is None and type(q) is type(qd) is type(qdd) is _ND and q.dtype is qd.dtype is qdd.dtype is _F64
                and q.shape == qd.shape == qdd.shape == self._shape):
            out = np.empty(self.n)
            try:
                _fast.rnea_single(self.params, q, qd, qdd, self._g0, out)
            except TypeError:
                pass
            else:
                if self._drive:
                    out += self._drive_torque(qd, qdd)
                return out
        return super().inverse_dynamics(q, qd, qdd, gravity)

    def mass_matrix(self, q):
        if type(q) is _ND and q.dtype is _F64 and q.shape == self._shape:
            out = np.empty((self.n, self.n))
            try:
                _fast.crba_single(self.params, q, out)
            except TypeError:
                pass
            else:
                if self._add_armature:
                    out.flat[::self.n + 1] += self.armature
                return out
        return super().mass_matrix(q)

    def gravity_vector(self, q, gravity=None):
        if gravity is None and type(q) is _ND and q.dtype is _F64 and q.shape == self._shape:
            out = np.empty(self.n)
            try:
                _fast.rnea_single(self.params, q, self._rest, self._rest, self._g0, out)
            except TypeError:
                pass
            else:
                return out
        return super().gravity_vector(q, gravity)

    def forward_dynamics(self, q, qd, tau, gravity=None):
        if (gravity is None and not self._add_armature and type(q) is type(qd) is type(tau) is _ND
                and q.dtype is qd.dtype is tau.dtype is _F64 and q.shape == qd.shape == tau.shape == self._shape):
            t = tau - self._friction_torque(qd) if self._friction else tau
            out = np.empty(self.n)
            try:
                if _fast.forward_dynamics_single(self.params, q, qd, t, self._g0, SINGULAR_PIVOT_RTOL, out):
                    return out
            except TypeError:
                pass
        return super().forward_dynamics(q, qd, tau, gravity)     # also words the error of a singular M

    def _inverse_dynamics(self, q, qd, qdd, g):
        return _fast.rnea(self.params, q, qd, qdd, self.packed.gravity0(g))

    def _mass_matrix(self, q):
        return _fast.crba(self.params, q)

    def _forward_dynamics(self, q, qd, tau, g):
        return _fast.forward_dynamics(self.params, q, qd, tau, self.packed.gravity0(g), SINGULAR_PIVOT_RTOL)


#: The functions every generated module defines (:mod:`course_lib.codegen`).
GENERATED_FUNCTIONS = ("inverse_dynamics", "mass_matrix", "coriolis_matrix", "coriolis_vector", "gravity_vector",
                       "forward_dynamics", "kinetic_energy", "potential_energy")


class GeneratedModel(Model):
    """A generated standalone module for this robot (:mod:`course_lib.codegen`).

    Parameters
    ----------
    robot : Robot
    module : module, optional
        A module written by ``python -m course_lib derive`` for exactly this robot (its
        ``ROBOT_DIGEST`` equals ``robot.digest``); default: the precomputed one of a shipped robot,
        else one derived now (seconds for six joints by Newton-Euler).
    method : {"newton-euler", "lagrange"}
        The derivation route when the module is found or derived here.
    """

    backend = "generated"
    __reduce__ = object.__reduce__   # its module is not data: a generated model does not pickle

    def __init__(self, robot, module=None, method="newton-euler"):
        super().__init__(robot)
        if module is None:
            from . import codegen  # deriving needs sympy: only when asked for
            module = codegen.module_for(robot, method)
        missing = [f for f in GENERATED_FUNCTIONS if not callable(getattr(module, f, None))]
        name = getattr(module, "__name__", repr(module))
        if missing:
            raise ValueError(f"generated module {name} lacks {missing}: regenerate it with "
                             f"python -m course_lib derive")
        digest = getattr(module, "ROBOT_DIGEST", None)
        if digest != robot.digest:
            raise ValueError(f"generated module {name} (for {getattr(module, 'ROBOT_NAME', '?')!r}) was not derived "
                             f"for robot {robot.name!r}: ROBOT_DIGEST {digest!r} != robot.digest {robot.digest!r}")
        self.module = module
        self.method = getattr(module, "METHOD", method)

    def _check_gravity(self, g, what):
        if g is self.gravity or np.array_equal(g, self.gravity):
            return True
        if not np.any(g):
            return False
        raise ValueError(f"{what}: the generated module of {self.robot.name!r} has gravity "
                         f"{self.gravity.tolist()} m/s^2 built in; got {np.asarray(g).tolist()} (only the "
                         "robot's gravity or zero can be used; compile a robot.with_gravity(...) instead)")

    @staticmethod
    def _call(f, *arrays):
        """``f`` of the generated module on batches; a batch of one goes in as one state, which takes the
        module's Python-float path (the same operations in the same order, tens of times faster than
        numpy on arrays of length one)."""
        if arrays[0].shape[0] == 1:
            return f(*[a[0] for a in arrays])[None]
        return f(*arrays)

    def _inverse_dynamics(self, q, qd, qdd, g):
        tau = self._call(self.module.inverse_dynamics, q, qd, qdd)
        if not self._check_gravity(g, "inverse_dynamics"):
            tau = tau - self._call(self.module.gravity_vector, q)
        return tau

    def _mass_matrix(self, q):
        return self._call(self.module.mass_matrix, q)

    def _gravity_vector(self, q, g):
        G = self._call(self.module.gravity_vector, q)
        return G if self._check_gravity(g, "gravity_vector") else np.zeros_like(G)

    def _coriolis_vector(self, q, qd):
        return self._call(self.module.coriolis_vector, q, qd)

    def _coriolis_matrix(self, q, qd):
        return self.module.coriolis_matrix(q, qd)

    def _forward_dynamics(self, q, qd, tau, g):
        if self._check_gravity(g, "forward_dynamics"):
            h = self._call(self.module.inverse_dynamics, q, qd, np.zeros_like(q))
        else:
            h = self._call(self.module.coriolis_vector, q, qd)
        return cholesky_solve(self._call(self.module.mass_matrix, q), tau - h)

    def _kinetic_energy(self, q, qd):
        return self.module.kinetic_energy(q, qd)

    def _potential_energy(self, q, g):
        P = self.module.potential_energy(q)
        return P if self._check_gravity(g, "potential_energy") else np.zeros_like(P)


#: Backend name -> model class, or ``"module:Class"`` of a backend whose module imports this one
#: (loaded when first asked for).
BACKENDS = {"numpy": NumpyModel, "reference": ReferenceModel, "numba": NumbaModel, "generated": GeneratedModel,
            "pinocchio": "course_lib.pinocchio_model:PinocchioModel"}


def backend_class(backend: str) -> type:
    """The model class of a backend name (:data:`BACKENDS`)."""
    cls = BACKENDS.get(backend)
    if cls is None:
        raise ValueError(f"backend must be one of {sorted(BACKENDS)}, got {backend!r}")
    if isinstance(cls, str):
        import importlib

        module, name = cls.split(":")
        cls = BACKENDS[backend] = getattr(importlib.import_module(module), name)
    return cls


def default_backend() -> str:
    """``"numba"`` when numba is importable, else ``"numpy"`` (the fast pure-numpy path, not the reference)."""
    return "numba" if _fast is not None else "numpy"


def compile(robot, backend=None, **options) -> Model:
    """The model of a robot on one backend (module docstring).

    Parameters
    ----------
    robot : Robot or Model
        A model is returned as it is when ``backend`` is None or its own.
    backend : {"numba", "numpy", "reference", "generated", "pinocchio"}, optional
        Default :func:`default_backend`.
    **options
        Passed to the backend's class (``module=``, ``method=`` of :class:`GeneratedModel`).

    Examples
    --------
    >>> from course_lib import load_robot
    >>> model = compile(load_robot("planar_2r"), backend="numpy")
    >>> print(np.round(model.inverse_dynamics([0, 0], [0, 0], [0, 0]), 4))
    [19.62  4.905]
    """
    if isinstance(robot, Model):
        if backend is None or backend == robot.backend:
            return robot
        robot = robot.robot
    backend = default_backend() if backend is None else backend
    return backend_class(backend)(robot, **options)


def as_robot(robot_or_model):
    """The robot of a model, or the robot itself: for the functions that read a robot's data."""
    return robot_or_model.robot if isinstance(robot_or_model, Model) else robot_or_model


def model_for(robot_or_model, backend=None) -> Model:
    """The model of a robot on a backend, compiled once and kept in ``robot.memo`` (a model: itself).

    What :mod:`course_lib.dynamics`, :mod:`course_lib.simulate` and the controllers use, so that a
    robot handed to them is compiled once, not at every call.
    """
    from .robot import Robot

    if isinstance(robot_or_model, Model):
        if backend is None or backend == robot_or_model.backend:
            return robot_or_model
        robot_or_model = robot_or_model.robot
    if not isinstance(robot_or_model, Robot):    # an object with a memo of its own would choose the model
        raise TypeError(f"expected a Robot or a Model, got {type(robot_or_model).__name__}")
    backend = default_backend() if backend is None else backend
    models = robot_or_model.memo.setdefault("models", {})
    model = models.get(backend)
    if model is None:
        model = models[backend] = compile(robot_or_model, backend)
    return model
