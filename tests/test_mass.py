"""``flickctl calibrate mass``: the finger weighs a scooped object (tare, tilt onto the fingertip, hold, average)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from flickctl.cli import main
from flickctl.domain.profile import load_profile
from flickctl.errors import ProfileError
from flickctl.services.throwing import load_noise

ROOT = Path(__file__).resolve().parents[1]
LAB = ROOT / "profiles" / "lab.yaml"
# every catalog object of 14-43 g (the carton lies with its 118 mm side across the finger)
WEIGHABLE = ["disc14", "disc24", "disc33", "disc43", "disc35", "thin19", "nut27", "pcb1", "pcb2", "carton"]


def run(capsys, *args):
    code = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


def true_mass(name: str, seed: int) -> float:
    """The simulated object's mass: the catalog's times the seeded mass tolerance of the default noise model."""
    lp = load_profile(LAB, masses=False)
    return lp.profile.object(name).mass * load_noise(None, True).sample(seed).mass_scale


@pytest.fixture
def cell(tmp_path, monkeypatch):
    """A copy of the lab cell's profile and model, so --write has somewhere harmless to write."""
    (tmp_path / "profiles").mkdir()
    (tmp_path / "calibration" / "lab").mkdir(parents=True)
    shutil.copy(LAB, tmp_path / "profiles" / "lab.yaml")
    shutil.copy(ROOT / "calibration" / "lab" / "model.json", tmp_path / "calibration" / "lab" / "model.json")
    shutil.copytree(ROOT / "simulation", tmp_path / "simulation")
    monkeypatch.chdir(tmp_path)
    return tmp_path


def test_weighs_disc24_within_a_gram_and_writes_the_calibration(cell, capsys):
    code, out, err = run(capsys, "calibrate", "mass", "--object", "disc24", "--write", "--json")
    assert code == 0, err
    res = json.loads(out)
    assert {"object", "mass_kg", "uncertainty_kg", "catalog_mass_kg"} <= set(res)
    assert res["object"] == "disc24" and res["catalog_mass_kg"] == pytest.approx(0.024)
    assert abs(res["mass_kg"] - true_mass("disc24", 0)) < 1e-3
    assert 0 < res["uncertainty_kg"] < 1e-3
    written = Path(res["written_to"]).resolve()
    assert written == (cell / "calibration" / "lab" / "masses.yaml").resolve()
    lp = load_profile(cell / "profiles" / "lab.yaml")
    assert lp.masses_file is not None and lp.calibrated_masses["disc24"] == pytest.approx(res["mass_kg"], abs=1e-5)
    assert lp.profile.object("disc24").mass == pytest.approx(res["mass_kg"], abs=1e-5)
    # the finger model is trained for the profile without the weighing: still usable
    code, out, err = run(capsys, "plan", "--object", "disc24", "--bucket", "bucket1", "--json")
    assert code == 0, err
    assert json.loads(out)["mass_kg"] == pytest.approx(res["mass_kg"], abs=1e-5)
    # a second --write keeps the first entry and the file's header comment
    from flickctl.services.calibration.mass import Weighing, write_mass

    write_mass(lp, Weighing("disc14", 0.0141, 1e-5, 0.014, 0.09, 10, (0, 0), (0, 0), (0, 0), 25.0, 0))
    text = written.read_text()
    assert "disc24" in text and "disc14" in text and text.startswith("#")


def test_same_seed_same_weighing(cell, capsys):
    outs = [run(capsys, "calibrate", "mass", "--object", "thin19", "--seed", "3", "--json")[1] for _ in range(2)]
    a, b = (json.loads(o) for o in outs)
    a["provenance"].pop("code_version"), b["provenance"].pop("code_version")
    assert a == b


def test_an_object_that_cannot_be_scooped_is_a_clear_error(capsys):
    # the carton lengthwise: its centre of mass lies at the 70 mm blade's edge and it slides off
    code, out, err = run(capsys, "calibrate", "mass", "--profile", LAB, "--object", "longbox", "--shape", "box",
                         "--length", "118 mm", "--width", "80 mm", "--thickness", "10 mm", "--chamfer", "2 mm",
                         "--sim-mass", "23 g")
    assert code == 2
    # it is scooped (the impact scoop takes it) but does not stay on the finger to be weighed, or it is not scooped
    assert "longbox" in err and "Traceback" not in err
    assert "scoop_failed" in err or "did not stay on the finger for the weighing" in err


def test_unknown_object_and_bad_alpha(capsys):
    code, _, err = run(capsys, "calibrate", "mass", "--profile", LAB, "--object", "brick")
    assert code == 2 and "brick" in err and "catalog" in err
    code, _, err = run(capsys, "calibrate", "mass", "--profile", LAB, "--object", "disc24", "--alpha-i", "60")
    assert code == 2 and "--alpha-i" in err


