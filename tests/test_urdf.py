"""URDF in and out (course_lib.urdf), checked against Pinocchio's own URDF parser and algorithms.

The arms are the URDFs shipped by example-robot-data (a dev dependency, found through its package
metadata): UR5 (tool at ``tool0``), Franka Panda (tool at the hand's TCP or at the flange, fingers
locked), Kinova Jaco2 (continuous joints), Unitree Z1 (gripper joint locked by the tip).  Pinocchio
reads the same file and locks the same joints (``buildReducedModel``), an independent route for the
chain, the lumped inertias and the frames.
"""
import dataclasses
import math
import warnings
from importlib.metadata import PackageNotFoundError, distribution

import numpy as np
import pytest

from conftest import rel_err
from course_lib import compile, load_robot, robot_files
from course_lib import urdf as U
from course_lib.kinematics import dh_matrix, forward_kinematics
from course_lib.robot import IDENTITY4, ImplausibleRobotWarning, RobotDataError

pin = pytest.importorskip("pinocchio")
#: The Panda file's products of inertia are larger than the moments they couple (its values, loaded
#: with the data layer's warning).
pytestmark = pytest.mark.filterwarnings(
    r"ignore:robot file .*panda\.urdf, link \d. product of inertia:course_lib.robot.ImplausibleRobotWarning")

#: The agreement the issue asks for: relative to the largest entry.
RTOL = 1e-9
N_STATES = 20


def erd_urdf(filename):
    """Path of a URDF shipped by the example-robot-data distribution."""
    try:
        files = distribution("example-robot-data").files
    except PackageNotFoundError:
        pytest.skip("example-robot-data is not installed")
    hits = [f for f in files if f.name == filename and "/robots/" in str(f)]
    assert len(hits) == 1, (filename, hits)
    return str(hits[0].locate())


def dh_fk(robot, q):
    """base * A_1(q_1) ... A_n(q_n) * tool from the robot's own DH rows (kinematics.dh_matrix), a second
    route beside kinematics.forward_kinematics."""
    T = np.array(robot.base)
    for ln, qi in zip(robot.links, q):
        if ln.prismatic:
            T = T @ dh_matrix(ln.a, ln.alpha, ln.d + qi, ln.theta, robot.convention)
        else:
            T = T @ dh_matrix(ln.a, ln.alpha, ln.d, ln.theta + qi, robot.convention)
    return T @ np.array(robot.tool)


def pin_chain(path_or_xml, tip, xml=False):
    """Pinocchio's model of the URDF with every joint off the root -> tip chain locked at zero."""
    full = pin.buildModelFromXML(path_or_xml) if xml else pin.buildModelFromUrdf(path_or_xml)
    chain = list(full.supports[full.frames[full.getFrameId(tip)].parentJoint])[1:]
    lock = [j for j in range(1, full.njoints) if j not in chain]
    model = pin.buildReducedModel(full, lock, pin.neutral(full)) if lock else full
    return full, model


def pin_q(model, q):
    """Pinocchio's configuration of joint values q (a continuous joint is (cos q, sin q))."""
    qp = pin.neutral(model)
    for jid in range(1, model.njoints):
        jm = model.joints[jid]
        if jm.nq == 2:
            qp[jm.idx_q:jm.idx_q + 2] = np.cos(q[jm.idx_v]), np.sin(q[jm.idx_v])
        else:
            qp[jm.idx_q] = q[jm.idx_v]
    return qp


def compare_with_pinocchio(robot, model, tip, seed):
    """Largest relative differences of M, inverse dynamics, gravity and the tip's pose at seeded states.

    Pinocchio's rnea is the rigid body; the friction it read from the file's ``<dynamics damping
    friction>`` (``model.damping``, ``model.friction``) is added with the course's regularised sign."""
    data = model.createData()
    model.gravity.linear = np.array(robot.gravity)
    course = compile(robot, backend="numpy")
    fid = model.getFrameId(tip)
    rng = np.random.default_rng(seed)
    lo = np.array([ln.q_limits[0] if ln.q_limits else -np.pi for ln in robot.links])
    hi = np.array([ln.q_limits[1] if ln.q_limits else np.pi for ln in robot.links])
    err = dict(M=0.0, tau=0.0, g=0.0, fk=0.0, fk_dh=0.0)
    for _ in range(N_STATES):
        q = rng.uniform(lo, hi)
        qd, qdd = rng.uniform(-2.0, 2.0, (2, robot.n))
        qp = pin_q(model, q)
        M = np.array(pin.crba(model, data, qp))
        M = np.triu(M) + np.triu(M, 1).T
        err["M"] = max(err["M"], rel_err(course.mass_matrix(q), M))
        friction = model.damping * qd + model.friction * np.tanh(qd / robot.coulomb_velocity)
        err["tau"] = max(err["tau"], rel_err(course.inverse_dynamics(q, qd, qdd),
                                             pin.rnea(model, data, qp, qd, qdd) + friction))
        err["g"] = max(err["g"], rel_err(course.gravity_vector(q), pin.computeGeneralizedGravity(model, data, qp)))
        pin.framesForwardKinematics(model, data, qp)
        pose = data.oMf[fid].homogeneous
        err["fk"] = max(err["fk"], rel_err(forward_kinematics(robot, q), pose))
        err["fk_dh"] = max(err["fk_dh"], rel_err(dh_fk(robot, q), pose))
    return err


