"""course_lib.plotting draws what it is given (Agg backend, no display)."""
import numpy as np
import pytest

matplotlib = pytest.importorskip("matplotlib")
matplotlib.use("Agg")

from course_lib import load_robot  # noqa: E402
from course_lib.plotting import plot_convergence, plot_energy, plot_joints, plot_separation  # noqa: E402
from course_lib.simulate import simulate  # noqa: E402


def test_plots_draw_the_result():
    import matplotlib.pyplot as plt

    res = simulate(load_robot("planar_2r"), [0.2, 0.1], [0.0, 0.0], 0.2, method="rk4", dt=1e-2)
    fig, axes = plt.subplots(2, 2)
    ax = plot_joints(res, axes[0, 0])
    np.testing.assert_array_equal(ax.lines[1].get_ydata(), res.q[:, 1])
    ax = plot_energy(res, axes[0, 1])
    np.testing.assert_allclose(ax.lines[2].get_ydata(), res.energy)
    ax = plot_convergence([1e-2, 1e-3], [1e-2, 1e-4], axes[1, 0], label="x")
    assert "slope 2.00" in ax.get_legend().get_texts()[0].get_text()
    ax = plot_separation(res.t, np.exp(res.t), axes[1, 1], rate=1.0)
    assert ax.get_yscale() == "log" and len(ax.lines) == 2
    plt.close(fig)


def test_missing_results_are_words_never_nan():
    from course_lib.plotting import describe_time, describe_value

    assert describe_time(2.0, missing="did not settle within 5 s") == "2.00 s"
    for bad in (float("nan"), float("inf"), -float("inf"), None, "x"):
        assert describe_time(bad, missing="did not settle within 5 s") == "did not settle within 5 s"
    assert describe_value(0.1234, missing="-", fmt=".2f", unit="rad") == "0.12 rad"
    with pytest.raises(ValueError, match="missing"):
        describe_time(1.0, missing="")


def test_joint_errors_have_a_legend_entry_per_joint():
    import matplotlib.pyplot as plt

    from course_lib.plotting import plot_joint_errors

    t = np.linspace(0, 1, 11)
    err = np.outer(t, np.arange(1, 7))
    fig, ax = plt.subplots()
    plot_joint_errors(t, err, ax)
    texts = [x.get_text() for x in ax.get_legend().get_texts()]
    assert texts == [f"joint {j}" for j in range(1, 7)]
    np.testing.assert_array_equal(ax.lines[5].get_ydata(), err[:, 5])
    with pytest.raises(ValueError, match="shape"):
        plot_joint_errors(t, err[:5], ax)
    plt.close(fig)
