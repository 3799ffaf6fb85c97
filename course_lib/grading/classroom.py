"""Grade a whole class: one folder (or zip) per student, in parallel, into a gradebook and feedback files.

Two layouts of the class folder are read: the course's own, one folder (or zip) per student holding the
notebooks (or a ``notebooks/`` folder), and nbgrader's, ``submitted/<student>/<assignment>/<assignment>.ipynb``
(the assignment being the notebook's name without ``.ipynb``, as ``export-nbgrader`` makes them).  A
student's id is its folder's name, optionally mapped (:func:`map_student_ids`).
"""
from __future__ import annotations

import csv
import hashlib
import json
import shutil
import stat
import sys
import tempfile
import threading
import zipfile
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath

from .grader import Grader, GradingSetupError, StudentReport, escaped_id, printable
from .lifetime import run_folder

__all__ = ["ClassResult", "ClassFolder", "grade_class", "read_manual_marks", "safe_extract", "find_students",
           "spreadsheet_cell", "summary_path",
           "map_student_ids", "LAYOUTS"]

#: The layouts of a class folder: ``auto`` reads each student's folder in the layout its shape shows.
LAYOUTS = ("auto", "folders", "nbgrader")

_MAX_ZIP_BYTES = 200 * 2**20
_MAX_ZIP_FILES = 2000


def safe_extract(zip_path, target) -> Path:
    """Extract a student's zip into ``target`` after checking every member's path.

    Refuses absolute paths, ``..`` components, symbolic links, and archives over 200 MB or 2000 files
    (GradingSetupError naming the zip and the member).  If the archive holds a single top folder, that
    folder is returned; otherwise ``target``.
    """
    zip_path, target = Path(zip_path), Path(target)
    try:
        zf = zipfile.ZipFile(zip_path)
    except (zipfile.BadZipFile, OSError) as exc:
        raise ValueError(f"{zip_path.name}: not a readable zip file ({exc})") from None
    with zf:
        infos = zf.infolist()
        if len(infos) > _MAX_ZIP_FILES:
            raise ValueError(f"{zip_path.name}: {len(infos)} members, more than {_MAX_ZIP_FILES}")
        if sum(i.file_size for i in infos) > _MAX_ZIP_BYTES:
            raise ValueError(f"{zip_path.name}: unpacks to more than {_MAX_ZIP_BYTES // 2**20} MB")
        for info in infos:
            name = info.filename
            parts = PurePosixPath(name.replace("\\", "/")).parts
            if name.startswith(("/", "\\")) or (parts and ":" in parts[0]) or ".." in parts:
                raise ValueError(f"{zip_path.name}: unsafe member path {name!r} (absolute or with '..')")
            mode = info.external_attr >> 16
            if stat.S_ISLNK(mode):
                raise ValueError(f"{zip_path.name}: member {name!r} is a symbolic link")
        target.mkdir(parents=True, exist_ok=True)
        for info in infos:
            if info.is_dir():
                continue
            dest = target.joinpath(*PurePosixPath(info.filename.replace("\\", "/")).parts)
            dest.parent.mkdir(parents=True, exist_ok=True)
            with zf.open(info) as src, open(dest, "wb") as out:
                shutil.copyfileobj(src, out)
    tops = [p for p in target.iterdir() if not p.name.startswith(("__MACOSX", "."))]
    if len(tops) == 1 and tops[0].is_dir() and not list(target.glob("*.ipynb")):
        return tops[0]
    return target


@dataclass
class ClassFolder:
    """What a class folder holds: the students' submissions, those refused, and the folders left out."""

    students: dict                  # folder name (or zip stem) -> the folder or zip
    refused: dict                   # folder name -> why it is not graded (also in ``students``)
    ignored: dict                   # a name of the class folder that is not a student's -> why


