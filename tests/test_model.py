"""The model object: every backend against the readable reference (backend "reference") through one parametrised suite.

Robots: the three robot files and seeded random arms of both DH conventions with full physical
inertias, random DH parameters and nonzero theta offsets (``pinocchio_ref.random_robot``).  The
generated backend derives a module for the robots that have no precomputed one (a few seconds for
the small random arms; the 6- and 7-joint random arms are slow tests).  Errors are relative to the
norm of the result.  Independent routes (Pinocchio, invariants) are in ``test_dynamics.py``.
"""
from __future__ import annotations

import dataclasses
import pickle
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import course_lib
from course_lib import dynamics as D
from course_lib import dynamics_fast as F
from course_lib import load_robot
from course_lib.kinematics import packed
from course_lib.model import (BACKENDS, GENERATED_FUNCTIONS, GeneratedModel, Model, NumpyModel, ReferenceModel,
                              SingularMassMatrixError, compile, model_for)
from pinocchio_ref import random_robot

RTOL = 1e-10

ROBOTS = {
    "planar_2r": lambda: load_robot("planar_2r"),
    "puma600": lambda: load_robot("puma600"),
    "irb140": lambda: load_robot("irb140"),
    "random_std_3": lambda: random_robot(seed=13, n=3, convention="standard"),
    "random_mod_4": lambda: random_robot(seed=15, n=4, convention="modified"),
    "random_std_6": lambda: random_robot(seed=11, n=6, convention="standard"),
    "random_mod_7": lambda: random_robot(seed=14, n=7, convention="modified"),
    # prismatic joints and a base transform (and a tool, which the dynamics do not see)
    "random_std_rprp_base": lambda: random_robot(seed=16, n=4, convention="standard", prismatic=[1, 3],
                                                 base=True, tool=True),
    "random_mod_prrpr_base": lambda: random_robot(seed=17, n=5, convention="modified", prismatic=[0, 3],
                                                  base=True, tool=True),
    # armature, viscous and asymmetric Coulomb friction (Pinocchio: its own Model.armature route)
    "random_std_rrpr_drive": lambda: random_robot(seed=18, n=4, convention="standard", prismatic=[2],
                                                  base=True, drive=True),
}
#: Robots whose generated module must be derived during the test (no precomputed one): slow.
SLOW_GENERATED = {"random_std_6", "random_mod_7"}
try:
    import pinocchio  # noqa: F401
except ImportError:
    HAVE_PIN = False
else:
    HAVE_PIN = True
OTHER_BACKENDS = [b for b in BACKENDS if b != "reference"]

_robots: dict = {}


def get_robot(name):
    if name not in _robots:
        _robots[name] = ROBOTS[name]()
    return _robots[name]


def _cases():
    for backend in OTHER_BACKENDS:
        for name in ROBOTS:
            marks = [pytest.mark.slow] if backend == "generated" and name in SLOW_GENERATED else []
            if backend == "pinocchio" and not HAVE_PIN:
                marks.append(pytest.mark.skip(reason="pinocchio (package pin, extra dev) is not installed"))
            yield pytest.param((backend, name), id=f"{backend}-{name}", marks=marks)


@pytest.fixture(scope="module", params=list(_cases()))
def pair(request):
    """(model under test, reference model) of one robot."""
    backend, name = request.param
    robot = get_robot(name)
    try:
        model = compile(robot, backend)
    except NotImplementedError as exc:       # a layer that names what it does not handle yet
        if backend != "generated":
            raise
        pytest.skip(str(exc))
    return model, compile(robot, "reference")


def rel(a, b):
    """Relative difference ``|a - b| / |b|`` (Frobenius norms over all entries)."""
    a, b = np.asarray(a), np.asarray(b)
    assert a.shape == b.shape, (a.shape, b.shape)
    return float(np.linalg.norm(a - b) / np.linalg.norm(b))


def states(n, seed, N=None):
    """Seeded q [rad], qd [rad/s], qdd [rad/s^2], tau [N m] of shape (n,) or (N, n)."""
    rng = np.random.default_rng(seed)
    shape = (n,) if N is None else (N, n)
    q = rng.uniform(-np.pi, np.pi, size=shape)
    qd = rng.normal(scale=2.0, size=shape)
    qdd = rng.normal(scale=3.0, size=shape)
    tau = rng.normal(scale=20.0, size=shape)
    return q, qd, qdd, tau


def calls(q, qd, qdd, tau):
    return [("inverse_dynamics", (q, qd, qdd)), ("mass_matrix", (q,)), ("coriolis_matrix", (q, qd)),
            ("coriolis_vector", (q, qd)), ("gravity_vector", (q,)), ("forward_dynamics", (q, qd, tau)),
            ("kinetic_energy", (q, qd)), ("potential_energy", (q,)), ("total_energy", (q, qd)),
            ("mass_matrix_derivatives", (q,))]


# ----------------------------------------------------------------------------------------------
# every backend against the reference
# ----------------------------------------------------------------------------------------------

@pytest.mark.parametrize("N", [None, 20])
def test_matches_reference(pair, N):
    model, ref = pair
    q, qd, qdd, tau = states(model.n, seed=model.n * 100 + (N or 1), N=N)
    for name, args in calls(q, qd, qdd, tau):
        got, want = getattr(model, name)(*args), getattr(ref, name)(*args)
        assert np.shape(got) == np.shape(want), name
        assert rel(got, want) < RTOL, name


