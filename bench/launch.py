"""Measure each object's landing offset against the flickctl forward model (issue 16, item 2); write
calibration/<cell>/launch.csv (read by ``flickctl.services.planning.odds.LaunchOffsets``).

For every object x bucket of the Table II campaign: the flickctl plan's command (α_i, α_f, arm speed), thrown
--trials times on the open table (scooped, default noise) at each --seeds base; the centre of mass's x where it comes
down through the bucket's rim plane, against the forward model's prediction for that command WITHOUT any launch
offset. Per object: the mean residual (offset_m), its standard error, the spread between the two buckets' means.
Also prints, per cell, the residual's mean and sd and the apex residual, and the pooled trial-to-trial sds (the
forward model's SPREAD). Objects of the training discs' geometry are measured and printed but not written unless
--all (their launch is the calibration flicks').
Development seeds only (default 5000 and 5200), never a bench seed.
Usage: python bench/launch.py [--seeds 5000,5200] [--trials 8] [--out calibration/lab/launch.csv] [--all]
"""

from __future__ import annotations

import argparse
import csv
import math
from pathlib import Path

import numpy as np
import yaml

from flickctl.domain.profile import load_profile
from flickctl.services.flightprobe import probe_throw
from flickctl.services.planning import odds
from flickctl.services.planning.service import load_model
from flickctl.sim.noise import NoiseModel
from flickctl.sim.plant import BulletPlant, PlantSettings


def rim_crossing(samples, rim: float) -> float | None:
    s = np.asarray(samples, dtype=float)
    if len(s) < 5:
        return None
    d = s[int(np.argmax(s[:, 3])):]
    below = np.nonzero(d[:, 3] < rim)[0]
    if len(below) == 0 or below[0] == 0:
        return None
    q = int(below[0])
    z0, z1, x0, x1 = d[q - 1, 3], d[q, 3], d[q - 1, 1], d[q, 1]
    return float(x0 + (z0 - rim) / (z0 - z1) * (x1 - x0))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--campaign", default="profiles/campaigns/table2.yaml")
    ap.add_argument("--seeds", default="5000,5200")
    ap.add_argument("--trials", type=int, default=8)
    ap.add_argument("--out", default="calibration/lab/launch.csv")
    ap.add_argument("--all", action="store_true", help="Write every object, the training discs' geometry too.")
    args = ap.parse_args()
    camp = yaml.safe_load(Path(args.campaign).read_text())
    prof = Path(camp["profile"])
    lp = load_profile(prof if prof.is_absolute() else Path(args.campaign).parent / prof)
    model = load_model(lp, required=True)
    tumble, scoop = odds.odds_models(lp)
    cells = [(c["object"], c["bucket"]) for c in camp["cells"]]
    res: dict[tuple[str, str], list[float]] = {}
    apex: dict[tuple[str, str], list[float]] = {}
    with BulletPlant(lp.world, settings=PlantSettings(obstacles=False), noise=NoiseModel.default()) as plant:
        for base in (int(s) for s in args.seeds.split(",")):
            k = 0
            for o, b in cells:
                # the plan without any launch offset (the file this run writes must not steer its own commands)
                p = odds.plan_odds(lp.profile, o, bucket=b, model=model, tumble=tumble, scoop=scoop,
                                   launch=None).to_dict()
                ai, af, v = math.radians(p["alpha_i_deg"]), math.radians(p["alpha_f_deg"]), p["arm_speed_mps"]
                fm = odds.ForwardModel(lp.profile, o, model.flights, tumble=tumble, scoop=None).for_bucket(b)
                f = fm.evaluate(np.array([ai]), np.array([af]), np.array([v]), np.array([p["approach_speed_mps"]]))
                rim = lp.profile.cell.bucket(b).rim_height
                for _ in range(args.trials):
                    pr = probe_throw(plant, lp, o, ai, af, v, base + k)
                    k += 1
                    x = rim_crossing(pr.samples, rim)
                    if x is None or pr.apex is None:
                        continue
                    res.setdefault((o, b), []).append(x - float(f.landing[0]))
                    apex.setdefault((o, b), []).append(pr.apex - float(f.apex[0]))
    print("| object | bucket | n | landing resid mean cm | sd cm | apex resid mean cm | sd cm |")
    print("|---|---|---|---|---|---|---|")
    for (o, b), r in res.items():
        a = np.array(apex[(o, b)])
        print(f"| {o} | {b} | {len(r)} | {100 * np.mean(r):+.2f} | {100 * np.std(r, ddof=1):.2f} | "
              f"{100 * a.mean():+.2f} | {100 * a.std(ddof=1):.2f} |")
    dof = sum(len(r) - 1 for r in res.values())
    land_sd = math.sqrt(sum(np.var(r, ddof=1) * (len(r) - 1) for r in res.values()) / dof)
    apex_sd = math.sqrt(sum(np.var(a, ddof=1) * (len(a) - 1) for a in apex.values()) / dof)
    print(f"\npooled trial-to-trial sd: landing {100 * land_sd:.2f} cm, apex {100 * apex_sd:.2f} cm")
    trained = {n for n, ob in lp.profile.objects.items() if ob.trained}
    cal = [ob for ob in lp.profile.objects.values() if ob.trained]
    rows = []
    for o in dict.fromkeys(c[0] for c in cells):
        ob = lp.profile.object(o)
        same = o in trained or any(ob.shape == c.shape and ob.footprint_length == c.footprint_length
                                   and ob.thickness == c.thickness for c in cal)
        allr = np.concatenate([res[(o, b)] for b in ("bucket1", "bucket2") if (o, b) in res])
        means = [np.mean(res[(o, b)]) for b in ("bucket1", "bucket2") if (o, b) in res]
        row = {"object": o, "offset_m": round(float(allr.mean()), 4),
               "offset_se_m": round(float(allr.std(ddof=1) / math.sqrt(len(allr))), 4),
               "between_buckets_m": round(float(np.std(means)), 4), "n": len(allr),
               "seeds": f"{args.seeds} x {args.trials} per cell", "geometry": "calibration disc" if same else "own"}
        print(f"{o}: offset {100 * row['offset_m']:+.2f} cm (se {100 * row['offset_se_m']:.2f}, between buckets "
              f"{100 * row['between_buckets_m']:.2f}; {row['geometry']} geometry)")
        if args.all or not same:
            rows.append(row)
    out = Path(args.out)
    with out.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    print(f"wrote {out} ({len(rows)} objects)")


if __name__ == "__main__":
    main()
