"""3-D viewer of a robot arm: a meshcat scene built from the Denavit-Hartenberg geometry.

The only module of ``course_lib`` that uses meshcat, and it imports meshcat
lazily (inside functions), so ``import course_lib.viz`` is cheap and works
without it.

What is drawn (every length scales with the arm's size, :func:`arm_scale`):

* a cylinder along every joint axis (orange), fixed to the link before the joint;
* the links as solids along the DH common normals: frame ``i-1``'s origin to
  the joint origin (the modified convention's ``a_{i-1}``), then along the joint
  axis by ``d_i``, then along ``x_i`` by ``a_i`` to frame ``i``'s origin
  (standard convention, Son 1993 eq 2.2); a zero length draws nothing;
* optionally the frame triads (x red, y green, z blue) of frames 0..n, the
  centres of mass (yellow spheres, volume proportional to the mass) and a
  payload (a purple cube at its point in the last frame);
* a grey base disc under frame 0 and a red sphere at the last frame's origin.

Every frame ``k`` is a node ``<name>/frame<k>`` whose transform is ``T_0_k``
(:func:`course_lib.kinematics.link_frames`); :meth:`Viewer.show` sets them.  The
node ``<name>`` itself turns the drawing so that gravity points down the
screen (:func:`gravity_up_rotation`: identity for the arms whose gravity is
along -z0; the planar arm, with gravity along -y0, stands upright).

Live and static viewing
-----------------------
A *live* viewer talks to one meshcat server per kernel (started lazily by
:func:`start_server`, run by :mod:`course_lib.meshcat_server`: bound to
127.0.0.1, output discarded, exits with its kernel).  Every viewer also keeps
its own copy of the scene, so :meth:`Viewer.export_html` writes a standalone
HTML file (the meshcat JavaScript inlined from the installed package, no
network) whether or not a server runs.  Where a browser cannot reach the
kernel's 127.0.0.1 (JupyterHub, Binder: :func:`viewer_mode`), or when the
server cannot start, viewers are *static*: :meth:`Viewer.display` shows the
exported HTML in an IFrame.  Nothing here ever waits for a browser.

Environment variables: ``COURSE_LIB_VIEWER`` = ``live`` or ``static`` forces a
mode; ``COURSE_LIB_MESHCAT_PORT`` fixes the web port (default: a free one);
``COURSE_LIB_VIEWER_TIMEOUT`` is the seconds to wait for the server's answer
(default 5) before a viewer gives up on it and goes static.

Examples
--------
>>> from course_lib import load_robot
>>> viewer = Viewer(load_robot("planar_2r"), live=False)
>>> viewer.show([0.0, 0.5])
>>> sorted(p for p in viewer.scene_paths() if p.endswith("frame2/origin"))
['/meshcat/robot/frame2/origin']
"""
from __future__ import annotations

import base64
import html
import os
import re
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .kinematics import as_batch, link_frames, pack_robot
from .meshcat_server import (_OPEN_VIEWERS, ViewerError, ViewerServer, _connection, _connection_if_running, _note,
                             current_server, start_server, stop_server)

__all__ = [
    "Viewer", "ViewerServer", "ViewerError", "export_html", "play", "start_server", "stop_server",
    "current_server", "viewer_mode", "arm_scale", "gravity_up_rotation", "scene_items", "HUB_ENV_VARS",
]

#: Environment variables whose presence means the browser is not on the kernel's machine.
HUB_ENV_VARS = ("JUPYTERHUB_SERVICE_PREFIX", "JUPYTERHUB_API_URL", "BINDER_SERVICE_HOST", "BINDER_LAUNCH_HOST",
                "BINDER_REPO_URL")
#: Colours (0xRRGGBB) of the scene.
COLORS = {"joint": 0xFF8C00, "link": (0x4682B4, 0x2E8B57), "base": 0x808080, "tool": 0xD62728,
          "com": 0xFFD700, "payload": 0x8E44AD, "x": 0xE41A1C, "y": 0x4DAF4A, "z": 0x377EB8}