ARMS = [("ur5_robot.urdf", "tool0"), ("panda.urdf", "panda_hand_tcp"), ("panda.urdf", "panda_link8"),
        ("kinova.urdf", "j2s6s200_end_effector"), ("z1.urdf", "link06")]


@pytest.mark.parametrize("convention", ["modified", "standard"])
@pytest.mark.parametrize("filename, tip", ARMS, ids=[f"{f.split('.')[0]}-{t}" for f, t in ARMS])
def test_arm_agrees_with_pinocchio(filename, tip, convention):
    path = erd_urdf(filename)
    robot = U.from_urdf(path, tip=tip, convention=convention)
    full, model = pin_chain(path, tip)
    assert robot.n == model.nv
    err = compare_with_pinocchio(robot, model, tip, seed=7)
    assert max(err.values()) < RTOL, err
    # limits and drive terms carried, joint by joint (Pinocchio's reading of the same file)
    for k, ln in enumerate(robot.links):
        jm = model.joints[k + 1]
        if ln.q_limits is not None:
            assert ln.q_limits == (model.lowerPositionLimit[jm.idx_q], model.upperPositionLimit[jm.idx_q])
        else:
            assert jm.nq == 2       # continuous
        assert ln.qd_max == model.velocityLimit[jm.idx_v]
        assert ln.viscous == model.damping[jm.idx_v]
        assert ln.coulomb == (model.friction[jm.idx_v], -model.friction[jm.idx_v])


def test_ur5_default_tip_base_and_tool():
    """Fixed leaves (ee_link, tool0, base) are frames on the chain; the base link is turned pi about z
    from the UR 'base' frame, which is a frame like any other."""
    path = erd_urdf("ur5_robot.urdf")
    robot = U.from_urdf(path)
    assert "world -> wrist_3_link" in robot.source and "locked" not in robot.source
    assert robot.n == 6 and not any(robot.prismatic)
    # the chain from world: shoulder_pan_joint at z = 0.089159, axis z: frame 0 = frame 1 at q = 0
    assert np.allclose(np.array(robot.base)[:3, 3], [0.0, 0.0, 0.089159], atol=1e-15)
    tool0 = U.from_urdf(path, tip="tool0")
    assert tool0.links == robot.links and tool0.base == robot.base and tool0.tool != robot.tool
    # the tool0 offset 0.0823 m lies along the last joint axis
    assert np.allclose(np.linalg.inv(np.array(robot.tool)) @ np.array(tool0.tool) @ [0, 0, 0, 1],
                       [0.0, 0.0823, 0.0, 1.0], atol=1e-12)
    # a tip in the middle of the chain locks the joints beyond it and lumps their links
    mid = U.from_urdf(path, tip="forearm_link")
    assert mid.n == 3 and "wrist_1_joint, wrist_2_joint, wrist_3_joint" in mid.source
    assert sum(ln.mass for ln in mid.links) == pytest.approx(sum(ln.mass for ln in robot.links), rel=1e-15)