def find_students(class_dir) -> ClassFolder:
    """Every subfolder and every ``.zip`` of ``class_dir``, the folder name (the zip's stem) being the student.

    A student with a folder and a zip (or two zips) is refused ("two submissions"); a folder whose name
    begins with ``_`` is listed as ignored with the reason, a hidden one (``.git``) is skipped.
    """
    class_dir = Path(class_dir)
    if not class_dir.is_dir():
        raise GradingSetupError(f"class folder {str(class_dir)!r} does not exist")
    students, refused, ignored, kinds = {}, {}, {}, {}
    for p in sorted(class_dir.iterdir()):
        if p.name.startswith("."):
            continue
        if p.name.startswith("_"):
            ignored[p.name] = ("its name begins with '_', which marks a folder that is not a student's "
                               "(__MACOSX, a gradebook's files): rename it to grade it")
            continue
        if p.is_symlink() or p.is_dir():
            name, kind = p.name, "a folder"   # a link is refused when graded: it is nobody's own work
        elif p.suffix.lower() == ".zip":
            name, kind = p.stem, p.name
        else:
            continue
        if name in students:
            kinds[name].append(kind)
            refused[name] = f"two submissions ({' and '.join(kinds[name])}): hand in one"
            continue
        students[name], kinds[name] = p, [kind]
    if not students:
        raise GradingSetupError(f"no student folders or zips in {str(class_dir)!r}"
                                + (f" (ignored: {', '.join(map(escaped_id, ignored))})" if ignored else ""))
    return ClassFolder(students=students, refused=refused, ignored=ignored)


#: The first characters by which a spreadsheet reads a cell as a formula (OWASP's CSV injection list).
_FORMULA_START = ("=", "+", "-", "@", "\t", "\r")


def spreadsheet_cell(value) -> str:
    """A gradebook cell as a spreadsheet shows it as text: a student's text that begins with ``=``, ``+``,
    ``-``, ``@``, a tab or a carriage return is prefixed with ``'`` (never the grader's own numbers)."""
    text = str(value)
    return "'" + text if text.startswith(_FORMULA_START) else text


def _read_csv(path: Path, what: str, columns) -> list:
    """The rows of a CSV file (UTF-8, a byte order mark allowed) as (line, {column: text}) pairs.

    GradingSetupError naming the file, line and column of the first byte that is not UTF-8, of a
    malformed line (a stray quote), of a row with more fields than the header, and the header when it
    lacks one of ``columns``.
    """
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise GradingSetupError(f"{path}: cannot read the {what}: {exc}") from None
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        start = exc.start
        line = raw.count(b"\n", 0, start) + 1
        column = start - (raw.rfind(b"\n", 0, start) + 1) + 1
        raise GradingSetupError(f"{path} line {line} column {column}: the {what} is not UTF-8 text (byte "
                                f"0x{raw[start]:02x}); save it as UTF-8 CSV") from None
    reader = csv.reader(text.splitlines(), strict=True)
    rows = []
    try:
        header = [f.strip() for f in next(reader, [])]
        missing = [c for c in columns if c not in header]
        if missing:
            raise GradingSetupError(f"{path} line 1: the header must name the columns {', '.join(columns)} "
                                    f"(it has {', '.join(header) or 'none'})")
        for fields in reader:
            line = reader.line_num
            if not any(f.strip() for f in fields):
                continue
            if len(fields) > len(header):
                raise GradingSetupError(f"{path} line {line} column {len(header) + 1}: {len(fields)} fields, "
                                        f"but the header names {len(header)}")
            rows.append((line, {h: (fields[k].strip() if k < len(fields) else "") for k, h in enumerate(header)}))
    except csv.Error as exc:
        quote = _quote_error_column("\n".join(text.splitlines()[:max(reader.line_num, 1)]))
        where = f"line {quote[0]} column {quote[1]}" if quote else f"line {reader.line_num}"
        raise GradingSetupError(f"{path} {where}: not a valid CSV line ({exc}); a field with a quote or a comma "
                                "is written in double quotes, a quote in it doubled") from None
    return rows


def _quote_error_column(text: str):
    """(line, column) of the first misplaced double quote of CSV ``text`` (a character after a closing
    quote that is not a comma, or an opening quote never closed), or None."""
    line, column, quoted, opened, at_start, k = 1, 0, False, None, True, 0
    while k < len(text):
        ch, nxt = text[k], text[k + 1:k + 2]
        column += 1
        if quoted and ch == '"' and nxt == '"':          # a doubled quote inside a quoted field
            k, column = k + 2, column + 1
            continue
        if quoted and ch == '"':
            quoted = False
            if nxt not in ("", ",", "\n"):
                return line, column + 1
        elif not quoted and ch == '"' and at_start:
            quoted, opened = True, (line, column)
        if ch == "\n":
            line, column = line + 1, 0
        at_start = not quoted and ch in ",\n"
        k += 1
    return opened if quoted else None


