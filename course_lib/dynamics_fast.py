"""Compiled (numba) kernels of the numeric dynamics: RNEA, CRBA and forward dynamics.

This is the fast path behind ``backend="numba"`` of :func:`course_lib.compile` (and ``impl="numba"``
of :mod:`course_lib.dynamics`); call the model, not these.  The kernels are tested against the
readable numpy reference to round-off (``tests/test_model.py``, ``tests/test_dynamics.py``) and
against Pinocchio.

* :func:`rnea` -- recursive Newton-Euler in link frames, the same recursion as
  ``course_lib.dynamics._rnea`` (Luh, Walker and Paul 1980; Hoifodt 2011
  eq 3.24-3.38): joint i moves frame i-1 to frame i by
  ``(R_pre, p_pre) Rot(z, q_i) (R_post, p_post)``.
* :func:`crba` -- the composite-rigid-body algorithm (Walker and Orin 1982,
  method 3) in link frames, a different algorithm from the reference's
  unit-acceleration RNEA.  For the composite of links i..n (mass ``m_c``,
  first moment ``h_c = m_c c_c`` and rotational inertia ``J_c`` about the
  origin of frame i, all in frame i) a unit angular acceleration about joint
  axis ``z_i`` through point ``o_i``, at rest, needs the force
  ``F = z_i x (h_c - m_c o_i)`` and the moment about the frame origin
  ``N0 = J_c z_i - h_c x (z_i x o_i)``; then ``M[i, i] = z_i . (N0 - o_i x F)``,
  and the wrench carried inwards as in the RNEA's backward recursion gives
  ``M[j, i] = M[i, j]`` for ``j < i``.  Link frames keep small wrist entries
  accurate to round-off of their own size (the base-frame form lost about
  6.5e-13 relative on them).
* :func:`forward_dynamics` -- ``qdd = M^-1 (tau - h)``, ``h`` from the RNEA at
  ``qdd = 0``, by a Cholesky factorisation ``M = L L'`` that reports
  the first sample whose ``M`` is singular to a relative pivot tolerance.

A batch is worked in blocks of :data:`_BLOCK` samples with the sample as the last axis of the work
arrays: the joint transforms (with sines and cosines by fdlibm's kernels, which vectorise where the
C library's calls do not), every step of the composite-rigid-body algorithm and the Cholesky
solve are each one unit-stride loop over the samples of a block, which the compiler turns into
SIMD code; the RNEA runs sample by sample on the block's transforms.  One state is the same code on
a block of one sample, so it gives the bits of its row in a batch.  No allocation per sample.

The parameters of a :class:`~course_lib.kinematics.Packed` are packed once
(:func:`kernel_params`, kept by the model that owns them) into one contiguous
float64 array of shape ``(n, 57)`` so that a call type-checks few arguments.  Kernels are compiled on
first call (``cache=True`` stores the machine code in ``__pycache__``), never
at import.
"""
from __future__ import annotations

import numpy as np
from numba import njit

from .robot import parallel_axis

__all__ = ["rnea", "crba", "forward_dynamics", "kernel_params", "rnea_single", "crba_single",
           "forward_dynamics_single", "seal_single_kernels", "cache_folder", "cache_counts", "seed_cache",
           "export_cache"]

# Column offsets of the packed parameter array, one row per link.
_RPRE, _PPRE, _RPOST, _PPOST, _AXIS, _PJ, _MASS, _COM, _INER, _PRISM, _OWN = 0, 9, 12, 21, 24, 27, 30, 31, 34, 43, 44
_NCOL = 57

#: Samples per block of the batch kernels: each step of the composite-rigid-body algorithm is one loop
#: over the samples of a block (the sample is the last axis of the work arrays, so the loop is
#: unit-stride and the compiler vectorises it); 64 samples of a 6-joint arm fit in the level-2 cache.
_BLOCK = 64

#: The kernels' floating-point flags: only ``contract`` (a*b + c may be one fused multiply-add, rounded
#: once); no reassociation, no assumptions about NaN or infinity.
_FASTMATH = {"contract"}
_jit = njit(cache=True, fastmath=_FASTMATH)
#: A step of a block loop, inlined into the loop (numba IR) so the loop over the samples is vectorised.
_step = njit(cache=True, fastmath=_FASTMATH, inline="always")

_F64 = np.dtype(np.float64)


def kernel_params(P) -> np.ndarray:
    """The packed kernel parameters of a Packed, shape (n, 57), read-only.

    Row i holds, in this order: ``R_pre`` (9, row-major), ``p_pre`` (3),
    ``R_post`` (9), ``p_post`` (3), ``axis`` (3), ``p_joint`` (3), ``mass``
    (1), ``com`` (3), ``inertia`` (9, row-major), all SI, 1.0 for a prismatic
    joint, 0.0 for a revolute one, and the link as the composite-rigid-body algorithm starts it:
    mass (1), first moment ``m c`` (3) and inertia about the frame origin
    ``I + m (|c|^2 E - c c')`` (9, row-major).  The kernels' gravity is in DH frame 0
    (``Packed.gravity0``: the model rotates the base-frame gravity once).
    """
    n = P.mass.shape[0]
    prm = np.ascontiguousarray(np.concatenate([
        P.R_pre.reshape(n, 9), P.p_pre, P.R_post.reshape(n, 9), P.p_post, P.axis, P.p_joint,
        P.mass.reshape(n, 1), P.com, P.inertia.reshape(n, 9), P.prismatic.reshape(n, 1),
        P.mass.reshape(n, 1), P.mass[:, None] * P.com, _inertia_about_origin(P).reshape(n, 9)], axis=1),
        dtype=np.float64)
    if prm.shape != (n, _NCOL):
        raise ValueError(f"packed robot arrays have inconsistent shapes: parameters {prm.shape}, expected {(n, _NCOL)}")
    prm.setflags(write=False)
    return prm