def test_single_states_equal_rows_of_a_batch(pair):
    model, _ = pair
    q, qd, qdd, tau = states(model.n, seed=5, N=3)
    for name, args in calls(q, qd, qdd, tau):
        batch = getattr(model, name)(*args)
        for k in range(3):
            assert rel(getattr(model, name)(*(a[k] for a in args)), batch[k]) < 1e-14, name


def test_broadcast_single_q_against_batch(pair):
    model, ref = pair
    q = states(model.n, seed=7)[0]
    _, qd, qdd, tau = states(model.n, seed=8, N=10)
    for name, args in [("inverse_dynamics", (q, qd, qdd)), ("forward_dynamics", (q, qd, tau)),
                       ("kinetic_energy", (q, qd)), ("coriolis_vector", (q, qd)), ("coriolis_matrix", (q, qd))]:
        got = getattr(model, name)(*args)
        assert got.shape[0] == 10
        assert rel(got, getattr(ref, name)(*args)) < RTOL, name


def test_gravity_argument(pair):
    """The gravity argument is used (zero gravity removes g(q) and P(q)); another gravity than the
    robot's: every backend but the generated one follows it, the generated one refuses."""
    model, ref = pair
    q, qd, qdd, tau = states(model.n, seed=15)
    z = np.zeros(3)
    assert rel(model.inverse_dynamics(q, qd, qdd, z), ref.inverse_dynamics(q, qd, qdd) - ref.gravity_vector(q)) < RTOL
    assert np.allclose(model.gravity_vector(q, z), 0.0, atol=1e-12)
    assert model.potential_energy(q, z) == 0.0
    assert rel(model.total_energy(q, qd, z), ref.kinetic_energy(q, qd)) < RTOL
    assert rel(model.forward_dynamics(q, qd, tau, z), ref.forward_dynamics(q, qd, tau, z)) < RTOL
    g = np.array([1.0, -2.0, 3.5])
    if model.backend == "generated":
        for name, args in [("inverse_dynamics", (q, qd, qdd, g)), ("gravity_vector", (q, g)),
                           ("potential_energy", (q, g)), ("forward_dynamics", (q, qd, tau, g))]:
            with pytest.raises(ValueError, match="gravity .* built in"):
                getattr(model, name)(*args)
    else:
        assert rel(model.inverse_dynamics(q, qd, qdd, g), ref.inverse_dynamics(q, qd, qdd, g)) < RTOL
        assert rel(model.potential_energy(q, g), ref.potential_energy(q, g)) < RTOL
        assert rel(model.total_energy(q, qd, g), ref.total_energy(q, qd, g)) < RTOL
        assert not np.isclose(model.potential_energy(q, g), model.potential_energy(q))


def test_non_contiguous_and_non_float_inputs(pair):
    model, ref = pair
    q, qd, qdd, tau = states(model.n, seed=22, N=6)
    expect = ref.inverse_dynamics(q, qd, qdd)
    big = np.zeros((12, 2 * model.n))
    big[::2, ::2] = qd
    strided = big[::2, ::2]                  # non-contiguous view
    ro = qdd.copy()
    ro.setflags(write=False)                 # read-only input
    assert not strided.flags.c_contiguous
    assert rel(model.inverse_dynamics(np.asfortranarray(q), strided, ro), expect) < RTOL
    qi = np.arange(model.n)                  # integers and lists are accepted as floats
    assert rel(model.inverse_dynamics(qi, list(qd[0]), qdd[0]),
               ref.inverse_dynamics(qi.astype(float), qd[0], qdd[0])) < RTOL


def test_one_state_kernels_take_any_float64_vector_and_compile_nothing_else(monkeypatch):
    """The numba model's one-state path: strided and read-only float64 vectors run the sealed kernels (their
    any-layout signature: the general path is switched off here to show it) and agree with the reference;
    integers, float32 and lists take the general path; no call compiles a new signature
    (dynamics_fast.seal_single_kernels)."""
    model = compile(load_robot("puma600"), "numba")
    ref = compile(model.robot, "reference")
    kernels = (F.rnea_single, F.crba_single, F.forward_dynamics_single)
    assert [len(k.signatures) for k in kernels] == [2, 2, 2]
    q, qd, qdd, _ = states(model.n, seed=23, N=3)
    wide = np.zeros((3, 2 * model.n))
    wide[:, ::2] = (q[0], qd[0], qdd[0])
    strided = wide[:, ::2]
    frozen = [v.copy() for v in (q[0], qd[0], qdd[0])]
    for v in frozen:
        v.setflags(write=False)

    def of(m, a, b, c):
        return [m.inverse_dynamics(a, b, c), m.mass_matrix(a), m.gravity_vector(a), m.forward_dynamics(a, b, c)]

    def expected(a, b, c):
        return of(ref, *(np.array(x, dtype=float) for x in (a, b, c)))

    fast = {"strided": tuple(strided), "read-only": tuple(frozen)}
    want = {what: expected(*vectors) for what, vectors in fast.items()}
    for name in ("inverse_dynamics", "mass_matrix", "gravity_vector", "forward_dynamics"):
        monkeypatch.setattr(Model, name, lambda *a, _name=name, **k: pytest.fail(f"{_name} took the general path"))
    got = {what: of(model, *vectors) for what, vectors in fast.items()}
    monkeypatch.undo()
    for what in fast:
        assert all(rel(g, e) < RTOL for g, e in zip(got[what], want[what])), what
    odd = {"integers": tuple(np.arange(3 * model.n).reshape(3, -1) % 3 - 1),
           "float32": tuple(strided.astype(np.float32)), "lists": tuple(map(list, strided))}
    for what, vectors in odd.items():
        assert all(rel(g, e) < RTOL for g, e in zip(of(model, *vectors), expected(*vectors))), what
    assert [len(k.signatures) for k in kernels] == [2, 2, 2]
    with pytest.raises(TypeError, match="No matching definition"):    # sealed: a new type is refused, not compiled
        F.rnea_single(model.params, np.zeros(model.n, dtype=np.float32), np.zeros(model.n), np.zeros(model.n),
                      np.zeros(3), np.empty(model.n))


