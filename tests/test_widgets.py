"""Joint sliders: values set from the kernel move the viewer and update the frame table, P and Euler angles.

Update times are measured and printed (run with ``-s`` to see them), never asserted on.
"""
from __future__ import annotations

import numpy as np
import pytest

from course_lib import kinematics, load_robot, viz

pytest.importorskip("ipywidgets")
pytest.importorskip("meshcat")
from course_lib.widgets import JointSliders, frame_table_html, joint_sliders  # noqa: E402


@pytest.fixture
def clean_server(monkeypatch):
    viz.stop_server()
    monkeypatch.delenv("COURSE_LIB_MESHCAT_PORT", raising=False)
    monkeypatch.delenv("COURSE_LIB_VIEWER", raising=False)
    yield
    viz.stop_server()


def _report(label, latencies):
    ms = 1e3 * np.asarray(latencies)
    print(f"\n{label}: {ms.size} updates, median {np.median(ms):.2f} ms, max {ms.max():.2f} ms "
          f"(slider value set in the kernel -> scene redrawn, table updated)")


def _agrees_with_kinematics(robot, panel):
    T = kinematics.link_frames(robot, panel.q)
    np.testing.assert_allclose(panel.viewer.frames_T, T, atol=1e-12)
    np.testing.assert_allclose(panel.position, T[-1, :3, 3], atol=1e-12)
    np.testing.assert_allclose(panel.euler, kinematics.rpy_angles(T[-1]), atol=1e-12)
    P = T[-1, :3, 3]
    assert f"P = ({P[0]:+.4f}, {P[1]:+.4f}, {P[2]:+.4f}) m" in panel.table.value
    assert panel.table.value.count("<tr>") == robot.n + 2  # header + frames 0..n


@pytest.mark.parametrize("name", ["puma600", "irb140", "planar_2r"])
def test_each_slider_moves_its_joint(name):
    robot = load_robot(name)
    panel = JointSliders(robot, viewer=viz.Viewer(robot, live=False), scene=False)
    assert len(panel.sliders) == robot.n
    rng = np.random.default_rng(11)
    for i, slider in enumerate(panel.sliders):
        before = panel.q.copy()
        target = rng.choice([-1.0, 1.0]) * rng.uniform(0.2, 2.5)  # at least 0.2 rad from the current 0
        slider.value = float(np.round(target / slider.step) * slider.step)
        expected = before.copy()
        expected[i] = slider.value
        np.testing.assert_array_equal(panel.viewer.q, expected)
        _agrees_with_kinematics(robot, panel)
    assert len(panel.latencies) == robot.n + 1  # the first draw, then one update per slider change
    _report(f"{name}, static viewer (scene not shown)", panel.latencies)


def test_sliders_on_the_grid_and_set_q():
    robot = load_robot("puma600")
    panel = joint_sliders(robot, viewer=viz.Viewer(robot, live=False), scene=False,
                          q=[0.1, -0.5, 0.7, 0.3, 1.0, -0.4])
    for s in panel.sliders:
        assert s.min <= 0 <= s.max
        assert abs(s.value / s.step - round(s.value / s.step)) < 1e-9  # the browser shows what the kernel has
    n_updates = len(panel.latencies)
    panel.set_q(np.zeros(6))
    assert len(panel.latencies) == n_updates + 1  # one redraw for six sliders
    # the course's own reference value from Son's eq 2.7 (the thesis prints no numeric pose):
    # P = (a2 + a3, d3, d4) = (45.1, 12.5, 43.2) cm at q = 0
    np.testing.assert_allclose(panel.position, [0.451, 0.125, 0.432], atol=1e-12)
    assert "P = (+0.4510, +0.1250, +0.4320) m" in panel.table.value
    with pytest.raises(ValueError, match=r"shape \(6,\)"):
        panel.set_q([0.0])
    with pytest.raises(ValueError, match="finite joint angles"):
        JointSliders(robot, viewer=panel.viewer, q=[0.0] * 5, scene=False)
    with pytest.raises(ValueError, match="6-joint robot"):
        JointSliders(load_robot("planar_2r"), viewer=panel.viewer, scene=False)
    assert "JointSliders of 'PUMA 600" in repr(panel)


class FakeClock:
    """A clock for ``clock=...``: every reading is ``cost`` s after the one before (a slider update reads it twice)."""

    def __init__(self, cost=0.0):
        self.t, self.cost = 0.0, cost

    def __call__(self):
        self.t += self.cost
        return self.t


