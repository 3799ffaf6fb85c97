"""The meshcat viewer: scene geometry, poses, animation, standalone HTML, and the server we manage.

The browser itself is exercised in ``test_browser.py``; here everything is read back from the
viewer's own copy of the scene (the same commands the page receives) and from the server process.
"""
from __future__ import annotations

import base64
import dataclasses
import json
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import time
import urllib.parse
import urllib.request
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from course_lib import kinematics, load_robot, robot_files, viz

umsgpack = pytest.importorskip("umsgpack")
pytest.importorskip("meshcat")

ROOT = Path(__file__).resolve().parents[1]
ROBOTS = [p.stem for p in robot_files()]


def _gone(pid: int, timeout: float) -> bool:
    """True once process ``pid`` has exited (gone, or a zombie), polling up to ``timeout`` s."""
    end = time.monotonic() + timeout
    while True:
        try:
            with open(f"/proc/{pid}/stat") as fh:
                state = fh.read().rsplit(")", 1)[1].split()[0]
            if state == "Z":
                return True
        except FileNotFoundError:
            return True
        except OSError:
            try:
                os.kill(pid, 0)
            except ProcessLookupError:
                return True
        if time.monotonic() > end:
            return False
        time.sleep(0.05)


def _our_servers() -> list[int]:
    """Pids of course_lib meshcat servers started by this process."""
    pids = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            cmd = (d / "cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        launcher = any(a == b"course_lib.meshcat_server" or a.endswith(b"/meshcat_server.py") for a in cmd)
        if launcher and b"--parent-pid" in cmd and cmd[cmd.index(b"--parent-pid") + 1] == str(os.getpid()).encode():
            if not _gone(int(d.name), 0):
                pids.append(int(d.name))
    return pids


@pytest.fixture
def server_env(monkeypatch):
    """A clean slate: no server before, none left after."""
    viz.stop_server()
    monkeypatch.delenv("COURSE_LIB_MESHCAT_PORT", raising=False)
    monkeypatch.delenv("COURSE_LIB_VIEWER", raising=False)
    monkeypatch.setenv("COURSE_LIB_VIEWER_TIMEOUT", "5")
    yield
    viz.stop_server()


def _decode(packed: bytes) -> dict:
    return umsgpack.unpackb(packed)


def _node(viewer, path):
    node = viewer._window.tree
    for part in [p for p in path.split("/") if p]:
        assert part in node, f"no scene node {path!r}"
        node = node[part]
    return node


def _transform(viewer, path) -> np.ndarray:
    return np.array(_decode(_node(viewer, path).transform)["matrix"]).reshape(4, 4).T


def _world(viewer, item_path, k) -> np.ndarray:
    return _transform(viewer, f"/meshcat/{viewer.name}/frame{k}") @ _transform(viewer, item_path)


# ------------------------------------------------------------------------------------------ scene


@pytest.mark.parametrize("name", ROBOTS)
def test_scene_builds_for_every_robot_file(name):
    robot = load_robot(name)
    viewer = viz.Viewer(robot, live=False)
    paths = set(viewer.scene_paths())
    base = "/meshcat/robot"
    for i in range(1, robot.n + 1):
        if robot.links[i - 1].prismatic:      # the rail on link i-1, the carriage on link i
            assert f"{base}/frame{i - 1}/rail{i}" in paths and f"{base}/frame{i}/joint{i}" in paths
        else:
            assert f"{base}/frame{i - 1}/joint{i}" in paths
        assert f"{base}/frame{i}/triad_z" in paths
        if robot.links[i - 1].mass > 0:
            assert f"{base}/frame{i}/com" in paths
        else:
            assert f"{base}/frame{i}/com" not in paths
    assert f"{base}/frame0/base" in paths and f"{base}/frame{robot.n}/origin" in paths
    rng = np.random.default_rng(6)
    q = rng.uniform(-np.pi, np.pi, robot.n)
    viewer.show(q)
    T = kinematics.link_frames(robot, q)
    for k in range(1, robot.n + 1):
        np.testing.assert_allclose(_transform(viewer, f"{base}/frame{k}"), T[k], atol=1e-12)
    np.testing.assert_allclose(viewer.frames_T, T)
    np.testing.assert_array_equal(viewer.q, q)


@pytest.mark.parametrize("name", ROBOTS)
def test_joint_cylinders_lie_on_the_joint_axes(name):
    robot = load_robot(name)
    q = np.random.default_rng(7).uniform(-2, 2, robot.n)
    viewer = viz.Viewer(robot, live=False, q=q)
    axes, points = kinematics.joint_axes(robot, q)
    for i in range(robot.n):
        if robot.links[i].prismatic:          # the rail runs along the axis through the joint origin
            W = _world(viewer, f"/meshcat/robot/frame{i}/rail{i + 1}", i)
            np.testing.assert_allclose(W[:3, 1], axes[i], atol=1e-12)
            off = W[:3, 3] - points[i]
            np.testing.assert_allclose(off - (off @ axes[i]) * axes[i], 0.0, atol=1e-12)
            continue
        W = _world(viewer, f"/meshcat/robot/frame{i}/joint{i + 1}", i)
        np.testing.assert_allclose(W[:3, 1], axes[i], atol=1e-12)  # a meshcat cylinder runs along its y axis
        np.testing.assert_allclose(W[:3, 3], points[i], atol=1e-12)


@pytest.mark.parametrize("name", ROBOTS)
def test_link_solids_join_consecutive_frame_origins(name):
    """The pieces of link i form one polyline from the origin of frame i-1 to the origin of frame i."""
    robot = load_robot(name)
    _check_link_polylines(robot, np.random.default_rng(8).uniform(-2, 2, robot.n))


def _check_link_polylines(robot, q):
    """Link i's pieces join frame i-1's origin to frame i's; a prismatic joint's slide d + q is the carriage's
    distance from the joint origin, along the axis, where the rail is."""
    viewer = viz.Viewer(robot, live=False, q=q)
    T = kinematics.link_frames(robot, q)
    axes, points = kinematics.joint_axes(robot, q)
    by_name = {(it.frame, it.name): it for it in viz.scene_items(robot)}
    for i in range(1, robot.n + 1):
        start = T[i - 1][:3, 3]
        for k, nm in ((i - 1, f"link{i}_a"), (i, f"link{i}_d"), (i, f"link{i}")):
            if nm == f"link{i}" and robot.links[i - 1].prismatic:
                np.testing.assert_allclose(start, points[i - 1], atol=1e-12)
                slide = robot.links[i - 1].d + q[i - 1]
                start = start + slide * axes[i - 1]
                carriage = _world(viewer, f"/meshcat/robot/frame{i}/joint{i}", i)
                np.testing.assert_allclose(carriage[:3, 3], start, atol=1e-12)
                np.testing.assert_allclose(carriage[:3, 1], axes[i - 1], atol=1e-12)
            if (k, nm) not in by_name:
                continue
            W = _world(viewer, f"/meshcat/robot/frame{k}/{nm}", k)
            half = 0.5 * by_name[(k, nm)].size[0] * W[:3, 1]
            np.testing.assert_allclose(W[:3, 3] - half, start, atol=1e-12)
            start = W[:3, 3] + half
        np.testing.assert_allclose(start, T[i][:3, 3], atol=1e-12)


def _prismatic_arm(seed=4, convention="standard"):
    from course_lib.random_robot import random_robot

    robot = random_robot(seed, n=3, convention=convention, prismatic=(1,), base=True, tool=True)
    links = list(robot.links)
    links[1] = dataclasses.replace(links[1], q_limits=(-0.2, 0.3))
    return robot.replace(links=tuple(links))


@pytest.mark.parametrize("convention", ["standard", "modified"])
def test_prismatic_joint_slides_the_drawing_along_its_axis(convention):
    """Two poses that differ only in a prismatic q: every point drawn on the links beyond it moves by exactly
    the slide along the joint axis, everything before it stays; the rail spans the limits and the polylines
    follow q (not the constant d)."""
    from course_lib.viz.geometry import world_points

    robot = _prismatic_arm(convention=convention)
    items = viz.scene_items(robot)
    q_a = np.array([0.4, -0.15, 0.7])
    q_b = q_a + np.array([0.0, 0.37, 0.0])
    Ta, Tb = kinematics.link_frames(robot, q_a), kinematics.link_frames(robot, q_b)
    axes, points = kinematics.joint_axes(robot, q_a)
    R = viz.gravity_up_rotation(robot)
    for it in items:
        pa, pb = world_points(robot, Ta, [it]), world_points(robot, Tb, [it])
        expected = 0.37 * (R @ axes[1]) if it.frame >= 2 else np.zeros(3)
        np.testing.assert_allclose(pb - pa, np.broadcast_to(expected, pa.shape), atol=1e-12, err_msg=it.name)
    rail = {it.name: it for it in items}["rail2"]
    W = Ta[rail.frame] @ rail.pose
    half = 0.5 * rail.size[0] * W[:3, 1]
    ends = sorted(float((e - points[1]) @ axes[1]) for e in (W[:3, 3] - half, W[:3, 3] + half))
    d = robot.links[1].d
    np.testing.assert_allclose(ends, [min(0.0, d - 0.2), max(0.0, d + 0.3)], atol=1e-12)
    for q in (q_a, q_b):
        _check_link_polylines(robot, q)


def test_tool_sphere_at_forward_kinematics_and_base_disc_at_the_base_origin():
    """With a base and a tool: frame 0's node is the base, the red sphere sits at forward_kinematics(q) (which
    includes the tool) with the tool's triad there, and the grey disc at the base (world) origin with a post
    up to DH frame 0."""
    robot = _prismatic_arm(seed=9)
    assert robot.base != robot.tool
    q = np.array([0.3, 0.1, -0.8])
    viewer = viz.Viewer(robot, live=False, q=q)
    np.testing.assert_allclose(_transform(viewer, "/meshcat/robot/frame0"), np.array(robot.base), atol=1e-15)
    n = robot.n
    fk = kinematics.forward_kinematics(robot, q)
    np.testing.assert_allclose(_world(viewer, f"/meshcat/robot/frame{n}/origin", n)[:3, 3], fk[:3, 3], atol=1e-12)
    for j, axis in enumerate("xyz"):
        W = _world(viewer, f"/meshcat/robot/frame{n}/tool_triad_{axis}", n)
        np.testing.assert_allclose(W[:3, 1], fk[:3, j], atol=1e-12)
    disc = _world(viewer, "/meshcat/robot/frame0/base", 0)
    r = 0.035 * viz.arm_scale(robot)
    np.testing.assert_allclose(disc[:3, 3], [0.0, 0.0, -0.25 * r], atol=1e-12)
    np.testing.assert_allclose(disc[:3, 1], [0.0, 0.0, 1.0], atol=1e-12)
    post = _world(viewer, "/meshcat/robot/frame0/base_post", 0)
    half = 0.5 * {it.name: it for it in viz.scene_items(robot)}["base_post"].size[0] * post[:3, 1]
    np.testing.assert_allclose(post[:3, 3] - half, 0.0, atol=1e-12)
    np.testing.assert_allclose(post[:3, 3] + half, np.array(robot.base)[:3, 3], atol=1e-12)
    plain = set(viz.Viewer(load_robot("puma600"), live=False).scene_paths())   # identity base and tool: no extras
    assert not any(p.endswith(("base_post", "tool_post")) or "tool_triad" in p for p in plain)


def test_sizes_scale_with_the_arm_and_colours_are_set():
    small, large = load_robot("puma600"), load_robot("planar_2r")
    r_small = {it.name: it for it in viz.scene_items(small)}["link2"].size[1]
    r_large = {it.name: it for it in viz.scene_items(large)}["link2"].size[1]
    assert r_large / r_small == pytest.approx(viz.arm_scale(large) / viz.arm_scale(small))
    viewer = viz.Viewer(small, live=False)
    obj = _decode(_node(viewer, "/meshcat/robot/frame0/joint1").object)
    assert obj["object"]["materials"][0]["color"] == viz.COLORS["joint"]


def test_options_frames_com_payload():
    robot = load_robot("irb140")
    bare = set(viz.Viewer(robot, live=False, frames=False, com=False).scene_paths())
    assert not any("triad" in p or p.endswith("/com") for p in bare)
    viewer = viz.Viewer(robot, live=False, payload=(1.0, [0.0, 0.0, 0.05]))
    assert "/meshcat/robot/frame6/payload" in viewer.scene_paths()
    np.testing.assert_allclose(_transform(viewer, "/meshcat/robot/frame6/payload")[:3, 3], [0, 0, 0.05])
    default_point = viz.Viewer(robot, live=False, payload=(1.0, None))
    np.testing.assert_allclose(_transform(default_point, "/meshcat/robot/frame6/payload")[:3, 3], robot.links[-1].com)
    with pytest.raises(ValueError, match="payload mass"):
        viz.Viewer(robot, live=False, payload=(-1.0, None))
    with pytest.raises(ValueError, match="payload point"):
        viz.Viewer(robot, live=False, payload=(1.0, [0.0, 1.0]))
    with pytest.raises(ValueError, match="payload must be"):
        viz.Viewer(robot, live=False, payload=3.0)


def test_show_rejects_bad_poses():
    viewer = viz.Viewer(load_robot("puma600"), live=False)
    with pytest.raises(ValueError, match=r"shape \(6,\)"):
        viewer.show([0.0, 1.0])
    with pytest.raises(ValueError, match="one pose"):
        viewer.show(np.zeros((3, 6)))
    with pytest.raises(ValueError, match="finite"):
        viewer.show([0, 0, np.nan, 0, 0, 0])
    with pytest.raises(ValueError, match="name"):
        viz.Viewer(load_robot("puma600"), live=False, name="///")


# ------------------------------------------------------------------------------------------ animation


def _result(robot, n_samples=201, t_final=2.0):
    t = np.linspace(0.0, t_final, n_samples)
    q = np.outer(np.sin(2 * np.pi * t / t_final), np.linspace(0.3, 1.0, robot.n))
    return SimpleNamespace(t=t, q=q)


def test_animation_frames_follow_the_result():
    robot = load_robot("puma600")
    res = _result(robot)
    viewer = viz.Viewer(robot, live=False)
    frames = viewer.animate(res, fps=30)
    assert frames == 61  # 2 s at 30 frames per second, both ends included
    anim = _decode(_node(viewer, "/").animation)   # the exported page's own player
    assert anim["type"] == "set_animation" and anim["options"]["play"] is True
    clips = {a["path"]: a["clip"] for a in anim["animations"]}
    assert set(clips) == {f"/meshcat/robot/frame{k}" for k in range(1, robot.n + 1)} | set(CAMERA_CLIPS)
    clip = clips["/meshcat/robot/frame6"]
    assert clip["fps"] == pytest.approx(30.0)
    pos = {tr["name"]: tr for tr in clip["tracks"]}[".position"]["keys"]
    assert len(pos) == frames
    T = kinematics.link_frames(robot, res.q)
    for f in (0, 15, 60):  # frame f shows time f/30 s = sample 100 f / 30 ... exactly on the grid for 0, 15, 60
        sample = int(round(f / 30 / (res.t[1] - res.t[0])))
        np.testing.assert_allclose(pos[f]["value"], T[sample, 6, :3, 3], atol=1e-12)
    # the notebook's controls: paused at t = 0, the slider steps through the same frames
    controls = viewer.playback
    assert controls.play.value == 0 and not controls.play.playing and controls.slider.max == frames - 1
    np.testing.assert_allclose(viewer.q, res.q[0])
    controls.slider.value = 15         # as the browser's slider: the viewer and the label follow
    np.testing.assert_allclose(viewer.frames_T[6, :3, 3], pos[15]["value"], atol=1e-12)
    assert controls.label.value.startswith("t = 0.50 s")
    controls.goto(30)                  # from the kernel: both controls move
    assert controls.play.value == controls.slider.value == 30 and controls.label.value.startswith("t = 1.00 s")
    np.testing.assert_allclose(viewer.frames_T[6, :3, 3], pos[30]["value"], atol=1e-12)
    controls.speed.value = 4.0
    assert controls.play.interval / controls.play.step == pytest.approx(1000 / 30 / 4, rel=0.05)  # ms per frame


#: The clips of an exported animation that move its camera (Viewer.set_camera's three nodes).
CAMERA_CLIPS = ("/meshcat/robot", "/Grid", "/Cameras/default/rotated/<object>")


def _held(keys, frame):
    """A track's value at ``frame``: its last key at or before it (the camera's moves are held between keys)."""
    return [k["value"] for k in keys if k["time"] <= frame][-1]


def test_the_camera_follows_the_arm_moved_by_sliders():
    """Sliders take the arm to the ends of its joint ranges: after every move it is wholly in view, and spans at
    least half of the view's height or width unless the camera was just framed on that very pose (an arm
    pointing at the camera may look shorter even then); the camera stays put while a small move keeps it so."""
    from course_lib.viz.geometry import camera_view, view_fill
    from course_lib.widgets import JointSliders

    for name in ("puma600", "irb140", "so101"):
        robot = load_robot(name)
        viewer = viz.Viewer(robot, live=False)
        panel = JointSliders(robot, viewer=viewer, scene=False)
        rng = np.random.default_rng(26)
        extremes = [[s.min if rng.random() < 0.5 else s.max for s in panel.sliders] for _ in range(6)]
        moved = 0
        for pose in extremes:
            before = viewer.camera
            for slider, value in zip(panel.sliders, pose):       # one joint at a time, as a student drags
                slider.value = float(value)
                height, width, inside = view_fill(robot, viewer.frames_T, viewer.camera, viewer._items)
                assert inside, (name, viewer.q.tolist(), height, width)
                if max(height, width) < 0.5:
                    best = camera_view(robot, viewer.frames_T, items=viewer._items)
                    np.testing.assert_allclose(np.r_[viewer.camera], np.r_[best], atol=1e-12,
                                               err_msg=f"{name}: the arm is small in an old view")
            moved += viewer.camera is not before
        assert moved, f"{name}: the camera never moved for poses at the ends of the joint ranges"
        still = viewer.camera
        panel.sliders[0].value = panel.sliders[0].value - 0.02        # a small move: the camera stays
        assert viewer.camera is still
        np.testing.assert_allclose(_transform(viewer, f"/meshcat/{viewer.name}")[:3, 3], -still[0], atol=1e-12)


def test_the_exported_animation_moves_its_camera_with_the_arm():
    """A run that turns every joint by several radians: the exported page's camera keys keep the arm wholly in
    view at every frame, and the live controls' camera agrees with them."""
    from course_lib.viz.geometry import view_fill

    robot = load_robot("puma600")
    t = np.linspace(0.0, 4.0, 201)
    run = SimpleNamespace(t=t, q=np.outer(t, [1.5, 0.8, -0.9, 1.0, 1.2, 2.0]))
    viewer = viz.Viewer(robot, live=False, name="robot")
    frames = viewer.animate(run, fps=10)
    clips = {a["path"]: a["clip"] for a in _decode(_node(viewer, "/").animation)["animations"]}
    keys = {path: {tr["name"]: tr["keys"] for tr in clips[path]["tracks"]} for path in CAMERA_CLIPS}
    assert len(keys["/Grid"][".position"]) > 2, "the camera never moved during a run that leaves the first view"
    T = kinematics.link_frames(robot, viewer.playback.q)
    for f in range(frames):
        target = -np.array(_held(keys["/meshcat/robot"][".position"], f))
        np.testing.assert_allclose(_held(keys["/Grid"][".position"], f), -target, atol=1e-12)
        x, z, minus_y = _held(keys["/Cameras/default/rotated/<object>"][".position"], f)
        height, width, inside = view_fill(robot, T[f], (target, np.array([x, -minus_y, z])), viewer._items)
        assert inside and max(height, width) >= 0.5, (f, height, width)
        np.testing.assert_allclose(viewer.run_cameras[f][0], target, atol=1e-12)


class _PlayingBrowser:
    """The browser side of a Playback's play and slider widgets: ``jslink`` keeps the two at one value,
    the player steps it, and every change is sent to the kernel, which reads it a few frames later."""

    def __init__(self, controls):
        self.controls = controls
        self.value = controls.play.value
        self.seen = [self.value]       # every value the browser's time slider showed, in order
        self.outbox = []               # (widget, value) sent to the kernel, not yet read there
        for widget in (controls.play, controls.slider):
            widget._send = self._from_kernel

    def _from_kernel(self, msg, buffers=None):
        if msg.get("method") == "update" and "value" in msg.get("state", {}):
            self._set(msg["state"]["value"])          # jslink: the other widget follows, and tells the kernel

    def _set(self, value):
        self.value = value
        self.seen.append(value)
        self.outbox += [(self.controls.play, value), (self.controls.slider, value)]

    def tick(self):
        """The player's timer: one frame on."""
        self._set(self.value + 1)

    def kernel_reads_one(self):
        widget, value = self.outbox.pop(0)
        widget._handle_msg({"content": {"data": {"method": "update", "state": {"value": value}}}})


def test_playing_in_the_browser_never_goes_back():
    """The browser plays ahead of the kernel; the kernel draws each frame it hears of and never writes an
    older index back (which jslink turned into a rewind of the player: 2 -> 4 -> 3 -> 5 s)."""
    robot = load_robot("planar_2r")
    viewer = viz.Viewer(robot, live=False)
    viewer.animate(_result(robot), fps=10)
    controls = viewer.playback
    browser = _PlayingBrowser(controls)
    drawn = []
    show = viewer.show
    viewer.show = lambda q: (drawn.append(np.array(q)), show(q))
    for _ in range(3):                  # the kernel is three frames behind
        browser.tick()
    for _ in range(2 * controls.slider.max):   # a rewound browser would never get to the end
        if browser.value >= controls.slider.max:
            break
        browser.tick()
        browser.kernel_reads_one()
        browser.kernel_reads_one()
    for _ in range(len(browser.outbox)):
        browser.kernel_reads_one()
    assert browser.seen == sorted(browser.seen), f"the browser's time went back: {browser.seen}"
    assert not browser.outbox, "the kernel's answers keep the browser busy"
    assert browser.seen[-1] == controls.slider.max
    assert controls.frame == controls.slider.max and controls.label.value.startswith("t = 2.00 s")
    np.testing.assert_allclose(drawn[-1], controls.q[-1])
    assert len(drawn) == controls.slider.max   # every frame drawn once, in order
    np.testing.assert_allclose(drawn, controls.q[1:])


def test_long_results_are_capped_and_bad_results_rejected():
    robot = load_robot("planar_2r")
    viewer = viz.Viewer(robot, live=False)
    assert viewer.animate(_result(robot, 5001, t_final=100.0), max_frames=300) == 300
    with pytest.raises(TypeError, match="attributes t"):
        viewer.animate(np.zeros((3, 2)))
    with pytest.raises(ValueError, match=r"result.q must have shape \(3, 2\)"):
        viewer.animate(SimpleNamespace(t=[0, 1, 2], q=np.zeros((3, 3))))
    with pytest.raises(ValueError, match="increase"):
        viewer.animate(SimpleNamespace(t=[0, 1, 1], q=np.zeros((3, 2))))


# ------------------------------------------------------------------------------------------ HTML


SRC_RE = re.compile(r"""<(script|link|img|iframe)\b[^>]*\b(src|href)\s*=\s*["']?\s*(https?:)?//""", re.I)


def test_export_html_is_standalone(tmp_path):
    robot = load_robot("irb140")
    pose = viz.export_html(robot, tmp_path / "pose.html", q=np.full(6, 0.2))
    anim = viz.export_html(robot, tmp_path / "anim.html", result=_result(robot))
    js = (Path(sys.modules["meshcat"].__file__).parent / "viewer" / "dist" / "main.min.js").read_text()
    for path in (pose, anim):
        text = path.read_text(encoding="utf-8")
        assert not SRC_RE.search(text), f"{path.name} loads something from the network"
        assert not re.search(r"<script[^>]*\bsrc\s*=", text, re.I), "every script is inlined"
        assert js.replace("</script", "<\\/script")[:2000] in text  # the installed package's viewer, inlined
        commands = re.findall(r'"([A-Za-z0-9+/=]{40,})"', text.split("var commands = [", 1)[1])
        decoded = [_decode(base64.b64decode(c)) for c in commands]
        kinds = {d["type"] for d in decoded}
        assert {"set_object", "set_transform", "set_property"} <= kinds
        print(f"{path.name}: {path.stat().st_size / 1e6:.2f} MB, {len(decoded)} commands")
    assert "set_animation" in anim.read_text() or any(
        _decode(base64.b64decode(c))["type"] == "set_animation"
        for c in re.findall(r'"([A-Za-z0-9+/=]{40,})"', anim.read_text().split("var commands = [", 1)[1]))


# ------------------------------------------------------------------------------------------ modes


def test_static_viewers_display_an_iframe(tmp_path, monkeypatch, server_env):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("COURSE_LIB_VIEWER", "static")
    assert viz.viewer_mode() == "static"
    viewer = viz.Viewer(load_robot("planar_2r"))
    assert not viewer.live and viewer.url is None and viz.current_server() is None
    shown = viewer.display()
    assert type(shown).__name__ == "IFrame" and shown.src.startswith("viewer_robot.html")
    assert (tmp_path / "viewer_robot.html").stat().st_size > 500_000
    monkeypatch.setenv("COURSE_LIB_VIEWER", "live")
    assert viz.viewer_mode() == "live"
    monkeypatch.setenv("COURSE_LIB_VIEWER", "sideways")
    with pytest.raises(ValueError, match="COURSE_LIB_VIEWER"):
        viz.viewer_mode()


def test_hub_sessions_are_live_through_the_proxy(monkeypatch, server_env):
    """On a hub the page is reached through the notebook server's origin: <prefix>proxy/<port>/<token>/scene/<id>/."""
    import importlib.util

    monkeypatch.delenv("COURSE_LIB_VIEWER_PROXY", raising=False)
    monkeypatch.setenv("JUPYTERHUB_SERVICE_PREFIX", "/user/someone/")
    has_proxy = importlib.util.find_spec("jupyter_server_proxy") is not None
    assert viz.viewer_mode() == ("live" if has_proxy else "static")
    viewer = viz.Viewer(load_robot("planar_2r"), live=True)
    port, token = viz.current_server().web_port, viz.current_server().token
    assert viewer.url == f"/user/someone/proxy/{port}/{token}/scene/{viewer.scene_id}/"
    monkeypatch.setenv("COURSE_LIB_VIEWER_PROXY", "direct")
    assert viewer.url == f"http://127.0.0.1:{port}/{token}/scene/{viewer.scene_id}/"
    monkeypatch.delenv("JUPYTERHUB_SERVICE_PREFIX")
    monkeypatch.setenv("COURSE_LIB_VIEWER_PROXY", "/lab/proxy/{port}")
    assert viewer.url == f"/lab/proxy/{port}/{token}/scene/{viewer.scene_id}/"
    monkeypatch.setenv("COURSE_LIB_VIEWER_PROXY", "/lab/proxy/")
    with pytest.raises(ValueError, match="COURSE_LIB_VIEWER_PROXY"):
        viewer.url
    monkeypatch.delenv("COURSE_LIB_VIEWER_PROXY")
    monkeypatch.setenv("BINDER_SERVICE_HOST", "10.0.0.1")
    assert viz.viewer_mode() == ("live" if has_proxy else "static")


def test_play_is_one_call(tmp_path, monkeypatch, server_env):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("COURSE_LIB_VIEWER", "static")
    robot = load_robot("puma600")
    shown = viz.play(robot, _result(robot), fps=10, name="sim")
    assert type(shown).__name__ == "IFrame"
    assert "set_animation" in {_decode(base64.b64decode(c))["type"] for c in re.findall(
        r'"([A-Za-z0-9+/=]{40,})"', (tmp_path / "viewer_sim.html").read_text().split("var commands = [", 1)[1])}
    with pytest.raises(TypeError, match="new viewer"):
        viz.play(robot, _result(robot), viewer=viz.Viewer(robot, live=False), frames=False)
    with pytest.raises(TypeError, match=r"play\(robot, result\) takes the arm first"):
        viz.play(_result(robot), robot)


# ------------------------------------------------------------------------------------------ server


def _server_scene(scene_id: str) -> list[dict]:
    """The commands the server holds for one scene (what a browser opening its page receives)."""
    import zmq

    sock = zmq.Context.instance().socket(zmq.REQ)
    sock.setsockopt(zmq.RCVTIMEO, 5000)
    sock.setsockopt(zmq.LINGER, 0)
    sock.connect(viz.current_server().zmq_url)
    try:
        sock.send_multipart([b"get_scene", scene_id.encode()])
        return [_decode(c) for c in umsgpack.unpackb(sock.recv())]
    finally:
        sock.close(linger=0)


def _server_frames(scene_id: str, name: str) -> dict[int, np.ndarray]:
    out = {}
    for cmd in _server_scene(scene_id):
        m = re.fullmatch(rf"/meshcat/{name}/frame(\d+)", cmd["path"])
        if cmd["type"] == "set_transform" and m:
            out[int(m[1])] = np.array(cmd["matrix"]).reshape(4, 4).T
    return out


def test_two_viewers_share_one_server_and_never_a_scene(server_env):
    """Viewers of different robots in one kernel: one server, one scene each, each keeps its robot."""
    puma, irb = load_robot("puma600"), load_robot("irb140")
    a = viz.Viewer(puma, live=True)
    b = viz.Viewer(irb, live=True)             # same name: still its own scene
    assert a.live and b.live and a.scene_id != b.scene_id
    server = viz.current_server()
    assert a.url != b.url and a.url == f"http://127.0.0.1:{server.web_port}/{server.token}/scene/{a.scene_id}/"
    assert _our_servers() == [viz.current_server().pid]
    q = np.full(6, 0.3)
    b.show(q)                                   # moving b leaves a where it was
    np.testing.assert_allclose(_server_frames(b.scene_id, "robot")[6], kinematics.link_frames(irb, q)[6], atol=1e-12)
    np.testing.assert_allclose(_server_frames(a.scene_id, "robot")[6], kinematics.link_frames(puma, np.zeros(6))[6],
                               atol=1e-12)
    c = viz.Viewer(puma, live=True)  # re-running a notebook cell
    assert _our_servers() == [viz.current_server().pid] and c.scene_id not in (a.scene_id, b.scene_id)
    page = urllib.request.urlopen(a.url, timeout=5).read().decode()
    assert "main.min.js" in page and a.scene_id in page and "location.pathname" in page
    js = urllib.request.urlopen(urllib.parse.urljoin(a.url, "../../static/main.min.js"), timeout=5).read()
    assert len(js) > 500_000
    a.close()                                   # a's page is gone, b's stays
    with pytest.raises(urllib.error.HTTPError, match="404"):
        urllib.request.urlopen(f"{server.web_url}{server.scene_path(a.scene_id)}", timeout=5)
    assert urllib.request.urlopen(b.url, timeout=5).status == 200


def test_browser_websocket_gets_its_scene_only(server_env):
    """What a page's websocket receives: its own scene first, then its own updates only."""
    import asyncio

    from tornado.websocket import websocket_connect

    a = viz.Viewer(load_robot("puma600"), live=True, name="a")
    b = viz.Viewer(load_robot("planar_2r"), live=True, name="b")
    server = viz.current_server()
    base = server.web_url.replace("http://", "ws://")

    async def first_messages(scene_id, n_after):
        ws = await websocket_connect(f"{base}{server.scene_path(scene_id)}ws")
        got = []
        n_scene = len(_server_scene(scene_id))
        for _ in range(n_scene):
            got.append(_decode(await ws.read_message()))
        b.show([0.4, 0.5])                      # an update of the other scene: never sent here
        a.show(np.full(6, 0.1))
        for _ in range(n_after):
            got.append(_decode(await ws.read_message()))
        ws.close()
        return got

    got = asyncio.run(first_messages(a.scene_id, 6))
    assert all(m["path"].startswith(("/meshcat/a", "/Cameras", "/Axes", "/Grid")) for m in got if "path" in m)
    assert any(m["path"].startswith("/meshcat/a/") for m in got) and not any("/meshcat/b" in m["path"] for m in got)
    assert {m["path"] for m in got[-6:]} == {f"/meshcat/a/frame{k}" for k in range(1, 7)}


def _non_loopback_address() -> str | None:
    try:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.connect(("192.0.2.1", 9))  # no packet is sent; this only picks the outgoing interface
            addr = s.getsockname()[0]
    except OSError:
        return None
    return None if addr.startswith("127.") else addr


def _listening_tcp(pid: int) -> list[str]:
    """``address:port`` of every TCP socket process ``pid`` listens on (its descriptors, /proc/net/tcp*)."""
    inodes = set()
    for fd in Path(f"/proc/{pid}/fd").iterdir():
        try:
            target = os.readlink(fd)
        except OSError:
            continue
        if target.startswith("socket:["):
            inodes.add(target[len("socket:["):-1])
    out = []
    for table in ("tcp", "tcp6"):
        for line in Path(f"/proc/{pid}/net/{table}").read_text().splitlines()[1:]:
            fields = line.split()
            if fields[3] == "0A" and fields[9] in inodes:       # 0A: LISTEN
                address, port = fields[1].split(":")
                if table == "tcp":
                    address = ".".join(str(b) for b in reversed(bytes.fromhex(address)))
                out.append(f"{address}:{int(port, 16)}")
    return out


def test_server_listens_on_localhost_only(server_env):
    """One TCP port, the web server's, on 127.0.0.1; the control socket is no TCP port at all."""
    viewer = viz.Viewer(load_robot("planar_2r"), live=True)
    server = viz.current_server()
    assert server.zmq_url.startswith("ipc://"), server.zmq_url
    assert _listening_tcp(server.pid) == [f"127.0.0.1:{server.web_port}"]
    with socket.create_connection(("127.0.0.1", server.web_port), timeout=2):
        pass
    addr = _non_loopback_address()
    if addr:
        with pytest.raises(OSError):
            socket.create_connection((addr, server.web_port), timeout=2).close()
    assert viewer.live


# ------------------------------------------------------------------------------------------ privacy


def _get(url: str) -> tuple[int, str]:
    """Status and body (with the headers) of a GET, errors included."""
    try:
        with urllib.request.urlopen(url, timeout=5) as r:
            return r.status, str(r.headers) + r.read().decode("utf-8", "replace")
    except urllib.error.HTTPError as exc:
        return exc.code, str(exc.headers) + exc.read().decode("utf-8", "replace")


def _wrong_tokens(token: str) -> list[str]:
    flipped = token[:-1] + ("A" if token[-1] != "A" else "B")
    return ["", "x", flipped, token[:-1], token + "x", token.upper() if token.upper() != token else token.lower()]


def test_nothing_is_served_without_the_token(server_env):
    """Another user on the machine (or through the notebook server's proxy) knows the port: without the
    token every page, asset, websocket and index answers 404 and names no scene."""
    import asyncio

    from tornado.httpclient import HTTPClientError
    from tornado.websocket import websocket_connect

    viewer = viz.Viewer(load_robot("planar_2r"), live=True)
    server = viz.current_server()
    root, token, sid = server.web_url, server.token, viewer.scene_id
    assert len(token) >= 22 and re.fullmatch(r"[A-Za-z0-9_-]+", token)   # >= 128 bits, URL-safe
    status, body = _get(viewer.url)
    assert status == 200 and sid in body                                    # the owner's page
    assert _get(f"{root}{token}/static/main.min.js")[0] == 200
    refused = [f"{root}{path}" for path in ("", "scene/", f"scene/{sid}/", f"scene/{sid}/ws", "static/main.min.js",
                                            "static/", "index.html", f"{token}/", f"{token}/scene/",
                                            f"{token}/static/")]
    for wrong in _wrong_tokens(token):
        refused += [f"{root}{wrong}/scene/{sid}/", f"{root}{wrong}/scene/{sid}", f"{root}{wrong}/static/main.min.js",
                    f"{root}{wrong}/"]
    for url in refused:
        status, body = _get(url)
        assert status == 404, f"{url} answered {status}"
        assert sid not in body and "robot-" not in body, f"{url} names a scene: {body[:300]}"

    async def socket_status(url):
        try:
            ws = await websocket_connect(url)
        except HTTPClientError as exc:
            return exc.code
        ws.close()
        return 101

    ws_root = root.replace("http://", "ws://")
    assert asyncio.run(socket_status(f"{ws_root}{token}/scene/{sid}/ws")) == 101
    for wrong in _wrong_tokens(token):
        assert asyncio.run(socket_status(f"{ws_root}{wrong}/scene/{sid}/ws")) == 404, wrong
    assert asyncio.run(socket_status(f"{ws_root}scene/{sid}/ws")) == 404
    assert viewer.live


def test_the_token_is_on_no_command_line_and_new_for_every_server(server_env):
    viewer = viz.Viewer(load_robot("planar_2r"), live=True)
    server = viz.current_server()
    old_url = viewer.url
    for name in ("cmdline", "environ"):        # /proc/<pid>/cmdline is world-readable
        assert server.token.encode() not in Path(f"/proc/{server.pid}/{name}").read_bytes(), name
    assert server.token not in repr(server)
    viz.stop_server()                          # as a kernel restart does
    again = viz.Viewer(load_robot("planar_2r"), live=True)
    fresh = viz.current_server()
    assert fresh.token != server.token
    # the old page's URL on the new server (the same port, should it come back there) is refused
    status, body = _get(old_url.replace(f":{server.web_port}/", f":{fresh.web_port}/"))
    assert status == 404 and viewer.scene_id not in body and again.scene_id not in body


def test_the_control_socket_is_a_private_unix_socket(server_env, monkeypatch):
    """The control socket lives in a fresh 0700 directory of the user's runtime folder, removed at exit."""
    import tempfile

    # a short folder, as a user's /run/user/<uid> is: a socket path has at most 107 bytes, and pytest's own
    # temporary folders (deeper under a parallel run) may leave too little room, so that the viewer passes
    # over the folder, as it should
    with tempfile.TemporaryDirectory(prefix="rt-") as short:
        runtime = Path(short)
        monkeypatch.setenv("XDG_RUNTIME_DIR", str(runtime))
        viewer = viz.Viewer(load_robot("planar_2r"), live=True)
        server = viz.current_server()
        folder = server.control_dir
        assert folder.parent == runtime and server.zmq_url == f"ipc://{folder}/control"
        info = folder.stat()
        assert info.st_mode & 0o777 == 0o700 and info.st_uid == os.getuid(), oct(info.st_mode)
        assert (folder / "control").is_socket()
        assert server.zmq_url not in Path(f"/proc/{server.pid}/cmdline").read_text()
        assert _server_scene(viewer.scene_id)       # the owner's kernel talks to it
        viz.stop_server()
        assert not folder.exists(), "the control socket's directory outlived its server"


OTHER_USER = """
import socket, sys, urllib.request, urllib.error
path, page = sys.argv[1], sys.argv[2]
try:
    s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    s.connect(path)
    print("control: connected")
except OSError as exc:
    print("control:", type(exc).__name__)
try:
    urllib.request.urlopen(page, timeout=5)
    print("page: 200")
except urllib.error.HTTPError as exc:
    print("page:", exc.code)
"""


#: A Python that any user may run (the test's own may sit in root's home); the script needs only the stdlib.
SYSTEM_PYTHON = "/usr/bin/python3"


@pytest.mark.skipif(os.geteuid() != 0 or not os.access(SYSTEM_PYTHON, os.X_OK),
                    reason=f"needs root (to run a process as another user) and {SYSTEM_PYTHON}")
def test_another_user_reaches_neither_the_control_socket_nor_a_page(server_env, monkeypatch):
    """As user nobody, on the same machine: the control socket refuses the connection, and the page's
    address without the token (all that the port gives away) answers 404."""
    import pwd
    import tempfile

    nobody = pwd.getpwnam("nobody")
    runtime = Path(tempfile.mkdtemp(prefix="viewer-runtime-"))
    try:
        runtime.chmod(0o755)                   # a runtime folder anyone may look into
        monkeypatch.setenv("XDG_RUNTIME_DIR", str(runtime))
        viewer = viz.Viewer(load_robot("planar_2r"), live=True)
        server = viz.current_server()
        socket_path = server.zmq_url.removeprefix("ipc://")
        out = subprocess.run([SYSTEM_PYTHON, "-c", OTHER_USER, socket_path, f"{server.web_url}scene/{viewer.scene_id}/"],
                             user=nobody.pw_uid, group=nobody.pw_gid, extra_groups=[], capture_output=True,
                             text=True, timeout=60, cwd="/", env={"PATH": os.environ.get("PATH", "")})
        assert out.returncode == 0, out.stderr
        assert out.stdout.split("\n")[:2] == ["control: PermissionError", "page: 404"], out.stdout
        assert viewer.live
    finally:
        viz.stop_server()
        shutil.rmtree(runtime, ignore_errors=True)


def test_close_stops_the_server(server_env):
    robot = load_robot("planar_2r")
    a = viz.Viewer(robot, live=True)
    b = viz.Viewer(robot, live=True, name="other")
    server = viz.current_server()
    a.close()
    assert server.alive, "another viewer still uses the server"
    b.close()
    assert not b.live and viz.current_server() is None
    assert _gone(server.pid, 5) and server.proc.returncode is not None
    with viz.Viewer(robot, live=True) as c:  # a later viewer starts a new one
        assert c.live and viz.current_server().pid != server.pid
    assert viz.current_server() is None


CHILD = """
import sys, time
sys.path.insert(0, {root!r})
from course_lib import viz
server = viz.start_server()
print("server pid", server.pid, flush=True)
time.sleep(120)
"""


def test_server_exits_when_its_parent_is_killed():
    child = subprocess.Popen([sys.executable, "-c", CHILD.format(root=str(ROOT))], stdout=subprocess.PIPE, text=True)
    try:
        line = ""
        while not line.startswith("server pid"):
            line = child.stdout.readline()
            assert line, "the child exited before starting the server"
        server_pid = int(line.split()[-1])
        assert not _gone(server_pid, 0)
        child.send_signal(signal.SIGKILL)
        child.wait(5)
        assert _gone(server_pid, 5), f"server {server_pid} outlived its killed parent"
    finally:
        child.kill()
        child.wait()
        child.stdout.close()


def test_taken_port_gives_a_clear_message_and_a_static_viewer(server_env, monkeypatch, capsys):
    with socket.socket() as blocker:
        blocker.bind(("127.0.0.1", 0))
        blocker.listen()
        port = blocker.getsockname()[1]
        with pytest.raises(viz.ViewerError, match=rf"did not start.*{port}"):
            viz.start_server(web_port=port)
        monkeypatch.setenv("COURSE_LIB_MESHCAT_PORT", str(port))
        viewer = viz.Viewer(load_robot("planar_2r"), live=True)
    out = capsys.readouterr().out
    assert "course_lib.viz: the meshcat server did not start" in out and str(port) in out
    assert not viewer.live and viz.current_server() is None
    viewer.show([0.1, 0.2])  # still works, static
    assert viewer.static_html().startswith("<!DOCTYPE html>")
    monkeypatch.setenv("COURSE_LIB_MESHCAT_PORT", "seven")
    with pytest.raises(viz.ViewerError, match="COURSE_LIB_MESHCAT_PORT"):
        viz.start_server()


def test_a_frozen_server_never_blocks_the_kernel(server_env, monkeypatch, capsys):
    monkeypatch.setenv("COURSE_LIB_VIEWER_TIMEOUT", "0.5")
    viewer = viz.Viewer(load_robot("planar_2r"), live=True)
    server = viz.current_server()
    os.kill(server.pid, signal.SIGSTOP)
    try:
        viewer.show([0.3, 0.4])  # returns after the timeout instead of hanging
    finally:
        if server.alive:
            os.kill(server.pid, signal.SIGCONT)
    assert not viewer.live
    assert "did not answer within 0.5 s and was stopped" in capsys.readouterr().out
    np.testing.assert_allclose(viewer.q, [0.3, 0.4])
    assert viewer.static_html()
    assert not server.alive and viz.current_server() is None  # the frozen server is gone
    fresh = viz.Viewer(load_robot("planar_2r"), live=True)
    assert fresh.live and viz.current_server().pid != server.pid


def test_server_survives_many_browser_connections(server_env):
    """meshcat's own server froze after about 600 websocket connections (its stderr pipe filled up)."""
    import asyncio

    from tornado.websocket import websocket_connect

    viewer = viz.Viewer(load_robot("planar_2r"), live=True)
    server = viz.current_server()
    url = f"ws://127.0.0.1:{server.web_port}/{server.scene_path(viewer.scene_id)}ws"

    async def churn(n):
        for _ in range(n):
            ws = await websocket_connect(url)
            ws.close()

    asyncio.run(churn(800))
    viewer.show([0.2, 0.3])
    assert viewer.live, "the server stopped answering after 800 browser connections"


def test_meshcat_is_imported_lazily_and_only_by_the_viewer():
    code = ("import sys, course_lib, course_lib.viz, course_lib.widgets; "
            "assert 'meshcat' not in sys.modules, sorted(m for m in sys.modules if 'meshcat' in m)")
    subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT, timeout=60,
                   env={**os.environ, "PYTHONPATH": str(ROOT)})
    importers = sorted(str(p.relative_to(ROOT / "course_lib")) for p in (ROOT / "course_lib").rglob("*.py")
                       if re.search(r"^\s*(import meshcat|from meshcat)", p.read_text(), re.M))
    assert importers and set(importers) <= {"viz/transport.py", "meshcat_server.py"}, importers


