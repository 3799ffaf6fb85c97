"""Grade one student's notebooks against the instructor's reference.

For every reference notebook the grader

1. rebuilds the submission from the reference (:mod:`.notebook`): the reference's given cells, check
   cells and hidden checks, with the student's exercise cells in their places;
2. runs it in a sandboxed kernel (:mod:`.sandbox`, :mod:`.runner`), where each check hands its answer
   over as data;
3. compares, in a bounded worker process (:class:`.answers.Comparer`), each hand-over with the one the
   reference solution gave in a trusted run of the same rebuilt notebook (:func:`expected_answers`, once
   per grading session and cached on disk), hidden checks (run last) on inputs drawn from a seed made of
   the instructor's secret, the student id, the exercise id and everything of the submission the
   student's code can read (:func:`submission_digest`).

No verdict depends on anything the student's kernel prints: it only ever hands over answers.
"""
from __future__ import annotations

import hashlib
import json
import os
import tempfile
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

from ..exercises import VERIFY_ENV
from . import answers as _answers
from .lifetime import run_folder, supervised
from .notebook import NotebookError, Reference, read_reference, read_submission, static_scan
from .runner import NotebookRun, SessionConfig, fresh_workdir, run_notebook, side_files

__all__ = ["GradingSetupError", "NOTEBOOK_MISSING", "ExerciseResult", "NotebookResult", "StudentReport", "Grader",
           "hidden_seed", "submission_digest", "load_references", "printable", "escaped_id", "DEFAULT_SECRET"]

DEFAULT_SECRET = "course_lib-default-secret"
SECRET_ENV = "COURSE_LIB_GRADING_SECRET"
#: Without ``student_timeout``, a student's notebooks may take this many times the trusted runs of the
#: reference notebooks (their last recorded durations), and never less than STUDENT_TIMEOUT_FLOOR seconds.
STUDENT_TIMEOUT_FACTOR = 4.0
STUDENT_TIMEOUT_FLOOR = 300.0


#: A notebook result's error when the submission holds no notebook of that name.
NOTEBOOK_MISSING = "notebook missing"


class GradingSetupError(RuntimeError):
    """The grader itself cannot run (bad reference, no notebooks, no sandbox): exit status 2."""


@dataclass
class ExerciseResult:
    notebook: str
    id: str
    kind: str
    max_points: float
    result: str                     # "pass" | "FAIL" | "manual"
    reason: str = ""
    hint: str = ""
    seed: int | None = None
    text: str = ""                  # a written answer's text (kind explain)

    @property
    def points(self) -> float:
        return self.max_points if self.result == "pass" else 0.0


@dataclass
class NotebookResult:
    name: str
    exercises: list = field(default_factory=list)
    error: str | None = None
    notes: list = field(default_factory=list)
    seconds: float = 0.0


