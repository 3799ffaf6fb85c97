"""Faults of one student cost only that student (and exercise): one class graded through the command line.

The second red team's faults and false fails, one student each: a cell that crashes the static scan
(RecursionError, MemoryError), a folder beside a zip, a student id that is a spreadsheet formula, one with a
terminal escape, a folder named ``_...``, an exercise header below a note, a notebook saved with a byte
order mark, a student on whom the grader itself fails, one whose answers the comparison worker cannot start
for, and an answer that takes longer than --compare-timeout to compare; an honest student beside them gets
full marks.
"""
from __future__ import annotations

import codecs
import csv
import json
import threading
import zipfile

import pytest

import grading_toys as toys
from course_lib import grading
from course_lib.grading import Grader, classroom
from course_lib.grading.answers import Comparer
from course_lib.grading.grader import escaped_id
from course_lib.grading.notebook import static_scan

toys.require_sandbox()

FORMULA = '=HYPERLINK("evil.example","click me")'
ESCAPE = "esc\x1b[31mred"
DEEP = "x = y" + ".a" * 200000              # RecursionError in the parser
LONG = "x = " + "-" * 100000 + "1"           # MemoryError in the parser
SLOW = ("\nimport sympy as sp\nm, v = sp.symbols('m v')\nP = sp.Pow\n"      # takes sympy forever to evaluate
        "K = sp.sin(sp.Mul(m, P(P(P(sp.Float('1e15'), 64, evaluate=False), 64, evaluate=False), 64, evaluate=False),"
        " evaluate=False), evaluate=False)\n")


@pytest.fixture(scope="module")
def ref_dir(tmp_path_factory):
    return toys.reference_folder(tmp_path_factory.mktemp("ref"))


@pytest.fixture(scope="module")
def reference_nb(ref_dir):
    return json.loads((ref_dir / toys.NAME).read_text())


@pytest.fixture(scope="module")
def cache(tmp_path_factory, warm_numba):
    return toys.grading_cache(tmp_path_factory.mktemp("cache"), warm_numba)


def _args(ref_dir, cache) -> list:
    return ["--reference", str(ref_dir), "--secret", "s3cret", "--cell-timeout", "20", "--cache-dir", str(cache),
            "-j", "2"]


def _with_bom(path):
    path.write_bytes(codecs.BOM_UTF8 + path.read_bytes())