def test_ur5_matches_the_manufacturers_dh_table():
    """Universal Robots publish the UR5's standard DH table (the CB3 UR5, "series 3": Universal Robots,
    "Parameters for calculations of kinematics and dynamics", FAQ 45257; the same numbers in the CB3
    manual's appendix table "Denavit-Hartenberg parameters for the UR5 serie 3"): d = (0.089159, 0, 0,
    0.10915, 0.09465, 0.0823) m,
    a = (0, -0.425, -0.39225, 0, 0, 0) m, alpha = (pi/2, 0, 0, pi/2, -pi/2, 0), frames 'base' to 'tool0'.
    The URDF's base_link is 'base' turned pi about z.  The file writes pi/2 as 1.57079632679, so the
    poses agree to ~1.4e-11 m (measured), not to round-off: that is the file, hence 1e-10 here."""
    robot = U.from_urdf(erd_urdf("ur5_robot.urdf"), tip="tool0")
    d = [0.089159, 0.0, 0.0, 0.10915, 0.09465, 0.0823]
    a = [0.0, -0.425, -0.39225, 0.0, 0.0, 0.0]
    alpha = [np.pi / 2, 0.0, 0.0, np.pi / 2, -np.pi / 2, 0.0]
    base_from_base_link = np.diag([-1.0, -1.0, 1.0, 1.0])
    rng = np.random.default_rng(37)
    for q in rng.uniform(-np.pi, np.pi, (N_STATES, 6)):
        T = np.eye(4)
        for i in range(6):
            T = T @ dh_matrix(a[i], alpha[i], d[i], q[i], "standard")
        assert np.max(np.abs(base_from_base_link @ forward_kinematics(robot, q) - T)) < 1e-10


def test_panda_needs_a_tip_and_lumps_its_locked_fingers():
    path = erd_urdf("panda.urdf")
    with pytest.raises(RobotDataError) as exc:
        U.from_urdf(path)
    msg = str(exc.value)
    assert "panda.urdf" in msg and "tip" in msg
    for leaf in ("panda_leftfinger", "panda_rightfinger", "panda_hand_tcp"):
        assert leaf in msg
    hand = U.from_urdf(path, tip="panda_hand")
    flange = U.from_urdf(path, tip="panda_link8")
    assert "locked at zero, their links lumped: panda_finger_joint1, panda_finger_joint2" in hand.source
    assert hand.links == flange.links            # the hand is rigid with link 7 either way
    # link 7 carries its own mass, the hand's and both fingers'
    assert hand.links[-1].mass == pytest.approx(0.735522 + 0.73 + 2 * 0.015, rel=1e-15)
    assert hand.links[0].viscous == 0.003       # <dynamics damping="0.003">


def test_prismatic_finger_on_the_chain():
    """With the left finger as tip the chain ends in a prismatic joint (axis +y of the hand)."""
    path = erd_urdf("panda.urdf")
    robot = U.from_urdf(path, tip="panda_leftfinger")
    assert robot.prismatic == (False,) * 7 + (True,)
    assert robot.links[-1].q_limits == (0.0, 0.04) and robot.links[-1].qd_max == 0.2
    assert "panda_finger_joint2" in robot.source and "panda_finger_joint1" not in robot.source.split("locked")[1]
    _, model = pin_chain(path, "panda_leftfinger")
    err = compare_with_pinocchio(robot, model, "panda_leftfinger", seed=3)
    assert max(err.values()) < RTOL, err


# ---- synthetic URDFs: every joint kind, axis signs, special axis pairs ----

def urdf_text(joints, name="test_arm"):
    """A URDF with links l0..lN and the given joints [(type, xyz, rpy, axis, extra_xml)] in a chain."""
    out = [f'<robot name="{name}">', '<link name="l0"/>']
    for k, (kind, xyz, rpy, axis, extra) in enumerate(joints, start=1):
        m = 1.0 + 0.25 * k
        out.append(f'<link name="l{k}"><inertial><origin xyz="{0.05 * k} -0.02 {0.1 / k}" rpy="0.3 {0.1 * k} -0.2"/>'
                   f'<mass value="{m}"/><inertia ixx="{0.02 * m}" ixy="0.001" ixz="-0.002" iyy="{0.03 * m}" '
                   f'iyz="0.0005" izz="{0.025 * m}"/></inertial></link>')
        lim = '<limit lower="-0.5" upper="0.7" velocity="1.5" effort="10"/>' if kind != "continuous" else ""
        out.append(f'<joint name="j{k}" type="{kind}"><parent link="l{k - 1}"/><child link="l{k}"/>'
                   f'<origin xyz="{xyz}" rpy="{rpy}"/><axis xyz="{axis}"/>{lim}{extra}</joint>')
    out.append("</robot>")
    return "\n".join(out)


def write(tmp_path, text, name="arm.urdf"):
    p = tmp_path / name
    p.write_text(text)
    return p