@pytest.mark.parametrize("name", ROBOTS)
def test_gravity_points_down_the_screen(name):
    robot = load_robot(name)
    R = viz.gravity_up_rotation(robot)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)
    g = np.asarray(robot.gravity)
    np.testing.assert_allclose(R @ g, [0.0, 0.0, -np.linalg.norm(g)], atol=1e-12)
    viewer = viz.Viewer(robot, live=False)
    np.testing.assert_allclose(_transform(viewer, "/meshcat/robot")[:3, :3], R, atol=1e-12)
    if g[2] < 0 and not g[:2].any():
        np.testing.assert_allclose(R, np.eye(3), atol=1e-15)  # the 6-joint arms are drawn as they are


def test_align_handles_opposite_directions():
    for u in ([0, -1, 0], [0, 1, 0], [1, 0, 0], [0.3, -0.2, 0.9], [1e-10, -1, 0], [3e-7, -1, -2e-7]):
        R = viz.align_y(u)
        np.testing.assert_allclose(R @ [0, 1, 0], np.asarray(u) / np.linalg.norm(u), atol=1e-12)
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) == pytest.approx(1.0)


# ------------------------------------------------------------------------------------------ snapshot


def _png_rgb(png: bytes) -> np.ndarray:
    import io

    import matplotlib.image as mpimg

    return mpimg.imread(io.BytesIO(png), format="png")[..., :3]


