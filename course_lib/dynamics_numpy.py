"""The fast pure-numpy dynamics: RNEA, composite rigid bodies and link-by-link kinetic energy, no numba.

This is the path behind ``backend="numpy"`` of :func:`course_lib.compile`, the default when numba is not
installed; call the model, not these.  It computes what the compiled kernels of
:mod:`course_lib.dynamics_fast` compute, by the same recursions in link frames, and is tested against the
readable reference (:mod:`course_lib.reference`, ``backend="reference"``) and against Pinocchio to
round-off (``tests/test_model.py``, ``tests/test_dynamics.py``).

What makes it fast where the reference is slow: the reference builds a small numpy array for every 3-vector
of every joint (about a hundred ``np.cross`` calls per inverse-dynamics call), and for one state the
per-call cost of numpy, not the arithmetic, is what it pays.  Here every 3-vector is a tuple of three
numbers and every product is written out component by component, on the robot's constants prepared once
(:class:`Tables`, kept by the model).  The same code serves both cases:

* one state: the numbers are Python floats (``math.cos``, ``math.sin``), which for 3-vectors is tens of
  times faster than numpy arrays of length three;
* a batch ``(N, n)``: the numbers are numpy arrays of the N samples (one row of the transposed batch per
  joint), so one pass of the recursion serves all N states and each operation is one vectorised numpy
  call.  Complex batches work too (the complex-step derivatives of ``M``: every step is analytic in q).

* :func:`inverse_dynamics` -- recursive Newton-Euler (Luh, Walker and Paul 1980; Hoifodt 2011
  eq 3.24-3.38): joint i moves frame i-1 to frame i by ``(R_pre, p_pre) J(q_i) (R_post, p_post)``,
  ``J`` a rotation about or a translation along z.
* :func:`mass_matrix` -- the composite-rigid-body algorithm in link frames (Walker and Orin 1982,
  method 3; the steps of ``dynamics_fast._crba_block``): the composite of links i..n (mass, first
  moment ``h`` and inertia ``J`` about frame i's origin) is carried inwards, a unit acceleration of
  joint i at rest needs the wrench ``F = z x (h - m o)``, ``N0 = J z - h x (z x o)`` (``o`` the joint
  origin), ``M[i, i] = z . (N0 - o x F)``, and that wrench carried inwards as in the RNEA's backward
  recursion gives ``M[i, j]`` for ``j < i``.
* :func:`kinetic_energy` -- ``sum 1/2 m v_c . v_c + 1/2 w . I w`` from the link velocities (Hoifodt eq
  6.30), one forward pass, a route to the energy independent of ``M``.

Drive terms (armature, friction) are the model's, on the joint side (:mod:`course_lib.model`).
"""
from __future__ import annotations

import math

import numpy as np

from .robot import parallel_axis

__all__ = ["Tables", "inverse_dynamics", "mass_matrix", "kinetic_energy"]

_F64 = np.dtype(np.float64)


class Tables:
    """The constants of a robot's packed arrays (:class:`~course_lib.kinematics.Packed`) as Python floats,
    one tuple per link, prepared once by the model that owns them.

    ``links[i]`` is ``(R_pre, p_pre, R_post, p_post, z, o, mass, com, inertia, slide, own_h, own_J)``:
    rotations and inertias as 9-tuples (row-major), vectors as 3-tuples, ``z`` the joint axis and ``o``
    the joint origin in frame i (``Packed.axis``, ``Packed.p_joint``), ``slide`` True for a prismatic
    joint, and the link alone as the composite-rigid-body algorithm starts it: first moment ``m c`` and
    inertia about the frame origin ``I + m (|c|^2 E - c c')``.
    """

    __slots__ = ("n", "links")

    def __init__(self, P):
        n = P.mass.shape[0]
        J_own = P.inertia + parallel_axis(P.mass, P.com)

        def t(a):
            return tuple(float(x) for x in np.ravel(a))

        self.n = n
        self.links = tuple((t(P.R_pre[i]), t(P.p_pre[i]), t(P.R_post[i]), t(P.p_post[i]), t(P.axis[i]),
                            t(P.p_joint[i]), float(P.mass[i]), t(P.com[i]), t(P.inertia[i]), bool(P.prismatic[i]),
                            t(P.mass[i] * P.com[i]), t(J_own[i])) for i in range(n))


