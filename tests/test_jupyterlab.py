"""Notebook 01 as a student meets it: a real JupyterLab (the one ``make lab`` starts) in headless Chromium.

Playwright for Python drives the system's Chromium (``/usr/bin/chromium``; Playwright's own
browser download is never used).  On a copy of notebook 01 in a temporary folder:

1. Run All; the PUMA 600 and IRB 140 viewers connect (their live page replaces the snapshot)
   and their screenshots show different arms;
2. dragging a joint slider changes its own viewer and leaves the IRB 140's as it was;
3. save, shut the kernel down, reload: every viewer output shows its snapshot image, the dragged
   viewer's at the pose the slider left it in, no output says "Error displaying widget", and the
   saved file holds no viewer server's token;
4. the student release left blank, with the viewer reached only through the notebook server's proxy
   path (``/proxy/<port>/<token>/scene/<id>/``, jupyter-server-proxy), as on a JupyterHub: Run All goes
   past every unsolved exercise, each check saying "not attempted yet"; page and websocket through the
   proxy; the same path without the token is refused; the run's playback controls play it forwards
   only, to its end.

And the student releases of 05 and 06, left blank: after Run All, a parameter explorer's slider reruns
and redraws its plot (no exercise's guard outlives its cells, and no error is lost).

Every wait is on a condition (an element state, a file on disk, a REST answer), never a sleep.
Without Chromium or Playwright the test skips with a message; in CI (``CI=true``) it fails.
"""
from __future__ import annotations

import base64
import json
import os
import re
import secrets
import shutil
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest

from browser_tools import CHROMIUM, arm_pixels as _arm_pixels, chromium_path, free_port as _free_port
from browser_tools import launch as _browser, need as _need, rgb as _rgb, settled_shot as _settled_shot
from browser_tools import lab_settings, wait as _wait

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOK = ROOT / "notebooks" / "01_dh_frames.ipynb"
RUN_ALL_TIMEOUT_MS = int(__import__("os").environ.get("COURSE_TEST_RUN_ALL_MS", 240_000))
pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def playwright_api():
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        sync_playwright = None
    _need(sync_playwright is not None, "playwright is not installed (pip install -e '.[dev]')")
    exe = chromium_path()
    _need(exe is not None, f"Chromium not found at {CHROMIUM} (apt-get install -y chromium)")
    with sync_playwright() as p:
        yield p, exe


class Lab:
    """A JupyterLab server as ``make lab`` starts it, on a free port with a token, in ``folder``."""

    def __init__(self, folder: Path, extra_env: dict[str, str]):
        self.folder = folder
        self.port = _free_port()
        self.token = secrets.token_hex(16)
        self.base = f"http://127.0.0.1:{self.port}"
        settings = lab_settings(folder / ".lab-settings")
        env = {**os.environ, "PYTHONPATH": str(ROOT), "JUPYTERLAB_SETTINGS_DIR": str(settings),
               "JUPYTERLAB_WORKSPACES_DIR": str(folder / ".lab-workspaces"), **extra_env}
        env.pop("COURSE_LIB_VIEWER", None)
        make_lab_args = re.search(r"^LAB_ARGS := (.*)$", (ROOT / "Makefile").read_text(), re.M)[1].split()
        self.log = open(folder / "lab.log", "w")
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "jupyterlab", "--no-browser", "--allow-root", f"--port={self.port}",
             "--ServerApp.ip=127.0.0.1", f"--IdentityProvider.token={self.token}", "--ServerApp.port_retries=0",
             f"--ServerApp.root_dir={folder}", *make_lab_args],
            cwd=folder, env=env, stdout=self.log, stderr=subprocess.STDOUT, start_new_session=True)
        _wait(self._ready, 90, "JupyterLab to answer /api/status")

    def api(self, path: str, method: str = "GET"):
        req = urllib.request.Request(f"{self.base}/api/{path}", method=method,
                                     headers={"Authorization": f"token {self.token}"})
        with urllib.request.urlopen(req, timeout=10) as r:
            body = r.read()
        return json.loads(body) if body else None

    def _ready(self) -> bool:
        if self.proc.poll() is not None:
            raise AssertionError(f"JupyterLab exited: {(self.folder / 'lab.log').read_text()[-3000:]}")
        try:
            return bool(self.api("status"))
        except OSError:
            return False

    def close(self) -> None:
        for session in self._sessions():
            try:
                self.api(f"kernels/{session['kernel']['id']}", method="DELETE")
            except OSError:
                pass
        self.proc.terminate()
        try:
            self.proc.wait(20)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(10)
        self.log.close()

    def _sessions(self):
        try:
            return self.api("sessions") or []
        except OSError:
            return []

    def shut_kernels_down(self) -> None:
        for session in self._sessions():
            self.api(f"kernels/{session['kernel']['id']}", method="DELETE")
        _wait(lambda: not self.api("kernels"), 30, "the kernels to be gone")


