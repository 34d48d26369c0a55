"""The fast plant against the reference (issue 18): named fidelities, the flick key's rule, a small equality
bench, the fidelity in every result's provenance, and the time-step test for fast."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import pybullet  # noqa: F401 - a core dependency: without it this module errors, it never skips
import pytest

from flickctl.api import load_model, run_throws
from flickctl.domain.profile import load_profile
from flickctl.services.calibration.modelfile import flick_key, plant_fields
from flickctl.services.controller import ThrowParams
from flickctl.services.fidelity import compare
from flickctl.services.throwing import throw_once
from flickctl.sim.noise import NoiseModel
from flickctl.sim.plant import BulletPlant, PlantSettings


@pytest.fixture(scope="module")
def lp():
    return load_profile("profiles/lab.yaml")


def test_reference_is_todays_plant_and_fast_only_changes_the_stepping():
    ref, fast = PlantSettings.reference(), PlantSettings.fast()
    assert ref == PlantSettings() and ref.fidelity == "reference" and not ref.multirate
    assert fast.fidelity == "fast" and fast.multirate
    # the physics where it runs is the reference's
    for name in ("physics_dt", "solver_iterations", "drag", "object_margin", "blade_margin", "arm_mass", "arm_force"):
        assert getattr(fast, name) == getattr(ref, name), name


def test_the_flick_key_leaves_the_fidelity_out_but_not_the_physics(lp):
    keyed = plant_fields()
    assert "plant.fidelity" not in keyed and "plant.detach_after" not in keyed
    assert keyed["plant.physics_dt"] == PlantSettings().physics_dt
    # the shipped model, collected at the reference, still fits the profile (and so plans fast campaigns)
    model = load_model(lp, required=True)
    assert model is not None
    key = flick_key(lp.profile, {"objects": ["disc24"], "simulated": True, "scooped": False})
    assert not any(k.startswith("plant.fidelity") for k in key["fields"])


def test_an_unknown_fidelity_is_one_line_and_exit_2():
    r = subprocess.run([sys.executable, "-m", "flickctl", "throw", "--object", "disc24", "--alpha-i", "30",
                        "--alpha-f", "0", "--fidelity", "rough"], capture_output=True, text=True)
    assert r.returncode == 2
    assert "unknown fidelity 'rough'; choose one of reference, fast" in r.stderr
    assert "Traceback" not in r.stderr


def test_the_fidelity_is_in_the_provenance_and_the_fast_plant_flies_the_object_alone(lp):
    res = run_throws(lp, "disc24", math.radians(30), 0.0, 0.5, fidelity="fast")
    assert res[0]["provenance"]["fidelity"] == "fast"
    ref = run_throws(lp, "disc24", math.radians(30), 0.0, 0.5)
    assert ref[0]["provenance"]["fidelity"] == "reference"
    with BulletPlant(lp.world, settings=PlantSettings.fast(), noise=NoiseModel.default()) as plant:
        throw_once(plant, lp, "disc24", ThrowParams(math.radians(30), 0.0, 0.5), 0)
        assert plant.periods["alone_coarse"] > 50 and plant.periods["alone_fine"] > 0


def test_a_small_equality_bench(lp):
    """Two throws of the bench (tuning seeds, not the acceptance seeds): same outcome kind, apex and landing within
    the acceptance's 1 cm."""
    res = compare(lp, [9040, 9047], load_model(lp, required=True))
    assert res["throws"] == 2 and res["same_outcome"] == 2, res["rows"]
    for key in ("apex", "landing"):
        assert res[key]["n"] == 0 or res[key]["max_m"] <= 0.01, res[key]
    assert set(res["real_time_factor"]) == {"reference", "fast"}


def _open_throw(lp, settings, ai=20, af=0):
    with BulletPlant(lp.world, settings=settings, noise=NoiseModel.default()) as plant:
        return throw_once(plant, lp, "disc24", ThrowParams(math.radians(ai), math.radians(af), 0.0), 0).outcome


@pytest.mark.slow
@pytest.mark.parametrize(("ai", "af"), [(20, 0), (30, 0), (25, 5)])
def test_halving_the_fine_step_of_the_fast_plant_changes_little(lp, ai, af):
    """Like test_sim_physics' time-step test, for fast: the fine phases at 1/4000 s and at 1/8000 s."""
    coarse = _open_throw(lp, PlantSettings.fast(obstacles=False), ai, af)
    fine = _open_throw(lp, PlantSettings.fast(obstacles=False, physics_dt=1 / 8000), ai, af)
    assert coarse.outcome == fine.outcome and coarse.outcome in ("short", "long")
    assert abs(fine.max_height_m / coarse.max_height_m - 1) < 0.03
    assert abs(fine.range_m / coarse.range_m - 1) < 0.03


def test_fast_results_serialise(lp):
    res = run_throws(lp, "disc24", math.radians(30), 0.0, 0.5, fidelity="fast")
    json.dumps(res)
