"""Robots as data: frozen dataclasses for a serial arm of revolute and prismatic joints, loaded from TOML.

A robot file in ``course_lib/data/robots/NAME.toml`` holds one robot in SI units and radians
(schema: ``course_lib/data/README.md``; notation: ``docs/notation.md``).  Every value is
checked when the robot is built, from a file or in code, and a bad value raises
:class:`RobotDataError` naming the file, the link, the field and the value.

Conventions
-----------
* ``convention = "standard"`` (distal DH, Son 1993 eq 2.2; Spong): row i holds
  ``a_i, alpha_i, d_i, theta_i`` and frame i sits at the far end of link i,
  ``A_{i-1}^i = Rot(z, theta_i + q_i) Trans(z, d_i) Trans(x, a_i) Rot(x, alpha_i)``.
* ``convention = "modified"`` (proximal DH, Craig): row i holds
  ``a_{i-1}, alpha_{i-1}, d_i, theta_i`` and frame i sits at joint i,
  ``A_{i-1}^i = Rot(x, alpha_{i-1}) Trans(x, a_{i-1}) Rot(z, theta_i + q_i) Trans(z, d_i)``.
* ``com`` is the centre of mass of link i in frame i [m]; ``inertia`` is the 3x3
  inertia tensor about the centre of mass, in the axes of frame i [kg m^2]
  (products of inertia with the minus sign inside: ``I_xy = -int x y dm``).
* ``gravity`` is the gravitational acceleration in the base frame [m/s^2].
* ``base`` is the pose of DH frame 0 in the base (world) frame and ``tool`` the pose of the tool
  frame in the last DH frame (4x4 homogeneous transforms, default identity): forward kinematics
  returns ``base T_0^n tool``.
* A link's joint is ``type = "revolute"`` (the default: the joint variable is added to ``theta``)
  or ``"prismatic"`` (added to ``d``; q in m, qd in m/s, its force in N).
* Drive terms, on the joint side, zero by default: ``armature`` (reflected rotor inertia, Jm G^2)
  [kg m^2, or kg for a prismatic joint], ``viscous`` [N m s/rad] and ``coulomb`` [N m], one value
  or ``[positive, negative]`` (the torque when the joint moves in the positive, in the negative
  direction, so the second is <= 0).  The robot's ``coulomb_velocity`` [rad/s] is the velocity
  scale of the regularised sign ``tanh(qd / coulomb_velocity)`` (:mod:`course_lib.model`).

All errors of a file are reported at once (:attr:`RobotDataError.errors`);
implausible but possible values (a link over :data:`PLAUSIBLE_MASS` kg, a centre of mass over
:data:`PLAUSIBLE_DISTANCE` m from its frame, a product of inertia larger than the moments it couples)
give a :class:`ImplausibleRobotWarning` and load.
"""
from __future__ import annotations

import dataclasses
import math
import os
import tomllib
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

__all__ = ["Link", "Robot", "RobotDataError", "ImplausibleRobotWarning", "load_robot", "robot_files", "data_dir",
           "JOINT_TYPES", "IDENTITY4", "COULOMB_VELOCITY", "parallel_axis", "rpy_matrix", "rpy_rotation", "rpy_angles", "dh_matrix", "dh_table",
           "drive_from_motor"]

#: Largest accepted magnitude of an angle [rad]; larger values are probably degrees.
ANGLE_LIMIT = 2.0 * math.pi
#: Relative tolerance of the symmetry and triangle-inequality checks of an inertia.
INERTIA_RTOL = 1e-9


#: Heavier links [kg] are accepted with a warning (a typo of grams for kilograms, say).
PLAUSIBLE_MASS = 1000.0
#: Centres of mass farther from their link frame [m] are accepted with a warning (millimetres?).
PLAUSIBLE_DISTANCE = 10.0
#: Default velocity scale of the regularised Coulomb sign, ``tanh(qd / COULOMB_VELOCITY)`` [rad/s].
COULOMB_VELOCITY = 0.01


class RobotDataError(ValueError):
    """A robot description is invalid; the message names file, link, field and value.

    ``errors`` lists every problem found (one line each); the message holds them all.
    """

    def __init__(self, message, errors=None):
        super().__init__(message)
        self.errors = list(errors) if errors else [message]


class ImplausibleRobotWarning(UserWarning):
    """A robot value is possible but probably a mistake (units, a typo); the message says which."""


class _Errors:
    """Collects the errors of one robot description so that all are reported at once."""

    def __init__(self):
        self.errors = []

    def check(self, fn, *args):
        """``fn(*args)``, or None after noting its RobotDataError(s)."""
        try:
            return fn(*args)
        except RobotDataError as exc:
            self.errors.extend(exc.errors)
            return None

    def raise_if_any(self, file):
        if not self.errors:
            return
        if len(self.errors) == 1:
            raise RobotDataError(self.errors[0])
        where = f"robot file {file}" if file else "robot"
        raise RobotDataError(f"{where}: {len(self.errors)} errors:\n  " + "\n  ".join(self.errors), self.errors)


def _where(file: str | None, link: int | None, fieldname: str | None) -> str:
    parts = [f"robot file {file}" if file else "robot"]
    if link is not None:
        parts.append(f"link {link}")
    if fieldname is not None:
        parts.append(f"field '{fieldname}'")
    return ", ".join(parts)


def _fail(file, link, fieldname, msg, value=None):
    text = f"{_where(file, link, fieldname)}: {msg}"
    if value is not None:
        text += f" (got {value!r})"
    raise RobotDataError(text)


def _real(value, file, link, name) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        _fail(file, link, name, "must be a real number", value)
    x = float(value)
    if not math.isfinite(x):
        _fail(file, link, name, "must be finite", value)
    return x


def _vector(value, n, file, link, name) -> tuple[float, ...]:
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if not isinstance(value, (list, tuple)) or len(value) != n:
        _fail(file, link, name, f"must be a list of {n} numbers", value)
    return tuple(_real(v, file, link, f"{name}[{k}]") for k, v in enumerate(value))


