"""Playback controls for a run shown in a viewer: play/pause, a time slider and a speed choice (ipywidgets).

:class:`Playback` holds a trajectory resampled at ``fps`` frames per second of
simulated time; an ``ipywidgets.Play`` steps the frame index, a slider linked to
it (``jslink``, in the browser) shows and sets the time, and every change of the
index redraws the viewer at that frame (:meth:`course_lib.viz.Viewer.show`).  It
always starts paused at t = 0.

The browser drives the index while it plays: a change that comes from the browser
only redraws the viewer and the time label, and never writes the index back.  (It
used to: the kernel, a few frames behind the playing browser, set the slider to the
frame it had just drawn, and ``jslink`` rewound the player to it, so the time went
backwards and a run played at a fraction of its speed.)  Only :meth:`Playback.goto`,
called from the kernel, moves the controls.

Examples
--------
>>> import numpy as np
>>> from types import SimpleNamespace
>>> from course_lib import load_robot
>>> from course_lib.viz import Viewer
>>> robot = load_robot("planar_2r")
>>> viewer = Viewer(robot, live=False)
>>> run = SimpleNamespace(t=np.linspace(0, 1, 11), q=np.outer(np.linspace(0, 1, 11), [1.0, -1.0]))
>>> controls = Playback(viewer, run, fps=10)
>>> controls.play.value, controls.play.playing
(0, False)
>>> controls.seek(1.0); viewer.q
array([ 1., -1.])
"""
from __future__ import annotations

import numpy as np

__all__ = ["Playback", "resample", "SPEEDS"]

#: Playback speeds offered (multiples of real time).
SPEEDS = (0.1, 0.25, 0.5, 1.0, 2.0, 4.0)
#: Shortest interval between two frames the browser is asked for [ms].
MIN_INTERVAL_MS = 20


def resample(t, q, fps: float, max_frames: int):
    """A trajectory ``(t, q)`` at ``fps`` frames per second (linear interpolation), at most ``max_frames``.

    Returns ``(tf, qf)``: times [s] shape (F,), poses shape (F, n); a single sample gives one frame.
    """
    if not (np.isfinite(fps) and fps > 0):
        raise ValueError(f"fps must be a positive number of frames per second, got {fps!r}")
    if int(max_frames) < 2:
        raise ValueError(f"max_frames must be >= 2, got {max_frames!r}")
    duration = float(t[-1] - t[0])
    frames = int(min(max_frames, max(2, np.floor(duration * fps + 1e-9) + 1))) if duration > 0 else 1
    if frames == 1:
        return np.asarray(t[:1], float), np.asarray(q[:1], float)
    tf = np.linspace(t[0], t[-1], frames)
    qf = np.column_stack([np.interp(tf, t, q[:, j]) for j in range(q.shape[1])])
    return tf, qf


