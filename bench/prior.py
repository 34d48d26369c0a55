"""Issue 17 item 3: the physics prior's data efficiency and a changed cell, measured in one run.

Every model is judged the same way, with the model look-up planner (``planner="model"``: the network's answer
checked against its own forward look-up, nothing else: no scoop, tumble or launch data), on the same throw seeds:

- Table I: the paper's seven rows (disc24, target apex = stationary range 30/40/50 cm, arm 0/0.2/0.5/1.0 m/s), each
  thrown ``--trials`` times on the open table (scooped, moving arm, as the ``table1`` campaign throws them); errors
  as ``flickctl.services.report`` measures them: |apex − target apex| and |landing − planned landing R + v·T|.
  Reported: the mean over the rows of each row's MAE, and the worst row's.
- Fig. 6: the learning curve's three queries (low/moderate/high density of the lab's 440 flicks) thrown with disc35
  (a mass no model was trained on), arm still, placed on the finger (``curve.query_errors``).

Part A, the lab (profiles/lab.yaml, calibration/lab/flicks.csv): nested subsets of the 440 flicks (one permutation,
seeded by --seed), n = 10, 20, 40, 110, 440, each trained with prior none and prior physics (training seed --seed),
and the shipped lab model (calibration/lab/model.json, 440 flicks, prior none) as the reference row.
Part B, a changed cell: the lab with finger.geometry.blade_angle −15° (lab −17°), a scratch profile under
--scratch; its own placed flicks collected in its plant (seed --seed + 1), models from the first 5, 10, 20: with
the lab model as the prior (--init), with prior physics, with prior none; and the lab model as it is.

Usage: python bench/prior.py --seed 32000 --workers 2 [--trials 5] [--scratch /tmp/prior17]
"""

from __future__ import annotations

import argparse
import math
import multiprocessing as mp
import os
import re
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
TABLE1 = [(0.30, 0.30, 0.2), (0.40, 0.40, 0.2), (0.50, 0.50, 0.2), (0.50, 0.50, 0.0), (0.50, 0.50, 0.2),
          (0.50, 0.50, 0.5), (0.50, 0.50, 1.0)]  # profiles/campaigns/table1.yaml: (apex, range, arm speed)
CHANGED_BLADE_DEG = -15.0

_state: dict = {}


def _plant(lp):
    from flickctl.sim.noise import NoiseModel
    from flickctl.sim.plant import BulletPlant, PlantSettings

    key = str(lp.path)
    if key not in _state:
        plant = BulletPlant(lp.world, settings=PlantSettings(obstacles=False), noise=NoiseModel.default())
        plant.connect()
        _state[key] = plant
    return _state[key]


def evaluate(lp, model, seed: int, trials: int, queries: dict | None) -> dict:
    """Table I rows and (with ``queries``) the Fig. 6 queries of one model, with throw seeds from ``seed`` only."""
    from flickctl.errors import FlickctlError
    from flickctl.services.calibration.curve import query_errors
    from flickctl.services.controller import ThrowParams
    from flickctl.services.planning.service import make_plan
    from flickctl.services.throwing import throw_once

    plant = _plant(lp)
    rows = []
    for i, (h, r, v) in enumerate(TABLE1):
        try:
            plan = make_plan(lp, "disc24", height=h, range_=r, arm_speed=v, model=model, planner="model")
        except FlickctlError as e:
            rows.append({"row": i + 1, "refused": str(e).splitlines()[0][:100]})
            continue
        ai, af = math.radians(plan["alpha_i_deg"]), math.radians(plan["alpha_f_deg"])
        target_land = plan.get("target_landing_m", plan["predicted_range_m"])
        he, re_, outc = [], [], []
        for k in range(trials):
            o = throw_once(plant, lp, "disc24", ThrowParams(ai, af, plan["arm_speed_mps"]),
                           seed + 100 * i + k).outcome
            outc.append(o.outcome)
            if o.max_height_m is not None:
                he.append(abs(o.max_height_m - h))
            if o.landing_x_m is not None:
                re_.append(abs(o.landing_x_m - target_land))
        rows.append({"row": i + 1, "alpha_i_deg": plan["alpha_i_deg"], "alpha_f_deg": plan["alpha_f_deg"],
                     "h_mae": float(np.mean(he)) if he else None, "r_mae": float(np.mean(re_)) if re_ else None,
                     "flights": len(he), "outcomes": outc})
    out = {"table1": rows}
    if queries is not None:
        out["fig6"] = query_errors(lp, plant, model, queries, object_name="disc35", trials=trials,
                                   seed_base=seed + 5000)
    return out


