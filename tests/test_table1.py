"""The paper's Table I protocol (the table1 campaign) in the plant with the shipped model (calibration issue's
acceptance), row by row.

Every row must meet the goal (height MAE <= 1.5 cm, range MAE <= 3.0 cm over five seeded throws of disc24). The
quick test keeps the planner's part: with the model's stored flicks, step 1 settles on a c that the commanded flicks
really have.
"""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from flickctl.api import load_model, make_plan
from flickctl.domain.profile import load_profile

ROOT = Path(__file__).resolve().parents[1]
LAB = ROOT / "profiles" / "lab.yaml"

@pytest.fixture(scope="module")
def table1(tmp_path_factory):
    """The table1 campaign (profiles/campaigns/table1.yaml, the one Table I protocol) into a store of its own."""
    from flickctl.api import run_batch

    store = tmp_path_factory.mktemp("table1") / "store.sqlite"
    report = run_batch(ROOT / "profiles" / "campaigns" / "table1.yaml", store=store, workers=2)
    return {c["cell_index"] + 1: c for c in report["cells"]}


@pytest.mark.slow
@pytest.mark.parametrize("row", range(1, 8))
def test_table1_row_meets_the_error_goal(table1, row):
    c = table1[row]
    assert c["trials"] == 5 and sum(c["outcomes"].values()) == 5, c["outcomes"]
    assert c["height_mae_m"] <= 0.015
    assert c["range_mae_m"] <= 0.030


def test_step1_settles_on_the_c_of_the_commanded_flicks():
    lp = load_profile(LAB)
    model = load_model(lp, required=True)
    plan = make_plan(lp, "disc24", height=0.4, range_=0.4, arm_speed=0.0, model=model)
    ai, af = math.radians(plan["alpha_i_deg"]), math.radians(plan["alpha_f_deg"])
    c_cmd = model.forward_c(0.024, ai, af)
    assert c_cmd is not None
    assert plan["parabola"]["c"] == pytest.approx(c_cmd, abs=0.002)
    assert abs(plan["parabola"]["c"] - model.query_c) > 0.005  # the fixed median c would have been far off
    h, r = model.forward(0.024, ai, af)
    assert h == pytest.approx(0.4, abs=0.02) and r == pytest.approx(0.4, abs=0.03)
    # step 2's flight time is that parabola's, from z = c at the flick point
    t = math.sqrt(2 * (0.4 - plan["parabola"]["c"]) / 9.81) + math.sqrt(2 * 0.4 / 9.81)
    assert plan["flight_time_s"] == pytest.approx(t, rel=1e-3)