def _inertia_about_origin(P) -> np.ndarray:
    """Each link's rotational inertia about its frame origin, ``I + m (|c|^2 E - c c')`` (n, 3, 3) [kg m^2]."""
    return P.inertia + parallel_axis(P.mass, P.com)


def _c(a):
    """a as a C-contiguous, aligned, writable float64 array (numba compiles one specialisation
    per layout and read-only flag, so every call is normalised to the same one)."""
    if a.dtype is _F64 and a.flags.carray:
        return a
    return np.array(a, dtype=np.float64, order="C")  # a copy: contiguous and writable


# ----------------------------------------------------------------------------------------------
# 3-vector helpers on tuples (no allocation)
# ----------------------------------------------------------------------------------------------

@_jit
def _v(a, i, o):
    return (a[i, o], a[i, o + 1], a[i, o + 2])


@_jit
def _cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


@_jit
def _add(a, b):
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


@_jit
def _sub(a, b):
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


@_jit
def _scale(a, s):
    return (a[0] * s, a[1] * s, a[2] * s)


@_jit
def _dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


@_jit
def _pmv(prm, i, o, v):
    """(3x3 matrix stored row-major at prm[i, o:o+9]) @ v."""
    return (prm[i, o] * v[0] + prm[i, o + 1] * v[1] + prm[i, o + 2] * v[2],
            prm[i, o + 3] * v[0] + prm[i, o + 4] * v[1] + prm[i, o + 5] * v[2],
            prm[i, o + 6] * v[0] + prm[i, o + 7] * v[1] + prm[i, o + 8] * v[2])


# ----------------------------------------------------------------------------------------------
# Sines and cosines of the joint angles
# ----------------------------------------------------------------------------------------------
# fdlibm's argument reduction (medium case) and kernels, k_sin.c and k_cos.c (Sun Microsystems, 1993:
# "Permission to use, copy, modify, and distribute this software is freely granted, provided that
# this notice is preserved").  Written as straight-line arithmetic the loop over a block's samples
# is vectorised, which libm's sin and cos are not: 6 ns for both against 20 ns on this machine
# (``benchmarks/dynamics.py``).  Within 1 ulp of the C library for |x| <= SINCOS_LIMIT
# (``tests/test_model.py``); beyond it, and for NaN and infinities, libm's own sin and cos are used.

_S1, _S2, _S3 = -1.66666666666666324348e-01, 8.33333333332248946124e-03, -1.98412698298579493134e-04
_S4, _S5, _S6 = 2.75573137070700676789e-06, -2.50507602534068634195e-08, 1.58969099521155010221e-10
_C1, _C2, _C3 = 4.16666666666666019037e-02, -1.38888888888741095749e-03, 2.48015872894767294178e-05
_C4, _C5, _C6 = -2.75573143513906633035e-07, 2.08757232129817482790e-09, -1.13596475577881948265e-11
_INVPIO2 = 6.36619772367581382433e-01
_PIO2_1, _PIO2_1T = 1.57079632673412561417e+00, 6.07710050650619224932e-11   # pi/2: 33 bits, the rest
_PIO2_2, _PIO2_2T = 6.07710050630396597660e-11, 2.02226624879595063154e-21   # the next 33 bits, the rest
#: Largest |angle| [rad] the fast sine and cosine take (beyond it the C library's): n pi/2 exact to 2^20 n.
SINCOS_LIMIT = 1.0e5


@_step
def _sincos_fast(x):
    """(cos x, sin x) for |x| <= SINCOS_LIMIT: x = n pi/2 + (y0 + y1), then fdlibm's kernels on y0 + y1."""
    fn = np.floor(x * _INVPIO2 + 0.5)
    t = x - fn * _PIO2_1                     # exact: fn * _PIO2_1 has 33 + 20 bits
    w = fn * _PIO2_2
    r = t - w
    w = fn * _PIO2_2T - ((t - r) - w)
    y0 = r - w
    y1 = (r - y0) - w
    z = y0 * y0
    v = z * y0
    rs = _S2 + z * (_S3 + z * (_S4 + z * (_S5 + z * _S6)))
    s = y0 - ((z * (0.5 * y1 - v * rs) - y1) - v * _S1)
    rc = z * (_C1 + z * (_C2 + z * (_C3 + z * (_C4 + z * (_C5 + z * _C6)))))
    hz = 0.5 * z
    ww = 1.0 - hz
    c = ww + (((1.0 - ww) - hz) + (z * rc - y0 * y1))
    quadrant = fn - 4.0 * np.floor(fn * 0.25)
    odd = quadrant == 1.0 or quadrant == 3.0
    sv = c if odd else s
    cv = s if odd else c
    return (-cv if (quadrant == 1.0 or quadrant == 2.0) else cv), (-sv if quadrant >= 2.0 else sv)


@_jit
def _sincos(x):
    """(cos x, sin x) of one angle, the fast path where it holds (what :func:`_prepare` computes)."""
    if abs(x) <= SINCOS_LIMIT:
        return _sincos_fast(x)
    return np.cos(x), np.sin(x)


# ----------------------------------------------------------------------------------------------
# A block of samples: work arrays with the sample last (k), so each step is a unit-stride loop
# ----------------------------------------------------------------------------------------------
# T (n, 15, B): per link the rotation R (rows 0-8, row-major) and origin p (9-11) of frame i in frame
# i-1, the joint value q (12) and its cosine (13) and sine (14; 1 and 0 for a prismatic joint).
# comp (n, 13, B): composites; W (6, B): a carried wrench; Mb (n, n, B): mass matrices, lower triangle.

