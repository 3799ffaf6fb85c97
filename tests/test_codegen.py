"""Generated dynamics modules (course_lib.codegen, ``python -m course_lib derive``).

A generated module is imported like any file, checked against course_lib.dynamics to 1e-9 relative
for single states and batches, must import nothing but numpy (and the standard library's math), and its operation count is pinned
(the PUMA 600 Newton-Euler inverse dynamics at most 350 operations).  The command line gives the
loader's error for a bad robot file and a clear error, with nothing written, for a bad output path.
"""
import ast
import hashlib
import importlib.util
import json
import os
from pathlib import Path

import numpy as np
import pytest

from course_lib import codegen, dynamics, load_robot
from course_lib.__main__ import main

RTOL = 1e-9


def _import(path, name):
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _rel(a, b):
    return np.max(np.abs(np.asarray(a) - b)) / max(np.max(np.abs(b)), 1e-300)


_CACHE = {}


def _generated(name, method, tmp_path_factory):
    key = (name, method)
    if key not in _CACHE:
        gen = codegen.generate(load_robot(name), method)
        path = tmp_path_factory.mktemp("gen") / f"{name}_{method.replace('-', '_')}.py"
        codegen.write_module(gen.source, path)
        _CACHE[key] = (gen, _import(path, path.stem))
    return _CACHE[key]


CASES = [("planar_2r", "newton-euler"), ("planar_2r", "lagrange"), ("irb140", "newton-euler"),
         ("puma600", "newton-euler"),
         pytest.param("puma600", "lagrange", marks=pytest.mark.slow)]


@pytest.mark.parametrize("name, method", CASES)
def test_generated_module_equals_library(name, method, tmp_path_factory):
    gen, mod = _generated(name, method, tmp_path_factory)
    robot = load_robot(name)
    n = robot.n
    rng = np.random.default_rng(7)
    q, qd, qdd = rng.uniform(-np.pi, np.pi, (3, 20, n))
    checks = [("inverse_dynamics", (q, qd, qdd)), ("mass_matrix", (q,)), ("gravity_vector", (q,)),
              ("coriolis_vector", (q, qd)), ("forward_dynamics", (q, qd, qdd))]
    for fname, args in checks:
        ref = getattr(dynamics, fname)(robot, *args, impl="reference")
        got = getattr(mod, fname)(*args)
        assert got.shape == ref.shape, fname
        assert _rel(got, ref) < RTOL, fname
        one = getattr(mod, fname)(*[a[0] for a in args])
        assert one.shape == ref[0].shape and _rel(one, ref[0]) < RTOL, fname
    # a single state broadcasts against a batch
    assert _rel(mod.inverse_dynamics(q[0], qd, qdd),
                dynamics.inverse_dynamics(robot, q[0], qd, qdd, impl="reference")) < RTOL
    with pytest.raises(ValueError, match="q must have shape"):
        mod.mass_matrix(np.zeros(n + 1))
    assert mod.N_JOINTS == n and mod.METHOD == method
    assert mod.OPERATION_COUNTS["inverse_dynamics"] == gen.operations["inverse_dynamics"]["total"]


@pytest.mark.parametrize("name, method", CASES[:4])
def test_generated_module_imports_numpy_only(name, method, tmp_path_factory):
    gen, _ = _generated(name, method, tmp_path_factory)
    tree = ast.parse(gen.source)
    imported = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            imported |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            imported.add((node.module or "").split(".")[0])
    assert imported == {"numpy", "math"}
    assert "course_lib" not in gen.source.replace("python -m course_lib derive", "")


def test_puma600_newton_euler_operation_count(tmp_path_factory):
    gen, _ = _generated("puma600", "newton-euler", tmp_path_factory)
    ops = gen.operations["inverse_dynamics"]
    assert ops["total"] <= 800
    assert ops["total"] == sum(ops[k] for k in ("ADD", "SUB", "MUL", "DIV", "POW", "NEG"))
    assert ops["total"] < 398           # ARM's 224 + 174 for the PUMA 560 (Neuman and Murray)
    assert ops["total"] <= 350          # issue 14's target: grouped inertial parameters (course_lib.grouping)
    # q6 drops out (link 6 is rotationally symmetric about its axis: newton_euler.recursion_origin)
    assert ops["sincos"] == 8