# ----------------------------------------------------------------------------------------------
# 3-vectors as tuples of numbers (floats, or arrays of the samples of a batch)
# ----------------------------------------------------------------------------------------------

def _cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _mv(R, v):
    """R @ v, R a row-major 9-tuple."""
    return (R[0] * v[0] + R[1] * v[1] + R[2] * v[2], R[3] * v[0] + R[4] * v[1] + R[5] * v[2],
            R[6] * v[0] + R[7] * v[1] + R[8] * v[2])


def _mtv(R, v):
    """R.T @ v, R a row-major 9-tuple."""
    return (R[0] * v[0] + R[3] * v[1] + R[6] * v[2], R[1] * v[0] + R[4] * v[1] + R[7] * v[2],
            R[2] * v[0] + R[5] * v[1] + R[8] * v[2])


def _carry(R, p, f, m):
    """A wrench (force f, moment m about frame i's origin, frame i) in frame i-1, with ``(R, p)`` the pose
    of frame i in frame i-1: ``f' = R f``, ``m' = R m + p x f'``."""
    f = _mv(R, f)
    mo = _mv(R, m)
    return f, (mo[0] + p[1] * f[2] - p[2] * f[1], mo[1] + p[2] * f[0] - p[0] * f[2], mo[2] + p[0] * f[1] - p[1] * f[0])


def _joint_torque(z, o, slide, f, m):
    """What joint i transmits of the wrench (f, m): the force along its axis z, or the moment about the
    axis through o."""
    if slide:
        return z[0] * f[0] + z[1] * f[1] + z[2] * f[2]
    return (z[0] * (m[0] - (o[1] * f[2] - o[2] * f[1])) + z[1] * (m[1] - (o[2] * f[0] - o[0] * f[2]))
            + z[2] * (m[2] - (o[0] * f[1] - o[1] * f[0])))


def _frames(T, q):
    """``(R, p)`` of frame i in frame i-1 for every joint: ``R_pre Rz(q_i) R_post`` and its origin
    (``Trans(z, q_i)`` instead of the rotation for a prismatic joint).  ``q`` is a sequence of n numbers."""
    out = []
    single = type(q[0]) is float
    cos, sin = (math.cos, math.sin) if single else (np.cos, np.sin)
    for (r, u, b, t, _z, _o, _m, _c, _I, slide, _h, _J), qi in zip(T.links, q):
        if slide:
            c, s, t2 = 1.0, 0.0, t[2] + qi
        else:
            try:
                c, s, t2 = cos(qi), sin(qi), t[2]
            except ValueError:                   # math's cosine of an infinite angle: NaN, as numpy's
                c, s, t2 = math.nan, math.nan, t[2]
        a00, a01 = r[0] * c + r[1] * s, r[1] * c - r[0] * s     # R_pre Rz(q): columns 0 and 1 turn
        a10, a11 = r[3] * c + r[4] * s, r[4] * c - r[3] * s
        a20, a21 = r[6] * c + r[7] * s, r[7] * c - r[6] * s
        a02, a12, a22 = r[2], r[5], r[8]
        R = (a00 * b[0] + a01 * b[3] + a02 * b[6], a00 * b[1] + a01 * b[4] + a02 * b[7],
             a00 * b[2] + a01 * b[5] + a02 * b[8],
             a10 * b[0] + a11 * b[3] + a12 * b[6], a10 * b[1] + a11 * b[4] + a12 * b[7],
             a10 * b[2] + a11 * b[5] + a12 * b[8],
             a20 * b[0] + a21 * b[3] + a22 * b[6], a20 * b[1] + a21 * b[4] + a22 * b[7],
             a20 * b[2] + a21 * b[5] + a22 * b[8])
        p = (u[0] + a00 * t[0] + a01 * t[1] + a02 * t2, u[1] + a10 * t[0] + a11 * t[1] + a12 * t2,
             u[2] + a20 * t[0] + a21 * t[1] + a22 * t2)
        out.append((R, p))
    return out


