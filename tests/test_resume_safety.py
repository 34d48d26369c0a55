"""Resume is safe: a campaign stores what it was planned with (its YAML, the resolved profile with the calibrated
masses, the profile's and the model's hashes, the cell plans) and a resume runs from that alone.

Every campaign here runs in a copy of the workspace (profile, finger model, a mass calibration file), so the test can
move, edit or delete the files. Two cells of two trials; a run is "interrupted" after its first trial through
run_batch's ``stop`` poll (the path Ctrl-C takes), and the store then holds exactly what a stopped run leaves.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from flickctl.api import profile_from_snapshot, profile_snapshot, run_batch
from flickctl.cli import main
from flickctl.domain.profile import load_profile
from flickctl.support.store import open_store

ROOT = Path(__file__).resolve().parents[1]

CAMPAIGN = """\
name: small
profile: ../lab.yaml
backend: sim
trials: 2
base_seed: 77
paper_table: table2
adapt: false
cells:
  - {object: disc14, bucket: bucket1}
  - {object: disc24, alpha_i: 20 deg, alpha_f: -10 deg, arm_speed: 0.5 m/s}
"""
# adapt: false: these campaigns resume from the stored cell plans alone; online correction (issue 17) plans each trial
# again with the finger model, which these tests move, edit or delete (its resume: tests/test_adapt17.py)
KEEP = ("outcome", "bucket", "landing_x_m", "max_height_m", "range_m", "seed", "alpha_i_deg", "alpha_f_deg")


def workspace(base: Path, name: str = "ws") -> Path:
    """profiles/lab.yaml, calibration/lab/model.json and masses.yaml (disc14 weighed at 15 g, the catalog says 14 g:
    the planner and the simulated world then differ, which the snapshot must keep apart), and the campaign."""
    ws = base / name
    (ws / "profiles" / "campaigns").mkdir(parents=True)
    (ws / "calibration" / "lab").mkdir(parents=True)
    shutil.copy(ROOT / "profiles" / "lab.yaml", ws / "profiles" / "lab.yaml")
    shutil.copy(ROOT / "calibration" / "lab" / "model.json", ws / "calibration" / "lab" / "model.json")
    (ws / "calibration" / "lab" / "masses.yaml").write_text("masses:\n  disc14: {mass: 15 g}\n")
    (ws / "profiles" / "campaigns" / "c.yaml").write_text(CAMPAIGN)
    return ws


def campaign_file(ws: Path) -> Path:
    return ws / "profiles" / "campaigns" / "c.yaml"


def stopped_after_one(ws: Path, store: Path) -> str:
    done: list = []
    rep = run_batch(campaign_file(ws), store=store, on_trial=done.append, stop=lambda: len(done) >= 1)
    assert rep["finished_trials"] == 1 and rep["status"] == "interrupted", rep
    return rep["campaign_id"]


def outcomes(store: Path, cid: str) -> dict:
    with open_store(store, readonly=True) as st:
        return {t["trial_index"]: {k: t["result"][k] for k in KEEP} for t in st.trials(cid)}


def cli(capsys, *args):
    code = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


def edit_profile_and_model(ws: Path, *, contact: bool = True) -> None:
    """A new weighed mass (the planner plans other angles for disc14), a model file with the same weights but other
    bytes (its hash changes), and with ``contact`` a contact change the plant feels (so a resume that read the disk
    would throw differently; the model, trained for the old profile, then no longer fits it)."""
    if contact:
        lab = ws / "profiles" / "lab.yaml"
        text = lab.read_text()
        assert "finger_friction: 0.3 " in text
        lab.write_text(text.replace("finger_friction: 0.3 ", "finger_friction: 0.45 "))
    (ws / "calibration" / "lab" / "masses.yaml").write_text("masses:\n  disc14: {mass: 17 g}\n")
    model = ws / "calibration" / "lab" / "model.json"
    model.write_text(json.dumps(json.loads(model.read_text()), indent=1))


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The same campaign, uninterrupted, in a workspace of its own."""
    base = tmp_path_factory.mktemp("uninterrupted")
    ws = workspace(base)
    rep = run_batch(campaign_file(ws), store=base / "ref.sqlite")
    assert rep["finished_trials"] == 4
    return outcomes(base / "ref.sqlite", rep["campaign_id"])


