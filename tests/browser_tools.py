"""What the browser tests share: Chromium for Playwright, free ports, waiting on conditions, arm pixels.

Playwright drives the system's Chromium (``/usr/bin/chromium``; Playwright's own browser download is
never used).  A missing tool skips a test with a message, except in CI (``CI=true``), where it fails.
"""
from __future__ import annotations

import io
import json
import os
import shutil
import socket
import time
from pathlib import Path

import numpy as np
import pytest

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync", "--no-first-run", "--enable-unsafe-swiftshader"]


def need(condition: bool, message: str) -> None:
    """Skip with ``message`` unless ``condition``; in CI (``CI=true``) fail instead."""
    if condition:
        return
    if os.environ.get("CI", "").lower() == "true":
        pytest.fail(message + " -- in CI this test must run")
    pytest.skip(message)


def chromium_path() -> str | None:
    return CHROMIUM if Path(CHROMIUM).exists() else shutil.which("chromium")


def launch(p, exe):
    """A headless Chromium browser of the Playwright instance ``p``."""
    return p.chromium.launch(executable_path=exe, headless=True, args=CHROMIUM_ARGS)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait(predicate, timeout: float, what: str, interval: float = 0.1):
    """``predicate()``'s first value that is neither None nor False, polled every ``interval`` seconds."""
    end = time.monotonic() + timeout
    while True:
        value = predicate()
        if value is not None and value is not False:
            return value
        if time.monotonic() > end:
            raise AssertionError(f"timed out after {timeout:g} s waiting for {what}")
        time.sleep(interval)


def rgb(png: bytes) -> np.ndarray:
    import matplotlib.image as mpimg

    return mpimg.imread(io.BytesIO(png), format="png")[..., :3]


def arm_pixels(image: np.ndarray) -> np.ndarray:
    """Pixels in warm colours (orange joints, yellow centres of mass, red tool): the arm in meshcat's blue scene."""
    r, b = image[..., 0], image[..., 2]
    return (r > 0.5) & (r - b > 0.25)


def settled_shot(locator, timeout: float = 30.0) -> np.ndarray:
    """A screenshot once two consecutive ones agree (the page has drawn what it received)."""
    last = [None]

    def same():
        img = rgb(locator.screenshot())
        ok = last[0] is not None and img.shape == last[0].shape and np.abs(img - last[0]).max() < 0.02
        last[0] = img
        return img if ok else None

    return wait(same, timeout, "a viewer's picture to settle", interval=0.3)


def lab_settings(folder: Path) -> Path:
    """A JupyterLab user-settings folder (for ``JUPYTERLAB_SETTINGS_DIR``) in ``folder``: every cell in the
    page (no virtual scrolling, so a test sees every output), and no news or update checks."""
    tracker = folder / "@jupyterlab" / "notebook-extension"
    tracker.mkdir(parents=True)
    (tracker / "tracker.jupyterlab-settings").write_text(json.dumps({"windowingMode": "none"}))
    news = folder / "@jupyterlab" / "apputils-extension"
    news.mkdir(parents=True)
    (news / "notification.jupyterlab-settings").write_text(json.dumps({"fetchNews": "false",
                                                                      "checkForUpdates": False}))
    return folder
