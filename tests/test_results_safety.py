"""No silent rewrite of a result: import-landing refuses simulated trials and (without --replace) trials measured
before, keeps every earlier version of a result, and the report counts the trials measured by hand; calibrate train
refuses to overwrite a model file unless told to; a store of format 1 is migrated (or read as it is, read-only)."""

from __future__ import annotations

import json
import shutil
import sqlite3
from pathlib import Path

import numpy as np
import pytest

from flickctl.api import campaign_snapshot, run_batch
from flickctl.cli import main
from flickctl.services.campaign import cell_plans, load_campaign, planned_trials
from flickctl.support.store import FORMAT_VERSION, StoreError, open_store

ROOT = Path(__file__).resolve().parents[1]
LAB = ROOT / "profiles" / "lab.yaml"

CELLS = """\
cells:
  - {object: disc24, alpha_i: 30 deg, alpha_f: -5 deg, arm_speed: 0.75 m/s}
"""


def cli(capsys, *args):
    code = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


def flight_table(path: Path, height: float, landing: float) -> Path:
    """An exported Tracker table of a flight with this apex that comes down at ``landing`` [m]."""
    from flickctl.domain.ballistics import parabola_from_height_range

    par = parabola_from_height_range(height, landing)
    xs = np.linspace(0.05, landing - 0.05, 40)
    path.write_text("mass_A\nt\tx\ty\n" + "".join(f"{i * 0.01:.3f}\t{x:.5f}\t{float(par.z(x)):.5f}\n"
                                                 for i, x in enumerate(xs)))
    return path


def stored_campaign(tmp_path: Path, store: Path, backend_lines: str, trials: int = 2) -> str:
    """A campaign stored the way run_batch stores one, with trials recorded as the given backend records them
    (here written directly: no real cell to throw on). A real cell's outcome is the operator's answer."""
    camp_file = tmp_path / "cell.yaml"
    camp_file.write_text(f"name: real\nprofile: {LAB}\n{backend_lines}\ntrials: {trials}\nbase_seed: 5\n" + CELLS)
    camp, lp, text = load_campaign(camp_file)
    plans = cell_plans(camp, lp)
    with open_store(store) as st:
        cid = st.create_campaign(name=camp.name, campaign_file=str(camp_file), campaign_yaml=text,
                                 profile_path=str(lp.path), profile_hash=lp.hash, model_hash=None,
                                 code_version="test", backend=camp.backend, base_seed=camp.base_seed,
                                 planned=planned_trials(camp), snapshot=campaign_snapshot(camp, lp, None, plans))
        for p in planned_trials(camp):
            result = {"object": p["object"], "outcome": "short", "scooped": True, "bucket": None,
                      "max_height_m": None, "landing_x_m": None, "range_m": None, "seed": p["seed"],
                      "provenance": {"backend": "hardware", "profile_hash": lp.hash, "seed": p["seed"]}}
            st.record_trial(cid, p, result, 10.0)
    return cid


def stored_result(store: Path, cid: str, idx: int) -> dict:
    with open_store(store, readonly=True) as st:
        return next(t["result"] for t in st.trials(cid) if t["trial_index"] == idx)


def test_import_landing_refuses_a_simulated_trial(capsys, tmp_path):
    camp = tmp_path / "sim.yaml"
    camp.write_text(f"name: sim\nprofile: {LAB}\nbackend: sim\ntrials: 1\nbase_seed: 5\n" + CELLS)
    store = tmp_path / "s.sqlite"
    cid = run_batch(camp, store=store)["campaign_id"]
    before = stored_result(store, cid, 0)
    flight = flight_table(tmp_path / "flight.txt", 0.6, 1.15)
    code, out, err = cli(capsys, "import-landing", cid, 0, flight, "--store", store)
    assert code == 2 and "was simulated (the pybullet plant measured its flight)" in err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    code, out, err = cli(capsys, "import-landing", cid, 0, flight, "--store", store, "--replace")
    assert code == 2 and "was simulated" in err  # --replace does not make a simulated trial measurable
    assert stored_result(store, cid, 0) == before
    with open_store(store, readonly=True) as st:
        assert st.measurements(cid) == []


