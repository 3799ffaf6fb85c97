"""Hoifodt's Appendix C coefficients, met by our symbolic IRB 140 models and by the numeric library.

Hoifodt (2011) prints, from his Maple worksheet, the joint-1 torque tau_1 collected in qd and qdd
(seed lines 2159-2503) and the kinetic energy K = 1/2 qd' M qd after ``combine(..., trig)``
(lines 2562-2698).  A K term in qd_i^2 carries M_ii / 2, a term in qd_i qd_j (i != j) carries M_ij.
Each anchor below is transcribed with its seed line; the transcription is checked against the seed
text when it is at hand (the folder named by COURSE_SEEDS_DIR, ``conftest.seed_path``; in CI a missing
text fails), the coefficients always:

* symbolically: the exact Fourier series of M_ij of the Newton-Euler and the Lagrange-Euler models
  (course_lib.symbolic.fourier_coefficients: c, s -> (z +- 1/z) and Laurent coefficients);
* numerically: a discrete Fourier transform of course_lib.dynamics.mass_matrix over a regular grid
  of 8 angles per joint for q2..q5 (exact: no entry has a harmonic above 2 in any joint);
* tau_1: the qdd_1 and qdd_2 coefficients are M11 and M12, and its qd_1 qd_2 coefficient is dM11/dq2,
  whose printed terms 4.490544 sin(pi - 2 q2) (L2207) and 1.92948 sin(pi/2 - q2) (L2218) follow.
"""

import numpy as np
import pytest
import sympy as sp

from course_lib import lagrange, load_robot, newton_euler
from course_lib.dynamics import mass_matrix
from course_lib.symbolic import fourier_coefficients, from_robot

from conftest import seed_path

SEED = "001_da6e28f012e659e7.txt"
Z = (0, 0, 0, 0, 0, 0)


def _k(**modes):
    k = [0] * 6
    for name, v in modes.items():
        k[int(name[1]) - 1] = v
    return tuple(k)


# (seed line, text as printed, (i, j) 1-based, mode k, "cos"|"sin", M_ij coefficient implied)
# M_ij = sum_k A_k cos(k.q) + B_k sin(k.q); printed sin(pi/2 - x) = cos x, cos(pi/2 - x) = sin x,
# cos(pi - x) = -cos x, sin(pi - x) = sin x.
ANCHORS = [
    (2610, r"1.873314000000000 \dot{q}l(t)^2", (1, 1), Z, "cos", 3.746628),
    (2564, r"2.86516950000000 q_2(t)^2", (2, 2), Z, "cos", 5.730339),
    (2583, r"0.5557455000000000 \dot{q}3(t)^2", (3, 3), Z, "cos", 1.111491),
    (2658, r"1.11149100000000 \dot{q}^2(t) \dot{q}^3(t)", (2, 3), Z, "cos", 1.111491),
    (2588, r"0.056090000000 \dot{q}4(t)^2", (4, 4), Z, "cos", 0.11218),
    (2649, r"0.001001000000 \dot{q}^5(t)^2", (5, 5), Z, "cos", 0.002002),
    (2596, r"0.0007290000000 \dot{q}6(t)^2", (6, 6), Z, "cos", 0.001458),
    (2564, r"0.964740000000000 cos $\left(-q_2(t) + \frac{\pi}{2}\right) \dot{q}_1(t)^2", (1, 1), _k(q2=1), "sin", 1.92948),
    (2567, r"1.122636000000000  $\dot{q}_1(t)^2 \cos(-2 q_2(t) + \pi)$", (1, 1), _k(q2=2), "cos", -2.245272),
    (2656, r"- 0.249827750000000 \dot{q}^1(t)^2 \cos(-2q^3(t) - 2q^2(t) + \pi)", (1, 1), _k(q2=2, q3=2), "cos", 0.4996555),
    (2589, r"0.1666000000000000 \dot{q}l(t)^2 \sin \left( -q3(t) - q2(t) + \frac{\pi}{2} \right)", (1, 1), _k(q2=1, q3=1), "cos", 0.3332),
    (2588, r"- 0.428400000000000 \sin(q3(t)) \dot{q}l(t)^2", (1, 1), _k(q3=1), "sin", -0.8568),
    (2590, r"0.428400000000000 \dot{q}l(t)^2 \sin(-q3(t) - 2q2(t) + \pi)", (1, 1), _k(q2=2, q3=1), "sin", 0.8568),
    (2589, r"- 0.856800000000000 \sin(q3(t)) \dot{q}2(t)^2", (2, 2), _k(q3=1), "sin", -1.7136),
    (2587, r"- 0.0110200000000000 \cos(q5(t) + \pi) \dot{q}2(t)^2", (2, 2), _k(q5=1), "cos", 0.02204),
    (2588, r"- 0.0110200000000000 \cos(q5(t) + \pi) \dot{q}3(t)^2", (3, 3), _k(q5=1), "cos", 0.02204),
    (2651, r"0.3095400000 \sin\left(-q^2(t) + \frac{\pi}{2}\right) \dot{q}^1(t) \dot{q}^2(t)", (1, 2), _k(q2=1), "cos", 0.30954),
    # tau_1: the qdd_1 coefficient (M11) and the qdd_2 coefficient (M12)
    (2441, r"3.74662800000000 \\", (1, 1), Z, "cos", 3.746628),
    (2427, r"1.92948000000000 \cos\left(-q2(t) + \frac{\pi}{2}\right)", (1, 1), _k(q2=1), "sin", 1.92948),
    (2458, r"0.309540 \sin\left(-q2(t) + \frac{\pi}{2}\right)", (1, 2), _k(q2=1), "cos", 0.30954),
]
# tau_1's qd_1 qd_2 coefficient, dM11/dq2: (seed line, text, mode, kind, coefficient)
TAU1_QD1QD2 = [
    (2207, r"4.490544000000000 \sin(-2q2(t) + \pi)", _k(q2=2), "sin", 4.490544),
    (2218, r"1.92948000000000 \sin\left(-q2(t) + \frac{\pi}{2}\right)", _k(q2=1), "cos", 1.92948),
]


