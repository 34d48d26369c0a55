"""The paper's Table I protocol in the plant (planned throws of disc24 to H = R targets at four arm speeds).

For each of the seven rows (target apex = stationary range, arm speed), ``trials`` seeded throws of disc24 on the
open table with the planned finger parameters; the errors are the mean absolute error of the apex against the
target and of the landing point against the planned one (R + v·T with step 2's drag allowance).
"""

from __future__ import annotations

import math

from ..planning.service import make_plan, planned_angles
from ..report import PAPER_TABLE1


def table1_rows(lp, model, *, trials: int = 5, object_name: str = "disc24", on_row=None,
                base_seed: int = 1000) -> list[dict]:
    from ...sim.noise import NoiseModel
    from ...sim.plant import BulletPlant, PlantSettings
    from ..controller import ThrowParams
    from ..throwing import throw_once

    rows = []
    with BulletPlant(lp.profile, settings=PlantSettings(obstacles=False), noise=NoiseModel.default()) as plant:
        for i, (v, h, h_paper, r_paper) in enumerate(PAPER_TABLE1):
            plan = make_plan(lp, object_name, height=h, range_=h, arm_speed=v, model=model)
            ai, af = planned_angles(lp, plan)
            herr, rerr, kinds = [], [], []
            for k in range(trials):
                o = throw_once(plant, lp, object_name, ThrowParams(ai, af, v), base_seed + 10 * i + k).outcome
                kinds.append(o.outcome)
                if o.max_height_m is not None and o.landing_x_m is not None:
                    herr.append(abs(o.max_height_m - h))
                    rerr.append(abs(o.landing_x_m - plan["target_landing_m"]))
            row = {"row": i + 1, "arm_speed_mps": v, "target_m": h, "alpha_i_deg": math.degrees(ai),
                   "alpha_f_deg": math.degrees(af), "clipped": bool(plan["notes"]) and any(
                       "outside the commandable" in n for n in plan["notes"]),
                   "flights": len(herr), "outcomes": sorted(set(kinds)),
                   "height_mae_m": sum(herr) / len(herr) if herr else None,
                   "range_mae_m": sum(rerr) / len(rerr) if rerr else None,
                   "paper_height_mae_cm": h_paper, "paper_range_mae_cm": r_paper}
            rows.append(row)
            if on_row:
                on_row(row)
    return rows
