"""The pieces the online correction (issue 17) shares with the planner and the store, each kept in one place
(tidy20): the residual's reference is the planner's own uncorrected forward model, the residual state is assembled by
one function, a resume reads its snapshot and its model once, and a residual observation is one upsert."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from flickctl.domain.profile import load_profile
from flickctl.domain.residual import Correction
from flickctl.services.planning import adapt
from flickctl.services.planning.odds import ForwardModel, launch_offsets, odds_models
from flickctl.services.planning.service import load_model

ROOT = Path(__file__).resolve().parents[1]
LAB = ROOT / "profiles" / "lab.yaml"
#: (object, bucket, α_i°, α_f°, arm speed m/s): an object without throws of its own (disc14: no bar residual) and
#: three with them (the carton, nut27, pcb2), at commands inside the lab's box and at both buckets
COMMANDS = [("disc14", "bucket1", 22.0, -6.0, 0.8), ("carton", "bucket1", 30.0, -10.0, 1.1),
            ("nut27", "bucket2", 38.0, -10.0, 0.5), ("pcb2", "bucket2", 26.0, -8.0, 1.0)]


@pytest.fixture(scope="module")
def lab():
    lp = load_profile(LAB)
    model = load_model(lp, required=True)
    tumble, scoop = odds_models(lp, model=model, store=None)
    return lp, model, tumble, scoop, launch_offsets(lp)


def _fm(lab, obj, bucket, correction=None):
    lp, model, tumble, scoop, launch = lab
    return ForwardModel(lp.profile, obj, model.flights, tumble=tumble, scoop=scoop, launch=launch,
                        correction=correction).for_bucket(bucket)


def _evaluate(lab, fm, ai, af, v):
    return fm.evaluate(np.radians([ai]), np.radians([af]), np.array([v]),
                       np.array([lab[0].profile.arm.approach_speed]))


def _base(lab, obj, bucket, ai, af, v):
    lp, model, tumble, _, launch = lab
    return adapt.base_prediction(lp.profile, obj, bucket, model, tumble, launch, ai, af, v)


@pytest.mark.parametrize("obj,bucket,ai,af,v", COMMANDS)
def test_the_residuals_reference_is_the_planners_uncorrected_landing(lab, obj, bucket, ai, af, v):
    base_land, _ = _base(lab, obj, bucket, ai, af, v)
    # the planner's odds and its centring, uncorrected: the landing the residual is measured against
    assert float(_evaluate(lab, _fm(lab, obj, bucket), ai, af, v).landing[0]) == pytest.approx(base_land, rel=1e-12)
    fm = _fm(lab, obj, bucket)
    assert float(fm._landing(np.radians([ai]), np.radians([af]), np.array([v]))[0]) == pytest.approx(base_land,
                                                                                                     rel=1e-12)
    # corrected: the planner scales that same landing by the residual's mean (what the update assumes)
    corr = Correction(landing_rel=0.03, landing_var=1e-4, apex_mean=0.004, apex_var=1e-6)
    fm_c = _fm(lab, obj, bucket, corr)
    assert float(_evaluate(lab, fm_c, ai, af, v).landing[0]) == pytest.approx(base_land * 1.03, rel=1e-12)
    assert float(fm_c._landing(np.radians([ai]), np.radians([af]), np.array([v]))[0]) == pytest.approx(
        base_land * 1.03, rel=1e-12)


@pytest.mark.parametrize("obj,bucket,ai,af,v", [c for c in COMMANDS if c[0] != "disc14"])
def test_the_bar_residual_moves_the_reference_and_the_bar_odds_alike(lab, monkeypatch, obj, bucket, ai, af, v):
    """The object's measured bar-height residual, held within its range, is one piece: moved by 5 mm, the apex the
    residual is measured against and the planner's stated bar clearance both move by 5 mm."""
    before_apex = _base(lab, obj, bucket, ai, af, v)[1]
    before_clear = float(_evaluate(lab, _fm(lab, obj, bucket), ai, af, v).clearance[0])
    held = ForwardModel._held
    monkeypatch.setattr(ForwardModel, "_held", staticmethod(lambda r, a, f, s: held(r, a, f, s) + 0.005))
    monkeypatch.setattr(adapt, "_CACHE", {})  # base_prediction caches per command
    assert _base(lab, obj, bucket, ai, af, v)[1] == pytest.approx(before_apex + 0.005, abs=1e-12)
    after_clear = float(_evaluate(lab, _fm(lab, obj, bucket), ai, af, v).clearance[0])
    assert after_clear - before_clear == pytest.approx(0.005, abs=2e-4)


