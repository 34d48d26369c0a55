"""Equality of the fast plant with the reference, throw by throw (issue 18): ``bench/fidelity.py`` and its test.

Each seed gives one throw: a Table II cell (object and bucket, in turn: seed mod 14), α_i drawn uniformly across
the commandable box from the seed, α_f and the arm speed from the model's plan of that cell. Every throw runs on a
reference plant and on a fast plant, one after the other, so that both see the same load on a shared machine and
the speed ratio is measured in the same run.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

#: the cells of the paper's Table II (profiles/campaigns/table2.yaml)
TABLE2_OBJECTS = ("disc24", "disc35", "thin19", "pcb1", "pcb2", "nut27", "carton")
BUCKETS = ("bucket1", "bucket2")


def throw_jobs(lp, seeds, model) -> list[dict]:
    """One throw per seed: (object, bucket) in turn, α_i across the box, α_f and arm speed from the cell's plan."""
    from .planning.planner import plan_throw

    lo, hi = lp.profile.finger.alpha_i_range
    plans: dict[tuple[str, str], Any] = {}
    jobs = []
    for seed in seeds:
        cell = (TABLE2_OBJECTS[(seed // 2) % 7], BUCKETS[seed % 2])
        if cell not in plans:
            plans[cell] = plan_throw(lp.profile, cell[0], bucket=cell[1], model=model)
        plan = plans[cell]
        alpha_i = float(np.random.default_rng([seed, 18]).uniform(lo, hi))
        alpha_f = lp.profile.finger.commandable(alpha_i, math.radians(plan.alpha_f_deg))[1]
        jobs.append({"seed": seed, "object": cell[0], "bucket": cell[1], "alpha_i": alpha_i, "alpha_f": alpha_f,
                     "arm_speed": plan.arm_speed_mps, "approach_speed": plan.approach_speed_mps})
    return jobs


def compare(lp, seeds, model, on_throw=None) -> dict:
    """Throw every seed's job on both fidelities; the agreement and the speeds (see the module's docstring)."""
    from ..sim.noise import NoiseModel
    from ..sim.plant import BulletPlant, PlantSettings
    from .controller import ThrowParams
    from .throwing import throw_once

    plants = {f: BulletPlant(lp.world, settings=PlantSettings.named(f), noise=NoiseModel.default())
              for f in ("reference", "fast")}
    wall = {"reference": 0.0, "fast": 0.0}
    cpu = {"reference": 0.0, "fast": 0.0}  # this process's CPU time: on a shared machine, free of the others' load
    sim = {"reference": 0.0, "fast": 0.0}
    rows = []
    try:
        for job in throw_jobs(lp, seeds, model):
            params = ThrowParams(job["alpha_i"], job["alpha_f"], job["arm_speed"],
                                 approach_speed=job["approach_speed"])
            out = {}
            for fid, plant in plants.items():
                t0, c0 = time.perf_counter(), time.process_time()
                r = throw_once(plant, lp, job["object"], params, job["seed"], target_bucket=job["bucket"])
                wall[fid] += time.perf_counter() - t0
                cpu[fid] += time.process_time() - c0
                sim[fid] += r.sim_time_s
                out[fid] = r.outcome
            a, b = out["reference"], out["fast"]
            row = {**job, "reference": a.outcome, "fast": b.outcome, "same": a.outcome == b.outcome,
                   "apex_diff_m": None, "landing_diff_m": None}
            if a.max_height_m is not None and b.max_height_m is not None:
                row["apex_diff_m"] = b.max_height_m - a.max_height_m
            if a.landing_x_m is not None and b.landing_x_m is not None:
                row["landing_diff_m"] = b.landing_x_m - a.landing_x_m
            rows.append(row)
            if on_throw is not None:
                on_throw(row)
    finally:
        for plant in plants.values():
            plant.disconnect()

    def stats(key):
        v = np.abs([r[key] for r in rows if r[key] is not None])
        return {"n": int(v.size), "mean_m": float(v.mean()) if v.size else None,
                "max_m": float(v.max()) if v.size else None}

    return {"throws": len(rows), "same_outcome": sum(r["same"] for r in rows), "rows": rows,
            "wall_s": wall, "sim_s": sim, "speed_ratio": wall["reference"] / wall["fast"],
            "cpu_s": cpu, "cpu_ratio": cpu["reference"] / cpu["fast"] if cpu["fast"] else float("nan"),
            "real_time_factor": {f: sim[f] / wall[f] for f in wall}, "apex": stats("apex_diff_m"),
            "landing": stats("landing_diff_m")}