@dataclass
class StudentReport:
    student: str
    notebooks: list = field(default_factory=list)
    ignored: list = field(default_factory=list)
    warnings: list = field(default_factory=list)

    @property
    def exercises(self) -> list:
        return [e for nb in self.notebooks for e in nb.exercises]

    @property
    def passed(self) -> bool:
        """Every autograded exercise passed (written answers do not count here)."""
        auto = [e for e in self.exercises if e.result != "manual"]
        return bool(auto) and all(e.result == "pass" for e in auto) and \
            not any(nb.error for nb in self.notebooks)

    @property
    def points(self) -> float:
        return sum(e.points for e in self.exercises)

    @property
    def matched(self) -> list:
        """The reference notebooks the submission holds (graded, or refused or unreadable with a reason)."""
        return [nb.name for nb in self.notebooks if nb.error != NOTEBOOK_MISSING]

    @property
    def max_points(self) -> float:
        return sum(e.max_points for e in self.exercises)

    def table(self) -> str:
        rows = [("notebook", "exercise", "points", "result", "reason")]
        for nb in self.notebooks:
            if nb.error:
                rows.append((nb.name, "-", "", "FAIL", nb.error))
            for e in nb.exercises:
                pts = f"{e.max_points:g}" if e.result == "manual" else f"{e.points:g}/{e.max_points:g}"
                reason = e.reason
                if e.result == "manual":
                    reason = reason or f"graded by hand (max {e.max_points:g})"
                rows.append((nb.name, e.id, pts, e.result, printable(reason)))
        for name in self.ignored:
            rows.append((printable(name), "-", "", "ignored", "not a notebook of the course"))
        w = [max(len(r[i]) for r in rows) for i in range(4)]
        lines = [f"{a:<{w[0]}} | {b:<{w[1]}} | {c:<{w[2]}} | {d:<{w[3]}} | {e}".rstrip() for a, b, c, d, e in rows]
        lines.insert(1, "-" * max(len(x) for x in lines))
        auto = [e for e in self.exercises if e.result != "manual"]
        manual = [e for e in self.exercises if e.result == "manual"]
        auto_pts = sum(e.points for e in auto)
        auto_max = sum(e.max_points for e in auto)
        lines.append(f"{sum(e.result == 'pass' for e in auto)} of {len(auto)} autograded exercises passed, "
                     f"{auto_pts:g} of {auto_max:g} points"
                     + (f"; {len(manual)} written answers ({sum(e.max_points for e in manual):g} points) "
                        "to grade by hand" if manual else ""))
        for w_ in self.warnings:
            lines.append(f"WARNING: {w_}")
        return "\n".join(lines)

    def feedback(self) -> str:
        """The student's feedback file (markdown)."""
        out = [f"# Feedback for {escaped_id(self.student)}", ""]
        out.append(f"Autograded points: {sum(e.points for e in self.exercises if e.result != 'manual'):g} of "
                   f"{sum(e.max_points for e in self.exercises if e.result != 'manual'):g}.")
        out.append("")
        for w_ in self.warnings:
            out += [f"> **Note:** {w_}", ""]
        for nb in self.notebooks:
            out.append(f"## {nb.name}")
            out.append("")
            if nb.error:
                out += [f"**Could not be graded:** {nb.error}", ""]
            for e in nb.exercises:
                if e.result == "manual":
                    out.append(f"### {e.id} ({e.kind}, {e.max_points:g} points): graded by hand")
                    out.append("")
                    out += ["Your answer:", ""] + [f"> {line}" if line else ">" for line in (e.text or "(empty)").splitlines()]
                    out.append("")
                    continue
                out.append(f"### {e.id} ({e.kind}): {e.points:g} of {e.max_points:g} points, {e.result}")
                out.append("")
                if e.reason:
                    out.append(f"- Reason: {e.reason}")
                if e.result != "pass" and e.hint:
                    out.append(f"- Hint: {e.hint}")
                if e.seed is not None:
                    out.append(f"- Hidden-check seed: {e.seed}")
                out.append("")
            for note in nb.notes:
                out.append(f"- {note}")
            if nb.notes:
                out.append("")
        if self.ignored:
            out += ["## Ignored files", ""] + [f"- {printable(n)}: not a notebook of the course" for n in self.ignored] + [""]
        return "\n".join(out)

    def to_json(self) -> dict:
        return {"student": self.student, "warnings": self.warnings, "ignored": self.ignored,
                "notebooks": [{"name": nb.name, "error": nb.error, "notes": nb.notes, "seconds": nb.seconds,
                               "exercises": [vars(e) for e in nb.exercises]} for nb in self.notebooks]}

    @classmethod
    def from_json(cls, data: dict) -> "StudentReport":
        rep = cls(student=data["student"], warnings=data.get("warnings", []), ignored=data.get("ignored", []))
        for nb in data["notebooks"]:
            rep.notebooks.append(NotebookResult(name=nb["name"], error=nb["error"], notes=nb["notes"],
                                                seconds=nb.get("seconds", 0.0),
                                                exercises=[ExerciseResult(**e) for e in nb["exercises"]]))
        return rep


def hidden_seed(secret: str, student: str, exercise_id: str, submission: str = "") -> int:
    """The seed of an exercise's hidden inputs for one student and one submission.

    Made of the instructor's secret, the student id, the exercise id and ``submission``, the
    :func:`submission_digest` of everything the student's code can read: a regrade of the same
    submission is identical, and a submission changed in any way after seeing its results (an answer
    cell, a side file holding a table of answers) gets new inputs.
    """
    h = hashlib.sha256(f"{secret}\x00{student}\x00{exercise_id}\x00{submission}".encode()).digest()
    return int.from_bytes(h[:8], "big") % (2**63)


