"""The viewer a notebook shows: one robot in one meshcat scene of its own, live or as a still.

Every frame ``k`` is a node ``/meshcat/<name>/frame<k>`` whose transform is
``T_0_k`` in the base frame (:func:`course_lib.kinematics.link_frames`: frame 0's is
``robot.base``, fixed); :meth:`Viewer.show` sets the others.  The node ``/meshcat/<name>`` turns the drawing so that gravity points down
the screen (:func:`course_lib.viz.geometry.gravity_up_rotation`).

Live and static viewing
-----------------------
A *live* viewer owns one scene (``scene_id``) on the kernel's meshcat server
(:mod:`course_lib.meshcat_server`, started on first use, bound to 127.0.0.1,
private to its user, exits with its kernel): any number of viewers in one notebook are independent,
and each keeps showing the robot it was made for.  Its page is
``<server>/<token>/scene/<scene_id>/``, where the token is the server's secret (a new one for
each server, so after a kernel restart an old page is gone); where the browser is not on the kernel's machine
(JupyterHub, Binder: :data:`HUB_ENV_VARS`) the page is reached through the
notebook server's own origin, ``<JUPYTERHUB_SERVICE_PREFIX>proxy/<port>/...``
(jupyter-server-proxy), and the page opens its websocket on that same path.

What a cell shows (:meth:`Viewer.display`) is a snapshot of the scene
(:mod:`course_lib.viz.snapshot`, a PNG of about 30 kB) with the line "run the cell
to make it live"; the live page sits on top of it, hidden, and appears once its
websocket is open.  A notebook saved and reopened without its kernel, or exported
to HTML, therefore shows the arms, never a broken frame.  A viewer playing a run
has playback controls under it (:class:`course_lib.viz.playback.Playback`).

*Static* viewers (``COURSE_LIB_VIEWER=static``, or a server that cannot start)
show :meth:`Viewer.export_html`'s standalone page in an IFrame.

Environment variables: ``COURSE_LIB_VIEWER`` = ``live`` or ``static`` forces a
mode; ``COURSE_LIB_MESHCAT_PORT`` fixes the web port (default: a free one);
``COURSE_LIB_VIEWER_TIMEOUT`` is the seconds to wait for the server's answer
(default 5); ``COURSE_LIB_VIEWER_PROXY`` is the URL prefix of the page with
``{port}`` in it (default ``<JUPYTERHUB_SERVICE_PREFIX>proxy/{port}/`` on a hub,
the server's own ``http://127.0.0.1:<port>/`` otherwise; ``direct`` forces that).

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
import uuid
from pathlib import Path

import numpy as np

from ..kinematics import as_batch, link_frames
from ..meshcat_server import OPEN_VIEWERS, current_server, note, stop_server
from .geometry import camera_view, follow_view, gravity_up_rotation, pose, scene_items
from .saving import forget_still, record_still
from .snapshot import snapshot_png, still_spec
from .transport import Window, meshcat_module

__all__ = ["Viewer", "ViewerOutput", "export_html", "play", "viewer_mode", "page_prefix", "check_result",
           "snapshot_only", "HUB_ENV_VARS"]

#: Environment variables whose presence means the browser is not on the kernel's machine.
HUB_ENV_VARS = ("JUPYTERHUB_SERVICE_PREFIX", "JUPYTERHUB_API_URL", "BINDER_SERVICE_HOST", "BINDER_LAUNCH_HOST",
                "BINDER_REPO_URL")
#: What the snapshot says under it.
SNAPSHOT_NOTE = "Snapshot of the 3-D view; run the cell to make it live."


def _remote() -> bool:
    return any(os.environ.get(v) for v in HUB_ENV_VARS)


def viewer_mode() -> str:
    """``"live"`` or ``"static"``: how viewers show their scene here.

    ``COURSE_LIB_VIEWER`` (``live`` / ``static``) decides when set.  Otherwise
    viewers are live, also on a JupyterHub or Binder (any of :data:`HUB_ENV_VARS`
    set) when jupyter-server-proxy is installed, since the page is then served
    through the notebook server (:func:`page_prefix`); a hub without it is static.
    """
    forced = os.environ.get("COURSE_LIB_VIEWER", "").strip().lower()
    if forced in ("live", "static"):
        return forced
    if forced:
        raise ValueError(f"COURSE_LIB_VIEWER must be 'live' or 'static', got {forced!r}")
    if _remote():
        import importlib.util

        return "live" if importlib.util.find_spec("jupyter_server_proxy") is not None else "static"
    return "live"


def page_prefix(web_url: str, port: int) -> str:
    """Where the browser reaches the kernel's meshcat server: a URL (or origin-relative path) ending in ``/``.

    ``COURSE_LIB_VIEWER_PROXY`` (a prefix with ``{port}``, or ``direct``) decides
    when set; on a hub it is ``<JUPYTERHUB_SERVICE_PREFIX>proxy/<port>/`` (the
    notebook server's jupyter-server-proxy); otherwise the server's own URL.
    """
    template = os.environ.get("COURSE_LIB_VIEWER_PROXY", "").strip()
    if template.lower() == "direct":
        return web_url
    if not template and _remote():
        template = os.environ.get("JUPYTERHUB_SERVICE_PREFIX", "/").rstrip("/") + "/proxy/{port}/"
    if not template:
        return web_url
    if "{port}" not in template:
        raise ValueError(f"COURSE_LIB_VIEWER_PROXY must contain '{{port}}' or be 'direct', got {template!r}")
    return template.format(port=int(port)).rstrip("/") + "/"


#: The parts of a viewer output (:meth:`Viewer.html`) that name its live page (and so the server's token).
_LIVE_PARTS = re.compile(r'<iframe class="course-lib-viewer-live"[^>]*></iframe>| data-live-note="[^"]*"')


def snapshot_only(page: str) -> str:
    """A viewer output (:meth:`Viewer.html`) without its live page: the snapshot and its note only.

    What a saved notebook keeps (:func:`course_lib.viz.saving.pre_save_hook`): the page's URL holds
    the server's token, which must not outlive the notebook in the browser.
    """
    return _LIVE_PARTS.sub("", page)


def _slug(name: str) -> str:
    s = re.sub(r"[^A-Za-z0-9_-]+", "_", str(name)).strip("_")
    if not s:
        raise ValueError(f"viewer name must contain a letter or digit, got {name!r}")
    return s[:40]


def _geometry(item):
    g = meshcat_module().geometry
    if item.kind == "cylinder":
        geom = g.Cylinder(float(item.size[0]), float(item.size[1]))
    elif item.kind == "sphere":
        geom = g.Sphere(float(item.size[0]))
    else:
        geom = g.Box([float(s) for s in item.size])
    return geom, g.MeshLambertMaterial(color=item.color)


class Viewer:
    """A meshcat scene of one robot, its own; ``show(q)`` moves it.

    Parameters
    ----------
    robot : Robot
    live : bool, optional
        Connect to the kernel's meshcat server (started on first use).  Default:
        ``viewer_mode() == "live"``.  If the server cannot start or stops
        answering, the viewer says so once and carries on static.
    name : str
        Scene node of this viewer (``/meshcat/<name>``), the start of its scene
        id and the stem of its exported page (``viewer_<name>.html``).  Viewers
        never share a scene, whatever their names.
    frames, com : bool
        Draw the frame triads / the centre-of-mass spheres.
    payload : (mass, point) or None
        Draw a payload of ``mass`` [kg] at ``point`` [m] in the last frame.
    q : array_like, shape (n,), optional
        Initial joint angles [rad]; default zeros.  The camera frames the arm at this pose.
    follow : bool
        The camera follows the arm (:func:`course_lib.viz.geometry.follow_view`): it stays where it is while
        the arm, moved by :meth:`show` (a slider, the playback controls), stays wholly in view and spans at
        least half of it, and is framed on the new pose otherwise.  False: it stays where it was put.

    Attributes
    ----------
    q : ndarray, shape (n,)
        The pose shown last [rad].
    frames_T : ndarray, shape (n+1, 4, 4)
        The node transforms shown last, ``T_0_k``.
    scene_id : str
        This viewer's scene on the server (unique in the kernel).
    playback : Playback or None
        The controls of the run animated last (:meth:`animate`).
    camera : (ndarray, ndarray)
        The camera's target and offset [m] (:meth:`set_camera`).
    run_cameras : list of (ndarray, ndarray)
        The camera of every frame of the run animated last, as the exported page's animation moves it.
    keep_stills : bool or None
        Keep the pose shown last for the notebook's pre-save hook (:func:`course_lib.viz.saving.record_still`)
        once an output of this viewer is shown; None (default): when running in a Jupyter kernel.
    """

    def __init__(self, robot, live: bool | None = None, name: str = "robot", frames: bool = True,
                 com: bool = True, payload=None, q=None, follow: bool = True):
        mc = meshcat_module()
        self.robot = robot
        self.name = _slug(name)
        self.scene_id = f"{self.name}-{uuid.uuid4().hex[:12]}"
        self.payload = payload
        self._items = scene_items(robot, frames=frames, com=com, payload=payload)
        self._window = Window(live=(viewer_mode() == "live") if live is None else bool(live), scene_id=self.scene_id)
        self.vis = mc.Visualizer(window=self._window)
        self._root = self.vis[self.name]
        self._frame_nodes = [self._root[f"frame{k}"] for k in range(robot.n + 1)]
        self.playback = None
        self.follow = bool(follow)
        self.camera = None
        self.run_cameras = []
        self.keep_stills = None
        self._still_size = None     # the size of the snapshot in this viewer's outputs, once it has one
        q0 = np.zeros(robot.n) if q is None else q
        self.q = np.zeros(robot.n)
        self.frames_T = np.tile(np.eye(4), (robot.n + 1, 1, 1))
        self._build()
        self.show(q0)
        self.frame_camera()
        if self.live:
            OPEN_VIEWERS.add(id(self))

    # -- state
    @property
    def live(self) -> bool:
        """True while the viewer is connected to a running server."""
        return self._window.live

    @property
    def url(self) -> str | None:
        """This viewer's live page (``http://127.0.0.1:<port>/<token>/scene/<id>/``, or the proxy path
        ``<prefix>proxy/<port>/<token>/scene/<id>/``), or None.  It holds the server's token: whoever has
        the URL sees the scene (never drives it)."""
        if not self.live:
            return None
        server = current_server()
        if server is None or server.pid != self._window.server_pid:
            return None
        return page_prefix(server.web_url, server.web_port) + server.scene_path(self.scene_id)

    def scene_paths(self) -> list[str]:
        """Paths of every drawn object in this viewer's scene, e.g. ``/meshcat/robot/frame1/joint2``."""
        return self._window.paths()

    # -- drawing
    def _build(self) -> None:
        self._root.delete()
        self.vis["/Axes"].set_property("visible", False)   # meshcat's own axes: the arm's frame 0 has a triad
        self._root.set_transform(pose(gravity_up_rotation(self.robot)))
        self._frame_nodes[0].set_transform(np.array(self.robot.base, dtype=float))   # DH frame 0, fixed
        for item in self._items:
            node = self._frame_nodes[item.frame][item.name]
            geom, mat = _geometry(item)
            node.set_object(geom, mat)
            node.set_transform(item.pose)

    def frame_camera(self, fill: float = 0.75, frames_T=None) -> None:
        """Point the camera at the arm so that it spans ``fill`` of the view's height.

        ``frames_T``: the poses to keep in view, shape (n+1, 4, 4) or (F, n+1, 4, 4); default the current one.
        """
        self.set_camera(*camera_view(self.robot, self.frames_T if frames_T is None else frames_T, fill=fill))

    def set_camera(self, target, offset) -> None:
        """Look at ``target`` [m] from ``target + offset`` [m] (world frame, gravity down -z)."""
        target, offset = _check_camera(target, offset)
        self.camera = (target, offset)
        # meshcat's orbit controls always look at the scene's origin: shift the arm (and the ground grid)
        # so that the target sits there, and put the camera at the offset (:func:`_camera_commands`)
        for path, kind, value in _camera_commands(self.robot, self.name, target, offset):
            if kind == "transform":
                self.vis[path].set_transform(value)
            else:
                self.vis[path].set_property("position", value)
        self._record_still()

    def _camera_keys(self, anim, frame: int, target, offset) -> None:
        """Key frame ``frame`` of animation ``anim`` on the camera ``(target, offset)`` (:meth:`set_camera`'s moves)."""
        for path, kind, value in _camera_commands(self.robot, self.name, *_check_camera(target, offset)):
            with anim.at_frame(self.vis[path], frame) as key:
                if kind == "transform":
                    key.set_transform(value)
                else:
                    key.set_property("position", "vector3", value)

    def show(self, q) -> None:
        """Draw the arm at joint values ``q`` (shape (n,); rad, m for a prismatic joint); the camera follows it
        (``follow``)."""
        qb, single = as_batch(q, self.robot.n)
        if not single:
            raise ValueError(f"show takes one pose of shape ({self.robot.n},); got shape {np.shape(q)} "
                             "(animate a trajectory with animate(result))")
        if not np.all(np.isfinite(qb)):
            raise ValueError(f"q must be finite, got {np.asarray(q).tolist()}")
        T = link_frames(self.robot, qb[0])
        for k in range(1, self.robot.n + 1):
            self._frame_nodes[k].set_transform(T[k])
        self.q, self.frames_T = qb[0].copy(), T
        if self.follow and self.camera is not None:
            view = follow_view(self.robot, T, self.camera, self._items)
            if view is not self.camera:
                self.set_camera(*view)
        self._record_still()

    def animate(self, result, fps: float = 30.0, max_frames: int = 600, play: bool = True,
                repetitions: int = 1) -> int:
        """Show a trajectory with playback controls (:attr:`playback`), paused at its first frame.

        The live scene is stepped by the controls (play/pause, time slider, speed), the camera
        following the arm as it does for :meth:`show`.  The exported page (:meth:`export_html`) also gets
        the run as a meshcat animation, which plays by itself there (``play``, ``repetitions``), with the
        same camera moves: framed on the first frame, framed again wherever the arm would leave the view.

        Parameters
        ----------
        result : object with ``t`` (N,) [s] and ``q`` (N, n) [rad]
            A simulation result, or any object with those attributes.
        fps : float
            Frames per second of simulated time; the trajectory is resampled
            (linear interpolation) at that rate.
        max_frames : int
            Upper bound on the frames; longer trajectories get fewer frames per
            second (the animation still plays in real time).
        play, repetitions : passed to meshcat for the exported page.

        Returns
        -------
        int
            The number of frames.
        """
        from .playback import Playback, resample

        mc = meshcat_module()
        t, q = check_result(result, self.robot.n)
        tf, qf = resample(t, q, fps, max_frames)
        frames = len(tf)
        rate = (frames - 1) / float(tf[-1] - tf[0]) if frames > 1 else fps
        T = link_frames(self.robot, qf)
        views = [camera_view(self.robot, T[0], items=self._items)] if self.follow else [self.camera]
        for f in range(1, frames if self.follow else 0):
            views.append(follow_view(self.robot, T[f], views[-1], self._items))
        anim = mc.animation.Animation(default_framerate=rate)
        for f in range(frames):
            with anim.at_frame(self._root, f) as frame:
                for k in range(1, self.robot.n + 1):
                    frame[f"frame{k}"].set_transform(T[f, k])
        # the camera's moves, held between them (a key on the frame before each move as well as on it)
        moves = [0] + [f for f in range(1, len(views)) if views[f] is not views[f - 1]]
        for f in sorted({f for m in moves for f in (m - 1, m) if f >= 0}):
            self._camera_keys(anim, f, *views[f])
        self._window.local_only = True     # the live scene is driven by the playback controls
        try:
            self.vis.set_animation(anim, play=play, repetitions=int(repetitions))
        finally:
            self._window.local_only = False
        self.run_cameras = views if self.follow else views * frames
        if self.follow:
            self.set_camera(*views[0])
        self.playback = Playback(self, result, fps=fps, max_frames=max_frames)
        return frames

    # -- output
    def _record_still(self) -> None:
        """Keep the pose shown now for the saved notebook's snapshot (:mod:`course_lib.viz.saving`)."""
        if self._still_size is None or getattr(self, "camera", None) is None:
            return
        if self.keep_stills is None:
            self.keep_stills = _in_kernel()
        if not self.keep_stills:
            return
        try:
            record_still(self.scene_id, still_spec(self.robot, self.frames_T, self._items, self.camera,
                                                   size=self._still_size, title=self.robot.name))
        except OSError as exc:
            self.keep_stills = False
            note(f"cannot keep the viewer's last pose for the saved notebook ({exc}); its snapshot shows the "
                 "pose of the cell's run")

    def snapshot_png(self, size=(640, 400)) -> bytes:
        """PNG bytes of the arm as shown now, from the viewer's camera (about 30 kB)."""
        return snapshot_png(self.robot, self.frames_T, items=self._items, view=getattr(self, "camera", None),
                            size=size, title=self.robot.name)

    def html(self, height: int = 420, live: bool = True) -> str:
        """The notebook output: the snapshot, and on top of it the live page, shown once it is connected.

        ``live=False`` (or a static viewer): the snapshot alone.
        """
        self._still_size = (int(1.6 * height), int(height))
        self._record_still()
        png = base64.b64encode(self.snapshot_png(size=self._still_size)).decode("ascii")
        url = self.url if live else None
        sid = html.escape(self.scene_id, quote=True)
        box = (f'<div class="course-lib-viewer" data-scene="{sid}" style="position: relative; width: 100%; '
               f'max-width: {int(1.6 * height)}px; height: {int(height)}px; background: #87cefa">')
        img = (f'<img alt="snapshot of the 3-D view of {html.escape(self.robot.name)}" '
               f'src="data:image/png;base64,{png}" style="position: absolute; left: 0; top: 0; width: 100%; '
               'height: 100%; object-fit: contain"')
        note = f'<p class="course-lib-viewer-note" style="font-size: small; margin: 2px 0">{SNAPSHOT_NOTE}</p>'
        if url is None:
            return box + img + "></div>" + note
        live_note = html.escape(f"Live 3-D view (drag to turn, scroll to zoom): <a href=\"{url}\" "
                                f"target=\"_blank\">open in its own tab</a>", quote=True)
        # Shown when the page says its websocket is open; a dead page never says so and stays hidden.
        reveal = html.escape(
            "var box = this.parentNode; if (box.dataset.listening) return; box.dataset.listening = '1';"
            "window.addEventListener('message', function (e) {"
            " if (!e.data || e.data.courseLibViewer !== box.dataset.scene) return;"
            " box.querySelector('iframe').style.visibility = 'visible';"
            " box.dataset.live = '1';"
            " var n = box.nextElementSibling; if (n) n.innerHTML = box.dataset.liveNote; });", quote=True)
        return (box.replace(' style=', f' data-live-note="{live_note}" style=', 1)
                + img + f' onload="{reveal}">'
                + f'<iframe class="course-lib-viewer-live" src="{html.escape(url, quote=True)}" title="3-D view of {html.escape(self.robot.name)}" '
                'style="position: absolute; left: 0; top: 0; width: 100%; height: 100%; border: none; '
                f'visibility: hidden" onload="{reveal}"></iframe></div>' + note)

    def display(self, height: int = 420, path=None):
        """What a notebook cell shows: the snapshot with the live page (:meth:`html`), controls under it.

        Static viewers show the exported HTML (written to ``path``, default
        ``viewer_<name>.html`` next to the notebook) in an ``IPython.display.IFrame``.
        """
        from IPython.display import IFrame

        if self.live and current_server() is not None:
            return ViewerOutput(self, height)
        target = self.export_html(path or f"viewer_{self.name}.html")
        # a relative path: JupyterLab resolves it to the file next to the notebook (/files/...)
        src = os.path.relpath(target) if path is None or not Path(target).is_absolute() else str(target)
        return IFrame(src, width="100%", height=int(height))

    def static_html(self) -> str:
        """The scene (pose or animation) as one standalone HTML page; no network needed to play it."""
        return self._window.get_scene(title=f"{self.robot.name}")

    def export_html(self, path) -> Path:
        """Write :meth:`static_html` to ``path`` and return the path."""
        path = Path(path)
        path.write_text(self.static_html(), encoding="utf-8")
        return path

    def _ipython_display_(self):
        from IPython.display import display

        display(self.display())

    def __repr__(self) -> str:
        mode = f"live at {self.url}" if self.live else "static"
        return f"<Viewer of {self.robot.name!r}, {mode}>"

    def close(self) -> None:
        """Remove this scene from the server; the last live viewer to close stops the server."""
        try:
            self._window.drop()
            if self.keep_stills:
                forget_still(self.scene_id)
        finally:
            OPEN_VIEWERS.discard(id(self))
            if not OPEN_VIEWERS and current_server() is not None:
                stop_server()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class ViewerOutput:
    """A live viewer as a cell output: :meth:`Viewer.html`, then its playback controls if it plays a run."""

    def __init__(self, viewer: Viewer, height: int = 420):
        self.viewer = viewer
        self.height = int(height)
        self.data = viewer.html(self.height)

    def _repr_html_(self) -> str:
        return self.data

    def _ipython_display_(self):
        from IPython.display import HTML, display

        display(HTML(self.data))
        if self.viewer.playback is not None:
            display(self.viewer.playback)