MIXED = [("revolute", "0.1 0.2 0.3", "0.4 -0.3 0.2", "0 0 -1", '<dynamics damping="0.5" friction="0.2"/>'),
         ("prismatic", "0.3 0 0.1", "0 0.5 0", "-0.6 0.8 0", ""),
         ("continuous", "0 0.25 0", "1.2 0 -0.7", "1 1 1", ""),
         ("revolute", "0 0 0", "0 0 0", "0 0 1", ""),          # intersects the previous axis
         ("revolute", "0 0 0.2", "0 0 0", "0 0 1", ""),        # coincides with the previous axis
         ("prismatic", "0.1 0.1 0", "0 0 0", "0 0 -1", ""),    # parallel to the previous one
         ("revolute", "0.2 0 0", "0 0 0", "0 0 1", "")]         # parallel again, at a distance


@pytest.mark.parametrize("convention", ["modified", "standard"])
def test_mixed_joints_agree_with_pinocchio(tmp_path, convention):
    path = write(tmp_path, urdf_text(MIXED))
    robot = load_robot(path, convention=convention)        # load_robot dispatches on the suffix
    assert robot.prismatic == (False, True, False, False, False, True, False)
    assert robot.links[0].viscous == 0.5 and robot.links[0].coulomb == (0.2, -0.2)
    assert robot.links[2].q_limits is None and robot.links[1].q_limits == (-0.5, 0.7)
    err = compare_with_pinocchio(robot, pin.buildModelFromUrdf(str(path)), "l7", seed=11)
    assert max(err.values()) < RTOL, err


def test_intersecting_and_coincident_axes_give_zero_lengths(tmp_path):
    robot = U.from_urdf(write(tmp_path, urdf_text(MIXED)), convention="modified")
    # joint 4 intersects joint 3's axis: a_3 = 0 (row 4 holds a_3); joint 5 coincides with 4: a_4 = alpha_4 = 0
    assert abs(robot.links[3].a) < 1e-12
    assert abs(robot.links[4].a) < 1e-12 and abs(robot.links[4].alpha) < 1e-12
    # parallel axes 5, 6, 7: no twist between them, and d of the parallel pair is 0 by the choice of normal
    assert abs(math.sin(robot.links[5].alpha)) < 1e-12 and abs(math.sin(robot.links[6].alpha)) < 1e-12
    assert robot.links[6].a == pytest.approx(0.2, abs=1e-12) and abs(robot.links[6].d) < 1e-12


def ur_like(pitch):
    """Three parallel y axes, the middle one reached through two rolls that should cancel (pi/2 written
    as 1.57079632679, as the UR files do): the axes are parallel only to ~5e-12."""
    return [("revolute", "0 0 0.1", "0 0 0", "0 1 0", ""),
            ("revolute", "0 0.1 0.4", f"{pitch} 0 0", "0 0 -1", ""),
            ("revolute", "0 0.35 0", f"-{math.pi / 2!r} 0 0", "0 1 0", "")]


def test_parallelism_tolerance_for_ur_style_rounding(tmp_path, monkeypatch):
    path = write(tmp_path, urdf_text(ur_like("1.57079632679")))
    full = pin.buildModelFromUrdf(str(path))
    data = full.createData()
    pin.framesForwardKinematics(full, data, pin.neutral(full))
    sine = np.linalg.norm(np.cross(data.oMi[1].rotation @ [0, 1, 0], data.oMi[2].rotation @ [0, 0, -1]))
    assert 1e-12 < sine < U.PARALLEL_TOL            # measured: 4.9e-12, the rounding of pi/2
    robot = U.from_urdf(path)
    assert max(abs(ln.d) for ln in robot.links) < 1.0
    rng = np.random.default_rng(5)
    for _ in range(N_STATES):
        q = rng.uniform(-0.5, 0.7, 3)
        pin.framesForwardKinematics(full, data, q)
        assert rel_err(dh_fk(robot, q), data.oMf[full.getFrameId("l3")].homogeneous) < RTOL
    # without the tolerance the common normal of the nearly parallel axes lies ~1e10 m away
    monkeypatch.setattr(U, "PARALLEL_TOL", 0.0)
    with pytest.warns(ImplausibleRobotWarning, match="centre of mass .* from the link frame"):
        blown = U.from_urdf(path)
    assert max(abs(ln.d) for ln in blown.links) > 1e3


# ---- URDF out ----

def as_written(robot):
    """What a URDF holds of a robot: no armature, a symmetric Coulomb pair of the mean magnitude."""
    def link(ln):
        c = 0.5 * (ln.coulomb[0] - ln.coulomb[1])
        return dataclasses.replace(ln, armature=0.0, coulomb=(c, -c))
    return robot.replace(links=tuple(link(ln) for ln in robot.links))


