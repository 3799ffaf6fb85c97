"""The package as a user installs it: a wheel with its data, and a core that needs none of the extras.

The wheel is built from this checkout without network (``pip wheel --no-deps --no-build-isolation``),
installed into a fresh virtual environment outside the repository (``--no-deps``; the environment
reaches numpy and the other dependencies through a path file pointing at this interpreter's
site-packages, so nothing is downloaded), and asked to load a robot, run the dynamics on every
backend and read the tables: all from the package data, never from the repository.
"""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
import textwrap
import venv
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: Import names of every optional dependency (the extras fast, viz, lab, grade, nbgrader, dev).
EXTRAS = ("numba", "meshcat", "ipywidgets", "zmq", "tornado", "umsgpack", "jupyterlab", "ipykernel",
          "nbval", "nbformat", "nbgrader", "pinocchio", "yaml", "pytest")

_BLOCK = textwrap.dedent(f"""
    import importlib.abc, sys
    class _NoExtras(importlib.abc.MetaPathFinder):
        def find_spec(self, name, path=None, target=None):
            if name.split(".")[0] in {EXTRAS!r}:
                raise ImportError(f"{{name}} is an extra, blocked by the test")
            return None
    sys.meta_path.insert(0, _NoExtras())
""")

_USE = textwrap.dedent("""
    import numpy as np
    import course_lib
    from course_lib import load_robot, compile, resources
    from course_lib.model import default_backend
    robot = load_robot("puma600")
    q = np.full(6, 0.3)
    ref = compile(robot, "reference").inverse_dynamics(q, q, q)
    gen = compile(robot, "generated")                      # the precomputed module of the package data
    assert np.allclose(gen.inverse_dynamics(q, q, q), ref, rtol=1e-10, atol=1e-10)
    fast = compile(robot)                                  # the default: numba, or the numpy backend without it
    assert np.allclose(fast.inverse_dynamics(q, q, q), ref, rtol=1e-12, atol=0)
    assert fast.backend == default_backend()
    assert len(course_lib.robot_files()) >= 3
    assert load_robot("so101", tip="gripper_frame_link").n == 5          # the shipped URDF, by name
    from course_lib.theses.son_stc import read_seed_table
    from course_lib.theses.son_closed_form import errata_table
    assert read_seed_table() and errata_table()
    print(course_lib.__file__, default_backend(), resources.data_path("robots"))
""")


def _run(python, code, cwd, **env):
    base = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "COURSE_LIB_DATA")}
    out = subprocess.run([str(python), "-c", code], cwd=cwd, capture_output=True, text=True, env={**base, **env})
    assert out.returncode == 0, out.stderr
    return out.stdout


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """The wheel built from a copy of this checkout, installed into a fresh virtual environment."""
    tmp = tmp_path_factory.mktemp("wheel")
    src = tmp / "src"                             # a copy: the build leaves build/ and *.egg-info behind
    shutil.copytree(ROOT, src, ignore=shutil.ignore_patterns(".git", ".venv", "build", "*.egg-info", "__pycache__",
                                                             ".pytest_cache", "tests", ".ipynb_checkpoints"))
    wheels = tmp / "wheels"
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--quiet", "--no-deps", "--no-build-isolation",
                    "--wheel-dir", str(wheels), str(src)], check=True, capture_output=True, cwd=tmp)
    (wheel,) = wheels.glob("course_lib-*.whl")
    env_dir = tmp / "env"
    venv.create(env_dir, with_pip=False)
    python = env_dir / "bin" / "python"
    site = Path(_run(python, "import sysconfig; print(sysconfig.get_paths()['purelib'])", tmp).strip())
    subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--no-index",
                    "--target", str(site), str(wheel)], check=True, capture_output=True, cwd=tmp)
    (site / "dependencies.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    return {"wheel": wheel, "python": python, "site": site, "tmp": tmp}


@pytest.mark.slow
def test_wheel_installs_with_its_data_and_runs_outside_the_repository(installed, tmp_path):
    names = zipfile.ZipFile(installed["wheel"]).namelist()
    for member in ("course_lib/theses/son_stc.py", "course_lib/grading/__init__.py",
                   "course_lib/data/robots/puma600.toml", "course_lib/data/derived/summary.json",
                   "course_lib/data/derived/irb140_newton_euler.py", "course_lib/data/stc/seed_table.csv",
                   "course_lib/data/identification/irb140_excitation.toml", "course_lib/data/son1993_errata.csv",
                   "course_lib/data/robots/so101.urdf", "course_lib/data/robots/so101_LICENSE",
                   "course_lib/data/robots/so101_NOTICE.md"):
        assert member in names, member
    # what students import holds no instructor notebook (built from a copy that has notebooks/)
    assert not [n for n in names if n.endswith(".ipynb") or n.split("/")[0] == "notebooks"]
    python, site = installed["python"], installed["site"]
    where, backend, robots = _run(python, _USE, tmp_path).split()
    assert Path(where).is_relative_to(site) and Path(robots).is_relative_to(site)
    assert not Path(where).is_relative_to(ROOT)
    where, backend, _ = _run(python, _BLOCK + _USE, tmp_path).split()     # and with none of the extras
    assert backend == "numpy"


def _cli(python, cwd, *args):
    base = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "COURSE_LIB_DATA")}
    return subprocess.run([str(python), "-m", "course_lib", *args], cwd=cwd, capture_output=True, text=True,
                          env=base, timeout=600)


