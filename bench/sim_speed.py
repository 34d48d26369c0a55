"""Speed of the pybullet plant on the standard throw (disc24, α_i 30°, α_f 0°, arm 0.5 m/s), one core.

Prints, for both fidelities (reference and fast, issue 18), simulated seconds per wall second and trials per second,
the outcome of each trial (so that a fast but broken plant cannot pass unnoticed), and where the time goes: simulated
and wall time per controller state, and the free flight after release. Then where the limit is: the cost of one
1/4000 s physics step (100 solver iterations) of the same scene with the finger alone, the object alone, and neither.
Goal (simulated-cell issue): at least 20x faster than real time.
Usage: python bench/sim_speed.py [--trials N] [--fidelity reference|fast|both]
"""

from __future__ import annotations

import argparse
import math
import time
from collections import defaultdict

from flickctl.domain.profile import load_profile
from flickctl.services.controller import ThrowParams, run_throw
from flickctl.sim.noise import NoiseModel
from flickctl.sim.plant import BulletPlant, PlantSettings


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--trials", type=int, default=5)
    ap.add_argument("--profile", default="profiles/lab.yaml")
    ap.add_argument("--fidelity", default="both", choices=["reference", "fast", "both"])
    args = ap.parse_args()
    profile = load_profile(args.profile).profile
    ratios = {}
    for fidelity in (("reference", "fast") if args.fidelity == "both" else (args.fidelity,)):
        print(f"=== {fidelity} ===")
        ratios[fidelity] = run(profile, args.trials, fidelity)
    if len(ratios) == 2:
        print(f"\nfast / reference: {ratios['fast'] / ratios['reference']:.2f}x")
    limits(profile)


def limits(profile) -> None:
    """The cost of one physics step of the standard throw's scene, whole and with bodies taken out."""
    params = ThrowParams(math.radians(30), 0.0, 0.5)
    print("\nwhere the limit is (one 1/4000 s step, 100 solver iterations, 2000 steps from the throw's start):")
    for label, drop in (("whole scene", ()), ("finger alone (no object)", ("obj",)),
                        ("object alone (no finger)", ("blade", "body")), ("empty world (table, bar, buckets)",
                                                                           ("obj", "blade", "body"))):
        with BulletPlant(profile, noise=NoiseModel.default()) as plant:
            from flickctl.controller import throw_setup

            setup, _ = throw_setup(profile, "disc24", params.alpha_i, 0)
            plant.reset(setup)
            c = plant._client
            if "blade" in drop:
                c.removeConstraint(plant._blade_cid)
            for name in drop:
                c.removeBody(getattr(plant, name))
            t0 = time.perf_counter()
            for _ in range(2000):
                c.stepSimulation()
            us = (time.perf_counter() - t0) / 2000 * 1e6
        print(f"  {label:36s} {us:6.1f} us per step  ({1 / (4000 * us * 1e-6):5.1f}x real time at 1/4000 s)")


def run(profile, trials: int, fidelity: str) -> float:
    params = ThrowParams(math.radians(30), 0.0, 0.5)
    sim_total = wall_total = 0.0
    phase_sim: dict[str, float] = defaultdict(float)
    phase_wall: dict[str, float] = defaultdict(float)
    with BulletPlant(profile, settings=PlantSettings.named(fidelity), noise=NoiseModel.default()) as plant:
        for seed in range(trials):
            ticks: list[tuple[float, float, bool]] = []  # (sim t, wall clock, released) after each period

            def on_step(backend, s, ticks=ticks):
                ticks.append((s.t, time.perf_counter(), backend.flight.release_t is not None))

            t0 = time.perf_counter()
            ctl, state = run_throw(plant, profile, "disc24", params, seed=seed, on_step=on_step)
            wall = time.perf_counter() - t0
            sim_total += state.t
            wall_total += wall
            # each period is charged to the controller state it ran in (the log row at its start), or to the flight
            states = {round(r.t, 6): r.state for r in ctl.log.rows}
            prev_t, prev_w = 0.0, t0
            for t, w, released in ticks:
                phase = "flight (after release)" if released else states.get(round(prev_t, 6), "?")
                phase_sim[phase] += t - prev_t
                phase_wall[phase] += w - prev_w
                prev_t, prev_w = t, w
            f = plant.flight
            print(f"seed {seed}: {ctl.state.value:12s} landed on {f.landing_body!s:8s} sim {state.t:.3f} s "
                  f"wall {wall:.3f} s ({state.t / wall:.1f}x real time)")
    ratio = sim_total / wall_total
    print("\nwhere the time goes (all trials):")
    for phase in sorted(phase_sim, key=lambda k: -phase_wall[k]):
        s, w = phase_sim[phase], phase_wall[phase]
        print(f"  {phase:24s} sim {s:6.3f} s  wall {w:6.3f} s  ({s / w if w else float('inf'):5.1f}x)  "
              f"{1e6 * w / max(1, round(s / plant.settings.physics_dt)):6.1f} us per physics step")
    print(f"\nsimulated s per wall s: {ratio:.1f}x   trials per second: {trials / wall_total:.2f}   "
          f"goal >= 20x: {'met' if ratio >= 20 else 'NOT met'}")
    return ratio


if __name__ == "__main__":
    main()
