"""Son (1993), chapter 5: the self-tuning controller's Tests 1-3 on the PUMA 600, replayed.

A reproduction of the thesis's experiments, not textbook material: :class:`SonReading` names one
reading of what the thesis leaves open (guide ``son1993.md`` A1-A19, ``stc-feasibility.md``), the
default R* reproduces its claims; :func:`run_son_test` runs Test 1, 2 or 3 with the controller of
:mod:`course_lib.adaptive`; :func:`seed_table` runs them over noise seeds (the stored table is
``course_lib/data/stc/seed_table.csv``, ``python -m course_lib regenerate stc``); and
:func:`run_son_baseline` runs the PD and computed-torque baselines.
"""
from __future__ import annotations

import dataclasses
import math
import time as _time
from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from .. import dynamics as _dyn
from ..adaptive import READY, SelfTuningController
from ..resources import data_path
from ..trajectories import SinusoidalVelocity

__all__ = ["SonReading", "READINGS", "SonRun", "run_son_test", "run_son_baseline", "son_reference",
           "son_controller", "seed_table", "write_seed_table", "read_seed_table", "summarize", "TABLE_READINGS",
           "SEED_TABLE_PATH", "TABLE_METRICS"]



@dataclass(frozen=True)
class SonReading:
    """One reading of what Son (1993) leaves open; the defaults are R* (``stc-feasibility.md`` row L2).

    Attributes
    ----------
    name : str
    freq_hz : float
        Desired-velocity frequency [Hz]: 0.008 (literal "0.008 (cycles/sec)") or 0.8
        (0.008 cycles per sample).  Not restated for Test 2/3: the same.
    t_final : float
        Run length [s] (not given; 20 s: 14 s after the 6-s pickup, the longest
        length for which Test 1 stays bounded in every seed tried).
    q0 : tuple of 6 float
        Starting posture [rad], ``Theta(0) = Theta_d(0) = Theta_m(0)`` (not given; default
        :data:`READY`; the least text-grounded and most consequential choice).
    vmax : tuple of 3 float
        ``Vmax`` [rad/s] of Tests 1, 2, 3 (the thesis: 2, 3.5, 3.5).
    v0 : float
        ``Initial_Velocity`` [rad/s] (not given; 0).
    payload_mass, payload_time : float
        The load of Tests 2 and 3 [kg] at link 6's centre of mass, picked up at [s] (thesis: 1 kg, 6 s).
    integrator : {"son", "rk4"}
        Plant: eq 5.2-5.3 one step per sample (thesis), or RK4 with ``substeps`` steps per sample.
    substeps : int
    b_init, g_init, p0, predictor, regressor, input_matrix, b_bounds, trace_max
        Passed to :class:`SelfTuningController`.
    Ts, forgetting, noise_variance : float
        Thesis values 0.01 s, 0.99, 0.01 (rad/s)^2.
    speed_limit : float
        "Bounded" means every true joint rate stays below this [rad/s] (and finite) for the whole run.
    good_threshold : float
        "Good" tracking: max over time of ``|Theta_m - Theta_d|`` below this [rad] on every joint
        (our threshold; the thesis gives no numbers).
    """

    name: str = "R*"
    freq_hz: float = 0.008
    t_final: float = 20.0
    q0: tuple = READY
    vmax: tuple = (2.0, 3.5, 3.5)
    v0: float = 0.0
    payload_mass: float = 1.0
    payload_time: float = 6.0
    integrator: str = "son"
    substeps: int = 5
    b_init: str = "dinv"
    g_init: str = "nominal"
    p0: tuple = (1.0, 1.0, 1.0)
    predictor: str = "euler"
    regressor: str = "ua"
    input_matrix: str = "diagonal"
    b_bounds: Optional[tuple] = None
    trace_max: Optional[float] = None
    Ts: float = 0.01
    forgetting: float = 0.99
    noise_variance: float = 0.01
    speed_limit: float = 100.0
    good_threshold: float = 0.1

    def replace(self, **changes) -> "SonReading":
        """A new reading with some fields changed."""
        return dataclasses.replace(self, **changes)