# ----------------------------------------------------------------------------------------------
# The recursions on sequences of numbers (one per joint)
# ----------------------------------------------------------------------------------------------

def _rnea(T, q, qd, qdd, g0):
    """Joint torques (a list of n numbers) by recursive Newton-Euler in link frames; ``g0`` the gravity
    in DH frame 0, entering as the base acceleration ``-g0``."""
    frames = _frames(T, q)
    w = wd = (0.0, 0.0, 0.0)
    a = (-g0[0], -g0[1], -g0[2])
    wrenches = []
    for (rp, s, _b, _t, z, o, m, c, I, slide, _h, _J), (R, _p), qi, qdi, qddi in zip(T.links, frames, q, qd, qdd):
        if slide:                                # the moved joint origin: p_pre + q z_{i-1} (frame i-1)
            s = (s[0] + rp[2] * qi, s[1] + rp[5] * qi, s[2] + rp[8] * qi)
        # the acceleration of the joint origin (frame i-1): a + wd x s + w x (w x s)
        wws = _cross(w, _cross(w, s))
        wds = _cross(wd, s)
        aj = (a[0] + wds[0] + wws[0], a[1] + wds[1] + wws[1], a[2] + wds[2] + wws[2])
        zqd = (z[0] * qdi, z[1] * qdi, z[2] * qdi)
        if slide:
            w = _mtv(R, w)
            wd = _mtv(R, wd)
            aj = _mtv(R, aj)
            wz = _cross(w, zqd)
            aj = (aj[0] + 2.0 * wz[0] + z[0] * qddi, aj[1] + 2.0 * wz[1] + z[1] * qddi,
                  aj[2] + 2.0 * wz[2] + z[2] * qddi)
        else:
            w_in = _mtv(R, w)
            w = (w_in[0] + zqd[0], w_in[1] + zqd[1], w_in[2] + zqd[2])
            wdr = _mtv(R, wd)
            wz = _cross(w_in, zqd)
            wd = (wdr[0] + z[0] * qddi + wz[0], wdr[1] + z[1] * qddi + wz[1], wdr[2] + z[2] * qddi + wz[2])
            aj = _mtv(R, aj)
        # the frame origin, r = -o from the joint origin: a = aj + wd x r + w x (w x r)
        wo = _cross(w, o)
        wwo = _cross(w, wo)
        wdo = _cross(wd, o)
        a = (aj[0] - wdo[0] - wwo[0], aj[1] - wdo[1] - wwo[1], aj[2] - wdo[2] - wwo[2])
        wc = _cross(w, c)
        wwc = _cross(w, wc)
        wdc = _cross(wd, c)
        F = (m * (a[0] + wdc[0] + wwc[0]), m * (a[1] + wdc[1] + wwc[1]), m * (a[2] + wdc[2] + wwc[2]))
        Iw = _mv(I, w)
        Iwd = _mv(I, wd)
        wIw = _cross(w, Iw)
        cF = _cross(c, F)
        wrenches.append((F, (Iwd[0] + wIw[0] + cF[0], Iwd[1] + wIw[1] + cF[1], Iwd[2] + wIw[2] + cF[2])))
    tau = [0.0] * T.n
    f = mo = None
    for i in range(T.n - 1, -1, -1):
        F, Nc = wrenches[i]
        if f is None:
            f, mo = F, Nc
        else:
            fc, mc = _carry(*frames[i + 1], f, mo)
            f = (fc[0] + F[0], fc[1] + F[1], fc[2] + F[2])
            mo = (mc[0] + Nc[0], mc[1] + Nc[1], mc[2] + Nc[2])
        _rp, _pp, _b, _t, z, o, _m, _c, _I, slide, _h, _J = T.links[i]
        tau[i] = _joint_torque(z, o, slide, f, mo)
    return tau


