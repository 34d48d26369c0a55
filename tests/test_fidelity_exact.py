"""The fast plant where it must equal the reference exactly (issue 18, second pass).

Before the object leaves the finger the fast plant runs the reference's physics bit for bit (it only keeps the bar
and the buckets out of the world, which nothing can touch then); after it, the object flies alone, and each coarse
step ends where the reference's fine steps would have put it (gravity and the drag integrated per fine step).
The reference is chaotic at the nanometre in its contact phases (simulation/README.md, "The fast plant"), so these
are the two properties that keep the fast plant's landings on the reference's."""

from __future__ import annotations

import math

import pytest

from flickctl.api import load_model
from flickctl.domain.profile import load_profile
from flickctl.domain.setup import throw_setup
from flickctl.services.controller import ThrowController, ThrowParams
from flickctl.services.fidelity import throw_jobs
from flickctl.services.throwing import throw_once
from flickctl.sim.noise import NoiseModel
from flickctl.sim.plant import BulletPlant, PlantSettings


@pytest.fixture(scope="module")
def lp():
    return load_profile("profiles/lab.yaml")


def _periods(lp, settings, job, until_detached: int | None = None):
    """Every control period's cell state and the object's pose and velocity; for the fast plant until it takes the
    finger out, for the reference for ``until_detached`` periods."""
    params = ThrowParams(job["alpha_i"], job["alpha_f"], job["arm_speed"], approach_speed=job["approach_speed"])
    setup, far = throw_setup(lp.world, job["object"], params.alpha_i, job["seed"],
                             approach_speed=params.approach_speed)
    ctl = ThrowController(lp.world, params, setup, far)
    rows = []
    with BulletPlant(lp.world, settings=settings, noise=NoiseModel.default()) as plant:
        s = plant.reset(setup)
        c = plant._client
        while s.t < 2.0:
            plant.send(ctl.update(s))
            s = plant.step()
            if plant._detached is not None:
                break
            rows.append((s, c.getBasePositionAndOrientation(plant.obj), c.getBaseVelocity(plant.obj)))
            if until_detached is not None and len(rows) >= until_detached:
                break
        detached = plant._detached is not None
    return rows, detached


def test_the_fast_plant_is_the_reference_bit_for_bit_until_the_finger_leaves(lp):
    # a tuning seed (9000+), never an acceptance seed
    job = throw_jobs(lp, [9160], load_model(lp, required=True))[0]
    fast, detached = _periods(lp, PlantSettings.fast(), job)
    assert detached and len(fast) > 150  # approach, scoop, carry and flick, then the object left the finger
    ref, _ = _periods(lp, PlantSettings.reference(), job, until_detached=len(fast))
    assert len(ref) == len(fast)
    first_diff = next((k for k, (a, b) in enumerate(zip(ref, fast, strict=True)) if a != b), None)
    assert first_diff is None, f"the fast plant departs from the reference at period {first_diff}"


@pytest.mark.parametrize(("obj", "ai", "af", "v"), [("disc24", 30, 0, 0.5), ("pcb1", 25, -5, 0.8)])
def test_the_coarse_flight_lands_where_the_fine_steps_do(lp, obj, ai, af, v):
    """On the open table (the longest flights, drag on): the landing within 50 um, the apex within 0.2 mm (the
    fast plant samples the path once per control period, the reference every physics step)."""
    out = {}
    for name, settings in (("reference", PlantSettings.reference(obstacles=False)),
                           ("fast", PlantSettings.fast(obstacles=False))):
        with BulletPlant(lp.world, settings=settings, noise=NoiseModel.default()) as plant:
            r = throw_once(plant, lp, obj, ThrowParams(math.radians(ai), math.radians(af), v), 0)
            out[name] = r.outcome
            if name == "fast":
                assert plant.periods["alone_coarse"] > 50  # it did fly alone on the coarse step
    a, b = out["reference"], out["fast"]
    assert a.outcome == b.outcome and a.landing_x_m is not None and a.range_m > 0.5
    assert abs(b.landing_x_m - a.landing_x_m) < 5e-5, (a.landing_x_m, b.landing_x_m)
    assert abs(b.max_height_m - a.max_height_m) < 2e-4, (a.max_height_m, b.max_height_m)


def test_an_unknown_fidelity_fails_a_collection_before_any_flick(lp, tmp_path):
    from flickctl.api import calibration_collect
    from flickctl.errors import FlickctlError

    out = tmp_path / "flicks.csv"
    with pytest.raises(FlickctlError, match="unknown fidelity 'rough'; choose one of reference, fast"):
        calibration_collect(lp, out, samples=1, fidelity="rough")
    assert not out.exists() or out.stat().st_size == 0
