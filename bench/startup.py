"""Startup time of `flickctl --help` next to a bare interpreter (`python -c pass`).

Usage: python bench/startup.py [-n RUNS]

Prints the median (and min / max) wall time over RUNS runs (default 10) of
  * python -c pass                      (the interpreter's own floor),
  * python -m flickctl --help           (the package entry point),
  * flickctl --help                     (the console script on PATH, when there is one),
and whether the goal (median under 0.5 s) is met. Not a test: the numbers depend on the machine.
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import subprocess
import sys
import time

GOAL_S = 0.5


def time_runs(cmd: list[str], runs: int) -> list[float]:
    env = {**os.environ, "PYTHONDONTWRITEBYTECODE": os.environ.get("PYTHONDONTWRITEBYTECODE", "")}
    # one untimed warm-up run fills the OS file cache and writes .pyc files
    subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env, check=False)
    times = []
    for _ in range(runs):
        t0 = time.perf_counter()
        proc = subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env, check=False)
        times.append(time.perf_counter() - t0)
        if proc.returncode != 0:
            raise SystemExit(f"{' '.join(cmd)} exited {proc.returncode}: {proc.stderr.decode(errors='replace')[-500:]}")
    return times


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-n", "--runs", type=int, default=10, help="timed runs per command (default 10)")
    args = ap.parse_args(argv)
    if args.runs < 1:
        ap.error("--runs must be at least 1")

    cases: list[tuple[str, list[str], bool]] = [
        ("python -c pass", [sys.executable, "-c", "pass"], False),
        ("python -m flickctl --help", [sys.executable, "-m", "flickctl", "--help"], True),
    ]
    script = shutil.which("flickctl")
    if script:
        cases.append((f"flickctl --help ({script})", [script, "--help"], True))

    rows = []
    for label, cmd, judged in cases:
        t = time_runs(cmd, args.runs)
        rows.append((label, statistics.median(t), min(t), max(t), judged))

    base = rows[0][1]
    width = max(len(r[0]) for r in rows)
    print(f"startup over {args.runs} runs ({sys.executable}, Python {sys.version.split()[0]})")
    print(f"{'command':<{width}}  {'median':>8}  {'min':>8}  {'max':>8}  {'- python':>9}")
    for label, med, lo, hi, _ in rows:
        print(f"{label:<{width}}  {med:7.3f}s  {lo:7.3f}s  {hi:7.3f}s  {med - base:8.3f}s")
    judged = [(label, med) for label, med, _, _, j in rows if j]
    met = all(med < GOAL_S for _, med in judged)
    worst = max(judged, key=lambda r: r[1])
    verdict = "met" if met else "NOT met"
    print(f"goal: flickctl --help under {GOAL_S:.1f} s (median) -- {verdict} (slowest: {worst[0]} {worst[1]:.3f} s)")
    if not script:
        print("note: no flickctl console script on PATH; only python -m flickctl was timed")
    return 0


if __name__ == "__main__":
    sys.exit(main())