@pytest.mark.parametrize("name", [p.stem for p in robot_files()])
def test_course_robots_load_in_pinocchio(name):
    """Every shipped robot file (the PUMA 600, the IRB 140, ...) as a URDF in Pinocchio."""
    robot = load_robot(name)
    lossy = any(ln.armature or ln.coulomb[1] != -ln.coulomb[0] for ln in robot.links)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        text = U.to_urdf(robot)
    assert bool(caught) == lossy
    model = pin.buildModelFromXML(text)
    assert model.nv == robot.n
    err = compare_with_pinocchio(as_written(robot), model, "tool", seed=13)
    assert max(err.values()) < RTOL, err


@pytest.mark.parametrize("convention", ["standard", "modified"])
def test_random_arms_with_prismatic_joints_base_and_tool_round_trip(tmp_path, convention):
    """Any course robot: to_urdf loads in Pinocchio with the same dynamics and tool pose, and reading it
    back gives the same dynamics (robot -> URDF -> robot)."""
    from course_lib.random_robot import random_robot

    robot = random_robot(31, n=5, convention=convention, prismatic=(1, 3), base=True, tool=True, drive=True)
    with pytest.warns(UserWarning, match="URDF has no field for link 1 coulomb"):
        text = U.to_urdf(robot)
    err = compare_with_pinocchio(as_written(robot), pin.buildModelFromXML(text), "tool", seed=29)
    assert max(err.values()) < RTOL, err
    back = U.from_urdf(write(tmp_path, text), tip="tool", convention=convention, gravity=robot.gravity)
    assert back.prismatic == robot.prismatic
    assert [ln.viscous for ln in back.links] == [ln.viscous for ln in robot.links]
    err = compare_with_pinocchio(back, pin.buildModelFromXML(text), "tool", seed=29)
    assert max(err.values()) < RTOL, err


def test_base_and_tool_at_pitch_plus_minus_half_pi_written_exactly():
    """URDF's rpy is singular at pitch +-pi/2 (roll and yaw share an axis): the origin must still be exact."""
    from course_lib.robot import rpy_rotation

    robot = load_robot("planar_2r")
    base, tool = np.eye(4), np.eye(4)
    base[:3, :3], base[:3, 3] = rpy_rotation([0.3, math.pi / 2, -0.4]), [0.1, -0.2, 0.3]
    tool[:3, :3], tool[:3, 3] = rpy_rotation([0.7, -math.pi / 2, 0.2]), [0.05, 0.0, 0.02]
    robot = robot.replace(base=base, tool=tool)
    model = pin.buildModelFromXML(U.to_urdf(robot))
    data = model.createData()
    rng = np.random.default_rng(23)
    for _ in range(N_STATES):
        q = rng.uniform(-np.pi, np.pi, 2)
        pin.framesForwardKinematics(model, data, pin_q(model, q))
        assert rel_err(dh_fk(robot, q), data.oMf[model.getFrameId("tool")].homogeneous) < RTOL


def test_base_tool_and_prismatic_written_and_read_back(tmp_path):
    """A URDF robot (base, tool, a prismatic joint, drive terms) -> URDF -> Pinocchio, and -> robot again:
    the same dynamics and tool pose (the DH rows may differ: d moves along parallel axes)."""
    first = U.from_urdf(write(tmp_path, urdf_text(MIXED)), tip="l7", convention="standard")
    text = U.to_urdf(first)
    second = U.from_urdf(write(tmp_path, text, "again.urdf"), tip="tool", convention="modified")
    assert second.prismatic == first.prismatic
    for a, b in zip(first.links, second.links):
        assert (a.q_limits is None) == (b.q_limits is None)
        if a.q_limits:
            assert a.q_limits == b.q_limits
        assert (a.viscous, a.coulomb, a.qd_max) == (b.viscous, b.coulomb, b.qd_max)
    model = pin.buildModelFromXML(text)
    data = model.createData()
    rng = np.random.default_rng(17)
    for _ in range(N_STATES):
        q = rng.uniform(-0.5, 0.7, first.n)
        pin.framesForwardKinematics(model, data, pin_q(model, q))
        pose = data.oMf[model.getFrameId("tool")].homogeneous
        assert rel_err(dh_fk(first, q), pose) < RTOL and rel_err(dh_fk(second, q), pose) < RTOL


