"""The course's meshcat server: ``python -m course_lib.meshcat_server``.

meshcat 0.3.2 starts its own server for every ``meshcat.Visualizer()``, lets the
web server listen on all network interfaces, pipes the server's stderr without
ever reading it (the server freezes after about 600 browser connections), and
leaves the server running when its kernel is killed.  This launcher runs a bridge
of its own (:class:`SceneBridge`, the same protocol as meshcat's ``ZMQWebSocketBridge``
and meshcat's viewer page script) with these fixes:

* any number of independent scenes, one per viewer (``/<token>/scene/<id>/``), instead of one
  scene shared by every visualizer of a kernel;
* private to its user: on a shared machine (a one-machine JupyterHub) every user's
  kernel shares 127.0.0.1, and the notebook server's proxy forwards to any local port,
  so the server itself checks a secret on every request.  Each server draws a random
  token of :data:`TOKEN_BYTES` bytes; every page, asset and websocket URL starts with
  ``/<token>/`` (compared with :func:`hmac.compare_digest`), anything else is answered
  404, and nothing lists the scenes.  The token reaches the kernel in the handshake on
  the server's stdout pipe, never on a command line (``/proc/<pid>/cmdline`` is
  world-readable).  The ZMQ control socket is a Unix socket (``ipc://``) in a fresh
  directory of mode 0700 (:func:`control_parent`: the user's ``XDG_RUNTIME_DIR``, else
  Jupyter's runtime folder, else the temporary folder), removed at exit, so no other
  user can connect to it;
* the web server listens on 127.0.0.1 only, on the port asked for or a free one
  picked by the operating system;
* after one handshake line on stdout, ``ready zmq_url=<url> web_url=<url> token=<token>``,
  stdout and stderr go to the null device (or to ``--log``, a file of mode 0600), so
  nothing can fill a pipe;
* it polls its parent's process id and exits as soon as the parent is gone
  (a kernel killed with SIGKILL leaves no orphan), and exits cleanly on SIGTERM.

It is started by :func:`start_server` (re-exported as
:func:`course_lib.viz.start_server`, which the viewers call); a user does not
run it by hand.  On failure (a port taken, meshcat missing) it prints one line
``error <message>`` and exits with status 2.  The client side here keeps one
server per kernel, talks to it through a ZMQ socket with timeouts (a frozen
server raises :class:`ViewerError` instead of blocking), and stops it at exit.
"""
from __future__ import annotations

import argparse
import atexit
import hmac
import os
import re
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import dataclasses
from dataclasses import dataclass
from pathlib import Path

__all__ = ["ViewerError", "ViewerServer", "SceneBridge", "SceneRecord", "start_server", "stop_server", "current_server", "free_port",
           "connection", "running_connection", "note", "OPEN_VIEWERS", "main"]

#: Seconds between two checks that the parent process is alive.
PARENT_POLL_S = 0.25
#: Only interface the servers listen on.
HOST = "127.0.0.1"
#: Random bytes of a server's token (``secrets.token_urlsafe``: 43 URL-safe characters, 256 bits).
TOKEN_BYTES = 32
#: Name of the control socket inside its private directory.
CONTROL_SOCKET = "control"
#: Longest path of a Unix socket (``sun_path`` is 108 bytes with its terminating zero).
_UNIX_PATH_MAX = 107