def submission_digest(answers: dict, folder=None) -> str:
    """A hash of what a notebook's run lets the student's code read: its exercise cells (``answers``:
    exercise id -> cell source, whitespace not counted) and every file of the submission folder that
    the kernel's working folder gets (:func:`.runner.side_files`); "" for nothing at all."""
    if not answers and folder is None:
        return ""
    h = hashlib.sha256()
    for i in sorted(answers):
        h.update(f"cell\x00{i}\x00{' '.join(answers[i].split())}\x00".encode())
    if folder is not None:
        for p in side_files(folder):
            data = p.read_bytes()
            h.update(f"file\x00{p.relative_to(folder).as_posix()}\x00{len(data)}\x00".encode())
            h.update(data)
    return h.hexdigest()[:32]


def printable(text: str) -> str:
    """Text with control characters (terminal escapes, newlines) replaced, for tables and feedback."""
    return "".join(ch if ch.isprintable() else "?" for ch in str(text))


def escaped_id(student: str) -> str:
    """A student id as it is shown (summary, progress, gradebook, feedback file name): each control
    character escaped as Python writes it (ESC as ``\\x1b``) and a backslash doubled, so that two
    different ids are never shown alike and no terminal escape reaches the screen."""
    out = []
    for ch in str(student):
        if ch == "\\":
            out.append("\\\\")
        elif ch.isprintable():
            out.append(ch)
        else:
            out.append(repr(ch)[1:-1])
    return "".join(out)


def load_references(reference_dir, only=None) -> list[Reference]:
    """Parse the reference notebooks of a folder (optionally only some); GradingSetupError if none or broken."""
    ref_dir = Path(reference_dir)
    if not ref_dir.is_dir():
        raise GradingSetupError(f"reference folder {str(ref_dir)!r} does not exist")
    paths = sorted(ref_dir.glob("*.ipynb"))
    if only:
        wanted = {n if n.endswith(".ipynb") else n + ".ipynb" for n in only}
        unknown = wanted - {p.name for p in paths}
        if unknown:
            raise GradingSetupError(f"--only names notebooks the reference lacks: {', '.join(sorted(unknown))}")
        paths = [p for p in paths if p.name in wanted]
    if not paths:
        raise GradingSetupError(f"no reference notebooks (*.ipynb) in {str(ref_dir)!r}")
    refs = []
    for p in paths:
        try:
            refs.append(read_reference(p))
        except NotebookError as exc:
            raise GradingSetupError(f"reference {p.name}: {exc}") from None
    if not any(r.exercises for r in refs):
        raise GradingSetupError(f"the reference notebooks in {str(ref_dir)!r} hold no exercises")
    return refs


def _course_fingerprint() -> str:
    """A hash of course_lib's code and data: a cached reference run is valid while it is unchanged."""
    import course_lib

    h = hashlib.sha256()
    pkg = Path(course_lib.__file__).resolve().parent       # the code and, in course_lib/data, its data
    for p in sorted(pkg.rglob("*")):
        if p.is_file() and "__pycache__" not in p.parts and p.suffix not in (".pyc", ".nbi", ".nbc"):
            h.update(str(p.relative_to(pkg)).encode())
            h.update(p.read_bytes())
    return h.hexdigest()[:24]


def _default_cache_dir() -> Path:
    base = os.environ.get("COURSE_LIB_CACHE") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache"), "course_lib")
    return Path(base) / "grading"


def kernel_readonly_paths() -> tuple:
    """What a sandboxed kernel may read besides the Python installation: course_lib and its data."""
    import course_lib

    return (str(Path(course_lib.__file__).resolve().parent),)    # the package holds its data