def test_count_operations_rule():
    import sympy as sp
    x, y, z = sp.symbols("x y z")
    assert codegen.count_operations([x + y + z])["total"] == 2            # n-ary sum: n - 1
    assert codegen.count_operations([x * y * z])["MUL"] == 2
    assert codegen.count_operations([x - y])["SUB"] == 1
    assert codegen.count_operations([x / y])["DIV"] == 1
    assert codegen.count_operations([x**2])["POW"] == 1
    assert codegen.count_operations([x, 2.0])["total"] == 0


def test_cli_derive(tmp_path, capsys):
    out = tmp_path / "planar.py"
    assert main(["derive", "planar_2r", "--method", "lagrange", "-o", str(out)]) == 0
    text = capsys.readouterr().out
    assert "inverse_dynamics:" in text and "operations" in text and "derivation" in text
    mod = _import(out, "planar_cli")
    assert _rel(mod.gravity_vector([0.1, 0.2]), dynamics.gravity_vector(load_robot("planar_2r"), [0.1, 0.2])) < RTOL
    assert [p.name for p in tmp_path.iterdir()] == ["planar.py"]


def test_cli_bad_robot_file(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\nsource = "y"\nconvention = "standard"\ngravity = [0, 0, -9.81]\n'
                   '[[links]]\na = 0.1\nalpha = 0.0\nd = 0.0\ntheta = 0.0\nmass = -1.0\n'
                   'com = [0, 0, 0]\ninertia = [[0, 0, 0], [0, 0, 0], [0, 0, 0]]\n')
    assert main(["derive", str(bad), "-o", str(tmp_path / "m.py")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: robot file") and "mass" in err and "-1.0" in err
    assert not (tmp_path / "m.py").exists()


def test_cli_unwritable_output(tmp_path, capsys):
    target = tmp_path / "missing" / "m.py"
    assert main(["derive", "planar_2r", "-o", str(target)]) == 2
    assert "directory" in capsys.readouterr().err and not target.parent.exists()
    assert main(["derive", "planar_2r", "-o", str(tmp_path)]) == 2
    assert "is a directory" in capsys.readouterr().err


def test_cli_checks_the_output_before_deriving(tmp_path, capsys, monkeypatch):
    """An unwritable -o PATH is reported before any derivation work (it took 27 s to learn it)."""
    called = []
    monkeypatch.setattr(codegen, "generate", lambda *a, **k: called.append(a))
    for target in (tmp_path / "missing" / "m.py", tmp_path):
        assert main(["derive", "puma600", "-o", str(target)]) == 2
        assert capsys.readouterr().err.startswith("error: cannot write the module to")
    if os.geteuid() != 0:          # root writes anywhere
        ro = tmp_path / "ro"
        ro.mkdir()
        ro.chmod(0o500)
        assert main(["derive", "puma600", "-o", str(ro / "m.py")]) == 2
        assert "Permission denied" in capsys.readouterr().err
    assert called == []


def test_no_half_written_module(tmp_path, monkeypatch):
    target = tmp_path / "m.py"
    target.write_text("# the previous module\n")

    def fail(src, dst):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "replace", fail)
    with pytest.raises(codegen.OutputError, match="No space left"):
        codegen.write_module("x = 1\n", target)
    assert target.read_text() == "# the previous module\n"
    assert [p.name for p in tmp_path.iterdir()] == ["m.py"]


def test_unknown_method():
    with pytest.raises(ValueError, match="method must be one of"):
        codegen.generate(load_robot("planar_2r"), "hamilton")


DERIVED = codegen.derived_dir()


def _summary():
    return json.loads((DERIVED / "summary.json").read_text())


@pytest.mark.parametrize("name", codegen.DERIVED_ROBOTS)
@pytest.mark.parametrize("method", codegen.METHODS)
def test_derived_module_equals_library(name, method):
    path = DERIVED / codegen.derived_name(name, method)
    mod = _import(path, f"derived_{path.stem}")
    robot = load_robot(name)
    q, qd, qdd = np.random.default_rng(8).uniform(-np.pi, np.pi, (3, 10, robot.n))
    assert _rel(mod.inverse_dynamics(q, qd, qdd), dynamics.inverse_dynamics(robot, q, qd, qdd, impl="reference")) < RTOL
    assert _rel(mod.mass_matrix(q), dynamics.mass_matrix(robot, q, impl="reference")) < RTOL
    entry = _summary()[f"{name}/{method}"]
    assert mod.OPERATION_COUNTS["inverse_dynamics"] == entry["operations"]["inverse_dynamics"]["total"]
    assert hashlib.sha256(path.read_bytes()).hexdigest() == entry["sha256"]


@pytest.mark.parametrize("name", codegen.DERIVED_ROBOTS)
@pytest.mark.parametrize("method", ["newton-euler", pytest.param("lagrange", marks=pytest.mark.slow)])
def test_derived_data_regenerate(name, method):
    import sympy
    entry = _summary()[f"{name}/{method}"]
    module = codegen.generate(load_robot(name), method)
    fresh = codegen.derive_summary(name, method, module)
    for key in ("operations", "expression_size", "subexpressions"):
        assert fresh[key] == entry[key], key
    if sympy.__version__ != entry["sympy"]:
        pytest.skip(f"sympy {sympy.__version__} is not the {entry['sympy']} that wrote data/derived: operation "
                    "counts and sizes agree, the source text is not compared")
    assert module.source == (DERIVED / codegen.derived_name(name, method)).read_text()


def test_cli_regenerate_and_warm(capsys, monkeypatch):
    import course_lib.__main__ as cli

    done = []
    for name in cli.REGENERATE:
        monkeypatch.setitem(cli.REGENERATE, name, lambda name=name, **kw: done.append((name, kw)) or [])
    assert main(["regenerate"]) == 0
    assert [d[0] for d in done] == ["derived", "stc", "identification", "errata", "j4yy", "slow", "keys"]
    assert done[-1][1] == {"check": False, "only": None}
    assert main(["regenerate", "stc", "derived"]) == 0 and [d[0] for d in done[7:]] == ["stc", "derived"]
    assert "regenerated stc:" in capsys.readouterr().out
    assert main(["regenerate", "keys", "--check", "--only", "03"]) == 0 and done[-1] == ("keys", {"check": True,
                                                                                                "only": ["03"]})
    assert main(["regenerate", "derived", "--check"]) == 0 and done[-1] == ("derived", {"check": True})
    assert main(["regenerate", "stc", "--check"]) == 2
    assert "--check applies to 'keys' and 'derived' alone" in capsys.readouterr().err
    assert main(["regenerate", "derived", "--only", "03"]) == 2
    assert "--only applies to 'keys' alone" in capsys.readouterr().err
    assert main(["regenerate", "tables"]) == 2
    assert "unknown ['tables']; choose from derived, stc, identification, errata, j4yy, slow, keys" in capsys.readouterr().err
    assert main(["warm"]) == 0 and capsys.readouterr().out


@pytest.mark.slow
def test_check_derived_reports_a_changed_module(tmp_path):
    """``regenerate derived --check``: nothing to report for the shipped module, one line for an edited one."""
    import shutil

    import sympy
    if sympy.__version__ != _summary()["puma600/newton-euler"]["sympy"]:
        pytest.skip("data/derived was written with another sympy version")
    name = codegen.derived_name("puma600", "newton-euler")
    for f in (name, "summary.json"):
        shutil.copy(DERIVED / f, tmp_path / f)
    check = lambda: codegen.check_derived(tmp_path, robots=("puma600",), methods=("newton-euler",))
    assert check() == []
    (tmp_path / name).write_text((tmp_path / name).read_text().replace("N_JOINTS = 6", "N_JOINTS = 7"))
    changed = check()
    assert len(changed) == 1 and name in changed[0] and "differs" in changed[0]
    assert (tmp_path / name).read_text().count("N_JOINTS = 7") == 1          # reported, not rewritten
