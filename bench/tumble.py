"""Measure how the flicked objects tumble (issue 12/16: the attitude at the bar); write calibration/<cell>/tumble.csv.

Two kinds of flight per object, on the open table (nothing cuts a flight short), default noise:

- ``placed``: placed calibration flicks (arm still) on a grid of commands (α_i 20/30/40°, α_f −10/5°);
- ``throw``: throws as a campaign makes them (the scoop at the planned approach speed, the arm moving through the
  flick at the planned arm speed): for every profile given (``--profile`` and each ``--also-bar`` variant of it) and
  every bucket, the command the ``flickctl`` planner chooses for the object, thrown on ``--repeats`` seeds as it is
  and on as many seeds jittered about it (α_i and α_f ± up to ``--jitter-deg``, the arm speed ± up to 0.05 m/s),
  so that the rows cover the commands the search picks from and the spread across seeds at one command.

Each row is the object's pitch at release θ0 and its pitch rate ω (a line over the flight up to the bar, fit RMS in
``fit_rms_deg``: free flight turns at a constant rate), the release delay after the flick command, the release point,
the horizontal speed, and where the centre of mass crosses the bar's x: the time since the release, the measured pitch
(unwrapped from θ0) and the centre of mass's height, and its height where it is 2, 4 and 6 cm before and past the
bar's x (``z_bar-0.06_m`` ... ``z_bar+0.06_m``: where the body reaches the bar from; ``flightprobe.BAR_OFFSETS``)
(``flickctl.services.flightprobe.tumble_throw``). The planner
(``flickctl.services.planning.odds.TumbleModel``) fits θ0, ω and the release point over the command, the mass and
the arm speed, per object that has enough flights (else pooled), with the residual spread of the attitude at the bar.
Trial k uses seed --seed + k, whatever --workers (each worker has its own plant; a flight depends on its seed only).

Usage: python bench/tumble.py [--objects disc24,pcb1,...] [--seed 4300] [--also-bar 0.60:1.00:1.25]
           [--repeats 3] [--workers 2] [--out calibration/lab/tumble.csv]
"""

from __future__ import annotations

import argparse
import csv
import math
import multiprocessing as mp
import tempfile
from pathlib import Path

import numpy as np

from flickctl.domain.profile import load_profile
from flickctl.errors import PlanningError
from flickctl.services.flightprobe import tumble_throw
from flickctl.services.planning import odds
from flickctl.services.planning.service import load_model

OBJECTS = "disc24,disc35,disc43,thin19,pcb1,pcb2,nut27,carton"
GRID = [(ai, af) for ai in (20, 30, 40) for af in (-10, 5)]

_w: dict = {}


def variant(lp, spec: str):
    """The loaded profile ``lp`` with its bar at another height and its buckets at other ranges: ``spec`` is
    ``HEIGHT:RANGE1:RANGE2...`` in metres (issue 12's second cell: 0.60:1.00:1.25)."""
    h, *ranges = (float(v) for v in spec.split(":"))
    cell = lp.profile.cell
    if len(ranges) != len(cell.buckets):
        raise SystemExit(f"--also-bar {spec}: give one range per bucket ({len(cell.buckets)})")
    buckets = [b.model_copy(update={"range": r}) for b, r in zip(cell.buckets, ranges, strict=True)]
    new_cell = cell.model_copy(update={"bar": cell.bar.model_copy(update={"height": h}), "buckets": buckets})
    return lp.model_copy(update={"profile": lp.profile.model_copy(update={"cell": new_cell})})


def placed_jobs(names: list[str]) -> list[dict]:
    return [{"object": name, "kind": "placed", "alpha_i_deg": float(ai), "alpha_f_deg": float(af),
             "arm_speed_mps": 0.0, "approach_speed_mps": None} for name in names for ai, af in GRID]


def throw_jobs(lp, names: list[str], variants: list[str], repeats: int, jitter_deg: float, seed: int,
               tumble) -> list[dict]:
    """The throws: each object's planned command for every bucket of ``lp`` and of each ``--also-bar`` variant,
    planned with the finger model, the cell's scoop data and ``tumble`` (the placed flicks of this run, so the
    commands do not depend on the tumble.csv being replaced)."""
    model = load_model(lp, required=True)
    _, scoop = odds.odds_models(lp, model=model)
    lo_i, hi_i = (math.degrees(a) for a in lp.profile.finger.alpha_i_range)
    lo_f, hi_f = (math.degrees(a) for a in lp.profile.finger.alpha_f_range)
    profiles = [("as given", lp)] + [(v, variant(lp, v)) for v in variants]
    jobs: list[dict] = []
    for name in names:
        for pname, p in profiles:
            for b in p.profile.cell.buckets:
                try:
                    plan = odds.plan_odds(p.profile, name, bucket=b.name, model=model, tumble=tumble, scoop=scoop)
                except PlanningError as e:  # e.g. a 43 g disc over a 0.60 m bar into a bucket 1.00 m away
                    print(f"{name} -> {b.name} ({pname}): no plan ({e.reason}); not thrown", flush=True)
                    continue
                ai, af = (math.degrees(a) for a in p.profile.finger.commandable(
                    math.radians(plan.alpha_i_deg), math.radians(plan.alpha_f_deg)))
                v, vs = float(plan.arm_speed_mps), plan.approach_speed_mps
                for r in range(2 * repeats):
                    j = {"object": name, "kind": "throw", "alpha_i_deg": ai, "alpha_f_deg": af,
                         "arm_speed_mps": v, "approach_speed_mps": vs}
                    if r >= repeats:  # jittered about the planned command, from a generator of its own
                        g = np.random.default_rng([seed, len(jobs)])
                        j["alpha_i_deg"] = float(np.clip(ai + g.uniform(-jitter_deg, jitter_deg), lo_i, hi_i))
                        j["alpha_f_deg"] = float(np.clip(af + g.uniform(-jitter_deg, jitter_deg), lo_f, hi_f))
                        j["arm_speed_mps"] = float(max(0.0, v + g.uniform(-0.05, 0.05)))
                    jobs.append(j)
    return jobs