@pytest.mark.slow
def test_the_seal_holds_when_the_first_model_has_one_joint():
    """A vector of one entry counts as C-contiguous, so the any-layout signature is named, not sampled: a
    process whose first numba model is a one-joint arm still runs a 6-joint arm's strided vectors compiled."""
    code = (
        "import numpy as np, course_lib\n"
        "from course_lib import dynamics_fast as F\n"
        "from course_lib.robot import Link, Robot\n"
        "link = Link(a=0.0, alpha=0.0, d=0.0, theta=0.0, mass=2.0, com=(0.0, 0.0, 0.0),"
        " inertia=((0.25, 0.0, 0.0), (0.0, 0.25, 0.0), (0.0, 0.0, 0.5)))\n"
        "course_lib.compile(Robot(name='rotor', source='test', convention='standard', gravity=(0.0, 0.0, -9.81),"
        " links=(link,)), 'numba')\n"
        "m = course_lib.compile(course_lib.load_robot('puma600'), 'numba')\n"
        "s = np.linspace(-1, 1, 36).reshape(3, 12)[:, ::2]\n"
        "F.rnea_single(m.params, s[0], s[1], s[2], np.zeros(3), np.empty(6))\n"
        "print([len(k.signatures) for k in (F.rnea_single, F.crba_single, F.forward_dynamics_single)])\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600,
                       cwd=Path(__file__).resolve().parents[1])
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stdout.strip().splitlines()[-1] == "[2, 2, 2]", r.stdout


def test_shape_errors(pair):
    model, _ = pair
    n = model.n
    with pytest.raises(ValueError, match=rf"qd must have shape \({n},\) or \(N, {n}\); got shape \({n - 1},\)"):
        model.inverse_dynamics(np.zeros(n), np.zeros(n - 1), np.zeros(n))
    with pytest.raises(ValueError, match="qdd has 3 states but another argument has 4"):
        model.inverse_dynamics(np.zeros((4, n)), np.zeros(n), np.zeros((3, n)))
    with pytest.raises(ValueError, match="gravity must be a finite 3-vector"):
        model.gravity_vector(np.zeros(n), [0.0, np.nan, 1.0])


# ----------------------------------------------------------------------------------------------
# singular mass matrices: one clear error in every backend
# ----------------------------------------------------------------------------------------------

def _inertia_free_wrist(seed=31):
    """A 4-joint arm whose last link is a point mass on its own joint axis (standard DH: frame 3's z):
    M is singular in exact arithmetic and only round-off keeps its last pivot off zero, like the zero
    wrist inertias of the UR5 in Corke's toolbox."""
    base = random_robot(seed=seed, n=4, convention="standard")
    last = dataclasses.replace(base.links[-1], a=0.0, alpha=0.0, theta=0.0, d=0.2, com=(0.0, 0.0, 0.13),
                               inertia=((0.0, 0.0, 0.0),) * 3)
    return base.replace(links=base.links[:-1] + (last,), name="inertia-free wrist")


def _massless_tail(seed=31):
    base = random_robot(seed=seed, n=4, convention="standard")
    massless = dataclasses.replace(base.links[-1], mass=0.0, com=(0.0, 0.0, 0.0), inertia=((0.0, 0.0, 0.0),) * 3)
    return base.replace(links=base.links[:-1] + (massless,), name="massless tail")


@pytest.mark.parametrize("backend", list(BACKENDS))
@pytest.mark.parametrize("make", [_inertia_free_wrist, _massless_tail])
def test_singular_mass_matrix_raises_naming_robot_and_state(backend, make):
    robot = make()
    model = compile(robot, backend)
    rng = np.random.default_rng(3)
    q = rng.uniform(-np.pi, np.pi, (5, 4))
    with pytest.raises(SingularMassMatrixError, match=rf"{robot.name}: the mass matrix is singular at q = "
                                                       rf"\[.*\] rad \(sample 0 of 5\)"):
        model.forward_dynamics(q, np.zeros(4), np.ones(4))
    with pytest.raises(SingularMassMatrixError, match=rf"{robot.name}.*singular at q = \[{float(q[2, 0])!r}, "):
        model.forward_dynamics(q[2], np.zeros(4), np.ones(4))
    # every state, not only those where round-off happens to leave the last pivot <= 0 (about half
    # of them with this arm in the compiled backend: a pivot of about 1e-17 kg m^2 is left)
    for qk in rng.uniform(-np.pi, np.pi, (40, 4)):
        with pytest.raises(SingularMassMatrixError):
            model.forward_dynamics(qk, np.zeros(4), np.ones(4))
    assert issubclass(SingularMassMatrixError, ValueError)


@pytest.mark.parametrize("backend", list(BACKENDS))
def test_singular_state_in_the_middle_of_a_batch_is_named(backend):
    robot = get_robot("random_mod_4")
    qs = np.zeros((5, 4))
    qs[3, 1] = np.nan
    with pytest.raises(SingularMassMatrixError, match=r"sample 3 of 5"):
        compile(robot, backend).forward_dynamics(qs, np.zeros(4), np.zeros(4))


