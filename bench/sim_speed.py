"""Speed of the pybullet plant on the standard throw (disc24, α_i 30°, α_f 0°, arm 0.5 m/s), one core.

Prints simulated seconds per wall second and trials per second, and the outcome of each trial so that a fast but
broken plant cannot pass unnoticed. Goal (simulated-cell issue): at least 20x faster than real time.
Usage: python bench/sim_speed.py [--trials N]
"""

from __future__ import annotations

import argparse
import math
import time

from flickctl.controller import ThrowParams, run_throw
from flickctl.profile import load_profile
from flickctl.sim.noise import NoiseModel
from flickctl.sim.plant import BulletPlant


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--trials", type=int, default=5)
    ap.add_argument("--profile", default="profiles/lab.yaml")
    args = ap.parse_args()
    profile = load_profile(args.profile).profile
    params = ThrowParams(math.radians(30), 0.0, 0.5)
    sim_total = wall_total = 0.0
    with BulletPlant(profile, noise=NoiseModel.default()) as plant:
        for seed in range(args.trials):
            t0 = time.perf_counter()
            ctl, state = run_throw(plant, profile, "disc24", params, seed=seed)
            wall = time.perf_counter() - t0
            sim_total += state.t
            wall_total += wall
            f = plant.flight
            print(f"seed {seed}: {ctl.state.value:12s} landed on {f.landing_body!s:8s} sim {state.t:.3f} s "
                  f"wall {wall:.3f} s ({state.t / wall:.1f}x real time)")
    ratio = sim_total / wall_total
    print(f"\nsimulated s per wall s: {ratio:.1f}x   trials per second: {args.trials / wall_total:.2f}   "
          f"goal >= 20x: {'met' if ratio >= 20 else 'NOT met'}")


if __name__ == "__main__":
    main()
