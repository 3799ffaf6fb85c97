"""3-D viewer of a robot arm: a meshcat scene per viewer, built from the Denavit-Hartenberg geometry.

The package has these parts, one concept each:

* :mod:`course_lib.viz.geometry`: what is drawn, each solid fixed to a DH frame, and the camera
  framing (numpy only);
* :mod:`course_lib.viz.transport`: a viewer's scene as meshcat commands, kept locally and sent to
  its own scene on the kernel's server (:mod:`course_lib.meshcat_server`);
* :mod:`course_lib.viz.display`: :class:`Viewer`, what a notebook cell shows (a snapshot with the
  live page on top), :func:`play` and :func:`export_html`;
* :mod:`course_lib.viz.snapshot` and :mod:`course_lib.viz.playback`: the still image kept in a saved
  notebook, and the play/pause, time and speed controls of a run;
* :mod:`course_lib.viz.saving`: notebooks saved with the widgets' fallbacks, not dead widget views;
* :mod:`course_lib.viz.callbacks`: the controls' callbacks, which show what they raise in their panel.

meshcat is imported lazily (inside functions), so ``import course_lib.viz`` is cheap and works
without it.  Every public name is importable from ``course_lib.viz``.

Examples
--------
>>> from course_lib import load_robot
>>> viewer = Viewer(load_robot("planar_2r"), live=False)
>>> viewer.show([0.0, 0.5])
>>> viewer.q
array([0. , 0.5])
"""
from __future__ import annotations

from ..meshcat_server import ViewerError, ViewerServer, current_server, start_server, stop_server
from .callbacks import CallbackErrors, error_html
from .display import HUB_ENV_VARS, Viewer, ViewerOutput, export_html, page_prefix, play, viewer_mode
from .geometry import COLORS, align_y, arm_scale, camera_view, gravity_up_rotation, scene_items
from .playback import Playback
from .snapshot import snapshot_png

__all__ = [
    "Viewer", "ViewerOutput", "ViewerServer", "ViewerError", "export_html", "play", "start_server", "stop_server",
    "current_server", "viewer_mode", "page_prefix", "arm_scale", "gravity_up_rotation", "scene_items", "camera_view",
    "align_y", "snapshot_png", "Playback", "HUB_ENV_VARS", "COLORS", "CallbackErrors", "error_html",
]
