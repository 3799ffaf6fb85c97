"""Hygiene of the committed notebooks: clean JSON, no stored results, the exercise format.

Every ``notebooks/*.ipynb`` is collected by glob (no hand-kept list). The format
rules are written down in ``docs/exercises.md``; the parser is
``course_lib.exercises.parse_exercise``.
"""

from __future__ import annotations

import ast
import json
import re
from pathlib import Path

import pytest

from course_lib.exercises import EXERCISE_ID_RE, parse_exercise, stored_check_output, strip_solution

nbformat = pytest.importorskip("nbformat")

NOTEBOOK_DIR = Path(__file__).resolve().parents[1] / "notebooks"
NOTEBOOKS = sorted(NOTEBOOK_DIR.glob("*.ipynb"))
NAME_RE = re.compile(r"(?P<number>\d{2})_[a-z0-9]+(?:_[a-z0-9]+)*\.ipynb")
CHECK_MARKER = "# NBVAL_CHECK_OUTPUT"


def _ids(paths):
    return [p.name for p in paths]


def _source(cell) -> str:
    source = cell["source"]
    return "".join(source) if isinstance(source, list) else source


def _lines(cell) -> list[str]:
    return _source(cell).splitlines()


def _is_check_cell(cell) -> bool:
    return CHECK_MARKER in (line.rstrip() for line in _lines(cell))


def _claims_exercise(cell) -> bool:
    tags = cell.get("metadata", {}).get("tags", [])
    return cell["cell_type"] == "code" and (
        "exercise" in tags or any(line.startswith("# EXERCISE") for line in _lines(cell))
    )


def _claims_check(cell) -> bool:
    tags = cell.get("metadata", {}).get("tags", [])
    return cell["cell_type"] == "code" and (
        "check" in tags or any(line.startswith("# CHECK") for line in _lines(cell))
    )


def _python(source: str) -> ast.Module:
    """Parse cell source, blanking IPython magics and shell escapes."""
    kept = ["" if line.lstrip().startswith(("%", "!")) else line for line in source.splitlines()]
    return ast.parse("\n".join(kept))


def _top_level_stores(statements) -> set[str]:
    """Names bound at module level by these statements (not inside functions or classes)."""
    names: set[str] = set()

    def visit(node):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            names.add(node.name)
            return
        if isinstance(node, (ast.Lambda, ast.ListComp, ast.SetComp, ast.DictComp, ast.GeneratorExp)):
            return
        if isinstance(node, ast.Name) and isinstance(node.ctx, (ast.Store, ast.Del)):
            names.add(node.id)
        for child in ast.iter_child_nodes(node):
            visit(child)

    for statement in statements:
        visit(statement)
    return names


def _loads(tree: ast.AST) -> set[str]:
    return {n.id for n in ast.walk(tree) if isinstance(n, ast.Name) and isinstance(n.ctx, ast.Load)}


def _read(path: Path):
    with path.open(encoding="utf-8") as f:
        raw = json.load(f)
    return raw, nbformat.reads(json.dumps(raw), as_version=nbformat.NO_CONVERT)


def test_notebooks_are_collected():
    assert NOTEBOOK_DIR.is_dir()
    assert NOTEBOOKS, "no notebooks found; the course has at least 00_setup_check.ipynb"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=_ids(NOTEBOOKS))
def test_valid_nbformat4_and_kernelspec(path):
    raw, nb = _read(path)
    assert raw["nbformat"] == 4, f"{path.name}: nbformat {raw['nbformat']}, expected 4"
    nbformat.validate(nb)
    kernelspec = nb.metadata.get("kernelspec", {})
    assert kernelspec.get("name") == "python3", (
        f"{path.name}: kernelspec name {kernelspec.get('name')!r}; save it with the 'Python 3' kernel (name python3)"
    )


@pytest.mark.parametrize("path", NOTEBOOKS, ids=_ids(NOTEBOOKS))
def test_file_name(path):
    assert NAME_RE.fullmatch(path.name), f"{path.name}: notebook names are NN_snake_case.ipynb"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=_ids(NOTEBOOKS))
def test_no_outputs_except_check_lines(path):
    _, nb = _read(path)
    kinds = {}
    for cell in nb.cells:
        if cell.cell_type == "code" and "exercise" in cell.metadata.get("tags", []):
            try:
                exercise = parse_exercise(_source(cell))
            except ValueError:
                continue                        # reported by test_exercise_format
            kinds[exercise.id] = exercise.kind
    for index, cell in enumerate(nb.cells):
        if cell.cell_type != "code":
            continue
        where = f"{path.name} cell {index}"
        if not _is_check_cell(cell):
            assert cell.execution_count is None, f"{where}: execution_count is set; clear outputs before committing"
            assert not cell.outputs, f"{where}: has outputs; clear outputs before committing"
            continue
        if not cell.outputs:
            assert cell.execution_count is None, f"{where}: execution_count set without outputs"
            continue
        # nbval refuses stored outputs of a cell whose execution_count is null, so check cells keep one.
        assert cell.execution_count is not None, f"{where}: a check cell with outputs needs an execution_count"
        for output in cell.outputs:
            assert output.output_type == "stream", f"{where}: check cells may keep stream outputs only"
        text = "".join(o.text for o in cell.outputs)
        marker = re.fullmatch(r"# CHECK (\S+)", _lines(cell)[1].rstrip()) if len(_lines(cell)) > 1 else None
        expected = (stored_check_output(marker[1], kinds.get(marker[1], "compute")) if marker
                    else "<id>: correct\n after a '# CHECK <id>' line")
        assert text == expected, f"{where}: stored output {text!r}, expected {expected!r}"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=_ids(NOTEBOOKS))
