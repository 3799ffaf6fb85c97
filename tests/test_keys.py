"""Self-check keys say right or wrong and nothing else, and the self-check and the grader agree.

* every key of the student release (built by the real command line) is decoded: it holds the kind, the
  shape, the tolerances, one bit per entry and a hash, and its other fields are those of a key of any
  answer of that shape at any magnitude (2**k and 10**k), so nothing in it tells the answer's exponent,
  range or digits; the bit depends only on where the answer falls inside a cell;
* an answer within the tolerance always passes, one more than 3.2 tolerances away never does, and the
  self-check (through the key) and the grader's comparison give the same verdict on both sides of the
  real edge of a cell;
* a predict exercise's check records the prediction and judges nothing; an old key asks to re-download.
"""
from __future__ import annotations

import base64
import json
import math
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from course_lib import exercises
from course_lib.answer_grid import cells, grid_bits, match_entries
from course_lib.exercises import check, make_key, read_key
from course_lib.grading.answers import Comparer, compare

ROOT = Path(__file__).resolve().parents[1]
KEY_RE = re.compile(r'\bcheck\(\s*"(ex\d{2}_\d+)".*?key="(ck\d:[A-Za-z0-9_\-]+)"', re.S)
FIELDS = {"array": {"k", "r", "a", "s", "g", "h"}, "sympy": {"k", "r", "a", "s", "g", "h"},
          "bool": {"k", "h"}, "predict": {"k", "t", "s"}}     # a yes/no prediction has no shape
# tolerance pairs of the notebooks' checks, the defaults, and the edge cases (atol = 0, rtol = 0)
TOLERANCES = [(1e-9, 1e-12), (1e-6, 1e-9), (1e-6, 1e-6), (1e-9, 1e-9), (1e-10, 1e-12), (1e-8, 1e-10),
              (1e-12, 1e-15), (1e-9, 0.0), (0.0, 1e-12), (0.0, 1e-9), (1e-3, 1e-6)]
EXPECTED = [19.62, -250.0, 3e-4, 0.0, 1.0, -1e-7, 6.02e23, 1.234e-15, 0.1092, 36.0]


@pytest.fixture
def cheap_keys(monkeypatch):
    """Keys with a one-round hash: for tests that read a key's other fields or build many keys."""
    monkeypatch.setattr(exercises, "_KEY_ITERATIONS", 1)


def _fields(key: str) -> dict:
    raw = key.split(":", 1)[1]
    return json.loads(base64.urlsafe_b64decode(raw + "=" * (-len(raw) % 4)))


def _tolerances(rest: str) -> tuple[float, float]:
    """The rtol and atol of a check call (the defaults of check when not given)."""
    r = re.search(r"\brtol\s*=\s*([0-9.e+-]+)", rest)
    a = re.search(r"\batol\s*=\s*([0-9.e+-]+)", rest)
    return float(r[1]) if r else 1e-9, float(a[1]) if a else 1e-12


