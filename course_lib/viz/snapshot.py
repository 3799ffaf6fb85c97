"""A still image of a viewer's scene: the same solids in the same frames, drawn by matplotlib as a PNG.

The live meshcat page needs its kernel; a notebook saved and reopened later (or
exported to HTML) shows this snapshot instead.  The drawing is a perspective view
from the viewer's camera (:func:`course_lib.viz.geometry.camera_view`): every
cylinder a thick line, every sphere a disc, nearest last.  Only matplotlib's Agg
canvas is used (no pyplot), so the notebook's own figures are not touched.

Examples
--------
>>> import numpy as np
>>> from course_lib import load_robot, kinematics
>>> robot = load_robot("planar_2r")
>>> png = snapshot_png(robot, kinematics.link_frames(robot, np.zeros(2)))
>>> png[:8] == b"\\x89PNG\\r\\n\\x1a\\n" and len(png) < 200_000
True
"""
from __future__ import annotations

import io

import numpy as np

from .geometry import FOV_DEG, Item, camera_view, gravity_up_rotation, project, scene_items

__all__ = ["snapshot_png", "project", "still_spec", "png_from_spec"]

#: Background of the snapshot (meshcat's sky blue, top of its gradient).
BACKGROUND = "#87cefa"


def _hex(color: int) -> str:
    return f"#{int(color):06x}"


def snapshot_png(robot, frames_T: np.ndarray, items=None, view=None, size=(640, 400), title=None) -> bytes:
    """PNG bytes of the arm at the link frames ``frames_T`` (shape (n+1, 4, 4), ``T_0_k``).

    Parameters
    ----------
    robot : Robot
    frames_T : ndarray, shape (n+1, 4, 4)
    items : list of scene items, optional
        What to draw (default :func:`course_lib.viz.geometry.scene_items`).
    view : (target, offset), optional
        The camera (default :func:`course_lib.viz.geometry.camera_view` of this pose).
    size : (width, height)
        Pixels.
    title : str, optional
        A line written in the top-left corner.
    """
    frames_T = np.asarray(frames_T, dtype=float)
    if frames_T.shape != (robot.n + 1, 4, 4) or not np.all(np.isfinite(frames_T)):
        raise ValueError(f"frames_T must be {robot.n + 1} finite 4x4 transforms, got shape {frames_T.shape}")
    items = scene_items(robot) if items is None else items
    view = camera_view(robot, frames_T) if view is None else view
    return _draw(items, frames_T, gravity_up_rotation(robot), view, size, title)


def still_spec(robot, frames_T: np.ndarray, items, view, size=(640, 400), title=None) -> dict:
    """What :func:`snapshot_png` draws, as plain JSON data: :func:`png_from_spec` draws the same PNG from it
    without the robot (the notebook server does, when it saves a notebook: :mod:`course_lib.viz.saving`)."""
    return {"items": [{"frame": it.frame, "name": it.name, "kind": it.kind, "size": [float(v) for v in it.size],
                       "color": int(it.color), "pose": np.asarray(it.pose, float).tolist()} for it in items],
            "frames_T": np.asarray(frames_T, float).tolist(), "R": gravity_up_rotation(robot).tolist(),
            "view": [np.asarray(v, float).tolist() for v in view], "size": [int(size[0]), int(size[1])],
            "title": None if title is None else str(title)}


def png_from_spec(spec: dict, source: str = "the still's data") -> bytes:
    """The PNG of a :func:`still_spec`; a malformed one raises ValueError naming ``source`` and the field."""
    def field(name, shape=None):
        try:
            value = spec[name]
            if shape is None:
                return value
            array = np.asarray(value, dtype=float)
        except (KeyError, TypeError, ValueError):
            raise ValueError(f"{source}: field {name!r} is missing or not numbers") from None
        if (shape and array.shape[-len(shape):] != shape) or not np.all(np.isfinite(array)):
            raise ValueError(f"{source}: field {name!r} must be finite numbers of shape (..., "
                             f"{', '.join(map(str, shape))}), got shape {array.shape}")
        return array

    frames_T, R = field("frames_T", (4, 4)), field("R", (3, 3))
    target, offset = field("view", (3,))
    size = tuple(int(v) for v in field("size", (2,)))
    if not all(16 <= v <= 4096 for v in size):
        raise ValueError(f"{source}: field 'size' must be 16..4096 pixels each, got {list(size)}")
    try:
        items = [Item(int(d["frame"]), str(d["name"]), str(d["kind"]), tuple(float(v) for v in d["size"]),
                      int(d["color"]), np.asarray(d["pose"], float).reshape(4, 4)) for d in field("items")]
    except (KeyError, TypeError, ValueError):
        raise ValueError(f"{source}: field 'items' holds a malformed item") from None
    if any(not 0 <= it.frame < len(frames_T) for it in items):
        raise ValueError(f"{source}: field 'items' names a frame outside 0..{len(frames_T) - 1}")
    title = field("title")
    return _draw(items, frames_T, R, (target, offset), size, None if title is None else str(title))


def _draw(items, frames_T, R, view, size, title) -> bytes:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    target, offset = view
    w, h = size
    dpi = 100
    fig = Figure(figsize=(w / dpi, h / dpi), dpi=dpi, facecolor=BACKGROUND)
    FigureCanvasAgg(fig)
    ax = fig.add_axes((0, 0, 1, 1))
    ax.set_facecolor(BACKGROUND)
    aspect = w / h
    ax.set_xlim(-aspect, aspect)
    ax.set_ylim(-1, 1)
    ax.set_axis_off()
    pt_per_unit = 0.5 * h * 72.0 / dpi           # points per half-height unit of the image
    # the ground grid (z = 0, 10 cm lines, meshcat draws one too)
    g = np.arange(-1.0, 1.0001, 0.1)
    for v in g:
        for a, b in (([v, -1, 0], [v, 1, 0]), ([-1, v, 0], [1, v, 0])):
            xy, depth = project(np.array([a, b], float), target, offset)
            if np.all(depth > 0):
                ax.plot(xy[:, 0], xy[:, 1], color="#6f9fbf", lw=0.5, zorder=0)
    shapes = []
    for it in items:
        W = frames_T[it.frame] @ it.pose
        centre = R @ W[:3, 3]
        if it.kind == "cylinder":
            half = 0.5 * it.size[0] * (R @ W[:3, 1])
            pts = np.array([centre - half, centre + half])
            radius = it.size[1]
        else:
            pts = centre[None, :]
            radius = it.size[0] if it.kind == "sphere" else 0.5 * it.size[0]
        xy, depth = project(pts, target, offset)
        if np.any(depth <= 0):
            continue
        width_pt = 2 * radius / (float(depth.mean()) * np.tan(np.radians(FOV_DEG) / 2)) * pt_per_unit
        shapes.append((float(depth.mean()), it.kind, xy, max(width_pt, 0.5), _hex(it.color)))
    for z, (depth, kind, xy, width_pt, color) in enumerate(sorted(shapes, key=lambda s: -s[0])):
        if kind == "cylinder":
            ax.plot(xy[:, 0], xy[:, 1], color=color, lw=width_pt, solid_capstyle="butt", zorder=1 + z)
        else:
            ax.scatter(xy[:, 0], xy[:, 1], s=width_pt ** 2, color=color, marker="o" if kind == "sphere" else "s",
                       zorder=1 + z, linewidths=0)
    if title:
        ax.text(-aspect + 0.03, 0.95, title, va="top", ha="left", fontsize=9, color="#10203a", zorder=10_000)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, facecolor=BACKGROUND)
    return buf.getvalue()
