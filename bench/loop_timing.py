"""Loop timing of the hardware backend: the emulated cell paced in real time at 500 Hz for full throws.

The real drivers (CAN Simple on a python-can virtual bus, the RTDE stand-in's waitPeriod, the IR sensor on a
pseudo-terminal) and the pybullet plant behind them run in one process, so a period holds the controller, the
drivers and one plant step. Prints period p50/p99/max, jitter (p99 − nominal) and missed deadlines (> 1.5 x 2 ms).
Goal (hardware issue): p99 jitter <= 0.5 ms and < 0.1 % missed.  Usage: python bench/loop_timing.py [--throws N]

``--fake-ur N``: instead, N periods of the arm's loop alone through the *real* ur_rtde library against the fake UR
controller (flickctl/hardware/emulated/fake_ur.py, its own process, 2 ms cycles): period p50/p99/max and missed
deadlines,
what a ``command_speed_x`` costs the loop (the call hands speedL to the arm's I/O thread), how many speed targets
the controller took, how often the loop waited past its period for the controller's cycle. Prints the machine's
load average: on a shared machine the figures measure the machine as much as the code.
"""

from __future__ import annotations

import argparse
import math

import numpy as np

from flickctl.domain.profile import load_profile
from flickctl.hardware.config import load_hardware
from flickctl.hardware.emulated.emulator import EmulatedCell
from flickctl.services.controller import ThrowParams
from flickctl.services.throwing import throw_once
from flickctl.sim.noise import NoiseModel


def fake_ur(n: int) -> None:
    import os
    import time

    from flickctl.errors import BackendError
    from flickctl.hardware.arm import URArm
    from flickctl.hardware.emulated.fake_ur import FakeURProcess

    hw = load_hardware("hardware/cell.yaml")
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs")
    with FakeURProcess() as ur:
        arm = URArm(ur.host, hw.arm.frequency, watchdog_min_frequency=hw.arm.watchdog_frequency)
        with arm:
            arm.prepare()
            periods, posts = [], []
            targets = [0.2 + 1e-4 * k for k in range(n)]
            failed = None
            try:
                for v in targets:
                    tok = arm.start_period()
                    arm.read()
                    t0 = time.perf_counter()
                    arm.command_speed_x(v, 4.0)
                    posts.append(time.perf_counter() - t0)
                    periods.append(arm.wait_period(tok))
                arm.stop(4.0)
            except BackendError as e:
                failed = f"the loop failed at period {len(periods)}: {e.reason}"
            n = len(periods)
            targets = targets[:n]
            seen = {round(t, 9) for _, t in ur.speed_targets}
            got = sum(round(v, 9) in seen for v in targets)
            tripped = ur.watchdog_tripped
            timeouts = arm.sync_timeouts
            late = arm.sync_late
    a, c = np.asarray(periods) * 1e3, np.asarray(posts) * 1e6
    missed = int((a > hw.watchdog.deadline_factor * 2.0).sum())
    print(f"periods {n}: p50 {np.percentile(a, 50):.3f} ms  p99 {np.percentile(a, 99):.3f} ms  max {a.max():.3f} ms"
          f"  missed {missed} ({100 * missed / n:.2f} %)")
    print(f"command_speed_x in the loop: p50 {np.percentile(c, 50):.0f} us  p99 {np.percentile(c, 99):.0f} us  "
          f"max {c.max():.0f} us")
    print(f"speed targets taken by the controller: {got} of {n}; waits past the period for its cycle that timed "
          f"out: {timeouts}; sends late in the controller's cycle (waited a cycle more): {late}; RTDE watchdog "
          f"tripped: {tripped}")
    if failed:
        print(failed)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--throws", type=int, default=3)
    ap.add_argument("--fake-ur", type=int, default=0, metavar="N")
    args = ap.parse_args()
    if args.fake_ur:
        fake_ur(args.fake_ur)
        return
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
            why = f" ({r.outcome.abort_reason})" if r.outcome.abort_reason else ""
            print(f"throw {seed}: {r.outcome.outcome:10s} {len(backend.timing.periods)} periods, "
                  f"{backend.timing.missed} missed{why}")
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
