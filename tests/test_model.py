"""The learned finger model (planner step 1): density weights, training, the model file, figures.

A synthetic data set comes from a known smooth forward map (m, α_i, α_f) -> (H, R); the parabolas follow from
parabola_from_height_range(H, R, c ≈ 5 mm). No physics, no lab data.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from flickctl.domain.ballistics import Parabola, parabola_from_height_range
from flickctl.errors import ModelUnavailable
from flickctl.services.calibration.dataset import FlightData
from flickctl.services.calibration.figures import density_figure, learning_curve_figure
from flickctl.services.calibration.model import LearnedFingerModel
from flickctl.services.calibration.modelfile import save_model
from flickctl.services.calibration.training import density_weights, train

MASSES = (0.014, 0.024, 0.033, 0.043)
ROOT = Path(__file__).resolve().parents[1]


def forward_map(m, ai, af):
    """A smooth, invertible (for each mass) map from finger parameters [rad] to apex height and range [m]."""
    u = (np.degrees(ai) - 20.0) / 20.0  # 0..1
    w = (np.degrees(af) + 10.0) / 15.0  # 0..1
    mm = (np.asarray(m) - 0.014) / 0.029  # 0..1
    h = 0.25 + 0.32 * u * (1.0 - 0.3 * mm) + 0.05 * w + 0.03 * np.sin(np.pi * u)
    r = 0.50 + 0.55 * w + 0.30 * u - 0.15 * mm + 0.05 * u * w
    return h, r


def synthetic(n: int, seed: int = 0) -> FlightData:
    rng = np.random.default_rng(seed)
    m = np.array(MASSES)[rng.integers(0, len(MASSES), n)]
    ai = np.radians(rng.uniform(20.0, 40.0, n))
    af = np.radians(rng.uniform(-10.0, 5.0, n))
    c = 0.005 + rng.normal(0.0, 0.001, n)
    h, r = forward_map(m, ai, af)
    pars = [parabola_from_height_range(float(hh), float(rr), float(cc)) for hh, rr, cc in zip(h, r, c)]
    return FlightData(
        mass=m, a=np.array([p.a for p in pars]), b=np.array([p.b for p in pars]), c=c,
        alpha_i=ai, alpha_f=af, height=h, range=r,
    )


@pytest.fixture(scope="module")
def data():
    return synthetic(400, seed=1)


@pytest.fixture(scope="module")
def trained(data):
    return train(data, epochs=800, seed=0)


@pytest.fixture(scope="module")
def model_file(trained, tmp_path_factory):
    p = tmp_path_factory.mktemp("model") / "finger.pt"
    save_model(p, trained, dataset_hash="d" * 64, profile_hash="a" * 64, query_c=trained.query_c,
               meta={"note": "test", "n": np.int64(3)})
    return p


# --------------------------------------------------------------------------------------------------- density weights


def test_uniform_grid_gives_unit_weights():
    r, h = np.meshgrid(np.linspace(0.5, 1.5, 40), np.linspace(0.2, 0.7, 40))
    w = density_weights(h.ravel(), r.ravel())
    assert w.shape == (1600,)
    assert np.allclose(w, 1.0, atol=1e-9)


def test_uniform_random_weights_near_one():
    rng = np.random.default_rng(3)
    w = density_weights(rng.uniform(0.2, 0.7, 20000), rng.uniform(0.5, 1.5, 20000))
    assert abs(w.mean() - 1.0) < 1e-12
    assert np.percentile(np.abs(w - 1.0), 95) < 0.15


def test_dense_cluster_weighs_less_than_isolated_points():
    rng = np.random.default_rng(4)
    # a tight cluster at (1.0 m, 0.4 m) and 20 isolated flights well away from it
    iso_h = np.tile([0.2, 0.45, 0.7, 0.3, 0.6], 4)
    iso_r = np.repeat([0.5, 0.75, 1.3, 1.5], 5)
    h = np.concatenate([0.4 + rng.normal(0, 0.005, 200), iso_h])
    r = np.concatenate([1.0 + rng.normal(0, 0.005, 200), iso_r])
    w = density_weights(h, r)
    assert abs(w.mean() - 1.0) < 1e-12
    assert w[:200].max() < w[200:].min()
    assert np.all(w > 0) and np.all(np.isfinite(w))


def test_density_weights_reject_bad_input():
    with pytest.raises(ValueError):
        density_weights([], [])
    with pytest.raises(ValueError):
        density_weights([0.1, np.nan], [0.5, 0.6])


# ---------------------------------------------------------------------------------------------------------- training


def test_trained_model_inverts_the_forward_map(trained):
    test = synthetic(200, seed=99)
    pred = trained.predict_batch(test.inputs())
    mae = np.degrees(np.abs(pred - test.targets()).mean(axis=0))
    assert mae[0] < 1.5 and mae[1] < 1.5, mae
    assert trained.n_train + trained.n_val == 400 and trained.n_val == 80
    assert len(trained.train_loss) == trained.epochs_run == len(trained.val_loss)
    assert trained.val_loss[trained.best_epoch] == min(trained.val_loss)
    assert trained.val_loss[trained.best_epoch] < trained.val_loss[0] / 20
    assert abs(trained.query_c - 0.005) < 0.001


def test_training_is_deterministic_and_restores_torch_settings(data):
    import torch

    threads = torch.get_num_threads()
    det = torch.are_deterministic_algorithms_enabled()
    rng_state = torch.random.get_rng_state()
    small = data.subset(np.arange(120))
    a = train(small, epochs=120, hidden=16, seed=5)
    b = train(small, epochs=120, hidden=16, seed=5)
    c = train(small, epochs=120, hidden=16, seed=6)
    for k in a.weights:
        assert np.array_equal(a.weights[k], b.weights[k]), k
    assert a.train_loss == b.train_loss
    assert any(not np.array_equal(a.weights[k], c.weights[k]) for k in a.weights)
    assert torch.get_num_threads() == threads
    assert torch.are_deterministic_algorithms_enabled() == det
    assert torch.equal(torch.random.get_rng_state(), rng_state)


def test_early_stopping_keeps_best_weights(data):
    seen = []
    r = train(data.subset(np.arange(60)), epochs=5000, hidden=32, lr=3e-2, patience=30, seed=2,
              on_epoch=lambda e, t, v: seen.append(e))
    assert r.stopped_early and r.epochs_run < 5000
    assert r.epochs_run - 1 - r.best_epoch == 30
    assert seen == list(range(r.epochs_run))
    assert r.best_val_loss == min(r.val_loss)
    # the kept weights are those of the best epoch: their validation loss, recomputed, is the recorded best
    small = data.subset(np.arange(60))
    val = np.sort(np.random.default_rng(2).permutation(60)[:r.n_val])
    w = density_weights(small.height[val], small.range[val])
    ys = r.normalisation["y_std"]
    e = (((r.predict_batch(small.inputs()[val]) - small.targets()[val]) / ys) ** 2).mean(axis=1)
    assert float((w * e).sum() / w.sum()) == pytest.approx(r.best_val_loss, rel=1e-9)


def test_density_weighting_can_be_switched_off(data):
    small = data.subset(np.arange(100))
    on = train(small, epochs=50, hidden=8, seed=1)
    off = train(small, epochs=50, hidden=8, seed=1, density_weighting=False)
    assert on.density_weighting and not off.density_weighting
    assert on.train_loss[0] != off.train_loss[0]


# -------------------------------------------------------------------------------------------------------- model file


def test_save_load_round_trip(trained, model_file):
    m = LearnedFingerModel.load(model_file)
    test = synthetic(50, seed=7)
    assert np.allclose(m.predict_batch(test.inputs()), trained.predict_batch(test.inputs()), rtol=0, atol=1e-12)
    par = Parabola(float(test.a[0]), float(test.b[0]), float(test.c[0]))
    ai, af = m.predict(float(test.mass[0]), par)
    assert isinstance(ai, float) and isinstance(af, float)
    assert np.allclose([ai, af], trained.predict_batch(test.inputs()[:1])[0], atol=1e-12)
    import json

    from flickctl.services.calibration.modelfile import content_hash

    assert m.hash == content_hash(json.loads(model_file.read_text())) and len(m.hash) == 64
    assert m.dataset_hash == "d" * 64 and m.profile_hash == "a" * 64
    assert m.query_c == pytest.approx(trained.query_c)
    assert m.meta == {"note": "test", "n": 3}


def test_loading_without_a_profile_skips_the_fit_check(model_file):
    # (the flick key's fit check against a profile: tests/test_flick_key.py)
    assert LearnedFingerModel.load(model_file).profile_hash == "a" * 64


def test_a_model_without_a_flick_key_fits_no_profile(model_file):
    from flickctl.domain.profile import load_profile

    m = LearnedFingerModel.load(model_file)
    with pytest.raises(ModelUnavailable) as ei:
        m.fit(load_profile(ROOT / "profiles" / "lab.yaml").profile)
    assert ei.value.reason.startswith("this finger model carries no flick key (trained by an older flickctl)")
    assert ei.value.file == str(model_file) and ei.value.field == "flick_key"


def test_corrupt_file(tmp_path):
    p = tmp_path / "bad.pt"
    p.write_bytes(np.random.default_rng(0).bytes(4096))
    with pytest.raises(ModelUnavailable) as ei:
        LearnedFingerModel.load(p)
    assert ei.value.file == str(p)


def test_truncated_file(model_file, tmp_path):
    p = tmp_path / "short.pt"
    p.write_bytes(model_file.read_bytes()[:500])
    with pytest.raises(ModelUnavailable):
        LearnedFingerModel.load(p)


def test_missing_file(tmp_path):
    with pytest.raises(ModelUnavailable) as ei:
        LearnedFingerModel.load(tmp_path / "nope.pt")
    assert ei.value.file == str(tmp_path / "nope.pt")


def _write_payload(model_file, folder, name, **changes):
    """A copy of the trained model's JSON with ``changes`` applied: a readable model file in every other respect."""
    import json

    payload = json.loads(model_file.read_text())
    payload.update(changes)
    p = folder / name
    p.write_text(json.dumps(payload))
    return p


