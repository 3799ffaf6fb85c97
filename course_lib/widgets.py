"""ipywidgets panels: joint sliders that move the 3-D arm and update its frames live.

:class:`JointSliders` shows one slider per joint, a table of every frame's
origin, the end-effector position ``P`` and Son's Euler angles
``(psi_x, psi_y, psi_z)`` (Son 1993 eq 2.12-2.14, :func:`course_lib.kinematics.rpy_angles`),
and a :class:`course_lib.viz.Viewer`; the sliders drive that viewer only.  Moving
a slider redraws everything in the kernel, synchronously; the time of each update
(slider change to the last command acknowledged by the meshcat server) is kept in
:attr:`JointSliders.latencies`.

A control's callback runs when the browser moves it, outside any cell, where an exception would be lost
in the kernel's log: every callback here shows what it raised in its own panel instead, type, message and
the traceback folded under them (:class:`course_lib.viz.CallbackErrors`).

The sliders adapt in both directions: when the median of the last five updates
exceeds ``budget_s`` (50 ms by default) the kernel is busy, and the sliders send
their value on release only (``continuous_update = False``: the drag's values are
coalesced into one); once the median of the last five is back under half the
budget they send values while being dragged again.  A static viewer (its exported
HTML page rewritten for every pose) always updates on release.

Examples
--------
>>> from course_lib import load_robot, viz
>>> robot = load_robot("planar_2r")
>>> panel = JointSliders(robot, viewer=viz.Viewer(robot, live=False), scene=False)
>>> panel.sliders[1].value = 0.5
>>> panel.viewer.q
array([0. , 0.5])
"""
from __future__ import annotations

import time

import numpy as np

from .kinematics import rpy_angles

__all__ = ["JointSliders", "joint_sliders", "frame_table_html", "ParameterExplorer"]

#: Default slider step [rad]: one degree; the default range -pi..pi holds 0 on the grid.
STEP = np.pi / 180
#: Updates whose median decides whether the sliders switch to update-on-release.
THROTTLE_WINDOW = 5


def frame_table_html(T: np.ndarray, euler: np.ndarray) -> str:
    """An HTML table of frame origins ``T[k, :3, 3]`` [m], then ``P`` [m] and Son's Euler angles [rad]."""
    rows = "".join(
        f"<tr><td>{k}</td><td>{T[k, 0, 3]:+.4f}</td><td>{T[k, 1, 3]:+.4f}</td><td>{T[k, 2, 3]:+.4f}</td></tr>"
        for k in range(T.shape[0]))
    P = T[-1, :3, 3]
    return ("<table style='font-family: monospace; font-size: small'>"
            "<tr><th>frame</th><th>x [m]</th><th>y [m]</th><th>z [m]</th></tr>" + rows + "</table>"
            f"<p style='font-family: monospace'>P = ({P[0]:+.4f}, {P[1]:+.4f}, {P[2]:+.4f}) m<br>"
            f"(psi_x, psi_y, psi_z) = ({euler[0]:+.4f}, {euler[1]:+.4f}, {euler[2]:+.4f}) rad</p>")


