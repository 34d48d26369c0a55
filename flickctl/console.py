"""Rich output for the CLI (the only place besides cli.py that prints).

Every table fits an 80-column terminal without wrapping a row: headers carry their unit in parentheses (rich
would read ``[m]`` as markup and drop it), a second value of a cell (the Wilson interval) goes on a second, dim line,
and outcome names are printed whole, one per line. Tables go to stdout; progress and notes to stderr.
"""

from __future__ import annotations

import math
import textwrap
from typing import Literal

from rich import box
from rich.console import Console
from rich.markup import escape
from rich.table import Table
from rich.text import Text

console = Console()
err_console = Console(stderr=True)

# the look of every table: a rule under the header, no vertical bars (two spaces between columns)
_BOX = box.SIMPLE_HEAD


_Justify = Literal["default", "left", "center", "right", "full"]


def _table(**kw) -> Table:
    return Table(box=_BOX, pad_edge=False, show_edge=False, **kw)


def _say(text: str, style: str | None = None) -> None:
    """A plain line of text (no markup, no highlighting; a long one wraps at the terminal)."""
    console.print(text, style=style, markup=False, highlight=False)


def _fmt(v, unit: str = "", digits: int = 3) -> str:
    if v is None:
        return "n/a"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.{digits}f}{(' ' + unit) if unit else ''}"
    return str(v)


def _lines(counts: dict[str, int], width: int = 30) -> str:
    """Outcome counts ('scoop_failed 3, short 1') packed into lines of at most ``width`` characters, broken only
    between entries, so that no name is ever cut whatever the terminal; '-' for none."""
    lines: list[str] = []
    for k, v in counts.items():
        item = f"{k} {v}"
        if lines and len(lines[-1]) + 2 + len(item) <= width:
            lines[-1] += ", " + item
        else:
            if lines:
                lines[-1] += ","
            lines.append(item)
    return "\n".join(lines) or "-"


def _two_line(first: str, second: str | None) -> Text:
    t = Text(first)
    if second:
        t.append("\n" + second, style="dim")
    return t


def print_plan(plan: dict) -> None:
    """The plan in two columns: what was asked for (target) and what this command's calibrated flick flies."""
    console.print(f"plan: {plan['object']} -> {plan['bucket'] or 'explicit target'}", markup=False, highlight=False)
    t = _table()
    t.add_column("quantity", style="bold")
    t.add_column("target", justify="right")
    t.add_column("this command's flight", justify="right")
    target_range = plan.get("target_range_m")
    rows = [
        ("apex (m)", _fmt(plan["target_height_m"]), _fmt(plan["predicted_height_m"])),
        ("stationary range (m)", _fmt(target_range) if target_range is not None else "",
         _fmt(plan["stationary_range_m"])),
        ("landing (m)", _fmt(plan.get("target_landing_m")) if plan.get("target_landing_m") is not None else "",
         _fmt(plan["predicted_range_m"])),
        ("flight time (s)", _fmt(plan["flight_time_s"]), ""),
        ("arm speed (m/s)", "", _fmt(plan["arm_speed_mps"])),
        ("alpha_i (deg)", "", _fmt(plan["alpha_i_deg"], digits=2)),
        ("alpha_f (deg)", "", _fmt(plan["alpha_f_deg"], digits=2)),
        ("bar clearance (m)", "", _fmt(plan["bar_clearance_m"]) if plan["bar_clearance_m"] is not None
         else "misses the bar"),
    ]
    if plan.get("enters_bucket") is not None:
        rows.append(("enters the bucket", "", _fmt(plan["enters_bucket"])))
    if plan.get("p_success") is not None:
        rows.append(("approach speed (m/s)", "", _fmt(plan.get("approach_speed_mps"))))
        rows.append(("P(success)", "", f"{plan['p_success']:.3f}"))
    for row in rows:
        t.add_row(*row)
    console.print(t)
    if plan.get("target_range_m") is None:
        console.print("flight time: the target parabola's, from the flick point (step 2's v_arm·T)",
                      style="dim", markup=False, highlight=False)
    for n in plan.get("notes", []):
        # wrapped here, at 80 columns whatever the terminal, so a note reads the same everywhere and never runs
        # past an 80-column screen
        first, *rest = textwrap.wrap(n, width=80 - len("note: ")) or [""]
        console.print(Text("note: ", style="yellow") + Text(first))
        for line in rest:
            console.print(Text("      " + line))


