"""The durable trial store (flickctl.support.store): round trip, idempotent records, clear errors, and SIGKILL durability."""

from __future__ import annotations

import os
import random
import shutil
import signal
import sqlite3
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from flickctl.errors import FlickctlError
from flickctl.support.store import FORMAT_VERSION, StoreError, TrialStore, default_store_path, open_store

ROOT = Path(__file__).resolve().parents[1]
YAML_TEXT = "name: demo\ntrials: 3\n"


def plan(n: int) -> list[dict]:
    return [{"trial_index": i, "cell_index": i % 2, "object": "card" if i % 2 else "coin",
             "target": {"bucket": f"b{i % 3}", "x_m": 0.1 * i}, "seed": 1000 + i} for i in range(n)]


def new_campaign(store: TrialStore, n: int = 5, name: str = "demo") -> str:
    return store.create_campaign(name=name, campaign_file="campaigns/demo.yaml", campaign_yaml=YAML_TEXT,
                                 profile_path="profiles/lab.yaml", profile_hash="p" * 64, model_hash="m" * 64,
                                 code_version="0.1.0+gtest", backend="sim", base_seed=1000, planned=plan(n))


def result_for(p: dict) -> dict:
    return {"trial_index": p["trial_index"], "outcome": "in_bucket", "range_m": 0.25 + p["trial_index"],
            "seed": p["seed"], "nested": {"list": [1, 2.5, None]}}


def test_round_trip_and_resume(tmp_path):
    path = tmp_path / "deep" / "store.sqlite"  # the folder is created
    with open_store(path) as store:
        cid = new_campaign(store, 5)
        assert cid.startswith("c-") and len(cid) == len("c-YYYYMMDD-HHMMSS-xxxx")
        assert [p["trial_index"] for p in store.missing_trials(cid)] == [0, 1, 2, 3, 4]
        assert store.missing_trials(cid)[3] == plan(5)[3]
        for p in store.missing_trials(cid)[:2]:
            assert store.record_trial(cid, p, result_for(p), 1.5) is True
        store.set_status(cid, "interrupted")

    with open_store(path, create=False) as store:
        c = store.campaign(cid)
        assert (c["status"], c["planned_trials"], c["finished_trials"], c["missing_trials"]) == ("interrupted", 5, 2, 3)
        assert (c["planned"], c["finished"]) == (5, 2)
        assert c["campaign_yaml"] == YAML_TEXT and len(c["campaign_hash"]) == 64 and c["finished_at"]
        assert (c["backend"], c["base_seed"], c["profile_hash"]) == ("sim", 1000, "p" * 64)
        missing = store.missing_trials(cid)
        assert [p["trial_index"] for p in missing] == [2, 3, 4]
        store.set_status(cid, "running")
        assert store.campaign(cid)["finished_at"] is None
        for p in missing:
            assert store.record_trial(cid, p, result_for(p), 0.5) is True
        store.set_status(cid, "finished")
        assert store.missing_trials(cid) == []
        trials = store.trials(cid)
        assert [t["trial_index"] for t in trials] == [0, 1, 2, 3, 4]
        t3 = trials[3]
        assert t3["result"] == result_for(plan(5)[3])
        assert (t3["status"], t3["outcome"], t3["seed"], t3["object"]) == ("done", "in_bucket", 1003, "card")
        assert t3["target"] == {"bucket": "b0", "x_m": 0.1 * 3} and t3["wall_time_s"] == 0.5
        assert t3["started_at"] <= t3["finished_at"]
        listing = store.campaigns()
        assert listing == [{"campaign_id": cid, "name": "demo", "campaign_file": "campaigns/demo.yaml",
                            "status": "finished", "planned_trials": 5, "finished_trials": 5,
                            "created_at": c["created_at"]}]

    with open_store(path, readonly=True) as ro:
        assert ro.campaign(cid)["finished_trials"] == 5
        with pytest.raises(StoreError, match="read-only"):
            ro.set_status(cid, "running")

    conn = sqlite3.connect(path)
    assert conn.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    assert conn.execute("SELECT value FROM meta WHERE key = 'format_version'").fetchone()[0] == FORMAT_VERSION
    conn.close()