def test_sliders_adapt_in_both_directions():
    """Slow updates coalesce (update on release); quick ones bring continuous updates back, every time."""
    robot = load_robot("planar_2r")
    clock = FakeClock(0.002)
    panel = JointSliders(robot, viewer=viz.Viewer(robot, live=False), scene=False, budget_s=0.05, clock=clock)
    values = iter(np.arange(1, 400) * panel.sliders[0].step)

    def drag(n, cost):
        clock.cost = cost
        states = []
        for _ in range(n):
            panel.sliders[0].value = float(next(values))
            states.append(panel.throttled)
        return states

    assert drag(10, 0.002) == [False] * 10 and all(s.continuous_update for s in panel.sliders)
    assert panel.latencies[-1] == pytest.approx(0.002)
    slow = drag(5, 0.2)
    assert slow == [False, False, True, True, True]       # median of the last five: one stall is not enough
    assert not any(s.continuous_update for s in panel.sliders)
    quick = drag(5, 0.002)
    assert quick == [True, True, False, False, False]     # back to continuous once quick again
    assert all(s.continuous_update for s in panel.sliders)
    assert drag(1, 0.2) == [False]                        # a single stall does not switch
    assert drag(5, 0.04)[-1] is False                     # between half the budget and the budget: unchanged
    assert drag(5, 0.2)[-1] is True and drag(5, 0.03)[-1] is True  # not quick enough to switch back (hysteresis)
    assert drag(5, 0.01)[-1] is False


def test_slow_redraws_switch_to_update_on_release():
    robot = load_robot("planar_2r")
    fast = JointSliders(robot, viewer=viz.Viewer(robot, live=False), scene=False, budget_s=float("inf"))
    fast.sliders[0].value = 0.5
    assert not fast.throttled and all(s.continuous_update for s in fast.sliders)
    slow = JointSliders(robot, viewer=viz.Viewer(robot, live=False), scene=False, budget_s=0.0)
    assert slow.throttled and not any(s.continuous_update for s in slow.sliders)