def _job(job: dict) -> dict:
    from flickctl.domain.profile import load_profile
    from flickctl.services.calibration.dataset import load_flights
    from flickctl.services.calibration.model import LearnedFingerModel
    from flickctl.services.calibration.prior import fit_prior, model_in_memory

    t0 = time.perf_counter()
    lp = load_profile(job["profile"])
    info: dict = {}
    if job["kind"] == "file":
        model = LearnedFingerModel.load(job["model"])
    else:
        data = load_flights(job["data"], min_flights=3)
        sub = data.subset(np.array(job["idx"]))
        init = LearnedFingerModel.load(job["init"]) if job.get("init") else None
        res, rec = fit_prior(lp.profile, sub, prior=job["prior"], init=init, seed=job["train_seed"])
        model = model_in_memory(lp.profile, sub, res, rec)
        info = {"best_epoch": res.best_epoch, "epochs_run": res.epochs_run,
                "physics_fit_rms_cm": None if rec is None or "fit" not in rec else
                [round(100 * v, 2) for v in rec["fit"]["rms_m"]],
                "physics_params": None if rec is None or "physics" not in rec else rec["physics"]["params"]}
    ev = evaluate(lp, model, job["throw_seed"], job["trials"], job.get("queries"))
    return {**job, **ev, "info": info, "model_hash": model.hash[:12], "wall_s": time.perf_counter() - t0}


def changed_profile(scratch: Path) -> Path:
    """profiles/lab.yaml with the blade at −15° (name cell15), planning with the lab model by absolute path."""
    text = (ROOT / "profiles" / "lab.yaml").read_text()
    text, n1 = re.subn(r"^name: lab\b", "name: cell15", text, count=1, flags=re.M)
    text, n2 = re.subn(r"^(\s*blade_angle:\s*)-17 deg", rf"\g<1>{CHANGED_BLADE_DEG:g} deg", text, count=1, flags=re.M)
    text, n3 = re.subn(r"^(\s*model:\s*)\.\./calibration/lab/model\.json",
                       rf"\g<1>{ROOT / 'calibration' / 'lab' / 'model.json'}", text, count=1, flags=re.M)
    if (n1, n2, n3) != (1, 1, 1):
        raise SystemExit(f"profiles/lab.yaml changed shape: name {n1}, blade_angle {n2}, model {n3} substitutions")
    (scratch / "profiles").mkdir(parents=True, exist_ok=True)
    p = scratch / "profiles" / "cell15.yaml"
    p.write_text(text)
    return p


def _agg(res: dict) -> tuple:
    rows = [r for r in res["table1"] if r.get("h_mae") is not None]
    refused = sum(1 for r in res["table1"] if "refused" in r)
    if not rows:
        return (math.nan, math.nan, math.nan, math.nan, refused)
    h = [r["h_mae"] for r in rows]
    rr = [r["r_mae"] for r in rows if r["r_mae"] is not None]
    return (100 * float(np.mean(h)), 100 * max(h), 100 * float(np.mean(rr)), 100 * max(rr), refused)


