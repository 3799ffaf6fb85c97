"""The install routes agree: pyproject.toml is the source of truth, environment.yml
(conda, Binder) wraps it, and the CI script runs the test command the README gives."""

from __future__ import annotations

import importlib
import importlib.metadata
import re
import tomllib
from pathlib import Path

import pytest
from packaging.requirements import Requirement
from packaging.specifiers import SpecifierSet
from packaging.utils import canonicalize_name
from packaging.version import Version

yaml = pytest.importorskip("yaml")

ROOT = Path(__file__).resolve().parents[1]
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
ENVIRONMENT = yaml.safe_load((ROOT / "environment.yml").read_text(encoding="utf-8"))
PACKAGE = canonicalize_name(PYPROJECT["project"]["name"])

# distribution name -> import name, where they differ
IMPORT_NAMES = {"pin": "pinocchio", "pytest-xdist": "xdist", "pyyaml": "yaml", "roboticstoolbox-python": "roboticstoolbox", "ipykernel": "ipykernel", "jupyterlab": "jupyterlab",
                "pyzmq": "zmq", "u-msgpack-python": "umsgpack"}
# conda-forge name -> PyPI name, where they differ
CONDA_TO_PYPI = {"matplotlib-base": "matplotlib", "meshcat-python": "meshcat", "pinocchio": "pin"}
CONDA_ONLY = {"python", "pip"}


def _requirements(group: str | None = None) -> list[Requirement]:
    project = PYPROJECT["project"]
    specs = project["dependencies"] if group is None else project["optional-dependencies"][group]
    return [Requirement(s) for s in specs]


def _conda_deps() -> tuple[list[str], list[str]]:
    conda, pip = [], []
    for dep in ENVIRONMENT["dependencies"]:
        if isinstance(dep, dict):
            assert set(dep) == {"pip"}, f"unexpected mapping in environment.yml: {dep}"
            pip.extend(dep["pip"])
        else:
            conda.append(str(dep))
    return conda, pip


def _conda_name_and_spec(dep: str) -> tuple[str, str]:
    match = re.fullmatch(r"([A-Za-z0-9_.\-]+)\s*(.*)", dep.strip())
    assert match, f"cannot parse conda dependency {dep!r}"
    return canonicalize_name(match[1]), match[2].strip()


def _local_install_extras(pip_lines: list[str]) -> set[str] | None:
    """Extras of a '-e .' / '.' line installing this repository, or None if absent."""
    for line in pip_lines:
        match = re.fullmatch(r"(?:-e\s+|--editable\s+)?[\"']?\.(?:\[([^\]]*)\])?[\"']?", line.strip())
        if match:
            return {canonicalize_name(e) for e in (match[1] or "").split(",") if e.strip()}
    return None


def test_environment_yml_follows_binder_conventions():
    assert ENVIRONMENT["name"] == "robot-dynamics-course"
    assert ENVIRONMENT["channels"] == ["conda-forge"]
    conda, _ = _conda_deps()
    assert "pip" in [_conda_name_and_spec(d)[0] for d in conda], "environment.yml must list pip"


def test_python_pin_satisfies_requires_python():
    conda, _ = _conda_deps()
    pins = [spec for name, spec in map(_conda_name_and_spec, conda) if name == "python"]
    assert pins, "environment.yml must pin python (repo2docker defaults to an older Python otherwise)"
    match = re.fullmatch(r"=?=?\s*(\d+\.\d+)(?:\.\*)?", pins[0])
    assert match, f"expected a pin like python=3.11, got python{pins[0]}"
    requires = SpecifierSet(PYPROJECT["project"]["requires-python"])
    # conda's "=3.11" means any 3.11.x: both ends of the series must be allowed
    for patch in ("0", "99"):
        assert Version(f"{match[1]}.{patch}") in requires, f"python={match[1]} vs requires-python {requires}"


def test_pip_section_installs_the_package_or_every_dependency():
    conda, pip = _conda_deps()
    extras = _local_install_extras(pip)
    available = set(PYPROJECT["project"].get("optional-dependencies", {}))
    if extras is not None:
        assert extras <= {canonicalize_name(e) for e in available}, f"unknown extras {extras}"
        return
    listed = {canonicalize_name(Requirement(line).name) for line in pip if not line.startswith("-")}
    listed |= {CONDA_TO_PYPI.get(name, name) for name, _ in map(_conda_name_and_spec, conda)}
    missing = {canonicalize_name(r.name) for r in _requirements()} - listed
    assert not missing, f"environment.yml neither installs '-e .' nor lists {sorted(missing)}"