def test_without_throws_of_its_own_the_apex_is_the_paths_highest_point(lab):
    obj, bucket, ai, af, v = COMMANDS[0]
    fm = _fm(lab, obj, bucket)
    assert fm._height_at_bar() is None
    z = fm.base_path(np.radians([ai]), np.radians([af]), np.array([v]))[6]
    assert _base(lab, obj, bucket, ai, af, v)[1] == float(z.max())


def test_one_assembly_of_the_residual_state(lab, tmp_path):
    """A plan, a campaign's trial and ``flickctl objects`` take an object's prior from one place: the calibration
    spread with the object's launch-offset uncertainty over the cell's mean bucket distance."""
    lp, model, _, _, launch = lab
    base_sd, _ = adapt.prior_sds(model)
    d = adapt.mean_distance(lp.profile)
    with_offset = [n for n in lp.profile.objects if launch.get(n) is not None]
    without = [n for n in lp.profile.objects if launch.get(n) is None]
    assert with_offset and without
    listed = {o["object"]: o for o in adapt.list_objects(lp, store=tmp_path / "none.sqlite")}
    for name in (with_offset[0], without[0]):
        off = launch.get(name)
        want = float(np.hypot(base_sd, 0.0 if off is None else off[1] / d))
        st = adapt.object_state(lp, name, [], model, launch)
        assert st.prior_landing.sd == pytest.approx(want, rel=1e-12)
        assert listed[name]["landing_prior_sd"] == pytest.approx(want, rel=1e-12)
        loaded = adapt.load_state(tmp_path / "none.sqlite", lp, name, model, launch)
        assert loaded.prior_landing.sd == st.prior_landing.sd
    assert adapt.object_state(lp, with_offset[0], [], model, None).prior_landing.sd == pytest.approx(base_sd)


CAMPAIGN = """\
name: tidy20
profile: {profile}
backend: sim
trials: 2
base_seed: 28900
cells:
  - {{object: carton, bucket: bucket1, world: {{drag_coefficient: 1.8}}}}
"""


def test_a_resume_reads_its_snapshot_and_its_model_once(tmp_path, monkeypatch):
    """A resumed campaign with online correction reads the stored snapshot once for the run (and once more for its
    report) and the finger model once, and plans with them: its trials are the uninterrupted campaign's."""
    from flickctl.api import run_batch
    from flickctl.services.calibration.model import LearnedFingerModel
    from flickctl.support.store import TrialStore, open_store

    f = tmp_path / "c.yaml"
    f.write_text(CAMPAIGN.format(profile=LAB))
    whole = run_batch(f, store=tmp_path / "whole.sqlite", fidelity="fast")
    store = tmp_path / "s.sqlite"
    done: list = []
    rep = run_batch(f, store=store, fidelity="fast", on_trial=done.append, stop=lambda: len(done) >= 1)
    assert rep["finished_trials"] == 1
    reads = {"snapshot": 0, "model": 0}
    snapshot, load = TrialStore.snapshot, LearnedFingerModel.load.__func__

    def counted_snapshot(self, cid):
        reads["snapshot"] += 1
        return snapshot(self, cid)

    def counted_load(cls, *a, **k):
        reads["model"] += 1
        return load(cls, *a, **k)

    monkeypatch.setattr(TrialStore, "snapshot", counted_snapshot)
    monkeypatch.setattr(LearnedFingerModel, "load", classmethod(counted_load))
    rep = run_batch(None, resume=rep["campaign_id"], store=store, fidelity="fast")
    assert rep["status"] == "finished"
    assert reads == {"snapshot": 2, "model": 1}

    def key(path, cid):
        with open_store(path, readonly=True) as st:
            return [(t["trial_index"], t["result"]["outcome"], t["result"]["arm_speed_mps"],
                     t["result"]["provenance"]["adapt"]["trials"]) for t in st.trials(cid)]

    assert key(store, rep["campaign_id"]) == key(tmp_path / "whole.sqlite", whole["campaign_id"])