#: Named readings: R* (recommended), the literal DH-zero start, the 0.8-Hz reading, the robust variants.
READINGS = {
    "R*": SonReading(),
    "q0=0 Dii": SonReading(name="q0=0 Dii", q0=(0.0,) * 6, b_init="dii"),
    "0.8Hz T12": SonReading(name="0.8Hz T12", freq_hz=0.8, t_final=12.0),
    "R* projection": SonReading(name="R* projection", b_bounds=(0.25, 10.0)),
    "R* full B0": SonReading(name="R* full B0", input_matrix="full"),
    "R* regressor U": SonReading(name="R* regressor U", regressor="u"),
    "R* no predictor": SonReading(name="R* no predictor", predictor="none"),
    "R* no payload": SonReading(name="R* no payload", payload_mass=0.0),
    "R* projection no payload": SonReading(name="R* projection no payload", b_bounds=(0.25, 10.0), payload_mass=0.0),
}


#: Readings in the committed seed table ``course_lib/data/stc/seed_table.csv`` (Tests 1-3, seeds 0-19).
TABLE_READINGS = ("R*", "q0=0 Dii", "0.8Hz T12", "R* regressor U", "R* no predictor", "R* projection",
                  "R* full B0", "R* no payload", "R* projection no payload")


#: The committed seed table (``python -m course_lib regenerate stc`` rewrites it).
SEED_TABLE_PATH = data_path("stc", "seed_table.csv")


def _reading(reading):
    if isinstance(reading, SonReading):
        return reading
    try:
        return READINGS[reading]
    except KeyError:
        raise ValueError(f"reading must be a SonReading or one of {sorted(READINGS)}; got {reading!r}") from None


@dataclass(frozen=True)
class SonRun:
    """One run of :func:`run_son_test`; arrays have the sample index on axis 0 (``t_k = k Ts``).

    Attributes
    ----------
    test, seed : int
    reading : SonReading
    t : ndarray (K,)
        Sample instants [s].
    q, qd : ndarray (K, n)
        True angles [rad] and rates [rad/s] at the samples.
    q_m, qd_m : ndarray (K, n)
        Measured (trapezoid) angles and measured rates.
    q_d, qd_d : ndarray (K, n)
        Desired angles and rates.
    u, u_a : ndarray (K, n)
        Applied torque and its adaptive part [N m].
    b : ndarray (K, n)
        Estimated ``b_ii`` after sample k [rad/s per N m] (diagonal of ``B0``).
    theta : ndarray (K, n, p)
        All estimates after sample k (input entries scaled by ``b_nom``).
    bounded : bool
        Finite and ``|qd| <= speed_limit`` for the whole run.
    t_div : float
        First time the run left the bound [s] (nan if bounded).
    wall_time : float
        Seconds of the simulation.
    result : SimulationResult
    """

    test: int
    seed: int
    reading: SonReading
    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    q_m: np.ndarray
    qd_m: np.ndarray
    q_d: np.ndarray
    qd_d: np.ndarray
    u: np.ndarray
    u_a: np.ndarray
    b: np.ndarray
    theta: np.ndarray
    bounded: bool
    t_div: float
    wall_time: float
    result: object = field(repr=False, default=None)

    @property
    def e_m(self):
        """Measured position error ``Theta_m - Theta_d`` [rad] (what Son plots), (K, n)."""
        return self.q_m - self.q_d

    @property
    def e_true(self):
        """True position error ``Theta - Theta_d`` [rad] (includes the trapezoid's noise random walk)."""
        return self.q - self.q_d

    def metrics(self):
        """RMS and max |error| per joint [rad], measured and true, up to ``t_div`` for a diverged run."""
        K = len(self.t)
        if not self.bounded and math.isfinite(self.t_div):
            K = int(np.searchsorted(self.t, self.t_div))
        em, et = self.e_m[:K], self.e_true[:K]
        with np.errstate(all="ignore"):
            out = {"rms_m": np.sqrt(np.mean(em ** 2, axis=0)), "max_m": np.max(np.abs(em), axis=0),
                   "rms_t": np.sqrt(np.mean(et ** 2, axis=0)), "max_t": np.max(np.abs(et), axis=0)}
        out["good"] = bool(self.bounded and np.all(out["max_m"] < self.reading.good_threshold))
        return out


