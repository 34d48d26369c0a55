"""Issue 13's remainder (branch layers2): profile fields nothing read are gone with a "removed field" error, the
shipped finger model still fits, and a campaign stored before the removal still resumes."""

from __future__ import annotations

import copy
import json
import shutil
from pathlib import Path

import pytest

from flickctl.cli import main
from flickctl.domain.profile import REMOVED_FIELDS, load_profile, parse_profile
from flickctl.errors import ProfileError
from flickctl.services.calibration.model import LearnedFingerModel
from flickctl.support.yamlfile import plain, read_yaml

ROOT = Path(__file__).resolve().parents[1]
LAB = ROOT / "profiles" / "lab.yaml"
CAL = ROOT / "calibration" / "lab"

#: each removed field with a value the lab's profile had (or would have had) for it
OLD_VALUES = {("cell", "table_height"): "75 cm", ("finger", "geometry", "crank"): "35 mm",
              ("finger", "geometry", "wall_angle"): "90 deg", ("contact", "corner_friction"): 1.3}


@pytest.fixture
def ws(tmp_path_factory, monkeypatch) -> Path:
    """A copy of the shipped cell as the current folder; its path carries no word the tests match on."""
    root = tmp_path_factory.mktemp("w")
    shutil.copytree(ROOT / "profiles", root / "profiles")
    shutil.copytree(CAL, root / "calibration" / "lab")
    monkeypatch.chdir(root)
    monkeypatch.delenv("FLICKCTL_PROFILE", raising=False)
    return root


def with_field(data: dict, path: tuple[str, ...], value) -> dict:
    d = copy.deepcopy(data)
    node = d
    for key in path[:-1]:
        node = node.setdefault(key, {})
    node[path[-1]] = value
    return d


def test_the_removed_fields_are_the_four_nothing_read():
    assert set(REMOVED_FIELDS) == set(OLD_VALUES)


@pytest.mark.parametrize("path", sorted(OLD_VALUES), ids=".".join)
def test_a_profile_with_a_removed_field_is_refused_in_one_line_naming_file_field_and_why(ws, capsys, path):
    lab = plain(read_yaml(ws / "profiles" / "lab.yaml"))
    p = ws / "profiles" / "old.yaml"
    p.write_text(json.dumps(with_field(lab, path, OLD_VALUES[path])))  # JSON is YAML
    code = main(["profile", "validate", str(p)])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and "Traceback" not in err, err
    field = ".".join(path)
    assert f"{p}: {field}: removed field: " in err
    assert err.endswith(REMOVED_FIELDS[path])
    with pytest.raises(ProfileError) as ei:
        load_profile(p)
    assert ei.value.field == field and ei.value.reason == f"removed field: {REMOVED_FIELDS[path]}"


def test_each_reason_says_what_to_do():
    for path, why in REMOVED_FIELDS.items():
        assert why.endswith("delete it"), path
    assert "contact.finger_friction" in REMOVED_FIELDS[("contact", "corner_friction")]
    assert "finger.geometry.distal" in REMOVED_FIELDS[("finger", "geometry", "crank")]


def test_no_shipped_profile_or_fixture_has_a_removed_field():
    files = sorted(ROOT.glob("profiles/**/*.yaml")) + sorted(ROOT.glob("tests/fixtures/**/*.yaml"))
    assert LAB in files
    for f in files:
        data = plain(read_yaml(f))
        if isinstance(data, dict) and "cell" in data and "objects" in data:  # a profile, not a campaign
            parse_profile(data, str(f))


def test_the_shipped_model_keyed_with_crank_and_wall_angle_still_fits():
    model = LearnedFingerModel.load(CAL / "model.json")
    recorded = model.flick_key["fields"]
    assert recorded["finger.geometry.crank"] == 0.035 and recorded["finger.geometry.wall_angle"] > 1.57
    assert model.fit(load_profile(LAB).profile) == []


def test_a_recorded_removed_field_of_any_value_is_not_a_difference_but_a_kept_one_is(ws):
    """The removed fields were never read, so whatever value a model recorded for them it fits; a field still in
    the key (the control) must still differ."""
    from flickctl.domain.profile import fields_hash

    mf = ws / "calibration" / "lab" / "model.json"
    payload = json.loads(mf.read_text())
    fields = payload["flick_key"]["fields"]
    fields["finger.geometry.crank"], fields["finger.geometry.wall_angle"] = 0.02, 1.0
    payload["flick_key"]["hash"] = fields_hash(fields)
    mf.write_text(json.dumps(payload))
    prof = load_profile(ws / "profiles" / "lab.yaml").profile
    m = LearnedFingerModel(payload, file_hash="x", path=str(mf))
    assert m.fit(prof) == []
    fields["finger.torque_limit"] = 0.5
    payload["flick_key"]["hash"] = fields_hash(fields)
    m = LearnedFingerModel(payload, file_hash="x", path=str(mf))
    assert m.fit(prof) == [("finger.torque_limit", 0.5, 0.475)]