_TQ, _TC, _TS, _TROWS = 12, 13, 14, 15


@_jit
def _link_geometry(prm, i):
    """The numbers of joint i that :func:`_rel_k` needs: R_pre (9), R_post (9), p_post (3), p_pre (3) and
    1.0 for a prismatic joint (read once before a loop over samples)."""
    return ((prm[i, 0], prm[i, 1], prm[i, 2], prm[i, 3], prm[i, 4], prm[i, 5], prm[i, 6], prm[i, 7], prm[i, 8]),
            (prm[i, _RPOST], prm[i, _RPOST + 1], prm[i, _RPOST + 2], prm[i, _RPOST + 3], prm[i, _RPOST + 4],
             prm[i, _RPOST + 5], prm[i, _RPOST + 6], prm[i, _RPOST + 7], prm[i, _RPOST + 8]),
            (prm[i, _PPOST], prm[i, _PPOST + 1], prm[i, _PPOST + 2]),
            (prm[i, _PPRE], prm[i, _PPRE + 1], prm[i, _PPRE + 2]), prm[i, _PRISM])


@_step
def _rel_k(geo, i, k, T):
    """Rows 0-11 of T[i, :, k]: ``R_pre J(q_i) R_post`` and its origin (``J = Rot(z, q_i)``, or
    ``Trans(z, q_i)`` for a prismatic joint, whose cosine and sine are 1 and 0); geo from :func:`_link_geometry`."""
    r, b, t, u, slide = geo
    c = T[i, _TC, k]
    s = T[i, _TS, k]
    a00 = r[0] * c + r[1] * s                    # A = R_pre Rz(q): columns 0 and 1 rotate, column 2 stays
    a01 = r[1] * c - r[0] * s
    a10 = r[3] * c + r[4] * s
    a11 = r[4] * c - r[3] * s
    a20 = r[6] * c + r[7] * s
    a21 = r[7] * c - r[6] * s
    a02, a12, a22 = r[2], r[5], r[8]
    T[i, 0, k] = a00 * b[0] + a01 * b[3] + a02 * b[6]
    T[i, 1, k] = a00 * b[1] + a01 * b[4] + a02 * b[7]
    T[i, 2, k] = a00 * b[2] + a01 * b[5] + a02 * b[8]
    T[i, 3, k] = a10 * b[0] + a11 * b[3] + a12 * b[6]
    T[i, 4, k] = a10 * b[1] + a11 * b[4] + a12 * b[7]
    T[i, 5, k] = a10 * b[2] + a11 * b[5] + a12 * b[8]
    T[i, 6, k] = a20 * b[0] + a21 * b[3] + a22 * b[6]
    T[i, 7, k] = a20 * b[1] + a21 * b[4] + a22 * b[7]
    T[i, 8, k] = a20 * b[2] + a21 * b[5] + a22 * b[8]
    t2 = t[2] + slide * T[i, _TQ, k]
    T[i, 9, k] = u[0] + a00 * t[0] + a01 * t[1] + a02 * t2
    T[i, 10, k] = u[1] + a10 * t[0] + a11 * t[1] + a12 * t2
    T[i, 11, k] = u[2] + a20 * t[0] + a21 * t[1] + a22 * t2


@_jit
def _prepare(prm, q, s0, nb, T):
    """T for the samples s0 .. s0+nb-1 of q (N, n), sample s0 + k into column k."""
    n = prm.shape[0]
    for i in range(n):
        for k in range(nb):
            T[i, _TQ, k] = q[s0 + k, i]
        if prm[i, _PRISM] != 0.0:
            for k in range(nb):
                T[i, _TC, k] = 1.0
                T[i, _TS, k] = 0.0
        else:
            for k in range(nb):
                c, s = _sincos_fast(T[i, _TQ, k])
                T[i, _TC, k] = c
                T[i, _TS, k] = s
            for k in range(nb):                  # the rare angle beyond the fast path (or NaN)
                if not abs(T[i, _TQ, k]) <= SINCOS_LIMIT:
                    T[i, _TC, k] = np.cos(T[i, _TQ, k])
                    T[i, _TS, k] = np.sin(T[i, _TQ, k])
        geo = _link_geometry(prm, i)
        for k in range(nb):
            _rel_k(geo, i, k, T)


@_jit
def _prepare_one(prm, q, T):
    """T (n, 15, 1) of one state q (n,): what :func:`_prepare` computes for a sample."""
    n = prm.shape[0]
    for i in range(n):
        T[i, _TQ, 0] = q[i]
        if prm[i, _PRISM] != 0.0:
            T[i, _TC, 0] = 1.0
            T[i, _TS, 0] = 0.0
        else:
            c, s = _sincos(q[i])
            T[i, _TC, 0] = c
            T[i, _TS, 0] = s
        _rel_k(_link_geometry(prm, i), i, 0, T)


@_jit
def _mvk(T, i, k, v):
    """R @ v with R the rotation of link i, sample k, of T."""
    return (T[i, 0, k] * v[0] + T[i, 1, k] * v[1] + T[i, 2, k] * v[2],
            T[i, 3, k] * v[0] + T[i, 4, k] * v[1] + T[i, 5, k] * v[2],
            T[i, 6, k] * v[0] + T[i, 7, k] * v[1] + T[i, 8, k] * v[2])