def viewer_mode() -> str:
    """``"live"`` or ``"static"``: how viewers show their scene here.

    ``COURSE_LIB_VIEWER`` (``live`` / ``static``) decides when set; otherwise a
    JupyterHub or Binder session (any of :data:`HUB_ENV_VARS` set) is static,
    because meshcat's websocket ignores the hub's proxy path, and anything else
    is live.
    """
    forced = os.environ.get("COURSE_LIB_VIEWER", "").strip().lower()
    if forced in ("live", "static"):
        return forced
    if forced:
        raise ValueError(f"COURSE_LIB_VIEWER must be 'live' or 'static', got {forced!r}")
    return "static" if any(os.environ.get(v) for v in HUB_ENV_VARS) else "live"


# --------------------------------------------------------------------------------------------------
# a meshcat "window" that keeps its own scene and forwards to the server when live


def _meshcat():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # zmq.eventloop.ioloop is deprecated
        import meshcat
        import meshcat.animation
        import meshcat.commands
        import meshcat.geometry
        import meshcat.path
        import meshcat.servers.tree
    return meshcat


_JS_CACHE: dict[str, str] = {}


def _viewer_js() -> str:
    """meshcat's bundled viewer JavaScript (main.min.js of the installed package)."""
    if "main" not in _JS_CACHE:
        mc = _meshcat()
        path = Path(mc.__file__).resolve().parent / "viewer" / "dist" / "main.min.js"
        _JS_CACHE["main"] = path.read_text(encoding="utf-8")
    return _JS_CACHE["main"]


_HTML = """<!DOCTYPE html>
<html>
<head><meta charset="utf-8"><title>{title}</title>
<style>body {{ margin: 0; }} #meshcat-pane {{ width: 100vw; height: 100vh; overflow: hidden; }}</style>
</head>
<body>
<div id="meshcat-pane"></div>
<script>
{js}
</script>
<script>
var viewer = new MeshCat.Viewer(document.getElementById("meshcat-pane"));
var commands = [{commands}];
function b64bytes(s) {{ var b = atob(s), a = new Uint8Array(b.length);
  for (var i = 0; i < b.length; i++) a[i] = b.charCodeAt(i); return a; }}
for (var i = 0; i < commands.length; i++) viewer.handle_command_bytearray(b64bytes(commands[i]));
</script>
</body>
</html>
"""


class _Window:
    """Stands in for meshcat's ViewerWindow: applies every command to a scene tree of its own and,
    when live, forwards it to the kernel's server.  Never blocks longer than the timeout."""

    def __init__(self, live: bool):
        mc = _meshcat()
        self._tree_mod = mc.servers.tree
        self.tree = mc.servers.tree.SceneTree()
        self.live = False
        self.web_url = None
        if live:
            self.go_live()

    def go_live(self) -> bool:
        try:
            conn = _connection()
        except ViewerError as exc:
            _note(f"{exc}; the viewer shows exported HTML snapshots instead")
            self.live = False
            return False
        self.live = True
        self.web_url = conn.server.web_url
        return True

    def send(self, command) -> None:
        import umsgpack

        data = command.lower()
        packed = umsgpack.packb(data)
        self._apply(data["type"], data["path"], packed)
        if self.live:
            self.forward([data["type"].encode(), data["path"].encode(), packed])

    def forward(self, frames: list[bytes]) -> None:
        try:
            _connection_if_running().request(frames)
        except ViewerError as exc:
            self.live = False
            _note(f"{exc}; this viewer continues without the live page (export_html and display still work)")

    def _apply(self, cmd: str, path: str, packed: bytes) -> None:
        parts = [p for p in path.split("/") if p]
        find = self._tree_mod.find_node
        if cmd == "set_object":
            node = find(self.tree, parts)
            node.object, node.properties = packed, []
        elif cmd == "set_transform":
            find(self.tree, parts).transform = packed
        elif cmd == "set_property":
            find(self.tree, parts).properties.append(packed)
        elif cmd == "set_animation":
            find(self.tree, parts).animation = packed
        elif cmd == "delete":
            if parts:
                parent = find(self.tree, parts[:-1])
                parent.pop(parts[-1], None)
            else:
                self.tree = self._tree_mod.SceneTree()

    def commands(self) -> list[bytes]:
        """The scene as meshcat commands (packed), in tree order: objects, properties, transforms, animation."""
        out = []
        for node in self._tree_mod.walk(self.tree):
            if node.object is not None:
                out.append(node.object)
            out.extend(node.properties)
            if node.transform is not None:
                out.append(node.transform)
            if node.animation is not None:
                out.append(node.animation)
        return out

    def get_scene(self, title: str = "course_lib viewer") -> str:
        """The scene as one standalone HTML page (meshcat's JavaScript inlined)."""
        cmds = ",\n".join('"' + base64.b64encode(c).decode("ascii") + '"' for c in self.commands())
        js = _viewer_js().replace("</script", "<\\/script")
        return _HTML.format(title=html.escape(title), js=js, commands=cmds)

    def paths(self) -> list[str]:
        out = []

        def visit(node, prefix):
            if node.object is not None:
                out.append(prefix or "/")
            for key, child in node.items():
                visit(child, f"{prefix}/{key}")

        visit(self.tree, "")
        return out