def test_conda_dependencies_map_to_pyproject():
    conda, _ = _conda_deps()
    declared = {canonicalize_name(r.name) for r in _requirements()}
    for group in PYPROJECT["project"].get("optional-dependencies", {}):
        declared |= {canonicalize_name(r.name) for r in _requirements(group)}
    for name, _ in map(_conda_name_and_spec, conda):
        if name in CONDA_ONLY:
            continue
        pypi = canonicalize_name(CONDA_TO_PYPI.get(name, name))
        assert pypi in declared, f"conda dependency {name!r} ({pypi}) is not declared in pyproject.toml"


def _import_cases():
    cases = [pytest.param(r.name, id=r.name) for r in _requirements()]
    cases += [pytest.param(r.name, id=f"dev:{r.name}") for r in _requirements("dev")]
    return cases


# distributions that ship data files and no module: installed is all they can be
DATA_ONLY = {"example-robot-data"}


@pytest.mark.parametrize("distribution", _import_cases())
def test_declared_dependency_is_importable(distribution):
    if canonicalize_name(distribution) in DATA_ONLY:
        assert importlib.metadata.distribution(distribution).files
        return
    module = IMPORT_NAMES.get(canonicalize_name(distribution), distribution.replace("-", "_"))
    importlib.import_module(module)


def _command_lines(text: str) -> list[str]:
    return [line.strip() for line in text.splitlines() if line.strip() and not line.lstrip().startswith("#")]


def _readme_code_lines(text: str) -> set[str]:
    lines, inside = set(), False
    for line in text.splitlines():
        if line.lstrip().startswith("```"):
            inside = not inside
        elif inside:
            lines.add(line.strip())
    return lines


def test_ci_runs_the_readme_test_command():
    ci = _command_lines((ROOT / ".ci" / "run").read_text(encoding="utf-8"))
    readme = _readme_code_lines((ROOT / "README.md").read_text(encoding="utf-8"))
    shared = [line for line in ci if line in readme]
    assert any("test" in line for line in shared), (
        "no command line of .ci/run appears verbatim in a README code block; "
        f"CI lines: {ci}"
    )


def _extra_closure(extra: str) -> set[str]:
    """The distributions an extra installs, with the extras of this package it names (course_lib[viz,fast])."""
    names, todo, seen = set(), [extra], set()
    while todo:
        group = todo.pop()
        if group in seen:
            continue
        seen.add(group)
        for req in _requirements(group):
            if canonicalize_name(req.name) == PACKAGE:
                todo.extend(req.extras)
            else:
                names.add(canonicalize_name(req.name))
    return names


def test_every_optional_dependency_names_the_extra_that_installs_it():
    from course_lib.extras import OPTIONAL

    extras = PYPROJECT["project"]["optional-dependencies"]
    core = {canonicalize_name(r.name) for r in _requirements()}
    for module, (dist, extra) in OPTIONAL.items():
        assert extra in extras, f"course_lib.extras.OPTIONAL[{module!r}]: no extra {extra!r} in pyproject.toml"
        assert canonicalize_name(dist) in _extra_closure(extra), (
            f"course_lib.extras.OPTIONAL[{module!r}]: the extra {extra!r} does not install {dist}")
        assert canonicalize_name(dist) not in core, f"{dist} is a core dependency, not optional"


def _cli_without(module: str, *argv: str):
    """``python -m course_lib ARGV`` in a fresh interpreter where importing ``module`` fails as if not installed."""
    import subprocess
    import sys

    code = (f"import sys; sys.modules[{module!r}] = None; sys.argv = ['python -m course_lib'] + {list(argv)!r}; "
            "import runpy; runpy.run_module('course_lib', run_name='__main__')")
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=600)


def test_release_without_an_optional_dependency_names_its_extra(tmp_path):
    """The issue's first setup: ``release`` without nbformat gave a traceback.  Now one line naming the
    package and its extra, exit status 2, nothing written."""
    out = tmp_path / "student"
    run = _cli_without("nbformat", "release", str(out), "--source", str(ROOT))
    lines = run.stderr.strip().splitlines()
    assert run.returncode == 2, run.stderr
    assert len(lines) == 1, run.stderr
    assert lines[0].startswith("error: ") and "needs nbformat, which is not installed" in lines[0], lines[0]
    assert 'pip install "course_lib[grade]"' in lines[0], lines[0]
    assert "Traceback" not in run.stderr
    assert not out.exists()


