"""What a saved notebook keeps of the course's widgets: their still fallback, not a dead widget view.

A widget output in a notebook file (mimetype ``application/vnd.jupyter.widget-view+json``) names a
model that lives in the kernel; reopened without that kernel, JupyterLab shows "Error displaying
widget: model not found".  The course's panels (:class:`course_lib.widgets.JointSliders`, the
playback controls of :mod:`course_lib.viz.playback`) give every widget output a ``text/html`` or
``text/plain`` fallback (the viewer's snapshot, the frame table, a line saying "run the cell");
:func:`pre_save_hook`, installed by ``make lab``
(``--ContentsManager.pre_save_hook=course_lib.viz.saving.pre_save_hook``), writes the file with
the fallback only, and every live viewer output as its snapshot alone (:func:`strip_live_pages`:
the live page's URL holds the viewer server's token).  The notebook open in the browser keeps its
live widgets and pages; only the file changes.

The snapshot in a viewer's output is drawn when the cell runs; a slider or the playback controls move
the arm later.  So every viewer shown in a notebook keeps the pose it shows last as a still's data
(:func:`course_lib.viz.snapshot.still_spec`, about 10 kB of JSON) in :func:`stills_dir`, a private
folder of the Jupyter runtime directory that the kernel and its notebook server share, one file per
viewer named by its scene id; the hook draws each viewer output's snapshot again from its file
(:func:`refresh_snapshots`), so the saved notebook shows the pose the student dragged to.

Examples
--------
>>> nb = {"cells": [{"cell_type": "code", "outputs": [{"output_type": "display_data", "metadata": {},
...       "data": {"application/vnd.jupyter.widget-view+json": {"model_id": "abc"}, "text/plain": "VBox()"}}]}]}
>>> strip_widget_views(nb)
1
>>> nb["cells"][0]["outputs"][0]["data"]
{'text/plain': 'Interactive controls: run the cell to use them.'}
"""
from __future__ import annotations

import json
import logging
import os
import re
from pathlib import Path

__all__ = ["WIDGET_VIEW", "strip_widget_views", "strip_live_pages", "refresh_snapshots", "pre_save_hook",
           "stills_dir", "record_still", "forget_still", "prune_stills"]

WIDGET_VIEW = "application/vnd.jupyter.widget-view+json"
#: The line left where a widget without a fallback of its own was.
CONTROLS_NOTE = "Interactive controls: run the cell to use them."


def strip_widget_views(nb) -> int:
    """Remove widget views from every output of notebook ``nb`` (a dict, changed in place); returns how many.

    An output keeps its ``text/html`` / ``image/png`` fallback; one with nothing but the
    generic ``text/plain`` (``VBox(children=...)``) gets :data:`CONTROLS_NOTE` instead.  Saved
    widget state (``metadata.widgets``) is dropped too: it names the same dead models.
    """
    count = 0
    nb.get("metadata", {}).pop("widgets", None)
    for cell in nb.get("cells", []):
        for output in cell.get("outputs", []) or []:
            data = output.get("data")
            if not data or WIDGET_VIEW not in data:
                continue
            del data[WIDGET_VIEW]
            count += 1
            if not any(k != "text/plain" for k in data) and not str(data.get("text/plain", "")).startswith(
                    ("Interactive", "Joint sliders", "Playback")):
                data["text/plain"] = CONTROLS_NOTE
    return count


def strip_live_pages(nb) -> int:
    """Remove the live page (its URL, with the viewer server's token) from every viewer output of
    notebook ``nb`` (changed in place), keeping the snapshot; returns how many outputs changed."""
    from .display import snapshot_only

    return _rewrite_viewer_outputs(nb, snapshot_only)


def _rewrite_viewer_outputs(nb, rewrite) -> int:
    """Replace the HTML of every viewer output of notebook ``nb`` (in place) by ``rewrite(html)``; returns how
    many outputs changed."""
    count = 0
    for cell in nb.get("cells", []):
        for output in cell.get("outputs", []) or []:
            data = output.get("data") or {}
            page = data.get("text/html")
            if page is None:
                continue
            text = "".join(page) if isinstance(page, list) else page
            if "course-lib-viewer" not in text:
                continue
            new = rewrite(text)
            if new != text:
                data["text/html"] = new
                count += 1
    return count