@pytest.mark.parametrize("name", ["puma600", "irb140", "planar_2r"])
def test_snapshot_draws_the_tool_where_the_camera_sees_it(name):
    """The PNG's red tool sphere sits where the camera projection of the tool frame's origin falls."""
    from course_lib.viz.snapshot import project

    robot = load_robot(name)
    q = np.random.default_rng(3).uniform(-1, 1, robot.n)
    viewer = viz.Viewer(robot, live=False, q=q)
    png = viewer.snapshot_png(size=(640, 400))
    assert png.startswith(b"\x89PNG") and len(png) < 200_000
    rgb = _png_rgb(png)
    assert rgb.shape == (400, 640, 3)
    tool = viz.gravity_up_rotation(robot) @ kinematics.forward_kinematics(robot, q)[:3, 3]
    (x, y), = project(tool[None, :], *viewer.camera)[0]
    col, row = int(round(320 + 200 * x)), int(round(200 - 200 * y))
    patch = rgb[row - 4:row + 5, col - 4:col + 5].reshape(-1, 3)   # within the sphere (8 px), which a link may half cover
    red = np.array([0xD6, 0x27, 0x28]) / 255
    assert np.min(np.linalg.norm(patch - red, axis=1)) < 0.1, f"no tool red at pixel ({col}, {row})"