# --------------------------------------------------------------------------------------------------
# geometry


def arm_scale(robot) -> float:
    """Characteristic length of an arm [m]: the sum of its DH lengths ``|a_i| + |d_i|`` (1 m if zero).

    Every drawn size is a multiple of it (link radius ``0.035 * arm_scale``).
    """
    length = sum(abs(ln.a) + abs(ln.d) for ln in robot.links)
    return length if length > 0 else 1.0


def gravity_up_rotation(robot) -> np.ndarray:
    """The rotation (3x3) applied to the whole drawing so that the robot's gravity points down (-z).

    Identity for arms with gravity along -z0 (PUMA 600, IRB 140) or without
    gravity; the planar arm (gravity along -y0) is turned upright.
    """
    g = np.asarray(robot.gravity, dtype=float)
    if not np.any(g):
        return np.eye(3)
    return _align_y([0.0, 0.0, 1.0], start=-g)


def _align_y(u, start=(0.0, 1.0, 0.0)) -> np.ndarray:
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
    return np.eye(3) + K + K @ K / (1.0 + c)


def _pose(R=None, p=(0.0, 0.0, 0.0)) -> np.ndarray:
    T = np.eye(4)
    if R is not None:
        T[:3, :3] = R
    T[:3, 3] = p
    return T


@dataclass(frozen=True)
class _Item:
    frame: int          # node index k: drawn in frame k (0 = base)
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
    return [_Item(frame, name, "cylinder", (length, radius), color, _pose(_align_y(p1 - p0), (p0 + p1) / 2))]


def scene_items(robot, frames: bool = True, com: bool = True, payload=None) -> list[_Item]:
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
    P = pack_robot(robot)
    L = arm_scale(robot)
    r = 0.035 * L
    items: list[_Item] = [_Item(0, "base", "cylinder", (0.5 * r, 3.0 * r), COLORS["base"],
                                _pose(_align_y([0.0, 0.0, 1.0]), (0.0, 0.0, -0.25 * r)))]
    for i, ln in enumerate(robot.links):
        color = COLORS["link"][i % 2]
        axis_prev = P.R_pre[i][:, 2]
        items.append(_Item(i, f"joint{i + 1}", "cylinder", (4.0 * r, 1.4 * r), COLORS["joint"],
                           _pose(_align_y(axis_prev), P.p_pre[i])))
        # frame i-1 origin -> joint origin (modified DH: a_{i-1} along x_{i-1}), fixed to link i-1
        items += _segment(i, f"link{i + 1}_a", np.zeros(3), P.p_pre[i], r, COLORS["link"][(i + 1) % 2])
        # joint origin -> along the joint axis by d -> frame i origin, fixed to link i
        corner = P.p_joint[i] + ln.d * P.axis[i]
        items += _segment(i + 1, f"link{i + 1}_d", P.p_joint[i], corner, r, color)
        items += _segment(i + 1, f"link{i + 1}", corner, np.zeros(3), r, color)
    n = robot.n
    items.append(_Item(n, "origin", "sphere", (1.3 * r,), COLORS["tool"], _pose()))
    if frames:
        h = 3.0 * r
        for k in range(n + 1):
            for j, axis in enumerate("xyz"):
                e = np.zeros(3)
                e[j] = h
                items += _segment(k, f"triad_{axis}", np.zeros(3), e, 0.12 * r, COLORS[axis])
    if com:
        masses = P.mass
        mmax = float(masses.max()) if masses.size and masses.max() > 0 else 1.0
        for i in range(n):
            if masses[i] > 0:
                radius = max(0.5, 1.4 * (masses[i] / mmax) ** (1 / 3)) * r
                items.append(_Item(i + 1, "com", "sphere", (radius,), COLORS["com"], _pose(p=P.com[i])))
    if payload is not None:
        mass, point = _check_payload(robot, payload)
        side = 2.5 * r * max(0.4, min(1.5, (mass / max(float(P.mass.sum()), 1e-12) * 20) ** (1 / 3)))
        items.append(_Item(n, "payload", "box", (side, side, side), COLORS["payload"], _pose(p=point)))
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


