"""The paper's planner against flickctl's (issue 16), in one run, in the same plant, on the same seeds.

For each planner (``paper``, ``flickctl``): the Table II campaign (profiles/campaigns/table2.yaml, or --campaign) and
the Table I protocol (profiles/campaigns/table1.yaml), with trial k on seed --seed + k for both planners. Prints side by
side: successes per cell and in total with Wilson 95 % intervals, failure kinds, Table I height and range MAE per row,
planning latency (warm p50/p99 of a plan), and the reliability of flickctl's predicted odds (bins of p_success against
the observed rate, with the Wilson interval of each bin's mean prediction).

For ``paper`` it also prints, per cell, the target (H = R) and what the calibration flicks say the (clipped) command
really flies (the forward look-up's apex H and stationary range R), so a reader sees why it fails; and a sensitivity
row: the paper's method with f queried at c = 0 (its formulas read literally in our frame, see paper.py) thrown at
--sensitivity-trials per cell, as fixed commands (not the baseline).

--pairs FILE writes flickctl's (p_success, landed) of every bucket trial as JSON; --reliability F1 F2 ... (no campaign
run) pools such files into one reliability table and, with --figure PNG, draws it.
Usage: python bench/planners.py --seed 7100 [--trials 10] [--workers 2] [--campaign FILE] [--no-table1] [--out F.md]
           [--pairs F.json] [--sensitivity-trials 3]
       python bench/planners.py --reliability A.json B.json [--figure F.png] [--out F.md]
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
from flickctl.services.planning.paper import plan_paper
from flickctl.services.planning.service import load_model, make_plan
from flickctl.support.store import open_store

PLANNERS = ("paper", "flickctl")


def wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    if n == 0:
        return 0.0, 1.0
    p = k / n
    d = 1 + z * z / n
    c = (p + z * z / (2 * n)) / d
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    # at k = n (k = 0) the bound is exactly 1 (0); computed, c + h came out 0.99999999 and a bin of 70/70 at a mean
    # prediction of 0.995 read "outside [0.948, 1.000]" (cell60, dev seed 24700)
    return (0.0 if k == 0 else max(0.0, c - h)), (1.0 if k == n else min(1.0, c + h))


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
    model = load_model(lp, required=True)
    make_plan(lp, "disc24", bucket="bucket1", model=model, planner=planner)
    ts = []
    for _ in range(calls):
        t0 = time.perf_counter()
        make_plan(lp, "disc24", bucket="bucket1", model=model, planner=planner)
        ts.append(time.perf_counter() - t0)
    a = np.array(ts) * 1e3
    return float(np.percentile(a, 50)), float(np.percentile(a, 99))


BINS = ((0.0, 0.5), (0.5, 0.8), (0.8, 0.9), (0.9, 0.95), (0.95, 0.99), (0.99, 1.0001))


def count_range(ps, level: float = 0.95) -> tuple[int, int]:
    """The central ``level`` range of the number of trials in the bucket when each trial lands with its own predicted
    probability ``ps[i]`` (the Poisson-binomial distribution, exact by convolution): the smallest k_lo with
    P(X < k_lo) <= (1 - level)/2 and the largest k_hi with P(X > k_hi) <= (1 - level)/2. An observed count inside
    it is what these predictions give 95 % of the time. Beside the Wilson reading because that interval of a mean
    prediction below 1 never holds n/n (its upper bound is below 1 for every p < 1), while a bin of 350 trials at
    0.998 lands all 350 half of the time (0.998**350 = 0.50)."""
    dist = np.ones(1)
    for p in ps:
        dist = np.concatenate([dist * (1 - p), [0.0]]) + np.concatenate([[0.0], dist * p])
    tail = (1 - level) / 2
    cdf = np.cumsum(dist)
    k_lo = int(np.searchsorted(cdf, tail, side="right"))  # P(X < k_lo) = cdf[k_lo - 1] <= tail
    sf = cdf[-1] - cdf  # P(X > k)
    k_hi = int(np.argmax(sf <= tail + 1e-15))
    return k_lo, k_hi


def _bins(preds: list[tuple[float, bool]]):
    """Per non-empty bin of BINS: (low, high, trials, mean predicted p_success, trials in the bucket)."""
    for lo_b, hi_b in BINS:
        sel = [(p, o) for p, o in preds if lo_b <= p < hi_b]
        if sel:
            yield lo_b, hi_b, len(sel), float(np.mean([p for p, _ in sel])), sum(o for _, o in sel), [p for p, _ in sel]


def pairs(trials: list[dict]) -> list[tuple[float, bool]]:
    """(predicted p_success, landed in the planned bucket) of every trial planned with odds (aborted ones left out)."""
    out = []
    for t in trials:
        p = (t["result"].get("plan") or {}).get("p_success")
        if p is not None and t["outcome"] != "aborted":
            out.append((float(p), t["outcome"] == "in_bucket"))
    return out


def reliability(preds: list[tuple[float, bool]]) -> list[str]:
    """The reliability table: per bin of predicted p_success, the observed rate against the Wilson 95 % interval
    of the bin's mean prediction (issue 16's check, in every bin of at least 20 trials: the interval of mean·n
    successes in n, the mean's count rounded to a whole trial, as Wilson's interval is for counts), and the standard
    reading beside it (the mean prediction inside the Wilson interval of the observed count), and the exact one: the
    observed count inside the central 95 % of the count the bin's predictions give (:func:`count_range`)."""
    lines = ["", f"reliability of flickctl's odds over {len(preds)} bucket trials:", "",
             "| p_success bin | trials | mean predicted | observed | Wilson 95 % of the mean prediction | observed "
             "inside | Wilson 95 % of the observed | mean inside | exact 95 % range of the count | count inside |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for lo_b, hi_b, n, mp, obs, ps in _bins(preds):
        lo, hi = wilson(round(mp * n), n)
        lo_o, hi_o = wilson(obs, n)
        k_lo, k_hi = count_range(ps)
        few = "" if n >= 20 else " (under 20 trials)"
        lines.append(f"| {lo_b:.2f}-{min(hi_b, 1):.2f} | {n} | {mp:.3f} | {obs}/{n} = {obs / n:.3f} | "
                     f"[{lo:.3f}, {hi:.3f}] | {'yes' if lo <= obs / n <= hi else 'NO'}{few} | "
                     f"[{lo_o:.3f}, {hi_o:.3f}] | {'yes' if lo_o <= mp <= hi_o else 'NO'}{few} | "
                     f"{k_lo}-{k_hi} of {n} | {'yes' if k_lo <= obs <= k_hi else 'NO'}{few} |")
    return lines


def reliability_figure(preds: list[tuple[float, bool]], path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 5))
    ax.plot([0, 1], [0, 1], color="0.6", lw=1, label="perfectly calibrated")
    for _, _, n, mp, hits, _ps in _bins(preds):
        obs = hits / n
        lo, hi = wilson(round(mp * n), n)
        ax.plot([mp, mp], [lo, hi], color="tab:blue", lw=6, alpha=0.3)
        ax.plot(mp, obs, "o", color="tab:red" if not lo <= obs <= hi else "black")
        ax.annotate(f"n={n}", (mp, obs), textcoords="offset points", xytext=(6, -12), fontsize=8)
    ax.set_xlim(0, 1.02)
    ax.set_ylim(0, 1.02)
    ax.set_xlabel("mean predicted p_success in the bin")
    ax.set_ylabel("observed rate in the bucket")
    ax.set_title("flickctl's odds: observed (dots) vs the Wilson 95 %\nof each bin's mean prediction (bars)",
                 fontsize=9)
    ax.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def paper_forward(profile_file: Path, t2paper: list[dict]) -> dict[int, str]:
    """Per cell: the paper's target and what the calibration flicks say its (clipped) command flies."""
    lp = load_profile(profile_file)
    model = load_model(lp, required=True)
    out = {}
    for t in t2paper:
        ci = t["cell"]
        plan = t["result"].get("plan") or {}
        if ci in out or plan.get("alpha_i_deg") is None:
            continue
        m = lp.profile.object(t["object"]).mass
        f = model.forward(m, math.radians(plan["alpha_i_deg"]), math.radians(plan["alpha_f_deg"]))
        hr = "-" if f is None else f"{f[0]:.3f} / {f[1]:.3f}"
        out[ci] = (f"| {t['object']} | {t['target'].get('bucket')} | {plan['target_height_m']:.3f} / "
                   f"{plan['stationary_range_m']:.3f} | {plan['alpha_i_deg']:.1f} / {plan['alpha_f_deg']:.1f} | {hr} |")
    return out


