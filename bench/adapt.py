"""Online correction against none (issue 17), side by side in one run, in the lab plant, on the same seeds.

For each case (nut27; the carton; disc24 whose plant object weighs 1.10x the catalog's; the carton whose plant drag
coefficient is 1.5x the catalog's: ``world:`` overrides, the planner keeps the catalog's) a campaign of the first
10 throws into bucket 1 and then the first 10 into bucket 2 (trial k on seed --seed + 100·case + k), run twice: with
online correction (``adapt: true``) and without (``adapt: false``), each in a fresh store of its own (so both arms
start from the same scoop map and no residual). Prints per case, arm and bucket: the outcomes in order, the misses,
the number of the last miss (1-10 within the bucket), and the landing residual after those throws (offset +- sd,
and the apex's), the posterior the correction planned on; for the arm without correction, what the same observations
would have taught (the same replay over its own trials, which it did not use).

Goal with correction: no case misses more than 2 of a bucket's 10 throws and none misses after its 4th.
Usage: python bench/adapt.py --seed 28000 [--workers 2] [--trials 10] [--out FILE.md]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
PROFILE = ROOT / "profiles" / "lab.yaml"


def cases(profile) -> list[tuple[str, str, dict | None]]:
    """(label, object, world override) of each case, the overrides scaled from the catalog's own values."""
    disc = profile.object("disc24")
    carton = profile.object("carton")
    return [
        ("nut27", "nut27", None),
        ("carton", "carton", None),
        (f"disc24, world mass 1.10x ({1e3 * disc.mass * 1.10:.1f} g)", "disc24",
         {"mass": f"{1e3 * disc.mass * 1.10:.4f} g"}),
        (f"carton, world Cd 1.5x ({carton.drag_coefficient * 1.5:.2f})", "carton",
         {"drag_coefficient": round(carton.drag_coefficient * 1.5, 6)}),
    ]


def campaign_file(tmp: Path, k: int, obj: str, world: dict | None, seed: int, trials: int, adapt: bool) -> Path:
    w = {} if world is None else {"world": world}
    data = {"name": f"adapt-case{k}-{'on' if adapt else 'off'}", "profile": str(PROFILE), "backend": "sim",
            "trials": trials, "base_seed": seed, "planner": "flickctl", "adapt": adapt,
            "cells": [{"object": obj, "bucket": "bucket1", **w}, {"object": obj, "bucket": "bucket2", **w}]}
    f = tmp / f"case{k}-{'on' if adapt else 'off'}.yaml"
    f.write_text(yaml.safe_dump(data, sort_keys=False))
    return f


def run_one(args: tuple) -> dict:
    """One campaign in a fresh store: its trials and the residual replay after each bucket's throws."""
    from flickctl.api import run_batch
    from flickctl.domain.profile import load_profile
    from flickctl.services.planning.adapt import encode, object_state, observation
    from flickctl.services.planning.odds import launch_offsets
    from flickctl.services.planning.service import load_model
    from flickctl.support.store import open_store

    f, store, obj, trials = args
    t0 = time.perf_counter()
    rep = run_batch(f, store=store, workers=1)
    wall = time.perf_counter() - t0
    lp = load_profile(PROFILE)
    model = load_model(lp, required=True)
    launch = launch_offsets(lp)
    with open_store(store, readonly=True) as st:
        rows = st.trials(rep["campaign_id"])
    # the observations of every trial, as the correction makes them (the arm without correction made none: the
    # same replay over its trials says what it would have learned)
    obs = []
    for r in rows:
        o = observation(lp.profile, r["result"], measured=True)
        if o is not None:
            obs.append({"campaign_id": "x", "trial_index": r["trial_index"], "model_hash": model.hash,
                        "observation": encode(o)})
    out = {"trials": rows, "wall_s": wall, "after": {}}
    for b, upto in (("bucket1", trials), ("bucket2", 2 * trials)):
        s = object_state(lp, obj, [o for o in obs if o["trial_index"] < upto], model, launch)
        out["after"][b] = s.as_dict(lp.profile.cell.buckets)
    return out


