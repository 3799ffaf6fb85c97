"""DH kinematics: closed forms, finite differences, Son's eq 2.7 and Euler angles (section 2.3)."""
import numpy as np
import pytest

from course_lib import Link, Robot, load_robot
from course_lib.kinematics import (dh_matrix, forward_kinematics, geometric_jacobian, joint_axes,
                                   link_frames, link_transforms, rpy_angles, rpy_matrix)

from conftest import H_FD
from pinocchio_ref import random_robot


def test_planar_2r_closed_form(rng):
    r = load_robot("planar_2r")
    for q in rng.uniform(-np.pi, np.pi, (20, 2)):
        T = forward_kinematics(r, q)
        c1, s1, c12, s12 = np.cos(q[0]), np.sin(q[0]), np.cos(q.sum()), np.sin(q.sum())
        np.testing.assert_allclose(T[:3, 3], [c1 + c12, s1 + s12, 0.0], atol=1e-14)
        J = geometric_jacobian(r, q)
        np.testing.assert_allclose(J[:2], [[-s1 - s12, -s12], [c1 + c12, c12]], atol=1e-14)
        np.testing.assert_allclose(J[5], [1.0, 1.0], atol=1e-15)


def test_transforms_are_rigid_and_batched(rng):
    r = random_robot(int(rng.integers(1 << 30)))
    Q = rng.uniform(-3, 3, (7, 6))
    A = link_transforms(r, Q)
    R = A[..., :3, :3]
    np.testing.assert_allclose(R @ np.swapaxes(R, -1, -2), np.broadcast_to(np.eye(3), R.shape), atol=1e-14)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-14)
    T = link_frames(r, Q)
    for k in range(7):
        np.testing.assert_allclose(link_frames(r, Q[k]), T[k], atol=1e-15)


@pytest.mark.parametrize("convention", ["standard", "modified"])
def test_link_transform_matches_dh_definition(rng, convention):
    r = random_robot(int(rng.integers(1 << 30)), convention=convention)
    q = rng.uniform(-3, 3, 6)
    A = link_transforms(r, q)
    for i, ln in enumerate(r.links):
        T = np.eye(4)
        def tz(d): M = np.eye(4); M[2, 3] = d; return M
        def tx(a): M = np.eye(4); M[0, 3] = a; return M
        def Rz(t): M = np.eye(4); M[:2, :2] = [[np.cos(t), -np.sin(t)], [np.sin(t), np.cos(t)]]; return M
        def Rx(t): M = np.eye(4); M[1:3, 1:3] = [[np.cos(t), -np.sin(t)], [np.sin(t), np.cos(t)]]; return M
        th = ln.theta + q[i]
        if convention == "standard":
            T = Rz(th) @ tz(ln.d) @ tx(ln.a) @ Rx(ln.alpha)
        else:
            T = Rx(ln.alpha) @ tx(ln.a) @ Rz(th) @ tz(ln.d)
        np.testing.assert_allclose(A[i], T, atol=1e-14)
        np.testing.assert_allclose(dh_matrix(ln.a, ln.alpha, ln.d, th, convention), T, atol=1e-14)


def test_standard_and_modified_describe_the_same_arm():
    """The planar 2R arm written in modified DH: same end-effector positions (frames differ by one link)."""
    std = load_robot("planar_2r")
    links = [Link(a=0.0, alpha=0.0, d=0.0, theta=0.0, mass=1.0, com=(0.5, 0, 0), inertia=std.links[0].inertia),
             Link(a=1.0, alpha=0.0, d=0.0, theta=0.0, mass=1.0, com=(0.5, 0, 0), inertia=std.links[1].inertia)]
    mod = Robot(name="2r modified", source="test", convention="modified", gravity=std.gravity, links=tuple(links))
    q = np.array([0.3, -1.1])
    # modified frame 2 sits at joint 2, standard frame 1 at the end of link 1: the same point
    np.testing.assert_allclose(link_frames(mod, q)[2, :3, 3], link_frames(std, q)[1, :3, 3], atol=1e-15)
    from course_lib.dynamics import inverse_dynamics
    qd, qdd = np.array([0.7, 0.2]), np.array([-0.4, 1.3])
    np.testing.assert_allclose(inverse_dynamics(mod, q, qd, qdd), inverse_dynamics(std, q, qd, qdd), atol=1e-12)


