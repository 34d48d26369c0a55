"""The shipped calibration (calibration/lab/): the 440-flick data set and the model trained on it for lab.yaml."""

from __future__ import annotations

from pathlib import Path

from flickctl.api import load_model, model_path
from flickctl.domain.profile import load_profile
from flickctl.services.calibration.dataset import file_hash, load_flights, read_rows

ROOT = Path(__file__).resolve().parents[1]
LAB = ROOT / "profiles" / "lab.yaml"
DATA = ROOT / "calibration" / "lab" / "flicks.csv"


def test_the_dataset_has_the_papers_440_placed_flicks():
    rows = read_rows(DATA)
    assert len(rows) == 440
    assert sorted(int(r["sample"]) for r in rows) == list(range(440))
    assert {r["protocol"] for r in rows} == {"placed"}  # the paper's Sec. III-A protocol, recorded per row
    flew = {"short", "long", "in_bucket"}  # on the open table a flight is short or long of the buckets
    assert sum(r["outcome"] in flew for r in rows) >= 430  # placed on the finger, no scoop to fail
    assert {round(float(r["mass_kg"]), 3) for r in rows} == {0.014, 0.024, 0.033, 0.043}
    assert len(load_flights(DATA)) >= 430


def test_the_shipped_model_matches_the_profile_and_the_dataset():
    lp = load_profile(LAB)
    path = model_path(lp)
    assert path is not None and path.resolve() == (ROOT / "calibration" / "lab" / "model.json").resolve()
    model = load_model(lp, required=True)  # raises when the flick key does not fit the profile
    assert model.fit(lp.profile) == []
    assert model.dataset_hash == file_hash(DATA)


def test_learning_curve_writes_png_and_csv(tmp_path, capsys):
    import csv

    from PIL import Image

    from flickctl.cli import main

    out = tmp_path / "curve.png"
    code = main(["calibrate", "curve", "--profile", str(LAB), "--data", str(DATA), "--out", str(out), "--sizes",
                 "20,60", "--trials", "1", "--json"])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    rows = list(csv.DictReader(open(out.with_suffix(".csv"))))
    assert {r["query"] for r in rows} == {"low", "moderate", "high"} and {r["n_samples"] for r in rows} == {"20", "60"}
    assert Image.open(out).size[0] > 200
