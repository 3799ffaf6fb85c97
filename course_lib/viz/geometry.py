"""Scene geometry of a robot arm: what the viewer draws, each piece fixed to a DH frame.

Pure numpy (no meshcat): the same items are sent to meshcat by
:mod:`course_lib.viz.display` and drawn by matplotlib in the snapshot
(:mod:`course_lib.viz.snapshot`).

What is drawn (every length scales with the arm's size, :func:`arm_scale`):

* a cylinder along every revolute joint's axis (orange), fixed to the link before the joint;
* the links as solids along the DH common normals: frame ``i-1``'s origin to
  the joint origin (the modified convention's ``a_{i-1}``), then along the joint
  axis by ``d_i``, then along ``x_i`` by ``a_i`` to frame ``i``'s origin
  (standard convention, Son 1993 eq 2.2); a zero length draws nothing;
* a prismatic joint as a rail (orange) fixed to link ``i-1`` along the joint axis, from the
  joint origin over the whole travel ``d_i + q`` for q in ``q_limits`` (without limits:
  ``0 .. arm_scale / 2``), and a carriage (an orange box) fixed to link ``i`` that slides on it,
  where link ``i`` continues along ``x_i``: the drawn offset is ``d_i + q_i``, not ``d_i``;
* optionally the frame triads (x red, y green, z blue) of frames 0..n and of the
  tool frame, the centres of mass (yellow spheres, volume proportional to the mass)
  and a payload (a purple cube at its point in the last frame);
* a grey base disc at the base (world) origin, with a grey post from it to DH frame 0 when
  ``robot.base`` moves frame 0 away, and a red sphere at the tool frame's origin (the last
  frame composed with ``robot.tool``, where :func:`course_lib.kinematics.forward_kinematics`
  puts it), with a post from the last frame's origin when the tool is offset.

Frame 0's node is placed at ``robot.base`` (entry 0 of :func:`course_lib.kinematics.link_frames`);
what is fixed to the world (the disc, the post) is drawn in frame 0 with the constant pose
``base^-1``, so every item still belongs to one frame.

Examples
--------
>>> from course_lib import load_robot
>>> items = scene_items(load_robot("planar_2r"))
>>> sorted({it.kind for it in items})
['cylinder', 'sphere']
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["COLORS", "Item", "arm_scale", "prismatic_travel", "gravity_up_rotation", "align_y", "scene_items",
           "camera_view", "follow_view", "view_fill", "project", "world_points", "pose"]

#: Colours (0xRRGGBB) of the scene.
COLORS = {"joint": 0xFF8C00, "link": (0x4682B4, 0x2E8B57), "base": 0x808080, "tool": 0xD62728,
          "com": 0xFFD700, "payload": 0x8E44AD, "x": 0xE41A1C, "y": 0x4DAF4A, "z": 0x377EB8}
#: The direction the camera looks from (world frame, gravity down -z), before scaling.
VIEW_FROM = np.array([1.1, -1.1, 0.8])
#: meshcat's camera: vertical field of view [deg].
FOV_DEG = 75.0
#: Width over height of a viewer's box in a notebook (:meth:`course_lib.viz.Viewer.html`).
ASPECT = 1.6
#: A camera keeps its place while the arm stays inside this fraction of the view's half-height and half-width
#: and spans at least :data:`FOLLOW_MIN_FILL` of its height (or of its width); otherwise it is framed again.
FOLLOW_MARGIN = 0.97
FOLLOW_MIN_FILL = 0.5


def arm_scale(robot) -> float:
    """Characteristic length of an arm [m]: the sum of its DH lengths ``|a_i| + |d_i|`` (1 m if zero),
    a prismatic joint adding its largest ``|q|`` within ``q_limits``.

    Every drawn size is a multiple of it (link radius ``0.035 * arm_scale``).
    """
    length = sum(abs(ln.a) + abs(ln.d) + (max(abs(v) for v in ln.q_limits) if ln.prismatic and ln.q_limits else 0.0)
                 for ln in robot.links)
    return length if length > 0 else 1.0


def prismatic_travel(robot, i: int, scale: float | None = None) -> tuple[float, float]:
    """The span ``(s0, s1)`` [m] along prismatic joint ``i``'s axis (0-based) from its joint origin that
    its rail covers: the joint origin (0) and every offset ``d_i + q`` with q in ``q_limits``
    (``0 .. arm_scale / 2`` when the link has no limits)."""
    ln = robot.links[i]
    lo, hi = ln.q_limits if ln.q_limits is not None else (0.0, 0.5 * (arm_scale(robot) if scale is None else scale))
    return min(0.0, ln.d + lo), max(0.0, ln.d + hi)


def gravity_up_rotation(robot) -> np.ndarray:
    """The rotation (3x3) applied to the whole drawing so that the robot's gravity points down (-z).

    Identity for arms with gravity along -z0 (PUMA 600, IRB 140) or without
    gravity; the planar arm (gravity along -y0) is turned upright.
    """
    g = np.asarray(robot.gravity, dtype=float)
    if not np.any(g):
        return np.eye(3)
    return align_y([0.0, 0.0, 1.0], start=-g)


def align_y(u, start=(0.0, 1.0, 0.0)) -> np.ndarray:
    """The smallest rotation (3x3) taking ``start`` (default +y, the axis of a meshcat cylinder) to u."""
    y = np.asarray(start, dtype=float) / np.linalg.norm(start)
    u = np.asarray(u, dtype=float) / np.linalg.norm(u)
    v = np.cross(y, u)
    c = float(np.dot(y, u))
    if np.linalg.norm(v) < 1e-12:
        if c > 0:
            return np.eye(3)
        w = np.eye(3)[np.argmin(np.abs(y))]        # any axis perpendicular to y: turn half a turn about it
        w = w - np.dot(w, y) * y
        w /= np.linalg.norm(w)
        return 2.0 * np.outer(w, w) - np.eye(3)
    K = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + K + K @ K * ((1.0 - c) / float(v @ v))   # = 1 / (1 + c), without its cancellation near -1


def pose(R=None, p=(0.0, 0.0, 0.0)) -> np.ndarray:
    """The 4x4 transform of rotation ``R`` (identity if None) and origin ``p`` [m]."""
    T = np.eye(4)
    if R is not None:
        T[:3, :3] = R
    T[:3, 3] = p
    return T


@dataclass(frozen=True)
class Item:
    """One drawn solid: a ``kind`` of ``size`` and ``color`` at ``pose`` in frame ``frame``."""

    frame: int          # node index k: drawn in DH frame k (0: frame 0, placed at robot.base)
    name: str           # node name below the frame
    kind: str           # "cylinder", "sphere", "box"
    size: tuple         # cylinder (height, radius); sphere (radius,); box (lx, ly, lz)
    color: int
    pose: np.ndarray    # 4x4 in frame k


def _segment(frame, name, p0, p1, radius, color):
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    length = float(np.linalg.norm(p1 - p0))
    if length < 1e-9:
        return []
    return [Item(frame, name, "cylinder", (length, radius), color, pose(align_y(p1 - p0), (p0 + p1) / 2))]


def scene_items(robot, frames: bool = True, com: bool = True, payload=None) -> list[Item]:
    """Everything drawn for a robot, each item in the frame it is fixed to.

    Parameters
    ----------
    robot : Robot
    frames : bool
        Draw the triads of frames 0..n.
    com : bool
        Draw a sphere at every link's centre of mass (massless links: none).
    payload : (mass, point) or None
        A payload of ``mass`` [kg] at ``point`` in the last frame [m] (point
        None: the last link's centre of mass, as :meth:`Robot.with_payload`).

    Returns
    -------
    list of items with ``frame``, ``name``, ``kind``, ``size``, ``color``, ``pose``.
    """
    from ..kinematics import packed

    P = packed(robot)
    L = arm_scale(robot)
    r = 0.035 * L
    base = np.array(robot.base, dtype=float)
    world = pose(P.R_base.T, -P.R_base.T @ P.p_base)          # the base (world) frame seen from DH frame 0
    disc = world @ pose(align_y([0.0, 0.0, 1.0]), (0.0, 0.0, -0.25 * r))
    items: list[Item] = [Item(0, "base", "cylinder", (0.5 * r, 3.0 * r), COLORS["base"], disc)]
    if not np.array_equal(base, np.eye(4)):                     # world origin -> DH frame 0, fixed to the world
        items += _segment(0, "base_post", world[:3, 3], np.zeros(3), r, COLORS["base"])
    for i, ln in enumerate(robot.links):
        color = COLORS["link"][i % 2]
        axis_prev = P.R_pre[i][:, 2]
        # frame i-1 origin -> joint origin (modified DH: a_{i-1} along x_{i-1}), fixed to link i-1
        items += _segment(i, f"link{i + 1}_a", np.zeros(3), P.p_pre[i], r, COLORS["link"][(i + 1) % 2])
        # the point of link i on the joint axis, d (+ q for a prismatic joint) from the joint origin
        corner = P.p_joint[i] + ln.d * P.axis[i]
        if ln.prismatic:
            s0, s1 = prismatic_travel(robot, i, L)
            items += _segment(i, f"rail{i + 1}", P.p_pre[i] + s0 * axis_prev, P.p_pre[i] + s1 * axis_prev,
                              0.8 * r, COLORS["joint"])
            items.append(Item(i + 1, f"joint{i + 1}", "box", (2.6 * r, 3.0 * r, 2.6 * r), COLORS["joint"],
                              pose(align_y(P.axis[i]), corner)))
        else:
            items.append(Item(i, f"joint{i + 1}", "cylinder", (4.0 * r, 1.4 * r), COLORS["joint"],
                              pose(align_y(axis_prev), P.p_pre[i])))
            # joint origin -> along the joint axis by d, fixed to link i
            items += _segment(i + 1, f"link{i + 1}_d", P.p_joint[i], corner, r, color)
        items += _segment(i + 1, f"link{i + 1}", corner, np.zeros(3), r, color)   # along x_i by a_i to frame i
    n = robot.n
    tool = np.array(robot.tool, dtype=float)
    items += _segment(n, "tool_post", np.zeros(3), tool[:3, 3], 0.6 * r, COLORS["link"][(n - 1) % 2])
    items.append(Item(n, "origin", "sphere", (1.3 * r,), COLORS["tool"], pose(p=tool[:3, 3])))
    if frames:
        h = 3.0 * r
        for k in range(n + 1):
            for j, axis in enumerate("xyz"):
                e = np.zeros(3)
                e[j] = h
                items += _segment(k, f"triad_{axis}", np.zeros(3), e, 0.12 * r, COLORS[axis])
        if not np.array_equal(tool, np.eye(4)):
            for j, axis in enumerate("xyz"):
                items += _segment(n, f"tool_triad_{axis}", tool[:3, 3], tool[:3, 3] + 0.8 * h * tool[:3, j],
                                  0.12 * r, COLORS[axis])
    if com:
        masses = P.mass
        mmax = float(masses.max()) if masses.size and masses.max() > 0 else 1.0
        for i in range(n):
            if masses[i] > 0:
                radius = max(0.5, 1.4 * (masses[i] / mmax) ** (1 / 3)) * r
                items.append(Item(i + 1, "com", "sphere", (radius,), COLORS["com"], pose(p=P.com[i])))
    if payload is not None:
        mass, point = _check_payload(robot, payload)
        side = 2.5 * r * max(0.4, min(1.5, (mass / max(float(P.mass.sum()), 1e-12) * 20) ** (1 / 3)))
        items.append(Item(n, "payload", "box", (side, side, side), COLORS["payload"], pose(p=point)))
    return items


def _check_payload(robot, payload):
    try:
        mass, point = payload
    except (TypeError, ValueError):
        raise ValueError(f"payload must be (mass [kg], point [m] in the last frame or None), got {payload!r}") from None
    mass = float(mass)
    if not np.isfinite(mass) or mass < 0:
        raise ValueError(f"payload mass must be a finite number >= 0 kg, got {mass!r}")
    p = np.asarray(robot.links[-1].com if point is None else point, dtype=float)
    if p.shape != (3,) or not np.all(np.isfinite(p)):
        raise ValueError(f"payload point must be 3 finite numbers [m] in the last frame, got {point!r}")
    return mass, p


def world_points(robot, frames_T: np.ndarray, items=None) -> np.ndarray:
    """World coordinates (gravity down -z) of every item's centre and both ends of every cylinder, shape (M, 3).

    ``frames_T`` is one pose's link frames, shape (n+1, 4, 4), or several poses', shape (F, n+1, 4, 4).
    """
    frames_T = np.asarray(frames_T, dtype=float)
    if frames_T.ndim == 4:
        return np.vstack([world_points(robot, T, items) for T in frames_T])
    R = gravity_up_rotation(robot)
    items = scene_items(robot) if items is None else items
    pts = []
    for it in items:
        W = frames_T[it.frame] @ it.pose
        if it.kind == "cylinder":
            half = 0.5 * it.size[0] * W[:3, 1]
            pts += [W[:3, 3] - half, W[:3, 3] + half]
        else:
            pts.append(W[:3, 3])
    return np.asarray(pts) @ R.T


def project(points: np.ndarray, target: np.ndarray, offset: np.ndarray):
    """Perspective projection of world points seen from ``target + offset`` looking at ``target``.

    Returns
    -------
    xy : ndarray, shape (M, 2)
        Image coordinates in units of the half-height of the view (``y`` up).
    depth : ndarray, shape (M,)
        Distance along the viewing direction [m] (larger is farther).
    """
    eye = np.asarray(target, float) + np.asarray(offset, float)
    forward = -np.asarray(offset, float) / np.linalg.norm(offset)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    rel = np.asarray(points, float) - eye
    depth = rel @ forward
    scale = 1.0 / (np.maximum(depth, 1e-6) * np.tan(np.radians(FOV_DEG) / 2))
    return np.column_stack([(rel @ right) * scale, (rel @ up) * scale]), depth


def view_fill(robot, frames_T: np.ndarray, view, items=None):
    """How the arm at the link frames ``frames_T`` (n+1, 4, 4) sits in the camera ``view = (target, offset)``.

    Returns
    -------
    height, width : float
        The fractions of the view's height and width the arm spans (the box is :data:`ASPECT` times wider than high).
    inside : bool
        Every drawn point is in front of the camera and within :data:`FOLLOW_MARGIN` of the view's edges.
    """
    xy, depth = project(world_points(robot, frames_T, items), *view)
    height, width = float(np.ptp(xy[:, 1])) / 2, float(np.ptp(xy[:, 0])) / 2 / ASPECT
    inside = bool(np.all(depth > 0) and np.all(np.abs(xy[:, 1]) <= FOLLOW_MARGIN)
                  and np.all(np.abs(xy[:, 0]) <= FOLLOW_MARGIN * ASPECT))
    return height, width, inside


def follow_view(robot, frames_T: np.ndarray, view, items=None, fill: float = 0.75):
    """The camera that follows the arm: ``view`` itself while the arm at ``frames_T`` stays wholly in it and spans
    at least :data:`FOLLOW_MIN_FILL` of its height or width, else :func:`camera_view` of this pose.

    The camera stands still while the arm moves inside the picture (the arm's own motion is what the student
    sees, against a still base and ground), and is framed again on the pose only when the arm would leave
    the picture or shrink under half of it.  ``view`` None: :func:`camera_view`.
    """
    if view is not None:
        height, width, inside = view_fill(robot, frames_T, view, items)
        if inside and max(height, width) >= FOLLOW_MIN_FILL:
            return view
    return camera_view(robot, frames_T, fill=fill, items=items)


def camera_view(robot, frames_T: np.ndarray, fill: float = 0.75, items=None):
    """Where the camera looks at and from so that the arm fills ``fill`` of the view's height.

    ``frames_T``: the link frames of one pose (n+1, 4, 4) or of several (F, n+1, 4, 4), all in view;
    ``items``: what is drawn (default :func:`scene_items`).

    The camera looks at the centre of the arm's bounding box (world frame, gravity
    down) from the direction :data:`VIEW_FROM`, at the distance where the arm's
    height spans ``fill`` of meshcat's vertical field of view (:data:`FOV_DEG`),
    or farther where its width would leave a view :data:`ASPECT` times wider than high.
    The distance is the arm's own size, so a small arm and a large one fill the view alike.

    Returns
    -------
    target, offset : ndarray, shape (3,)
        The point looked at [m] and the camera's position relative to it [m].
    """
    if not 0 < fill <= 1:
        raise ValueError(f"fill must be in (0, 1], got {fill!r}")
    pts = world_points(robot, frames_T, items)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    target = 0.5 * (lo + hi)
    d = VIEW_FROM / np.linalg.norm(VIEW_FROM)
    right = np.cross(-d, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, -d)
    tan = np.tan(np.radians(FOV_DEG) / 2)

    def extent(target, distance):
        rel = pts - (target + distance * d)
        depth = -(rel @ d)
        x, y = (rel @ right) / (depth * tan), (rel @ up) / (depth * tan)
        return x, y, max(np.ptp(y) / 2 / fill, np.ptp(x) / 2 / (0.95 * ASPECT))

    size = float(np.max(np.linalg.norm(pts - target, axis=1))) + 1e-3
    distance = 4.0 * size
    for _ in range(25):  # perspective: the distance where the arm fills the view, then centre it (damped)
        near = float(np.max((pts - target) @ d)) + 0.4 * size   # the camera keeps away from every point
        lo, hi = near, near + 40.0 * size
        for _ in range(24):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if extent(target, mid)[2] > 1.0 else (lo, mid)
        distance = hi
        x, y, _ = extent(target, distance)
        shift = 0.5 * (y.max() + y.min()) * up + 0.5 * (x.max() + x.min()) * right
        if np.max(np.abs(shift)) < 1e-3:
            break
        target = target + 0.6 * shift * distance * tan
    x, y, _ = extent(target, distance)
    while np.max(np.abs(y)) > FOLLOW_MARGIN or np.max(np.abs(x)) > 0.95 * ASPECT:   # centring left it short
        distance *= 1.05
        x, y, _ = extent(target, distance)
    return target, distance * d