@pytest.mark.parametrize("convention", ["standard", "modified"])
def test_jacobian_against_finite_differences(rng, convention):
    r = random_robot(int(rng.integers(1 << 30)), convention=convention)
    point = np.array([0.05, -0.02, 0.1])
    for q in rng.uniform(-3, 3, (5, 6)):
        J = geometric_jacobian(r, q, point=point)
        Jfd = np.empty((6, 6))
        for k in range(6):
            dq = np.zeros(6)
            dq[k] = H_FD
            Tp, Tm = forward_kinematics(r, q + dq), forward_kinematics(r, q - dq)
            Jfd[:3, k] = ((Tp[:3, :3] @ point + Tp[:3, 3]) - (Tm[:3, :3] @ point + Tm[:3, 3])) / (2 * H_FD)
            W = (Tp[:3, :3] - Tm[:3, :3]) / (2 * H_FD) @ forward_kinematics(r, q)[:3, :3].T   # skew(omega)
            Jfd[3:, k] = [W[2, 1], W[0, 2], W[1, 0]]
        np.testing.assert_allclose(J, Jfd, atol=1e-8)


def test_joint_axes_conventions(rng):
    """Standard DH turns joint i about z_{i-1}; modified about z_i."""
    for convention, k in (("standard", 0), ("modified", 1)):
        r = random_robot(int(rng.integers(1 << 30)), convention=convention)
        q = rng.uniform(-3, 3, 6)
        z, o = joint_axes(r, q)
        T = link_frames(r, q)
        np.testing.assert_allclose(z, T[k:6 + k, :3, 2], atol=1e-14)
        # the point lies on the axis through the frame origin
        np.testing.assert_allclose(np.cross(o - T[k:6 + k, :3, 3], z), 0.0, atol=1e-14)


# ---- Son 1993 section 2.3 ----
def son_eq_2_7(q, a2, a3, d3, d4, corrected=True):
    """Son's closed-form A_0^6 (eq 2.7), transcribed; ``corrected`` applies the three OCR fixes."""
    c1, c2, c3, c4, c5, c6 = np.cos(q)
    s1, s2, s3, s4, s5, s6 = np.sin(q)
    Xx = (c6*c5*c4*c1*c2*c3 - c6*c5*c4*c1*s2*s3 - c6*c5*s1*s4 - c6*s5*c1*c2*s3 - c6*s5*c1*s2*c3
          - s6*s4*c1*c2*c3 + s6*s4*c1*s2*s3 - s6*s1*c4)
    yx_head = -s6*c5*c4*c1*c2*c3 if corrected else -s6*c5 - c4*c1*c2*c3          # printed "-s6c5 - c4c1c2c3"
    Yx = (yx_head + s6*c5*c4*c1*s2*s3 + s6*c5*s1*s4 + s6*s5*c1*c2*s3
          + s6*s5*c1*s2*c3 - c6*s4*c1*c2*c3 + c6*s4*c1*s2*s3 - c6*s1*c4)
    Zx = s5*c4*c1*c2*c3 - s5*c4*c1*s2*s3 - s5*s1*s4 + c5*c1*c2*s3 + c5*c1*s2*c3
    Px = d4*c1*c2*s3 + d4*c1*s2*c3 + c1*c2*a3*c3 - c1*s2*a3*s3 - s1*d3 + c1*a2*c2
    xy_sign = -1.0 if corrected else 1.0                                           # printed without its sign
    Xy = (c6*c5*c4*s1*c2*c3 - c6*c5*c4*s1*s2*s3 + c6*c5*c1*s4 - c6*s5*s1*c2*s3 - c6*s5*s1*s2*c3
          + xy_sign*s6*s4*s1*c2*c3 + s6*s4*s1*s2*s3 + s6*c1*c4)
    Yy = (-s6*c5*c4*s1*c2*c3 + s6*c5*c4*s1*s2*s3 - s6*c5*c1*s4 + s6*s5*s1*c2*s3
          - c6*s4*s1*c2*c3 + c6*s4*s1*s2*s3 + c6*c1*c4 + s6*s5*s1*s2*c3)
    Zy = s5*c4*s1*c2*c3 - s5*c4*s1*s2*s3 + s5*c1*s4 + c5*s1*c2*s3 + c5*s1*s2*c3
    Py = d4*s1*c2*s3 + d4*s1*s2*c3 + s1*c2*a3*c3 - s1*s2*a3*s3 + c1*d3 + s1*a2*c2
    xz_last = s4*s6*c2*s3 if corrected else s4*s6*c2*c3                            # printed "+s4s6c2c3"
    Xz = -c6*c4*c5*s2*c3 - c6*c4*c5*c2*s3 + c6*s5*s2*s3 - c6*s5*c2*c3 + s4*s6*s2*c3 + xz_last
    Yz = s6*c4*c5*s2*c3 + s6*c4*c5*c2*s3 - s6*s5*s2*s3 + s6*s5*c2*c3 + s4*c6*s2*c3 + s4*c6*c2*s3
    Zz = -c4*s5*s2*c3 - c4*s5*c2*s3 - c5*s2*s3 + c5*c2*c3
    Pz = -d4*s2*s3 + d4*c2*c3 - s2*a3*c3 - c2*a3*s3 - a2*s2
    return np.array([[Xx, Yx, Zx, Px], [Xy, Yy, Zy, Py], [Xz, Yz, Zz, Pz], [0, 0, 0, 1.0]])


