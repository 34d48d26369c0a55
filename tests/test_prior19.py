"""Issue 17, the changed cell's step 2 (prior19): the arm's carry during the flick in the model planner's step 2
(``planner.ARM_CARRY_S``), off for the paper's v·T, and bench/prior.py's with/without-carry figures."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

from flickctl.domain import ballistics
from flickctl.services.calibration.model import LearnedFingerModel
from flickctl.services.planning import planner
from flickctl.services.planning.service import make_plan

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def lab_model():
    return LearnedFingerModel.load(ROOT / "calibration" / "lab" / "model.json")


def test_a_moving_arm_plan_lands_its_carry_further(lp, lab_model, monkeypatch):
    # Table I row 7: the same command and flight; the carry moves the predicted landing by v·carry, nothing else
    with_carry = make_plan(lp, "disc24", height=0.5, range_=0.5, arm_speed=1.0, model=lab_model, planner="model")
    monkeypatch.setattr(planner, "ARM_CARRY_S", 0.0)
    without = make_plan(lp, "disc24", height=0.5, range_=0.5, arm_speed=1.0, model=lab_model, planner="model")
    assert with_carry["alpha_i_deg"] == without["alpha_i_deg"] and with_carry["alpha_f_deg"] == without["alpha_f_deg"]
    assert with_carry["arm_carry_s"] == 0.023 and without["arm_carry_s"] == 0.0
    for key in ("predicted_range_m", "target_landing_m"):
        assert with_carry[key] - without[key] == pytest.approx(1.0 * 0.023, abs=1e-9), key
    # arm still: no carry to add
    still = make_plan(lp, "disc24", height=0.5, range_=0.5, arm_speed=0.0, model=lab_model, planner="model")
    assert still["target_landing_m"] == pytest.approx(0.5, abs=1e-3)


def test_the_moving_arm_drag_change_is_scaled(lp, lab_model, monkeypatch):
    # the faster launch's extra drag, STEP2_DRAG_GAIN x the first-order estimate: the plan's k is the scaled one and
    # its landing falls short of the unscaled plan's by (gain - 1) x the drag change
    plan = make_plan(lp, "disc24", height=0.5, range_=0.5, arm_speed=1.0, model=lab_model, planner="model")
    monkeypatch.setattr(planner, "STEP2_DRAG_GAIN", 1.0)
    unscaled = make_plan(lp, "disc24", height=0.5, range_=0.5, arm_speed=1.0, model=lab_model, planner="model")
    k = unscaled["drag_k_per_m"]
    assert plan["drag_k_per_m"] == pytest.approx(1.25 * k, rel=1e-12)
    h, r, c = 0.5, 0.5, plan["launch_c_m"]
    change = float(ballistics.planned_flight(h, r, c, 1.0, k)[-1, 1]) - float(
        ballistics.planned_flight(h, r, c, 1.0, 0.0)[-1, 1])
    assert change < -0.02  # drag takes centimetres off a 1 m/s launch
    assert plan["target_landing_m"] - unscaled["target_landing_m"] == pytest.approx(0.25 * change, abs=2e-4)


def test_the_paper_rule_has_no_carry(lp, lab_model):
    plan = make_plan(lp, "disc24", height=0.5, range_=0.5, arm_speed=1.0, model=lab_model, planner="model",
                     drag=False)
    assert plan["arm_carry_s"] == 0.0 and plan["drag_k_per_m"] == 0.0
    t = plan["flight_time_s"]
    assert plan["target_landing_m"] == pytest.approx(0.5 + 1.0 * t, abs=1e-3)  # the paper's R + v·T


def test_a_bucket_plans_its_arm_speed_with_the_carry(lp, lab_model):
    plan = make_plan(lp, "disc24", bucket="bucket2", model=lab_model, planner="model")
    v, carry = plan["arm_speed_mps"], plan["arm_carry_s"]
    assert carry == planner.ARM_CARRY_S and v > 0.3
    b = lp.profile.cell.bucket("bucket2")
    # the planned landing (the path with the carry) is the bucket; without the carry the same arm speed falls short
    assert plan["predicted_range_m"] == pytest.approx(b.range, abs=2e-3)
    bare = ballistics.planned_flight(plan["predicted_height_m"], plan["stationary_range_m"], plan["launch_c_m"], v,
                                     plan["drag_k_per_m"])
    assert b.range - float(bare[-1, 1]) == pytest.approx(v * carry, abs=2e-3)


def test_the_odds_planner_keeps_its_own_carry(lp, lab_model):
    # the flickctl planner starts from the cascade's plan but predicts its landing with its own release delay:
    # its plan must not also claim the cascade's carry (the drawn path would be shifted twice)
    plan = make_plan(lp, "disc24", height=0.5, range_=0.5, arm_speed=1.0, model=lab_model, planner="flickctl")
    assert plan["planner"] == "flickctl" and plan["arm_carry_s"] == 0.0


def _bench():
    spec = importlib.util.spec_from_file_location("bench_prior", ROOT / "bench" / "prior.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_bench_recomputes_the_step_2_before(lp, lab_model, monkeypatch):
    # the bench's "without" column: where step 2 before prior19 (no carry, the unscaled drag) put the same flight
    bench = _bench()
    plan = make_plan(lp, "disc24", height=0.5, range_=0.5, arm_speed=1.0, model=lab_model, planner="model")
    recomputed = bench._landing_before(plan, 0.5, 0.5)
    monkeypatch.setattr(planner, "ARM_CARRY_S", 0.0)
    monkeypatch.setattr(planner, "STEP2_DRAG_GAIN", 1.0)
    before = make_plan(lp, "disc24", height=0.5, range_=0.5, arm_speed=1.0, model=lab_model, planner="model")
    assert recomputed == pytest.approx(before["target_landing_m"], abs=1e-9)
    assert bench._landing_before(before, 0.5, 0.5) == before["target_landing_m"]
    assert plan["target_landing_m"] - before["target_landing_m"] > 0.01  # the two differ by ~1.3 cm at 1 m/s


def test_bench_judges_the_same_throws_with_and_without_the_carry(capsys):
    bench = _bench()
    rows = [{"row": i, "alpha_i_deg": 23.0, "alpha_f_deg": -5.0, "h_mae": 0.002, "r_mae": 0.01,
             "r_mae_nocarry": 0.01 + 0.001 * i, "r_bias": 0.0, "flights": 5, "outcomes": []} for i in range(1, 8)]
    res = {"part": "changed", "kind": "train", "n": 5, "label": "--init lab model", "table1": rows}
    with_, without = bench._agg(res, skip=(1,)), bench._agg(res, skip=(1,), rkey="r_mae_nocarry")
    assert with_[2] == pytest.approx(1.0) and without[2] == pytest.approx(1.45) and without[3] == pytest.approx(1.7)
    bench._step2_table([res])
    out = capsys.readouterr().out
    assert "| changed | 5 | --init lab model | 1.00 (1.00) | 1.45 (1.70) | 1.00 | 1.65 |" in out