class JointSliders:
    """One slider per joint driving a viewer, a frame table, P and Son's Euler angles.

    Parameters
    ----------
    robot : Robot
    viewer : course_lib.viz.Viewer, optional
        The viewer to move; default a new one (live where possible).
    q : array_like, shape (n,), optional
        Initial joint angles [rad]; default zeros (snapped to the slider grid).
    step : float
        Slider step [rad].
    budget_s : float
        Update time [s]: when the median of the last five updates exceeds it,
        the sliders switch to update-on-release, and back to continuous updates
        when that median falls under ``budget_s / 2``.
    clock : callable, optional
        Seconds as a float (default ``time.perf_counter``); tests pass a fake clock.
    scene : bool
        Show the viewer beside the sliders (live: the meshcat page; static:
        the exported HTML, rewritten on every update).  False: sliders and
        table only (the viewer still moves).

    Attributes
    ----------
    sliders : list of ipywidgets.FloatSlider
        ``sliders[i]`` is joint i+1 [rad].
    table : ipywidgets.HTML
        The frame table, P and the Euler angles.
    errors : course_lib.viz.CallbackErrors
        What a slider's callback raised (a redraw that failed), shown under the table.
    widget : ipywidgets.VBox
        Everything, ready to display.
    latencies : list of float
        Duration of every update [s], slider change to redrawn scene.
    throttled : bool
        True while the sliders update on release only.
    position, euler : ndarray, shape (3,)
        The last end-effector position [m] and ``(psi_x, psi_y, psi_z)`` [rad].
    """

    def __init__(self, robot, viewer=None, q=None, step: float = STEP, budget_s: float = 0.05, scene: bool = True,
                 clock=None):
        import ipywidgets as w

        from . import viz

        if not (np.isfinite(step) and step > 0):
            raise ValueError(f"step must be a positive number of radians, got {step!r}")
        if not budget_s >= 0:
            raise ValueError(f"budget_s must be >= 0 s, got {budget_s!r}")
        self.robot = robot
        self.viewer = viewer if viewer is not None else viz.Viewer(robot)
        if self.viewer.robot.n != robot.n:
            raise ValueError(f"the viewer shows a {self.viewer.robot.n}-joint robot, the sliders a {robot.n}-joint one")
        self.budget_s = float(budget_s)
        self.clock = time.perf_counter if clock is None else clock
        self.latencies: list[float] = []
        self.throttled = False
        q0 = np.zeros(robot.n) if q is None else np.asarray(q, dtype=float)
        if q0.shape != (robot.n,) or not np.all(np.isfinite(q0)):
            raise ValueError(f"q must be {robot.n} finite joint angles [rad], got {np.asarray(q).tolist()}")
        self.sliders = []
        for i, ln in enumerate(robot.links):
            lo, hi = ln.q_limits if ln.q_limits is not None else (-np.pi, np.pi)
            lo, hi = np.floor(lo / step) * step, np.ceil(hi / step) * step  # 0 stays on the grid
            value = float(np.clip(np.round(q0[i] / step) * step, lo, hi))
            self.sliders.append(w.FloatSlider(value=value, min=lo, max=hi, step=step, description=f"q{i + 1} [rad]",
                                              readout_format=".3f", continuous_update=True,
                                              style={"description_width": "70px"},
                                              layout=w.Layout(width="100%", min_width="360px")))
        self.table = w.HTML()
        if not scene:
            self._scene = None
        elif self.viewer.live:
            self._scene = w.HTML(self.viewer.html(), layout=w.Layout(flex="1 1 480px", min_width="320px"))
        else:
            self._scene = w.Output(layout=w.Layout(flex="1 1 480px", min_width="320px"))
        # a static viewer shown here rewrites its page for every pose: update on release only, always
        self._fixed = self._scene is not None and not self.viewer.live
        if self._fixed:
            self._set_throttled(True)
        self.errors = viz.CallbackErrors()
        # the sliders' column never shrinks below its content: readouts stay whole
        panel = w.VBox(self.sliders + [self.table, self.errors.widget], layout=w.Layout(flex="0 0 auto", width="440px"))
        self.widget = w.HBox([panel] + ([self._scene] if self._scene is not None else []),
                             layout=w.Layout(width="100%", flex_flow="row wrap", align_items="flex-start"))
        self._muted = False
        self._set_throttled(self.throttled)
        on_change = self.errors.wrap(self._on_change, "the arm and the table still show the previous angles")
        for s in self.sliders:
            s.observe(on_change, names="value")
        self.update()

    @property
    def q(self) -> np.ndarray:
        """The slider values as joint angles [rad], shape (n,)."""
        return np.array([s.value for s in self.sliders], dtype=float)

    def set_q(self, q) -> None:
        """Move every slider at once (one redraw)."""
        q = np.asarray(q, dtype=float)
        if q.shape != (self.robot.n,):
            raise ValueError(f"q must have shape ({self.robot.n},), got shape {q.shape}")
        self._muted = True
        try:
            for s, v in zip(self.sliders, q):
                s.value = float(v)
        finally:
            self._muted = False
        self.update()

    def _on_change(self, change) -> None:
        if not self._muted:
            self.update()

    def _set_throttled(self, throttled: bool) -> None:
        self.throttled = bool(throttled)
        for s in self.sliders:
            s.continuous_update = not self.throttled

    def _adapt(self) -> None:
        """Coalesce (update on release) while updates are slow; continuous again once they are quick."""
        if self._fixed:
            return
        recent = float(np.median(self.latencies[-THROTTLE_WINDOW:]))
        if not self.throttled and recent > self.budget_s:
            self._set_throttled(True)       # a typical update is slow, not just one stall of a busy machine
        elif self.throttled and len(self.latencies) >= THROTTLE_WINDOW and recent < 0.5 * self.budget_s:
            self._set_throttled(False)      # quick again (hysteresis: half the budget)

    def update(self) -> float:
        """Redraw for the current slider values; returns (and records) the time it took [s]."""
        start = self.clock()
        q = self.q
        self.viewer.show(q)
        T = self.viewer.frames_T
        self.position = T[-1, :3, 3].copy()
        self.euler = rpy_angles(T[-1])
        self.table.value = frame_table_html(T, self.euler)
        if not self.viewer.live:
            self._refresh_static()
        elapsed = self.clock() - start
        self.latencies.append(elapsed)
        self._adapt()
        return elapsed

    def _refresh_static(self) -> None:
        """Static viewer: rewrite the exported page and show it again in the scene area."""
        from IPython.display import display

        if self._scene is None:
            return
        self._scene.clear_output(wait=True)
        with self._scene:
            display(self.viewer.display())

    def fallback_html(self) -> str:
        """What a saved notebook shows of the panel without its kernel: the snapshot, the table, a note."""
        scene = self.viewer.html(live=False) if self._scene is not None else ""
        q = ", ".join(f"{v:+.3f}" for v in self.q)
        return (f"<div>{scene}<p style='font-family: monospace'>q = ({q}) rad</p>{self.table.value}"
                "<p style='font-size: small'>Joint sliders: run the cell to use them.</p></div>")

    def _repr_mimebundle_(self, **kwargs):
        """The live widget, with :meth:`fallback_html` for a notebook reopened without its kernel."""
        bundle = dict(self.widget._repr_mimebundle_(**kwargs) or {})
        bundle["text/html"] = self.fallback_html()
        bundle["text/plain"] = f"Joint sliders: run the cell to use them. {self!r}"
        return bundle

    def __repr__(self) -> str:
        q = ", ".join(f"{v:.3f}" for v in self.q)
        return f"<JointSliders of {self.robot.name!r} at q = ({q}) rad>"