def map_student_ids(names, map_file=None, strip_prefix: str | None = None) -> dict:
    """Folder name -> student id of the gradebook.

    A folder named in ``map_file`` (a CSV with the columns ``nbgrader_id, student_id``) gets the id the
    file gives it; any other folder its name, less ``strip_prefix`` if it starts with it (``jupyter-``:
    The Littlest JupyterHub's unix users are ``jupyter-<name>``).  GradingSetupError naming the file,
    line and value for a bad map, and when two folders would get the same id.
    """
    mapping, problems = {}, []
    if map_file is not None:
        path = Path(map_file)
        for line, row in _read_csv(path, "student-id map", ("nbgrader_id", "student_id")):
            folder, sid = row["nbgrader_id"], row["student_id"]
            where = f"{path.name} line {line}"
            if not folder or not sid:
                problems.append(f"{where}: empty {'nbgrader_id' if not folder else 'student_id'}")
            elif folder in mapping:
                problems.append(f"{where}: a second row for nbgrader_id {folder!r}")
            elif sid.startswith((".", "_")) or "/" in sid or "\\" in sid:
                problems.append(f"{where}: student_id {sid!r} cannot name a feedback file")
            else:
                mapping[folder] = sid
    ids = {}
    for name in names:
        if name in mapping:
            ids[name] = mapping[name]
        elif strip_prefix and name.startswith(strip_prefix) and len(name) > len(strip_prefix):
            ids[name] = name[len(strip_prefix):]
        else:
            ids[name] = name
    by_id: dict = {}
    for name, sid in ids.items():
        by_id.setdefault(sid, []).append(name)
    problems += [f"folders {', '.join(map(repr, folders))} would all be student {sid!r}"
                 for sid, folders in by_id.items() if len(folders) > 1]
    if problems:
        raise GradingSetupError("student ids: " + "; ".join(problems))
    return ids


def _nbgrader_root(class_dir: Path, layout: str) -> Path:
    """nbgrader's ``submitted/`` when ``class_dir`` is an nbgrader course root, else ``class_dir``."""
    sub = class_dir / "submitted"
    if layout != "folders" and sub.is_dir() and (layout == "nbgrader" or (class_dir / "nbgrader_config.py").is_file()):
        return sub
    return class_dir


def _is_nbgrader_submission(folder: Path, references) -> bool:
    """A student's folder of nbgrader's shape: no notebook of its own, an assignment folder holding one."""
    if folder.is_symlink() or not folder.is_dir() or any(folder.glob("*.ipynb")) or \
            any((folder / "notebooks").glob("*.ipynb")):
        return False
    return any(any((folder / Path(r.name).stem).glob("*.ipynb")) for r in references)


def _gather_nbgrader(src: Path, references, target: Path) -> list:
    """Copy nbgrader's ``src/<assignment>/<assignment>.ipynb`` (and the assignment's other files) flat
    into ``target``; returns the notebooks of ``src`` that match no reference, as ``assignment/name``."""
    target.mkdir(parents=True)
    names = {r.name for r in references}
    for ref in references:
        folder = src / Path(ref.name).stem
        if folder.is_symlink() or not folder.is_dir():
            continue
        for p in sorted(folder.iterdir()):
            if p.suffix != ".ipynb" or p.name == ref.name:     # a link is copied as a link: the grader refuses it
                if p.is_dir() and not p.is_symlink():
                    shutil.copytree(p, target / p.name, symlinks=True, dirs_exist_ok=True)
                else:
                    shutil.copy2(p, target / p.name, follow_symlinks=False)
    return sorted(str(p.relative_to(src)) for p in src.glob("*/*.ipynb")
                  if p.name not in names or p.parent.name != p.stem)


def _unmatched_reason(report: StudentReport, references) -> str:
    names = [r.name for r in references]
    expected = ", ".join(names[:3]) + (f", ... ({len(names)} notebooks)" if len(names) > 3 else "")
    found = ", ".join(report.ignored[:5]) + (" ..." if len(report.ignored) > 5 else "") if report.ignored else "none"
    return f"no notebook matched the reference (expected {expected}; found {found})"


