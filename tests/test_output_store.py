"""Managing the store from the command line: trials, runs --status, runs rm, id prefixes, and a campaign whose
process was killed shows as interrupted."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from flickctl.cli import main
from flickctl.support.store import open_store

ROOT = Path(__file__).resolve().parents[1]
LAB = ROOT / "profiles" / "lab.yaml"


def run(capsys, *args):
    code = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


def make_campaign(store: Path, name="small", n=3, finish=True, results=None) -> str:
    """A campaign written through the store API (no simulation): n trials of disc24 into bucket1."""
    planned = [{"trial_index": k, "cell_index": 0, "object": "disc24", "target": {"bucket": "bucket1"}, "seed": 100 + k}
               for k in range(n)]
    with open_store(store) as st:
        cid = st.create_campaign(name=name, campaign_file="/x/small.yaml", campaign_yaml="name: small\n",
                                 profile_path=str(LAB), profile_hash="h", model_hash=None, code_version="t",
                                 backend="sim", base_seed=100, planned=planned)
        for k, p in enumerate(planned):
            res = (results or {}).get(k) or {"outcome": "in_bucket", "bucket": "bucket1", "max_height_m": 0.58 + k / 100,
                                             "landing_x_m": 1.15}
            st.record_trial(cid, p, res, 1.0)
        if finish:
            st.set_status(cid, "finished")
    return cid


def test_trials_lists_index_seed_outcome_apex_landing(capsys, tmp_path):
    store = tmp_path / "s.sqlite"
    cid = make_campaign(store, results={1: {"outcome": "scoop_failed", "max_height_m": None, "landing_x_m": None},
                                        2: {"outcome": "short", "max_height_m": 0.5, "landing_x_m": 0.9,
                                            "landing_source": "tracker:t2.trk"}})
    code, out, err = run(capsys, "trials", cid, "--store", store, "--json")
    assert code == 0, err
    rows = json.loads(out)
    assert [r["trial_index"] for r in rows] == [0, 1, 2]
    assert [r["seed"] for r in rows] == [100, 101, 102]
    assert [r["outcome"] for r in rows] == ["in_bucket", "scoop_failed", "short"]
    assert rows[0]["apex_m"] == 0.58 and rows[0]["landing_m"] == 1.15 and rows[1]["landing_m"] is None
    assert [r["measured_by"] for r in rows] == ["plant", "plant", "tracker:t2.trk"]
    assert rows[0]["object"] == "disc24" and rows[0]["target"] == {"bucket": "bucket1"}
    code, out, err = run(capsys, "trials", cid, "--store", store)
    assert code == 0, err
    assert "scoop_failed" in out and "t2.trk" in out and "0.580" in out


def test_a_unique_prefix_is_accepted_and_an_ambiguous_one_refused(capsys, tmp_path):
    store = tmp_path / "s.sqlite"
    a = make_campaign(store)
    b = make_campaign(store)
    assert a != b
    common = os.path.commonprefix([a, b])
    code, out, err = run(capsys, "trials", a[:len(common) + 1], "--store", store, "--json")
    assert code == 0, err and json.loads(out)[0]["campaign_id"] == a
    code, out, err = run(capsys, "report", b[:len(common) + 1], "--store", store, "--json")
    assert code == 0, err
    assert json.loads(out)["campaign_id"] == b
    code, out, err = run(capsys, "trials", "c-", "--store", store)
    assert code == 2 and err.count("\n") == 1
    assert "is the start of 2 campaign ids" in err and a in err and b in err
    code, out, err = run(capsys, "trials", "c-1999", "--store", store)
    assert code == 2 and "unknown campaign 'c-1999'" in err


def test_runs_status_filter(capsys, tmp_path):
    store = tmp_path / "s.sqlite"
    done = make_campaign(store)
    open_ = make_campaign(store, finish=False)
    with open_store(store) as st:
        st.set_status(open_, "interrupted")
    code, out, err = run(capsys, "runs", "--store", store, "--status", "finished", "--json")
    assert code == 0, err
    assert [r["campaign_id"] for r in json.loads(out)] == [done]
    code, out, err = run(capsys, "runs", "--store", store, "--status", "interrupted", "--json")
    assert [r["campaign_id"] for r in json.loads(out)] == [open_]
    code, out, err = run(capsys, "runs", "--store", store, "--status", "gone")
    assert code == 2 and err.startswith("error: --status: unknown status 'gone'")
    code, out, err = run(capsys, "runs", "--store", store)
    assert code == 0 and done in out and open_ in out  # the whole ids


def test_runs_rm_with_yes_deletes_the_campaign_and_its_trials(capsys, tmp_path):
    store = tmp_path / "s.sqlite"
    keep = make_campaign(store)
    gone = make_campaign(store)
    code, out, err = run(capsys, "runs", "rm", gone, "--store", store, "--yes")
    assert code == 0, err
    assert out.strip() == f"deleted campaign {gone} and its 3 trials"
    with open_store(store, create=False) as st:
        assert [c["campaign_id"] for c in st.campaigns()] == [keep]
        assert len(st.trials(keep)) == 3
        n = st._conn.execute("SELECT count(*) FROM trials WHERE campaign_id = ?", (gone,)).fetchone()[0]
        m = st._conn.execute("SELECT count(*) FROM planned_trials WHERE campaign_id = ?", (gone,)).fetchone()[0]
        assert n == 0 and m == 0


def test_runs_rm_without_yes_needs_a_terminal(capsys, tmp_path, monkeypatch):
    store = tmp_path / "s.sqlite"
    cid = make_campaign(store)
    code, out, err = run(capsys, "runs", "rm", cid, "--store", store)  # pytest's stdin is not a TTY
    assert code == 2 and err.startswith("error: --yes: deleting needs a confirmation")
    with open_store(store, create=False) as st:
        assert len(st.campaigns()) == 1


def test_runs_rm_asks_and_no_keeps_it(capsys, tmp_path, monkeypatch):
    import typer

    store = tmp_path / "s.sqlite"
    cid = make_campaign(store)
    monkeypatch.setattr(sys.stdin, "isatty", lambda: True, raising=False)
    asked = []
    monkeypatch.setattr(typer, "confirm", lambda q, **kw: asked.append(q) or False)
    code, out, err = run(capsys, "runs", "rm", cid, "--store", store)
    assert code == 1 and asked and cid in asked[0] and "nothing deleted" in err
    with open_store(store, create=False) as st:
        assert len(st.campaigns()) == 1
    monkeypatch.setattr(typer, "confirm", lambda q, **kw: True)
    code, out, err = run(capsys, "runs", "rm", cid, "--store", store)
    assert code == 0, err
    with open_store(store, create=False) as st:
        assert st.campaigns() == []


CAMPAIGN = """\
name: long
profile: {profile}
backend: sim
trials: 40
base_seed: 5
cells:
  - {{object: disc24, alpha_i: 25 deg, alpha_f: -10 deg, arm_speed: 0.6 m/s}}