@pytest.fixture(scope="module")
def release_keys(tmp_path_factory):
    out = tmp_path_factory.mktemp("release")
    done = subprocess.run([sys.executable, "-m", "course_lib", "release", str(out / "course"), "--notebooks-only"],
                          cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    keys = []
    for path in sorted((out / "course").glob("*.ipynb")):
        for cell in json.loads(path.read_text())["cells"]:
            src = "".join(cell["source"])
            if cell["cell_type"] == "code" and "# CHECK " in src:
                m = KEY_RE.search(src)
                assert m, f"{path.name}: a check cell without a key: {src[:200]}"
                keys.append((path.name, m[1], m[2], *_tolerances(src.replace(m[2], ""))))
    assert len(keys) >= 30
    return keys


@pytest.mark.slow
def test_every_release_key_holds_no_magnitude(release_keys, cheap_keys):
    rng = np.random.default_rng(26)
    for name, ex_id, key, rtol, atol in release_keys:
        where = f"{name} {ex_id}"
        meta = read_key(ex_id, key)
        assert key.startswith("ck3:"), where
        assert set(meta) == FIELDS[meta["k"]] or meta == {"k": "predict", "t": "bool"}, (where, meta)
        if meta["k"] in ("bool", "predict"):
            assert meta["k"] == "predict" or len(meta["h"]) == 32
            continue
        assert (meta["r"], meta["a"]) == (rtol, atol), where
        assert re.fullmatch(r"[01]*", meta["g"]) and len(meta["g"]) == math.prod(meta["s"]), where
        # the fields other than the hash and the bits are those of a key of any answer of that shape,
        # whatever its magnitude: they cannot tell the answer's exponent, range or digits
        own = {k: v for k, v in meta.items() if k not in ("h", "g", "k")}
        for k in (-40, -9, -1, 0, 3, 17, 60):
            for scale in (2.0 ** k, 10.0 ** (k / 2)):
                other = rng.standard_normal(meta["s"]) * scale
                got = read_key(ex_id, make_key(ex_id, other, rtol=rtol, atol=atol))
                assert {k_: v for k_, v in got.items() if k_ not in ("h", "g", "k")} == own, (where, k)
                assert len(got["g"]) == len(meta["g"])


def _shifted(x: float, cells: int, rtol: float, atol: float) -> float:
    """The number whose coordinate y (docs/exercises.md) is that of x plus a whole number of cells."""
    r = max(rtol, 1e-12)
    h, c = 4.0 * 1.05 * r / (1.0 - r), atol / r
    y = math.copysign(math.log1p(abs(x) / c), x) / h + cells
    return math.copysign(c * math.expm1(abs(y) * h), y)


@pytest.mark.parametrize("rtol, atol", [(1e-9, 1e-12), (1e-6, 1e-9), (1e-3, 1e-3)])
def test_the_bit_depends_only_on_the_place_inside_a_cell(rtol, atol):
    rng = np.random.default_rng(7)
    x = rng.uniform(0.5, 2.0, 200) * 10.0 ** rng.integers(-3, 4, 200)
    span = int(5 / (4.2 * rtol))
    n = rng.integers(-span, span, 200)
    # whole cells, up to 5 / (4.2 rtol) of them, change the magnitude by up to a factor e^5 = 150 ...
    far = np.array([_shifted(float(v), int(k), rtol, atol) for v, k in zip(x, n)])
    # ... and leave the bits alone (a point within 1e-3 of a cell's quarter can round either way)
    assert np.mean([a == b for a, b in zip(grid_bits(x, rtol, atol), grid_bits(far, rtol, atol))]) > 0.99
    # while the bits of one magnitude are balanced: the bit is one bit of the place in a cell, not a range
    assert 0.4 < grid_bits(x, rtol, atol).count("1") / x.size < 0.6


@pytest.mark.parametrize("answer", [19.62, 123456.789, -0.1092, [3.14159, 2.71828], [[0.5772, 1.4142], [6.674, 9.81]]])
def test_no_digit_string_of_the_answer_in_the_key(answer, cheap_keys):
    key = make_key("ex00_1", answer, rtol=1e-6, atol=1e-9)
    meta = read_key("ex00_1", key)
    assert "e" not in meta                                   # no exponent field, as ck2 had
    text = json.dumps({k: v for k, v in meta.items() if k != "h"})
    for v in np.ravel(answer):
        digits = f"{abs(v):.15g}".replace(".", "").lstrip("0")
        for n in range(3, len(digits) + 1):
            assert digits[:n] not in text, (v, digits[:n], text)


@pytest.mark.parametrize("rtol, atol", TOLERANCES)
def test_within_the_tolerance_passes_beyond_three_fails(rtol, atol):
    rng = np.random.default_rng(2026)
    for x in EXPECTED:
        tol = atol + rtol * abs(x)
        if tol == 0:
            continue                                 # atol = 0 at x = 0: only 0 itself (the test below)
        inside = x + tol * np.concatenate([rng.uniform(-1, 1, 400), [-1.0, 1.0, 0.0]])
        inside = inside[np.isclose(inside, x, rtol=rtol, atol=atol)]        # the grader's old rule, exactly
        assert match_entries(np.full(inside.shape, x), inside, rtol=rtol, atol=atol).all(), (x, rtol, atol)
        wide = atol + max(rtol, 1e-12) * abs(x)          # rtol below 1e-12 counts as 1e-12
        far = x + wide * np.concatenate([rng.uniform(3.2, 50, 200), -rng.uniform(3.2, 50, 200)])
        assert not match_entries(np.full(far.shape, x), far, rtol=rtol, atol=atol).any(), (x, rtol, atol)


@pytest.mark.parametrize("rtol, atol", TOLERANCES + [(0.0, 0.0)])
def test_the_graders_cell_numbers_are_the_keys_cell_texts(rtol, atol):
    """The grader compares cell numbers, the key hashes cell texts: the same verdict, entry by entry."""
    rng = np.random.default_rng(11)
    ref = np.concatenate([rng.normal(size=300) * 10.0 ** rng.integers(-12, 12, 300), [0.0, 0.0, 1.0, -1.0]])
    tol = atol + max(rtol, 1e-12) * np.abs(ref)
    got = ref + tol * rng.uniform(-4, 4, ref.size)
    got[-4:] = [0.0, -1e-300, 1.0, 1.0]
    bits = grid_bits(ref, rtol, atol)
    texts = np.array([a == b for a, b in zip(cells(ref, rtol, atol, bits), cells(got, rtol, atol, bits))])
    numbers = match_entries(ref, got, rtol=rtol, atol=atol)
    assert (texts == numbers).all()
    assert 0 < numbers.sum() < numbers.size or rtol == atol == 0      # both sides of the edges were drawn


def test_exact_tolerances_hash_the_value_itself():
    assert match_entries([36.0], [36.0], rtol=0, atol=0).all()
    assert not match_entries([36.0], [np.nextafter(36.0, 37.0)], rtol=0, atol=0).any()
    assert match_entries([0.0], [-0.0], rtol=0, atol=0).all()
    # atol = 0: nothing but 0 is close to 0, and the sign counts
    assert not match_entries([0.0, 2.0], [1e-300, -2.0], rtol=1e-9, atol=0).any()


def _edge(x: float, rtol: float, atol: float, direction: float) -> tuple[float, float]:
    """The last float that matches x going in ``direction``, and the first that does not (bisection)."""
    tol = atol + rtol * abs(x)
    inside, outside = x, x + direction * 4 * tol
    assert not match_entries([x], [outside], rtol=rtol, atol=atol)[0]
    for _ in range(200):
        mid = 0.5 * (inside + outside)
        if mid in (inside, outside):
            break
        if match_entries([x], [mid], rtol=rtol, atol=atol)[0]:
            inside = mid
        else:
            outside = mid
    return inside, outside


@pytest.mark.parametrize("x, rtol, atol", [(19.62, 1e-6, 1e-9), (-250.0, 1e-9, 1e-12), (0.0, 1e-9, 1e-9),
                                           (2.5e-3, 1e-9, 0.0)])
def test_self_check_and_grader_agree_on_both_sides_of_the_edge(x, rtol, atol, capsys):
    key = make_key("ex00_1", x, rtol=rtol, atol=atol)
    tol = atol + rtol * abs(x)
    for direction in (1.0, -1.0):
        inside, outside = _edge(x, rtol, atol, direction)
        assert tol <= abs(inside - x) < 3.2 * tol                # wider than the tolerance, never 3.2 times
        ok, why = compare("ex00_1", "array", np.array(inside), "array", np.array(inside), rtol=rtol, atol=atol)
        assert ok, why
        ok, _ = compare("ex00_1", "array", np.array(x), "array", np.array(inside), rtol=rtol, atol=atol)
        assert ok
        check("ex00_1", inside, key=key, rtol=rtol, atol=atol)
        assert capsys.readouterr().out == "ex00_1: correct\n"
        ok, why = compare("ex00_1", "array", np.array(x), "array", np.array(outside), rtol=rtol, atol=atol)
        assert not ok and "wrong value" in why
        with pytest.raises(AssertionError, match="not correct yet"):
            check("ex00_1", outside, key=key, rtol=rtol, atol=atol)


def test_the_grader_worker_compares_by_the_same_rule():
    """The comparison worker (a separate interpreter, loading the grid module by file) agrees too."""
    x, rtol, atol = 19.62, 1e-6, 1e-9
    inside, outside = _edge(x, rtol, atol, 1.0)
    ref = {"t": "array", "shape": [2], "data": [x, 0.0]}
    comparer = Comparer()
    try:
        for got, want in (([inside, 0.0], True), ([outside, 0.0], False), ([x, 5e-10], True)):
            ok, why = comparer.compare("ex00_1", ref, {"t": "array", "shape": [2], "data": got}, rtol=rtol, atol=atol)
            assert ok is want, (got, why)
    finally:
        comparer.close()


def test_predict_check_records_and_does_not_judge(capsys, cheap_keys):
    key = make_key("ex04_1", 1, rtol=1e-9, atol=1e-12, predict=True)
    assert read_key("ex04_1", key) == {"k": "predict", "t": "array", "s": []}   # nothing of the answer
    for guess in (1, 2, 4):
        check("ex04_1", guess, key=key)
    assert capsys.readouterr().out == "".join(
        f"ex04_1: prediction recorded: {g}; the cells below show what happens\n" for g in (1, 2, 4))
    yes_no = make_key("ex03_3", True, predict=True)
    assert read_key("ex03_3", yes_no) == {"k": "predict", "t": "bool"}
    check("ex03_3", False, key=yes_no)
    assert capsys.readouterr().out == "ex03_3: prediction recorded: False; the cells below show what happens\n"
    with pytest.raises(AssertionError, match="True or False"):
        check("ex03_3", 1.0, key=yes_no)
    with pytest.raises(AssertionError, match="wrong shape"):
        check("ex04_1", [1, 2], key=key)
    with pytest.raises(AssertionError, match="not attempted yet"):
        check("ex04_1", None, key=key)


def test_release_stores_the_prediction_line_without_a_value():
    from course_lib.grading import notebook as nbmod

    ref = nbmod.read_reference(ROOT / "notebooks" / "04_energy.ipynb")
    released = nbmod.release_notebook(ref)
    outputs = {}
    for cell in released["cells"]:
        m = re.search(r"^# CHECK (ex\d{2}_\d+)", "".join(cell["source"]), re.M)
        if m:
            outputs[m[1]] = "".join(cell["outputs"][0]["text"])
    assert outputs["ex04_1"] == "ex04_1: prediction recorded: <your prediction>; the cells below show what happens\n"
    assert outputs["ex04_2"] == "ex04_2: correct\n"


def test_an_old_key_asks_to_download_the_notebook_again():
    old = "ck2:" + base64.urlsafe_b64encode(json.dumps({"k": "array", "r": 1e-6, "a": 1e-9, "s": [], "e": [4],
                                                        "g": "0", "h": "0" * 32}).encode()).decode().rstrip("=")
    for answer in (19.62, -19.62):
        with pytest.raises(ValueError, match=r"Exercise ex00_1: this check cell's key is of an older format "
                                             r"\(ck2\).*Download the current version of this notebook"):
            check("ex00_1", answer, key=old)
    with pytest.raises(ValueError, match=r"of a newer format \(ck9\).*Update course_lib"):
        check("ex00_1", 19.62, key="ck9:" + old[4:])


def test_the_nbval_sanitizer_reads_any_prediction_as_the_stored_line():
    """nbval (make test) compares a predict check's fresh line with the stored one through the sanitizer."""
    text = (ROOT / "notebooks" / "nbval_sanitize.cfg").read_text()
    rules = re.findall(r"^regex: (.*)\nreplace: (.*)$", text, re.M)

    def sanitized(line):
        for regex, replace in rules:
            line = re.sub(regex, replace, line)
        return line

    stored = exercises.stored_check_output("ex04_1", "predict")
    for value in ("1", "2", "True", "[1. 2.]"):
        fresh = exercises.PREDICTION_RECORDED.format(id="ex04_1", value=value) + "\n"
        assert sanitized(fresh) == sanitized(stored)
    assert sanitized("ex04_2: not correct yet\n") != sanitized(exercises.stored_check_output("ex04_2", "compute"))
