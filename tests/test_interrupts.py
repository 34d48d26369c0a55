"""Interrupts and failures (issue 11, item 3): Ctrl-C during `batch` and `throw --trials N` keeps what finished and
exits 130, a second Ctrl-C aborts at once, a dead worker fails only its own trial, a run that raises ends `failed`.

The subprocess tests run `python -m flickctl` in a session of its own and send SIGINT to its whole process group,
as a terminal's Ctrl-C does (so the workers get it too and must ignore it). They poll the store instead of sleeping:
each simulated trial takes about a second of CPU and the machine may be loaded.
"""

from __future__ import annotations

import os
import re
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LAB = ROOT / "profiles" / "lab.yaml"
TIMEOUT_S = 240.0  # generous: up to 8 agents share 2 cores

CAMPAIGN = """\
name: interrupts
profile: {profile}
backend: sim
trials: 3
base_seed: 77
adapt: false
cells:
  - {{object: disc14, bucket: bucket1}}
  - {{object: disc24, alpha_i: 20 deg, alpha_f: -10 deg, arm_speed: 0.5 m/s}}
"""
# adapt: false: the trials here are independent of one another, so a trial that dies changes no other; with online
# correction (issue 17) an aborted trial teaches its object nothing and the object's later trials plan otherwise
PLANNED = 6
KEEP = ("outcome", "bucket", "landing_x_m", "max_height_m", "range_m", "seed", "alpha_i_deg", "alpha_f_deg")

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"),
                                reason="process groups, /proc and the fork start method are the Linux cell's")


def write_campaign(folder: Path, text: str = CAMPAIGN) -> Path:
    p = folder / "camp.yaml"
    p.write_text(text.format(profile=LAB))
    return p


def comparable(trials: list[dict]) -> dict:
    return {t["trial_index"]: {k: t["result"][k] for k in KEEP} for t in trials}


def stored(store: Path) -> tuple[dict, list[dict]]:
    from flickctl.support.store import open_store

    with open_store(store, create=False) as st:
        cid = st.campaigns()[0]["campaign_id"]
        return st.campaign(cid), st.trials(cid)


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> dict:
    """The uninterrupted campaign, in this process with one worker."""
    from flickctl.api import run_batch

    folder = tmp_path_factory.mktemp("reference")
    rep = run_batch(write_campaign(folder), store=folder / "ref.sqlite", workers=1)
    assert rep["finished_trials"] == PLANNED and rep["status"] == "finished"
    return comparable(stored(folder / "ref.sqlite")[1])


# ----------------------------------------------------------------------------------------------------- helpers


