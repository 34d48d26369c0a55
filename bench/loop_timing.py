"""Loop timing of the hardware backend: the emulated cell paced in real time at 500 Hz for full throws.

The real drivers (CAN Simple on a python-can virtual bus, the RTDE stand-in's waitPeriod, the IR sensor on a
pseudo-terminal) and the pybullet plant behind them run in one process, so a period holds the controller, the
drivers and one plant step. Prints period p50/p99/max, jitter (p99 − nominal) and missed deadlines (> 1.5 x 2 ms).
Goal (hardware issue): p99 jitter <= 0.5 ms and < 0.1 % missed.  Usage: python bench/loop_timing.py [--throws N]
"""

from __future__ import annotations

import argparse
import math

import numpy as np

from flickctl.controller import ThrowParams
from flickctl.hardware.config import load_hardware
from flickctl.hardware.emulator import EmulatedCell
from flickctl.profile import load_profile
from flickctl.sim.noise import NoiseModel
from flickctl.throw import throw_once


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--throws", type=int, default=3)
    args = ap.parse_args()
    lp = load_profile("profiles/lab.yaml")
    hw = load_hardware("hardware/cell.yaml")
    periods: list[float] = []
    missed = 0
    cell = EmulatedCell(lp.profile, hw, noise=NoiseModel.default(), realtime=True)
    backend = cell.make_backend()
    with backend:
        for seed in range(args.throws):
            r = throw_once(backend, lp, "disc24", ThrowParams(math.radians(25), math.radians(-10), 0.6), seed)
            periods.extend(backend.timing.periods)
            missed += backend.timing.missed
            print(f"throw {seed}: {r.outcome.outcome:10s} {len(backend.timing.periods)} periods, "
                  f"{backend.timing.missed} missed")
    cell.close()
    a = np.asarray(periods) * 1e3
    p50, p99 = np.percentile(a, 50), np.percentile(a, 99)
    share = missed / len(a)
    print(f"\nperiods {len(a)}: p50 {p50:.3f} ms  p99 {p99:.3f} ms  max {a.max():.3f} ms  "
          f"jitter(p99 - 2 ms) {p99 - 2.0:.3f} ms  missed {missed} ({100 * share:.2f} %)")
    ok = (p99 - 2.0) <= 0.5 and share < 0.001
    print(f"goal p99 jitter <= 0.5 ms and < 0.1 % missed: {'met' if ok else 'NOT met'}")


if __name__ == "__main__":
    main()