@_jit
def _mtvk(T, i, k, v):
    """R.T @ v with R the rotation of link i, sample k, of T."""
    return (T[i, 0, k] * v[0] + T[i, 3, k] * v[1] + T[i, 6, k] * v[2],
            T[i, 1, k] * v[0] + T[i, 4, k] * v[1] + T[i, 7, k] * v[2],
            T[i, 2, k] * v[0] + T[i, 5, k] * v[1] + T[i, 8, k] * v[2])


# ----------------------------------------------------------------------------------------------
# Recursive Newton-Euler (link frames), one sample
# ----------------------------------------------------------------------------------------------

@_jit
def _rnea_one(prm, k, T, qd, qdd, g, F, Nm, tau):
    """Joint torques of sample k of T into tau (n,); F, Nm (n, 3) are work arrays."""
    n = prm.shape[0]
    w = (0.0, 0.0, 0.0)
    wd = (0.0, 0.0, 0.0)
    a = (-g[0], -g[1], -g[2])
    for i in range(n):
        z = _v(prm, i, _AXIS)
        ppre = _v(prm, i, _PPRE)
        r = _scale(_v(prm, i, _PJ), -1.0)          # joint origin -> frame-i origin, frame i
        zqd = _scale(z, qd[i])
        if prm[i, _PRISM] != 0.0:                  # slides: moved joint origin at p_pre + q z_{i-1}
            ppre = _add(ppre, _scale((prm[i, 2], prm[i, 5], prm[i, 8]), T[i, _TQ, k]))
            a_joint = _add(_add(a, _cross(wd, ppre)), _cross(w, _cross(w, ppre)))
            w = _mtvk(T, i, k, w)
            wd = _mtvk(T, i, k, wd)
            a_joint = _add(_add(_mtvk(T, i, k, a_joint), _scale(_cross(w, zqd), 2.0)), _scale(z, qdd[i]))
        else:
            a_joint = _add(_add(a, _cross(wd, ppre)), _cross(w, _cross(w, ppre)))
            w_in = _mtvk(T, i, k, w)
            w = _add(w_in, zqd)
            wd = _add(_add(_mtvk(T, i, k, wd), _scale(z, qdd[i])), _cross(w_in, zqd))
            a_joint = _mtvk(T, i, k, a_joint)
        a = _add(_add(a_joint, _cross(wd, r)), _cross(w, _cross(w, r)))
        c = _v(prm, i, _COM)
        ac = _add(_add(a, _cross(wd, c)), _cross(w, _cross(w, c)))
        m = prm[i, _MASS]
        F[i, 0] = m * ac[0]
        F[i, 1] = m * ac[1]
        F[i, 2] = m * ac[2]
        Iw = _pmv(prm, i, _INER, w)
        nm = _add(_pmv(prm, i, _INER, wd), _cross(w, Iw))
        Nm[i, 0] = nm[0]
        Nm[i, 1] = nm[1]
        Nm[i, 2] = nm[2]
    f = (0.0, 0.0, 0.0)
    mo = (0.0, 0.0, 0.0)
    for i in range(n - 1, -1, -1):
        if i + 1 < n:
            fc = _mvk(T, i + 1, k, f)
            mc = _add(_mvk(T, i + 1, k, mo), _cross((T[i + 1, 9, k], T[i + 1, 10, k], T[i + 1, 11, k]), fc))
        else:
            fc = (0.0, 0.0, 0.0)
            mc = (0.0, 0.0, 0.0)
        Fi = _v(F, i, 0)
        f = _add(fc, Fi)
        mo = _add(_add(mc, _cross(_v(prm, i, _COM), Fi)), _v(Nm, i, 0))
        if prm[i, _PRISM] != 0.0:
            tau[i] = _dot(f, _v(prm, i, _AXIS))
        else:
            tau[i] = _dot(_sub(mo, _cross(_v(prm, i, _PJ), f)), _v(prm, i, _AXIS))


@_jit
def _rnea_kernel(prm, q, qd, qdd, g):
    N, n = q.shape
    tau = np.empty((N, n))
    B = max(1, min(_BLOCK, N))
    T = np.empty((n, _TROWS, B))
    F = np.empty((n, 3))
    Nm = np.empty((n, 3))
    for s0 in range(0, N, _BLOCK):
        nb = min(_BLOCK, N - s0)
        _prepare(prm, q, s0, nb, T)
        for k in range(nb):
            _rnea_one(prm, k, T, qd[s0 + k], qdd[s0 + k], g, F, Nm, tau[s0 + k])
    return tau


# ----------------------------------------------------------------------------------------------
# Composite rigid bodies (link frames), a block of samples at once
# ----------------------------------------------------------------------------------------------

@_jit
def _own(prm, i):
    """Link i alone as the composite-rigid-body algorithm starts it: the table's 13 ``_OWN`` numbers."""
    o = _OWN
    return (prm[i, o], prm[i, o + 1], prm[i, o + 2], prm[i, o + 3], prm[i, o + 4], prm[i, o + 5], prm[i, o + 6],
            prm[i, o + 7], prm[i, o + 8], prm[i, o + 9], prm[i, o + 10], prm[i, o + 11], prm[i, o + 12])


@_step
def _own_k(own, i, k, comp):
    """comp[i, :, k] = own (the last link's composite is the link alone)."""
    comp[i, 0, k] = own[0]
    comp[i, 1, k] = own[1]
    comp[i, 2, k] = own[2]
    comp[i, 3, k] = own[3]
    comp[i, 4, k] = own[4]
    comp[i, 5, k] = own[5]
    comp[i, 6, k] = own[6]
    comp[i, 7, k] = own[7]
    comp[i, 8, k] = own[8]
    comp[i, 9, k] = own[9]
    comp[i, 10, k] = own[10]
    comp[i, 11, k] = own[11]
    comp[i, 12, k] = own[12]


