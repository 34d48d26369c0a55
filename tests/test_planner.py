"""`flickctl plan`: Table I of the paper, bucket plans and unreachable targets.

The CLI runs in-process through ``flickctl.cli.main`` (the console script's entry point, which owns the
error -> exit code 2 handling) with pytest's capsys; one test runs the real ``python -m flickctl`` in a subprocess.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest

from flickctl.cli import main
from flickctl.domain.profile import load_profile
from flickctl.services.planning.planner import plan_throw, target_for_bucket

ROOT = Path(__file__).resolve().parents[1]
LAB_FILE = ROOT / "profiles" / "lab.yaml"


def _paper_profile() -> Path:
    """The lab cell with the paper's planner settings (target range = height, apex bar + 10 cm) and no finger model:
    the foundation's planner step 2 on its own."""
    import tempfile

    text = LAB_FILE.read_text()
    head, _, _ = text.partition("\nplanner:")
    folder = Path(tempfile.mkdtemp(prefix="flickctl-paper-"))
    out = folder / "paper.yaml"
    out.write_text(head + "\nplanner:\n  bar_clearance_margin: 10 cm\n  range_rule: equal_height\n")
    return out


LAB = _paper_profile()

from paper import TABLE_I  # noqa: E402


def run(capsys, *args: str) -> tuple[int, str, str]:
    code = main(list(args))
    out, err = capsys.readouterr()
    return code, out, err


def plan_json(capsys, *args: str) -> dict:
    code, out, err = run(capsys, "plan", "--profile", str(LAB), *args, "--json")
    assert code == 0, err
    return json.loads(out)


# --- Table I ---------------------------------------------------------------------------------------------------------


def test_drag_shortens_a_moving_throw_and_step2_makes_up_for_it(capsys):
    still = plan_json(capsys, "--object", "disc24", "--height", "0.5", "--range", "0.5", "--arm-speed", "0")
    assert still["predicted_range_m"] == pytest.approx(0.5, abs=1e-3)  # the calibrated flight already has its drag
    fast = plan_json(capsys, "--object", "disc24", "--height", "0.5", "--range", "0.5", "--arm-speed", "1.0")
    vac = plan_json(capsys, "--object", "disc24", "--height", "0.5", "--range", "0.5", "--arm-speed", "1.0",
                    "--no-drag")
    assert fast["drag_k_per_m"] > 0 and vac["drag_k_per_m"] == 0
    assert 0.02 < vac["predicted_range_m"] - fast["predicted_range_m"] < 0.2
    b = plan_json(capsys, "--object", "disc24", "--bucket", "bucket2")
    b_vac = plan_json(capsys, "--object", "disc24", "--bucket", "bucket2", "--no-drag")
    assert b["predicted_range_m"] == pytest.approx(1.35, abs=1e-3)
    assert b["arm_speed_mps"] > b_vac["arm_speed_mps"] + 0.02


@pytest.mark.parametrize(("v", "h", "t", "r"), TABLE_I, ids=[f"row{i + 1}" for i in range(len(TABLE_I))])
def test_table_i_row(capsys, v, h, t, r):
    out = plan_json(capsys, "--object", "disc24", "--height", str(h), "--range", str(h), "--arm-speed", str(v),
                    "--no-drag")
    assert out["flight_time_s"] == pytest.approx(t, abs=1e-3)
    assert out["predicted_range_m"] == pytest.approx(r, abs=1e-3)
    assert out["predicted_height_m"] == pytest.approx(h)
    assert out["stationary_range_m"] == pytest.approx(h)
    assert out["arm_speed_mps"] == pytest.approx(v)
    assert out["object"] == "disc24" and out["bucket"] is None
    assert out["bar_clearance_m"] is None or out["bar_clearance_m"] < 0  # explicit targets do not check the bar
    assert out["alpha_i_deg"] is None and out["alpha_f_deg"] is None


def test_table_i_all_seven_rows(capsys):
    """All seven rows in one go, compared with the paper's numbers to the printed precision."""
    got = []
    for v, h, _, _ in TABLE_I:
        out = plan_json(capsys, "--object", "disc24", "--height", str(h), "--range", str(h), "--arm-speed", str(v),
                        "--no-drag")
        got.append((round(out["flight_time_s"], 3), round(out["predicted_range_m"], 3)))
    assert got == [(t, r) for _, _, t, r in TABLE_I]


def test_table_i_with_unit_strings(capsys):
    out = plan_json(capsys, "--object", "disc24", "--height", "50 cm", "--range", "500 mm", "--arm-speed", "100 cm/s",
                    "--no-drag")
    assert out["flight_time_s"] == pytest.approx(0.639, abs=1e-3)
    assert out["predicted_range_m"] == pytest.approx(1.139, abs=1e-3)


