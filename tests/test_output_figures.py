"""Campaign figures (landing scatter, trajectories, summary heat map) and the throw GIF's size, framing and bar."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pybullet  # noqa: F401 - a core dependency: without it this module errors, it never skips
from PIL import Image

from flickctl.domain.profile import load_profile
from flickctl.services.report import summarise, table2_rows

ROOT = Path(__file__).resolve().parents[1]
LAB = ROOT / "profiles" / "lab.yaml"
PAPER_CELL = {"bar_height_m": 0.50, "buckets": {"bucket1": 1.15, "bucket2": 1.35}}


def _report():
    plan = {"target_height_m": 0.6, "predicted_height_m": 0.59, "stationary_range_m": 0.58, "predicted_range_m": 1.15,
            "arm_speed_mps": 0.9, "launch_c_m": 0.06, "drag_k_per_m": 0.0, "target_landing_m": 1.15}
    path = [[t / 50, 0.06 + x, 0.0, 0.06 + 2.2 * x - 1.9 * x * x] for t, x in enumerate(np.linspace(0, 1.15, 40))]
    planned, trials = [], []
    k = 0
    for ci, (obj, b) in enumerate([("disc24", "bucket1"), ("nut27", "bucket1"), ("disc24", "bucket2")]):
        for j, outcome in enumerate(["in_bucket", "short", "scoop_failed", "dropped"]):
            planned.append({"trial_index": k, "cell_index": ci, "object": obj, "target": {"bucket": b}, "seed": k})
            flew = outcome in ("in_bucket", "short")
            res = {"outcome": outcome, "bucket": b if outcome == "in_bucket" else None, "seed": k,
                   "max_height_m": 0.58 if flew else None, "landing_x_m": (1.15 if outcome == "in_bucket" else 0.9)
                   if flew else None, "plan": plan, "path": path if flew else [],
                   "parabola": {"a": -1.9, "b": 2.2, "c": 0.06} if flew else None}
            trials.append({"trial_index": k, "cell_index": ci, "object": obj, "target": {"bucket": b}, "result": res})
            k += 1
    camp = {"campaign_id": "c-20261217-170102-ab12", "name": "table2", "status": "finished",
            "planned_trials": k, "finished_trials": k}
    return summarise(camp, trials, planned), trials


def test_campaign_figures(tmp_path):
    from flickctl.services.plots import plot_campaign

    rep, trials = _report()
    profile = load_profile(LAB).profile
    paths = plot_campaign(rep, trials, tmp_path, table2_rows(rep, PAPER_CELL), profile=profile)
    names = sorted(p.name for p in paths)
    assert names == ["cell00-disc24-bucket1.png", "cell01-nut27-bucket1.png", "cell02-disc24-bucket2.png",
                     "landings-bucket1.png", "landings-bucket2.png", "summary.png"]
    with Image.open(tmp_path / "summary.png") as im:
        with_paper = im.size
    alone = tmp_path / "alone"
    alone.mkdir()
    plot_campaign(rep, trials, alone, None, profile=profile)
    with Image.open(alone / "summary.png") as im:
        assert im.size[0] < with_paper[0] * 0.75  # the paper's panel is beside ours only when it applies


def test_open_table_cells_draw_no_bar_or_buckets(tmp_path):
    from flickctl.services.plots import plot_throw

    _, trials = _report()
    profile = load_profile(LAB).profile
    res = [t["result"] for t in trials[:2]]
    red = []
    for obstacles in (True, False):
        out = plot_throw(profile, res, tmp_path / f"o{obstacles}.png", obstacles=obstacles)
        a = np.asarray(Image.open(out).convert("RGB"), dtype=int)
        # the bar's firebrick (178, 34, 34) pixels
        red.append(int(((abs(a[:, :, 0] - 178) < 20) & (a[:, :, 1] < 60) & (a[:, :, 2] < 60)).sum()))
    assert red[0] > 20 and red[1] == 0


def test_gif_is_large_framed_on_the_throw_and_draws_the_bar(tmp_path):
    from flickctl.services.controller import ThrowParams, run_throw
    from flickctl.sim.plant import BulletPlant
    from flickctl.sim.video import INSET_SCALE, VideoRecorder

    profile = load_profile(LAB).profile
    rec = VideoRecorder(every=25)
    plant = BulletPlant(profile)
    try:
        run_throw(plant, profile, "disc24", ThrowParams(math.radians(20), 0.0, 0.5), t_max=0.2, on_step=rec)
    finally:
        plant.disconnect()
    out = rec.save(tmp_path / "t.gif")
    with Image.open(out) as im:
        assert im.size[0] >= 960 and im.size[1] >= 540
        im.seek(0)
        first = np.asarray(im.convert("RGB"), dtype=int)
    h, w = first.shape[:2]
    side = h * 2 // 5 + 8
    main = first.copy()
    main[:side, :side] = 255  # leave the close-up out
    orange = (main[:, :, 0] > 150) & (main[:, :, 1] > 50) & (main[:, :, 1] < 150) & (main[:, :, 2] < 60)
    ys, xs = np.nonzero(orange)
    assert len(xs) > 20, "the object is in the main view"
    assert xs.min() > 0.05 * w, "the object at the start is inside the frame, not at its edge"
    # the bar: dark red pixels reaching across the throw (wider than its 2 cm) as a bar on two uprights, an outline
    # that fills little of its bounding box; the plant's barrier (a wall up to the bar) would fill most of it
    red = (first[:, :, 0] > 120) & (first[:, :, 1] < 40) & (first[:, :, 2] < 40)
    ys, xs = np.nonzero(red)
    assert len(xs) > 200 and xs.max() - xs.min() > 0.05 * w
    box = (xs.max() - xs.min() + 1) * (ys.max() - ys.min() + 1)
    assert len(xs) / box < 0.3, "the bar is drawn as a wall"
    # the close-up shows the object INSET_SCALE times larger than the main view
    inset = first[6:side - 8, 6:side - 8]
    big = (inset[:, :, 0] > 150) & (inset[:, :, 1] > 50) & (inset[:, :, 1] < 150) & (inset[:, :, 2] < 60)
    assert big.sum() > 0.5 * INSET_SCALE ** 2 * orange.sum()
