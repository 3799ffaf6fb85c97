"""The exercises of every notebook: counts, kinds, points, order, and what each one must carry.

The rules (docs/exercises.md): at least four graded exercises in 01-08 (two in 00), numbered in the
order they appear, each with its kind and points in the header and a mix of kinds everywhere but in 00 (whose two are
both functions on hidden inputs: a number the same for every student could be typed in); an implement and a
derive exercise in each of 01, 02, 03, 06 and 08; a written (explain) exercise in each of 04-08; every
autograded exercise allows only the library calls its solution and checks make, has a typical wrong answer and an
instructor cross-check; every implement exercise has a hidden check; every written answer has a
rubric; solutions are collapsed in the instructor notebook.
"""
from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from course_lib.exercises import parse_header
from course_lib.grading.notebook import read_reference

NB_DIR = Path(__file__).resolve().parents[1] / "notebooks"
NOTEBOOKS = sorted(NB_DIR.glob("*.ipynb"))
NEEDS_IMPLEMENT_AND_DERIVE = {"01", "02", "03", "06", "08"}
NEEDS_EXPLAIN = {"04", "05", "06", "07", "08"}


def _without_lines(source: str) -> str:
    """An exercise's cells without their ALLOWED and NOT ALLOWED lines (what the code itself uses)."""
    return "\n".join(ln for ln in source.splitlines() if not re.match(r"\s*#\s*(NOT )?ALLOWED:", ln))


def _number(path: Path) -> str:
    return path.name[:2]


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.name for p in NOTEBOOKS])
def test_exercise_counts_kinds_and_order(path):
    ref = read_reference(path)
    nn = _number(path)
    ids = list(ref.exercises)
    need = 2 if nn == "00" else 4
    assert len(ids) >= need, f"{path.name}: {len(ids)} exercises, at least {need} needed"
    assert ids == [f"ex{nn}_{k}" for k in range(1, len(ids) + 1)], (
        f"{path.name}: exercises must be numbered ex{nn}_1, ex{nn}_2, ... in the order they appear, got {ids}")
    kinds = [e.kind for e in ref.exercises.values()]
    if nn != "00":
        assert len(set(kinds)) >= 2, f"{path.name}: a mix of kinds is needed, got only {kinds}"
    if nn in NEEDS_IMPLEMENT_AND_DERIVE:
        assert "implement" in kinds and "derive" in kinds, f"{path.name}: needs an implement and a derive exercise"
    if nn in NEEDS_EXPLAIN:
        assert "explain" in kinds, f"{path.name}: needs a written (explain) exercise"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.name for p in NOTEBOOKS])
def test_every_exercise_carries_what_grading_needs(path):
    ref = read_reference(path)
    raw = json.loads(path.read_text(encoding="utf-8"))
    instructor = " ".join("".join(c["source"]) for c in raw["cells"]
                          if "instructor" in c.get("metadata", {}).get("tags", []))
    for cell in raw["cells"]:
        tags = cell.get("metadata", {}).get("tags", [])
        if "exercise" in tags or "answer" in tags:
            src = "".join(cell["source"])
            first = src.splitlines()[0]
            assert "[" in first and "point" in first, f"{path.name}: the header states kind and points: {first!r}"
            parse_header(first)
            hidden = cell.get("metadata", {}).get("jupyter", {}).get("source_hidden")
            assert hidden is True, f"{path.name}: {first[:40]}...: the solution cell is collapsed (source_hidden)"
    for ex in ref.exercises.values():
        where = f"{path.name} {ex.id}"
        if ex.manual:
            assert ex.rubric.strip(), f"{where}: a written answer needs a rubric cell"
            continue
        used = "\n".join(c.source for c in ref.cells if c.exercise == ex.id and c.role in ("exercise", "check", "hidden"))
        for name in ex.allowed:        # the ALLOWED line opens only what the reference solution and its checks call
            assert re.search(rf"\b{re.escape(name.rsplit('.', 1)[-1])}\b", _without_lines(used)), \
                f"{where}: ALLOWED names {name}, which neither its solution nor its checks use"
        assert ex.wrong, f"{where}: needs a typical wrong answer (a cell tagged 'wrong')"
        if ex.kind == "implement":
            assert ex.hidden >= 1, f"{where}: an implement exercise needs a hidden check"
        if ex.kind != "predict":
            assert re.search(rf"\b{ex.id}\b", instructor), f"{where}: needs an instructor cross-check cell"
