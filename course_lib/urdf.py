"""A robot from a URDF file, and any course robot as a URDF: :func:`from_urdf`, :func:`to_urdf`.

URDF (the ROS robot description) gives every joint its own frame: the child link's frame is the
parent's frame moved by the joint's constant ``<origin xyz rpy>`` and then by the joint's motion
about (revolute, continuous) or along (prismatic) its ``<axis>``.  These frames are not DH frames.
:func:`from_urdf` reads the serial chain from the URDF's root link to a tip link and puts it into
Denavit-Hartenberg form:

* **Chain.**  The joints from the root to ``tip``; the default tip is the child link of the last
  joint of the single chain of movable joints (links reached only through fixed joints beyond it,
  like a UR's ``ee_link`` and ``tool0``, are frames on that chain: pass one as ``tip`` to make it
  the tool frame).  A tree that branches at a movable joint needs ``tip``; the error lists the
  candidates.  ``floating`` and ``planar`` joints and joints that ``<mimic>`` another cannot be
  DH joints: on the chain they are an error.
* **DH rows by common normals.**  The joint axes are taken at q = 0 in the root frame, each with
  its sign (the DH z axis points along the URDF ``<axis>``, so q is the URDF joint variable, and
  the limits carry over unchanged).  Frame i's x axis is the common normal from axis i to axis
  i+1.  Axes whose directions differ by less than :data:`PARALLEL_TOL` (the sine of the angle)
  are parallel: their common normal is taken through the previous frame's x axis, so ``d = 0``
  (the UR files write pi/2 as 1.57079632679, an error of 5e-12 rad; a tolerance keeps such axes
  parallel instead of giving an offset d of metres).  Axes closer than :data:`DISTANCE_TOL`
  intersect (``a = 0``), and coincident axes keep the previous x axis.  DH frame 0 coincides
  with frame 1 at q = 0 (the first row has ``a = alpha = d = theta = 0``), the last frame keeps
  the previous x axis; what is left goes into ``base`` (URDF root -> DH frame 0) and ``tool``
  (last DH frame -> ``tip``).  Every row is checked: the DH transform it gives must reproduce the
  frames to :data:`DH_CHECK_TOL`.
* **Inertias.**  Each link's mass, centre of mass and inertia are transformed into its DH frame;
  links attached by fixed joints are lumped into their parent (parallel-axis theorem), and so are
  the links beyond movable joints off the chain (a gripper's fingers, joints past ``tip``), which
  are locked at zero.  The robot's ``source`` names the chain's joints and every locked joint.
  Mass fixed to the root does not move and is not part of the model.
* **Drive terms.**  ``<dynamics damping friction>`` become the link's ``viscous`` [N m s/rad] and
  a symmetric ``coulomb`` [N m]; ``<limit lower upper velocity>`` become ``q_limits`` and
  ``qd_max`` (a velocity of 0, and lower = upper = 0, mean "not given" as in many files).
  A URDF has no gravity: the default is ``(0, 0, -9.81)`` m/s^2 in the root frame.

Bad input raises :class:`~course_lib.robot.RobotDataError` naming the file, the link or joint,
the field and the value.  An unexpanded xacro file (a ``.xacro`` name, or ``<xacro:...>`` elements or
``${...}`` expressions in the text) is refused with the command that expands it (:data:`XACRO_HINT`).
A moving link none of whose URDF links has an ``<inertial>`` is massless, which is legal but usually
an oversight (a file written for kinematics only): :class:`MissingInertialWarning` names those links,
and says when no link on the chain has one (then the mass matrix is zero and forward dynamics fails).
Meshes, visuals and collisions are not read (no network, no mesh library needed).

Parser: the standard library's :mod:`xml.etree.ElementTree`.  The course needs joints, origins,
axes, limits, dynamics and inertials only, some hundred lines; ``yourdfpy`` (maintained) pulls in
trimesh and lxml to load meshes the dynamics never use, ``urdf-parser-py`` has had no release
since 2021 and ``urdfpy`` none since 2020.

:func:`to_urdf` writes a course robot (any convention, prismatic joints, base and tool as fixed
joints) as URDF text that Pinocchio, RViz or any URDF viewer loads: link i's URDF frame is the
joint frame of :class:`course_lib.kinematics.Packed` (before the constant part after the joint),
its inertial is given there.
"""
from __future__ import annotations

import math
import os
import warnings
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .robot import (ImplausibleRobotWarning, Link, Robot, RobotDataError, check_inertia, dh_matrix, parallel_axis, rpy_angles,
                    rpy_rotation)