def free_port(host: str = HOST) -> int:
    """A TCP port on ``host`` that is free right now (the OS picks it)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return s.getsockname()[1]


def control_parent() -> str:
    """The folder that gets the control socket's private directory: the first usable of the user's
    ``XDG_RUNTIME_DIR``, Jupyter's runtime folder (``JUPYTER_RUNTIME_DIR``, default
    ``~/.local/share/jupyter/runtime``) and the temporary folder.  Usable: a writable folder
    short enough for a Unix socket path below it."""
    candidates = [os.environ.get("XDG_RUNTIME_DIR", "")]
    try:
        from jupyter_core.paths import jupyter_runtime_dir

        candidates.append(jupyter_runtime_dir())
    except ImportError:  # jupyter_core is missing outside a Jupyter install
        pass
    for folder in candidates:
        if not folder:
            continue
        try:
            os.makedirs(folder, mode=0o700, exist_ok=True)
        except OSError:
            continue
        room = len(os.path.join(folder, "course-lib-viewer-XXXXXXXX", CONTROL_SOCKET))
        if os.path.isdir(folder) and os.access(folder, os.W_OK | os.X_OK) and room <= _UNIX_PATH_MAX:
            return folder
    return tempfile.gettempdir()


def make_control_dir() -> str:
    """A fresh directory of mode 0700 for the control socket (:func:`tempfile.mkdtemp`)."""
    path = tempfile.mkdtemp(prefix="course-lib-viewer-", dir=control_parent())
    os.chmod(path, 0o700)
    return path


def _parent_alive(parent_pid: int) -> bool:
    if os.getppid() != parent_pid:  # re-parented: the parent died
        return False
    try:
        os.kill(parent_pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # alive, owned by someone else
        return True
    return True


#: meshcat commands a scene accepts (``[command, path, data, scene]`` frames).
SCENE_COMMANDS = ("set_transform", "set_object", "delete", "set_property", "set_animation")
#: A scene id: letters, digits, ``_`` and ``-``.
SCENE_ID_RE = r"[A-Za-z0-9_-]{1,80}"

#: The page of one scene, ``/<token>/scene/<id>/``.  Its assets (``../../static/``) and its websocket
#: URL are relative to the page's own full address, so they carry the token and any proxy prefix
#: (meshcat's ``connect()`` default, ``ws://${location.host}``, drops the path, so a page reached
#: through a proxy prefix such as ``/user/x/proxy/PORT/`` would miss it); ``?ws=<url>`` overrides it.  meshcat's "Open Controls" panel is hidden (the notebook has its own controls), and
#: once the websocket is open the page tells the notebook output around it (``postMessage``), which
#: then shows it instead of the snapshot.
PAGE = """<!DOCTYPE html>
<html>
<head><meta charset="utf-8"><title>course_lib viewer {scene}</title>
<style>body {{ margin: 0; overflow: hidden; }} #meshcat-pane {{ width: 100vw; height: 100vh; overflow: hidden; }}</style>
</head>
<body>
<div id="meshcat-pane"></div>
<script src="../../static/main.min.js"></script>
<script>
var viewer = new MeshCat.Viewer(document.getElementById("meshcat-pane"));
viewer.gui.domElement.style.display = "none";
var scene = {scene_json};
var ws = new URLSearchParams(location.search).get("ws") ||
  (location.protocol === "https:" ? "wss://" : "ws://") + location.host + location.pathname.replace(/\\/?$/, "/") + "ws";
viewer.connect(ws);
viewer.connection.addEventListener("open", function () {{
  document.body.dataset.connected = "1";
  if (window.parent !== window) window.parent.postMessage({{courseLibViewer: scene}}, "*");
}});
</script>
</body>
</html>
"""


class SceneRecord:
    """A meshcat scene tree that takes meshcat's commands and gives them back in tree order.

    The server keeps one per viewer for the browsers that connect later; each viewer's window in the kernel
    keeps one too, for the standalone HTML page (``export_html``) and for the viewer's own queries.
    """

    def __init__(self):
        from meshcat.servers.tree import SceneTree

        self.tree = SceneTree()

    def apply(self, cmd: str, path: list[str], data: bytes) -> None:
        """Apply one command (``set_object``, ``set_transform``, ``set_property``, ``set_animation``,
        ``delete``) at ``path`` (its parts); ``data`` is the packed command."""
        from meshcat.servers.tree import SceneTree, find_node

        if cmd == "set_transform":
            find_node(self.tree, path).transform = data
        elif cmd == "set_object":
            node = find_node(self.tree, path)
            node.object, node.properties = data, []
        elif cmd == "set_property":
            find_node(self.tree, path).properties.append(data)
        elif cmd == "set_animation":
            find_node(self.tree, path).animation = data
        elif cmd == "delete":
            if path:
                find_node(self.tree, path[:-1]).pop(path[-1], None)
            else:
                self.tree = SceneTree()

    def commands(self) -> list[bytes]:
        """The scene as meshcat commands (packed), in tree order: objects, properties, transforms, animation."""
        from meshcat.servers.tree import walk

        out = []
        for node in walk(self.tree):
            if node.object is not None:
                out.append(node.object)
            out.extend(node.properties)
            if node.transform is not None:
                out.append(node.transform)
            if node.animation is not None:
                out.append(node.animation)
        return out


class _Scene(SceneRecord):
    """One viewer's scene on the server: its record and the browsers showing it."""

    def __init__(self):
        super().__init__()
        self.sockets: set = set()


