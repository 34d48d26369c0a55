"""Cells of their own (issue 12): `flickctl cell new`, `profile validate` with the finger model's fit, and
`calibrate train` writing into the cell's own folder without touching another cell's model."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from flickctl.api import make_plan, model_path
from flickctl.cli import main
from flickctl.domain.profile import load_profile

ROOT = Path(__file__).resolve().parents[1]
TABLE2 = ("disc24", "disc35", "thin19", "pcb1", "pcb2", "nut27", "carton")


@pytest.fixture
def ws(tmp_path_factory, monkeypatch) -> Path:
    """A copy of the shipped cell (profiles/, calibration/lab/) as the current folder; its path carries no word the
    tests match on."""
    root = tmp_path_factory.mktemp("w")
    shutil.copytree(ROOT / "profiles", root / "profiles")
    shutil.copytree(ROOT / "calibration" / "lab", root / "calibration" / "lab")
    monkeypatch.chdir(root)
    monkeypatch.delenv("FLICKCTL_PROFILE", raising=False)
    return root


def cli(capsys, *args) -> tuple[int, str, str]:
    code = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


def one_error(code: int, err: str) -> str:
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


def test_cell_new_copies_the_profile_keeps_the_model_and_makes_its_folder(ws, capsys):
    code, out, err = cli(capsys, "cell", "new", "cell2")
    assert code == 0, err
    new = ws / "profiles" / "cell2.yaml"
    text = new.read_text()
    assert "name: cell2\n" in text and "bar_clearance_margin: 9 cm   # target apex 0.59 m" in text  # comments kept
    lab_lines = (ws / "profiles" / "lab.yaml").read_text().splitlines()
    assert [a for a, b in zip(lab_lines, text.splitlines()) if a != b] == ["name: lab"]  # nothing else changed
    assert (ws / "calibration" / "cell2").is_dir()
    lp = load_profile(new)
    assert model_path(lp).resolve() == (ws / "calibration" / "lab" / "model.json").resolve()
    assert lp.calibration_dir.resolve() == (ws / "calibration" / "cell2").resolve()
    assert lp.masses_path.resolve() == (ws / "calibration" / "cell2" / "masses.yaml").resolve()
    code, out, err = cli(capsys, "profile", "validate", new)
    assert code == 0 and "valid" in out and "fits (flick key matches)" in out, err


def test_cell_new_from_another_folder_points_at_the_same_model(ws, capsys, tmp_path_factory):
    elsewhere = tmp_path_factory.mktemp("o") / "profiles"
    elsewhere.mkdir()
    src = elsewhere / "base.yaml"
    src.write_text((ws / "profiles" / "lab.yaml").read_text().replace(
        "model: ../calibration/lab/model.json", f"model: {ws / 'calibration' / 'lab' / 'model.json'}"))
    code, out, err = cli(capsys, "cell", "new", "far", "--from", src)
    assert code == 0, err
    lp = load_profile(elsewhere / "far.yaml")
    assert model_path(lp).resolve() == (ws / "calibration" / "lab" / "model.json").resolve()
    assert (elsewhere.parent / "calibration" / "far").is_dir()


def test_cell_new_refuses_an_existing_profile_a_used_folder_and_a_bad_name(ws, capsys):
    assert cli(capsys, "cell", "new", "cell2")[0] == 0
    before = (ws / "profiles" / "cell2.yaml").read_text()
    line = one_error(*cli(capsys, "cell", "new", "cell2")[::2])
    assert line.endswith("cell2.yaml: a profile of that name exists already; choose another NAME or remove it first")
    assert (ws / "profiles" / "cell2.yaml").read_text() == before
    (ws / "calibration" / "cell3").mkdir()
    (ws / "calibration" / "cell3" / "flicks.csv").write_text("x\n")
    line = one_error(*cli(capsys, "cell", "new", "cell3")[::2])
    assert line.endswith("cell3: this cell folder exists and is not empty (another cell's calibration?); choose "
                         "another NAME")
    assert not (ws / "profiles" / "cell3.yaml").exists()
    line = one_error(*cli(capsys, "cell", "new", "../up")[::2])
    assert line.startswith("error: NAME: '../up' is not a cell name")


def test_validate_says_a_profile_its_model_does_not_fit_cannot_plan(ws, capsys):
    assert cli(capsys, "cell", "new", "cell2")[0] == 0
    p = ws / "profiles" / "cell2.yaml"
    p.write_text(p.read_text().replace("torque_limit: 0.475 Nm", "torque_limit: 0.5 Nm"))
    code, out, err = cli(capsys, "profile", "validate", p)
    line = one_error(code, err)
    assert out == "" and "valid" not in line.replace("profiles/cell2.yaml", "")
    assert line.startswith(f"error: {p}: its schema checks pass, but no plan can use its finger model: ")
    assert "finger.torque_limit is 0.475 in the model, 0.5 in" in line


def test_validate_warns_about_a_box_wider_than_the_trained_one(ws, capsys):
    p = ws / "profiles" / "lab.yaml"
    p.write_text(p.read_text().replace("alpha_i_range: [20 deg, 40 deg]", "alpha_i_range: [20 deg, 45 deg]"))
    code, out, err = cli(capsys, "profile", "validate", p)
    assert code == 0, err
    assert ("warning: finger.alpha_i_range (20.0, 45.0) deg reaches past the model's trained (20.0, 40.0) deg: plans "
            "there are extrapolated") in out


def test_train_writes_into_the_cells_own_folder_and_never_over_another_cells_model(ws, capsys):
    assert cli(capsys, "cell", "new", "cell2")[0] == 0
    lab_model = ws / "calibration" / "lab" / "model.json"
    before = lab_model.read_bytes()
    # the error advice of a mismatch, followed as a new user would: it must not overwrite the lab's model
    for force in ((), ("--force",)):
        code, out, err = cli(capsys, "calibrate", "train", "--profile", "profiles/cell2.yaml", "--data",
                             "calibration/lab/flicks.csv", "--out", lab_model, *force)
        line = one_error(code, err)
        assert (f": --out: this is the finger model of another cell: profiles/lab.yaml points at it (planner.model "
                "= ../calibration/lab/model.json); profiles/cell2.yaml's own folder is calibration/cell2/") in line
    assert lab_model.read_bytes() == before
    code, out, err = cli(capsys, "calibrate", "train", "--profile", "profiles/cell2.yaml", "--data",
                         "calibration/lab/flicks.csv", "--epochs", "5")
    assert code == 0, err
    assert (ws / "calibration" / "cell2" / "model.json").is_file() and lab_model.read_bytes() == before
    assert ("note: profiles/cell2.yaml plans with ../calibration/lab/model.json (planner.model); set planner.model: "
            "../calibration/cell2/model.json there to plan with this one") in out


def test_retraining_the_lab_model_lists_the_other_cells_using_it(ws, capsys):
    assert cli(capsys, "cell", "new", "cell2")[0] == 0
    code, out, err = cli(capsys, "calibrate", "train", "--profile", "profiles/lab.yaml", "--epochs", "5")
    line = one_error(code, err)
    assert "a finger model exists here (profile profiles/lab.yaml points at it: planner.model = " in line
    assert "; also used by profiles/cell2.yaml); give --force to replace it" in line


# ------------------------------------------------------------------- a second cell: bar 0.60 m, buckets 1.00/1.25 m


def second_cell(ws: Path, capsys) -> Path:
    assert cli(capsys, "cell", "new", "cell2")[0] == 0
    p = ws / "profiles" / "cell2.yaml"
    text = p.read_text()
    for old, new in (("    height: 50 cm              # paper, Sec. IV-C", "    height: 60 cm"),
                     ("      range: 115 cm            # paper, Sec. IV-C", "      range: 100 cm"),
                     ("      range: 135 cm            # paper, Sec. IV-C", "      range: 125 cm")):
        assert text.count(old) == 1, old
        text = text.replace(old, new)
    p.write_text(text)
    return p


def body_margin(lp, plan: dict) -> float:
    """How far the planned flight keeps the object's whole body (a ball of its bounding radius round the planned
    path) above the bar's top, computed here from the path itself: the lowest centre over the bar's x-span widened
    by the radius, less the radius and the bar's height."""
    import numpy as np

    from flickctl.domain.ballistics import planned_flight

    bar = lp.profile.cell.bar
    r = lp.profile.object(plan["object"]).half_size
    path = planned_flight(plan["predicted_height_m"], plan["stationary_range_m"], plan["launch_c_m"],
                          plan["arm_speed_mps"], plan["drag_k_per_m"], samples=4000)
    x, z = path[:, 1] + plan["arm_speed_mps"] * plan.get("arm_carry_s", 0.0), path[:, 2]  # step 2's carry
    span = np.abs(x - bar.x) <= bar.thickness / 2 + r
    return float(z[span].min() - r - bar.height)