def test_camera_frames_the_arm():
    """At load the arm spans at least half the view's height and stays inside it (projected extent)."""
    from course_lib.viz.geometry import world_points
    from course_lib.viz.snapshot import project

    for name in ROBOTS:
        robot = load_robot(name)
        viewer = viz.Viewer(robot, live=False)
        xy, depth = project(world_points(robot, viewer.frames_T), *viewer.camera)
        assert np.all(depth > 0)
        height = np.ptp(xy[:, 1]) / 2            # fraction of the view's height
        assert 0.5 <= height <= 1.0 and np.all(np.abs(xy[:, 1]) <= 1.0), (name, height)
        assert np.all(np.abs(xy[:, 0]) <= 1.6), name



#: The poses the notebooks' viewers open at, besides q = 0: 01's q_son (PUMA) and stretched IRB 140, 05's q_des,
#: 07's READY (with its payload), 09's SO-101 reference pose (jaw locked in the notebook; here at 0).
NOTEBOOK_POSES = [("puma600", [0.1, -0.5, 0.7, 0.3, 1.0, -0.4], None),
                  ("irb140", [0.0, np.pi / 2, -np.pi / 2, 0.0, 0.0, 0.0], None),
                  ("puma600", [0.0, -np.pi / 2, 0.0, 0.0, np.pi / 2, 0.0], (1.0, None)),
                  ("so101", [-0.5, -0.9, 0.9, 0.9, 0.4, 0.0], None)]