def test_a_residual_observation_is_one_upsert_in_its_place(tmp_path):
    """A trial's observation goes last in its object's order; recorded again (a measurement imported later), it
    takes the new observation and model hash in the place it had; another object has an order of its own."""
    import sqlite3

    from flickctl.support.store import open_store

    path = tmp_path / "s.sqlite"
    st = open_store(path)
    planned = [{"trial_index": k, "cell_index": 0, "object": "carton", "target": {"bucket": "bucket1"}, "seed": k}
               for k in range(4)]
    cid = st.create_campaign(name="t", campaign_file=None, campaign_yaml=None, profile_path=None, profile_hash=None,
                             model_hash=None, code_version=None, backend="sim", base_seed=0, planned=planned)

    def row(obj, x, h="m1"):
        return {"cell": "lab", "object": obj, "model_hash": h,
                "observation": {"kind": "point", "landing": [x, x], "apex": None, "scale_m": 1.15}}

    for k, obj in enumerate(("carton", "carton", "nut27", "carton")):
        assert st.record_trial(cid, planned[k], {"outcome": "short"}, 1.0, residual=row(obj, -0.01 * k))
    st.set_residual(cid, 1, row("carton", 0.02, "m2"))
    st.close()
    with sqlite3.connect(path) as db:
        got = db.execute("SELECT object, trial_index, seq, model_hash, observation FROM residual_observations"
                         " ORDER BY object, seq").fetchall()
    assert [g[:4] for g in got] == [("carton", 0, 0, "m1"), ("carton", 1, 1, "m2"), ("carton", 3, 2, "m1"),
                                    ("nut27", 2, 0, "m1")]
    assert '"landing": [0.02, 0.02]' in got[1][4] and '"landing": [-0.03, -0.03]' in got[2][4]


def test_a_failed_migration_leaves_the_store_as_it_was(tmp_path, monkeypatch):
    """The schema statements run inside the migration's one transaction: a step that fails after the new tables
    were made rolls them back with it (sqlite3's executescript would have committed them)."""
    import sqlite3

    from flickctl.support import store as store_mod

    path = tmp_path / "s.sqlite"
    store_mod.open_store(path).close()
    with sqlite3.connect(path) as db:  # back to format 3: without the residual observations
        db.execute("DROP TABLE residual_observations")
        db.execute("UPDATE meta SET value = 3 WHERE key = 'format_version'")
    db.close()

    real = store_mod._run_ddl

    def then_fail(conn, *scripts):  # the step's tables made, then the disk fails before the commit
        real(conn, *scripts)
        raise sqlite3.OperationalError("disk I/O error")

    monkeypatch.setattr(store_mod, "_run_ddl", then_fail)
    with pytest.raises(store_mod.StoreError, match="disk I/O error"):
        store_mod.open_store(path)
    with sqlite3.connect(path) as db:
        tables = {r[0] for r in db.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
        version = db.execute("SELECT value FROM meta WHERE key = 'format_version'").fetchone()[0]
    db.close()
    assert "residual_observations" not in tables and int(version) == 3