@_step
def _composite_k(own, i, k, T, comp):
    """Composite i-1 (frame i-1) of sample k: link i-1 alone (``own``: its 13 numbers of the table's ``_OWN``
    columns) plus the composite i..n (complete, frame i) carried into frame i-1 by ``(R, p)_i``:
    ``h' = R h``, ``J' = R J R' + (m |p|^2 + 2 p.h') E - m p p' - p h'' - h' p'`` (symmetric: six entries)."""
    m = comp[i, 0, k]
    hx, hy, hz = comp[i, 1, k], comp[i, 2, k], comp[i, 3, k]
    R00, R01, R02 = T[i, 0, k], T[i, 1, k], T[i, 2, k]
    R10, R11, R12 = T[i, 3, k], T[i, 4, k], T[i, 5, k]
    R20, R21, R22 = T[i, 6, k], T[i, 7, k], T[i, 8, k]
    p0, p1, p2 = T[i, 9, k], T[i, 10, k], T[i, 11, k]
    h0 = R00 * hx + R01 * hy + R02 * hz
    h1 = R10 * hx + R11 * hy + R12 * hz
    h2 = R20 * hx + R21 * hy + R22 * hz
    J00, J01, J02 = comp[i, 4, k], comp[i, 5, k], comp[i, 6, k]
    J11, J12, J22 = comp[i, 8, k], comp[i, 9, k], comp[i, 12, k]
    T00 = R00 * J00 + R01 * J01 + R02 * J02          # R J (J symmetric)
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
    comp[i - 1, 0, k] = own[0] + m
    comp[i - 1, 1, k] = own[1] + m * p0 + h0
    comp[i - 1, 2, k] = own[2] + m * p1 + h1
    comp[i - 1, 3, k] = own[3] + m * p2 + h2
    comp[i - 1, 4, k] = own[4] + s00
    comp[i - 1, 5, k] = own[5] + s01
    comp[i - 1, 6, k] = own[6] + s02
    comp[i - 1, 7, k] = own[7] + s01
    comp[i - 1, 8, k] = own[8] + s11
    comp[i - 1, 9, k] = own[9] + s12
    comp[i - 1, 10, k] = own[10] + s02
    comp[i - 1, 11, k] = own[11] + s12
    comp[i - 1, 12, k] = own[12] + s22


@_step
def _unit_k(z, o, slide, i, k, comp, W, Mb):
    """The wrench (W[:, k]: force, moment about the frame origin) a unit acceleration of joint i (axis
    z through o, frame i; sliding if ``slide``) needs at rest, from composite i, and ``M[i, i]``."""
    z0, z1, z2 = z
    o0, o1, o2 = o
    mc = comp[i, 0, k]
    hx, hy, hz = comp[i, 1, k], comp[i, 2, k], comp[i, 3, k]
    if slide:                                    # F = m z, N0 = h x z, M = z . F
        f0, f1, f2 = z0 * mc, z1 * mc, z2 * mc
        W[0, k], W[1, k], W[2, k] = f0, f1, f2
        W[3, k] = hy * z2 - hz * z1
        W[4, k] = hz * z0 - hx * z2
        W[5, k] = hx * z1 - hy * z0
        Mb[i, i, k] = z0 * f0 + z1 * f1 + z2 * f2
    else:
        zo0, zo1, zo2 = z1 * o2 - z2 * o1, z2 * o0 - z0 * o2, z0 * o1 - z1 * o0
        u0, u1, u2 = hx - o0 * mc, hy - o1 * mc, hz - o2 * mc
        f0 = z1 * u2 - z2 * u1                   # F = z x (h - m o)
        f1 = z2 * u0 - z0 * u2
        f2 = z0 * u1 - z1 * u0
        n0 = comp[i, 4, k] * z0 + comp[i, 5, k] * z1 + comp[i, 6, k] * z2 - (hy * zo2 - hz * zo1)   # J z - h x (z x o)
        n1 = comp[i, 7, k] * z0 + comp[i, 8, k] * z1 + comp[i, 9, k] * z2 - (hz * zo0 - hx * zo2)
        n2 = comp[i, 10, k] * z0 + comp[i, 11, k] * z1 + comp[i, 12, k] * z2 - (hx * zo1 - hy * zo0)
        W[0, k], W[1, k], W[2, k] = f0, f1, f2
        W[3, k], W[4, k], W[5, k] = n0, n1, n2
        Mb[i, i, k] = (z0 * (n0 - (o1 * f2 - o2 * f1)) + z1 * (n1 - (o2 * f0 - o0 * f2))
                       + z2 * (n2 - (o0 * f1 - o1 * f0)))


