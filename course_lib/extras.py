"""Which extra of the package installs an optional dependency, and the one-line error that says so.

The core (numpy, scipy, sympy, matplotlib) runs the robots, dynamics, simulation and control; the rest
comes with the extras of ``pyproject.toml``.  A command or a library call that reaches a package that
is not installed names the package and the extra that installs it, instead of a traceback or an error
about something else:

>>> print(missing_dependency(ModuleNotFoundError("No module named 'numba'", name="numba"),
...                          "course_lib.dynamics_fast"))
course_lib.dynamics_fast needs numba, which is not installed: pip install "course_lib[lab]" (in the course folder: pip install -e ".[lab]")
>>> missing_dependency(ModuleNotFoundError("No module named 'course_lib.nope'", name="course_lib.nope"), "x") is None
True
"""
from __future__ import annotations

__all__ = ["OPTIONAL", "MissingDependencyError", "missing_dependency"]

#: import name -> (distribution, the extra of ``pyproject.toml`` that installs it); the extra named is
#: the one a user of that part installs (``lab`` for numba and the viewer: what ``make lab`` installs).
OPTIONAL = {
    "numba": ("numba", "lab"),
    "meshcat": ("meshcat", "lab"),
    "ipywidgets": ("ipywidgets", "lab"),
    "umsgpack": ("u-msgpack-python", "lab"),
    "tornado": ("tornado", "lab"),
    "jupyterlab": ("jupyterlab", "lab"),
    "nbformat": ("nbformat", "grade"),
    "jupyter_client": ("jupyter_client", "grade"),
    "zmq": ("pyzmq", "grade"),
    "ipykernel": ("ipykernel", "grade"),
    "nbval": ("nbval", "grade"),
    "nbgrader": ("nbgrader", "nbgrader"),
}


class MissingDependencyError(ImportError):
    """An optional dependency is not installed; the message names it and the extra that installs it."""


def missing_dependency(exc: BaseException, what: str) -> MissingDependencyError | None:
    """The error to raise instead of ``exc`` when ``exc`` is the import of an optional dependency, else None.

    ``what`` names the part that needs it (a module, a command).  ``exc`` counts when it is an
    ImportError whose missing module (its ``name``) is one of :data:`OPTIONAL` or below one.
    """
    if isinstance(exc, MissingDependencyError):
        return exc
    name = getattr(exc, "name", None) if isinstance(exc, ImportError) else None
    top = (name or "").split(".", 1)[0]
    if top not in OPTIONAL:
        return None
    dist, extra = OPTIONAL[top]
    return MissingDependencyError(f'{what} needs {dist}, which is not installed: pip install "course_lib[{extra}]" '
                                  f'(in the course folder: pip install -e ".[{extra}]")', name=name)
