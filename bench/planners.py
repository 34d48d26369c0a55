"""The paper's planner against flickctl's (issue 16), in one run, in the same plant, on the same seeds.

For each planner (``paper``, ``flickctl``): the Table II campaign (profiles/campaigns/table2.yaml, or --campaign) and
the Table I protocol (profiles/campaigns/table1.yaml), with trial k on seed --seed + k for both planners. Prints side by
side: successes per cell and in total with Wilson 95 % intervals, failure kinds, Table I height and range MAE per row,
planning latency (warm p50/p99 of a plan), and the reliability of flickctl's predicted odds (bins of p_success against
the observed rate, with the Wilson interval of each bin's mean prediction).
Usage: python bench/planners.py --seed 7100 [--trials 10] [--workers 2] [--campaign FILE] [--no-table1] [--out F.md]
"""

from __future__ import annotations

import argparse
import json
import math
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

from flickctl.api import run_batch
from flickctl.domain.profile import load_profile
from flickctl.services.planning.service import make_plan
from flickctl.support.store import open_store

PLANNERS = ("paper", "flickctl")


def wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    if n == 0:
        return 0.0, 1.0
    p = k / n
    d = 1 + z * z / n
    c = (p + z * z / (2 * n)) / d
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    return max(0.0, c - h), min(1.0, c + h)


def campaign_copy(src: Path, tmp: Path, seed: int, planner: str, trials: int | None) -> Path:
    data = yaml.safe_load(src.read_text())
    data["base_seed"] = seed
    data["planner"] = planner
    if trials is not None:
        data["trials"] = trials
    prof = Path(data["profile"])
    data["profile"] = str(prof if prof.is_absolute() else (src.parent / prof).resolve())
    out = tmp / f"{src.stem}-{planner}.yaml"
    out.write_text(yaml.safe_dump(data, sort_keys=False))
    return out


def run(src: Path, tmp: Path, store: Path, seed: int, planner: str, trials: int | None, workers: int) -> list[dict]:
    f = campaign_copy(src, tmp, seed, planner, trials)
    rep = run_batch(f, store=store, workers=workers)
    cid = rep.get("campaign_id") or rep.get("id")
    with open_store(store) as st:
        if cid is None:
            cid = st.campaigns()[-1]["campaign_id"]
        rows = st.trials(cid)
    out = []
    for r in rows:
        res = r["result"] if isinstance(r["result"], dict) else json.loads(r["result"] or "{}")
        tgt = r["target"] if isinstance(r["target"], dict) else json.loads(r["target"] or "{}")
        out.append({"object": r["object"], "target": tgt, "outcome": r["outcome"], "result": res,
                    "cell": r["cell_index"]})
    return out


