"""course_lib.plotting draws what it is given (Agg backend, no display), and the course's figures have whole,
separate labels once drawn."""
import ast
import json
from pathlib import Path
from types import SimpleNamespace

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


# ------------------------------------------------------------------------------------------ labels as drawn

ROOT = Path(__file__).resolve().parents[1]


def _texts(fig):
    """Every text a reader sees once ``fig`` is drawn: (what, window extent) of titles, axis labels, the tick
    labels inside each axis's view, legend entries and figure texts."""
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    found = []

    def add(what, text):
        if text.get_visible() and text.get_text().strip():
            found.append((f"{what} {text.get_text()!r}", text.get_window_extent(renderer)))

    for i, ax in enumerate(fig.axes):
        if not ax.get_visible() or not ax.axison:
            continue
        name = f"axes {i} ({ax.get_title() or ax.get_ylabel()!r})"
        for title in (ax.title, ax._left_title, ax._right_title):   # noqa: SLF001 (matplotlib keeps the side titles there)
            add(f"{name} title", title)
        for axis, letter in ((ax.xaxis, "x"), (ax.yaxis, "y")):
            add(f"{name} {letter} label", axis.label)
            lo, hi = sorted(axis.get_view_interval())
            span = hi - lo
            for tick in axis.get_major_ticks() + axis.get_minor_ticks():
                loc = tick.get_loc()
                if loc is not None and lo - 1e-9 * span <= loc <= hi + 1e-9 * span:
                    for label in (tick.label1, tick.label2):
                        if label.get_visible():
                            add(f"{name} {letter} tick label", label)
            add(f"{name} {letter} offset", axis.get_offset_text())
        legend = ax.get_legend()
        if legend is not None:
            for text in legend.get_texts():
                add(f"{name} legend", text)
    for text in fig.texts:
        add("figure text", text)
    if getattr(fig, "_suptitle", None) is not None:
        add("figure title", fig._suptitle)   # noqa: SLF001
    return found


def label_problems(fig) -> list[str]:
    """What is wrong with the labels of ``fig`` as drawn: a text cut by the figure's edge, or two texts that overlap
    (by more than half a pixel)."""
    box = fig.bbox
    texts = _texts(fig)
    problems = []
    for what, ext in texts:
        if ext.x0 < box.x0 - 0.5 or ext.y0 < box.y0 - 0.5 or ext.x1 > box.x1 + 0.5 or ext.y1 > box.y1 + 0.5:
            problems.append(f"{what} is clipped by the figure's edge")
    for i, (what_a, a) in enumerate(texts):
        for what_b, b in texts[i + 1:]:
            if min(a.x1, b.x1) - max(a.x0, b.x0) > 0.5 and min(a.y1, b.y1) - max(a.y0, b.y0) > 0.5:
                problems.append(f"{what_a} overlaps {what_b}")
    return problems


class _Run:
    """A stand-in for a simulation result of the IRB 140: every joint leaves the pose ``about`` (default q_des)
    exponentially from its offset (1.1 / s) up to 30 rad, as notebook 05's runs do."""

    q_des = np.array([0, np.pi / 2, -np.pi / 2, 0, 0, 0])

    def __init__(self, q0, t, about=None):
        self.t = np.asarray(t, dtype=float)
        about = self.q_des if about is None else about
        grow = (np.asarray(q0, float) - about)[None, :] * np.cosh(1.1 * self.t)[:, None]
        self.q = about + np.clip(grow, -30.0, 30.0)
        self.qd = np.gradient(self.q, self.t, axis=0)
        self.success, self.message, self.method = True, "", "rk4"


def _fake_simulate(robot, q0, qd0, t_final, torque=None, *args, t_eval=None, **options):
    """Held at q_des by its torque, or falling from q = 0 without one (notebook 05's two kinds of run)."""
    t = np.linspace(0.0, t_final, 601) if t_eval is None else t_eval
    return _Run(q0, t, about=None if torque is not None else np.zeros(6))


def _fake_batch(robot, q0s, qd0, t_final, dt, *args, **options):
    offsets = np.abs(np.asarray(q0s)[:, 1] - _Run.q_des[1])
    return SimpleNamespace(t_diverge=np.arccosh(0.5 / offsets) / 1.1)


def _fake_lyapunov(robot, starts, qd0, t_final, seed=None):
    t = np.linspace(0.0, t_final, 400)
    running = 0.9 + np.outer(1.0 / (1.0 + t), np.linspace(-0.5, 0.5, len(starts)))
    return SimpleNamespace(t=t, running=running, mean=0.9, spread=0.05, exponent=running[-1])


def _notebook_cells(name, *markers):
    """The source of the code cells of notebook ``name`` that contain each marker, in the notebook's order,
    without their ``assert`` statements (the notebook's checks of the real numbers, not its plots)."""
    cells = [("".join(c["source"])) for c in json.loads((ROOT / "notebooks" / name).read_text(encoding="utf-8"))["cells"]
             if c["cell_type"] == "code"]
    out = []
    for marker in markers:
        found = [c for c in cells if marker in c]
        assert len(found) == 1, f"{name}: {len(found)} code cells contain {marker!r}"
        tree = ast.parse(found[0])

        class NoAsserts(ast.NodeTransformer):
            def visit_Assert(self, node):
                return ast.Pass()

        out.append((marker, compile(ast.fix_missing_locations(NoAsserts().visit(tree)), f"{name}: {marker}", "exec")))
    return out


