"""Son (1993) printed closed-form PUMA 600 dynamics against course_lib.dynamics.

The printed C code is read at run time from Son's thesis text in the folder that
the environment variable COURSE_SEEDS_DIR names (see course_lib.theses.son_closed_form);
the tests that need it skip with a message when it is unset or the file is missing.
"""
from __future__ import annotations

import csv
import math

import numpy as np
import pytest

from course_lib import dynamics, load_robot
from course_lib.theses import son_closed_form as scf

from conftest import seed_path

RTOL = 1e-10            # closed form against the reference, relative
DIFFERENT = 1e-6        # an erratum's effect must exceed this relative size somewhere
N_STATES = 50
QD_MAX = 3.5            # rad/s (Son's Test2/Test3 peak speed)

#: Triples (i, k, m), 1-based, where c_ikm = -c_mki although k > min(i, m):
#: there dD_im/dq_k vanishes identically (D_i6 does not depend on q6, D_56 = 0,
#: D_66 is constant, D_26 does not depend on q3).
REFLECTIVE_EXTRA = {(1, 6, 6), (2, 3, 6), (2, 6, 6), (3, 6, 6), (4, 6, 6), (5, 6, 6), (6, 3, 2),
                    (6, 6, 1), (6, 6, 2), (6, 6, 3), (6, 6, 4), (6, 6, 5)}


# ----------------------------------------------------------------------------------------------
# fixtures and helpers
# ----------------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def seeds_dir():
    return str(seed_path(scf.SEED_FILE).parent)


@pytest.fixture(scope="module")
def text(seeds_dir):
    return scf.find_seed(seeds_dir).read_text(encoding="utf-8")


@pytest.fixture(scope="module")
def corrected(seeds_dir):
    return scf.load(seeds_dir)


def states(seed, n=N_STATES):
    rng = np.random.default_rng(seed)
    return rng.uniform(-np.pi, np.pi, (n, 6)), rng.uniform(-QD_MAX, QD_MAX, (n, 6))


def random_params(text, seed):
    """Generic cgs parameters: every length, mass, COM offset, J and GR different and random.

    J_aa = m (3 R_a^2 + u), u > 0, keeps each 4x4 pseudo-inertia positive definite.
    """
    rng = np.random.default_rng(seed)
    names = scf.parse_header(text)
    p = {k: rng.uniform(5.0, 50.0) for k in ("a2", "a3", "d3", "d4")}
    p.update({f"m{i}": rng.uniform(100.0, 15000.0) for i in range(1, 7)})
    p.update({k: rng.uniform(-20.0, 20.0) for k in names if k[0] == "R"})
    for i in range(1, 7):
        for ax in "xyz":
            r = p.get(f"R{i}{ax}", 0.0)
            p[f"J{i}{ax}{ax}"] = p[f"m{i}"] * (3 * r * r + rng.uniform(1.0, 500.0))
    p["GR"] = rng.uniform(500.0, 1500.0)
    assert set(p) == set(names)
    return p


def d_error(D, Dref):
    """Entry-wise |D - Dref| / sqrt(Dref_ii Dref_kk), per state."""
    d = np.einsum("...ii->...i", Dref)
    return np.abs(D - Dref) / np.sqrt(d[..., :, None] * d[..., None, :])


def v_error(V, Vref):
    """|V - Vref| over the largest |Vref_i| across the states, per joint (rows that are not identically 0)."""
    return np.abs(V - Vref) / np.abs(Vref).max(axis=0)


def reference(robot, q, qd):
    return (dynamics.mass_matrix(robot, q, impl="reference"), dynamics.coriolis_vector(robot, q, qd, impl="reference"),
            dynamics.gravity_vector(robot, q, impl="reference"))


def assert_matches(cf, robot, q, qd):
    Dref, Cref, Gref = reference(robot, q, qd)
    D, C, G = cf.D(q), cf.C(q, qd), cf.G(q)
    assert d_error(D, Dref).max() <= RTOL
    assert v_error(C, Cref).max() <= RTOL
    # G_1 and G_6 are printed as 0.0; the reference holds them at round-off
    assert np.all(G[:, [0, 5]] == 0.0)
    assert np.abs(Gref[:, [0, 5]]).max() <= 1e-13 * np.abs(Gref).max()
    assert v_error(G[:, 1:5], Gref[:, 1:5]).max() <= RTOL


# ----------------------------------------------------------------------------------------------
# without the seed
# ----------------------------------------------------------------------------------------------