def _open(page, lab: Lab, name: str, kernel: bool = True) -> None:
    cells = len(json.loads((lab.folder / name).read_text())["cells"])
    page.goto(f"{lab.base}/lab/tree/{name}?token={lab.token}")
    page.wait_for_function(f"() => document.querySelectorAll('.jp-Notebook .jp-Cell').length >= {cells}",
                           timeout=120_000)
    if kernel:  # the kernel is up and idle (status bar: "Python 3 (ipykernel) | Idle")
        page.wait_for_selector("text=/Python 3.*\\| Idle/", timeout=120_000)


def _run_all(page, tracebacks: bool = False) -> None:
    """Run All and wait until every code cell has run; no output shows a traceback unless ``tracebacks``."""
    page.locator(".lm-MenuBar-item", has_text=re.compile(r"^Run$")).first.click()
    page.locator(".lm-Menu-itemLabel", has_text=re.compile(r"^Run All Cells$")).first.click()
    try:
        page.wait_for_function(
            """() => { const p = [...document.querySelectorAll('.jp-CodeCell .jp-InputPrompt')]
                                 .map(e => e.textContent.trim());
                       // a collapsed (solution) cell shows an empty prompt; the others must all show [n],
                       // and the notebook's last code cell (never collapsed) too
                       return p.length > 0 && /^\\[\\d+\\]/.test(p[p.length - 1]) &&
                              p.every(t => t === '' || /^\\[\\d+\\]/.test(t)); }""",
            timeout=RUN_ALL_TIMEOUT_MS)
    except Exception:
        state = page.evaluate("""() => [...document.querySelectorAll('.jp-CodeCell')].map(c =>
            (c.querySelector('.jp-InputPrompt') || {}).textContent + ' | ' +
            (c.querySelector('.jp-OutputArea') || {innerText: ''}).innerText.slice(0, 200).replace(/\\n/g, ' '))""")
        raise AssertionError("Run All did not finish; cells:\n" + "\n".join(state)) from None
    if tracebacks:
        return
    errors = page.locator(".jp-OutputArea-output[data-mime-type='application/vnd.jupyter.stderr']",
                          has_text="Traceback")
    assert errors.count() == 0, errors.first.inner_text()[:2000]


def _viewer(page, prefix: str, index: int = 0):
    return page.locator(f".course-lib-viewer[data-scene^='{prefix}-']").nth(index)


def _wait_live(page, prefix: str, count: int) -> None:
    page.wait_for_function(
        f"""() => {{ const v = [...document.querySelectorAll(".course-lib-viewer[data-scene^='{prefix}-']")];
                   return v.length >= {count} && v.every(e => e.dataset.live === '1'); }}""", timeout=120_000)


def _plays_forwards(page) -> None:
    """Press play on the run's controls: the browser's time slider only ever moves forwards, to the end;
    prints the frames per second of the browser's slider and of the kernel's label (the frames drawn)."""
    controls = page.locator(".widget-hbox:has(.widget-play)").first
    controls.scroll_into_view_if_needed()
    handle = controls.locator(".noUi-handle").first
    label = controls.locator(".widget-label", has_text=re.compile(r"^t = ")).first
    last = float(handle.get_attribute("aria-valuemax"))
    controls.locator(".widget-play button").first.click()
    samples = []

    def sample():
        t = time.monotonic()
        value = float(handle.get_attribute("aria-valuenow"))
        drawn = re.match(r"t = ([\d.]+) s", label.inner_text())
        samples.append((t, value, float(drawn[1]) if drawn else 0.0))
        return value >= last

    _wait(sample, 240, "the run to play to its end", interval=0.05)
    end = float(re.search(r"of ([\d.]+) s", label.inner_text())[1])
    _wait(lambda: sample() and samples[-1][2] == end, 60, "the kernel to draw the last frame")
    values = [v for _, v, _ in samples]
    drawn = [d for _, _, d in samples]
    assert drawn == sorted(drawn), "the kernel drew an earlier frame after a later one"
    backwards = [(a, b) for a, b in zip(values, values[1:]) if b < a]
    seconds = samples[-1][0] - samples[0][0]
    print(f"playback: {last:g} frames in {seconds:.1f} s, {last / seconds:.1f} frames/s in the browser "
          f"(30 asked), kernel's label at {samples[-1][2]:.2f} s; steps back {len(backwards)}")
    assert not backwards, f"the time slider went back: {backwards[:5]}"


