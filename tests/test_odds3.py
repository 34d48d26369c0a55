"""Issue 16, third session: the forward model's drag with the tumble's attitude, the body's touch-down, the objects'
measured launch offsets, and the explicit target aimed by the forward model (Table I row 7)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from flickctl.domain.ballistics import AIR_DENSITY
from flickctl.domain.profile import load_profile
from flickctl.services.planning import odds
from flickctl.services.planning.service import load_model, make_plan

LAB = Path(__file__).resolve().parent.parent / "profiles" / "lab.yaml"


@pytest.fixture(scope="module")
def lab():
    return load_profile(LAB)


@pytest.fixture(scope="module")
def model(lab):
    return load_model(lab, required=True)


@pytest.fixture(scope="module")
def tumble(lab):
    return odds.odds_models(lab)[0]


def test_attitude_drag_is_the_plants_law_face_on_against_edge_on(lab):
    obj = lab.profile.object("disc24")
    t = np.linspace(0.0, 0.002, 11)[None, :]
    # launched along +x with the face normal along x (pitch 90°: face-on) or along z (pitch 0: edge-on), no turn
    face = odds._attitude_drag(np.array([2.0]), np.array([0.0]), t, obj, obj.mass, np.array([math.pi / 2]),
                               np.array([0.0]))[0][0, -1]
    edge = odds._attitude_drag(np.array([2.0]), np.array([0.0]), t, obj, obj.mass, np.array([0.0]),
                               np.array([0.0]))[0][0, -1]
    cd = 0.5 * AIR_DENSITY * obj.drag_coefficient / obj.mass
    # over 2 ms the deceleration cd·A·|u|·u (and, under gravity, the angle of u) barely changes: δx = −½·a·t²
    # (within the semi-implicit Euler step's 1/N and the 1-2 % gravity turns the face into u)
    assert face == pytest.approx(-0.5 * cd * obj.face_area * 4.0 * 0.002 ** 2, rel=0.06)
    assert edge == pytest.approx(-0.5 * cd * obj.footprint_length * obj.thickness * 4.0 * 0.002 ** 2, rel=0.06)


def _landing(fm, ai_deg, af_deg, v, attitude: bool):
    A, F = np.radians([ai_deg]), np.radians([af_deg])
    H, R, c, phi = fm.stationary(A, F)
    t, x, z, _ = fm.paths(H, R, c, phi, np.array([v]), fm._tau(A, F), fm.attitude(A, F) if attitude else None)
    return float(odds._crossing(x, z, 0.0)[0])


def test_a_moving_arms_flatter_flight_loses_more_to_drag_than_one_constant_says(lab, model, tumble):
    """The plant: disc24's (22°, −6°) flick at 1 m/s lands 1.35 cm short of the first-order one-constant drag model
    (its measured k grows from 0.068 /m at the arm still to 0.089 /m at 1 m/s, seeds 4300-4305)."""
    fm = odds.ForwardModel(lab.profile, "disc24", model.flights, tumble=tumble, scoop=None)
    still = _landing(fm, 22.0, -6.0, 0.0, True), _landing(fm, 22.0, -6.0, 0.0, False)
    moving = _landing(fm, 22.0, -6.0, 1.0, True), _landing(fm, 22.0, -6.0, 1.0, False)
    assert still[0] == pytest.approx(still[1], abs=1e-3)  # at the arm still both are the calibration flicks' fit
    assert 0.004 < moving[1] - moving[0] < 0.02


def test_the_body_touches_down_before_its_parabola_crosses_z0_and_further_before_when_flatter(lab, model, tumble):
    fm = odds.ForwardModel(lab.profile, "disc24", model.flights, tumble=tumble, scoop=None)
    A, F = np.radians([22.0, 22.0]), np.radians([-6.0, -6.0])
    H, R, c, phi = fm.stationary(A, F)
    v = np.array([0.0, 1.0])
    t, x, z, _ = fm.paths(H, R, c, phi, v, fm._tau(A, F), fm.attitude(A, F))
    early = odds._crossing(x, z, 0.0) - odds._contact_x(fm, A, F, t, x, z)
    assert 0.001 < early[0] < early[1] < 0.03
    # no tumble data: the parabola's own z = 0
    bare = odds.ForwardModel(lab.profile, "disc24", model.flights, tumble=None, scoop=None)
    assert np.allclose(odds._contact_x(bare, A, F, t, x, z), odds._crossing(x, z, 0.0))


def test_an_objects_launch_offset_moves_its_landing_widens_its_spread_and_slows_its_arm(lab, model, tumble, tmp_path):
    csv = tmp_path / "launch.csv"
    csv.write_text("object,offset_m,offset_se_m,between_buckets_m,n,seeds,geometry\n"
                   "pcb1,0.04,0.003,0.004,32,x,own\n")
    launch = odds.LaunchOffsets.load(csv)
    assert launch is not None and launch.get("disc24") is None
    assert odds.LaunchOffsets.load(tmp_path / "none.csv") is None
    A, F, V, S = np.radians([30.0]), np.radians([-8.0]), np.array([0.8]), np.array([0.5])
    plain = odds.ForwardModel(lab.profile, "pcb1", model.flights, tumble=tumble, scoop=None).for_bucket("bucket1")
    moved = odds.ForwardModel(lab.profile, "pcb1", model.flights, tumble=tumble, scoop=None,
                              launch=launch).for_bucket("bucket1")
    a, b = plain.evaluate(A, F, V, S), moved.evaluate(A, F, V, S)
    assert b.landing[0] - a.landing[0] == pytest.approx(0.04, abs=1e-6)
    assert b.sigma_land[0] ** 2 - a.sigma_land[0] ** 2 == pytest.approx(0.003 ** 2 + 0.004 ** 2, rel=1e-6)
    # the planner aims for it: the object that flies further gets a slower arm into the same bucket
    p0 = odds.best_commands(lab.profile, "pcb1", "bucket1", model, tumble=tumble, scoop=odds.odds_models(lab)[1])
    p1 = odds.best_commands(lab.profile, "pcb1", "bucket1", model, tumble=tumble, scoop=odds.odds_models(lab)[1],
                            launch=launch)
    # (at one command: the search may also move alpha; cal16's narrower landing spread moves the best one)
    assert moved.centre_speed(A, F)[0] < plain.centre_speed(A, F)[0] - 0.02
    assert abs(p1.landing[0] - lab.profile.cell.bucket("bucket1").range) < 0.02
    assert abs(p0.landing[0] - lab.profile.cell.bucket("bucket1").range) < 0.02


def test_the_cells_launch_file_feeds_the_plan(lab):
    shipped = odds.launch_offsets(lab)
    assert shipped is not None and shipped.get("pcb1") is not None  # calibration/lab/launch.csv
    off = shipped.get("pcb1")[0]
    plan = make_plan(lab, "pcb1", bucket="bucket1")
    model = load_model(lab, required=True)
    tumble, scoop = odds.odds_models(lab)
    bare = odds.plan_odds(lab.profile, "pcb1", bucket="bucket1", model=model, tumble=tumble, scoop=scoop)
    assert off > 0.01 and plan["arm_speed_mps"] < bare.arm_speed_mps - 0.01


@pytest.mark.parametrize("v", [0.2, 0.5, 1.0])
def test_the_explicit_target_is_aimed_by_the_forward_model(lab, v):
    """Table I's rows at H = R = 0.5 m: the command lands (forward model) within 1 cm of the target flight's landing,
    which lies beyond R + v·T's vacuum value by less than the drag takes."""
    plan = make_plan(lab, "disc24", height=0.5, range_=0.5, arm_speed=v)
    assert plan["predicted_landing_m"] == pytest.approx(plan["target_landing_m"], abs=0.01)
    assert abs(plan["predicted_height_m"] - 0.5) < 0.01
    assert 0.5 + 0.5 * v < plan["target_landing_m"] < 0.5 + 0.7 * v