def _in_kernel() -> bool:
    """True in a Jupyter kernel (ipykernel), where a notebook server saves the notebook."""
    import sys

    shell = sys.modules["IPython"].get_ipython() if "IPython" in sys.modules else None
    return shell is not None and getattr(shell, "kernel", None) is not None


def _check_camera(target, offset):
    target, offset = np.asarray(target, dtype=float), np.asarray(offset, dtype=float)
    if target.shape != (3,) or offset.shape != (3,) or not np.all(np.isfinite(np.r_[target, offset])) \
            or not np.linalg.norm(offset) > 0:
        raise ValueError(f"camera target and offset must be 3 finite numbers [m], offset non-zero; "
                         f"got {target.tolist()} and {offset.tolist()}")
    return target, offset


def _camera_commands(robot, name: str, target, offset):
    """What puts the camera at ``(target, offset)``: (path, "transform" or "position", value) for the arm's node
    (shifted so that the target sits at the origin, where meshcat's orbit controls look), the ground grid
    (shifted alike) and the camera (at the offset; its node is y-up: world (x, y, z) is (x, z, -y) there)."""
    return [(f"/meshcat/{name}", "transform", pose(gravity_up_rotation(robot), -target)),
            ("/Grid", "transform", pose(p=-target)),
            ("/Cameras/default/rotated/<object>", "position", [float(offset[0]), float(offset[2]), float(-offset[1])])]