def _digest(path: Path) -> str:
    h = hashlib.sha256()
    if path.is_symlink():
        return "symlink:" + str(path)
    files = [path] if path.is_file() else sorted(p for p in path.rglob("*") if p.is_file() and not p.is_symlink())
    for p in files:
        h.update(str(p.relative_to(path) if path.is_dir() else p.name).encode())
        h.update(p.read_bytes())
    return h.hexdigest()


def read_manual_marks(path, students, exercises: dict) -> dict:
    """Read ``student, exercise, points`` rows; every problem of the file in one GradingSetupError."""
    path = Path(path)
    shown = {form: s for s in students for form in (escaped_id(s), spreadsheet_cell(escaped_id(s)))}
    marks, problems = {}, []
    for line, row in _read_csv(path, "marks file", ("student", "exercise", "points")):
        s, e, p = row["student"], row["exercise"], row["points"]
        where = f"{path.name} line {line}"
        s = s if s in students else shown.get(s, s)
        if s not in students:
            problems.append(f"{where}: unknown student {s!r}")
            continue
        ex = exercises.get(e)
        if ex is None:
            problems.append(f"{where}: unknown exercise {e!r}")
            continue
        if not ex.manual:
            problems.append(f"{where}: {e} is autograded ({ex.kind}); only written answers take manual marks")
            continue
        try:
            value = float(p)
        except ValueError:
            problems.append(f"{where} column points: {p!r} is not a number")
            continue
        if not 0 <= value <= ex.points:
            problems.append(f"{where}: points {value:g} outside 0..{ex.points:g} for {e}")
            continue
        if (s, e) in marks:
            problems.append(f"{where}: a second mark for {s}, {e}")
            continue
        marks[(s, e)] = value
    if problems:
        raise GradingSetupError("manual marks: " + "; ".join(problems))
    return marks


@dataclass
class ClassResult:
    reports: dict                   # student id -> StudentReport
    gradebook: Path
    feedback_dir: Path
    reused: list                    # student ids whose earlier report was reused
    failed: dict                    # student id -> why the submission could not be graded at all
    unmatched: dict = field(default_factory=dict)   # student id -> why none of its notebooks matched
    crashed: dict = field(default_factory=dict)     # student id -> the grader's own failure on it (also in failed)
    ignored: dict = field(default_factory=dict)     # a name of the class folder that is not a student's -> why
    ids: dict = field(default_factory=dict)         # folder name -> student id
    nbgrader_layout: list = field(default_factory=list)  # student ids read in nbgrader's layout
    class_dir: Path | None = None   # the folder the students were read from
    notes: list = field(default_factory=list)       # what the grader said once about this machine (Grader.notes)

    @property
    def nothing_matched(self) -> bool:
        """No student's submission matched the reference (a wrong folder, layout or reference)."""
        return not any(rep.matched for rep in self.reports.values())


class _Progress:
    def __init__(self, total: int, stream=None):
        self.total, self.done, self.stream = total, 0, stream or sys.stderr
        self.lock = threading.Lock()
        self.tty = hasattr(self.stream, "isatty") and self.stream.isatty()

    def step(self, label: str) -> None:
        with self.lock:
            self.done += 1
            width = 30
            filled = int(width * self.done / max(self.total, 1))
            bar = "#" * filled + "." * (width - filled)
            line = f"[{bar}] {self.done}/{self.total} students graded ({escaped_id(label)})"
            if self.tty:
                self.stream.write("\r" + line + ("\n" if self.done == self.total else ""))
            else:
                self.stream.write(line + "\n")
            self.stream.flush()


