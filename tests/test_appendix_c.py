"""Hoifodt's Appendix C coefficients, met by our symbolic IRB 140 models and by the numeric library.

The anchors (seed line, printed text, entry, mode, value) are in
:mod:`course_lib.theses.hoifodt_appendix_c`.  The transcription is checked against the seed text
(the folder named by COURSE_SEEDS_DIR, ``conftest.seed_path``; in CI a missing text fails), the
coefficients always:

* symbolically: the exact Fourier series of M_ij of the Newton-Euler and the Lagrange-Euler models
  (course_lib.symbolic.fourier_coefficients: c, s -> (z +- 1/z) and Laurent coefficients);
* numerically: a discrete Fourier transform of the mass matrix of every backend over a regular grid
  of 8 angles per joint for q2..q5 (exact: no entry has a harmonic above 2 in any joint);
* tau_1: the qdd_1 and qdd_2 coefficients are M11 and M12, and its qd_1 qd_2 coefficient is dM11/dq2,
  whose printed terms 4.490544 sin(pi - 2 q2) (L2207) and 1.92948 sin(pi/2 - q2) (L2218) follow.
"""

import numpy as np
import pytest
import sympy as sp

from course_lib import lagrange, load_robot, newton_euler
from course_lib.symbolic import fourier_coefficients, from_robot
from course_lib.theses import hoifodt_appendix_c as appc

from conftest import seed_path

Z = (0, 0, 0, 0, 0, 0)


def test_transcription_matches_the_seed():
    assert appc.transcription_errors(seed_path(appc.SEED).read_text(encoding="utf-8")) == []


def test_a_wrong_transcription_is_caught():
    text = seed_path(appc.SEED).read_text(encoding="utf-8").replace("0.1121800000", "0.1121900000")
    assert appc.transcription_errors(text) == ["seed line 2649 does not contain '0.1121800000'"]


@pytest.fixture(scope="module")
def models():
    sr = from_robot(load_robot("irb140"))
    return sr, newton_euler.derive(sr), lagrange.derive(sr, coriolis=False)


@pytest.mark.parametrize("route", ["newton-euler", "lagrange"])
@pytest.mark.slow
def test_symbolic_models_meet_the_anchors(models, route):
    sr, ne, le = models
    M = ne.M if route == "newton-euler" else le.M
    cache = {}
    for a in appc.ANCHORS:
        i, j = a.entry
        if (i, j) not in cache:
            cache[(i, j)] = fourier_coefficients(M[i - 1, j - 1], sr)
        got = appc.symbolic_coefficient(cache[(i, j)], a)
        assert got == pytest.approx(a.value, rel=1e-12), f"line {a.line}: M{i}{j} {a.kind} {a.mode}"
    # M66 is exactly the constant 0.001458, M55 the constant 0.002002, and no entry depends on q1 or q6
    assert cache[(6, 6)] == {Z: (sp.Rational("0.001458"), 0)}
    assert cache[(5, 5)] == {Z: (sp.Rational("0.002002"), 0)}
    for i in range(6):
        for j in range(i, 6):
            series = cache.get((i + 1, j + 1)) or fourier_coefficients(M[i, j], sr)
            assert all(k[0] == 0 and k[5] == 0 for k in series), f"M{i + 1}{j + 1} depends on q1 or q6"


@pytest.mark.slow
def test_tau1_velocity_coefficient(models):
    sr, ne, _ = models
    series = fourier_coefficients(sp.diff(ne.Cqd_direct[0], sr.qd[0], sr.qd[1]), sr)
    for a in appc.TAU1_QD1QD2:
        assert appc.symbolic_coefficient(series, a) == pytest.approx(a.value, rel=1e-12), f"line {a.line}"


@pytest.mark.parametrize("backend", ["numpy", "numba", "generated"])
def test_numeric_mass_matrix_meets_the_anchors(backend):
    coefficient = appc.numeric_coefficients(load_robot("irb140"), backend=backend)
    for a in appc.ANCHORS:
        got = coefficient(a)
        assert got == pytest.approx(a.value, rel=1e-9, abs=1e-12), f"line {a.line}: M{a.entry} {a.kind} {a.mode}"


def test_numeric_route_sees_a_changed_robot():
    """A 1 % larger inertia of link 6 moves M66's printed constant: the DFT route is not reading a table."""
    import dataclasses

    robot = load_robot("irb140")
    ln = robot.links[5]
    heavier = robot.replace(links=robot.links[:5] + (dataclasses.replace(ln, inertia=(np.array(ln.inertia) * 1.01)
                                                                         .tolist()),))
    m66 = next(a for a in appc.ANCHORS if a.entry == (6, 6))
    assert appc.numeric_coefficients(robot, backend="numpy")(m66) == pytest.approx(m66.value, rel=1e-12)
    assert appc.numeric_coefficients(heavier, backend="numpy")(m66) == pytest.approx(1.01 * m66.value, rel=1e-12)
