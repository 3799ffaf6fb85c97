"""Run a rebuilt notebook in a (sandboxed) kernel, cell by cell, and collect the answers handed over.

A fault costs one exercise, not the notebook: a cell that times out or kills its kernel fails the
exercise it belongs to (an exercise cell, its check, its hidden checks; a given cell that dies is
charged to the last exercise before it), and the notebook is run again from the start in a fresh
kernel with that exercise's cell replaced by its stub, so the other exercises are still graded.

Hidden checks run last, after every other cell, each with its exercise's guard (its allowed list) set again:
once the student's code has been called on hidden inputs it may hold them, so nothing the kernel says
after that reaches the feedback as text.  A hidden check's error is reported by its type (a built-in
exception's name, or "an exception") and a dead kernel without its exit code; when a hidden check
faults, the rerun (which shares the working folder, where the inputs may have been written) only
runs the remaining hidden checks for their answers: what the other cells gave is taken from the
run before the first hidden check, and the rerun's own errors and outputs of those cells are dropped.
"""
from __future__ import annotations

import json
import shutil
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

from ..exercises import HANDOVER_MIME
from .notebook import Reference, rebuild, release_code_cell

__all__ = ["NotebookRun", "run_notebook", "SessionConfig", "side_files", "fresh_workdir", "error_type"]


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


#: The most hand-overs kept of one cell's run (a check hands over one; more is a failure either way).
MAX_HANDOVERS_PER_CELL = 2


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


def error_type(ename) -> str:
    """An exception's class name as the feedback may show it after a hidden check: a built-in
    exception's name, else "an exception" (a class made at run time could be named after the inputs)."""
    import builtins

    found = getattr(builtins, str(ename), None) if str(ename).isidentifier() else None
    return str(ename) if isinstance(found, type) and issubclass(found, BaseException) else "an exception"


def _reason(r, role: str, tainted: bool = False) -> str:
    """What went wrong in a cell, for the feedback; ``tainted``: after a hidden check, no text of the kernel."""
    if r.status == "error":
        what = {"exercise": "your cell", "check": "the check", "hidden": "a hidden check"}.get(role, "the cell")
        if role == "hidden":                 # the message could carry the hidden inputs: the type only
            return f"{what} raised {error_type(r.ename)} (on inputs you do not see)"
        return f"{what} raised {r.ename}: {r.evalue}".rstrip(": ")
    if tainted or role == "hidden":          # an exit code or signal chosen by the code is a message too
        return {"timeout": "timed out", "died": "the kernel died"}.get(r.status, r.status)
    return r.reason or r.status


# A hidden check runs, at the end, on the names the notebook had where the check stands (a later cell
# may rebind a helper the student's function calls): the namespace is noted there, and put back
# before the check (a function's globals are that same namespace, so it sees the noted names).
_NOTE_NAMESPACE = ("get_ipython().__dict__.setdefault('_course_lib_namespaces', {{}})[{k}] = "
                   "dict(get_ipython().user_ns)")
_BACK_TO_NAMESPACE = ("(lambda ip, noted: ip.user_ns.clear() or ip.user_ns.update(noted))"
                      "(get_ipython(), get_ipython()._course_lib_namespaces[{k}])")


def _records(cell_errors: dict, given_errors: list, handovers: dict) -> tuple:
    """A copy of what a run's cells gave."""
    return dict(cell_errors), list(given_errors), {k: list(v) for k, v in handovers.items()}


def _keeper():
    """An output filter keeping only answer hand-overs, at most MAX_HANDOVERS_PER_CELL of them."""
    kept = []

    def keep(out: dict) -> bool:
        if out.get("msg_type") not in ("display_data", "execute_result", "update_display_data") or \
                HANDOVER_MIME not in (out.get("data") or {}) or len(kept) >= MAX_HANDOVERS_PER_CELL:
            return False
        kept.append(True)
        return True

    return keep


def _kernel_call(session, call: str, timeout: float, module: str = "exercises"):
    """Call a function of course_lib.exercises (the seal, the hidden seeds) or course_lib.guard in the kernel."""
    return _run(session, f"import course_lib.{module} as __cl_ex\n__cl_ex.{call}\ndel __cl_ex", timeout)


def _run(session, code: str, timeout: float):
    """session.run, with anything the kernel's messages make the client raise turned into a dead kernel."""
    from .sandbox import CellResult

    try:
        return session.run(code, timeout, output_filter=_keeper())
    except Exception as exc:  # noqa: BLE001 - malformed or replayed messages from a student's kernel
        try:
            session.shutdown()
        except Exception:  # noqa: BLE001
            pass
        return CellResult("died", reason=f"the kernel sent unreadable messages ({type(exc).__name__}) and was stopped")