class Run:
    """`python -m flickctl ARGS` in its own session (process group), output to files."""

    def __init__(self, folder: Path, *args):
        self.out, self.err = folder / "stdout.txt", folder / "stderr.txt"
        with open(self.out, "w") as o, open(self.err, "w") as e:
            self.proc = subprocess.Popen([sys.executable, "-m", "flickctl", *map(str, args)], cwd=ROOT,
                                         env={**os.environ, "COLUMNS": "200"}, stdout=o, stderr=e,
                                         start_new_session=True)

    def ctrl_c(self) -> None:
        os.killpg(self.proc.pid, signal.SIGINT)

    def wait(self, timeout: float = TIMEOUT_S) -> int:
        return self.proc.wait(timeout)

    def stderr(self) -> str:
        return self.err.read_text()

    def stdout(self) -> str:
        return self.out.read_text()

    def until(self, cond, what: str, timeout: float = TIMEOUT_S) -> None:
        deadline = time.monotonic() + timeout
        while not cond():
            if self.proc.poll() is not None:
                pytest.fail(f"flickctl exited ({self.proc.returncode}) before {what}:\n{self.stderr()}")
            if time.monotonic() > deadline:
                pytest.fail(f"no {what} within {timeout:.0f} s:\n{self.stderr()}")
            time.sleep(0.05)

    def group_gone(self, timeout: float = 30.0) -> bool:
        """Every process of the run's group (the workers too) has exited."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            try:
                os.killpg(self.proc.pid, 0)
            except ProcessLookupError:
                return True
            time.sleep(0.1)
        return False

    def kill(self) -> None:
        try:
            os.killpg(self.proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        self.proc.wait()


@pytest.fixture
def runs():
    started: list[Run] = []

    def start(folder, *args) -> Run:
        r = Run(folder, *args)
        started.append(r)
        return r

    yield start
    for r in started:  # a failed test leaves no simulator running
        r.kill()


def committed(store: Path) -> int:
    """Trials in the store now, read by a second connection as any reader would."""
    if not store.exists():
        return 0
    con = sqlite3.connect(f"file:{store}?mode=ro", uri=True, timeout=10)
    try:
        return con.execute("SELECT count(*) FROM trials").fetchone()[0]
    except sqlite3.OperationalError:  # the schema is not there yet
        return 0
    finally:
        con.close()


def children(pid: int) -> list[int]:
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                stat = (d / "stat").read_text()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                out.append(int(d.name))
    return out


# ----------------------------------------------------------------------------------------------------- batch


@pytest.mark.parametrize("workers", [1, 2])
def test_ctrl_c_stops_after_the_trials_in_flight_and_resume_finishes_the_same(tmp_path, runs, reference, workers):
    store = tmp_path / "s.sqlite"
    run = runs(tmp_path, "batch", write_campaign(tmp_path), "--store", store, "--workers", workers, "--json")
    run.until(lambda: committed(store) >= 1, "committed trial")
    before = committed(store)  # just committed: every worker now holds a fresh trial (about a second to go)
    run.ctrl_c()
    after = committed(store)
    assert run.wait() == 130, run.stderr()
    info, trials = stored(store)
    # the trials in flight when Ctrl-C came (one per worker) finish and are kept; no new one starts
    assert before + workers <= len(trials) <= after + workers < PLANNED
    assert info["status"] == "interrupted" and info["error"] is None
    cid = info["campaign_id"]
    err = run.stderr()
    assert f"interrupted: {len(trials)} of {PLANNED} done; resume with flickctl batch --resume {cid}" in err
    assert err.count("stopping after the trials in flight") == 1  # the workers ignore the group's SIGINT
    assert run.group_gone(), "a worker outlived the campaign"
    # the kept trials are the uninterrupted run's, and --resume finishes to the plan with the same outcomes
    assert comparable(trials) == {k: v for k, v in reference.items() if k in comparable(trials)}
    (tmp_path / "resume").mkdir()
    again = runs(tmp_path / "resume", "batch", "--resume", cid, "--store", store, "--workers", workers, "--json")
    assert again.wait() == 0, again.stderr()
    info, trials = stored(store)
    assert info["status"] == "finished" and info["finished_trials"] == PLANNED
    assert comparable(trials) == reference


@pytest.mark.parametrize("workers", [1, 2])
def test_a_second_ctrl_c_aborts_at_once_and_keeps_what_is_committed(tmp_path, runs, workers):
    store = tmp_path / "s.sqlite"
    run = runs(tmp_path, "batch", write_campaign(tmp_path), "--store", store, "--workers", workers)
    run.until(lambda: committed(store) >= 1, "committed trial")
    k = committed(store)
    run.until(lambda: committed(store) > k, "fresh commit")  # a trial just started on that worker: ~1 s to go
    before = committed(store)
    run.ctrl_c()
    run.until(lambda: "stopping after the trials in flight" in run.stderr(), "first Ctrl-C message", timeout=30)
    run.ctrl_c()
    after = committed(store)
    assert run.wait() == 130, run.stderr()
    info, trials = stored(store)
    if workers == 1:
        # the trial in flight is abandoned: waiting for it would have committed one more
        assert before <= len(trials) <= after
    else:
        assert before <= len(trials) <= after + 1  # the other worker's trial may finish between the two signals
    assert len(trials) < PLANNED
    assert info["status"] == "interrupted" and "Ctrl-C" in info["error"]
    assert f"interrupted: {len(trials)} of {PLANNED} done; resume with flickctl batch --resume " \
           f"{info['campaign_id']}" in run.stderr()
    assert "Traceback" not in run.stderr()
    assert run.group_gone(), "a worker outlived the abort"


def test_a_killed_worker_fails_its_trial_and_the_campaign_finishes(tmp_path, runs, reference):
    """Decision: the killed worker's trial is recorded as outcome `aborted` with abort_reason "worker died: killed by
    signal 9 (SIGKILL)"; a new worker runs the rest, and the campaign (every planned trial recorded) is `finished`."""
    store = tmp_path / "s.sqlite"
    run = runs(tmp_path, "batch", write_campaign(tmp_path), "--store", store, "--workers", 2, "--json")
    run.until(lambda: committed(store) >= 1, "committed trial")
    workers = children(run.proc.pid)
    assert len(workers) == 2, workers
    os.kill(workers[0], signal.SIGKILL)  # both workers hold a trial: four are still pending
    assert run.wait() == 0, run.stderr()
    info, trials = stored(store)
    assert info["status"] == "finished" and info["finished_trials"] == PLANNED
    died = [t for t in trials if t["outcome"] == "aborted"]
    assert len(died) == 1
    assert died[0]["result"]["abort_reason"] == "worker died: killed by signal 9 (SIGKILL)"
    others = comparable([t for t in trials if t is not died[0]])
    assert others == {k: v for k, v in reference.items() if k != died[0]["trial_index"]}
    assert run.group_gone()


