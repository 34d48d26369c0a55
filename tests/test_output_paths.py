"""Output paths are checked before the work starts: an unwritable --out/--plot/--trace/--video/--append/--store
exits 2 with one line naming the option and the path, before any throw, training or collection; a store nobody may
write is read (runs, report) and refused in one line by the commands that record into it.

The tests run as root, which ignores permission bits, so most cases use paths no one can write: a folder that does
not exist, a file where a folder is expected, a folder where a file is expected. The permission cases run the CLI in
a subprocess without the capabilities that let root override file permissions (``setpriv``), so the kernel enforces
the bits exactly as for any other user.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from flickctl.cli import main

ROOT = Path(__file__).resolve().parents[1]
LAB = ROOT / "profiles" / "lab.yaml"
DATA = ROOT / "calibration" / "lab" / "flicks.csv"

CAMPAIGN = f"""\
name: tiny
profile: {LAB}
backend: sim
trials: 1
base_seed: 3
cells:
  - {{object: disc24, alpha_i: 30 deg, alpha_f: -5 deg, arm_speed: 0.75 m/s}}
"""


def cli(capsys, *args):
    code = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


def refused(code: int, err: str, option: str, path: Path, words: str) -> None:
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    prefix = f"error: {path}: {option}: "
    assert lines[0].startswith(prefix), lines[0]
    assert words in lines[0][len(prefix):], lines[0]  # in the reason, not in the path


@pytest.fixture
def no_work(monkeypatch):
    """Any throw, flick, training or figure started fails the test loudly."""
    import flickctl.api as api
    import flickctl.services.calibration.collect as collect
    import flickctl.services.calibration.curve as curve
    import flickctl.services.calibration.dataset as dataset
    import flickctl.services.calibration.training as model
    import flickctl.services.campaign as campaign
    import flickctl.services.throwing as throw

    def boom(*a, **k):
        raise AssertionError("the work started before the output path was checked")

    for mod, name in ((throw, "throw_once"), (throw, "make_backend"), (campaign, "_run_trial"),
                      (campaign, "cell_plans"), (collect, "collect"), (collect, "_flick"), (model, "train"),
                      (dataset, "load_flights"), (curve, "learning_curve"), (api, "campaign_report")):
        monkeypatch.setattr(mod, name, boom)


@pytest.fixture
def places(tmp_path):
    blocker = tmp_path / "blocker"
    blocker.write_text("a file where a folder is expected")
    return {"missing": tmp_path / "absent" / "out.png", "under_file": blocker / "out.png", "folder": tmp_path,
            "blocker": blocker}


@pytest.mark.parametrize("option", ["--plot", "--trace", "--video"])
@pytest.mark.parametrize(("where", "words"), [("missing", "does not exist"), ("under_file", "is a file, not a folder"),
                                              ("folder", "is a folder; give a file name")])
def test_throw_outputs_are_checked_before_any_throw(capsys, no_work, places, option, where, words):
    path = places[where]
    code, out, err = cli(capsys, "throw", "--object", "disc24", "--alpha-i", "30", "--alpha-f", "-5", "--trials", "3",
                         "--profile", LAB, "--json", option, path)
    refused(code, err, option, path, words)
    assert out == ""


def test_batch_store_is_checked_before_planning_or_any_trial(capsys, no_work, places, tmp_path):
    camp = tmp_path / "tiny.yaml"
    camp.write_text(CAMPAIGN)
    store = places["blocker"] / "s.sqlite"
    code, _, err = cli(capsys, "batch", camp, "--store", store)
    refused(code, err, "--store", store, "is a file, not a folder")
    code, _, err = cli(capsys, "batch", camp, "--store", tmp_path)
    refused(code, err, "--store", tmp_path, "is a folder, not a store file")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["blocker", "tiny.yaml"]  # no store anywhere


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """A finished one-trial campaign in a store of its own."""
    from flickctl.api import run_batch

    base = tmp_path_factory.mktemp("finished")
    camp = base / "tiny.yaml"
    camp.write_text(CAMPAIGN)
    rep = run_batch(camp, store=base / "s.sqlite")
    return base, rep["campaign_id"]


def test_report_plot_is_checked_before_the_report_is_read(capsys, no_work, places, finished):
    base, cid = finished
    store = base / "s.sqlite"
    target = places["blocker"] / "figures"
    code, out, err = cli(capsys, "report", cid, "--store", store, "--plot", target)
    refused(code, err, "--plot", target, "is a file, not a folder")
    code, out, err = cli(capsys, "report", cid, "--store", store, "--plot", places["blocker"])
    refused(code, err, "--plot", places["blocker"], "is a file; this option takes a folder")
    deep = places["missing"].parent / "figures"
    code, out, err = cli(capsys, "report", cid, "--store", store, "--plot", deep)
    refused(code, err, "--plot", deep, "does not exist")
    assert not deep.parent.exists()


def test_report_plot_makes_a_missing_folder(capsys, finished, tmp_path, monkeypatch):
    base, cid = finished
    monkeypatch.chdir(tmp_path)
    code, out, err = cli(capsys, "report", cid, "--store", base / "s.sqlite", "--format", "markdown", "--plot",
                         "figures/")  # the README's command, where figures/ does not exist yet
    assert code == 0, err
    assert sorted(p.suffix for p in (tmp_path / "figures").iterdir()) == [".png"]
    assert "| object |" in out or "| row |" in out


@pytest.mark.parametrize(("command", "option", "where", "words"), [
    (["calibrate", "collect", "--samples", "2"], "--out", "under_file", "is a file, not a folder"),
    (["calibrate", "collect", "--samples", "2"], "--out", "folder", "is a folder; give a file name"),
    (["calibrate", "train", "--data", DATA, "--epochs", "1"], "--out", "missing", "does not exist"),
    (["calibrate", "train", "--data", DATA, "--epochs", "1"], "--out", "under_file", "is a file, not a folder"),
    (["calibrate", "density", "--data", DATA], "--out", "folder", "is a folder; give a file name"),
    (["calibrate", "curve", "--data", DATA, "--sizes", "20"], "--out", "missing", "does not exist"),
    (["calibrate", "import-tracker", ROOT / "tests" / "fixtures" / "tracker" / "table_tab.txt", "--object",
      "disc24", "--alpha-i", "30", "--alpha-f", "0"], "--append", "under_file", "is a file, not a folder"),
])
def test_calibration_outputs_are_checked_before_the_work(capsys, no_work, places, command, option, where, words):
    path = places[where]
    code, _, err = cli(capsys, *command, "--profile", LAB, option, path)
    refused(code, err, option, path, words)


def test_collect_makes_missing_folders_of_its_dataset(capsys, tmp_path, monkeypatch):
    import flickctl.services.calibration.collect as collect

    ran = []
    monkeypatch.setattr(collect, "_flick", lambda job: ran.append(job) or {"sample": job["sample"]})
    out = tmp_path / "new" / "deeper" / "flicks.csv"
    code, _, err = cli(capsys, "calibrate", "collect", "--samples", "2", "--profile", LAB, "--out", out, "--json")
    assert code == 0, err
    assert out.is_file() and len(ran) == 2


# ------------------------------------------------------------------------------------------ permissions (setpriv)

NO_OVERRIDE = "-dac_override,-dac_read_search"


def as_plain_user(*args: str) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "flickctl", *map(str, args)]
    if os.name == "posix" and os.geteuid() == 0:
        setpriv = shutil.which("setpriv")
        if setpriv is None:
            pytest.skip("running as root without setpriv (util-linux): root ignores file permissions")
        cmd = [setpriv, f"--bounding-set={NO_OVERRIDE}", f"--inh-caps={NO_OVERRIDE}", *cmd]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]),
           "COLUMNS": "200"}
    return subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=120, cwd=ROOT)


def test_a_read_only_store_is_read_and_writers_say_they_cannot_write(tmp_path, finished):
    base, cid = finished
    ro = tmp_path / "archive"
    ro.mkdir()
    store = ro / "s.sqlite"
    shutil.copy(base / "s.sqlite", store)
    flight = ROOT / "tests" / "fixtures" / "tracker" / "table_tab.txt"
    store.chmod(0o444)
    ro.chmod(0o555)
    try:
        before = store.read_bytes()
        res = as_plain_user("runs", "--store", store, "--json")
        assert res.returncode == 0, res.stderr
        assert cid in res.stdout
        res = as_plain_user("report", cid, "--store", store, "--format", "markdown")
        assert res.returncode == 0, res.stderr
        assert "| object |" in res.stdout or "| row |" in res.stdout
        for args, words in ((("batch", "--resume", cid), "batch records every trial in it"),
                            (("import-landing", cid, "0", flight), "import-landing records the measurement in it")):
            res = as_plain_user(*args, "--store", store)
            assert res.returncode == 2, res.stderr
            lines = res.stderr.strip().splitlines()
            prefix = f"error: {store}: --store: "
            assert len(lines) == 1 and lines[0].startswith(prefix + "the store is read-only"), res.stderr
            assert words in lines[0][len(prefix):]
        assert store.read_bytes() == before
        assert sorted(p.name for p in ro.iterdir()) == ["s.sqlite"]
    finally:
        ro.chmod(0o755)
        store.chmod(0o644)


def test_a_folder_without_write_permission_is_refused_before_any_throw(tmp_path):
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o555)
    try:
        res = as_plain_user("throw", "--object", "disc24", "--alpha-i", "30", "--alpha-f", "-5", "--profile", LAB,
                            "--json", "--plot", locked / "p.png")
        assert res.returncode == 2, res.stderr
        assert res.stdout == ""  # --json prints every finished throw: none ran
        prefix = f"error: {locked / 'p.png'}: --plot: "
        line = res.stderr.strip()
        assert line.startswith(prefix) and "\n" not in line, line
        assert line[len(prefix):].startswith("cannot write in the folder") and "no permission" in line[len(prefix):]
    finally:
        locked.chmod(0o755)