def print_candidates(plan: dict) -> None:
    """``plan --explain``: the best commands the flickctl planner found, with their odds (best first)."""
    cands = plan.get("candidates") or []
    if not cands:
        _say("no candidates: --explain lists the odds of planner flickctl's bucket plans", style="dim")
        return
    t = _table(title="the best commands (planner flickctl)")
    for col in ("alpha_i", "alpha_f", "arm m/s", "approach m/s", "P(success)", "P(scoop)", "P(bar)", "P(land)",
                "landing m", "bar gap m"):
        t.add_column(col, justify="right")
    for c in cands:
        t.add_row(f"{c['alpha_i_deg']:.2f}", f"{c['alpha_f_deg']:.2f}", f"{c['arm_speed_mps']:.3f}",
                  f"{c['approach_speed_mps']:.2f}", f"{c['p_success']:.3f}", f"{c['p_scoop']:.3f}",
                  f"{c['p_clear']:.3f}", f"{c['p_land']:.3f}", f"{c['predicted_landing_m']:.3f}",
                  "-" if c["bar_clearance_m"] is None else f"{c['bar_clearance_m']:.3f}")
    console.print(t)


def print_profile(desc: dict) -> None:
    p = desc["profile"]
    _say(f"profile {p['name']}, hash {desc['profile_hash'][:12]}")
    _say(str(desc["path"]))
    _say("lengths in m unless marked; x from the flick point toward the buckets, z up", style="dim")
    cell = _table(title="Layout")
    for col in ("item", "x (m)", "height (m)", "size (m)"):
        cell.add_column(col, justify="left" if col == "item" else "right")
    bar = p["cell"]["bar"]
    cell.add_row("bar", f"{bar['x']:.3f}", f"{bar['height']:.3f}", f"{bar['thickness']:.3f} thick")
    for b in p["cell"]["buckets"]:
        cell.add_row(b["name"], f"{b['range']:.3f}", f"{b['rim_height']:.3f} rim",
                     f"{b['opening_diameter']:.3f} wide")
    console.print(cell)
    fin = p["finger"]
    ft = _table(title="Finger", show_header=False)
    ft.add_column("k", style="bold")
    ft.add_column("v")
    for k in ("delta_i", "delta_s", "delta_f"):
        ft.add_row(k, f"{math.degrees(fin[k]):.1f} deg")
    for k in ("alpha_i_range", "alpha_f_range"):
        ft.add_row(k, f"{math.degrees(fin[k][0]):.1f} .. {math.degrees(fin[k][1]):.1f} deg")
    g = fin["gains"]
    ft.add_row("gains", f"P {g['p_low']:g} -> {g['p_high']:g} Nm/rad, D {g['d']:g} Nm s/rad")
    ft.add_row("torque limit", f"{fin['torque_limit']:g} Nm")
    for d in desc["derived"].values():
        ft.add_row(f"alpha_s at alpha_i {d['alpha_i_deg']:.0f} deg",
                   f"{d['alpha_s_deg']:.2f} deg (TCP {d['tcp_height_m'] * 1000:.1f} mm above the table)")
    console.print(ft)
    ot = _table(title="Objects")
    for col in ("name", "shape", "size (mm)", "mass (g)"):
        ot.add_column(col, justify="right" if col == "mass (g)" else "left", no_wrap=True)
    for name, o in p["objects"].items():
        size = (f"diameter {o['diameter'] * 1e3:.0f}, thickness {o['thickness'] * 1e3:.0f}" if o["shape"] == "disc"
                else f"{o['length'] * 1e3:.0f} x {o['width'] * 1e3:.0f}, thickness {o['thickness'] * 1e3:.0f}")
        ot.add_row(name, o["shape"], size, f"{o['mass'] * 1e3:.1f}")
    console.print(ot)
    for name, o in p["objects"].items():  # the notes as prose under the table, wrapped here (not by the terminal)
        if o.get("description"):
            _say(textwrap.fill(f"{name}: {o['description']}", width=78, subsequent_indent="    "), style="dim")


class _CountingProgress:
    """A progress bar on stderr that labels its times (elapsed, left) and counts outcomes on a second line."""

    def __init__(self, total: int, what: str = "throws"):
        from rich.progress import (
            BarColumn,
            MofNCompleteColumn,
            Progress,
            TextColumn,
            TimeElapsedColumn,
            TimeRemainingColumn,
        )

        counts = self.counts = {}  # type: dict[str, int]

        class _Progress(Progress):
            def get_renderables(self):
                yield self.make_tasks_table(self.tasks)
                if counts:
                    yield Text("  " + "  ".join(f"{k} {v}" for k, v in sorted(counts.items())), style="dim")

        self.progress = _Progress(TextColumn(what), BarColumn(bar_width=24), MofNCompleteColumn(),
                                  TextColumn("elapsed"), TimeElapsedColumn(), TextColumn("left"),
                                  TimeRemainingColumn(), console=err_console, transient=True)
        self.task = self.progress.add_task(what, total=total)
        # a bar only on a terminal: redirected, stderr gets no frames and no blank line when it stops
        self.live = err_console.is_terminal
        if self.live:
            self.progress.start()

    def advance(self, res: dict) -> None:
        outcome = res.get("outcome") if isinstance(res, dict) else None
        if outcome is not None:
            self.counts[outcome] = self.counts.get(outcome, 0) + 1
        self.progress.update(self.task, advance=1)

    def stop(self) -> None:
        if self.live:
            self.progress.stop()


