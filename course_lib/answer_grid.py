"""The grid on which a numeric answer is compared with the expected one: by the self-check (through a key,
``course_lib.exercises.make_key``) and by the grader (``course_lib.grading.answers``), with one rule.

Every entry x is mapped by one transform, the same for every answer,

    y = sign(x) log1p(|x| / c) / h,    c = atol / rtol,  h = 4.2 rtol / (1 - rtol)

(with atol = 0: y = ln|x| / h, the sign kept apart), so that a unit of y is about 4.2 (atol + rtol |x|)
whatever the magnitude of x, and the whole tolerance interval of x, ``|a - x| <= atol + rtol |x|``, lies
within a quarter unit of y(x).  Two grids of unit cells in y are offset by half a cell; an expected entry
uses the grid on which it lies in the middle half of its cell (one bit, :func:`grid_bits`).  An answer
matches when each entry lies in the cell of the expected entry (:func:`match_entries`): always within the
tolerance, never more than 3/4 of a cell away (about 3.2 tolerances).  Nothing here depends on the
answer's magnitude but the cell number itself, which a key keeps only inside a slow salted hash.

This module imports nothing of course_lib (the grader's comparison worker loads it by file).
"""
from __future__ import annotations

import math

import numpy as np

__all__ = ["cells", "grid_bits", "match_entries"]

#: Tolerances below this relative one are read as it: finer grids are not resolved reliably in float64.
_MIN_RTOL = 1e-12
#: The cell is this much wider than the tolerance needs, a margin against rounding in the transform.
_GRID_MARGIN = 1.05


def _grid(rtol: float, atol: float) -> tuple[float, float]:
    """(h, c) of the transform y = sign(x) log1p(|x| / c) / h (c = 0: y = ln|x| / h): one unit of y is about
    4.2 (atol + rtol |x|) everywhere, so that the whole tolerance interval of x fits in a quarter unit."""
    if not (math.isfinite(rtol) and math.isfinite(atol)) or not 0 <= rtol < 0.1 or atol < 0:
        raise ValueError(f"tolerances must be finite, 0 <= rtol < 0.1 and atol >= 0, got rtol={rtol!r}, atol={atol!r}")
    r = max(rtol, _MIN_RTOL)
    return 4.0 * _GRID_MARGIN * r / (1.0 - r), atol / r


def _coordinates(values: np.ndarray, rtol: float, atol: float) -> np.ndarray:
    """Each entry's y, the transform of :func:`_grid`, in units of cells (the same grid for every answer)."""
    h, c = _grid(rtol, atol)
    x = np.abs(values.astype(float))
    with np.errstate(divide="ignore", over="ignore", invalid="ignore"):
        if c > 0:
            ratio = x / c
            y = np.where(np.isfinite(ratio), np.log1p(ratio), np.log(x) - math.log(c))
        else:
            y = np.log(x)
        return np.where(values == 0, 0.0, np.sign(values) * y / h)


def grid_bits(values: np.ndarray, rtol: float, atol: float) -> str:
    """One bit per entry: grid 0 (cells [k, k + 1) in y) when the entry lies in the middle half of its cell
    there, else grid 1 (shifted by half a cell), on which it then does."""
    if rtol == 0 and atol == 0:
        return "0" * values.size
    y = _coordinates(values, rtol, atol).ravel()
    frac = y - np.floor(y)
    middle = (frac >= 0.25) & (frac < 0.75)
    return (ord("1") - middle.astype(np.uint8)).astype(np.uint8).tobytes().decode("ascii")


def _cell_numbers(flat: np.ndarray, rtol: float, atol: float, bits: str) -> tuple[np.ndarray, np.ndarray]:
    """(sign, k) per entry: k its cell on the grid its bit chooses; the sign counts only with atol = 0,
    where 0 is a cell of its own (nothing but 0 is close to it).  A non-finite entry gets k = nan."""
    g = np.frombuffer(bits.encode("ascii"), dtype=np.uint8).astype(float) - ord("0")
    k = np.floor(_coordinates(flat, rtol, atol) - 0.5 * g)
    if atol == 0:
        return np.sign(flat), np.where(flat == 0, 0.0, k)
    return np.zeros_like(flat), k


def cells(values: np.ndarray, rtol: float, atol: float, bits: str) -> list:
    """Each entry's cell on the grid its bit chooses, as text (what a key hashes).  Exact tolerances (both 0)
    keep the value itself; with atol = 0 the sign is part of the cell and 0 is a cell of its own."""
    flat = values.astype(float).ravel()
    if rtol == 0 and atol == 0:
        return [repr(float(v) + 0.0) for v in flat]
    sign, k = _cell_numbers(flat, rtol, atol, bits)
    if atol == 0:
        return ["0" if s == 0 else f"{'-' if s < 0 else '+'}{int(c)}" for s, c in zip(sign, k)]
    return [str(int(c)) for c in k]


def match_entries(expected, answer, *, rtol: float, atol: float) -> np.ndarray:
    """Per entry, does ``answer`` lie in the cell of ``expected`` (same shape, finite)?  The rule of the
    self-check and of the grader alike: within ``atol + rtol |expected|`` always, beyond 3.2 times that never
    (docs/exercises.md, *What a key reveals*).

    Examples
    --------
    >>> match_entries([19.62, 0.0], [19.62 + 1e-5, 5e-10], rtol=1e-6, atol=1e-9).tolist()
    [True, True]
    >>> match_entries([19.62], [19.62 + 1e-4], rtol=1e-6, atol=1e-9).tolist()
    [False]
    """
    ref = np.asarray(expected, dtype=float)
    got = np.asarray(answer, dtype=float)
    if ref.shape != got.shape:
        raise ValueError(f"match_entries: shapes differ, {ref.shape} and {got.shape}")
    if rtol == 0 and atol == 0:
        return ref == got
    bits = grid_bits(ref, rtol, atol)
    # the numbers behind cells(): equal numbers are equal texts, so this is the key's own comparison
    (s_ref, k_ref), (s_got, k_got) = (_cell_numbers(v.ravel(), rtol, atol, bits) for v in (ref, got))
    return ((s_ref == s_got) & (k_ref == k_got)).reshape(ref.shape)