@pytest.mark.parametrize("name, q, payload", NOTEBOOK_POSES)
def test_the_notebooks_viewers_open_with_the_arm_over_half_the_view(name, q, payload):
    from course_lib.viz.geometry import view_fill

    robot = load_robot(name)
    viewer = viz.Viewer(robot, live=False, q=q, payload=payload)
    height, width, inside = view_fill(robot, viewer.frames_T, viewer.camera, viewer._items)
    assert inside and height >= 0.5, (name, height, width)


def test_live_output_keeps_a_snapshot_and_hides_the_page_until_it_connects(server_env):
    puma = viz.Viewer(load_robot("puma600"), live=True, name="puma")
    irb = viz.Viewer(load_robot("irb140"), live=True, name="irb")
    outputs = {v.scene_id: v.display().data for v in (puma, irb)}
    for viewer in (puma, irb):
        page = outputs[viewer.scene_id]
        assert len(page) < 200_000
        assert "run the cell to make it live" in page and 'src="data:image/png;base64,' in page
        assert f'src="{viewer.url}"' in page and "visibility: hidden" in page
        assert f'data-scene="{viewer.scene_id}"' in page and "courseLibViewer" in page
    a, b = (_png_rgb(base64.b64decode(re.search(r"base64,([A-Za-z0-9+/=]+)", p)[1])) for p in outputs.values())
    assert np.mean(np.abs(a - b) > 0.1) > 0.01, "the PUMA and IRB 140 snapshots look the same"
    static = viz.Viewer(load_robot("planar_2r"), live=False).html()
    assert "<iframe" not in static and "run the cell to make it live" in static