def test_round_trip_urdf_robot_urdf_robot_keeps_the_dynamics(tmp_path):
    path = erd_urdf("ur5_robot.urdf")
    first = U.from_urdf(path, tip="tool0")
    second = U.from_urdf(write(tmp_path, U.to_urdf(first)), tip="tool")
    third = U.from_urdf(write(tmp_path, U.to_urdf(second), "third.urdf"), tip="tool", convention="standard")
    m1, m2, m3 = (compile(r, backend="numpy") for r in (first, second, third))
    rng = np.random.default_rng(19)
    q, qd, qdd = rng.uniform(-3, 3, (3, N_STATES, 6))
    ref_tau, ref_M = m1.inverse_dynamics(q, qd, qdd), m1.mass_matrix(q)
    for m, r in ((m2, second), (m3, third)):
        assert rel_err(m.inverse_dynamics(q, qd, qdd), ref_tau) < RTOL
        assert rel_err(m.mass_matrix(q), ref_M) < RTOL
        assert rel_err(np.array([dh_fk(r, x) for x in q]), np.array([dh_fk(first, x) for x in q])) < RTOL


def test_to_urdf_says_what_urdf_cannot_hold():
    robot = load_robot("planar_2r")
    links = (dataclasses.replace(robot.links[0], armature=0.01, coulomb=(0.3, -0.1)),) + robot.links[1:]
    with pytest.warns(UserWarning, match=r"armature 0\.01.*coulomb \[0\.3, -0\.1\]|coulomb \[0\.3, -0\.1\].*armature"):
        text = U.to_urdf(robot.replace(links=links))
    assert "armature = 0.01" in text and "coulomb = [0.3, -0.1]" in text
    pin.buildModelFromXML(text)


# ---- bad input: one clear error naming file, link or joint, field and value ----

def bad(tmp_path, text, *expected, tip=None):
    p = write(tmp_path, text, "bad.urdf")
    with pytest.raises(RobotDataError) as exc:
        U.from_urdf(p, tip=tip)
    msg = str(exc.value)
    assert "bad.urdf" in msg, msg
    for e in expected:
        assert e in msg, (e, msg)
    return msg


def test_errors_name_file_joint_field_and_value(tmp_path):
    good = urdf_text(MIXED[:2])
    bad(tmp_path, good.replace('type="prismatic"', 'type="floating"'), "joint 'j2'", "'type'", "floating")
    bad(tmp_path, good.replace('type="prismatic"', 'type="planar"'), "joint 'j2'", "planar")
    bad(tmp_path, good.replace('type="prismatic"', 'type="sliding"'), "joint 'j2'", "'type'", "sliding")
    bad(tmp_path, good.replace('xyz="0.3 0 0.1"', 'xyz="0.3 zero 0.1"'), "joint 'j2'", "origin.xyz", "zero")
    bad(tmp_path, good.replace('xyz="0.3 0 0.1"', 'xyz="0.3 0.1"'), "joint 'j2'", "origin.xyz", "0.3 0.1")
    bad(tmp_path, good.replace('<mass value="1.25"/>', '<mass value="-1.25"/>'), "link 'l1'", "mass.value", "-1.25")
    bad(tmp_path, good.replace('axis xyz="-0.6 0.8 0"', 'axis xyz="0 0 0"'), "joint 'j2'", "axis.xyz", "0 0 0")
    bad(tmp_path, good.replace('damping="0.5"', 'damping="-0.5"'), "joint 'j1'", "dynamics.damping", "-0.5")
    bad(tmp_path, good.replace('lower="-0.5" upper="0.7"', 'lower="0.7" upper="-0.5"', 1), "joint 'j1'",
        "limit.lower", "0.7")
    bad(tmp_path, good.replace('<child link="l2"/>', '<child link="l9"/>'), "joint 'j2'", "child.link", "l9")
    bad(tmp_path, good.replace('ixx="0.025"', 'ixx="nan"'), "link 'l1'", "inertia.ixx", "nan")
    mimic = good.replace('<dynamics damping="0.5" friction="0.2"/>', '<mimic joint="j2"/>')
    bad(tmp_path, mimic, "joint 'j1'", "mimic", "j2")
    bad(tmp_path, good, "'tip'", "nowhere", "l0", "l2", tip="nowhere")
    bad(tmp_path, good, "no movable joint", tip="l0")
    bad(tmp_path, good[:-20], "not valid XML")
    bad(tmp_path, good.replace("<robot", "<robt").replace("</robot>", "</robt>"), "<robot>", "robt")
    two_roots = good.replace("</robot>", '<link name="stray"/></robot>')
    bad(tmp_path, two_roots, "root", "stray", "l0")
    # a value the robot checks reject (a velocity limit is fine, an inertia that is not symmetric can't be
    # written in URDF): a revolute limit beyond 4 turns, in degrees by mistake
    msg = bad(tmp_path, good.replace('lower="-0.5" upper="0.7"', 'lower="-170" upper="170"', 1), "joint 'j1'",
              "q_limits", "DH link 1")
    assert "radians" in msg
    with pytest.raises(RobotDataError, match="does not exist"):
        U.from_urdf(tmp_path / "missing.urdf")
    (tmp_path / "folder.urdf").mkdir()                 # a directory: one clear error, not IsADirectoryError
    with pytest.raises(RobotDataError, match="folder.urdf is a directory"):
        U.from_urdf(tmp_path / "folder.urdf")
    with pytest.raises(RobotDataError, match="is a directory"):
        load_robot(tmp_path)
    with pytest.raises(ValueError, match="convention"):
        U.from_urdf(write(tmp_path, good), convention="craig")
    with pytest.raises(TypeError, match="tip"):
        load_robot("planar_2r", tip="l2")