@pytest.mark.slow
def test_release_needs_no_numba(tmp_path):
    """Without numba, ``release`` once stopped at the not-allowed lists, which named numba's kernels
    ("needs numba: pip install course_lib[lab]"); the allowed lists name no kernel, and the release
    written without numba is the release written with it."""
    import subprocess
    import sys

    run = _cli_without("numba", "release", str(tmp_path / "without"), "--source", str(ROOT), "--notebooks-only")
    assert run.returncode == 0, run.stderr
    subprocess.run([sys.executable, "-m", "course_lib", "release", str(tmp_path / "with"), "--source", str(ROOT),
                    "--notebooks-only"], check=True, capture_output=True, cwd=ROOT, timeout=600)
    names = sorted(p.name for p in (tmp_path / "with").rglob("*.ipynb"))
    assert len(names) == 10 and names == sorted(p.name for p in (tmp_path / "without").rglob("*.ipynb"))
    for a in (tmp_path / "with").rglob("*.ipynb"):
        b = tmp_path / "without" / a.relative_to(tmp_path / "with")
        assert a.read_bytes() == b.read_bytes(), a.name


@pytest.mark.slow
def test_a_missing_dependency_of_another_command_names_its_extra(tmp_path):
    run = _cli_without("jupyter_client", "grade", str(tmp_path), "--reference", str(ROOT), "--only",
                       "00_setup_check")
    assert run.returncode == 2, run.stderr
    assert run.stderr.strip().splitlines() == [
        'error: python -m course_lib grade needs jupyter_client, which is not installed: pip install '
        '"course_lib[grade]" (in the course folder: pip install -e ".[grade]")'], run.stderr


def _make_variable(name: str) -> list[str]:
    return re.search(rf"^{name} := (.*)$", (ROOT / "Makefile").read_text(encoding="utf-8"), re.M)[1].split()


@pytest.mark.slow
def test_make_lab_prints_the_address_with_its_token_first(tmp_path):
    """``make lab``'s server, started with the Makefile's own arguments, shows before any other line of
    its log the block with the address and the token, and that address opens the server."""
    import json
    import socket
    import subprocess
    import sys
    import time
    import urllib.request

    pytest.importorskip("jupyterlab")
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    (tmp_path / "notebooks").mkdir()
    env = {**__import__("os").environ, "JUPYTER_CONFIG_DIR": str(tmp_path / "config"),
           "JUPYTER_RUNTIME_DIR": str(tmp_path / "runtime"), "JUPYTER_PLATFORM_DIRS": "1"}
    proc = subprocess.Popen([sys.executable, "-m", "jupyterlab", "--no-browser", "--allow-root", f"--port={port}",
                             "--ServerApp.ip=127.0.0.1", "--ServerApp.port_retries=0", *_make_variable("LAB_LOG"),
                             *_make_variable("LAB_ARGS"), "notebooks"],
                            cwd=tmp_path, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            start_new_session=True)
    lines = []
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            line = proc.stdout.readline()
            if not line:
                break
            lines.append(line.rstrip("\n"))
            match = re.search(rf"http://127\.0\.0\.1:{port}/lab\?token=([0-9a-f]{{48}})\s*$", line)
            if match:
                break
        assert match, "no address with a token in:\n" + "\n".join(lines)
        # what comes before the address: the block's own lines, and warnings (nbgrader's in a hub image)
        before = [ln for ln in lines if ln.startswith("[") and not ln.startswith(("[C ", "[W ", "[NbGrader | WARNING]"))]
        assert before == [], "informational log lines before the address:\n" + "\n".join(lines)
        url = f"http://127.0.0.1:{port}/api/status?token={match[1]}"
        for attempt in range(60):                  # the block is logged as the server starts listening
            try:
                with urllib.request.urlopen(url, timeout=10) as r:
                    status = json.loads(r.read())
                break
            except OSError:
                assert proc.poll() is None, "the server exited:\n" + "\n".join(lines) + proc.stdout.read()
                time.sleep(0.5)
        assert "started" in status, status
    finally:
        import os
        import signal
        os.killpg(proc.pid, signal.SIGTERM)
        proc.wait(timeout=30)