def _stretched_point_mass():
    """A planar 2R arm whose first link is massless and whose second is a point mass at the tip: M is
    singular exactly where the arm is stretched or folded (q2 = 0 or pi), and regular everywhere else."""
    from course_lib.robot import Link, Robot
    nothing = ((0.0, 0.0, 0.0),) * 3
    return Robot(name="stretched point mass", source="test robot", convention="standard", gravity=(0.0, -9.81, 0.0),
                 links=(Link(a=1.0, alpha=0.0, d=0.0, theta=0.0, mass=0.0, com=(0.0, 0.0, 0.0), inertia=nothing),
                        Link(a=0.7, alpha=0.0, d=0.0, theta=0.0, mass=2.0, com=(0.0, 0.0, 0.0), inertia=nothing)))


@pytest.mark.parametrize("backend", list(BACKENDS))
def test_singular_state_is_named_in_every_block(backend):
    """A state whose M is singular at the first, the last or a middle sample of a block of the compiled
    kernels (64 samples), or in a later block, is the sample the error names; with two, the first."""
    model = compile(_stretched_point_mass(), backend)
    rng = np.random.default_rng(41)
    N = 200
    q = np.column_stack([rng.uniform(-3.0, 3.0, N), rng.uniform(0.3, 2.8, N) * rng.choice([-1.0, 1.0], N)])
    qd, tau = rng.normal(size=(N, 2)), rng.normal(size=(N, 2))
    assert np.all(np.isfinite(model.forward_dynamics(q, qd, tau)))        # regular away from q2 = 0, pi
    for pos, q2 in [(0, 0.0), (1, np.pi), (63, 0.0), (64, -np.pi), (65, 0.0), (127, 0.0), (128, np.pi), (199, 0.0)]:
        bad = q.copy()
        bad[pos, 1] = q2
        with pytest.raises(SingularMassMatrixError, match=rf"\(sample {pos} of {N}\)"):
            model.forward_dynamics(bad, qd, tau)
        bad[min(pos + 70, N - 1), 1] = 0.0                                 # a later one too: the first is named
        with pytest.raises(SingularMassMatrixError, match=rf"\(sample {pos} of {N}\)"):
            model.forward_dynamics(bad, qd, tau)


def test_singular_sample_leaves_the_other_rows_of_its_block_alone():
    """The compiled forward dynamics of a batch with singular samples in two blocks: those rows NaN, the index
    of the first, and every other row the accelerations of the batch without them."""
    model = compile(_stretched_point_mass(), "numba")
    rng = np.random.default_rng(42)
    N = 150
    q = np.column_stack([rng.uniform(-3.0, 3.0, N), rng.uniform(0.3, 2.8, N)])
    qd, tau = rng.normal(size=(N, 2)), rng.normal(size=(N, 2))
    q[[70, 130], 1] = 0.0
    qdd, bad = F.forward_dynamics(model.params, q, qd, tau, model._g0, course_lib.model.SINGULAR_PIVOT_RTOL)
    assert bad == 70 and np.isnan(qdd[[70, 130]]).all()
    keep = np.setdiff1d(np.arange(N), [70, 130])
    assert np.array_equal(qdd[keep], model.forward_dynamics(q[keep], qd[keep], tau[keep]))


def test_light_but_regular_wrist_is_not_singular():
    """The pivot tolerance leaves a physical light wrist alone: the IRB 140's smallest pivot."""
    robot = load_robot("irb140")
    M = compile(robot, "reference").mass_matrix(states(6, seed=3, N=200)[0])
    L = np.linalg.cholesky(M)
    ratio = np.min(np.diagonal(L, axis1=1, axis2=2) ** 2 / np.max(np.diagonal(M, axis1=1, axis2=2), axis=1)[:, None])
    assert ratio > 1e3 * course_lib.model.SINGULAR_PIVOT_RTOL


# ----------------------------------------------------------------------------------------------
# the model object itself
# ----------------------------------------------------------------------------------------------

def test_compile_and_model_for():
    robot = load_robot("planar_2r")
    m = course_lib.compile(robot, backend="numpy")
    assert isinstance(m, NumpyModel) and isinstance(m, Model) and m.robot is robot and m.n == 2
    assert compile(m) is m and compile(m, "numpy") is m
    assert compile(m, "generated").backend == "generated"
    assert model_for(robot, "numpy") is model_for(robot, "numpy")        # kept with the robot
    assert model_for(m) is m
    assert "planar" in repr(m) and "numpy" in repr(m)
    assert type(compile(robot, "reference")) is ReferenceModel and compile(robot, "reference").backend == "reference"
    with pytest.raises(ValueError, match=r"backend must be one of \['generated', 'numba', 'numpy', 'pinocchio', "
                                         r"'reference'\], "
                                         r"got 'jax'"):
        compile(robot, "jax")


def test_without_numba_the_default_is_the_fast_numpy_backend(monkeypatch):
    """A core install (numba not importable) compiles to the pure-numpy backend, not to the reference."""
    monkeypatch.setattr(course_lib.model, "_fast", None)
    robot = load_robot("planar_2r")
    assert course_lib.model.default_backend() == "numpy" and not D.fast_available()
    assert type(compile(robot)) is NumpyModel
    with pytest.raises(RuntimeError, match="backend 'numba' needs numba"):
        compile(robot, "numba")


