"""Units are explicit where a bare number is ambiguous (issue 11, item 6).

In profiles, campaigns, hardware and noise files an angle must carry its unit; lengths, masses and speeds may stay
bare SI but plausibility bounds catch the wrong scale; an unknown key gets a "did you mean"; the planner refuses a
target beyond what the finger's calibration flicks reach; --help says what a bare number means. Every case runs the
real CLI in-process (``flickctl.cli.main``) and checks exit code 2 and the message's own words.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from flickctl.cli import main
from flickctl.domain.profile import load_profile
from flickctl.errors import ProfileError
from flickctl.hardware.config import load_hardware
from flickctl.services.campaign import load_campaign
from flickctl.sim.noise import NoiseModel

ROOT = Path(__file__).resolve().parents[1]
LAB = ROOT / "profiles" / "lab.yaml"
LAB_TEXT = LAB.read_text(encoding="utf-8")
HW = ROOT / "hardware" / "cell.yaml"
NOISE = ROOT / "simulation" / "noise.yaml"
MODEL = ROOT / "calibration" / "lab" / "model.json"
ANGLE_UNITS = "'rad', 'deg', '°', 'mrad'"


def run(capsys, *args) -> tuple[int, str, str]:
    code = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


def clean_error(code: int, out: str, err: str, *parts: str) -> str:
    assert code == 2, out + err
    assert "Traceback" not in out + err
    assert err.startswith("error: ") and err.count("\n") == 1, err
    for part in parts:
        assert part in err, f"{part!r} not in {err!r}"
    return err


def variant(folder: Path, old: str, new: str, name: str = "lab.yaml") -> Path:
    """lab.yaml with ``old`` (which must occur exactly once) replaced, in ``folder`` (planner.model made absolute)."""
    assert LAB_TEXT.count(old) == 1, old
    text = LAB_TEXT.replace(old, new).replace("model: ../calibration/lab/model.json", f"model: {MODEL}")
    p = folder / name
    p.write_text(text, encoding="utf-8")
    return p


def validate(capsys, path: Path, *parts: str) -> str:
    code, out, err = run(capsys, "profile", "validate", path)
    return clean_error(code, out, err, str(path), *parts)


@pytest.fixture
def work(tmp_path) -> Path:
    """A folder whose name carries none of the words the tests match."""
    d = tmp_path / "w"
    d.mkdir()
    return d


# --- every shipped file still loads -------------------------------------------------------------------------------


def test_shipped_files_load():
    lp = load_profile(LAB)
    # unit spellings and bounds did not change the profile's SI content (b57deb831bec before the impact scoop changed
    # arm.approach_speed, nut27 and the contact block; 2b76eec4b702, which the shipped model carries, before the
    # fields nothing read went: cell.table_height, finger.geometry.crank and wall_angle, contact.corner_friction)
    assert lp.hash.startswith("a05ffd2eab57")
    for camp in sorted((ROOT / "profiles" / "campaigns").glob("*.yaml")):
        load_campaign(camp)
    load_hardware(HW)
    assert NoiseModel.from_file(NOISE).spec.object_yaw == pytest.approx(0.05)


# --- bare angles ------------------------------------------------------------------------------------------------------


def test_bare_alpha_range_names_the_field_and_the_units(capsys, work):
    p = variant(work, "alpha_i_range: [20 deg, 40 deg]", "alpha_i_range: [20, 40]")
    err = validate(capsys, p, "finger.alpha_i_range[0]", "bare number (20)", "ambiguous for an angle", ANGLE_UNITS)
    assert "(and 1 more error)" in err  # the second bare number


@pytest.mark.parametrize(("old", "new", "field"), [
    ("  delta_i: 83 deg", "  delta_i: 83", "finger.delta_i"),
    ("    blade_angle: -17 deg", '    blade_angle: "-17"', "finger.geometry.blade_angle"),  # a bare numeric string too
    ("alpha_f_range: [-10 deg, 5 deg]", "alpha_f_range: [-10 deg, 0.08]", "finger.alpha_f_range[1]"),
], ids=["delta_i", "string", "second-element"])
def test_other_bare_angles(capsys, work, old, new, field):
    validate(capsys, variant(work, old, new), field, "ambiguous for an angle", ANGLE_UNITS)


def test_a_bare_angle_in_a_campaign_cell(capsys, work):
    camp = work / "camp.yaml"
    camp.write_text(f"name: t\nprofile: {LAB}\ntrials: 1\ncells:\n"
                    "  - {object: disc24, alpha_i: 20, alpha_f: 0 deg, arm_speed: 0.5 m/s}\n", encoding="utf-8")
    code, out, err = run(capsys, "batch", camp, "--store", work / "s.sqlite")
    clean_error(code, out, err, str(camp), "cells[0].alpha_i", "ambiguous for an angle", ANGLE_UNITS)


def test_a_bare_angle_in_a_hardware_file(capsys, work):
    text = HW.read_text(encoding="utf-8")
    assert text.count("offset: 0 deg") == 2
    hw = work / "cell.yaml"
    hw.write_text(text.replace("offset: 0 deg", "offset: 0", 1), encoding="utf-8")
    code, out, err = run(capsys, "hardware", "check", "--hardware", hw, "--emulate", "--profile", LAB)
    clean_error(code, out, err, str(hw), "motors[0].offset", "ambiguous for an angle", ANGLE_UNITS)


def test_a_bare_angle_in_a_noise_file(work):
    text = NOISE.read_text(encoding="utf-8")
    noise = work / "noise.yaml"
    noise.write_text(text.replace("object_yaw: 0.05 rad", "object_yaw: 0.05"), encoding="utf-8")
    with pytest.raises(ProfileError) as ei:
        NoiseModel.from_file(noise)
    assert ei.value.field == "object_yaw" and "ambiguous for an angle" in ei.value.reason


def test_code_keeps_si_floats():
    """Bare floats are SI radians when code builds a model (no file): only files must spell the unit."""
    from flickctl.domain.profile import Finger

    f = Finger(alpha_i_range=(0.3, 0.6))
    assert f.alpha_i_range == (0.3, 0.6)


# --- plausibility bounds ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize(("old", "new", "field", "bound"), [
    ("    height: 50 cm", "    height: 50", "cell.bar.height", "50 m is above the plausible maximum of 3 m"),
    ("    thickness: 16 mm\n    chamfer: 3 mm\n    mass: 24 g", "    thickness: 16\n    chamfer: 3 mm\n    mass: 24 g",
     "objects.disc24.thickness", "16 m is above the plausible maximum of 10 cm"),
    ("    diameter: 82 mm", "    diameter: 82 cm", "objects.thin19.diameter", "0.82 m is above the plausible maximum of 50 cm"),
    ("    mass: 24 g", "    mass: 24", "objects.disc24.mass", "24 kg is above the plausible maximum of 1000 g"),
    ("  max_speed: 1.5 m/s", "  max_speed: 150", "arm.max_speed", "150 m/s is above the plausible maximum of 5 m/s"),
    ("      range: 135 cm", "      range: 135", "cell.buckets.1.range".replace(".1.", "[1]."),
     "135 m is above the plausible maximum of 5 m"),
    ("  alpha_i_range: [20 deg, 40 deg]", "  alpha_i_range: [20 deg, 80 deg]", "finger",
     "alpha_i_range (20.0°, 80.0°) lies outside alpha_limits (-30.0°, 70.0°)"),
    ("  delta_s: 25 deg", "  delta_s: 5 deg", "finger", "delta_s 5.0° lies outside delta_limits (10.0°, 120.0°)"),
], ids=["bar-height", "thickness", "diameter", "mass", "arm-speed", "bucket-range", "alpha-range", "delta"])
def test_bounds_name_the_field_and_the_bound(capsys, work, old, new, field, bound):
    validate(capsys, variant(work, old, new), f"{field}: ", bound)


def test_a_bound_says_why(capsys, work):
    err = validate(capsys, variant(work, "    height: 50 cm", "    height: 50"), "cell.bar.height")
    assert "table-top cell" in err and "a bare number is read as m" in err


def test_mass_file_bound(capsys, work):
    (work / "profiles").mkdir()
    prof = variant(work / "profiles", "planner:\n", "planner:\n")  # the profile in a folder of its own
    # masses.yaml sits in the cell's own folder, calibration/<profile name>/ beside the profiles folder (issue 12)
    (work / "calibration" / "lab").mkdir(parents=True)
    (work / "calibration" / "lab" / "masses.yaml").write_text("masses:\n  disc24: {mass: 24}\n", encoding="utf-8")
    code, out, err = run(capsys, "profile", "validate", prof)
    clean_error(code, out, err, "masses.disc24.mass", "24 kg is above the plausible maximum of 1000 g")


def test_campaign_cell_height_bound(capsys, work):
    camp = work / "camp.yaml"
    camp.write_text(f"name: t\nprofile: {LAB}\ntrials: 1\ncells:\n  - {{object: disc24, height: 50, range: 0.5}}\n",
                    encoding="utf-8")
    code, out, err = run(capsys, "batch", camp, "--store", work / "s.sqlite")
    clean_error(code, out, err, "cells[0].height", "50 m is above the plausible maximum of 3 m")


def test_hardware_bound(capsys, work):
    text = HW.read_text(encoding="utf-8")
    hw = work / "cell.yaml"
    hw.write_text(text.replace("stale_after: 5 ms", "stale_after: 5"), encoding="utf-8")
    with pytest.raises(ProfileError) as ei:
        load_hardware(hw)
    assert ei.value.field == "sensor.stale_after" and "above the plausible maximum of 100 ms" in ei.value.reason


# --- unknown keys ------------------------------------------------------------------------------------------------------


def test_unknown_key_gets_a_hint_and_the_missing_field_is_named(capsys, work):
    p = variant(work, "    height: 50 cm", "    heigth: 50 cm")
    err = validate(capsys, p, "cell.bar.heigth: ", "unknown key 'heigth'", "did you mean 'height'?",
                   "missing: cell.bar.height")
    assert "more error" not in err  # the missing field is the unknown key's twin, not another error


def test_unknown_key_in_a_campaign_cell(capsys, work):
    camp = work / "camp.yaml"
    camp.write_text(f"name: t\nprofile: {LAB}\ntrials: 1\ncells:\n  - {{object: disc24, buckt: bucket1}}\n",
                    encoding="utf-8")
    code, out, err = run(capsys, "batch", camp, "--store", work / "s.sqlite")
    clean_error(code, out, err, "cells[0].buckt", "did you mean 'bucket'?")


# --- targets beyond the finger -----------------------------------------------------------------------------------------


def _reach() -> tuple[float, float]:
    rows = json.loads(MODEL.read_text())["meta"]["flights"]
    return max(r[3] for r in rows), max(r[4] for r in rows)


def test_plan_50_m_apex_is_refused(capsys):
    code, out, err = run(capsys, "plan", "--profile", LAB, "--object", "disc24", "--height", "50", "--range", "0.5")
    clean_error(code, out, err, "--height: ", "target apex 50.000 m", "plausible maximum of a table-top cell")
    assert out == ""


def test_plan_above_the_calibration_flicks_is_refused(capsys):
    apex, _ = _reach()
    code, out, err = run(capsys, "plan", "--profile", LAB, "--object", "disc24", "--height", "0.9", "--range", "0.5")
    clean_error(code, out, err, "--height: ", "target apex 0.900 m is above what this finger can flick",
                f"reached {apex:.3f} m")


def test_plan_beyond_the_calibration_flicks_range_is_refused(capsys):
    _, rng = _reach()
    code, out, err = run(capsys, "plan", "--profile", LAB, "--object", "disc24", "--height", "0.5", "--range", "1.2")
    clean_error(code, out, err, "--range: ", "target stationary range 1.200 m", f"landed {rng:.3f} m away",
                "arm.max_speed 1.50 m/s")


def test_plan_within_the_calibration_flicks_still_plans(capsys):
    code, out, err = run(capsys, "plan", "--profile", LAB, "--object", "disc24", "--height", "0.5", "--range", "0.5",
                         "--json")
    assert code == 0, err


def test_bucket_target_above_the_flicks_names_the_profile_fields():
    # through the planner itself: a profile edited on disk would no longer match the shipped model's hash
    from flickctl.errors import PlanningError
    from flickctl.services.calibration.model import LearnedFingerModel
    from flickctl.services.planning.planner import plan_throw

    prof = load_profile(LAB).profile
    high = prof.model_copy(update={"planner": prof.planner.model_copy(update={"bar_clearance_margin": 0.5})})
    with pytest.raises(PlanningError) as ei:
        plan_throw(high, "disc24", bucket="bucket1", model=LearnedFingerModel.load(MODEL))
    assert ei.value.field == "cell.bar.height + planner.bar_clearance_margin"
    assert "target apex 1.000 m is above what this finger can flick" in ei.value.reason


def test_campaign_target_above_the_flicks_names_the_cell(capsys, work):
    camp = work / "camp.yaml"
    camp.write_text(f"name: t\nprofile: {LAB}\ntrials: 1\ncells:\n  - {{object: disc24, height: 90 cm, range: 50 cm}}\n",
                    encoding="utf-8")
    store = work / "s.sqlite"
    code, out, err = run(capsys, "batch", camp, "--store", store)
    clean_error(code, out, err, "cells[0].height: ", "above what this finger can flick")
    code, out, _ = run(capsys, "runs", "--store", store, "--json")
    assert code != 0 or json.loads(out) == []  # planned before any campaign was created


# --- --help ------------------------------------------------------------------------------------------------------------


@pytest.mark.parametrize(("command", "expected"), [
    (["plan"], {"--height": "a bare number is metres", "--range": "a bare number is metres",
                "--arm-speed": "a bare number is m/s"}),
    (["throw"], {"--alpha-i": "a bare number is degrees", "--alpha-f": "a bare number is degrees",
                 "--arm-speed": "a bare number is m/s", "--height": "a bare number is metres",
                 "--range": "a bare number is metres"}),
    (["calibrate", "import-tracker"], {"--alpha-i": "a bare number is degrees", "--x0": "a bare number is metres"}),
    (["calibrate", "mass"], {"--alpha-i": "a bare number is degrees", "--thickness": "a bare number is metres",
                             "--sim-mass": "a bare number is kg"}),
    (["import-landing"], {"--x0": "a bare number is metres", "--z0": "a bare number is metres"}),
])
def test_help_says_what_a_bare_number_means(capsys, monkeypatch, command, expected):
    monkeypatch.setenv("COLUMNS", "250")
    code, out, _ = run(capsys, *command, "--help")
    assert code == 0
    lines = out.splitlines()
    for option, words in expected.items():
        row = next((ln for ln in lines if ln.lstrip().startswith("│") and f" {option} " in ln), None)
        assert row is not None, f"{option} not in {command} --help"
        assert words in row, row


def test_a_non_finite_angle_on_the_command_line(capsys):
    code, out, err = run(capsys, "throw", "--profile", LAB, "--object", "disc24", "--alpha-i", "nan", "--alpha-f", "0",
                         "--no-noise")
    clean_error(code, out, err, "--alpha-i: ", "'nan' is not a finite angle")


@pytest.mark.parametrize(("cell", "field", "words"), [
    ("{object: disc24, alpha_i: 60 deg, alpha_f: 0 deg}", "cells[0].alpha_i",
     "60.0 deg is outside the commandable range 20.0..40.0 deg (finger.alpha_i_range)"),
    ("{object: disc24, alpha_i: 30 deg, alpha_f: 0 deg, arm_speed: 3 m/s}", "cells[0].arm_speed",
     "3.000 m/s exceeds the arm's limit 1.500 m/s (arm.max_speed)"),
], ids=["alpha", "arm-speed"])
def test_campaign_fixed_parameters_outside_the_finger(capsys, work, cell, field, words):
    camp = work / "camp.yaml"
    camp.write_text(f"name: t\nprofile: {LAB}\ntrials: 1\ncells:\n  - {cell}\n", encoding="utf-8")
    code, out, err = run(capsys, "batch", camp, "--store", work / "s.sqlite")
    clean_error(code, out, err, str(camp), f"{field}: ", words)


def test_unknown_key_in_an_object(capsys, work):
    p = variant(work, "    mass: 24 g", "    mas: 24 g")
    validate(capsys, p, "objects.disc24.mas: ", "did you mean 'mass'?", "missing: objects.disc24.mass")


def test_unknown_key_in_a_hardware_motor(work):
    text = HW.read_text(encoding="utf-8")
    hw = work / "cell.yaml"
    hw.write_text(text.replace("    node_id: 1", "    nodeid: 1"), encoding="utf-8")
    with pytest.raises(ProfileError) as ei:
        load_hardware(hw)
    assert ei.value.field == "motors[1].nodeid"
    assert "did you mean 'node_id'?" in ei.value.reason and "missing: motors[1].node_id" in ei.value.reason