def test_no_raises_exception_tag(path):
    """Only the student release tags cells raises-exception: in the instructor notebooks (make test, the
    graders' trusted runs) every error stops the run."""
    _, nb = _read(path)
    tagged = [k for k, c in enumerate(nb.cells) if "raises-exception" in c.metadata.get("tags", [])]
    assert not tagged, f"{path.name} cells {tagged}: the tag raises-exception belongs to the release only"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=_ids(NOTEBOOKS))
def test_exercise_format(path):
    _, nb = _read(path)
    number = NAME_RE.fullmatch(path.name)["number"] if NAME_RE.fullmatch(path.name) else None
    cells = nb.cells
    seen: set[str] = set()
    checks_paired: set[int] = set()
    for index, cell in enumerate(cells):
        if not _claims_exercise(cell):
            continue
        where = f"{path.name} cell {index}"
        assert "exercise" in cell.metadata.get("tags", []), f"{where}: exercise cells carry the tag 'exercise'"
        try:
            exercise = parse_exercise(_source(cell))
        except ValueError as err:
            pytest.fail(f"{where}: {err}")
        assert EXERCISE_ID_RE.fullmatch(exercise.id)["notebook"] == number, (
            f"{where}: id {exercise.id} does not belong to notebook {number}"
        )
        assert exercise.id not in seen, f"{where}: duplicate exercise id {exercise.id}"
        seen.add(exercise.id)
        compile(strip_solution(_source(cell)), where, "exec")

        assert index + 1 < len(cells), f"{where}: the check cell must follow the exercise cell"
        check = cells[index + 1]
        checks_paired.add(index + 1)
        lines = _lines(check)
        assert check.cell_type == "code" and "check" in check.metadata.get("tags", []), (
            f"{where}: the next cell must be a code cell tagged 'check'"
        )
        assert lines[:2] == [CHECK_MARKER, f"# CHECK {exercise.id}"], (
            f"{where}: a check cell starts with '{CHECK_MARKER}' and '# CHECK {exercise.id}'"
        )
        check_src = _source(check)
        assert re.search(rf"\bcheck\(\s*\"{exercise.id}\"", check_src), (
            f"{where}: the check cell must call check(\"{exercise.id}\", answer, key=...)"
        )
        assert re.search(r'key="ck3:[A-Za-z0-9_\-]+"', check_src), (
            f"{where}: the check cell needs its key: run `python -m course_lib regenerate keys`"
        )
        assert "reveal=True" not in check_src and "course_lib." not in check_src, (
            f"{where}: a check cell shows no library call and never reveals the expected value"
        )

        # The answer variables are bound in the solution block and named in the task.
        tree = _python(_source(cell))
        # statements overlapping the solution block (a block may sit inside a def)
        in_block = [s for s in tree.body if s.lineno - 1 < exercise.end and s.end_lineno - 1 > exercise.begin]
        answers = _top_level_stores(in_block)
        assert answers, f"{where}: the solution binds no variable"
        named = set(re.findall(r"`([A-Za-z_][A-Za-z0-9_]*)`", exercise.task))
        assert named, f"{where}: the task must name its answer variables in backticks"
        missing = named - answers
        assert not missing, f"{where}: the task names {sorted(missing)}, which the solution does not assign"

        # Later cells never read what the student computed; they recompute from the library.
        tainted = set(answers)
        for later_index in range(index + 2, len(cells)):
            later = cells[later_index]
            if later.cell_type != "code" or not tainted:
                continue
            if set(later.metadata.get("tags", [])) & {"instructor", "hidden"}:
                continue  # instructor-only cells may read the reference answer (cross-checks, hidden checks)
            later_tree = _python(_source(later))
            used = _loads(later_tree) & tainted
            assert not used, (
                f"{path.name} cell {later_index}: uses {sorted(used)} from exercise {exercise.id}; "
                "recompute it from course_lib instead"
            )
            tainted -= _top_level_stores(later_tree.body)
    for index, cell in enumerate(cells):
        if _claims_check(cell):
            assert index in checks_paired, f"{path.name} cell {index}: a check cell must follow its exercise cell"


LOCAL_URL_RE = re.compile(r"(127\.0\.0\.1|localhost|\[::1\]):\d+")


@pytest.mark.parametrize("path", NOTEBOOKS, ids=_ids(NOTEBOOKS))
def test_no_widget_state_or_viewer_urls(path):
    """Saved widget state and local viewer URLs point at a kernel that is gone: never committed."""
    raw, _ = _read(path)
    assert "widgets" not in raw.get("metadata", {}), (
        f"{path.name}: metadata.widgets holds saved widget state; remove it (JupyterLab: Settings > "
        "Save Widget State Automatically off) before committing")
    for index, cell in enumerate(raw["cells"]):
        assert "widgets" not in cell.get("metadata", {}), f"{path.name} cell {index}: saved widget state"
    text = path.read_text(encoding="utf-8")
    found = LOCAL_URL_RE.search(text)
    assert found is None, f"{path.name}: names a local server URL {found[0]!r} (a viewer of a past session)"
