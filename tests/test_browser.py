"""The viewer in a real browser: headless Chromium draws the arm, from an exported file and live.

Each check takes a screenshot and counts the arm's pixels: the joints (orange), centres of mass
(yellow) and tool (red) are the only warm colours in meshcat's blue scene.  An empty scene with
the same camera is the control.  Needs the Debian packages ``chromium`` (and ``chromium-driver``
for other tools); without Chromium the tests skip, except in CI (``CI=true``), where they fail.
"""
from __future__ import annotations

import os
import shutil
import subprocess
import tempfile
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from browser_tools import launch, rgb
from course_lib import load_robot, viz

pytest.importorskip("meshcat")
mpimg = pytest.importorskip("matplotlib.image")

CHROMIUM_NAMES = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable")
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--enable-unsafe-swiftshader", "--hide-scrollbars"]
#: For file:// pages: any network request fails, so the page must be self-contained.
OFFLINE = ["--host-resolver-rules=MAP * ~NOTFOUND", "--proxy-server=127.0.0.1:9", "--proxy-bypass-list=<-loopback>"]
SIZE = (480, 360)
PIXELS_DRAWN = 150   # warm pixels of a drawn arm (the PUMA covers about 2000 at this size)
PIXELS_MOVED = 100   # pixels that change between two poses


def _chromium() -> str:
    for name in CHROMIUM_NAMES:
        path = shutil.which(name)
        if path:
            return path
    message = ("headless Chromium not found (tried " + ", ".join(CHROMIUM_NAMES) + "); install it with "
               "`apt-get install -y chromium chromium-driver`")
    if os.environ.get("CI", "").lower() == "true":
        pytest.fail(message + " -- in CI the browser tests must run")
    pytest.skip(message)


@pytest.fixture(scope="module")
def chromium():
    return _chromium()


def screenshot(chromium, url: str, out: Path, budget_ms: int = 1000, offline: bool = False,
               live: bool = False, size=SIZE) -> np.ndarray:
    """RGB pixels (H, W, 3) in [0, 1] of ``url`` rendered by headless Chromium.

    A page from a file runs on virtual time (``budget_ms`` of it, as fast as the machine draws).  A
    live page keeps its websocket open, on which Chromium's virtual time never runs out (it hung
    for good here), and a command-line shot after real time (``--timeout``) was taken before the
    scene came in; a live page is shot by Playwright after ``budget_ms`` of real time instead.
    """
    if live:
        return _playwright_shots(chromium, url, size, lambda image: None, budget_ms / 1000.0)
    timing = f"--virtual-time-budget={budget_ms}"
    with tempfile.TemporaryDirectory() as profile:
        args = [chromium, *FLAGS, *(OFFLINE if offline else []), f"--user-data-dir={profile}",
                f"--window-size={size[0]},{size[1]}", timing, f"--screenshot={out}", url]
        proc = subprocess.run(args, capture_output=True, text=True, timeout=90)
    assert out.exists(), f"Chromium wrote no screenshot (exit {proc.returncode}): {proc.stderr[-2000:]}"
    return mpimg.imread(out)[..., :3]


def live_shot(chromium, url: str, out: Path) -> np.ndarray:
    """The arm's pixels of a live page once it has drawn all of its scene (:func:`live_image`)."""
    return arm_mask(live_image(chromium, url, out))


def live_image(chromium, url: str, out: Path, size=SIZE, timeout: float = 60.0) -> np.ndarray:
    """A live page's picture once it has drawn all of its scene (a loaded machine draws late, and the scene
    arrives in parts): shot every half second in Playwright's headless Chromium, the first shot that shows
    the arm and agrees with the one before it; written to ``out``."""
    last = [None]

    def settled(image):
        mask = arm_mask(image)
        ok = last[0] is not None and mask.sum() > PIXELS_DRAWN and (mask != last[0]).sum() < 0.02 * mask.sum()
        last[0] = mask
        return ok

    image = _playwright_shots(chromium, url, size, settled, timeout)
    mpimg.imsave(out, image)
    return image