def test_a_snapshot_stored_before_the_removal_resumes_with_the_same_profile():
    from flickctl.services.batch import profile_from_snapshot, profile_snapshot

    lp = load_profile(LAB)
    snap = profile_snapshot(lp)
    old = copy.deepcopy(snap)
    old["profile"] = with_field(old["profile"], ("cell", "table_height"), 0.75)
    old["profile"]["finger"]["geometry"].update(crank=0.035, wall_angle=1.5707963267948966)
    old["profile"]["contact"]["corner_friction"] = None
    back = profile_from_snapshot(old, campaign_id="c1")
    assert back.profile == lp.profile and back.hash == lp.hash


# ------------------------------------------------------------------ the store: one versioned upgrade path (item 2)

OLD_CAMPAIGNS = """CREATE TABLE campaigns (
    campaign_id TEXT PRIMARY KEY, name TEXT NOT NULL, campaign_file TEXT, campaign_yaml TEXT, campaign_hash TEXT,
    profile_path TEXT, profile_hash TEXT, model_hash TEXT, code_version TEXT, backend TEXT, base_seed INTEGER,
    status TEXT NOT NULL CHECK (status IN ('running', 'finished', 'interrupted')), planned_trials INTEGER NOT NULL,
    created_at TEXT NOT NULL, finished_at TEXT)"""


def format_2_store_before_the_failed_status(path: Path) -> None:
    """What the format-2 flickctl (measurements and snapshots, made beside the 'failed' status) wrote: format 2's
    tables, a campaigns table without 'failed' or error, one campaign with one trial."""
    import sqlite3

    from flickctl.support.store import _SCHEMA, _SCHEMA_V3

    con = sqlite3.connect(path)
    for stmt in _SCHEMA.split(";"):
        if not stmt.strip() or stmt.strip() in (s.strip() for s in _SCHEMA_V3.split(";")):
            continue  # no format-3 tables
        con.execute(OLD_CAMPAIGNS if "CREATE TABLE IF NOT EXISTS campaigns " in stmt else stmt)
    con.execute("INSERT INTO meta VALUES ('format_version', 2)")
    con.execute("INSERT INTO campaigns (campaign_id, name, status, planned_trials, created_at)"
                " VALUES ('c-two', 'two', 'running', 1, '2026-01-01T00:00:00.000+00:00')")
    con.execute("INSERT INTO planned_trials (campaign_id, trial_index, seed) VALUES ('c-two', 0, 5)")
    con.execute("INSERT INTO trials (campaign_id, trial_index, seed, result, finished_at)"
                " VALUES ('c-two', 0, 5, '{\"outcome\": \"long\"}', '2026-01-01T00:00:01.000+00:00')")
    con.commit()
    con.close()


def test_a_format_2_store_without_the_failed_status_is_upgraded_in_one_step(tmp_path):
    import sqlite3

    from flickctl.support.store import FORMAT_VERSION, open_store

    path = tmp_path / "two.sqlite"
    format_2_store_before_the_failed_status(path)
    with open_store(path, readonly=True) as st:  # read-only: read as it is
        assert st.format_version == 2 and st.trials("c-two")[0]["result"] == {"outcome": "long"}
    with open_store(path) as st:
        assert st.format_version == FORMAT_VERSION
        st.set_status("c-two", "failed", error="worker died")
        info = st.campaign("c-two")
        assert (info["status"], info["error"], info["finished_trials"]) == ("failed", "worker died", 1)
        assert st.trials("c-two")[0]["result"] == {"outcome": "long"}  # the rebuild kept the trials
    con = sqlite3.connect(path)
    assert con.execute("SELECT value FROM meta WHERE key = 'format_version'").fetchone()[0] == FORMAT_VERSION
    assert con.execute("PRAGMA foreign_keys").fetchone()[0] == 0  # a fresh connection's default: nothing left on
    con.close()



# ------------------------------------------------- one "folder does not exist" check, up front (item 2)


def test_mass_write_without_the_cells_folder_is_refused_before_the_weighing(ws, capsys, monkeypatch):
    """The masses file's folder (calibration/<cell>/) is checked before the weighing, not after it."""
    import flickctl.services.calibration.mass as mass

    def no_weighing(*a, **k):
        raise AssertionError("the weighing started")

    monkeypatch.setattr(mass, "weigh", no_weighing)
    shutil.rmtree(ws / "calibration" / "lab")
    code = main(["calibrate", "mass", "--object", "disc24", "--write", "--profile", "profiles/lab.yaml"])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1, err
    folder = (ws / "calibration" / "lab").absolute()
    assert err.endswith(f"--write: the folder {str(folder)!r} does not exist"), err


