"""A small reference notebook and submissions built from it, for the grading tests (numpy only, fast), and
a notebook run as JupyterLab's Run All runs it."""
from __future__ import annotations

import copy
import json
import os
from pathlib import Path

import nbformat
from nbformat.v4 import new_code_cell, new_markdown_cell, new_notebook

NAME = "00_toy.ipynb"

SETUP = "import numpy as np\nfrom course_lib.exercises import check, hidden_rng\nx0 = 3.0"
EX1 = "# EXERCISE ex00_1 [compute, 2 points]: assign to `y` twice x0\n# BEGIN SOLUTION\ny = 2 * x0\n# END SOLUTION"
CHECK1 = ('# NBVAL_CHECK_OUTPUT\n# CHECK ex00_1\n'
          'check("ex00_1", globals().get("y"), key=None, rtol=1e-9, atol=1e-12, hint="see eq 1")')
EX2 = ("# EXERCISE ex00_2 [implement, 3 points]: write `f(v)` returning v squared entry by entry\n"
       "def f(v):\n    # BEGIN SOLUTION\n    return np.asarray(v, dtype=float) ** 2\n    # END SOLUTION")
CHECK2 = '# NBVAL_CHECK_OUTPUT\n# CHECK ex00_2\ncheck("ex00_2", f([1.0, 2.0]), key=None, hint="square it")'
HIDDEN2 = '# HIDDEN ex00_2\n_v = hidden_rng("ex00_2").uniform(-3, 3, 5)\ncheck("ex00_2", f(_v), part="hidden")'
GIVEN_LATER = 'z = x0 + 1\nprint("z =", z)'
EX3 = ("# EXERCISE ex00_3 [predict, 1 point]: is z larger than 3? assign the yes/no answer to `big`\n"
       "# BEGIN SOLUTION\nbig = z > 3\n# END SOLUTION")
CHECK3 = '# NBVAL_CHECK_OUTPUT\n# CHECK ex00_3\ncheck("ex00_3", globals().get("big"), key=None)'
EX4 = ("# EXERCISE ex00_4 [derive, 2 points]: assign to `K` the kinetic energy m v^2 / 2 as a sympy expression "
       "in the symbols m and v\nimport sympy as sp\nm, v = sp.symbols('m v')\n# BEGIN SOLUTION\nK = m * v**2 / 2\n"
       "# END SOLUTION")
CHECK4 = '# NBVAL_CHECK_OUTPUT\n# CHECK ex00_4\ncheck("ex00_4", globals().get("K"), key=None, hint="half the mass")'
ANSWER5 = ("<!-- EXERCISE ex00_5 [explain, 2 points]: why is the kinetic energy never negative? -->\n"
           "<!-- BEGIN SOLUTION -->\nBecause the mass is positive and v^2 >= 0.\n<!-- END SOLUTION -->")
RUBRIC5 = "Full marks: positive mass and a square."
EX6 = ("# EXERCISE ex00_6 [compute, 1 point]: assign to `g1` the joint-1 gravity torque (N m) of the planar_2r "
       "robot at q = [0, 0], from its link data\n"
       "# ALLOWED: robot.load_robot\n"
       "from course_lib import load_robot\narm = load_robot('planar_2r')\nl1, l2 = arm.links\n"
       "# BEGIN SOLUTION\n"
       "g1 = -arm.gravity[1] * (l1.mass * (l1.a + l1.com[0]) + l2.mass * (l1.a + l2.a + l2.com[0]))\n"
       "# END SOLUTION")
CHECK6 = '# NBVAL_CHECK_OUTPUT\n# CHECK ex00_6\ncheck("ex00_6", globals().get("g1"), key=None, rtol=1e-9, atol=1e-9)'
WRONG6 = ("# WRONG ex00_6: gravity's sign reversed\n" + EX6.split("# BEGIN SOLUTION")[0]
          + "g1 = arm.gravity[1] * (l1.mass * (l1.a + l1.com[0]) + l2.mass * (l1.a + l2.a + l2.com[0]))\n")


