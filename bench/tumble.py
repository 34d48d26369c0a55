"""Measure how the flicked objects tumble (issue 12/16: the attitude at the bar); write calibration/<cell>/tumble.csv.

Placed calibration flicks (arm still, default noise) on a grid of commands for each object named; each row is the
object's pitch at release θ0 and its pitch rate ω, the release delay after the flick command and the release point,
fitted over the first 0.25 s of free flight (``flickctl.services.flightprobe.tumble_flick``). The planner
(``flickctl.services.planning.odds.TumbleModel``) fits ω and θ0 over the command and the mass from these rows and
predicts the attitude where the flight passes the bar.
Usage: python bench/tumble.py [--objects disc24,pcb1,...] [--seed 4100] [--out calibration/lab/tumble.csv]
"""

from __future__ import annotations

import argparse
import csv
import math
from pathlib import Path

from flickctl.domain.profile import load_profile
from flickctl.services.flightprobe import tumble_flick
from flickctl.sim.noise import NoiseModel
from flickctl.sim.plant import BulletPlant, PlantSettings

OBJECTS = "disc24,disc43,pcb1,carton,nut27"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--profile", default="profiles/lab.yaml")
    ap.add_argument("--objects", default=OBJECTS)
    ap.add_argument("--seed", type=int, default=4100)
    ap.add_argument("--out", default="calibration/lab/tumble.csv")
    args = ap.parse_args()
    lp = load_profile(args.profile)
    grid = [(ai, af) for ai in (20, 30, 40) for af in (-10, 5)]
    rows = []
    with BulletPlant(lp.world, settings=PlantSettings(obstacles=False), noise=NoiseModel.default()) as plant:
        k = 0
        for name in args.objects.split(","):
            m = lp.profile.object(name).mass
            for ai, af in grid:
                r = tumble_flick(plant, lp, name, math.radians(ai), math.radians(af), args.seed + k)
                k += 1
                if r is None:
                    continue
                rows.append({"object": name, "mass_kg": m, "alpha_i_deg": ai, "alpha_f_deg": af,
                             "pitch0_deg": math.degrees(r["pitch0"]), "pitch_rate_dps": math.degrees(r["pitch_rate"]),
                             "fit_rms_deg": math.degrees(r["fit_rms"]), "release_dt_s": r["release_dt"],
                             "release_x_m": r["release_x"], "vx_mps": r["vx"], "seed": args.seed + k - 1})
            print(f"{name}: {sum(1 for r in rows if r['object'] == name)} flicks", flush=True)
    out = Path(args.out)
    with out.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    print(f"wrote {out} ({len(rows)} rows)")


if __name__ == "__main__":
    main()
