"""Issue 12 (second cell): P(clears the bar) from the object's own tumble, and a stated bar clearance that agrees with
it (calibration/<cell>/tumble.csv, bench/tumble.py, odds.TumbleModel)."""

from __future__ import annotations

import csv
import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from flickctl.domain.profile import load_profile
from flickctl.services.planning import odds
from flickctl.services.planning.service import load_model

ROOT = Path(__file__).resolve().parent.parent
LAB = ROOT / "profiles" / "lab.yaml"
OTHERS = ("disc24", "disc35", "pcb1", "pcb2", "carton")
FIELDS = ("object", "mass_kg", "kind", "alpha_i_deg", "alpha_f_deg", "arm_speed_mps", "approach_speed_mps",
          "pitch0_deg", "pitch_rate_dps", "fit_rms_deg", "release_dt_s", "release_x_m", "vx_mps", "bar_x_m", "t_bar_s",
          "pitch_bar_deg", "z_bar_m", "seed")


@pytest.fixture(scope="module")
def cell60():
    """The lab profile with issue 12's second cell's bar (0.60 m) and buckets (1.00 / 1.25 m), in memory."""
    lp = load_profile(LAB)
    cell = lp.profile.cell
    new = cell.model_copy(update={"bar": cell.bar.model_copy(update={"height": 0.60}),
                                  "buckets": [b.model_copy(update={"range": r})
                                              for b, r in zip(cell.buckets, (1.00, 1.25), strict=True)]})
    return lp.model_copy(update={"profile": lp.profile.model_copy(update={"cell": new})})


def rows_for(name: str, mass: float, n_cmd: int, repeats: int, pitch_sd: float, z_sd: float, seed: int) -> list[dict]:
    """Tumble rows of one object as bench/tumble.py writes them: the same constant-rate tumble for every object (a
    plausible lab one), scattered at the bar by ``pitch_sd`` [deg] in attitude and ``z_sd`` [m] in height across
    seeds."""
    g = np.random.default_rng(seed)
    out = []
    for c in range(n_cmd):
        ai, af, v = 30.0 + 10.0 * c / max(1, n_cmd - 1), -10.0 + 2.0 * (c % 3), 0.6 * ((c + 1) % 2)
        for _ in range(repeats):
            p0, w = 4.0 + 0.1 * (ai - 30.0), -1700.0 - 12.0 * (ai - 30.0)
            xr, vx = 0.03 + 0.02 * v, 1.4 + 0.6 * v
            tb = (0.6 - xr) / vx
            out.append({"object": name, "mass_kg": mass, "kind": "throw", "alpha_i_deg": ai, "alpha_f_deg": af,
                        "arm_speed_mps": v, "approach_speed_mps": 0.5, "pitch0_deg": p0, "pitch_rate_dps": w,
                        "fit_rms_deg": 0.001, "release_dt_s": 0.04, "release_x_m": xr, "vx_mps": vx, "bar_x_m": 0.6,
                        "t_bar_s": tb, "pitch_bar_deg": p0 + w * tb + g.normal(0.0, pitch_sd),
                        "z_bar_m": 0.65 + g.normal(0.0, z_sd), "seed": 0})
    return out


def write(path: Path, rows: list[dict]) -> Path:
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=FIELDS)
        w.writeheader()
        w.writerows(rows)
    return path


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """Two tumble files alike but for nut27: in ``own`` it has 16 wide-scattered flights of its own (±40° at the bar,
    ±15 mm in height, as an off-centre object); in ``pooled`` only 4 of them, too few for a fit of its own."""
    d = tmp_path_factory.mktemp("tumble")
    narrow = [r for i, n in enumerate(OTHERS) for r in rows_for(n, 0.024, 4, 4, 3.0, 0.002, i)]
    wide = rows_for("nut27", 0.027, 4, 4, 40.0, 0.015, 99)
    return write(d / "own.csv", narrow + wide), write(d / "pooled.csv", narrow + wide[:4])


def candidates(lp, tumble, name: str = "nut27", bucket: str = "bucket1"):
    """A band of commands round the steep corner (where a 0.60 m bar is cleared by a few cm) at their centring arm
    speeds."""
    model = load_model(lp, required=True)
    fm = odds.ForwardModel(lp.profile, name, model.flights, tumble=tumble, scoop=None).for_bucket(bucket)
    ai, af = (a.ravel() for a in np.meshgrid(np.radians(np.arange(33.0, 40.01, 0.5)), np.radians([-10.0, -9.0, -8.0]),
                                             indexing="ij"))
    return fm.evaluate(ai, af, fm.centre_speed(ai, af), np.full(len(ai), 0.5))


