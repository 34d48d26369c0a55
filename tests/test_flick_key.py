"""The flick key (issue 12): a finger model fits every profile whose calibration flicks would be the same.

The key hashes exactly the fields that shape a calibration flick (flickctl.domain.profile.flick_fields and
flickctl.services.calibration.modelfile.plant_fields). Moving the bar or the buckets, editing the catalog or the
planner keeps the shipped model; changing the finger does not, and the message names each field with both values. A seeded A/B in
the plant shows that the fields the key leaves out really do not change a calibration flick.
"""

from __future__ import annotations

import copy
import json
import math
import shutil
from pathlib import Path

import pytest

from flickctl.api import calibration_train, load_model, make_plan
from flickctl.domain.profile import REMOVED_KEYS, LoadedProfile, fields_hash, load_profile, parse_profile
from flickctl.errors import FlickctlError, ModelUnavailable
from flickctl.services.calibration.dataset import flick_basis
from flickctl.services.calibration.model import LearnedFingerModel
from flickctl.services.calibration.modelfile import content_hash, flick_key
from flickctl.support.yamlfile import plain, read_yaml

ROOT = Path(__file__).resolve().parents[1]
LAB = ROOT / "profiles" / "lab.yaml"
CAL = ROOT / "calibration" / "lab"


@pytest.fixture(scope="module")
def lab_data() -> dict:
    return plain(read_yaml(LAB))


@pytest.fixture
def ws(tmp_path_factory) -> Path:
    """A copy of the shipped cell (profiles/lab.yaml, calibration/lab/) in a folder whose path carries no word the
    tests match on."""
    root = tmp_path_factory.mktemp("w")
    (root / "profiles").mkdir()
    shutil.copy(LAB, root / "profiles" / "lab.yaml")
    shutil.copytree(CAL, root / "calibration" / "lab")
    return root


def write_profile(ws: Path, name: str, data: dict) -> Path:
    p = ws / "profiles" / f"{name}.yaml"
    p.write_text(json.dumps(data))  # JSON is YAML; unit strings stay as they are
    return p


def variant(data: dict, *edits) -> dict:
    d = copy.deepcopy(data)
    for e in edits:
        e(d)
    return d


def move_the_cell(d: dict) -> None:
    """Everything the key leaves out, changed at once: name, bar, buckets, planner, catalog, descriptions,
    arm.max_speed and follow_through."""
    d["name"] = "cell2"
    d["cell"]["bar"].update(x="45 cm", height="60 cm", thickness="3 cm")
    d["cell"]["buckets"] = [{"name": "near", "range": "100 cm", "opening_diameter": "20 cm", "rim_height": "8 cm"},
                            {"name": "far", "range": "125 cm", "opening_diameter": "20 cm", "rim_height": "8 cm"}]
    d["planner"].update(bar_clearance_margin="12 cm")
    d["arm"].update(max_speed="2 m/s", follow_through="0.3 s")
    d["objects"]["disc24"].update(description="renamed in the catalog", trained=False)
    d["objects"].pop("carton")
    d["objects"]["coaster"] = {"shape": "disc", "diameter": "90 mm", "thickness": "6 mm", "mass": "20 g"}


# --------------------------------------------------------------------------------------------------------- the key


def test_the_shipped_model_records_the_key_of_the_shipped_profile_and_dataset():
    lp = load_profile(LAB)
    model = load_model(lp, required=True)
    basis = flick_basis(CAL / "flicks.csv")
    assert basis["objects"] == ["disc14", "disc24", "disc33", "disc43"] and basis["simulated"]
    # keyed before finger.geometry.crank and wall_angle were removed (read by nothing): the key without them
    fields = {k: v for k, v in model.flick_key["fields"].items() if k not in REMOVED_KEYS}
    assert sorted(set(model.flick_key["fields"]) - set(fields)) == ["finger.geometry.crank", "finger.geometry.wall_angle"]
    assert fields_hash(fields) == flick_key(lp.profile, basis)["hash"]
    # the fields that shape a flick are recorded with their values, the others are not
    p = lp.profile
    assert fields["finger.torque_limit"] == p.finger.torque_limit == pytest.approx(0.475)
    # the arm's approach counts for scooped flicks only (the placed protocol has none)
    assert fields.get("arm.approach_speed") == (p.arm.approach_speed if basis["scooped"] else None)
    assert fields["objects.disc24.diameter"] == pytest.approx(0.07) and fields["plant.physics_dt"] == 0.00025
    assert "controller.contact_torque" in fields and "noise.torque_noise" in fields
    assert not [k for k in fields if k.startswith(("cell.", "planner.", "name", "objects.pcb1", "arm.max_speed",
                                                   "arm.follow_through", "finger.alpha_i_range"))]
    assert not [k for k in fields if k.endswith((".description", ".trained", ".mass"))]