def _playwright_shots(chromium, url: str, size, done, timeout: float) -> np.ndarray:
    """Shots of ``url`` every half second until ``done(image)`` or ``timeout`` seconds: the last one."""
    sync_api = pytest.importorskip("playwright.sync_api")
    with sync_api.sync_playwright() as p:
        browser = launch(p, chromium)
        try:
            page = browser.new_page(viewport={"width": int(size[0]), "height": int(size[1])})
            page.goto(url)
            end = time.monotonic() + timeout
            while True:
                time.sleep(0.5)
                image = rgb(page.screenshot())
                if done(image) or time.monotonic() > end:
                    return image
        finally:
            browser.close()


def drawn(image: np.ndarray, empty: np.ndarray) -> np.ndarray:
    """The pixels where a shot differs from the empty scene seen by the same camera: the arm, links included."""
    return np.abs(image - empty).max(axis=-1) > 0.12


def arm_mask(rgb: np.ndarray) -> np.ndarray:
    """Pixels in warm colours (orange joints, yellow centres of mass, red tool): the arm."""
    r, b = rgb[..., 0], rgb[..., 2]
    return (r > 0.5) & (r - b > 0.25)


def _poses():
    step = np.pi / 180  # on the slider grid (course_lib.widgets.STEP), so sliders can show pose b exactly
    return np.zeros(6), np.round(np.array([1.2, -0.8, 1.0, 0.0, 0.8, 0.0]) / step) * step


def _assert_drawn_and_moved(mask_a, mask_b, label):
    a, b, moved = int(mask_a.sum()), int(mask_b.sum()), int((mask_a ^ mask_b).sum())
    print(f"\n{label}: arm pixels {a} and {b}, changed between the poses {moved}")
    assert a > PIXELS_DRAWN and b > PIXELS_DRAWN, f"{label}: the arm is not drawn ({a}, {b} warm pixels)"
    assert moved > PIXELS_MOVED, f"{label}: the arm did not move ({moved} pixels changed)"


def _run():
    """From pose a to pose b in the first second, then holding b for one more."""
    qa, qb = _poses()
    t = np.linspace(0.0, 2.0, 101)
    return SimpleNamespace(t=t, q=qa + np.outer(np.clip(t, 0.0, 1.0), qb - qa))


@pytest.fixture(scope="module")
def camera():
    """The cameras of the run's first and last frames (where animate puts the exported page's camera)."""
    viewer = viz.Viewer(load_robot("puma600"), live=False)
    viewer.animate(_run())
    return viewer.run_cameras[0], viewer.run_cameras[-1]


def _still(robot, q, path, camera, **options):
    viewer = viz.Viewer(robot, live=False, q=q, follow=False, **options)
    viewer.set_camera(*camera)
    return viewer.export_html(path)


def _empty(robot, path, camera):
    """The control: the same camera and background, no arm."""
    empty = viz.Viewer(robot, live=False, follow=False)
    empty.set_camera(*camera)
    empty._root.delete()
    return empty.export_html(path)


@pytest.fixture(scope="module")
def static_masks(chromium, tmp_path_factory, camera):
    """Arm masks of exported pages: an empty scene (the control) and the PUMA at the two poses."""
    tmp = tmp_path_factory.mktemp("pages")
    robot = load_robot("puma600")
    qa, qb = _poses()
    files = {"empty": _empty(robot, tmp / "empty.html", camera[0]),
             "a": _still(robot, qa, tmp / "a.html", camera[0]),
             "b": _still(robot, qb, tmp / "b.html", camera[1])}
    return {k: arm_mask(screenshot(chromium, p.as_uri(), tmp / f"{k}.png", offline=True)) for k, p in files.items()}


def _close(mask, reference, label):
    differ = int((mask ^ reference).sum())
    print(f"{label}: {differ} pixels differ from the exported still of that pose")
    assert differ < 0.1 * reference.sum(), f"{label}: {differ} pixels differ from the still of the same pose"


@pytest.mark.slow
def test_exported_pages_draw_the_arm_offline(static_masks):
    print(f"\nempty scene: {int(static_masks['empty'].sum())} warm pixels")
    # meshcat's own red x axis at the origin is the only warm thing in the empty scene
    assert static_masks["empty"].sum() < PIXELS_DRAWN / 2, "the control scene without the arm shows warm pixels"
    _assert_drawn_and_moved(static_masks["a"], static_masks["b"], "exported HTML, two poses")


