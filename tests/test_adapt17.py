"""Online correction per object (issue 17, deliver 1): the residual's Bayesian update (a point and a censored bound),
the plan it moves, its persistence in the store (format 4), ``flickctl objects`` / ``objects reset``, ``--no-adapt``
and the campaign's order of trials whatever the worker count."""

from __future__ import annotations

import json
import math
import sqlite3
from pathlib import Path

import numpy as np
import pytest

from flickctl.cli import main
from flickctl.domain.profile import load_profile
from flickctl.domain.residual import Gaussian, truncated_moments
from flickctl.services.planning import adapt
from flickctl.services.planning.service import load_model, make_plan

ROOT = Path(__file__).resolve().parents[1]
LAB = ROOT / "profiles" / "lab.yaml"


@pytest.fixture(scope="module")
def lab():
    lp = load_profile(LAB)
    return lp, load_model(lp, required=True)


def _obs(model, values, *, kind="point", start=0, scale=1.15):
    """Store-shaped observation rows of landing residuals ``values`` [m] (points), or of bounds (lo, hi), each of
    a trial whose model landing was ``scale`` [m] away."""
    rows = []
    for k, v in enumerate(values):
        land = [v, v] if kind == "point" else list(v)
        rows.append({"campaign_id": "c", "trial_index": start + k, "model_hash": model.hash,
                     "observation": adapt.encode({"kind": kind, "landing": land, "apex": None, "scale_m": scale})})
    return rows


_ERFC = np.vectorize(math.erfc)


def _Phi(z):
    return 0.5 * _ERFC(-np.asarray(z) / math.sqrt(2.0))


def _grid_posterior(mu, sd, like):
    """Mean and variance of the posterior N(mu, sd²)·like(δ) on a fine grid (an independent check)."""
    d = np.linspace(mu - 12 * sd, mu + 12 * sd, 200001)
    w = np.exp(-0.5 * ((d - mu) / sd) ** 2) * like(d)
    w /= w.sum()
    m = float((w * d).sum())
    return m, float((w * (d - m) ** 2).sum())


# ----------------------------------------------------------------------------------------------- the update


def test_point_update_is_the_closed_form_gaussian_posterior(lab):
    _, model = lab
    s0, _ = adapt.prior_sds(model)
    # the prior is the calibration flicks' cross-fitted range residual spread (lab: 2.36 % of the range), the noise
    # the measured trial-to-trial landing spread (2.06 cm), here over a landing 1.15 m away
    assert s0 == pytest.approx(0.0236, abs=5e-4)
    assert adapt.NOISE_LAND_M == pytest.approx(0.0206)
    r, L = -0.06, 1.15
    st = adapt.state_from("lab", "carton", _obs(model, [r], scale=L), model)
    n2 = (adapt.NOISE_LAND_M / L) ** 2
    k = s0 ** 2 / (s0 ** 2 + n2)
    assert st.landing.mean == pytest.approx(k * r / L, rel=1e-12)
    assert st.landing.var == pytest.approx(s0 ** 2 * n2 / (s0 ** 2 + n2))
    # two observations at one distance: the posterior of their mean with n = 2
    st2 = adapt.state_from("lab", "carton", _obs(model, [r, r / 2], scale=L), model)
    assert st2.landing.mean == pytest.approx((2 * s0 ** 2 * (0.75 * r / L)) / (2 * s0 ** 2 + n2), rel=1e-9)


def test_a_constructed_miss_moves_the_next_plan_by_the_posterior_mean(lab):
    lp, model = lab
    before = make_plan(lp, "carton", bucket="bucket1", model=model, store=None)
    assert before["adapt"]["on"] and not before["adapt"]["applied"]
    # the carton came down 6 cm short of the model's landing: the next plan aims the model's landing k·6 cm
    # further (k the Gaussian gain), and says it lands where the bucket is
    base0 = before["adapt"]["base_landing_m"]
    st = adapt.state_from("lab", "carton", _obs(model, [-0.06], scale=base0), model)
    after = make_plan(lp, "carton", bucket="bucket1", model=model, residual=st)
    rel = st.landing.mean
    assert rel < -0.02
    assert after["adapt"]["applied"] and after["adapt"]["trials"] == 1
    assert after["adapt"]["landing_offset_rel"] == pytest.approx(rel)
    # the corrected prediction is the uncorrected one of the new command scaled by the posterior mean (to the 1e-5
    # the correction is rounded to)
    base1 = after["adapt"]["base_landing_m"]
    mean = rel * base1
    assert after["predicted_landing_m"] - base1 == pytest.approx(mean, abs=2e-5)
    # the uncorrected model of the new command lands further by about that much: in the right direction, by the
    # Bayes-optimal amount, within the search's grid (the best command centres its corrected landing within 1 cm)
    moved = after["adapt"]["base_landing_m"] - before["adapt"]["base_landing_m"]
    assert moved == pytest.approx(-mean, abs=0.01)
    assert abs(after["predicted_landing_m"] - 1.15) < 0.01