def test_a_worker_that_exits_mid_trial_is_replaced(tmp_path, monkeypatch, reference):
    """The pool in-process: trial 4's worker calls os._exit (the fork start method carries the patch into the
    workers); that trial is aborted with the exit code, every other trial is the reference's."""
    from flickctl.api import run_batch
    from flickctl.services import campaign

    real = campaign._run_trial

    def dies_on_4(job):
        if job["trial_index"] == 4:
            os._exit(3)
        return real(job)

    monkeypatch.setattr(campaign, "_run_trial", dies_on_4)
    rep = run_batch(write_campaign(tmp_path), store=tmp_path / "s.sqlite", workers=2)
    assert rep["status"] == "finished"
    info, trials = stored(tmp_path / "s.sqlite")
    by = {t["trial_index"]: t for t in trials}
    assert sorted(by) == list(range(PLANNED))
    assert by[4]["outcome"] == "aborted" and by[4]["result"]["abort_reason"] == "worker died: exit code 3"
    assert {k: v for k, v in comparable(trials).items() if k != 4} == {k: v for k, v in reference.items() if k != 4}


@pytest.mark.parametrize("workers", [1, 2])
def test_a_campaign_that_raises_ends_failed_with_the_error(tmp_path, monkeypatch, workers):
    from flickctl.api import run_batch
    from flickctl.errors import BackendError
    from flickctl.services import campaign

    real = campaign._run_trial

    def fails_on_1(job):
        if job["trial_index"] == 1:
            raise BackendError("the plant fell over (injected by the test)")
        return real(job)

    monkeypatch.setattr(campaign, "_run_trial", fails_on_1)
    with pytest.raises(BackendError, match=r"the plant fell over \(injected by the test\)"):
        run_batch(write_campaign(tmp_path), store=tmp_path / "s.sqlite", workers=workers)
    info, trials = stored(tmp_path / "s.sqlite")
    assert info["status"] == "failed"
    assert info["error"] == "the plant fell over (injected by the test)"
    assert 1 not in {t["trial_index"] for t in trials}


def test_a_dead_can_bus_fails_the_campaign_with_its_error(tmp_path, runs):
    """A real backend that errors: the hardware drivers on a CAN interface that does not exist."""
    import can  # noqa: F401  - python-can is a test dependency: missing, this errors, never skips

    hw = (ROOT / "hardware" / "cell.yaml").read_text().replace("channel: can0", "channel: nocan7")
    assert "nocan7" in hw
    (tmp_path / "hw.yaml").write_text(hw)
    camp = write_campaign(tmp_path, CAMPAIGN.replace("backend: sim", "backend: hardware\nhardware: hw.yaml")
                          .replace("  - {{object: disc14, bucket: bucket1}}\n", ""))
    store = tmp_path / "s.sqlite"
    run = runs(tmp_path, "batch", camp, "--store", store)
    assert run.wait() == 2, run.stderr()
    # the connect checks the SocketCAN interface (its bitrate, from `ip -details link show`) before opening the bus
    # (where iproute2 is missing, the message says it could not run `ip` instead; both name the interface)
    err = run.stderr()
    assert "CAN interface nocan7" in err and "`ip -details link show`" in err and "Traceback" not in err
    assert 'Device "nocan7" does not exist' in err or "cannot read CAN interface nocan7" in err
    info, trials = stored(store)
    assert info["status"] == "failed" and "CAN interface nocan7" in info["error"]
    assert trials == []


# ----------------------------------------------------------------------------------------------------- throw

THROW = ("throw", "--object", "disc24", "--alpha-i", "20", "--alpha-f", "-10", "--arm-speed", "0.5", "--trials", "5")