def _fig6(res: dict) -> str:
    q = {r["query"]: r for r in res.get("fig6", [])}
    parts = []
    for k in ("low", "moderate", "high"):
        r = q.get(k)
        if r is None or r["height_mae_m"] is None:
            parts.append(f"{k} n/a")
        else:
            parts.append(f"{100 * r['height_mae_m']:.1f}/{100 * r['range_mae_m']:.1f}")
    return " ".join(parts)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seed", type=int, required=True)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--trials", type=int, default=5)
    ap.add_argument("--sizes", default="10,20,40,110,440")
    ap.add_argument("--changed-sizes", default="5,10,20")
    ap.add_argument("--scratch", type=Path, default=Path("/tmp/prior17"))
    ap.add_argument("--skip-lab", action="store_true", help="Part B only.")
    ap.add_argument("--skip-changed", action="store_true", help="Part A only.")
    args = ap.parse_args()
    os.chdir(ROOT)
    from flickctl.domain.profile import load_profile
    from flickctl.services.calibration.collect import collect
    from flickctl.services.calibration.curve import pick_queries
    from flickctl.services.calibration.dataset import load_flights

    t0 = time.perf_counter()
    S = args.seed
    sizes = [int(v) for v in args.sizes.split(",")]
    csizes = [int(v) for v in args.changed_sizes.split(",")]
    lab = str(ROOT / "profiles" / "lab.yaml")
    lab_data = str(ROOT / "calibration" / "lab" / "flicks.csv")
    lab_model = str(ROOT / "calibration" / "lab" / "model.json")
    lp = load_profile(lab)
    flights = load_flights(lab_data)
    queries = pick_queries(flights, mass=lp.profile.object("disc35").mass)
    order = np.random.default_rng(S).permutation(len(flights))
    jobs = []
    # the same throw seeds for every model of a cell (S + 10000 in the lab, S + 20000 in the changed cell)
    if not args.skip_lab:
        jobs.append({"part": "lab", "label": "lab model (shipped, 440, prior none)", "kind": "file", "profile": lab,
                     "model": lab_model, "n": 440, "prior": "none", "throw_seed": S + 10000, "trials": args.trials,
                     "queries": queries})
        for n in sizes:
            for prior in ("none", "physics"):
                jobs.append({"part": "lab", "label": f"prior {prior}", "kind": "train", "profile": lab,
                             "data": lab_data, "idx": sorted(int(i) for i in order[:n]), "n": n, "prior": prior,
                             "train_seed": S, "throw_seed": S + 10000, "trials": args.trials, "queries": queries})
    if not args.skip_changed:
        args.scratch.mkdir(parents=True, exist_ok=True)
        cprof = changed_profile(args.scratch)
        cdata = args.scratch / f"cell15-flicks-{S}.csv"
        clp = load_profile(cprof)
        t = time.perf_counter()
        collect(clp, cdata, samples=max(csizes), seed=S + 1, workers=args.workers)
        print(f"changed cell: {cprof} (blade_angle {CHANGED_BLADE_DEG:g} deg), {max(csizes)} placed flicks "
              f"collected into {cdata} in {time.perf_counter() - t:.0f} s (seed {S + 1})", flush=True)
        cf = load_flights(cdata, min_flights=3)
        jobs.append({"part": "changed", "label": "lab model as it is", "kind": "file", "profile": str(cprof),
                     "model": lab_model, "n": 0, "prior": "none", "throw_seed": S + 20000, "trials": args.trials})
        for n in csizes:
            idx = list(range(min(n, len(cf))))
            for label, prior, init in (("--init lab model", "none", lab_model), ("prior physics", "physics", None),
                                       ("prior none", "none", None)):
                jobs.append({"part": "changed", "label": label, "kind": "train", "profile": str(cprof),
                             "data": str(cdata), "idx": idx, "n": n, "prior": prior, "init": init, "train_seed": S,
                             "throw_seed": S + 20000, "trials": args.trials})
    print(f"{len(jobs)} models on {args.workers} workers; base seed {S}", flush=True)
    if args.workers <= 1:
        results = [_job(j) for j in jobs]
    else:
        with mp.get_context("spawn").Pool(args.workers, maxtasksperchild=4) as pool:
            results = pool.map(_job, jobs, chunksize=1)
    for r in results:
        if r.get("queries"):
            r["queries"] = None
    _report(results, S, args, time.perf_counter() - t0)