def test_json_has_the_documented_keys(capsys):
    out = plan_json(capsys, "--object", "disc24", "--height", "0.5", "--range", "0.5")
    for key in ("object", "bucket", "arm_speed_mps", "flight_time_s", "predicted_height_m", "predicted_range_m",
                "stationary_range_m", "bar_clearance_m", "alpha_i_deg", "alpha_f_deg"):
        assert key in out
    assert out["arm_speed_mps"] == 0.0  # no --arm-speed: the arm stands still
    assert out["provenance"]["profile_hash"] == load_profile(LAB).hash
    assert out["provenance"]["model_hash"] is None
    assert any("not available" in n for n in out["notes"])


def test_subprocess_entry_point():
    proc = subprocess.run(
        [sys.executable, "-m", "flickctl", "plan", "--profile", str(LAB), "--object", "disc24", "--height", "0.5",
         "--range", "0.5", "--arm-speed", "1.0", "--no-drag", "--json"],
        capture_output=True, text=True, timeout=60, cwd=ROOT,
    )
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    assert out["flight_time_s"] == pytest.approx(0.639, abs=1e-3)
    assert out["predicted_range_m"] == pytest.approx(1.139, abs=1e-3)


# --- bucket plans ------------------------------------------------------------------------------------------------------


def test_bucket1_plan(capsys):
    out = plan_json(capsys, "--object", "disc24", "--bucket", "bucket1", "--no-drag")
    assert out["bucket"] == "bucket1"
    assert out["predicted_range_m"] == pytest.approx(1.15, abs=1e-3)
    assert out["bar_clearance_m"] is not None and out["bar_clearance_m"] > 0
    assert out["enters_bucket"] is True
    assert out["alpha_i_deg"] is None and out["alpha_f_deg"] is None
    # apex = bar + margin, stationary range = apex (the paper's rule), v_arm = (1.15 − R) / T
    assert out["predicted_height_m"] == pytest.approx(0.60)
    assert out["stationary_range_m"] == pytest.approx(0.60)
    t = 2 * math.sqrt(2 * 0.6 / 9.81)
    assert out["flight_time_s"] == pytest.approx(t)
    assert out["arm_speed_mps"] == pytest.approx((1.15 - 0.60) / t)


def test_bucket2_plan(capsys):
    out = plan_json(capsys, "--object", "disc24", "--bucket", "bucket2")
    assert out["predicted_range_m"] == pytest.approx(1.35, abs=1e-3)
    assert out["bar_clearance_m"] > 0 and out["enters_bucket"] is True


def test_bucket_plan_with_a_given_height(capsys):
    out = plan_json(capsys, "--object", "disc24", "--bucket", "bucket1", "--height", "0.7")
    assert out["predicted_height_m"] == pytest.approx(0.7)
    assert out["predicted_range_m"] == pytest.approx(1.15, abs=1e-3)


def test_default_profile_from_the_current_directory(capsys, monkeypatch):
    monkeypatch.chdir(ROOT)
    monkeypatch.delenv("FLICKCTL_PROFILE", raising=False)
    code, out, err = run(capsys, "plan", "--object", "disc24", "--bucket", "bucket1", "--json")
    assert code == 0, err
    assert json.loads(out)["profile"] == str(Path("profiles") / "lab.yaml")


def test_profile_from_the_environment(capsys, monkeypatch, tmp_path):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("FLICKCTL_PROFILE", str(LAB))
    code, out, err = run(capsys, "plan", "--object", "disc24", "--bucket", "bucket1", "--json")
    assert code == 0, err
    assert json.loads(out)["profile"] == str(LAB)


def test_no_profile_anywhere(capsys, monkeypatch, tmp_path):
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("FLICKCTL_PROFILE", raising=False)
    code, out, err = run(capsys, "plan", "--object", "disc24", "--bucket", "bucket1")
    assert code == 2
    assert "FLICKCTL_PROFILE" in err and "Traceback" not in out + err


def test_human_output_is_a_table(capsys):
    code, out, err = run(capsys, "plan", "--profile", str(LAB), "--object", "disc24", "--bucket", "bucket1")
    assert code == 0, err
    assert "plan: disc24 -> bucket1" in out
    landing = next(ln for ln in out.splitlines() if ln.startswith("landing (m)"))
    assert "1.150" in landing  # predicted landing (the unit is in the row's label)
    assert "n/a" in out  # alpha_i / alpha_f without a model
    assert "not available" in out