class Playback:
    """Play/pause, time slider and speed under a viewer, stepping it through a resampled run.

    Parameters
    ----------
    viewer : course_lib.viz.Viewer
    result : object with ``t`` (N,) [s] and ``q`` (N, n) [rad]
    fps : float
        Frames per second of simulated time.
    max_frames : int
        Upper bound on the frames (longer runs get fewer frames per second).

    Attributes
    ----------
    t, q : ndarray
        The frames' times [s], shape (F,), and poses [rad], shape (F, n).
    play : ipywidgets.Play
        The frame index; starts paused at 0.
    slider : ipywidgets.IntSlider
        The same index (linked in the browser), labelled with the time.
    speed : ipywidgets.Dropdown
        Multiple of real time (:data:`SPEEDS`).
    errors : course_lib.viz.callbacks.CallbackErrors
        What a control's callback raised, shown under the controls.
    widget : ipywidgets.VBox
        Everything, ready to display.
    """

    def __init__(self, viewer, result, fps: float = 30.0, max_frames: int = 600):
        import ipywidgets as w

        from .callbacks import CallbackErrors
        from .display import check_result

        t, q = check_result(result, viewer.robot.n)
        self.viewer = viewer
        self.t, self.q = resample(t, q, fps, max_frames)
        last = len(self.t) - 1
        self.rate = last / float(self.t[-1] - self.t[0]) if last else float(fps)  # frames per simulated second
        self.play = w.Play(value=0, min=0, max=last, step=1, interval=self._interval(1.0), repeat=False,
                           description="play", layout=w.Layout(width="auto"))
        self.slider = w.IntSlider(value=0, min=0, max=last, step=1, readout=False, description="time",
                                  continuous_update=True, layout=w.Layout(flex="1 1 auto", min_width="200px"))
        self.label = w.Label(layout=w.Layout(min_width="150px"))
        self.speed = w.Dropdown(options=[(f"{s:g} x", s) for s in SPEEDS], value=1.0, description="speed",
                                style={"description_width": "initial"}, layout=w.Layout(width="130px"))
        w.jslink((self.play, "value"), (self.slider, "value"))
        self.errors = CallbackErrors()
        on_frame = self.errors.wrap(self._on_frame, "this frame was not drawn")
        self.play.observe(on_frame, names="value")      # the browser's changes: draw, never write back
        self.slider.observe(on_frame, names="value")
        self.speed.observe(self.errors.wrap(self._on_speed, "the speed was not changed"), names="value")
        controls = w.HBox([self.play, self.slider, self.label, self.speed],
                          layout=w.Layout(width="100%", align_items="center"))
        self.widget = w.VBox([controls, self.errors.widget], layout=w.Layout(width="100%"))
        self.frame = -1
        self.goto(0)
        self._fps, self._max_frames = fps, max_frames

    def load(self, result) -> None:
        """Replace the run (same controls, same viewer): paused at its first frame."""
        from .display import check_result

        t, q = check_result(result, self.viewer.robot.n)
        self.play.playing = False
        self.t, self.q = resample(t, q, self._fps, self._max_frames)
        last = len(self.t) - 1
        self.rate = last / float(self.t[-1] - self.t[0]) if last else float(self._fps)
        self.frame = -1
        self.play.value = 0
        self.slider.value = 0
        self.play.max = self.slider.max = last
        self._on_speed({"new": self.speed.value})
        self.goto(0)

    def _interval(self, speed: float) -> int:
        return max(MIN_INTERVAL_MS, int(round(1000.0 / (self.rate * speed))))

    def _on_speed(self, change) -> None:
        speed = float(change["new"])
        interval = 1000.0 / (self.rate * speed)
        # faster than one frame per MIN_INTERVAL_MS: skip frames instead
        self.play.step = max(1, int(np.ceil(MIN_INTERVAL_MS / interval)))
        self.play.interval = self._interval(speed / self.play.step)

    def _on_frame(self, change) -> None:
        self._draw(int(change["new"]))

    def _draw(self, frame: int) -> None:
        """Show frame ``frame`` in the viewer and its time on the label; the play and slider values are
        left alone (the browser may already be further on)."""
        frame = int(np.clip(frame, 0, len(self.t) - 1))
        if frame == self.frame:
            return
        self.frame = frame
        self.viewer.show(self.q[frame])
        self.label.value = f"t = {self.t[frame] - self.t[0]:.2f} s of {self.t[-1] - self.t[0]:.2f} s"

    def goto(self, frame: int) -> None:
        """Show frame ``frame`` (0 .. F-1) in the viewer and move the controls to it (from the kernel)."""
        frame = int(np.clip(frame, 0, len(self.t) - 1))
        self._draw(frame)
        if self.play.value != frame:
            self.play.value = frame
        if self.slider.value != frame:
            self.slider.value = frame

    def seek(self, time_s: float) -> None:
        """Show the frame nearest to ``time_s`` seconds after the run's start."""
        self.goto(int(np.argmin(np.abs(self.t - self.t[0] - float(time_s)))))

    def _repr_mimebundle_(self, **kwargs):
        """The widget, with a line of text for a notebook saved and reopened without its kernel."""
        bundle = dict(self.widget._repr_mimebundle_(**kwargs) or {})
        bundle["text/plain"] = (f"Playback controls (play/pause, time slider, speed) of a {self.t[-1] - self.t[0]:.2f} s "
                                "run: run the cell to use them.")
        return bundle