def _figures_of_notebook_05():
    """Run notebook 05's plotting cells on stand-in results of the same size (its simulations take minutes):
    every figure it draws, including the slider figure's (``widgets.interact``) and the parameter
    explorer's, by name."""
    import ipywidgets
    import matplotlib.pyplot as plt

    from course_lib.chaos import departure_time
    from course_lib.plotting import plot_joints, plot_separation

    figures = {}

    def interact(function, **controls):
        function()

    ns = {"np": np, "plt": plt, "plot_joints": plot_joints, "plot_separation": plot_separation,
          "departure_time": departure_time, "simulate": _fake_simulate, "simulate_batch": _fake_batch,
          "largest_lyapunov_exponent": _fake_lyapunov, "q_des": _Run.q_des, "THRESHOLD": 0.5, "T_OPEN": 10.0,
          "T_FALL": 3.0, "T_LYAP": 10.0, "irb": None, "u_des": np.zeros(6),
          "widgets": SimpleNamespace(**{**vars(ipywidgets), "interact": interact}),
          "viz": SimpleNamespace(Viewer=lambda *args, **kwargs: None)}
    for marker, code in _notebook_cells("05_open_loop_chaos.ipynb", "open_loop = {", "t_vs_offset = np.array(",
                                        "fine_offsets = np.geomspace(", "def show(offset_index",
                                        "divergence_explorer = ParameterExplorer(", "run_b = simulate(",
                                        "lyap = largest_lyapunov_exponent("):
        shown = []
        ns["plt"] = SimpleNamespace(**{**{k: getattr(plt, k) for k in dir(plt) if not k.startswith("_")},
                                       "show": lambda: shown.append(plt.gcf())})
        before = set(plt.get_fignums())
        exec(code, ns)
        for number in sorted(set(plt.get_fignums()) - before):
            figures[f"05 [{marker}] figure {number}"] = plt.figure(number)
    figures["05 [divergence_explorer] plot"] = ns["divergence_explorer"].figure()[0]
    return figures


def _figures_of_the_helpers():
    """Each plotting helper on its own figure (``ax=None``, as a notebook cell calls it), on realistic data."""
    res = _Run(_Run.q_des + 0.05, np.linspace(0.0, 10.0, 501))
    energy = SimpleNamespace(t=res.t, kinetic=50 * np.sin(res.t) ** 2, potential=80 - 50 * np.sin(res.t) ** 2,
                             energy=np.full(res.t.shape, 80.0))
    from course_lib.plotting import plot_joint_errors

    axes = {"plot_joints": plot_joints(res, title="simulation 4"),
            "plot_joint_errors": plot_joint_errors(res.t, res.q - _Run.q_des, title="settling 1.23 s"),
            "plot_energy": plot_energy(energy, title="free fall"),
            "plot_convergence": plot_convergence([1e-2, 5e-3, 2.5e-3, 1.25e-3], [3e-3, 4e-4, 5e-5, 6e-6], label="rk4"),
            "plot_separation": plot_separation(res.t, 1e-6 * np.exp(1.1 * res.t), label="|dq|", rate=1.1, t0=1.0)}
    return {f"helper {name}": ax.figure for name, ax in axes.items()}


@pytest.mark.slow
def test_no_label_of_the_course_plots_is_clipped_or_overlaps():
    """Every figure the plotting helpers make, and every figure notebook 05 draws (its cells run on stand-in
    results), rendered by Agg: no title, axis label, tick label or legend entry is cut by the figure's edge
    or overlaps another."""
    import matplotlib.pyplot as plt

    figures = {**_figures_of_the_helpers(), **_figures_of_notebook_05()}
    assert len(figures) >= 11, sorted(figures)
    try:
        problems = {name: label_problems(fig) for name, fig in figures.items()}
        for name, fig in figures.items():
            assert len(_texts(fig)) >= 6, f"{name}: too few texts found to judge ({_texts(fig)})"
        bad = {name: p for name, p in problems.items() if p}
        assert not bad, "\n".join(f"{name}: {'; '.join(p)}" for name, p in bad.items())
    finally:
        plt.close("all")


def test_the_label_check_sees_clipped_and_overlapping_labels():
    """The check itself: a y-label pushed off the figure and minor tick labels of a short log axis are found."""
    import matplotlib.pyplot as plt
    from matplotlib.ticker import LogFormatterSciNotation

    fig, ax = plt.subplots(figsize=(4, 3))
    ax.plot([0, 1], [1e4, 2e4])
    ax.set_ylabel("collapse time [s]")
    fig.subplots_adjust(left=0.05)
    assert any("y label" in p and "clipped" in p for p in label_problems(fig)), label_problems(fig)
    fig, ax = plt.subplots(figsize=(4, 3), layout="constrained")
    ax.semilogx([0.015, 0.3], [5, 2])
    ax.xaxis.set_minor_formatter(LogFormatterSciNotation(labelOnlyBase=False, minor_thresholds=(2, 2)))
    assert any("overlaps" in p for p in label_problems(fig)), label_problems(fig)
    plt.close("all")