def grade_class(class_dir, gradebook, *, reference_dir, jobs: int | None = None, feedback_dir=None, only=None,
                force: bool = False, manual=None, layout: str = "auto", student_ids=None, strip_prefix=None,
                progress_stream=None, **grader_kwargs) -> ClassResult:
    """Grade every student of ``class_dir``; write the gradebook CSV and one feedback file per student.

    ``layout``: ``folders`` (one folder or zip per student holding the notebooks), ``nbgrader``
    (``class_dir`` is nbgrader's ``submitted/``, or its course root), or ``auto`` (each folder read in
    the layout its shape shows; a course root with ``nbgrader_config.py`` and ``submitted/`` is read as
    nbgrader's).  ``student_ids``, ``strip_prefix``: see :func:`map_student_ids`.  A student none of
    whose notebooks matches the reference is graded zero and listed in ``unmatched`` with the reason.
    """
    import os

    if layout not in LAYOUTS:
        raise GradingSetupError(f"layout {layout!r}: choose from {', '.join(LAYOUTS)}")
    class_dir = _nbgrader_root(Path(class_dir), layout)
    found = find_students(class_dir)
    jobs = max(1, jobs or os.cpu_count() or 1)
    grader = Grader(reference_dir, only=only, jobs=1, **grader_kwargs)
    ids = map_student_ids(found.students, student_ids, strip_prefix)
    students = {ids[name]: src for name, src in found.students.items()}
    failed = {ids[name]: why for name, why in found.refused.items()}       # not graded, with the reason
    exercises = {e.id: e for r in grader.references for e in r.exercises.values()}
    marks = read_manual_marks(manual, students, exercises) if manual else {}
    gradebook = Path(gradebook)
    feedback_dir = Path(feedback_dir) if feedback_dir else gradebook.with_name(gradebook.stem + "_feedback")
    state_dir = feedback_dir / ".state"
    state_dir.mkdir(parents=True, exist_ok=True)
    ref_digest = hashlib.sha256(b"".join(r.path.read_bytes() for r in grader.references)).hexdigest()
    reports, reused, todo = {}, [], {}
    for sid, src in students.items():
        if sid in failed:
            continue
        state = state_dir / f"{sid}.json"
        try:
            digest = _digest(src)
        except OSError as exc:
            failed[sid] = f"cannot be read ({exc})"
            continue
        sig = hashlib.sha256(f"{digest}:{ref_digest}:{grader.secret}:{grader.fingerprint}".encode()).hexdigest()
        if not force and state.exists():
            try:
                data = json.loads(state.read_text())
                if data.get("signature") == sig:
                    reports[sid] = StudentReport.from_json(data["report"])
                    reused.append(sid)
                    continue
            except (ValueError, KeyError, TypeError):
                pass
        todo[sid] = (src, sig)
    nbgrader_shaped = [sid for sid, src in students.items()
                       if (layout == "nbgrader" and src.is_dir() and not src.is_symlink())
                       or (layout == "auto" and _is_nbgrader_submission(src, grader.references))]
    crashed = {}
    with tempfile.TemporaryDirectory(prefix="course-class-nbgrader-", dir=run_folder()) as gathered:
        views = {}                       # a student in nbgrader's layout: the notebooks gathered flat
        for sid in nbgrader_shaped:
            if sid in todo:
                folder = Path(gathered) / sid
                try:
                    views[sid] = (folder, _gather_nbgrader(students[sid], grader.references, folder))
                except OSError as exc:
                    failed[sid] = f"cannot be read ({exc})"
                    del todo[sid]
        if todo:
            grader.jobs = jobs               # the trusted runs of the reference notebooks, in parallel
            try:
                grader.prepare([(sid, views[sid][0] if sid in views else
                                 (src if src.is_dir() and not src.is_symlink() else None))
                                for sid, (src, _) in todo.items()])
            finally:
                grader.jobs = 1              # then one notebook at a time per student, students in parallel
            progress = _Progress(len(todo), progress_stream)

            def one(sid):
                src, sig = todo[sid]
                with tempfile.TemporaryDirectory(prefix="course-class-", dir=run_folder()) as tmp:
                    if sid in views:
                        folder, others = views[sid]
                        report = grader.grade(folder, sid, prepared=True, allow_empty=True)
                        report.ignored += others
                    else:
                        folder = src
                        if src.is_symlink():
                            raise ValueError(f"{src.name} is a symbolic link, not a student's folder")
                        if src.is_file():
                            try:
                                folder = safe_extract(src, Path(tmp) / sid)
                            except ValueError:
                                raise
                            except Exception as exc:  # noqa: BLE001 - any broken zip fails that student only
                                raise ValueError(f"{src.name}: cannot be unpacked ({type(exc).__name__}: {exc})") from None
                        report = grader.grade(folder, sid, prepared=True, allow_empty=True)
                (state_dir / f"{sid}.json").write_text(json.dumps({"signature": sig, "report": report.to_json()}))
                return report

            with ThreadPoolExecutor(max_workers=jobs) as pool:
                futures = {pool.submit(one, sid): sid for sid in todo}
                for fut in as_completed(futures):
                    sid = futures[fut]
                    try:
                        reports[sid] = fut.result()
                        progress.step(sid)
                    except (ValueError, OSError) as exc:   # an unsafe or unreadable zip or link: that student only
                        failed[sid] = str(exc)
                        progress.step(f"{sid}: not graded")
                    except Exception as exc:  # noqa: BLE001 - the grader's own fault on one student: the others go on
                        crashed[sid] = failed[sid] = (f"the grader failed on this submission ({type(exc).__name__}: "
                                                      f"{str(exc)[:300]})")
                        progress.step(f"{sid}: the grader failed")
    unmatched = {sid: _unmatched_reason(rep, grader.references) for sid, rep in reports.items() if not rep.matched}
    _write_outputs(grader, students, reports, failed, unmatched, marks, gradebook, feedback_dir)
    return ClassResult(reports=reports, gradebook=gradebook, feedback_dir=feedback_dir, reused=reused,
                       failed=failed, unmatched=unmatched, crashed=crashed, ignored=found.ignored, ids=ids,
                       nbgrader_layout=nbgrader_shaped, notes=list(grader.notes),
                       class_dir=class_dir)