__all__ = ["from_urdf", "to_urdf", "MissingInertialWarning", "PARALLEL_TOL", "DISTANCE_TOL", "DH_CHECK_TOL",
           "DEFAULT_GRAVITY", "XACRO_HINT"]

#: Two joint axes are parallel when the sine of the angle between them is below this.
PARALLEL_TOL = 1e-9
#: Two joint axes closer than this [m] intersect (or coincide, when also parallel).
DISTANCE_TOL = 1e-9
#: Largest deviation (rotation entries, and metres relative to the row's lengths when over 1 m) between a
#: DH row's transform and the frames it was computed from; larger means a bug, never bad input.
DH_CHECK_TOL = 1e-9
#: Gravity in the URDF root frame [m/s^2] (a URDF has none).
DEFAULT_GRAVITY = (0.0, 0.0, -9.81)
#: Values within this of 0 or +-1 in the base and tool transforms are set to 0 or +-1, DH lengths within
#: it of 0 to 0 and DH angles within it of a multiple of pi/2 to it (round-off of the frame arithmetic:
#: an identity stays the identity, a DH table prints 0 and not -1e-17).
SNAP = 1e-14

#: How to expand a xacro file (``{name}``: the file's name, ``{out}``: a name for the plain URDF).
XACRO_HINT = ("expand it to plain URDF first: xacro {name} > {out} (the xacro command of ROS, or "
              "'pip install xacro' and python -m xacro {name} > {out}), then load {out}")

MOVABLE = ("revolute", "continuous", "prismatic")


class MissingInertialWarning(ImplausibleRobotWarning):
    """Moving links of a URDF have no ``<inertial>`` and are taken as massless; the message names them."""
JOINT_KINDS = MOVABLE + ("fixed", "floating", "planar")


# ---------------------------------------------------------------------------------------------
# small rigid-body helpers (4x4 homogeneous transforms)

def _T(R=None, p=None) -> np.ndarray:
    T = np.eye(4)
    if R is not None:
        T[:3, :3] = R
    if p is not None:
        T[:3, 3] = p
    return T


def _inv(T) -> np.ndarray:
    R, p = T[:3, :3], T[:3, 3]
    return _T(R.T, -R.T @ p)


def _dh_row(T, convention) -> tuple[float, float, float, float]:
    """``(a, alpha, d, theta)`` of a transform in DH form."""
    R, p = T[:3, :3], T[:3, 3]
    if convention == "standard":      # Rz(theta) Tz(d) Tx(a) Rx(alpha)
        theta = math.atan2(R[1, 0], R[0, 0])
        alpha = math.atan2(R[2, 1], R[2, 2])
        a = math.cos(theta) * p[0] + math.sin(theta) * p[1]
        d = p[2]
    else:                             # Rx(alpha) Tx(a) Rz(theta) Tz(d)
        alpha = math.atan2(-R[1, 2], R[2, 2])
        theta = math.atan2(-R[0, 1], R[0, 0])
        a = p[0]
        d = -math.sin(alpha) * p[1] + math.cos(alpha) * p[2]
    return float(a), float(alpha), float(d), float(theta)


def _snap_row(row):
    """A DH row with round-off removed: lengths within :data:`SNAP` of 0 and angles within it of a
    multiple of pi/2 are set to them (-pi becomes pi)."""
    a, alpha, d, theta = row
    a, d = (0.0 if abs(v) < SNAP else v for v in (a, d))
    alpha, theta = (k * math.pi / 2 if abs(v - k * math.pi / 2) < SNAP else v
                    for v, k in ((alpha, round(alpha / (math.pi / 2))), (theta, round(theta / (math.pi / 2)))))
    alpha, theta = (math.pi if v == -math.pi else v + 0.0 for v in (alpha, theta))
    return a, alpha, d, theta


def _snap(T) -> tuple:
    T = np.array(T, dtype=float)
    for v in (0.0, 1.0, -1.0):
        T[np.abs(T - v) < SNAP] = v
    return tuple(tuple(float(x) for x in row) for row in T)


# ---------------------------------------------------------------------------------------------
# parsing

@dataclass
class _ULink:
    name: str
    has_inertial: bool = False
    mass: float = 0.0
    inertial: np.ndarray = field(default_factory=lambda: np.eye(4))   # inertial frame in the link frame
    inertia: np.ndarray = field(default_factory=lambda: np.zeros((3, 3)))


@dataclass
class _UJoint:
    name: str
    type: str
    parent: str
    child: str
    origin: np.ndarray
    axis: np.ndarray
    lower: float | None = None
    upper: float | None = None
    velocity: float | None = None
    damping: float = 0.0
    friction: float = 0.0
    mimic: str | None = None