@pytest.fixture
def plain_dir(tmp_path_factory):
    """A temp folder whose path carries no word an error message below is matched on (tmp_path holds the test name)."""
    return tmp_path_factory.mktemp("w")


def test_the_unchanged_payload_loads(model_file, plain_dir):
    # the control for the format/version tests below: only the field they change makes the file unreadable
    assert LearnedFingerModel.load(_write_payload(model_file, plain_dir, "m.json")).profile_hash == "a" * 64


def test_a_model_of_another_format_is_refused(model_file, plain_dir):
    p = _write_payload(model_file, plain_dir, "m.json", format="something-else")
    with pytest.raises(ModelUnavailable) as ei:
        LearnedFingerModel.load(p)
    assert ei.value.field == "format" and ei.value.file == str(p)
    assert ei.value.reason == "not a flickctl finger model (format 'something-else', expected 'flickctl-finger-model')"


def test_a_model_from_a_newer_flickctl_is_refused(model_file, plain_dir):
    from flickctl.services.calibration.modelfile import VERSION

    p = _write_payload(model_file, plain_dir, "m.json", version=VERSION + 1)
    with pytest.raises(ModelUnavailable) as ei:
        LearnedFingerModel.load(p)
    assert ei.value.field == "version"
    assert ei.value.reason.startswith(f"model format version {VERSION + 1} is newer than this flickctl reads (up to "
                                      f"{VERSION})")


