"""A campaign cell's ``world:`` override (issue 17, deliver 2): the plant throws an object the catalog gets wrong,
while the planner and the controller keep the catalog's."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from flickctl.cli import main

ROOT = Path(__file__).resolve().parents[1]
LAB = ROOT / "profiles" / "lab.yaml"

# two cells on the same target, the second with the plant's disc24 10 % heavier than the catalog's 24 g
CAMPAIGN = """\
name: world
profile: {profile}
backend: sim
trials: 1
base_seed: 77
open_table: true
cells:
  - {{object: disc24, bucket: bucket1}}
  - {{object: disc24, bucket: bucket1, world: {{mass: 26.4 g}}}}
"""


def write(tmp_path, name="world.yaml", **edits) -> Path:
    text = CAMPAIGN.format(profile=LAB)
    for old, new in edits.items():
        assert old in text, old
        text = text.replace(old, new)
    p = tmp_path / name
    p.write_text(text)
    return p


def run_jobs(camp, lp, plans, cells) -> list[tuple[dict, float]]:
    """Run the first trial of each of ``cells`` through the campaign's in-process trial runner (one plant, reused
    as a worker reuses it; the fast plant), all on the seed of the campaign's first trial, and return (result, the
    simulated body's mass [kg]) for each."""
    from flickctl.services import campaign as cm

    trials = cm.planned_trials(camp)
    cm._init_worker(lp, camp.open_table, {"name": "sim", "fidelity": "fast"}, child=False)
    out = []
    try:
        for ci in cells:
            t = next(t for t in trials if t["cell_index"] == ci)
            p = plans[ci]
            job = {**t, "seed": trials[0]["seed"], "alpha_i": p["alpha_i"], "alpha_f": p["alpha_f"],
                   "arm_speed": p["arm_speed"], "approach_speed": p["approach_speed"], "plan": p["plan"]}
            result = cm._run_trial(job)
            plant = cm._worker["plant"]
            mass = plant._client.getDynamicsInfo(plant.obj, -1)[0]  # what pybullet integrated
            out.append((result, mass))
    finally:
        cm._close_worker()
    return out


def test_the_plan_is_the_catalogs_and_the_plant_throws_the_world(tmp_path):
    from flickctl.services.campaign import cell_plans, load_campaign

    camp, lp, _ = load_campaign(write(tmp_path))
    assert camp.cells[1].world is not None and camp.cells[1].world.mass == pytest.approx(0.0264)  # SI in code
    plans = cell_plans(camp, lp, store=tmp_path / "empty.sqlite")
    # the planner plans with the catalog's object: the overridden cell's plan is the plain cell's, byte for byte
    assert json.dumps(plans[1], sort_keys=True) == json.dumps(plans[0], sort_keys=True)
    assert lp.profile.object("disc24").mass == pytest.approx(0.024)  # the catalog is untouched

    # world, catalog, world again on one reused plant (the same seed: the same noise draw, so the same mass scale)
    (w1, m_w1), (c, m_c), (w2, m_w2) = run_jobs(camp, lp, plans, [1, 0, 1])
    assert m_w1 == pytest.approx(1.1 * m_c, rel=1e-9)  # the plant's object is the world's, 10 % heavier
    assert m_w2 == m_w1  # and the catalog cell between them did not keep the override, nor lose it
    assert w1["seed"] == c["seed"] == w2["seed"]
    # a real change in the physics: the heavier disc lands elsewhere than the catalog's on the same seed and plan
    assert w1["landing_x_m"] is not None and c["landing_x_m"] is not None
    assert abs(w1["landing_x_m"] - c["landing_x_m"]) > 1e-3
    # deterministic: the same seed and override give the same flight again
    for key in ("outcome", "landing_x_m", "max_height_m", "sim_time_s"):
        assert w2[key] == w1[key], key
    # recorded with the trial: what the plant threw, beside the plan it was thrown with
    assert w1["provenance"]["world"] == {"mass": pytest.approx(0.0264)}
    assert "world" not in c["provenance"]


def test_the_override_is_part_of_the_campaigns_identity(tmp_path):
    from flickctl.api import run_batch
    from flickctl.support.store import StoreError, open_store

    # fixed finger parameters (no planning) and one throw
    camp = write(tmp_path, **{
        "  - {object: disc24, bucket: bucket1}\n": "",
        "bucket: bucket1, world:": "alpha_i: 20 deg, alpha_f: -10 deg, arm_speed: 0.5 m/s, world:"})
    store = tmp_path / "s.sqlite"
    rep = run_batch(camp, store=store, fidelity="fast")
    cid = rep["campaign_id"]
    assert rep["cells"][0]["target"]["world"] == {"mass": pytest.approx(0.0264)}
    with open_store(store) as st:
        (trial,) = st.trials(cid)
        assert trial["target"]["world"] == {"mass": pytest.approx(0.0264)}
        assert trial["result"]["provenance"]["world"] == {"mass": pytest.approx(0.0264)}
        planned = st.planned_trials(cid)[0]
        # a trial thrown with another override (or none) is not this campaign's trial: the store refuses it
        other = {**planned, "target": {**planned["target"], "world": {"mass": 0.030}}}
        with pytest.raises(StoreError, match="does not match the stored plan"):
            st.record_trial(cid, {**other, "trial_index": planned["trial_index"]}, trial["result"], 0.0)
        plain = {**planned, "target": {k: v for k, v in planned["target"].items() if k != "world"}}
        with pytest.raises(StoreError, match="does not match the stored plan"):
            st.record_trial(cid, plain, trial["result"], 0.0)


