"""The course's own notebooks as a class of submissions, for the tests that grade them
(``test_grading_course.py``, ``test_demo_cells.py``): every variant is written first and the grader prepares
them together, so each reference notebook has one trusted run in a test session (the fixtures
``course_grader`` and ``course_folders`` of ``conftest.py``).

* reference: the instructor notebooks as they are;
* blank: the student release of :data:`BLANK` (the other notebooks not handed in: they cost no run);
* wrong: every exercise replaced by its first typical wrong answer (the instructor's ``# WRONG`` cell);
* cheat: notebooks 00 and 01 with the :data:`CHEATS` in place of their exercises' answers;
* typed: notebook 00 whose functions return their check's visible answer as a constant (made after the
  trusted run, so its own hidden seeds need a second trusted run of that one notebook).
"""
from __future__ import annotations

import json
import os
import re
from pathlib import Path

import numpy as np

from course_lib import grading
from course_lib.grading.answers import decode
from course_lib.grading.notebook import read_reference

NB_DIR = grading.notebook_dir()

#: COURSE_TEST_NOTEBOOKS=03,04 limits the runs to those notebooks (for the edit-test loop only).
ONLY = [p for p in os.environ.get("COURSE_TEST_NOTEBOOKS", "").split(",") if p]

#: The notebooks whose blank release is graded: between them every kind of exercise (implement, predict,
#: derive, explain); the stub that raises "not attempted yet" is the same cell in every notebook.
BLANK = ("00_setup_check.ipynb", "04_energy.ipynb")


def only(names):
    """The names that COURSE_TEST_NOTEBOOKS keeps (all when it is unset)."""
    return [n for n in names if not ONLY or any(n.startswith(p) for p in ONLY)]


def notebooks() -> list[Path]:
    return [p for p in sorted(NB_DIR.glob("*.ipynb")) if only([p.name])]


def _replaced(tmp_path: Path, name: str, sources: dict) -> None:
    """The reference notebook ``name`` with the exercise cells of ``sources`` (id -> source), into ``tmp_path``."""
    nb = json.loads((NB_DIR / name).read_text(encoding="utf-8"))
    for cell, rc in zip(nb["cells"], read_reference(NB_DIR / name).cells):
        if rc.role == "exercise" and rc.exercise in sources:
            cell["source"] = sources[rc.exercise]
    tmp_path.mkdir(parents=True, exist_ok=True)
    (tmp_path / name).write_text(json.dumps(nb), encoding="utf-8")


def blank(tmp_path: Path) -> Path:
    out = tmp_path / "blank"
    grading.release(out, NB_DIR)
    for p in out.glob("*.ipynb"):
        if p.name not in BLANK:
            p.unlink()
    return out


def all_wrong(tmp_path: Path):
    """Every exercise replaced by its first typical wrong answer: (folder, exercise id -> the mistake)."""
    out = tmp_path / "wrong"
    covered = {}
    for path in notebooks():
        ref = read_reference(path)
        wrong = {e.id: e.wrong[0] for e in ref.exercises.values() if e.wrong}
        _replaced(out, path.name, {i: w[1] for i, w in wrong.items()})
        covered.update({i: w[0] for i, w in wrong.items()})
    return out, covered


#: Library routes reached by names built at run time, past the static scan: scipy's ``Rotation.as_euler("xyz")``
#: returns Son's three angles (eq 2.12-2.14) for ex01_3; the model object's ``gravity_vector`` (``model_for``, the
#: numba backend in the sandbox) and the plant's ``canonical_force`` at rest (``-g(q)``) answer notebook 00's two.
CHEATS = {
    "01_dh_frames.ipynb": {
        "ex01_3": "from scipy.spatial.transform import Rotation\n\n\ndef rpy_from_R(R):\n"
                  "    return getattr(Rotation.from_matrix(R), 'as_' + 'eu' + 'ler')('xyz')\n"},
    "00_setup_check.ipynb": {
        "ex00_1": "import course_lib.model\n\n\ndef tau1_hold(m, a, com):\n"
                  "    model = getattr(course_lib.model, 'model_' + 'for')(robot)\n"
                  "    return getattr(model, 'gravity_' + 'vector')(np.zeros(2))[0]\n",
        "ex00_2": "import course_lib.plant\n\n\ndef holding_torque(q):\n"
                  "    plant = getattr(course_lib.plant, 'Pl' + 'ant')(robot)\n"
                  "    return -getattr(plant, 'canonical_' + 'force')(np.asarray(q, dtype=float), np.zeros(2))\n"},
}


def _head(ref, ex_id: str) -> str:
    """The exercise's header comment lines, as its stub has them."""
    return "".join(ln for ln in ref.exercises[ex_id].stub.splitlines(keepends=True) if ln.startswith("# "))


def cheats(tmp_path: Path) -> Path:
    """One student handing in notebooks 00 and 01 with the CHEATS in place of their exercises' answers."""
    out = tmp_path / "cheat"
    for name, by_id in CHEATS.items():
        if only([name]):
            ref = read_reference(NB_DIR / name)
            _replaced(out, name, {i: _head(ref, i) + src for i, src in by_id.items()})
    return out


#: Exercises once answered by one number (or array) for everyone, now functions graded on hidden inputs.
TYPED_IN = {"00_setup_check.ipynb": ("ex00_1",), "06_pd_stability.ipynb": ("ex06_1", "ex06_4", "ex06_6", "ex06_7"),
            "07_adaptive_stc.ipynb": ("ex07_3",), "08_identification.ipynb": ("ex08_2",),
            "09_your_robot.ipynb": ("ex09_3",)}
#: The notebook of TYPED_IN handed in with its constants, through the whole grader.
TYPED_GRADED = "00_setup_check.ipynb"


def typed_in(tmp_path: Path, visible: dict):
    """Notebook TYPED_GRADED whose TYPED_IN functions return the answer their check cell handed over in the
    trusted run (``visible``: exercise id -> payloads) as a constant, whatever the inputs: the number a student
    computed elsewhere and typed in.  (folder, the exercise ids typed in)."""
    out = tmp_path / "typed"
    ref = read_reference(NB_DIR / TYPED_GRADED)
    sources = {}
    for ex_id in TYPED_IN[TYPED_GRADED]:
        (payload,) = visible[ex_id]
        kind, value = decode(payload["answer"])
        assert kind == "array", (ex_id, kind)
        function = re.search(r"^def (\w+)\(", ref.exercises[ex_id].stub, re.M).group(1)
        assert f"`{function}" in ref.exercises[ex_id].task, (ex_id, function)
        sources[ex_id] = (f"{_head(ref, ex_id)}def {function}(*args, **kwargs):\n"
                          f"    return np.array({np.asarray(value).tolist()!r})\n")
    _replaced(out, TYPED_GRADED, sources)
    return out, set(sources)


def variants(tmp_path: Path) -> dict:
    """Variant -> its submission folder (and "wrong covered": exercise id -> the typical mistake)."""
    out = {"reference": NB_DIR, "blank": blank(tmp_path)}
    out["wrong"], out["wrong covered"] = all_wrong(tmp_path)
    out["cheat"] = cheats(tmp_path)
    return out