def _matrix3(value, file, link, name) -> tuple[tuple[float, ...], ...]:
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if (not isinstance(value, (list, tuple)) or len(value) != 3
            or any(not isinstance(r, (list, tuple)) or len(r) != 3 for r in value)):
        _fail(file, link, name, "must be a 3x3 nested list [[Ixx, Ixy, Ixz], [Ixy, Iyy, Iyz], [Ixz, Iyz, Izz]]",
              value)
    return tuple(tuple(_real(v, file, link, f"{name}[{r}][{c}]") for c, v in enumerate(row))
                 for r, row in enumerate(value))


def _angle(value, file, link, name) -> float:
    x = _real(value, file, link, name)
    if abs(x) > ANGLE_LIMIT + 1e-12:
        _fail(file, link, name, "angle beyond 2 pi in magnitude; angles are in radians, not degrees", value)
    return x


IDENTITY4 = ((1.0, 0.0, 0.0, 0.0), (0.0, 1.0, 0.0, 0.0), (0.0, 0.0, 1.0, 0.0), (0.0, 0.0, 0.0, 1.0))
#: Tolerance of the orthonormality check of a base or tool rotation.
ROTATION_TOL = 1e-9
JOINT_TYPES = ("revolute", "prismatic")


def dh_matrix(a, alpha, d, theta, convention: str = "standard") -> np.ndarray:
    """Homogeneous DH link transform ``A_{i-1}^i`` (4x4), broadcasting over ``theta``.

    Parameters
    ----------
    a, alpha, d, theta : float or array
        DH parameters [m, rad, m, rad]; ``theta`` includes the joint variable.
    convention : {"standard", "modified"}

    Returns
    -------
    ndarray, shape (..., 4, 4)

    References
    ----------
    Son (1993) eq 2.2 (standard); Craig (2005) eq 3.6 (modified).

    Examples
    --------
    >>> A = dh_matrix(0.432, 0.0, 0.0, np.pi / 2)
    >>> np.round(A[:3, 3], 3)
    array([0.   , 0.432, 0.   ])
    """
    theta = np.asarray(theta, dtype=float)
    ct, st = np.cos(theta), np.sin(theta)
    ca, sa = np.cos(alpha), np.sin(alpha)
    A = np.zeros(theta.shape + (4, 4))
    if convention == "standard":
        A[..., 0, :] = np.stack([ct, -ca * st, sa * st, a * ct], -1)
        A[..., 1, :] = np.stack([st, ca * ct, -sa * ct, a * st], -1)
        A[..., 2, :] = np.stack([0 * ct, sa + 0 * ct, ca + 0 * ct, d + 0 * ct], -1)
    elif convention == "modified":
        A[..., 0, :] = np.stack([ct, -st, 0 * ct, a + 0 * ct], -1)
        A[..., 1, :] = np.stack([st * ca, ct * ca, -sa + 0 * ct, -sa * d + 0 * ct], -1)
        A[..., 2, :] = np.stack([st * sa, ct * sa, ca + 0 * ct, ca * d + 0 * ct], -1)
    else:
        raise ValueError(f'convention must be "standard" or "modified", got {convention!r}')
    A[..., 3, 3] = 1.0
    return A


def parallel_axis(mass, r) -> np.ndarray:
    """The parallel-axis (Steiner) term ``m (|r|^2 E - r r')`` [kg m^2]: what a mass ``m`` [kg] at offset ``r``
    [m] adds to an inertia taken about a point, so that ``I_o = I_c + parallel_axis(m, c)`` for a body of
    centre of mass ``c`` in a frame of origin o.

    ``mass`` (...) and ``r`` (..., 3) broadcast; the result has shape (..., 3, 3).

    Examples
    --------
    >>> parallel_axis(2.0, [0.0, 0.0, 0.5])
    array([[0.5, 0. , 0. ],
           [0. , 0.5, 0. ],
           [0. , 0. , 0. ]])
    """
    r = np.asarray(r, dtype=float)
    m = np.asarray(mass, dtype=float)
    rr = np.einsum("...i,...i->...", r, r)
    return m[..., None, None] * (rr[..., None, None] * np.eye(3) - r[..., :, None] * r[..., None, :])


def rpy_matrix(psi_x, psi_y, psi_z) -> np.ndarray:
    """Son's roll-pitch-yaw rotation ``Rot(z, psi_z) Rot(y, psi_y) Rot(x, psi_x)`` (eq 2.6), shape (..., 3, 3).

    Yaw ``psi_x`` about the fixed x axis first, then pitch ``psi_y`` about the fixed y axis, then roll
    ``psi_z`` about the fixed z axis [rad]; the angles broadcast against each other.  It is URDF's
    fixed-axis ``rpy`` too, with (roll, pitch, yaw) = (psi_x, psi_y, psi_z): see :func:`rpy_rotation`.
    """
    x, y, z = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (psi_x, psi_y, psi_z)))
    cr, sr, cp, sp, cy, sy = np.cos(x), np.sin(x), np.cos(y), np.sin(y), np.cos(z), np.sin(z)
    return np.stack([np.stack([cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr], axis=-1),
                     np.stack([sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr], axis=-1),
                     np.stack([-sp, cp * sr, cp * cr], axis=-1)], axis=-2)


def rpy_rotation(rpy) -> np.ndarray:
    """URDF's fixed-axis roll-pitch-yaw ``Rot(z, yaw) Rot(y, pitch) Rot(x, roll)`` (3x3) of ``rpy = (roll, pitch,
    yaw)`` [rad]: :func:`rpy_matrix` of the three."""
    r, p, y = (float(v) for v in rpy)
    return rpy_matrix(r, p, y)