def test_a_saved_notebook_keeps_the_snapshot_and_never_the_token(server_env):
    """The pre-save hook writes a live viewer's output as its snapshot: the page's URL (with the server's
    token) stays in the browser's open notebook only."""
    from course_lib.viz.saving import pre_save_hook

    viewer = viz.Viewer(load_robot("puma600"), live=True, name="puma")
    token = viz.current_server().token
    live = viewer.display().data
    assert token in live and "<iframe" in live
    nb = {"metadata": {}, "cells": [{"cell_type": "code", "outputs": [
        {"output_type": "display_data", "metadata": {}, "data": {"text/html": live, "text/plain": "<HTML>"}},
        {"output_type": "display_data", "metadata": {}, "data": {"text/html": [live[:5000], live[5000:]]}},
        {"output_type": "display_data", "metadata": {}, "data": {"text/html": "<iframe src='x'></iframe>"}}]}]}
    pre_save_hook({"type": "notebook", "content": nb})
    saved = json.dumps(nb)
    assert token not in saved and viewer.scene_id in saved        # the snapshot box is still named
    first, second, other = (o["data"]["text/html"] for o in nb["cells"][0]["outputs"])
    assert first == second                                          # a string or nbformat's list of lines
    assert "<iframe" not in first and 'src="data:image/png;base64,' in first and "run the cell to make it live" in first
    assert other == "<iframe src='x'></iframe>"                    # not a viewer's: left alone