@pytest.fixture
def lab_folder(tmp_path):
    shutil.copy(NOTEBOOK, tmp_path / NOTEBOOK.name)
    return tmp_path


def _assert_saved_at_the_dragged_pose(text: str, scene: str, run_snapshot: str, runtime: Path, readout: str) -> None:
    """The saved snapshots of the dragged viewer are the picture of the pose its still holds, which is the
    notebook's q_son with joint 1 at the dragged slider's readout, and not the snapshot of the cell's run."""
    from course_lib import kinematics, load_robot
    from course_lib.viz.snapshot import png_from_spec

    pattern = re.compile(rf'data-scene=\\"{re.escape(scene)}\\"[^>]*><img alt=\\"[^"\\]*\\" '
                         r'src=\\"data:image/png;base64,([A-Za-z0-9+/=]+)')
    saved = set(pattern.findall(text))
    spec = json.loads((runtime / "course-lib-stills" / f"{scene}.json").read_text())
    # the drag moved joint 1 to its readout (3 decimals): frame 1 is turned by q1 about z0
    q1 = float(readout.replace("\u2212", "-"))
    frame1 = np.array(spec["frames_T"])[1]
    assert abs(np.arctan2(frame1[1, 0], frame1[0, 0]) - q1) < 1e-3, (frame1, q1)
    # the other joints are at the notebook's q_son (the last cell on the panel is panel.set_q(q_son)), which the
    # browser's sliders put on their 1-degree grid as they draw: each within half a degree of it
    q = np.array([q1, -0.5, 0.7, 0.3, 1.0, -0.4])
    np.testing.assert_allclose(spec["frames_T"], kinematics.link_frames(load_robot("puma600"), q), atol=0.03)
    expected = base64.b64encode(png_from_spec(spec)).decode("ascii")
    print(f"saved snapshots of the dragged viewer: {len(saved)} distinct; joint 1 at {q[0]} rad")
    assert saved == {expected}, "the saved snapshot is not the picture of the dragged pose"
    assert run_snapshot.split("base64,", 1)[1] != expected, "the cell's own snapshot already showed the dragged pose"


