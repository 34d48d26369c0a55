"""Learning curves (the paper's Fig. 6): flight errors against the number of training flicks.

Three queries are picked from the data's density over range × height — the fullest bin (high), a bin of median
count (moderate) and a sparsely filled bin (low) — and for each training-set size a model is trained on a seeded
subset; each query is then thrown ``trials`` times, arm still, on the open table, with an object whose mass is not
in the training set (disc35 by default), and the error is the mean absolute error of apex and range.

One curve per prior (:mod:`.prior`: ``none``, the paper's network alone; ``physics``, the network on a fitted
physics model of the flick) and, with an ``init`` model, one for fine-tuning that model on the subsets (``init``):
the same subsets, training seed and throw seeds for every curve, so they differ by the prior alone.
"""

from __future__ import annotations

import math

import numpy as np

from ..planning.service import make_plan, planned_angles
from .dataset import FlightData, flight_table
from .flights import CalibrationFlights, FlightLookup
from .prior import fit_prior, model_in_memory
from .training import train


def pick_queries(data: FlightData, bins: int = 8, mass: float | None = None) -> dict[str, tuple[float, float]]:
    """(range, height) of a high-, a moderate- and a low-density bin centre of the data (densities over all flights,
    as in Fig. 5). With ``mass`` (the test object's), only bins that flights of both training masses either side of
    it reach are candidates: a bin only lighter discs reach is not a target an object of that mass can fly."""
    counts, r_edges, h_edges = np.histogram2d(data.range, data.height, bins=bins)
    ok = counts > 0
    if mass is not None:
        masses = np.unique(data.mass)
        lighter, heavier = masses[masses <= mass], masses[masses >= mass]
        for side in ([lighter.max()] if len(lighter) else []) + ([heavier.min()] if len(heavier) else []):
            sel = np.isclose(data.mass, side)
            reach, _, _ = np.histogram2d(data.range[sel], data.height[sel], bins=[r_edges, h_edges])
            ok &= reach > 0
        if not ok.any():
            ok = counts > 0
    centres = [((r_edges[i] + r_edges[i + 1]) / 2, (h_edges[j] + h_edges[j + 1]) / 2, counts[i, j])
               for i in range(bins) for j in range(bins) if ok[i, j]]
    centres.sort(key=lambda c: c[2])
    low = next(c for c in centres if c[2] >= 2) if any(c[2] >= 2 for c in centres) else centres[0]
    moderate = centres[len(centres) // 2]
    high = centres[-1]
    return {"low": (low[0], low[1]), "moderate": (moderate[0], moderate[1]), "high": (high[0], high[1])}


def query_errors(lp, plant, model, queries: dict[str, tuple[float, float]], *, object_name: str = "disc35",
                 trials: int = 5, seed_base: int = 0) -> list[dict]:
    """Throw each (range, height) query ``trials`` times, arm still, with the planned finger parameters; the mean
    absolute error of apex and range of each."""
    from ..controller import ThrowParams
    from ..throwing import throw_once

    rows = []
    for kind, (r, h) in queries.items():
        plan = make_plan(lp, object_name, height=h, range_=r, arm_speed=0.0, model=model)
        ai, af = planned_angles(lp, plan)
        herr, rerr = [], []
        for k in range(trials):
            o = throw_once(plant, lp, object_name, ThrowParams(ai, af, 0.0), seed_base + k).outcome
            if o.max_height_m is not None and o.range_m is not None:
                herr.append(abs(o.max_height_m - h))
                rerr.append(abs(o.range_m - r))
        rows.append({"query": kind, "query_range_m": r, "query_height_m": h, "alpha_i_deg": math.degrees(ai),
                     "alpha_f_deg": math.degrees(af), "flights": len(herr),
                     "height_mae_m": float(np.mean(herr)) if herr else None,
                     "range_mae_m": float(np.mean(rerr)) if rerr else None})
    return rows


def learning_curve(lp, data: FlightData, sizes, *, object_name: str = "disc35", trials: int = 5, seed: int = 0,
                   on_row=None, priors=("none",), init=None) -> list[dict]:
    from ...sim.noise import NoiseModel
    from ...sim.plant import BulletPlant, PlantSettings
    queries = pick_queries(data, mass=lp.profile.object(object_name).mass)
    rng = np.random.default_rng(seed)
    order = rng.permutation(len(data))
    rows = []
    with BulletPlant(lp.profile, settings=PlantSettings(obstacles=False), noise=NoiseModel.default()) as plant:
        for n in sizes:
            n = min(int(n), len(data))
            idx = np.sort(order[:n])
            sub = data.subset(idx)
            series = [(p, p, None) for p in priors] + ([("init", init.prior.kind, init)] if init is not None else [])
            for label, prior, start in series:
                if prior == "none" and start is None:  # the paper's curve, as it always was drawn
                    model = _InMemoryModel(train(sub, seed=seed), CalibrationFlights(flight_table(lp.profile, sub)))
                else:
                    res, rec = fit_prior(lp.profile, sub, prior=prior, init=start, seed=seed)
                    model = model_in_memory(lp.profile, sub, res, rec)
                for row in query_errors(lp, plant, model, queries, object_name=object_name, trials=trials,
                                        seed_base=seed * 1000 + 10 * n):
                    row = {"n_samples": n, "prior": label, **row}
                    rows.append(row)
                    if on_row:
                        on_row(row)
    return rows


class _InMemoryModel(FlightLookup):
    """A freshly trained model used without writing it to disk (same interface as LearnedFingerModel)."""

    def __init__(self, result, flights: CalibrationFlights):
        self._r = result
        self.hash = "in-memory"
        self.query_c = float(result.query_c)
        self._flights = flights

    def predict(self, mass, parabola):
        out = self._r.predict_batch(np.array([[mass, parabola.a, parabola.b, parabola.c]]))[0]
        return float(out[0]), float(out[1])

    def predict_batch(self, inputs):
        return self._r.predict_batch(np.asarray(inputs, dtype=float))
