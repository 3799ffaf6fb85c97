"""The tolerance edge of the exercise checks: just inside passes, just outside fails.

``check_close`` accepts ``|answer - expected| <= atol + rtol |expected|`` element-wise; a check that
silently loosened its tolerance would let wrong answers through, so both sides of the edge are
tested for the defaults and for given tolerances, on scalars and on arrays.
"""
import numpy as np
import pytest

from course_lib.exercises import check_close

DEFAULT_RTOL, DEFAULT_ATOL = 1e-6, 1e-9


@pytest.mark.parametrize("expected", [1.0, -250.0, 3e-4])
@pytest.mark.parametrize("kwargs", [{}, {"rtol": 1e-3}, {"rtol": 1e-9, "atol": 1e-12}, {"rtol": 0.0, "atol": 1e-4}])
def test_tolerance_edge(expected, kwargs, capsys):
    rtol = kwargs.get("rtol", DEFAULT_RTOL)
    atol = kwargs.get("atol", DEFAULT_ATOL)
    edge = atol + rtol * abs(expected)
    check_close("ex00_1", expected + 0.9 * edge, expected, **kwargs)
    check_close("ex00_1", expected - 0.9 * edge, expected, **kwargs)
    assert capsys.readouterr().out == "ex00_1: correct\nex00_1: correct\n"
    for wrong in (expected + 1.1 * edge, expected - 1.1 * edge, expected + 3.0 * edge):
        with pytest.raises(AssertionError, match="ex00_1: wrong value"):
            check_close("ex00_1", wrong, expected, **kwargs)


def test_tolerance_edge_in_one_entry_of_an_array():
    expected = np.array([[1.0, 2.0], [3.0, 4.0]])
    edge = DEFAULT_ATOL + DEFAULT_RTOL * 4.0
    ok = expected.copy()
    ok[1, 1] += 0.9 * edge
    check_close("ex00_2", ok, expected)
    bad = expected.copy()
    bad[1, 1] += 1.1 * edge
    with pytest.raises(AssertionError, match=r"1 of 4 entries differ.*at index \(1, 1\)"):
        check_close("ex00_2", bad, expected)