def sensitivity_c0(src: Path, tmp: Path, store: Path, seed: int, trials: int, workers: int) -> list[dict]:
    """The paper's plans with f queried at c = 0, thrown as fixed commands (each cell's intended bucket kept)."""
    data = yaml.safe_load(src.read_text())
    prof = Path(data["profile"])
    prof = prof if prof.is_absolute() else (src.parent / prof).resolve()
    lp = load_profile(prof)
    model = load_model(lp, required=True)
    cells, intended = [], []
    for c in data["cells"]:
        p = plan_paper(lp.profile, c["object"], model=model, bucket=c["bucket"], query_c=0.0)
        cells.append({"object": c["object"], "alpha_i": f"{p.alpha_i_deg} deg", "alpha_f": f"{p.alpha_f_deg} deg",
                      "arm_speed": f"{p.arm_speed_mps} m/s"})
        intended.append(c["bucket"])
    data.update(name=f"{data['name']}-paper-c0", profile=str(prof), base_seed=seed, trials=trials, cells=cells,
                planner="paper")
    data.pop("paper_table", None)
    f = tmp / "paper-c0.yaml"
    f.write_text(yaml.safe_dump(data, sort_keys=False))
    rep = run_batch(f, store=store, workers=workers)
    cid = rep.get("campaign_id") or rep.get("id")
    with open_store(store) as st:
        rows = st.trials(cid or st.campaigns()[0]["campaign_id"])
    return [{"cell": r["cell_index"], "object": r["object"], "bucket": intended[r["cell_index"]],
             "in": (r["result"] or {}).get("outcome") == "in_bucket"
             and (r["result"] or {}).get("bucket") == intended[r["cell_index"]],
             "outcome": (r["result"] or {}).get("outcome")} for r in rows]