@pytest.mark.slow
def test_the_instructor_commands_of_the_installed_package(installed, tmp_path):
    """As a lecturer on a hub: the package installed, the course folder elsewhere (here a small one)."""
    import grading_toys as toys

    python = installed["python"]
    course = tmp_path / "course"
    toys.write(toys.reference_notebook(), course / "notebooks" / toys.NAME)
    for name in ("pyproject.toml", "Makefile", "LICENSE", "environment.yml"):
        shutil.copy2(ROOT / name, course / name)
    empty = tmp_path / "empty"
    empty.mkdir()
    for args in (["release", "OUT"], ["export-nbgrader", "OUT"], ["grade-class", "klass", "-o", "b.csv"]):
        r = _cli(python, empty, *args)
        assert r.returncode == 2 and r.stderr.count("\n") == 1, (args, r.stdout, r.stderr)
        assert r.stderr.startswith("error: no course folder here: run this from the course repository"), r.stderr
    assert list(empty.iterdir()) == []
    r = _cli(python, empty, "release", "OUT", "--source", str(course / "notebooks"))
    assert r.returncode == 0, r.stderr
    out = empty / "OUT"
    for name in ("README.md", "pyproject.toml", "Makefile", "course_lib/__init__.py",
                 "course_lib/data/robots/puma600.toml", f"notebooks/{toys.NAME}"):
        assert (out / name).is_file(), name
    assert not list((out / "course_lib").rglob("*.ipynb")) and not list((out / "course_lib").rglob("__pycache__"))
    assert "y = 2 * x0" not in (out / "notebooks" / toys.NAME).read_text()
    # found from here; the export's grading cache (its numba kernels, compiled here by the installed package,
    # and its trusted run) is the one grade-class uses below
    r = _cli(python, course / "notebooks", "export-nbgrader", str(tmp_path / "nbg"), "--cache-dir",
             str(tmp_path / "cache"))
    assert r.returncode == 0, r.stderr
    assert "found from the current folder" in r.stdout
    assert (tmp_path / "nbg" / "source" / "00_toy" / toys.NAME).is_file()
    assert list((tmp_path / "cache").glob("numba/warm-*")) and (tmp_path / "cache" / "expected").is_dir()
    klass = tmp_path / "submitted"
    shutil.copytree(course / "notebooks", klass / "jupyter-ann" / "00_toy")
    # --no-sandbox: this environment reaches numpy through a path file, which the sandbox does not mount
    # (it mounts the installation's own site-packages); the sandbox is tested in test_grading.py
    r = _cli(python, course, "grade-class", str(klass), "-o", str(tmp_path / "book.csv"), "--strip-prefix",
             "jupyter-", "--secret", "s", "--cache-dir", str(tmp_path / "cache"), "-j", "2", "--no-sandbox")
    assert r.returncode == 0, r.stdout + r.stderr
    assert "ann: 9 of 11 autograded points" in r.stdout and "1 in nbgrader's layout" in r.stdout


def test_core_imports_and_runs_without_the_extras(tmp_path):
    code = _BLOCK + _USE + textwrap.dedent("""
        import importlib
        for m in ("robot", "kinematics", "reference", "model", "dynamics", "lagrange", "newton_euler", "codegen",
                  "symbolic", "trajectories", "integrators", "simulate", "chaos", "controllers", "adaptive",
                  "identification", "plotting", "exercises", "random_robot", "estimation",
                  "resources", "theses.son_stc", "theses.son_closed_form", "plant", "sources", "batch"):
            importlib.import_module("course_lib." + m)
        from course_lib.simulate import simulate
        assert simulate(robot, np.zeros(6), np.zeros(6), 0.05, method="rk4", dt=1e-2).success
        print("core ok")
    """)
    out = _run(sys.executable, code, tmp_path, PYTHONPATH=str(ROOT))
    assert out.splitlines()[-1] == "core ok" and " numpy " in out
