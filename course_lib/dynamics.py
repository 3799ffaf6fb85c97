"""Numeric dynamics of a serial arm: ``(M(q) + A) qdd + C(q, qd) qd + g(q) + f(qd) = tau``.

The functional face of the model object (:mod:`course_lib.model`): each function takes the robot
first, ``inverse_dynamics(robot, q, qd, qdd)``, and calls the robot's model, compiled once and kept
with the robot (:func:`course_lib.model.model_for`).  A model may be passed instead of a robot.

Every function takes one state (``q`` of shape ``(n,)``) or a batch (``(N, n)``)
and returns ``(n,)``/``(N, n)`` vectors or ``(n, n)``/``(N, n, n)`` matrices.
Units: rad, rad/s, rad/s^2, N m, kg m^2, J (a prismatic joint: m, m/s, m/s^2, N, kg).
``gravity`` (base frame, m/s^2) comes from the robot file unless given.

Drive terms: ``A = diag(armature)`` (reflected rotor inertia) and the joint friction
``f(qd) = viscous qd + c+ max(sigma, 0) + c- max(-sigma, 0)`` with the regularised sign
``sigma = tanh(qd / coulomb_velocity)`` (:func:`friction_torque`; ``docs/friction.md`` says why and
what it costs an integrator).  They are zero for the theses' robots.  :func:`mass_matrix`,
:func:`inverse_dynamics`, :func:`forward_dynamics` and :func:`kinetic_energy` include them;
:func:`gravity_vector`, :func:`coriolis_vector` and :func:`coriolis_matrix` are the rigid body's.

``impl`` picks the backend (:data:`course_lib.model.BACKENDS`):

* ``impl="reference"``: the readable reference (:mod:`course_lib.reference`).  The recursive
  Newton-Euler algorithm (Luh, Walker and Paul 1980; Hoifodt 2011 eq 3.24-3.38 with the
  errata of his Appendix D) vectorised over the batch with numpy; ``M`` by unit
  accelerations (Hoifodt's Appendix B route), ``g`` at rest, ``C qd`` as the
  remainder, the Christoffel ``C`` from exact complex-step derivatives of ``M``.
* ``impl="numpy"`` (the default when numba is not installed): pure numpy, fast
  (:mod:`course_lib.dynamics_numpy`) -- the compiled kernels' recursions written out on Python
  floats for one state and on one array per joint for a batch -- tested against the reference
  and Pinocchio to round-off.
* ``impl="numba"`` (the default when numba is installed): compiled kernels in
  :mod:`course_lib.dynamics_fast` -- the same recursion for ``tau`` and a
  composite-rigid-body algorithm in link frames for ``M`` -- tested against
  the reference to round-off.
* ``impl="generated"``: the robot's symbolically derived module (:mod:`course_lib.codegen`).

Sign conventions: ``tau`` is the torque the joint motors apply to link i about
the joint axis; ``g(q) = dP/dq`` with ``P(q) = -sum_i m_i gravity . c_i(q)``,
zero at the base-frame origin (Hoifodt 2011 eq 6.32).
"""
from __future__ import annotations

import numpy as np

from .model import BACKENDS, SingularMassMatrixError, model_for

__all__ = [
    "inverse_dynamics", "mass_matrix", "gravity_vector", "coriolis_vector", "coriolis_matrix",
    "forward_dynamics", "kinetic_energy", "potential_energy", "total_energy", "mass_matrix_derivatives",
    "friction_torque", "fast_available", "SingularMassMatrixError",
]


def fast_available() -> bool:
    """True when the compiled (numba) kernels are importable."""
    from .model import default_backend
    return default_backend() == "numba"


def _model(robot, impl):
    if impl is not None and impl not in BACKENDS:
        raise ValueError(f"impl must be one of {sorted(BACKENDS)} (the backends of course_lib.compile) or None, "
                         f"got {impl!r}")
    return model_for(robot, impl)


