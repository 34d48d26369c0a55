"""The scoop map: how often the plant scoops an object, over approach speed × α_i (``flickctl sim scoop-map``).

A scoop trial is a throw driven only until the flick command: approach at the approach speed, extension on sensed
contact, carry to the flick point at the flick's arm speed. It counts as a scoop when the controller reaches the flick
with the object still on the finger (the proximity sensor sees it), i.e. neither SCOOP_FAILED nor DROPPED. The flight
is not simulated (it does not change the verdict), which makes a trial about half as long as a throw.

Trial k of a map point uses seed ``base_seed + k``: the same seeds at every point, so the points differ only in the
command, and the verdicts do not depend on the worker count.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .controller import TERMINAL, State, ThrowController, ThrowParams, drive, throw_setup


@dataclass(frozen=True)
class ScoopTrial:
    scooped: bool
    state: str  # the controller's state when the trial stopped: flick, scoop_failed or dropped
    arm_speed_at_flick: float | None


def scoop_trial(plant, profile, object_name: str, alpha_i: float, approach_speed: float, seed: int, *,
                arm_speed: float = 0.5, alpha_f: float = 0.0, params: ThrowParams | None = None) -> ScoopTrial:
    """One scoop on a connected plant, stopped at the flick command (or at a failure)."""
    p = params or ThrowParams(alpha_i, alpha_f, arm_speed, approach_speed=approach_speed)
    setup, far_x = throw_setup(profile, object_name, p.alpha_i, seed, approach_speed=p.approach_speed)
    ctl = ThrowController(profile, p, setup, far_x)
    drive(plant, setup, ctl, lambda: ctl.state in TERMINAL or ctl.state == State.FLICK, t_max=4.0)
    ok = ctl.state == State.FLICK
    return ScoopTrial(ok, ctl.state.value, ctl.flick_arm_speed)


def _job(job: dict) -> dict:
    from ..sim.noise import NoiseModel
    from ..sim.plant import BulletPlant, PlantSettings

    st = _worker
    if "plant" not in st:
        st["plant"] = BulletPlant(st["world"], settings=PlantSettings(obstacles=False),
                                  noise=NoiseModel.default() if st["noise"] else NoiseModel.none())
        st["plant"].connect()
    r = scoop_trial(st["plant"], st["world"], job["object"], job["alpha_i"], job["speed"], job["seed"],
                    arm_speed=job["arm_speed"])
    return {**job, "scooped": r.scooped, "state": r.state}


_worker: dict = {}


def _init(world, noise: bool) -> None:
    _worker.clear()
    _worker.update(world=world, noise=noise)


def scoop_map(world, object_name: str, speeds, alpha_is, *, seeds: int = 20, base_seed: int = 0,
              arm_speed: float = 0.5, workers: int = 1, noise: bool = True, on_trial=None) -> dict:
    """Scoop success counts over ``speeds`` [m/s] × ``alpha_is`` [rad] for ``object_name``; ``world`` is the plant's
    profile. Returns {"object", "speeds", "alpha_i_deg", "seeds", "scooped": [[count per α_i] per speed], ...}."""
    world.object(object_name)
    jobs = [{"object": object_name, "speed": float(v), "alpha_i": float(a), "seed": base_seed + k,
             "arm_speed": arm_speed, "i": i, "j": j}
            for i, v in enumerate(speeds) for j, a in enumerate(alpha_is) for k in range(seeds)]
    counts = [[0] * len(alpha_is) for _ in speeds]
    states: dict[str, int] = {}

    def take(r):
        counts[r["i"]][r["j"]] += int(r["scooped"])
        states[r["state"]] = states.get(r["state"], 0) + 1
        if on_trial is not None:
            on_trial(r)

    if workers <= 1:
        _init(world, noise)
        try:
            for j in jobs:
                take(_job(j))
        finally:
            plant = _worker.pop("plant", None)
            if plant is not None:
                plant.disconnect()
    else:
        import multiprocessing as mp

        with mp.get_context("fork").Pool(workers, initializer=_init, initargs=(world, noise)) as pool:
            for r in pool.imap_unordered(_job, jobs, chunksize=4):
                take(r)
    return {"object": object_name, "speeds_mps": [float(v) for v in speeds],
            "alpha_i_deg": [math.degrees(a) for a in alpha_is], "seeds": seeds, "base_seed": base_seed,
            "arm_speed_mps": arm_speed, "noise": noise, "scooped": counts, "states": states}


def plot_scoop_maps(results: list[dict], out) -> None:
    """Draw one or more maps (one panel each) as heat maps of the scoop rate over approach speed × α_i."""
    from pathlib import Path

    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    out = Path(out)
    n = len(results)
    cols = min(n, 4)
    rows = (n + cols - 1) // cols
    fig = Figure(figsize=(3.2 * cols, 2.6 * rows + 0.4), constrained_layout=True)
    FigureCanvasAgg(fig)
    for k, r in enumerate(results):
        ax = fig.add_subplot(rows, cols, k + 1)
        rate = [[c / r["seeds"] for c in row] for row in r["scooped"]]
        im = ax.imshow(rate, vmin=0, vmax=1, cmap="RdYlGn", origin="lower", aspect="auto")
        ax.set_xticks(range(len(r["alpha_i_deg"])), [f"{a:.0f}" for a in r["alpha_i_deg"]])
        ax.set_yticks(range(len(r["speeds_mps"])), [f"{v:.2f}" for v in r["speeds_mps"]])
        for i, row in enumerate(r["scooped"]):
            for j, c in enumerate(row):
                ax.text(j, i, f"{c}/{r['seeds']}", ha="center", va="center", fontsize=8)
        ax.set_title(r.get("title", r["object"]), fontsize=9)
        ax.set_xlabel("α_i [deg]")
        ax.set_ylabel("approach speed [m/s]")
    fig.colorbar(im, ax=fig.axes, shrink=0.8, label="scoop rate")
    fig.savefig(out)
