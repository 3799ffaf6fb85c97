"""The readable reference of the numeric dynamics: numpy, batched, on a robot's packed arrays.

These are the algorithms behind ``backend="reference"`` of :func:`course_lib.compile` and the yardstick
every other backend is tested against (the fast pure-numpy path, ``backend="numpy"``, is
:mod:`course_lib.dynamics_numpy`).  Each function takes the packed arrays ``P`` of a robot
(:func:`course_lib.kinematics.packed`) and states with the batch axis first, ``(N, n)``; each works for
complex ``q`` (the complex-step derivatives below rely on it).  Call the model object or
:mod:`course_lib.dynamics` rather than these.

* :func:`forward_recursion`, :func:`rnea`: recursive Newton-Euler (Luh, Walker and Paul 1980;
  Hoifodt 2011 eq 3.24-3.38 with the errata of his Appendix D), link-frame components; revolute
  and prismatic joints, gravity given in the base frame and rotated into DH frame 0.
* :func:`mass_matrix`: ``M`` by unit accelerations (Hoifodt's Appendix B route).
* :func:`kinetic_energy`: ``sum 1/2 m v_c . v_c + 1/2 w . I w`` (Hoifodt eq 6.30), a route to the
  energy independent of ``M``.
* :func:`mass_matrix_derivatives`, :func:`christoffel_coriolis`: ``dM/dq`` by complex steps and the
  Christoffel ``C(q, qd)``.
"""
from __future__ import annotations

import numpy as np

from .kinematics import relative_transforms

__all__ = ["forward_recursion", "rnea", "mass_matrix", "kinetic_energy", "mass_matrix_derivatives",
           "christoffel_coriolis"]


def forward_recursion(P, q, qd, qdd, g):
    """The forward (kinematic) recursion of the Newton-Euler algorithm, in link-frame components.

    Returns ``R, p`` (rotation (N, n, 3, 3) and origin (N, n, 3) of frame i in frame i-1) and, per link,
    ``(w, wd, a)``: angular velocity, angular acceleration and the acceleration of the frame origin
    with gravity as the base acceleration ``-g`` (Hoifodt eq 3.29, 3.33, 3.38), each (N, 3).  ``g`` is
    in the base frame; the recursion starts from its components in DH frame 0, ``R_base^T g``.

    A revolute joint turns about ``axis`` through the joint origin, so the origin's acceleration is
    first carried from frame i-1 to the joint origin (``p_pre``, fixed in link i-1), then to the frame
    origin.  A prismatic joint slides the moved joint origin along the axis: it sits at
    ``p_pre + q_i z`` in frame i-1, and its acceleration gains the relative terms
    ``2 w x z qd_i + z qdd_i`` (Coriolis and sliding acceleration); the link turns with link i-1.
    """
    N, n = q.shape
    R, p = relative_transforms(P, q)
    dt = np.result_type(q, qd, qdd, float)
    w = np.zeros((N, 3), dt)
    wd = np.zeros((N, 3), dt)
    a = np.broadcast_to(-P.gravity0(g), (N, 3)).astype(dt)
    out = []
    for i in range(n):
        z = P.axis[i]
        r = -P.p_joint[i]                          # joint origin -> frame-i origin, frame i
        Rt = np.swapaxes(R[:, i], -1, -2)
        if P.prismatic[i]:
            s = P.p_pre[i] + q[:, i, None] * P.R_pre[i][:, 2]       # frame i-1 -> moved joint origin
            a_joint = a + np.cross(wd, s) + np.cross(w, np.cross(w, s))
            w = np.einsum("Sij,Sj->Si", Rt, w)
            wd = np.einsum("Sij,Sj->Si", Rt, wd)
            zqd = z * qd[:, i, None]
            a = (np.einsum("Sij,Sj->Si", Rt, a_joint) + 2.0 * np.cross(w, zqd) + z * qdd[:, i, None]
                 + np.cross(wd, r) + np.cross(w, np.cross(w, r)))
        else:
            a_joint = a + np.cross(wd, P.p_pre[i]) + np.cross(w, np.cross(w, P.p_pre[i]))
            w_in = np.einsum("Sij,Sj->Si", Rt, w)
            w = w_in + z * qd[:, i, None]
            wd = np.einsum("Sij,Sj->Si", Rt, wd) + z * qdd[:, i, None] + np.cross(w_in, z * qd[:, i, None])
            a = np.einsum("Sij,Sj->Si", Rt, a_joint) + np.cross(wd, r) + np.cross(w, np.cross(w, r))
        out.append((w, wd, a))
    return R, p, out