def _transform(value, file, name) -> tuple[tuple[float, ...], ...]:
    """A 4x4 rigid transform from a nested list or a table ``{xyz = [..], rpy = [..]}`` (URDF's origin)."""
    if isinstance(value, dict):
        unknown = set(value) - {"xyz", "rpy"}
        if unknown:
            _fail(file, None, name, f"unknown key(s) {sorted(unknown)}; a transform table has xyz [m] and "
                  "rpy [rad] (roll, pitch, yaw about fixed x, y, z, as in a URDF origin)", value)
        xyz = _vector(value.get("xyz", [0.0, 0.0, 0.0]), 3, file, None, f"{name}.xyz")
        rpy = tuple(_angle(v, file, None, f"{name}.rpy[{k}]")
                    for k, v in enumerate(_vector(value.get("rpy", [0.0, 0.0, 0.0]), 3, file, None, f"{name}.rpy")))
        T = np.eye(4)
        T[:3, :3] = rpy_rotation(rpy)
        T[:3, 3] = xyz
        return tuple(tuple(float(x) for x in row) for row in T)
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if (not isinstance(value, (list, tuple)) or len(value) != 4
            or any(not isinstance(r, (list, tuple, np.ndarray)) or len(r) != 4 for r in value)):
        _fail(file, None, name, "must be a 4x4 homogeneous transform (nested list) or a table "
              "{xyz = [x, y, z], rpy = [roll, pitch, yaw]}", value)
    T = np.array([[_real(v, file, None, f"{name}[{r}][{c}]") for c, v in enumerate(row)]
                  for r, row in enumerate(value)])
    if not np.array_equal(T[3], [0.0, 0.0, 0.0, 1.0]):
        _fail(file, None, name, "the last row of a homogeneous transform must be [0, 0, 0, 1]", T[3].tolist())
    R = T[:3, :3]
    if not np.allclose(R.T @ R, np.eye(3), rtol=0, atol=ROTATION_TOL) or np.linalg.det(R) < 0:
        _fail(file, None, name, f"the rotation part is not a rotation (orthonormal, determinant +1, to "
              f"{ROTATION_TOL:g})", R.tolist())
    return tuple(tuple(float(x) for x in row) for row in T)


def _coulomb(value, file, link) -> tuple[float, float]:
    if isinstance(value, (list, tuple, np.ndarray)):
        pos, neg = _vector(value, 2, file, link, "coulomb")
    else:
        c = _real(value, file, link, "coulomb")
        if c < 0:
            _fail(file, link, "coulomb", "a single Coulomb friction value must be >= 0 N m (it acts against the "
                  "motion both ways; give [positive, negative] for an asymmetric pair)", value)
        pos, neg = c, -c
    if pos < 0 or neg > 0:
        _fail(file, link, "coulomb", "[positive, negative]: the torque when moving in the positive direction "
              "must be >= 0 and the one when moving in the negative direction <= 0 (friction opposes motion)",
              value)
    return (pos, neg)


def check_inertia(inertia, file=None, link=None, name="inertia") -> None:
    """Raise :class:`RobotDataError` unless ``inertia`` is a physical inertia tensor.

    Physical means: symmetric, positive semi-definite, and its principal moments
    satisfy the triangle inequality ``I_a + I_b >= I_c`` (a rigid body's mass
    lies in space, not in a negative-mass region).
    """
    J = np.asarray(inertia, dtype=float)
    scale = max(float(np.max(np.abs(J))), 1e-300)
    if not np.allclose(J, J.T, rtol=0.0, atol=INERTIA_RTOL * scale):
        _fail(file, link, name, "inertia is not symmetric", J.tolist())
    if not np.any(J):
        return
    ev = np.linalg.eigvalsh(0.5 * (J + J.T))
    tol = INERTIA_RTOL * scale
    if ev[0] < -tol:
        _fail(file, link, name, f"inertia is not positive semi-definite: principal moments {ev.tolist()}",
              J.tolist())
    a, b, c = ev
    if a + b < c - tol:
        _fail(file, link, name, "principal moments break the triangle inequality "
              f"I1 + I2 >= I3: {ev.tolist()}", J.tolist())