def test_an_object_with_its_own_wide_tumble_gets_lower_odds_and_a_smaller_clearance(cell60, files):
    own_file, pooled_file = files
    own, pooled = odds.TumbleModel.load(own_file), odds.TumbleModel.load(pooled_file)
    assert own.source("nut27") == "own" and pooled.source("nut27") == "pooled"
    assert own.source("disc24") == pooled.source("disc24") == "own"
    # the measured spread itself: nut27's own is the wide one; the pooled fit's is far narrower
    assert math.degrees(own.spread_of("nut27").bar_sd) == pytest.approx(40.0, rel=0.35)
    assert math.degrees(pooled.spread_of("nut27").bar_sd) < 20.0
    assert own.spread_of("nut27").z_sd == pytest.approx(0.015, rel=0.35)
    # the same mean height: nut27's own throws here scatter about a fixed 0.65 m, which the own fit's height
    # correction (both signs since cal16) would move the path to; without it only the spreads differ
    own.bar_rows.pop("nut27")
    a, b = candidates(cell60, own), candidates(cell60, pooled)
    # the same commands, the same mean tumble: only the spread differs. Where the pooled fit is confident (the
    # commands a plan would say clear with; a wider spread can raise the odds of a flight whose mean grazes the bar)
    marginal = (b.p_clear > 0.9) & (b.p_clear < 0.9999) & np.isfinite(b.clearance)
    assert marginal.sum() >= 5
    assert np.all(a.p_clear[marginal] < b.p_clear[marginal] - 1e-3)
    assert np.all(a.clearance[marginal] < b.clearance[marginal] - 1e-4)
    # and an object the files agree on is planned the same with both
    c, d = candidates(cell60, own, "disc24"), candidates(cell60, pooled, "disc24")
    assert c.p_clear == pytest.approx(d.p_clear, abs=0.02)


def test_the_stated_clearance_is_the_quantile_the_plan_trusts(cell60, files):
    # "says it clears" (bar_clearance_m >= 0) exactly when P(clears the bar) >= BAR_TRUST, for every candidate
    f = candidates(cell60, odds.TumbleModel.load(files[0]))
    ok = np.isfinite(f.clearance) & (np.abs(f.p_clear - odds.BAR_TRUST) > 1e-6)
    assert ok.sum() >= 20
    assert np.array_equal(f.clearance[ok] >= 0.0, f.p_clear[ok] >= odds.BAR_TRUST)
    # some plans pass above the bar at their mean and yet do not trust it
    assert np.any((f.clearance < 0) & (f.p_clear > 0.5))


def test_the_plan_says_which_tumble_fit_it_used(cell60, files):
    model = load_model(cell60, required=True)
    _, scoop = odds.odds_models(cell60, model=model)
    pooled_note = "pooled over every object (nut27 has 4 flights of its own"
    for file, want, not_want in ((files[0], "nut27's own fit (16 flights", "pooled"),
                                 (files[1], pooled_note, "nut27's own fit")):
        plan = odds.plan_odds(cell60.profile, "nut27", bucket="bucket2", model=model,
                              tumble=odds.TumbleModel.load(file), scoop=scoop)
        note = next(n for n in plan.notes if n.startswith("tumble: "))
        assert want in note and not_want not in note, note
        assert f"P(clears the bar) >= {odds.BAR_TRUST}" in note


def test_the_shipped_tumble_data_fits_each_table2_object_on_its_own():
    t = odds.TumbleModel.load(ROOT / "calibration" / "lab" / "tumble.csv")
    rows = list(csv.DictReader((ROOT / "calibration" / "lab" / "tumble.csv").open(newline="")))
    assert {r["kind"] for r in rows} == {"placed", "throw"}
    for name in ("disc24", "disc35", "thin19", "pcb1", "pcb2", "nut27", "carton"):
        assert t.source(name) == "own", name
        sp = t.spread_of(name)
        assert sp is not None and sp.z_sd is not None and 0.0 < sp.bar_sd < math.radians(60.0)
    # the off-centre nut27 scatters in height at the bar more than the objects pooled
    assert t.spread_of("nut27").z_sd > 1.5 * t.pooled_spread.z_sd


