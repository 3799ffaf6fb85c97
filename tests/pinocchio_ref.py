"""Test helpers: a Pinocchio model of a course_lib robot, and seeded random robots.

Imported by the tests (``import pinocchio_ref``: pytest puts ``tests/`` on the
path) and by ``benchmarks/dynamics.py``.  Pinocchio itself is imported only
by :func:`to_pinocchio`, so the random robots work without it.

Frames: every course_lib joint moves frame i-1 to frame i by
``(R_pre, p_pre) Rot(z, q_i) (R_post, p_post)`` (``course_lib.kinematics.Packed``).
A Pinocchio revolute-z joint i therefore sits at the placement (in the parent
joint's frame) ``X_post(i-1) X_pre(i)``: the previous link's post-rotation part
composed with this link's pre-rotation part; link i's body, given in frame i,
is expressed in the joint frame through ``X_post(i)``.
"""
from __future__ import annotations

import numpy as np

from course_lib.robot import Link, Robot

__all__ = ["pinocchio_model", "to_pinocchio", "random_rotation", "random_inertia", "random_robot", "pin_mass_matrix"]


def to_pinocchio(robot):
    """A ``pinocchio.Model`` with the same kinematics, inertias and gravity as ``robot``.

    Returns
    -------
    pinocchio.Model
        One ``JointModelRZ`` per link, joint i named ``"j<i>"`` (1-based), gravity
        ``robot.gravity`` [m/s^2]; ``q``, ``v``, ``a``, ``tau`` vectors are in the
        course_lib joint order.
    """
    import pinocchio as pin

    from course_lib.kinematics import pack_robot

    model = pin.Model()
    P = pack_robot(robot)
    parent = 0
    prev_post = pin.SE3.Identity()
    for i in range(robot.n):
        placement = prev_post * pin.SE3(P.R_pre[i], P.p_pre[i])
        jid = model.addJoint(parent, pin.JointModelRZ(), placement, f"j{i + 1}")
        X_post = pin.SE3(P.R_post[i], P.p_post[i])   # frame i in the rotated joint frame
        com_joint = X_post.act(P.com[i])
        inertia_joint = P.R_post[i] @ P.inertia[i] @ P.R_post[i].T
        model.appendBodyToJoint(jid, pin.Inertia(float(P.mass[i]), com_joint, inertia_joint), pin.SE3.Identity())
        parent = jid
        prev_post = X_post
    model.gravity.linear = np.array(robot.gravity, dtype=float)
    return model


#: The name the other tests use.
pinocchio_model = to_pinocchio


def pin_mass_matrix(model, data, q):
    """Full symmetric ``M(q)`` from ``pinocchio.crba`` (which fills only the upper triangle)."""
    import pinocchio as pin

    M = np.array(pin.crba(model, data, np.asarray(q, dtype=float)))
    return np.triu(M) + np.triu(M, 1).T


def random_rotation(rng) -> np.ndarray:
    """A random proper rotation matrix (3x3, det +1) from the QR factorisation of a Gaussian matrix."""
    Q, R = np.linalg.qr(rng.normal(size=(3, 3)))
    Q = Q * np.sign(np.diag(R))
    if np.linalg.det(Q) < 0:
        Q[:, 0] = -Q[:, 0]
    return Q


def random_inertia(rng, mass: float) -> np.ndarray:
    """A physical, full (non-diagonal) inertia about the centre of mass [kg m^2].

    ``R diag(I1, I2, I3) R'`` with ``I1 = s_y + s_z``, ``I2 = s_x + s_z``,
    ``I3 = s_x + s_y`` from positive second moments ``s = m * U(0.002, 0.05) m^2``,
    so the triangle inequality ``I_a + I_b >= I_c`` holds strictly.
    """
    s = mass * rng.uniform(0.002, 0.05, size=3)
    principal = np.array([s[1] + s[2], s[0] + s[2], s[0] + s[1]])
    R = random_rotation(rng)
    J = R @ np.diag(principal) @ R.T
    return 0.5 * (J + J.T)


def random_robot(seed: int, n: int = 6, convention: str = "standard", gravity=None) -> Robot:
    """A random serial revolute arm with full inertias, seeded.

    DH parameters ``a, d ~ U(-0.5, 0.5)`` m, ``alpha, theta ~ U(-pi, pi)`` rad
    (nonzero offsets), masses ``U(0.5, 8)`` kg, centres of mass ``U(-0.2, 0.2)`` m
    per axis, inertias from :func:`random_inertia`; gravity a random direction
    of magnitude 9.81 m/s^2 unless given.
    """
    rng = np.random.default_rng(seed)
    links = []
    for _ in range(n):
        m = float(rng.uniform(0.5, 8.0))
        links.append(Link(a=float(rng.uniform(-0.5, 0.5)), alpha=float(rng.uniform(-np.pi, np.pi)),
                          d=float(rng.uniform(-0.5, 0.5)), theta=float(rng.uniform(-np.pi, np.pi)),
                          mass=m, com=tuple(rng.uniform(-0.2, 0.2, size=3)),
                          inertia=random_inertia(rng, m)))
    if gravity is None:
        v = rng.normal(size=3)
        gravity = 9.81 * v / np.linalg.norm(v)
    return Robot(name=f"random {convention} {n}R (seed {seed})", source="random test robot",
                 convention=convention, gravity=tuple(float(x) for x in gravity), links=tuple(links))
