"""The layers of the package (``DESIGN.md``), read from the code's own imports.

* the data layer (``robot.py``, and ``urdf.py``, the reader and writer of URDF files) imports nothing of
  the computing layers;
* the textbook stack never imports the thesis reproductions (``course_lib.theses``); only the command line
  (``__main__``), on top of everything, does;
* no module imports another module's private names, nor reads one as an attribute of a course_lib module it
  imported (``from . import dynamics`` ... ``dynamics._rnea``);
* a generated module imports nothing of course_lib.
"""
import ast
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parents[1] / "course_lib"
MODULES = sorted(p for p in PKG.rglob("*.py") if "data" not in p.relative_to(PKG).parts)
DATA_LAYER = {"robot.py": {"resources", "urdf"}, "urdf.py": {"robot"}}
DOORS_TO_THESES = {"__main__.py"}   # the command line, on top
PRIVATE_IMPORTS_LEFT: set = set()


def _resolved(node: ast.ImportFrom, package: list) -> str:
    """The module a ``from ... import`` names; a relative one resolved against ``package`` (its parts)."""
    if not node.level:
        return node.module or ""
    return ".".join(package[:len(package) - (node.level - 1)] + ([node.module] if node.module else []))


def _private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def _imports(path):
    """(module imported, names) for every ``from .x import ...`` of a file, nested ones included."""
    package = list(path.relative_to(PKG).parts[:-1])
    return [(_resolved(node, package), [a.name for a in node.names])
            for node in ast.walk(ast.parse(path.read_text(encoding="utf-8")))
            if isinstance(node, ast.ImportFrom) and node.level]


@pytest.mark.parametrize("path", MODULES, ids=lambda p: str(p.relative_to(PKG)))
def test_layers(path):
    rel = str(path.relative_to(PKG))
    for target, names in _imports(path):
        if rel in DATA_LAYER:
            assert target in DATA_LAYER[rel], f"{rel} (data) imports {target}"
        if not rel.startswith("theses") and rel not in DOORS_TO_THESES:
            assert not target.startswith("theses"), f"{rel} imports the thesis reproductions ({target})"
        if (rel, target) not in PRIVATE_IMPORTS_LEFT and not rel.startswith(target.replace(".", "/")):
            private = [n for n in names if _private(n)]
            assert not private, f"{rel} imports private names {private} of {target}"


def _is_module(dotted: str) -> bool:
    p = PKG.parent.joinpath(*dotted.split("."))
    return p.with_suffix(".py").is_file() or (p / "__init__.py").is_file()


def private_reads(path) -> list:
    """``name._private`` of a file where ``name`` is a course_lib module it imported, not the file itself."""
    rel = path.relative_to(PKG)
    package = ["course_lib", *rel.parts[:-1]]
    me = ".".join(package if rel.stem == "__init__" else [*package, rel.stem])
    tree = ast.parse(path.read_text(encoding="utf-8"))
    modules = {}                                # local name -> the course_lib module it is
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and _resolved(node, package).split(".")[0] == "course_lib":
            base = _resolved(node, package)
            modules.update({a.asname or a.name: f"{base}.{a.name}" for a in node.names if _is_module(f"{base}.{a.name}")})
        elif isinstance(node, ast.Import):
            modules.update({a.asname: a.name for a in node.names if a.name.startswith("course_lib.") and a.asname})
    return [f"{rel}:{node.lineno}: {node.value.id}.{node.attr}" for node in ast.walk(tree)
            if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id in modules
            and modules[node.value.id] != me and _private(node.attr)]


def test_no_module_reads_another_modules_private_names():
    assert [hit for path in MODULES for hit in private_reads(path)] == []


def test_the_private_read_rule_sees_a_breach(tmp_path, monkeypatch):
    """The rule above is not vacuous: a module that reads ``dynamics._rnea`` is found."""
    pkg = tmp_path / "course_lib"
    pkg.mkdir()
    for name in ("__init__.py", "dynamics.py"):
        (pkg / name).write_text("")
    (pkg / "breach.py").write_text("from . import dynamics\nfrom course_lib import dynamics as _dyn\n\n"
                                   "x = dynamics._rnea\ny = dynamics.__doc__\nz = _dyn._rnea\n")
    monkeypatch.setitem(globals(), "PKG", pkg)
    assert private_reads(pkg / "breach.py") == ["breach.py:4: dynamics._rnea", "breach.py:6: _dyn._rnea"]


def test_generated_modules_import_no_course_lib():
    for path in (PKG / "data" / "derived").glob("*.py"):
        tree = ast.parse(path.read_text(encoding="utf-8"))
        mods = {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
        mods |= {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)}
        assert mods == {"math", "numpy"}, (path.name, mods)