def test_student_runs_drags_saves_and_reopens_notebook_01(playwright_api, lab_folder):
    p, exe = playwright_api
    runtime = lab_folder / ".runtime"        # the server's and its kernels': where the viewers keep their stills
    lab = Lab(lab_folder, {"COURSE_LIB_VIEWER_PROXY": "direct", "JUPYTER_RUNTIME_DIR": str(runtime)})
    browser = _browser(p, exe)
    try:
        page = browser.new_page(viewport={"width": 1400, "height": 1000})
        _open(page, lab, NOTEBOOK.name)
        _run_all(page)
        _wait_live(page, "puma", 2)        # the viewer of section 3 and the one in the slider panel
        _wait_live(page, "irb140", 1)
        puma, irb = _viewer(page, "puma", 0), _viewer(page, "irb140", 0)
        puma.scroll_into_view_if_needed()
        a = _settled_shot(puma)
        irb.scroll_into_view_if_needed()
        b = _settled_shot(irb)
        ma, mb = _arm_pixels(a), _arm_pixels(b)
        print(f"\narm pixels: PUMA {ma.sum()}, IRB 140 {mb.sum()}, differing {(ma ^ mb).sum()}")
        assert ma.sum() > 300 and mb.sum() > 300, "a viewer does not show an arm"
        assert (ma ^ mb).sum() > 0.3 * min(ma.sum(), mb.sum()), "the PUMA and IRB 140 viewers show the same arm"

        # drag joint 1 of the slider panel: its viewer turns, the IRB 140's does not
        panel_view = _viewer(page, "puma", 1)
        panel_view.scroll_into_view_if_needed()
        before = _settled_shot(panel_view)
        scene = panel_view.get_attribute("data-scene")
        run_snapshot = panel_view.locator("img").get_attribute("src")
        irb_before = b
        handle = page.locator(".widget-slider .noUi-handle").first
        handle.scroll_into_view_if_needed()
        box = handle.bounding_box()
        page.mouse.move(box["x"] + box["width"] / 2, box["y"] + box["height"] / 2)
        page.mouse.down()
        for dx in range(10, 121, 10):
            page.mouse.move(box["x"] + box["width"] / 2 + dx, box["y"] + box["height"] / 2)
        page.mouse.up()
        panel_view.scroll_into_view_if_needed()
        moved = _wait(lambda: (lambda img: img if np.abs(img - before).max() > 0.2 and
                               (np.abs(img - before).max(axis=2) > 0.2).sum() > 200 else None)(
                                   _rgb(panel_view.screenshot())), 60, "the slider's viewer to change")
        print(f"slider drag: {(np.abs(moved - before).max(axis=2) > 0.2).sum()} pixels of its viewer changed")
        irb.scroll_into_view_if_needed()
        irb_after = _settled_shot(irb)
        changed = int((np.abs(irb_after - irb_before).max(axis=2) > 0.2).sum())
        assert changed < 50, f"the IRB 140 viewer changed ({changed} pixels) when a PUMA slider moved"

        # save, shut the kernel down, reload
        saved = lab_folder / NOTEBOOK.name
        mtime = saved.stat().st_mtime_ns
        page.keyboard.press("Control+s")
        _wait(lambda: saved.stat().st_mtime_ns != mtime and "course-lib-viewer" in saved.read_text(), 30,
              "the notebook to be saved")
        text = saved.read_text()
        tokens = {m[1] for m in re.finditer(r"127\.0\.0\.1:\d+/([A-Za-z0-9_-]{43})/scene/", page.content())}
        assert tokens and not any(t in text for t in tokens), "the saved notebook holds a viewer server's token"
        assert "application/vnd.jupyter.widget-view+json" not in text and '"widgets"' not in json.loads(text)["metadata"]
        _assert_saved_at_the_dragged_pose(text, scene, run_snapshot, runtime,
                                          page.locator(".widget-slider .widget-readout").first.inner_text())
        lab.shut_kernels_down()
        page.reload()
        page.wait_for_function("() => document.querySelectorAll('.jp-Notebook .jp-Cell').length > 10",
                               timeout=120_000)
        page.wait_for_selector(".course-lib-viewer img", timeout=60_000)
        page.wait_for_function(
            """() => { const imgs = [...document.querySelectorAll('.course-lib-viewer img')];
                       return imgs.length >= 5 && imgs.every(i => i.complete && i.naturalWidth > 0); }""",
            timeout=60_000)
        n = page.locator(".course-lib-viewer img").count()
        notes = page.locator("text=run the cell to make it live").count()
        print(f"after reopening: {n} viewer snapshots drawn, {notes} notes")
        assert notes >= n >= 5
        assert page.locator("text=Error displaying widget").count() == 0
        assert page.locator(".course-lib-viewer[data-live='1']").count() == 0   # dead pages stay hidden
        shot = _rgb(_viewer(page, "irb140", 0).screenshot())
        assert _arm_pixels(shot).sum() > 300, "the IRB 140 snapshot shows no arm"
    finally:
        browser.close()
        lab.close()


