"""Issue 17 item 3: an answer outside the commandable box is searched from, not kept for being within the
planner's 1 cm tolerance."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from flickctl.domain.profile import load_profile
from flickctl.services.calibration.flights import CalibrationFlights

ROOT = Path(__file__).resolve().parents[1]


class _CornerLookup:
    """A look-up over the lab's box whose flights shrink toward its low-α_i, high-α_f corner (as the lab's do) and
    whose nearest to (0.30, 0.30) m is that corner, 20/5 deg, 0.85 cm off in range."""

    def __init__(self):
        gi, gf = np.meshgrid(np.radians(np.arange(20.0, 40.01, 0.5)), np.radians(np.arange(-10.0, 5.01, 0.5)),
                             indexing="ij")
        ai, af = gi.ravel(), gf.ravel()
        di, df = np.degrees(ai) - 20.0, np.degrees(af) - 5.0
        apex, rng = 0.30 + 0.011 * di - 0.004 * df, 0.3085 + 0.016 * di - 0.003 * df
        self.flights = CalibrationFlights(np.column_stack([np.full(len(ai), 0.024), ai, af, apex, rng]))


def test_an_answer_outside_the_box_is_searched_from_not_kept_for_being_inside_the_tolerance():
    import math

    from flickctl.services.planning.planner import _verified_command

    lp = load_profile(ROOT / "profiles" / "lab.yaml")
    model = _CornerLookup()
    # 19.96/4.61 deg (outside the box by 0.04 deg of alpha_i): clipped to 20.00/4.61, 0.98 cm from the target on
    # the look-up, inside the 1 cm tolerance; the corner 20/5 is 0.85 cm off
    a, f, miss0, miss = _verified_command(model, lp.profile, 0.024, math.radians(19.96), math.radians(4.61), 0.30,
                                          0.30)
    assert 0.0095 < miss0 < 0.01
    assert abs(math.degrees(a) - 20.0) < 0.05 and abs(math.degrees(f) - 5.0) < 0.05 and miss < miss0 - 5e-4
    # the same command inside the box is the network's own answer and is kept
    a, f, miss0, miss = _verified_command(model, lp.profile, 0.024, math.radians(20.0), math.radians(4.61), 0.30,
                                          0.30)
    assert (a, f) == (math.radians(20.0), math.radians(4.61)) and miss == miss0