def _carry_composite(R, p, m, h, J):
    """A composite (mass m, first moment h, inertia J about frame i's origin, frame i) in frame i-1, with
    ``(R, p)`` the pose of frame i in frame i-1: ``h' = R h``, ``J' = R J R' + (m |p|^2 + 2 p.h') E
    - m p p' - p h'' - h' p'`` (J symmetric: six entries computed); returns ``(m p + h', J')``."""
    h0, h1, h2 = _mv(R, h)
    J00, J01, J02, _, J11, J12, _, _, J22 = J
    R00, R01, R02, R10, R11, R12, R20, R21, R22 = R
    p0, p1, p2 = p
    T00 = R00 * J00 + R01 * J01 + R02 * J02          # R J
    T01 = R00 * J01 + R01 * J11 + R02 * J12
    T02 = R00 * J02 + R01 * J12 + R02 * J22
    T10 = R10 * J00 + R11 * J01 + R12 * J02
    T11 = R10 * J01 + R11 * J11 + R12 * J12
    T12 = R10 * J02 + R11 * J12 + R12 * J22
    T20 = R20 * J00 + R21 * J01 + R22 * J02
    T21 = R20 * J01 + R21 * J11 + R22 * J12
    T22 = R20 * J02 + R21 * J12 + R22 * J22
    d = m * (p0 * p0 + p1 * p1 + p2 * p2) + 2.0 * (p0 * h0 + p1 * h1 + p2 * h2)
    s00 = T00 * R00 + T01 * R01 + T02 * R02 - m * p0 * p0 - 2.0 * p0 * h0 + d
    s11 = T10 * R10 + T11 * R11 + T12 * R12 - m * p1 * p1 - 2.0 * p1 * h1 + d
    s22 = T20 * R20 + T21 * R21 + T22 * R22 - m * p2 * p2 - 2.0 * p2 * h2 + d
    s01 = T00 * R10 + T01 * R11 + T02 * R12 - m * p0 * p1 - p0 * h1 - h0 * p1
    s02 = T00 * R20 + T01 * R21 + T02 * R22 - m * p0 * p2 - p0 * h2 - h0 * p2
    s12 = T10 * R20 + T11 * R21 + T12 * R22 - m * p1 * p2 - p1 * h2 - h1 * p2
    return (m * p0 + h0, m * p1 + h1, m * p2 + h2), (s00, s01, s02, s01, s11, s12, s02, s12, s22)


def _crba(T, q):
    """The mass matrix (a list of n rows of n numbers) by composite rigid bodies in link frames."""
    n = T.n
    frames = _frames(T, q)
    comp = [None] * n
    last = T.links[-1]
    comp[-1] = (last[6], last[10], last[11])
    for i in range(n - 1, 0, -1):               # composite i-1 = link i-1 + composite i carried inwards
        m, h, J = comp[i]
        hc, Jc = _carry_composite(*frames[i], m, h, J)
        own = T.links[i - 1]
        ho, Jo = own[10], own[11]
        comp[i - 1] = (own[6] + m, (ho[0] + hc[0], ho[1] + hc[1], ho[2] + hc[2]),
                       tuple(x + y for x, y in zip(Jo, Jc)))
    M = [[0.0] * n for _ in range(n)]
    for i in range(n):
        m, h, J = comp[i]
        z, o, slide = T.links[i][4], T.links[i][5], T.links[i][9]
        if slide:                                # F = m z, N0 = h x z
            F = (z[0] * m, z[1] * m, z[2] * m)
            N0 = _cross(h, z)
        else:                                    # F = z x (h - m o), N0 = J z - h x (z x o)
            F = _cross(z, (h[0] - o[0] * m, h[1] - o[1] * m, h[2] - o[2] * m))
            Jz = _mv(J, z)
            hzo = _cross(h, _cross(z, o))
            N0 = (Jz[0] - hzo[0], Jz[1] - hzo[1], Jz[2] - hzo[2])
        M[i][i] = _joint_torque(z, o, slide, F, N0)
        for j in range(i - 1, -1, -1):           # the wrench carried inwards: joint j's share is M[i, j]
            F, N0 = _carry(*frames[j + 1], F, N0)
            lj = T.links[j]
            M[i][j] = M[j][i] = _joint_torque(lj[4], lj[5], lj[9], F, N0)
    return M


