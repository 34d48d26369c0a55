"""What a batch prints: machine formats carry only the document on stdout; the total, the store and the next
commands go to stderr; --profile overrides the campaign's profile and is stored; long runs say their estimate."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import pytest

from flickctl.cli import main

ROOT = Path(__file__).resolve().parents[1]
LAB = ROOT / "profiles" / "lab.yaml"

BUCKETS = """\
name: small
profile: {profile}
backend: sim
trials: 2
base_seed: 77
paper_table: table2
cells:
  - {{object: disc24, bucket: bucket1}}
"""

FIXED = """\
name: fixed
profile: {profile}
backend: sim
trials: 1
base_seed: 7
cells:
  - {{object: disc24, alpha_i: 25 deg, alpha_f: -10 deg, arm_speed: 0.6 m/s}}
"""


def test_batch_format_csv_redirected_is_a_csv(tmp_path):
    camp = tmp_path / "small.yaml"
    camp.write_text(BUCKETS.format(profile=LAB))
    out = tmp_path / "table.csv"
    with open(out, "w") as fh:
        proc = subprocess.run([sys.executable, "-m", "flickctl", "batch", str(camp), "--store",
                               str(tmp_path / "s.sqlite"), "--format", "csv"], cwd=ROOT, stdout=fh,
                              stderr=subprocess.PIPE, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    rows = list(csv.reader(out.open(newline="")))
    assert rows[0] == ["object", "bucket", "successes", "trials", "ci95_low", "ci95_high", "paper_successes",
                       "paper_trials", "failures"]
    assert len(rows) == 2 and rows[1][:2] == ["disc24", "bucket1"] and rows[1][3] == "2"
    assert rows[1][6:8] == ["10", "10"]  # the paper's cell: bar 50 cm, bucket 1 at 115 cm
    err = proc.stderr
    cid = next(w for w in err.split() if w.startswith("c-")).rstrip(":")
    assert f"total {rows[1][2]}/2 in the target bucket (the paper: 10/10 over the same 1 cells)" in err
    assert f"store: {tmp_path / 's.sqlite'}" in err
    assert f"flickctl report {cid} --plot figures/" in err


def test_batch_json_is_only_the_document(capsys, tmp_path):
    camp = tmp_path / "fixed.yaml"
    camp.write_text(FIXED.format(profile=LAB))
    code = main(["batch", str(camp), "--store", str(tmp_path / "s.sqlite"), "--json"])
    out, err = capsys.readouterr()
    assert code == 0, err
    rep = json.loads(out)  # nothing but the JSON on stdout
    assert rep["finished_trials"] == 1
    assert f"campaign {rep['campaign_id']}: 1 of 1 trials to run" in err and "next: flickctl report" in err


def test_batch_profile_overrides_and_is_stored(capsys, tmp_path):
    other = tmp_path / "other.yaml"
    other.write_text(LAB.read_text().replace("name: lab", "name: other", 1))
    assert "name: other" in other.read_text()
    camp = tmp_path / "fixed.yaml"
    camp.write_text(FIXED.format(profile=LAB))
    store = tmp_path / "s.sqlite"
    code = main(["batch", str(camp), "--store", str(store), "--profile", str(other), "--json"])
    out, err = capsys.readouterr()
    assert code == 0, err
    cid = json.loads(out)["campaign_id"]
    from flickctl.domain.profile import load_profile
    from flickctl.support.store import open_store

    with open_store(store, create=False) as st:
        info = st.campaign(cid)
        snap = st.snapshot(cid)
    assert Path(info["profile_path"]) == other.resolve() or Path(info["profile_path"]) == other
    assert info["profile_hash"] == load_profile(other).hash != load_profile(LAB).hash
    assert snap["profile"]["profile"]["name"] == "other"
    # a resume runs with what the campaign stored: --profile there is refused, naming the flag
    code = main(["batch", "--resume", cid, "--store", str(store), "--profile", str(LAB)])
    _, err = capsys.readouterr()
    assert code == 2 and err.startswith("error: --profile: --profile plans a new campaign")


def test_a_long_batch_says_its_estimate_and_asks(capsys, tmp_path, monkeypatch):
    import typer

    camp = tmp_path / "fixed.yaml"
    camp.write_text(FIXED.format(profile=LAB).replace("trials: 1", "trials: 5000"))
    store = tmp_path / "s.sqlite"
    monkeypatch.setattr(sys.stdin, "isatty", lambda: True, raising=False)
    asked = []
    monkeypatch.setattr(typer, "confirm", lambda q, **kw: asked.append(q) or False)
    code = main(["batch", str(camp), "--store", str(store)])
    _, err = capsys.readouterr()
    assert code == 1 and asked
    assert err.startswith("estimate: 5000 trials take about 54 min (0.65 s a trial)")
    assert not store.exists()  # nothing was run or stored


def test_a_long_throw_says_its_estimate_first(capsys, monkeypatch):
    import typer

    monkeypatch.setattr(sys.stdin, "isatty", lambda: True, raising=False)
    monkeypatch.setattr(typer, "confirm", lambda q, **kw: False)
    code = main(["throw", "--profile", str(LAB), "--object", "disc24", "--alpha-i", "20", "--alpha-f", "0",
                 "--trials", "1000000"])
    _, err = capsys.readouterr()
    assert code == 1 and err.startswith("estimate: 1000000 trials take about 180 h 33 min")


def test_a_short_run_does_not_ask(capsys, monkeypatch):
    import typer

    from flickctl.cli import _confirm_duration

    monkeypatch.setattr(sys.stdin, "isatty", lambda: True, raising=False)
    monkeypatch.setattr(typer, "confirm", lambda q, **kw: pytest.fail("asked for a short run"))
    _confirm_duration(900, "sim", workers=1)  # 585 s: under ten minutes
    _confirm_duration(5000, "sim", workers=1, yes=True)  # --yes: says the estimate, does not ask
    assert capsys.readouterr().err.startswith("estimate: 5000 trials")