class SceneBridge:
    """A web server and a ZMQ socket on 127.0.0.1 holding any number of independent scenes.

    ZMQ requests on ``zmq_url`` (each answered with one frame): ``[command, path, data, scene]`` for the
    meshcat commands (:data:`SCENE_COMMANDS`) -> ``ok``; ``[b"drop", scene]`` forgets a scene;
    ``[b"get_scene", scene]`` -> the scene as a msgpack list of packed commands; ``[b"url"]`` -> the web
    URL.  Web, every path under ``/<token>/``: ``static/`` meshcat's viewer files, ``scene/<id>/`` a
    scene's page, ``scene/<id>/ws`` its websocket; a request with another first part, or none, gets 404.

    Parameters
    ----------
    zmq_url : str
        Where the control socket binds, e.g. ``ipc://<private dir>/control``.
    web_port : int
        The web server's port on 127.0.0.1.
    token : str
        The secret every web request starts with (at least 16 characters).
    """

    def __init__(self, zmq_url: str, web_port: int, token: str):
        import warnings

        import tornado.ioloop
        import tornado.web
        import tornado.websocket
        import zmq

        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)  # zmq.eventloop.ioloop is deprecated
            import meshcat
            from zmq.eventloop.zmqstream import ZMQStream

        if len(token) < 16:
            raise ValueError(f"the token must have at least 16 characters, got {len(token)}")
        bridge = self
        self.scenes: dict[str, _Scene] = {}
        self.token = token
        expected = token.encode()
        viewer_root = str(Path(meshcat.__file__).resolve().parent / "viewer" / "dist")

        class Private:
            """Every handler: 404 unless the path's first part is the token (before anything else runs)."""

            def prepare(self):
                if not hmac.compare_digest(self.path_args[0].encode(), expected):
                    raise tornado.web.HTTPError(404)

        class Static(Private, tornado.web.StaticFileHandler):
            def get(self, _token, path, include_body=True):
                return super().get(path, include_body)

            def head(self, _token, path):
                return super().get(path, include_body=False)

            def set_extra_headers(self, path):
                self.set_header("Cache-Control", "no-store, no-cache, must-revalidate, max-age=0")

        class Page(Private, tornado.web.RequestHandler):
            def get(self, _token, scene):
                if not self.request.path.endswith("/"):  # relative URLs on the page need the slash
                    self.redirect(self.request.path + "/", permanent=False)
                    return
                if scene not in bridge.scenes:
                    raise tornado.web.HTTPError(404, f"no scene {scene!r} (its kernel has restarted or stopped)")
                import json

                self.set_header("Cache-Control", "no-store")
                self.write(PAGE.format(scene=scene, scene_json=json.dumps(scene)))

        class Socket(Private, tornado.websocket.WebSocketHandler):
            def check_origin(self, origin):
                # The page may come through the notebook server's proxy (another origin than this
                # port's); the token in the path is the check, and the socket only ever sends the
                # scene, it accepts nothing from the browser.
                return True

            def open(self, _token, scene):
                self.scene = bridge.scenes.get(scene)
                if self.scene is None:
                    self.close(4404, "no such scene")
                    return
                self.scene.sockets.add(self)
                for data in self.scene.commands():
                    self.write_message(data, binary=True)

            def on_message(self, message):
                pass

            def on_close(self):
                if getattr(self, "scene", None) is not None:
                    self.scene.sockets.discard(self)

        # No index: nothing, with or without the token, lists the scenes (a page needs its id).
        self.app = tornado.web.Application([
            (r"/([^/]+)/static/(.+)", Static, {"path": viewer_root}),
            (rf"/([^/]+)/scene/({SCENE_ID_RE})/?", Page),
            (rf"/([^/]+)/scene/({SCENE_ID_RE})/ws", Socket),
        ])
        self.ioloop = tornado.ioloop.IOLoop.current()
        self.zmq_socket = zmq.Context.instance().socket(zmq.REP)
        self.zmq_url = zmq_url
        self.zmq_socket.bind(self.zmq_url)
        try:
            self.app.listen(web_port, address=HOST)
        except OSError:
            self.zmq_socket.close(linger=0)
            raise
        self.web_url = f"http://{HOST}:{web_port}/"
        self.zmq_stream = ZMQStream(self.zmq_socket)
        self.zmq_stream.on_recv(self.handle_zmq)

    def handle_zmq(self, frames: list[bytes]) -> None:
        self.zmq_socket.send(self._answer(frames))

    def _answer(self, frames: list[bytes]) -> bytes:
        import re as _re

        cmd = frames[0].decode("utf-8", "replace")
        if cmd in SCENE_COMMANDS:
            if len(frames) != 4:
                return b"error: expected 4 frames (command, path, data, scene)"
            scene_id = frames[3].decode("utf-8", "replace")
            if not _re.fullmatch(SCENE_ID_RE, scene_id):
                return f"error: bad scene id {scene_id!r}".encode()
            scene = self.scenes.setdefault(scene_id, _Scene())
            path = [p for p in frames[1].decode("utf-8").split("/") if p]
            scene.apply(cmd, path, frames[2])
            for ws in list(scene.sockets):
                try:
                    ws.write_message(frames[2], binary=True)
                except Exception:  # noqa: BLE001 - a closed browser tab
                    scene.sockets.discard(ws)
            return b"ok"
        if cmd == "drop" and len(frames) == 2:
            scene = self.scenes.pop(frames[1].decode("utf-8", "replace"), None)
            for ws in list(scene.sockets if scene else ()):
                ws.close()
            return b"ok"
        if cmd == "get_scene" and len(frames) == 2:
            import umsgpack

            scene = self.scenes.get(frames[1].decode("utf-8", "replace"))
            return umsgpack.packb(scene.commands() if scene else [])
        if cmd == "url":
            return self.web_url.encode()
        return f"error: unrecognized command {cmd!r}".encode()

    def run(self) -> None:
        self.ioloop.start()


