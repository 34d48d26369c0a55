"""Physics credibility of the pybullet plant (the simulated-cell issue's acceptance list).

The default run keeps a quick version of each check; ``pytest -m slow`` runs the wider sweeps. Checks that the plant
does not meet yet are marked ``xfail(strict=True)`` with the measured reason, so they flag the day they pass.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pybullet  # noqa: F401 - a core dependency: without it this module errors, it never skips
import pytest

from flickctl.domain.profile import LoadedProfile, load_profile, parse_profile
from flickctl.services.controller import ThrowParams
from flickctl.services.throwing import throw_once
from flickctl.sim.noise import NoiseModel
from flickctl.sim.plant import BulletPlant, PlantSettings
from flickctl.support.yamlfile import plain, read_yaml

ROOT = Path(__file__).resolve().parents[1]
LAB = ROOT / "profiles" / "lab.yaml"
OPEN_TABLE = PlantSettings(obstacles=False)  # the calibration set-up: no bar or buckets in the way


@pytest.fixture(scope="module")
def lp():
    return load_profile(LAB)


def throw(lp, obj, ai, af, v=0.0, seed=0, noise=None, settings=OPEN_TABLE):
    with BulletPlant(lp.profile, settings=settings, noise=noise) as plant:
        return throw_once(plant, lp, obj, ThrowParams(math.radians(ai), math.radians(af), v), seed)


def scooped(result) -> bool:
    return "carry" in result.controller.log.events


@pytest.mark.parametrize(("alpha_i", "scoops"), [(20, True), (30, True), (60, False), (70, False)])
def test_the_plant_scoops_shallow_and_fails_steep(lp, alpha_i, scoops):
    """The paper's direction (Sec. II-A): shallow angles of attack scoop, steep ones push the object away. This is
    the plant's own verdict; Eq. (1) is checked on its own mechanics in tests/test_scoop.py, not against the plant
    (its limit with the real blade friction, 73 deg, lies above the plant's: simulation/README.md)."""
    r = throw(lp, "disc24", alpha_i, 0.0)
    assert scooped(r) is scoops


def test_heavier_objects_fly_lower_for_the_same_command(lp):
    light = throw(lp, "disc14", 20, -5).outcome
    heavy = throw(lp, "disc43", 20, -5).outcome
    assert light.max_height_m > heavy.max_height_m + 0.05
    assert light.range_m > heavy.range_m


def test_flights_are_of_the_papers_order(lp):
    o = throw(lp, "disc24", 20, -5).outcome
    assert 0.2 < o.max_height_m < 0.9
    assert o.fit_rmse_m < 0.005  # the free flight is a parabola (drag bends it a little)


@pytest.mark.parametrize(("obj", "ai", "af"), [("disc24", 20, 0), ("disc24", 20, -10)])
def test_arm_speed_adds_v_times_t_and_keeps_the_height(lp, obj, ai, af):
    still = throw(lp, obj, ai, af, 0.0).outcome
    moving = throw(lp, obj, ai, af, 0.5).outcome
    predicted = still.range_m + 0.5 * still.flight_time_s
    assert abs(moving.range_m - predicted) < 0.05 * predicted
    assert abs(moving.max_height_m - still.max_height_m) < 0.01


def test_five_seeded_trials_land_within_3_cm(lp):
    with BulletPlant(lp.profile, settings=OPEN_TABLE, noise=NoiseModel.default()) as plant:
        outs = [throw_once(plant, lp, "disc24", ThrowParams(math.radians(20), 0.0, 0.0), s).outcome for s in range(5)]
    assert all(o.outcome in ("short", "long") for o in outs)  # all flew (no bucket on the open table)
    assert np.std([o.landing_x_m for o in outs]) < 0.03
    assert len({round(o.landing_x_m, 6) for o in outs}) == 5  # the noise did act


def _profile_with(lp, edit) -> LoadedProfile:
    data = plain(read_yaml(LAB))
    edit(data)
    return LoadedProfile(profile=parse_profile(data, str(LAB)), path=LAB)


def test_the_nut_weighted_object_flies_lower_when_its_nut_faces_the_wall(lp):
    """nut27's 3 g nut shifts its centre of mass 2.8 mm (profiles/lab.yaml); the trial's spin decides where it
    points. Toward the wall (nearer the finger's rotation axis) it leaves the flick slower and flies lower than a
    centred 27 g disc, away from the wall higher (the paper saw its nut object fly low)."""
    def variants(d):
        nut = d["objects"]["nut27"]
        d["objects"]["disc27"] = {**nut, "com_offset": ["0 mm", "0 mm"]}
        d["objects"]["nut27_wall"] = {**nut, "com_offset": ["-2.8 mm", "0 mm"]}
        d["objects"]["nut27_out"] = {**nut, "com_offset": ["2.8 mm", "0 mm"]}

    lp2 = _profile_with(lp, variants)
    wall = throw(lp2, "nut27_wall", 20, -5).outcome
    out = throw(lp2, "nut27_out", 20, -5).outcome
    disc = throw(lp2, "disc27", 20, -5).outcome
    assert wall.outcome == out.outcome == disc.outcome == "short"
    assert wall.max_height_m < disc.max_height_m - 0.003 < out.max_height_m - 0.006


def test_the_carton_lands_shorter_with_drag(lp):
    with_drag = throw(lp, "carton", 20, -5, settings=PlantSettings(obstacles=False, drag=True)).outcome
    no_drag = throw(lp, "carton", 20, -5, settings=PlantSettings(obstacles=False, drag=False)).outcome
    assert with_drag.range_m < no_drag.range_m - 0.01
    assert with_drag.max_height_m < no_drag.max_height_m


def test_a_throw_over_the_bar_into_a_bucket(lp):
    r = throw(lp, "disc24", 30, -10, 0.5, seed=0, noise=NoiseModel.default(), settings=PlantSettings())
    assert r.outcome.outcome == "in_bucket" and r.outcome.bucket == "bucket1"
    assert r.outcome.bar_cleared is True


def test_same_seed_same_json_except_wall_time():
    cmd = [sys.executable, "-m", "flickctl", "throw", "--profile", str(LAB), "--object", "disc24", "--alpha-i", "20",
           "--alpha-f", "0", "--arm-speed", "0.4", "--seed", "3", "--json"]
    outs = []
    for _ in range(2):
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120, cwd=ROOT,
                              env={**os.environ, "COLUMNS": "200"})
        assert proc.returncode == 0, proc.stderr
        d = json.loads(proc.stdout.splitlines()[0])
        for key in ("outcome", "scooped", "bucket", "max_height_m", "range_m", "flight_time_s", "landing_x_m",
                    "parabola", "seed", "sim_time_s", "wall_time_s"):
            assert key in d
        d.pop("wall_time_s")
        outs.append(d)
    assert outs[0] == outs[1]
    assert outs[0]["provenance"]["seed"] == 3 and outs[0]["provenance"]["profile_hash"]


