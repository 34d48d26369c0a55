"""The impact scoop (issue "The scoop the paper describes"): the approach speed as part of the command, the extension
from sensed contact, the carry within its measured acceleration limits, and the placed calibration flick."""

from __future__ import annotations

import csv
import dataclasses
import math
import subprocess
import sys
from pathlib import Path

import pybullet  # noqa: F401,E402 - a core dependency: without it this module errors, it never skips
import pytest

from flickctl.domain.port import CONTROL_PERIOD  # noqa: E402
from flickctl.domain.profile import load_profile  # noqa: E402
from flickctl.errors import FlickctlError  # noqa: E402
from flickctl.services.controller import (  # noqa: E402
    CARRY_ACCEL,
    CARRY_BRAKE,
    TERMINAL,
    State,
    ThrowController,
    ThrowParams,
    drive,
    placed_setup,
    throw_setup,
)
from flickctl.services.throwing import throw_once  # noqa: E402
from flickctl.sim.noise import NoiseModel  # noqa: E402
from flickctl.sim.plant import BulletPlant, PlantSettings  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
LAB = ROOT / "profiles" / "lab.yaml"
OPEN_TABLE = PlantSettings(obstacles=False)


@pytest.fixture(scope="module")
def lp():
    return load_profile(LAB)


@pytest.fixture(scope="module")
def plant(lp):
    with BulletPlant(lp.world, settings=OPEN_TABLE, noise=NoiseModel.none()) as p:
        yield p


def _scoop(plant, profile, obj, params, shift=0.0, seed=0):
    """A throw up to the flick command; the object lies ``shift`` further out than the controller is told."""
    setup, far = throw_setup(profile, obj, params.alpha_i, seed, approach_speed=params.approach_speed)
    ctl = ThrowController(profile, params, setup, far)  # knows the nominal place only
    moved = dataclasses.replace(setup, object_x0=setup.object_x0 + shift)
    drive(plant, moved, ctl, lambda: ctl.state in TERMINAL or ctl.state == State.FLICK, t_max=4.0)
    return ctl


def test_the_approach_speed_is_part_of_the_command(lp, plant):
    fast = _scoop(plant, lp.world, "disc24", ThrowParams(math.radians(25), 0.0, 0.5, approach_speed=0.7))
    default = _scoop(plant, lp.world, "disc24", ThrowParams(math.radians(25), 0.0, 0.5))
    assert fast.approach_speed == 0.7 and default.approach_speed == lp.profile.arm.approach_speed
    approach = [r for r in fast.log.rows if r.state == "approach"]
    assert all(r.cmd_arm_v == 0.7 for r in approach)
    assert approach[0].tcp_v == pytest.approx(0.7, abs=1e-3)  # the arm is at the approach speed from the start


@pytest.mark.parametrize("obj", ["disc24", "pcb1"])
def test_the_extension_starts_from_sensed_contact_when_the_object_lies_4_mm_further(lp, plant, obj):
    params = ThrowParams(math.radians(30), 0.0, 0.5)
    there = _scoop(plant, lp.world, obj, params)
    moved = _scoop(plant, lp.world, obj, params, shift=0.004)
    assert there.state == State.FLICK and moved.state == State.FLICK  # both scooped and carried to the flick
    ext = lambda c: next(r.tip_x for r in c.log.rows if r.state == "extend")  # noqa: E731
    # the extension followed the object, not its nominal place
    assert ext(moved) - ext(there) == pytest.approx(0.004, abs=0.0015)
    assert moved.touch_t is not None and moved.touch_t > there.touch_t


@pytest.mark.parametrize("v_arm", [0.0, 1.3])
def test_the_carry_keeps_the_object_within_the_measured_acceleration_limits(lp, plant, v_arm):
    params = ThrowParams(math.radians(30), 0.0, v_arm)
    ctl = _scoop(plant, lp.world, "disc24", params)
    assert ctl.state == State.FLICK
    carry = [r for r in ctl.log.rows if r.state == "carry"]
    steps = [b.cmd_arm_v - a.cmd_arm_v for a, b in zip(carry, carry[1:])]
    assert max(steps) <= CARRY_ACCEL * CONTROL_PERIOD + 1e-9
    assert min(steps) >= -CARRY_BRAKE * CONTROL_PERIOD - 1e-9
    assert carry[-1].proximity is not None  # still against the wall when the flick is commanded
    flick = next(r for r in ctl.log.rows if r.state == "flick")
    assert abs(flick.tcp_v - v_arm) < 0.05