@pytest.mark.parametrize("version", [0, "1", True, None])
def test_an_invalid_model_version_is_refused(model_file, plain_dir, version):
    p = _write_payload(model_file, plain_dir, "m.json", version=version)
    with pytest.raises(ModelUnavailable) as ei:
        LearnedFingerModel.load(p)
    assert ei.value.field == "version" and ei.value.reason.startswith(f"invalid model version {version!r}")


class _Marker:
    """Unpickling this calls ``_unpickled``: a model file is never unpickled, so it must never be called."""

    calls: list = []

    def __reduce__(self):
        return (_unpickled, ())


def _unpickled():
    _Marker.calls.append(1)
    return None


def test_a_pickled_model_is_refused_without_unpickling(plain_dir):
    import pickle

    import torch

    p = plain_dir / "obj.pt"
    torch.save({"format": "flickctl-finger-model", "version": 1, "x": _Marker()}, p)
    with pytest.raises(ModelUnavailable) as ei:
        LearnedFingerModel.load(p)
    assert ei.value.reason.startswith("not a readable finger model file (UnicodeDecodeError")
    q = plain_dir / "obj.pkl"
    q.write_bytes(pickle.dumps({"format": "flickctl-finger-model", "version": 1, "x": _Marker()}, protocol=0))
    with pytest.raises(ModelUnavailable) as ei:
        LearnedFingerModel.load(q)
    assert ei.value.reason.startswith("not a readable finger model file (JSONDecodeError")
    assert _Marker.calls == []