SEEK = "<script>viewer.animator.pause(); viewer.animator.seek({time});</script>\n</body>"


@pytest.mark.slow
def test_exported_animation_plays_offline(chromium, tmp_path, static_masks):
    """The page's own animation player moves the arm from the first pose to the last.

    Seeking the paused player to t = 0 and to the end gives the stills of the first and last
    poses; left alone, the page plays by itself and has left the first pose after 2.5 s.
    """
    robot = load_robot("puma600")
    page = viz.export_html(robot, tmp_path / "anim.html", result=_run())
    html = page.read_text(encoding="utf-8")
    masks = {}
    for label, time_s in (("start", 0.0), ("end", 2.0)):
        seeked = tmp_path / f"seek_{label}.html"
        seeked.write_text(html.replace("</body>", SEEK.format(time=time_s)), encoding="utf-8")
        masks[label] = arm_mask(screenshot(chromium, seeked.as_uri(), tmp_path / f"{label}.png", offline=True))
    _assert_drawn_and_moved(masks["start"], masks["end"], "exported animation seeked to start and end")
    _close(masks["start"], static_masks["a"], "animation at t = 0")
    _close(masks["end"], static_masks["b"], "animation at its end")
    playing = arm_mask(screenshot(chromium, page.as_uri(), tmp_path / "playing.png", budget_ms=2500, offline=True))
    _assert_drawn_and_moved(masks["start"], playing, "exported animation playing by itself, after 2.5 s")


@pytest.mark.slow
def test_live_viewer_draws_and_moves_the_arm(chromium, tmp_path, monkeypatch, static_masks, camera):
    viz.stop_server()
    monkeypatch.delenv("COURSE_LIB_MESHCAT_PORT", raising=False)
    qa, qb = _poses()
    try:
        viewer = viz.Viewer(load_robot("puma600"), live=True, q=qa)
        assert viewer.live, "the live viewer did not start"
        viewer.set_camera(*camera[0])
        token = viz.current_server().token
        assert f"/{token}/scene/{viewer.scene_id}/" in viewer.url
        a = live_shot(chromium, viewer.url, tmp_path / "live_a.png")
        # the same page with another token, or none, is refused: nothing is drawn
        for label, url in (("wrong token", viewer.url.replace(token, token[::-1])),
                           ("no token", viewer.url.replace(f"/{token}/", "/"))):
            refused = int(arm_mask(screenshot(chromium, url, tmp_path / "refused.png", budget_ms=5000,
                                              live=True)).sum())
            print(f"\nlive page with {label}: {refused} warm pixels")
            assert refused < PIXELS_DRAWN / 2, f"the live page with {label} draws the arm ({refused} warm pixels)"
        from course_lib.widgets import JointSliders

        panel = JointSliders(viewer.robot, viewer=viewer, q=qa)
        for slider, value in zip(panel.sliders, qb):  # as a student's drags would, one joint at a time
            slider.value = float(value)
        np.testing.assert_allclose(viewer.q, qb)
        b = live_shot(chromium, viewer.url, tmp_path / "live_b.png")
        _assert_drawn_and_moved(a, b, "live viewer, a pose and then sliders moved to another")
        _close(a, static_masks["a"], "live page at the first pose")
        still_b = _still(viewer.robot, qb, tmp_path / "b.html", viewer.camera)   # where the camera followed it
        _close(b, arm_mask(screenshot(chromium, still_b.as_uri(), tmp_path / "b.png", offline=True)),
               "live page at the second pose")
        assert viewer.live, "the server stopped answering after the browser visits"
    finally:
        viz.stop_server()


#: A viewer's box in a notebook: 1.6 times wider than high (course_lib.viz.Viewer.html).
BOX = (640, 400)