def test_functional_api_is_the_model():
    robot = get_robot("random_std_3")
    q, qd, qdd, tau = states(3, seed=2)
    for backend in ("numpy", "reference", "numba", "generated"):
        m = compile(robot, backend)
        assert np.array_equal(D.inverse_dynamics(robot, q, qd, qdd, impl=backend), m.inverse_dynamics(q, qd, qdd))
        assert np.array_equal(D.coriolis_matrix(robot, q, qd, impl=backend), m.coriolis_matrix(q, qd))
        assert np.array_equal(D.inverse_dynamics(m, q, qd, qdd), m.inverse_dynamics(q, qd, qdd))


def test_model_owns_its_parameters():
    """Packed arrays and the kernel table are built once per robot, read-only, and never repacked."""
    r1 = random_robot(seed=41, n=5, convention="standard")
    r2 = r1.with_payload(1.0)
    assert packed(r1) is packed(r1) and packed(r2) is not packed(r1)
    assert not packed(r1).mass.flags.writeable
    m = compile(r1, "numba")
    p1 = m.params
    assert p1.shape == (5, 57) and p1.flags.c_contiguous and not p1.flags.writeable
    assert np.array_equal(p1[:, 30], packed(r1).mass)
    assert not np.array_equal(p1, compile(r2, "numba").params)
    assert "packed" not in {f.name for f in dataclasses.fields(r1)}       # the data layer packs nothing


def test_robot_memo_is_not_data():
    robot = load_robot("planar_2r")
    model_for(robot, "numpy")
    copy = pickle.loads(pickle.dumps(robot))
    assert copy == robot and copy.memo == {} and robot.memo
    assert robot.replace(name="other").memo == {}


@pytest.mark.parametrize("backend", [b for b in BACKENDS if b != "generated"])
def test_a_pickled_or_copied_model_is_the_model_rebuilt(backend):
    """A model sent to another process (pickle) or deep-copied is its robot's model built again: the same
    numbers, its tables read-only as compile made them, and for numba the kernels it was compiled for (a
    writable table would be another type to numba: seconds of compiling a second specialisation)."""
    import copy

    if backend == "pinocchio" and not HAVE_PIN:
        pytest.skip("pinocchio (package pin, extra dev) is not installed")
    model = compile(get_robot("random_std_rprp_base"), backend)
    q, qd, qdd, tau = states(model.n, seed=43, N=3)
    want = model.inverse_dynamics(q, qd, qdd), model.forward_dynamics(q[0], qd[0], tau[0])
    kernels = [getattr(F, k) for k in ("_rnea_kernel", "_fd_kernel", "forward_dynamics_single")]
    compiled = [len(k.signatures) for k in kernels]
    for clone in (pickle.loads(pickle.dumps(model)), copy.deepcopy(model)):
        assert type(clone) is type(model) and clone.robot == model.robot and clone is not model
        assert np.array_equal(clone.inverse_dynamics(q, qd, qdd), want[0])
        assert np.array_equal(clone.forward_dynamics(q[0], qd[0], tau[0]), want[1])
        tables = [clone.gravity, clone.armature, clone.viscous, clone.coulomb, clone.packed.mass, clone.packed.R_pre]
        assert not any(a.flags.writeable for a in tables + ([clone.params] if backend == "numba" else []))
    assert [len(k.signatures) for k in kernels] == compiled


def test_generated_module_must_be_for_this_robot():
    robot = load_robot("planar_2r")
    module = compile(robot, "generated").module
    assert all(callable(getattr(module, f)) for f in GENERATED_FUNCTIONS)
    heavier = robot.with_payload(0.5, name=robot.name)                # same name, other numbers
    with pytest.raises(ValueError, match="was not derived for robot"):
        GeneratedModel(heavier, module=module)
    assert compile(heavier, "generated").module is not module         # derives its own


def test_import_does_not_compile():
    code = ("import course_lib; from course_lib import dynamics_fast as F; "
            "print(sum(len(k.signatures) for k in (F._rnea_kernel, F._crba_kernel, F._fd_kernel)))")
    root = Path(__file__).resolve().parents[1]
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=root, check=True,
                         env={"PYTHONPATH": str(root), "PATH": ""})
    assert out.stdout.strip() == "0"


FORK_AT_IMPORT = """
import os, signal, time
import numpy as np
import course_lib
from numba.core.compiler_lock import global_compiler_lock
robot = course_lib.load_robot("planar_2r")
lock, start = global_compiler_lock._lock, time.monotonic()
while time.monotonic() < start + 10:  # until numba's set-up thread holds its compiler lock
    if not lock.acquire(blocking=False):
        break
    lock.release()
    time.sleep(0.001)
pid = os.fork()                     # as a multiprocessing pool would, just after the import
if pid == 0:
    try:
        M = course_lib.compile(robot, "numba").mass_matrix(np.zeros(2))
        os._exit(0 if np.isfinite(M).all() else 3)
    except BaseException:
        os._exit(4)
deadline = time.monotonic() + 90
while True:
    done, status = os.waitpid(pid, os.WNOHANG)
    if done:
        print(os.waitstatus_to_exitcode(status))
        break
    if time.monotonic() > deadline:
        os.kill(pid, signal.SIGKILL)
        os.waitpid(pid, 0)
        print("the child hung")
        break
    time.sleep(0.05)
"""