@pytest.mark.parametrize("planner", ["flickctl", "model"])
def test_on_the_second_cell_no_plan_enters_a_bucket_through_the_bar(ws, capsys, planner):
    # "model" (the cascade) keeps the bounding radius above the bar; "flickctl" (the odds planner, the default) keeps
    # the body above it with the attitude at the bar measured in the plant's flights (calibration/lab/tumble.csv)
    lp = load_profile(second_cell(ws, capsys))
    assert [b.range for b in lp.profile.cell.buckets] == [1.0, 1.25] and lp.profile.cell.bar.height == 0.6
    entering = 0
    for obj in TABLE2:
        for bucket in ("bucket1", "bucket2"):
            plan = make_plan(lp, obj, bucket=bucket, require_model=True, planner=planner)  # the lab's model
            assert plan["alpha_i_deg"] is not None
            if plan["enters_bucket"]:
                entering += 1
                assert plan["bar_clearance_m"] >= 0, (obj, bucket, plan)
                if planner == "model":
                    assert body_margin(lp, plan) >= -1e-3, (obj, bucket, plan)
                else:
                    assert plan["p_clear"] >= 0.9, (obj, bucket, plan["p_clear"])
            else:  # said plainly, not as a bucket flight
                assert any("too low over the bar" in n or "lands inside" in n for n in plan["notes"]), \
                    (obj, bucket, plan["notes"])
    assert entering >= 8  # measured: 8 of 14 planned over the 60 cm bar by the cascade (the rest cannot reach)