def inverse_dynamics(robot, q, qd, qdd, gravity=None, *, impl=None):
    """Joint torques ``tau = M(q) qdd + C(q, qd) qd + g(q)`` by recursive Newton-Euler, plus the
    drive terms ``armature * qdd + f(qd)`` (module docstring; zero for the theses' robots).

    Parameters
    ----------
    robot : Robot
    q, qd, qdd : array_like, shape (n,) or (N, n)
        Joint angles [rad], rates [rad/s], accelerations [rad/s^2]; single
        states broadcast against batches.
    gravity : array_like of 3, optional
        Base-frame gravity [m/s^2]; default ``robot.gravity``.
    impl : {"numba", "numpy", "reference", "generated", "pinocchio"}, optional
        Backend (module docstring); default :func:`course_lib.model.default_backend`.

    Returns
    -------
    ndarray, shape (n,) or (N, n)
        Joint torques [N m], joint 1 first.

    References
    ----------
    Luh, Walker and Paul (1980); Hoifodt (2011) section 3.2 and Appendix D.

    Examples
    --------
    >>> from course_lib import load_robot
    >>> robot = load_robot("planar_2r")
    >>> print(np.round(inverse_dynamics(robot, [0, 0], [0, 0], [0, 0]), 4))
    [19.62  4.905]
    """
    return _model(robot, impl).inverse_dynamics(q, qd, qdd, gravity)


def mass_matrix(robot, q, *, impl=None):
    """Joint-space inertia matrix ``M(q)`` [kg m^2], symmetric positive definite, with the
    armature on its diagonal (``M + diag(armature)``).

    Returns
    -------
    ndarray, shape (n, n) or (N, n, n)

    Notes
    -----
    Reference: column j is the torque for ``qdd = e_j`` at rest without
    gravity (Hoifodt 2011, Appendix B: ``m_ij`` by unit accelerations).
    Numpy and compiled: composite rigid bodies in link frames (Walker and Orin 1982).
    """
    return _model(robot, impl).mass_matrix(q)


def gravity_vector(robot, q, gravity=None, *, impl=None):
    """Gravity torques ``g(q) = dP/dq`` [N m]: the torque that holds the arm at rest at ``q``.

    Parameters
    ----------
    robot : Robot
    q : array_like, shape (n,) or (N, n)
        Joint angles [rad].
    gravity : array_like of 3, optional
        Base-frame gravity [m/s^2]; default ``robot.gravity``.

    Returns
    -------
    ndarray, shape (n,) or (N, n)
        RNEA at ``qd = qdd = 0`` (Hoifodt 2011, Appendix B: ``g_i`` at rest).
    """
    return _model(robot, impl).gravity_vector(q, gravity)


def coriolis_vector(robot, q, qd, *, impl=None):
    """Coriolis and centrifugal torques ``C(q, qd) qd`` [N m]: RNEA at ``qdd = 0`` without gravity.

    Parameters
    ----------
    robot : Robot
    q, qd : array_like, shape (n,) or (N, n)
        Joint angles [rad] and rates [rad/s].

    Returns
    -------
    ndarray, shape (n,) or (N, n)
        The remainder ``tau - M qdd - g`` of Hoifodt's Appendix B (his ``C0Dq``).
    """
    return _model(robot, impl).coriolis_vector(q, qd)


def mass_matrix_derivatives(robot, q, *, impl=None):
    """``dM/dq_k`` for every k, exact to round-off by complex-step differentiation.

    Returns
    -------
    ndarray, shape (n, n, n) or (N, n, n, n)
        Entry ``[..., k, i, j]`` is ``dM_ij/dq_k`` [kg m^2/rad].

    Notes
    -----
    ``M(q + i h e_k) = M(q) + i h dM/dq_k + O(h^2)``: the imaginary part
    divided by ``h = 1e-30`` is the derivative with no cancellation error
    (Squire and Trapp 1998).  The reference RNEA is analytic in q.
    """
    return _model(robot, impl).mass_matrix_derivatives(q)


def coriolis_matrix(robot, q, qd, *, impl=None):
    """Coriolis matrix ``C(q, qd)`` from the Christoffel symbols of ``M`` [N m s].

    ``C_ij = sum_k c_ijk qd_k`` with ``c_ijk = 1/2 (dM_ij/dq_k + dM_ik/dq_j - dM_jk/dq_i)``,
    the choice for which ``Mdot - 2C`` is skew-symmetric (Spong et al. 2006
    eq 7.48-7.52; Son 1993 eq 3.29 gives the same symbols, symmetrised).

    Returns
    -------
    ndarray, shape (n, n) or (N, n, n)
    """
    return _model(robot, impl).coriolis_matrix(q, qd)