def test_blank_release_of_notebook_01_runs_all_through_the_servers_proxy(playwright_api, tmp_path):
    """The student release of notebook 01, left blank, as on a hub: Run All goes past every unsolved exercise
    (its cells are tagged raises-exception), each check says "not attempted yet", and the viewers after them
    still connect, their page and websocket through <lab>/proxy/<port>/, never the port itself; the same
    path without the token is refused; the run's playback controls play it forwards only, to its end."""
    from course_lib import grading
    from course_lib.grading.notebook import read_reference

    p, exe = playwright_api
    grading.release(tmp_path, NOTEBOOK.parent)
    lab = Lab(tmp_path, {"COURSE_LIB_VIEWER_PROXY": "/proxy/{port}/"})
    browser = _browser(p, exe)
    try:
        page = browser.new_page(viewport={"width": 1400, "height": 1000})
        sockets, direct = [], []
        page.on("websocket", lambda ws: sockets.append(ws.url))
        page.on("request", lambda r: direct.append(r.url) if r.url.startswith("http") and
                f":{lab.port}/" not in r.url else None)
        _open(page, lab, NOTEBOOK.name)
        _run_all(page, tracebacks=True)
        _wait_live(page, "puma", 2)        # drawn after ex01_1, the first unsolved exercise
        _wait_live(page, "irb140", 1)
        errors = page.locator(".jp-OutputArea-output[data-mime-type='application/vnd.jupyter.stderr']",
                              has_text="Traceback")
        texts = [errors.nth(k).inner_text() for k in range(errors.count())]
        said = sorted(set(re.findall(r"Exercise (ex01_\d+): not attempted yet", "\n".join(texts))))
        print(f"\n{len(texts)} tracebacks, all 'not attempted yet': {said}")
        assert all("not attempted yet" in t for t in texts), texts
        autograded = sorted(e.id for e in read_reference(NOTEBOOK).exercises.values() if not e.manual)
        assert said == autograded
        src = _viewer(page, "irb140", 0).locator("iframe").get_attribute("src")
        assert re.fullmatch(r"/proxy/\d+/[A-Za-z0-9_-]{43}/scene/irb140-[0-9a-f]{12}/", src), src
        token = src.split("/")[3]
        for wrong in (src.replace(f"/{token}/", "/"), src.replace(token, token[::-1])):
            answer = page.request.get(f"{lab.base}{wrong}?token={lab.token}")
            assert answer.status == 404 and "irb140-" not in answer.text(), (wrong, answer.status)
        scene_sockets = [u for u in sockets if "/scene/" in u]
        print(f"viewer websockets: {scene_sockets[:3]} ...")
        assert scene_sockets and all(u.startswith(f"ws://127.0.0.1:{lab.port}/proxy/") for u in scene_sockets)
        assert not direct, f"requests around the proxy: {direct[:5]}"
        irb = _viewer(page, "irb140", 0)
        irb.scroll_into_view_if_needed()
        assert _arm_pixels(_settled_shot(irb)).sum() > 300
        _plays_forwards(page)
    finally:
        browser.close()
        lab.close()


@pytest.mark.parametrize("name", ["05_open_loop_chaos.ipynb", "06_pd_stability.ipynb"])
def test_parameter_sliders_redraw_after_run_all_of_the_blank_release(playwright_api, tmp_path, name):
    """The student release of 05 or 06, left blank: after Run All, which ends with the last exercise and its
    check, moving a slider of the parameter explorer (05: the offset, calling chaos.departure_time; 06: Kp of
    the arm, calling PDGravityCompensation.linearization) reruns and redraws its plot, with no error in its
    panel: no exercise's guard outlives the exercise's cells."""
    from course_lib import grading

    p, exe = playwright_api
    grading.release(tmp_path, NOTEBOOK.parent)
    lab = Lab(tmp_path, {"COURSE_LIB_VIEWER_PROXY": "direct"})
    browser = _browser(p, exe)
    try:
        page = browser.new_page(viewport={"width": 1400, "height": 1000})
        _open(page, lab, name)
        _run_all(page, tracebacks=True)
        explorer = page.locator(".widget-vbox:has(> .widget-hbox > img.widget-image)").first
        image = explorer.locator("img.widget-image").first
        image.scroll_into_view_if_needed()
        _wait(lambda: image.evaluate("i => i.complete && i.naturalWidth > 0"), 60, "the explorer's first plot")
        before, src = _settled_shot(image), image.get_attribute("src")
        readout = explorer.locator(".widget-slider .widget-readout").first
        value = readout.inner_text()
        handle = explorer.locator(".widget-slider .noUi-handle").first
        handle.scroll_into_view_if_needed()
        box = handle.bounding_box()
        x, y = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
        page.mouse.move(x, y)
        page.mouse.down()
        for dx in range(10, 81, 10):
            page.mouse.move(x + dx, y)
        page.mouse.up()                                  # the explorer's sliders send their value on release
        _wait(lambda: readout.inner_text() != value, 10, "the slider's readout to change")
        moved = readout.inner_text()
        image.scroll_into_view_if_needed()
        t0 = time.monotonic()

        def redrawn():      # a new picture in the image (its blob URL), and it looks different
            if image.get_attribute("src") == src:
                return False
            img = _rgb(image.screenshot())
            return img.shape != before.shape or (np.abs(img - before).max(axis=2) > 0.2).sum() > 100

        try:
            _wait(redrawn, 120, "the explorer's plot to be redrawn", interval=0.5)
        except AssertionError:
            shown = explorer.inner_text()
            raise AssertionError(f"{name}: the slider moved ({value} -> {moved}) but the plot was not redrawn; "
                                 f"the panel says: {shown[:1500]}") from None
        print(f"\n{name}: slider {value} -> {moved}, plot redrawn {time.monotonic() - t0:.2f} s after the release")
        assert explorer.locator("text=NotAllowedError").count() == 0, explorer.inner_text()[:1500]
    finally:
        browser.close()
        lab.close()
