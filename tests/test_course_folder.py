"""Where the instructor's commands find the course, and that they write a release or export whole or not at all.

No kernel runs here (the toy reference of ``grading_toys``): grading an nbgrader class through the CLI
is in ``test_grading.py``, the commands of an installed wheel in ``test_wheel.py``.
"""
from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

import grading_toys as toys
from course_lib import grading
from course_lib.grading import course as course_mod
from course_lib.grading.classroom import map_student_ids
from course_lib.grading.course import CourseNotFoundError, course_folder, staged_output
from course_lib.grading.grader import GradingSetupError

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def course(tmp_path):
    """A course repository: notebooks/00_toy.ipynb with its solutions, and the build files."""
    root = tmp_path / "course"
    toys.write(toys.reference_notebook(), root / "notebooks" / toys.NAME)
    for name in ("pyproject.toml", "Makefile", "LICENSE"):
        shutil.copy2(ROOT / name, root / name)
    return root


@pytest.fixture
def nowhere(tmp_path, monkeypatch):
    """Run as an installed package would: no checkout beside it, from an empty folder."""
    site = tmp_path / "site-packages"
    (site / "course_lib").mkdir(parents=True)
    monkeypatch.setattr(course_mod, "package_dir", lambda: site / "course_lib")
    empty = tmp_path / "empty"
    empty.mkdir()
    monkeypatch.chdir(empty)
    return empty


def test_found_from_the_current_folder_or_a_parent(course, nowhere, monkeypatch):
    (course / "notebooks" / "sub").mkdir()
    for where in (course, course / "notebooks", course / "notebooks" / "sub"):
        monkeypatch.chdir(where)
        found = course_folder()
        assert found.root == course and found.notebooks == course / "notebooks", where
        assert "current folder" in found.found


def test_a_student_release_is_not_a_course_folder(course, nowhere, monkeypatch, tmp_path):
    grading.release(tmp_path / "student" / "notebooks", course / "notebooks")
    assert (tmp_path / "student" / "notebooks" / toys.NAME).is_file()
    monkeypatch.chdir(tmp_path / "student")
    with pytest.raises(CourseNotFoundError, match="no course folder here"):
        course_folder()


