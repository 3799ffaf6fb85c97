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

__all__ = ["WIDGET_VIEW", "strip_widget_views", "strip_live_pages", "pre_save_hook"]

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
            stripped = snapshot_only(text)
            if stripped != text:
                data["text/html"] = stripped
                count += 1
    return count


def pre_save_hook(model, path=None, contents_manager=None, **kwargs):
    """Jupyter server's ``ContentsManager.pre_save_hook``: notebooks are written without widget views
    and without live viewer pages."""
    if model.get("type") == "notebook" and isinstance(model.get("content"), dict):
        strip_widget_views(model["content"])
        strip_live_pages(model["content"])