def test_a_placed_object_starts_without_overlap_and_is_at_rest_against_the_wall(lp):
    world = lp.world
    sensor = world.finger.sensor
    with BulletPlant(world, settings=OPEN_TABLE, noise=NoiseModel.default()) as p:
        for obj, ai in (("disc14", 20), ("disc43", 40)):
            setup = placed_setup(world, obj, math.radians(ai), seed=3)
            p.reset(setup)
            c = p._client
            for body in (p.blade, p.body, p.table):
                gaps = [pt[8] for pt in c.getClosestPoints(p.obj, body, 0.01)]
                assert min(gaps) > -1e-6, (obj, body)  # no overlap anywhere at t = 0
            params = ThrowParams(math.radians(ai), 0.0, 0.0)
            from flickctl.services.controller import PlacedFlickController

            ctl = PlacedFlickController(world, params, setup)
            s = drive(p, setup, ctl, lambda: ctl.state != State.SETTLE, t_max=1.0)
            v, w = c.getBaseVelocity(p.obj)
            assert ctl.state == State.FLICK
            assert math.hypot(*v) < 0.005 and math.hypot(*w) < 0.5  # at rest when the flick is commanded
            assert s.proximity is not None and sensor.window_min <= s.proximity <= sensor.window_max
            assert abs(s.tcp_v) < 1e-9  # the arm never moved


def test_placed_flicks_fly(lp):
    with BulletPlant(lp.world, settings=OPEN_TABLE, noise=NoiseModel.default()) as p:
        for obj, ai, af in (("disc14", 40, 5), ("disc43", 20, -10)):
            r = throw_once(p, lp, obj, ThrowParams(math.radians(ai), math.radians(af), 0.0), 11, placed=True)
            assert r.outcome.outcome == "short" and r.outcome.max_height_m > 0.2
            assert list(r.controller.log.events) == ["flick", "done"]


def test_collect_refuses_to_resume_a_file_of_the_other_protocol(lp, tmp_path):
    from flickctl.services.calibration.collect import collect
    from flickctl.services.calibration.dataset import COLUMNS

    out = tmp_path / "flicks.csv"
    with open(out, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=COLUMNS)
        w.writeheader()
        w.writerow({k: "" for k in COLUMNS} | {"sample": 0, "outcome": "short", "protocol": "scooped"})
    with pytest.raises(FlickctlError, match="collected with --protocol scooped, not placed"):
        collect(lp, out, samples=2, protocol="placed")
    with pytest.raises(FlickctlError, match="unknown protocol"):
        collect(lp, out, samples=2, protocol="dropped")


def test_collect_records_the_protocol_per_row(lp, tmp_path):
    from flickctl.services.calibration.collect import collect
    from flickctl.services.calibration.dataset import read_rows

    out = tmp_path / "flicks.csv"
    collect(lp, out, samples=1, protocol="placed")
    rows = read_rows(out)
    assert [r["protocol"] for r in rows] == ["placed"] and rows[0]["outcome"] == "short"


def test_sim_scoop_map_cli(tmp_path):
    fig = tmp_path / "map.png"
    cmd = [sys.executable, "-m", "flickctl", "sim", "scoop-map", "--profile", str(LAB), "--object", "disc24",
           "--speeds", "0.5", "--alpha-i", "25", "--seeds", "1", "--plot", str(fig)]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr
    assert "1/1" in proc.stdout and fig.stat().st_size > 1000
    bad = subprocess.run([*cmd[:-2], "--speeds", "0.5,-1"], capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert bad.returncode == 2 and "approach speeds must be positive" in bad.stderr
    assert "Traceback" not in bad.stderr