def test_an_object_not_in_the_catalog_is_weighed_and_added(cell, capsys):
    code, out, err = run(capsys, "calibrate", "mass", "--object", "lid", "--shape", "disc", "--diameter", "68 mm",
                         "--thickness", "12 mm", "--chamfer", "3 mm", "--sim-mass", "30 g", "--write", "--json")
    assert code == 0, err
    res = json.loads(out)
    assert res["catalog_mass_kg"] is None and res["shape"]["diameter"] == pytest.approx(0.068)
    assert abs(res["mass_kg"] - 0.030 * load_noise(None, True).sample(0).mass_scale) < 1e-3
    lp = load_profile(cell / "profiles" / "lab.yaml")
    lid = lp.profile.object("lid")  # the loader adds it to the catalog from the calibration file
    assert lid.shape == "disc" and lid.thickness == pytest.approx(0.012) and lid.mass == pytest.approx(res["mass_kg"],
                                                                                                      abs=1e-5)
    from ruamel.yaml import YAML

    entry = YAML(typ="safe").load(Path(res["written_to"]).read_text())["masses"]["lid"]
    assert entry["catalog_mass"] is None and entry["shape"] == "disc"  # no catalog mass for an object it lacks
    code, out, err = run(capsys, "plan", "--object", "lid", "--bucket", "bucket1", "--json")
    assert code == 0, err
    # weighed again by name alone: the calibration file's shape is kept
    code, out, err = run(capsys, "calibrate", "mass", "--object", "lid", "--write", "--json")
    assert code == 0, err
    assert json.loads(out)["catalog_mass_kg"] is None
    assert load_profile(cell / "profiles" / "lab.yaml").profile.object("lid").diameter == pytest.approx(0.068)


@pytest.mark.parametrize("args, field", [
    (["--shape", "disc", "--thickness", "12mm", "--sim-mass", "30g"], "--shape"),  # a disc needs a diameter
    (["--shape", "disc", "--diameter", "68mm", "--thickness", "12mm"], "--sim-mass"),  # the sim needs the true mass
    (["--diameter", "68mm"], "--shape"),
    (["--shape", "cone", "--diameter", "68mm", "--thickness", "12mm", "--sim-mass", "30g"], "--shape"),
])
def test_bad_shape_options(capsys, args, field):
    code, out, err = run(capsys, "calibrate", "mass", "--profile", LAB, "--object", "lid", *args)
    assert code == 2 and field in err and "Traceback" not in err and out == ""


@pytest.mark.parametrize("text, field", [
    ("masses:\n  brick: {mass: 10 g}\n", "masses.brick"),
    ("masses:\n  brick: {mass: 10 g, shape: disc, thickness: 5 mm}\n", "masses.brick"),
    ("masses:\n  disc24: {mass: 10 g, colour: red}\n", "masses.disc24.colour"),
    ("masses:\n  disc24: {mass: 10 m}\n", "masses.disc24.mass"),
    ("masses:\n  disc24: {mass: -3 g}\n", "masses.disc24.mass"),
    ("masses:\n  disc24: {}\n", "masses.disc24.mass"),
    ("weights: {}\n", "masses"),
])
def test_a_bad_mass_calibration_file_names_file_and_field(cell, text, field):
    path = cell / "calibration" / "lab" / "masses.yaml"
    path.write_text(text)
    with pytest.raises(ProfileError) as e:
        load_profile(cell / "profiles" / "lab.yaml")
    assert e.value.field == field and str(path.name) in str(e.value.file)


def test_the_same_weighing_runs_on_the_hardware_drivers(capsys):
    import can  # noqa: F401 - python-can and pyserial are test dependencies (the emulated cell): missing, this fails
    import serial  # noqa: F401
    code, out, err = run(capsys, "calibrate", "mass", "--profile", LAB, "--object", "disc33", "--backend", "hardware",
                         "--emulate", "--json")
    assert code == 0, err
    res = json.loads(out)
    assert res["provenance"]["backend"] == "hardware"
    assert abs(res["mass_kg"] - true_mass("disc33", 0)) < 1e-3


@pytest.mark.slow
@pytest.mark.parametrize("name", WEIGHABLE)
def test_every_weighable_catalog_object_within_a_gram(name, capsys):
    seed = 11
    code, out, err = run(capsys, "calibrate", "mass", "--profile", LAB, "--object", name, "--seed", seed, "--json")
    assert code == 0, err
    assert abs(json.loads(out)["mass_kg"] - true_mass(name, seed)) < 1e-3


def test_a_mass_calibration_does_not_change_the_simulated_world(cell):
    path = cell / "calibration" / "lab" / "masses.yaml"
    path.write_text("masses:\n  disc24: {mass: 25 g}\n  lid: {mass: 30 g, shape: disc, diameter: 68 mm, thickness: 12 mm}\n")
    lp = load_profile(cell / "profiles" / "lab.yaml")
    assert lp.profile.object("disc24").mass == pytest.approx(0.025)  # what the planner believes
    assert lp.world.object("disc24").mass == pytest.approx(0.024)  # what the simulated object weighs
    assert lp.world.object("lid").mass == pytest.approx(0.030)  # an added object exists in the world too
    assert lp.model_key == load_profile(cell / "profiles" / "lab.yaml", masses=False).hash