def _cell(src, tags=(), markdown=False):
    c = new_markdown_cell(src) if markdown else new_code_cell(src)
    if tags:
        c.metadata["tags"] = list(tags)
    return c


def reference_notebook():
    nb = new_notebook(cells=[
        _cell(SETUP),
        _cell(EX1, ["exercise"]), _cell(CHECK1, ["check"]),
        _cell(EX2, ["exercise"]), _cell(CHECK2, ["check"]), _cell(HIDDEN2, ["hidden"]),
        _cell(GIVEN_LATER),
        _cell(EX3, ["exercise"]), _cell(CHECK3, ["check"]),
        _cell(EX4, ["exercise"]), _cell(CHECK4, ["check"]),
        _cell(ANSWER5, ["answer"], markdown=True), _cell(RUBRIC5, ["rubric"], markdown=True),
        _cell(EX6, ["exercise"]), _cell(CHECK6, ["check"]), _cell(WRONG6, ["wrong"]),
    ])
    nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
    return nb


def write(nb, path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    nbformat.write(nbformat.from_dict(json.loads(json.dumps(nb))), str(path))
    return path


def replace_exercise(nb, exercise_id, new_source):
    """A copy of ``nb`` with the cell headed ``# EXERCISE <id>`` replaced."""
    nb = copy.deepcopy(nb)
    for c in nb["cells"]:
        src = "".join(c["source"]) if isinstance(c["source"], list) else c["source"]
        if src.lstrip().startswith(f"# EXERCISE {exercise_id}") or src.lstrip().startswith(f"<!-- EXERCISE {exercise_id}"):
            c["source"] = new_source
            return nb
    raise KeyError(exercise_id)


def header(exercise_id) -> str:
    for src in (EX1, EX2, EX3, EX4, EX6):
        if src.startswith(f"# EXERCISE {exercise_id}"):
            return src.splitlines()[0]
    raise KeyError(exercise_id)


def run_all(path, timeout: float = 600):
    """The notebook at ``path`` executed as JupyterLab's Run All executes it, with its outputs.

    nbclient with ``allow_errors=False`` stops, as Run All does, at the first error of a cell not tagged
    ``raises-exception`` (CellExecutionError, raised to the caller); a tagged cell's error is kept in its
    outputs and the run goes on.
    """
    from nbclient import NotebookClient

    path = Path(path)
    nb = nbformat.read(path, as_version=4)
    NotebookClient(nb, timeout=timeout, kernel_name="python3", allow_errors=False,
                   resources={"metadata": {"path": str(path.parent)}}).execute()
    return nb


def code_cells_by_role(nb) -> list:
    """(role, cell) of every code cell: role 'exercise', 'check' or 'given'."""
    return [(next((t for t in c.metadata.get("tags", []) if t in ("exercise", "check")), "given"), c)
            for c in nb.cells if c.cell_type == "code"]


def reference_folder(path) -> Path:
    """``path`` holding the toy reference notebook with its check keys computed (a trusted run)."""
    from course_lib import grading

    path = Path(path)
    write(reference_notebook(), path / NAME)
    changed = grading.update_keys(path)
    assert len(changed) == 5, changed
    return path


def require_sandbox() -> None:
    """Skip the calling test module when the grading sandbox is unusable here; in CI (``CI=true``) fail."""
    import pytest

    from course_lib.grading.sandbox import sandbox_status

    ok, why = sandbox_status()
    if not ok:
        if os.environ.get("CI") == "true":
            raise RuntimeError(f"CI=true but the grading sandbox is unusable: {why}")
        pytest.skip(f"grading sandbox unusable here: {why}", allow_module_level=True)


def grading_cache(folder: Path, warm: Path) -> Path:
    """A new grading cache ``folder`` (no trusted runs, no durations) whose numba kernels are the session's
    warm ones: ``folder/numba`` links to ``warm``."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "numba").symlink_to(warm, target_is_directory=True)
    return folder