def test_duplicate_record_is_ignored(tmp_path):
    with open_store(tmp_path / "s.sqlite") as store:
        cid = new_campaign(store, 3)
        p = plan(3)[1]
        assert store.record_trial(cid, p, {"outcome": "in_bucket", "v": 1}, 1.0) is True
        assert store.record_trial(cid, p, {"outcome": "hit_bar", "v": 2}, 2.0) is False
        trials = store.trials(cid)
        assert len(trials) == 1 and trials[0]["result"] == {"outcome": "in_bucket", "v": 1}  # first result wins
        assert store.campaign(cid)["finished_trials"] == 1


def test_record_must_match_the_plan(tmp_path):
    with open_store(tmp_path / "s.sqlite") as store:
        cid = new_campaign(store, 3)
        with pytest.raises(StoreError, match="not in the plan"):
            store.record_trial(cid, {"trial_index": 7}, {}, 1.0)
        with pytest.raises(StoreError, match="does not match the stored plan"):
            store.record_trial(cid, {**plan(3)[0], "seed": 5}, {}, 1.0)
        with pytest.raises(StoreError, match="planned twice"):
            store.create_campaign(name="x", campaign_file=None, campaign_yaml=None, profile_path=None,
                                  profile_hash=None, model_hash=None, code_version=None, backend="sim",
                                  base_seed=0, planned=plan(2) + plan(1))
        assert store.trials(cid) == [] and len(store.campaigns()) == 1


def test_unknown_campaign_names_it_and_lists_newest(tmp_path):
    with open_store(tmp_path / "s.sqlite") as store:
        with pytest.raises(StoreError, match="no campaigns"):
            store.campaign("c-nope")
        ids = [new_campaign(store, 1, name=f"n{k}") for k in range(3)]
        with pytest.raises(StoreError) as ei:
            store.missing_trials("c-nope")
        msg = str(ei.value)
        assert "'c-nope'" in msg and all(i in msg for i in ids) and str(tmp_path / "s.sqlite") in msg
        assert ei.value.exit_code == 2 and isinstance(ei.value, FlickctlError)
        with pytest.raises(StoreError, match="unknown campaign"):
            store.set_status("c-nope", "finished")
        with pytest.raises(StoreError, match="unknown campaign status"):
            store.set_status(ids[0], "paused")


def test_newer_format_version(tmp_path):
    path = tmp_path / "s.sqlite"
    open_store(path).close()
    conn = sqlite3.connect(path)
    conn.execute("UPDATE meta SET value = ? WHERE key = 'format_version'", (FORMAT_VERSION + 1,))
    conn.commit()
    conn.close()
    with pytest.raises(StoreError) as ei:
        open_store(path)
    assert ei.value.reason == (f"store format {FORMAT_VERSION + 1} is newer than this flickctl understands "
                               f"({FORMAT_VERSION}); upgrade flickctl")
    assert ei.value.file == str(path) and ei.value.exit_code == 2


def test_not_a_database(tmp_path):
    path = tmp_path / "notes.sqlite"
    path.write_text("this is a text file, not SQLite\n" * 100)
    for kwargs in ({}, {"create": False}, {"readonly": True}):
        with pytest.raises(StoreError) as ei:
            open_store(path, **kwargs)
        # the whole reason: "file is not a database" alone is sqlite's own text, which an unmapped error also carries
        assert ei.value.reason == "not a flickctl trial store (file is not a database)"
        assert ei.value.file == str(path)
    assert path.read_text().startswith("this is a text file")  # untouched

    other = tmp_path / "other.sqlite"
    conn = sqlite3.connect(other)
    conn.execute("CREATE TABLE stuff (x)")
    conn.commit()
    conn.close()
    with pytest.raises(StoreError, match="not a flickctl trial store"):
        open_store(other)


