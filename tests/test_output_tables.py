"""Every table fits an 80-column terminal: rendered with rich at width 80 it is the same as at width 300 (no row
wraps, nothing is cut), no line is longer than 80, and every outcome name is printed whole."""

from __future__ import annotations

import io
from pathlib import Path

import pytest
from rich.console import Console

import flickctl.console as con
from flickctl.domain.outcome import OUTCOMES
from flickctl.services.report import PAPER_TABLE2, render, summarise

ROOT = Path(__file__).resolve().parents[1]
LAB = ROOT / "profiles" / "lab.yaml"
PAPER_CELL = {"bar_height_m": 0.50, "buckets": {"bucket1": 1.15, "bucket2": 1.35}}
OBJECTS = ("disc24", "disc35", "thin19", "pcb1", "pcb2", "nut27", "carton")


def fake_report(targets, per_cell=10, status="finished"):
    """A report of (object, target) cells whose trials run through every outcome (and the other bucket), so that
    each failure column holds the longest lists there are."""
    planned, trials = [], []
    k = 0
    kinds = [*OUTCOMES, "other"]
    for ci, (obj, target) in enumerate(targets):
        for j in range(per_cell):
            planned.append({"trial_index": k, "cell_index": ci, "object": obj, "target": target, "seed": k})
            kind = kinds[(j + ci) % len(kinds)]
            bucket = target.get("bucket")
            other = "bucket2" if bucket == "bucket1" else "bucket1"
            res = {"outcome": "in_bucket" if kind == "other" else kind,
                   "bucket": other if kind == "other" else (bucket if kind == "in_bucket" else None),
                   "max_height_m": 0.58, "landing_x_m": 1.16,
                   "plan": {"target_height_m": 0.6, "predicted_range_m": 1.15, "target_landing_m": 1.15}}
            trials.append({"trial_index": k, "cell_index": ci, "result": res})
            k += 1
    camp = {"campaign_id": "c-20261217-170102-ab12", "name": "table2", "status": status,
            "planned_trials": len(planned), "finished_trials": len(trials)}
    return summarise(camp, trials, planned)


def table2_report():
    return fake_report([(o, {"bucket": b}) for o in OBJECTS for b in ("bucket1", "bucket2")])


def table1_report():
    rows = [(0.2, 0.30), (0.2, 0.40), (0.2, 0.50), (0.0, 0.50), (0.2, 0.50), (0.5, 0.50), (1.0, 0.50)]
    cells = [("disc24", {"height_m": h, "range_m": h, "arm_speed_mps": v}) for v, h in rows]
    cells.append(("disc24", {"alpha_i_deg": 20.0, "alpha_f_deg": -10.0, "arm_speed_mps": 0.5}))
    return fake_report(cells, per_cell=5)


def render_at(width, fn, *args):
    saved = con.console, con.err_console
    con.console = Console(width=width, file=io.StringIO(), force_terminal=False, color_system=None)
    con.err_console = con.console
    try:
        fn(*args)
        return con.console.file.getvalue()
    finally:
        con.console, con.err_console = saved


def assert_fits(fn, *args):
    narrow = render_at(80, fn, *args)
    wide = render_at(300, fn, *args)
    lines = [ln.rstrip() for ln in narrow.splitlines()]
    assert lines == [ln.rstrip() for ln in wide.splitlines()], "a row wraps or a cell is cut at 80 columns"
    assert max(len(ln) for ln in lines) <= 80
    assert "…" not in narrow
    return narrow


def test_table2_report_fits_and_names_every_outcome_whole():
    rep = table2_report()
    text = assert_fits(con.print_report, rep, "table2", PAPER_CELL)
    words = set(text.replace(",", " ").split())
    for name in (*[o for o in OUTCOMES if o != "in_bucket"], "in_bucket2", "in_bucket1"):
        assert name in words, f"{name} is cut or missing"
    assert "paper" in text and "10/10" in text  # the paper's counts for the paper's own cell
    hits = sum(c["successes"] for c in rep["cells"])
    paper = sum(sum(v) for v in PAPER_TABLE2.values())  # 117 of 140 in the paper's Table II
    assert f"total {hits}/140 in the target bucket (the paper: {paper}/140 over the same 14 cells)" in text


def test_table2_wilson_interval_on_its_own_line():
    rep = table2_report()
    text = render_at(80, con.print_report, rep, "table2", PAPER_CELL)
    lo, hi = rep["cells"][0]["success_ci95"]
    lines = text.splitlines()
    i = next(k for k, ln in enumerate(lines) if ln.startswith("disc24") and "bucket1" in ln)
    assert f"{lo:.2f}-{hi:.2f}" in lines[i + 1] and f"{lo:.2f}" not in lines[i]


def test_paper_columns_only_for_the_papers_cell():
    rep = table2_report()
    assert "paper" in render_at(80, con.print_report, rep, "table2", PAPER_CELL)
    # another campaign (paper_table unset) or another bar or bucket places: no paper numbers
    assert "paper" not in render_at(80, con.print_report, rep, None, PAPER_CELL)
    other_bar = {**PAPER_CELL, "bar_height_m": 0.40}
    assert "paper" not in render_at(80, con.print_report, rep, "table2", other_bar)
    moved = {**PAPER_CELL, "buckets": {"bucket1": 1.00, "bucket2": 1.35}}
    text = render_at(80, con.print_report, rep, "table2", moved)
    disc24_b1 = next(ln for ln in text.splitlines() if ln.startswith("disc24") and "bucket1" in ln)
    assert "10/10" not in disc24_b1  # bucket1 moved: not the paper's column 1
    assert "paper" not in render_at(80, con.print_report, rep, "table2", None)  # geometry unknown