def short(outcome: str, bucket: str | None, target: str) -> str:
    if outcome == "in_bucket":
        return "in" if bucket == target else f"in:{bucket}"
    return {"hit_bar": "bar", "scoop_failed": "scoop", "no_launch": "nolaunch"}.get(outcome, outcome)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, required=True, help="base seed (case k's trial j: seed + 100 k + j)")
    ap.add_argument("--workers", type=int, default=2, help="campaigns run side by side")
    ap.add_argument("--trials", type=int, default=10, help="throws per bucket")
    ap.add_argument("--out", default=None, help="also write the tables to this markdown file")
    args = ap.parse_args()
    from flickctl.domain.profile import load_profile

    prof = load_profile(PROFILE).profile
    cs = cases(prof)
    tmp = Path(tempfile.mkdtemp(prefix="adapt-bench-"))
    jobs, keys = [], []
    for k, (_, obj, world) in enumerate(cs):
        for adapt in (True, False):
            f = campaign_file(tmp, k, obj, world, args.seed + 100 * k, args.trials, adapt)
            jobs.append((f, tmp / f"case{k}-{'on' if adapt else 'off'}.sqlite", obj, args.trials))
            keys.append((k, adapt))
    t0 = time.perf_counter()
    with ProcessPoolExecutor(max_workers=max(1, args.workers)) as ex:
        results = dict(zip(keys, ex.map(run_one, jobs), strict=True))
    wall = time.perf_counter() - t0
    lines: list[str] = []

    def say(s: str = "") -> None:
        print(s, flush=True)
        lines.append(s)

    say(f"# online correction at base seed {args.seed} (lab plant, {args.trials} throws per bucket, wall {wall:.0f} s)")
    say()
    say("| case | bucket | correction | outcomes in order | misses | last miss | landing residual after (cm) | "
        "apex residual after (cm) |")
    say("|---|---|---|---|---|---|---|---|")
    goal_ok = True
    summary = []
    for k, (label, _, _) in enumerate(cs):
        for b_i, b in enumerate(("bucket1", "bucket2")):
            for adapt in (True, False):
                res = results[(k, adapt)]
                rows = [r for r in res["trials"] if r["cell_index"] == b_i]
                outs = [short(r["result"]["outcome"], r["result"].get("bucket"), b) for r in rows]
                miss = [j + 1 for j, o in enumerate(outs) if o != "in"]
                a = res["after"][b]
                at = a["at_buckets"][b]
                land = (f"{100 * a['landing_offset']:+.2f} % +- {100 * a['landing_sd']:.2f} = "
                        f"{100 * at['offset_m']:+.1f} +- {100 * at['sd_m']:.1f} at {b} ({a['trials']} trials)")
                apex = f"{100 * a['apex_offset_m']:+.1f} +- {100 * a['apex_sd_m']:.1f}"
                say(f"| {label} | {b} | {'on' if adapt else 'off'} | {' '.join(outs)} | {len(miss)} | "
                    f"{miss[-1] if miss else '-'} | {land}{'' if adapt else ' (not used)'} | {apex} |")
                if adapt:
                    ok = len(miss) <= 2 and (not miss or miss[-1] <= 4)
                    goal_ok &= ok
                    summary.append(f"{label} {b}: {len(miss)} misses, last {miss[-1] if miss else '-'}: "
                                   f"{'meets' if ok else 'MISSES'} the goal")
    say()
    say("Goal with correction (per bucket: at most 2 misses of 10, none after the 4th):")
    for s in summary:
        say(f"- {s}")
    say(f"- all: {'met' if goal_ok else 'NOT met'}")
    tot = {a: sum(r["result"]["outcome"] == "in_bucket" and r["result"].get("bucket") == (r["target"] or {}).get(
        "bucket") for (k, aa), res in results.items() if aa == a for r in res["trials"]) for a in (True, False)}
    n = sum(len(res["trials"]) for (k, aa), res in results.items() if aa)
    say(f"- in the target bucket: with correction {tot[True]}/{n}, without {tot[False]}/{n}")
    say("- campaign wall times (s): " + ", ".join(f"case{k} {'on' if a else 'off'} {res['wall_s']:.0f}"
                                                 for (k, a), res in sorted(results.items())))
    if args.out:
        Path(args.out).write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