def test_transcription_matches_the_seed():
    lines = seed_path(SEED).read_text(encoding="utf-8").splitlines()
    for line, text, *_ in ANCHORS + TAU1_QD1QD2:
        assert text in lines[line - 1], f"seed line {line} does not contain {text!r}"


@pytest.fixture(scope="module")
def models():
    sr = from_robot(load_robot("irb140"))
    return sr, newton_euler.derive(sr), lagrange.derive(sr, coriolis=False)


def _coefficient(series, k, kind):
    A, B = series.get(k, (0, 0))
    return float(A if kind == "cos" else B)


@pytest.mark.parametrize("route", ["newton-euler", "lagrange"])
def test_symbolic_models_meet_the_anchors(models, route):
    sr, ne, le = models
    M = ne.M if route == "newton-euler" else le.M
    cache = {}
    for line, _, (i, j), k, kind, value in ANCHORS:
        if (i, j) not in cache:
            cache[(i, j)] = fourier_coefficients(M[i - 1, j - 1], sr)
        got = _coefficient(cache[(i, j)], k, kind)
        assert got == pytest.approx(value, rel=1e-12), f"line {line}: M{i}{j} {kind} {k}"
    # M66 is exactly the constant 0.001458 and no entry depends on q1 or q6
    assert cache[(6, 6)] == {Z: (sp.Rational("0.001458"), 0)}
    for i in range(6):
        for j in range(i, 6):
            series = cache.get((i + 1, j + 1)) or fourier_coefficients(M[i, j], sr)
            assert all(k[0] == 0 and k[5] == 0 for k in series), f"M{i + 1}{j + 1} depends on q1 or q6"


def test_tau1_velocity_coefficient(models):
    sr, ne, _ = models
    coeff = sp.diff(ne.Cqd_direct[0], sr.qd[0], sr.qd[1])
    series = fourier_coefficients(coeff, sr)
    for line, _, k, kind, value in TAU1_QD1QD2:
        assert _coefficient(series, k, kind) == pytest.approx(value, rel=1e-12), f"line {line}"


def test_numeric_mass_matrix_meets_the_anchors():
    robot = load_robot("irb140")
    m = 8
    grid = 2 * np.pi * np.arange(m) / m
    Q = np.stack(np.meshgrid(grid, grid, grid, grid, indexing="ij"), -1).reshape(-1, 4)
    q = np.zeros((Q.shape[0], 6))
    q[:, 0], q[:, 1:5], q[:, 5] = 0.7, Q, -1.3          # M depends on neither q1 nor q6
    M = mass_matrix(robot, q, impl="numpy").reshape(m, m, m, m, 6, 6)
    F = np.fft.fftn(M, axes=(0, 1, 2, 3)) / m**4          # F[k] = mean of M e^{-i k.q}
    for line, _, (i, j), k, kind, value in ANCHORS:
        kk = tuple(x % m for x in k[1:5])
        C = F[kk + (i - 1, j - 1)]
        got = C.real if k == Z else (2 * C.real if kind == "cos" else -2 * C.imag)
        assert got == pytest.approx(value, rel=1e-9, abs=1e-12), f"line {line}: M{i}{j} {kind} {k}"
