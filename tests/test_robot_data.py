"""The shipped robot files against the theses' own tables and frames.

PUMA 600: the file's SI values equal Son's printed cgs tables converted here independently.
IRB 140: the DH table in the file reproduces Hoifodt's rotation-matrix chain (4.2)-(4.12), his
frame-to-frame vectors (4.19)-(4.24) and centres of mass (4.13)-(4.18), his gravity torque (6.21) and
the potential energy at q = 0.
"""
import numpy as np
import pytest

from course_lib import load_robot
from course_lib.dynamics import gravity_vector, potential_energy
from course_lib.kinematics import com_positions, link_frames, packed

# ---- Son 1993, as printed (cgs) ----
M6_G = 170.47                                   # PUMA_SPEC_DEF.h, gram
RELATIVE_MASS = [33.5, 77.3, 36.3, 8.95, 2.39, 1.0]  # Table 3.3
COM_CM = [(0, 0, 8), (-21.6, 0, 21.75), (0, 0, 21.6), (0, 2, 0), (0, 0, 2), (0, 0, 1)]  # Table 3.3
S2_CM2 = [(451, 451, 57.9), (565.7, 1847, 1408), (672.8, 679.1, 36), (31.6, 21.1, 31.6),
          (6.9, 11.2, 6.9), (33.8, 33.8, 0.911)]  # Table 3.4
DH_TABLE = [(0, -90, 0), (43.2, 0, 0), (1.9, 90, 12.5), (0, -90, 43.2), (0, 90, 0), (0, 0, 0)]  # a cm, alpha deg, d cm


def son_pseudo_second_moments(k):
    """(Jxx, Jyy, Jzz) = int (x^2, y^2, z^2) dm [g cm^2] of link k (1-based) as the header computes them."""
    m = M6_G * RELATIVE_MASS[k - 1]
    sx, sy, sz = S2_CM2[k - 1]
    J = [0.5 * m * (-sx + sy + sz), 0.5 * m * (sx - sy + sz), 0.5 * m * (sx + sy - sz)]
    if k == 4:
        J[1] = 0.5 * m * (21.1 + 31.6 - 21.1)   # the header's J4yy (eq 3.10 would give 0.5 m (31.6 - 21.1 + 31.6))
    return J


def test_puma600_file_is_son_tables_in_si():
    r = load_robot("puma600")
    assert r.gravity == (0.0, 0.0, -9.8)          # GR = 980 cm/s^2
    for k, ln in enumerate(r.links, start=1):
        a, alpha, d = DH_TABLE[k - 1]
        assert (ln.a, ln.d, ln.theta) == pytest.approx((a / 100, d / 100, 0.0))
        assert ln.alpha == pytest.approx(np.deg2rad(alpha), abs=1e-15)
        m = M6_G * RELATIVE_MASS[k - 1] / 1000
        assert ln.mass == pytest.approx(m, rel=1e-12)
        c = np.array(COM_CM[k - 1]) / 100
        np.testing.assert_allclose(ln.com, c, atol=1e-15)
        Jxx, Jyy, Jzz = son_pseudo_second_moments(k)
        I_origin = np.diag([Jyy + Jzz, Jxx + Jzz, Jxx + Jyy]) * 1e-7      # g cm^2 -> kg m^2
        I_com = I_origin - m * (c @ c * np.eye(3) - np.outer(c, c))
        np.testing.assert_allclose(ln.inertia, I_com, rtol=1e-11, atol=1e-16)
    masses = sum(ln.mass for ln in r.links)
    assert masses == pytest.approx(27.1797, abs=1e-4)   # "about 60 pounds" (Son section 3.3.2)


# ---- Hoifodt 2011, section 4.3-4.4 ----
def rz(t):
    c, s = np.cos(t), np.sin(t)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def rx(t):
    c, s = np.cos(t), np.sin(t)
    return np.array([[1.0, 0, 0], [0, c, -s], [0, s, c]])