def test_predict_needs_no_torch(model_file, monkeypatch):
    m = LearnedFingerModel.load(model_file)
    monkeypatch.setitem(sys.modules, "torch", None)  # any `import torch` now raises ImportError
    ai, af = m.predict(0.024, parabola_from_height_range(0.45, 0.9, 0.005))
    assert math.isfinite(ai) and math.isfinite(af)
    out = m.predict_batch(np.array([[0.024, -2.0, 2.0, 0.005]]))
    assert out.shape == (1, 2)


# ----------------------------------------------------------------------------------------------------------- figures


def test_density_figure_png(data, tmp_path):
    out = density_figure(data, tmp_path / "density.png", queries=[(0.6, 0.6), parabola_from_height_range(0.4, 0.9)])
    with Image.open(out) as im:
        assert im.format == "PNG" and im.size[0] > 100
    # a missing folder is refused up front by the command (tests/test_output_paths.py), not here


def test_learning_curve_png(tmp_path):
    rows = [{"n_samples": n, "query": q, "height_mae_m": 0.05 / n**0.5 * k, "range_mae_m": 0.08 / n**0.5 * k}
            for n in (20, 50, 100, 200) for q, k in (("low", 1.0), ("moderate", 1.2), ("high", 1.5))]
    out = learning_curve_figure(rows, tmp_path / "curve.png")
    with Image.open(out) as im:
        assert im.format == "PNG"


@pytest.mark.parametrize("flights", [[[0.024, 0.4, 0.0]], [[0.024, "x", 0, 0.5, 0.6, 0.05]], [[1, 2, 3, 4, 5], [1]]])
def test_malformed_stored_flights_are_a_clear_error(model_file, tmp_path, flights):
    import json

    payload = json.loads(model_file.read_text())
    payload["meta"]["flights"] = flights
    p = tmp_path / "bad_flights.json"
    p.write_text(json.dumps(payload))
    with pytest.raises(ModelUnavailable) as ei:
        LearnedFingerModel.load(p)
    assert ei.value.field == "meta.flights"


