"""Slider-to-scene latency of the course viewer, against bare meshcat measured side by side.

Run: ``python benchmarks/viz.py`` (starts one local meshcat server, no browser needed).

Three ways of redrawing the PUMA 600 at a new pose, each repeated over a sweep of
slider values:

* reference: a bare ZMQ socket sending the same six packed ``set_transform`` commands to a
  scene of the same server (meshcat's own client does exactly this; the least any redraw costs);
* ``Viewer.show(q)``: kinematics plus the six commands, with the viewer's own copy
  of the scene kept for export;
* ``JointSliders``: a slider value set from the kernel -> ``show`` -> frame table,
  P and Euler angles (the path a student's slider drag takes).

Then the parameter sliders of the notebooks (``course_lib.widgets.ParameterExplorer``):
the time of one update (re-run the small simulation, redraw its plot, load the run into
the viewer's playback) for every value of notebook 04's integrator and step controls, for a
sweep of notebook 05's perturbation, of notebook 06's wrist gain, of notebook 07's forgetting
factor, payload and noise, and of notebook 08's trajectory and torque noise; the target is under
0.5 s per update.

When Chromium is installed, the reference and the sliders are measured again
(interleaved) while headless Chromium shows the live page, so that the server
also pushes every command down a websocket to a browser that redraws.

Prints the median and maximum per redraw [ms] and the ratios to the reference.
The issue's target is under 50 ms per slider update.
"""
from __future__ import annotations

import os

# One BLAS thread (unless set otherwise): the updates' least squares are small (1200 x 50), and on a
# shared 2-core machine a multithreaded BLAS spends most of its time waiting for the other threads.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import time  # noqa: E402

import numpy as np  # noqa: E402

from course_lib import kinematics, load_robot, viz  # noqa: E402
from course_lib.widgets import JointSliders  # noqa: E402


def _stats(samples):
    ms = 1e3 * np.asarray(samples)
    return float(np.median(ms)), float(np.percentile(ms, 95)), float(ms.max())


