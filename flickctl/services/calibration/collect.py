"""Collecting flick data in the plant (the paper's Sec. III-A protocol).

Two protocols, recorded per row (column ``protocol``):

- ``placed`` (the default, the paper's): "we placed an object onto the finger at the intermediate configuration
  (α_s, δ_s)". The plant puts the object on the finger at (α_s, δ_s) against the wall, at rest and without overlap,
  holds the arm still and flicks to (α_f, δ_f). No scoop is involved, so every sample flies.
- ``scooped``: the fingertip scoops the object (approach, extension to (α_s, δ_s)), the arm comes to rest at the
  flick point and the object settles, then the flick; samples whose scoop fails are kept and flagged.

Both run on the open table (no bar or buckets), so every sample is a free flight measured from release to
landing. Masses 14, 24, 33, 43 g (the training discs), α_i drawn
uniformly over 20–40°, α_f over −10–5°, δ fixed; sample k's parameters and noise come from (seed, k), so the data
set does not depend on the number of workers and an interrupted collection resumes where it stopped.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from pathlib import Path

import numpy as np

from ...errors import FlickctlError
from .dataset import COLUMNS, append_row, read_rows

PROTOCOLS = ("placed", "scooped")


def training_objects(profile, file: str | None = None) -> tuple[str, ...]:
    """The calibration objects: those the profile's catalog marks ``trained: true``, in the catalog's order (the
    lab profile: disc14, disc24, disc33, disc43, the paper's four training discs, Sec. III-A)."""
    names = tuple(name for name, o in profile.objects.items() if o.trained)
    if not names:
        raise FlickctlError("no object is marked 'trained: true', so there is nothing to collect calibration flicks "
                            "with; mark the training objects in the catalog", file=file, field="objects.*.trained")
    return names


def sample_plan(profile, n: int, seed: int, objects: tuple[str, ...] | None = None) -> list[dict]:
    """The n samples of a collection: object (round robin over ``objects``, default the profile's trained objects),
    α_i, α_f and the trial seed of each."""
    if objects is None:
        objects = training_objects(profile)
    f = profile.finger
    out = []
    for k in range(n):
        rng = np.random.default_rng([seed, k])
        obj = objects[k % len(objects)]
        out.append({
            "sample": k,
            "object": obj,
            "alpha_i": float(rng.uniform(*f.alpha_i_range)),
            "alpha_f": float(rng.uniform(*f.alpha_f_range)),
            "seed": int(seed * 100_003 + k),
        })
    return out


_worker_state: dict = {}


def _flick(job: dict) -> dict:
    """One calibration flick (runs in a worker process with its own pybullet client)."""
    from ...sim.noise import NoiseModel
    from ...sim.plant import BulletPlant, PlantSettings
    from ..controller import ThrowParams
    from ..throwing import throw_once

    lp = _worker_state["lp"]
    plant = _worker_state.get("plant")
    if plant is None:
        noise = NoiseModel.default() if _worker_state.get("noise", True) else NoiseModel.none()
        plant = BulletPlant(lp.world, settings=PlantSettings.named(_worker_state.get("fidelity", "reference"),
                                                                   obstacles=False), noise=noise)
        plant.connect()
        _worker_state["plant"] = plant
    r = throw_once(plant, lp, job["object"], ThrowParams(job["alpha_i"], job["alpha_f"], 0.0), job["seed"],
                   placed=_worker_state["protocol"] == "placed")
    o = r.outcome
    par = o.parabola or {}
    return {
        "sample": job["sample"],
        "object": job["object"],
        "mass_kg": lp.profile.object(job["object"]).mass,
        "alpha_i_deg": math.degrees(job["alpha_i"]),
        "alpha_f_deg": math.degrees(job["alpha_f"]),
        "a": par.get("a", ""), "b": par.get("b", ""), "c": par.get("c", ""),
        "max_height_m": "" if o.max_height_m is None else o.max_height_m,
        "range_m": "" if o.range_m is None else o.range_m,
        "flight_time_s": "" if o.flight_time_s is None else o.flight_time_s,
        "fit_rmse_m": "" if o.fit_rmse_m is None else o.fit_rmse_m,
        "drag_k_per_m": "" if o.drag_k_per_m is None else o.drag_k_per_m,
        "outcome": o.outcome,
        "seed": job["seed"],
        # the plant's fidelity after the profile's hash when it is not the reference (issue 18)
        "source": f"sim:{lp.hash[:12]}" + ("" if plant.settings.fidelity == "reference"
                                            else f":{plant.settings.fidelity}"),
        "protocol": _worker_state["protocol"],
    }


def _init_worker(lp, noise: bool, protocol: str = "placed", fidelity: str = "reference") -> None:
    _worker_state.clear()
    _worker_state["fidelity"] = fidelity
    _worker_state["lp"] = lp
    _worker_state["noise"] = noise
    _worker_state["protocol"] = protocol


def collect(lp, out: str | Path, *, samples: int = 440, seed: int = 0, workers: int = 1, noise: bool = True,
            on_row: Callable[[dict], None] | None = None, protocol: str = "placed",
            fidelity: str = "reference") -> dict:
    """Run the missing samples of a collection into ``out`` (appending, one row as each finishes). A file resumes
    only under the protocol its rows were collected with."""
    if protocol not in PROTOCOLS:
        raise FlickctlError(f"unknown protocol {protocol!r}; choose {' or '.join(PROTOCOLS)}", field="--protocol")
    from ...sim.plant import PlantSettings

    PlantSettings.named(fidelity)  # an unknown fidelity fails before a flick is taken
    out = Path(out)
    done: set[int] = set()
    if out.exists() and out.stat().st_size > 0:
        for r in read_rows(out):
            # rows of an older file without the column were all scooped (the only protocol then)
            theirs = r.get("protocol") or "scooped"
            if theirs != protocol:
                raise FlickctlError(f"its rows were collected with --protocol {theirs}, not {protocol}; collect "
                                    "into another --out", file=str(out), field="protocol")
            try:
                done.add(int(r["sample"]))
            except (KeyError, ValueError):
                pass
    objects = training_objects(lp.profile, str(lp.path))
    jobs = [j for j in sample_plan(lp.profile, samples, seed, objects) if j["sample"] not in done]
    out.parent.mkdir(parents=True, exist_ok=True)
    if workers <= 1:
        _init_worker(lp, noise, protocol, fidelity)
        try:
            for j in jobs:
                row = _flick(j)
                append_row(out, row)
                if on_row:
                    on_row(row)
        finally:
            plant = _worker_state.pop("plant", None)
            if plant is not None:
                plant.disconnect()
    else:
        import multiprocessing as mp

        ctx = mp.get_context("spawn" if os.name == "nt" else "fork")
        with ctx.Pool(workers, initializer=_init_worker, initargs=(lp, noise, protocol, fidelity)) as pool:
            for row in pool.imap_unordered(_flick, jobs):
                append_row(out, row)
                if on_row:
                    on_row(row)
    return {"planned": samples, "already_done": len(done), "ran": len(jobs), "file": str(out), "columns": COLUMNS,
            "protocol": protocol, "fidelity": fidelity}