def test_table1_report_fits():
    rep = table1_report()
    text = assert_fits(con.print_report, rep, "table1", None)
    assert "paper 2.2" in text  # row 1 has the paper's apex MAE
    words = set(text.replace(",", " ").split())
    for name in OUTCOMES:
        assert name in words


def test_markdown_and_csv_match_the_layout():
    import csv

    rep = table2_report()
    rows = list(csv.reader(io.StringIO(render(rep, "csv", "table2", PAPER_CELL))))
    assert rows[0] == ["object", "bucket", "successes", "trials", "ci95_low", "ci95_high", "paper_successes",
                       "paper_trials", "failures"]
    assert len(rows) == 15 and rows[1][:2] == ["disc24", "bucket1"] and rows[1][6:8] == ["10", "10"]
    md = render(rep, "markdown", "table2", PAPER_CELL)
    assert md.splitlines()[0].startswith("| object | bucket |") and "total" in md


def test_runs_table_shows_whole_ids():
    rows = [{"campaign_id": f"c-20261217-1701{i:02d}-ab{i:02d}", "name": "a-rather-long-campaign-name-indeed",
             "status": s, "finished_trials": 107, "planned_trials": 140,
             "campaign_file": "/some/where/deep/profiles/campaigns/a-long-campaign-file-name.yaml"}
            for i, s in enumerate(("running", "interrupted", "failed", "finished"))]
    text = render_at(80, con.print_runs, rows)
    assert max(len(ln.rstrip()) for ln in text.splitlines()) <= 80
    for r in rows:
        assert r["campaign_id"] in text and r["status"] in text
    assert len(text.splitlines()) == len(rows) + 2  # header, rule, one line per campaign: no row wraps


def test_trials_table_fits():
    rows = [{"trial_index": i, "object": "carton", "target": t, "seed": 20000 + i, "outcome": o, "bucket": None,
             "apex_m": 0.5812, "landing_m": None if o == "scoop_failed" else 1.1534,
             "measured_by": "tracker:trial12.trk" if i == 3 else "plant"}
            for i, (t, o) in enumerate(zip(
                [{"bucket": "bucket1"}, {"height_m": 0.3, "range_m": 0.3, "arm_speed_mps": 0.2},
                 {"alpha_i_deg": 20.0, "alpha_f_deg": -10.0, "arm_speed_mps": 0.5}, {"bucket": "bucket2"}],
                ["scoop_failed", "no_launch", "hit_bar", "in_bucket"]))]
    text = assert_fits(con.print_trials, rows)
    assert "tracker:" in text and "trial12.trk" in text
    for o in ("scoop_failed", "no_launch", "hit_bar"):
        assert o in text


def test_throws_table_fits_with_units():
    base = {"object": "disc24", "alpha_i_deg": 25.0, "alpha_f_deg": -10.0, "arm_speed_mps": 0.6, "noise": True,
            "max_height_m": 0.581, "range_m": 0.62, "landing_x_m": 1.16, "flight_time_s": 0.71, "wall_time_s": 1.234}
    results = [{**base, "seed": s, "outcome": o, "bucket": "bucket1" if o == "in_bucket" else None}
               for s, o in enumerate(OUTCOMES)]
    text = assert_fits(con.print_throws, results)
    header = text.splitlines()[1]  # the second header line carries the units
    assert header.count("(m)") == 3 and header.count("(s)") == 2
    for o in OUTCOMES:
        assert o in text


def test_plan_table_separates_target_and_flight():
    from flickctl.api import make_plan

    plan = make_plan(LAB, "disc24", bucket="bucket1")
    text = assert_fits(con.print_plan, plan)
    header = next(ln for ln in text.splitlines() if "target" in ln and "flight" in ln)
    assert header.index("target") < header.index("this command's flight")
    apex = next(ln for ln in text.splitlines() if ln.startswith("apex (m)"))
    assert f"{plan['target_height_m']:.3f}" in apex and f"{plan['predicted_height_m']:.3f}" in apex


def test_profile_show_labels_every_unit():
    from flickctl.api import describe_profile

    text = assert_fits(con.print_profile, describe_profile(LAB))
    for label in ("x (m)", "height (m)", "size (mm)", "mass (g)"):
        assert label in text
    assert "in SI units" not in text


@pytest.mark.parametrize("width", [80])
def test_progress_labels_its_times_and_counts(width):
    from flickctl.console import _CountingProgress

    buf = io.StringIO()
    saved = con.err_console
    con.err_console = Console(width=width, file=buf, force_terminal=True, color_system=None)
    try:
        bar = _CountingProgress(10)
        for o in ("in_bucket", "in_bucket", "scoop_failed"):
            bar.advance({"outcome": o})
        bar.progress.refresh()
        bar.stop()
    finally:
        con.err_console = saved
    out = buf.getvalue()
    assert "elapsed" in out and "left" in out
    assert "in_bucket 2" in out and "scoop_failed 1" in out
