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
