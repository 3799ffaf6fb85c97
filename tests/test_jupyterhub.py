"""The course on a real JupyterHub on this machine, as docs/jupyterhub.md deploys it.

One hub for the whole module: JupyterHub with configurable-http-proxy, the DummyAuthenticator (one
password) and the SimpleLocalProcessSpawner (every user's server runs as this unix user, each in a home
folder of its own under a temporary folder), two students, every port picked free.  The student
servers get what the recipe puts in the image: the course package, nbgitpuller, jupyter-server-proxy,
nbgrader with the formgrader and create-assignment extensions disabled, an nbgrader config naming the
exchange and the student id from ``JUPYTERHUB_USER``, and ``NUMBA_CACHE_DIR`` pointing at a numba
cache warmed once by ``python -m course_lib warm`` and then made read-only.

1. student1 opens the nbgitpuller link of the student release (a git repository made by
   ``python -m course_lib release``), logs in, lands in notebook 01, and runs all cells in headless
   Chromium: Run All reaches the last cell with no error output except cells tagged
   ``raises-exception``; every viewer goes live and draws its arm, its page and websocket through
   ``/user/student1/proxy/``.
2. student2, logged in, neither lists nor opens student1's scene: not through student1's URL (the
   hub refuses), not through student2's own proxy path with the scene's secret removed (the viewer
   server's index and the bare scene URL answer with an error, and the websocket sends nothing).
3. nbgrader's exchange cycle on notebook 00: the instructor exports (``python -m course_lib
   export-nbgrader``), generates and releases; each student fetches and submits through the
   Assignments API of their own server on the hub (student1 right answers, student2 one right and
   one wrong); the instructor collects, autogrades and exports; the CSV names the hub users and
   holds the expected points.
4. Students do not see the formgrader, and at the end every process the hub started (proxy,
   single-user servers, kernels, viewer servers) is gone.

Without jupyterhub, configurable-http-proxy (``npm install configurable-http-proxy``; ``.ci/run`` puts
it in ``node_modules/.bin``), Playwright or Chromium the tests skip with a message; in CI (``CI=true``)
they fail.
"""
from __future__ import annotations

import csv
import json
import os
import re
import secrets
import shutil
import stat
import subprocess
import sys
import textwrap
import time
import urllib.parse
import urllib.request
from pathlib import Path

import pytest

from browser_tools import arm_pixels, chromium_path, free_port, lab_settings, launch, need, settled_shot, wait
from grading_toys import grading_cache

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
NOTEBOOK = "01_dh_frames"
ASSIGNMENT = "00_setup_check"
COURSE_ID = "robot-dynamics"
STUDENTS = ("student1", "student2")
PASSWORD = "course-test-password"
#: nbgrader's lab extensions and server extension that only the instructor may have
INSTRUCTOR_LAB_EXTENSIONS = ("@jupyter/nbgrader:formgrader", "@jupyter/nbgrader:create-assignment")
INSTRUCTOR_SERVER_EXTENSIONS = ("nbgrader.server_extensions.formgrader",)
#: the environment variable whose value marks every process of this module's hub
MARKER = "COURSE_HUB_TEST_RUN"
pytestmark = pytest.mark.slow


def _chp() -> str | None:
    local = ROOT / "node_modules" / ".bin" / "configurable-http-proxy"
    return str(local) if local.exists() else shutil.which("configurable-http-proxy")