def forward_dynamics(robot, q, qd, tau, gravity=None, *, impl=None):
    """Joint accelerations ``qdd = M(q)^-1 (tau - C(q, qd) qd - g(q) - f(qd))`` [rad/s^2] (``M`` with
    the armature, ``f`` the friction: module docstring).

    ``M`` is symmetric positive definite, so the solve is a Cholesky
    factorisation (Son 1993 eq 5.1 used LU; Hoifodt 2011 eq 6.3).

    Parameters
    ----------
    robot : Robot
    q, qd, tau : array_like, shape (n,) or (N, n)
        Joint angles [rad], rates [rad/s] and torques [N m].
    gravity : array_like of 3, optional
        Base-frame gravity [m/s^2]; default ``robot.gravity``.
    impl : {"numba", "numpy", "reference", "generated", "pinocchio"}, optional

    Returns
    -------
    ndarray, shape (n,) or (N, n)
        Joint accelerations [rad/s^2].

    Examples
    --------
    >>> from course_lib import load_robot
    >>> robot = load_robot("planar_2r")
    >>> q, qd = np.array([0.3, -0.4]), np.array([1.0, 2.0])
    >>> tau = inverse_dynamics(robot, q, qd, [0.5, -0.2])
    >>> print(np.round(forward_dynamics(robot, q, qd, tau), 12))
    [ 0.5 -0.2]
    """
    return _model(robot, impl).forward_dynamics(q, qd, tau, gravity)


def kinetic_energy(robot, q, qd, *, impl=None):
    """Kinetic energy ``K = 1/2 qd' M(q) qd`` [J] (Hoifodt 2011 eq 6.31), the rotors'
    ``1/2 sum armature_i qd_i^2`` included.

    The reference sums ``1/2 m v_c . v_c + 1/2 w . I w`` over the links (eq 6.30),
    an independent route to ``M``.
    """
    return _model(robot, impl).kinetic_energy(q, qd)


def potential_energy(robot, q, gravity=None, *, impl=None):
    """Potential energy ``P = -sum_i m_i gravity . c_i(q)`` [J], zero at the base-frame origin.

    With gravity ``(0, 0, -g)`` this is Hoifodt's ``sum m_i g h_ci`` (eq 6.32),
    ``h_ci`` the height of link i's centre of mass above the base frame, here
    computed from forward kinematics (his eq 6.38 is exact only at q4 = 0).
    """
    return _model(robot, impl).potential_energy(q, gravity)


def total_energy(robot, q, qd, gravity=None, *, impl=None):
    """Total mechanical energy ``K + P`` [J], shape () or (N,); constant along a zero-torque run."""
    return _model(robot, impl).total_energy(q, qd, gravity)


def friction_torque(robot, qd, *, impl=None):
    """Joint friction torque ``f(qd)`` [N m] (N for a prismatic joint), elementwise per joint.

    ``f = viscous qd + c+ max(sigma, 0) + c- max(-sigma, 0)`` with ``sigma = tanh(qd / v_c)``,
    ``(c+, c-)`` the link's ``coulomb`` pair and ``v_c`` the robot's ``coulomb_velocity`` [rad/s]:
    the Coulomb torque is ``c+`` moving forwards, ``c-`` (<= 0) moving backwards, and passes
    smoothly through zero at rest (``docs/friction.md``).  Friction dissipates, ``qd . f >= 0``.

    Parameters
    ----------
    robot : Robot or Model
    qd : array_like, shape (n,) or (N, n)
        Joint rates [rad/s].

    Returns
    -------
    ndarray, shape (n,) or (N, n)

    Examples
    --------
    >>> from course_lib import Link, Robot
    >>> link = Link(a=1.0, alpha=0.0, d=0.0, theta=0.0, mass=1.0, com=(0.5, 0, 0),
    ...             inertia=((0, 0, 0), (0, 0.1, 0), (0, 0, 0.1)), viscous=2.0, coulomb=(1.0, -0.5))
    >>> robot = Robot(name="1R", source="example", convention="standard", gravity=(0, 0, 0), links=(link,))
    >>> print(np.round(friction_torque(robot, [[1.0], [-1.0], [0.0]]), 6).ravel())
    [ 3.  -2.5  0. ]
    """
    return _model(robot, impl).friction_torque(qd)