def test_campaign_figures_make_their_folder(tmp_path):
    """The API's campaign figures make a missing folder themselves (in an existing parent): the one place."""
    from flickctl.api import campaign_figures, campaign_view, run_batch

    camp = tmp_path / "c.yaml"
    camp.write_text(f"name: c\nprofile: {LAB}\nbackend: sim\ntrials: 1\nbase_seed: 7\n"
                    "cells:\n  - {object: disc24, bucket: bucket1}\n")
    rep = run_batch(camp, store=tmp_path / "s.sqlite")
    out = campaign_figures(campaign_view(rep["campaign_id"], tmp_path / "s.sqlite"), tmp_path / "figs")
    assert out and all(p.parent == tmp_path / "figs" and p.is_file() for p in out)


# ------------------------------------------------------------------------- the three meanings of "cell" (item 3)


def test_the_layout_and_the_table_cell_have_names_of_their_own(ws, capsys):
    from flickctl.domain.profile import Layout, Profile
    from flickctl.services.campaign import Campaign, TableCell

    assert Profile.model_fields["cell"].annotation is Layout
    assert Campaign.model_fields["cells"].annotation == list[TableCell]
    # an unknown key in the profile's cell: block names the layout's fields
    lab = plain(read_yaml(ws / "profiles" / "lab.yaml"))
    lab["cell"]["zzz"] = 1
    with pytest.raises(ProfileError) as ei:
        parse_profile(lab, "p.yaml")
    assert ei.value.field == "cell.zzz" and ei.value.reason.endswith("unknown key 'zzz'; Layout takes bar, buckets")
    # the robot cell keeps its command
    assert main(["cell", "new", "cell2"]) == 0, capsys.readouterr().err
    assert (ws / "profiles" / "cell2.yaml").is_file() and (ws / "calibration" / "cell2").is_dir()


# ------------------------------------------------- FingerMotors.estop, wired to the watchdog's stop (item 4)


def _emulated(faults=()):
    from flickctl.hardware.config import load_hardware
    from flickctl.hardware.emulated.emulator import EmulatedCell
    from flickctl.sim.noise import NoiseModel

    lp = load_profile(LAB)
    return lp, EmulatedCell(lp.profile, load_hardware(ROOT / "hardware" / "cell.yaml"), noise=NoiseModel.default(),
                            faults=tuple(faults))


def _throw(backend, lp, seed=0):
    import math

    from flickctl.services.controller import ThrowParams
    from flickctl.services.throwing import throw_once

    return throw_once(backend, lp, "disc24", ThrowParams(math.radians(25), math.radians(-10), 0.85), seed)


def test_a_watchdog_trip_e_stops_the_odrives_and_the_finger_stays_disarmed_until_connected_again():
    from flickctl.errors import BackendError
    from flickctl.hardware import odrive_can as oc
    from flickctl.hardware.emulated.emulator import Fault

    lp, cell = _emulated([Fault("motor_error", at=0.2, node=1)])
    backend = cell.make_backend()
    try:
        with backend:
            first = _throw(backend, lp)
            assert first.outcome.outcome == "aborted" and "axis error" in first.outcome.abort_reason
            cell._drain_commands()  # the emulated ODrives take what the host sent last
            for ax in cell.axes.values():  # both axes: disarmed, with the Estop latched (the drive's own word)
                assert any(isinstance(m, oc.Estop) for m in ax.received)
                assert ax.state == oc.AxisState.IDLE and ax.error & oc.ODriveError.ESTOP_REQUESTED
            assert backend.estopped == first.outcome.abort_reason
            # the next throw on the same connection is refused before anything moves: no CLOSED_LOOP request
            sent = len(backend.motors.sent)
            with pytest.raises(BackendError) as ei:
                backend.reset(_setup(lp))
            assert ei.value.reason.startswith(f"the finger was e-stopped by the watchdog ({first.outcome.abort_reason})"
                                              " and stays disarmed until the cell is connected again")
            assert len(backend.motors.sent) == sent
        # connecting again clears the drives' errors (configure: Clear_Errors), and the cell throws
        cell.faults = ()
        with backend:
            assert backend.estopped is None
            again = _throw(backend, lp, seed=1)
            assert again.outcome.outcome != "aborted", again.outcome.abort_reason
    finally:
        cell.close()


def _setup(lp):
    import math

    from flickctl.domain.setup import throw_setup

    return throw_setup(lp.profile, "disc24", math.radians(25))[0]


def test_a_normal_throw_and_disconnect_only_idle_the_odrives():
    from flickctl.hardware import odrive_can as oc

    lp, cell = _emulated()
    backend = cell.make_backend()
    try:
        with backend:
            assert _throw(backend, lp).outcome.outcome != "aborted"
        cell._drain_commands()
        for ax in cell.axes.values():
            assert not any(isinstance(m, oc.Estop) for m in ax.received)
            assert ax.state == oc.AxisState.IDLE and not ax.error
    finally:
        cell.close()
