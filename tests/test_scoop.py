"""The scoop pre-check of the paper's Eq. (1) (flickctl.domain.scoop), checked against the mechanics it claims to solve."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

from flickctl.domain.profile import load_profile
from flickctl.domain.scoop import scoop_feasible, scoop_impact, scoop_precheck

LAB = Path(__file__).resolve().parents[1] / "profiles" / "lab.yaml"

alphas = st.floats(min_value=math.radians(1), max_value=math.radians(89))
frictions = st.floats(min_value=0.0, max_value=2.0)
ks = st.sampled_from([3.0, 4.0]) | st.floats(min_value=0.5, max_value=10.0)


def _geometry(alpha, mu):
    s, c = math.sin(alpha), math.cos(alpha)
    n = (s, c)  # blade normal toward the object
    t = (-c, s)  # blade tangent, up the blade
    d_dir = (n[0] - mu * t[0], n[1] - mu * t[1])  # impulse direction P / J
    return n, t, d_dir


def _d(alpha, mu, k):
    s, c = math.sin(alpha), math.cos(alpha)
    return s * s + (1 + k) * c * c - k * mu * s * c


def _cases():
    return dict(
        alpha=alphas,
        mu=frictions,
        k=ks,
        v=st.floats(min_value=0.05, max_value=3.0),
        m=st.floats(min_value=0.005, max_value=0.1),
        length=st.floats(min_value=0.02, max_value=0.15),
    )


@given(**_cases())
def test_closed_form_v1x_equals_the_momentum_computation(alpha, mu, k, v, m, length):
    assume(_d(alpha, mu, k) > 1e-6)
    r = scoop_impact(alpha, mu, speed=v, mass=m, length=length, inertia_ratio=k)
    s, c = math.sin(alpha), math.cos(alpha)
    closed = -v * (1 + k) * c * (c - mu * s) / _d(alpha, mu, k)
    assert r.v1x == pytest.approx(closed, rel=1e-9, abs=1e-12 * v)
    # linear momentum: m·v1 = m·v0 + P with v0 = (−v, 0) and P = J·(n − μ·t)
    _, _, p_dir = _geometry(alpha, mu)
    assert r.v1x == pytest.approx(-v + r.impulse * p_dir[0] / m, rel=1e-9, abs=1e-12 * v)
    assert r.v1z == pytest.approx(r.impulse * p_dir[1] / m, rel=1e-9, abs=1e-12 * v)
    assert r.impulse > 0  # the blade pushes, it never pulls


@given(**_cases())
def test_plastic_contact_holds(alpha, mu, k, v, m, length):
    """v_C · n = 0: the object's end at C keeps no velocity into the blade (recomputed from the returned impulse)."""
    assume(_d(alpha, mu, k) > 1e-6)
    r = scoop_impact(alpha, mu, speed=v, mass=m, length=length, inertia_ratio=k)
    n, _, p_dir = _geometry(alpha, mu)
    inertia = m * length**2 / (4 * k)
    v1 = (-v + r.impulse * p_dir[0] / m, r.impulse * p_dir[1] / m)
    # the impulse acts at C = CM + (−ℓ/2, 0): its torque about the CM is rx·Pz − rz·Px = −(ℓ/2)·Pz
    omega1 = -(length / 2) * r.impulse * p_dir[1] / inertia
    assert r.omega1 == pytest.approx(omega1, rel=1e-9, abs=1e-9)
    # velocity of C: v1 + ω × (C − CM), with ω × (rx, rz) = ω·(−rz, rx) in the x–z plane
    rc = (-length / 2, 0.0)
    vc = (v1[0] - omega1 * rc[1], v1[1] + omega1 * rc[0])
    assert vc[0] * n[0] + vc[1] * n[1] == pytest.approx(0.0, abs=1e-9 * v)


@given(**_cases())
def test_angular_momentum_about_c_is_zero(alpha, mu, k, v, m, length):
    """H_C = I·ω1 + (CM − C) × m·v1 = 0 after the impact (and it was 0 before: v0 is along CM − C)."""
    assume(_d(alpha, mu, k) > 1e-6)
    r = scoop_impact(alpha, mu, speed=v, mass=m, length=length, inertia_ratio=k)
    inertia = m * length**2 / (4 * k)
    r_cm = (length / 2, 0.0)  # CM − C
    h_before = r_cm[0] * 0.0 - r_cm[1] * (m * -v)
    h_after = inertia * r.omega1 + (r_cm[0] * m * r.v1z - r_cm[1] * m * r.v1x)
    assert h_before == 0.0
    scale = m * v * length
    assert h_after == pytest.approx(0.0, abs=1e-9 * scale)