def _run(args, cwd, env=None, timeout=600) -> subprocess.CompletedProcess:
    r = subprocess.run([str(a) for a in args], cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    assert r.returncode == 0, f"{' '.join(map(str, args))} failed:\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}"
    return r


def _marked_pids(marker: str) -> list[int]:
    """The processes whose environment holds ``MARKER=marker``: what this module's hub started."""
    token = f"{MARKER}={marker}".encode()
    pids = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit() or int(entry.name) == os.getpid():
            continue
        try:
            if token in (entry / "environ").read_bytes().split(b"\0"):
                pids.append(int(entry.name))
        except OSError:
            continue
    return pids


def _cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")[:200]
    except OSError:
        return "?"


class Hub:
    """JupyterHub on 127.0.0.1 with the DummyAuthenticator and the SimpleLocalProcessSpawner."""

    def __init__(self, folder: Path, chp: str, student_env: dict[str, str]):
        self.folder = folder
        self.port, self.api_port, self.hub_port = free_port(), free_port(), free_port()
        while len({self.port, self.api_port, self.hub_port}) < 3:
            self.api_port, self.hub_port = free_port(), free_port()
        self.base = f"http://127.0.0.1:{self.port}"
        self.marker = secrets.token_hex(8)
        self.homes = folder / "home"
        settings = lab_settings(folder / "lab-settings")
        env_of_servers = {MARKER: self.marker, "JUPYTERLAB_SETTINGS_DIR": str(settings), **student_env}
        config = folder / "jupyterhub_config.py"
        config.write_text(textwrap.dedent(f"""\
            c = get_config()  # noqa: F821
            c.JupyterHub.bind_url = "http://127.0.0.1:{self.port}"
            c.JupyterHub.hub_ip = "127.0.0.1"
            c.JupyterHub.hub_port = {self.hub_port}
            c.ConfigurableHTTPProxy.api_url = "http://127.0.0.1:{self.api_port}"
            c.ConfigurableHTTPProxy.command = [{chp!r}]
            c.ConfigurableHTTPProxy.pid_file = {str(folder / "proxy.pid")!r}
            c.JupyterHub.db_url = "sqlite:///{folder / 'jupyterhub.sqlite'}"
            c.JupyterHub.cookie_secret_file = {str(folder / "cookie_secret")!r}
            c.JupyterHub.authenticator_class = "dummy"
            c.DummyAuthenticator.password = {PASSWORD!r}
            c.Authenticator.allowed_users = {set(STUDENTS)!r}
            c.JupyterHub.spawner_class = "simple"
            c.SimpleLocalProcessSpawner.home_dir_template = {str(self.homes / "{username}")!r}
            c.Spawner.cmd = [{str(BIN / "jupyterhub-singleuser")!r}]
            c.Spawner.args = ["--allow-root"]
            c.Spawner.default_url = "/lab"
            c.Spawner.environment = {env_of_servers!r}
            c.Spawner.start_timeout = 120
            c.Spawner.http_timeout = 120
            """))
        env = {**os.environ, MARKER: self.marker, "PYTHONPATH": str(ROOT),
               "PATH": f"{BIN}{os.pathsep}{os.environ.get('PATH', '')}"}
        self.log = open(folder / "hub.log", "w")
        self.proc = subprocess.Popen([str(BIN / "jupyterhub"), "-f", str(config)], cwd=folder, env=env,
                                     stdout=self.log, stderr=subprocess.STDOUT, start_new_session=True)
        wait(self._ready, 90, "JupyterHub to answer /hub/api/")

    def _ready(self) -> bool:
        if self.proc.poll() is not None:
            raise AssertionError(f"JupyterHub exited: {self.log_text()[-3000:]}")
        try:
            with urllib.request.urlopen(f"{self.base}/hub/api/", timeout=5) as r:
                return "version" in json.loads(r.read())
        except OSError:
            return False

    def log_text(self) -> str:
        self.log.flush()
        return (self.folder / "hub.log").read_text(errors="replace")

    def home(self, user: str) -> Path:
        return self.homes / user

    def close(self) -> list[str]:
        """Stop the hub (it stops the proxy and the servers, which stop their kernels); the processes left."""
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(60)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(10)
        try:
            wait(lambda: not _marked_pids(self.marker), 30, "the hub's processes to exit", interval=0.3)
            left = []
        except AssertionError:
            left = [f"{pid}: {_cmdline(pid)}" for pid in _marked_pids(self.marker)]
            for pid in _marked_pids(self.marker):   # nothing outlives the test, even when it fails
                try:
                    os.kill(pid, 9)
                except ProcessLookupError:
                    pass
        self.log.close()
        return left


def _menu(page, menu: str, item: str) -> None:
    page.locator(".lm-MenuBar-item", has_text=re.compile(rf"^{menu}$")).first.click()
    page.locator(".lm-Menu-itemLabel", has_text=re.compile(rf"^{re.escape(item)}$")).first.click()


#: The state of every code cell: its prompt, whether it shows an error, and the notebook's cell index.
CELL_STATE_JS = """() => [...document.querySelectorAll('.jp-Notebook .jp-Cell')].map((c, i) => ({
    index: i, code: c.classList.contains('jp-CodeCell'),
    prompt: ((c.querySelector('.jp-InputPrompt') || {}).textContent || '').trim(),
    error: [...c.querySelectorAll(".jp-OutputArea-output[data-mime-type='application/vnd.jupyter.stderr']")]
           .map(e => e.innerText).filter(t => /Traceback|Error/.test(t)).join('\\n').slice(0, 1500)}))"""


def _run_all_as_a_student(page, timeout_s: float = 240) -> list[dict]:
    """Run All; where the run stops at an error, run the next cell and all below, as a student would.

    Returns the stops: ``{"index": cell index, "error": text}`` for each error that ended a run."""
    stops = []
    _menu(page, "Run", "Run All Cells")
    end = time.monotonic() + timeout_s
    while True:
        quiet = []      # prompts seen while the kernel was idle: a run has stopped only when they hold still

        def settled():
            cells = page.evaluate(CELL_STATE_JS)
            code = [c for c in cells if c["code"]]
            if not code or any(c["prompt"] == "[*]:" for c in code):
                quiet.clear()
                return None
            if re.match(r"^\[\d+\]", code[-1]["prompt"]):
                return {"done": True, "cells": cells}
            # after an error in a cell tagged raises-exception JupyterLab clears the [*] marks of the cells
            # still queued, which run all the same: a stop is an idle kernel with prompts unchanged for 5 s
            prompts = [c["prompt"] for c in code]
            idle = page.locator("text=/Python 3.*\\| Idle/").count() > 0
            if not idle or (quiet and quiet[0][1] != prompts):
                quiet[:] = [(time.monotonic(), prompts)] if idle else []
                return None
            if not quiet:
                quiet.append((time.monotonic(), prompts))
            if time.monotonic() - quiet[0][0] < 5:
                return None
            seen = {s["index"] for s in stops}
            errors = [c for c in code if c["error"] and c["index"] not in seen]
            return {"done": False, "cells": cells, "stop": errors[-1]} if errors else None

        state = wait(settled, max(end - time.monotonic(), 1), "Run All to finish or stop", interval=0.3)
        if state["done"]:
            return stops
        stop = state["stop"]
        stops.append({"index": stop["index"], "error": stop["error"]})
        page.locator(".jp-Notebook .jp-Cell").nth(stop["index"] + 1).locator(".jp-InputPrompt, .jp-InputArea") \
            .first.click()
        _menu(page, "Run", "Run Selected Cell and All Below")


def _login(page, hub: Hub, user: str, next_url: str) -> None:
    page.goto(f"{hub.base}/hub/login?next={urllib.parse.quote(next_url)}")
    page.fill("input[name=username]", user)
    page.fill("input[name=password]", PASSWORD)
    page.click("input[type=submit], button[type=submit]")


def _xsrf(context, user: str) -> str:
    for cookie in context.cookies():
        if cookie["name"] == "_xsrf" and cookie["path"].startswith(f"/user/{user}"):
            return cookie["value"]
    raise AssertionError(f"no _xsrf cookie of /user/{user}/: {[c['name'] for c in context.cookies()]}")


def _assignment_action(context, hub: Hub, user: str, action: str) -> dict | list:
    r = context.request.post(f"{hub.base}/user/{user}/assignments/{action}",
                             form={"course_id": COURSE_ID, "assignment_id": ASSIGNMENT},
                             headers={"X-XSRFToken": _xsrf(context, user)})
    assert r.ok, f"{user}: assignments/{action} answered {r.status}: {r.text()[:1000]}"
    body = r.json()
    assert not (isinstance(body, dict) and body.get("success") is False), f"{user}: {action} failed: {body}"
    return body


def _save(context, hub: Hub, user: str, path: str, nb: dict) -> None:
    r = context.request.put(f"{hub.base}/user/{user}/api/contents/{path}",
                            data=json.dumps({"type": "notebook", "format": "json", "content": nb}),
                            headers={"X-XSRFToken": _xsrf(context, user), "Content-Type": "application/json"})
    assert r.ok, f"{user}: saving {path} answered {r.status}: {r.text()[:1000]}"


def _git(*args, cwd):
    env = {**os.environ, "GIT_AUTHOR_NAME": "Lecturer", "GIT_AUTHOR_EMAIL": "lecturer@example.org",
           "GIT_COMMITTER_NAME": "Lecturer", "GIT_COMMITTER_EMAIL": "lecturer@example.org"}
    _run(["git", *args], cwd=cwd, env=env)


def doc_block(name: str) -> str:
    """The fenced block of docs/jupyterhub.md after the line ``<!-- test_jupyterhub: name -->``."""
    text = (ROOT / "docs" / "jupyterhub.md").read_text()
    m = re.search(rf"<!-- test_jupyterhub: {re.escape(name)} -->\n```\w*\n(.*?)\n```", text, re.S)
    assert m, f"docs/jupyterhub.md has no block marked 'test_jupyterhub: {name}'"
    return m[1] + "\n"


def _image_config(folder: Path, exchange: Path, cache: Path) -> Path:
    """The image's Jupyter config as docs/jupyterhub.md gives it (there in ``$PREFIX/etc/jupyter``, here in a
    folder that the student servers read as JUPYTER_CONFIG_PATH: this test must not change its environment)."""
    folder.mkdir()
    doc = (ROOT / "docs" / "jupyterhub.md").read_text()
    assert set(re.findall(r"jupyter labextension disable --level=sys_prefix (\S+)", doc)) == \
        set(INSTRUCTOR_LAB_EXTENSIONS), "docs/jupyterhub.md disables other lab extensions than the test checks"
    env = {**os.environ, "JUPYTER_CONFIG_DIR": str(folder)}
    for ext in INSTRUCTOR_LAB_EXTENSIONS:       # the same page_config.json as --level=sys_prefix writes there
        _run([BIN / "jupyter", "labextension", "disable", "--level=user", ext], cwd=folder, env=env)
    (folder / "jupyter_server_config.json").write_text(doc_block("jupyter_server_config.json"))
    assert json.loads(doc_block("jupyter_server_config.json"))["ServerApp"]["jpserver_extensions"] == \
        {ext: False for ext in INSTRUCTOR_SERVER_EXTENSIONS}
    # beside it, what nbgrader's install puts into the environment's folder, which the file above overrides
    (folder / "jupyter_server_config.d").mkdir()
    shutil.copy(BIN.parent / "etc" / "jupyter" / "jupyter_server_config.d" / "nbgrader.json",
                folder / "jupyter_server_config.d" / "nbgrader.json")
    nbgrader_config = doc_block("nbgrader_config.py")
    server_config = doc_block("jupyter_server_config.py")
    assert "/srv/nbgrader/exchange" in nbgrader_config and "/opt/course/numba-cache" in server_config
    (folder / "nbgrader_config.py").write_text(nbgrader_config.replace("/srv/nbgrader/exchange", str(exchange)))
    (folder / "jupyter_server_config.py").write_text(server_config.replace("/opt/course/numba-cache", str(cache)))
    return folder


@pytest.fixture(scope="module")
def deployment(tmp_path_factory, warm_numba):
    """The hub with its two students, the release as a git repository, the exchange; stopped at the end."""
    need(shutil.which("jupyterhub", path=str(BIN)) is not None, "jupyterhub is not installed (pip install -e '.[dev]')")
    chp = _chp()
    need(chp is not None, "configurable-http-proxy not found in node_modules/.bin or on PATH "
                          "(npm install configurable-http-proxy)")
    try:
        import nbgitpuller  # noqa: F401
        import nbgrader  # noqa: F401
        from playwright.sync_api import sync_playwright
    except ImportError as exc:
        need(False, f"{exc.name} is not installed (pip install -e '.[dev]')")
    exe = chromium_path()
    need(exe is not None, "Chromium not found (apt-get install -y chromium)")
    t0 = time.monotonic()
    tmp = tmp_path_factory.mktemp("hub")
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    # the student release, as a git repository that nbgitpuller clones
    repo = tmp / "robot-dynamics-student"
    _run([sys.executable, "-m", "course_lib", "release", repo], cwd=tmp, env=env)
    _git("init", "-q", "-b", "main", cwd=repo)
    _git("add", "-A", cwd=repo)
    _git("commit", "-q", "-m", "student release", cwd=repo)
    # the image's numba cache: warmed once, then read-only for the students
    # (in the background, while the release is written and committed)
    cache = tmp / "numba-cache"
    warm = subprocess.Popen([sys.executable, "-m", "course_lib", "warm"], cwd=tmp, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, env={**env, "NUMBA_CACHE_DIR": str(cache)})
    # the instructor's export of the assignment, also in the background (exchange_cycle waits for it)
    instructor = tmp / "instructor"
    instructor.mkdir()
    course = instructor / "course"
    instructor_env = {**env, "HOME": str(instructor), "JUPYTERHUB_USER": "instructor",
                      "JUPYTER_CONFIG_DIR": str(instructor / ".jupyter"),
                      "PATH": f"{BIN}{os.pathsep}{os.environ.get('PATH', '')}"}
    # (the test session's numba kernels, as an instructor's second export would find them in its --cache-dir)
    export = subprocess.Popen([sys.executable, "-m", "course_lib", "export-nbgrader", str(course), "--only",
                               ASSIGNMENT, "--cache-dir", str(grading_cache(instructor / "cache", warm_numba))],
                              cwd=instructor, env=instructor_env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                              text=True)
    exchange = tmp / "exchange"
    exchange.mkdir()
    exchange.chmod(0o777)
    image = _image_config(tmp / "image-config", exchange, cache)
    out, _ = warm.communicate(timeout=600)      # the servers copy the cache when they start
    assert warm.returncode == 0, f"python -m course_lib warm failed:\n{out[-3000:]}"
    for path in [cache, *cache.rglob("*")]:     # the image's cache is read-only for the students
        path.chmod(path.stat().st_mode & ~(stat.S_IWUSR | stat.S_IWGRP | stat.S_IWOTH))
    print(f"\n[hub test] release, background warm and export started: {time.monotonic() - t0:.0f} s")
    hub = Hub(tmp, chp, {"JUPYTER_CONFIG_PATH": str(image),
                         "PYTHONPATH": str(ROOT)})
    print(f"[hub test] hub up: {time.monotonic() - t0:.0f} s")
    p = sync_playwright().start()
    browser = launch(p, exe)
    d = {"hub": hub, "tmp": tmp, "repo": repo, "cache": cache, "warm": warm, "exchange": exchange,
         "export": export, "course": course, "instructor_env": instructor_env,
         "browser": browser, "contexts": {}, "t0": t0}
    try:
        yield d
    finally:
        for proc in (warm, export):
            if proc.poll() is None:
                proc.kill()
            proc.communicate()
        browser.close()
        p.stop()
        left = hub.close()
        print(f"\nhub test wall time: {time.monotonic() - t0:.0f} s")
        assert not left, f"processes left running after the hub stopped: {left}"


def _student(deployment, user: str):
    """The browser context of ``user``, logged in, their server started (created on first use)."""
    if user not in deployment["contexts"]:
        context = deployment["browser"].new_context(viewport={"width": 1400, "height": 1000})
        page = context.new_page()
        _login(page, deployment["hub"], user, "/hub/user-redirect/lab")
        page.wait_for_url(re.compile(rf"/user/{user}/lab"), timeout=120_000)
        page.wait_for_selector(".jp-LabShell", timeout=120_000)
        deployment["contexts"][user] = (context, page)
    return deployment["contexts"][user]


@pytest.fixture(scope="module")
def student1_run(deployment):
    """student1 follows the nbgitpuller link to notebook 01 of the release and runs all of it."""
    hub = deployment["hub"]
    context = deployment["browser"].new_context(viewport={"width": 1400, "height": 1000})
    page = context.new_page()
    sockets = []
    page.on("websocket", lambda ws: sockets.append(ws.url))
    folder = deployment["repo"].name
    link = (f"/hub/user-redirect/git-pull?repo={urllib.parse.quote('file://' + str(deployment['repo']), safe='')}"
            f"&branch=main&urlpath={urllib.parse.quote(f'lab/tree/{folder}/notebooks/{NOTEBOOK}.ipynb', safe='')}")
    _login(page, hub, "student1", link)
    page.wait_for_url(re.compile(rf"/user/student1/lab/tree/{folder}/notebooks/{NOTEBOOK}\.ipynb"), timeout=180_000)
    deployment["contexts"]["student1"] = (context, page)
    path = hub.home("student1") / folder / "notebooks" / f"{NOTEBOOK}.ipynb"
    nb = json.loads(path.read_text())
    page.wait_for_function(f"() => document.querySelectorAll('.jp-Notebook .jp-Cell').length >= {len(nb['cells'])}",
                           timeout=120_000)
    page.wait_for_selector("text=/Python 3.*\\| Idle/", timeout=120_000)
    print(f"[hub test] student1 in notebook {NOTEBOOK} through nbgitpuller: {time.monotonic() - deployment['t0']:.0f} s")
    stops = _run_all_as_a_student(page)
    print(f"[hub test] Run All done ({len(stops)} stops): {time.monotonic() - deployment['t0']:.0f} s")
    cells = page.evaluate(CELL_STATE_JS)
    expected = {i for i, c in enumerate(nb["cells"]) if "raises-exception" in c["metadata"].get("tags", [])}
    return {"page": page, "context": context, "stops": stops, "cells": cells, "expected": expected,
            "sockets": sockets, "notebook": nb}


def test_run_all_of_the_blank_release_reaches_the_last_cell(student1_run):
    stops = student1_run["stops"]
    assert not stops, (f"Run All stopped {len(stops)} time(s) in the blank release of {NOTEBOOK}; first at cell "
                       f"{stops[0]['index']}:\n{stops[0]['error'][-800:]}")
    unexpected = [c for c in student1_run["cells"] if c["error"] and c["index"] not in student1_run["expected"]]
    assert not unexpected, f"error output in cells not tagged raises-exception: {[(c['index'], c['error'][-300:]) for c in unexpected]}"


def test_every_viewer_is_drawn_through_the_students_proxy(student1_run):
    page = student1_run["page"]
    page.wait_for_function("""() => { const v = [...document.querySelectorAll('.course-lib-viewer')];
                                      return v.length > 0 && v.every(e => e.dataset.live === '1'); }""",
                           timeout=120_000)
    viewers = page.locator(".course-lib-viewer")
    n = viewers.count()
    srcs = [viewers.nth(i).locator("iframe").get_attribute("src") for i in range(n)]
    print(f"\n{n} viewers, e.g. {srcs[0]}")
    assert all(s and s.startswith("/user/student1/proxy/") and "/scene/" in s for s in srcs), srcs
    scene_sockets = [u for u in student1_run["sockets"] if "/scene/" in u]
    assert scene_sockets and all(urllib.parse.urlsplit(u).path.startswith("/user/student1/proxy/")
                                 for u in scene_sockets), scene_sockets
    for i in range(n):
        viewer = viewers.nth(i)
        viewer.scroll_into_view_if_needed()
        drawn = int(arm_pixels(settled_shot(viewer)).sum())
        assert drawn > 300, f"viewer {i} ({srcs[i]}) shows no arm ({drawn} warm pixels)"
    student1_run["srcs"] = srcs


def _scene_parts(src: str):
    """``(port, secret path segments, 'scene/<id>/...', query, scene id)`` of a viewer's iframe src."""
    u = urllib.parse.urlsplit(src)
    m = re.match(r"^/user/[^/]+/proxy/(\d+)/(.*?)(scene/([A-Za-z0-9_-]+)/.*)$", u.path)
    assert m, f"not a viewer URL through a user's proxy: {src}"
    return m[1], m[2], m[3], u.query, m[4]


def _bare_urls(src: str, user: str) -> list[str]:
    """The scene's URL through ``user``'s proxy with its secret taken out: path prefix dropped, query dropped, both."""
    port, prefix, rest, query, _ = _scene_parts(src)
    base = f"/user/{user}/proxy/{port}/"
    whole = base + prefix + rest + (f"?{query}" if query else "")      # with its secret: not a bare form
    forms = {base + rest + (f"?{query}" if query else ""), base + prefix + rest, base + rest}
    if prefix.strip("/"):                                                 # and a wrong secret of that length
        forms.add(base + prefix.strip("/")[::-1] + "/" + rest)
    return sorted(forms - {whole})


def test_another_student_cannot_list_or_open_the_scene(deployment, student1_run):
    page1 = student1_run["page"]
    page1.wait_for_function("() => document.querySelectorAll('.course-lib-viewer iframe').length > 0", timeout=60_000)
    src = page1.locator(".course-lib-viewer iframe").first.get_attribute("src")
    port, prefix, rest, query, scene = _scene_parts(src)
    hub = deployment["hub"]
    context, page = _student(deployment, "student2")
    leaks = []

    def refused(url: str):
        r = context.request.get(hub.base + url, fail_on_status_code=False)
        body = r.text()
        print(f"student2 GET {url}: {r.status}")
        if r.ok or scene in body:
            leaks.append(f"{url} -> {r.status}{', names the scene' if scene in body else ''}")

    # through student1's own URL: the hub does not let student2 into student1's server
    refused(src)
    # through student2's own proxy: the viewer server's index, and the scene without its secret
    refused(f"/user/student2/proxy/{port}/")
    for url in _bare_urls(src, "student2"):
        refused(url)
    # the websocket of the scene without its secret sends nothing
    for url in _bare_urls(src, "student2"):
        path = urllib.parse.urlsplit(url)
        ws = f"ws://127.0.0.1:{hub.port}{path.path.rstrip('/')}/ws" + (f"?{path.query}" if path.query else "")
        got = page.evaluate("""(url) => new Promise(done => {
            const s = new WebSocket(url); s.binaryType = 'arraybuffer'; let n = 0;
            s.onmessage = e => { n += 1; s.close(); };
            s.onclose = () => done(n); s.onerror = () => {}; })""", ws)
        print(f"student2 websocket {ws}: {got} message(s)")
        if got:
            leaks.append(f"{ws} sent {got} message(s) of the scene")
    assert prefix or query, f"the scene URL carries no secret (no path segment before scene/, no query): {src}"
    assert not leaks, "student2 reached student1's scene:\n" + "\n".join(leaks)


def test_students_do_not_see_the_formgrader(deployment):
    hub = deployment["hub"]
    context, page = _student(deployment, "student2")
    r = context.request.get(f"{hub.base}/user/student2/formgrader", fail_on_status_code=False)
    assert r.status == 404, f"/user/student2/formgrader answered {r.status}"
    page.locator(".lm-MenuBar-item", has_text="Nbgrader").first.click()
    labels = [t.strip() for t in page.locator(".lm-Menu-itemLabel").all_inner_texts()]
    page.keyboard.press("Escape")
    print(f"\nstudent2's Nbgrader menu: {labels}")
    assert "Assignment List" in labels, labels
    assert not any("Formgrader" in t for t in labels), labels
    create = page.locator("text=Create Assignment")
    assert create.count() == 0, "student2 sees Create Assignment"


@pytest.fixture(scope="module")
def exchange_cycle(deployment):
    """Export, generate, release; fetch and submit as each student through the hub; collect, autograde, export."""
    from course_lib.grading import notebook_dir
    from course_lib.grading.notebook import read_reference

    hub = deployment["hub"]
    course, env = deployment["course"], deployment["instructor_env"]
    logs = {}
    out, err = deployment["export"].communicate(timeout=600)
    logs["export"] = subprocess.CompletedProcess(deployment["export"].args, deployment["export"].returncode, out, err)
    assert deployment["export"].returncode == 0, f"export-nbgrader failed:\n{out[-3000:]}\n{err[-3000:]}"
    exported_config = (course / "nbgrader_config.py").read_text()
    students_config = (course / "nbgrader_config_students.py").read_text()
    with (course / "nbgrader_config.py").open("a") as f:   # the site's part: where the exchange is
        f.write(f"\nc.Exchange.root = {str(deployment['exchange'])!r}\n")
    nbgrader = [BIN / "nbgrader"]
    for step in (["generate_assignment", ASSIGNMENT], ["release_assignment", ASSIGNMENT]):
        logs[step[0]] = _run(nbgrader + step, cwd=course, env=env)

    source = {c["metadata"]["nbgrader"]["grade_id"]: c["source"]
              for c in json.loads((course / "source" / ASSIGNMENT / f"{ASSIGNMENT}.ipynb").read_text())["cells"]
              if c["metadata"].get("nbgrader", {}).get("solution")}
    ref = read_reference(notebook_dir() / f"{ASSIGNMENT}.ipynb")
    auto = [e for e in ref.exercises.values() if not e.manual]
    wrong = next(e for e in reversed(auto) if e.wrong)          # student2 gets this one wrong, the rest right
    for user in STUDENTS:
        context, _ = _student(deployment, user)
        listed = _assignment_action(context, hub, user, "fetch")
        fetched = next(hub.home(user).rglob(f"{ASSIGNMENT}/{ASSIGNMENT}.ipynb"))
        nb = json.loads(fetched.read_text())
        for cell in nb["cells"]:
            gid = cell["metadata"].get("nbgrader", {}).get("grade_id")
            if cell["metadata"].get("nbgrader", {}).get("solution") and gid in source:
                cell["source"] = wrong.wrong[0][1] if (user == "student2" and gid == wrong.id) else source[gid]
        _save(context, hub, user, str(fetched.relative_to(hub.home(user))), nb)
        _assignment_action(context, hub, user, "submit")
        logs[f"fetch {user}"] = listed
    for step in (["collect", ASSIGNMENT], ["autograde", ASSIGNMENT, "--create"],
                 ["export", "--to", course / "grades.csv"]):
        logs[step[0]] = _run(nbgrader + step, cwd=course, env=env)
    rows = list(csv.DictReader((course / "grades.csv").open()))
    print(f"[hub test] exchange cycle done: {time.monotonic() - deployment['t0']:.0f} s")
    return {"rows": rows, "auto": auto, "wrong": wrong, "course": course, "logs": logs,
            "exported_config": exported_config, "students_config": students_config}


def test_exchange_cycle_grades_each_hub_user(exchange_cycle):
    rows = {r["student_id"]: r for r in exchange_cycle["rows"] if r["assignment"] == ASSIGNMENT}
    print(f"\ngradebook: {[(s, r['raw_score'], r['max_score']) for s, r in rows.items()]}")
    assert set(rows) == set(STUDENTS), f"student ids in the export: {sorted(rows)} (expected the hub users)"
    full = sum(e.points for e in exchange_cycle["auto"])
    assert float(rows["student1"]["raw_score"]) == pytest.approx(full)
    assert float(rows["student2"]["raw_score"]) == pytest.approx(full - exchange_cycle["wrong"].points)


def test_exported_nbgrader_config_is_complete_and_recognized(exchange_cycle):
    """The instructor's exported config names the course root and acts on every student (the instructor's
    own server has JUPYTERHUB_USER too); the students' config written beside it takes the student id from
    JUPYTERHUB_USER, as the image's config of this recipe does; nbgrader recognises every option."""
    config = exchange_cycle["exported_config"]
    assert f"c.CourseDirectory.root = {str(exchange_cycle['course'])!r}" in config, \
        "the exported nbgrader_config.py does not set c.CourseDirectory.root to the course root"
    assert 'c.CourseDirectory.student_id = "*"' in config, "the instructor's config does not act on every student"
    students = exchange_cycle["students_config"]
    assert 'c.CourseDirectory.student_id = os.environ["JUPYTERHUB_USER"]' in students, \
        "the exported students' config does not take student ids from JUPYTERHUB_USER"
    noise = [f"{step}: {line.strip()}" for step, r in exchange_cycle["logs"].items()
             if isinstance(r, subprocess.CompletedProcess)
             for line in (r.stdout + r.stderr).splitlines() if "not recognized" in line]
    assert not noise, "nbgrader does not recognize options of the exported config:\n" + "\n".join(noise)


def test_a_kernel_takes_the_numba_kernels_from_the_image_cache(deployment, student1_run):
    """student1's kernel has NUMBA_CACHE_DIR on the copy of the image's warm cache in student1's home, and a
    kernel with that cache compiles nothing: its files stay as they were."""
    home = deployment["hub"].home("student1")
    copy = home / ".cache" / "course_lib-numba"
    kernels = [pid for pid in _marked_pids(deployment["hub"].marker) if "ipykernel" in _cmdline(pid)]
    envs = [dict(kv.split(b"=", 1) for kv in Path(f"/proc/{pid}/environ").read_bytes().split(b"\0") if b"=" in kv)
            for pid in kernels]
    mine = [e for e in envs if e.get(b"JUPYTERHUB_USER") == b"student1"]
    assert mine, f"no kernel of student1 among {[_cmdline(pid) for pid in kernels]}"
    assert all(e.get(b"NUMBA_CACHE_DIR", b"").decode() == str(copy) for e in mine), \
        [e.get(b"NUMBA_CACHE_DIR") for e in mine]

    def listing(folder):
        return {str(p.relative_to(folder)): p.stat().st_mtime_ns for p in folder.rglob("*") if p.is_file()}

    before = listing(copy)
    assert any(name.endswith(".nbi") for name in before), f"no numba index in {copy}"
    assert set(before) == set(listing(deployment["cache"])), "the copy differs from the image's cache"
    code = ("import numpy as np, course_lib as cl; m = cl.compile(cl.load_robot('puma600'), 'numba'); "
            "z = np.zeros(6); m.inverse_dynamics(z, z, z); m.mass_matrix(z); m.forward_dynamics(z, z, z)")
    _run([sys.executable, "-c", code], cwd=home, env={**os.environ, "PYTHONPATH": str(ROOT), "NUMBA_CACHE_DIR": str(copy)})
    assert listing(copy) == before, "a kernel compiled numba kernels that the warmed cache should have held"
