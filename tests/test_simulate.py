"""course_lib.simulate: energy, sampled control, plant changes, failures, input errors, batches."""
import math

import numpy as np
import pytest

from course_lib import dynamics as dyn
from course_lib import load_robot
from course_lib.simulate import (ENERGY_DRIFT_BOUNDS, Controller, SimulationResult, TorqueFunctionError, simulate,
                                 simulate_batch)

SLOW_DEFAULT_RUNS = {"RK23", "BDF", "Radau", "midpoint"}


@pytest.fixture(scope="module")
def irb140():
    return load_robot("irb140")


@pytest.fixture(scope="module")
def pendulum():
    return load_robot("planar_2r")


# ---------------------------------------------------------------------------------------------
# Energy
# ---------------------------------------------------------------------------------------------

def test_default_run_conserves_energy_to_1e_8(irb140):
    """Hoifodt 6.4 simulation 1: zero torque from q = 0 for 10 s at the defaults."""
    res = simulate(irb140, np.zeros(6), np.zeros(6), 10.0)
    assert res.success and res.method == "LSODA"
    assert res.energy[0] == pytest.approx(370.877, abs=5e-4)     # 37.806 g with g = 9.81
    assert np.max(np.abs(res.energy - res.energy[0])) < 1e-8 * res.energy[0]
    assert np.max(np.abs(res.q[-1])) > 0.5                        # it did move (chaotically)


@pytest.mark.parametrize("method", [pytest.param(m, marks=pytest.mark.slow) if m in SLOW_DEFAULT_RUNS else m
                                    for m in ENERGY_DRIFT_BOUNDS])
def test_zero_torque_energy_drift_within_stated_bound(irb140, method):
    duration, bound = ENERGY_DRIFT_BOUNDS[method]
    res = simulate(irb140, np.zeros(6), np.zeros(6), duration, method=method)
    assert res.success, res.message
    drift = np.max(np.abs(res.energy - res.energy[0])) / res.energy[0]
    assert drift < bound, f"{method}: relative drift {drift:.3g} above the stated {bound:g}"


def test_energy_balance_with_torque(pendulum):
    """dE/dt = qd . tau: E(t) - E(0) equals the work of the joint torques."""
    def tau(t, q, qd):
        return np.array([2.0 * math.sin(3.0 * t), -1.0 + 0.5 * math.cos(2.0 * t)])

    res = simulate(pendulum, [0.3, -0.2], [0.0, 0.5], 3.0, tau, method="DOP853", rtol=1e-12, atol=1e-12,
                   dt=1e-3)
    assert res.success
    power = np.einsum("ij,ij->i", res.qd, res.tau)
    # Simpson's rule on the uniform grid (3000 intervals)
    work = np.zeros(len(res.t))
    h = res.t[1] - res.t[0]
    work[2::2] = np.cumsum(h / 3 * (power[0:-2:2] + 4 * power[1:-1:2] + power[2::2]))
    gained = res.energy[::2] - res.energy[0]
    # error budget: Simpson O(h^4) and DOP853's dense output at rtol 1e-12, about 1e-9 of the work
    assert np.max(np.abs(gained - work[::2])) < 1e-8 * np.max(np.abs(work))
    assert np.max(np.abs(work)) > 1.0                              # the torque did real work


# ---------------------------------------------------------------------------------------------
# Sampled controllers: zero-order hold
# ---------------------------------------------------------------------------------------------

class CountingPD:
    """A sampled PD controller that counts its calls and keeps an integer state (the sample index)."""

    def __init__(self, dt, q_ref):
        self.dt = dt
        self.q_ref = np.asarray(q_ref, dtype=float)
        self.outputs = []
        self.updates = 0

    def initial_state(self):
        return 0

    def output(self, t, q, qd, state):
        tau = -20.0 * (q - self.q_ref) - 5.0 * qd
        self.outputs.append((t, state, tau))
        return tau

    def update(self, t, q, qd, state):
        self.updates += 1
        return state + 1


def test_controller_protocol_is_runtime_checkable():
    assert isinstance(CountingPD(0.01, [0, 0]), Controller)