class _Reader:
    """Reads the elements the dynamics need; every error names file, element, field and value."""

    def __init__(self, file):
        self.file = file

    def fail(self, where, fieldname, msg, value=None):
        text = f"URDF {self.file}, {where}" + (f", field '{fieldname}'" if fieldname else "") + f": {msg}"
        if value is not None:
            text += f" (got {value!r})"
        raise RobotDataError(text)

    def numbers(self, text, n, where, fieldname):
        parts = (text or "").split()
        if len(parts) != n:
            self.fail(where, fieldname, f"must be {n} numbers separated by spaces", text)
        return [self.number(t, where, fieldname) for t in parts]

    def number(self, text, where, fieldname):
        try:
            x = float(text)
        except (TypeError, ValueError):
            self.fail(where, fieldname, "must be a number", text)
        if not math.isfinite(x):
            self.fail(where, fieldname, "must be finite", text)
        return x

    def attr(self, elem, name, where, default=None, required=False):
        text = elem.get(name)
        if text is None:
            if required:
                self.fail(where, f"{elem.tag}.{name}", "missing")
            return default
        return self.number(text, where, f"{elem.tag}.{name}")

    def origin(self, elem, where):
        o = elem.find("origin")
        if o is None:
            return np.eye(4)
        xyz = self.numbers(o.get("xyz", "0 0 0"), 3, where, "origin.xyz")
        rpy = self.numbers(o.get("rpy", "0 0 0"), 3, where, "origin.rpy")
        return _T(rpy_rotation(rpy), xyz)

    def link(self, elem):
        name = elem.get("name")
        if not name:
            self.fail("a <link>", "name", "every link needs a name", ET.tostring(elem, encoding="unicode")[:80])
        where = f"link '{name}'"
        ln = _ULink(name)
        inertial = elem.find("inertial")
        if inertial is None:
            return ln
        ln.has_inertial = True
        m = inertial.find("mass")
        if m is None:
            warnings.warn(f"URDF {self.file}, {where}: an <inertial> without <mass>: the link is taken as massless",
                          ImplausibleRobotWarning, stacklevel=4)
        ln.mass = 0.0 if m is None else self.attr(m, "value", where, required=True)
        if ln.mass < 0:
            self.fail(where, "mass.value", "mass must be >= 0 kg", ln.mass)
        ln.inertial = self.origin(inertial, where)
        i = inertial.find("inertia")
        if i is not None:
            v = {k: self.attr(i, k, where, required=True) for k in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")}
            ln.inertia = np.array([[v["ixx"], v["ixy"], v["ixz"]], [v["ixy"], v["iyy"], v["iyz"]],
                                   [v["ixz"], v["iyz"], v["izz"]]])
        return ln

    def joint(self, elem):
        name = elem.get("name")
        if not name:
            self.fail("a <joint>", "name", "every joint needs a name", ET.tostring(elem, encoding="unicode")[:80])
        where = f"joint '{name}'"
        kind = elem.get("type")
        if kind not in JOINT_KINDS:
            self.fail(where, "type", f"must be one of {list(JOINT_KINDS)}", kind)
        ends = {}
        for tag in ("parent", "child"):
            e = elem.find(tag)
            if e is None or not e.get("link"):
                self.fail(where, f"{tag}.link", f"a joint needs <{tag} link=...>")
            ends[tag] = e.get("link")
        j = _UJoint(name, kind, ends["parent"], ends["child"], self.origin(elem, where), np.array([1.0, 0.0, 0.0]))
        if kind in ("revolute", "continuous", "prismatic", "planar"):
            ax = elem.find("axis")
            if ax is not None:
                axis = np.array(self.numbers(ax.get("xyz", "1 0 0"), 3, where, "axis.xyz"))
                norm = float(np.linalg.norm(axis))
                if norm < 1e-12:
                    self.fail(where, "axis.xyz", "the axis of a moving joint must not be zero", ax.get("xyz"))
                j.axis = axis / norm
        lim = elem.find("limit")
        if lim is not None:
            lo, hi = self.attr(lim, "lower", where, 0.0), self.attr(lim, "upper", where, 0.0)
            if kind in ("revolute", "prismatic") and not (lo == 0.0 and hi == 0.0):
                if not lo < hi:
                    self.fail(where, "limit.lower", "the lower limit must be below the upper limit",
                              (lim.get("lower"), lim.get("upper")))
                j.lower, j.upper = lo, hi
            vel = self.attr(lim, "velocity", where, 0.0)
            if vel < 0:
                self.fail(where, "limit.velocity", "a velocity limit must be >= 0", lim.get("velocity"))
            j.velocity = vel or None
        dyn = elem.find("dynamics")
        if dyn is not None:
            j.damping = self.attr(dyn, "damping", where, 0.0)
            j.friction = self.attr(dyn, "friction", where, 0.0)
            for key in ("damping", "friction"):
                if getattr(j, key) < 0:
                    self.fail(where, f"dynamics.{key}", "must be >= 0", dyn.get(key))
        mimic = elem.find("mimic")
        if mimic is not None:
            j.mimic = mimic.get("joint") or "?"
        return j


def _xacro_error(path, what):
    """The error for an unexpanded xacro file: ``model.urdf.xacro`` expands to ``model.urdf``, ``arm.xacro`` to
    ``arm.urdf``, and a file named ``arm.urdf`` to ``arm_expanded.urdf`` (not onto itself)."""
    path = Path(path)
    if path.name.lower().endswith(".xacro") and len(path.name) > len(".xacro"):
        out = path.name[:-len(".xacro")]
        out = out if out.lower().endswith(".urdf") else out + ".urdf"
    else:
        out = f"{path.stem}_expanded.urdf"
    return RobotDataError(f"URDF {path}: an unexpanded xacro file ({what}), not a URDF; "
                          + XACRO_HINT.format(name=path.name, out=out))


def _xacro_sign(root):
    """What shows that a parsed file is unexpanded xacro (a xacro element, a ``${...}`` value), or None."""
    for elem in root.iter():
        tag = elem.tag if isinstance(elem.tag, str) else ""
        if tag.startswith("{") and "xacro" in tag[1:tag.find("}")]:
            return f"element <xacro:{tag[tag.find('}') + 1:]}>"
        for key, value in elem.attrib.items():
            if "${" in value or "$(" in value:
                return f"<{tag.rsplit('}', 1)[-1]} {key}={value!r}>, a xacro expression"
    return None


def _parse(path):
    reader = _Reader(path)
    if Path(path).name.lower().endswith(".xacro"):
        raise _xacro_error(path, "its name ends in .xacro")
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        try:
            text = Path(path).read_text(encoding="utf-8", errors="replace")
        except OSError:
            text = ""
        if "unbound prefix" in str(exc) and "xacro:" in text:
            raise _xacro_error(path, "<xacro:...> elements without their namespace") from None
        raise RobotDataError(f"URDF {path}: not valid XML: {exc}") from None
    except OSError as exc:
        raise RobotDataError(f"URDF {path}: cannot be read: {exc}") from None
    sign = _xacro_sign(root)
    if sign is not None:
        raise _xacro_error(path, sign)
    if root.tag != "robot":
        reader.fail("the top element", "tag", "a URDF's top element is <robot>", root.tag)
    links, joints = {}, {}
    for e in root.findall("link"):
        ln = reader.link(e)
        if ln.name in links:
            reader.fail(f"link '{ln.name}'", "name", "two links have this name", ln.name)
        links[ln.name] = ln
    for e in root.findall("joint"):
        j = reader.joint(e)
        if j.name in joints:
            reader.fail(f"joint '{j.name}'", "name", "two joints have this name", j.name)
        for end in ("parent", "child"):
            if getattr(j, end) not in links:
                reader.fail(f"joint '{j.name}'", f"{end}.link", "no link of this name", getattr(j, end))
        joints[j.name] = j
    if not links:
        reader.fail("the robot", "link", "a URDF needs at least one <link>")
    parent_joint = {}
    for j in joints.values():
        if j.child in parent_joint:
            reader.fail(f"link '{j.child}'", "parent", "a link is the child of two joints "
                        f"('{parent_joint[j.child].name}' and '{j.name}'): not a tree", j.child)
        parent_joint[j.child] = j
    roots = [name for name in links if name not in parent_joint]
    if len(roots) != 1:
        reader.fail("the robot", "link", "a URDF tree has exactly one root link (a link that is no joint's "
                    "child)", roots)
    children = {name: [] for name in links}
    for j in joints.values():
        children[j.parent].append(j)
    seen, stack = set(), [roots[0]]
    while stack:
        name = stack.pop()
        seen.add(name)
        stack.extend(j.child for j in children[name] if j.child not in seen)
    if len(seen) != len(links):
        reader.fail("the robot", "joint", "some links are not connected to the root (a cycle?)",
                    sorted(set(links) - seen))
    return reader, root.get("name") or Path(path).stem, links, joints, roots[0], parent_joint, children


# ---------------------------------------------------------------------------------------------
# the chain and its DH rows

def _path(link, root, parent_joint):
    """The joints from the root to ``link``, root first."""
    out = []
    while link != root:
        j = parent_joint[link]
        out.append(j)
        link = j.parent
    return out[::-1]


def _default_tip(reader, links, joints, root, parent_joint, children):
    movable = [j for j in joints.values() if j.type != "fixed"]
    if not movable:
        reader.fail("the robot", "joint", "no movable joint: the URDF describes a rigid body")
    depth = {j.name: len(_path(j.child, root, parent_joint)) for j in movable}
    last = max(movable, key=lambda j: depth[j.name])
    on_path = {j.name for j in _path(last.child, root, parent_joint)}
    if all(j.name in on_path for j in movable):
        return last.child
    leaves = sorted(name for name in links if not children[name]
                    and any(j.type != "fixed" for j in _path(name, root, parent_joint)))
    reader.fail("the robot", "tip", "the tree branches at a movable joint, so the chain's end is not defined: "
                f"pass tip=<link name>, for example one of the leaves {leaves}; the movable joints beyond the "
                "tip and off the chain are locked at zero and their links lumped")


def _common_normal(p1, u1, p2, u2, hint, prefer):
    """Foot on line 1, unit direction (None for coincident axes), foot on line 2 of the common normal.

    Lines are ``p + t u`` with unit ``u``.  The direction points from line 1 to line 2 (so that
    ``a >= 0``); for intersecting lines, where either sign fits, it is the one nearer ``prefer`` (the
    previous x axis: a small theta).  For parallel lines the normal passes through ``hint`` (a point
    on line 1)."""
    c = np.cross(u1, u2)
    s = float(np.linalg.norm(c))
    if s > PARALLEL_TOL:
        w = p1 - p2
        b, d, e = float(u1 @ u2), float(u1 @ w), float(u2 @ w)
        den = s * s                         # = 1 - b^2 for unit vectors, without its cancellation
        t1 = (b * e - d) / den
        t2 = (e - b * d) / den
        o1, o2 = p1 + t1 * u1, p2 + t2 * u2
        x = c / s
        if float(np.linalg.norm(o2 - o1)) > DISTANCE_TOL:
            if float(x @ (o2 - o1)) < 0:
                x = -x
        elif float(x @ prefer) < 0:
            x = -x
        return o1, x, o1 + float(x @ (o2 - o1)) * x
    v = p2 - hint
    v = v - float(v @ u1) * u1
    dist = float(np.linalg.norm(v))
    if dist > DISTANCE_TOL:
        return hint, v / dist, hint + v
    return hint, None, hint


def _perpendicular(u, prefer):
    for x in (prefer, np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])):
        v = x - float(x @ u) * u
        if np.linalg.norm(v) > 1e-6:
            return v / np.linalg.norm(v)
    raise AssertionError("unreachable")