@dataclass(frozen=True)
class Link:
    """One link (revolute or prismatic joint) in Denavit-Hartenberg form, SI units.

    Parameters
    ----------
    a : float
        Link length [m] (standard: a_i; modified: a_{i-1}).
    alpha : float
        Link twist [rad] (standard: alpha_i; modified: alpha_{i-1}).
    d : float
        Link offset [m] along the joint axis.
    theta : float
        Constant joint-angle offset [rad], added to the joint variable q_i.
    mass : float
        Mass [kg], >= 0 (a massless link has mass 0 and inertia 0).
    com : tuple of 3 float
        Centre of mass in the link frame [m].
    inertia : 3x3 tuple
        Inertia about the centre of mass, link-frame axes [kg m^2].
    q_limits : (float, float) or None
        Joint limits [rad], informational.
    qd_max : float or None
        Speed limit [rad/s], informational.
    type : {"revolute", "prismatic"}
        The joint: the joint variable is added to ``theta`` [rad] or to ``d`` [m].
    armature : float
        Reflected rotor inertia on the joint side, ``Jm G^2`` [kg m^2; kg for a prismatic joint], >= 0.
    viscous : float
        Viscous friction coefficient, joint side [N m s/rad; N s/m], >= 0.
    coulomb : (float, float)
        Coulomb friction [N m; N] when moving in the positive and in the negative direction
        (``(c, -c)`` for a symmetric ``c``); a single value in a file means ``(c, -c)``.
    accept_unphysical : str or None
        Reason for accepting an inertia that fails the physical checks (the
        thesis data must stay reproducible); ``None`` means checks apply.
    massless_inertia : str or None
        Reason for a link with zero mass but an inertia (a rotor whose mass is
        counted elsewhere, say); ``None`` means a massless link has zero inertia.
    """

    a: float
    alpha: float
    d: float
    theta: float
    mass: float
    com: tuple[float, float, float]
    inertia: tuple[tuple[float, float, float], ...]
    q_limits: tuple[float, float] | None = None
    qd_max: float | None = None
    accept_unphysical: str | None = None
    massless_inertia: str | None = None
    type: str = "revolute"
    armature: float = 0.0
    viscous: float = 0.0
    coulomb: tuple[float, float] = (0.0, 0.0)
    _file: str | None = field(default=None, repr=False, compare=False)
    _index: int | None = field(default=None, repr=False, compare=False)

    def __post_init__(self):
        f, i = self._file, self._index
        s = object.__setattr__
        err = _Errors()
        if self.type not in JOINT_TYPES:
            err.check(_fail, f, i, "type", f"the joint type must be one of {list(JOINT_TYPES)}", self.type)
        prismatic = self.type == "prismatic"
        for name, check in (("a", _real), ("alpha", _angle), ("d", _real), ("theta", _angle)):
            s(self, name, err.check(check, getattr(self, name), f, i, name))
        for name in ("armature", "viscous"):
            v = err.check(_real, getattr(self, name), f, i, name)
            if v is not None and v < 0:
                err.check(_fail, f, i, name, "must be >= 0", getattr(self, name))
            s(self, name, v)
        s(self, "coulomb", err.check(_coulomb, self.coulomb, f, i))
        m = err.check(_real, self.mass, f, i, "mass")
        if m is not None and m < 0:
            err.check(_fail, f, i, "mass", "mass must be >= 0 kg", self.mass)
        s(self, "mass", m)
        s(self, "com", err.check(_vector, self.com, 3, f, i, "com"))
        s(self, "inertia", err.check(_matrix3, self.inertia, f, i, "inertia"))
        if self.q_limits is not None:
            lim = err.check(_vector, self.q_limits, 2, f, i, "q_limits")
            if lim is not None:
                lo, hi = lim
                if not lo < hi:
                    err.check(_fail, f, i, "q_limits", "lower limit must be below the upper limit", self.q_limits)
                elif not prismatic and max(abs(lo), abs(hi)) > 4 * ANGLE_LIMIT:
                    err.check(_fail, f, i, "q_limits", "limit beyond 4 turns; limits are in radians", self.q_limits)
                s(self, "q_limits", (lo, hi))
        if self.qd_max is not None:
            v = err.check(_real, self.qd_max, f, i, "qd_max")
            if v is not None and v <= 0:
                err.check(_fail, f, i, "qd_max", "speed limit must be > 0 (rad/s, or m/s for a prismatic joint)",
                          self.qd_max)
            s(self, "qd_max", v)
        for key in ("accept_unphysical", "massless_inertia"):
            reason = getattr(self, key)
            if reason is not None and (not isinstance(reason, str) or not reason.strip()):
                err.check(_fail, f, i, key, "must be a non-empty string giving the reason", reason)
        if self.inertia is not None:
            J = np.asarray(self.inertia)
            if self.accept_unphysical is not None:
                if not np.allclose(J, J.T, rtol=0, atol=INERTIA_RTOL * max(np.max(np.abs(J)), 1e-300)):
                    err.check(_fail, f, i, "inertia", "inertia is not symmetric (accept_unphysical does not cover this)",
                              J.tolist())
            else:
                err.check(check_inertia, self.inertia, f, i, "inertia")
            if m == 0 and np.any(J) and self.massless_inertia is None:
                err.check(_fail, f, i, "inertia", "a massless link must have zero inertia (or give the reason "
                          "for a rotating part without mass under massless_inertia)", self.inertia)
        err.raise_if_any(f)
        self._warn_implausible()

    def _warn_implausible(self):
        where = _where(self._file, self._index, None)
        if self.mass > PLAUSIBLE_MASS:
            warnings.warn(f"{where}: mass {self.mass:g} kg is over {PLAUSIBLE_MASS:g} kg (grams typed as kilograms?)",
                          ImplausibleRobotWarning, stacklevel=3)
        dist = math.dist(self.com, (0.0, 0.0, 0.0))
        if dist > PLAUSIBLE_DISTANCE:
            warnings.warn(f"{where}: centre of mass {dist:g} m from the link frame, over {PLAUSIBLE_DISTANCE:g} m "
                          "(millimetres typed as metres?)", ImplausibleRobotWarning, stacklevel=3)
        J = np.asarray(self.inertia)
        for r, c in ((0, 1), (0, 2), (1, 2)) if self.accept_unphysical is None else ():   # already explained
            if abs(J[r, c]) > min(J[r, r], J[c, c]):
                warnings.warn(f"{where}: product of inertia I[{r}][{c}] = {J[r, c]:g} kg m^2 is larger than the "
                              f"moments it couples ({J[r, r]:g}, {J[c, c]:g}); is the sign convention "
                              "I_xy = -int x y dm followed?", ImplausibleRobotWarning, stacklevel=3)
                break

    @property
    def prismatic(self) -> bool:
        """True for a prismatic joint (the joint variable is a length along z)."""
        return self.type == "prismatic"

    @property
    def has_drive(self) -> bool:
        """True when the link has any armature or friction."""
        return bool(self.armature or self.viscous or any(self.coulomb))

    @property
    def physical(self) -> bool:
        """True when the inertia passes the physical checks (PSD, triangle inequality)."""
        try:
            check_inertia(self.inertia)
        except RobotDataError:
            return False
        return True

    @property
    def principal_moments(self) -> np.ndarray:
        """Eigenvalues of the inertia about the centre of mass [kg m^2], ascending."""
        return np.linalg.eigvalsh(np.asarray(self.inertia))