_TrialProgress = _CountingProgress


def trial_progress(total: int, what: str = "throws") -> _CountingProgress:
    return _CountingProgress(total, what)


def print_interrupted(done: int, total: int, campaign_id: str | None = None) -> None:
    """The last line of a run stopped by Ctrl-C (stderr): how far it got and, for a campaign, how to finish it."""
    tail = f"; resume with flickctl batch --resume {campaign_id}" if campaign_id is not None else ""
    err_console.print(f"interrupted: {done} of {total} done{tail}", markup=False, highlight=False, soft_wrap=True)


def print_throws(results: list[dict]) -> None:
    t = _table()
    for col in ("seed", "outcome", "bucket", "apex\n(m)", "range\n(m)", "landing\n(m)", "flight\n(s)", "wall\n(s)"):
        t.add_column(col, justify="left" if col in ("outcome", "bucket") else "right", no_wrap=True)
    for r in results:
        bucket = r.get("bucket") or ("-" if r["outcome"] == "in_bucket" else "")
        t.add_row(str(r["seed"]), r["outcome"], bucket or "-", _fmt(r["max_height_m"]), _fmt(r["range_m"]),
                  _fmt(r["landing_x_m"]), _fmt(r["flight_time_s"]), _fmt(r["wall_time_s"], digits=2))
    console.print(t)
    if results:
        p = results[0]
        console.print(f"{p['object']}: alpha_i {p['alpha_i_deg']:.1f} deg, alpha_f {p['alpha_f_deg']:.1f} deg, "
                      f"arm {p['arm_speed_mps']:.2f} m/s, noise {'on' if p.get('noise', True) else 'off'}",
                      markup=False, highlight=False)


def print_checks(rows: list[dict]) -> None:
    t = _table(title="Hardware pre-flight")
    t.add_column("check", no_wrap=True)
    t.add_column("result", no_wrap=True)
    t.add_column("detail", overflow="fold")
    for r in rows:
        result = "[red]FAIL[/]" if not r["ok"] else "[yellow]warn[/]" if r.get("warning") else "[green]ok[/]"
        t.add_row(escape(r["check"]), result, escape(r["detail"]))
    console.print(t)


def report_table(report: dict, paper_table: str | None, geometry: dict | None = None) -> tuple[Table, str | None]:
    """The report as a rich table (and the total line of a Table II layout)."""
    from .api import layout, total_line, totals

    kind, rows = layout(report, paper_table, geometry)
    t = _table()
    if kind == "table2":
        paper = any(r["paper_successes"] is not None for r in rows)
        t.add_column("object", no_wrap=True)
        t.add_column("bucket", no_wrap=True)
        t.add_column("hits\n(95% CI)", justify="right", no_wrap=True)
        if paper:
            t.add_column("paper", justify="right", no_wrap=True)
        t.add_column("misses", no_wrap=True)
        for r in rows:
            hits = _two_line(f"{r['successes']}/{r['trials']}", f"{r['ci95_low']:.2f}-{r['ci95_high']:.2f}")
            cells = [r["object"], r["bucket"], hits]
            if paper:
                cells.append("" if r["paper_successes"] is None else f"{r['paper_successes']}/{r['paper_trials']}")
            cells.append(_lines(r["failures"]))
            t.add_row(*cells)
        return t, ("hits: trials in the target bucket, Wilson 95% interval below"
                   + ("\npaper: the paper's Table II, of 10 trials" if paper else "") + "\n"
                   + total_line(totals(kind, rows)))
    paper = any(r["paper_height_mae_cm"] is not None for r in rows)
    cols1: tuple[tuple[str, _Justify], ...] = (
        ("#", "right"), ("object", "left"), ("target", "left"), ("n", "right"), ("apex\nMAE (cm)", "right"),
        ("landing\nMAE (cm)", "right"), ("outcomes", "left"))
    for col, just in cols1:
        t.add_column(col, justify=just, no_wrap=True)

    def mae(v, pv):
        return _two_line("n/a" if v is None else f"{v:.1f}", None if pv is None else f"paper {pv:.1f}")

    for r, c in zip(rows, report["cells"], strict=True):  # table1_rows: one row per cell, in order
        t.add_row(str(r["row"]), r["object"], _target_lines(c["target"]), str(r["trials"]),
                  mae(r["height_mae_cm"], r["paper_height_mae_cm"]), mae(r["range_mae_cm"], r["paper_range_mae_cm"]),
                  _lines(r["outcomes"], width=24))
    note = ("MAE: mean absolute error of the apex and of the landing point against the\n"
            "target; 'paper' is the paper's Table I row") if paper else None
    return t, note


