"""Campaigns: the batch runner, the store's durability under SIGKILL, worker independence, reports, bad input."""

from __future__ import annotations

import json
import math
import os
import random
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import pytest

from flickctl.cli import main

ROOT = Path(__file__).resolve().parents[1]
LAB = ROOT / "profiles" / "lab.yaml"

CAMPAIGN = """\
name: small
profile: {profile}
backend: sim
trials: {trials}
base_seed: 77
paper_table: table2
cells:
  - {{object: disc14, bucket: bucket1}}
  - {{object: disc24, alpha_i: 20 deg, alpha_f: -10 deg, arm_speed: 0.5 m/s}}
"""


def write_campaign(tmp_path, trials=2, name="small.yaml", **edits) -> Path:
    text = CAMPAIGN.format(profile=LAB, trials=trials)
    for old, new in edits.items():
        text = text.replace(old, new)
    p = tmp_path / name
    p.write_text(text)
    return p


def run(capsys, *args):
    code = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


def comparable(results: list[dict]) -> dict:
    keep = ("outcome", "bucket", "landing_x_m", "max_height_m", "range_m", "seed", "alpha_i_deg", "alpha_f_deg")
    return {r["trial_index"]: {k: r["result"][k] for k in keep} for r in results}


def store_trials(path: Path, cid: str) -> list[dict]:
    from flickctl.support.store import open_store

    with open_store(path, create=False) as st:
        return [{**t, "trial_index": t["trial_index"]} for t in st.trials(cid)]


def test_batch_json_report(capsys, tmp_path):
    camp = write_campaign(tmp_path)
    code, out, err = run(capsys, "batch", camp, "--store", tmp_path / "s.sqlite", "--json")
    assert code == 0, err
    rep = json.loads(out)
    assert rep["planned_trials"] == 4 and rep["finished_trials"] == 4
    assert len(rep["cells"]) == 2
    for c in rep["cells"]:
        for key in ("object", "target", "trials", "successes", "outcomes", "height_mae_m", "range_mae_m"):
            assert key in c
        assert c["trials"] == 2 and sum(c["outcomes"].values()) == 2
    assert rep["cells"][0]["target"] == {"bucket": "bucket1"}
    assert rep["cells"][0]["height_mae_m"] is not None  # a planned cell has a target apex
    # runs and report read the same store
    code, out, _ = run(capsys, "runs", "--store", tmp_path / "s.sqlite", "--json")
    listed = json.loads(out)
    assert listed[0]["campaign_id"] == rep["campaign_id"] and listed[0]["finished_trials"] == 4
    for fmt in ("markdown", "csv", "json"):
        code, out, err = run(capsys, "report", rep["campaign_id"], "--store", tmp_path / "s.sqlite", "--format", fmt)
        assert code == 0, err
        assert "disc14" in out
    plots = tmp_path / "plots"
    plots.mkdir()
    code, out, err = run(capsys, "report", rep["campaign_id"], "--store", tmp_path / "s.sqlite", "--plot", plots)
    assert code == 0, err
    names = sorted(p.name for p in plots.iterdir())
    assert "landings-bucket1.png" in names and any(n.startswith("cell00-disc14") for n in names)


def test_results_do_not_depend_on_the_number_of_workers(tmp_path):
    from flickctl.api import run_batch

    camp = write_campaign(tmp_path)
    one = run_batch(camp, store=tmp_path / "one.sqlite", workers=1)
    two = run_batch(camp, store=tmp_path / "two.sqlite", workers=2)
    assert comparable(store_trials(tmp_path / "one.sqlite", one["campaign_id"])) == \
        comparable(store_trials(tmp_path / "two.sqlite", two["campaign_id"]))