def _geometry(item):
    g = _meshcat().geometry
    if item.kind == "cylinder":
        geom = g.Cylinder(float(item.size[0]), float(item.size[1]))
    elif item.kind == "sphere":
        geom = g.Sphere(float(item.size[0]))
    else:
        geom = g.Box([float(s) for s in item.size])
    return geom, g.MeshLambertMaterial(color=item.color)


# --------------------------------------------------------------------------------------------------
# the viewer

#: The name of the viewer shown on the kernel's live page (the others are hidden there).
_ACTIVE: dict[str, str | None] = {"name": None}


def _slug(name: str) -> str:
    s = re.sub(r"[^A-Za-z0-9_-]+", "_", str(name)).strip("_")
    if not s:
        raise ValueError(f"viewer name must contain a letter or digit, got {name!r}")
    return s


class Viewer:
    """A meshcat scene of one robot; ``show(q)`` moves it.

    Parameters
    ----------
    robot : Robot
    live : bool, optional
        Connect to the kernel's meshcat server (started on first use).  Default:
        ``viewer_mode() == "live"``.  If the server cannot start or stops
        answering, the viewer says so once and carries on static.
    name : str
        Scene node of this viewer (``/meshcat/<name>``) and the stem of its
        exported page (``viewer_<name>.html``).  The kernel's live page has one
        scene: a new viewer with the same name replaces the old drawing there,
        one with another name hides it (the viewer created, moved or animated
        last is the one visible); each viewer's export holds its own drawing only.
    frames, com : bool
        Draw the frame triads / the centre-of-mass spheres.
    payload : (mass, point) or None
        Draw a payload of ``mass`` [kg] at ``point`` [m] in the last frame.
    q : array_like, shape (n,), optional
        Initial joint angles [rad]; default zeros.

    Attributes
    ----------
    q : ndarray, shape (n,)
        The pose shown last [rad].
    frames_T : ndarray, shape (n+1, 4, 4)
        The node transforms shown last, ``T_0_k``.
    """

    def __init__(self, robot, live: bool | None = None, name: str = "robot", frames: bool = True,
                 com: bool = True, payload=None, q=None):
        mc = _meshcat()
        self.robot = robot
        self.name = _slug(name)
        self.payload = payload
        self._items = scene_items(robot, frames=frames, com=com, payload=payload)
        self._window = _Window(live=(viewer_mode() == "live") if live is None else bool(live))
        self.vis = mc.Visualizer(window=self._window)
        self._root = self.vis[self.name]
        self._frame_nodes = [self._root[f"frame{k}"] for k in range(robot.n + 1)]
        self._exports = 0
        self._build()
        self.q = np.zeros(robot.n)
        self.frames_T = np.tile(np.eye(4), (robot.n + 1, 1, 1))
        self.show(np.zeros(robot.n) if q is None else q)
        if self.live:
            _OPEN_VIEWERS.add(id(self))

    # -- state
    @property
    def live(self) -> bool:
        """True while the viewer is connected to a running server."""
        return self._window.live

    @property
    def url(self) -> str | None:
        """The live page (``http://127.0.0.1:<port>/static/``), or None when static."""
        return self._window.web_url if self.live else None

    def scene_paths(self) -> list[str]:
        """Paths of every drawn object in this viewer's scene, e.g. ``/meshcat/robot/frame1/joint2``."""
        return self._window.paths()

    # -- drawing
    def _build(self) -> None:
        self._root.delete()
        L = arm_scale(self.robot)
        cam = self.vis["/Cameras/default/rotated/<object>"]
        cam.set_property("position", [1.1 * L, 0.8 * L, 1.1 * L])  # y-up frame: world (1.1, -1.1, 0.8) L
        self._root.set_transform(_pose(gravity_up_rotation(self.robot)))
        self._frame_nodes[0].set_transform(np.eye(4))
        for item in self._items:
            node = self._frame_nodes[item.frame][item.name]
            geom, mat = _geometry(item)
            node.set_object(geom, mat)
            node.set_transform(item.pose)
        _ACTIVE["name"] = None if _ACTIVE["name"] == self.name else _ACTIVE["name"]
        self._activate()

    def _activate(self) -> None:
        """Live page: show this viewer's drawing and hide the one shown before (one scene per kernel).

        Every live viewer of a kernel draws into the same meshcat scene; the one
        created, moved or animated last is the one visible.
        """
        if not self.live or _ACTIVE["name"] == self.name:
            return
        previous, _ACTIVE["name"] = _ACTIVE["name"], self.name
        if previous is not None:  # straight to the server: the hidden drawing is not part of this scene
            import umsgpack

            mc = _meshcat()
            cmd = mc.commands.SetProperty("visible", False, mc.path.Path(("meshcat", previous))).lower()
            self._window.forward([cmd["type"].encode(), cmd["path"].encode(), umsgpack.packb(cmd)])
        if self.live:
            self._root.set_property("visible", True)
            L = arm_scale(self.robot)
            self.vis["/Cameras/default/rotated/<object>"].set_property("position", [1.1 * L, 0.8 * L, 1.1 * L])

    def show(self, q) -> None:
        """Draw the arm at joint angles ``q`` (shape (n,), rad)."""
        qb, single = as_batch(q, self.robot.n)
        if not single:
            raise ValueError(f"show takes one pose of shape ({self.robot.n},); got shape {np.shape(q)} "
                             "(animate a trajectory with animate(result))")
        if not np.all(np.isfinite(qb)):
            raise ValueError(f"q must be finite, got {np.asarray(q).tolist()}")
        T = link_frames(self.robot, qb[0])
        self._activate()
        for k in range(1, self.robot.n + 1):
            self._frame_nodes[k].set_transform(T[k])
        self.q, self.frames_T = qb[0].copy(), T

    def animate(self, result, fps: float = 30.0, max_frames: int = 600, play: bool = True,
                repetitions: int = 1) -> int:
        """Play a trajectory as a meshcat animation (with the viewer's time slider).

        Parameters
        ----------
        result : object with ``t`` (N,) [s] and ``q`` (N, n) [rad]
            A simulation result, or any object with those attributes.
        fps : float
            Frames per second of real time; the trajectory is resampled
            (linear interpolation) at that rate.
        max_frames : int
            Upper bound on the frames; longer trajectories get fewer frames per
            second (the animation still plays in real time).
        play, repetitions : passed to meshcat.

        Returns
        -------
        int
            The number of frames.
        """
        mc = _meshcat()
        t, q = _check_result(result, self.robot.n)
        duration = float(t[-1] - t[0])
        frames = int(min(max_frames, max(2, np.floor(duration * fps) + 1))) if duration > 0 else 1
        if frames > 1:
            tf = np.linspace(t[0], t[-1], frames)
            qf = np.column_stack([np.interp(tf, t, q[:, j]) for j in range(self.robot.n)])
            rate = (frames - 1) / duration
        else:
            qf, rate = q[:1], fps
        T = link_frames(self.robot, qf)
        anim = mc.animation.Animation(default_framerate=rate)
        for f in range(frames):
            with anim.at_frame(self._root, f) as frame:
                for k in range(1, self.robot.n + 1):
                    frame[f"frame{k}"].set_transform(T[f, k])
        self._activate()
        self.vis.set_animation(anim, play=play, repetitions=int(repetitions))
        self.q, self.frames_T = qf[-1].copy(), T[-1]
        return frames

    # -- output
    def static_html(self) -> str:
        """The scene (pose or animation) as one standalone HTML page; no network needed to play it."""
        return self._window.get_scene(title=f"{self.robot.name}")

    def export_html(self, path) -> Path:
        """Write :meth:`static_html` to ``path`` and return the path."""
        path = Path(path)
        path.write_text(self.static_html(), encoding="utf-8")
        return path

    def display(self, height: int = 420, path=None):
        """What a notebook shows: the live page in an iframe, or (static) the exported HTML in an IFrame.

        In static mode the scene is written to ``path`` (default
        ``viewer_<name>.html`` in the working directory, i.e. next to the
        notebook) and shown with ``IPython.display.IFrame``.
        """
        from IPython.display import HTML, IFrame

        if self.live and current_server() is not None:
            url = self.url
            return HTML(f'<div style="height: {int(height)}px; width: 100%; resize: both; overflow: hidden">'
                        f'<iframe src="{url}" style="width: 100%; height: 100%; border: none"></iframe></div>'
                        f'<p style="font-size: small">meshcat viewer: <a href="{url}" target="_blank">{url}</a> '
                        '(the page needs a browser on this machine)</p>')
        self._exports += 1
        target = self.export_html(path or f"viewer_{self.name}.html")
        # a relative path: JupyterLab resolves it to the file next to the notebook (/files/...)
        src = os.path.relpath(target) if path is None or not Path(target).is_absolute() else str(target)
        return IFrame(src, width="100%", height=int(height))

    def _ipython_display_(self):
        from IPython.display import display

        display(self.display())

    def __repr__(self) -> str:
        mode = f"live at {self.url}" if self.live else "static"
        return f"<Viewer of {self.robot.name!r}, {mode}>"

    def close(self) -> None:
        """Remove this drawing from the live page; the last live viewer to close stops the server."""
        if self.live:
            try:
                self._root.delete()
            finally:
                self._window.live = False
                if _ACTIVE["name"] == self.name:
                    _ACTIVE["name"] = None
        _OPEN_VIEWERS.discard(id(self))
        if not _OPEN_VIEWERS and current_server() is not None:
            stop_server()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _check_result(result, n: int):
    try:
        t, q = result.t, result.q
    except AttributeError:
        raise TypeError(f"a result needs attributes t (N,) and q (N, {n}); got {type(result).__name__}") from None
    t = np.asarray(t, dtype=float)
    q = np.asarray(q, dtype=float)
    if t.ndim != 1 or t.size < 1:
        raise ValueError(f"result.t must have shape (N,) with N >= 1, got shape {t.shape}")
    if q.shape != (t.size, n):
        raise ValueError(f"result.q must have shape ({t.size}, {n}) to match result.t, got shape {q.shape}")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(q))):
        raise ValueError("result.t and result.q must be finite")
    if np.any(np.diff(t) <= 0):
        raise ValueError("result.t must increase strictly")
    return t, q