def _snapshots(page: str) -> list:
    return [_png_rgb(base64.b64decode(b)) for b in re.findall(r'src="data:image/png;base64,([A-Za-z0-9+/=]+)"', page)]


def test_a_saved_notebook_shows_the_pose_the_sliders_dragged_to(monkeypatch, tmp_path):
    """The cell shows the viewer at one pose, the sliders then move it: the pre-save hook writes the viewer's output
    and the panel's fallback with the snapshot of the dragged pose (the same picture the viewer draws of it), not
    the pose of the cell's run; a closed viewer leaves no still behind."""
    from course_lib.viz.saving import pre_save_hook, stills_dir
    from course_lib.widgets import JointSliders

    monkeypatch.setenv("JUPYTER_RUNTIME_DIR", str(tmp_path))
    monkeypatch.chdir(tmp_path)               # a static viewer's panel rewrites viewer_puma.html here
    robot = load_robot("puma600")
    q_run, q_drag = np.zeros(6), np.radians([60.0, -40.0, 50.0, 0.0, 45.0, 0.0])
    viewer = viz.Viewer(robot, live=False, q=q_run, name="puma")
    viewer.keep_stills = True                 # as in a Jupyter kernel
    shown = viewer.html()                     # what the viewer's cell shows
    panel = JointSliders(robot, viewer=viewer, q=q_run)
    bundle = panel._repr_mimebundle_()
    at_run = viewer.snapshot_png(size=(672, 420))
    for slider, value in zip(panel.sliders, q_drag):     # the student's drags, one joint at a time
        slider.value = float(value)
    np.testing.assert_allclose(viewer.q, q_drag, atol=np.pi / 360)
    dragged = _png_rgb(viewer.snapshot_png(size=(672, 420)))
    nb = {"metadata": {}, "cells": [
        {"cell_type": "code", "outputs": [{"output_type": "display_data", "metadata": {},
                                           "data": {"text/html": shown, "text/plain": "<HTML>"}}]},
        {"cell_type": "code", "outputs": [{"output_type": "display_data", "metadata": {}, "data": bundle}]}]}
    pre_save_hook({"type": "notebook", "content": nb})
    saved = [nb["cells"][0]["outputs"][0]["data"]["text/html"], nb["cells"][1]["outputs"][0]["data"]["text/html"]]
    for label, page in zip(("the viewer's output", "the sliders' fallback"), saved):
        (png,) = _snapshots(page)
        assert png.shape == dragged.shape, label
        assert np.abs(png - dragged).max() < 1e-6, f"{label}: the saved snapshot is not the dragged pose"
        assert np.mean(np.abs(png - _png_rgb(at_run)) > 0.1) > 0.01, f"{label}: the saved snapshot is the run's pose"
    assert [p.name for p in stills_dir().iterdir()] == [f"{viewer.scene_id}.json"], list(stills_dir().iterdir())
    viewer.close()
    assert not list(stills_dir().iterdir()), "a closed viewer left its still behind"