def test_sigkill_at_random_points_loses_and_duplicates_nothing(tmp_path):
    from flickctl.api import run_batch
    from flickctl.support.store import open_store

    camp = write_campaign(tmp_path, trials=3)
    reference = run_batch(camp, store=tmp_path / "ref.sqlite")
    ref = comparable(store_trials(tmp_path / "ref.sqlite", reference["campaign_id"]))
    store = tmp_path / "killed.sqlite"
    env = {**os.environ, "COLUMNS": "200"}
    rng = random.Random(20261213)
    cid = None
    kills = 0
    for attempt in range(13):
        args = [sys.executable, "-m", "flickctl", "batch", "--store", str(store), "--json"]
        args += ["--resume", cid] if cid else [str(camp)]
        proc = subprocess.Popen(args, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        # 12 runs are SIGKILLed at a random moment; the 13th runs to the end, so that a loaded machine (where
        # 12 short runs may not finish 6 trials) still ends with the whole campaign to compare
        deadline = time.time() + rng.uniform(1.0, 3.0) if attempt < 12 else math.inf
        while time.time() < deadline and proc.poll() is None:
            time.sleep(0.05)
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGKILL)
            kills += 1
        proc.wait()
        if cid is None and store.exists():
            with open_store(store, create=False) as st:
                camps = st.campaigns()
                cid = camps[0]["campaign_id"] if camps else None
        if cid is not None:
            with open_store(store, create=False) as st:
                if not st.missing_trials(cid):
                    break
    assert cid is not None
    assert kills >= 1  # at least one run really died mid-campaign
    with open_store(store, create=False) as st:
        assert not st.missing_trials(cid)
        got = st.trials(cid)
    assert sorted(t["trial_index"] for t in got) == list(range(6))  # each planned trial once
    assert comparable([{**t} for t in got]) == ref


@pytest.mark.parametrize(
    ("edit", "words"),
    [
        ({"object: disc14": "object: disc99"}, "cells[0].object: unknown object 'disc99'"),
        ({"bucket: bucket1": "bucket: bucket9"}, "cells[0].bucket: unknown bucket 'bucket9'"),
        ({"trials: 2": "trials: 0"}, "trials: Input should be greater than 0"),
        ({"cells:": "colour: red\ncells:"}, "colour: Extra inputs are not permitted"),
    ],
)
def test_bad_campaigns_write_nothing(capsys, tmp_path, edit, words):
    camp = write_campaign(tmp_path, **edit)
    store = tmp_path / "s.sqlite"
    code, out, err = run(capsys, "batch", camp, "--store", store)
    # the words follow the file's name, so a word of the temp path cannot satisfy the check
    assert code == 2 and err.startswith(f"error: {camp}: {words}") and "Traceback" not in err
    assert not store.exists()


def test_unreadable_newer_and_locked_stores_are_clean_errors(capsys, tmp_path_factory):
    # a folder and file names that carry none of the words checked below (tmp_path would hold the test's name)
    folder = tmp_path_factory.mktemp("w")
    camp = write_campaign(folder)
    junk = folder / "a.sqlite"
    junk.write_bytes(b"this is junk" * 100)
    code, _, err = run(capsys, "batch", camp, "--store", junk)
    assert code == 2 and err == f"error: {junk}: not a flickctl trial store (file is not a database)\n"
    assert junk.read_bytes() == b"this is junk" * 100
    # a store from a newer flickctl
    newer = folder / "b.sqlite"
    from flickctl.support.store import FORMAT_VERSION, open_store

    with open_store(newer):
        pass
    con = sqlite3.connect(newer)
    con.execute("UPDATE meta SET value = '999' WHERE key = 'format_version'")
    con.commit()
    con.close()
    code, _, err = run(capsys, "runs", "--store", newer)
    assert code == 2 and err.startswith(f"error: {newer}: store format 999 is newer than this flickctl understands "
                                   f"({FORMAT_VERSION})")
    # a locked store
    locked = folder / "c.sqlite"
    with open_store(locked):
        pass
    holder = sqlite3.connect(locked, timeout=0.1)
    holder.execute("BEGIN EXCLUSIVE")
    try:
        from flickctl.api import run_batch
        from flickctl.support.store import StoreError

        with pytest.raises(StoreError) as ei:
            run_batch(camp, store=locked)
        assert ei.value.reason.startswith("store is locked by another process")
    finally:
        holder.rollback()
        holder.close()