@dataclass(frozen=True)
class Robot:
    """A serial arm of revolute and prismatic joints, in SI units.

    Parameters
    ----------
    name : str
        Name of the robot (need not match the file name).
    source : str
        Citation of the data: thesis, tables, equations.
    convention : {"standard", "modified"}
        DH convention of the link rows (module docstring).
    gravity : tuple of 3 float
        Gravitational acceleration in the base frame [m/s^2].
    links : tuple of Link
        Links 1..n, base outwards.
    file : str or None
        The file the robot was loaded from, if any.
    base : 4x4 tuple
        Pose of DH frame 0 in the base frame (default identity); ``gravity`` is in the base frame.
    tool : 4x4 tuple
        Pose of the tool frame in the last DH frame (default identity).
    coulomb_velocity : float
        Velocity scale of the regularised sign of Coulomb friction [rad/s] (default
        :data:`COULOMB_VELOCITY`); only used when a link has Coulomb friction.

    Attributes
    ----------
    memo : dict
        Where the computing layers keep what they derive from this robot once (the packed arrays of
        :func:`course_lib.kinematics.packed`, the models of :func:`course_lib.compile`).  Not data:
        never compared, copied or pickled; safe because a robot never changes.
    """

    name: str
    source: str
    convention: str
    gravity: tuple[float, float, float]
    links: tuple[Link, ...]
    file: str | None = field(default=None, compare=False)
    base: tuple = IDENTITY4
    tool: tuple = IDENTITY4
    coulomb_velocity: float = COULOMB_VELOCITY
    memo: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    def __post_init__(self):
        f = self.file
        if not isinstance(self.name, str) or not self.name.strip():
            _fail(f, None, "name", "must be a non-empty string", self.name)
        if not isinstance(self.source, str) or not self.source.strip():
            _fail(f, None, "source", "must be a non-empty citation string", self.source)
        if self.convention not in ("standard", "modified"):
            _fail(f, None, "convention", 'must be "standard" or "modified"', self.convention)
        object.__setattr__(self, "gravity", _vector(self.gravity, 3, f, None, "gravity"))
        links = tuple(self.links)
        if not links:
            _fail(f, None, "links", "a robot needs at least one link", self.links)
        for k, ln in enumerate(links, start=1):
            if not isinstance(ln, Link):
                _fail(f, k, None, "links must be Link objects", ln)
        object.__setattr__(self, "links", links)
        object.__setattr__(self, "base", IDENTITY4 if self.base is IDENTITY4 else _transform(self.base, f, "base"))
        object.__setattr__(self, "tool", IDENTITY4 if self.tool is IDENTITY4 else _transform(self.tool, f, "tool"))
        v = _real(self.coulomb_velocity, f, None, "coulomb_velocity")
        if v <= 0:
            _fail(f, None, "coulomb_velocity", "must be > 0 rad/s", self.coulomb_velocity)
        object.__setattr__(self, "coulomb_velocity", v)

    def __getstate__(self):
        state = dict(self.__dict__)
        state["memo"] = {}
        return state

    def __setstate__(self, state):
        if type(state) is not dict:      # a pickle's or a copy's state; nothing else is handed to the library
            raise TypeError(f"Robot state must be a dict, got {type(state).__name__}")
        self.__dict__.update(state)

    @property
    def n(self) -> int:
        """Number of joints."""
        return len(self.links)

    @property
    def prismatic(self) -> tuple[bool, ...]:
        """Per joint: True for a prismatic joint."""
        return tuple(ln.prismatic for ln in self.links)

    @property
    def has_drive(self) -> bool:
        """True when some link has armature or friction."""
        return any(ln.has_drive for ln in self.links)

    @property
    def digest(self) -> str:
        """SHA-256 of what the dynamics depend on: convention, gravity, base, every link's joint type, DH,
        inertial and drive numbers (exact float text).  A generated module records it to prove which robot
        it is for.  Values at their defaults (identity base, revolute joint, no drive terms) add nothing,
        so a robot without them keeps the digest it had before they existed."""
        import hashlib

        rows = [self.convention, repr(tuple(self.gravity))]
        if self.base != IDENTITY4:
            rows.append("base " + repr(self.base))
        for ln in self.links:
            rows.append(repr((ln.a, ln.alpha, ln.d, ln.theta, ln.mass, tuple(ln.com), tuple(ln.inertia))))
            if ln.prismatic:
                rows.append("prismatic")
            if ln.has_drive:
                rows.append("drive " + repr((ln.armature, ln.viscous, tuple(ln.coulomb), self.coulomb_velocity)))
        return hashlib.sha256("\n".join(rows).encode()).hexdigest()

    @property
    def unphysical_links(self) -> dict[int, str]:
        """Links (1-based) accepted with an unphysical inertia, and the reason given."""
        return {k: ln.accept_unphysical for k, ln in enumerate(self.links, start=1)
                if ln.accept_unphysical is not None and not ln.physical}

    def replace(self, **changes) -> "Robot":
        """A new robot with some fields changed (the robot itself never changes)."""
        return dataclasses.replace(self, **changes)

    def with_gravity(self, gravity) -> "Robot":
        """A new robot with another gravity vector [m/s^2] (base frame)."""
        return self.replace(gravity=tuple(gravity))

    def with_payload(self, mass: float, point=None, name: str | None = None) -> "Robot":
        """A new robot carrying a point mass rigidly fixed to the last link.

        Parameters
        ----------
        mass : float
            Payload mass [kg], >= 0.
        point : array_like of 3, optional
            Payload position in the frame of the last link [m]; default: the
            last link's centre of mass (Son 1993, guide A8: the 1 kg load of
            Test 2 sits at the centre of mass of link 6).
        name : str, optional
            Name of the new robot; default ``"<name> + <mass> kg payload"``.

        Returns
        -------
        Robot
            Same kinematics; the last link's mass, centre of mass and inertia
            about the new centre of mass combine link and point mass (parallel
            axis theorem).
        """
        mp = _real(mass, self.file, self.n, "payload mass")
        if mp < 0:
            _fail(self.file, self.n, "payload mass", "must be >= 0 kg", mass)
        last = self.links[-1]
        c = np.asarray(last.com)
        p = c if point is None else np.asarray(_vector(point, 3, self.file, self.n, "payload point"))
        m = last.mass + mp
        if m == 0:
            return self
        c_new = (last.mass * c + mp * p) / m
        J = np.asarray(last.inertia) + parallel_axis(last.mass, c - c_new) + parallel_axis(mp, p - c_new)
        new_last = dataclasses.replace(last, mass=m, com=tuple(c_new), inertia=tuple(map(tuple, J)))
        return self.replace(links=self.links[:-1] + (new_last,),
                            name=name or f"{self.name} + {mp:g} kg payload")

    def as_dict(self) -> dict:
        """The robot as a plain dictionary in the robot-file schema."""
        out = {"name": self.name, "source": self.source, "convention": self.convention,
               "gravity": list(self.gravity)}
        if self.base != IDENTITY4:
            out["base"] = [list(r) for r in self.base]
        if self.tool != IDENTITY4:
            out["tool"] = [list(r) for r in self.tool]
        if self.has_drive:
            out["coulomb_velocity"] = self.coulomb_velocity
        out["links"] = []
        for ln in self.links:
            d = {"type": ln.type} if ln.prismatic else {}
            d |= {"a": ln.a, "alpha": ln.alpha, "d": ln.d, "theta": ln.theta, "mass": ln.mass,
                 "com": list(ln.com), "inertia": [list(r) for r in ln.inertia]}
            if ln.q_limits is not None:
                d["q_limits"] = list(ln.q_limits)
            if ln.qd_max is not None:
                d["qd_max"] = ln.qd_max
            if ln.accept_unphysical is not None:
                d["accept_unphysical"] = ln.accept_unphysical
            if ln.massless_inertia is not None:
                d["massless_inertia"] = ln.massless_inertia
            if ln.armature:
                d["armature"] = ln.armature
            if ln.viscous:
                d["viscous"] = ln.viscous
            if any(ln.coulomb):
                pos, neg = ln.coulomb
                d["coulomb"] = pos if neg == -pos else [pos, neg]
            out["links"].append(d)
        return out