@_step
def _carry_k(y, e, slide, i, j, k, T, W, Mb):
    """Carry the wrench W[:, k] from frame j+1 into frame j and set ``M[i, j]``: joint j (axis y through
    e, frame j) turning, the moment about its axis; sliding (``slide``), the force along it."""
    R00, R01, R02 = T[j + 1, 0, k], T[j + 1, 1, k], T[j + 1, 2, k]
    R10, R11, R12 = T[j + 1, 3, k], T[j + 1, 4, k], T[j + 1, 5, k]
    R20, R21, R22 = T[j + 1, 6, k], T[j + 1, 7, k], T[j + 1, 8, k]
    p0, p1, p2 = T[j + 1, 9, k], T[j + 1, 10, k], T[j + 1, 11, k]
    a0, a1, a2 = W[0, k], W[1, k], W[2, k]
    b0, b1, b2 = W[3, k], W[4, k], W[5, k]
    f0 = R00 * a0 + R01 * a1 + R02 * a2
    f1 = R10 * a0 + R11 * a1 + R12 * a2
    f2 = R20 * a0 + R21 * a1 + R22 * a2
    n0 = R00 * b0 + R01 * b1 + R02 * b2 + (p1 * f2 - p2 * f1)
    n1 = R10 * b0 + R11 * b1 + R12 * b2 + (p2 * f0 - p0 * f2)
    n2 = R20 * b0 + R21 * b1 + R22 * b2 + (p0 * f1 - p1 * f0)
    W[0, k], W[1, k], W[2, k] = f0, f1, f2
    W[3, k], W[4, k], W[5, k] = n0, n1, n2
    y0, y1, y2 = y
    e0, e1, e2 = e
    if slide:
        Mb[i, j, k] = y0 * f0 + y1 * f1 + y2 * f2
    else:
        Mb[i, j, k] = y0 * (n0 - (e1 * f2 - e2 * f1)) + y1 * (n1 - (e2 * f0 - e0 * f2)) + y2 * (n2 - (e0 * f1 - e1 * f0))


@_jit
def _crba_block(prm, nb, T, comp, W, Mb):
    """Mass matrices of the first nb samples of T into the lower triangle of Mb.

    comp starts as each link alone (the table's ``_OWN`` columns: mass, first moment ``h = m c`` and
    inertia about the frame origin, frame i) and is summed outwards-in into the composites i..n
    (:func:`_composite_k`).  A unit acceleration of joint i at rest needs the wrench of
    :func:`_unit_k`; carried inwards frame by frame as in the RNEA's backward recursion
    (:func:`_carry_k`) it gives ``M[i, j]`` for ``j < i``.  Each step is one loop over the samples,
    the link's numbers read before it (so the compiler need not check them against the stores).
    """
    n = prm.shape[0]
    last = _own(prm, n - 1)
    for k in range(nb):
        _own_k(last, n - 1, k, comp)
    for i in range(n - 1, 0, -1):
        own = _own(prm, i - 1)
        for k in range(nb):
            _composite_k(own, i, k, T, comp)
    for i in range(n):
        z = _v(prm, i, _AXIS)
        o = _v(prm, i, _PJ)
        slide = prm[i, _PRISM] != 0.0
        for k in range(nb):
            _unit_k(z, o, slide, i, k, comp, W, Mb)
        for j in range(i - 1, -1, -1):
            y = _v(prm, j, _AXIS)
            e = _v(prm, j, _PJ)
            slide = prm[j, _PRISM] != 0.0
            for k in range(nb):
                _carry_k(y, e, slide, i, j, k, T, W, Mb)


@_jit
def _copy_mass_matrix(Mb, k, out):
    """The symmetric (n, n) matrix of sample k from the lower triangle of Mb into out."""
    n = out.shape[0]
    for a in range(n):
        out[a, a] = Mb[a, a, k]
        for b in range(a):
            v = Mb[a, b, k]
            out[a, b] = v
            out[b, a] = v


@_jit
def _crba_kernel(prm, q):
    N, n = q.shape
    M = np.empty((N, n, n))
    B = max(1, min(_BLOCK, N))
    T = np.empty((n, _TROWS, B))
    comp = np.empty((n, 13, B))
    W = np.empty((6, B))
    Mb = np.empty((n, n, B))
    for s0 in range(0, N, _BLOCK):
        nb = min(_BLOCK, N - s0)
        _prepare(prm, q, s0, nb, T)
        _crba_block(prm, nb, T, comp, W, Mb)
        for a in range(n):
            for b in range(a + 1):
                for k in range(nb):
                    v = Mb[a, b, k]
                    M[s0 + k, a, b] = v
                    M[s0 + k, b, a] = v
    return M


# ----------------------------------------------------------------------------------------------
# Forward dynamics
# ----------------------------------------------------------------------------------------------

@_jit
def _cholesky_block(nb, Mb, X, rtol, ok, D):
    """Solve ``M x = X[:, k]`` in place for the first nb samples of a block by Cholesky ``M = L L'``
    (L into the lower triangle of Mb; reads only that triangle), each step one loop over the samples.

    ``ok[k]`` is False where M is not positive definite to the relative tolerance ``rtol``: a pivot
    ``d_j <= rtol max_i M_ii`` (or NaN) means M is singular up to round-off; that sample's X is then NaN.
    D (B,) is a work array.
    """
    n = Mb.shape[0]
    for k in range(nb):                     # the tolerance: rtol times the largest diagonal entry
        D[k] = 0.0
        ok[k] = True
    for j in range(n):
        for k in range(nb):
            D[k] = Mb[j, j, k] if Mb[j, j, k] > D[k] else D[k]
    for k in range(nb):
        D[k] = rtol * D[k]
    for j in range(n):
        for m in range(j):
            for k in range(nb):
                Mb[j, j, k] -= Mb[j, m, k] * Mb[j, m, k]
        for k in range(nb):
            d = Mb[j, j, k]
            ok[k] = ok[k] and d > D[k]       # also catches NaN
            Mb[j, j, k] = np.sqrt(d) if d > 0.0 else np.nan
        for i in range(j + 1, n):
            for m in range(j):
                for k in range(nb):
                    Mb[i, j, k] -= Mb[i, m, k] * Mb[j, m, k]
            for k in range(nb):
                Mb[i, j, k] = Mb[i, j, k] / Mb[j, j, k]
    for i in range(n):                      # L y = x
        for m in range(i):
            for k in range(nb):
                X[i, k] -= Mb[i, m, k] * X[m, k]
        for k in range(nb):
            X[i, k] = X[i, k] / Mb[i, i, k]
    for i in range(n - 1, -1, -1):          # L' x = y
        for m in range(i + 1, n):
            for k in range(nb):
                X[i, k] -= Mb[m, i, k] * X[m, k]
        for k in range(nb):
            X[i, k] = X[i, k] / Mb[i, i, k]
    for k in range(nb):
        if not ok[k]:
            for i in range(n):
                X[i, k] = np.nan