def export_html(robot, path, q=None, result=None, **viewer_options) -> Path:
    """Write a standalone HTML file of a robot at a pose, or playing a simulation result.

    Parameters
    ----------
    robot : Robot
    path : str or Path
        The file to write (about 0.9 MB: meshcat's viewer is inlined, so the
        page plays with no network and no server).
    q : array_like, shape (n,), optional
        The pose [rad]; default zeros.
    result : object with ``t`` (N,) and ``q`` (N, n), optional
        A trajectory to play as an animation (with a time slider).
    **viewer_options
        ``frames``, ``com``, ``payload``, ``name`` of :class:`Viewer`.

    Returns
    -------
    Path
    """
    viewer = Viewer(robot, live=False, q=q, **viewer_options)
    if result is not None:
        viewer.animate(result)
    return viewer.export_html(path)


def play(result, robot, viewer: Viewer | None = None, **options):
    """Animate a simulation result in one call; returns what the notebook cell should show.

    Parameters
    ----------
    result : object with ``t`` (N,) [s] and ``q`` (N, n) [rad]
    robot : Robot
    viewer : Viewer, optional
        Reuse this viewer; default a new one (live where possible).
    **options
        ``fps``, ``max_frames``, ``repetitions`` for :meth:`Viewer.animate`;
        ``height``, ``path`` for :meth:`Viewer.display`; the rest for :class:`Viewer`.

    Examples
    --------
    ``viz.play(simulate(robot, q0, qd0, 2.0), robot)`` as the last line of a cell.
    """
    anim_keys = {"fps", "max_frames", "repetitions"}
    disp_keys = {"height", "path"}
    anim = {k: options.pop(k) for k in list(options) if k in anim_keys}
    disp = {k: options.pop(k) for k in list(options) if k in disp_keys}
    if viewer is None:
        viewer = Viewer(robot, **options)
    elif options:
        raise TypeError(f"options {sorted(options)} apply to a new viewer, not to the one passed")
    viewer.animate(result, **anim)
    return viewer.display(**disp)