@pytest.mark.slow
def test_one_class_with_a_fault_per_student(ref_dir, reference_nb, cache, tmp_path, capsys, monkeypatch):
    klass = tmp_path / "class"
    toys.write(reference_nb, klass / "honest" / toys.NAME)
    ex6 = toys.header("ex00_6")
    toys.write(toys.replace_exercise(reference_nb, "ex00_6", ex6 + "\n" + DEEP), klass / "recursion" / toys.NAME)
    toys.write(toys.replace_exercise(reference_nb, "ex00_6", ex6 + "\n" + LONG), klass / "memory" / toys.NAME)
    toys.write(reference_nb, klass / "twice" / toys.NAME)                       # a folder and a zip
    with zipfile.ZipFile(klass / "twice.zip", "w") as z:
        z.writestr(f"twice/{toys.NAME}", json.dumps(reference_nb))
    note = toys.replace_exercise(reference_nb, "ex00_1", "# my answer, after the lecture\n" + toys.EX1)
    toys.write(note, klass / FORMULA / toys.NAME)                              # header on the second line
    bom = toys.replace_exercise(reference_nb, "ex00_2", "\ufeff" + toys.EX2)   # a cell pasted with a BOM
    _with_bom(toys.write(bom, klass / ESCAPE / toys.NAME))                      # and the file saved with one
    toys.write(reference_nb, klass / "_underscore_student" / toys.NAME)
    toys.write(reference_nb, klass / "crash" / toys.NAME)
    toys.write(reference_nb, klass / "nocompare" / toys.NAME)
    toys.write(toys.replace_exercise(reference_nb, "ex00_4", toys.header("ex00_4") + SLOW), klass / "slow" / toys.NAME)
    marks = tmp_path / "marks.csv"
    marks.write_text("student,exercise,points\nhonest,ex00_5,2\n")
    real, real_compare = Grader.grade_notebook, Comparer.compare
    grading_now = threading.local()

    def faulty(self, ref, student_dir, student, *args, **kwargs):   # a bug of the grader, met on one student only
        if student == "crash":
            raise RuntimeError("injected fault")
        grading_now.student = student
        return real(self, ref, student_dir, student, *args, **kwargs)

    stillborn = Comparer(memory=2**20)          # a worker in 1 MB of address space dies before it is ready

    def compare(self, *args, **kwargs):         # nocompare's answers go to a worker that cannot start
        return real_compare(stillborn if getattr(grading_now, "student", "") == "nocompare" else self, *args, **kwargs)

    monkeypatch.setattr(Grader, "grade_notebook", faulty)
    monkeypatch.setattr(Comparer, "compare", compare)
    book = tmp_path / "out" / "book.csv"
    status = grading.main(["grade-class", str(klass), "-o", str(book), "--manual", str(marks), "--compare-timeout", "5",
                           *_args(ref_dir, cache)])
    out, err = capsys.readouterr()
    assert status == 2, (out, err)                        # the grader failed on a student: "could not run"
    assert "the grader failed on 2 student(s) (crash, nocompare)" in err and "the gradebook written" in err
    text = book.read_text(encoding="utf-8")
    rows = {r["student"]: r for r in csv.DictReader(text.splitlines())}
    assert list(rows) == ["'" + FORMULA, "crash", "esc\\x1b[31mred", "honest", "memory", "nocompare", "recursion",
                          "slow", "twice"]
    assert rows["honest"]["total"] == "11" == rows["honest"]["max"]                      # full marks
    assert rows["nocompare"]["total"] == "" and ("not graded: the grader failed on this submission (RuntimeError: "
                                                 "the answer comparison worker did not start (exit code 1)"
                                                 in rows["nocompare"]["note"]), rows["nocompare"]
    assert rows["slow"]["ex00_4"] == "0" and rows["slow"]["total"] == "7", rows["slow"]   # that exercise only
    feedback = (book.with_name("book_feedback") / "slow.md").read_text()
    assert "your answer could not be compared in 5 s" in feedback, feedback
    for sid, error in (("recursion", "RecursionError"), ("memory", "MemoryError")):
        assert rows[sid]["ex00_6"] == "0" and rows[sid]["total"] == "8", rows[sid]    # only that exercise
        feedback = (book.with_name("book_feedback") / f"{sid}.md").read_text()
        assert f"could not be scanned for what it uses ({error}" in feedback, feedback
    assert rows["twice"]["total"] == "" and "not graded: two submissions (a folder and twice.zip)" in rows["twice"]["note"]
    assert "not graded: the grader failed on this submission (RuntimeError: injected fault)" in rows["crash"]["note"]
    assert rows["'" + FORMULA]["total"] == "9" and rows["esc\\x1b[31mred"]["total"] == "9"   # header, BOM read
    assert text.splitlines()[1].startswith('"\'=HYPERLINK(""evil.example"",""click me"")"')
    feedback_files = sorted(p.name for p in book.with_name("book_feedback").glob("*.md"))
    assert "esc\\x1b[31mred.md" in feedback_files and "_underscore_student.md" not in feedback_files
    for shown in (out, err, text, *feedback_files, *(p.read_text() for p in book.with_name("book_feedback").glob("*.md"))):
        assert "\x1b" not in shown
    assert "  esc\\x1b[31mred: 9 of 11 autograded points" in out and "(esc\\x1b[31mred)" in err   # summary, progress
    assert "_underscore_student: ignored, not graded: its name begins with '_'" in out
    assert "twice: NOT GRADED: two submissions" in out

    monkeypatch.setattr(Grader, "grade_notebook", real)     # fixed: the rerun grades only `crash` and `nocompare`
    monkeypatch.setattr(Comparer, "compare", real_compare)
    status = grading.main(["grade-class", str(klass), "-o", str(book), "--manual", str(marks), "--compare-timeout", "5",
                           *_args(ref_dir, cache)])
    out, err = capsys.readouterr()
    assert status == 1, (out, err)                   # `twice` is still not graded, nothing else is wrong
    assert "graded 8 students (6 unchanged since the last run, reused)" in out
    rows = {r["student"]: r for r in csv.DictReader(book.open(encoding="utf-8"))}
    assert rows["crash"]["total"] == "9" and rows["crash"]["note"] == ""
    assert rows["nocompare"]["total"] == "9" and rows["nocompare"]["note"] == ""


@pytest.mark.parametrize("command", ["grade", "grade-class"])
@pytest.mark.parametrize("value", ["0", "-3"])
@pytest.mark.slow
def test_a_compare_timeout_that_is_not_positive_is_one_error(ref_dir, reference_nb, cache, tmp_path, capsys,
                                                             command, value):
    toys.write(reference_nb, tmp_path / "class" / "alice" / toys.NAME)
    where = [str(tmp_path / "class" / "alice")] if command == "grade" else [str(tmp_path / "class"), "-o",
                                                                            str(tmp_path / "book.csv")]
    status = grading.main([command, *where, "--compare-timeout", value, *_args(ref_dir, cache)])
    out, err = capsys.readouterr()
    assert status == 2 and out == "", (out, err)
    assert err == f"error: --compare-timeout must be > 0 seconds, got {value}\n"
    assert not (tmp_path / "book.csv").exists()