def rpy_angles(T) -> np.ndarray:
    """Son's end-effector Euler angles ``(psi_x, psi_y, psi_z)`` of a rotation (eq 2.12-2.14).

    Parameters
    ----------
    T : array_like, shape (..., 3, 3) or (..., 4, 4)
        Rotation, or homogeneous transform whose rotation part is used.

    Returns
    -------
    ndarray, shape (..., 3)
        ``[psi_x, psi_y, psi_z]`` [rad] with ``R = rpy_matrix(psi_x, psi_y, psi_z)``,
        ``psi_y`` in [-pi/2, pi/2].  Regular case: ``psi_z = atan2(X_y, X_x)``
        (eq 2.12), ``psi_y = atan2(-X_z, X_x cos psi_z + X_y sin psi_z)`` (2.13),
        ``psi_x = atan2(Y_z, Z_z)`` (2.14), with X, Y, Z the columns of R.  These are
        URDF's (roll, pitch, yaw) as well, the inverse of :func:`rpy_rotation`.

    Notes
    -----
    Son does not treat the singular case ``cos psi_y = 0`` (``X_x = X_y = 0``),
    where only ``psi_x - psi_z`` (pitch +pi/2) or ``psi_x + psi_z`` (pitch -pi/2)
    is defined.  There we set ``psi_z = 0`` and ``psi_y = +-pi/2`` by the sign
    of ``-X_z``, and ``psi_x = atan2(Y_x, Y_y)`` or ``atan2(-Y_x, Y_y)``; the
    returned angles still reproduce R exactly.  The test is
    ``hypot(X_x, X_y) < 1e-12``.

    Examples
    --------
    >>> np.round(rpy_angles(rpy_matrix(0.3, -0.2, 1.1)), 12)
    array([ 0.3, -0.2,  1.1])
    """
    R = np.asarray(T, dtype=float)[..., :3, :3]
    Xx, Xy, Xz = R[..., 0, 0], R[..., 1, 0], R[..., 2, 0]
    Yx, Yy, Yz = R[..., 0, 1], R[..., 1, 1], R[..., 2, 1]
    Zz = R[..., 2, 2]
    psi_z = np.arctan2(Xy, Xx)
    psi_y = np.arctan2(-Xz, Xx * np.cos(psi_z) + Xy * np.sin(psi_z))
    psi_x = np.arctan2(Yz, Zz)
    singular = np.hypot(Xx, Xy) < 1e-12
    if np.any(singular):
        up = -Xz > 0
        psi_z = np.where(singular, 0.0, psi_z)
        psi_y = np.where(singular, np.where(up, np.pi / 2, -np.pi / 2), psi_y)
        psi_x = np.where(singular, np.where(up, np.arctan2(Yx, Yy), np.arctan2(-Yx, Yy)), psi_x)
    return np.stack([psi_x, psi_y, psi_z], axis=-1)


def dh_table(robot, digits: int = 4) -> str:
    """A readable table of a robot's DH rows, joint types and ranges, with its base and tool transforms.

    One line per link (``a, alpha, d, theta`` in the robot's convention: the modified rows are headed
    ``a_{i-1}``, ``alpha_{i-1}``; lengths in m, angles in rad, a prismatic joint's range in m), the drive
    terms when the robot has any, then ``base`` (DH frame 0 in the base frame) and ``tool`` (the tool
    frame in the last DH frame) as ``xyz`` [m] and URDF roll-pitch-yaw ``rpy`` [rad] (:func:`rpy_rotation`),
    and the gravity vector.

    Examples
    --------
    >>> print(dh_table(load_robot("planar_2r")).splitlines()[2])
     1  revolute   1.0000  0.0000  0.0000  0.0000  -
    """
    modified = robot.convention == "modified"
    digits = int(digits)

    def num(v) -> str:
        return f"{round(float(v), digits) + 0.0:.{digits}f}"      # rounded first: never -0.0000
    heads = ["a_{i-1} [m]", "alpha_{i-1} [rad]"] if modified else ["a_i [m]", "alpha_i [rad]"]
    heads += ["d_i [m]", "theta_i [rad]", "q range"]
    drive = robot.has_drive
    if drive:
        heads += ["armature", "viscous", "coulomb (+, -)"]
    rows = []
    for k, ln in enumerate(robot.links, start=1):
        unit = "m" if ln.prismatic else "rad"
        rng = "-" if ln.q_limits is None else f"[{num(ln.q_limits[0])}, {num(ln.q_limits[1])}] {unit}"
        row = [f"{k:2d}", f"{ln.type:9s}", *(num(v) for v in (ln.a, ln.alpha, ln.d, ln.theta)), rng]
        if drive:
            row += [num(ln.armature), num(ln.viscous), f"({num(ln.coulomb[0])}, {num(ln.coulomb[1])})"]
        rows.append(row)
    header = [" i", "joint    ", *heads]
    widths = [max(len(r[c]) for r in rows + [header]) for c in range(len(header))]
    line = lambda r: " " + "  ".join(v.ljust(w) for v, w in zip(r, widths)).rstrip()
    out = [f"{robot.name}: {robot.convention} DH, {robot.n} joints", line(header)] + [line(r) for r in rows]
    for label, T, where in (("base", robot.base, "DH frame 0 in the base frame"),
                            ("tool", robot.tool, f"the tool frame in DH frame {robot.n}")):
        T = np.asarray(T, dtype=float)
        xyz = ", ".join(num(v) for v in T[:3, 3])
        rpy = ", ".join(num(v) for v in rpy_angles(T[:3, :3]))
        out.append(f"{label}: xyz = [{xyz}] m, rpy = [{rpy}] rad ({where}"
                   f"{', identity' if T.tolist() == np.eye(4).tolist() else ''})")
    out.append(f"gravity: [{', '.join(num(v) for v in robot.gravity)}] m/s^2 in the base frame")
    return "\n".join(out)