def test_the_hook_shifts_the_mean_and_adds_the_variance(lab):
    """ForwardModel.evaluate at fixed commands: the correction scales the mean landing by (1 + rel), shifts the
    height by the apex mean, and its variances join the spreads (landing's in metres at the landing's distance)."""
    from flickctl.domain.residual import Correction
    from flickctl.services.planning.odds import ForwardModel, launch_offsets, odds_models

    lp, model = lab
    tumble, scoop = odds_models(lp, model=model)
    ai, af = np.radians([26.0, 30.0]), np.radians([-8.0, -6.0])
    v, ap = np.array([0.95, 1.0]), np.array([0.5, 0.5])

    def ev(corr):
        fm = ForwardModel(lp.profile, "carton", model.flights, tumble=tumble, scoop=scoop, launch=launch_offsets(lp),
                          correction=corr).for_bucket("bucket1")
        return fm.evaluate(ai, af, v, ap)

    plain, none = ev(None), ev(Correction())
    assert np.array_equal(plain.landing, none.landing) and np.array_equal(plain.p_clear, none.p_clear)
    c = Correction(landing_rel=-0.08, landing_var=0.015 ** 2, apex_mean=-0.01, apex_var=0.002 ** 2)
    got = ev(c)
    assert got.landing == pytest.approx(plain.landing * 0.92, rel=1e-12)
    assert got.sigma_land ** 2 == pytest.approx(plain.sigma_land ** 2 + 0.015 ** 2 * got.landing ** 2, rel=1e-9)
    assert got.sigma_z ** 2 == pytest.approx(plain.sigma_z ** 2 + 0.002 ** 2, rel=1e-9)
    assert np.all(got.p_clear < plain.p_clear)  # 1 cm lower over the bar


def test_censored_short_is_the_moments_of_the_truncated_posterior():
    prior, noise, rim = Gaussian(0.0, 0.0163 ** 2), 0.0206, -0.09
    short = prior.update(noise, -math.inf, rim)
    # the exact posterior of δ given δ + ε < rim, on a grid: ADF keeps its mean and variance
    m, v = _grid_posterior(0.0, prior.sd, lambda d: _Phi((rim - d) / noise))
    assert short.mean == pytest.approx(m, abs=2e-6)
    assert short.var == pytest.approx(v, rel=2e-3)
    point = prior.update(noise, rim)
    # a bound, not a point: "it came down somewhere below the near rim" moves the residual further than "it came
    # down at the rim" when the prior expects it inside (it was below the rim, not on it) ...
    assert short.mean < point.mean - 0.002
    # ... and hardly at all when the prior already expects it well short, where a point at the rim pulls it back
    far = Gaussian(-0.15, 0.0163 ** 2)
    assert abs(far.update(noise, -math.inf, rim).mean - far.mean) < 0.001
    assert far.update(noise, rim).mean - far.mean > 0.02
    # and it pulls further than the rim when the prior expects it at the rim itself (it was below it, not on it)
    prior_rim = Gaussian(rim, 0.0163 ** 2)
    assert prior_rim.update(noise, -math.inf, rim).mean < prior_rim.update(noise, rim).mean - 0.005
    # an interval (in the bucket) as the moments of the two-sided truncation
    inside = prior.update(noise, -0.09, 0.09)
    m2, v2 = _grid_posterior(0.0, prior.sd, lambda d: _Phi((0.09 - d) / noise) - _Phi((-0.09 - d) / noise))
    assert inside.mean == pytest.approx(m2, abs=2e-6)
    assert inside.var == pytest.approx(v2, rel=2e-3)


def test_truncated_moments_far_in_the_tail():
    m, v = truncated_moments(0.0, 1.0, 40.0, math.inf)
    assert m == pytest.approx(40.0) and v == 0.0
    m, v = truncated_moments(0.0, 1.0, -math.inf, -3.0)
    assert m == pytest.approx(-3.2831, abs=1e-3)