def test_unphysical_inertia_in_a_file_is_kept_with_the_reason(tmp_path):
    text = urdf_text(MIXED[:1]).replace('ixx="0.025"', 'ixx="0.2"')     # 0.2 > 0.0375 + 0.03125
    with pytest.warns(ImplausibleRobotWarning, match=r"DH link 1 \(link\(s\) \['l1'\]\).*fails the physical checks"):
        robot = U.from_urdf(write(tmp_path, text))
    assert robot.unphysical_links and "as given in the file" in robot.unphysical_links[1]
    assert "l1" in robot.unphysical_links[1]


def test_massless_link_with_inertia_is_kept_with_the_reason(tmp_path):
    text = urdf_text(MIXED[:2]).replace('<mass value="1.25"/>', '<mass value="0"/>')
    with pytest.warns(ImplausibleRobotWarning, match=r"DH link 1: .*have an inertia but no mass"):
        robot = U.from_urdf(write(tmp_path, text))
    assert robot.links[0].mass == 0 and np.any(robot.links[0].inertia)
    assert "l1" in robot.links[0].massless_inertia and "no mass" in robot.links[0].massless_inertia


@pytest.mark.filterwarnings("ignore:.*have an inertia but no mass")
def test_an_inertial_without_mass_warns(tmp_path):
    text = urdf_text(MIXED[:2]).replace('<mass value="1.25"/>', '', 1)
    with pytest.warns(ImplausibleRobotWarning, match=r"link 'l1': an <inertial> without <mass>"):
        U.from_urdf(write(tmp_path, text))


# ---- links without <inertial>, and unexpanded xacro ----

def _drop_inertial(text, link):
    """The URDF text with the <inertial> of ``link`` removed."""
    start = text.index(f'<link name="{link}">') + len(f'<link name="{link}">')
    return text[:start] + text[text.index("</inertial>", start) + len("</inertial>"):]


def test_a_moving_link_without_inertial_warns_with_its_name(tmp_path):
    text = _drop_inertial(urdf_text(MIXED[:3]), "l2")
    with pytest.warns(U.MissingInertialWarning, match=r"DH link 2 \(joint 'j2', URDF link\(s\) \['l2'\]\) has no "
                      r"<inertial> and is taken as massless") as record:
        robot = U.from_urdf(write(tmp_path, text))
    ours = [str(w.message) for w in record if issubclass(w.category, U.MissingInertialWarning)]
    assert len(ours) == 1 and "arm.urdf" in ours[0] and "'l1'" not in ours[0] and "'l3'" not in ours[0], ours
    assert robot.links[1].mass == 0 and not np.any(robot.links[1].inertia)
    assert robot.links[0].mass == 1.25 and robot.links[2].mass == 1.75
    assert issubclass(U.MissingInertialWarning, ImplausibleRobotWarning)


def test_a_urdf_without_any_inertial_warns_that_dynamics_will_fail(tmp_path):
    text = urdf_text(MIXED[:3])
    for link in ("l1", "l2", "l3"):
        text = _drop_inertial(text, link)
    with pytest.warns(U.MissingInertialWarning, match=r"no link on the chain has an <inertial>") as record:
        robot = U.from_urdf(write(tmp_path, text))
    msg = next(str(w.message) for w in record if issubclass(w.category, U.MissingInertialWarning))
    for part in ("DH link 1 (joint 'j1', URDF link(s) ['l1'])", "['l2']", "['l3']", "SingularMassMatrixError",
                 "kinematics works"):
        assert part in msg, (part, msg)
    # what the warning says: kinematics works, forward dynamics fails with that error
    from course_lib.kinematics import forward_kinematics
    from course_lib.model import SingularMassMatrixError
    assert np.all(np.isfinite(forward_kinematics(robot, [0.1, 0.05, 0.2])))
    with pytest.raises(SingularMassMatrixError):
        compile(robot, backend="numpy").forward_dynamics(np.zeros(3), np.zeros(3), np.zeros(3))