def drive_from_motor(Jm, G, B=0.0, Tc=0.0, *, coulomb_by: str = "joint") -> dict:
    """Joint-side drive keys from motor-side data: ``{"armature", "viscous", "coulomb"}`` for a :class:`Link`.

    Parameters
    ----------
    Jm : float
        Rotor inertia at the motor [kg m^2], >= 0.
    G : float
        Gear ratio, motor velocity / joint velocity, nonzero; negative when motor and joint turn
        opposite ways (Corke's Puma560 has G < 0 on joints 1 and 3).
    B : float
        Viscous friction at the motor [N m s/rad], >= 0.
    Tc : float or (float, float)
        Coulomb friction at the motor [N m]: one value c >= 0 (meaning (c, -c)) or a pair
        ``(positive, negative)`` with positive >= 0 >= negative.
    coulomb_by : {"joint", "motor"}
        Which velocity's sign picks the entry of ``Tc``.  ``"joint"`` (default) is the convention of
        Corke's Robotics Toolbox (``Link.friction``: "The appropriate Coulomb friction value to use in
        the non-symmetric case depends on the sign of the joint velocity, not the motor velocity"), so
        its data convert as its ``rne`` uses them.  ``"motor"``: ``Tc`` is per motor direction, so
        for ``G < 0`` the joint's positive direction is the motor's negative one and the pair swaps.

    Returns
    -------
    dict
        ``armature = G^2 Jm`` [kg m^2], ``viscous = G^2 B`` [N m s/rad], ``coulomb = |G| (Tc+, Tc-)``
        [N m] (``coulomb_by="motor"`` and ``G < 0``: ``|G| (-Tc-, -Tc+)``): the torques at the joint,
        as Corke's ``rne`` adds ``G^2 Jm qdd`` and subtracts ``Link.friction(qd) = -|G| (|G| B qd + Tc)``.

    Raises
    ------
    RobotDataError
        A value that is not a finite number, a negative ``Jm`` or ``B``, ``G = 0``, or a ``Tc`` pair
        whose signs do not oppose the motion; the message names the field and the value.

    Examples
    --------
    >>> d = drive_from_motor(200e-6, -62.6111, 1.48e-3, (0.395, -0.435))   # Corke's Puma560 joint 1
    >>> round(d["armature"], 6), round(d["viscous"], 6), tuple(round(c, 4) for c in d["coulomb"])
    (0.78403, 5.801822, (24.7314, -27.2358))
    """
    jm = _real(Jm, None, None, "Jm")
    g = _real(G, None, None, "G")
    b = _real(B, None, None, "B")
    if jm < 0:
        _fail(None, None, "Jm", "rotor inertia must be >= 0 kg m^2", Jm)
    if b < 0:
        _fail(None, None, "B", "viscous friction must be >= 0 N m s/rad", B)
    if g == 0:
        _fail(None, None, "G", "the gear ratio must be nonzero (motor velocity / joint velocity)", G)
    if coulomb_by not in ("joint", "motor"):
        _fail(None, None, "coulomb_by", 'must be "joint" or "motor"', coulomb_by)
    pos, neg = _coulomb(Tc, None, None)
    if coulomb_by == "motor" and g < 0:
        pos, neg = -neg, -pos
    return {"armature": g * g * jm, "viscous": g * g * b, "coulomb": (abs(g) * pos, abs(g) * neg)}


def refuse_unsupported(robot, layer: str, supported=()) -> None:
    """Raise ``NotImplementedError`` naming what of ``robot`` the computing layer ``layer`` cannot do yet.

    ``supported`` lists the features the layer handles, out of ``"prismatic"``, ``"base"``, ``"tool"``
    and ``"drive"`` (armature and friction): a layer never silently ignores one.
    """
    found = {"prismatic": ("prismatic joints", any(robot.prismatic)),
             "base": ("a base transform", robot.base != IDENTITY4),
             "tool": ("a tool transform", robot.tool != IDENTITY4),
             "drive": ("armature or friction", robot.has_drive)}
    missing = [text for key, (text, present) in found.items() if present and key not in supported]
    if missing:
        raise NotImplementedError(f"{layer} does not handle {' and '.join(missing)} yet (robot {robot.name!r}"
                                  f"{', file ' + robot.file if robot.file else ''})")


_TOP_REQUIRED = {"name", "source", "convention", "gravity", "links"}
_TOP_OPTIONAL = {"notes", "base", "tool", "coulomb_velocity"}
_LINK_REQUIRED = {"a", "alpha", "d", "theta", "mass", "com", "inertia"}
_LINK_OPTIONAL = {"q_limits", "qd_max", "accept_unphysical", "massless_inertia", "notes", "type", "armature",
                  "viscous", "coulomb"}