def test_import_landing_refuses_a_trial_of_the_emulated_cell(capsys, tmp_path):
    store = tmp_path / "s.sqlite"
    emulated = f"backend: hardware\nemulate: true\nhardware: {ROOT / 'hardware' / 'cell.yaml'}"
    cid = stored_campaign(tmp_path, store, emulated)
    code, _, err = cli(capsys, "import-landing", cid, 0, flight_table(tmp_path / "f.txt", 0.6, 1.15), "--store", store)
    assert code == 2 and "was simulated (the emulated cell measured its flight)" in err


def test_replacing_a_measurement_keeps_the_history_and_the_report_counts_hand_measured_trials(capsys, tmp_path):
    store = tmp_path / "s.sqlite"
    cid = stored_campaign(tmp_path, store, "backend: hardware")
    as_run = stored_result(store, cid, 0)
    first = flight_table(tmp_path / "first.txt", 0.6, 1.15)  # in bucket1
    second = flight_table(tmp_path / "second.txt", 0.6, 1.35)  # in bucket2

    code, out, err = cli(capsys, "import-landing", cid, 0, first, "--store", store, "--json")
    assert code == 0, err
    res = json.loads(out)
    assert res["outcome"] == "in_bucket" and res["bucket"] == "bucket1"
    assert res["landing_x_m"] == pytest.approx(1.15, abs=1e-3) and res["landing_source"] == "tracker:first.txt"

    code, out, err = cli(capsys, "import-landing", cid, 0, second, "--store", store)
    assert code == 2 and "was measured already (tracker:first.txt" in err and "give --replace" in err
    assert stored_result(store, cid, 0)["landing_source"] == "tracker:first.txt"

    code, out, err = cli(capsys, "import-landing", cid, 0, second, "--store", store, "--replace", "--json")
    assert code == 0, err
    assert json.loads(out)["bucket"] == "bucket2"
    with open_store(store, readonly=True) as st:
        history = st.measurements(cid, 0)
    assert [h["source"] for h in history] == ["run", "tracker:first.txt", "tracker:second.txt"]
    assert history[0]["result"] == as_run  # the result as the run recorded it
    assert history[1]["result"]["bucket"] == "bucket1" and history[2]["result"] == stored_result(store, cid, 0)

    code, out, err = cli(capsys, "report", cid, "--store", store, "--format", "json")
    assert code == 0, err
    assert json.loads(out)["measured_by_hand"] == {"trials": 2, "tracker": 1, "operator": 1, "of": 2}
    code, out, err = cli(capsys, "report", cid, "--store", store, "--format", "markdown")
    assert code == 0, err
    assert "measured by hand: 2 of 2 trials (1 imported from Tracker, 1 entered by the operator)" in out


def test_a_simulated_campaign_reports_nothing_measured_by_hand(capsys, tmp_path):
    camp = tmp_path / "sim.yaml"
    camp.write_text(f"name: sim\nprofile: {LAB}\nbackend: sim\ntrials: 1\nbase_seed: 5\n" + CELLS)
    rep = run_batch(camp, store=tmp_path / "s.sqlite")
    assert rep["measured_by_hand"] == {"trials": 0, "tracker": 0, "operator": 0, "of": 1}
    code, out, _ = cli(capsys, "report", rep["campaign_id"], "--store", tmp_path / "s.sqlite", "--format", "markdown")
    assert code == 0 and "measured by hand" not in out


def make_format_1(path: Path) -> None:
    """Turn a new store into what a flickctl of store format 1 wrote (no history, no snapshots)."""
    con = sqlite3.connect(path)
    con.execute("DROP TABLE measurements")
    con.execute("DROP TABLE campaign_snapshots")
    con.execute("UPDATE meta SET value = 1 WHERE key = 'format_version'")
    con.commit()
    con.close()


