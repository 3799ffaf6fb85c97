"""Wall time of grading: one complete correct submission of every course notebook, and a class.

    python benchmarks/grading.py                 # one submission, cold cache then warm cache
    python benchmarks/grading.py --class 10      # also a class of 10 such submissions with -j 2
    python benchmarks/grading.py --no-sandbox    # the same without bubblewrap (the sandbox's cost)

Targets (second grading red-team issue): one full submission graded in under 30 s of wall time with a
warm cache and under 60 s cold on a quiet 2-core machine (both cores may be used; the load average is
printed before and after); a class of 10 with -j 2 in under 15 minutes.  "Cold" includes the trusted run
of every reference notebook (once per grading session, then cached on disk: "warm").  The per-notebook
split is each notebook's own wall time (notebooks run two at a time, so they add up to more than the
total).  The reference for the ratio is running the same notebooks once with nbval-style execution
(the cost of any grader that must execute the notebook at all).
"""
from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
NB_DIR = ROOT / "notebooks"


def _plain_execution() -> float:
    """Run every notebook once in a plain kernel (nbclient, no grader): the cost of executing at all."""
    import nbformat
    from nbclient import NotebookClient

    t0 = time.perf_counter()
    for path in sorted(NB_DIR.glob("*.ipynb")):
        nb = nbformat.read(path, as_version=4)
        NotebookClient(nb, timeout=600, kernel_name="python3",
                       resources={"metadata": {"path": str(NB_DIR)}}).execute()
    return time.perf_counter() - t0


def _one(grader, folder, student):
    t0 = time.perf_counter()
    report = grader.grade(folder, student)
    return time.perf_counter() - t0, report


def main(argv=None) -> int:
    from course_lib.grading import Grader
    from course_lib.grading.classroom import grade_class

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--class", dest="klass", type=int, default=0, help="also grade a class of N copies with -j 2")
    p.add_argument("--no-sandbox", action="store_true")
    args = p.parse_args(argv)
    print("load average (1, 5, 15 min) before: " + ", ".join(f"{x:.2f}" for x in os.getloadavg()))
    with tempfile.TemporaryDirectory(prefix="bench-grading-") as tmp:
        tmp = Path(tmp)
        sub = tmp / "class" / "s00"
        sub.mkdir(parents=True)
        for nb in NB_DIR.glob("*.ipynb"):
            shutil.copy2(nb, sub / nb.name)
        cache = tmp / "cache"
        kw = dict(secret="benchmark", sandbox=not args.no_sandbox, cache_dir=cache, jobs=2)
        t0 = time.perf_counter()
        grader = Grader(NB_DIR, **kw)
        setup = time.perf_counter() - t0
        cold, report = _one(grader, sub, "s00")
        ok = report.passed
        print(f"grader setup (numba cache warm-up): {setup:.1f} s")
        print(f"one full submission, cold cache (reference runs included): {cold:.1f} s "
              f"{'PASS' if cold < 60 else 'FAIL'} (target 60 s); all exercises passed: {ok}")
        grader2 = Grader(NB_DIR, **kw)
        warm, report2 = _one(grader2, sub, "s00")
        print(f"one full submission, warm cache: {warm:.1f} s {'PASS' if warm < 30 else 'FAIL'} (target 30 s)")
        print("per-notebook wall time (warm):")
        for nb in report2.notebooks:
            print(f"  {nb.name:28s} {nb.seconds:6.1f} s  {sum(e.result == 'pass' for e in nb.exercises)}/"
                  f"{sum(e.result != 'manual' for e in nb.exercises)} passed")
        plain = _plain_execution()
        print(f"reference: every notebook run once, one after the other, in a plain kernel: {plain:.1f} s; "
              f"ratio warm grading / plain run = {warm / plain:.2f}")
        if args.klass:
            for k in range(1, args.klass):
                shutil.copytree(sub, tmp / "class" / f"s{k:02d}")
            t0 = time.perf_counter()
            res = grade_class(tmp / "class", tmp / "book.csv", reference_dir=NB_DIR, jobs=2, **{
                k: v for k, v in kw.items() if k != "jobs"}, progress_stream=sys.stdout)
            wall = time.perf_counter() - t0
            n_ok = sum(r.passed for r in res.reports.values())
            print(f"class of {args.klass} with -j 2: {wall:.0f} s ({wall / 60:.1f} min) "
                  f"{'PASS' if wall < 900 else 'FAIL'} (target 15 min); {n_ok}/{args.klass} fully passed")
    print("load average (1, 5, 15 min) after: " + ", ".join(f"{x:.2f}" for x in os.getloadavg()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