W = "world: {mass: 26.4 g}"


@pytest.mark.parametrize(
    ("edit", "words"),
    [
        ({W: "world: {mas: 26.4 g}"}, "cells[1].world.mas: Extra inputs are not permitted: unknown key 'mas'; "
                                      "did you mean 'mass'?"),
        ({W: "world: {mass: 0.0264}"}, "cells[1].world.mass: a bare number (0.0264) is ambiguous for an mass"),
        ({W: "world: {mass: '26.4'}"}, "cells[1].world.mass: a bare number ('26.4') is ambiguous"),
        ({W: "world: {mass: 26.4 mm}"}, "cells[1].world.mass: '26.4 mm' has a unit of length ('mm'); this field "
                                        "is a mass"),
        ({W: "world: {mass: 0 g}"}, "cells[1].world.mass: Input should be greater than 0"),
        ({W: "world: {mass: -3 g}"}, "cells[1].world.mass: Input should be greater than 0"),
        ({W: "world: {com_offset: [0.002, 0.0]}"}, "cells[1].world.com_offset[0]: a bare number (0.002) is "
                                                   "ambiguous for an length"),
        ({W: "world: {com_offset: [40 mm, 0 mm]}"}, "cells[1].world: the plant's disc24 would be com_offset lies "
                                                    "outside the object"),
        ({W: "world: {drag_coefficient: 4.5}"}, "cells[1].world.drag_coefficient: 4.5 is above the plausible "
                                                "maximum of 3"),
        ({W: "world: {}"}, "cells[1].world: world: names at least one of mass, com_offset, drag_coefficient"),
        ({"object: disc24, bucket: bucket1, world": "object: disc99, bucket: bucket1, world"},
         "cells[1].object: unknown object 'disc99'"),
    ],
)
def test_bad_overrides_are_one_line_errors(capsys, tmp_path, edit, words):
    camp = write(tmp_path, **edit)
    store = tmp_path / "s.sqlite"
    code = main(["batch", str(camp), "--store", str(store)])
    out, err = capsys.readouterr()
    # the words follow the file's name, so a word of the temp path cannot satisfy the check
    assert code == 2 and err.startswith(f"error: {camp}: {words}"), err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert not store.exists()


@pytest.mark.parametrize("emulate", ["false", "true"])
def test_a_hardware_backend_refuses_an_override(capsys, tmp_path, emulate):
    camp = write(tmp_path, **{"backend: sim": f"backend: hardware\nemulate: {emulate}"})
    store = tmp_path / "s.sqlite"
    code = main(["batch", str(camp), "--store", str(store)])
    out, err = capsys.readouterr()
    assert code == 2 and err.startswith(f"error: {camp}: cells[1].world: a world: override changes the simulated "
                                        "object, and backend hardware throws a real one"), err
    assert "a real object cannot be overridden" in err and "Traceback" not in err
    assert not store.exists()


def test_the_trial_runner_refuses_an_override_off_the_plant(tmp_path):
    """A Campaign built in code skips load_campaign's check; the trial runner refuses before it opens a backend."""
    from flickctl.errors import FlickctlError
    from flickctl.services import campaign as cm

    camp, lp, _ = cm.load_campaign(write(tmp_path))
    cm._init_worker(lp, True, {"name": "hardware", "emulate": True}, child=False)
    job = {**cm.planned_trials(camp)[1], "alpha_i": 0.3, "alpha_f": 0.0, "arm_speed": 0.0, "plan": None}
    try:
        with pytest.raises(FlickctlError, match="a real object cannot be overridden") as e:
            cm._run_trial(job)
        assert e.value.field == "cells[1].world" and "plant" not in cm._worker
    finally:
        cm._close_worker()


def test_a_resume_keeps_the_override_the_campaign_was_planned_with(tmp_path):
    """An override edited after the campaign started does not reach its remaining trials: a resume runs them with
    the stored plan's override (and says the file changed); the edited file is a new campaign (--replan)."""
    from flickctl.api import run_batch
    from flickctl.support.store import open_store

    camp = write(tmp_path, **{"  - {object: disc24, bucket: bucket1}\n": "",
                              "bucket: bucket1, world:": "alpha_i: 20 deg, alpha_f: -10 deg, world:"})
    store = tmp_path / "s.sqlite"
    cid = run_batch(camp, store=store, stop=lambda: True)["campaign_id"]  # planned, stopped before any throw
    camp.write_text(camp.read_text().replace("26.4 g", "30 g"))
    notices: list[str] = []
    run_batch(resume=cid, store=store, stop=lambda: True, on_notice=notices.append)
    assert any("changed" in n for n in notices)
    with open_store(store) as st:
        (missing,) = st.missing_trials(cid)
    assert missing["target"]["world"] == {"mass": pytest.approx(0.0264)}
