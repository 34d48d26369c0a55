"""Speedup of `flickctl batch` with 2 workers over 1 on the same campaign (measured side by side in one run).

Runs the Table II campaign with --trials N (default 4: 56 throws) into two temporary stores, checks that both give
the same outcomes trial by trial, and prints the wall times and the speedup. Goal (campaign issue): >= 1.8x on 2 cores.
Usage: python bench/campaign_scaling.py [--trials N]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from flickctl.api import run_batch
from flickctl.support.store import open_store


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--trials", type=int, default=4)
    ap.add_argument("--campaign", default="profiles/campaigns/table2.yaml")
    args = ap.parse_args()
    times, outcomes = {}, {}
    with tempfile.TemporaryDirectory() as tmp:
        for workers in (1, 2):
            store = Path(tmp) / f"w{workers}.sqlite"
            t0 = time.perf_counter()
            rep = run_batch(args.campaign, store=store, trials=args.trials, workers=workers)
            times[workers] = time.perf_counter() - t0
            with open_store(store, create=False) as st:
                outcomes[workers] = {t["trial_index"]: (t["result"]["outcome"], t["result"]["landing_x_m"])
                                     for t in st.trials(rep["campaign_id"])}
            print(f"workers {workers}: {rep['finished_trials']} trials in {times[workers]:.2f} s "
                  f"({rep['finished_trials'] / times[workers]:.2f} trials/s)")
    same = outcomes[1] == outcomes[2]
    speedup = times[1] / times[2]
    print(f"speedup 2 workers over 1: {speedup:.2f}x (goal >= 1.8x: {'met' if speedup >= 1.8 else 'NOT met'}); "
          f"identical results: {same}")


if __name__ == "__main__":
    main()