def test_missing_store_and_bad_folder(tmp_path):
    with pytest.raises(StoreError, match="no trial store") as ei:
        open_store(tmp_path / "absent.sqlite", create=False)
    assert not (tmp_path / "absent.sqlite").exists() and ei.value.file == str(tmp_path / "absent.sqlite")
    with pytest.raises(StoreError, match="no trial store"):
        open_store(tmp_path / "absent.sqlite", readonly=True)

    blocker = tmp_path / "runs"
    blocker.write_text("a file where the folder should be")
    with pytest.raises(StoreError, match="cannot create the store's folder"):
        open_store(blocker / "flickctl.sqlite")
    with pytest.raises(StoreError, match="is a folder"):
        open_store(tmp_path)


READ_ONLY_SCENARIO = textwrap.dedent("""
    import sys
    from pathlib import Path
    from flickctl.support.store import StoreError, open_store
    base = Path(sys.argv[1])
    planned = [{"trial_index": 0, "seed": 1}]
    def campaign(store):
        return store.create_campaign(name="x", campaign_file=None, campaign_yaml="a: 1", profile_path=None,
                                     profile_hash=None, model_hash=None, code_version=None, backend="sim",
                                     base_seed=1, planned=planned)
    def attempt(label, fn):
        try:
            fn()
            print(label, "OK")
        except StoreError as e:
            print(label, "StoreError", e.reason)
    (base / "ro").mkdir()
    (base / "ro").chmod(0o555)
    attempt("new-in-ro-folder", lambda: open_store(base / "ro" / "s.sqlite").close())
    with open_store(base / "arch" / "s.sqlite") as store:
        cid = campaign(store)
    (base / "arch" / "s.sqlite").chmod(0o444)
    (base / "arch").chmod(0o555)
    def write():
        with open_store(base / "arch" / "s.sqlite") as store:
            store.record_trial(cid, planned[0], {"outcome": "in_bucket"}, 1.0)
    attempt("write-ro-file", write)
    def view():
        with open_store(base / "arch" / "s.sqlite", readonly=True) as store:
            missing = store.missing_trials(cid)
            assert [m["trial_index"] for m in missing] == [0], missing
    attempt("view-ro-file", view)
    (base / "ro").chmod(0o755)
    (base / "arch").chmod(0o755)
""")


def test_read_only_location(tmp_path):
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    cmd = [sys.executable, "-c", READ_ONLY_SCENARIO, str(tmp_path)]
    if os.name == "posix" and os.geteuid() == 0:  # root ignores permissions: drop the capabilities that allow it
        setpriv = shutil.which("setpriv")
        if setpriv is None:
            pytest.skip("running as root without setpriv: file permissions are not enforced")
        caps = "-dac_override,-dac_read_search"
        cmd = [setpriv, f"--bounding-set={caps}", f"--inh-caps={caps}", *cmd]
    out = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=30)
    assert out.returncode == 0, out.stderr
    lines = dict(line.split(" ", 1) for line in out.stdout.splitlines())
    assert lines["new-in-ro-folder"].startswith("StoreError cannot open the store")
    assert lines["write-ro-file"].startswith("StoreError") and "read-only" in lines["write-ro-file"]
    assert lines["view-ro-file"] == "OK"  # an archived store in a read-only folder can still be viewed