def test_appending_to_a_dataset_with_an_older_header_keeps_the_columns_aligned(tmp_path):
    import csv

    from flickctl.services.calibration.dataset import COLUMNS, append_row, read_rows

    old = [c for c in COLUMNS if c != "drag_k_per_m"]
    p = tmp_path / "old.csv"
    with open(p, "w", newline="") as fh:
        csv.writer(fh).writerow(old)
    row = {c: "1" for c in COLUMNS} | {"outcome": "short", "drag_k_per_m": "0.07", "source": "sim:x"}
    append_row(p, row)
    got = read_rows(p)[0]
    assert got["outcome"] == "short" and got["source"] == "sim:x" and None not in got


# -------------------------------------------------------------------------------------------- the flick look-up
def _flight_rows(data: FlightData) -> np.ndarray:
    return np.column_stack([data.mass, data.alpha_i, data.alpha_f, data.height, data.range])


def test_flick_look_up_reproduces_a_linear_map_at_the_edges_and_between_masses():
    """A locally linear fit returns a linear map exactly, also at the corner of the commanded box and for a mass
    between the training masses, where a mean of the nearest flicks is pulled toward the interior."""
    from flickctl.services.calibration.flights import CalibrationFlights

    rng = np.random.default_rng(4)
    n = 300
    m = np.array(MASSES)[rng.integers(0, len(MASSES), n)]
    ai, af = np.radians(rng.uniform(20, 40, n)), np.radians(rng.uniform(-10, 5, n))
    h = 0.2 + 0.9 * ai - 0.6 * af - 3.0 * m
    r = 0.3 + 1.4 * ai + 0.5 * af - 2.0 * m
    flights = CalibrationFlights(np.column_stack([m, ai, af, h, r]))
    q_m, q_ai, q_af = 0.019, np.radians([20.0, 40.0, 30.0]), np.radians([5.0, -10.0, -2.0])
    got = flights.forward_batch(q_m, q_ai, q_af, cols=(3, 4))
    want = np.column_stack([0.2 + 0.9 * q_ai - 0.6 * q_af - 3.0 * q_m, 0.3 + 1.4 * q_ai + 0.5 * q_af - 2.0 * q_m])
    assert np.allclose(got, want, atol=1e-3)
    # single queries agree with the batch
    assert flights.forward(q_m, float(q_ai[0]), float(q_af[0])) == pytest.approx(tuple(got[0]), abs=1e-9)


def test_flick_look_up_predicts_a_curved_map_it_did_not_store(data):
    from flickctl.services.calibration.flights import CalibrationFlights

    flights = CalibrationFlights(_flight_rows(data))
    rng = np.random.default_rng(9)
    ai, af = np.radians(rng.uniform(21, 39, 50)), np.radians(rng.uniform(-9, 4, 50))
    got = flights.forward_batch(0.024, ai, af, cols=(3, 4))
    h, r = forward_map(0.024, ai, af)
    assert np.abs(got[:, 0] - h).mean() < 0.003 and np.abs(got[:, 1] - r).mean() < 0.003


def test_queries_for_a_test_mass_lie_where_its_neighbouring_masses_fly(data):
    from flickctl.services.calibration.curve import pick_queries

    # make the lightest flights reach far higher than any other: bins only they reach must not be picked for 35 g
    tall = data.subset(np.nonzero(np.isclose(data.mass, 0.014))[0])
    both = FlightData(
        mass=np.concatenate([data.mass, tall.mass]), a=np.concatenate([data.a, tall.a]),
        b=np.concatenate([data.b, tall.b]), c=np.concatenate([data.c, tall.c]),
        alpha_i=np.concatenate([data.alpha_i, tall.alpha_i]), alpha_f=np.concatenate([data.alpha_f, tall.alpha_f]),
        height=np.concatenate([data.height, tall.height + 1.0]), range=np.concatenate([data.range, tall.range]),
    )
    top = float(data.height[np.isclose(data.mass, 0.043) | np.isclose(data.mass, 0.033)].max())
    for kind, (r, h) in pick_queries(both, mass=0.035).items():
        assert h < top + 0.2, kind
    assert any(h > top + 0.2 for _, h in pick_queries(both).values())  # without the mass they may lie up there