def _cleared(clearance) -> bool:
    """A plan said its flight clears the bar: a clearance of 0 or more (None: no bar, or it never reaches it)."""
    return clearance is not None and clearance >= 0.0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--trials", type=int, default=None)
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--campaign", default="profiles/campaigns/table2.yaml")
    ap.add_argument("--table1", default="profiles/campaigns/table1.yaml")
    ap.add_argument("--no-table1", action="store_true")
    ap.add_argument("--out", default=None, help="Also write the tables (markdown) here.")
    ap.add_argument("--pairs", default=None, help="Write flickctl's (p_success, landed) pairs here (JSON).")
    ap.add_argument("--sensitivity-trials", type=int, default=3, help="Trials per cell of the paper at c = 0 (0: "
                    "none).")
    ap.add_argument("--reliability", nargs="+", default=None, help="Pool these --pairs files; no campaign is run.")
    ap.add_argument("--planners", default=",".join(PLANNERS), help="Comma-separated, of paper and flickctl.")
    ap.add_argument("--figure", default=None, help="With --reliability: draw the reliability diagram here (PNG).")
    ap.add_argument("--seed", type=int, default=None)
    args = ap.parse_args()
    if args.reliability:
        preds = [tuple(p) for f in args.reliability for p in json.loads(Path(f).read_text())]
        lines = reliability(preds)  # type: ignore[arg-type]
        print("\n".join(lines))
        if args.figure:
            reliability_figure(preds, args.figure)  # type: ignore[arg-type]
        if args.out:
            Path(args.out).write_text("\n".join(lines) + "\n")
        return
    if args.seed is None:
        ap.error("--seed is required (unless --reliability)")
    tmp = Path(tempfile.mkdtemp(prefix="planners-"))
    store = tmp / "store.sqlite"
    lines: list[str] = []

    def say(s: str = "") -> None:
        print(s, flush=True)
        lines.append(s)

    planners = tuple(p for p in PLANNERS if p in args.planners.split(","))
    t2 = {p: run(Path(args.campaign), tmp, store, args.seed, p, args.trials, args.workers) for p in planners}
    say(f"# planners at base seed {args.seed} ({args.campaign})")
    say("")
    say("| object | bucket | " + " | ".join(f"{p} in | {p} failures" for p in planners) + " |")
    say("|---|---|" + "---|---|" * len(planners))
    cells = sorted({(t["cell"], t["object"], t["target"].get("bucket")) for t in t2[planners[0]]})
    for ci, obj, b in cells:
        row = f"| {obj} | {b} |"
        for p in planners:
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
    for p in planners:
        k = sum(t["outcome"] == "in_bucket" for t in t2[p])
        n = len(t2[p])
        lo, hi = wilson(k, n)
        tot += f" {p} {k}/{n} [{lo:.3f}, {hi:.3f}];"
    say(f"\ntotal:{tot}")
    # the flickctl plans that said 'clears' and hit the bar (issue 12's acceptance)
    bad = sum(1 for t in t2["flickctl"] if t["outcome"] == "hit_bar"
              and _cleared((t["result"].get("plan") or {}).get("bar_clearance_m")))
    say(f"flickctl hit_bar from a plan that said it clears: {bad}")
    camp_prof = Path(yaml.safe_load(Path(args.campaign).read_text())["profile"])
    camp_prof = camp_prof if camp_prof.is_absolute() else (Path(args.campaign).parent / camp_prof).resolve()
    if "paper" in t2:
        say("\npaper: its target and what the calibration flicks say its (clipped) command flies (stationary):\n")
        say("| object | bucket | target H / R m | command alpha_i / alpha_f deg | calibrated H / R m |")
        say("|---|---|---|---|---|")
        for _, line in sorted(paper_forward(camp_prof, t2["paper"]).items()):
            say(line)
        if args.sensitivity_trials > 0:
            sens = sensitivity_c0(Path(args.campaign), tmp, store, args.seed, args.sensitivity_trials, args.workers)
            k = sum(s["in"] for s in sens)
            lo, hi = wilson(k, len(sens))
            kinds: dict[str, int] = {}
            for s_ in sens:
                if not s_["in"]:
                    kinds[str(s_["outcome"])] = kinds.get(str(s_["outcome"]), 0) + 1
            say(f"\nsensitivity (not the baseline): paper with f queried at c = 0, {args.sensitivity_trials} trials a "
                f"cell: {k}/{len(sens)} [{lo:.3f}, {hi:.3f}]; failures "
                + (", ".join(f"{o} {n}" for o, n in sorted(kinds.items())) or "-"))
    if not args.no_table1:
        t1 = {p: run(Path(args.table1), tmp, store, args.seed, p, None, args.workers) for p in planners}
        say("\n| Table I row | v m/s | H=R m | " + " | ".join(f"{p} H MAE cm | {p} R MAE cm" for p in planners) + " |")
        say("|---|---|---|" + "---|---|" * len(planners))
        for ci in sorted({t["cell"] for t in t1[planners[0]]}):
            tg = next(t["target"] for t in t1[planners[0]] if t["cell"] == ci)
            row = f"| {ci + 1} | {tg.get('arm_speed_mps', 0):.1f} | {tg.get('height_m', 0):.2f} |"
            for p in planners:
                ts = [t for t in t1[p] if t["cell"] == ci and t["result"].get("max_height_m") is not None]
                he = [abs(t["result"]["max_height_m"] - t["result"]["plan"]["target_height_m"]) for t in ts]
                re_ = [abs(t["result"]["landing_x_m"] - t["result"]["plan"]["target_landing_m"]) for t in ts
                       if t["result"].get("landing_x_m") is not None]
                row += f" {100 * np.mean(he):.1f} | {100 * np.mean(re_):.1f} |" if he and re_ else " - | - |"
            say(row)
    say("")
    for p in planners:
        prof = Path(yaml.safe_load(Path(args.campaign).read_text())["profile"])
        p50, p99 = latency(str(prof if prof.is_absolute() else Path(args.campaign).parent / prof), p)
        say(f"plan latency {p}: p50 {p50:.3f} ms, p99 {p99:.3f} ms (warm, disc24 -> bucket1)")
    # reliability of the odds
    preds = pairs(t2["flickctl"])
    for line in reliability(preds):
        say(line)
    if args.pairs:
        Path(args.pairs).write_text(json.dumps(preds))
    if args.out:
        Path(args.out).write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
