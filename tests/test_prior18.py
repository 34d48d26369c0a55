"""Issue 17 item 3, continued (prior18): the residual look-up's neighbour count chosen per column by leave-one-out,
the changed cell's row-1 reachability, and the --init correction of the lab model."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from flickctl.services.calibration.prior import CorrectedFlights, loo_neighbours

ROOT = Path(__file__).resolve().parents[1]


def _rows(n: int, seed: int = 0) -> np.ndarray:
    """Flicks over the lab's box (three masses): column 3 a smooth curved function with no noise, column 4 a
    constant plus 1 cm noise, column 5 zero."""
    rng = np.random.default_rng(seed)
    m = rng.choice([0.014, 0.024, 0.034], n)
    ai = np.radians(rng.uniform(20, 40, n))
    af = np.radians(rng.uniform(-10, 5, n))
    curved = 0.05 * np.sin(2 * ai / math.radians(5.0)) * np.cos(af / math.radians(5.0))
    noise = 0.3 + rng.normal(0, 0.01, n)
    return np.column_stack([m, ai, af, curved, noise, np.zeros(n)])


def test_leave_one_out_picks_few_neighbours_for_a_curved_column_and_many_for_a_noisy_one():
    best, scores = loo_neighbours(_rows(120))
    assert best[3] <= 16 < 48 <= best[4], best  # local shape, no noise: small neighbourhoods follow it
    # the chosen count is the least leave-one-out error among the candidates, each scored
    assert scores[3][best[3]] == min(scores[3].values()) and set(scores[3]) >= {8, 24, 119}


def test_corrected_look_up_uses_each_columns_own_neighbour_count():
    rows = _rows(120, seed=1)

    def zero(mass, ai, af):
        return np.zeros((len(np.atleast_1d(ai)), 3))

    cf = CorrectedFlights(rows, zero)
    assert cf.residual_k[3] < cf.residual_k[4]
    q_i, q_f = np.radians([25.0, 33.0]), np.radians([-4.0, 2.0])
    got = cf.forward_batch(0.024, q_i, q_f)
    from flickctl.services.calibration.prior import _ResidualFit

    fit = _ResidualFit(rows)
    for col in (3, 4):
        want = fit.forward_batch(0.024, q_i, q_f, cols=(col,), k=cf.residual_k[col])[:, 0]
        assert np.allclose(got[:, col - 3], want, atol=1e-12), col


# --- the --init command correction (prior.fit_command_offset) ------------------------------------------------------

LAB = ROOT / "profiles" / "lab.yaml"
DATA = ROOT / "calibration" / "lab" / "flicks.csv"
LAB_MODEL = ROOT / "calibration" / "lab" / "model.json"


def _shifted_csv(tmp_path, n: int, dai_deg: float, daf_deg: float) -> Path:
    """The first n lab flicks with their commands moved by (dai, daf): a cell whose finger needs those offsets for
    the same flights."""
    import csv

    with open(DATA, newline="") as f:
        rows = list(csv.DictReader(f))
    out = tmp_path / "shifted.csv"
    with open(out, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        for r in rows[:n]:
            r = dict(r)
            r["alpha_i_deg"] = str(float(r["alpha_i_deg"]) + dai_deg)
            r["alpha_f_deg"] = str(float(r["alpha_f_deg"]) + daf_deg)
            w.writerow(r)
    return out


def test_init_correction_recovers_a_command_offset_and_is_recorded_and_applied(tmp_path):
    import json

    from flickctl.api import calibration_train
    from flickctl.services.calibration.model import LearnedFingerModel

    lab = LearnedFingerModel.load(LAB_MODEL)
    out = tmp_path / "m.json"
    calibration_train(LAB, _shifted_csv(tmp_path, 20, 1.0, -0.5), out, init=LAB_MODEL)
    corr = json.loads(out.read_text())["prior"]["init"]["correction"]
    assert corr["kind"] == "command_offset" and corr["n"] == 20
    # the lab model's own error on its flicks is ~0.2 deg: the offset comes back within a few hundredths of that
    assert abs(corr["intercept_deg"][0] - 1.0) < 0.15 and abs(corr["intercept_deg"][1] + 0.5) < 0.15, corr
    assert corr["rms_after_deg"][0] < corr["rms_before_deg"][0] and corr["rms_after_deg"][1] < corr["rms_before_deg"][1]
    model = LearnedFingerModel.load(out)
    # the network is the lab model's, unchanged; the correction is added to its answer (batch and single alike)
    x = np.array([[0.024, -4.0, 2.7, 0.05], [0.034, -5.5, 3.0, 0.04]])
    xn = (x - np.array(corr["x_mean"])) / np.array(corr["x_std"])
    want = lab.predict_batch(x) + np.column_stack([np.ones(2), xn]) @ np.array(corr["beta"]).T
    assert np.allclose(model.predict_batch(x), want, atol=1e-12)
    from flickctl.domain.ballistics import Parabola

    one = model.predict(0.024, Parabola(-4.0, 2.7, 0.05))
    assert np.allclose(one, want[0], atol=1e-12)


def test_a_malformed_init_correction_is_refused_naming_its_field(tmp_path):
    import json

    from flickctl.api import calibration_train
    from flickctl.errors import ModelUnavailable
    from flickctl.services.calibration.model import LearnedFingerModel

    out = tmp_path / "m.json"
    calibration_train(LAB, _shifted_csv(tmp_path, 12, 0.5, 0.0), out, init=LAB_MODEL)
    payload = json.loads(out.read_text())
    payload["prior"]["init"]["correction"]["beta"] = [[0.0, 0.0]]
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(payload))
    try:
        LearnedFingerModel.load(bad)
    except ModelUnavailable as e:
        assert e.field == "prior.init.correction" and "prior.init.correction is malformed" in str(e)
    else:
        raise AssertionError("a malformed correction loaded")


# --- the planner's c scan (planner._c_candidates, the refinement in _consistent_step1) ------------------------------


class _Flights:
    """A look-up whose c over the box runs from 0.02 to 0.09 m while the stored flicks' percentiles say 0.03-0.06;
    apex 0.5 m everywhere, range 0.5 m + 0.1 m per degree of α_i past 25°, c as the command's."""

    def c_range(self):
        return (0.03, 0.06)

    def forward_batch(self, mass, ai, af, cols=(3, 4, 5), k=24):
        ai, af = np.asarray(ai, dtype=float), np.asarray(af, dtype=float)
        lo, hi = math.radians(20.0), math.radians(40.0)
        c = 0.02 + 0.07 * (ai - lo) / (hi - lo)
        full = {3: np.full(len(ai), 0.5), 4: 0.5 + 0.1 * np.degrees(ai - math.radians(25.0)), 5: c}
        return np.column_stack([full[j] for j in cols])