def son_reference(test, reading="R*"):
    """The desired trajectory of Test 1, 2 or 3: :class:`SinusoidalVelocity` from ``q0`` on every joint."""
    r = _reading(reading)
    if test not in (1, 2, 3):
        raise ValueError(f"test must be 1, 2 or 3; got {test!r}")
    return SinusoidalVelocity(r.q0, r.vmax[test - 1], r.freq_hz, v0=r.v0)


def son_controller(test, seed=0, reading="R*", model=None):
    """The :class:`SelfTuningController` of Test 1, 2 or 3 under a reading (``model`` default puma600)."""
    from ..robot import load_robot
    r = _reading(reading)
    model = load_robot("puma600") if model is None else model
    return SelfTuningController(
        model, r.q0, son_reference(test, r), Ts=r.Ts, forgetting=r.forgetting, noise_variance=r.noise_variance,
        seed=seed, b_init=r.b_init, g_init=r.g_init, p0=r.p0, predictor=r.predictor,
        precompensation=(test == 3), regressor=r.regressor, input_matrix=r.input_matrix,
        b_bounds=r.b_bounds, trace_max=r.trace_max)


def run_son_test(test=1, seed=0, reading="R*", *, robot=None, dynamics=None):
    """Run Son's Test 1, 2 or 3 on the six-joint PUMA 600 with :func:`course_lib.simulate.simulate`.

    Test 1: ``Vmax = 2 rad/s``, no payload.  Test 2: ``Vmax = 3.5 rad/s``, a 1 kg point
    mass at link 6's centre of mass from 6 s (``robot.with_payload``, a plant change the
    controller does not know).  Test 3: Test 2 plus ``U_n = C(q_d, qd_d) + G(q_d)``.
    The plant is integrated with eq 5.2-5.3 (``method="son"``, one step per sample) or RK4.

    Parameters
    ----------
    test : {1, 2, 3}
    seed : int
        Seed of the measurement noise.
    reading : SonReading or str
        A reading or a key of :data:`READINGS` (default ``"R*"``).
    robot : Robot, optional
        Plant and nominal model (default ``load_robot("puma600")``).
    dynamics : module, optional
        Passed to ``simulate`` (e.g. a generated dynamics module).

    Returns
    -------
    SonRun

    Examples
    --------
    >>> run = run_son_test(1, seed=0, reading=READINGS["R*"].replace(t_final=2.0))
    >>> run.bounded, run.q.shape
    (True, (200, 6))
    """
    from ..robot import load_robot
    from ..simulate import simulate
    r = _reading(reading)
    robot = load_robot("puma600") if robot is None else robot
    ctrl = son_controller(test, seed, r, model=robot)
    changes = []
    if test in (2, 3) and r.payload_mass > 0 and r.payload_time < r.t_final:
        changes = [(r.payload_time, robot.with_payload(r.payload_mass))]
    if r.integrator == "son":
        method, dt = "son", r.Ts
    elif r.integrator == "rk4":
        method, dt = "rk4", r.Ts / int(r.substeps)
    else:
        raise ValueError(f"integrator must be 'son' or 'rk4'; got {r.integrator!r}")
    wall0 = _time.perf_counter()
    res = simulate(robot, r.q0, np.zeros(robot.n), r.t_final, torque=ctrl, method=method, dt=dt,
                   plant_changes=changes, dynamics=dynamics)
    wall = _time.perf_counter() - wall0
    states = res.controller_states[1:]
    K = len(states)
    if r.integrator == "son":
        rows = np.arange(K)
    else:
        rows = np.arange(K) * int(r.substeps)
    K = min(K, int(np.sum(rows < len(res.t))))
    states, rows = states[:K], rows[:K]
    t = res.t[rows]
    q, qd = res.q[rows], res.qd[rows]
    q_d, qd_d, _ = ctrl.reference.evaluate(t)
    q_m = np.array([s.q_m for s in states]).reshape(K, -1)
    qd_m = np.array([s.qd_m for s in states]).reshape(K, -1)
    u = np.array([s.u for s in states]).reshape(K, -1)
    u_a = np.array([s.u_a for s in states]).reshape(K, -1)
    theta = np.array([s.theta for s in states]).reshape(K, robot.n, -1)
    b = theta[:, np.arange(robot.n), robot.n + (np.arange(robot.n) if r.input_matrix == "full" else 0)] * ctrl.b_nom
    with np.errstate(invalid="ignore"):
        speed = np.max(np.abs(res.qd), axis=1)
    bad = np.nonzero(~(speed <= r.speed_limit))[0]
    if bad.size:
        bounded, t_div = False, float(res.t[bad[0]])
    elif not res.success:
        bounded, t_div = False, float(res.t_events["stop"][0]) if len(res.t_events["stop"]) else float(res.t[-1])
    else:
        bounded, t_div = True, math.nan
    return SonRun(test=test, seed=seed, reading=r, t=t, q=q, qd=qd, q_m=q_m, qd_m=qd_m, q_d=q_d, qd_d=qd_d,
                  u=u, u_a=u_a, b=b, theta=theta, bounded=bounded, t_div=t_div, wall_time=wall, result=res)