def test_the_issues_disc24_plan_keeps_its_radius_above_the_60cm_bar(ws, capsys):
    # before: 0.022 m of clearance for disc24 to the first bucket, under its 35 mm radius (it hit the bar 1 in 2)
    lp = load_profile(second_cell(ws, capsys))
    plan = make_plan(lp, "disc24", bucket="bucket1", require_model=True)
    assert plan["enters_bucket"] and body_margin(lp, plan) >= -1e-3
    assert lp.profile.object("disc24").half_size == pytest.approx(0.0359, abs=1e-4)


# ---------------------------------------------------------------------- objects the finger cannot carry: refused


def with_objects(ws: Path, **objects: str) -> Path:
    p = ws / "profiles" / "lab.yaml"
    text = p.read_text()
    extra = "".join(f"  {name}: {spec}\n" for name, spec in objects.items())
    p.write_text(text.replace("objects:\n", "objects:\n" + extra, 1))
    return p


def test_a_60mm_disc_is_refused_up_front_with_the_reason(ws, capsys, monkeypatch):
    import flickctl.services.throwing as throw

    def boom(*a, **k):
        raise AssertionError("a throw started")

    monkeypatch.setattr(throw, "throw_once", boom)
    monkeypatch.setattr(throw, "make_backend", boom)
    p = with_objects(ws, disc60="{shape: disc, diameter: 60 mm, thickness: 10 mm, chamfer: 2 mm, mass: 18 g}",
                     disc65="{shape: disc, diameter: 65 mm, thickness: 10 mm, chamfer: 2 mm, mass: 18 g}")
    reason = ("the finger cannot carry 'disc60': a 60 mm disc is shorter than the blade less the sponge (70 - 7 = 63 "
              "mm): it lies wholly on the blade, stops short of the wall and creeps out of the IR sensor's window (to "
              "11 mm) in the carry, so the sensor loses it (dropped)")
    for args in (("plan", "--object", "disc60", "--bucket", "bucket1"),
                 ("throw", "--object", "disc60", "--alpha-i", "30", "--alpha-f", "-2", "--trials", "2"),
                 ("throw", "--object", "disc60", "--bucket", "bucket1"),
                 ("calibrate", "mass", "--object", "disc60")):
        code, out, err = cli(capsys, *args, "--profile", p)
        assert one_error(code, err) == f"error: objects.disc60: {reason}", args
    code, out, err = cli(capsys, "plan", "--object", "disc65", "--bucket", "bucket1", "--profile", p, "--json")
    assert code == 0, err  # a 65 mm disc reaches the wall while its front still bears on the table


def test_an_object_under_the_sensors_ray_or_past_the_blade_is_refused(ws, capsys):
    p = with_objects(ws, wafer="{shape: disc, diameter: 80 mm, thickness: 5 mm, chamfer: 1 mm, mass: 15 g}",
                     plank="{shape: box, length: 140 mm, width: 60 mm, thickness: 10 mm, mass: 30 g}")
    code, out, err = cli(capsys, "plan", "--object", "wafer", "--bucket", "bucket1", "--profile", p)
    assert one_error(code, err).endswith("a 5 mm thick object passes under the IR sensor's ray (6 mm above the "
                                         "blade, finger.sensor.height): the sensor cannot see it")
    code, out, err = cli(capsys, "plan", "--object", "plank", "--bucket", "bucket1", "--profile", p)
    assert one_error(code, err).endswith("has its centre of mass 77 mm from the wall, past the 70 mm blade's edge: it "
                                         "tips off the blade")