def _frame(origin, z, x):
    z = z / np.linalg.norm(z)
    x = x - float(x @ z) * z
    x = x / np.linalg.norm(x)
    return _T(np.column_stack([x, np.cross(z, x), z]), origin)


def _dh_frames(points, axes, convention):
    """World poses at q = 0 of DH frames 0..n for joint axes ``points[i] + t axes[i]``."""
    n = len(axes)
    feet1, xs, feet2 = [], [], []
    hint = points[0]
    for k in range(n - 1):
        prefer = xs[-1] if xs else np.array([1.0, 0.0, 0.0])
        o1, x, o2 = _common_normal(points[k], axes[k], points[k + 1], axes[k + 1], hint, prefer)
        if x is None:                       # coincident axes: keep the previous x axis
            x = _perpendicular(axes[k], prefer)
        feet1.append(o1)
        xs.append(x)
        feet2.append(o2)
        hint = o2
    last_origin = feet2[-1] if n > 1 else points[0]
    last_x = _perpendicular(axes[-1], xs[-1] if xs else np.array([1.0, 0.0, 0.0]))
    if convention == "modified":
        F = [_frame(feet1[k], axes[k], xs[k]) for k in range(n - 1)] + [_frame(last_origin, axes[-1], last_x)]
        return [F[0]] + F
    S = [_frame(feet2[k], axes[k + 1], xs[k]) for k in range(n - 1)]
    first = _frame(feet1[0], axes[0], xs[0]) if n > 1 else _frame(points[0], axes[0], last_x)
    return [first] + S + [_frame(last_origin, axes[-1], last_x)]