# --- the wider sweeps -------------------------------------------------------------------------------------------------

@pytest.mark.slow
@pytest.mark.parametrize("obj", ["disc14", "disc24", "disc33", "disc43"])
def test_sweep_heights_are_of_the_papers_order(lp, obj):
    for ai in (20, 30):
        for af in (-10, 5):
            o = throw(lp, obj, ai, af).outcome
            assert o.outcome in ("short", "long"), (obj, ai, af, o.outcome)
            assert 0.2 < o.max_height_m < 0.9, (obj, ai, af, o.max_height_m)


@pytest.mark.slow
@pytest.mark.parametrize("obj", ["disc14", "disc43"])
def test_sweep_alpha_i_35_flies(lp, obj):
    o = throw(lp, obj, 35, 0).outcome
    assert o.outcome in ("short", "long")
    assert 0.2 < o.max_height_m < 0.9


@pytest.mark.slow
def test_sweep_alpha_i_40_flies(lp):
    assert scooped(throw(lp, "disc24", 40, 0))


@pytest.mark.slow
def test_sweep_ranges_are_of_the_papers_order(lp):
    for obj, ai, af in (("disc24", 20, 0), ("disc24", 30, 0), ("disc43", 25, 5), ("disc14", 20, -10)):
        o = throw(lp, obj, ai, af).outcome
        assert 0.2 < o.range_m < 1.0, (obj, ai, af, o.range_m)


@pytest.mark.slow
@pytest.mark.parametrize(("obj", "ai", "af"), [
    ("disc24", 20, 0),
    pytest.param("disc14", 30, -10, marks=pytest.mark.xfail(strict=True, reason=(
        "measured: apex within 0.8 % at 1/4000, 1/8000 and 1/16000 s, but the range moves -3.7 % then +5.9 %: not a "
        "step-size trend but the solver's scatter of the friction on the four blade contacts while the disc slides "
        "during a fast flick (release velocity x 1.24 vs 1.20 m/s), which the steep launch turns into range"))),
    ("disc43", 25, 5),
    ("disc14", 25, -10),
])
def test_halving_the_time_step_changes_little(lp, obj, ai, af):
    coarse = throw(lp, obj, ai, af).outcome
    fine = throw(lp, obj, ai, af, settings=PlantSettings(obstacles=False, physics_dt=1 / 8000)).outcome
    # both flew (short/long on the open table only says which side of the nearest bucket's range they came down)
    assert coarse.outcome in ("short", "long") and fine.outcome in ("short", "long")
    assert abs(fine.max_height_m / coarse.max_height_m - 1) < 0.03
    assert abs(fine.range_m / coarse.range_m - 1) < 0.03


@pytest.mark.slow
@pytest.mark.parametrize("alpha_i", [20, 30, 32.5, 35, 37.5, 40, 60])
def test_halving_the_time_step_keeps_the_scoop_verdict(lp, alpha_i):
    """Over the band where the verdicts used to flip (30-40 deg) and at the ends."""
    coarse = throw(lp, "disc24", alpha_i, 0)
    fine = throw(lp, "disc24", alpha_i, 0, settings=PlantSettings(obstacles=False, physics_dt=1 / 8000))
    assert scooped(coarse) == scooped(fine)


@pytest.mark.slow
@pytest.mark.parametrize("alpha_i", [25, 30])
def test_arm_speed_keeps_the_height_at_steeper_alpha_i(lp, alpha_i):
    still = throw(lp, "disc24", alpha_i, 0, 0.0).outcome
    moving = throw(lp, "disc24", alpha_i, 0, 0.5).outcome
    assert abs(moving.max_height_m - still.max_height_m) < 0.01