# --- unreachable targets -----------------------------------------------------------------------------------------------


def _slow_profile(tmp_path: Path, speed: str = "0.5 m/s") -> Path:
    text = LAB.read_text(encoding="utf-8")
    assert "max_speed: 1.5 m/s" in text
    p = tmp_path / "slow.yaml"
    p.write_text(text.replace("max_speed: 1.5 m/s", f"max_speed: {speed}"), encoding="utf-8")
    return p


def test_unreachable_bucket(capsys, tmp_path):
    slow = _slow_profile(tmp_path)
    code, out, err = run(capsys, "plan", "--profile", str(slow), "--object", "disc24", "--bucket", "bucket1", "--json",
                         "--no-drag")
    assert code == 2
    assert out == ""  # no half-written JSON
    need = (1.15 - 0.60) / (2 * math.sqrt(2 * 0.6 / 9.81))
    assert f"{need:.3f} m/s" in err  # the speed it would need: 0.786 m/s
    assert "0.500 m/s" in err and "arm.max_speed" in err  # and the limit it hit
    assert "bucket1" in err
    assert "Traceback" not in out + err
    assert err.startswith("error: ") and err.count("\n") == 1  # one short line


def test_unreachable_bucket_in_the_library(tmp_path):
    from flickctl.errors import PlanningError

    prof = load_profile(_slow_profile(tmp_path)).profile
    with pytest.raises(PlanningError, match=r"needs an arm speed of 0\.786 m/s"):
        plan_throw(prof, "disc24", bucket="bucket1", drag=False)
    # bucket 2 needs even more
    with pytest.raises(PlanningError, match=r"needs an arm speed of 1\.072 m/s"):
        plan_throw(prof, "disc24", bucket="bucket2", drag=False)


def test_arm_speed_over_the_limit(capsys, tmp_path):
    code, out, err = run(capsys, "plan", "--profile", str(_slow_profile(tmp_path)), "--object", "disc24",
                         "--height", "0.5", "--range", "0.5", "--arm-speed", "1.0")
    assert code == 2
    assert "1.000 m/s" in err and "0.500 m/s" in err and "Traceback" not in out + err


def test_bucket_nearer_than_the_stationary_range(capsys):
    code, out, err = run(capsys, "plan", "--profile", str(LAB), "--object", "disc24", "--bucket", "bucket1",
                         "--height", "1.5")
    assert code == 2
    assert "backwards" in err and "Traceback" not in out + err


def test_bar_too_low_is_an_error(capsys):
    # apex 0.505 m over a 0.50 m bar cannot keep a 16 mm thick disc's centre half a thickness above it
    code, out, err = run(capsys, "plan", "--profile", str(LAB), "--object", "disc24", "--bucket", "bucket1",
                         "--height", "0.505")
    assert code == 2
    assert "too low over the bar" in err and "bar_clearance_margin" in err


@pytest.mark.parametrize(
    "args",
    [
        ("--object", "disc24"),
        ("--object", "disc24", "--height", "0.5"),
        ("--object", "disc24", "--bucket", "bucket1", "--arm-speed", "0.5"),
        ("--object", "disc24", "--height", "-0.5", "--range", "0.5"),
    ],
    ids=["no-target", "height-only", "arm-speed-with-bucket", "negative-height"],
)
def test_inconsistent_targets(capsys, args):
    code, out, err = run(capsys, "plan", "--profile", str(LAB), *args)
    assert code == 2
    assert err.startswith("error: ") and "Traceback" not in out + err


def test_target_for_bucket_fixed_rule():
    prof = load_profile(LAB).profile
    fixed = prof.model_copy(update={"planner": prof.planner.model_copy(update={"range_rule": "fixed",
                                                                              "fixed_range": 0.4})})
    assert target_for_bucket(fixed) == (pytest.approx(0.6), 0.4)
    assert target_for_bucket(prof, 0.8) == (0.8, 0.8)


def test_bad_unit_on_the_command_line_is_a_clean_error():
    proc = subprocess.run(
        [sys.executable, "-m", "flickctl", "plan", "--profile", str(LAB), "--object", "disc24", "--height", "50 kg",
         "--range", "0.5"],
        capture_output=True, text=True, timeout=60, cwd=ROOT, env={**os.environ, "COLUMNS": "200"},
    )
    assert "Traceback" not in proc.stdout + proc.stderr
    assert proc.returncode == 2
    assert "--height" in proc.stderr


# --- with the lab profile's finger model (planner step 1) -------------------------------------------------------------


