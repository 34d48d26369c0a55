"""cal16 (issue 16, the odds' calibration with a second cell): P(scoop) honest where the scoop map is sparse and
steep, and P(clears the bar) from the object's own measured heights counted both ways, their spread counted once."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from flickctl.domain.profile import load_profile
from flickctl.services.planning import odds
from flickctl.services.planning.service import load_model

ROOT = Path(__file__).resolve().parent.parent
LAB = ROOT / "profiles" / "lab.yaml"


@pytest.fixture(scope="module")
def lab():
    return load_profile(LAB)


@pytest.fixture(scope="module")
def cell60(lab):
    """The lab profile with issue 12's second cell's bar (0.60 m) and buckets (1.00 / 1.25 m), in memory."""
    cell = lab.profile.cell
    new = cell.model_copy(update={"bar": cell.bar.model_copy(update={"height": 0.60}),
                                  "buckets": [b.model_copy(update={"range": r})
                                              for b, r in zip(cell.buckets, (1.00, 1.25), strict=True)]})
    return lab.model_copy(update={"profile": lab.profile.model_copy(update={"cell": new})})


# --- P(scoop) ----------------------------------------------------------------------------------------------------
def test_a_steep_fall_of_the_scoop_rate_is_followed_where_it_was_measured():
    # nut27 as the plant scoops it (calibration/lab/scoop.csv): 40/40 to 30 deg, then falling to 29/40 at 40 deg
    rows = [("nut27", "disc", 0.5, a, k, 40) for a, k in ((20, 40), (25, 40), (30, 40), (35, 39), (36, 38),
                                                          (37, 37), (38, 34), (39, 32), (40, 29))]
    m = odds.ScoopModel(rows=rows)
    mean, sd = m.p("nut27", "disc", 0.5, [40.0, 38.0, 39.5])
    # at a measured alpha_i the posterior is that point's rate, not smoothed with the 37-39 deg ones (0.81 with the
    # +-5 deg kernel); between two measured points it lies between their rates
    assert mean[0] == pytest.approx((29 + 0.5 * 4) / (40 + 4), abs=0.03)
    assert mean[1] == pytest.approx(34 / 40, abs=0.03)
    assert 29 / 40 - 0.03 < mean[2] < 32 / 40 + 0.03
    assert sd[0] > 0.05


def test_where_nothing_was_measured_nearby_the_scoop_is_not_known():
    # every object measured 20-35 deg, nearly always scooped; none beyond: at 40 deg (5 deg past the last point)
    # the old prior (the class's rate over every alpha_i) said 0.997 +- 0.025
    rows = [(n, "disc", 0.5, a, 40, 40) for n in ("nut27", "disc24", "disc35") for a in (20, 25, 30, 35)]
    m = odds.ScoopModel(rows=rows)
    mean, sd = m.p("nut27", "disc", 0.5, [40.0, 30.0])
    assert mean[0] == pytest.approx(0.5, abs=1e-9) and sd[0] > 0.25  # uniform: not known
    assert mean[1] > 0.97 and sd[1] < 0.03  # measured: known
    # measured on another object of its class at 40 deg: that is its prior there
    m2 = odds.ScoopModel(rows=rows + [("disc35", "disc", 0.5, 40.0, 20, 40)])
    mean2, _ = m2.p("nut27", "disc", 0.5, [40.0])
    assert mean2[0] == pytest.approx(21 / 42, abs=0.02)


def test_the_shipped_scoop_map_covers_the_steep_corner_of_the_box(lab):
    # the Table II objects measured at every degree of 36-40 deg (cal16, dev seeds 24000-24039), so a plan there
    # reads the plant's rate: nut27 at 40 deg about 0.73, not 0.997
    _, scoop = odds.odds_models(lab)
    for name in ("disc24", "disc35", "thin19", "pcb1", "pcb2", "nut27", "carton"):
        shape = lab.profile.object(name).shape
        assert {36.0, 37.0, 38.0, 39.0, 40.0} <= {r[3] for r in scoop.rows if r[0] == name and r[2] == 0.5}, name
        mean, sd = scoop.p(name, shape, 0.5, [40.0])
        assert sd[0] < 0.08, name
    mean, _ = scoop.p("nut27", "disc", 0.5, [40.0])
    assert 0.6 < mean[0] < 0.85


# --- P(clears the bar) ----------------------------------------------------------------------------------------------
def test_linear_fit_standard_error_grows_away_from_its_points():
    g = np.random.default_rng(3)
    x = np.linspace(0.0, 1.0, 40)
    fit = odds._Lin.fit(x[:, None], 1.0 + 2.0 * x + g.normal(0.0, 0.01, len(x)))
    near, far = fit.se(np.array([0.5])), fit.se(np.array([5.0]))
    assert near[0] == pytest.approx(fit.std / np.sqrt(len(x)), rel=0.1)
    assert far[0] > 5.0 * near[0]


def test_with_its_own_throws_the_height_spread_is_theirs_not_the_generic_floor(cell60):
    # pcb2's own throws scatter 2.8 mm about the forward model at the bar (tumble.csv); SPREAD's 6 mm apex spread
    # and the calibration fit's apex uncertainty were counted on top before cal16 (sig_z 7.6 mm at cell60 bucket 1,
    # where 24 dev seeds at one command scatter 5.8 mm)
    model = load_model(cell60, required=True)
    tumble, scoop = odds.odds_models(cell60)
    fm = odds.ForwardModel(cell60.profile, "pcb2", model.flights, tumble=tumble, scoop=scoop).for_bucket("bucket1")
    ai, af = np.radians([37.0, 38.0]), np.radians([-10.0, -10.0])
    f = fm.evaluate(ai, af, fm.centre_speed(ai, af), [0.5, 0.5])
    assert np.all(f.sigma_z < odds.SPREAD["apex_m"])
    assert np.all(f.sigma_z > 0.002)


def test_the_seeds_speed_spread_is_counted_once(cell60):
    # nut27's own throws' residual spread at the bar holds the part the seeds' horizontal-speed spread explains
    # (a slower flight is lower past the apex); the planner adds that part per command itself, so it comes out of
    # the residual spread. A larger speed spread with the same measured heights then moves the clearance far less
    # than counting it twice would (it still moves it: the planned commands descend past the bar more steeply or
    # less than the measured throws did, and the speed's part follows each command's own descent)
    model = load_model(cell60, required=True)
    lp = cell60
    ai, af = (a.ravel() for a in np.meshgrid(np.radians(np.arange(34.0, 40.01, 1.0)), np.radians([-10.0, -9.0]),
                                             indexing="ij"))

    def band(tumble, twice: bool = False):
        fm = odds.ForwardModel(lp.profile, "nut27", model.flights, tumble=tumble, scoop=None).for_bucket("bucket1")
        if twice:  # the residual spread kept whole: the speed's part counted in it and again per command
            hb = fm._height_at_bar()
            win = fm._height_window()
            key = ("zbar", id(tumble), id(model.flights), id(lp.profile), "nut27")
            odds._CACHE[key] = (tumble, dataclasses.replace(hb, base_std=hb.fit.std))
            wkey = ("zwin", id(tumble), id(model.flights), id(lp.profile), "nut27")
            odds._CACHE[wkey] = (tumble, [dataclasses.replace(r, base_std=r.fit.std) for r in win])
        return fm.evaluate(ai, af, fm.centre_speed(ai, af), np.full(len(ai), 0.5))

    base = odds.TumbleModel.load(ROOT / "calibration" / "lab" / "tumble.csv")
    sp = base.spread["nut27"]
    wide = odds.TumbleModel.load(ROOT / "calibration" / "lab" / "tumble.csv")
    wide.spread["nut27"] = dataclasses.replace(sp, vx_rel_sd=2.0 * sp.vx_rel_sd)
    wide2 = odds.TumbleModel.load(ROOT / "calibration" / "lab" / "tumble.csv")
    wide2.spread["nut27"] = dataclasses.replace(sp, vx_rel_sd=2.0 * sp.vx_rel_sd)
    a, b, c = band(base), band(wide), band(wide2, twice=True)
    # the measured residual spread is smaller without the speed's part
    hb_wide = odds.ForwardModel(lp.profile, "nut27", model.flights, tumble=wide, scoop=None)._height_at_bar()
    assert hb_wide.base_std < hb_wide.fit.std
    sel = np.isfinite(a.clearance) & np.isfinite(b.clearance) & np.isfinite(c.clearance)
    assert sel.sum() >= 8
    once = np.median(np.abs(b.clearance[sel] - a.clearance[sel]))
    twice = np.median(np.abs(c.clearance[sel] - a.clearance[sel]))
    assert twice > 0.002 and once < 0.7 * twice


# --- P(lands in the opening) --------------------------------------------------------------------------------------
def test_the_calibration_flicks_own_scatter_is_not_counted_twice_in_the_landing_spread(lab):
    # the local fit's cross-fitted range residual s_r holds each calibration flick's own trial-to-trial scatter
    # (measured 1.27-2.02 cm, SPREAD flick_range_m), which land_m counts already for the throw
    model = load_model(lab, required=True)
    fm = odds.ForwardModel(lab.profile, "disc24", model.flights, tumble=None, scoop=None).for_bucket("bucket1")
    ai, af = np.radians([38.0, 34.0, 30.0]), np.radians([-10.0, -10.0, -5.0])
    f = fm.evaluate(ai, af, np.zeros(3), np.full(3, 0.5))
    _, s_r = fm.fit_spread(ai, af)
    expect = np.sqrt(odds.SPREAD["land_m"] ** 2 + np.maximum(s_r ** 2 - odds.SPREAD["flick_range_m"] ** 2, 0.0))
    assert f.sigma_land == pytest.approx(expect, rel=1e-9)
    assert np.all(f.sigma_land < np.sqrt(odds.SPREAD["land_m"] ** 2 + s_r ** 2) - 1e-4)