def test_a_moved_cell_with_another_catalog_keeps_the_shipped_model_and_plans(ws, lab_data):
    p = write_profile(ws, "lab", variant(lab_data, move_the_cell))
    lp = load_profile(p)
    model = load_model(lp, required=True)  # would raise on a mismatch
    assert model.fit(lp.profile) == []
    for bucket in ("near", "far"):
        plan = make_plan(lp, "disc24", bucket=bucket, model=model)
        assert plan["alpha_i_deg"] is not None and plan["finger_model"] == model.hash


def test_adding_an_object_to_the_lab_catalog_keeps_the_shipped_model_valid(ws, lab_data):
    d = variant(lab_data, lambda d: d["objects"].update(
        washer={"shape": "disc", "diameter": "75 mm", "thickness": "12 mm", "mass": "30 g"}))
    lp = load_profile(write_profile(ws, "lab", d))
    assert load_model(lp, required=True).fit(lp.profile) == []


def test_changing_the_torque_limit_invalidates_it_naming_the_field_and_both_values(ws, lab_data):
    d = variant(lab_data, lambda d: d["finger"].update(torque_limit="0.5 Nm"))
    p = write_profile(ws, "lab", d)
    with pytest.raises(ModelUnavailable) as ei:
        load_model(load_profile(p), required=True)
    e = ei.value
    assert e.field == "finger.torque_limit" and e.file.endswith("model.json")
    assert e.reason.startswith("the finger model does not fit this profile: finger.torque_limit is 0.475 in the "
                               f"model, 0.5 in {p}; set the profile's values back to the model's, or give this cell "
                               "a finger model of its own (flickctl calibrate collect --profile")


def test_every_differing_field_is_listed(ws, lab_data):
    d = variant(lab_data, lambda d: d["contact"].update(finger_friction=0.4),
                lambda d: d["objects"]["disc43"].update(thickness="12 mm"),
                lambda d: d["contact"].update(table_friction=0.5))
    with pytest.raises(ModelUnavailable) as ei:
        load_model(load_profile(write_profile(ws, "lab", d)), required=True)
    r = ei.value.reason
    assert "contact.table_friction is 0.6 in the model, 0.5 in" in r
    assert "contact.finger_friction is 0.3 in the model, 0.4 in" in r
    assert "objects.disc43.thickness is 0.016 in the model, 0.012 in" in r


def test_a_profile_without_a_flicked_object_says_so(ws, lab_data):
    d = variant(lab_data, lambda d: d["objects"].pop("disc14"))
    p = write_profile(ws, "lab", d)
    with pytest.raises(ModelUnavailable) as ei:
        load_model(load_profile(p), required=True)
    assert ei.value.field == "objects.disc14"
    assert f"objects.disc14 was flicked for the model but {p} has no object of that name" in ei.value.reason


def test_a_changed_plant_names_the_plant_field(monkeypatch):
    import flickctl.sim.plant as plant

    lp = load_profile(LAB)
    model = load_model(lp, required=True)
    monkeypatch.setattr(plant.PlantSettings, "__init__", _settings_with(solver_iterations=50))
    diffs = model.fit(lp.profile)
    assert [d[0] for d in diffs] == ["plant.solver_iterations"] and diffs[0][1:] == (100, 50)
    with pytest.raises(ModelUnavailable) as ei:
        model.check_fits(lp.profile, str(LAB))
    assert "plant.solver_iterations is 100 in the model, 50 in this flickctl" in ei.value.reason
    assert "collect them again with this flickctl" in ei.value.reason


def _settings_with(**changes):
    import dataclasses

    import flickctl.sim.plant as plant

    original = plant.PlantSettings.__init__

    def init(self, *a, **kw):
        original(self, *a, **kw)
        for k, v in changes.items():
            object.__setattr__(self, k, v)

    assert all(k in {f.name for f in dataclasses.fields(plant.PlantSettings)} for k in changes)
    return init


def test_an_edited_key_is_refused(ws):
    mf = ws / "calibration" / "lab" / "model.json"
    payload = json.loads(mf.read_text())
    payload["flick_key"]["fields"]["finger.torque_limit"] = 0.5
    mf.write_text(json.dumps(payload))
    with pytest.raises(ModelUnavailable) as ei:
        load_model(load_profile(ws / "profiles" / "lab.yaml"), required=True)
    assert ei.value.reason.startswith("flick_key's hash does not match its recorded fields")


# ------------------------------------------------------------------------------------ the dataset, the model's hash