def _make_bridge(zmq_url: str, web_port: int, token: str) -> SceneBridge:
    return SceneBridge(zmq_url, web_port, token)


#: Seconds to wait for a starting server's handshake.
_SERVER_START_TIMEOUT_S = 20.0


class ViewerError(RuntimeError):
    """The meshcat server could not be started or reached; the message says why."""


def note(message: str) -> None:
    """Tell the notebook user something about the viewer, in one line (printed)."""
    print(f"course_lib.viz: {message}", flush=True)


# --------------------------------------------------------------------------------------------------
# the client side: one server per kernel, started by course_lib.viz


@dataclass
class ViewerServer:
    """A running :mod:`course_lib.meshcat_server` process.

    Attributes
    ----------
    proc : subprocess.Popen
    zmq_url : str
        ``ipc://<private dir>/control``, where viewers send their commands (a Unix socket in a
        directory of mode 0700).
    web_url : str
        ``http://127.0.0.1:<port>/``, the server's root; nothing is served there.
    token : str
        The server's secret; a viewer's page is ``<web_url><token>/scene/<id>/`` (:meth:`scene_path`).
    """

    proc: subprocess.Popen
    zmq_url: str
    web_url: str
    token: str = dataclasses.field(repr=False)

    def scene_path(self, scene_id: str) -> str:
        """The path of a scene's page below the server's root: ``<token>/scene/<id>/``."""
        return f"{self.token}/scene/{scene_id}/"

    @property
    def control_dir(self) -> Path:
        """The private directory of the control socket."""
        return Path(self.zmq_url.removeprefix("ipc://")).parent

    @property
    def pid(self) -> int:
        return self.proc.pid

    @property
    def alive(self) -> bool:
        return self.proc.poll() is None

    @property
    def web_port(self) -> int:
        return int(re.search(r":(\d+)/", self.web_url)[1])

    def close(self, timeout: float = 5.0) -> None:
        """Stop the server and wait until its process is gone (idempotent)."""
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout)
        for stream in (self.proc.stdout, self.proc.stderr):
            if stream is not None:
                stream.close()
        # the server removes it when it exits; not when it was killed
        shutil.rmtree(self.control_dir, ignore_errors=True)