def test_lab_bucket_plan_reports_finger_parameters(capsys):
    code, out, err = run(capsys, "plan", "--profile", str(LAB_FILE), "--object", "disc14", "--bucket", "bucket1",
                         "--json")
    assert code == 0, err
    d = json.loads(out)
    lp = load_profile(LAB_FILE)
    lo, hi = lp.profile.finger.alpha_i_range
    assert lo <= math.radians(d["alpha_i_deg"]) <= hi
    # the reported angles are the commanded ones: the model file's own look-up of the calibration flicks at those
    # angles (loaded here independently of the plan) gives the apex and stationary range the plan reports
    from flickctl.services.calibration.model import LearnedFingerModel

    model = LearnedFingerModel.load(LAB_FILE.parent.parent / "calibration" / "lab" / "model.json")
    apex, stationary = model.forward(lp.profile.objects["disc14"].mass, math.radians(d["alpha_i_deg"]),
                                     math.radians(d["alpha_f_deg"]))
    if any(n.startswith("its calibrated flight") for n in d["notes"]):  # moved to the calibrated flick nearest
        assert (d["predicted_height_m"], d["stationary_range_m"]) == pytest.approx((apex, stationary), abs=1e-6)
    else:  # the model's own answer, kept because its calibration flicks land within 1 cm of the target
        assert (d["predicted_height_m"], d["stationary_range_m"]) == (d["target_height_m"], d["target_range_m"])
        assert math.hypot(apex - d["target_height_m"], stationary - d["target_range_m"]) <= 0.01
    assert d["finger_model"] and d["provenance"]["model_hash"] == d["finger_model"]
    assert d["predicted_range_m"] == pytest.approx(1.15, abs=1e-3) and d["bar_clearance_m"] > 0


def test_a_model_for_another_profile_is_a_clean_error(capsys, tmp_path):
    other = tmp_path / "lab.yaml"
    # a field of the finger model's flick key (a catalog mass is a model input, not in the key: issue 12)
    other.write_text(LAB_FILE.read_text().replace("torque_limit: 0.475 Nm", "torque_limit: 0.5 Nm").replace(
        "model: ../calibration/lab/model.json", f"model: {LAB_FILE.parent.parent / 'calibration/lab/model.json'}"))
    code, out, err = run(capsys, "plan", "--profile", str(other), "--object", "disc14", "--bucket", "bucket1")
    assert code == 2 and "finger.torque_limit is 0.475 in the model, 0.5 in" in err and "calibrate train" in err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1


def test_an_apex_below_the_flights_starting_height_is_refused(capsys):
    lab = ROOT / "profiles" / "lab.yaml"  # with the shipped model: step 1 learns where flights pass the flick point
    code, out, err = run(capsys, "plan", "--profile", str(lab), "--object", "disc24", "--height", "3cm",
                         "--range", "20cm")
    assert code == 2 and "--height" in err and "Traceback" not in err and out == ""


def test_with_the_model_a_bucket_flight_that_hits_the_bar_is_refused(capsys):
    lab = ROOT / "profiles" / "lab.yaml"
    code, out, err = run(capsys, "plan", "--profile", str(lab), "--object", "disc14", "--bucket", "bucket1",
                         "--height", "0.5", "--json")
    assert code == 2 and "too low over the bar" in err and out == ""


def test_an_unreachable_explicit_target_predicts_the_flight_its_command_makes(capsys):
    # 0.7 m is within the calibration flicks (the lightest reach 0.78 m; beyond that the planner refuses, see
    # test_units_strict.py) but above what the 43 g disc's flicks reached (0.57 m)
    lab = ROOT / "profiles" / "lab.yaml"
    code, out, err = run(capsys, "plan", "--profile", str(lab), "--object", "disc43", "--height", "0.7",
                         "--range", "0.5", "--json")
    assert code == 0, err
    d = json.loads(out)
    assert d["target_height_m"] == pytest.approx(0.7) and d["target_range_m"] == pytest.approx(0.5)
    assert d["target_landing_m"] == pytest.approx(0.5, abs=1e-3)  # arm still: the requested flight lands at R
    assert d["predicted_height_m"] < 0.6  # disc43's calibrated flicks do not reach 0.7 m: the plan says what they do
    assert any("calibrated flight" in n for n in d["notes"])
    f = load_profile(lab).profile.finger
    assert math.radians(d["alpha_i_deg"]) <= f.alpha_i_range[1] + 1e-12
    assert f.alpha_f_range[0] - 1e-12 <= math.radians(d["alpha_f_deg"]) <= f.alpha_f_range[1] + 1e-12