def test_a_probed_throw_turns_at_a_constant_rate_to_the_bar():
    from flickctl.services.flightprobe import tumble_throw
    from flickctl.sim.noise import NoiseModel
    from flickctl.sim.plant import BulletPlant, PlantSettings

    lp = load_profile(LAB)
    with BulletPlant(lp.world, settings=PlantSettings(obstacles=False), noise=NoiseModel.default()) as plant:
        r = tumble_throw(plant, lp, "nut27", math.radians(30.0), math.radians(-10.0), 0.6, 4000, approach_speed=0.5)
    assert r is not None and r["t_bar"] is not None
    # the centre of mass reaches the bar's x as its horizontal speed says, and the pitch there is the line's
    assert r["t_bar"] == pytest.approx((r["bar_x"] - r["release_x"]) / r["vx"], rel=0.03)
    assert r["pitch_bar"] == pytest.approx(r["pitch0"] + r["pitch_rate"] * r["t_bar"], abs=math.radians(1.0))
    assert math.degrees(r["pitch_rate"]) < -1000.0  # it tumbles backwards, over 1000 deg/s


def test_an_object_measured_flying_lower_than_the_forward_model_is_planned_lower_over_the_bar(cell60, files):
    # nut27's measured heights at the bar set on the forward model's paths (with their scatter), or 2 cm below, or
    # 2 cm above them
    base = odds.TumbleModel.load(files[0])
    fm = odds.ForwardModel(cell60.profile, "nut27", load_model(cell60, required=True).flights, tumble=base, scoop=None)
    fit = fm._height_at_bar().fit
    rows = base.bar_rows["nut27"]
    on_path = rows[:, 4] - fit(rows[:, 0], rows[:, 1], rows[:, 2])  # the forward model's height there, plus scatter
    models = []
    for dz in (0.0, -0.02, 0.02):
        t = odds.TumbleModel.load(files[0])
        t.bar_rows["nut27"] = np.column_stack([rows[:, :4], on_path + dz])
        models.append(t)
    b, a, c = (candidates(cell60, t) for t in models)
    sel = np.isfinite(b.clearance) & np.isfinite(a.clearance) & (b.p_clear > 0.05)
    assert sel.sum() >= 10
    # 2 cm lower at the bar: the stated clearance drops by that, and so do the odds
    assert np.median(b.clearance[sel] - a.clearance[sel]) == pytest.approx(0.02, abs=0.003)
    assert np.all(a.p_clear[sel] <= b.p_clear[sel] + 1e-9) and np.any(a.p_clear[sel] < b.p_clear[sel] - 0.05)
    # flying higher than predicted is counted on as measured (cal16: pcb2's throws, every one 10-25 mm above the
    # forward model): 2 cm higher raises the stated clearance by that
    assert np.median(c.clearance[sel] - b.clearance[sel]) == pytest.approx(0.02, abs=0.003)
    assert np.all(c.p_clear[sel] >= b.p_clear[sel] - 1e-9)


def model_heights(fm, rows: np.ndarray, offset: float) -> np.ndarray:
    """The forward model's centre of mass height for each tumble row's command where it is ``offset`` from the bar."""
    ai, af, v, bx, _ = rows.T
    A, F = np.radians(ai), np.radians(af)
    H, R, c, phi = fm.stationary(A, F)
    t, x, z, _ = fm.paths(H, R, c, phi, v, fm._tau(A, F), fm.attitude(A, F, v))
    return odds._interp_rows(odds._time_at(t, x, float(bx[0]) + offset)[:, None], t, z)[:, 0]