@_jit
def _fd_block(prm, nb, T, Mb, qd, tau, g, rtol, zero, F, Nm, h, X, ok, D):
    """Accelerations ``M^-1 (tau - h)`` of the first nb samples of T (their mass matrices in Mb) into
    X (n, B), ``h`` by the RNEA at qdd = 0; qd and tau (nb, n).  ``ok[k]`` False: M singular."""
    n = prm.shape[0]
    for k in range(nb):
        _rnea_one(prm, k, T, qd[k], zero, g, F, Nm, h)
        for i in range(n):
            X[i, k] = tau[k, i] - h[i]
    _cholesky_block(nb, Mb, X, rtol, ok, D)


@_jit
def _fd_kernel(prm, q, qd, tau, g, rtol):
    """qdd (N, n) and the index of the first sample whose M is not positive definite (-1: none)."""
    N, n = q.shape
    qdd = np.empty((N, n))
    zero = np.zeros(n)
    B = max(1, min(_BLOCK, N))
    T = np.empty((n, _TROWS, B))
    comp = np.empty((n, 13, B))
    W = np.empty((6, B))
    Mb = np.empty((n, n, B))
    X = np.empty((n, B))
    D = np.empty(B)
    ok = np.empty(B, dtype=np.bool_)
    F = np.empty((n, 3))
    Nm = np.empty((n, 3))
    h = np.empty(n)
    bad = -1
    for s0 in range(0, N, _BLOCK):
        nb = min(_BLOCK, N - s0)
        _prepare(prm, q, s0, nb, T)
        _crba_block(prm, nb, T, comp, W, Mb)
        _fd_block(prm, nb, T, Mb, qd[s0:s0 + nb], tau[s0:s0 + nb], g, rtol, zero, F, Nm, h, X, ok, D)
        for k in range(nb):
            for i in range(n):
                qdd[s0 + k, i] = X[i, k]
            if bad < 0 and not ok[k]:
                bad = s0 + k
    return qdd, bad


def prewarm() -> None:
    """Set up numba's code generator by one call of a tiny cached function (no kernel is compiled)."""
    _dot((0.0, 0.0, 0.0), (0.0, 0.0, 0.0))


# ----------------------------------------------------------------------------------------------
# One state: no batch axis, the result written into ``out``; the batch kernels' code on a block of
# one sample, so a row of a batch and the same state alone give the same bits
# ----------------------------------------------------------------------------------------------

@_jit
def rnea_single(prm, q, qd, qdd, g, out):
    """Joint torques of one state (n,) into ``out`` (n,); vectors float64 of n entries (the model checks the
    lengths; :func:`seal_single_kernels` the types)."""
    n = prm.shape[0]
    T = np.empty((n, _TROWS, 1))
    _prepare_one(prm, q, T)
    _rnea_one(prm, 0, T, qd, qdd, g, np.empty((n, 3)), np.empty((n, 3)), out)


@_jit
def _crba_one(prm, T, comp, W, Mb):
    """:func:`_crba_block` for a block of one sample, without the loops over the samples (the same steps,
    so the same bits; 0.04-0.08 us of a single call's 0.7 us kernel time faster than ``_crba_block`` with nb = 1)."""
    n = prm.shape[0]
    _own_k(_own(prm, n - 1), n - 1, 0, comp)
    for i in range(n - 1, 0, -1):
        _composite_k(_own(prm, i - 1), i, 0, T, comp)
    for i in range(n):
        _unit_k(_v(prm, i, _AXIS), _v(prm, i, _PJ), prm[i, _PRISM] != 0.0, i, 0, comp, W, Mb)
        for j in range(i - 1, -1, -1):
            _carry_k(_v(prm, j, _AXIS), _v(prm, j, _PJ), prm[j, _PRISM] != 0.0, i, j, 0, T, W, Mb)


@_jit
def crba_single(prm, q, out):
    """Mass matrix of one state (n,) into ``out`` (n, n)."""
    n = prm.shape[0]
    T = np.empty((n, _TROWS, 1))
    Mb = np.empty((n, n, 1))
    _prepare_one(prm, q, T)
    _crba_one(prm, T, np.empty((n, 13, 1)), np.empty((6, 1)), Mb)
    _copy_mass_matrix(Mb, 0, out)


@_jit
def forward_dynamics_single(prm, q, qd, tau, g, rtol, out):
    """Accelerations of one state into ``out`` (n,); False (out NaN) when M is singular to ``rtol``."""
    n = prm.shape[0]
    T = np.empty((n, _TROWS, 1))
    Mb = np.empty((n, n, 1))
    X = out.reshape((n, 1))
    ok = np.empty(1, dtype=np.bool_)
    _prepare_one(prm, q, T)
    _crba_one(prm, T, np.empty((n, 13, 1)), np.empty((6, 1)), Mb)
    qd_row = np.ascontiguousarray(qd).reshape((1, n))          # a view of C-contiguous vectors; any others copied
    tau_row = np.ascontiguousarray(tau).reshape((1, n))
    _fd_block(prm, 1, T, Mb, qd_row, tau_row, g, rtol, np.zeros(n), np.empty((n, 3)), np.empty((n, 3)), np.empty(n),
              X, ok, np.empty(1))
    return ok[0]