def warm_numba_cache(cache_dir: Path) -> str | None:
    """Compile the numba kernels once into ``cache_dir`` (read-only for the students' kernels)."""
    import subprocess
    import sys

    cache_dir.mkdir(parents=True, exist_ok=True)
    stamp = cache_dir / f"warm-{_course_fingerprint()}"
    if stamp.exists():
        return None
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache_dir))       # the course's own `warm` command, into this cache
    r = subprocess.run(supervised([sys.executable, "-m", "course_lib", "warm"]), env=env, capture_output=True,
                       text=True, timeout=600)
    if r.returncode != 0:
        return "could not warm the numba cache: " + (r.stderr.strip().splitlines() or ["?"])[-1][:200]
    stamp.write_text("ok\n")
    return None


class Grader:
    """A grading session: the references, their trusted runs (cached), and how kernels are started."""

    def __init__(self, reference_dir, *, only=None, secret: str | None = None, sandbox: bool = True,
                 cell_timeout: float = 120.0, notebook_timeout: float = 600.0, memory_limit: int = 4 * 2**30,
                 cache_dir=None, jobs: int | None = None, session_factory=None, interrupt_grace: float = 5.0,
                 student_timeout: float | None = None, compare_timeout: float = 30.0, compare_memory: int = 2 * 2**30):
        try:
            run_folder()        # this run's temporary folder; removes those of killed runs
        except RuntimeError as exc:
            raise GradingSetupError(str(exc)) from None
        if student_timeout is not None and not student_timeout > 0:
            raise GradingSetupError(f"--student-timeout must be > 0 seconds, got {student_timeout:g}")
        if not compare_timeout > 0:
            raise GradingSetupError(f"--compare-timeout must be > 0 seconds, got {compare_timeout:g}")
        self.student_timeout = student_timeout
        self.references = load_references(reference_dir, only)
        self.warnings: list = []        # about the grading, in every report
        self.notes: list = []           # about this machine's grading, for the instructor once (not in reports)
        if secret is None:
            secret = os.environ.get(SECRET_ENV)
        if not secret:
            secret = DEFAULT_SECRET
            if any(e.hidden for r in self.references for e in r.exercises.values()):
                self.warnings.append("hidden inputs use the default secret: set --secret or "
                                     f"{SECRET_ENV} so that students cannot predict them")
        self.secret = secret
        self.session_factory = session_factory
        if sandbox and session_factory is None:
            from .sandbox import sandbox_status

            ok, why = sandbox_status()
            if not ok:
                raise GradingSetupError(f"the sandbox is not usable: {why}. Install bubblewrap, or pass "
                                        "--no-sandbox to grade without it (student code then runs unconfined)")
        elif not sandbox:
            self.warnings.append("graded WITHOUT the sandbox (--no-sandbox): student code ran with the "
                                 "grader's permissions")
        if session_factory is None and memory_limit > 0:
            from .memory_cgroup import status as cgroup_status

            ok, why = cgroup_status()
            if not ok:
                self.notes.append(f"the kernels get no memory cgroup: {why}; --memory-limit caps each kernel's "
                                  "address space and each file in memory, not their total (many memfds or "
                                  "System V shared memory segments; docs/grading.md)")
        self.cache_dir = Path(cache_dir) if cache_dir else _default_cache_dir()
        numba_dir = self.cache_dir / "numba"
        if session_factory is None:
            problem = warm_numba_cache(numba_dir)
            if problem:
                self.warnings.append(problem)
        self.config = SessionConfig(sandbox=sandbox, memory_limit=memory_limit,
                                    readonly_paths=kernel_readonly_paths(),
                                    numba_cache_dir=str(numba_dir) if numba_dir.is_dir() else None,
                                    cell_timeout=cell_timeout, notebook_timeout=notebook_timeout,
                                    interrupt_grace=interrupt_grace)
        self.jobs = max(1, jobs or os.cpu_count() or 1)
        self._expected: dict = {}
        self._fingerprint = _course_fingerprint()
        self._lock = threading.Lock()
        self._durations_lock = threading.Lock()
        self._ref_locks = {r.name: threading.Lock() for r in self.references}
        self.comparer = _answers.Comparer(timeout=compare_timeout, memory=compare_memory)

    @property
    def fingerprint(self) -> str:
        """A digest of course_lib's code: a cached trusted run or a gradebook row made by other code is not reused."""
        return self._fingerprint

    def expected(self, notebook: str) -> dict:
        """What the trusted run of the reference ``notebook`` handed over, once it ran (:meth:`prepare`):
        ``{"visible": {id: [payload, ...]}, "hidden": {id: {seed: [payload, ...]}}}``, empty before."""
        got = self._expected.get(notebook)
        return got if got is not None else {"visible": {}, "hidden": {}}

    # ---- trusted runs -----------------------------------------------------------------------------
    def _answer_seeds(self, ref: Reference, student: str, answers: dict, folder=None) -> dict:
        """Exercise id -> the hidden seed of this student's submission (its exercise cells, side files)."""
        code = {i: src for i, src in answers.items() if i in ref.exercises and not ref.exercises[i].manual}
        digest = submission_digest(code, folder)
        return {e.id: hidden_seed(self.secret, student, e.id, digest) for e in ref.exercises.values() if e.hidden}

    def _student_seeds(self, ref: Reference, student: str, folder) -> dict:
        """The hidden seeds of this student's copy of ``ref``; none when the folder has no such notebook (or
        an unreadable one), which is graded without running anything."""
        answers = {}
        if folder is not None:
            folder = _submission_folder(Path(folder))
            path = _notebook_path(folder, ref.name)
            if path is None:
                return {}
            try:
                sub = read_submission(path, ref)
            except NotebookError:
                return {}
            answers = {i: c[0] for i, c in sub.answers.items() if len(c) == 1}
        return self._answer_seeds(ref, student, answers, folder)

    def _seeds(self, ref: Reference, students) -> dict:
        out: dict = {}
        for item in students:
            student, folder = (item, None) if isinstance(item, str) else item
            for i, seed in self._student_seeds(ref, student, folder).items():
                out.setdefault(i, set()).add(seed)
        return {i: sorted(v) for i, v in out.items()}

    def _cache_path(self, ref: Reference) -> Path:
        h = hashlib.sha256(ref.path.read_bytes()).hexdigest()[:24]
        return self.cache_dir / "expected" / f"{ref.path.stem}-{h}-{self._fingerprint}.json"

    def prepare(self, students) -> None:
        """Run every reference notebook once (trusted) for the hidden seeds of these students; cached.

        ``students``: student ids, or (student id, submission folder) pairs (the seeds depend on the
        answers, so pass the folders when there are hidden checks).
        """
        with self._lock:
            self._prepare(students)

    def _prepare(self, students, references=None) -> None:
        todo = []
        for ref in self.references if references is None else references:
            need = self._seeds(ref, students)
            cached = self._load_cache(ref)
            missing = {i: [s for s in seeds if str(s) not in cached.get("hidden", {}).get(i, {})]
                       for i, seeds in need.items()}
            missing = {i: s for i, s in missing.items() if s}
            if cached.get("visible") is not None and not missing:
                self._expected[ref.name] = cached
                continue
            todo.append((ref, missing if cached.get("visible") is not None else need, cached))
        if not todo:
            return
        todo.sort(key=lambda t: -self._expected_seconds(t[0]))     # longest first: the shortest makespan
        with ThreadPoolExecutor(max_workers=min(self.jobs, len(todo))) as pool:
            results = list(pool.map(lambda t: (t, self._timed_trusted_run(t[0], t[1])), todo))
        for (ref, _need, cached), expected in results:
            merged = {"visible": expected["visible"], "hidden": dict(cached.get("hidden", {}))}
            for i, by_seed in expected["hidden"].items():
                merged["hidden"].setdefault(i, {}).update(by_seed)
            self._expected[ref.name] = merged
            _write_json(self._cache_path(ref), merged)

    def _durations_path(self) -> Path:
        return self.cache_dir / "expected" / "durations.json"

    def _expected_seconds(self, ref: Reference) -> float:
        """How long the last trusted run of this notebook took [s] (a schedule's estimate, never a verdict);
        unknown: its size in kB, so that larger notebooks go first."""
        try:
            return float(json.loads(self._durations_path().read_text())[ref.name])
        except (OSError, ValueError, KeyError, TypeError):
            return ref.path.stat().st_size / 1000.0

    def student_seconds(self) -> float:
        """A student's time limit [s]: ``student_timeout``, or by default STUDENT_TIMEOUT_FACTOR times the
        trusted runs' last durations (a notebook never run: its notebook timeout), at least the floor."""
        if self.student_timeout is not None:
            return self.student_timeout
        try:
            durations = json.loads(self._durations_path().read_text())
        except (OSError, ValueError):
            durations = {}
        if not isinstance(durations, dict):
            durations = {}
        total = 0.0
        for ref in self.references:
            d = durations.get(ref.name)
            total += float(d) if isinstance(d, (int, float)) and d >= 0 else self.config.notebook_timeout
        return max(STUDENT_TIMEOUT_FLOOR, STUDENT_TIMEOUT_FACTOR * total)

    def _timed_trusted_run(self, ref: Reference, seeds: dict) -> dict:
        t0 = time.monotonic()
        expected = self._trusted_run(ref, seeds)
        with self._durations_lock:
            path = self._durations_path()
            try:
                durations = json.loads(path.read_text())
            except (OSError, ValueError):
                durations = {}
            if not isinstance(durations, dict):
                durations = {}
            durations[ref.name] = round(time.monotonic() - t0, 2)
            _write_json(path, durations)
        return expected

    def _load_cache(self, ref: Reference) -> dict:
        path = self._cache_path(ref)
        try:
            return json.loads(path.read_text())
        except (OSError, ValueError):
            return {}

    def _trusted_run(self, ref: Reference, seeds: dict) -> dict:
        solutions = {c.exercise: c.source for c in ref.cells if c.role == "exercise"}
        config = SessionConfig(**{**vars(self.config), "sandbox": False,
                                  "notebook_timeout": max(self.config.notebook_timeout, 1800.0),
                                  "cell_timeout": max(self.config.cell_timeout, 600.0)})
        with tempfile.TemporaryDirectory(prefix="course-ref-", dir=run_folder()) as tmp:
            wd = fresh_workdir(tmp)
            run = run_notebook(ref, solutions, wd, config, seeds=seeds, session_factory=self.session_factory,
                               env={VERIFY_ENV: "1"})
        problems = []
        if run.error:
            problems.append(run.error)
        problems += [f"{i}: {why}" for i, why in {**run.cell_errors, **run.faults}.items()]
        problems += run.given_errors
        expected = {"visible": {}, "hidden": {}}
        for ex in ref.exercises.values():
            if ex.manual:
                continue
            got = run.handovers.get((ex.id, "visible", None), [])
            if len(got) != ex.checks:
                problems.append(f"{ex.id}: the reference's check cells handed over {len(got)} answers, "
                                f"expected {ex.checks}")
            expected["visible"][ex.id] = got
            for seed in seeds.get(ex.id, []):
                h = run.handovers.get((ex.id, "hidden", seed), [])
                if len(h) != ex.hidden:
                    problems.append(f"{ex.id}: the reference's hidden checks handed over {len(h)} answers "
                                    f"for seed {seed}, expected {ex.hidden}")
                expected["hidden"].setdefault(ex.id, {})[str(seed)] = h
        if problems:
            raise GradingSetupError(f"the trusted run of the reference {ref.name} failed: " + "; ".join(problems[:5]))
        return expected

    # ---- grading ----------------------------------------------------------------------------------
    def grade_notebook(self, ref: Reference, student_dir: Path, student: str,
                       clock: "_StudentClock | None" = None) -> NotebookResult:
        """Grade one notebook; ``clock``: the student's time limit, shared by that student's notebooks."""
        res = NotebookResult(name=ref.name)
        t0 = time.monotonic()
        sub_path = student_dir / ref.name

        def fail_all(reason):
            for ex in ref.exercises.values():
                res.exercises.append(ExerciseResult(ref.name, ex.id, ex.kind, ex.points,
                                                    "manual" if ex.manual else "FAIL", reason if not ex.manual else ""))

        if sub_path.is_symlink() or (sub_path.exists() and _notebook_path(student_dir, ref.name) is None):
            res.error = "a symbolic link, not a notebook of yours: refused"
            fail_all(res.error)
            return res
        if not sub_path.is_file():
            res.error = NOTEBOOK_MISSING
            fail_all(NOTEBOOK_MISSING)
            return res
        try:
            sub = read_submission(sub_path, ref)
        except NotebookError as exc:
            res.error = str(exc)
            fail_all("the notebook could not be read")
            return res
        answers, problems = {}, {}
        for ex in ref.exercises.values():
            cells = sub.answers.get(ex.id, [])
            if len(cells) == 1:
                answers[ex.id] = cells[0]
                flagged = "" if ex.manual else static_scan(cells[0], ex.allowed, ex.denied)
                if flagged:
                    problems[ex.id] = flagged
            elif not cells:
                problems[ex.id] = "exercise cell missing (no cell has its '# EXERCISE' header in its first comment lines)"
            else:
                problems[ex.id] = f"the exercise cell appears {len(cells)} times; keep exactly one"
        if sub.unused:
            res.notes.append(f"{len(sub.unused)} cell(s) of yours are not exercise cells and were not used "
                             f"(added cells, or edits to given cells): cells {', '.join(str(k + 1) for k in sub.unused[:20])}")
        if sub.unknown_ids:
            res.notes.append(f"unknown exercise ids in your notebook (ignored): {', '.join(sorted(set(sub.unknown_ids)))}")
        seeds = {i: [s] for i, s in self._answer_seeds(ref, student, answers, student_dir).items()}
        auto_answers = {i: s for i, s in answers.items() if not ref.exercises[i].manual}
        clock = clock or _StudentClock(self.student_seconds())
        stop_at = clock.start()
        if stop_at[0] <= time.monotonic():
            run = NotebookRun(error=stop_at[1])
        else:
            with tempfile.TemporaryDirectory(prefix="course-grade-", dir=run_folder()) as tmp:
                wd = fresh_workdir(tmp, student_dir)
                run = run_notebook(ref, auto_answers, wd, self.config, seeds=seeds,
                                   session_factory=self.session_factory, stop_at=stop_at)
        res.error = run.error
        res.notes += run.given_errors[:5]
        if run.restarts:
            res.notes.append(f"the kernel was restarted {run.restarts} time(s) after a fault")
        expected = self._expected[ref.name]
        for ex in ref.exercises.values():
            hint = _hint_of(expected["visible"].get(ex.id))
            if ex.manual:
                text = _answer_text(answers.get(ex.id, ""))
                res.exercises.append(ExerciseResult(ref.name, ex.id, ex.kind, ex.points, "manual",
                                                    problems.get(ex.id, ""), text=text))
                continue
            seed = seeds.get(ex.id, [None])[0]
            ok, reason = self._verdict(ex, run, problems, expected, seed)
            res.exercises.append(ExerciseResult(ref.name, ex.id, ex.kind, ex.points, "pass" if ok else "FAIL",
                                                reason, hint=hint, seed=seed))
        res.seconds = time.monotonic() - t0
        return res

    def _verdict(self, ex, run: NotebookRun, problems, expected, seed) -> tuple[bool, str]:
        if ex.id in problems:
            return False, problems[ex.id]
        if ex.id in run.faults:
            return False, run.faults[ex.id]
        if ex.id in run.cell_errors:
            return False, run.cell_errors[ex.id]
        if run.error:
            return False, "not graded: " + run.error
        parts = [("visible", None, expected["visible"].get(ex.id, []))]
        if ex.hidden:
            parts.append(("hidden", seed, expected["hidden"].get(ex.id, {}).get(str(seed), [])))
        for part, s, refs in parts:
            got = run.handovers.get((ex.id, part, s), [])
            if len(got) != len(refs):
                if not got:
                    return False, (f"the {'check' if part == 'visible' else 'hidden check'} handed over no answer "
                                   "(was `check` redefined or shadowed?)")
                return False, f"the check handed over {len(got)} answers where {len(refs)} were expected"
            for k, (r, g) in enumerate(zip(refs, got)):
                try:
                    ok, why = self.comparer.compare(ex.id, r["answer"], g.get("answer") if isinstance(g, dict) else None,
                                                    rtol=float(r["rtol"]), atol=float(r["atol"]),
                                                    secret=f"{self.secret}:{seed}")
                except _answers.AnswerError as exc:
                    raise GradingSetupError(f"{ex.id}: the reference's answer is unreadable: {exc}") from None
                except _answers.ComparisonLimitError as exc:
                    return False, str(exc)
                if ok:
                    continue
                if part == "hidden":                # the answer may encode the hidden inputs: no details
                    return False, "wrong on the hidden inputs (details withheld, as the inputs are)"
                return False, why
        return True, ""

    def grade(self, student_dir, student: str | None = None, *, prepared: bool = False,
              allow_empty: bool = False) -> StudentReport:
        """Grade one student's folder (its notebooks, or those of its ``notebooks/`` subfolder).

        GradingSetupError if the folder does not exist, or holds no notebook at all unless
        ``allow_empty`` (a class's student who handed in nothing is graded zero, not an error).
        """
        student_dir = Path(student_dir)
        student = student or student_dir.name
        if not student_dir.is_dir():
            raise GradingSetupError(f"submission folder {str(student_dir)!r} does not exist")
        student_dir = _submission_folder(student_dir)
        if not any(student_dir.glob("*.ipynb")) and not allow_empty:
            raise GradingSetupError(f"no notebooks (*.ipynb) in {str(student_dir)!r}")
        names = {r.name for r in self.references}
        found = sorted(p.name for p in student_dir.glob("*.ipynb"))
        report = StudentReport(student=student, warnings=list(self.warnings),
                               ignored=[n for n in found if n not in names])

        clock = _StudentClock(None)

        def one(ref):
            # the trusted run of this notebook (a cache hit when prepared already), then the student's run:
            # each notebook's pair is one task, so a student's run overlaps the other notebooks' trusted runs;
            # a notebook the student did not hand in fails without either
            if _notebook_path(student_dir, ref.name) is not None:
                with self._ref_locks[ref.name]:
                    self._prepare([(student, student_dir)], [ref])
            clock.seconds = clock.seconds or self.student_seconds()      # once the trusted runs are timed
            return self.grade_notebook(ref, student_dir, student, clock)

        order = sorted(self.references, key=lambda r: -self._expected_seconds(r))    # longest first
        with ThreadPoolExecutor(max_workers=min(self.jobs, len(self.references))) as pool:
            done = dict(zip((r.name for r in order), pool.map(one, order)))
        report.notebooks = [done[r.name] for r in self.references]
        return report