def test_a_changed_dataset_is_caught_when_the_model_loads(ws):
    data = ws / "calibration" / "lab" / "flicks.csv"
    lines = data.read_text().splitlines(keepends=True)
    data.write_text("".join(lines[:-1]))  # one flick fewer
    with pytest.raises(ModelUnavailable) as ei:
        LearnedFingerModel.load(ws / "calibration" / "lab" / "model.json")
    assert ei.value.field == "dataset_hash"
    assert ei.value.reason.startswith(f"the dataset {data} changed since the model was trained on it")


def test_a_model_without_its_dataset_still_loads(ws):
    (ws / "calibration" / "lab" / "flicks.csv").unlink()
    assert LearnedFingerModel.load(ws / "calibration" / "lab" / "model.json").flick_key is not None


def test_the_model_hash_covers_its_content_not_where_or_when_it_was_trained(ws):
    mf = ws / "calibration" / "lab" / "model.json"
    payload = json.loads(mf.read_text())
    assert "created" not in payload
    h = content_hash(payload)
    moved = {**payload, "meta": {**payload["meta"], "code_version": "other", "dataset": "x.csv", "profile": "y"}}
    assert content_hash(moved) == h
    assert content_hash({**payload, "query_c": payload["query_c"] + 1e-9}) != h


def test_retraining_the_shipped_dataset_twice_gives_byte_identical_files(tmp_path_factory):
    root = tmp_path_factory.mktemp("w")
    shutil.copytree(ROOT / "profiles", root / "profiles")
    shutil.copytree(CAL, root / "calibration" / "lab")
    lp = load_profile(root / "profiles" / "lab.yaml")
    a, b = root / "calibration" / "lab" / "a.json", root / "calibration" / "lab" / "b.json"
    calibration_train(lp, root / "calibration" / "lab" / "flicks.csv", a, seed=0)
    calibration_train(lp, root / "calibration" / "lab" / "flicks.csv", b, seed=0)
    assert a.read_bytes() == b.read_bytes()
    ma, mb = LearnedFingerModel.load(a), LearnedFingerModel.load(b)
    assert ma.hash == mb.hash
    # and the shipped model is what its dataset retrains to (same content; only provenance may differ). It was
    # trained before finger.geometry.crank and wall_angle were removed (read by nothing): its flick key records
    # them and its profile_hash is the profile's with them; apart from that it is the retrained model
    def without_removed(payload: dict) -> dict:
        fields = {k: v for k, v in payload["flick_key"]["fields"].items() if k not in REMOVED_KEYS}
        out = {k: v for k, v in payload.items() if k != "profile_hash"}
        out["flick_key"] = {**payload["flick_key"], "fields": fields, "hash": fields_hash(fields)}
        return out

    shipped = json.loads((CAL / "model.json").read_text())
    assert shipped["flick_key"]["fields"].keys() - REMOVED_KEYS == ma.flick_key["fields"].keys()
    assert content_hash(without_removed(json.loads(a.read_text()))) == content_hash(without_removed(shipped))
    assert shipped["weights"] == json.loads(a.read_text())["weights"]


def test_the_key_covers_only_the_objects_in_the_dataset(ws, lab_data):
    """A model trained on disc24's flicks alone keys disc24 only: another training disc may change shape."""
    src = ws / "calibration" / "lab" / "flicks.csv"
    rows = src.read_text().splitlines(keepends=True)
    keep = [rows[0]] + [r for r in rows[1:] if ",disc24," in r][:60]
    data = ws / "calibration" / "lab" / "disc24.csv"
    data.write_text("".join(keep))
    lp = load_profile(ws / "profiles" / "lab.yaml")
    out = ws / "calibration" / "lab" / "m24.json"
    s = calibration_train(lp, data, out, epochs=20, seed=0)
    m = LearnedFingerModel.load(out)
    assert m.flick_key["objects"] == ["disc24"] and s["flick_key"] == m.flick_key["hash"]
    assert m.flick_key["hash"] == flick_key(lp.profile, flick_basis(data))["hash"]
    other = parse_profile(variant(lab_data, lambda d: d["objects"]["disc14"].update(thickness="12 mm")))
    assert m.fit(other) == []
    assert [d[0] for d in m.fit(parse_profile(variant(lab_data, lambda d: d["objects"]["disc24"].update(
        thickness="12 mm"))))] == ["objects.disc24.thickness"]


# ------------------------------------------------------------------------------------------- the commandable box


def test_a_plan_outside_the_trained_box_gets_a_warning(ws):
    mf = ws / "calibration" / "lab" / "model.json"
    payload = json.loads(mf.read_text())
    lp = load_profile(ws / "profiles" / "lab.yaml")
    plan = make_plan(lp, "disc24", bucket="bucket1")
    assert not [n for n in plan["notes"] if n.startswith("warning:")]
    ai = math.radians(plan["alpha_i_deg"])
    # the same model, its flicks drawn (say) from a box that ends below this plan's alpha_i
    payload["commandable_box"]["alpha_i_range"] = [math.radians(20.0), ai - math.radians(1.0)]
    mf.write_text(json.dumps(payload))
    plan = make_plan(lp, "disc24", bucket="bucket1")
    warn = [n for n in plan["notes"] if n.startswith("warning:")]
    assert len(warn) == 1 and "lies outside the box the finger model was trained on (alpha_i 20.0.." in warn[0]