def rnea(P, q, qd, qdd, g):
    """Joint torques (N, n) [N m] by recursive Newton-Euler; link-frame components, batch axis first.

    Forward recursion (frame i): angular velocity and acceleration of link i,
    linear acceleration of its frame origin and centre of mass (Hoifodt
    eq 3.29, 3.33, 3.37, 3.38); backward recursion: force ``f_i`` and moment
    ``n_i`` (about the origin of frame i) exerted by link i-1 on link i
    (eq 3.24, 3.27), joint torque ``tau_i = z_i . (moment about the joint axis)``, or for a
    prismatic joint its force ``z_i . f_i`` [N].
    Gravity ``g`` (base frame, m/s^2) enters as the base acceleration ``-R_base^T g`` in DH
    frame 0 (equivalent to Hoifodt's ``m_i g_i`` terms).
    """
    N, n = q.shape
    dt = np.result_type(q, qd, qdd, float)
    F = np.empty((N, n, 3), dt)
    Nm = np.empty((N, n, 3), dt)
    R, p, links = forward_recursion(P, q, qd, qdd, g)
    for i, (w, wd, a) in enumerate(links):
        c = P.com[i]
        ac = a + np.cross(wd, c) + np.cross(w, np.cross(w, c))
        I = P.inertia[i]
        F[:, i] = P.mass[i] * ac
        Nm[:, i] = wd @ I.T + np.cross(w, w @ I.T)
    tau = np.empty((N, n), dt)
    f = np.zeros((N, 3), dt)
    m = np.zeros((N, 3), dt)
    for i in range(n - 1, -1, -1):
        if i + 1 < n:
            fc = np.einsum("Sij,Sj->Si", R[:, i + 1], f)
            mc = np.einsum("Sij,Sj->Si", R[:, i + 1], m) + np.cross(p[:, i + 1], fc)
        else:
            fc = np.zeros((N, 3), dt)
            mc = np.zeros((N, 3), dt)
        f = fc + F[:, i]
        m = mc + np.cross(P.com[i], F[:, i]) + Nm[:, i]
        tau[:, i] = f @ P.axis[i] if P.prismatic[i] else (m - np.cross(P.p_joint[i], f)) @ P.axis[i]
    return tau


def mass_matrix(P, q):
    """M (N, n, n) [kg m^2] by unit accelerations: column j = RNEA(q, 0, e_j) without gravity."""
    N, n = q.shape
    qq = np.repeat(q, n, axis=0)
    E = np.tile(np.eye(n), (N, 1))
    M = rnea(P, qq, np.zeros_like(E), E, np.zeros(3)).reshape(N, n, n)
    return np.swapaxes(M, 1, 2)  # row i, column j


def kinetic_energy(P, q, qd):
    """Kinetic energy (N,) [J] from link velocities: sum of 1/2 m v_c.v_c + 1/2 w.I w (Hoifodt eq 6.30).

    A prismatic joint adds ``z qd_i`` to the velocity of the moved joint origin (at ``p_pre + q_i z``
    in frame i-1) and nothing to the angular velocity.
    """
    N, n = q.shape
    R, _ = relative_transforms(P, q)
    w = np.zeros((N, 3))
    v = np.zeros((N, 3))
    K = np.zeros(N)
    for i in range(n):
        z = P.axis[i]
        Rt = np.swapaxes(R[:, i], -1, -2)
        if P.prismatic[i]:
            v_joint = v + np.cross(w, P.p_pre[i] + q[:, i, None] * P.R_pre[i][:, 2])
            w = np.einsum("Sij,Sj->Si", Rt, w)
            v = np.einsum("Sij,Sj->Si", Rt, v_joint) + z * qd[:, i, None] + np.cross(w, -P.p_joint[i])
        else:
            v_joint = v + np.cross(w, P.p_pre[i])
            w = np.einsum("Sij,Sj->Si", Rt, w) + z * qd[:, i, None]
            v = np.einsum("Sij,Sj->Si", Rt, v_joint) + np.cross(w, -P.p_joint[i])
        vc = v + np.cross(w, P.com[i])
        K += 0.5 * P.mass[i] * np.einsum("Si,Si->S", vc, vc) + 0.5 * np.einsum("Si,ij,Sj->S", w, P.inertia[i], w)
    return K


#: Step of the complex-step derivatives [rad or m]; far below round-off, no cancellation error.
COMPLEX_STEP = 1e-30


def complex_step_jacobian(fn, q, n):
    """``d fn(q) / dq_k`` for every k of a batch q (N, n): entry ``[S, k, ...]``, exact to round-off.

    ``fn(q + i h e_k) = fn(q) + i h dfn/dq_k + O(h^2)`` for an ``fn`` analytic in q that accepts a
    complex batch (Squire and Trapp 1998).
    """
    N = q.shape[0]
    h = COMPLEX_STEP
    qc = np.repeat(q.astype(complex), n, axis=0) + 1j * h * np.tile(np.eye(n), (N, 1))
    out = fn(qc).imag / h
    return out.reshape((N, n) + out.shape[1:])


def mass_matrix_derivatives(P, q):
    """``dM/dq_k`` (N, n, n, n) [kg m^2/rad], entry ``[S, k, i, j] = dM_ij/dq_k``, by complex steps."""
    return complex_step_jacobian(lambda qc: mass_matrix(P, qc), q, q.shape[1])


def christoffel_coriolis(dM, qd):
    """Coriolis matrix ``C(q, qd)`` (N, n, n) [N m s] from ``dM`` (N, n, n, n) as [S, k, i, j].

    ``C_ij = sum_k c_ijk qd_k`` with ``c_ijk = 1/2 (dM_ij/dq_k + dM_ik/dq_j - dM_jk/dq_i)``, the choice
    for which ``Mdot - 2C`` is skew-symmetric (Spong et al. 2006 eq 7.48-7.52; Son 1993 eq 3.29
    gives the same symbols, symmetrised).
    """
    dMk = np.transpose(dM, (0, 2, 3, 1))              # dM_ij/dq_k as [S, i, j, k]
    c = 0.5 * (dMk + np.transpose(dMk, (0, 1, 3, 2)) - np.transpose(dMk, (0, 3, 2, 1)))
    return np.einsum("Sijk,Sk->Sij", c, qd)