_SERVER: ViewerServer | None = None
_CONNECTION = None
_LOCK = threading.RLock()
#: ids of the live viewers; the last one to close stops the server.
OPEN_VIEWERS: set[int] = set()


def current_server() -> ViewerServer | None:
    """The kernel's running server, or None."""
    return _SERVER if _SERVER is not None and _SERVER.alive else None


def start_server(web_port: int | None = None, timeout: float = _SERVER_START_TIMEOUT_S) -> ViewerServer:
    """The kernel's meshcat server, started on first use (one per kernel), with a new token.

    Parameters
    ----------
    web_port : int, optional
        Port on 127.0.0.1; default ``COURSE_LIB_MESHCAT_PORT``, else a free port
        picked by the operating system.
    timeout : float
        Seconds to wait for the server's handshake [s].

    Raises
    ------
    ViewerError
        The server did not start (a port taken, meshcat missing); the message
        names the port and the reason.
    """
    global _SERVER
    with _LOCK:
        if current_server() is not None:
            return _SERVER
        if web_port is None and os.environ.get("COURSE_LIB_MESHCAT_PORT"):
            raw = os.environ["COURSE_LIB_MESHCAT_PORT"]
            if not raw.isdigit():
                raise ViewerError(f"COURSE_LIB_MESHCAT_PORT must be a port number, got {raw!r}")
            web_port = int(raw)
        # This file run as a script (same as ``python -m course_lib.meshcat_server``, without importing
        # the course_lib package: the server needs only meshcat, and starts faster); -P keeps this
        # folder off sys.path so that no course module shadows a library module.
        args = [sys.executable, "-u", "-P", str(Path(__file__).resolve()), "--parent-pid", str(os.getpid())]
        if web_port:
            args += ["--web-port", str(int(web_port))]
        # the token comes back in the handshake on the stdout pipe, never on a command line
        proc = subprocess.Popen(args, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                                start_new_session=True)
        line = _readline(proc, timeout)
        if not line.startswith("ready "):
            if proc.poll() is None:
                proc.kill()
            proc.wait()
            proc.stdout.close()
            reason = line[len("error "):] if line.startswith("error ") else (line or "no answer")
            raise ViewerError(f"the meshcat server did not start: {reason}")
        fields = dict(item.split("=", 1) for item in line.split()[1:])
        _SERVER = ViewerServer(proc=proc, zmq_url=fields["zmq_url"], web_url=fields["web_url"], token=fields["token"])
        note(f"meshcat server at {_SERVER.web_url} (each viewer has its own private page there; nothing waits for "
             "a browser)")
        # stdout stays silent after the handshake; drain it anyway so that nothing can ever block
        threading.Thread(target=proc.stdout.read, daemon=True, name="meshcat-drain").start()
        return _SERVER


def _readline(proc, timeout: float) -> str:
    out: list[str] = []
    reader = threading.Thread(target=lambda: out.append(proc.stdout.readline().decode(errors="replace").strip()),
                              daemon=True)
    reader.start()
    reader.join(timeout)
    return out[0] if out else ""


def stop_server() -> None:
    """Stop the kernel's server, if any, and wait until its process is gone."""
    global _SERVER, _CONNECTION
    with _LOCK:
        if _CONNECTION is not None:
            _CONNECTION.close()
            _CONNECTION = None
        if _SERVER is not None:
            _SERVER.close()
            _SERVER = None
        OPEN_VIEWERS.clear()


atexit.register(stop_server)


def _timeout_ms() -> int:
    raw = os.environ.get("COURSE_LIB_VIEWER_TIMEOUT", "5")
    try:
        return max(1, int(float(raw) * 1000))
    except ValueError:
        raise ViewerError(f"COURSE_LIB_VIEWER_TIMEOUT must be a number of seconds, got {raw!r}") from None


