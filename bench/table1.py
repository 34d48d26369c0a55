"""The paper's Table I protocol in the plant with the shipped finger model (or an unweighted one).

For each of the seven rows (target apex = stationary range, arm speed), five seeded throws of disc24 on the open
table with the planned finger parameters; prints the mean absolute error of the apex (against the target) and of the
landing point (against the planned R + v·T, with step 2's drag allowance), with the paper's errors beside ours.
Usage: python bench/table1.py [--no-density-weighting] [--trials 5]
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

from flickctl.api import calibration_train, load_model
from flickctl.domain.profile import load_profile
from flickctl.services.calibration.curve import pick_queries, query_errors
from flickctl.services.calibration.dataset import load_flights
from flickctl.services.calibration.model import LearnedFingerModel
from flickctl.services.calibration.table1 import table1_rows
from flickctl.sim.noise import NoiseModel
from flickctl.sim.plant import BulletPlant, PlantSettings


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--no-density-weighting", action="store_true")
    ap.add_argument("--trials", type=int, default=5)
    args = ap.parse_args()
    lp = load_profile("profiles/lab.yaml")
    if args.no_density_weighting:
        tmp = Path(tempfile.mkdtemp()) / "unweighted.json"
        calibration_train(lp, out=tmp, density_weighting=False)
        model = LearnedFingerModel.load(tmp, profile_hash=lp.model_key)
    else:
        model = load_model(lp, required=True)
    print(f"model: {'unweighted' if args.no_density_weighting else 'density-weighted'} ({model.hash[:12]})")
    print(f"{'row':>3} {'v':>4} {'H=R':>5} {'alpha_i':>7} {'alpha_f':>7}  {'H MAE cm':>8} {'paper':>5}  "
          f"{'R MAE cm':>8} {'paper':>5}  outcomes")

    def show(r: dict) -> None:
        hm = float("nan") if r["height_mae_m"] is None else 100 * r["height_mae_m"]
        rm = float("nan") if r["range_mae_m"] is None else 100 * r["range_mae_m"]
        clip = "  (target outside the commandable flicks: command clipped)" if r["clipped"] else ""
        print(f"{r['row']:>3} {r['arm_speed_mps']:>4.1f} {r['target_m']:>5.2f} {r['alpha_i_deg']:>7.1f} "
              f"{r['alpha_f_deg']:>7.1f}  {hm:>8.1f} {r['paper_height_mae_cm']:>5.1f}  {rm:>8.1f} "
              f"{r['paper_range_mae_cm']:>5.1f}  {', '.join(r['outcomes'])}{clip}")

    rows = table1_rows(lp, model, trials=args.trials, on_row=show)
    met = all(r["height_mae_m"] is not None and r["height_mae_m"] <= 0.015 and r["range_mae_m"] <= 0.030
              for r in rows)
    print(f"goal (every row: height MAE <= 1.5 cm, range MAE <= 3.0 cm): {'met' if met else 'NOT met'}")
    # beside Table I's disc24 (a training mass), the learning curve's low-, moderate- and high-density queries thrown
    # with disc35 (a mass the model was not trained on), arm still, each in a bin that the training masses either
    # side of 35 g (33 and 43 g) reach
    data = load_flights(Path("calibration") / lp.profile.name / "flicks.csv")
    print("\nqueries inside the calibrated flicks (disc35, not in the training set, arm still):")
    print(f"{'query':>9} {'R m':>5} {'H m':>5} {'alpha_i':>7} {'alpha_f':>7}  {'H MAE cm':>8}  {'R MAE cm':>8}")
    with BulletPlant(lp.profile, settings=PlantSettings(obstacles=False), noise=NoiseModel.default()) as plant:
        for q in query_errors(lp, plant, model, pick_queries(data, mass=lp.profile.object("disc35").mass),
                              trials=args.trials, seed_base=2000):
            hm = float("nan") if q["height_mae_m"] is None else 100 * q["height_mae_m"]
            rm = float("nan") if q["range_mae_m"] is None else 100 * q["range_mae_m"]
            print(f"{q['query']:>9} {q['query_range_m']:>5.2f} {q['query_height_m']:>5.2f} {q['alpha_i_deg']:>7.1f} "
                  f"{q['alpha_f_deg']:>7.1f}  {hm:>8.1f}  {rm:>8.1f}")

if __name__ == "__main__":
    main()