def test_a_broken_still_keeps_the_old_snapshot_and_says_why(monkeypatch, tmp_path, caplog):
    from course_lib.viz.saving import refresh_snapshots, stills_dir

    monkeypatch.setenv("JUPYTER_RUNTIME_DIR", str(tmp_path))
    viewer = viz.Viewer(load_robot("planar_2r"), live=False, name="arm")
    viewer.keep_stills = True
    page = viewer.html()
    still = stills_dir() / f"{viewer.scene_id}.json"
    spec = json.loads(still.read_text())
    spec["frames_T"] = [[1.0, 2.0]]
    still.write_text(json.dumps(spec))
    nb = {"cells": [{"cell_type": "code", "outputs": [{"output_type": "display_data", "data": {"text/html": page}}]}]}
    assert refresh_snapshots(nb) == 0 and nb["cells"][0]["outputs"][0]["data"]["text/html"] == page
    assert str(still) in caplog.text and "'frames_T'" in caplog.text and "shape (1, 2)" in caplog.text


@pytest.mark.slow
def test_in_a_kernel_the_saved_snapshot_follows_the_browsers_drags(monkeypatch, tmp_path):
    """A real kernel: a cell shows a live viewer, the next its sliders; the browser's drags arrive as the widget
    messages JupyterLab sends; the notebook server's pre-save hook (here, on the outputs the kernel sent) then
    writes the snapshot of the pose dragged to, the very picture the kernel's viewer draws of it."""
    jupyter_client = pytest.importorskip("jupyter_client")
    from course_lib.viz.saving import pre_save_hook

    monkeypatch.setenv("JUPYTER_RUNTIME_DIR", str(tmp_path))     # the kernel's and the server's, shared
    km, kc = jupyter_client.manager.start_new_kernel(kernel_name="python3")
    outputs, printed = [], []

    def run(code):
        def hook(msg):
            if msg["msg_type"] in ("display_data", "execute_result"):
                outputs.append({"output_type": msg["msg_type"], "metadata": {}, "data": msg["content"]["data"]})
            elif msg["msg_type"] == "stream" and msg["content"]["name"] == "stdout":
                printed.append(msg["content"]["text"])
        reply = kc.execute_interactive(code, timeout=120, output_hook=hook)
        assert reply["content"]["status"] == "ok", reply["content"]

    try:
        run("from course_lib import load_robot, viz\nfrom course_lib.widgets import JointSliders\n"
            "robot = load_robot('puma600')\nviewer = viz.Viewer(robot, name='puma')\nviewer.display()")
        run("panel = JointSliders(robot, viewer=viewer)\npanel")
        run("print(' '.join(s.model_id for s in panel.sliders))")
        sliders = printed.pop().split()
        q_drag = np.round(np.radians([60.0, -40.0, 50.0, 0.0, 45.0, 0.0]) / (np.pi / 180)) * (np.pi / 180)
        for model_id, value in zip(sliders, q_drag):             # what the browser sends for a drag
            msg = kc.session.msg("comm_msg", {"comm_id": model_id, "data": {
                "method": "update", "state": {"value": float(value)}, "buffer_paths": []}})
            kc.shell_channel.send(msg)
        run("import numpy as np, base64\n"
            f"assert np.allclose(viewer.q, {q_drag.tolist()}), viewer.q\n"
            "print(base64.b64encode(viewer.snapshot_png(size=(672, 420))).decode())")
        dragged = _png_rgb(base64.b64decode(printed.pop()))
    finally:
        kc.stop_channels()
        km.shutdown_kernel(now=True)
    pages = [o["data"]["text/html"] for o in outputs if "course-lib-viewer" in o["data"].get("text/html", "")]
    assert len(pages) == 2, [sorted(o["data"]) for o in outputs]    # the viewer's output and the panel's fallback
    before = [_snapshots(p)[0] for p in pages]
    nb = {"metadata": {}, "cells": [{"cell_type": "code", "outputs": outputs}]}
    pre_save_hook({"type": "notebook", "content": nb})
    after = [_snapshots(o["data"]["text/html"])[0] for o in outputs if "course-lib-viewer" in o["data"].get("text/html", "")]
    for old, new in zip(before, after):
        assert np.abs(new - dragged).max() < 1e-6, "the saved snapshot is not the pose dragged to"
        assert np.mean(np.abs(old - dragged) > 0.1) > 0.01, "the cell's own snapshot already showed the dragged pose"


def test_stills_a_week_old_are_pruned_and_newer_ones_kept(monkeypatch, tmp_path):
    from course_lib.viz.saving import STILL_MAX_AGE_S, prune_stills, record_still, stills_dir

    monkeypatch.setenv("JUPYTER_RUNTIME_DIR", str(tmp_path))
    old, new = record_still("old-1", {}), record_still("new-1", {})
    stamp = time.time() - STILL_MAX_AGE_S - 60
    os.utime(old, (stamp, stamp))
    assert prune_stills() == 1 and sorted(p.name for p in stills_dir().iterdir()) == ["new-1.json"]
    assert oct(stills_dir().stat().st_mode & 0o777) == "0o700"