def test_the_snapshot_rebuilds_the_loaded_profile(tmp_path):
    ws = workspace(tmp_path)
    lp = load_profile(ws / "profiles" / "lab.yaml")
    assert lp.calibrated_masses == {"disc14": pytest.approx(0.015)}
    back = profile_from_snapshot(json.loads(json.dumps(profile_snapshot(lp))))
    assert back.profile == lp.profile and back.world == lp.world and back.hash == lp.hash
    assert back.world.objects["disc14"].mass == pytest.approx(0.014)  # the simulated truth: the catalog's mass
    assert back.profile.objects["disc14"].mass == pytest.approx(0.015)  # what the planner believes
    assert back.model_key == lp.model_key and back.path == lp.path and back.masses_file == lp.masses_file


def test_resume_with_the_campaign_file_and_the_workspace_deleted_finishes(capsys, tmp_path, reference):
    ws = workspace(tmp_path)
    store = tmp_path / "s.sqlite"
    cid = stopped_after_one(ws, store)
    shutil.rmtree(ws)  # the campaign file, its relative profile, the model and the masses: all gone
    code, out, err = cli(capsys, "batch", "--resume", cid, "--store", store, "--json")
    assert code == 0, err
    rep = json.loads(out)
    assert rep["finished_trials"] == 4 and rep["status"] == "finished"
    assert outcomes(store, cid) == reference
    notes = [line for line in err.splitlines() if line.startswith("note:")]
    assert len(notes) == 1, err
    assert f"the campaign file {campaign_file(ws).resolve()} is gone" in notes[0]
    assert f"the finger model {(ws / 'calibration' / 'lab' / 'model.json').resolve()} is gone" in notes[0]
    assert notes[0].endswith("resuming with the stored snapshot (--replan starts a new campaign from the current "
                             "files)")


def test_resume_after_a_profile_edit_uses_the_snapshot_and_says_so(capsys, tmp_path, reference):
    ws = workspace(tmp_path)
    store = tmp_path / "s.sqlite"
    cid = stopped_after_one(ws, store)
    edit_profile_and_model(ws)
    code, out, err = cli(capsys, "batch", "--resume", cid, "--store", store, "--json")
    assert code == 0, err
    assert outcomes(store, cid) == reference
    notes = [line for line in err.splitlines() if line.startswith("note:")]
    assert len(notes) == 1, err
    assert f"the profile {(ws / 'profiles' / 'lab.yaml').resolve()} changed (hash " in notes[0]
    assert f"the finger model {(ws / 'calibration' / 'lab' / 'model.json').resolve()} changed (hash " in notes[0]
    assert "the campaign file" not in notes[0]  # it did not change
    assert notes[0].endswith("resuming with the stored snapshot (--replan starts a new campaign from the current "
                             "files)")


def test_replan_starts_a_new_campaign_from_the_current_files(capsys, tmp_path, reference):
    ws = workspace(tmp_path)
    store = tmp_path / "s.sqlite"
    cid = stopped_after_one(ws, store)
    edit_profile_and_model(ws, contact=False)  # the model still fits the profile: replanning can use it
    code, out, err = cli(capsys, "batch", "--resume", cid, "--replan", "--store", store, "--json")
    assert code == 0, err
    rep = json.loads(out)
    new = rep["campaign_id"]
    assert new != cid and rep["finished_trials"] == 4 and rep["planned_trials"] == 4
    assert f"planned again from the current files as the new campaign {new}" in err
    with open_store(store, readonly=True) as st:
        old = st.campaign(cid)
        assert old["finished_trials"] == 1 and old["status"] == "interrupted"  # left as it was
        assert st.campaign(new)["profile_hash"] == load_profile(ws / "profiles" / "lab.yaml").hash
        assert st.campaign(new)["profile_hash"] != old["profile_hash"]
        assert st.snapshot(new)["replanned_from"] == cid
    # the new mass changes disc14's plan: the replanned campaign throws differently from the stored plan
    assert outcomes(store, new) != reference


def test_replan_without_resume_and_without_a_campaign_file_are_refused(capsys, tmp_path):
    ws = workspace(tmp_path)
    store = tmp_path / "s.sqlite"
    code, _, err = cli(capsys, "batch", campaign_file(ws), "--replan", "--store", store)
    assert code == 2 and "--replan goes with --resume" in err
    assert not store.exists()
    cid = stopped_after_one(ws, store)
    campaign_file(ws).unlink()
    code, _, err = cli(capsys, "batch", "--resume", cid, "--replan", "--store", store)
    assert code == 2 and "its campaign file is gone" in err and "Traceback" not in err
    with open_store(store, readonly=True) as st:
        assert len(st.campaigns()) == 1