@pytest.mark.skipif(not hasattr(__import__("os"), "fork"), reason="needs os.fork")
def test_a_process_forked_right_after_import_computes():
    """A fork just after ``import course_lib`` (a multiprocessing pool's default start on Linux) while numba's
    set-up thread holds numba's compiler lock left the child's lock held for ever: its first kernel call
    hung.  The child computes."""
    root = Path(__file__).resolve().parents[1]
    out = subprocess.run([sys.executable, "-c", FORK_AT_IMPORT], capture_output=True, text=True, cwd=root,
                         timeout=150, env={"PYTHONPATH": str(root), "PATH": ""})
    assert out.stdout.strip() == "0", (out.stdout, out.stderr[-2000:])


def test_kernel_table_layout():
    robot = get_robot("random_mod_4")
    prm = F.kernel_params(packed(robot))
    P = packed(robot)
    assert np.array_equal(prm[:, 0:9].reshape(4, 3, 3), P.R_pre)
    assert np.array_equal(prm[:, 34:43].reshape(4, 3, 3), P.inertia)
    assert np.array_equal(prm[:, 43], np.zeros(4))
    # each link as the composite-rigid-body algorithm starts it: mass, first moment, inertia about the origin
    assert np.array_equal(prm[:, 44], P.mass)
    assert np.allclose(prm[:, 45:48], P.mass[:, None] * P.com, rtol=1e-15, atol=0)
    I_o = prm[:, 48:57].reshape(4, 3, 3)
    for i in range(4):          # parallel axes: I_o = I + m (|c|^2 E - c c'), and I_o - I is m [c]x' [c]x
        cx = np.array([[0, -P.com[i, 2], P.com[i, 1]], [P.com[i, 2], 0, -P.com[i, 0]], [-P.com[i, 1], P.com[i, 0], 0]])
        assert np.allclose(I_o[i], P.inertia[i] + P.mass[i] * cx.T @ cx, rtol=1e-14, atol=1e-16)
    robot = get_robot("random_std_rprp_base")
    assert np.array_equal(F.kernel_params(packed(robot))[:, 43], [0.0, 1.0, 0.0, 1.0])


# ----------------------------------------------------------------------------------------------
# the consumers take a model or a robot
# ----------------------------------------------------------------------------------------------

@pytest.mark.slow
def test_simulate_and_controllers_take_a_model():
    from course_lib.controllers import ComputedTorque, PDGravityCompensation
    from course_lib.simulate import simulate, simulate_batch

    robot = load_robot("planar_2r")
    q0, qd0 = np.array([0.4, -0.3]), np.array([0.2, 0.1])
    runs = {b: simulate(compile(robot, b), q0, qd0, 0.3, method="rk4", dt=1e-3) for b in BACKENDS}
    by_robot = simulate(robot, q0, qd0, 0.3, method="rk4", dt=1e-3)
    for b, res in runs.items():
        assert res.success and res.plants[0][1] is robot, b
        assert np.allclose(res.q, by_robot.q, rtol=0, atol=1e-12), b
        assert np.allclose(res.energy, by_robot.energy, rtol=0, atol=1e-10), b
    gen = compile(robot, "generated")
    assert np.allclose(simulate(robot, q0, qd0, 0.3, method="rk4", dt=1e-3, dynamics=gen.module).q, by_robot.q,
                       rtol=0, atol=1e-12)
    with pytest.raises(ValueError, match="was not derived for robot"):     # a module of another robot
        simulate(robot.with_payload(1.0, name=robot.name), q0, qd0, 0.1, method="rk4", dynamics=gen.module)
    batch = simulate_batch(gen, np.stack([q0, q0 + 0.01]), qd0, 0.3, 1e-3)
    assert np.allclose(batch.q[0], by_robot.q[-1], rtol=0, atol=1e-12)
    model = compile(robot, "numpy")
    pd = PDGravityCompensation(model, [40.0, 30.0], [15.0, 10.0], [0.3, -0.4])
    assert pd.robot is robot and pd.model is model
    by_robot_pd = PDGravityCompensation(robot, [40.0, 30.0], [15.0, 10.0], [0.3, -0.4], impl="numpy")
    assert np.array_equal(pd.output(0.0, q0, qd0), by_robot_pd.output(0.0, q0, qd0))
    ct = ComputedTorque(gen, 25.0, 10.0, [0.3, -0.4])
    assert np.allclose(ct.output(0.0, q0, qd0), ComputedTorque(robot, 25.0, 10.0, [0.3, -0.4]).output(0.0, q0, qd0),
                       rtol=1e-12, atol=1e-12)


def test_compiled_mass_matrix_keeps_small_wrist_entries():
    """The compiled composite-rigid-body M works in link frames: its wrist block (entries near 1e-3 of
    the largest) agrees with the reference to round-off of its own size (a base-frame form lost
    about 1e-13 of it on the PUMA 600)."""
    for name in ("puma600", "irb140"):
        robot = load_robot(name)
        q = states(6, seed=21, N=500)[0]
        M = compile(robot, "numba").mass_matrix(q)[:, 3:, 3:]
        ref = compile(robot, "reference").mass_matrix(q)[:, 3:, 3:]
        assert np.max(np.abs(M - ref)) / np.max(np.abs(ref)) < 1e-14, name


def test_identification_takes_a_model():
    from course_lib import identification as ident

    robot = get_robot("random_std_3")
    model = compile(robot, "generated")
    q, qd, qdd, _ = states(3, seed=31, N=4)
    Y = ident.regressor(model, q, qd, qdd)
    assert np.array_equal(Y, ident.regressor(robot, q, qd, qdd))
    assert rel(np.einsum("Sij,j->Si", Y, ident.inertial_parameters(model)), model.inverse_dynamics(q, qd, qdd)) < RTOL