def test_a_campaign_on_the_emulated_hardware_stores_the_same_records(tmp_path):
    import can  # noqa: F401 - python-can is a test dependency: missing, this test fails rather than skips

    from flickctl.api import run_batch

    # two cells whose landings lie well inside bucket 1 (a landing on a rim could go either way by a few mm)
    cells = {"  - {object: disc14, bucket: bucket1}\n": "  - {object: disc24, alpha_i: 30 deg, alpha_f: -5 deg, arm_speed: 0.75 m/s}\n",
             "alpha_i: 20 deg, alpha_f: -10 deg, arm_speed: 0.5 m/s": "alpha_i: 25 deg, alpha_f: -10 deg, arm_speed: 0.85 m/s"}
    sim = write_campaign(tmp_path, trials=1, name="sim.yaml", **cells)
    hw = write_campaign(tmp_path, trials=1, name="hw.yaml", **cells, **{
        "backend: sim": f"backend: hardware\nemulate: true\nhardware: {ROOT / 'hardware' / 'cell.yaml'}"})
    a = run_batch(sim, store=tmp_path / "a.sqlite")
    b = run_batch(hw, store=tmp_path / "b.sqlite")
    ta, tb = store_trials(tmp_path / "a.sqlite", a["campaign_id"]), store_trials(tmp_path / "b.sqlite", b["campaign_id"])
    assert set(ta[0]["result"]) <= set(tb[0]["result"])  # the same record, plus the loop timing
    for x, y in zip(ta, tb):
        assert x["result"]["outcome"] == y["result"]["outcome"] == "in_bucket"
        # the CAN path carries float32 angles and the contact dynamics amplify that a little; the 2 cm acceptance of
        # the hardware issue is tested on its own case in test_hardware_emulator.py
        assert abs(x["result"]["landing_x_m"] - y["result"]["landing_x_m"]) < 0.03
    assert tb[0]["result"]["provenance"]["backend"] == "hardware" and "loop_timing" in tb[0]["result"]


def test_a_landing_measured_with_tracker_is_refused_for_a_simulated_trial(capsys, tmp_path):
    # import-landing records measurements of a real cell's throws; on a real cell's trial it updates the outcome and
    # keeps the history (tests/test_results_safety.py). A simulated trial was measured by the plant: refused.
    import numpy as np

    from flickctl.domain.ballistics import parabola_from_height_range

    camp = write_campaign(tmp_path, trials=1)
    code, out, err = run(capsys, "batch", camp, "--store", tmp_path / "s.sqlite", "--json")
    cid = json.loads(out)["campaign_id"]
    before = store_trials(tmp_path / "s.sqlite", cid)
    # a measured flight (exported Tracker table) that comes down in bucket1 at 1.15 m
    par = parabola_from_height_range(0.6, 1.15)
    xs = np.linspace(0.05, 1.1, 40)
    table = tmp_path / "flight.txt"
    table.write_text("mass_A\nt\tx\ty\n" + "".join(f"{i * 0.01:.3f}\t{x:.5f}\t{float(par.z(x)):.5f}\n"
                                                    for i, x in enumerate(xs)))
    code, out, err = run(capsys, "import-landing", cid, 1, table, "--store", tmp_path / "s.sqlite", "--json")
    assert code == 2 and "was simulated" in err
    assert store_trials(tmp_path / "s.sqlite", cid) == before
    code, out, err = run(capsys, "import-landing", cid, 99, table, "--store", tmp_path / "s.sqlite")
    assert code == 2 and "no finished trial 99" in err