#: Columns of a seed table (per-joint columns j1..j6 follow each metric name).
TABLE_METRICS = ("rms_m", "max_m", "rms_t", "max_t")


def seed_table(reading="R*", tests=(1, 2, 3), seeds=range(20), *, robot=None):
    """Run every (test, seed) and return one row (a dict) per run.

    Each row: ``reading, test, seed, bounded, good, t_div`` and, per joint
    ``j = 1..n``, ``rms_m_j, max_m_j, rms_t_j, max_t_j`` [rad] (measured and
    true position error, up to ``t_div`` for a diverged run).
    """
    r = _reading(reading)
    rows = []
    for test in tests:
        for seed in seeds:
            run = run_son_test(test, int(seed), r, robot=robot)
            m = run.metrics()
            row = {"reading": r.name, "test": test, "seed": int(seed), "bounded": run.bounded,
                   "good": m["good"], "t_div": run.t_div}
            for name in TABLE_METRICS:
                for j, v in enumerate(m[name], start=1):
                    row[f"{name}_{j}"] = float(v)
            rows.append(row)
    return rows


def write_seed_table(rows, path):
    """Write rows of :func:`seed_table` as CSV (``%.9g``)."""
    import csv
    keys = list(rows[0])
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(keys)
        for row in rows:
            w.writerow([f"{row[k]:.9g}" if isinstance(row[k], float) else row[k] for k in keys])


def read_seed_table(path=None):
    """Read a CSV written by :func:`write_seed_table` back into rows (typed); default :data:`SEED_TABLE_PATH`."""
    path = SEED_TABLE_PATH if path is None else path
    import csv
    rows = []
    with open(path, newline="") as fh:
        for row in csv.DictReader(fh):
            out = {}
            for k, v in row.items():
                if k == "reading":
                    out[k] = v
                elif k in ("test", "seed"):
                    out[k] = int(v)
                elif k in ("bounded", "good"):
                    out[k] = v == "True"
                else:
                    out[k] = float(v)
            rows.append(out)
    return rows