def stills_dir() -> Path:
    """Where viewers keep the pose they show last: ``<Jupyter runtime dir>/course-lib-stills`` (mode 0700)."""
    from jupyter_core.paths import jupyter_runtime_dir

    return Path(jupyter_runtime_dir()) / "course-lib-stills"


_SCENE_ID = re.compile(r"[A-Za-z0-9_-]{1,80}")


def _still_file(scene_id: str) -> Path:
    if not _SCENE_ID.fullmatch(str(scene_id)):
        raise ValueError(f"a viewer's scene id is letters, digits, '_' and '-', got {scene_id!r}")
    return stills_dir() / f"{scene_id}.json"


#: A still untouched for this long [s] is removed (by the next kernel that keeps one): its notebook was saved
#: long ago.  A still outlives its kernel, so that a notebook saved after its kernel stopped keeps the pose.
STILL_MAX_AGE_S = 7 * 24 * 3600
_PRUNED: list[bool] = []


def prune_stills() -> int:
    """Remove the stills untouched for :data:`STILL_MAX_AGE_S`; returns how many."""
    import time

    old, count = time.time() - STILL_MAX_AGE_S, 0
    for path in stills_dir().glob("*.json"):
        try:
            if path.stat().st_mtime < old:
                path.unlink()
                count += 1
        except OSError:
            pass
    return count


def record_still(scene_id: str, spec: dict) -> Path:
    """Keep ``spec`` (:func:`course_lib.viz.snapshot.still_spec`) as the still of viewer ``scene_id``; written
    whole or not at all (a save reading it meanwhile sees the old one).  The first one a process writes also
    removes the stills older than :data:`STILL_MAX_AGE_S`."""
    path = _still_file(scene_id)
    path.parent.mkdir(mode=0o700, parents=True, exist_ok=True)
    if not _PRUNED:
        _PRUNED.append(True)
        prune_stills()
    tmp = path.with_name(f".{path.name}.{os.getpid()}")
    tmp.write_text(json.dumps(spec), encoding="utf-8")
    os.replace(tmp, path)
    return path


def forget_still(scene_id: str) -> None:
    """Remove the still of viewer ``scene_id`` (a closed viewer)."""
    _still_file(scene_id).unlink(missing_ok=True)


#: A viewer's snapshot in its output (:meth:`course_lib.viz.Viewer.html`): the box names the scene, the image follows.
_SNAPSHOT = re.compile(r'(<div class="course-lib-viewer" data-scene="([A-Za-z0-9_-]+)"[^>]*>'
                       r'<img alt="[^"]*" src="data:image/png;base64,)([A-Za-z0-9+/=]+)(")')


def refresh_snapshots(nb) -> int:
    """Draw every viewer snapshot of notebook ``nb`` (changed in place) again at the pose its viewer shows last,
    where that viewer kept one (:func:`record_still`); returns how many outputs changed.  A still that cannot
    be read is logged (file and field) and its output keeps the snapshot it had."""
    import base64

    from .snapshot import png_from_spec

    drawn: dict[str, str | None] = {}

    def redraw(match):
        sid = match.group(2)
        if sid not in drawn:
            drawn[sid] = None
            path = _still_file(sid)
            if path.is_file():
                try:
                    spec = json.loads(path.read_text(encoding="utf-8"))
                    drawn[sid] = base64.b64encode(png_from_spec(spec, source=str(path))).decode("ascii")
                except (OSError, ValueError) as exc:
                    logging.getLogger("course_lib").warning("viewer snapshot not redrawn: %s", exc)
        return match.group(0) if drawn[sid] is None else match.group(1) + drawn[sid] + match.group(4)

    return _rewrite_viewer_outputs(nb, lambda text: _SNAPSHOT.sub(redraw, text))


def pre_save_hook(model, path=None, contents_manager=None, **kwargs):
    """Jupyter server's ``ContentsManager.pre_save_hook``: notebooks are written with every viewer's snapshot
    at the pose it shows last, without widget views and without live viewer pages."""
    if model.get("type") == "notebook" and isinstance(model.get("content"), dict):
        refresh_snapshots(model["content"])
        strip_widget_views(model["content"])
        strip_live_pages(model["content"])
