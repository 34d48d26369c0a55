"""Planning latency with a learned finger model: warm plan_throw calls and warm model.predict calls.

Trains a small finger model (a few hundred epochs) on calibration/lab/flicks.csv when it is present and usable,
else on a synthetic data set, writes it to a temporary file, loads it (pure-numpy inference) and times 2000 warm
calls of planner step 1 (the model's answer for the bucket1 target, its c scan and its check against the
calibration flicks), of model.predict and of the whole plan_throw(profile, "disc24", bucket="bucket1", model=model)
(step 2 adds the drag-aware arm speed; its time is printed, the 1 ms goal is the inference path's).
Prints p50/p99 [ms] of each. Goal: p99 < 1 ms.  Usage: python bench/plan_latency.py [--calls N] [--epochs N]
"""

from __future__ import annotations

import argparse
import math
import tempfile
import time
from pathlib import Path

import numpy as np

from flickctl.api import flight_rows
from flickctl.domain.ballistics import parabola_from_height_range
from flickctl.domain.profile import load_profile
from flickctl.services.calibration.dataset import DatasetError, FlightData, file_hash, load_flights
from flickctl.services.calibration.model import LearnedFingerModel
from flickctl.services.calibration.modelfile import save_model
from flickctl.services.calibration.training import train
from flickctl.services.planning.planner import _consistent_step1, _verified_command, plan_throw

LAB = Path("calibration/lab/flicks.csv")


def synthetic_flights(n: int = 400, seed: int = 0) -> FlightData:
    """Flights from a smooth made-up map (m, α_i, α_f) -> (apex height, range), c ≈ 5 mm."""
    rng = np.random.default_rng(seed)
    m = rng.choice([0.014, 0.024, 0.033, 0.043], n)
    ai = np.radians(rng.uniform(20.0, 40.0, n))
    af = np.radians(rng.uniform(-10.0, 5.0, n))
    u, w, mm = (np.degrees(ai) - 20) / 20, (np.degrees(af) + 10) / 15, (m - 0.014) / 0.029
    h = 0.25 + 0.35 * u * (1 - 0.3 * mm) + 0.05 * w
    r = 0.45 + 0.6 * w + 0.35 * u - 0.1 * mm
    c = 0.005 + rng.normal(0, 0.001, n)
    pars = [parabola_from_height_range(float(a), float(b), float(cc)) for a, b, cc in zip(h, r, c)]
    return FlightData(mass=m, a=np.array([p.a for p in pars]), b=np.array([p.b for p in pars]), c=c,
                      alpha_i=ai, alpha_f=af, height=h, range=r)


def percentiles(times_s: list[float]) -> tuple[float, float]:
    a = np.asarray(times_s) * 1e3
    return float(np.percentile(a, 50)), float(np.percentile(a, 99))


def timed(fn, n: int, warm: int = 50) -> list[float]:
    for _ in range(warm):
        fn()
    out = []
    clock = time.perf_counter
    for _ in range(n):
        t0 = clock()
        fn()
        out.append(clock() - t0)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--calls", type=int, default=2000)
    ap.add_argument("--epochs", type=int, default=400)
    args = ap.parse_args()
    lp = load_profile("profiles/lab.yaml")
    profile = lp.profile

    try:
        data, dhash, source = load_flights(LAB), file_hash(LAB), str(LAB)
    except DatasetError as e:
        data, dhash, source = synthetic_flights(), "synthetic", f"synthetic ({e.message})"
    t0 = time.perf_counter()
    result = train(data, epochs=args.epochs, hidden=64)
    t_train = time.perf_counter() - t0
    print(f"data: {source}, {len(data)} flights")
    print(f"training: {result.epochs_run} epochs in {t_train:.2f} s (best epoch {result.best_epoch}, "
          f"val MAE α_i {result.val_mae_deg[0]:.2f} deg, α_f {result.val_mae_deg[1]:.2f} deg)")

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "finger.pt"
        # with the calibration flicks stored, as `calibrate train` writes it: the planner's look-ups of c and drag
        save_model(path, result, dataset_hash=dhash, profile_hash=lp.model_key, query_c=result.query_c,
                   meta={"flights": flight_rows(profile, data)})
        t0 = time.perf_counter()
        model = LearnedFingerModel.load(path, profile_hash=lp.model_key)
        t_load = time.perf_counter() - t0
    print(f"model load: {1e3 * t_load:.1f} ms")

    plan = plan_throw(profile, "disc24", bucket="bucket1", model=model)
    print(f"plan: apex {plan.target_height_m:.3f} m, stationary range {plan.stationary_range_m:.3f} m, arm "
          f"{plan.arm_speed_mps:.3f} m/s, α_i {plan.alpha_i_deg:.2f} deg, α_f {plan.alpha_f_deg:.2f} deg")

    mass = profile.object("disc24").mass
    h, r = plan.target_height_m, plan.stationary_range_m
    par = parabola_from_height_range(h, r, model.query_c)  # the target parabola plan_throw asks the model about
    h_t = plan.target_height_m
    r_t = h_t * float(profile.planner.range_ratio or 1.0) if profile.planner.range_rule == "ratio" else h_t

    def step1():  # the inference path: the model's answer for the target and its check against the calibration
        _, ai, af = _consistent_step1(profile, model, mass, h_t, r_t, model.query_c)
        return _verified_command(model, profile, mass, ai, af, h_t, r_t)

    t_step1 = timed(step1, args.calls)
    t_plan = timed(lambda: plan_throw(profile, "disc24", bucket="bucket1", model=model), args.calls)
    t_pred = timed(lambda: model.predict(mass, par), args.calls)

    print()
    for name, ts, goal in (("step 1 (model, c scan, check against the flicks)", t_step1, True),
                           ("model.predict", t_pred, True), ("plan_throw (steps 1 and 2)", t_plan, False)):
        p50, p99 = percentiles(ts)
        verdict = f"  goal p99 < 1 ms: {'met' if p99 < 1.0 else 'NOT met'}" if goal else ""
        print(f"{name:50s} {len(ts)} calls: p50 {p50:.4f} ms  p99 {p99:.4f} ms{verdict}")
    # the model's share is tiny; show the other pieces of plan_throw: the planned flight (one per secant step of
    # the arm speed and one for the bar and bucket checks) and the calibration-flick look-ups
    from flickctl.domain import ballistics

    c = plan.launch_c_m
    t_flight = timed(lambda: ballistics.planned_flight(h, r, c, plan.arm_speed_mps, plan.drag_k_per_m),
                     max(200, args.calls // 10))
    t_look = timed(lambda: model.forward_c(mass, plan.alpha_i, plan.alpha_f), max(200, args.calls // 10))
    for name, ts in (("ballistics.planned_flight", t_flight), ("model.forward_c (flick look-up)", t_look)):
        p50, p99 = percentiles(ts)
        print(f"  of which {name}: p50 {p50:.3f} ms  p99 {p99:.3f} ms")
    assert math.isfinite(plan.alpha_i_deg)


if __name__ == "__main__":
    main()
