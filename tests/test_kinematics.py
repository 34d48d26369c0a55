"""Kinematics of the parallelogram five-bar finger (flickctl.domain.kinematics)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from flickctl.domain.kinematics import FiveBarKinematics
from flickctl.domain.profile import Finger, load_profile

LAB = Path(__file__).resolve().parents[1] / "profiles" / "lab.yaml"
FINGER = load_profile(LAB).profile.finger
KIN = FiveBarKinematics.from_finger(FINGER)
R_TIP, GAMMA = KIN._tip

angles = st.floats(min_value=-math.pi, max_value=math.pi)


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def test_from_finger_copies_the_geometry():
    g = FINGER.geometry
    assert (KIN.l1, KIN.distal, KIN.blade_length, KIN.blade_angle) == (
        g.proximal, g.distal, g.blade_length, g.blade_angle
    )
    assert KIN.alpha_limits == FINGER.alpha_limits and KIN.delta_limits == FINGER.delta_limits
    # the default Finger builds too
    assert FiveBarKinematics.from_finger(Finger()).l1 == pytest.approx(0.05)


def test_tip_vector_matches_corner_and_edge():
    t1, t2 = 0.4, -0.7
    cx, cz = KIN.corner(t1, t2)
    beta = KIN.blade_angle
    ex = cx + KIN.blade_length * math.cos(t2 + beta)
    ez = cz + KIN.blade_length * math.sin(t2 + beta)
    x, z = KIN.edge(t1, t2)
    assert (float(x), float(z)) == pytest.approx((ex, ez), abs=1e-15)


@given(a=st.floats(min_value=-2.0, max_value=2.0), d=st.floats(min_value=-3.0, max_value=3.0))
def test_config_motors_round_trip(a, d):
    t1, t2 = KIN.motors_from_config(a, d)
    # θ2 = −α − β and δ = θ2 − θ1 (module docstring)
    assert float(t2) == pytest.approx(-a - KIN.blade_angle, abs=1e-12)
    assert float(t2 - t1) == pytest.approx(d, abs=1e-12)
    a2, d2 = KIN.config_from_motors(t1, t2)
    assert float(a2) == pytest.approx(a, abs=1e-12)
    assert float(d2) == pytest.approx(d, abs=1e-12)


@given(t1=angles, t2=angles)
def test_motors_config_round_trip(t1, t2):
    a, d = KIN.config_from_motors(t1, t2)
    t1b, t2b = KIN.motors_from_config(a, d)
    assert (float(t1b), float(t2b)) == pytest.approx((t1, t2), abs=1e-12)


def test_blade_direction_is_minus_alpha():
    a = math.radians(30)
    t1, t2 = KIN.motors_from_config(a, math.radians(60))
    assert float(t2) + KIN.blade_angle == pytest.approx(-a)


@given(t1=angles, t2=angles)
def test_fk_ik_fk_both_branches(t1, t2):
    x, z = (float(v) for v in KIN.edge(t1, t2))
    rel = _wrap(t2 + GAMMA - t1)  # relative angle of the elbow->edge vector to the proximal link
    if abs(math.sin(rel)) < 1e-6:  # stretched or folded: the two branches coincide and acos loses precision
        return
    sols = []
    for up in (True, False):
        a, b = KIN.inverse(x, z, elbow_up=up)
        xe, ze = KIN.edge(a, b)
        assert (float(xe), float(ze)) == pytest.approx((x, z), abs=1e-9)
        sols.append((a, b))
    # the branches are distinct, and one of them is the configuration we started from
    assert not (abs(_wrap(sols[0][0] - sols[1][0])) < 1e-9 and abs(_wrap(sols[0][1] - sols[1][1])) < 1e-9)
    assert any(abs(_wrap(a - t1)) < 1e-6 and abs(_wrap(b - t2)) < 1e-6 for a, b in sols)
    # elbow_up picks the positive relative angle
    up_rel = _wrap(sols[0][1] + GAMMA - sols[0][0])
    assert up_rel > 0


@given(
    frac=st.floats(min_value=0.001, max_value=0.999),
    phi=angles,
    up=st.booleans(),
)
def test_ik_of_random_reachable_points(frac, phi, up):
    rmin, rmax = abs(KIN.l1 - R_TIP), KIN.l1 + R_TIP
    d = rmin + frac * (rmax - rmin)
    x, z = d * math.cos(phi), d * math.sin(phi)
    t1, t2 = KIN.inverse(x, z, elbow_up=up)
    xe, ze = KIN.edge(t1, t2)
    assert (float(xe), float(ze)) == pytest.approx((x, z), abs=1e-9)


@pytest.mark.parametrize("scale", [0.0, 0.3, 1.01, 2.0])
def test_ik_outside_the_annulus_raises(scale):
    rmin, rmax = abs(KIN.l1 - R_TIP), KIN.l1 + R_TIP
    d = scale * rmin if scale < 1 else scale * rmax
    with pytest.raises(ValueError, match="outside the finger's workspace"):
        KIN.inverse(d, 0.0)


@given(t1=angles, t2=angles)
def test_jacobian_vs_finite_differences(t1, t2):
    h = 1e-6
    jac = KIN.jacobian(t1, t2)
    fd = np.empty((2, 2))
    for j, (d1, d2) in enumerate(((h, 0.0), (0.0, h))):
        p = np.array(KIN.edge(t1 + d1, t2 + d2), dtype=float)
        m = np.array(KIN.edge(t1 - d1, t2 - d2), dtype=float)
        fd[:, j] = (p - m) / (2 * h)
    np.testing.assert_allclose(jac, fd, atol=1e-8)


def test_jacobian_is_singular_where_the_links_align():
    # the 2R chain (l1, R) loses rank when the elbow->edge vector is parallel to the proximal link
    t1 = 0.3
    t2 = t1 - GAMMA
    assert abs(np.linalg.det(KIN.jacobian(t1, t2))) < 1e-15
    assert abs(np.linalg.det(KIN.jacobian(t1, t2 + 1.0))) > 1e-4


@pytest.mark.parametrize("alpha_i_deg", [20.0, 40.0])
def test_alpha_s_for_the_lab_profile(alpha_i_deg):
    ai = math.radians(alpha_i_deg)
    a_s = KIN.alpha_s(ai, FINGER.delta_i, FINGER.delta_s)
    assert ai < a_s < ai + math.radians(15)
    _, z_i = KIN.edge_from_config(ai, FINGER.delta_i)
    _, z_s = KIN.edge_from_config(a_s, FINGER.delta_s)
    assert float(z_s) == pytest.approx(float(z_i), abs=1e-9)
    assert FINGER.alpha_limits[0] <= a_s <= FINGER.alpha_limits[1]


@given(ai_deg=st.floats(min_value=20.0, max_value=40.0))
def test_alpha_s_keeps_the_edge_on_the_table(ai_deg):
    ai = math.radians(ai_deg)
    a_s = KIN.alpha_s(ai, FINGER.delta_i, FINGER.delta_s)
    h = KIN.tcp_height(ai, FINGER.delta_i)
    assert h > 0
    # with the TCP at h above the table, the edge is on the table (z = −h in the finger frame) in both configurations
    assert float(KIN.edge_from_config(a_s, FINGER.delta_s)[1]) == pytest.approx(-h, abs=1e-9)
    assert ai < a_s < ai + math.radians(15)


def test_alpha_for_edge_height_without_a_solution():
    with pytest.raises(ValueError, match="no α within limits"):
        KIN.alpha_for_edge_height(-1.0, FINGER.delta_s, near=0.5)


@pytest.mark.parametrize("alpha_i_deg", [20.0, 30.0, 40.0])
def test_tcp_height_positive(alpha_i_deg):
    h = KIN.tcp_height(math.radians(alpha_i_deg), FINGER.delta_i)
    assert 0 < h < KIN.l1 + R_TIP


def test_within_limits_and_singularity_margin():
    lo_a, hi_a = FINGER.alpha_limits
    lo_d, hi_d = FINGER.delta_limits
    assert KIN.within_limits(0.5 * (lo_a + hi_a), 0.5 * (lo_d + hi_d))
    assert KIN.within_limits(lo_a, lo_d) and KIN.within_limits(hi_a, hi_d)
    assert not KIN.within_limits(hi_a + 1e-6, lo_d)
    assert not KIN.within_limits(lo_a, lo_d - 1e-6)
    assert KIN.singularity_margin(0.0) == 0.0
    assert KIN.singularity_margin(math.pi / 2) == pytest.approx(1.0)
    assert KIN.singularity_margin(math.pi) == pytest.approx(0.0, abs=1e-15)
