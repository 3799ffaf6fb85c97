"""Grade a whole class: one folder (or zip) per student, in parallel, into a gradebook and feedback files."""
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
from dataclasses import dataclass
from pathlib import Path, PurePosixPath

from .grader import Grader, GradingSetupError, StudentReport
from .lifetime import run_folder

__all__ = ["ClassResult", "grade_class", "read_manual_marks", "safe_extract", "find_students", "summary_path"]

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


def find_students(class_dir) -> dict:
    """Student id -> folder or zip path: every subfolder and every ``.zip`` of ``class_dir``."""
    class_dir = Path(class_dir)
    if not class_dir.is_dir():
        raise GradingSetupError(f"class folder {str(class_dir)!r} does not exist")
    students = {}
    for p in sorted(class_dir.iterdir()):
        if p.name.startswith((".", "_")):
            continue
        if p.is_symlink():
            students[p.name] = p          # refused when graded: a link is nobody's own work
            continue
        if p.is_dir():
            students[p.name] = p
        elif p.suffix.lower() == ".zip":
            if p.stem in students:
                raise GradingSetupError(f"student {p.stem!r} has both a folder and a zip in {class_dir}")
            students[p.stem] = p
    if not students:
        raise GradingSetupError(f"no student folders or zips in {str(class_dir)!r}")
    return students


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
    try:
        text = path.read_text(encoding="utf-8-sig")
    except OSError as exc:
        raise GradingSetupError(f"{path}: cannot read the marks file: {exc}") from None
    reader = csv.DictReader(text.splitlines())
    need = {"student", "exercise", "points"}
    if not reader.fieldnames or not need <= {f.strip() for f in reader.fieldnames}:
        raise GradingSetupError(f"{path}: the header must name the columns student, exercise, points")
    marks, problems = {}, []
    for line, row in enumerate(reader, start=2):
        row = {k.strip(): (v or "").strip() for k, v in row.items() if k}
        s, e, p = row["student"], row["exercise"], row["points"]
        where = f"{path.name} line {line}"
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
            problems.append(f"{where}: points {p!r} is not a number")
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
    reports: dict
    gradebook: Path
    feedback_dir: Path
    reused: list
    failed: dict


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
            line = f"[{bar}] {self.done}/{self.total} students graded ({label})"
            if self.tty:
                self.stream.write("\r" + line + ("\n" if self.done == self.total else ""))
            else:
                self.stream.write(line + "\n")
            self.stream.flush()


def grade_class(class_dir, gradebook, *, reference_dir, jobs: int | None = None, feedback_dir=None, only=None,
                force: bool = False, manual=None, progress_stream=None, **grader_kwargs) -> ClassResult:
    """Grade every student of ``class_dir``; write the gradebook CSV and one feedback file per student."""
    import os

    students = find_students(class_dir)
    jobs = max(1, jobs or os.cpu_count() or 1)
    grader = Grader(reference_dir, only=only, jobs=1, **grader_kwargs)
    exercises = {e.id: e for r in grader.references for e in r.exercises.values()}
    marks = read_manual_marks(manual, students, exercises) if manual else {}
    gradebook = Path(gradebook)
    feedback_dir = Path(feedback_dir) if feedback_dir else gradebook.with_name(gradebook.stem + "_feedback")
    state_dir = feedback_dir / ".state"
    state_dir.mkdir(parents=True, exist_ok=True)
    ref_digest = hashlib.sha256(b"".join(r.path.read_bytes() for r in grader.references)).hexdigest()
    reports, reused, todo = {}, [], {}
    for sid, src in students.items():
        state = state_dir / f"{sid}.json"
        sig = hashlib.sha256(f"{_digest(src)}:{ref_digest}:{grader.secret}:{grader._fingerprint}".encode()).hexdigest()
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
    failed = {}
    if todo:
        grader.jobs = jobs               # the trusted runs of the reference notebooks, in parallel
        try:
            grader.prepare([(sid, src if src.is_dir() and not src.is_symlink() else None)
                            for sid, (src, _) in todo.items()])
        finally:
            grader.jobs = 1              # then one notebook at a time per student, students in parallel
        progress = _Progress(len(todo), progress_stream)

        def one(sid):
            src, sig = todo[sid]
            with tempfile.TemporaryDirectory(prefix="course-class-", dir=run_folder()) as tmp:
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
    _write_outputs(grader, students, reports, failed, marks, gradebook, feedback_dir)
    return ClassResult(reports=reports, gradebook=gradebook, feedback_dir=feedback_dir, reused=reused,
                       failed=failed)


def summary_path(gradebook: Path) -> Path:
    """The instructor's marking sheet of written answers, beside the gradebook (never in the feedback folder)."""
    return gradebook.with_name(gradebook.stem + "_written_answers.md")


def _write_outputs(grader, students, reports, failed, marks, gradebook, feedback_dir) -> None:
    exercises = [e for r in grader.references for e in r.exercises.values()]
    max_total = sum(e.points for e in exercises)
    gradebook.parent.mkdir(parents=True, exist_ok=True)
    with open(gradebook, "w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(["student", *[e.id for e in exercises], "total", "max"])
        for sid in students:
            rep = reports.get(sid)
            if rep is None:
                w.writerow([sid, *["" for _ in exercises], "", f"{max_total:g}"])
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
            w.writerow([sid, *row, f"{total:g}", f"{max_total:g}"])
    feedback_dir.mkdir(parents=True, exist_ok=True)
    for sid, rep in reports.items():
        text = rep.feedback()
        extra = [f"- {e.id}: {marks[(sid, e.id)]:g} of {e.points:g} points (marked by hand)"
                 for e in exercises if e.manual and (sid, e.id) in marks]
        if extra:
            text += "\n## Marks for written answers\n\n" + "\n".join(extra) + "\n"
        (feedback_dir / f"{sid}.md").write_text(text, encoding="utf-8")
    for sid, why in failed.items():
        (feedback_dir / f"{sid}.md").write_text(f"# Feedback for {sid}\n\nNot graded: {why}\n", encoding="utf-8")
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
                lines += [f"### {sid}", ""] + [f"> {ln}" if ln else ">" for ln in text.splitlines()] + [""]
        summary_path(gradebook).write_text("\n".join(lines), encoding="utf-8")
