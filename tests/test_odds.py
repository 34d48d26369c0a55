"""Issue 16: the paper's planner as a baseline, and the planner that maximises the odds."""

from __future__ import annotations

import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from flickctl.domain.profile import load_profile
from flickctl.errors import PlanningError
from flickctl.services.planning import odds
from flickctl.services.planning.paper import plan_paper
from flickctl.services.planning.service import load_model, make_plan

LAB = Path(__file__).resolve().parent.parent / "profiles" / "lab.yaml"

#: Table I of the paper: (arm speed m/s, flight duration s, predicted height cm, predicted range cm)
TABLE1 = [(0.2, 0.495, 30.0, 39.9), (0.2, 0.571, 40.0, 51.4), (0.2, 0.639, 50.0, 62.8), (0.0, 0.639, 50.0, 50.0),
          (0.2, 0.639, 50.0, 62.8), (0.5, 0.639, 50.0, 81.9), (1.0, 0.639, 50.0, 113.9)]


class StubModel:
    """Step 1 stub: records the parabola it is asked about and answers fixed angles."""

    hash = "stub"
    flights = None
    domain = None
    n_train = None

    def __init__(self, query_c: float = 0.0):
        self.asked = []
        self.query_c = query_c  # the c of the frame it was "trained" in (0: the paper's frame)

    def predict(self, mass, parabola):
        self.asked.append(parabola)
        return math.radians(30.0), math.radians(-2.0)


@pytest.fixture(scope="module")
def lab():
    return load_profile(LAB)


@pytest.mark.parametrize("row", TABLE1)
def test_paper_step2_reproduces_table1_by_hand(lab, row):
    v, t_paper, h_cm, r_cm = row
    h = h_cm / 100
    stub = StubModel(query_c=0.0)  # the paper's frame: flights launched at the level they land on
    plan = plan_paper(lab.profile, "disc24", model=stub, height=h, range_=h, arm_speed=v)
    # by hand: T = 2·sqrt(2H/g), landing R + v·T (Table I's predicted range)
    t = 2 * math.sqrt(2 * h / 9.81)
    assert plan.flight_time_s == pytest.approx(t, abs=1e-12)
    assert plan.flight_time_s == pytest.approx(t_paper, abs=0.0006)
    assert 100 * plan.predicted_range_m == pytest.approx(r_cm, abs=0.06)
    # step 1 asked the model for the symmetric parabola, range = height: a = -4H/R², b = 4H/R, c = 0
    p = stub.asked[-1]
    assert (p.a, p.b, p.c) == pytest.approx((-4 * h / h**2, 4.0, 0.0))
    assert plan.alpha_i_deg == pytest.approx(30.0) and plan.alpha_f_deg == pytest.approx(-2.0)


def test_paper_bucket_arm_speed_by_hand(lab):
    plan = plan_paper(lab.profile, "disc24", model=StubModel(), bucket="bucket2")
    h = lab.profile.cell.bar.height + lab.profile.planner.bar_clearance_margin
    t = 2 * math.sqrt(2 * h / 9.81)
    assert plan.target_height_m == pytest.approx(h) and plan.stationary_range_m == pytest.approx(h)
    assert plan.arm_speed_mps == pytest.approx((1.35 - h) / t)
    assert plan.drag_k_per_m == 0.0 and plan.planner == "paper"


def test_paper_queries_f_in_the_frame_it_was_trained_in(lab):
    # a model whose flights pass 28 mm above the origin at x = 0: step 1 asks for a parabola through z = c there,
    # and step 2 takes that parabola's own flight time, sqrt(2(H - c)/g) + sqrt(2H/g)
    c, h = 0.028, 0.5
    stub = StubModel(query_c=c)
    plan = plan_paper(lab.profile, "disc24", model=stub, height=h, range_=h, arm_speed=0.5)
    p = stub.asked[-1]
    assert p.c == pytest.approx(c)
    assert p.a * h * h + p.b * h + p.c == pytest.approx(0.0, abs=1e-12)  # lands at x = R on the table
    assert max(p.a * x * x + p.b * x + p.c for x in np.linspace(0, h, 2001)) == pytest.approx(h, abs=1e-6)
    t = math.sqrt(2 * (h - c) / 9.81) + math.sqrt(2 * h / 9.81)
    assert plan.flight_time_s == pytest.approx(t, abs=1e-12)
    assert plan.predicted_range_m == pytest.approx(h + 0.5 * t, abs=1e-12)
    # the other reading (the paper's formulas literally in our frame) only when asked for
    plan_paper(lab.profile, "disc24", model=stub, height=h, range_=h, arm_speed=0.5, query_c=0.0)
    assert stub.asked[-1].c == 0.0