def test_frame_only_links_and_an_explicit_zero_mass_do_not_warn(tmp_path):
    # the root has no <inertial> (mass fixed to the root is not modelled), a tool frame fixed to the last link has
    # none (it is lumped into a link that has one), and a link whose <inertial> says mass 0 is massless on purpose
    text = urdf_text(MIXED[:2]).replace("</robot>", '<link name="tool0"/><joint name="tool_joint" type="fixed">'
                                        '<parent link="l2"/><child link="tool0"/><origin xyz="0 0 0.1"/></joint></robot>')
    text = text.replace('<mass value="1.25"/><inertia ixx="0.025" ixy="0.001" ixz="-0.002" iyy="0.0375" iyz="0.0005" '
                        'izz="0.03125"/>', '<mass value="0"/>')
    assert '<mass value="0"/>' in text
    with warnings.catch_warnings():
        warnings.simplefilter("error", U.MissingInertialWarning)
        robot = U.from_urdf(write(tmp_path, text), tip="tool0")
    assert robot.links[0].mass == 0 and robot.links[1].mass == 1.5


XACRO = """<?xml version="1.0"?>
<robot name="arm" xmlns:xacro="http://www.ros.org/wiki/xacro">
  <xacro:property name="length" value="0.3"/>
  <xacro:macro name="arm_link" params="name mass">
    <link name="${name}"><inertial><mass value="${mass}"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>
  </xacro:macro>
  <xacro:arm_link name="l1" mass="1.0"/>
  <xacro:arm_link name="l2" mass="0.5"/>
  <joint name="j1" type="revolute"><parent link="l1"/><child link="l2"/>
    <origin xyz="0 0 ${length}"/><axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
</robot>
"""


@pytest.mark.parametrize("name, out", [("arm.urdf.xacro", "arm.urdf"), ("arm.xacro", "arm.urdf"),
                                       ("arm.urdf", "arm_expanded.urdf")])
def test_unexpanded_xacro_is_refused_with_the_command_that_expands_it(tmp_path, name, out):
    path = write(tmp_path, XACRO, name)
    for load in (U.from_urdf, load_robot):
        with pytest.raises(RobotDataError) as exc:
            load(path)
        msg = str(exc.value)
        assert name in msg and "unexpanded xacro" in msg, msg
        assert f"xacro {name} > {out}" in msg and f"python -m xacro {name} > {out}" in msg, msg
        assert "at least one <link>" not in msg
    if name == "arm.urdf":                    # found by its content: the first xacro element is named
        assert "<xacro:property>" in msg, msg


def test_xacro_leftovers_without_xacro_elements_are_named(tmp_path):
    text = urdf_text(MIXED[:2]).replace('xyz="0.3 0 0.1"', 'xyz="${reach} 0 0.1"')
    msg = bad(tmp_path, text, "unexpanded xacro", "'${reach} 0 0.1'", "xacro bad.urdf > bad_expanded.urdf")
    assert "origin" in msg
    # the xacro prefix without its namespace declaration is not valid XML; say xacro, not only "not valid XML"
    undeclared = XACRO.replace(' xmlns:xacro="http://www.ros.org/wiki/xacro"', "")
    bad(tmp_path, undeclared, "unexpanded xacro", "without their namespace", "xacro bad.urdf > bad_expanded.urdf")


def test_an_expanded_urdf_that_keeps_the_xacro_namespace_loads(tmp_path):
    text = urdf_text(MIXED[:2]).replace("<robot ", '<robot xmlns:xacro="http://www.ros.org/wiki/xacro" ', 1)
    robot = U.from_urdf(write(tmp_path, text))
    assert robot.n == 2 and robot.links[1].mass == 1.5


def test_a_xacro_file_name_is_refused_even_with_plain_content(tmp_path):
    path = write(tmp_path, urdf_text(MIXED[:2]), "plain.urdf.xacro")
    with pytest.raises(RobotDataError, match=r"plain\.urdf\.xacro: an unexpanded xacro file \(its name ends in \.xacro\)"
                                             r".*xacro plain\.urdf\.xacro > plain\.urdf"):
        load_robot(path)
