"""The guard of an exercise (its allowed list) lives only while its own cells run, in a real IPython kernel.

A student's kernel switches an exercise's guard on for its exercise cell and its check cells
(``course_lib.exercises`` registers an IPython pre_run_cell hook) and off after every cell (post_run_cell,
which IPython runs when a cell raised or was interrupted too).  What runs between cells, a widget's
callback reached by a message from the browser, never meets a guard: here a slider's callback, written in
the notebook like those of notebooks 05 and 06, calls a course_lib function the exercise does not allow; the slider is moved the way
JupyterLab moves it, by a ``comm_msg`` on the shell channel.
"""
from __future__ import annotations

import os
import time

import pytest

jupyter_client = pytest.importorskip("jupyter_client")
pytest.importorskip("ipywidgets")

SETUP = """
import numpy as np
import ipywidgets
from course_lib.chaos import departure_time
from course_lib.exercises import check
t = np.linspace(0.0, 1.0, 11)
q = np.outer(t, [1.0, 0.0])

def probe():
    try:
        return f"ok {departure_time(t, q, np.zeros(2), 0.55):.1f}"
    except Exception as exc:
        return f"{type(exc).__name__}: {exc}"

seen = []
slider = ipywidgets.IntSlider(0)
slider.observe(lambda change: seen.append(probe()), names="value")
print(slider.model_id)
"""
EXERCISE = """# EXERCISE ex05_9 [compute, 1 point]: assign to `t_exit` the first time q leaves 0.55 rad
# BEGIN SOLUTION
{body}
# END SOLUTION"""
CHECK = "# NBVAL_CHECK_OUTPUT\n# CHECK ex05_9\nprint(probe())"
OK = "ok 0.6"
REFUSED = ("NotAllowedError: course_lib.chaos.departure_time is not allowed in ex05_9, which allows nothing of "
           "course_lib: write this part yourself")


@pytest.fixture(scope="module")
def kernel():
    env = {k: v for k, v in os.environ.items() if k != "COURSE_LIB_GRADING"}
    km, kc = jupyter_client.manager.start_new_kernel(kernel_name="python3", env=env)
    try:
        out = _run(kc, SETUP)
        assert out["status"] == "ok", out
        kc.slider_id = out["stdout"].strip()
        yield km, kc
    finally:
        kc.stop_channels()
        km.shutdown_kernel(now=True)


def _collect(kc, msg_id: str, out: dict, timeout: float = 60) -> dict:
    """The cell's stdout and its error name, read from iopub until the kernel is idle again."""
    end = time.monotonic() + timeout
    while True:
        msg = kc.get_iopub_msg(timeout=max(end - time.monotonic(), 0.1))
        if msg["parent_header"].get("msg_id") != msg_id:
            continue
        kind, content = msg["msg_type"], msg["content"]
        if kind == "stream" and content["name"] == "stdout":
            out["stdout"] += content["text"]
        elif kind == "error":
            out["ename"] = content["ename"]
        elif kind == "status" and content["execution_state"] == "idle":
            return out


def _reply(kc, msg_id: str, timeout: float = 60) -> dict:
    """The shell reply to ``msg_id`` (replies to the start-up's kernel_info requests may still be queued)."""
    end = time.monotonic() + timeout
    while True:
        reply = kc.get_shell_msg(timeout=max(end - time.monotonic(), 0.1))
        if reply["parent_header"].get("msg_id") == msg_id:
            return reply


def _run(kc, code: str, timeout: float = 60) -> dict:
    msg_id = kc.execute(code)
    out = _collect(kc, msg_id, {"stdout": "", "ename": None}, timeout)
    out["status"] = _reply(kc, msg_id, timeout)["content"]["status"]
    return out


def _move_slider(kc, value: int) -> str:
    """Move the slider as the browser does (a comm message, outside any cell); what its callback got."""
    msg = kc.session.msg("comm_msg", {"comm_id": kc.slider_id,
                                      "data": {"method": "update", "state": {"value": value}, "buffer_paths": []}})
    kc.shell_channel.send(msg)
    out = _run(kc, "print(seen[-1] if seen else 'the callback did not run')")   # handled after the comm message
    assert out["status"] == "ok", out
    return out["stdout"].strip()


@pytest.mark.slow
def test_the_guard_is_on_in_the_exercise_cell_and_off_once_it_has_raised(kernel):
    _, kc = kernel
    stub = 'raise NotImplementedError("Exercise ex05_9: not attempted yet")'
    out = _run(kc, EXERCISE.format(body=f"print(probe())\n{stub}"))
    assert out["stdout"].strip() == REFUSED and out["ename"] == "NotImplementedError", out
    assert _move_slider(kc, 1) == OK


def test_the_guard_is_off_once_the_exercise_cell_is_interrupted(kernel):
    km, kc = kernel
    msg_id = kc.execute(EXERCISE.format(body='print("started", flush=True)\nimport time\ntime.sleep(120)'))
    out = {"stdout": "", "ename": None}
    end = time.monotonic() + 60
    while "started" not in out["stdout"]:
        msg = kc.get_iopub_msg(timeout=max(end - time.monotonic(), 0.1))
        if msg["parent_header"].get("msg_id") == msg_id and msg["msg_type"] == "stream":
            out["stdout"] += msg["content"]["text"]
    km.interrupt_kernel()
    _collect(kc, msg_id, out)
    assert _reply(kc, msg_id)["content"]["status"] == "error"
    assert out["ename"] == "KeyboardInterrupt", out
    assert _move_slider(kc, 2) == OK


def test_the_check_cell_puts_the_guard_back_and_a_following_cell_runs_without_it(kernel):
    _, kc = kernel
    assert _run(kc, EXERCISE.format(body="t_exit = 0.6"))["status"] == "ok"
    assert _move_slider(kc, 3) == OK                          # between the exercise and its check
    assert _run(kc, CHECK)["stdout"].strip() == REFUSED
    assert _move_slider(kc, 4) == OK                          # after the check, the last cell of Run All
    assert _run(kc, "print(probe())")["stdout"].strip() == OK   # a cell of the notebook's own
    assert _run(kc, CHECK)["stdout"].strip() == REFUSED       # the check, run again after another cell
    assert _move_slider(kc, 5) == OK