def test_unknown_planner_is_refused_naming_the_option(lab):
    with pytest.raises(PlanningError) as e:
        make_plan(lab, "disc24", bucket="bucket1", planner="nearest")
    assert e.value.field == "--planner"
    assert "unknown planner 'nearest'" in e.value.reason


def test_flickctl_prefers_higher_odds_over_the_nearer_riskier_command(lab):
    model = load_model(lab, required=True)
    tumble, _ = odds.odds_models(lab)
    sure = odds.ScoopModel(rows=[("disc24", "disc", 0.5, a, 40, 40) for a in (20, 25, 30, 35, 40)])
    free = odds.best_commands(lab.profile, "disc24", "bucket1", model, tumble=tumble, scoop=sure)
    ai_free = math.degrees(free.alpha_i[0])
    # the same cell, but the scoop fails at the alpha_i the unconstrained search likes (a measured 10 of 40 there)
    risky = odds.ScoopModel(rows=[("disc24", "disc", 0.5, a, 10 if abs(a - ai_free) < 3 else 40, 40)
                                  for a in np.arange(20.0, 40.5, 2.5)])
    best = odds.best_commands(lab.profile, "disc24", "bucket1", model, tumble=tumble, scoop=risky)
    fm = odds.ForwardModel(lab.profile, "disc24", model.flights, tumble=tumble, scoop=risky).for_bucket("bucket1")
    near = fm.evaluate(free.alpha_i[:1], free.alpha_f[:1], free.arm_speed[:1], free.approach_speed[:1])
    assert abs(math.degrees(best.alpha_i[0]) - ai_free) >= 3.0
    assert best.p_success[0] > near.p_success[0] + 0.2
    # the riskier command's flight is at least as near the bucket's centre: the odds, not the distance, decided
    assert abs(near.landing[0] - 1.15) <= abs(best.landing[0] - 1.15) + 0.01


def test_bar_clearance_where_the_radius_not_the_half_thickness_decides(lab):
    disc = lab.profile.object("disc24")  # 70 mm × 16 mm
    bar = SimpleNamespace(x=0.6, height=0.5, thickness=0.02)
    x = np.linspace(0.5, 0.7, 41)[None, :]
    z = np.full_like(x, 0.5 + 0.02)  # the centre of mass passes 20 mm above the bar's top
    flat = odds._bar_margin(x, z, np.zeros_like(x), bar, disc)
    edge_on = odds._bar_margin(x, z, np.full_like(x, math.pi / 2), bar, disc)
    assert flat[0] == pytest.approx(0.02 - disc.thickness / 2, abs=1e-9)  # flat: 8 mm below, it clears by 12 mm
    assert edge_on[0] == pytest.approx(0.02 - disc.diameter / 2, abs=1e-9)  # on edge: 35 mm below, it hits
    assert flat[0] > 0 > edge_on[0]


def test_flickctl_plan_reports_its_odds(lab):
    plan = make_plan(lab, "disc24", bucket="bucket1")
    assert plan["planner"] == "flickctl"
    assert plan["p_success"] == pytest.approx(plan["p_scoop"] * plan["p_clear"] * plan["p_land"])
    assert len(plan["candidates"]) == 5
    ps = [c["p_success"] for c in plan["candidates"]]
    assert ps == sorted(ps, reverse=True)


def _scoop_store(path, model_hash: str, outcomes: list[str], alpha_i_deg: float, obj: str = "disc24") -> None:
    from flickctl.support.store import open_store

    planned = [{"trial_index": i, "cell_index": 0, "object": obj, "target": {"bucket": "bucket1"}, "seed": i}
               for i in range(len(outcomes))]
    with open_store(path) as st:
        cid = st.create_campaign(name="scoops", campaign_file=None, campaign_yaml="a: 1", profile_path=None,
                                 profile_hash=None, model_hash=model_hash, code_version=None, backend="sim",
                                 base_seed=0, planned=planned, snapshot={"model": {"hash": model_hash}})
        for p, o in zip(planned, outcomes, strict=True):
            st.record_trial(cid, p, {"outcome": o, "object": obj, "alpha_i_deg": alpha_i_deg,
                                     "approach_speed_mps": 0.5}, 1.0)