@given(mu=st.floats(min_value=0.1, max_value=2.0), k=ks, eps=st.floats(min_value=1e-4, max_value=0.05))
def test_threshold_at_tan_alpha_one_over_mu(mu, k, eps):
    crit = math.atan(1.0 / mu)
    below, above = scoop_impact(crit - eps, mu, inertia_ratio=k), scoop_impact(crit + eps, mu, inertia_ratio=k)
    assert below.critical_alpha == pytest.approx(crit, rel=1e-12)
    assert below.feasible and below.v1x < 0
    assert not above.feasible and above.v1x > 0
    # exactly at the threshold the horizontal velocity vanishes
    assert scoop_impact(crit, mu, inertia_ratio=k).v1x == pytest.approx(0.0, abs=1e-9)


@given(alpha=alphas, mu=st.floats(min_value=0.1, max_value=2.0))
def test_feasible_iff_below_the_threshold(alpha, mu):
    crit = math.atan(1.0 / mu)
    assume(abs(alpha - crit) > 1e-9)
    assert scoop_feasible(alpha, mu) == (alpha < crit)


@given(alpha=alphas)
def test_frictionless_contact_always_scoops(alpha):
    r = scoop_impact(alpha, 0.0)
    assert r.feasible
    assert r.critical_alpha == pytest.approx(math.pi / 2)


def test_jammed_corner_is_infeasible():
    # D <= 0: μ so large the friction cone jams the corner (k = 4, α = 60°, μ = 2)
    assert _d(math.radians(60), 2.0, 4.0) < 0
    r = scoop_impact(math.radians(60), 2.0)
    assert not r.feasible and math.isinf(r.impulse)


PAPER_FRICTION = 0.6  # the finger friction the lab profile was written with: threshold atan(1/0.6) = 59.04°


@pytest.mark.parametrize(
    ("deg", "feasible"), [(20, True), (30, True), (40, True), (59, True), (60, False), (70, False)]
)
def test_finger_friction_0_6(deg, feasible):
    assert scoop_feasible(math.radians(deg), PAPER_FRICTION) is feasible


def test_threshold_for_0_6_is_about_59_deg():
    crit = scoop_impact(math.radians(30), PAPER_FRICTION).critical_alpha
    assert math.degrees(crit) == pytest.approx(59.04, abs=0.01)


def test_the_precheck_uses_the_real_blade_friction_and_the_approach_speed():
    prof = load_profile(LAB).profile
    mu = prof.contact.finger_friction
    assert "corner_friction" not in type(prof.contact).model_fields  # removed: nothing refitted to the plant
    pc = scoop_precheck(prof, "disc24", math.radians(30))
    assert pc.friction == mu
    assert pc.critical_alpha == pytest.approx(math.atan(1 / mu))
    assert pc.feasible is scoop_feasible(math.radians(30), mu)
    # the impact premise: m·v0 / (W·t_scoop) with t_scoop = (ℓ/2)/v0 is v0²/(g·ℓ/2)
    v0 = prof.arm.approach_speed
    assert pc.premise_ratio == pytest.approx(v0**2 / (9.81 * 0.035), rel=1e-9)
    steep = scoop_precheck(prof, "disc24", math.radians(80), approach_speed=3.0)
    assert not steep.feasible and "pushes the object away" in steep.message


@pytest.mark.parametrize(("speed", "holds"), [(0.3, False), (0.5, False), (1.5, True)])
def test_the_precheck_says_when_its_impact_premise_fails(speed, holds):
    prof = load_profile(LAB).profile
    pc = scoop_precheck(prof, "disc24", math.radians(25), approach_speed=speed)
    assert pc.premise_holds is holds
    assert ("the premise does not hold" in pc.message) is (not holds)


@pytest.mark.parametrize(
    "kwargs",
    [
        dict(alpha=0.0, friction=0.5),
        dict(alpha=math.pi / 2, friction=0.5),
        dict(alpha=-0.1, friction=0.5),
        dict(alpha=0.3, friction=-0.1),
        dict(alpha=0.3, friction=0.5, speed=0.0),
        dict(alpha=0.3, friction=0.5, mass=0.0),
        dict(alpha=0.3, friction=0.5, length=-1.0),
        dict(alpha=0.3, friction=0.5, inertia_ratio=0.0),
    ],
)
def test_rejects_bad_arguments(kwargs):
    with pytest.raises(ValueError):
        scoop_impact(**kwargs)