def _report(results, S, args, wall) -> None:
    print(f"\n# Physics prior, base seed {S} (python bench/prior.py --seed {S} --workers {args.workers} "
          f"--trials {args.trials}); {wall / 60:.1f} min\n")
    print("Planner: the model look-up planner (planner=model) for every row; Table I = 7 rows x "
          f"{args.trials} throws of disc24 (throw seeds {S + 10000}+100*row+k in the lab, {S + 20000}+... in the "
          "changed cell); Fig. 6 = the three queries with disc35, arm still, placed (seeds from "
          f"{S + 15000}). H / R = apex / landing MAE [cm]: mean over rows (worst row).\n")
    lab = [r for r in results if r["part"] == "lab"]
    if lab:
        print("## A. Learning curve in the lab (nested subsets of calibration/lab/flicks.csv)\n")
        print("| flicks | prior | Table I H mean (worst) | Table I R mean (worst) | refused rows | Fig. 6 H/R low mod "
              "high | physics fit rms H/R/c cm | model |")
        print("|---|---|---|---|---|---|---|---|")
        for r in sorted(lab, key=lambda r: (r["kind"] != "file", r["n"], r["prior"])):
            hm, hw, rm, rw, ref = _agg(r)
            fit = r["info"].get("physics_fit_rms_cm") if r.get("info") else None
            print(f"| {r['n']} | {r['label']} | {hm:.2f} ({hw:.2f}) | {rm:.2f} ({rw:.2f}) | {ref} | {_fig6(r)} | "
                  f"{'' if fit is None else '/'.join(f'{v:.1f}' for v in fit)} | {r['model_hash']} |")
        by = {(r["n"], r["prior"], r["kind"]): _agg(r) for r in lab}
        a, b = by.get((40, "physics", "train")), by.get((440, "none", "train"))
        if a and b:
            ok = a[0] <= b[0] and a[2] <= b[2] and a[1] <= b[1] and a[3] <= b[3]
            print(f"\nAcceptance (prior physics from 40 flicks no worse than prior none from 440, Table I, same "
                  f"planner and seeds): H {a[0]:.2f} ({a[1]:.2f}) vs {b[0]:.2f} ({b[1]:.2f}) cm, R {a[2]:.2f} "
                  f"({a[3]:.2f}) vs {b[2]:.2f} ({b[3]:.2f}) cm: {'MET' if ok else 'NOT met'} (mean and worst row)")
    ch = [r for r in results if r["part"] == "changed"]
    if ch:
        print(f"\n## B. Changed cell: blade angle {CHANGED_BLADE_DEG:g} deg (lab -17 deg), its own placed flicks\n")
        print("| own flicks | model | Table I H mean (worst) | Table I R mean (worst) | refused rows | model |")
        print("|---|---|---|---|---|---|")
        for r in sorted(ch, key=lambda r: (r["n"], r["label"])):
            hm, hw, rm, rw, ref = _agg(r)
            print(f"| {r['n']} | {r['label']} | {hm:.2f} ({hw:.2f}) | {rm:.2f} ({rw:.2f}) | {ref} | "
                  f"{r['model_hash']} |")
        ref_lab = next((r for r in lab if r["kind"] == "file"), None)
        if ref_lab is not None:
            g = _agg(ref_lab)
            print(f"\nGoal: the lab model's Table I accuracy in the lab, H {g[0]:.2f} ({g[1]:.2f}) cm, R {g[2]:.2f} "
                  f"({g[3]:.2f}) cm, from at most 20 own flicks:")
            for r in sorted(ch, key=lambda r: (r["n"], r["label"])):
                if r["kind"] != "train":
                    continue
                a = _agg(r)
                ok = a[0] <= g[0] and a[2] <= g[2] and a[4] == 0
                print(f"- {r['label']}, {r['n']} flicks: H {a[0]:.2f}, R {a[2]:.2f} cm (mean): "
                      f"{'reached' if ok else 'not reached'}")
    print("\nPer-row detail (H/R MAE cm; outcomes):")
    for r in results:
        cells = []
        for t in r["table1"]:
            if "refused" in t:
                cells.append(f"r{t['row']} refused")
            else:
                cells.append(f"r{t['row']} {100 * (t['h_mae'] or math.nan):.1f}/{100 * (t['r_mae'] or math.nan):.1f}")
        print(f"- {r['part']} n={r['n']} {r['label']}: " + ", ".join(cells) + f" [{r['wall_s']:.0f} s]")
    sys.stdout.flush()


if __name__ == "__main__":
    main()