def test_store_trials_of_this_model_feed_the_scoop_model(lab, tmp_path):
    model = load_model(lab, required=True)
    _, base = odds.odds_models(lab)
    m0, s0 = base.p("disc24", "disc", 0.5, [31.0])
    ours, other = tmp_path / "ours.sqlite", tmp_path / "other.sqlite"
    _scoop_store(ours, model.hash, ["scoop_failed"] * 48 + ["dropped"] * 12 + ["in_bucket"] * 4, 31.0)
    _scoop_store(other, "another-finger", ["scoop_failed"] * 20, 31.0)
    _, fed = odds.odds_models(lab, model=model, store=ours)
    m1, s1 = fed.p("disc24", "disc", 0.5, [31.0])
    assert m1[0] < m0[0] - 0.3  # 60 failures of 64 at this alpha_i pull P(scoop) down
    assert s1[0] > s0[0]  # and the posterior is no longer sure
    # a campaign planned with another finger model (another flick key) says nothing about this finger's scoop
    _, fed_other = odds.odds_models(lab, model=model, store=other)
    assert fed_other.p("disc24", "disc", 0.5, [31.0])[0][0] == pytest.approx(m0[0])
    # the odds planner then stays away from the alpha_i the store says fails
    best = odds.best_commands(lab.profile, "disc24", "bucket1", model, tumble=None, scoop=fed)
    assert all(abs(math.degrees(a) - 31.0) >= 3.0 - 1e-6 for a in best.alpha_i)  # (28° can come out 2.99999...)


def test_the_search_ranks_by_the_scoop_posterior_spread(lab):
    model = load_model(lab, required=True)
    tumble, _ = odds.odds_models(lab)
    # alpha_i 22-26°: 60 of 80 scooped at each degree; 35°: 3 of 3. The seldom-tried 35° has the higher mean but a
    # wide posterior; both bands reach bucket1 with certainty otherwise (no other object measured: a uniform prior)
    rows = [("disc24", "disc", 0.5, a, 60, 80) for a in (22.0, 23.0, 24.0, 25.0, 26.0)]
    rows.append(("disc24", "disc", 0.5, 35.0, 3, 3))
    scoop = odds.ScoopModel(rows=rows, prior_n=0.5)
    fm = odds.ForwardModel(lab.profile, "disc24", model.flights, tumble=tumble, scoop=scoop).for_bucket("bucket1")
    v = fm.centre_speed(np.radians([35.0, 24.0]), np.radians([-10.0, -8.0]))
    pair = fm.evaluate(np.radians([35.0, 24.0]), np.radians([-10.0, -8.0]), v, [0.5, 0.5])
    assert pair.p_scoop[0] > pair.p_scoop[1] + 0.03  # the mean prefers 35°
    assert pair.p_scoop_sd[0] > 0.12 > 0.05 > pair.p_scoop_sd[1]
    best = odds.best_commands(lab.profile, "disc24", "bucket1", model, tumble=tumble, scoop=scoop)
    assert best.p_scoop_sd[0] < 0.1 and abs(math.degrees(best.alpha_i[0]) - 35.0) > 4.0
    # the plan reports the mean (the calibrated odds), not the lower bound it ranked by
    assert best.p_success[0] == pytest.approx(best.p_scoop[0] * best.p_clear[0] * best.p_land[0])
    assert best.p_success_low[0] < best.p_success[0]


def test_explicit_target_aims_short_by_the_arm_travel_to_the_release(lab):
    model = load_model(lab, required=True)
    tumble, scoop = odds.odds_models(lab)
    still = odds.plan_odds(lab.profile, "disc24", height=0.5, range_=0.5, arm_speed=0.0, model=model,
                           tumble=tumble, scoop=scoop)
    moving = odds.plan_odds(lab.profile, "disc24", height=0.5, range_=0.5, arm_speed=1.0, model=model,
                            tumble=tumble, scoop=scoop)
    # at the arm still the target flight lands at its stationary range (the calibration flicks' convention)
    assert still.target_landing_m == pytest.approx(0.5, abs=1e-3)
    note = next(n for n in moving.notes if "release delay" in n)
    tau_ms = float(note.split("release delay ")[1].split(" ms")[0])
    assert 15 <= tau_ms <= 45  # the placed flicks' release delay
    # the arm carries the release v·τ further, so the command flies a stationary range about v·τ shorter
    assert still.stationary_range_m - moving.stationary_range_m == pytest.approx(tau_ms / 1e3, abs=0.012)
    # and the forward model lands it on the target flight's landing
    assert moving.predicted_range_m == pytest.approx(moving.target_landing_m, abs=0.01)
    assert moving.target_range_m == pytest.approx(0.5)
