"""Run a rebuilt notebook in a (sandboxed) kernel, cell by cell, and collect the answers handed over.

A fault costs one exercise, not the notebook: a cell that times out or kills its kernel fails the
exercise it belongs to (an exercise cell, its check, its hidden checks; a given cell that dies is
charged to the last exercise before it), and the notebook is run again from the start in a fresh
kernel with that exercise's cell replaced by its stub, so the other exercises are still graded.
"""
from __future__ import annotations

import json
import shutil
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

from ..exercises import HANDOVER_MIME
from .notebook import Reference, rebuild

__all__ = ["NotebookRun", "run_notebook", "SessionConfig"]


@dataclass
class SessionConfig:
    """How kernels are started: sandboxed or not, limits, and what they may read."""

    sandbox: bool = True
    memory_limit: int = 4 * 2**30
    readonly_paths: tuple = ()
    numba_cache_dir: str | None = None
    cell_timeout: float = 120.0
    notebook_timeout: float = 600.0
    interrupt_grace: float = 5.0
    startup_timeout: float = 90.0


@dataclass
class NotebookRun:
    """What one run of a rebuilt notebook produced."""

    cell_errors: dict = field(default_factory=dict)     # exercise id -> reason (its cell or check failed)
    faults: dict = field(default_factory=dict)          # exercise id -> timed out / kernel died
    handovers: dict = field(default_factory=dict)       # (id, part, seed) -> list of payloads
    stray: list = field(default_factory=list)           # hand-overs outside a check of the same id
    given_errors: list = field(default_factory=list)    # "cell k raised ..." for given cells
    error: str | None = None                            # the notebook could not be run at all
    seconds: float = 0.0
    restarts: int = 0


def _handovers(outputs) -> list:
    out = []
    for msg in outputs:
        if msg.get("msg_type") in ("display_data", "execute_result", "update_display_data"):
            data = msg.get("data") or {}
            if HANDOVER_MIME in data:
                payload = data[HANDOVER_MIME]
                if isinstance(payload, str):
                    try:
                        payload = json.loads(payload)
                    except ValueError:
                        payload = None
                out.append(payload)
    return out


def _reason(r, role: str) -> str:
    if r.status == "error":
        what = {"exercise": "your cell", "check": "the check", "hidden": "a hidden check"}.get(role, "the cell")
        if role == "hidden":                 # the message could carry the hidden inputs: the type only
            return f"{what} raised {r.ename} (on inputs you do not see)"
        return f"{what} raised {r.ename}: {r.evalue}".rstrip(": ")
    return r.reason or r.status


def _keep(out: dict) -> bool:
    """Keep only answer hand-overs of a cell's outputs."""
    return out.get("msg_type") in ("display_data", "execute_result", "update_display_data") and \
        HANDOVER_MIME in (out.get("data") or {})


def _kernel_call(session, call: str, timeout: float):
    """Call a function of course_lib.exercises in the kernel (the guard and the hidden seeds)."""
    return _run(session, f"import course_lib.exercises as __cl_ex\n__cl_ex.{call}\ndel __cl_ex", timeout)


def _run(session, code: str, timeout: float):
    """session.run, with anything the kernel's messages make the client raise turned into a dead kernel."""
    from .sandbox import CellResult

    try:
        return session.run(code, timeout, output_filter=_keep)
    except Exception as exc:  # noqa: BLE001 - malformed or replayed messages from a student's kernel
        try:
            session.shutdown()
        except Exception:  # noqa: BLE001
            pass
        return CellResult("died", reason=f"the kernel sent unreadable messages ({type(exc).__name__}) and was stopped")