def summarize(rows, n=6):
    """Per (reading, test): runs, share bounded, share good, median t_div of the diverged runs,
    and per joint the median over *bounded* runs of each metric (nan if none is bounded)."""
    groups = {}
    for row in rows:
        groups.setdefault((row["reading"], row["test"]), []).append(row)
    out = []
    for (name, test), rs in groups.items():
        b = [r for r in rs if r["bounded"]]
        tdiv = [r["t_div"] for r in rs if not r["bounded"]]
        s = {"reading": name, "test": test, "runs": len(rs), "bounded": len(b) / len(rs),
             "good": sum(r["good"] for r in rs) / len(rs),
             "t_div_median": float(np.median(tdiv)) if tdiv else math.nan}
        for m in TABLE_METRICS:
            s[m] = np.array([np.median([r[f"{m}_{j}"] for r in b]) if b else math.nan for j in range(1, n + 1)])
            s[m + "_worst"] = np.array([max(r[f"{m}_{j}"] for r in b) if b else math.nan for j in range(1, n + 1)])
        out.append(s)
    return out


def run_son_baseline(kind, test=1, reading="R*", *, omega_n=10.0, zeta=1.0, robot=None):
    """Son's Test 1/2 trajectory under a non-adaptive controller, for comparison with the STC.

    Both controllers are sampled every ``Ts`` with the torque held and see the *true*
    state (no measurement noise), on the same plant, integrator, trajectory and payload as
    :func:`run_son_test` (Test 3 is Test 2 for these controllers: they have no ``U_n``).

    * ``"pd"``: :class:`course_lib.controllers.PDGravityCompensation` tracking the reference,
      ``Kp = omega_n^2 diag D(q0)``, ``Kd = 2 zeta omega_n diag D(q0)`` (inertia-scaled, nominal model);
    * ``"ct"``: :class:`course_lib.controllers.ComputedTorque` with ``Kp = omega_n^2``, ``Kd = 2 zeta omega_n``.

    Returns
    -------
    SonRun
        With ``q_m = q`` and ``qd_m = qd`` (exact measurement) and empty estimates.
    """
    from ..controllers import ComputedTorque, PDGravityCompensation
    from ..robot import load_robot
    from ..simulate import simulate
    r = _reading(reading)
    robot = load_robot("puma600") if robot is None else robot
    ref = son_reference(test, r)
    if kind == "pd":
        Dd = np.diag(_dyn.mass_matrix(robot, np.array(r.q0)))
        ctrl = PDGravityCompensation(robot, omega_n ** 2 * Dd, 2 * zeta * omega_n * Dd, ref, dt=r.Ts)
    elif kind == "ct":
        ctrl = ComputedTorque(robot, omega_n ** 2, 2 * zeta * omega_n, ref, dt=r.Ts)
    else:
        raise ValueError(f"kind must be 'pd' or 'ct'; got {kind!r}")
    changes = []
    if test in (2, 3) and r.payload_mass > 0 and r.payload_time < r.t_final:
        changes = [(r.payload_time, robot.with_payload(r.payload_mass))]
    method, dt = ("son", r.Ts) if r.integrator == "son" else ("rk4", r.Ts / int(r.substeps))
    wall0 = _time.perf_counter()
    res = simulate(robot, r.q0, np.zeros(robot.n), r.t_final, torque=ctrl, method=method, dt=dt,
                   plant_changes=changes)
    wall = _time.perf_counter() - wall0
    step = 1 if r.integrator == "son" else int(r.substeps)
    K = len(res.tau_samples)
    rows = np.arange(K) * step
    rows = rows[rows < len(res.t)]
    K = len(rows)
    t, q, qd = res.t[rows], res.q[rows], res.qd[rows]
    q_d, qd_d, _ = ref.evaluate(t)
    with np.errstate(invalid="ignore"):
        bad = np.nonzero(~(np.max(np.abs(res.qd), axis=1) <= r.speed_limit))[0]
    if bad.size:
        bounded, t_div = False, float(res.t[bad[0]])
    elif not res.success:
        bounded, t_div = False, float(res.t[-1])
    else:
        bounded, t_div = True, math.nan
    u = res.tau_samples[:K]
    return SonRun(test=test, seed=-1, reading=r, t=t, q=q, qd=qd, q_m=q, qd_m=qd, q_d=q_d, qd_d=qd_d, u=u,
                  u_a=u, b=np.zeros((K, robot.n)), theta=np.zeros((K, robot.n, 0)), bounded=bounded,
                  t_div=t_div, wall_time=wall, result=res)