class _Connection:
    """A ZMQ request socket to the server that never blocks longer than the timeout."""

    def __init__(self, server: ViewerServer):
        import zmq

        self._zmq = zmq
        self.server = server
        self.socket = zmq.Context.instance().socket(zmq.REQ)
        ms = _timeout_ms()
        self.socket.setsockopt(zmq.RCVTIMEO, ms)
        self.socket.setsockopt(zmq.SNDTIMEO, ms)
        self.socket.setsockopt(zmq.LINGER, 0)
        self.socket.connect(server.zmq_url)
        self.broken = False

    def request(self, frames: list[bytes]) -> bytes:
        if self.broken:
            raise ViewerError("the connection to the meshcat server is closed")
        try:
            self.socket.send_multipart(frames)
            return self.socket.recv()
        except self._zmq.error.Again:
            self.close()
            _discard(self.server)  # frozen: kill it, so that the next viewer starts a fresh one
            raise ViewerError(f"the meshcat server (pid {self.server.pid}) did not answer within "
                              f"{_timeout_ms() / 1000:g} s and was stopped") from None

    def close(self) -> None:
        self.broken = True
        self.socket.close(linger=0)


def _discard(server: ViewerServer) -> None:
    """Kill a server that stopped answering (SIGKILL: a frozen process may ignore SIGTERM)."""
    global _SERVER, _CONNECTION
    with _LOCK:
        if server.proc.poll() is None:
            server.proc.kill()
        server.close()
        if _SERVER is server:
            _SERVER, _CONNECTION = None, None
            OPEN_VIEWERS.clear()


def connection() -> _Connection:
    """The kernel's connection to its server (started when needed)."""
    global _CONNECTION
    with _LOCK:
        server = start_server()
        if _CONNECTION is None or _CONNECTION.broken or _CONNECTION.server is not server:
            _CONNECTION = _Connection(server)
        return _CONNECTION


def running_connection() -> _Connection:
    """The connection to the kernel's server if it runs; :class:`ViewerError` if it has stopped."""
    if current_server() is None:
        raise ViewerError("the meshcat server has stopped")
    return connection()


# --------------------------------------------------------------------------------------------------
# the server process


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m course_lib.meshcat_server", description=__doc__.split("\n")[0])
    parser.add_argument("--web-port", type=int, default=0, help="web (HTTP/websocket) port; 0 = a free one")
    parser.add_argument("--parent-pid", type=int, default=None,
                        help="exit when this process is gone (default: the process that started us)")
    parser.add_argument("--log", default=None, help="append the server's output to this file (mode 0600; it holds "
                        "the token, in the URLs logged) instead of discarding it")
    args = parser.parse_args(argv)
    parent_pid = os.getppid() if args.parent_pid is None else args.parent_pid

    token = secrets.token_urlsafe(TOKEN_BYTES)
    control_dir = None
    try:
        control_dir = make_control_dir()
        zmq_url = f"ipc://{os.path.join(control_dir, CONTROL_SOCKET)}"
        bridge = None
        for attempt in range(5):  # a port picked by free_port() can be taken before we bind it
            web_port = args.web_port or free_port()
            try:
                bridge = _make_bridge(zmq_url, web_port, token)
                break
            except OSError as exc:  # the web port (zmq errors are not OSErrors)
                if args.web_port or attempt == 4:
                    raise OSError(f"cannot listen on {HOST} web port {web_port}: {exc}") from exc
    except Exception as exc:  # noqa: BLE001 - reported to the parent in one line
        if control_dir:
            shutil.rmtree(control_dir, ignore_errors=True)
        print(f"error {type(exc).__name__}: {exc}".replace("\n", " "), flush=True)
        return 2

    print(f"ready zmq_url={bridge.zmq_url} web_url={bridge.web_url} token={token}", flush=True)
    # From now on nothing may reach the parent's pipe: every websocket open/close prints a line.
    sink = (os.open(args.log, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o600) if args.log
            else os.open(os.devnull, os.O_WRONLY))
    os.dup2(sink, 1)
    os.dup2(sink, 2)
    os.close(sink)

    import tornado.ioloop

    loop = bridge.ioloop

    def check_parent():
        if not _parent_alive(parent_pid):
            loop.stop()

    tornado.ioloop.PeriodicCallback(check_parent, PARENT_POLL_S * 1000).start()
    signal.signal(signal.SIGTERM, lambda *_: loop.add_callback_from_signal(loop.stop))
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # an interrupted notebook cell must not stop the viewer
    try:
        bridge.run()
    finally:
        bridge.zmq_socket.close(linger=0)
        shutil.rmtree(control_dir, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