class _StudentClock:
    """One student's time limit: ``seconds`` from the start of that student's first notebook run."""

    def __init__(self, seconds):
        self.seconds = seconds
        self._deadline = None
        self._lock = threading.Lock()

    def start(self) -> tuple:
        """(deadline as time.monotonic(), the reason a notebook cut by it fails with)."""
        with self._lock:
            if self._deadline is None:
                self._deadline = time.monotonic() + self.seconds
        return self._deadline, (f"the student's time limit of {self.seconds:g} s (--student-timeout) was used up "
                                "before this notebook finished")


def _write_json(path: Path, data) -> None:
    """Write ``data`` as JSON to ``path`` atomically (a temporary file per thread, then a rename)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(f".{threading.get_ident()}.tmp")
    tmp.write_text(json.dumps(data, sort_keys=True))
    tmp.replace(path)


def _submission_folder(folder: Path) -> Path:
    """Where a submission's notebooks are: ``folder``, or its ``notebooks/`` (a whole student course)."""
    nested = folder / "notebooks"
    if not any(folder.glob("*.ipynb")) and not nested.is_symlink() and any(nested.glob("*.ipynb")):
        return nested
    return folder


def _notebook_path(folder: Path, name: str):
    """``folder/name`` if it is a regular file inside ``folder`` (no symbolic link anywhere), else None."""
    path = folder / name
    try:
        if path.is_symlink() or not path.is_file():
            return None
        if path.resolve().parent != folder.resolve():
            return None
    except OSError:
        return None
    return path


def _hint_of(handovers) -> str:
    """The hint of an exercise's check, from the reference's (trusted) hand-over."""
    for h in handovers or []:
        if isinstance(h, dict) and isinstance(h.get("hint"), str):
            return h["hint"]
    return ""


def _answer_text(source: str) -> str:
    lines = source.splitlines()
    body = [ln for ln in lines[1:] if ln.strip() not in ("<!-- BEGIN SOLUTION -->", "<!-- END SOLUTION -->")]
    return "\n".join(body).strip()