def _kinetic(T, q, qd):
    """Kinetic energy (one number) from the link velocities: ``sum 1/2 m v_c . v_c + 1/2 w . I w``."""
    frames = _frames(T, q)
    w = v = (0.0, 0.0, 0.0)
    K = 0.0
    for (rp, s, _b, _t, z, o, m, c, I, slide, _h, _J), (R, _p), qi, qdi in zip(T.links, frames, q, qd):
        if slide:
            s = (s[0] + rp[2] * qi, s[1] + rp[5] * qi, s[2] + rp[8] * qi)
        ws = _cross(w, s)
        vj = _mtv(R, (v[0] + ws[0], v[1] + ws[1], v[2] + ws[2]))
        w = _mtv(R, w)
        if slide:
            vj = (vj[0] + z[0] * qdi, vj[1] + z[1] * qdi, vj[2] + z[2] * qdi)
        else:
            w = (w[0] + z[0] * qdi, w[1] + z[1] * qdi, w[2] + z[2] * qdi)
        wo = _cross(w, o)                        # the frame origin is at -o from the joint origin
        v = (vj[0] - wo[0], vj[1] - wo[1], vj[2] - wo[2])
        wc = _cross(w, c)
        vc = (v[0] + wc[0], v[1] + wc[1], v[2] + wc[2])
        Iw = _mv(I, w)
        K = K + 0.5 * m * (vc[0] * vc[0] + vc[1] * vc[1] + vc[2] * vc[2]) \
            + 0.5 * (w[0] * Iw[0] + w[1] * Iw[1] + w[2] * Iw[2])
    return K


# ----------------------------------------------------------------------------------------------
# Entry points on batches (N, n): one state as Python floats, more as one array per joint
# ----------------------------------------------------------------------------------------------

def _numbers(*batches):
    """Each batch (N, n) as n numbers: floats for one float64 state, else the joint's row of the transposed
    batch (N,) (contiguous); and the result's dtype."""
    if batches[0].shape[0] == 1 and all(b.dtype is _F64 for b in batches):
        return [b[0].tolist() for b in batches], None
    dt = np.result_type(*batches, float)
    return [list(np.ascontiguousarray(b.T, dtype=dt)) for b in batches], dt


def inverse_dynamics(T, q, qd, qdd, g0):
    """Joint torques (N, n) [N m] by recursive Newton-Euler; q, qd, qdd (N, n), ``g0`` the gravity (3,) in
    DH frame 0 [m/s^2] (``Packed.gravity0``)."""
    (qs, qds, qdds), dt = _numbers(q, qd, qdd)
    tau = _rnea(T, qs, qds, qdds, tuple(float(x) for x in g0))
    if dt is None:
        return np.array([tau])
    out = np.empty(q.shape, dt)
    for i, t in enumerate(tau):
        out[:, i] = t
    return out


def mass_matrix(T, q):
    """Mass matrices (N, n, n) [kg m^2] by composite rigid bodies; q (N, n), float or complex."""
    (qs,), dt = _numbers(q)
    M = _crba(T, qs)
    if dt is None:
        return np.array([M])
    n = T.n
    out = np.empty((q.shape[0], n, n), dt)
    for i in range(n):
        for j in range(n):
            out[:, i, j] = M[i][j]
    return out


def kinetic_energy(T, q, qd):
    """Kinetic energy (N,) [J] from the link velocities; q, qd (N, n)."""
    (qs, qds), dt = _numbers(q, qd)
    K = _kinetic(T, qs, qds)
    if dt is None:
        return np.array([K])
    return np.broadcast_to(K, q.shape[:1]).astype(dt)