def test_son_eq_2_7_with_corrections_equals_the_matrix_product(rng):
    r = load_robot("puma600")
    geo = dict(a2=0.432, a3=0.019, d3=0.125, d4=0.432)
    for q in rng.uniform(-np.pi, np.pi, (50, 6)):
        np.testing.assert_allclose(son_eq_2_7(q, **geo), forward_kinematics(r, q), atol=1e-14)


def test_son_eq_2_7_as_printed_is_wrong_in_three_entries(rng):
    r = load_robot("puma600")
    geo = dict(a2=0.432, a3=0.019, d3=0.125, d4=0.432)
    q = rng.uniform(-np.pi, np.pi, 6)
    bad = np.abs(son_eq_2_7(q, corrected=False, **geo) - forward_kinematics(r, q)) > 1e-6
    assert sorted(zip(*np.nonzero(bad))) == [(0, 1), (1, 0), (2, 0)]   # Yx, Xy, Xz


def test_course_reference_poses_from_son_eq_2_7():
    """The course's own reference poses, computed from Son's eq 2.7 and 2.12-2.14 (his thesis prints no numeric
    pose): P = (a2 + a3, d3, d4) at q = 0, and one general pose."""
    r = load_robot("puma600")
    T0 = forward_kinematics(r, np.zeros(6))
    np.testing.assert_allclose(T0[:3, :3], np.eye(3), atol=1e-15)
    np.testing.assert_allclose(T0[:3, 3], [0.451, 0.125, 0.432], atol=1e-15)
    T = forward_kinematics(r, [0.1, -0.5, 0.7, 0.3, 1.0, -0.4])
    np.testing.assert_allclose(T[:3, 3] * 100, [46.8667, 17.2651, 62.6726], atol=5e-5)
    np.testing.assert_allclose(rpy_angles(T), [-0.6929, 1.0694, -0.3871], atol=5e-5)


def test_rpy_matrix_is_eq_2_6():
    x, y, z = 0.4, -0.7, 2.1
    cx, sx, cy, sy, cz, sz = np.cos(x), np.sin(x), np.cos(y), np.sin(y), np.cos(z), np.sin(z)
    printed = [[cz*cy, cz*sy*sx - sz*cx, cz*sy*cx + sz*sx],
               [sz*cy, sz*sy*sx + cz*cx, sz*sy*cx - cz*sx],
               [-sy, cy*sx, cy*cx]]
    np.testing.assert_allclose(rpy_matrix(x, y, z), printed, atol=1e-15)


def test_rpy_round_trip_and_batch(rng):
    ang = np.column_stack([rng.uniform(-np.pi, np.pi, 200), rng.uniform(-np.pi / 2, np.pi / 2, 200),
                           rng.uniform(-np.pi, np.pi, 200)])
    R = rpy_matrix(ang[:, 0], ang[:, 1], ang[:, 2])
    np.testing.assert_allclose(rpy_angles(R), ang, atol=1e-9)
    np.testing.assert_allclose(rpy_matrix(*rpy_angles(R).T), R, atol=1e-12)


@pytest.mark.parametrize("pitch", [np.pi / 2, -np.pi / 2])
def test_rpy_singular_case_reproduces_rotation(pitch):
    for x, z in [(0.3, 0.0), (0.3, 1.2), (-2.0, 0.5)]:
        R = rpy_matrix(x, pitch, z)
        ang = rpy_angles(R)
        assert ang[2] == 0.0 and ang[1] == pytest.approx(pitch)
        np.testing.assert_allclose(rpy_matrix(*ang), R, atol=1e-12)


def test_bad_shapes_raise():
    r = load_robot("puma600")
    with pytest.raises(ValueError, match=r"q must have shape \(6,\) or \(N, 6\); got shape \(5,\)"):
        forward_kinematics(r, np.zeros(5))