def _target_lines(target: dict) -> str:
    """A target on three short lines: 'h 30 cm / r 30 cm / v 0.2 m/s' or 'ai 20 deg / af -10 deg / v 0.5 m/s'."""
    if "bucket" in target:
        return target["bucket"]
    v = f"v {target.get('arm_speed_mps', 0.0):.1f} m/s"
    if "height_m" in target:
        return f"h {100 * target['height_m']:.0f} cm\nr {100 * target['range_m']:.0f} cm\n{v}"
    return f"ai {target['alpha_i_deg']:.0f} deg\naf {target['alpha_f_deg']:.0f} deg\n{v}"


def print_report(report: dict, paper_table: str | None, geometry: dict | None = None) -> None:
    t, last = report_table(report, paper_table, geometry)
    console.print(f"{report.get('name') or 'campaign'} {report['campaign_id']}: {report['finished_trials']}/"
                  f"{report['planned_trials']} trials ({report.get('status') or 'unknown'})",
                  markup=False, highlight=False)
    console.print(t)
    if last:
        console.print(last, markup=False, highlight=False)


def runs_table(rows: list[dict]) -> Table:
    t = _table()
    t.add_column("campaign id", no_wrap=True, min_width=22)  # the whole id, the value one copies
    t.add_column("name", max_width=12, overflow="ellipsis", no_wrap=True)
    t.add_column("status", no_wrap=True)
    t.add_column("trials", justify="right", no_wrap=True)
    t.add_column("file", max_width=14, overflow="ellipsis", no_wrap=True)
    for r in rows:
        f = r.get("campaign_file")
        t.add_row(r["campaign_id"], str(r.get("name") or ""), str(r.get("status")),
                  f"{r.get('finished_trials')}/{r.get('planned_trials')}",
                  "" if not f else f.replace("\\", "/").rsplit("/", 1)[-1])
    return t


def print_runs(rows: list[dict]) -> None:
    if not rows:
        err_console.print("no campaigns in the store", markup=False, highlight=False)
        return
    console.print(runs_table(rows))


def trials_table(rows: list[dict]) -> Table:
    t = _table()
    cols: tuple[tuple[str, _Justify], ...] = (
        ("#", "right"), ("object", "left"), ("target", "left"), ("seed", "right"), ("outcome", "left"),
        ("apex\n(m)", "right"), ("landing\n(m)", "right"), ("measured\nby", "left"))
    for col, just in cols:
        t.add_column(col, justify=just, no_wrap=True)
    for r in rows:
        target = _target_lines(r["target"] or {})
        t.add_row(str(r["trial_index"]), str(r["object"]), target, str(r["seed"]), str(r["outcome"]),
                  _fmt(r["apex_m"]), _fmt(r["landing_m"]), str(r["measured_by"]).replace(":", ":\n", 1))
    return t


def print_trials(rows: list[dict]) -> None:
    console.print(trials_table(rows))


def objects_table(rows: list[dict]) -> Table:
    """``flickctl objects``: each object's learned residuals (issue 17): the landing's as a fraction of the
    distance and in cm at each bucket, the apex's in cm, each with its posterior sd; the trials behind them."""
    t = _table()
    buckets = list((rows[0].get("at_buckets") or {}) if rows else {})
    cols: list[tuple[str, _Justify]] = [("object", "left"), ("landing\n(%)", "right"), ("+-\n(%)", "right")]
    cols += [(f"at {b}\n(cm)", "right") for b in buckets]
    cols += [("apex\n(cm)", "right"), ("+-\n(cm)", "right"), ("trials", "right")]
    for col, just in cols:
        t.add_column(col, justify=just, no_wrap=True)
    for r in rows:
        at = [f"{100 * r['at_buckets'][b]['offset_m']:+.1f}" for b in buckets]
        n = str(r["trials"]) + (f" ({r['bounds']} bounds)" if r["bounds"] else "")
        t.add_row(str(r["object"]), f"{100 * r['landing_offset']:+.2f}", f"{100 * r['landing_sd']:.2f}", *at,
                  f"{100 * r['apex_offset_m']:+.1f}", f"{100 * r['apex_sd_m']:.1f}", n)
    return t


def print_objects(rows: list[dict]) -> None:
    console.print(objects_table(rows))
    if rows:
        err_console.print(f"cell {rows[0]['cell']}: offsets learned from the trials with a known landing (no trials: "
                          "the prior, from the calibration flicks' residual spread)", markup=False, highlight=False)
