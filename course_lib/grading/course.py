"""Where the instructor's course is, and writing a command's output folder whole.

The package students import holds no solutions (on a JupyterHub they import the same installed
package as the lecturer), so the instructor's commands (``release``, ``grade``, ``grade-class``,
``export-nbgrader``, ``regenerate keys``) read the instructor notebooks from the *course folder*: the
course repository, whose ``notebooks/`` holds the ``NN_topic.ipynb`` notebooks with their solutions.
:func:`course_folder` finds it, in this order:

1. the folder given on the command line (``--source`` or ``--reference``): the course repository, or
   its ``notebooks/`` folder, or any folder of instructor notebooks;
2. the current folder or one of its parents, if its ``notebooks/`` holds instructor notebooks;
3. the checkout the running package lies in (``course_lib/`` beside ``notebooks/``), when it is run
   from the repository rather than installed.

Otherwise :class:`CourseNotFoundError` (exit status 2) says how to point the command at it.
Instructor notebooks are recognised by their content: a notebook ``read_reference`` accepts with at
least one exercise whose cell holds a solution (a student's release holds only the stubs).

:func:`staged_output` lets a command build its output in a temporary folder beside the target and
move it into place only when it is complete, so that a failure leaves no half-written release or
export behind.
"""
from __future__ import annotations

import os
import re
import shutil
import tempfile
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path, PurePosixPath

from .grader import GradingSetupError
from .notebook import NotebookError, read_reference

__all__ = ["CourseFolder", "CourseNotFoundError", "course_folder", "is_instructor_notebook", "package_dir",
           "staged_output"]

_COURSE_NOTEBOOK_RE = re.compile(r"\d\d_.+\.ipynb")


class CourseNotFoundError(GradingSetupError):
    """No course folder (instructor notebooks) where the command looked: exit status 2."""


@dataclass(frozen=True)
class CourseFolder:
    """The instructor's course: ``notebooks`` holds the instructor notebooks, ``root`` the build files."""
    root: Path
    notebooks: Path
    found: str                      # how it was found, for the commands' first line


def package_dir() -> Path:
    """The folder of the running ``course_lib`` package (installed, or in a checkout)."""
    return Path(__file__).resolve().parent.parent


def is_instructor_notebook(path) -> bool:
    """Whether ``path`` is an instructor notebook: a valid reference with a solution in an exercise cell."""
    try:
        ref = read_reference(path)
    except (NotebookError, OSError):
        return False
    return any(rc.role in ("exercise", "answer") and rc.source.strip() != ref.exercises[rc.exercise].stub.strip()
               for rc in ref.cells)


def _holds_course(folder: Path) -> bool:
    """``folder`` holds at least one ``NN_topic.ipynb`` instructor notebook."""
    try:
        names = sorted(p for p in folder.glob("*.ipynb") if _COURSE_NOTEBOOK_RE.fullmatch(p.name))
    except OSError:
        return False
    return any(is_instructor_notebook(p) for p in names)


def course_folder(explicit=None, *, option: str | None = "--source") -> CourseFolder:
    """The course folder: ``explicit`` if given, else found from the current folder, else the checkout.

    ``explicit`` may be the course repository (its ``notebooks/`` is used) or a folder of notebooks
    itself (taken as it is: the commands then check its notebooks).  ``option`` names the command's
    option in the error message.
    """
    if explicit is not None:
        path = Path(explicit)
        if not any(path.glob("*.ipynb")) and any((path / "notebooks").glob("*.ipynb")):
            return CourseFolder(root=path, notebooks=path / "notebooks", found=f"given by {option or 'the caller'}")
        return CourseFolder(root=path.parent, notebooks=path, found=f"given by {option or 'the caller'}")
    here = Path.cwd()
    for folder in (here, *here.parents):
        if _holds_course(folder / "notebooks"):
            return CourseFolder(root=folder, notebooks=folder / "notebooks", found="found from the current folder")
    checkout = package_dir().parent
    if _holds_course(checkout / "notebooks"):
        return CourseFolder(root=checkout, notebooks=checkout / "notebooks",
                            found="the checkout the running course_lib belongs to")
    hint = f" or give {option} DIR" if option else ""
    raise CourseNotFoundError("no course folder here: run this from the course repository (the instructor's "
                              f"checkout, with the solutions in notebooks/){hint}")


@contextmanager
def staged_output(out, *, whole=()):
    """Build an output folder in a temporary folder beside ``out``; move it into ``out`` only on success.

    Yields the (empty) staging folder.  When the block completes, ``out`` is created by renaming the
    staging folder if it does not exist yet; otherwise each entry of the staging folder replaces the
    entry of ``out`` of the same name (a file; a folder whose path relative to ``out`` is in ``whole``,
    as a unit; any other folder is merged entry by entry), and what else ``out`` holds is kept.  When
    the block raises, ``out`` is left as it was and the staging folder is removed.
    """
    out = Path(out).absolute()
    if out.exists() and not out.is_dir():
        raise GradingSetupError(f"{out} exists and is not a folder")
    out.parent.mkdir(parents=True, exist_ok=True)
    stage = Path(tempfile.mkdtemp(prefix=f".{out.name}.partial-", dir=out.parent))
    umask = os.umask(0)
    os.umask(umask)
    stage.chmod(0o777 & ~umask)                 # as a folder made by mkdir (mkdtemp's is private)
    try:
        yield stage
        if out.exists():
            _merge(stage, out, {PurePosixPath(w) for w in whole}, PurePosixPath())
        else:
            stage.rename(out)
    finally:
        shutil.rmtree(stage, ignore_errors=True)


def _merge(src: Path, dst: Path, whole: set, rel: PurePosixPath) -> None:
    for entry in sorted(src.iterdir()):
        target, r = dst / entry.name, rel / entry.name
        target_is_dir = target.is_dir() and not target.is_symlink()
        if entry.is_dir() and target_is_dir and r not in whole:
            _merge(entry, target, whole, r)
        elif target_is_dir:
            old = target.with_name(f".{target.name}.replaced-{os.getpid()}")
            target.rename(old)
            entry.rename(target)
            shutil.rmtree(old)
        else:
            entry.replace(target)