@pytest.mark.parametrize("method", ["rk4", "DOP853", "son"])
def test_zero_order_hold(pendulum, method):
    ctrl = CountingPD(0.01, [0.5, -0.5])
    res = simulate(pendulum, [0.0, 0.0], [0.0, 0.0], 1.0, ctrl, method=method,
                   dt=1e-3 if method == "rk4" else None)
    assert res.success
    assert len(ctrl.outputs) == 100 and ctrl.updates == 100          # exactly t_final / Ts
    np.testing.assert_allclose([o[0] for o in ctrl.outputs], np.arange(100) * 0.01, atol=1e-15)
    assert res.controller_states == list(range(101))
    np.testing.assert_array_equal(res.tau_samples, [o[2] for o in ctrl.outputs])
    # the torque in the result is constant over each [t_k, t_k + Ts)
    k = np.minimum(np.floor(res.t / 0.01 + 1e-9).astype(int), 99)
    np.testing.assert_array_equal(res.tau, res.tau_samples[k])
    # and what was integrated is the held value: one interval by hand
    k0 = 37
    i0 = np.flatnonzero(np.isclose(res.t, k0 * 0.01))[0]
    i1 = np.flatnonzero(np.isclose(res.t, (k0 + 1) * 0.01))[0]
    piece = simulate(pendulum, res.q[i0], res.qd[i0], 0.01, res.tau_samples[k0], method=method,
                     dt={"rk4": 1e-3, "son": 0.01}.get(method))
    np.testing.assert_allclose(piece.q[-1], res.q[i1], rtol=0, atol=1e-9)


def test_son_loop_is_one_eq_5_2_5_3_step_per_sample(pendulum):
    """method="son" with a sampled controller and no dt: Son's plant step, T_s = 0.01 s."""
    ctrl = CountingPD(0.01, [0.5, -0.5])
    res = simulate(pendulum, [0.1, 0.0], [0.0, 0.0], 0.5, ctrl, method="son")
    assert res.dt == 0.01 and len(res.t) == 51
    q, qd = np.array([0.1, 0.0]), np.zeros(2)
    for k in range(50):
        tau = -20.0 * (q - ctrl.q_ref) - 5.0 * qd
        a = dyn.forward_dynamics(pendulum, q, qd, tau)
        q, qd = q + qd * 0.01 + 0.5 * a * 0.01 ** 2, qd + a * 0.01
    np.testing.assert_allclose(res.q[-1], q, rtol=1e-13, atol=1e-14)
    np.testing.assert_allclose(res.qd[-1], qd, rtol=1e-13, atol=1e-14)


def test_stiff_controller_picks_a_stiff_method(irb140):
    class StiffPD:
        dt = None
        stiff = True

        def initial_state(self):
            return None

        def output(self, t, q, qd, state):
            return (-np.array([50, 50, 50, 50, 50, 60.0]) * q - np.array([20, 20, 20, 20, 20, 22.0]) * qd
                    + dyn.gravity_vector(irb140, q))

        def update(self, t, q, qd, state):
            return None

    res = simulate(irb140, np.full(6, 0.3), np.zeros(6), 3.0, StiffPD())
    assert res.success and res.method == "Radau"
    assert np.max(np.abs(res.q[-1])) < 1e-2


# ---------------------------------------------------------------------------------------------
# Plant change
# ---------------------------------------------------------------------------------------------