def test_find_seed_needs_the_folder(monkeypatch, tmp_path):
    monkeypatch.delenv(scf.ENV_VAR, raising=False)
    with pytest.raises(FileNotFoundError, match=scf.ENV_VAR):
        scf.find_seed()
    with pytest.raises(FileNotFoundError, match=scf.SEED_FILE):
        scf.find_seed(tmp_path)


def test_errata_table_shape():
    rows = scf.errata_table()
    assert [r["id"] for r in rows] == [f"E{i:02d}" for i in range(1, 11)]
    assert len({(r["printed"], r["corrected"]) for r in rows}) == 9     # 10 errata, 9 distinct edits
    for r in rows:
        assert r["printed"] != r["corrected"]
        assert len(r["affected"]) == len(r["entry_max_rel_change"]) >= 1
        assert len(r["qdd_rel_median"]) == len(r["qdd_rel_p95"]) == 6
    with open(scf.ERRATA_CSV, newline="", encoding="utf-8") as fh:
        assert next(csv.reader(fh)) == scf.COLUMNS


def test_translate():
    assert scf.translate("-sq(a2)*m5*c2(p2)+s2(p2+p3)*c(2*p2+p3)") == \
        "-(a2)**2*m5*cos(p2)**2+sin(p2+p3)**2*cos(2*p2+p3)"
    assert scf.translate("*(d_matrix+(row*3)+1)") == "D[..., 3, 1]"
    assert scf.translate("*d_matrix") == "D[..., 0, 0]"


# ----------------------------------------------------------------------------------------------
# reading the printed code
# ----------------------------------------------------------------------------------------------

def test_extraction(text):
    st = scf.extract_statements(text)
    assert len(st) == 112
    by = {s.target: s for s in st}
    copies = [s for s in st if s.target.startswith("D[") and s.expr.startswith("*(d_matrix")]
    assert len(copies) == 15
    for s in copies:   # each copy takes the mirrored entry
        i, k = s.target[2:-1].split(",")
        assert scf.translate(s.expr) == f"D[..., {int(k) - 1}, {int(i) - 1}]"
    assert by["D[5,6]"].expr == "0.0" and by["D[6,6]"].expr == "J6yy+J6xx"
    assert by["G[1]"].expr == by["G[6]"].expr == "0.0"
    # first and last code lines of a few statements (guide son1993.md section 3.1 gives the label lines)
    assert by["D[1,1]"].lines == (1760, 1802)
    assert by["C112"].lines == (2092, 2137)
    assert by["C[1]"].lines[0] == 2787 and by["C[6]"].lines[0] == 2816
    assert by["G[2]"].lines == (2863, 2869)
    # every coefficient used by the assembly is printed, and every printed one is used
    coeffs = {s.target for s in st if s.target[0] == "C" and "[" not in s.target}
    used = set()
    for s in st:
        if s.target.startswith("C["):
            used |= {w for w in coeffs if w in s.expr}
    assert used == coeffs and len(coeffs) == 64


