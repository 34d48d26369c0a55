"""A planned throw as an operator types it (no --json): the default planner's plan carries the flight it predicts,
and the throw's table, which draws on that flight, prints instead of failing."""

from __future__ import annotations

import json
from pathlib import Path

from flickctl.cli import main

ROOT = Path(__file__).resolve().parents[1]
LAB = ROOT / "profiles" / "lab.yaml"


def test_plan_records_the_predicted_flight(capsys):
    code = main(["plan", "--profile", str(LAB), "--object", "disc24", "--bucket", "bucket1", "--json"])
    out, err = capsys.readouterr()
    assert code == 0, err
    plan = json.loads(out)
    par = plan["parabola"]
    assert set(par) >= {"a", "b", "c"}
    # the parabola is the plan's own stationary flight: launched at launch_c_m, apex at the predicted height
    assert abs(par["c"] - plan["launch_c_m"]) < 1e-9
    apex = par["c"] - par["b"] ** 2 / (4 * par["a"])
    assert abs(apex - plan["predicted_height_m"]) < 1e-6


def test_planned_throw_prints_its_table(capsys):
    code = main(["throw", "--profile", str(LAB), "--object", "disc24", "--bucket", "bucket1", "--no-noise"])
    out, err = capsys.readouterr()
    assert code == 0, err
    assert "disc24: alpha_i" in out