@pytest.mark.parametrize("name", ["puma600", "irb140", "random_mod_7", "random_std_rprp_base"])
def test_numba_one_state_paths_equal_the_batch_kernels_bit_for_bit(name):
    """The one-state kernels the numba model calls for plain float64 states (what a simulation or a
    controller asks for) compute exactly what the batch kernels compute for that row: 150 rows are
    two full blocks of the vectorised loops and a remainder, and one angle is beyond the fast sine."""
    model = compile(get_robot(name), "numba")
    q, qd, qdd, tau = states(model.n, seed=23, N=150)
    q[70, 0] = 3.0e5
    for func, args in [("inverse_dynamics", (q, qd, qdd)), ("mass_matrix", (q,)), ("gravity_vector", (q,)),
                       ("forward_dynamics", (q, qd, tau))]:
        batch = getattr(model, func)(*args)
        for k in range(150):
            assert np.array_equal(getattr(model, func)(*(a[k].copy() for a in args)), batch[k]), func


def test_fast_sines_and_cosines_are_within_one_ulp_of_the_c_library():
    """The kernels' sine and cosine (fdlibm's reduction and kernels, vectorised) against the C library's
    (numpy's): at most 1 ulp apart on seeded angles up to the limit, and the C library's own beyond it,
    for NaN and for infinities."""
    rng = np.random.default_rng(31)
    x = np.concatenate([rng.uniform(-4.0, 4.0, 200_000), rng.uniform(-F.SINCOS_LIMIT, F.SINCOS_LIMIT, 200_000),
                        np.arange(-40, 41) * (np.pi / 4), [0.0, -0.0, 5e-324, 1e-300, F.SINCOS_LIMIT]])
    cs = np.array([F._sincos(v) for v in x[:2000]] + [F._sincos_fast(v) for v in x[2000:]])
    for got, ref in ((cs[:, 0], np.cos(x)), (cs[:, 1], np.sin(x))):
        ulp = np.abs(got - ref) / np.spacing(np.maximum(np.abs(ref), 1e-300))
        assert ulp.max() <= 1.0, ulp.max()
        assert np.mean(got == ref) > 0.95
    with np.errstate(invalid="ignore"):
        for v in (F.SINCOS_LIMIT * 1.5, 1e22, -1e300, np.inf, -np.inf, np.nan):
            assert np.array_equal(F._sincos(v), (np.cos(v), np.sin(v)), equal_nan=True), v


def test_fast_sines_and_cosines_near_multiples_of_half_pi():
    """The hardest angles of the fast path's argument reduction: the doubles next to k pi/2 for every k up to
    the limit (the reduced angle there is tiny, so the three-part pi/2 must carry its digits): within 1 ulp
    of the C library, sine and cosine."""
    k = np.arange(-int(F.SINCOS_LIMIT / (np.pi / 2)), int(F.SINCOS_LIMIT / (np.pi / 2)) + 1)
    x = k * (np.pi / 2)
    x = np.concatenate([x, np.nextafter(x, np.inf), np.nextafter(x, -np.inf)])
    x = x[np.abs(x) <= F.SINCOS_LIMIT]
    cs = np.array([F._sincos(v) for v in x])
    for got, ref in ((cs[:, 0], np.cos(x)), (cs[:, 1], np.sin(x))):
        ulp = np.abs(got - ref) / np.spacing(np.maximum(np.abs(ref), 1e-300))
        assert ulp.max() <= 1.0, (ulp.max(), x[np.argmax(ulp)])


def test_angles_beyond_the_fast_sine_in_a_batch():
    """A batch whose angles include ones the fast path does not take (huge, infinite, NaN) agrees with
    the reference row by row: every sample gets the C library's sine where it must."""
    robot = load_robot("puma600")
    fast, ref = compile(robot, "numba"), compile(robot, "reference")
    q = states(6, seed=32, N=100)[0]
    q[5, 1] = 1e22
    q[64, 2] = -2.0e5
    q[99, 0] = 123456.7
    M = fast.mass_matrix(q)
    assert rel(M, ref.mass_matrix(q)) < 1e-13
    q[30, 3] = np.nan
    M = fast.mass_matrix(q)
    # every entry that depends on q[3] is NaN (M[3:, 3:], of links 4..6 in frame 4, does not)
    assert np.isnan(M[30, :3]).all() and np.isnan(M[30, :, :3]).all() and not np.isnan(M[30, 3:, 3:]).any()
    assert not np.isnan(np.delete(M, 30, axis=0)).any()


# ----------------------------------------------------------------------------------------------
# the fast numpy backend: two algorithms against the reference and Pinocchio, to round-off
# ----------------------------------------------------------------------------------------------

NUMPY_CROSS = {
    **{name: (lambda name=name: load_robot(name)) for name in ("planar_2r", "planar_rp", "puma600", "irb140",
                                                              "stanford")},
    "so101": lambda: load_robot("so101", tip="gripper_frame_link"),
    "puma600_payload": lambda: load_robot("puma600").with_payload(2.5, point=(0.03, -0.02, 0.05)),
    "random_std_6": ROBOTS["random_std_6"],
    "random_mod_7": ROBOTS["random_mod_7"],
    "random_std_rprp_base": ROBOTS["random_std_rprp_base"],
    "random_mod_prrpr_base": ROBOTS["random_mod_prrpr_base"],
    "random_std_rrpr_drive": ROBOTS["random_std_rrpr_drive"],
    "random_mod_6_drive_payload": lambda: random_robot(seed=19, n=6, convention="modified", prismatic=[2],
                                                       base=True, drive=True).with_payload(1.5),
}