def _init(profile_file: str) -> None:
    from flickctl.sim.noise import NoiseModel
    from flickctl.sim.plant import BulletPlant, PlantSettings

    lp = load_profile(profile_file)
    plant = BulletPlant(lp.world, settings=PlantSettings(obstacles=False), noise=NoiseModel.default())
    plant.connect()
    _w.update(lp=lp, plant=plant)


def _run(job: dict) -> dict | None:
    lp = _w["lp"]
    r = tumble_throw(_w["plant"], lp, job["object"], math.radians(job["alpha_i_deg"]),
                     math.radians(job["alpha_f_deg"]), job["arm_speed_mps"], job["seed"],
                     approach_speed=job["approach_speed_mps"], placed=job["kind"] == "placed")
    if r is None:
        return None

    def deg(v):
        return None if v is None else math.degrees(v)

    return {"object": job["object"], "mass_kg": lp.profile.object(job["object"]).mass, "kind": job["kind"],
            "alpha_i_deg": job["alpha_i_deg"], "alpha_f_deg": job["alpha_f_deg"],
            "arm_speed_mps": job["arm_speed_mps"], "approach_speed_mps": job["approach_speed_mps"] or "",
            "pitch0_deg": deg(r["pitch0"]), "pitch_rate_dps": deg(r["pitch_rate"]), "fit_rms_deg": deg(r["fit_rms"]),
            "release_dt_s": r["release_dt"], "release_x_m": r["release_x"], "vx_mps": r["vx"],
            "bar_x_m": r["bar_x"], "t_bar_s": "" if r["t_bar"] is None else r["t_bar"],
            "pitch_bar_deg": "" if r["pitch_bar"] is None else deg(r["pitch_bar"]),
            "z_bar_m": "" if r["z_bar"] is None else r["z_bar"],
            **{window_column(d): "" if z is None else z for d, z in r["z_window"].items()}, "seed": job["seed"]}


def window_column(offset: float) -> str:
    """The tumble.csv column of the centre of mass's height ``offset`` [m] from the bar's x (``z_bar-0.04_m``)."""
    return f"z_bar{offset:+.2f}_m"


def write(path: Path, rows: list[dict]) -> None:
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--profile", default="profiles/lab.yaml")
    ap.add_argument("--objects", default=OBJECTS)
    ap.add_argument("--seed", type=int, default=4300)
    ap.add_argument("--also-bar", action="append", default=[], metavar="HEIGHT:RANGE1:RANGE2",
                    help="Also throw the commands planned for the profile with its bar at HEIGHT and its buckets at "
                         "these ranges [m] (repeatable).")
    ap.add_argument("--repeats", type=int, default=3, help="Seeds per planned command as planned (and as many "
                    "jittered about it).")
    ap.add_argument("--jitter-deg", type=float, default=1.5)
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--out", default="calibration/lab/tumble.csv")
    args = ap.parse_args()
    lp = load_profile(args.profile)
    names = args.objects.split(",")
    pool = mp.get_context("spawn").Pool(args.workers, initializer=_init, initargs=(args.profile,)) \
        if args.workers > 1 else None
    if pool is None:
        _init(args.profile)

    def run_all(jobs: list[dict]) -> list[dict | None]:
        return pool.map(_run, jobs, chunksize=4) if pool is not None else [_run(j) for j in jobs]

    try:
        # first the placed flicks (seeds --seed + k), then the throws planned with their tumble fit (the seeds after)
        placed = placed_jobs(names)
        for k, j in enumerate(placed):
            j["seed"] = args.seed + k
        print(f"{len(placed)} placed flicks, seeds {args.seed}-{args.seed + len(placed) - 1}", flush=True)
        rows = run_all(placed)
        with tempfile.TemporaryDirectory() as tmp:
            first = Path(tmp) / "tumble.csv"
            write(first, [r for r in rows if r is not None])
            throws = throw_jobs(lp, names, args.also_bar, args.repeats, args.jitter_deg, args.seed,
                                odds.TumbleModel.load(first))
        s0 = args.seed + len(placed)
        for k, j in enumerate(throws):
            j["seed"] = s0 + k
        print(f"{len(throws)} throws, seeds {s0}-{s0 + len(throws) - 1}", flush=True)
        rows += run_all(throws)
        jobs = placed + throws
    finally:
        if pool is not None:
            pool.close()
            pool.join()
        elif "plant" in _w:
            _w["plant"].disconnect()
    kept = [r for r in rows if r is not None]
    for name in names:
        n = [r for r in kept if r["object"] == name]
        print(f"{name}: {sum(r['kind'] == 'placed' for r in n)} placed, {sum(r['kind'] == 'throw' for r in n)} thrown "
              f"(of {sum(j['object'] == name for j in jobs)})")
    out = Path(args.out)
    write(out, kept)
    print(f"wrote {out} ({len(kept)} rows)")


if __name__ == "__main__":
    main()