def hoifodt_chain(q):
    """Frames R_i^0 and origins p_i (i = 1..6) and centres of mass from (4.2)-(4.24), (4.13)-(4.18)."""
    R_rel = [rz(q[0]) @ rx(-np.pi / 2), rz(q[1] - np.pi / 2), rz(q[2]) @ rx(-np.pi / 2),
             rz(q[3]) @ rx(np.pi / 2), rz(q[4] + np.pi) @ rx(np.pi / 2), rz(q[5])]
    r_prev_i = [(0.070, -0.352, 0), (0.360, 0, 0), (0, 0, 0), (0, 0.380, 0), (0, 0, 0), (0, 0, 0.065)]  # in frame i
    r_prev_ci = [(0.014, -0.264, 0.067), (0.201, 0, -0.070), (0, 0, 0), (0, 0.080, 0), (0, 0, 0), (0, 0, 0.029)]
    R = np.eye(3)
    p = np.zeros(3)
    frames, origins, coms = [], [], []
    for i in range(6):
        R = R @ R_rel[i]
        coms.append(p + R @ np.array(r_prev_ci[i], float))   # c_i = p_{i-1} + R_i^0 r_{i-1,ci}
        p = p + R @ np.array(r_prev_i[i], float)              # p_i = p_{i-1} + R_i^0 r_{i-1,i}
        frames.append(R.copy())
        origins.append(p.copy())
    return np.array(frames), np.array(origins), np.array(coms)


def test_irb140_dh_table_equals_hoifodt_chain(rng):
    r = load_robot("irb140")
    for q in rng.uniform(-np.pi, np.pi, size=(50, 6)):
        R, p, c = hoifodt_chain(q)
        T = link_frames(r, q)
        np.testing.assert_allclose(T[1:, :3, :3], R, atol=1e-14)
        np.testing.assert_allclose(T[1:, :3, 3], p, atol=1e-14)
        massive = [0, 1, 3, 5]
        np.testing.assert_allclose(com_positions(r, q)[massive], c[massive], atol=1e-14)


def test_irb140_joint_axes_constant_in_own_frame():
    """b_i = (R_i^0)^T R_{i-1}^0 z0 are constant (Hoifodt 5.1-5.7)."""
    r = load_robot("irb140")
    expected = np.array([[0, -1, 0], [0, 0, 1], [0, -1, 0], [0, 1, 0], [0, 1, 0], [0, 0, 1.0]])
    np.testing.assert_allclose(packed(r).axis, expected, atol=1e-15)


def test_irb140_gravity_torque_eq_6_21():
    r = load_robot("irb140")
    g = 9.81
    u_des = gravity_vector(r, [0, np.pi / 2, -np.pi / 2, 0, 0, 0])
    np.testing.assert_allclose(u_des, [0, -2.409 * g - 13.782 * g, -2.409 * g, 0, -0.029 * g, 0], atol=1e-12)


def test_irb140_potential_energy_at_zero():
    """E0 = P(q = 0) = 37.806 g = 370.877 J with the base-frame zero level (Hoifodt 6.32)."""
    r = load_robot("irb140")
    assert potential_energy(r, np.zeros(6)) == pytest.approx(37.806 * 9.81, rel=1e-12)
    assert potential_energy(r, np.zeros(6)) == pytest.approx(370.877, abs=5e-4)


def test_irb140_masses_and_cylinders():
    r = load_robot("irb140")
    assert [ln.mass for ln in r.links] == [27.0, 22.0, 0.0, 25.0, 0.0, 1.0]
    rho = 1500.0
    for ln, (rad, h, axis) in zip([r.links[i] for i in (0, 1, 3, 5)],
                                  [(0.147, 0.264, 1), (0.108, 0.402, 0), (0.094, 0.600, 1), (0.054, 0.072, 2)]):
        I = np.diag(ln.inertia)
        assert I[axis] == pytest.approx(0.5 * ln.mass * rad ** 2, rel=1e-12)
        others = [I[k] for k in range(3) if k != axis]
        assert others == pytest.approx([ln.mass * (3 * rad ** 2 + h ** 2) / 12] * 2, rel=1e-12)
        assert rho * np.pi * rad ** 2 * h == pytest.approx(ln.mass, rel=0.02)   # his common density
