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