"""


def test_a_killed_campaign_shows_as_interrupted(capsys, tmp_path):
    """kill -9 of a running `flickctl batch`: its campaign stays 'running' in the store, but its process is gone, so
    `runs` (and `runs --status interrupted`) shows it as interrupted; while it runs it shows as running."""
    camp = tmp_path / "long.yaml"
    camp.write_text(CAMPAIGN.format(profile=LAB))
    store = tmp_path / "s.sqlite"
    proc = subprocess.Popen([sys.executable, "-m", "flickctl", "batch", str(camp), "--store", str(store), "--json"],
                            cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        deadline = time.time() + 120
        rows = []
        while time.time() < deadline and proc.poll() is None:
            time.sleep(0.2)
            if store.exists():
                code, out, err = run(capsys, "runs", "--store", store, "--json")
                rows = json.loads(out) if code == 0 else []
                if rows and rows[0]["finished_trials"] >= 1:
                    break
        assert proc.poll() is None, proc.stderr.read().decode()
        assert rows and rows[0]["status"] == "running" and rows[0]["pid"] == proc.pid
        cid = rows[0]["campaign_id"]
        code, out, err = run(capsys, "runs", "rm", cid, "--store", store, "--yes")
        assert code == 2 and "is running (process" in err  # a live campaign is not deleted
    finally:
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
    with open_store(store, create=False) as st:
        assert st.campaigns()[0]["status"] == "running"  # what the store says: nobody set it
    code, out, err = run(capsys, "runs", "--store", store, "--json")
    row = json.loads(out)[0]
    assert row["campaign_id"] == cid and row["status"] == "interrupted"
    code, out, err = run(capsys, "runs", "--store", store, "--status", "interrupted", "--json")
    assert [r["campaign_id"] for r in json.loads(out)] == [cid]
    code, out, err = run(capsys, "runs", "--store", store, "--status", "running", "--json")
    assert json.loads(out) == []
    code, out, err = run(capsys, "runs", "--store", store)
    assert "interrupted" in out and cid in out


def test_a_reused_pid_is_not_the_owner(tmp_path):
    """The owner is the PID *and* its start time: a later process with the same PID does not keep it running."""
    import socket

    from flickctl.support.store import _proc_start, owner_alive

    me = os.getpid()
    start = _proc_start(me)
    if start is None:
        pytest.skip("no /proc on this system: the start time cannot be read")
    assert owner_alive(me, socket.gethostname(), start) is True
    assert owner_alive(me, socket.gethostname(), start - 1) is False
    assert owner_alive(me, "some-other-host", start) is None


def test_the_store_grows_with_what_is_finished(tmp_path):
    """A 14-cell campaign of 100 000 trials per cell: the plan is 14 runs, not 1.4 million rows; each recorded
    trial adds its own plan row; the plan reads back whole and a trial that disagrees with it is still refused."""
    from flickctl.support.store import StoreError

    store = tmp_path / "big.sqlite"
    n = 100_000
    planned = [{"trial_index": c * n + k, "cell_index": c, "object": f"obj{c % 7}",
                "target": {"bucket": f"bucket{1 + c % 2}"}, "seed": 2000 + c * n + k}
               for c in range(14) for k in range(n)]
    with open_store(store) as st:
        cid = st.create_campaign(name="big", campaign_file=None, campaign_yaml=None, profile_path=None,
                                 profile_hash=None, model_hash=None, code_version=None, backend="sim",
                                 base_seed=2000, planned=planned)
        assert st._conn.execute("SELECT count(*) FROM plan_runs WHERE campaign_id = ?", (cid,)).fetchone()[0] == 14
        assert st._conn.execute("SELECT count(*) FROM planned_trials").fetchone()[0] == 0
        info = st.campaign(cid)
        assert info["planned_trials"] == 14 * n and info["missing_trials"] == 14 * n
        st.record_trial(cid, planned[n + 5], {"outcome": "short"}, 1.0)
        with pytest.raises(StoreError) as ei:
            st.record_trial(cid, {**planned[7], "seed": 1}, {"outcome": "short"}, 1.0)
        assert "does not match the stored plan" in ei.value.reason
        with pytest.raises(StoreError):
            st.record_trial(cid, {"trial_index": 14 * n}, {"outcome": "short"}, 1.0)
        missing = st.missing_trials(cid)
        assert len(missing) == 14 * n - 1 and missing[n + 5]["trial_index"] == n + 6
        assert st.planned_trials(cid)[n + 5] == {**planned[n + 5]}
        assert st.campaign(cid)["finished_trials"] == 1
    assert store.stat().st_size < 1_000_000  # the plan of 1.4 million trials in under a megabyte