def _lump(parts):
    """Mass, centre of mass and inertia about it of rigid parts ``(m, c, I)`` in one frame."""
    m = sum(p[0] for p in parts)
    if m == 0:
        return 0.0, np.zeros(3), sum((p[2] for p in parts), np.zeros((3, 3)))
    c = sum(p[0] * p[1] for p in parts) / m
    J = np.zeros((3, 3))
    for mj, cj, Ij in parts:
        r = cj - c
        J += Ij + parallel_axis(mj, r)
    return m, c, 0.5 * (J + J.T)


def _warn_missing_inertials(path, links, body, dh_joints):
    """:class:`MissingInertialWarning` for the moving bodies none of whose URDF links has an ``<inertial>``."""
    members = {k: [name for name in links if body[name] == k] for k in range(1, len(dh_joints) + 1)}
    missing = {k: names for k, names in members.items() if not any(links[n].has_inertial for n in names)}
    if not missing:
        return
    listed = "; ".join(f"DH link {k} (joint '{dh_joints[k - 1].name}', URDF link(s) {names})"
                       for k, names in missing.items())
    if len(missing) == len(dh_joints):
        text = (f"URDF {path}: no link on the chain has an <inertial> ({listed}): the robot is massless, its "
                "mass matrix is zero, and forward dynamics and simulation will fail (SingularMassMatrixError); "
                "kinematics works. Give the links <inertial> elements (mass, origin, inertia) for dynamics")
    else:
        text = (f"URDF {path}: {listed} {'has' if len(missing) == 1 else 'have'} no <inertial> and "
                f"{'is' if len(missing) == 1 else 'are'} taken as massless (zero mass and inertia); add an "
                "<inertial> if the link carries mass")
    warnings.warn(text, MissingInertialWarning, stacklevel=3)


