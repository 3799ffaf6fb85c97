"""Our numeric IRB 140 model against the coefficients Hoifodt's Maple worksheet printed (Appendix C).

Hoifodt (2011) prints the kinetic energy ``K = 1/2 qd' M(q) qd`` of his Newton-Euler model after Maple's
``combine(..., trig)`` (seed lines 2562-2698): a sum of terms ``c * qd_a qd_b * cos(k . q + phi)``.  A
term in ``qd_i^2`` carries ``M_ii / 2``, a term in ``qd_i qd_j`` (i != j) carries ``M_ij``.  Each entry of
M is a trigonometric polynomial in q2..q6 (M does not depend on q1), so its Fourier coefficient for a
mode k is computed exactly by averaging over a regular grid of 8 points per joint (exact for the
degrees that occur, at most 2 per joint).  The terms below are transcribed from the seed with their line
numbers; when the seed text is available (env COURSE_SEEDS_DIR) the transcription itself is checked.
"""

import numpy as np
import pytest

from course_lib import load_robot
from course_lib.dynamics import mass_matrix

from conftest import seed_path

SEED = "001_da6e28f012e659e7.txt"

# (seed line, text of the coefficient as printed, i, j, mode k over (q1..q6), phase phi, printed K coefficient)
# The printed term is  coef * qd_i qd_j * cos(k.q + phi)  (sin(x) written as cos(x - pi/2)).
P2 = np.pi / 2
TERMS = [
    (2610, "1.873314000000000", 1, 1, (0, 0, 0, 0, 0, 0), 0.0, 1.873314),
    (2564, "2.86516950000000", 2, 2, (0, 0, 0, 0, 0, 0), 0.0, 2.8651695),
    (2583, "0.5557455000000000", 3, 3, (0, 0, 0, 0, 0, 0), 0.0, 0.5557455),
    (2658, "1.11149100000000", 2, 3, (0, 0, 0, 0, 0, 0), 0.0, 1.111491),
    (2588, "0.056090000000", 4, 4, (0, 0, 0, 0, 0, 0), 0.0, 0.05609),
    (2649, "0.001001000000", 5, 5, (0, 0, 0, 0, 0, 0), 0.0, 0.001001),
    (2596, "0.0007290000000 \\dot{q}6(t)^2", 6, 6, (0, 0, 0, 0, 0, 0), 0.0, 0.000729),
    # 0.96474 cos(-q2 + pi/2) qd1^2
    (2564, "0.964740000000000 cos", 1, 1, (0, -1, 0, 0, 0, 0), P2, 0.96474),
    # 1.122636 qd1^2 cos(-2 q2 + pi)
    (2567, "1.122636000000000", 1, 1, (0, -2, 0, 0, 0, 0), np.pi, 1.122636),
    # -0.24982775 qd1^2 cos(-2 q3 - 2 q2 + pi)
    (2656, "0.249827750000000", 1, 1, (0, -2, -2, 0, 0, 0), np.pi, -0.24982775),
    # 0.1666 qd1^2 sin(-q3 - q2 + pi/2) = 0.1666 cos(-q3 - q2)
    (2589, "0.1666000000000000", 1, 1, (0, -1, -1, 0, 0, 0), 0.0, 0.1666),
    # -0.4284 sin(q3) qd1^2 = -0.4284 cos(q3 - pi/2)
    (2588, "0.428400000000000 \\sin(q3(t))", 1, 1, (0, 0, 1, 0, 0, 0), -P2, -0.4284),
    # -0.8568 sin(q3) qd2^2
    (2589, "0.856800000000000 \\sin(q3(t))", 2, 2, (0, 0, 1, 0, 0, 0), -P2, -0.8568),
    # -0.01102 cos(q5 + pi) qd3^2
    (2588, "0.0110200000000000 \\cos(q5(t) + \\pi) \\dot{q}3(t)^2", 3, 3, (0, 0, 0, 0, 1, 0), np.pi, -0.01102),
    # 0.30954 sin(-q2 + pi/2) qd1 qd2 = 0.30954 cos(-q2)
    (2651, "0.3095400000", 1, 2, (0, -1, 0, 0, 0, 0), 0.0, 0.30954),
    # -0.11218 qd4 qd1 cos(-q3 - q2 + pi/2)
    (2649, "0.1121800000", 1, 4, (0, -1, -1, 0, 0, 0), P2, -0.11218),
    # 0.000729 qd1 qd6 cos(q5 + 3 pi/2 - q3 - q2)
    (2596, "0.0007290000000 \\dot{q}l(t) \\dot{q}6(t)", 1, 6, (0, -1, -1, 0, 1, 0), 3 * P2, 0.000729),
]

GRID = 8


@pytest.fixture(scope="module")
def grid_mass_matrix():
    robot = load_robot("irb140")
    axes = [np.zeros(1)] + [2 * np.pi * np.arange(GRID) / GRID] * 5
    Q = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 6)
    return Q, mass_matrix(robot, Q)


def fourier(Q, f, k, phi):
    """Coefficient c of c*cos(k.q + phi) in f, assuming that mode (and -k) carries only this term."""
    arg = Q @ np.asarray(k, float)
    if not np.any(k):
        return float(np.mean(f)) * np.cos(phi) ** -1 if np.cos(phi) else np.nan
    a = 2 * np.mean(f * np.cos(arg))    # f = a cos(arg) + b sin(arg) + ...
    b = 2 * np.mean(f * np.sin(arg))
    # c cos(arg + phi) = c cos(phi) cos(arg) - c sin(phi) sin(arg)
    return float(a * np.cos(phi) - b * np.sin(phi))


@pytest.mark.parametrize("line,text,i,j,k,phi,coef", TERMS, ids=[f"L{t[0]}-M{t[2]}{t[3]}" for t in TERMS])
def test_kinetic_energy_coefficient(grid_mass_matrix, line, text, i, j, k, phi, coef):
    Q, M = grid_mass_matrix
    Mij = M[:, i - 1, j - 1]
    factor = 0.5 if i == j else 1.0   # K = 1/2 M_ii qd_i^2 + M_ij qd_i qd_j (i < j)
    ours = factor * fourier(Q, Mij, k, phi)
    assert ours == pytest.approx(coef, rel=1e-9, abs=1e-12), (
        f"seed line {line}: Hoifodt prints {coef} for qd{i} qd{j} cos({k}.q + {phi:.4f}); ours {ours}")


def test_transcription_matches_seed():
    lines = seed_path(SEED).read_text(encoding="utf-8").splitlines()
    for line, text, *_ in TERMS:
        assert text in lines[line - 1], f"seed line {line} does not contain {text!r}: {lines[line - 1][:200]!r}"


def test_m66_and_m55_are_constant(grid_mass_matrix):
    """Hoifodt's M66 = 0.001458 (= I6zz) and M55 = 0.002002 carry no q dependence (seed L2596, L2649)."""
    _, M = grid_mass_matrix
    assert np.ptp(M[:, 5, 5]) < 1e-15 and M[0, 5, 5] == pytest.approx(0.001458, rel=1e-12)
    assert np.ptp(M[:, 4, 4]) < 1e-15 and M[0, 4, 4] == pytest.approx(0.002002, rel=1e-12)
