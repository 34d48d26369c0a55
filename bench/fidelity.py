"""Is the fast plant equal to the reference? N seeded throws through both fidelities (issue 18).

Over every Table II object and both buckets (seed mod 14), α_i drawn across the commandable box, α_f and the arm
speed from the shipped model's plan of the cell (flickctl.services.fidelity). Prints the speed ratio measured in the
same run (the two plants take turns, throw by throw; wall time and this process's CPU time), both real-time
factors, the outcome agreement (same outcome kind per throw) and the apex and landing
differences (mean, max) where both flew.
Acceptance (issue 18): >= 5x (goal 10x), >= 99 % same outcome, apex and landing within 3 mm mean and 1 cm max.
Usage: python bench/fidelity.py [--seeds 6000:6200] [--profile profiles/lab.yaml] [-v]
"""

from __future__ import annotations

import argparse

from flickctl.api import load_model
from flickctl.domain.profile import load_profile
from flickctl.services.fidelity import compare


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", default="6000:6200",
                    help="first:end (the acceptance seeds, chosen before measuring; 5000:5200 are spent)")
    ap.add_argument("--profile", default="profiles/lab.yaml")
    ap.add_argument("-v", "--verbose", action="store_true", help="one line per throw")
    args = ap.parse_args()
    lo, hi = (int(x) for x in args.seeds.split(":"))
    lp = load_profile(args.profile)
    model = load_model(lp, required=True)

    def show(r):
        if args.verbose or not r["same"]:
            apex = "-" if r["apex_diff_m"] is None else f"{1e3 * r['apex_diff_m']:+.2f} mm"
            land = "-" if r["landing_diff_m"] is None else f"{1e3 * r['landing_diff_m']:+.2f} mm"
            print(f"seed {r['seed']} {r['object']:7s} {r['bucket']} alpha_i {r['alpha_i'] * 57.29578:5.1f}: "
                  f"{r['reference']:12s} {r['fast']:12s} apex {apex:>11s} landing {land:>11s}"
                  + ("" if r["same"] else "   DIFFERENT OUTCOME"), flush=True)

    res = compare(lp, range(lo, hi), model, on_throw=show)
    n, same = res["throws"], res["same_outcome"]
    rtf = res["real_time_factor"]
    print(f"\n{n} throws (seeds {lo}-{hi - 1})")
    print(f"speed ratio fast/reference (same run): {res['speed_ratio']:.2f}x   "
          f"real time: reference {rtf['reference']:.2f}x, fast {rtf['fast']:.2f}x "
          f"(wall {res['wall_s']['reference']:.1f} s / {res['wall_s']['fast']:.1f} s)")
    print(f"CPU-time ratio fast/reference (same run, this process only): {res['cpu_ratio']:.2f}x "
          f"(CPU {res['cpu_s']['reference']:.1f} s / {res['cpu_s']['fast']:.1f} s)")
    print(f"same outcome kind: {same}/{n} ({100 * same / n:.1f} %)")
    for key in ("apex", "landing"):
        s = res[key]
        if s["n"]:
            print(f"{key} difference where both flew ({s['n']}): mean {1e3 * s['mean_m']:.2f} mm, "
                  f"max {1e3 * s['max_m']:.2f} mm")
    ok = (res["speed_ratio"] >= 5 and same >= 0.99 * n and all(
        res[k]["n"] == 0 or (res[k]["mean_m"] <= 0.003 and res[k]["max_m"] <= 0.01) for k in ("apex", "landing")))
    print(f"acceptance (>= 5x, >= 99 % same, <= 3 mm mean, <= 1 cm max): {'met' if ok else 'NOT met'}")


if __name__ == "__main__":
    main()