def test_plant_change_state_continuous_dynamics_switch(pendulum):
    heavy = pendulum.with_payload(1.0)
    q0, t_sw = np.array([0.4, -0.3]), 0.6
    res = simulate(pendulum, q0, np.zeros(2), 1.5, method="DOP853", rtol=1e-12, atol=1e-12,
                   plant_changes=[(t_sw, heavy)], t_eval=np.linspace(0, 1.5, 151))
    assert res.success
    np.testing.assert_allclose(res.t_events["plant_change"], [t_sw])
    assert [p[1] for p in res.plants] == [pendulum, heavy]
    before = simulate(pendulum, q0, np.zeros(2), t_sw, method="DOP853", rtol=1e-12, atol=1e-12)
    i = int(np.flatnonzero(np.isclose(res.t, t_sw))[0])
    np.testing.assert_allclose(res.q[i], before.q[-1], atol=1e-10)       # continuous state
    np.testing.assert_allclose(res.qd[i], before.qd[-1], atol=1e-10)
    after = simulate(heavy, before.q[-1], before.qd[-1], 1.5 - t_sw, method="DOP853", rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(res.q[-1], after.q[-1], atol=1e-8)       # new dynamics after the switch
    light = simulate(pendulum, q0, np.zeros(2), 1.5, method="DOP853", rtol=1e-12, atol=1e-12)
    assert np.max(np.abs(light.q[-1] - res.q[-1])) > 1e-3               # and the switch mattered
    # energies use the plant of each time: the payload's potential energy appears at the switch
    np.testing.assert_allclose(res.potential[i], dyn.potential_energy(heavy, res.q[i]))
    np.testing.assert_allclose(res.potential[i - 1], dyn.potential_energy(pendulum, res.q[i - 1]))


# ---------------------------------------------------------------------------------------------
# Failures keep a partial result
# ---------------------------------------------------------------------------------------------

def test_blow_up_stops_with_partial_result(pendulum):
    def tau(t, q, qd):
        return np.array([np.nan, 0.0]) if t > 0.3 else np.zeros(2)

    res = simulate(pendulum, [0.2, 0.1], [0.0, 0.0], 1.0, tau, method="rk4", dt=1e-3)
    assert not res.success and res.status == -1
    assert "non-finite" in res.message and "t = 0.301" in res.message
    assert res.t[-1] == pytest.approx(0.3, abs=1e-9) and np.all(np.isfinite(res.q))
    np.testing.assert_allclose(res.t_events["stop"], [0.301])


def test_energy_bound_stops_the_run(pendulum):
    res = simulate(pendulum, [0.2, 0.1], [0.0, 0.0], 2.0, [5.0, 0.0], method="RK45", energy_bound=1.0)
    assert not res.success and res.status == -1 and "energy_bound" in res.message
    assert abs(res.energy[-1] - res.energy[0]) <= 1.0 < 2.0
    assert 0 < res.t_events["stop"][0] < 2.0


def test_integrator_failure_is_reported(irb140):
    """A stiff PD loop with the fixed-point midpoint rule at a far too large step: it cannot converge."""
    def pd(t, q, qd):
        return -50.0 * q - 20.0 * qd + dyn.gravity_vector(irb140, q)

    res = simulate(irb140, np.full(6, 0.3), np.zeros(6), 1.0, pd, method="midpoint", dt=0.05)
    assert not res.success and res.status == -1 and "did not converge" in res.message
    assert res.t[-1] < 1.0 and len(res.t) >= 1


# ---------------------------------------------------------------------------------------------
# Input errors, raised before integrating
# ---------------------------------------------------------------------------------------------

@pytest.mark.parametrize("kwargs, match", [
    (dict(q0=[0.0, 0.0, 0.0]), "q0"),
    (dict(qd0=[0.0]), "qd0"),
    (dict(t_final=0.0), "t_final"),
    (dict(t_final=-1.0), "t_final"),
    (dict(dt=0.0, method="rk4"), "dt"),
    (dict(dt=-1e-3, method="rk4"), "dt"),
    (dict(method="ode45"), "method"),
    (dict(torque=[1.0, 2.0, 3.0]), "torque"),
    (dict(torque=lambda t, q, qd: np.zeros(3)), "torque"),
    (dict(plant_changes=[(5.0, None)]), "plant_changes"),
    (dict(t_eval=[0.5, 0.2]), "t_eval"),
    (dict(energy_bound=-1.0), "energy_bound"),
])
def test_input_errors(pendulum, kwargs, match):
    args = dict(q0=[0.1, 0.2], qd0=[0.0, 0.0], t_final=1.0)
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        simulate(pendulum, args.pop("q0"), args.pop("qd0"), args.pop("t_final"), **args)


def test_wrong_torque_shape_is_caught_at_the_first_call(pendulum):
    calls = []

    def bad(t, q, qd):
        calls.append(t)
        return np.zeros(3)

    with pytest.raises(ValueError, match=r"torque.*shape \(3,\).*expected \(2,\)"):
        simulate(pendulum, [0.1, 0.2], [0.0, 0.0], 1.0, bad, method="RK45")
    assert calls == [0.0]


# ---------------------------------------------------------------------------------------------
# Results, outputs, dynamics objects
# ---------------------------------------------------------------------------------------------

def test_result_is_frozen_and_time_on_axis_0(pendulum):
    res = simulate(pendulum, [0.1, 0.2], [0.0, 0.0], 0.5, method="RK45", dt=0.05)
    assert isinstance(res, SimulationResult)
    np.testing.assert_allclose(res.t, np.arange(11) * 0.05, atol=1e-15)
    assert res.q.shape == res.qd.shape == res.tau.shape == (11, 2) and res.energy.shape == (11,)
    with pytest.raises(AttributeError):
        res.t = None
    assert "RK45" in repr(res)


def test_fixed_step_hits_t_eval(pendulum):
    t_eval = [0.0, 0.0123, 0.5, 1.0]
    res = simulate(pendulum, [0.1, 0.2], [0.0, 0.0], 1.0, method="rk4", dt=1e-3, t_eval=t_eval)
    np.testing.assert_allclose(res.t, t_eval)
    ref = simulate(pendulum, [0.1, 0.2], [0.0, 0.0], 1.0, method="DOP853", rtol=1e-12, atol=1e-12, t_eval=t_eval)
    np.testing.assert_allclose(res.q, ref.q, atol=1e-10)


class RobotFreeDynamics:
    """The shape of a generated module: the dynamics functions without the robot argument."""

    def __init__(self, robot):
        self.robot = robot
        self.calls = 0

    def forward_dynamics(self, q, qd, tau):
        self.calls += 1
        return dyn.forward_dynamics(self.robot, q, qd, tau, impl="numpy")


def test_dynamics_object_is_used(pendulum):
    module = RobotFreeDynamics(pendulum)
    res = simulate(pendulum, [0.1, 0.2], [0.0, 0.0], 0.5, method="rk4", dt=1e-2, dynamics=module)
    ref = simulate(pendulum, [0.1, 0.2], [0.0, 0.0], 0.5, method="rk4", dt=1e-2)
    assert module.calls == res.nfev == 200
    np.testing.assert_allclose(res.q, ref.q, rtol=0, atol=1e-13)
    with pytest.raises(ValueError, match="dynamics"):
        simulate(pendulum, [0.1, 0.2], [0.0, 0.0], 0.5, dynamics=object())


# ---------------------------------------------------------------------------------------------
# Batches
# ---------------------------------------------------------------------------------------------

def test_batch_equals_single_runs(irb140, rng):
    Q0 = rng.uniform(-1, 1, size=(5, 6))
    QD0 = rng.uniform(-0.5, 0.5, size=(5, 6))
    batch = simulate_batch(irb140, Q0, QD0, 0.5, 1e-3, save_every=100)
    assert batch.q.shape == (5, 6) and batch.q_saved.shape == (6, 5, 6)
    assert batch.nfev == 4 * 500
    ref0 = simulate(irb140, Q0[0], QD0[0], 0.5, method="rk4", dt=1e-3)
    for i in range(5):
        single = simulate(irb140, Q0[i], QD0[i], 0.5, method="rk4", dt=1e-3)
        np.testing.assert_allclose(batch.q[i], single.q[-1], rtol=0, atol=1e-12)
        np.testing.assert_allclose(batch.qd[i], single.qd[-1], rtol=0, atol=1e-11)
        np.testing.assert_allclose(batch.q_saved[:, i], single.q[::100], rtol=0, atol=1e-12)
        d = np.max(np.abs(single.q - ref0.q))
        assert batch.divergence[i] == pytest.approx(d, abs=1e-12)
    assert batch.divergence[0] == 0.0
    np.testing.assert_allclose(batch.energy0, dyn.total_energy(irb140, Q0, QD0))


def test_batch_threshold_time_and_chunks(pendulum):
    Q0 = np.array([[0.5, 0.0], [0.5 + 1e-3, 0.0], [0.5, 1e-2]])
    a = simulate_batch(pendulum, Q0, np.zeros(2), 10.0, 1e-2, threshold=0.5, chunk_size=2)
    b = simulate_batch(pendulum, Q0, np.zeros(2), 10.0, 1e-2, threshold=0.5, chunk_size=64)
    np.testing.assert_array_equal(a.q, b.q)
    np.testing.assert_array_equal(a.t_diverge, b.t_diverge)
    assert np.isnan(a.t_diverge[0]) and np.all(np.isfinite(a.t_diverge[1:]))
    assert a.t_diverge[1] > a.t_diverge[2] > 0       # the larger offset separates sooner
    with pytest.raises(ValueError, match="Q0"):
        simulate_batch(pendulum, np.zeros((3, 3)), np.zeros(2), 1.0, 1e-2)
    with pytest.raises(ValueError, match="dt"):
        simulate_batch(pendulum, Q0, np.zeros(2), 1.0, 0.0)


@pytest.mark.parametrize("method, dt", [("rk4", 1e-2), ("RK45", None), ("semi_implicit", 1e-3)])
def test_stop_when_ends_a_successful_run_at_the_located_time(pendulum, method, dt):
    """The stop is located inside the step by bisection: where |q1 - 0.2| crosses 0.5, to round-off
    (the condition at the recorded state holds, an instant earlier it does not), not at a step's end."""
    cond = lambda t, q, qd: abs(q[0] - 0.2) > 0.5  # noqa: E731
    res = simulate(pendulum, [0.2, 0.1], [0.0, 0.0], 5.0, method=method, dt=dt, stop_when=cond)
    assert res.success and res.status == 1 and "stop_when" in res.message
    assert res.t_events["stop"][0] == res.t[-1] < 5.0
    assert abs(res.q[-1, 0] - 0.2) == pytest.approx(0.5, abs=1e-9)          # on the boundary, not past it
    assert abs(res.q[-2, 0] - 0.2) <= 0.5 and np.all(np.diff(res.t) > 0)
    fine = simulate(pendulum, [0.2, 0.1], [0.0, 0.0], 5.0, method="DOP853", rtol=1e-12, atol=1e-12, stop_when=cond)
    assert res.t[-1] == pytest.approx(fine.t[-1], abs={"rk4": 1e-6, "RK45": 1e-5, "semi_implicit": 1e-2}[method])
    with_eval = simulate(pendulum, [0.2, 0.1], [0.0, 0.0], 5.0, method="RK45", t_eval=np.linspace(0, 5, 501),
                         stop_when=cond)
    assert with_eval.t[-1] == pytest.approx(fine.t[-1], abs=1e-5) and np.all(np.diff(with_eval.t) > 0)


def test_progress_bar_is_plain_text(pendulum, capsys):
    res = simulate(pendulum, [0.2, 0.1], [0.0, 0.0], 0.1, method="rk4", dt=1e-3, progress=True)
    err = capsys.readouterr().err
    assert res.success and "100%" in err and err.endswith("\n")
    batch = simulate_batch(pendulum, [[0.2, 0.1]], [0.0, 0.0], 0.1, 1e-2, progress=True)
    assert "simulate_batch" in capsys.readouterr().err and batch.q.shape == (1, 2)


@pytest.mark.slow
def test_progress_bar_in_a_notebook_kernel_is_on_stdout_not_red_stderr():
    """In JupyterLab stderr is shown on red, as an error (the issue saw notebook 04's bars so): in a real
    kernel the bar goes to stdout, with its carriage returns, and nothing to stderr."""
    jupyter_client = pytest.importorskip("jupyter_client")
    km, kc = jupyter_client.manager.start_new_kernel(kernel_name="python3")
    try:
        code = ("from course_lib import load_robot\nfrom course_lib.simulate import simulate\n"
                "r = simulate(load_robot('planar_2r'), [0.2, 0.1], [0.0, 0.0], 0.1, method='rk4', dt=1e-3, "
                "progress=True)\nassert r.success")
        streams = {"stdout": "", "stderr": ""}
        reply = kc.execute_interactive(code, timeout=120, output_hook=lambda msg: streams.__setitem__(
            msg["content"]["name"], streams[msg["content"]["name"]] + msg["content"]["text"])
            if msg["msg_type"] == "stream" else None)
        assert reply["content"]["status"] == "ok", reply["content"]
    finally:
        kc.stop_channels()
        km.shutdown_kernel(now=True)
    assert streams["stderr"] == ""
    assert "\rsimulate [" in streams["stdout"] and "100%" in streams["stdout"] and streams["stdout"].endswith("\n")


# ---------------------------------------------------------------------------------------------
# Runaways, budgets and torque functions that misbehave: stopped with when and why
# ---------------------------------------------------------------------------------------------

def test_huge_torque_is_a_runaway_not_minutes_of_silence(pendulum):
    """1e6 N m on a 2 kg arm: the run stops at the runaway speed, after a few steps, saying when."""
    for method in ("RK45", "rk4"):
        res = simulate(pendulum, [0.1, 0.2], [0.0, 0.0], 10.0, [1e6, 1e6], method=method)
        assert res.status == -1 and not res.success
        assert res.message.startswith("runaway: joint") and "rad/s at t = " in res.message
        assert res.t_events["stop"][0] < 0.1 and len(res.t) < 2000
        assert np.all(np.abs(res.qd[:-1]) <= 1e3)
    ok = simulate(pendulum, [0.1, 0.2], [0.0, 0.0], 0.01, [1e6, 1e6], method="rk4", dt=1e-4, runaway_speed=None)
    assert ok.success and np.max(np.abs(ok.qd)) > 1e3        # the bound is the only thing that stopped it


def test_step_budget(pendulum):
    with pytest.raises(ValueError, match=r"t_final = 1e\+09 s at dt = 0.001 s takes 1e\+12 steps, more than max_steps"):
        simulate(pendulum, [0.1, 0.2], [0.0, 0.0], 1e9, method="rk4")
    res = simulate(pendulum, [0.1, 0.2], [0.0, 0.0], 1e9, method="RK45", max_steps=500)
    assert res.status == -1 and "step budget max_steps = 500 was used up at t = " in res.message
    assert len(res.t) == 501 and res.t_events["stop"][0] == res.t[-1]
    assert simulate(pendulum, [0.1, 0.2], [0.0, 0.0], 0.5, method="rk4", dt=1e-3, max_steps=500).success


def test_no_wall_clock_by_default_and_an_optional_limit(pendulum):
    a = simulate(pendulum, [0.1, 0.2], [0.0, 0.0], 0.3, method="RK45")
    b = simulate(pendulum, [0.1, 0.2], [0.0, 0.0], 0.3, method="RK45", wall_time_limit=3600.0)
    assert a.success and np.array_equal(a.q, b.q)
    tiny = simulate(pendulum, [0.1, 0.2], [0.0, 0.0], 1e6, method="RK45", wall_time_limit=1e-9)
    assert tiny.status == -1 and "wall_time_limit" in tiny.message


def test_progress_shows_the_time_left(pendulum, capsys):
    simulate(pendulum, [0.1, 0.2], [0.0, 0.0], 0.2, method="rk4", progress=True)
    err = capsys.readouterr().err
    assert "100%" in err and "s left" in err
    simulate(pendulum, [0.1, 0.2], [0.0, 0.0], 0.2, method="rk4")          # short: silent by default
    assert capsys.readouterr().err == ""


def test_exception_in_a_torque_function_names_time_and_state(pendulum):
    def torque(t, q, qd):
        if t > 0.05:
            raise KeyError("gain table")
        return np.zeros(2)

    for method in ("rk4", "RK45", "Radau"):
        with pytest.raises(TorqueFunctionError, match=r"torque function .*torque raised KeyError: 'gain table' at "
                                                      r"t = 0\.05\d* s, q = \[.*\] rad, qd = \[.*\] rad/s") as exc:
            simulate(pendulum, [0.1, 0.2], [0.0, 0.0], 0.2, torque, method=method)
        assert isinstance(exc.value.__cause__, KeyError)

    class Broken:
        dt = 0.01

        def output(self, t, q, qd, state):
            return np.zeros(2)

        def update(self, t, q, qd, state):
            raise ZeroDivisionError("division by zero")

    with pytest.raises(TorqueFunctionError, match=r"controller's update raised ZeroDivisionError.* at t = 0 s"):
        simulate(pendulum, [0.1, 0.2], [0.0, 0.0], 0.2, Broken(), method="rk4")


def test_torque_function_returning_a_string_says_which(pendulum):
    for method in ("rk4", "RK45"):
        with pytest.raises(ValueError, match=r"torque: the torque function returned 'zero' \(str\) at t = 0 s; "
                                             r"expected numbers, an array of shape \(2,\)"):
            simulate(pendulum, [0.1, 0.2], [0.0, 0.0], 0.2, lambda t, q, qd: "zero", method=method)


def test_collapsing_step_size_stops_the_run(pendulum):
    """A torque that grows without bound as t -> 0.3 s: the adaptive step shrinks towards zero; the
    run stops at the singularity with the reason instead of creeping on."""
    def torque(t, q, qd):
        return np.array([1.0 / (0.3 - t) ** 2, 0.0]) if t < 0.3 else np.zeros(2)

    res = simulate(pendulum, [0.1, 0.2], [0.0, 0.0], 1.0, torque, method="RK45", runaway_speed=None)
    assert res.status == -1 and "step size of RK45 collapsed" in res.message
    assert res.t_events["stop"][0] == pytest.approx(0.3, abs=1e-6)


# ---- drive terms: the energy balance with friction (issue 16) ----
def _planar_2r_with_drive():
    import dataclasses
    r = load_robot("planar_2r")
    links = tuple(dataclasses.replace(ln, armature=0.02 * (2 - k), viscous=0.3, coulomb=(0.8, -0.5))
                  for k, ln in enumerate(r.links))
    return r.replace(links=links, coulomb_velocity=0.05)


@pytest.mark.parametrize("method", ["DOP853", "rk4"])
@pytest.mark.slow
def test_energy_balance_with_friction_along_a_simulation(method):
    """E(t) - E(0) = int (qd . tau - qd . f(qd)) dt: the result's power and dissipation, integrated by the
    trapezoidal rule on a fine output grid; E has the rotors' armature energy, f the regularised Coulomb."""
    from scipy.integrate import cumulative_trapezoid

    robot = _planar_2r_with_drive()

    def torque(t, q, qd):
        return np.array([6.0 * np.sin(3.0 * t), 2.0 * np.cos(5.0 * t)])

    res = simulate(robot, [0.3, -0.2], [1.0, -2.0], 2.0, torque, method=method, dt=2e-4)
    assert res.success, res.message
    np.testing.assert_allclose(res.friction, dyn.friction_torque(robot, res.qd), rtol=1e-15)
    assert np.all(res.dissipation >= 0)
    np.testing.assert_allclose(res.kinetic, dyn.kinetic_energy(robot, res.q, res.qd), rtol=1e-14)
    supplied = cumulative_trapezoid(res.power, res.t, initial=0.0)
    lost = cumulative_trapezoid(res.dissipation, res.t, initial=0.0)
    assert lost[-1] > 1.0                                              # friction took a real share
    drift = res.energy - res.energy[0]
    np.testing.assert_allclose(drift, supplied - lost, atol=1e-4 * lost[-1])
    assert np.max(np.abs(drift - supplied)) > 0.5 * lost[-1]            # without friction's share it fails


def test_friction_brings_a_free_arm_to_rest_and_energy_only_falls():
    robot = _planar_2r_with_drive().with_gravity((0.0, 0.0, 0.0))
    res = simulate(robot, [0.0, 0.0], [3.0, -4.0], 3.0, method="DOP853", dt=1e-3)
    assert res.success
    assert np.all(np.diff(res.energy) <= 1e-12 * res.energy[0])
    assert res.energy[-1] < 0.1 * res.energy[0]


def test_regularised_coulomb_creeps_at_the_documented_speed():
    """docs/friction.md: under a torque |tau| < c a joint does not stick but creeps at v_c artanh(tau / c)
    (tanh(qd / v_c) = tau / c at the steady state; no gravity, no viscous friction)."""
    from course_lib import Link, Robot
    link = Link(a=0.5, alpha=0.0, d=0.0, theta=0.0, mass=1.0, com=(-0.25, 0.0, 0.0),
                inertia=((0.0, 0.0, 0.0), (0.0, 0.02, 0.0), (0.0, 0.0, 0.02)), armature=0.01, coulomb=1.0)
    robot = Robot(name="1R with Coulomb friction", source="test", convention="standard", gravity=(0.0, 0.0, 0.0),
                  links=(link,))
    for tau in (0.5, -0.8):
        res = simulate(robot, [0.0], [0.0], 0.5, np.array([tau]), method="LSODA", dt=0.01)
        assert res.success
        creep = robot.coulomb_velocity * np.arctanh(tau / 1.0)
        np.testing.assert_allclose(res.qd[-1, 0], creep, rtol=1e-6)
    assert 0.5 * robot.coulomb_velocity < abs(robot.coulomb_velocity * np.arctanh(0.5)) < 0.6 * robot.coulomb_velocity


@pytest.mark.parametrize("method", ["rk4", "semi_implicit", "RK23", "RK45", "DOP853", "Radau", "BDF", "LSODA"])
def test_a_run_that_starts_where_the_dynamics_are_undefined_stops_and_says_where(method):
    """An arm whose last link has neither mass nor inertia has a singular mass matrix everywhere: every
    method stops at once with status -1 and names the state where M is singular (not the NaN that
    follows it).  An adaptive method used to loop for ever there: scipy's first step size from a
    non-finite derivative is NaN."""
    import dataclasses

    r = load_robot("planar_2r")
    r = r.replace(links=(r.links[0], dataclasses.replace(r.links[1], mass=0.0, inertia=np.zeros((3, 3)))))
    import signal

    def hung(signum, frame):
        raise TimeoutError(f"{method}: simulate did not stop within 30 s")

    previous = signal.signal(signal.SIGALRM, hung)       # a regression hangs: make it a failure
    signal.alarm(30)
    try:
        res = simulate(r, [0.3, 0.0], [0.0, 0.0], 0.1, None, method=method)
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)
    assert res.status == -1 and not res.success
    assert "singular at q = [0.3, 0.0] rad" in res.message, res.message
    assert res.t[-1] <= 1e-3