def test_a_format_1_store_is_migrated_and_its_imported_landings_count_as_measured(tmp_path):
    path = tmp_path / "old.sqlite"
    planned = [{"trial_index": 0, "cell_index": 0, "object": "disc24", "target": {}, "seed": 1}]
    with open_store(path) as st:
        cid = st.create_campaign(name="old", campaign_file=None, campaign_yaml="name: old\n", profile_path=None,
                                 profile_hash=None, model_hash=None, code_version=None, backend="hardware",
                                 base_seed=1, planned=planned)
        # a landing a format-1 flickctl imported: merged into the result, no history
        st.record_trial(cid, planned[0], {"outcome": "long", "landing_source": "tracker:old.trk"}, 1.0)
    make_format_1(path)
    with open_store(path, readonly=True) as st:  # read-only: read as it is
        assert st.format_version == 1 and st.snapshot(cid) is None and st.measurements(cid) == []
    con = sqlite3.connect(path)
    assert con.execute("SELECT value FROM meta").fetchone()[0] == 1
    con.close()
    with open_store(path) as st:
        assert st.format_version == FORMAT_VERSION == 4  # formats 3 (plan runs, owners) and 4 (residuals) came after
        assert st.snapshot(cid) is None and st.measurements(cid) == []
        with pytest.raises(StoreError) as ei:
            st.update_landing(cid, 0, {"outcome": "short"}, source="tracker:new.trk")
        assert "was measured already (tracker:old.trk" in ei.value.reason
        st.update_landing(cid, 0, {"outcome": "short"}, source="tracker:new.trk", replace=True)
        assert [h["source"] for h in st.measurements(cid, 0)] == ["tracker:old.trk", "tracker:new.trk"]
        assert st.measurements(cid, 0)[0]["result"]["outcome"] == "long"


@pytest.fixture
def workspace(tmp_path):
    ws = tmp_path / "ws"
    (ws / "profiles").mkdir(parents=True)
    (ws / "calibration" / "lab").mkdir(parents=True)
    shutil.copy(LAB, ws / "profiles" / "lab.yaml")
    shutil.copy(ROOT / "calibration" / "lab" / "model.json", ws / "calibration" / "lab" / "model.json")
    return ws


def test_train_refuses_to_overwrite_a_model_and_names_the_profile_that_uses_it(capsys, workspace, monkeypatch):
    import flickctl.services.calibration.training as model_module

    def no_training(*a, **k):
        raise AssertionError("training started")

    profile = workspace / "profiles" / "lab.yaml"
    model = workspace / "calibration" / "lab" / "model.json"
    data = ROOT / "calibration" / "lab" / "flicks.csv"
    before = model.read_bytes()
    with monkeypatch.context() as m:
        m.setattr(model_module, "train", no_training)
        code, _, err = cli(capsys, "calibrate", "train", "--profile", profile, "--data", data)
        assert code == 2, err
        assert "a finger model exists here" in err and str(model) in err
        assert f"profile {profile} points at it: planner.model = ../calibration/lab/model.json" in err
        assert "--force" in err and len(err.strip().splitlines()) == 1
        other = workspace / "other.json"
        other.write_text("{}")
        code, _, err = cli(capsys, "calibrate", "train", "--profile", profile, "--data", data, "--out", other)
        assert code == 2 and "a finger model exists here" in err and "points at" in err and str(other) in err
    assert model.read_bytes() == before
    new = workspace / "new.json"
    code, out, err = cli(capsys, "calibrate", "train", "--profile", profile, "--data", data, "--out", new,
                         "--epochs", "2", "--json")
    assert code == 0, err and new.is_file()
    code, out, err = cli(capsys, "calibrate", "train", "--profile", profile, "--data", data, "--epochs", "2",
                         "--force", "--json")
    assert code == 0, err
    assert json.loads(out)["model"] == str(model) and model.read_bytes() != before