def test_an_operator_short_is_a_bound_below_the_near_rim(lab):
    lp, model = lab
    plan = make_plan(lp, "carton", bucket="bucket1", model=model)
    b = lp.profile.cell.bucket("bucket1")
    result = {"outcome": "short", "plan": plan, "landing_x_m": None}
    obs = adapt.observation(lp.profile, result, measured=False)
    base = plan["adapt"]["base_landing_m"]
    assert obs["kind"] == "bound" and obs["landing"][0] == -math.inf
    assert obs["landing"][1] == pytest.approx(b.range - b.opening_diameter / 2 - base)
    # the operator's "bucket1" records a landing at the bucket's centre: a bound over the opening, never that point
    inb = adapt.observation(lp.profile, {"outcome": "in_bucket", "bucket": "bucket1", "plan": plan,
                                         "landing_x_m": b.range}, measured=False)
    assert inb["kind"] == "bound" and inb["landing"][1] - inb["landing"][0] == pytest.approx(b.opening_diameter)
    assert adapt.observation(lp.profile, {"outcome": "hit_bar", "plan": plan}, measured=False) is None
    # stored and replayed as a bound: the plan after a "short" moves by the truncated posterior's mean, and by more
    # than after a landing measured at the rim (the plan expected the carton 9 cm inside it: it came down below)
    enc = [{"campaign_id": "c", "trial_index": 0, "model_hash": model.hash, "observation": adapt.encode(obs)}]
    assert json.loads(json.dumps(enc))[0]["observation"]["landing"][0] is None  # JSON has no infinity
    st_b = adapt.state_from("lab", "carton", json.loads(json.dumps(enc)), model, 0.0)
    rim = obs["landing"][1]
    st_p = adapt.state_from("lab", "carton", _obs(model, [rim], scale=base), model, 0.0)
    s0, _ = adapt.prior_sds(model)
    assert obs["scale_m"] == base
    assert st_b.landing.mean == pytest.approx(Gaussian(0.0, s0 ** 2).update(adapt.NOISE_LAND_M / base, -math.inf,
                                                                             rim / base).mean)
    assert st_b.landing.mean < st_p.landing.mean < 0
    p_b = make_plan(lp, "carton", bucket="bucket1", model=model, residual=st_b)
    p_p = make_plan(lp, "carton", bucket="bucket1", model=model, residual=st_p)
    assert st_b.landing.var > st_p.landing.var  # a bound says less than a point
    for p, st in ((p_b, st_b), (p_p, st_p)):
        base = p["adapt"]["base_landing_m"]
        assert p["predicted_landing_m"] - base == pytest.approx(st.landing.mean * base, abs=2e-5)


def test_measured_landing_on_the_rim_plane():
    # a straight descending path through z = 0.05 at x = 1.10, and one that stops above the rim (extended)
    path = [[0.0, 0.9, 0, 0.3], [0.1, 1.0, 0, 0.5], [0.2, 1.05, 0, 0.15], [0.3, 1.15, 0, -0.05]]
    assert adapt.measured_landing({"path": path}, 0.05) == pytest.approx(1.10)
    assert adapt.measured_landing({"path": path[:3] + [[0.3, 1.10, 0, 0.10]]}, 0.05) == pytest.approx(1.15)
    # a Tracker fit only (z = -x² + 2x): the far root of z = 0.05
    x = adapt.measured_landing({"parabola": {"a": -1.0, "b": 2.0, "c": 0.0}}, 0.05)
    assert -x * x + 2 * x == pytest.approx(0.05) and x > 1


# ----------------------------------------------------------------------------------------------- the store


def _store_with_trial(tmp_path, obj="carton", n=1):
    from flickctl.support.store import open_store

    path = tmp_path / "s.sqlite"
    st = open_store(path)
    planned = [{"trial_index": k, "cell_index": 0, "object": obj, "target": {"bucket": "bucket1"}, "seed": k}
               for k in range(n)]
    cid = st.create_campaign(name="t", campaign_file=None, campaign_yaml=None, profile_path=None, profile_hash=None,
                             model_hash=None, code_version=None, backend="sim", base_seed=0, planned=planned)
    return path, st, cid, planned


