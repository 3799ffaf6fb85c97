"""Widget callbacks that show what they raise, in their own panel.

A callback of an ipywidgets control (``observe``) runs when a message from the browser arrives, outside any
cell: an exception it raises has no cell output to go to, and JupyterLab shows it nowhere the student
looks (the kernel's log).  So a panel's callbacks are wrapped by :meth:`CallbackErrors.wrap`: an
exception is shown in the panel, its type and message in one line, what was not done, and the traceback
folded under it; the next call that succeeds takes the message away.

Examples
--------
>>> errors = CallbackErrors()
>>> def redraw(change):
...     raise ValueError(f"no plot for {change['new']}")
>>> on_change = errors.wrap(redraw, "the plot was not redrawn")
>>> on_change({"new": 3})
>>> type(errors.last).__name__, "ValueError: no plot for 3" in errors.widget.value
('ValueError', True)
"""
from __future__ import annotations

import html
import traceback

__all__ = ["CallbackErrors", "error_html"]


def error_html(exc: BaseException, what: str) -> str:
    """An exception as a panel shows it: ``Type: message``, then ``what`` (what was not done), then the
    traceback in a folded ``<details>`` element; all of it HTML-escaped."""
    lines = traceback.format_exception(type(exc), exc, exc.__traceback__)
    return ("<div style='color: #b00020; font-size: small'>"
            f"<b>{html.escape(type(exc).__name__)}: {html.escape(str(exc))}</b><br>{html.escape(what)}"
            "<details><summary>traceback</summary>"
            f"<pre style='white-space: pre-wrap'>{html.escape(''.join(lines))}</pre></details></div>")


class CallbackErrors:
    """An HTML widget, hidden until a wrapped callback raises, showing that exception.

    Attributes
    ----------
    widget : ipywidgets.HTML
        Put it in the panel; it takes no room while there is nothing to show.
    last : BaseException or None
        The exception shown, traceback attached; None once a callback has succeeded again.
    """

    def __init__(self):
        import ipywidgets as w

        self.widget = w.HTML(layout=w.Layout(display="none", width="100%"))
        self.last = None

    def show(self, exc: BaseException, what: str) -> None:
        """Show ``exc`` (what was not done: ``what``)."""
        self.last = exc
        self.widget.value = error_html(exc, what)
        self.widget.layout.display = ""

    def clear(self) -> None:
        """Nothing to show any more."""
        self.last = None
        self.widget.value = ""
        self.widget.layout.display = "none"

    def wrap(self, callback, what: str):
        """``callback`` for ``observe``: what it raises (any Exception) is shown, never lost; a call that
        succeeds clears the message."""
        def shown(change):
            try:
                callback(change)
            except Exception as exc:  # noqa: BLE001 - shown in the panel: this runs outside any cell
                self.show(exc, what)
            else:
                if self.last is not None:
                    self.clear()

        shown.__name__ = getattr(callback, "__name__", "callback")
        return shown