def check_result(result, n: int):
    """``(t, q)`` of a run as float arrays, checked: shapes (N,) and (N, n), finite, t increasing."""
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
        bad = int(np.argmax(~np.isfinite(q).all(axis=1))) if not np.all(np.isfinite(q)) else None
        where = f" (q first non-finite at t = {t[bad]:.4g} s)" if bad is not None and np.isfinite(t[bad]) else ""
        raise ValueError(f"result.t and result.q must be finite{where}")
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


def play(robot, result, viewer: Viewer | None = None, **options):
    """Show a simulation result in a viewer with playback controls, in one call; returns the cell's output.

    Parameters
    ----------
    robot : Robot or Model
        The arm, first as in every other function (:class:`Viewer`, :func:`export_html`, ``simulate``).
    result : object with ``t`` (N,) [s] and ``q`` (N, n) [rad]
    viewer : Viewer, optional
        Reuse this viewer; default a new one (live where possible).
    **options
        ``fps``, ``max_frames``, ``repetitions`` for :meth:`Viewer.animate`;
        ``height``, ``path`` for :meth:`Viewer.display`; the rest for :class:`Viewer`.

    Examples
    --------
    ``viz.play(robot, simulate(robot, q0, qd0, 2.0))`` as the last line of a cell.
    """
    from ..model import as_robot

    if hasattr(robot, "t") and hasattr(robot, "q"):
        raise TypeError(f"play(robot, result) takes the arm first; got a {type(robot).__name__} (a result) first")
    robot = as_robot(robot)
    anim_keys = {"fps", "max_frames", "repetitions"}
    disp_keys = {"height", "path"}
    anim = {k: options.pop(k) for k in list(options) if k in anim_keys}
    disp = {k: options.pop(k) for k in list(options) if k in disp_keys}
    if viewer is None:
        viewer = Viewer(robot, q=check_result(result, robot.n)[1][0], **options)
    elif options:
        raise TypeError(f"options {sorted(options)} apply to a new viewer, not to the one passed")
    viewer.animate(result, **anim)
    return viewer.display(**disp)