def test_a_trial_recorded_twice_is_counted_once(tmp_path, lab):
    _, model = lab
    path, st, cid, planned = _store_with_trial(tmp_path)
    res = {"cell": "lab", "object": "carton", "model_hash": model.hash,
           "observation": adapt.encode({"kind": "point", "landing": [-0.05, -0.05], "apex": None, "scale_m": 1.15})}
    assert st.record_trial(cid, planned[0], {"outcome": "short"}, 1.0, residual=res)
    assert not st.record_trial(cid, planned[0], {"outcome": "short"}, 1.0, residual=res)  # a re-run
    rows = st.residual_observations("lab", "carton")
    assert [(r["campaign_id"], r["trial_index"]) for r in rows] == [(cid, 0)]
    # a measurement imported later replaces the trial's observation in its place
    st.set_residual(cid, 0, {**res, "observation": adapt.encode({"kind": "point", "landing": [-0.02, -0.02],
                                                                 "apex": None, "scale_m": 1.15})})
    rows = st.residual_observations("lab", "carton")
    assert len(rows) == 1 and rows[0]["observation"]["landing"] == [-0.02, -0.02]
    # deleting the campaign deletes what its trials taught
    st.set_status(cid, "finished")
    st.delete_campaign(cid)
    assert st.residual_observations("lab", "carton") == []
    st.close()


def test_store_migration_from_format_3(tmp_path):
    from flickctl.support.store import FORMAT_VERSION, open_store

    assert FORMAT_VERSION == 4
    path, st, cid, planned = _store_with_trial(tmp_path)
    st.record_trial(cid, planned[0], {"outcome": "in_bucket"}, 1.0)
    st.close()
    con = sqlite3.connect(path)  # make it a format-3 store: no residual table
    con.execute("DROP TABLE residual_observations")
    con.execute("UPDATE meta SET value = 3 WHERE key = 'format_version'")
    con.commit()
    con.close()
    with open_store(path, readonly=True) as ro:  # read-only: read as it is, no residuals
        assert ro.format_version == 3
        assert ro.residual_observations("lab") == []
        assert len(ro.trials(cid)) == 1
    with open_store(path) as rw:  # opened for writing: migrated, the old trials kept
        assert rw.format_version == 4
        assert len(rw.trials(cid)) == 1
        assert rw.residual_observations("lab") == []
        rw.set_residual(cid, 0, {"cell": "lab", "object": "carton", "model_hash": None,
                                 "observation": {"kind": "point", "landing": [0.01, 0.01], "apex": None}})
    con = sqlite3.connect(path)
    assert con.execute("SELECT value FROM meta WHERE key = 'format_version'").fetchone()[0] == 4
    assert con.execute("SELECT count(*) FROM residual_observations").fetchone()[0] == 1
    con.close()


# ----------------------------------------------------------------------------------------------- the CLI


def _seed_store(tmp_path, lab, values):
    _, model = lab
    path, st, cid, planned = _store_with_trial(tmp_path, n=len(values))
    for k, v in enumerate(values):
        st.record_trial(cid, planned[k], {"outcome": "short"}, 1.0,
                        residual={"cell": "lab", "object": "carton", "model_hash": model.hash,
                                  "observation": adapt.encode({"kind": "point", "landing": [v, v],
                                                               "apex": [-0.01, -0.01], "scale_m": 1.15})})
    st.close()
    return path


