"""Ballistics of the flicked object (flickctl.domain.ballistics): property tests with hypothesis."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flickctl.domain import ballistics as B

heights = st.floats(min_value=0.05, max_value=2.0)
ranges = st.floats(min_value=0.05, max_value=2.0)
arm_speeds = st.floats(min_value=0.0, max_value=1.5)


# --- flight time ----------------------------------------------------------------------------------------------------


@given(h=st.floats(min_value=1e-6, max_value=100.0), g=st.floats(min_value=1.0, max_value=30.0))
def test_flight_time_formula(h, g):
    t = B.flight_time(h, g)
    assert t == pytest.approx(2.0 * math.sqrt(2.0 * h / g), rel=1e-12)
    # a vertical launch with vz = g·T/2 rises to h and is back after T
    vz = g * t / 2
    assert vz**2 / (2 * g) == pytest.approx(h, rel=1e-12)


@pytest.mark.parametrize("h", [0.0, -0.1])
def test_flight_time_needs_a_positive_height(h):
    with pytest.raises(ValueError):
        B.flight_time(h)


@given(r=ranges, v=arm_speeds, h=heights)
def test_range_with_arm(r, v, h):
    assert B.range_with_arm(r, v, h) == pytest.approx(r + v * B.flight_time(h), rel=1e-12)


# --- parabola <-> (height, range, c) ----------------------------------------------------------------------------------


@given(h=heights, r=ranges)
def test_parabola_round_trip_c0(h, r):
    p = B.parabola_from_height_range(h, r)
    assert p.c == 0.0
    assert p.a == pytest.approx(-4 * h / r**2, rel=1e-12)
    assert p.b == pytest.approx(4 * h / r, rel=1e-12)
    assert p.max_height == pytest.approx(h, rel=1e-9)
    assert p.range == pytest.approx(r, rel=1e-9)
    assert p.apex_x == pytest.approx(r / 2, rel=1e-9)
    assert float(p.z(0.0)) == pytest.approx(0.0, abs=1e-12)
    assert float(p.z(r)) == pytest.approx(0.0, abs=1e-9 * h)


@given(h=heights, r=ranges, frac=st.floats(min_value=0.0, max_value=0.95))
def test_parabola_round_trip_with_c(h, r, frac):
    c = frac * h
    p = B.parabola_from_height_range(h, r, c)
    assert p.a < 0
    assert p.c == c
    assert p.max_height == pytest.approx(h, rel=1e-9)
    assert p.range == pytest.approx(r, rel=1e-9)
    assert float(p.z(0.0)) == pytest.approx(c, abs=1e-12)
    assert 0 <= p.apex_x < r


def test_parabola_from_height_range_allows_a_slightly_negative_c():
    # the calibration flights' fitted c can be a little below 0 (origin above the flight's start)
    p = B.parabola_from_height_range(0.5, 1.0, -0.02)
    assert p.max_height == pytest.approx(0.5) and p.range == pytest.approx(1.0)
    assert float(p.z(0.0)) == pytest.approx(-0.02)


@pytest.mark.parametrize(("h", "r", "c"), [(0, 1, 0), (1, 0, 0), (-1, 1, 0), (1, 1, 1), (1, 1, 2)])
def test_parabola_from_height_range_rejects(h, r, c):
    with pytest.raises(ValueError):
        B.parabola_from_height_range(h, r, c)


@pytest.mark.parametrize("abc", [(1.0, 0.0, 0.0), (-1.0, 0.0, -1.0), (0.0, 1.0, 0.0)])
def test_parabola_that_never_lands(abc):
    with pytest.raises(ValueError, match="never comes down"):
        B.Parabola(*abc).range


# --- fitting --------------------------------------------------------------------------------------------------------


@given(h=heights, r=ranges, frac=st.floats(min_value=0.0, max_value=0.9), n=st.integers(min_value=3, max_value=200))
def test_fit_parabola_recovers_exact_samples(h, r, frac, n):
    true = B.parabola_from_height_range(h, r, frac * h)
    x = np.linspace(0.0, r, n)
    fit, rms = B.fit_parabola(x, true.z(x))
    scale = max(abs(true.a), abs(true.b), 1.0)
    assert fit.a == pytest.approx(true.a, abs=1e-7 * scale)
    assert fit.b == pytest.approx(true.b, abs=1e-7 * scale)
    assert fit.c == pytest.approx(true.c, abs=1e-8 * scale)
    assert rms == pytest.approx(0.0, abs=1e-10)


def test_fit_parabola_rms_of_noisy_samples():
    rng = np.random.default_rng(0)
    x = np.linspace(0, 0.5, 400)
    true = B.parabola_from_height_range(0.5, 0.5)
    noise = rng.normal(0.0, 0.01, x.size)
    fit, rms = B.fit_parabola(x, true.z(x) + noise)
    assert rms == pytest.approx(0.01, rel=0.15)
    assert fit.max_height == pytest.approx(0.5, abs=0.01)


@pytest.mark.parametrize(("x", "z"), [([0, 1], [0, 1]), ([1, 1, 1], [0, 1, 2]), ([0, 1, 2], [0, 1])])
def test_fit_parabola_rejects(x, z):
    with pytest.raises(ValueError):
        B.fit_parabola(x, z)


# --- trajectory sampling ----------------------------------------------------------------------------------------------


@settings(max_examples=40, deadline=None)
@given(h=st.floats(min_value=0.1, max_value=1.0), r=st.floats(min_value=0.1, max_value=1.0), v=arm_speeds)
def test_sample_trajectory_without_drag_matches_the_plan(h, r, v):
    vx, vz = B.launch_velocity(h, r, v)
    assert vx == pytest.approx(r / B.flight_time(h) + v)
    path = B.sample_trajectory(0.0, 0.0, vx, vz)
    t, x, z = path[:, 0], path[:, 1], path[:, 2]
    assert z[-1] == pytest.approx(0.0, abs=1e-12)
    assert x[-1] == pytest.approx(r + v * B.flight_time(h), abs=1e-4)
    assert x[-1] == pytest.approx(B.range_with_arm(r, v, h), abs=1e-4)
    assert z.max() == pytest.approx(h, abs=1e-4)
    assert t[-1] == pytest.approx(B.flight_time(h), abs=1e-4)
    # without drag the samples lie on the parabola through the launch point (in the ground frame)
    fit, rms = B.fit_parabola(x, z)
    assert rms < 1e-6
    assert fit.max_height == pytest.approx(h, abs=1e-4)
    assert fit.range == pytest.approx(r + v * B.flight_time(h), abs=1e-4)


@settings(max_examples=30, deadline=None)
@given(
    h=st.floats(min_value=0.2, max_value=1.0),
    r=st.floats(min_value=0.2, max_value=1.0),
    v=arm_speeds,
    cd=st.floats(min_value=0.5, max_value=2.0),
    mass=st.floats(min_value=0.01, max_value=0.05),
)
def test_drag_lands_shorter_and_lower(h, r, v, cd, mass):
    vx, vz = B.launch_velocity(h, r, v)
    free = B.sample_trajectory(0.0, 0.0, vx, vz)
    drag = B.Drag(mass=mass, cd=cd, area=math.pi * 0.07**2 / 4)
    assert drag.k == pytest.approx(0.5 * B.AIR_DENSITY * cd * drag.area / mass)
    dragged = B.sample_trajectory(0.0, 0.0, vx, vz, drag=drag)
    assert dragged[-1, 1] < free[-1, 1]
    assert dragged[:, 2].max() < free[:, 2].max()
    assert dragged[-1, 0] < free[-1, 0]  # and comes down sooner
    assert dragged[-1, 2] == pytest.approx(0.0, abs=1e-12)


def test_sample_trajectory_z_end_and_t_max():
    vx, vz = B.launch_velocity(0.5, 0.5)
    path = B.sample_trajectory(0.0, 0.0, vx, vz, z_end=0.2)
    assert path[-1, 2] == pytest.approx(0.2, abs=1e-12)
    assert path[-1, 4] < 0
    short = B.sample_trajectory(0.0, 0.0, vx, vz, t_max=0.1)
    assert short[-1, 0] == pytest.approx(0.1, abs=1e-9)
    assert short[-1, 2] > 0  # still in the air: the flight was cut, not landed


# --- bar and bucket ---------------------------------------------------------------------------------------------------

BAR = dict(bar_x=0.6, bar_height=0.5, bar_thickness=0.02)


def _path(h, r, v=0.0):
    vx, vz = B.launch_velocity(h, r, v)
    return B.sample_trajectory(0.0, 0.0, vx, vz)


def test_bar_clearance_clears():
    path = _path(0.6, 0.6, 0.786)
    c = B.bar_clearance(path, **BAR, half_size=0.0)
    assert c > 0
    # a bigger object clears by exactly its half-size less (same path)
    assert B.bar_clearance(path, **BAR, half_size=0.03) < c


def test_bar_clearance_hits():
    path = _path(0.4, 1.2)  # a flat, long flight passes below the bar's top
    assert B.bar_clearance(path, **BAR, half_size=0.0) < 0


def test_bar_clearance_falls_short():
    path = _path(0.5, 0.3)  # lands at 0.3 m, before the bar at 0.6 m
    assert B.bar_clearance(path, **BAR, half_size=0.04) == -math.inf


def test_bar_clearance_exact_value_without_drag():
    h, r = 0.6, 1.2
    path = _path(h, r)
    p = B.parabola_from_height_range(h, r)
    # the lowest point over the bar's span (with a 0 half-size) is at one of its edges
    expected = min(float(p.z(0.6 - 0.01)), float(p.z(0.6 + 0.01))) - 0.5
    assert B.bar_clearance(path, **BAR, half_size=0.0) == pytest.approx(expected, abs=2e-4)


@settings(max_examples=60, deadline=None)
@given(
    h=st.floats(min_value=0.3, max_value=1.0),
    r=st.floats(min_value=0.7, max_value=1.6),
    hs=st.floats(min_value=0.0, max_value=0.05),
)
def test_bar_clearance_matches_the_parabola(h, r, hs):
    # without drag: the lowest point of the path over the bar's span, widened by the half-size, less both
    path = _path(h, r)
    p = B.parabola_from_height_range(h, r)
    lo, hi = 0.6 - 0.01 - hs, 0.6 + 0.01 + hs
    xs = np.linspace(lo, hi, 201)
    expected = float(p.z(xs).min()) - hs - 0.5
    c = B.bar_clearance(path, **BAR, half_size=hs)
    # the path is sampled every 1 ms and interpolated linearly at the span's edges: a chord of the (concave) flight
    # lies below it by at most |a|·dx²/4, and the samples inside the span never lie below the true minimum
    dx = B.launch_velocity(h, r)[0] * 1e-3
    chord = abs(p.a) * dx * dx / 4
    tol = chord + 1e-6
    assert expected - tol <= c <= expected + tol
    if abs(expected) > tol:
        assert (c > 0) == (expected > 0)


def test_bar_clearance_with_a_jumped_span():
    # two samples straddle a very thin bar: the gap is interpolated at its centre line
    path = np.array([[0.0, 0.0, 0.8, 1.0, 0.0], [0.1, 1.0, 0.6, 1.0, -1.0]])
    assert B.bar_clearance(path, 0.5, 0.5, 1e-6, 0.0) == pytest.approx(0.2)


def test_enters_bucket():
    path = _path(0.6, 0.6, 0.786278815052269)  # the bucket1 plan of the lab profile
    assert B.enters_bucket(path, 1.15, 0.18, 0.05)
    assert not B.enters_bucket(path, 1.35, 0.18, 0.05)  # bucket2: lands short of it
    assert not B.enters_bucket(path, 0.9, 0.18, 0.05)  # overshoots a nearer bucket
    assert not B.enters_bucket(path, 1.15, 0.18, 0.7)  # never comes down through a rim above its apex


def test_crossing_x_at_the_rim_is_before_the_landing():
    path = _path(0.5, 0.5)
    x_rim = B.crossing_x(path, 0.05)
    assert x_rim is not None and x_rim < path[-1, 1]
    assert B.crossing_x(path, 0.0) == pytest.approx(path[-1, 1], abs=1e-9)
    assert B.crossing_x(path, 0.6) is None


# --- Table I (paper Sec. IV) ------------------------------------------------------------------------------------------

from paper import TABLE_I  # noqa: E402


@pytest.mark.parametrize(("v", "h", "t", "r"), TABLE_I)
def test_table_i(v, h, t, r):
    assert B.flight_time(h) == pytest.approx(t, abs=1e-3)
    assert B.range_with_arm(h, v, h) == pytest.approx(r, abs=1e-3)
    # and the integrated flight lands there too
    assert _path(h, h, v)[-1, 1] == pytest.approx(r, abs=1e-3)