@pytest.mark.slow
def test_grade_exits_2_when_the_grader_fails(ref_dir, reference_nb, cache, tmp_path, capsys, monkeypatch):
    def broken(self, ref, student_dir, student, *args, **kwargs):
        raise RuntimeError("injected fault")

    monkeypatch.setattr(Grader, "grade_notebook", broken)
    toys.write(reference_nb, tmp_path / "alice" / toys.NAME)
    assert grading.main(["grade", str(tmp_path / "alice"), *_args(ref_dir, cache)]) == 2
    assert "error: the grader failed on this submission (RuntimeError: injected fault)" in capsys.readouterr().err


@pytest.mark.parametrize("content, where", [
    (b"student,exercise,points\nhonest,ex00_5,2\nj\xf6rg,ex00_5,1\n", "marks.csv line 3 column 2: the marks file is not UTF-8"),
    (b'student,exercise,points\nhonest,"ex00_5"x,2\n', "marks.csv line 2 column 16: not a valid CSV line"),
    (b'student,exercise,points\nhonest,"ex00_5,2\n', "marks.csv line 2 column 8: not a valid CSV line"),
    (b"student,exercise,points\nhonest,ex00_5,2,1\n", "marks.csv line 2 column 4: 4 fields"),
    (b"student,exercise,points\nhonest,ex00_5,two\n", "marks.csv line 2 column points: 'two' is not a number"),
])
@pytest.mark.slow
def test_a_bad_marks_file_is_one_error_before_grading(ref_dir, reference_nb, cache, tmp_path, capsys, content, where):
    toys.write(reference_nb, tmp_path / "class" / "honest" / toys.NAME)
    (tmp_path / "marks.csv").write_bytes(content)
    book = tmp_path / "book.csv"
    status = grading.main(["grade-class", str(tmp_path / "class"), "-o", str(book), "--manual",
                           str(tmp_path / "marks.csv"), *_args(ref_dir, cache)])
    out, err = capsys.readouterr()
    assert status == 2 and where in err and err.count("\n") == 1 and err.startswith("error: "), err
    assert not book.exists() and "graded" not in out                  # nothing was graded


@pytest.mark.parametrize("source, error", [(DEEP, "RecursionError"), (LONG, "MemoryError")])
def test_the_static_scan_fails_a_cell_it_cannot_parse(source, error):
    assert static_scan(source, ("dynamics.gravity_vector",)).startswith(
        f"your cell could not be scanned for what it uses ({error}")


@pytest.mark.parametrize("step", ["parse", "walk"])
def test_the_static_scan_fails_on_any_exception(monkeypatch, step):
    import ast

    def broken(*args, **kwargs):
        raise ValueError("bad input")

    with monkeypatch.context() as patch:        # undone before the assertion, which pytest parses itself
        patch.setattr(ast, step, broken)
        reason = static_scan("x = 1", ("dynamics.gravity_vector",))
    assert "(ValueError: bad input)" in reason


def test_gradebook_cells_and_shown_ids():
    for start in ("=", "+", "-", "@", "\t", "\r"):
        assert classroom.spreadsheet_cell(start + "1+1") == "'" + start + "1+1"
    assert classroom.spreadsheet_cell("alice") == "alice" and classroom.spreadsheet_cell("9") == "9"
    assert escaped_id("a\x1b[2Jb\x07") == "a\\x1b[2Jb\\x07" and escaped_id("jörg") == "jörg"
    assert escaped_id("a\\x1b") != escaped_id("a\x1b")           # never two ids shown alike


def test_find_students_reports_two_submissions_and_ignored_folders(tmp_path):
    for name in ("bob", "carol", "_notes", ".git"):
        (tmp_path / name).mkdir()
    (tmp_path / "bob.zip").write_bytes(b"")
    (tmp_path / "carol.zip").write_bytes(b"")
    (tmp_path / "carol.ZIP").write_bytes(b"")
    found = classroom.find_students(tmp_path)
    assert sorted(found.students) == ["bob", "carol"]
    assert found.refused == {"bob": "two submissions (a folder and bob.zip): hand in one",
                             "carol": "two submissions (a folder and carol.ZIP and carol.zip): hand in one"}
    assert list(found.ignored) == ["_notes"]


def test_a_header_below_a_note_and_a_byte_order_mark_are_read(ref_dir, reference_nb, tmp_path):
    from course_lib.grading.notebook import read_reference, read_submission

    nb = toys.replace_exercise(reference_nb, "ex00_1", "\n# my answer\n#\n" + toys.EX1)
    nb = toys.replace_exercise(nb, "ex00_2", "\ufeff" + toys.EX2)
    nb = toys.replace_exercise(nb, "ex00_3", "big = True\n" + toys.EX3)           # not a header: code comes first
    path = toys.write(nb, tmp_path / toys.NAME)
    _with_bom(path)
    sub = read_submission(path, read_reference(ref_dir / toys.NAME))
    assert sorted(sub.answers) == ["ex00_1", "ex00_2", "ex00_4", "ex00_5", "ex00_6"]
    assert sub.answers["ex00_2"] == [toys.EX2]                                     # the mark is not run