def test_an_object_measured_falling_away_past_the_bar_is_planned_lower_over_it(cell60, files, tmp_path):
    # as thin19 on cell60 (35.5/-7.5 deg to bucket 1): on the forward model's path at the bar, but falling away faster
    # past it, where the body reaches the bar from (here nut27's throws). The heights either side of the bar in
    # tumble.csv (bench/tumble.py's z_bar+0.02_m ... columns) load per offset ...
    offsets = (-0.06, -0.04, -0.02, 0.02, 0.04, 0.06)
    rows = list(csv.DictReader(files[0].open(newline="")))
    cols = [f"z_bar{d:+.2f}_m" for d in offsets]
    with (tmp_path / "win.csv").open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=[*FIELDS, *cols])
        w.writeheader()
        w.writerows({**r, **{c: 0.6 for c in cols}} for r in rows)
    loaded = odds.TumbleModel.load(tmp_path / "win.csv")
    offs, heights = loaded.bar_window["nut27"]
    assert offs.tolist() == list(offsets) and heights.shape == (len(loaded.bar_rows["nut27"]), len(offsets))
    assert np.all(heights == 0.6)
    # ... and plan the path there from them: the same throws' heights on the model's path at the bar and before it,
    # and on it or 2 cm under it past it
    base = odds.TumbleModel.load(files[0])
    fm = odds.ForwardModel(cell60.profile, "nut27", load_model(cell60, required=True).flights, tumble=base, scoop=None)
    rows_np = base.bar_rows["nut27"]
    on = np.column_stack([model_heights(fm, rows_np, d) for d in offsets])
    at_bar = np.column_stack([rows_np[:, :4], model_heights(fm, rows_np, 0.0)])
    models = []
    for drop in (0.0, 0.02):
        t = odds.TumbleModel.load(files[0])
        t.bar_rows["nut27"] = at_bar
        t.bar_window["nut27"] = (np.array(offsets), on - drop * (np.array(offsets) > 0)[None, :])
        models.append(t)
    plain = odds.TumbleModel.load(files[0])
    plain.bar_rows["nut27"] = at_bar
    a, b, c = (candidates(cell60, t) for t in (*models, plain))
    sel = np.isfinite(a.clearance) & np.isfinite(b.clearance) & (a.p_clear > 0.05)
    assert sel.sum() >= 10
    # on the model's path everywhere: planned as without the heights either side
    assert np.abs(a.clearance[sel] - c.clearance[sel]).max() < 5e-4
    # 2 cm under it past the bar: where the body meets the bar from past it, the clearance drops by up to that
    drop = a.clearance[sel] - b.clearance[sel]
    assert np.all(drop > -1e-4) and np.all(drop < 0.02 + 1e-3)
    assert np.median(drop) > 0.005
    assert np.all(b.p_clear[sel] <= a.p_clear[sel] + 1e-9) and np.any(b.p_clear[sel] < a.p_clear[sel] - 0.05)


def test_a_flight_slower_across_seeds_is_planned_with_a_wider_height_past_the_apex(cell60, files, tmp_path):
    # the seeds' spread of the horizontal speed at one command loads from tumble.csv (its relative std) ...
    rows = list(csv.DictReader(files[0].open(newline="")))
    g = np.random.default_rng(7)
    scattered = [{**r, "vx_mps": float(r["vx_mps"]) * (1.0 + g.normal(0.0, 0.03))} if r["object"] == "nut27" else r
                 for r in rows]
    t = odds.TumbleModel.load(write(tmp_path / "vx.csv", scattered))
    assert t.spread_of("nut27").vx_rel_sd == pytest.approx(0.03, rel=0.35)
    assert odds.TumbleModel.load(files[0]).spread_of("nut27").vx_rel_sd == pytest.approx(0.0, abs=1e-9)
    # ... and a slower flight reaches the bar later: past the apex, lower. The same mean tumble and heights, only
    # that spread differs: the odds and the stated clearance drop where the body meets the bar on the way down
    # (bucket 1 of cell60: the steep commands cross the bar 5-15 cm past their apex) and nowhere rise
    # (here without nut27's own heights at the bar: with them, the spread they measure holds the speed's part
    # already and it is counted once, tests/test_cal16_bar.py)
    narrow, wide = odds.TumbleModel.load(files[0]), odds.TumbleModel.load(files[0])
    wide.spread["nut27"] = dataclasses.replace(wide.spread["nut27"], vx_rel_sd=0.03)
    for t in (narrow, wide):
        t.bar_rows.pop("nut27")
    a, b = candidates(cell60, narrow), candidates(cell60, wide)
    sel = np.isfinite(a.clearance) & np.isfinite(b.clearance) & (a.p_clear > 0.05) & (a.p_clear < 0.99999)
    assert sel.sum() >= 10
    assert np.all(b.clearance[sel] <= a.clearance[sel] + 1e-6)
    assert np.median(a.clearance[sel] - b.clearance[sel]) > 0.002
    # (where the flights mostly clear: a wider spread can raise the odds of a flight whose mean grazes the bar)
    conf = np.isfinite(a.clearance) & np.isfinite(b.clearance) & (a.p_clear > 0.6)
    assert conf.sum() >= 5 and np.all(b.p_clear[conf] <= a.p_clear[conf] + 1e-9)
    assert np.any(b.p_clear[conf] < a.p_clear[conf] - 1e-3)
    # the stated clearance is still the quantile the plan trusts
    ok = np.isfinite(b.clearance) & (np.abs(b.p_clear - odds.BAR_TRUST) > 1e-6)
    assert np.array_equal(b.clearance[ok] >= 0.0, b.p_clear[ok] >= odds.BAR_TRUST)