def test_static_scene_is_rewritten_on_release(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    robot = load_robot("planar_2r")
    panel = JointSliders(robot, viewer=viz.Viewer(robot, live=False, name="panel"))
    assert panel.throttled  # a static page is rewritten per pose: update on release only
    page = tmp_path / "viewer_panel.html"
    first = page.read_text()
    panel.sliders[1].value = 1.0
    assert page.read_text() != first
    _agrees_with_kinematics(robot, panel)
    _report("planar_2r, static viewer rewriting its HTML page", panel.latencies)


def test_live_slider_updates(clean_server):
    """The number the issue asks for: slider -> live meshcat scene, measured here and printed."""
    robot = load_robot("puma600")
    panel = JointSliders(robot, viewer=viz.Viewer(robot, live=True))
    assert panel.viewer.live and panel.viewer.url in panel._scene.value and "run the cell to make it live" in panel._scene.value
    grid = np.arange(-60, 61, 3) * panel.sliders[0].step
    for i in (0, 1, 2, 4):
        for v in grid:
            panel.sliders[i].value = float(v)
    _agrees_with_kinematics(robot, panel)
    assert panel.viewer.live and len(panel.latencies) == 1 + 4 * grid.size
    _report("puma600, live meshcat viewer", panel.latencies[1:])


def test_frame_table_html():
    robot = load_robot("irb140")
    T = kinematics.link_frames(robot, np.zeros(6))
    text = frame_table_html(T, kinematics.rpy_angles(T[-1]))
    assert text.count("<tr>") == 8 and "psi_x" in text


def test_sliders_drive_only_their_viewer(clean_server):
    """Two panels in one kernel, PUMA and IRB 140: a slider moves its own viewer's scene and no other."""
    puma, irb = load_robot("puma600"), load_robot("irb140")
    a = JointSliders(puma, viewer=viz.Viewer(puma, live=True, name="puma"))
    b = JointSliders(irb, viewer=viz.Viewer(irb, live=True, name="irb"))
    assert a.viewer.scene_id != b.viewer.scene_id and a.viewer.url in a._scene.value and b.viewer.url in b._scene.value
    before_b = b.viewer.frames_T.copy()
    sent = []
    request = b.viewer._window.request            # what b's window sends to the server
    b.viewer._window.request = lambda frames: (sent.append(frames), request(frames))[1]
    a.sliders[1].value = float(np.round(0.7 / a.sliders[1].step) * a.sliders[1].step)
    assert sent == [] and np.array_equal(b.viewer.frames_T, before_b)
    _agrees_with_kinematics(puma, a)
    b.sliders[2].value = float(np.round(-0.4 / b.sliders[2].step) * b.sliders[2].step)
    assert sent and all(f[-1] == b.viewer.scene_id.encode() for f in sent)
    _agrees_with_kinematics(irb, b)
    np.testing.assert_allclose(a.q[1], a.sliders[1].value)


def test_saved_notebooks_keep_the_fallbacks_not_the_widget_views(tmp_path, monkeypatch):
    """What the pre-save hook of `make lab` writes: a panel's snapshot and table, a line for other widgets."""
    from course_lib.viz.saving import CONTROLS_NOTE, WIDGET_VIEW, pre_save_hook

    monkeypatch.chdir(tmp_path)   # the static viewer writes its page here
    robot = load_robot("puma600")
    panel = JointSliders(robot, viewer=viz.Viewer(robot, live=False), q=[0.1, -0.5, 0.7, 0.3, 1.0, -0.4])
    bundle = panel._repr_mimebundle_()
    assert WIDGET_VIEW in bundle and bundle[WIDGET_VIEW]["model_id"] == panel.widget.model_id
    assert "data:image/png;base64," in bundle["text/html"] and "run the cell" in bundle["text/html"]
    assert "P = (" in bundle["text/html"] and "<iframe" not in bundle["text/html"]
    import ipywidgets

    generic = ipywidgets.IntSlider()._repr_mimebundle_()
    nb = {"metadata": {"widgets": {"state": {}}}, "cells": [
        {"cell_type": "code", "outputs": [{"output_type": "display_data", "data": dict(bundle), "metadata": {}},
                                          {"output_type": "display_data", "data": dict(generic), "metadata": {}},
                                          {"output_type": "stream", "name": "stdout", "text": "hello"}]},
        {"cell_type": "markdown", "source": "x"}]}
    model = {"type": "notebook", "content": nb}
    pre_save_hook(model, path="x.ipynb", contents_manager=None)
    first, second, third = nb["cells"][0]["outputs"]
    assert "widgets" not in nb["metadata"]
    assert set(first["data"]) == {"text/html", "text/plain"} and first["data"]["text/html"] == bundle["text/html"]
    assert second["data"] == {"text/plain": CONTROLS_NOTE}
    assert third == {"output_type": "stream", "name": "stdout", "text": "hello"}
    pre_save_hook({"type": "file", "content": "text"})   # other files pass untouched


def test_playback_controls_say_what_they_are_when_saved():
    from types import SimpleNamespace

    robot = load_robot("planar_2r")
    viewer = viz.Viewer(robot, live=False)
    viewer.animate(SimpleNamespace(t=np.linspace(0, 2, 21), q=np.zeros((21, 2))))
    bundle = viewer.playback._repr_mimebundle_()
    assert bundle["text/plain"].startswith("Playback controls") and "2.00 s" in bundle["text/plain"]


def test_parameter_explorer_reruns_and_redraws_plot_and_arm():
    from types import SimpleNamespace

    from course_lib.widgets import ParameterExplorer
    import ipywidgets

    robot = load_robot("planar_2r")
    calls = []

    def run(amplitude, duration):
        calls.append((amplitude, duration))
        t = np.linspace(0.0, duration, 51)
        return SimpleNamespace(t=t, q=np.outer(np.sin(t), [amplitude, -amplitude]))

    def draw(result, fig):
        ax = fig.add_subplot()
        ax.plot(result.t, result.q[:, 0], label="q1")
        ax.legend()
        return f"peak {np.max(np.abs(result.q)):.2f} rad"

    clock = FakeClock(0.12)
    explorer = ParameterExplorer(run, {"amplitude": ipywidgets.FloatSlider(value=0.5, min=0, max=2, step=0.1),
                                       "duration": ipywidgets.FloatSlider(value=2.0, min=0.5, max=4, step=0.5)},
                                 draw, viewer=viz.Viewer(robot, live=False), clock=clock)
    assert calls == [(0.5, 2.0)] and all(not c.continuous_update for c in explorer.controls.values())
    first_png = bytes(explorer.image.value)
    assert first_png.startswith(b"\x89PNG") and "peak 0.50 rad" in explorer.status.value
    assert explorer.playback.play.value == 0 and explorer.playback.slider.max == 40   # 2 s at 20 fps
    explorer.controls["amplitude"].value = 1.5
    explorer.controls["duration"].value = 4.0
    assert calls[-1] == (1.5, 4.0) and bytes(explorer.image.value) != first_png
    assert explorer.playback.slider.max == 80 and explorer.playback.play.value == 0 and not explorer.playback.play.playing
    np.testing.assert_allclose(explorer.viewer.q, [0.0, 0.0])             # paused at t = 0
    explorer.playback.seek(4.0)
    np.testing.assert_allclose(explorer.viewer.q, 1.5 * np.sin(4.0) * np.array([1, -1]), atol=1e-12)
    assert explorer.latencies == [pytest.approx(0.12 * 3)] * 3 and "0.36 s" in explorer.status.value
    bundle = explorer._repr_mimebundle_()
    assert "run the cell to use them" in bundle["text/html"] and "amplitude = 1.5" in bundle["text/plain"]
    with pytest.raises(ValueError, match="at least one"):
        ParameterExplorer(run, {}, draw)


def _shown_error(errors, kind: str, message: str, what: str) -> None:
    """The panel shows the error: visible, its type and message in one line, what was not done, the traceback."""
    html = errors.widget.value
    assert errors.widget.layout.display != "none" and type(errors.last).__name__ == kind
    assert f"<b>{kind}: {message}</b>" in html and what in html, html
    assert "<details><summary>traceback</summary>" in html and "Traceback (most recent call last)" in html


def test_a_parameter_explorers_callback_shows_its_error_in_the_panel():
    """A control's callback that raises (as notebook 05's did under a lingering exercise guard) shows the
    error under the controls, the previous plot kept; the next good value redraws and clears it."""
    from types import SimpleNamespace

    import ipywidgets

    from course_lib.widgets import ParameterExplorer

    def run(offset):
        if offset > 1.0:
            raise RuntimeError(f"no run for offset {offset:g} <rad>")
        t = np.linspace(0.0, 1.0, 21)
        return SimpleNamespace(t=t, q=np.outer(t, [offset, 0.0]))

    def draw(result, fig):
        fig.add_subplot().plot(result.t, result.q[:, 0])

    robot = load_robot("planar_2r")
    slider = ipywidgets.FloatSlider(value=0.5, min=0, max=2, step=0.25)
    explorer = ParameterExplorer(run, {"offset": slider}, draw, viewer=viz.Viewer(robot, live=False))
    assert explorer.errors.last is None and explorer.errors.widget.layout.display == "none"
    assert explorer.errors.widget in explorer.widget.children[0].children[0].children    # in the controls' column
    first = bytes(explorer.image.value)
    slider.value = 1.5                                   # as the browser sets it: the callback raises
    _shown_error(explorer.errors, "RuntimeError", "no run for offset 1.5 &lt;rad&gt;",
                 "the plot and the arm still show the previous values")
    assert bytes(explorer.image.value) == first
    slider.value = 0.75
    assert explorer.errors.last is None and explorer.errors.widget.value == ""
    assert explorer.errors.widget.layout.display == "none" and bytes(explorer.image.value) != first


def test_joint_sliders_and_playback_show_a_callbacks_error_in_their_panel(monkeypatch):
    from types import SimpleNamespace

    robot = load_robot("planar_2r")
    panel = JointSliders(robot, viewer=viz.Viewer(robot, live=False), scene=False)
    good_show = panel.viewer.show

    def show(q):
        if q[0] > 1.0:
            raise ValueError(f"cannot draw q1 = {q[0]:.3f} rad")
        good_show(q)

    monkeypatch.setattr(panel.viewer, "show", show)
    panel.sliders[0].value = float(90 * panel.sliders[0].step)
    _shown_error(panel.errors, "ValueError", "cannot draw q1 = 1.571 rad",
                 "the arm and the table still show the previous angles")
    panel.sliders[0].value = 0.0
    assert panel.errors.last is None and panel.errors.widget.layout.display == "none"

    viewer = viz.Viewer(robot, live=False)
    viewer.animate(SimpleNamespace(t=np.linspace(0, 2, 21), q=np.outer(np.linspace(0, 2, 21), [1.0, 0.0])))
    playback = viewer.playback
    monkeypatch.setattr(viewer, "show", show)
    late, early = (int(np.argmin(np.abs(playback.t - s))) for s in (1.5, 0.5))
    playback.slider.value = late                         # t = 1.5 s, q1 = 1.5 rad: the redraw raises
    _shown_error(playback.errors, "ValueError", "cannot draw q1 = 1.500 rad", "this frame was not drawn")
    assert playback.errors.widget in playback.widget.children
    playback.slider.value = early
    assert playback.errors.last is None and playback.label.value.startswith("t = 0.50 s")