def _attach_browser(url):
    """Headless Chromium showing the live page (a real websocket client), or None without Chromium."""
    import shutil
    import subprocess
    import tempfile

    exe = next((shutil.which(n) for n in ("chromium", "chromium-browser", "google-chrome") if shutil.which(n)), None)
    if exe is None:
        return None
    profile = tempfile.mkdtemp(prefix="viz-bench-")
    proc = subprocess.Popen([exe, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                             "--disable-background-networking", "--disable-component-update", "--disable-sync",
                             "--enable-unsafe-swiftshader", f"--user-data-dir={profile}", "--window-size=640,480",
                             "--remote-debugging-port=0", url],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    time.sleep(4.0)  # page loaded and websocket open
    return proc


class _BareScene:
    """Six set_transform commands straight down a ZMQ socket: what meshcat's own client sends."""

    def __init__(self, zmq_url, scene_id):
        import umsgpack
        import zmq

        self._pack = umsgpack.packb
        self.scene = scene_id.encode()
        self.sock = zmq.Context.instance().socket(zmq.REQ)
        self.sock.setsockopt(zmq.LINGER, 0)
        self.sock.connect(zmq_url)

    def __getitem__(self, path):
        bare = self

        class Node:
            def set_transform(self, T):
                cmd = {"type": "set_transform", "path": f"/meshcat/{path}", "matrix": list(map(float, T.T.flatten()))}
                bare.sock.send_multipart([b"set_transform", cmd["path"].encode(), bare._pack(cmd), bare.scene])
                bare.sock.recv()

        return Node()


def main(repeats: int = 200) -> None:
    robot = load_robot("puma600")
    qs = np.outer(np.sin(np.linspace(0, 2 * np.pi, repeats)), np.full(robot.n, 1.0))
    viewer = viz.Viewer(robot, live=True)
    if not viewer.live:
        raise SystemExit("the meshcat server did not start; see the message above")
    bare = _BareScene(viz.current_server().zmq_url, "bare")

    ref, ours = [], []
    for q in qs:
        T = kinematics.link_frames(robot, q)
        start = time.perf_counter()
        for k in range(1, robot.n + 1):
            bare[f"bare/frame{k}"].set_transform(T[k])
        ref.append(time.perf_counter() - start)
        start = time.perf_counter()
        viewer.show(q)
        ours.append(time.perf_counter() - start)

    panel = JointSliders(robot, viewer=viewer)
    step = panel.sliders[1].step
    values = ((np.arange(repeats) % 100) - 50) * step   # consecutive values differ: every one is an update
    for v in values:
        panel.sliders[1].value = float(v)
    slider = panel.latencies[1:]

    browser = _attach_browser(viewer.url)   # the viewer's own page (its scene)
    attached, ref_attached = [], []
    if browser is not None:
        try:
            before = len(panel.latencies)
            for q, v in zip(qs, values):
                T = kinematics.link_frames(robot, q)
                start = time.perf_counter()
                for k in range(1, robot.n + 1):
                    bare[f"bare/frame{k}"].set_transform(T[k])
                ref_attached.append(time.perf_counter() - start)
                panel.sliders[1].value = float(v)
            attached = panel.latencies[before:]
        finally:
            browser.terminate()
            browser.wait(10)

    r_med = _stats(ref)[0]
    print(f"server {viz.current_server().web_url}, {repeats} redraws each, PUMA 600 (6 joints); "
          f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    print(f"{'redraw':42s} {'median ms':>10s} {'p95 ms':>8s} {'max ms':>8s} {'median / reference':>19s}")
    rows = [("reference: bare meshcat, 6 set_transform", ref), ("Viewer.show(q)", ours),
            ("JointSliders: slider -> scene + table", slider)]
    if attached:
        rows += [("with headless Chromium showing the page:", None),
                 ("  reference: bare meshcat", ref_attached),
                 ("  JointSliders: slider -> scene + table", attached)]
    for label, samples in rows:
        if samples is None:
            print(label)
            continue
        med, p95, mx = _stats(samples)
        print(f"{label:42s} {med:10.2f} {p95:8.2f} {mx:8.2f} {med / r_med:19.2f}")
    if browser is None:
        print("(no chromium found: the run with a browser attached was left out)")
    every = slider + attached
    over = sum(x > 0.05 for x in every)
    print(f"target: < 50 ms per slider update; {over} of {len(every)} updates took longer "
          f"(worst {max(every) * 1e3:.2f} ms; on a shared machine a stall of the process shows up here)")
    viz.stop_server()


def explorers() -> None:
    """Update times of the notebooks' parameter sliders (04 energy drift, 05 divergence); target < 0.5 s."""
    import ipywidgets as w

    from course_lib import dynamics
    from course_lib.simulate import simulate
    from course_lib.widgets import ParameterExplorer

    irb = load_robot("irb140")

    def drift_plot(res, fig):
        ax = fig.add_subplot()
        rel = np.abs(res.energy - res.energy[0]) / res.energy[0]
        ax.semilogy(res.t[1:], rel[1:] + 1e-16, label=res.method)
        ax.legend()

    q_des = np.array([0, np.pi / 2, -np.pi / 2, 0, 0, 0])
    u_des = dynamics.gravity_vector(irb, q_des)

    def divergence_run(offset):
        return simulate(irb, q_des + np.array([0, offset, 0, 0, 0, 0]), np.zeros(6), 10.0, u_des, dt=0.02,
                        stop_when=lambda t, q, qd: np.max(np.abs(q - q_des)) > 0.5)

    def divergence_plot(res, fig):
        ax = fig.add_subplot()
        ax.semilogy(res.t, np.max(np.abs(res.q - q_des), axis=1), label="away")
        ax.legend()

    methods, steps = ["euler", "son", "semi_implicit", "midpoint", "rk4"], [1.6e-2, 8e-3, 4e-3, 2e-3, 1e-3]
    e04 = ParameterExplorer(lambda method, dt: simulate(irb, np.zeros(6), np.zeros(6), 0.5, method=method, dt=dt),
                            {"method": w.Dropdown(options=methods, value="rk4"),
                             "dt": w.SelectionSlider(options=steps, value=4e-3)},
                            drift_plot, viewer=viz.Viewer(irb, live=False))
    for m in methods:
        e04.controls["method"].value = m
        for h in steps:
            e04.controls["dt"].value = h
    e05 = ParameterExplorer(divergence_run, {"offset": w.FloatLogSlider(value=0.05, base=10, min=-4, max=-0.5)},
                            divergence_plot, viewer=viz.Viewer(irb, live=False))
    for x in 10.0 ** np.arange(-4, -0.49, 0.25):
        e05.controls["offset"].value = float(x)
    from course_lib.theses.son_stc import READINGS, run_son_test
    from course_lib.controllers import PDGravityCompensation

    q0, q_ref = np.zeros(6), np.array([0.5, 0.3, -0.4, 0.6, 0.5, 0.4])

    def pd_run(kd_wrist):
        ctrl = PDGravityCompensation(irb, np.full(6, 50.0), np.array([20.0] * 3 + [kd_wrist] * 3), q_ref)
        return simulate(irb, q0, np.zeros(6), 5.0, torque=ctrl, rtol=1e-6, atol=1e-6)

    def joints_plot(res, fig):
        ax = fig.add_subplot()
        ax.plot(res.t, res.q)

    e06 = ParameterExplorer(pd_run, {"kd_wrist": w.FloatSlider(value=20, min=1, max=100)}, joints_plot,
                            viewer=viz.Viewer(irb, live=False))
    for kd in (1.0, 5.0, 20.0, 40.0, 68.0, 100.0):
        e06.controls["kd_wrist"].value = kd

    def stc_run(forgetting, payload_mass, noise_variance):
        reading = READINGS["R*"].replace(t_final=10.0, forgetting=forgetting, payload_mass=payload_mass,
                                         noise_variance=noise_variance)
        return run_son_test(2, seed=0, reading=reading)

    def stc_plot(run, fig):
        ax = fig.add_subplot()
        ax.plot(run.t, run.q_m - run.q_d)

    puma = load_robot("puma600")
    e07 = ParameterExplorer(stc_run, {"forgetting": w.FloatSlider(value=0.99, min=0.9, max=1.0, step=0.005),
                                      "payload_mass": w.FloatSlider(value=1.0, min=0, max=5),
                                      "noise_variance": w.FloatLogSlider(value=0.01, min=-4, max=-1)},
                            stc_plot, viewer=viz.Viewer(puma, live=False))
    for g in (0.9, 0.95, 0.98, 1.0):
        e07.controls["forgetting"].value = g
    for m in (0.0, 2.5, 5.0):
        e07.controls["payload_mass"].value = m
    for v in (1e-4, 1e-3, 1e-1):
        e07.controls["noise_variance"].value = v
    from pathlib import Path

    from course_lib import identification as ident

    from course_lib.resources import data_path

    exc = ident.FourierTrajectory.from_toml(data_path("identification", "irb140_excitation.toml"))
    base = ident.base_parameters(irb)
    lo, hi, vmax = ident.joint_bounds(irb)
    a_r, b_r = np.random.default_rng(11).uniform(-1, 1, (2, 6, 5)) * 0.5 * vmax[:, None] / 5
    trajectories = {"optimised": exc, "random": ident.FourierTrajectory(0.5 * (lo + hi), a_r, b_r, 0.1),
                    "30 %": ident.FourierTrajectory(exc.q0, 0.3 * exc.a, 0.3 * exc.b, exc.f)}
    t_try = np.arange(0, 10, 0.05)
    beta_true = base.beta(ident.inertial_parameters(irb))

    def identify(trajectory, sigma_tau):
        data, _ = ident.measure(irb, trajectories[trajectory], t_try, sigma_tau=sigma_tau, sigma_q=1e-4, seed=5)
        return data, ident.least_squares(irb, base, data)

    def error_plot(run, fig):
        ax = fig.add_subplot()
        ax.semilogy(np.abs(run[1].beta - beta_true) + 1e-16, "o", label="error")
        ax.legend()

    e08 = ParameterExplorer(identify, {"trajectory": w.Dropdown(options=list(trajectories), value="optimised"),
                                       "sigma_tau": w.FloatLogSlider(value=0.5, min=-2, max=0.7)},
                            error_plot, viewer=viz.Viewer(irb, live=False), trajectory=lambda run: run[0])
    for name in trajectories:
        e08.controls["trajectory"].value = name
        for s in (0.01, 0.1, 1.0, 5.0):
            e08.controls["sigma_tau"].value = s
    explorers = (("04 integrator x step (IRB 140, 0.5 s)", e04), ("05 offset of q2 (IRB 140, <= 10 s)", e05),
                 ("06 wrist Kd (IRB 140, 5 s, Radau)", e06), ("07 STC gamma, payload, noise (PUMA, 10 s)", e07),
                 ("08 trajectory x noise (IRB 140, 200 samples)", e08))
    print(f"\n{'parameter sliders: one update (run + plot + arm)':46s} {'updates':>7s} {'median s':>9s} {'max s':>7s}"
          f"  {'median run / plot / arm s':>26s}")
    for label, ex in explorers:
        lat = np.asarray(ex.latencies[1:])
        parts = np.median(np.asarray(ex.parts[1:]), axis=0)
        print(f"{label:46s} {lat.size:7d} {np.median(lat):9.3f} {lat.max():7.3f}  "
              f"{parts[0]:8.3f} / {parts[1]:.3f} / {parts[2]:.3f}")
    every = np.concatenate([ex.latencies[1:] for _, ex in explorers])
    print(f"target: < 0.5 s per update; {int(np.sum(every > 0.5))} of {every.size} took longer "
          f"(load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores; "
          f"OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS')})")


if __name__ == "__main__":
    main()
    explorers()