class _Model:
    """Answers α_i for a query's c so that the answer is consistent (its look-up c equals the query's) only at
    c* = 0.0652 m, 0.6 mm off the scan's 2 mm grid; its look-up range there is exactly the target's 0.5 m plus
    0.1 m per degree off 25°."""

    def __init__(self, flights):
        self.flights = flights

    def predict_batch(self, x):
        c = np.asarray(x)[:, 3]
        ai = math.radians(25.0) + (c - 0.0652) * math.radians(1.0) / 0.0025  # 1° per 2.5 mm of c
        return np.column_stack([ai, np.full(len(c), math.radians(-3.0))])


def test_c_candidates_reach_past_the_flicks_percentiles_at_the_same_spacing():
    from flickctl.domain.profile import load_profile
    from flickctl.services.planning.planner import _c_candidates

    prof = load_profile(LAB).profile
    cs = _c_candidates(_Flights(), prof, 0.024, (0.03, 0.06), 16)
    d = 0.03 / 15
    assert np.allclose(np.diff(cs), d)
    assert cs.min() < 0.02 + d and cs.max() > 0.09 - d  # the box's c, both ways
    assert np.isclose(cs, 0.03).any() and np.isclose(cs, 0.06).any()  # the percentile scan kept as it was


def test_step1_refines_c_between_the_best_candidates_neighbours():
    from flickctl.domain.profile import load_profile
    from flickctl.services.planning.planner import _consistent_step1

    prof = load_profile(LAB).profile
    fl = _Flights()
    par, ai, af = _consistent_step1(prof, _Model(fl), 0.024, 0.5, 0.5, 0.05)
    rng = fl.forward_batch(0.024, [ai], [af])[0, 1]
    # the 2 mm scan alone lands up to 0.8° (8 cm of range) off; the refinement to within 0.3 mm of c
    assert abs(rng - 0.5) < 0.015 and abs(par.c - 0.0652) < 3e-4, (rng, par.c)


def test_an_unknown_prior_is_refused_once_by_name(tmp_path):
    from flickctl.api import calibration_train
    from flickctl.errors import FlickctlError

    try:
        calibration_train(LAB, _shifted_csv(tmp_path, 12, 0.0, 0.0), tmp_path / "m.json", prior="physic")
    except FlickctlError as e:
        assert e.field == "--prior" and "unknown prior 'physic'; use none or physics" in str(e)
    else:
        raise AssertionError("an unknown prior trained")
    assert not (tmp_path / "m.json").exists()
