"""The paper's Table I in the plant with the shipped finger model: the ``table1`` campaign
(profiles/campaigns/table1.yaml, the one Table I protocol), run into a temporary store.

For each of the seven rows (target apex = stationary range, arm speed), five seeded throws of disc24 on the open
table with the planned finger parameters; prints the mean absolute error of the apex (against the target) and of the
landing point (against the planned R + v·T, with step 2's drag allowance), with the paper's errors beside ours.
Usage: python bench/table1.py [--trials 5] [--workers 2]
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

from flickctl.api import load_model, run_batch
from flickctl.domain.profile import load_profile
from flickctl.services.calibration.curve import pick_queries, query_errors
from flickctl.services.calibration.dataset import load_flights
from flickctl.services.report import table1_rows
from flickctl.sim.noise import NoiseModel
from flickctl.sim.plant import BulletPlant, PlantSettings

CAMPAIGN = Path("profiles") / "campaigns" / "table1.yaml"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--trials", type=int, default=5)
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    lp = load_profile("profiles/lab.yaml")
    model = load_model(lp, required=True)
    print(f"model: {model.hash[:12]}; campaign {CAMPAIGN}")
    with tempfile.TemporaryDirectory() as tmp:
        report = run_batch(CAMPAIGN, store=Path(tmp) / "table1.sqlite", trials=args.trials, workers=args.workers)
    print(f"{'row':>3} {'target':>20}  {'H MAE cm':>8} {'paper':>5}  {'R MAE cm':>8} {'paper':>5}  outcomes")
    rows = table1_rows(report)
    for r in rows:
        hm = float("nan") if r["height_mae_cm"] is None else r["height_mae_cm"]
        rm = float("nan") if r["range_mae_cm"] is None else r["range_mae_cm"]
        print(f"{r['row']:>3} {r['target']:>20}  {hm:>8.1f} {r['paper_height_mae_cm']:>5.1f}  {rm:>8.1f} "
              f"{r['paper_range_mae_cm']:>5.1f}  {', '.join(r['outcomes'])}")
    met = all(c["height_mae_m"] is not None and c["height_mae_m"] <= 0.015 and c["range_mae_m"] <= 0.030
              for c in report["cells"])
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