def test_no_course_folder_is_one_line_and_exit_2(nowhere, capsys):
    assert grading.main(["release", "OUT"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("error: no course folder here") and "--source DIR" in err
    assert not (nowhere / "OUT").exists()
    assert grading.main(["grade-class", "klass", "-o", "b.csv", "--no-sandbox"]) == 2
    assert "--reference DIR" in capsys.readouterr().err
    assert grading.main(["export-nbgrader", "OUT"]) == 2
    assert capsys.readouterr().err.startswith("error: no course folder here")
    assert list(nowhere.iterdir()) == []


def test_release_with_source_is_a_whole_student_course(course, nowhere, capsys):
    assert grading.main(["release", "OUT", "--source", str(course)]) == 0
    out = nowhere / "OUT"
    for name in ("README.md", "pyproject.toml", "Makefile", "course_lib/__init__.py", f"notebooks/{toys.NAME}"):
        assert (out / name).is_file(), name
    assert "y = 2 * x0" not in (out / "notebooks" / toys.NAME).read_text()
    assert not list((out / "course_lib").rglob("*.ipynb"))
    assert [p.name for p in nowhere.iterdir()] == ["OUT"]                     # no staging folder left


def test_release_without_build_files_or_with_notebooks_in_the_package_fails_whole(course, nowhere, capsys):
    (course / "Makefile").unlink()
    assert grading.main(["release", "OUT", "--source", str(course / "notebooks")]) == 2
    assert "no Makefile" in capsys.readouterr().err
    assert grading.main(["release", "OUT", "--source", str(course / "notebooks"), "--notebooks-only"]) == 0
    assert [p.name for p in (nowhere / "OUT").iterdir()] == [toys.NAME]
    shutil.copy2(ROOT / "Makefile", course / "Makefile")
    (course / "course_lib").mkdir()
    (course / "course_lib" / "__init__.py").write_text("")
    toys.write(toys.reference_notebook(), course / "course_lib" / "data" / "leak.ipynb")
    assert grading.main(["release", "OUT2", "--source", str(course)]) == 2
    assert "holds notebooks (data/leak.ipynb)" in capsys.readouterr().err
    assert not (nowhere / "OUT2").exists() and sorted(p.name for p in nowhere.iterdir()) == ["OUT"]


def test_a_release_that_fails_midway_leaves_nothing(course, nowhere, monkeypatch, capsys):
    toys.write(toys.reference_notebook(), course / "notebooks" / "01_toy.ipynb")
    calls = []

    def flaky(ref):
        calls.append(ref.name)
        if len(calls) == 2:
            raise OSError("disk full (test)")
        return ref.nb

    monkeypatch.setattr(grading, "release_notebook", flaky)
    assert grading.main(["release", "OUT", "--source", str(course)]) == 2
    assert "disk full" in capsys.readouterr().err and len(calls) == 2
    assert list(nowhere.iterdir()) == []
    (nowhere / "OUT" / ".git").mkdir(parents=True)                      # a student repository, kept
    (nowhere / "OUT" / "notebooks").mkdir()
    (nowhere / "OUT" / "notebooks" / "stale.txt").write_text("old")
    calls.clear()
    assert grading.main(["release", "OUT", "--source", str(course), "--force"]) == 2
    assert (nowhere / "OUT" / "notebooks" / "stale.txt").read_text() == "old"   # untouched
    monkeypatch.undo()
    monkeypatch.chdir(nowhere)
    assert grading.main(["release", "OUT", "--source", str(course), "--force"]) == 0
    assert (nowhere / "OUT" / ".git").is_dir()
    assert sorted(p.name for p in (nowhere / "OUT" / "notebooks").iterdir()) == [toys.NAME, "01_toy.ipynb"]
    assert sorted(p.name for p in nowhere.iterdir()) == ["OUT"]


def test_staged_output_merges_and_replaces_whole_folders(tmp_path):
    out = tmp_path / "out"
    (out / "keep").mkdir(parents=True)
    (out / "keep" / "a.txt").write_text("kept")
    (out / "whole").mkdir()
    (out / "whole" / "old.txt").write_text("gone")
    with staged_output(out, whole=["whole"]) as stage:
        (stage / "keep").mkdir()
        (stage / "keep" / "b.txt").write_text("new")
        (stage / "whole").mkdir()
        (stage / "whole" / "new.txt").write_text("new")
    assert sorted(p.name for p in (out / "keep").iterdir()) == ["a.txt", "b.txt"]
    assert [p.name for p in (out / "whole").iterdir()] == ["new.txt"]
    with pytest.raises(RuntimeError):
        with staged_output(out, whole=["whole"]) as stage:
            (stage / "whole").mkdir()
            raise RuntimeError("failed while building")
    assert [p.name for p in (out / "whole").iterdir()] == ["new.txt"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_student_id_map_and_prefix(tmp_path):
    names = ["jupyter-alice", "jupyter-bob", "carol", "jupyter-"]
    ids = map_student_ids(names, strip_prefix="jupyter-")
    assert ids == {"jupyter-alice": "alice", "jupyter-bob": "bob", "carol": "carol", "jupyter-": "jupyter-"}
    m = tmp_path / "ids.csv"
    m.write_text("nbgrader_id,student_id\njupyter-bob,s002\n")
    assert map_student_ids(names, m, "jupyter-")["jupyter-bob"] == "s002"
    assert map_student_ids(names, m)["jupyter-alice"] == "jupyter-alice"
    m.write_text("nbgrader_id,student_id\njupyter-bob,alice\njupyter-bob,x\ncarol,\n")
    with pytest.raises(GradingSetupError) as info:
        map_student_ids(names, m, "jupyter-")
    msg = str(info.value)
    assert "ids.csv line 3: a second row for nbgrader_id 'jupyter-bob'" in msg
    assert "ids.csv line 4: empty student_id" in msg
    assert "'jupyter-alice', 'jupyter-bob' would all be student 'alice'" in msg
    m.write_text("id,student\na,b\n")
    with pytest.raises(GradingSetupError, match="must name the columns nbgrader_id, student_id"):
        map_student_ids(names, m)


def test_the_checkout_is_the_fallback():
    """Run from this repository, the course folder is the checkout's (the tests rely on it)."""
    found = course_folder()
    assert found.notebooks.is_dir() and any(found.notebooks.glob("0*_*.ipynb"))
    assert json.loads(next(found.notebooks.glob("01_*.ipynb")).read_text())["cells"]