def test_header_is_the_robot_file(text):
    """data/robots/puma600.toml holds the header's parameters (J4yy as in the header, GR = 980)."""
    p = scf.parse_header(text)
    assert (p["a2"], p["a3"], p["d3"], p["d4"], p["m6"], p["GR"]) == (43.2, 1.9, 12.5, 43.2, 170.47, 980.0)
    assert p["J4yy"] == pytest.approx(0.5 * p["m4"] * 31.6, rel=1e-15)    # not Table 3.4's 0.5 m4 42.1
    mine, file = scf.robot_from_params(p), load_robot("puma600")
    assert file.gravity == mine.gravity == (0.0, 0.0, -9.8)
    for a, b in zip(mine.links, file.links):
        for f in ("a", "alpha", "d", "theta", "mass"):
            assert getattr(a, f) == pytest.approx(getattr(b, f), rel=1e-12, abs=1e-15)
        np.testing.assert_allclose(a.com, b.com, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(a.inertia, b.inertia, rtol=1e-10, atol=1e-13)


def test_overrides_follow_macro_semantics(text):
    p = scf.parse_header(text, {"m6": 1.0})
    assert p["m5"] == 2.39 and p["J6zz"] == pytest.approx(0.5 * (33.8 + 33.8 - 0.911))
    with pytest.raises(ValueError, match="unknown Son header parameter"):
        scf.parse_header(text, {"m7": 1.0})


# ----------------------------------------------------------------------------------------------
# corrected closed form = reference dynamics
# ----------------------------------------------------------------------------------------------

def test_corrected_equals_puma600(corrected):
    q, qd = states(600)
    assert_matches(corrected, load_robot("puma600"), q, qd)
    # one state (scalar math path) gives the batch's numbers
    np.testing.assert_allclose(corrected.D(q[3]), corrected.D(q)[3], rtol=1e-14, atol=0)
    np.testing.assert_allclose(corrected.C(q[3], qd[3]), corrected.C(q, qd)[3], rtol=1e-13, atol=1e-25)


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_corrected_equals_reference_random_parameters(seeds_dir, text, seed):
    p = random_params(text, seed)
    cf = scf.load(seeds_dir, params=p)
    robot = scf.robot_from_params(cf.params, accept_unphysical="random closed-form test")
    q, qd = states(100 + seed)
    assert_matches(cf, robot, q, qd)


def test_forward_dynamics(corrected):
    q, qd = states(7, 5)
    tau = np.random.default_rng(8).normal(0, 5, (5, 6))
    np.testing.assert_allclose(corrected.forward_dynamics(q, qd, tau),
                               dynamics.forward_dynamics(load_robot("puma600"), q, qd, tau, impl="reference"),
                               rtol=1e-7, atol=1e-9)


# ----------------------------------------------------------------------------------------------
# Son's section 3.3.1 properties on the closed form's coefficients
# ----------------------------------------------------------------------------------------------

def c_tensor(cf, q):
    """c_ikm (symmetric in k, m) recovered from the assembled C vector: C_i(e_k + e_m) etc."""
    N, E = len(q), np.eye(6)
    c = np.zeros((N, 6, 6, 6))
    for k in range(6):
        c[:, :, k, k] = cf.C(q, np.tile(E[k], (N, 1)))
    for k in range(6):
        for m in range(k + 1, 6):
            v = cf.C(q, np.tile(E[k] + E[m], (N, 1)))
            c[:, :, k, m] = c[:, :, m, k] = 0.5 * (v - c[:, :, k, k] - c[:, :, m, m])
    return c


def test_properties_of_section_3_3_1(seeds_dir, text):
    cf = scf.load(seeds_dir, params=random_params(text, 11))
    robot = scf.robot_from_params(cf.params, accept_unphysical="random closed-form test")
    q, _ = states(12, 20)
    D = cf.D(q)
    assert np.array_equal(D, np.swapaxes(D, -1, -2))                       # D_ik = D_ki
    Dref = dynamics.mass_matrix(robot, q, impl="reference")
    assert np.abs(Dref - np.swapaxes(Dref, -1, -2)).max() <= 1e-14 * np.abs(Dref).max()
    c = c_tensor(cf, q)
    dM = np.transpose(dynamics.mass_matrix_derivatives(robot, q), (0, 2, 3, 1))   # dD_ij/dq_k as [N, i, j, k]
    christoffel = 0.5 * (dM + np.transpose(dM, (0, 1, 3, 2)) - np.transpose(dM, (0, 3, 2, 1)))
    scale = np.abs(christoffel).max()
    assert np.abs(c - christoffel).max() <= RTOL * scale
    printed = cf.coefficients(q)
    assert len(printed) == 64
    for name, value in printed.items():   # each printed coefficient on its own
        i, k, m = (int(x) - 1 for x in name[1:])
        assert np.abs(value - christoffel[:, i, k, m]).max() <= RTOL * scale, name
    assert np.abs(np.einsum("niii->ni", c)).max() <= RTOL * scale             # c_iii = 0
    # reflective coupling c_ikm = -c_mki: c_ikm + c_mki = dD_im/dq_k, zero for k <= min(i, m)
    refl = np.abs(c + np.transpose(c, (0, 3, 2, 1))).max(axis=0) / scale
    holds = {(i + 1, k + 1, m + 1) for i in range(6) for k in range(6) for m in range(6) if refl[i, k, m] <= RTOL}
    claim = {(i, k, m) for i in range(1, 7) for k in range(1, 7) for m in range(1, 7) if k <= min(i, m)}
    assert holds == claim | REFLECTIVE_EXTRA
    fails = [refl[i - 1, k - 1, m - 1] for i in range(1, 7) for k in range(1, 7) for m in range(1, 7)
             if (i, k, m) not in holds]
    assert len(fails) == 216 - 103 and min(fails) > DIFFERENT      # elsewhere it fails clearly
    np.testing.assert_allclose(c + np.transpose(c, (0, 3, 2, 1)), np.einsum("nimk->nikm", dM),
                               rtol=0, atol=RTOL * scale)


# ----------------------------------------------------------------------------------------------
# the errata
# ----------------------------------------------------------------------------------------------

def _entry(name):
    idx = tuple(int(x) - 1 for x in name[2:-1].split(","))
    return ("D", idx) if name.startswith("D[") else ("C", idx)


@pytest.mark.parametrize("erratum", [r["id"] for r in scf.errata_table()])
def test_each_erratum_changes_only_its_entries(seeds_dir, text, erratum):
    """All edits but one: exactly the entries the table names differ from the reference."""
    rows = {r["id"]: r for r in scf.errata_table()}
    cf = scf.load(seeds_dir, params=random_params(text, 21), errata=[e for e in rows if e != erratum])
    robot = scf.robot_from_params(cf.params, accept_unphysical="random closed-form test")
    q, qd = states(22)
    Dref, Cref, Gref = reference(robot, q, qd)
    dD, dC = d_error(cf.D(q), Dref).max(axis=0), v_error(cf.C(q, qd), Cref).max(axis=0)
    assert v_error(cf.G(q)[:, 1:5], Gref[:, 1:5]).max() <= RTOL
    affected = {_entry(a) for a in rows[erratum]["affected"]}
    assert affected == {_entry(a) for a in scf.affected_entries(scf.extract_statements(text),
                                                                rows[erratum]["element"])}
    for i in range(6):
        for k in range(6):
            assert (dD[i, k] > DIFFERENT) if ("D", (i, k)) in affected else (dD[i, k] <= RTOL), (i, k, dD[i, k])
        assert (dC[i] > DIFFERENT) if ("C", (i,)) in affected else (dC[i] <= RTOL), (i, dC[i])


def test_as_printed_differs(seeds_dir):
    cf = scf.load(seeds_dir, as_printed=True)
    assert cf.errata == ()
    q, qd = states(31)
    ref = scf.load(seeds_dir)
    assert d_error(cf.D(q), ref.D(q)).max() > DIFFERENT
    assert v_error(cf.C(q, qd), ref.C(q, qd)).max() > DIFFERENT
    with pytest.raises(ValueError, match="not both"):
        scf.load(seeds_dir, as_printed=True, errata=["E01"])
    with pytest.raises(ValueError, match="unknown erratum"):
        scf.load(seeds_dir, errata=["E99"])


def _write_csv(path, rows):
    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.DictWriter(fh, fieldnames=scf.COLUMNS)
        w.writeheader()
        for r in rows:
            w.writerow(r)


@pytest.mark.parametrize("change, message", [
    (dict(printed="+J6xx*c(p6)*s(p4)*s(p5)*s(p6)*s(p6)"), "occurs 0 times"),   # not in the text
    (dict(printed="*s(p5)"), "occurs [0-9]+ times"),                            # not unique
    (dict(seed_line="1700"), "not on seed line"),                               # wrong line
    (dict(element="C999"), "no statement"),
])
def test_errata_that_do_not_match_the_text_fail_loudly(seeds_dir, tmp_path, change, message):
    with open(scf.ERRATA_CSV, newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    rows[7].update(change)
    _write_csv(tmp_path / "errata.csv", rows)
    with pytest.raises(ValueError, match=message):
        scf.load(seeds_dir, errata_csv=tmp_path / "errata.csv")


def _same_2_digits(table_value, computed):
    """The table's 2-significant-digit number is the computed one rounded (half a unit of the 2nd digit)."""
    if computed == 0:
        return table_value == 0
    unit = 10.0 ** (math.floor(math.log10(abs(computed))) - 1)
    return abs(table_value - computed) <= 0.5 * unit * (1 + 1e-9)


def test_errata_table_effects_are_computed(seeds_dir):
    """The effect columns are what errata_effects() computes now (python -m course_lib regenerate errata)."""
    effects = scf.errata_effects(seeds_dir)
    for r in scf.errata_table():
        e = effects[r["id"]]
        assert r["affected"] == e["affected"], r["id"]
        assert _same_2_digits(r["element_max_abs_change_si"], e["element_max_abs_change_si"]), r["id"]
        for col in ("entry_max_rel_change", "qdd_rel_median", "qdd_rel_p95"):
            assert len(r[col]) == len(e[col])
            assert all(_same_2_digits(a, b) for a, b in zip(r[col], e[col])), (r["id"], col, r[col], list(e[col]))
        assert r["effect"] == scf._effect_sentence(r, e)
    every = effects["all"]
    print("\nas printed vs corrected, tau = G, 200 states, |qd| <= 3.5 rad/s: relative qdd error per joint")
    print("  median:", " ".join(f"{x:.2g}" for x in every["qdd_rel_median"]))
    print("  95th %:", " ".join(f"{x:.2g}" for x in every["qdd_rel_p95"]))
    # joints 4 and 6 carry the errors (guide: 4.3 % and 5.1 % median); the others stay below 0.1 %
    assert every["qdd_rel_median"][[3, 5]].min() > 0.01
    assert every["qdd_rel_median"][[0, 1, 2, 4]].max() < 1e-3