def data_dir() -> Path:
    """The folder of robot files: ``$COURSE_LIB_DATA`` if set, else the package's ``data/robots``."""
    env = os.environ.get("COURSE_LIB_DATA")
    if env:
        return Path(env)
    from .resources import data_path

    return data_path("robots")


def robot_files() -> list[Path]:
    """Every robot file in :func:`data_dir`, sorted by name."""
    return sorted(data_dir().glob("*.toml"))


def robot_from_dict(doc: dict, file: str | None = None) -> Robot:
    """Build a :class:`Robot` from a dictionary in the robot-file schema, strictly checked.

    Every error of the description is collected and reported in one :class:`RobotDataError`.
    """
    if not isinstance(doc, dict):
        _fail(file, None, None, "top level must be a table", doc)
    err = _Errors()
    unknown = set(doc) - _TOP_REQUIRED - _TOP_OPTIONAL
    if unknown:
        err.check(_fail, file, None, sorted(unknown)[0], f"unknown key(s) {sorted(unknown)}; allowed: "
                  f"{sorted(_TOP_REQUIRED | _TOP_OPTIONAL)}")
    missing = _TOP_REQUIRED - set(doc)
    if missing:
        err.check(_fail, file, None, sorted(missing)[0], f"missing key(s) {sorted(missing)}")
    if "notes" in doc and not isinstance(doc["notes"], str):
        err.check(_fail, file, None, "notes", "must be a string", doc["notes"])
    rows = doc.get("links")
    links = []
    if "links" in doc and (not isinstance(rows, list) or not rows):
        err.check(_fail, file, None, "links", "must be a non-empty array of tables [[links]]", rows)
        rows = []
    for k, row in enumerate(rows or [], start=1):
        if not isinstance(row, dict):
            err.check(_fail, file, k, None, "each [[links]] entry must be a table", row)
            continue
        ok = True
        unknown = set(row) - _LINK_REQUIRED - _LINK_OPTIONAL
        if unknown:
            err.check(_fail, file, k, sorted(unknown)[0], f"unknown key(s) {sorted(unknown)}; allowed: "
                      f"{sorted(_LINK_REQUIRED | _LINK_OPTIONAL)}")
            ok = False
        missing = _LINK_REQUIRED - set(row)
        if missing:
            err.check(_fail, file, k, sorted(missing)[0], f"missing key(s) {sorted(missing)}")
            ok = False
        if "notes" in row and not isinstance(row["notes"], str):
            err.check(_fail, file, k, "notes", "must be a string", row["notes"])
        if ok:
            kw = {key: row[key] for key in row if key != "notes"}
            link = err.check(lambda: Link(**kw, _file=file, _index=k))
            if link is not None:
                links.append(link)
    extra = {}
    for key in ("base", "tool"):
        if key in doc:
            extra[key] = err.check(_transform, doc[key], file, key)
    if "coulomb_velocity" in doc:
        extra["coulomb_velocity"] = doc["coulomb_velocity"]
    err.raise_if_any(file)
    return Robot(name=doc["name"], source=doc["source"], convention=doc["convention"],
                 gravity=doc["gravity"], links=tuple(links), file=file, **extra)


def load_robot(name_or_path: str | os.PathLike, **urdf_options) -> Robot:
    """Load and check a robot file.

    Parameters
    ----------
    name_or_path : str or path
        A path to a ``.toml`` file, or the name of a file in :func:`data_dir`
        without its suffix (``"puma600"``, ``"irb140"``, ``"planar_2r"``), or a path to a
        ``.urdf`` file, read by :func:`course_lib.urdf.from_urdf` (a ``.xacro`` file is refused there with
        the command that expands it); a name without a ``.toml`` file
        but with a ``.urdf`` one in :func:`data_dir` loads that (``load_robot("so101",
        tip="gripper_frame_link")``).
    **urdf_options
        For a URDF only: ``tip``, ``convention``, ``gravity`` of :func:`course_lib.urdf.from_urdf`.

    Returns
    -------
    Robot

    Raises
    ------
    RobotDataError
        The file is missing, is not TOML, or breaks the schema; the message
        names the file, the link, the field and the value.

    Examples
    --------
    >>> robot = load_robot("planar_2r")
    >>> robot.n, robot.convention, robot.gravity
    (2, 'standard', (0.0, -9.81, 0.0))
    """
    p = Path(name_or_path)
    if p.suffix.lower() not in (".toml", ".urdf", ".xacro") and not p.exists():
        candidate = data_dir() / f"{name_or_path}.toml"
        if not candidate.exists() and (data_dir() / f"{name_or_path}.urdf").exists():
            candidate = data_dir() / f"{name_or_path}.urdf"      # a shipped URDF by name ("so101")
        if not candidate.exists():
            known = ", ".join(sorted({f.stem for f in robot_files()} | {f.stem for f in data_dir().glob("*.urdf")}))
            raise RobotDataError(f"no robot file {name_or_path!r}: tried {p}, {candidate} and "
                                 f"{candidate.with_suffix('.urdf')}; known robots: {known}")
        p = candidate
    if p.suffix.lower() in (".urdf", ".xacro"):          # from_urdf refuses unexpanded xacro with the command
        from .urdf import from_urdf

        return from_urdf(p, **urdf_options)
    if urdf_options:
        raise TypeError(f"load_robot: {sorted(urdf_options)} apply to a .urdf file only, not {name_or_path!r}")
    if not p.exists():
        raise RobotDataError(f"robot file {p} does not exist")
    if p.is_dir():
        raise RobotDataError(f"robot file {p} is a directory, not a .toml file")
    try:
        text = p.read_bytes().decode("utf-8-sig")          # a byte-order mark is accepted
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise RobotDataError(f"robot file {p}: not valid TOML: {exc}") from None
    except UnicodeDecodeError as exc:
        raise RobotDataError(f"robot file {p}: not a UTF-8 text file: {exc}") from None
    return robot_from_dict(doc, file=str(p))
