"""Planning latency with the profile's finger model (issue 16: `plan` p99 at most 1 ms warm for planner flickctl).

Loads the profile's shipped finger model (``planner.model``, pure-numpy inference) and times, for each planner
(flickctl, paper, model), ``make_plan(profile, OBJECT, bucket=BUCKET)`` as ``flickctl plan`` calls it with the model
loaded:

- warm: the same object and bucket again (flickctl's search is cached per object and bucket, which the issue allows;
  paper and model plan from scratch every call);
- cold (flickctl only): the first plan of an object and bucket in a process, i.e. the whole search (the cache
  emptied before each call), for every Table II object and both buckets.

Each call is timed by the wall clock and by the thread's CPU clock: on a machine shared with other work the wall
clock's p99 includes the scheduler's time slices given to other processes (several ms), which the CPU clock does
not; both are printed. Also the model's step 1 (model.predict) alone.
Usage: python bench/plan_latency.py [--profile profiles/lab.yaml] [--calls 2000] [--object disc24] [--bucket bucket1]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from flickctl.domain.ballistics import parabola_from_height_range
from flickctl.domain.profile import load_profile
from flickctl.services.planning import odds
from flickctl.services.planning.service import load_model, make_plan

TABLE2 = ("disc24", "disc35", "thin19", "pcb1", "pcb2", "nut27", "carton")


def timed(fn, n: int, warm: int = 20, before=None) -> tuple[np.ndarray, np.ndarray]:
    """(wall, CPU) times [ms] of n calls of fn (after ``warm`` untimed ones); ``before`` runs untimed before each."""
    for _ in range(warm):
        if before is not None:
            before()
        fn()
    wall, cpu = [], []
    for _ in range(n):
        if before is not None:
            before()
        c0, t0 = time.thread_time_ns(), time.perf_counter_ns()
        fn()
        t1, c1 = time.perf_counter_ns(), time.thread_time_ns()
        wall.append(t1 - t0)
        cpu.append(c1 - c0)
    return np.asarray(wall) / 1e6, np.asarray(cpu) / 1e6


def line(name: str, wall: np.ndarray, cpu: np.ndarray, goal: bool) -> str:
    p = [float(np.percentile(a, q)) for a in (wall, cpu) for q in (50, 99)]
    verdict = ""
    if goal:
        verdict = (f"  goal p99 <= 1 ms: wall {'met' if p[1] <= 1.0 else 'NOT met'}, "
                   f"CPU {'met' if p[3] <= 1.0 else 'NOT met'}")
    return (f"{name:44s} {len(wall):5d} calls: wall p50 {p[0]:.3f} p99 {p[1]:.3f} ms | CPU p50 {p[2]:.3f} "
            f"p99 {p[3]:.3f} ms{verdict}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--profile", default="profiles/lab.yaml")
    ap.add_argument("--calls", type=int, default=2000)
    ap.add_argument("--object", default="disc24")
    ap.add_argument("--bucket", default="bucket1")
    args = ap.parse_args()
    lp = load_profile(args.profile)
    t0 = time.perf_counter()
    model = load_model(lp, required=True)
    print(f"model {model.hash[:12]} loaded in {1e3 * (time.perf_counter() - t0):.1f} ms ({args.profile})")
    obj, bucket = args.object, args.bucket

    def plan(planner: str, o: str = obj, b: str = bucket):
        return lambda: make_plan(lp, o, bucket=b, model=model, planner=planner)

    def empty_cache():
        for k in [k for k in odds._CACHE if k[0] == "best"]:
            del odds._CACHE[k]

    first = make_plan(lp, obj, bucket=bucket, model=model)
    print(f"flickctl plan: alpha_i {first['alpha_i_deg']:.2f} deg, alpha_f {first['alpha_f_deg']:.2f} deg, arm "
          f"{first['arm_speed_mps']:.3f} m/s, P(success) {first['p_success']:.3f}")
    print()
    print(line(f"flickctl warm ({obj} -> {bucket})", *timed(plan("flickctl"), args.calls), goal=True))
    print(line(f"paper ({obj} -> {bucket})", *timed(plan("paper"), args.calls), goal=False))
    print(line(f"model, the cascade ({obj} -> {bucket})", *timed(plan("model"), max(200, args.calls // 10)),
               goal=False))
    cold_w, cold_c = [], []
    for o in TABLE2:
        if o not in lp.profile.objects:
            continue
        for b in (b.name for b in lp.profile.cell.buckets):
            w, c = timed(plan("flickctl", o, b), 3, warm=1, before=empty_cache)
            cold_w.append(w)
            cold_c.append(c)
    print(line("flickctl cold (every Table II object x bucket)", np.concatenate(cold_w), np.concatenate(cold_c),
               goal=False))
    mass = lp.profile.object(obj).mass
    par = parabola_from_height_range(0.59, 0.59, model.query_c)
    print(line("model.predict (step 1 alone)", *timed(lambda: model.predict(mass, par), args.calls), goal=False))


if __name__ == "__main__":
    main()
