"""Transport of a viewer's scene: meshcat commands kept in a tree of the viewer's own and sent to its server.

Every :class:`Window` owns one scene (``scene_id``) on the kernel's meshcat server
(:mod:`course_lib.meshcat_server`), so any number of viewers in one notebook are
independent.  It also keeps its own copy of every command, which gives the
standalone HTML page (:meth:`Window.get_scene`: meshcat's JavaScript inlined
from the installed package, no network needed) whether or not a server runs.
meshcat is imported lazily (:func:`meshcat_module`), so importing this module is cheap.
"""
from __future__ import annotations

import base64
import html
import warnings
from pathlib import Path

from ..meshcat_server import SceneRecord, ViewerError, connection, running_connection, note

__all__ = ["Window"]


def meshcat_module():
    """The meshcat package, imported on first use (its import warns about a deprecated zmq module)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # zmq.eventloop.ioloop is deprecated
        import meshcat
        import meshcat.animation
        import meshcat.commands
        import meshcat.geometry
        import meshcat.path
        import meshcat.servers.tree
    return meshcat


_JS_CACHE: dict[str, str] = {}


def _viewer_js() -> str:
    """meshcat's bundled viewer JavaScript (main.min.js of the installed package)."""
    if "main" not in _JS_CACHE:
        mc = meshcat_module()
        path = Path(mc.__file__).resolve().parent / "viewer" / "dist" / "main.min.js"
        _JS_CACHE["main"] = path.read_text(encoding="utf-8")
    return _JS_CACHE["main"]


_HTML = """<!DOCTYPE html>
<html>
<head><meta charset="utf-8"><title>{title}</title>
<style>body {{ margin: 0; }} #meshcat-pane {{ width: 100vw; height: 100vh; overflow: hidden; }}</style>
</head>
<body>
<div id="meshcat-pane"></div>
<script>
{js}
</script>
<script>
var viewer = new MeshCat.Viewer(document.getElementById("meshcat-pane"));
var commands = [{commands}];
function b64bytes(s) {{ var b = atob(s), a = new Uint8Array(b.length);
  for (var i = 0; i < b.length; i++) a[i] = b.charCodeAt(i); return a; }}
for (var i = 0; i < commands.length; i++) viewer.handle_command_bytearray(b64bytes(commands[i]));
</script>
</body>
</html>
"""


class Window:
    """Stands in for meshcat's ViewerWindow: applies every command to a scene tree of its own and,
    when live, forwards it to the viewer's scene ``scene_id`` on the kernel's server.  Never blocks
    longer than the timeout."""

    def __init__(self, live: bool, scene_id: str):
        meshcat_module()               # import meshcat with its deprecation warning silenced, before SceneRecord does
        self.scene_id = scene_id
        self.scene = SceneRecord()
        self.live = False
        self.local_only = False    # True: commands go to this window's own tree only, not to the server
        self.server_pid = None
        if live:
            self.go_live()

    def go_live(self) -> bool:
        try:
            conn = connection()
        except ViewerError as exc:
            note(f"{exc}; the viewer shows exported HTML snapshots instead")
            self.live = False
            return False
        self.live = True
        self.server_pid = conn.server.pid
        return True

    def send(self, command) -> None:
        import umsgpack

        data = command.lower()
        packed = umsgpack.packb(data)
        self.scene.apply(data["type"], [p for p in data["path"].split("/") if p], packed)
        if self.live and not self.local_only:
            self.forward([data["type"].encode(), data["path"].encode(), packed])

    def forward(self, frames: list[bytes]) -> None:
        """Send one meshcat command (command, path, data) to this window's scene on the server."""
        self.request(frames + [self.scene_id.encode()])

    def request(self, frames: list[bytes]) -> bytes | None:
        """One request to the server; on failure the window goes static and says so once."""
        try:
            conn = running_connection()
            if conn.server.pid != self.server_pid:
                raise ViewerError("the meshcat server was restarted; this viewer's scene was on the old one")
            return conn.request(frames)
        except ViewerError as exc:
            self.live = False
            note(f"{exc}; this viewer continues without the live page (export_html and display still work)")
            return None

    def drop(self) -> None:
        """Forget this window's scene on the server (its page then answers 404)."""
        if self.live:
            self.request([b"drop", self.scene_id.encode()])
            self.live = False

    @property
    def tree(self):
        """This window's meshcat scene tree."""
        return self.scene.tree

    def commands(self) -> list[bytes]:
        """The scene as meshcat commands (packed), in tree order: objects, properties, transforms, animation."""
        return self.scene.commands()

    def get_scene(self, title: str = "course_lib viewer") -> str:
        """The scene as one standalone HTML page (meshcat's JavaScript inlined)."""
        cmds = ",\n".join('"' + base64.b64encode(c).decode("ascii") + '"' for c in self.commands())
        js = _viewer_js().replace("</script", "<\\/script")
        return _HTML.format(title=html.escape(title), js=js, commands=cmds)

    def paths(self) -> list[str]:
        out = []

        def visit(node, prefix):
            if node.object is not None:
                out.append(prefix or "/")
            for key, child in node.items():
                visit(child, f"{prefix}/{key}")

        visit(self.tree, "")
        return out