class ParameterExplorer:
    """Sliders for the parameters of a small simulation: each change re-runs it, redraws its plot and its arm.

    Parameters
    ----------
    run : callable
        ``run(**values)`` -> a result, the slider values as keyword arguments.
    controls : dict of name -> ipywidgets value widget
        One control per keyword of ``run`` (sliders, dropdowns); they update on release.
    draw : callable
        ``draw(result, fig)`` draws on a matplotlib ``Figure`` (no pyplot); its return value
        (a short text, or None) is shown under the plot.
    viewer : course_lib.viz.Viewer, optional
        Shows the run: ``trajectory(result)`` (an object with ``t`` and ``q``) with playback
        controls, paused at t = 0.
    trajectory : callable, optional
        ``trajectory(result)`` -> object with ``t`` (N,) [s] and ``q`` (N, n) [rad]; default ``result``.
    figsize : (width, height) in inches.

    Attributes
    ----------
    result : the last result.
    latencies : list of float
        Seconds per update (run, plot, arm), measured with ``clock``.
    parts : list of (run, plot, arm) seconds
        The same updates split into their three parts.
    errors : course_lib.viz.CallbackErrors
        What an update started by a control raised (``run`` or ``draw`` failing), shown under the controls;
        the plot and the arm then still show the previous values.
    widget : ipywidgets.VBox
    """

    def __init__(self, run, controls: dict, draw, viewer=None, trajectory=None, figsize=(8.0, 3.2), clock=None):
        import ipywidgets as w

        from .viz import CallbackErrors

        if not callable(run) or not callable(draw):
            raise TypeError("run and draw must be callables: run(**values) -> result, draw(result, fig)")
        if not controls:
            raise ValueError("controls must name at least one parameter of run")
        self.run, self.draw, self.viewer = run, draw, viewer
        self.trajectory = trajectory or (lambda result: result)
        self.controls = dict(controls)
        self.figsize = figsize
        self.clock = time.perf_counter if clock is None else clock
        self.latencies: list[float] = []
        self.parts: list[tuple] = []
        self.playback = None
        self.image = w.Image(format="png", layout=w.Layout(max_width="100%"))
        self.status = w.HTML()
        self.errors = CallbackErrors()
        on_change = self.errors.wrap(lambda change: self.update(),
                                     "the plot and the arm still show the previous values")
        for c in self.controls.values():
            if hasattr(c, "continuous_update"):
                c.continuous_update = False     # a simulation per value: on release only
            c.style.description_width = "initial"
            c.observe(on_change, names="value")
        column = w.VBox(list(self.controls.values()) + [self.status, self.errors.widget],
                        layout=w.Layout(flex="0 0 auto", width="360px"))
        parts = [w.HBox([column, self.image], layout=w.Layout(flex_flow="row wrap", align_items="flex-start"))]
        self._scene = None
        if viewer is not None:
            self._scene = w.HTML(viewer.html(), layout=w.Layout(width="100%"))
            parts.append(self._scene)
        self.widget = w.VBox(parts, layout=w.Layout(width="100%"))
        self.update()
        if self.playback is not None:
            self.widget.children = tuple(self.widget.children) + (self.playback.widget,)

    @property
    def values(self) -> dict:
        """The controls' current values, by parameter name."""
        return {name: c.value for name, c in self.controls.items()}

    def figure(self):
        """The plot of the last result: ``(fig, note)``, a matplotlib ``Figure`` (Agg, no pyplot) that ``draw``
        drew on, and what ``draw`` returned."""
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        fig = Figure(figsize=self.figsize, dpi=90)
        FigureCanvasAgg(fig)
        fig.subplots_adjust(left=0.1, right=0.97, bottom=0.16, top=0.88)   # fixed margins: tight_layout is slow
        return fig, self.draw(self.result, fig)

    def _png(self) -> bytes:
        import io

        fig, note = self.figure()
        buf = io.BytesIO()
        fig.savefig(buf, format="png")
        self.note = note
        return buf.getvalue()

    def update(self) -> float:
        """Re-run with the current values, redraw plot and arm; returns (and records) the time it took [s]."""
        from .viz.playback import Playback

        start = self.clock()
        self.result = self.run(**self.values)
        ran = self.clock()
        self.image.value = self._png()
        drawn = self.clock()
        if self.viewer is not None:
            trajectory = self.trajectory(self.result)
            if self.playback is None:
                self.playback = Playback(self.viewer, trajectory, fps=20, max_frames=300)
            else:
                self.playback.load(trajectory)
        end = self.clock()
        elapsed = end - start
        self.latencies.append(elapsed)
        self.parts.append((ran - start, drawn - ran, end - drawn))
        self.status.value = (f"<span style='font-size: small'>{_escape(self.note) + '<br>' if self.note else ''}"
                             f"update (run + plot + arm): {elapsed:.2f} s</span>")
        return elapsed

    def _repr_mimebundle_(self, **kwargs):
        """The live widget, with the last plot (and arm snapshot) for a notebook reopened without its kernel."""
        import base64

        bundle = dict(self.widget._repr_mimebundle_(**kwargs) or {})
        png = base64.b64encode(bytes(self.image.value)).decode("ascii")
        values = ", ".join(f"{k} = {v}" for k, v in self.values.items())
        scene = self.viewer.html(live=False) if self.viewer is not None else ""
        bundle["text/html"] = (f"<div><img alt='plot' src='data:image/png;base64,{png}'>{scene}"
                               f"<p style='font-size: small'>Parameter sliders ({_escape(values)}): "
                               "run the cell to use them.</p></div>")
        bundle["text/plain"] = f"Parameter sliders ({values}): run the cell to use them."
        return bundle


def _escape(text) -> str:
    """``text`` made safe for HTML (``&``, ``<``, ``>``, quotes)."""
    import html

    return html.escape(str(text), quote=True)


def joint_sliders(robot, viewer=None, **options) -> JointSliders:
    """One slider per joint moving a viewer of ``robot`` (:class:`JointSliders`)."""
    return JointSliders(robot, viewer=viewer, **options)