def _live_viewer_rows(chromium, tmp_path, viewer, label):
    """The live page of ``viewer`` shot in a notebook box's shape, and what of it is the arm (against an empty
    scene with the same camera): (drawn pixels, rows spanned, label)."""
    image = live_image(chromium, viewer.url, tmp_path / f"{label}.png", size=BOX)
    control = viz.Viewer(viewer.robot, live=True, name=f"{label}_empty", follow=False)
    control.set_camera(*viewer.camera)
    control._root.delete()                      # the same page and camera, no arm
    last = [None]

    def still(image):                           # two successive shots agree, after at least 3 s
        same = last[0] is not None and len(last) > 6 and np.abs(image - last[0]).max() < 0.02
        last[0] = image
        last.append(None)
        return same

    empty = _playwright_shots(chromium, control.url, BOX, still, 30.0)
    arm = drawn(image, empty)
    rows = np.flatnonzero(arm.sum(axis=1) >= 2)
    assert rows.size, f"{label}: nothing of the arm is drawn"
    return arm, int(rows[-1] - rows[0] + 1)


@pytest.mark.slow
def test_the_arm_fills_half_the_live_view_in_notebook_07(chromium, tmp_path, monkeypatch):
    """Notebook 07's PUMA 600 viewers, live in Chromium at a notebook box's shape: the parameter explorer's
    (q = 0) and the Test3 player's (with the 1 kg payload, paused at the start of a run that, like Son's
    Test3, turns every joint by several radians).  The rows that differ from the empty scene span at least
    half the picture's height, and none touches its edge."""
    from course_lib.adaptive import READY

    viz.stop_server()
    monkeypatch.delenv("COURSE_LIB_MESHCAT_PORT", raising=False)
    puma = load_robot("puma600")
    try:
        t = np.linspace(0.0, 10.0, 1001)
        test3 = SimpleNamespace(t=t, q=np.array(READY) + np.outer(np.sin(0.7 * t), [3.0, 2.0, 2.5, 3.0, 2.0, 3.0]))
        for label, options, run in (("puma600_stc", {}, None),
                                    ("puma600_test3", {"q": READY, "payload": (1.0, puma.links[-1].com)}, test3)):
            viewer = viz.Viewer(puma, live=True, name=label, **options)
            if run is not None:
                viewer.animate(run)                 # what viz.play shows: paused at t = 0
            arm, height = _live_viewer_rows(chromium, tmp_path, viewer, label)
            print(f"\n{label}: the arm spans {height} of {BOX[1]} rows")
            assert height >= BOX[1] / 2, f"{label}: the arm spans {height} of the view's {BOX[1]} rows"
            edges = arm[0].any() or arm[-1].any() or arm[:, 0].any() or arm[:, -1].any()
            assert not edges, f"{label}: the arm touches the view's edge"
    finally:
        viz.stop_server()


@pytest.mark.slow
def test_sliders_keep_the_arm_in_the_live_view(chromium, tmp_path, monkeypatch):
    """The PUMA's sliders, one joint at a time, to the ends of their ranges (the arm reaching out to one side
    and down): in the live page the arm is still wholly in view and spans at least half of its height."""
    from course_lib.widgets import JointSliders

    viz.stop_server()
    monkeypatch.delenv("COURSE_LIB_MESHCAT_PORT", raising=False)
    puma = load_robot("puma600")
    try:
        viewer = viz.Viewer(puma, live=True, name="puma")
        first = viewer.camera
        panel = JointSliders(puma, viewer=viewer)
        extreme = [panel.sliders[0].max, panel.sliders[1].max, panel.sliders[2].min, 0.0, panel.sliders[4].max, 0.0]
        for slider, value in zip(panel.sliders, extreme):
            slider.value = float(value)
        arm, height = _live_viewer_rows(chromium, tmp_path, viewer, "extreme")
        print(f"\nsliders at the ends of their ranges: the arm spans {height} of {BOX[1]} rows")
        edges = arm[0].any() or arm[-1].any() or arm[:, 0].any() or arm[:, -1].any()
        assert not edges, "the arm moved by the sliders touches the view's edge"
        assert height >= BOX[1] / 2, f"the arm moved by the sliders spans {height} of {BOX[1]} rows"
        assert viewer.camera is not first, "the camera stayed where it was"
    finally:
        viz.stop_server()