def summary_path(gradebook: Path) -> Path:
    """The instructor's marking sheet of written answers, beside the gradebook (never in the feedback folder)."""
    return gradebook.with_name(gradebook.stem + "_written_answers.md")


def _write_outputs(grader, students, reports, failed, unmatched, marks, gradebook, feedback_dir) -> None:
    exercises = [e for r in grader.references for e in r.exercises.values()]
    max_total = sum(e.points for e in exercises)
    gradebook.parent.mkdir(parents=True, exist_ok=True)
    with open(gradebook, "w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(["student", *[e.id for e in exercises], "total", "max", "note"])

        def row_of(sid, cells, note):     # the student's own text (id, reasons) escaped, quoted against formulas
            w.writerow([spreadsheet_cell(escaped_id(sid)), *cells, spreadsheet_cell(printable(note))])

        for sid in students:
            rep = reports.get(sid)
            if rep is None:
                row_of(sid, ["" for _ in exercises] + ["", f"{max_total:g}"],
                       f"not graded: {failed.get(sid, 'no report')}")
                continue
            by_id = {e.id: e for e in rep.exercises}
            row, total = [], 0.0
            for e in exercises:
                r = by_id.get(e.id)
                if e.manual:
                    m = marks.get((sid, e.id))
                    row.append("" if m is None else f"{m:g}")
                    total += m or 0.0
                else:
                    pts = r.points if r else 0.0
                    row.append(f"{pts:g}")
                    total += pts
            row_of(sid, [*row, f"{total:g}", f"{max_total:g}"], unmatched.get(sid, ""))
    feedback_dir.mkdir(parents=True, exist_ok=True)
    for sid, rep in reports.items():
        text = rep.feedback()
        if sid in unmatched:
            text = text.replace("\n\n", f"\n\n**Graded zero: {unmatched[sid]}.**\n\n", 1)
        extra = [f"- {e.id}: {marks[(sid, e.id)]:g} of {e.points:g} points (marked by hand)"
                 for e in exercises if e.manual and (sid, e.id) in marks]
        if extra:
            text += "\n## Marks for written answers\n\n" + "\n".join(extra) + "\n"
        (feedback_dir / f"{escaped_id(sid)}.md").write_text(text, encoding="utf-8")
    for sid, why in failed.items():
        text = f"# Feedback for {escaped_id(sid)}\n\nNot graded: {printable(why)}\n"
        (feedback_dir / f"{escaped_id(sid)}.md").write_text(text, encoding="utf-8")
    manual = [e for e in exercises if e.manual]
    if manual:
        lines = ["# Written answers to mark", "",
                 "Put the marks in a CSV with columns student, exercise, points and merge them with "
                 "`grade-class ... --manual MARKS.csv`.", ""]
        for e in manual:
            lines += [f"## {e.id} ({e.notebook}, {e.points:g} points)", "", f"Task: {e.task}", ""]
            if e.rubric:
                lines += ["Rubric:", "", e.rubric, ""]
            for sid, rep in sorted(reports.items()):
                r = next((x for x in rep.exercises if x.id == e.id), None)
                text = (r.text if r else "") or "(no answer)"
                lines += [f"### {escaped_id(sid)}", ""] + [f"> {ln}" if ln else ">" for ln in text.splitlines()] + [""]
        summary_path(gradebook).write_text("\n".join(lines), encoding="utf-8")