def test_locked_store(tmp_path):
    path = tmp_path / "s.sqlite"
    with open_store(path) as store:
        cid = new_campaign(store, 3)
    holder = sqlite3.connect(path, isolation_level=None)
    holder.execute("BEGIN EXCLUSIVE")
    try:
        with open_store(path, busy_timeout=0.2) as store:
            assert len(store.missing_trials(cid)) == 3  # WAL: readers are not blocked by the writer
            t0 = time.monotonic()
            with pytest.raises(StoreError) as ei:
                store.record_trial(cid, plan(3)[0], {"outcome": "in_bucket"}, 1.0)
            waited = time.monotonic() - t0
            assert 0.15 < waited < 3.0
            assert "locked by another process" in ei.value.reason and "0.2 s" in ei.value.reason
            assert ei.value.file == str(path)
            with pytest.raises(StoreError) as ei:
                new_campaign(store, 1)
            # the reason, not str(): the store's path holds the test's name, which has the word "locked" in it
            assert ei.value.reason.startswith("store is locked by another process (gave up after 0.2 s waiting to ")
    finally:
        holder.execute("ROLLBACK")
        holder.close()
    with open_store(path) as store:  # usable again once the lock is gone, nothing half-written
        assert store.record_trial(cid, plan(3)[0], {"outcome": "in_bucket"}, 1.0) is True
        assert len(store.campaigns()) == 1


def test_default_store_path(monkeypatch, tmp_path):
    monkeypatch.delenv("FLICKCTL_STORE", raising=False)
    assert default_store_path() == Path("runs/flickctl.sqlite")
    monkeypatch.setenv("FLICKCTL_STORE", str(tmp_path / "env.sqlite"))
    assert default_store_path() == tmp_path / "env.sqlite"
    with open_store() as store:
        assert store.path == tmp_path / "env.sqlite"
    assert (tmp_path / "env.sqlite").exists()
    with open_store(tmp_path / "arg.sqlite") as store:  # an explicit argument wins over the environment
        assert store.path == tmp_path / "arg.sqlite"


CHILD = textwrap.dedent("""
    import sys, time
    from flickctl.support.store import open_store
    path, cid = sys.argv[1], sys.argv[2]
    with open_store(path, create=False) as store:
        for p in store.missing_trials(cid):
            res = {"trial_index": p["trial_index"], "outcome": "in_bucket", "pad": "x" * 2000}
            if store.record_trial(cid, p, res, 0.001):
                print(p["trial_index"], flush=True)
            time.sleep(0.001)
""")


def test_sigkill_loses_no_committed_trial(tmp_path):
    rng = random.Random()
    seed = rng.randrange(2**32)
    rng.seed(seed)
    path = tmp_path / "kill.sqlite"
    n = 3000
    with open_store(path) as store:
        cid = new_campaign(store, n)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    child = subprocess.Popen([sys.executable, "-c", CHILD, str(path), cid], stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, env=env, cwd=tmp_path)
    printed: list[int] = []
    try:
        want = rng.randint(3, 40)
        while len(printed) < want:
            line = child.stdout.readline()
            assert line, f"child ended early: {child.stderr.read().decode()}"
            printed.append(int(line))
        time.sleep(rng.uniform(0.0, 0.03))
        os.kill(child.pid, signal.SIGKILL)
        rest, _ = child.communicate(timeout=10)
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
    assert child.returncode == -signal.SIGKILL, f"child was not killed (seed {seed})"
    printed += [int(x) for x in rest.decode().splitlines(keepends=True) if x.endswith("\n")]

    with open_store(path, create=False) as store:
        done = [t["trial_index"] for t in store.trials(cid)]
        assert len(done) == len(set(done)), f"duplicates (seed {seed})"
        assert set(printed) <= set(done), f"lost committed trials {sorted(set(printed) - set(done))} (seed {seed})"
        # the child works in order; at most the one trial committed but not yet printed is extra
        assert done == list(range(len(done))) and len(done) - len(printed) in (0, 1), f"seed {seed}"
        missing = [p["trial_index"] for p in store.missing_trials(cid)]
        assert missing == list(range(len(done), n))
        assert store.campaign(cid)["finished_trials"] == len(done)
        # resume: the rest goes in, re-recording a done trial is ignored
        assert store.record_trial(cid, plan(n)[done[0]], {"outcome": "again"}, 0.0) is False
        p = store.missing_trials(cid)[0]
        assert store.record_trial(cid, p, {"outcome": "in_bucket"}, 0.0) is True
        assert len(store.missing_trials(cid)) == n - len(done) - 1