def from_urdf(path: str | os.PathLike, tip: str | None = None, convention: str = "modified",
              gravity=DEFAULT_GRAVITY) -> Robot:
    """The serial chain of a URDF from its root link to ``tip`` as a :class:`~course_lib.robot.Robot`.

    Parameters
    ----------
    path : str or path
        The ``.urdf`` file.
    tip : str, optional
        The link at the chain's end, whose frame becomes the tool frame; default the child link of
        the last joint of the single chain of movable joints.
    convention : {"modified", "standard"}
        The DH convention of the rows (:mod:`course_lib.robot`).
    gravity : 3 floats
        Gravity in the URDF root frame [m/s^2], default :data:`DEFAULT_GRAVITY`.

    Returns
    -------
    Robot
        ``base`` is the pose of DH frame 0 in the URDF root frame, ``tool`` the pose of ``tip`` in
        the last DH frame; joint i's variable is the URDF joint's (same sign, same zero, same
        limits).  ``source`` names the file, the chain's joints and the joints locked at zero.

    Raises
    ------
    RobotDataError
        Not a URDF, a bad value, no such tip, a branching tree without ``tip``, a floating,
        planar or mimic joint on the chain; the message names file, link or joint, field, value.
        An unexpanded xacro file: the message gives the command that expands it.

    Warns
    -----
    MissingInertialWarning
        Moving links without an ``<inertial>`` (taken as massless); names them.

    Notes
    -----
    How the DH rows, base, tool and inertias are found: module docstring.
    """
    if convention not in ("modified", "standard"):
        raise ValueError(f'convention must be "modified" or "standard", got {convention!r}')
    path = Path(path)
    if not path.exists():
        raise RobotDataError(f"URDF {path} does not exist")
    if path.is_dir():
        raise RobotDataError(f"URDF {path} is a directory, not a .urdf file")
    reader, name, links, joints, root, parent_joint, children = _parse(path)
    if tip is None:
        tip = _default_tip(reader, links, joints, root, parent_joint, children)
    elif tip not in links:
        reader.fail("the robot", "tip", f"no link of this name; the links are {sorted(links)}", tip)
    chain = _path(tip, root, parent_joint)
    for j in chain:
        if j.type in ("floating", "planar"):
            reader.fail(f"joint '{j.name}'", "type", f"a {j.type} joint on the chain {root} -> {tip} has more "
                        "than one degree of freedom and no DH row; the course's robots have revolute and "
                        "prismatic joints only", j.type)
        if j.mimic is not None:
            reader.fail(f"joint '{j.name}'", "mimic", f"a joint that mimics joint '{j.mimic}' is coupled to it and "
                        f"cannot be an independent DH joint; choose a tip that leaves it off the chain", j.mimic)
    dh_joints = [j for j in chain if j.type in MOVABLE]
    if not dh_joints:
        reader.fail("the robot", "tip", f"no movable joint between the root '{root}' and the tip", tip)

    # poses at q = 0 in the root frame, and the body each URDF link belongs to (0: the base)
    world, body = {root: np.eye(4)}, {root: 0}
    on_chain = {j.name for j in chain}
    index = {j.name: k for k, j in enumerate(dh_joints, start=1)}
    order = [root]
    for name_ in order:
        for j in children[name_]:
            world[j.child] = world[name_] @ j.origin
            body[j.child] = index.get(j.name, body[name_]) if j.name in on_chain else body[name_]
            order.append(j.child)
    locked = [j.name for j in joints.values() if j.type != "fixed" and j.name not in on_chain]

    points = [(world[j.parent] @ j.origin)[:3, 3] for j in dh_joints]
    axes = [(world[j.parent] @ j.origin)[:3, :3] @ j.axis for j in dh_joints]
    frames = _dh_frames(points, axes, convention)
    rows = []
    for k in range(1, len(frames)):
        T = _inv(frames[k - 1]) @ frames[k]
        row = _dh_row(T, convention)
        err = np.max(np.abs(dh_matrix(*row, convention) - T)) / max(1.0, float(np.max(np.abs(T[:3, 3]))))
        if err > DH_CHECK_TOL:      # pragma: no cover - a bug, not bad input
            raise AssertionError(f"URDF {path}: DH row {k} reproduces the frames only to {err:g}")
        rows.append(_snap_row(row))

    parts = {k: [] for k in range(len(dh_joints) + 1)}
    for lname, ln in links.items():
        if ln.mass == 0 and not np.any(ln.inertia):
            continue
        k = body[lname]
        F = frames[k]
        W = world[lname] @ ln.inertial
        R = F[:3, :3].T @ W[:3, :3]
        c = F[:3, :3].T @ (W[:3, 3] - F[:3, 3])
        parts[k].append((ln.mass, c, R @ ln.inertia @ R.T, lname))

    _warn_missing_inertials(path, links, body, dh_joints)
    out = []
    for k, (j, (a, alpha, d, theta)) in enumerate(zip(dh_joints, rows), start=1):
        m, c, J = _lump([p[:3] for p in parts[k]])
        members = [p[3] for p in parts[k]]
        kw = {}
        try:
            check_inertia(J)
        except RobotDataError as exc:
            kw["accept_unphysical"] = (f"URDF {path.name}: the inertia of link(s) {members} as given in the "
                                       f"file fails the physical checks ({exc}); kept as given")
            warnings.warn(f"URDF {path}: DH link {k} (link(s) {members}): {kw['accept_unphysical']}",
                          ImplausibleRobotWarning, stacklevel=2)
        if m == 0 and np.any(J):
            kw["massless_inertia"] = f"URDF {path.name}: link(s) {members} have an inertia but no mass"
            warnings.warn(f"URDF {path}: DH link {k}: {kw['massless_inertia']}", ImplausibleRobotWarning,
                          stacklevel=2)
        try:
            out.append(Link(a=a, alpha=alpha, d=d, theta=theta, mass=m, com=tuple(c), inertia=tuple(map(tuple, J)),
                            q_limits=None if j.lower is None else (j.lower, j.upper), qd_max=j.velocity,
                            type="prismatic" if j.type == "prismatic" else "revolute", viscous=j.damping,
                            coulomb=j.friction, _file=str(path), _index=k, **kw))
        except RobotDataError as exc:
            raise RobotDataError(f"URDF {path}, joint '{j.name}' (DH link {k}, URDF link(s) {members}): {exc}",
                                 [f"joint '{j.name}': {e}" for e in exc.errors]) from None

    source = (f"URDF file {path.name} (robot '{name}'), chain {root} -> {tip}: DH links 1-{len(dh_joints)} "
              f"are joints {', '.join(j.name for j in dh_joints)}; {convention} DH by course_lib.urdf.from_urdf")
    if locked:
        source += f"; locked at zero, their links lumped: {', '.join(locked)}"
    return Robot(name=name, source=source, convention=convention, gravity=tuple(gravity), links=tuple(out),
                 file=str(path), base=_snap(frames[0]), tool=_snap(_inv(frames[-1]) @ world[tip]))