def _rows_close(got, want, rtol, what):
    """Each state's result within ``rtol`` of the other's, relative to that state's norm."""
    got, want = np.asarray(got), np.asarray(want)
    assert got.shape == want.shape, (what, got.shape, want.shape)
    for k in range(got.shape[0]):
        err = np.linalg.norm(got[k] - want[k]) / np.linalg.norm(want[k])
        assert err < rtol, (what, k, err)


@pytest.mark.parametrize("name", list(NUMPY_CROSS))
def test_numpy_backend_agrees_with_reference_and_pinocchio_to_round_off(name):
    """backend "numpy" (composite rigid bodies, written-out recursions on floats or on one array per joint)
    against the readable reference (unit accelerations, numpy 3-vectors) and Pinocchio (rnea, crba, aba):
    every state of a batch and the same states one by one, relative to each state's norm, 1e-12; forward
    dynamics within 1e-12 times the condition number of ``M + A`` (a solve amplifies the round-off of M)."""
    robot = NUMPY_CROSS[name]()
    fast, ref = compile(robot, "numpy"), compile(robot, "reference")
    q, qd, qdd, tau = states(robot.n, seed=61, N=12)
    funcs = [("inverse_dynamics", (q, qd, qdd)), ("mass_matrix", (q,)), ("gravity_vector", (q,)),
             ("coriolis_vector", (q, qd)), ("coriolis_matrix", (q[:3], qd[:3])), ("kinetic_energy", (q, qd)),
             ("friction_torque", (qd,))]
    for func, args in funcs:
        batch = getattr(fast, func)(*args)
        want = getattr(ref, func)(*args)
        if np.ndim(want) == 1 and func == "kinetic_energy":
            batch, want = batch[:, None], want[:, None]
        if func == "friction_torque" and not fast._friction:
            assert not np.any(batch)
            continue
        _rows_close(batch, want, 1e-12, func)
        single = np.array([getattr(fast, func)(*(a[k] for a in args)) for k in range(len(args[0]))])
        _rows_close(single.reshape(batch.shape), batch, 1e-14, func + " (one state)")
    M = ref.mass_matrix(q)
    cond = np.linalg.cond(M)
    fd, fd_ref = fast.forward_dynamics(q, qd, tau), ref.forward_dynamics(q, qd, tau)
    for k in range(q.shape[0]):
        assert np.linalg.norm(fd[k] - fd_ref[k]) / np.linalg.norm(fd_ref[k]) < 1e-12 * cond[k], k
    if not HAVE_PIN:
        pytest.skip("pinocchio (package pin, extra dev) is not installed: checked against the reference only")
    import pinocchio as pin
    from pinocchio_ref import pin_mass_matrix, to_pinocchio

    model = to_pinocchio(robot)
    data = model.createData()
    taus = fast.inverse_dynamics(q, qd, qdd)
    f = fast.friction_torque(qd)
    pin_tau = np.array([pin.rnea(model, data, *(a[k] for a in (q, qd, qdd))) for k in range(12)])
    _rows_close(taus - f, pin_tau, 1e-12, "inverse_dynamics vs pin.rnea")
    _rows_close(fast.mass_matrix(q), np.array([pin_mass_matrix(model, data, qk) for qk in q]), 1e-12,
                "mass_matrix vs pin.crba")
    _rows_close(fast.gravity_vector(q), np.array([pin.computeGeneralizedGravity(model, data, qk) for qk in q]),
                1e-12, "gravity_vector vs Pinocchio")
    pin_fd = np.array([pin.aba(model, data, q[k], qd[k], taus[k] - f[k]) for k in range(12)])
    fd = fast.forward_dynamics(q, qd, taus)
    for k in range(12):
        assert np.linalg.norm(fd[k] - pin_fd[k]) / np.linalg.norm(pin_fd[k]) < 1e-12 * cond[k], k


@pytest.mark.parametrize("bad", [np.inf, -np.inf, np.nan])
def test_numpy_backend_one_state_with_a_non_finite_angle(bad):
    """One state with an infinite or NaN angle of joint 3 (math's cosine raises where numpy's gives NaN): NaN
    torques as the reference gives; NaN in the entries of M that depend on q3 (the composite-rigid-body M of
    links 3..6 in frame 3 does not, unlike the reference's unit accelerations, which spread it everywhere), as
    in a batch; and forward dynamics names the state as singular."""
    robot = load_robot("puma600")
    fast, ref = compile(robot, "numpy"), compile(robot, "reference")
    q = np.full(6, 0.3)
    q[2] = bad
    with np.errstate(invalid="ignore"):
        tau = fast.inverse_dynamics(q, q * 0 + 0.1, q * 0 + 0.2)
        assert np.array_equal(np.isnan(tau), np.isnan(ref.inverse_dynamics(q, q * 0 + 0.1, q * 0 + 0.2)))
        M = fast.mass_matrix(q)
        assert np.isnan(M[:2]).all() and np.isnan(M[:, :2]).all() and np.isfinite(M[2:, 2:]).all()
        assert np.array_equal(np.isnan(M), np.isnan(fast.mass_matrix(np.stack([q, q]))[0]))
        with pytest.raises(SingularMassMatrixError, match=r"singular at q = \[0.3, 0.3, "):
            fast.forward_dynamics(q, np.zeros(6), np.ones(6))