def run_notebook(reference: Reference, answers: dict, workdir, config: SessionConfig, *,
                 seeds: dict | None = None, env: dict | None = None, session_factory=None,
                 stop_at: tuple | None = None) -> NotebookRun:
    """Run ``reference`` rebuilt with ``answers`` in a fresh kernel in ``workdir``.

    Parameters
    ----------
    answers : dict
        Exercise id -> the source of its cell (the student's, or the reference solution).
    seeds : dict, optional
        Exercise id -> list of seeds; each hidden check of that exercise runs once per seed, after
        ``course_lib.exercises._set_hidden_seed(id, seed)``.  Default: seed 0.
    session_factory : callable, optional
        ``factory(workdir, config, env) -> KernelSession`` (tests inject fakes); default the sandbox's.
    stop_at : (float, str), optional
        A deadline (``time.monotonic()``) earlier than the notebook's own, and the reason it gives (the
        student's time limit): a cell it cuts short ends the run with that reason, not a fault.
    """
    from .sandbox import KernelSession

    if session_factory is None:
        def session_factory(wd, cfg, kenv):
            return KernelSession(wd, sandbox=cfg.sandbox, memory_limit=cfg.memory_limit,
                                 readonly_paths=cfg.readonly_paths, env=kenv,
                                 numba_cache_dir=cfg.numba_cache_dir, startup_timeout=cfg.startup_timeout,
                                 interrupt_grace=cfg.interrupt_grace)
    seeds = seeds or {}
    kenv = {"COURSE_LIB_GRADING": "1", "MPLBACKEND": "Agg", **(env or {})}
    t_start = time.monotonic()
    deadline = t_start + config.notebook_timeout
    out_of_time = f"the notebook did not finish within {config.notebook_timeout:g} s"
    if stop_at is not None and stop_at[0] < deadline:
        deadline, out_of_time = stop_at
    stubbed: set = set()
    faults: dict = {}
    attempts = 0
    while True:
        attempts += 1
        run = NotebookRun(faults=dict(faults), restarts=attempts - 1)
        cells = rebuild(reference, answers, stubbed)
        fault = None
        session = session_factory(workdir, config, kenv)
        try:
            try:
                session.start()
            except Exception as exc:  # noqa: BLE001 - a kernel that cannot start is reported, not raised
                run.error = f"the kernel could not start: {type(exc).__name__}: {str(exc)[:200]}"
                run.seconds = time.monotonic() - t_start
                return run
            if any(e.forbidden for e in reference.exercises.values()):      # before any of the notebook's code
                r = _kernel_call(session, "_seal()", min(config.cell_timeout, max(deadline - time.monotonic(), 1.0)))
                if r.status != "ok":
                    run.error = f"could not seal the not-allowed guard: {r.reason}"
                    run.seconds = time.monotonic() - t_start
                    return run
            last_exercise = None
            last_check = {c.exercise: k for k, c in enumerate(cells) if c.role in ("check", "hidden")}
            for k, cell in enumerate(cells):
                if cell.role == "exercise":
                    last_exercise = cell.exercise
                    names = reference.exercises[cell.exercise].forbidden
                    if names:
                        r = _kernel_call(session, f"_forbid({cell.exercise!r}, {list(names)!r})",
                                         min(config.cell_timeout, max(deadline - time.monotonic(), 1.0)))
                        if r.status != "ok":
                            run.error = f"could not set up the not-allowed list of {cell.exercise}: {r.reason}"
                            break
                runs = [(None, cell.source)]
                if cell.role == "hidden":
                    runs = [(s, cell.source) for s in seeds.get(cell.exercise, [0])]
                for seed, source in runs:
                    remaining = deadline - time.monotonic()
                    if remaining <= 0:
                        run.error = out_of_time
                        break
                    if seed is not None:
                        r = _kernel_call(session, f"_set_hidden_seed({cell.exercise!r}, {int(seed)})",
                                         min(config.cell_timeout, remaining))
                        if r.status in ("timeout", "died"):
                            fault = (cell.exercise, _reason(r, "hidden"))
                            break
                        if r.status != "ok":
                            run.cell_errors.setdefault(cell.exercise, _reason(r, "hidden"))
                            continue
                    remaining = deadline - time.monotonic()
                    if remaining <= 0:
                        run.error = out_of_time
                        break
                    r = _run(session, source, min(config.cell_timeout, remaining))
                    got = _handovers(r.outputs)
                    for payload in got:
                        ok = (isinstance(payload, dict) and cell.role in ("check", "hidden")
                              and payload.get("id") == cell.exercise
                              and payload.get("part") == ("visible" if cell.role == "check" else "hidden"))
                        if not ok:
                            run.stray.append(payload)
                            continue
                        key = (cell.exercise, payload["part"], seed)
                        run.handovers.setdefault(key, []).append(payload)
                    if r.status == "error":
                        if cell.role in ("exercise", "check", "hidden"):
                            run.cell_errors.setdefault(cell.exercise, _reason(r, cell.role))
                        else:
                            after = f" (after exercise {last_exercise})" if last_exercise else ""
                            run.given_errors.append(f"given code cell {k + 1}{after} raised {r.ename}: {r.evalue}"[:300])
                    elif r.status == "timeout" and remaining < config.cell_timeout:
                        run.error = out_of_time          # cut short by the notebook's (or student's) time
                        break
                    elif r.status in ("timeout", "died"):
                        culprit = cell.exercise if cell.role != "given" else last_exercise
                        what = _reason(r, cell.role)
                        if cell.role == "given":
                            what = f"a given cell after your exercise: {what}"
                        fault = (culprit, what)
                        break
                if fault is not None or run.error is not None:
                    break
                if cell.exercise and reference.exercises[cell.exercise].forbidden and (
                        last_check.get(cell.exercise, k) == k and cell.role != "given"):
                    _kernel_call(session, "_allow()", min(config.cell_timeout, max(deadline - time.monotonic(), 1.0)))
        finally:
            session.shutdown()
        if fault is None or run.error is not None:
            run.seconds = time.monotonic() - t_start
            return run
        culprit, why = fault
        if culprit is None or culprit in stubbed:
            run.error = f"a given cell failed: {why}"
            run.seconds = time.monotonic() - t_start
            return run
        faults[culprit] = why
        stubbed.add(culprit)


def fresh_workdir(parent, submission_dir=None, max_bytes: int = 50 * 2**20) -> Path:
    """A throwaway working folder under ``parent``, holding a copy of the submission's other files."""
    wd = Path(tempfile.mkdtemp(prefix="work-", dir=parent))
    if submission_dir is not None:
        total = 0
        src = Path(submission_dir)
        for p in sorted(src.rglob("*")):
            if p.is_symlink() or not p.is_file() or p.suffix == ".ipynb":
                continue
            total += p.stat().st_size
            if total > max_bytes:
                break
            target = wd / p.relative_to(src)
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(p, target)
    return wd