def latency(profile_file: str, planner: str, calls: int = 400) -> tuple[float, float]:
    lp = load_profile(profile_file)
    from flickctl.services.planning.service import load_model

    model = load_model(lp, required=True)
    make_plan(lp, "disc24", bucket="bucket1", model=model, planner=planner)
    ts = []
    for _ in range(calls):
        t0 = time.perf_counter()
        make_plan(lp, "disc24", bucket="bucket1", model=model, planner=planner)
        ts.append(time.perf_counter() - t0)
    a = np.array(ts) * 1e3
    return float(np.percentile(a, 50)), float(np.percentile(a, 99))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seed", type=int, required=True)
    ap.add_argument("--trials", type=int, default=None)
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--campaign", default="profiles/campaigns/table2.yaml")
    ap.add_argument("--table1", default="profiles/campaigns/table1.yaml")
    ap.add_argument("--no-table1", action="store_true")
    ap.add_argument("--out", default=None, help="Also write the tables (markdown) here.")
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="planners-"))
    store = tmp / "store.sqlite"
    lines: list[str] = []

    def say(s: str = "") -> None:
        print(s, flush=True)
        lines.append(s)

    t2 = {p: run(Path(args.campaign), tmp, store, args.seed, p, args.trials, args.workers) for p in PLANNERS}
    say(f"# planners at base seed {args.seed} ({args.campaign})")
    say("")
    say("| object | bucket | " + " | ".join(f"{p} in | {p} failures" for p in PLANNERS) + " |")
    say("|---|---|" + "---|---|" * len(PLANNERS))
    cells = sorted({(t["cell"], t["object"], t["target"].get("bucket")) for t in t2["paper"]})
    for ci, obj, b in cells:
        row = f"| {obj} | {b} |"
        for p in PLANNERS:
            ts = [t for t in t2[p] if t["cell"] == ci]
            k = sum(t["outcome"] == "in_bucket" for t in ts)
            lo, hi = wilson(k, len(ts))
            fails: dict[str, int] = {}
            for t in ts:
                if t["outcome"] != "in_bucket":
                    fails[t["outcome"]] = fails.get(t["outcome"], 0) + 1
            row += f" {k}/{len(ts)} [{lo:.2f}, {hi:.2f}] | {', '.join(f'{o} {n}' for o, n in fails.items()) or '-'} |"
        say(row)
    tot = ""
    for p in PLANNERS:
        k = sum(t["outcome"] == "in_bucket" for t in t2[p])
        n = len(t2[p])
        lo, hi = wilson(k, n)
        tot += f" {p} {k}/{n} [{lo:.3f}, {hi:.3f}];"
    say(f"\ntotal:{tot}")
    # the flickctl plans that said 'clears' and hit the bar (issue 12's acceptance)
    bad = sum(1 for t in t2["flickctl"] if t["outcome"] == "hit_bar"
              and ((t["result"].get("plan") or {}).get("bar_clearance_m") or -1) >= 0)
    say(f"flickctl hit_bar from a plan that said it clears: {bad}")
    if not args.no_table1:
        t1 = {p: run(Path(args.table1), tmp, store, args.seed, p, None, args.workers) for p in PLANNERS}
        say("\n| Table I row | v m/s | H=R m | " + " | ".join(f"{p} H MAE cm | {p} R MAE cm" for p in PLANNERS) + " |")
        say("|---|---|---|" + "---|---|" * len(PLANNERS))
        for ci in sorted({t["cell"] for t in t1["paper"]}):
            tg = next(t["target"] for t in t1["paper"] if t["cell"] == ci)
            row = f"| {ci + 1} | {tg.get('arm_speed_mps', 0):.1f} | {tg.get('height_m', 0):.2f} |"
            for p in PLANNERS:
                ts = [t for t in t1[p] if t["cell"] == ci and t["result"].get("max_height_m") is not None]
                he = [abs(t["result"]["max_height_m"] - t["result"]["plan"]["target_height_m"]) for t in ts]
                re_ = [abs(t["result"]["landing_x_m"] - t["result"]["plan"]["target_landing_m"]) for t in ts
                       if t["result"].get("landing_x_m") is not None]
                row += f" {100 * np.mean(he):.1f} | {100 * np.mean(re_):.1f} |" if he and re_ else " - | - |"
            say(row)
    say("")
    for p in PLANNERS:
        prof = Path(yaml.safe_load(Path(args.campaign).read_text())["profile"])
        p50, p99 = latency(str(prof if prof.is_absolute() else Path(args.campaign).parent / prof), p)
        say(f"plan latency {p}: p50 {p50:.3f} ms, p99 {p99:.3f} ms (warm, disc24 -> bucket1)")
    # reliability of the odds
    say("\n| p_success bin | trials | mean predicted | observed | Wilson 95 % of the mean prediction | inside |")
    say("|---|---|---|---|---|---|")
    preds = [((t["result"].get("plan") or {}).get("p_success"), t["outcome"] == "in_bucket") for t in t2["flickctl"]]
    preds = [(p, o) for p, o in preds if p is not None]
    for lo_b, hi_b in ((0.0, 0.5), (0.5, 0.8), (0.8, 0.9), (0.9, 0.95), (0.95, 0.99), (0.99, 1.0001)):
        sel = [(p, o) for p, o in preds if lo_b <= p < hi_b]
        if not sel:
            continue
        n = len(sel)
        mp = float(np.mean([p for p, _ in sel]))
        obs = sum(o for _, o in sel)
        lo, hi = wilson(round(mp * n), n)
        ok = lo <= obs / n <= hi
        say(f"| {lo_b:.2f}-{min(hi_b, 1):.2f} | {n} | {mp:.3f} | {obs}/{n} = {obs / n:.3f} | [{lo:.3f}, {hi:.3f}] | "
            f"{'yes' if ok else 'NO'}{'' if n >= 20 else ' (under 20 trials)'} |")
    if args.out:
        Path(args.out).write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