def trace_seeds(path: Path) -> list[int]:
    import csv

    with open(path, newline="") as fh:
        return sorted({int(r["seed"]) for r in csv.DictReader(fh)})


def test_ctrl_c_during_throw_keeps_the_table_plot_and_trace_of_what_finished(tmp_path, runs):
    plot, trace = tmp_path / "throws.png", tmp_path / "trace.csv"
    run = runs(tmp_path, *THROW, "--plot", plot, "--trace", trace)
    run.until(lambda: trace.exists() and trace.stat().st_size > 0, "first throw in the trace")
    run.ctrl_c()  # the second throw has just started
    after = len(trace_seeds(trace))
    assert run.wait() == 130, run.stderr()
    seeds = trace_seeds(trace)
    k = len(seeds)
    assert seeds == list(range(k)) and k == after + 1 < 5  # the throw in flight finished and is kept
    assert f"interrupted: {k} of 5 done" in run.stderr() and "--resume" not in run.stderr()
    assert plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    table_seeds = [int(m) for m in re.findall(r"^\s*(\d+)\s+[a-z_]+\s", run.stdout(), flags=re.M)]  # seed, outcome
    assert table_seeds == seeds  # the table shows every finished throw


def test_run_throws_stops_when_asked_and_plots_what_finished_even_on_abort(tmp_path):
    from flickctl.api import run_throws

    done: list[dict] = []
    got = run_throws(LAB, "disc24", 0.35, -0.17, 0.5, trials=5, plot=tmp_path / "a.png", on_result=done.append,
                     stop=lambda: len(done) >= 1)
    assert [d["seed"] for d in got] == [0] and (tmp_path / "a.png").exists()

    def abort_after_first(d):
        raise KeyboardInterrupt  # a second Ctrl-C while the CLI shows the first throw

    with pytest.raises(KeyboardInterrupt):
        run_throws(LAB, "disc24", 0.35, -0.17, 0.5, trials=5, plot=tmp_path / "b.png", trace=tmp_path / "b.csv",
                   on_result=abort_after_first)
    assert (tmp_path / "b.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert trace_seeds(tmp_path / "b.csv") == [0]


# ----------------------------------------------------------------------------------------------------- the store

OLD_CAMPAIGNS = """CREATE TABLE campaigns (
    campaign_id TEXT PRIMARY KEY, name TEXT NOT NULL, campaign_file TEXT, campaign_yaml TEXT, campaign_hash TEXT,
    profile_path TEXT, profile_hash TEXT, model_hash TEXT, code_version TEXT, backend TEXT, base_seed INTEGER,
    status TEXT NOT NULL CHECK (status IN ('running', 'finished', 'interrupted')), planned_trials INTEGER NOT NULL,
    created_at TEXT NOT NULL, finished_at TEXT)"""


def test_a_store_from_before_the_failed_status_is_upgraded_in_place(tmp_path):
    from flickctl.support.store import _SCHEMA, open_store

    path = tmp_path / "old.sqlite"
    con = sqlite3.connect(path)
    for stmt in _SCHEMA.split(";"):
        if "CREATE TABLE IF NOT EXISTS campaigns " in stmt:
            stmt = OLD_CAMPAIGNS
        con.execute(stmt)
    con.execute("INSERT INTO meta VALUES ('format_version', 1)")
    con.execute("INSERT INTO campaigns (campaign_id, name, status, planned_trials, created_at)"
                " VALUES ('c-old', 'old', 'running', 1, '2026-01-01T00:00:00.000+00:00')")
    con.execute("INSERT INTO planned_trials (campaign_id, trial_index, seed) VALUES ('c-old', 0, 5)")
    con.execute("INSERT INTO trials (campaign_id, trial_index, seed, result, finished_at)"
                " VALUES ('c-old', 0, 5, '{\"outcome\": \"short\"}', '2026-01-01T00:00:01.000+00:00')")
    con.commit()
    con.close()
    with open_store(path) as st:
        st.set_status("c-old", "failed", error="boom")
        info = st.campaign("c-old")
        assert (info["status"], info["error"], info["finished_trials"]) == ("failed", "boom", 1)
        assert st.trials("c-old")[0]["result"] == {"outcome": "short"}
        # the foreign keys still hold: deleting the campaign takes its plan and trials with it
        st._conn.execute("DELETE FROM campaigns WHERE campaign_id = 'c-old'")
        assert st._conn.execute("SELECT count(*) FROM trials").fetchone()[0] == 0