_SEALED = []


def seal_single_kernels(prm, g) -> None:
    """Make the one-state kernels ready for any float64 vectors, then let them compile nothing more.

    Each kernel is loaded (from the on-disk cache, or compiled) for two signatures: writable C-contiguous
    vectors (what a simulation passes, matched exactly) and read-only vectors of any layout, which every
    other float64 vector converts to (a strided view, a read-only array).  Then compiling is switched off,
    so that a call never compiles in the middle of a run (seconds, into a cache that may be read-only);
    an argument of any other type raises TypeError, which the model takes as "not one state" and goes the
    general way.  The model's fast path then needs no per-call test of layout or writability (the
    numba dispatcher's own type match is that test).  Once per process; ``prm``, ``g``: a model's.
    """
    if _SEALED:
        return
    from numba import typeof, types

    n = prm.shape[0]
    v, m = np.zeros(n), np.empty((n, n))
    rnea_single(prm, v, v, v, g, v.copy())                   # writable C-contiguous: what the calls pass
    crba_single(prm, v, m)
    forward_dynamics_single(prm, v, v, v, g, 1e-12, v.copy())
    # read-only, any layout, named as a type: an array of one entry would count as C-contiguous
    a = types.Array(types.float64, 1, "A", readonly=True)
    P, G, V, M = typeof(prm), typeof(g), typeof(v), typeof(m)
    rnea_single.compile((P, a, a, a, G, V))
    crba_single.compile((P, a, M))
    forward_dynamics_single.compile((P, a, a, a, G, types.float64, V))
    for kernel in (rnea_single, crba_single, forward_dynamics_single):
        kernel.disable_compile()
    _SEALED.append(True)


# ----------------------------------------------------------------------------------------------
# Python entry points (called by the model of course_lib.model)
# ----------------------------------------------------------------------------------------------

def rnea(prm, q, qd, qdd, g):
    """Joint torques (N, n) [N m] by the compiled RNEA; prm from :func:`kernel_params`, q, qd, qdd (N, n),
    g (3,) base frame [m/s^2]."""
    return _rnea_kernel(prm, _c(q), _c(qd), _c(qdd), _c(g))


def crba(prm, q):
    """Mass matrices (N, n, n) [kg m^2] by the compiled composite-rigid-body algorithm; q (N, n) [rad]."""
    return _crba_kernel(prm, _c(q))


def forward_dynamics(prm, q, qd, tau, g, rtol):
    """Joint accelerations (N, n) [rad/s^2] solving ``M qdd = tau - h`` by Cholesky, and the index of the
    first sample whose ``M`` is singular to the relative pivot tolerance ``rtol`` (-1: none; that
    sample's row and every later singular one are NaN)."""
    return _fd_kernel(prm, _c(q), _c(qd), _c(tau), _c(g), float(rtol))


# ----------------------------------------------------------------------------------------------
# The on-disk cache of the machine code (python -m course_lib warm)
# ----------------------------------------------------------------------------------------------

def _dispatchers():
    return [obj for obj in globals().values() if hasattr(obj, "stats") and hasattr(obj, "py_func")]


def cache_folder():
    """The folder numba keeps these kernels' machine code in: ``__pycache__`` beside this file when it is
    writable, else the user's cache (or ``$NUMBA_CACHE_DIR``); a :class:`pathlib.Path`."""
    from pathlib import Path

    return Path(rnea_single.stats.cache_path)


def cache_counts() -> tuple[int, int]:
    """(kernels loaded from the on-disk cache, kernels compiled) in this process so far."""
    hits = sum(sum(d.stats.cache_hits.values()) for d in _dispatchers())
    misses = sum(sum(d.stats.cache_misses.values()) for d in _dispatchers())
    return hits, misses


def _cache_files(folder):
    return sorted(folder.glob(f"{__name__.rsplit('.', 1)[-1]}.*.nb[ic]"))


def _check_trusted(path) -> None:
    """A cache holds machine code and pickles that numba loads: only from a folder that no one but its owner
    (the user or root) can write."""
    import os

    st = path.stat()
    if st.st_uid not in (0, os.getuid()) or st.st_mode & 0o022:
        raise PermissionError(f"{path}: a numba cache must belong to you or root and be writable by its owner "
                              f"only (owner uid {st.st_uid}, mode {st.st_mode & 0o777:o}); not used")


def seed_cache(source) -> int:
    """Copy a warmed cache of these kernels (:func:`export_cache` of the same source on the same kind of
    machine) into :func:`cache_folder`; returns the number of files copied.

    numba stamps each entry with the hash of the source file's contents and the machine's CPU, so an entry
    of another copy of the same course (another clone, another user's) loads, and one that does not match
    is compiled again as without it.  ``source`` and its files must be writable by their owner only
    (PermissionError otherwise)."""
    import shutil
    from pathlib import Path

    source = Path(source)
    if not source.is_dir():
        raise FileNotFoundError(f"numba cache {source}: no such folder")
    _check_trusted(source)
    files = _cache_files(source)
    for f in files:
        _check_trusted(f)
    dest = cache_folder()
    dest.mkdir(parents=True, exist_ok=True)
    for f in files:
        shutil.copyfile(f, dest / f.name)
    return len(files)


def export_cache(dest) -> int:
    """Copy the cache of these kernels (after ``python -m course_lib warm``) into ``dest``; the number of files."""
    import shutil
    from pathlib import Path

    dest = Path(dest)
    dest.mkdir(parents=True, exist_ok=True)
    files = _cache_files(cache_folder())
    for f in files:
        shutil.copyfile(f, dest / f.name)
    return len(files)
