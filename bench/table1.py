"""The paper's Table I protocol in the plant with the shipped finger model (or an unweighted one).

For each of the seven rows (target apex = stationary range, arm speed), five seeded throws of disc24 on the open
table with the planned finger parameters; prints the mean absolute error of the apex (against the target) and of the
landing point (against the planned R + v·T), with the paper's errors beside ours.
Usage: python bench/table1.py [--no-density-weighting] [--trials 5]
"""

from __future__ import annotations

import argparse
import math
import tempfile
from pathlib import Path

from flickctl.api import calibration_train, load_model, make_plan
from flickctl.calibration.model import LearnedFingerModel
from flickctl.controller import ThrowParams
from flickctl.profile import load_profile
from flickctl.report import PAPER_TABLE1
from flickctl.sim.noise import NoiseModel
from flickctl.sim.plant import BulletPlant, PlantSettings
from flickctl.throw import throw_once


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--no-density-weighting", action="store_true")
    ap.add_argument("--trials", type=int, default=5)
    args = ap.parse_args()
    lp = load_profile("profiles/lab.yaml")
    if args.no_density_weighting:
        tmp = Path(tempfile.mkdtemp()) / "unweighted.json"
        calibration_train(lp, out=tmp, density_weighting=False)
        model = LearnedFingerModel.load(tmp, profile_hash=lp.hash)
    else:
        model = load_model(lp, required=True)
    f = lp.profile.finger
    print(f"model: {'unweighted' if args.no_density_weighting else 'density-weighted'} ({model.hash[:12]})")
    print(f"{'row':>3} {'v':>4} {'H=R':>5} {'alpha_i':>7} {'alpha_f':>7}  {'H MAE cm':>8} {'paper':>5}  "
          f"{'R MAE cm':>8} {'paper':>5}  outcomes")
    with BulletPlant(lp.profile, settings=PlantSettings(obstacles=False), noise=NoiseModel.default()) as plant:
        for i, (v, h, h_paper, r_paper) in enumerate(PAPER_TABLE1):
            plan = make_plan(lp, "disc24", height=h, range_=h, arm_speed=v, model=model)
            ai = min(max(math.radians(plan["alpha_i_deg"]), f.alpha_i_range[0]), f.alpha_i_range[1])
            af = min(max(math.radians(plan["alpha_f_deg"]), f.alpha_f_range[0]), f.alpha_f_range[1])
            herr, rerr, kinds = [], [], []
            for k in range(args.trials):
                o = throw_once(plant, lp, "disc24", ThrowParams(ai, af, v), 1000 + 10 * i + k).outcome
                kinds.append(o.outcome)
                if o.max_height_m is not None:
                    herr.append(abs(o.max_height_m - h))
                    rerr.append(abs(o.landing_x_m - plan["predicted_range_m"]))
            hm = 100 * sum(herr) / len(herr) if herr else float("nan")
            rm = 100 * sum(rerr) / len(rerr) if rerr else float("nan")
            print(f"{i + 1:>3} {v:>4.1f} {h:>5.2f} {math.degrees(ai):>7.1f} {math.degrees(af):>7.1f}  {hm:>8.1f} "
                  f"{h_paper:>5.1f}  {rm:>8.1f} {r_paper:>5.1f}  {', '.join(sorted(set(kinds)))}")


if __name__ == "__main__":
    main()