def test_objects_shows_and_reset_forgets(tmp_path, lab, capsys, monkeypatch):
    monkeypatch.chdir(ROOT)
    store = _seed_store(tmp_path, lab, [-0.10, -0.12])
    assert main(["objects", "--store", str(store), "--json"]) == 0
    rows = {r["object"]: r for r in json.loads(capsys.readouterr().out)}
    assert rows["carton"]["trials"] == 2 and rows["carton"]["at_buckets"]["bucket1"]["offset_m"] < -0.05
    assert rows["carton"]["landing_offset"] == pytest.approx(rows["carton"]["at_buckets"]["bucket2"]["offset_m"]
                                                             / 1.35)
    assert rows["carton"]["apex_trials"] == 2 and rows["carton"]["apex_offset_m"] < 0
    assert rows["carton"]["landing_sd"] < rows["carton"]["landing_prior_sd"]
    assert rows["disc24"]["trials"] == 0 and rows["disc24"]["landing_offset"] == 0.0
    assert main(["objects", "--store", str(store)]) == 0
    assert "carton" in capsys.readouterr().out
    assert main(["objects", "reset", "carton", "--store", str(store)]) == 0
    assert "forgot 2 observations of carton" in capsys.readouterr().out
    assert main(["objects", "--store", str(store), "--json"]) == 0
    rows = {r["object"]: r for r in json.loads(capsys.readouterr().out)}
    assert rows["carton"]["trials"] == 0 and rows["carton"]["landing_offset"] == 0.0
    # an unknown object: one line, exit 2
    assert main(["objects", "reset", "nosuch", "--store", str(store)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "unknown object 'nosuch'" in err[0] and "OBJECT" in err[0]


def test_no_adapt_plans_as_before(tmp_path, lab, capsys, monkeypatch):
    monkeypatch.chdir(ROOT)
    store = _seed_store(tmp_path, lab, [-0.10, -0.12])
    empty = tmp_path / "none.sqlite"

    def plan(*extra):
        assert main(["plan", "--object", "carton", "--bucket", "bucket1", "--json", *extra]) == 0
        return json.loads(capsys.readouterr().out)

    plain = plan("--store", str(empty))  # no residuals: the uncorrected plan
    off = plan("--store", str(store), "--no-adapt")
    on = plan("--store", str(store))
    keys = ("alpha_i_deg", "alpha_f_deg", "arm_speed_mps", "p_success", "predicted_landing_m", "landing_sigma_m")
    assert {k: off[k] for k in keys} == {k: plain[k] for k in keys}
    assert off["adapt"]["on"] is False and "applied" not in off["adapt"]
    assert on["adapt"]["applied"] and on["adapt"]["trials"] == 2
    assert on["arm_speed_mps"] > off["arm_speed_mps"]  # 10-12 cm short: the corrected plan throws further
    assert any("online correction" in n for n in on["notes"])


# ----------------------------------------------------------------------------------------------- campaigns

CAMPAIGN = """\
name: adapt
profile: {profile}
backend: sim
trials: 3
base_seed: 28900
cells:
  - {{object: carton, bucket: bucket1, world: {{drag_coefficient: 1.8}}}}
  - {{object: disc24, bucket: bucket1}}
"""


def _campaign(tmp_path, workers, *, adapt_on=True):
    from flickctl.api import run_batch
    from flickctl.support.store import open_store

    f = tmp_path / "c.yaml"
    f.write_text(CAMPAIGN.format(profile=LAB))
    store = tmp_path / f"w{workers}-{adapt_on}.sqlite"
    rep = run_batch(f, store=store, workers=workers, fidelity="fast", adapt=None if adapt_on else False)
    with open_store(store, readonly=True) as st:
        trials = st.trials(rep["campaign_id"])
        obs = st.residual_observations("lab")
    return trials, obs


def test_campaign_corrects_in_order_whatever_the_workers(tmp_path):
    one, obs1 = _campaign(tmp_path, 1)
    two, obs2 = _campaign(tmp_path, 2)

    def key(trials):
        return [(t["trial_index"], t["result"]["outcome"], round(t["result"]["landing_x_m"] or 0.0, 9),
                 t["result"]["alpha_i_deg"], t["result"]["alpha_f_deg"], t["result"]["arm_speed_mps"])
                for t in trials]

    assert key(one) == key(two)
    assert [(o["object"], o["trial_index"], o["observation"]) for o in obs1] == \
        [(o["object"], o["trial_index"], o["observation"]) for o in obs2]
    carton = [t for t in one if t["object"] == "carton"]
    # the first throw is the uncorrected plan, the next ones are planned on what the ones before taught
    prov = [t["result"]["provenance"]["adapt"] for t in carton]
    assert [p["trials"] for p in prov] == [0, 1, 2] and all(p["on"] for p in prov)
    assert not prov[0]["applied"] and prov[1]["applied"]
    assert carton[1]["result"]["arm_speed_mps"] > carton[0]["result"]["arm_speed_mps"]  # 1.5x drag: it fell short
    assert [o["trial_index"] for o in obs1 if o["object"] == "carton"] == [0, 1, 2]
    # an interrupted campaign resumed ends as the uninterrupted one: the resume plans on the stored residuals with
    # the scoop model the campaign stored
    from flickctl.api import run_batch
    from flickctl.support.store import open_store

    f = tmp_path / "c.yaml"
    store = tmp_path / "resumed.sqlite"
    done: list = []
    rep = run_batch(f, store=store, workers=1, fidelity="fast", on_trial=done.append, stop=lambda: len(done) >= 2)
    assert rep["status"] != "finished" and len(done) == 2
    rep = run_batch(None, resume=rep["campaign_id"], store=store, workers=2, fidelity="fast")
    with open_store(store, readonly=True) as st:
        resumed = st.trials(rep["campaign_id"])
    assert key(resumed) == key(one)


def test_no_adapt_campaign_plans_every_trial_alike(tmp_path):
    trials, obs = _campaign(tmp_path, 1, adapt_on=False)
    carton = [t for t in trials if t["object"] == "carton"]
    assert len({t["result"]["arm_speed_mps"] for t in carton}) == 1
    assert all(t["result"]["provenance"]["adapt"]["on"] is False for t in carton)
    assert obs == []


def test_a_tracker_landing_replaces_the_operators_bound(tmp_path, lab):
    """import-landing's measurement of a real cell's trial: its point replaces the bound the operator's entry made,
    in the same place of the order (the store's update_landing, the same transaction)."""
    from flickctl.services.batch import _landing_residual

    lp, model = lab
    plan = make_plan(lp, "carton", bucket="bucket1", model=model)
    base = plan["adapt"]["base_landing_m"]
    path, st, cid, planned = _store_with_trial(tmp_path, n=2)
    result = {"outcome": "short", "plan": plan}
    for k in range(2):
        obs = adapt.observation(lp.profile, result, measured=False)
        st.record_trial(cid, planned[k], result, 1.0, residual={"cell": "lab", "object": "carton",
                                                                "model_hash": model.hash,
                                                                "observation": adapt.encode(obs)})
    trial = {"object": "carton", "result": result}
    fn = _landing_residual(lp, trial, {"model": {"hash": model.hash}})
    # a Tracker parabola z = a x² + b x through the rim plane at 1.02 m (13 cm short of bucket1's centre)
    a_, x_land = -1.2, 1.02
    b_ = (0.05 - a_ * x_land ** 2) / x_land
    st.update_landing(cid, 0, {"parabola": {"a": a_, "b": b_, "c": 0.0}, "outcome": "short",
                               "max_height_m": 0.55}, source="tracker:t.trk", residual=fn)
    rows = st.residual_observations("lab", "carton")
    assert [r["trial_index"] for r in rows] == [0, 1] and [r["seq"] for r in rows] == [0, 1]
    first = adapt.decode(rows[0]["observation"])
    assert first["kind"] == "point" and first["landing"][0] == pytest.approx(x_land - base, abs=1e-9)
    assert adapt.decode(rows[1]["observation"])["kind"] == "bound"
    # a trial planned without correction teaches nothing
    off = make_plan(lp, "carton", bucket="bucket1", model=model, adapt=False)
    assert _landing_residual(lp, {"object": "carton", "result": {"plan": off}}, None) is None
    st.close()


def test_a_resume_without_the_finger_model_turns_correction_off_and_says_so(tmp_path, capsys):
    import shutil

    ws = tmp_path / "ws"
    (ws / "profiles").mkdir(parents=True)
    (ws / "calibration" / "lab").mkdir(parents=True)
    shutil.copy(LAB, ws / "profiles" / "lab.yaml")
    shutil.copy(ROOT / "calibration" / "lab" / "model.json", ws / "calibration" / "lab" / "model.json")
    f = ws / "profiles" / "c.yaml"
    f.write_text(CAMPAIGN.format(profile=ws / "profiles" / "lab.yaml").replace("trials: 3", "trials: 2"))
    store = tmp_path / "s.sqlite"
    from flickctl.api import run_batch

    done: list = []
    rep = run_batch(f, store=store, fidelity="fast", on_trial=done.append, stop=lambda: len(done) >= 1)
    assert rep["finished_trials"] == 1
    (ws / "calibration" / "lab" / "model.json").unlink()
    assert main(["batch", "--resume", rep["campaign_id"], "--store", str(store), "--fidelity", "fast",
                 "--json"]) == 0
    err = capsys.readouterr().err
    assert f"online correction is off for the rest of campaign {rep['campaign_id']}: the finger model it was " \
           "planned with is gone" in err
    from flickctl.support.store import open_store

    with open_store(store, readonly=True) as st:
        trials = st.trials(rep["campaign_id"])
    assert len(trials) == 4
    # the rest ran with the stored cell plan of the carton's cell (the first trial's, uncorrected)
    carton = [t["result"] for t in trials if t["object"] == "carton"]
    assert carton[0]["arm_speed_mps"] == carton[1]["arm_speed_mps"]