# ---- prismatic joints, base and tool (issue 16) ----
def _tz(d):
    M = np.eye(4)
    M[2, 3] = d
    return M


@pytest.mark.parametrize("convention", ["standard", "modified"])
def test_prismatic_joint_adds_its_variable_to_d(rng, convention):
    r = random_robot(21, n=4, convention=convention, prismatic=[0, 2])
    q = rng.uniform(-1, 1, 4)
    A = link_transforms(r, q)
    for i, ln in enumerate(r.links):
        if ln.prismatic:
            want = dh_matrix(ln.a, ln.alpha, ln.d + q[i], ln.theta, convention)
        else:
            want = dh_matrix(ln.a, ln.alpha, ln.d, ln.theta + q[i], convention)
        np.testing.assert_allclose(A[i], want, atol=1e-14)
    # the same split as a product: standard Trans(z, q) A(q=0), modified A(q=0) Trans(z, q) for the slide
    A0 = link_transforms(r, np.zeros(4))
    i = 2
    want = _tz(q[i]) @ A0[i] if convention == "standard" else A0[i] @ _tz(q[i])
    np.testing.assert_allclose(A[i], want, atol=1e-14)


@pytest.mark.parametrize("convention", ["standard", "modified"])
def test_base_and_tool_frame_the_chain(rng, convention):
    r = random_robot(22, n=5, convention=convention, prismatic=[1, 3], base=True, tool=True)
    base, tool = np.array(r.base), np.array(r.tool)
    plain = r.replace(base=((1.0, 0, 0, 0), (0, 1.0, 0, 0), (0, 0, 1.0, 0), (0, 0, 0, 1.0)),
                      tool=((1.0, 0, 0, 0), (0, 1.0, 0, 0), (0, 0, 1.0, 0), (0, 0, 0, 1.0)))
    Q = rng.uniform(-1, 1, (6, 5))
    T = link_frames(r, Q)
    np.testing.assert_allclose(T[:, 0], np.broadcast_to(base, (6, 4, 4)), atol=0)
    np.testing.assert_allclose(T, base @ link_frames(plain, Q), atol=1e-14)
    np.testing.assert_allclose(forward_kinematics(r, Q), base @ forward_kinematics(plain, Q) @ tool, atol=1e-14)
    from course_lib.kinematics import com_positions
    c = com_positions(r, Q)
    np.testing.assert_allclose(c, (base[:3, :3] @ com_positions(plain, Q)[..., None])[..., 0] + base[:3, 3],
                               atol=1e-14)
    z, o = joint_axes(r, Q)
    zp, op = joint_axes(plain, Q)
    np.testing.assert_allclose(z, zp @ base[:3, :3].T, atol=1e-14)
    np.testing.assert_allclose(o, op @ base[:3, :3].T + base[:3, 3], atol=1e-14)


@pytest.mark.parametrize("convention", ["standard", "modified"])
def test_jacobian_of_the_tool_point_with_prismatic_joints(rng, convention):
    """Finite differences of forward kinematics (tool frame, base frame); prismatic columns are [z; 0]."""
    r = random_robot(23, n=5, convention=convention, prismatic=[0, 3], base=True, tool=True)
    point = np.array([0.03, 0.01, -0.04])
    for q in rng.uniform(-1, 1, (4, 5)):
        J = geometric_jacobian(r, q, point=point)
        Jfd = np.empty((6, 5))
        for k in range(5):
            dq = np.zeros(5)
            dq[k] = H_FD
            Tp, Tm = forward_kinematics(r, q + dq), forward_kinematics(r, q - dq)
            Jfd[:3, k] = ((Tp[:3, :3] @ point + Tp[:3, 3]) - (Tm[:3, :3] @ point + Tm[:3, 3])) / (2 * H_FD)
            W = (Tp[:3, :3] - Tm[:3, :3]) / (2 * H_FD) @ forward_kinematics(r, q)[:3, :3].T
            Jfd[3:, k] = [W[2, 1], W[0, 2], W[1, 0]]
        np.testing.assert_allclose(J, Jfd, atol=1e-8)
        z, _ = joint_axes(r, q)
        for k in (0, 3):
            np.testing.assert_allclose(J[:3, k], z[k], atol=1e-15)
            assert np.all(J[3:, k] == 0.0)
    # default point: the tool frame's origin
    q = rng.uniform(-1, 1, 5)
    Jt = geometric_jacobian(r, q)
    np.testing.assert_allclose(Jt, geometric_jacobian(r, q, point=np.zeros(3)), atol=0)