def run_notebook(reference: Reference, answers: dict, workdir, config: SessionConfig, *,
                 seeds: dict | None = None, env: dict | None = None, session_factory=None,
                 stop_at: tuple | None = None, keep_demos: bool = False) -> NotebookRun:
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
    keep_demos : bool
        Run the given cells tagged ``demo`` as well (the keys are made so, from the notebook as students
        run it); by default :func:`~.notebook.rebuild` leaves them out.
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
    tainted = False                 # a hidden check has run (in this kernel, or before a rerun in this folder)
    carried = None                  # what the cells before the hidden checks gave, when a hidden check faulted
    while True:
        attempts += 1
        run = NotebookRun(faults=dict(faults), restarts=attempts - 1)
        if carried is not None:     # a rerun only for the remaining hidden checks: the rest is known, untainted
            run.cell_errors, run.given_errors, run.handovers = _records(*carried)
        before_hidden = None
        cells = rebuild(reference, answers, stubbed, keep_demos=keep_demos)
        # every cell in order, a hidden check only noting the namespace where it stands; the hidden checks last
        plan = [(k, "note" if c.role == "hidden" else "run") for k, c in enumerate(cells)]
        plan += [(k, "run") for k, c in enumerate(cells) if c.role == "hidden"]
        fault = None
        session = session_factory(workdir, config, kenv)

        def guard(call: str):
            return _kernel_call(session, call, min(config.cell_timeout, max(deadline - time.monotonic(), 1.0)),
                                module="guard")

        try:
            try:
                session.start()
            except Exception as exc:  # noqa: BLE001 - a kernel that cannot start is reported, not raised
                run.error = f"the kernel could not start: {type(exc).__name__}: {str(exc)[:200]}"
                run.seconds = time.monotonic() - t_start
                return run
            if any(not e.manual for e in reference.exercises.values()):      # before any of the notebook's code
                r = _kernel_call(session, "_seal()", min(config.cell_timeout, max(deadline - time.monotonic(), 1.0)))
                if r.status != "ok":
                    run.error = f"could not seal the exercise guard: {r.reason}"
                    run.seconds = time.monotonic() - t_start
                    return run
            last_exercise = None
            last_check = {c.exercise: k for k, c in enumerate(cells) if c.role == "check"}
            for k, step in plan:
                cell = cells[k]
                if step == "note" or cell.role == "hidden":
                    r = _run(session, (_NOTE_NAMESPACE if step == "note" else _BACK_TO_NAMESPACE).format(k=k),
                             min(config.cell_timeout, max(deadline - time.monotonic(), 1.0)))
                    if r.status in ("timeout", "died"):
                        fault = (cell.exercise, _reason(r, cell.role, tainted))
                        break
                    if step == "note":
                        continue
                ex = reference.exercises[cell.exercise] if cell.exercise else None
                guarded = ex is not None and not ex.manual
                if cell.role == "exercise":
                    last_exercise = cell.exercise
                if cell.role in ("exercise", "hidden") and guarded:
                    r = guard(f"_forbid({cell.exercise!r}, {list(ex.allowed)!r}, {list(ex.denied)!r})")
                    if r.status != "ok":
                        why = "it failed after a hidden check" if tainted else r.reason
                        run.error = f"could not set up the allowed list of {cell.exercise}: {why}"
                        break
                runs = [(None, cell.source)]
                if cell.role == "hidden":
                    if before_hidden is None:
                        before_hidden = _records(run.cell_errors, run.given_errors, run.handovers)
                    tainted = True
                    runs = [(s, cell.source) for s in seeds.get(cell.exercise, [0])]
                record = carried is None or cell.role == "hidden"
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
                    got = _handovers(r.outputs) if record else []
                    for payload in got:
                        ok = (isinstance(payload, dict) and cell.role in ("check", "hidden")
                              and payload.get("id") == cell.exercise
                              and payload.get("part") == ("visible" if cell.role == "check" else "hidden"))
                        if not ok:
                            run.stray.append(payload)
                            continue
                        key = (cell.exercise, payload["part"], seed)
                        run.handovers.setdefault(key, []).append(payload)
                    if r.status == "error" and not record:
                        pass
                    elif r.status == "error":
                        if cell.role in ("exercise", "check", "hidden"):
                            run.cell_errors.setdefault(cell.exercise, _reason(r, cell.role))
                        else:
                            after = f" (after exercise {last_exercise})" if last_exercise else ""
                            where = release_code_cell(reference, cell.index)
                            run.given_errors.append(f"given code cell {where}{after} raised {r.ename}: {r.evalue}"[:300])
                    elif r.status == "timeout" and remaining < config.cell_timeout:
                        run.error = out_of_time          # cut short by the notebook's (or student's) time
                        break
                    elif r.status in ("timeout", "died"):
                        culprit = cell.exercise if cell.role != "given" else last_exercise
                        what = _reason(r, cell.role, tainted)
                        if cell.role == "given":
                            what = f"a given cell after your exercise: {what}"
                        fault = (culprit, what)
                        break
                if fault is not None or run.error is not None:
                    break
                if guarded and (cell.role == "hidden" or (cell.role != "given" and last_check.get(cell.exercise, k) == k)):
                    guard("_allow()")
        finally:
            session.shutdown()
        if fault is None or run.error is not None:
            run.seconds = time.monotonic() - t_start
            return run
        culprit, why = fault
        if carried is None and before_hidden is not None:
            carried = before_hidden
        if culprit is None or culprit in stubbed:
            run.error = f"a given cell failed: {why}"
            run.seconds = time.monotonic() - t_start
            return run
        faults[culprit] = why
        stubbed.add(culprit)


def side_files(submission_dir, max_bytes: int = 50 * 2**20) -> list[Path]:
    """The files of a submission its kernel sees (every file but the notebooks and symbolic links, in
    name order, until ``max_bytes``): what :func:`fresh_workdir` copies and the hidden seed covers."""
    out, total = [], 0
    src = Path(submission_dir)
    for p in sorted(src.rglob("*")):
        if p.is_symlink() or not p.is_file() or p.suffix == ".ipynb":
            continue
        total += p.stat().st_size
        if total > max_bytes:
            break
        out.append(p)
    return out


def fresh_workdir(parent, submission_dir=None) -> Path:
    """A throwaway working folder under ``parent``, holding a copy of the submission's other files."""
    wd = Path(tempfile.mkdtemp(prefix="work-", dir=parent))
    if submission_dir is not None:
        src = Path(submission_dir)
        for p in side_files(src):
            target = wd / p.relative_to(src)
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(p, target)
    return wd