# ---------------------------------------------------------------------------------------------
# writing

def _split(ln, convention):
    """The constant transforms before and after the joint motion of a link (kinematics.Packed)."""
    if convention == "standard":
        return np.eye(4), dh_matrix(ln.a, ln.alpha, ln.d, ln.theta, "standard")
    return dh_matrix(ln.a, ln.alpha, 0.0, 0.0, "modified"), dh_matrix(0.0, 0.0, ln.d, ln.theta, "modified")


def _origin(T) -> str:
    T = np.array(_snap(T))
    xyz = " ".join(repr(float(v) + 0.0) for v in T[:3, 3])
    rpy = " ".join(repr(float(v) + 0.0) for v in rpy_angles(T[:3, :3]))
    return f'<origin xyz="{xyz}" rpy="{rpy}"/>'


def _xml_text(s: str) -> str:
    return s.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;").replace('"', "&quot;")


def to_urdf(robot: Robot) -> str:
    """The robot as URDF text: links ``base_link``, ``link1`` .. ``linkN``, ``tool``; joints ``joint1`` ..

    ``base_link`` is the base (world) frame; ``joint1``'s origin holds ``robot.base``; the fixed
    joint ``tool_joint`` holds ``robot.tool``.  Link i's frame is joint i's frame after its motion;
    its inertial (mass, centre of mass, inertia about it, rpy = 0) is in that frame.  A revolute
    joint without ``q_limits`` is ``continuous``; a prismatic one gets ``lower = upper = 0`` (URDF
    requires a limit; :func:`from_urdf` reads that as "not given").  ``viscous`` and a symmetric
    ``coulomb`` are ``<dynamics damping friction>``.  URDF has no field for ``armature`` or an
    asymmetric Coulomb pair: they are written as XML comments and a warning says so.  Gravity is
    not part of a URDF.
    """
    lines = ['<?xml version="1.0"?>', f'<robot name="{_xml_text(robot.name)}">',
             f"  <!-- written by course_lib.urdf.to_urdf; {robot.convention} DH robot; source: "
             f"{_xml_text(robot.source).replace('--', '- -')} -->",
             '  <link name="base_link"/>']
    lost = []
    prev_post = np.array(robot.base, dtype=float)
    for k, ln in enumerate(robot.links, start=1):
        pre, post = _split(ln, robot.convention)
        kind = "prismatic" if ln.prismatic else ("revolute" if ln.q_limits is not None else "continuous")
        lines.append(f'  <joint name="joint{k}" type="{kind}">')
        lines.append(f'    <parent link="{"base_link" if k == 1 else f"link{k - 1}"}"/>')
        lines.append(f'    <child link="link{k}"/>')
        lines.append(f"    {_origin(prev_post @ pre)}")
        lines.append('    <axis xyz="0 0 1"/>')
        vel = repr(float(ln.qd_max)) if ln.qd_max is not None else "0"
        if kind != "continuous" or ln.qd_max is not None:
            lo, hi = ln.q_limits if ln.q_limits is not None else (0.0, 0.0)
            lines.append(f'    <limit effort="0" lower="{lo!r}" upper="{hi!r}" velocity="{vel}"/>')
        pos, neg = ln.coulomb
        if ln.viscous or pos or neg:
            friction = pos if neg == -pos else 0.5 * (pos - neg)
            lines.append(f'    <dynamics damping="{ln.viscous!r}" friction="{friction!r}"/>')
            if neg != -pos:
                lines.append(f"    <!-- coulomb = [{pos!r}, {neg!r}] N m (asymmetric; friction above is the mean "
                             "magnitude) -->")
                lost.append(f"link {k} coulomb {list(ln.coulomb)}")
        if ln.armature:
            lines.append(f"    <!-- armature = {ln.armature!r} (reflected rotor inertia, joint side) -->")
            lost.append(f"link {k} armature {ln.armature!r}")
        lines.append("  </joint>")
        R, p = post[:3, :3], post[:3, 3]
        c = p + R @ np.asarray(ln.com)
        J = R @ np.asarray(ln.inertia) @ R.T
        lines.append(f'  <link name="link{k}">')
        lines.append("    <inertial>")
        lines.append(f'      <origin xyz="{" ".join(repr(float(v)) for v in c)}" rpy="0 0 0"/>')
        lines.append(f'      <mass value="{float(ln.mass)!r}"/>')
        lines.append('      <inertia ' + " ".join(f'{key}="{float(J[r, s])!r}"' for key, r, s in
                                                  (("ixx", 0, 0), ("ixy", 0, 1), ("ixz", 0, 2), ("iyy", 1, 1),
                                                   ("iyz", 1, 2), ("izz", 2, 2))) + "/>")
        lines.append("    </inertial>")
        lines.append("  </link>")
        prev_post = post
    lines += ['  <joint name="tool_joint" type="fixed">', f'    <parent link="link{robot.n}"/>',
              '    <child link="tool"/>', f"    {_origin(prev_post @ np.array(robot.tool, dtype=float))}",
              "  </joint>", '  <link name="tool"/>', "</robot>", ""]
    if lost:
        warnings.warn(f"to_urdf({robot.name!r}): URDF has no field for {'; '.join(lost)}: written as XML comments "
                      "only, so a URDF reader will not see them", UserWarning, stacklevel=2)
    return "\n".join(lines)