def test_a_wider_profile_box_is_reported_against_the_trained_box(lab_data):
    model = load_model(load_profile(LAB), required=True)
    wide = parse_profile(variant(lab_data, lambda d: d["finger"].update(alpha_i_range=["15 deg", "45 deg"])))
    assert model.fit(wide) == []  # the box is not in the key
    assert model.box_excess(wide) == ["finger.alpha_i_range (15.0, 45.0) deg reaches past the model's trained "
                                      "(20.0, 40.0) deg"]
    assert model.box_excess(load_profile(LAB).profile) == []


# --------------------------------------------------------------- the A/B: what the key leaves out changes no flick


def _flick(profile_data: dict, protocol: str, alpha_i_deg: float = 27.0, alpha_f_deg: float = -2.0, seed: int = 5):
    """One calibration flick exactly as ``calibrate collect`` takes it (its worker function), with the default
    noise of a collection; the row without ``source`` (which names the profile's hash)."""
    import inspect

    from flickctl.services.calibration import collect

    lp = LoadedProfile(profile=parse_profile(profile_data), path=LAB)
    args = (lp, True) + ((protocol,) if "protocol" in inspect.signature(collect._init_worker).parameters else ())
    collect._init_worker(*args)
    try:
        row = collect._flick({"sample": 0, "object": "disc24", "alpha_i": math.radians(alpha_i_deg),
                              "alpha_f": math.radians(alpha_f_deg), "seed": seed})
    finally:
        plant = collect._worker_state.pop("plant", None)
        if plant is not None:
            plant.disconnect()
    row.pop("source")
    return row


def _protocols() -> tuple[str, ...]:
    from flickctl.services.calibration import collect

    return tuple(getattr(collect, "PROTOCOLS", ("scooped",)))  # the placed protocol, once the plant has it


@pytest.mark.parametrize("protocol", _protocols())
def test_fields_left_out_of_the_key_do_not_change_a_calibration_flick(lab_data, protocol):
    base = _flick(lab_data, protocol)
    assert base["outcome"] in ("short", "long") and base["max_height_m"] != ""  # a real flight, not a failure
    edits = [move_the_cell,
             # the commandable box chooses which commands a collection draws, not what a command does
             lambda d: d["finger"].update(alpha_i_range=["22 deg", "38 deg"], alpha_f_range=["-8 deg", "0 deg"])]
    if protocol != "scooped":  # a placed flick has no approach: the key leaves the arm's approach fields out too
        edits.append(lambda d: d["arm"].update(approach_speed="0.4 m/s", start_gap="4 cm", object_offset="30 cm",
                                               max_acceleration="3 m/s^2"))
    moved = variant(lab_data, *edits)
    basis = {"objects": ["disc24"], "simulated": True, "scooped": protocol == "scooped"}
    assert flick_key(parse_profile(moved), basis)["hash"] == flick_key(parse_profile(lab_data), basis)["hash"]
    assert _flick(moved, protocol) == base  # bit for bit
    # the control: a field in the key does change the flick (so the comparison above can fail)
    stronger = variant(lab_data, lambda d: d["finger"].update(torque_limit="0.45 Nm"))
    assert flick_key(parse_profile(stronger), basis)["hash"] != flick_key(parse_profile(lab_data), basis)["hash"]
    assert _flick(stronger, protocol)["max_height_m"] != base["max_height_m"]


def test_object_offset_changes_a_scooped_flick_so_it_is_in_the_key(lab_data):
    # the borderline arm field: the carry to the flick point is longer, and the flight comes out ~1 mm different
    if "scooped" not in _protocols():
        pytest.fail("the scooped protocol is gone: revisit FLICK_ARM_FIELDS")
    base = _flick(lab_data, "scooped")
    other = _flick(variant(lab_data, lambda d: d["arm"].update(object_offset="30 cm")), "scooped")
    assert other["max_height_m"] != base["max_height_m"]


def test_train_without_its_dataset_writes_nothing(ws):
    lp = load_profile(ws / "profiles" / "lab.yaml")
    with pytest.raises(FlickctlError) as ei:
        calibration_train(lp, ws / "calibration" / "lab" / "none.csv", ws / "calibration" / "lab" / "n.json")
    assert ei.value.reason == "file not found"
    assert not (ws / "calibration" / "lab" / "n.json").exists()