def test_stop_conditions_are_event_objects():
    """scipy's pattern: every stop condition is an object with .terminal and the status it ends the run with."""
    from course_lib import events

    kinds = {events.NonFinite: -1, events.Runaway: -1, events.EnergyBound: -1, events.StepCollapse: -1,
             events.StepBudget: -1, events.WallClock: -1, events.StopWhen: 1}
    for cls, status in kinds.items():
        assert issubclass(cls, events.StopEvent) and cls.terminal and cls.status == status, cls
    robot = load_robot("planar_2r")
    res = simulate(robot, [0.5, 0.0], [0.0, 0.0], 1.0, method="rk4", dt=1e-3, stop_when=lambda t, q, qd: q[0] < 0.3)
    step_ended = res.t[-1]
    assert res.status == 1 and res.success and abs(res.q[-1, 0] - 0.3) < 1e-9, res.message
    assert res.t_events["stop"][0] == step_ended


def test_no_function_of_the_driver_is_long():
    """simulate is a run object of short methods: no function of simulate.py or events.py has more than 80
    lines of code (its docstring not counted)."""
    import ast
    from pathlib import Path

    import course_lib

    root = Path(course_lib.__file__).parent
    for name in ("simulate.py", "events.py"):
        for node in ast.walk(ast.parse((root / name).read_text(encoding="utf-8"))):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                body = node.body
                if len(body) > 1 and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant):
                    body = body[1:]
                lines = body[-1].end_lineno - body[0].lineno + 1
                assert lines <= 80, f"{name}: {node.name} has {lines} lines of code"
