"""Figures of throws and campaigns as PNG files, drawn in the flick frame (x toward the buckets, z above the table).

- :func:`plot_throw`: the side view of one or more throws to scale, with the measured paths, their fitted parabolas,
  the planned path (dashed black) and the cell (the bar and the buckets only where the throws had them).
- :func:`plot_campaign`: a campaign's figures: per target bucket a landing scatter (landing point against apex, in
  cm, one colour per object, the bucket's opening and rims and the bar to scale, the planned landing per cell, the
  throws that never flew counted at the flick point), the side view of each cell's paths, and a summary heat map of
  success per cell beside the paper's Table II with the Wilson 95 % intervals.

matplotlib is imported inside the functions (Agg canvas, no pyplot, so no global backend is changed), which keeps
``import flickctl`` light.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from ..domain.profile import Profile

# one colour per object (matplotlib's tab10, a qualitative palette readable by most colour-blind viewers)
_PALETTE = ("tab:blue", "tab:orange", "tab:green", "tab:purple", "tab:brown", "tab:pink", "tab:olive", "tab:cyan",
            "tab:gray", "tab:red")
# the marker of each outcome (a filled circle is a hit)
_MARKERS = {"in_bucket": "o", "short": "v", "long": "^", "hit_bar": "X", "other bucket": "s"}
# outcomes without a landing point: counted at the flick point
_NO_FLIGHT = ("scoop_failed", "dropped", "no_launch", "aborted")


def _flight_xz(result: dict[str, Any]):
    """The (x, z) columns of a result's path, or None when it has no usable flight."""
    import numpy as np

    path = result.get("path")
    if not path or len(path) < 2:
        return None
    a = np.asarray(path, dtype=float)
    if a.ndim != 2 or a.shape[1] < 4:
        return None
    return a[:, 1], a[:, 3]


def _label(i: int, result: dict[str, Any]) -> str:
    seed = result.get("seed", i)
    return f"seed {seed}: {result.get('outcome', '?')}"


def planned_path(plan: dict | None) -> list[tuple[float, float]] | None:
    """The flight a plan commands (x, z) [m], from the flick point to the table, with step 2's drag allowance."""
    if not plan or plan.get("predicted_height_m") is None:
        return None
    from ..domain.ballistics import planned_flight

    c = float(plan.get("launch_c_m", (plan.get("parabola") or {}).get("c", 0.0)))
    path = planned_flight(plan["predicted_height_m"], plan["stationary_range_m"], c, plan["arm_speed_mps"],
                          plan.get("drag_k_per_m", 0.0))
    dx = plan["arm_speed_mps"] * plan.get("arm_carry_s", 0.0)  # step 2's carry (planner.ARM_CARRY_S)
    return [(float(x) + dx, float(z)) for x, z in zip(path[:, 1], path[:, 2], strict=True)]


def _draw_cell(ax, profile: Profile, obstacles: bool, scale: float = 1.0) -> None:
    """Table, and with ``obstacles`` the bar (its cross-section on top of the plant's barrier) and the buckets
    (opening and rim walls), in units of ``scale`` metres (1: m, 0.01: cm)."""
    from matplotlib.patches import Rectangle

    k = 1.0 / scale
    ax.axhline(0.0, color="saddlebrown", lw=1.5, zorder=1)
    ax.axhspan(-0.03 * k, 0.0, color="burlywood", alpha=0.35, lw=0, zorder=0)
    if not obstacles:
        return
    bar = profile.cell.bar
    t = bar.thickness
    ax.add_patch(Rectangle(((bar.x - t / 2) * k, 0.0), t * k, (bar.height - t) * k, facecolor="mistyrose",
                           edgecolor="none", zorder=1))
    ax.add_patch(Rectangle(((bar.x - t / 2) * k, (bar.height - t) * k), t * k, t * k, facecolor="firebrick",
                           edgecolor="darkred", zorder=3))
    # labels go in the table's band under z = 0, where no flight passes (clear of the curves)
    ax.text(bar.x * k, -0.015 * k, f"bar {bar.height * 100:.0f} cm", ha="center", va="center", fontsize=7,
            color="darkred")
    for b in profile.cell.buckets:
        r = b.opening_diameter / 2
        x0, x1 = (b.range - r) * k, (b.range + r) * k
        ax.plot([x0, x0, x1, x1], [b.rim_height * k, 0.0, 0.0, b.rim_height * k], color="navy", lw=2.0, zorder=2,
                solid_joinstyle="miter")
        ax.text(b.range * k, -0.015 * k, b.name, ha="center", va="center", fontsize=7, color="navy")


def plot_throw(profile: Profile, results: Sequence[dict[str, Any]], out: str | Path,
               predicted: Sequence[tuple[float, float]] | None = None, title: str | None = None,
               obstacles: bool = True) -> Path:
    """Draw the cell and each result's object path, fitted parabola and the planned path; write a PNG.

    ``results`` are ``ThrowResult.to_dict(with_path=True)`` dicts (``path`` rows are (t, x, y, z) of the object's
    centre of mass). A result without a path (scoop_failed, dropped, ...) appears in the legend only. ``predicted`` is
    the planned flight as (x, z) points, drawn dashed black. ``obstacles``: draw the bar and the buckets (False for
    the open table the throws had). The legend sits below the axes, clear of the curves. Returns the path written.
    """
    out = Path(out)  # checked up front by its callers (run_throws; campaign_figures makes the folder)

    import numpy as np
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D

    cell = profile.cell
    far = max(b.range + b.opening_diameter / 2 for b in cell.buckets) if obstacles else 0.6
    x_lo, x_hi = -0.3, far + 0.15
    z_hi = (cell.bar.height + 0.1) if obstacles else 0.3

    fig = Figure(figsize=(11, 5.5), dpi=110)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    _draw_cell(ax, profile, obstacles)

    handles, labels = [], []
    no_flight: dict[str, list] = {}
    for i, res in enumerate(results):
        label = _label(i, res)
        xz = _flight_xz(res)
        if xz is None:  # counted in one legend entry per outcome, below
            no_flight.setdefault(str(res.get("outcome", "?")), []).append(res.get("seed", i))
            continue
        x, z = xz
        (line,) = ax.plot(x, z, lw=1.8, zorder=4, color=_PALETTE[i % len(_PALETTE)])
        handles.append(line)
        labels.append(label)
        x_lo, x_hi, z_hi = min(x_lo, float(x.min()) - 0.05), max(x_hi, float(x.max()) + 0.05), max(z_hi, float(z.max()))
        par = res.get("parabola")
        if par:
            x_end = res.get("landing_x_m")
            x_end = float(x[-1]) if x_end is None else float(x_end)
            xs = np.linspace(float(x[0]), x_end, 200)
            ax.plot(xs, par["a"] * xs**2 + par["b"] * xs + par["c"], ls=":", lw=1.0, color=line.get_color(),
                    zorder=4)
    for outcome, seeds in sorted(no_flight.items()):
        handles.append(Line2D([], [], ls="none", marker="x", color="grey"))
        shown = ", ".join(str(x) for x in seeds[:4]) + (", ..." if len(seeds) > 4 else "")
        labels.append(f"{outcome} x{len(seeds)}, no flight (seed{'s' if len(seeds) > 1 else ''} {shown})")
    if any(_flight_xz(r) is not None and r.get("parabola") for r in results):
        handles.append(Line2D([], [], ls=":", lw=1.0, color="black"))
        labels.append("fitted parabola (as Tracker)")
    if predicted is not None and len(predicted) >= 2:
        p = np.asarray(predicted, dtype=float)
        (line,) = ax.plot(p[:, 0], p[:, 1], ls="--", lw=2.0, color="black", zorder=5)
        handles.append(line)
        labels.append("planned flight")
        x_lo, x_hi = min(x_lo, float(p[:, 0].min()) - 0.05), max(x_hi, float(p[:, 0].max()) + 0.05)
        z_hi = max(z_hi, float(p[:, 1].max()))

    z_top = z_hi + 0.08
    ax.set_xlim(x_lo, x_hi)
    ax.set_ylim(-0.03, z_top)
    width = 11.0
    ncol = min(4, max(1, len(handles)))
    legend_rows = -(-len(handles) // ncol)
    fig.set_size_inches(width, min(12.0, max(3.5, width * (z_top + 0.03) / (x_hi - x_lo) + 1.2 + 0.22 * legend_rows)))
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("x (m), from the flick point toward the buckets")
    ax.set_ylabel("z (m), above the table")
    ax.grid(True, lw=0.4, alpha=0.5)
    ax.set_title(title if title is not None else f"{len(results)} throw{'s' if len(results) != 1 else ''}, side view",
                 fontsize=10)
    if handles:
        fig.legend(handles, labels, loc="lower center", ncol=ncol, fontsize=8, frameon=False)
    fig.tight_layout(rect=(0, 0.03 + 0.045 * legend_rows, 1, 1))
    fig.savefig(out, format="png")
    return out


def _kind(result: dict, bucket: str | None) -> str:
    from .report import is_hit

    o = result.get("outcome")
    if o == "in_bucket":
        return "in_bucket" if is_hit(result, bucket) else "other bucket"
    return o if o in _MARKERS else "short"


def landing_scatter(profile: Profile | None, report: dict, bucket: str, trials: list[dict], out: Path) -> Path:
    """Landing point against apex (cm) of every trial aimed at ``bucket``, one colour per object, zoomed on the
    buckets (openings shaded, rims at their edges, both to scale in x; the bar's height as a line and its position
    named at the left edge); the trials that never flew are counted in a strip on the left (at the flick point)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D
    from matplotlib.ticker import MaxNLocator

    objects = list(dict.fromkeys(t["object"] for t in trials))
    colour = {o: _PALETTE[i % len(_PALETTE)] for i, o in enumerate(objects)}
    fig = Figure(figsize=(9.0, 4.8), dpi=120)
    FigureCanvasAgg(fig)
    gs = fig.add_gridspec(1, 2, width_ratios=(1.0, 5.0), wspace=0.08)
    strip = fig.add_subplot(gs[0, 0])
    ax = fig.add_subplot(gs[0, 1])
    landed = [t for t in trials if t["result"].get("landing_x_m") is not None
              and t["result"].get("max_height_m") is not None]
    xs = [t["result"]["landing_x_m"] * 100 for t in landed]
    zs = [t["result"]["max_height_m"] * 100 for t in landed]
    planned = {}
    for t in trials:
        plan = t["result"].get("plan")
        if plan and t["object"] not in planned:
            planned[t["object"]] = plan
    xs_all = xs + [p["predicted_range_m"] * 100 for p in planned.values()]
    zs_all = zs + [p["predicted_height_m"] * 100 for p in planned.values()]
    x_lo, x_hi = (min(xs_all) - 8, max(xs_all) + 8) if xs_all else (0.0, 150.0)
    z_lo, z_hi = (min(zs_all) - 5, max(zs_all) + 5) if zs_all else (0.0, 80.0)
    if profile is not None:
        bar = profile.cell.bar
        target = profile.cell.bucket(bucket) if bucket in {b.name for b in profile.cell.buckets} else None
        if target is not None:
            x_lo = min(x_lo, (target.range - target.opening_diameter / 2) * 100 - 8)
            x_hi = max(x_hi, (target.range + target.opening_diameter / 2) * 100 + 8)
        z_lo = min(z_lo, bar.height * 100 - 8)
        for b in profile.cell.buckets:
            r = b.opening_diameter / 2
            is_target = b.name == bucket
            ax.axvspan((b.range - r) * 100, (b.range + r) * 100, color="navy" if is_target else "grey",
                       alpha=0.12 if is_target else 0.06, lw=0, zorder=0)
            for edge in (b.range - r, b.range + r):  # the rims, where they stand
                ax.axvline(edge * 100, color="navy" if is_target else "grey", lw=1.6, zorder=1)
            if x_lo < b.range * 100 < x_hi:
                ax.text(b.range * 100, 0.98, f"{b.name}\n{b.opening_diameter * 100:.0f} cm wide, rim "
                        f"{b.rim_height * 100:.0f} cm", transform=ax.get_xaxis_transform(), ha="center", va="top",
                        fontsize=7, color="navy" if is_target else "dimgrey")
        ax.axhline(bar.height * 100, color="firebrick", lw=1.0, ls=":", zorder=1)
        ax.text(0.01, bar.height * 100 + 0.4, f"bar: {bar.height * 100:.0f} cm high at x = {bar.x * 100:.0f} cm "
                "(the apex must clear it)", transform=ax.get_yaxis_transform(), fontsize=7, color="firebrick",
                va="bottom")
    kinds_seen: set[str] = set()
    for t, x, z in zip(landed, xs, zs, strict=True):
        k = _kind(t["result"], bucket)
        kinds_seen.add(k)
        ax.scatter([x], [z], s=26, marker=_MARKERS[k], color=colour[t["object"]], edgecolor="black", linewidth=0.4,
                   alpha=0.9, zorder=4)
    for o, plan in planned.items():  # the planned landing and apex of each cell: a hollow star in its colour
        ax.scatter([plan["predicted_range_m"] * 100], [plan["predicted_height_m"] * 100], s=150, marker="*",
                   facecolor="none", edgecolor=colour[o], linewidth=1.3, zorder=5)
    ax.set_xlim(x_lo, x_hi)
    ax.set_ylim(z_lo, z_hi + 0.12 * (z_hi - z_lo))
    ax.set_xlabel("landing point x (cm from the flick point)")
    ax.set_ylabel("apex (cm above the table)")
    ax.yaxis.set_label_position("right")
    ax.yaxis.tick_right()
    ax.grid(True, lw=0.4, alpha=0.4)
    # the strip: throws that never flew (scooping failed, dropped, ...), counted per outcome and object
    no_flight: dict[str, dict[str, int]] = {}
    for t in trials:
        if t in landed:
            continue
        o = t["result"].get("outcome", "?")
        no_flight.setdefault(o, {}).setdefault(t["object"], 0)
        no_flight[o][t["object"]] += 1
    names = sorted(no_flight)
    for j, o in enumerate(names):
        left = 0
        for obj, n in no_flight[o].items():
            strip.barh(j, n, left=left, color=colour[obj], edgecolor="black", linewidth=0.4)
            left += n
    strip.set_yticks(range(len(names)), names, fontsize=7)
    strip.set_ylim(-0.7, max(len(names), 3) - 0.3)
    strip.set_xlabel("no flight\n(throws)", fontsize=8)
    strip.tick_params(axis="x", labelsize=7)
    strip.xaxis.set_major_locator(MaxNLocator(integer=True))
    if not names:
        strip.set_yticks([])
        strip.text(0.5, 0.5, "every throw\nflew", transform=strip.transAxes, ha="center", va="center", fontsize=8)
    strip.set_title("at the flick point", fontsize=8)
    hits = sum(1 for t in landed if _kind(t["result"], bucket) == "in_bucket")
    fig.suptitle(f"{report.get('name') or report['campaign_id']}: {len(trials)} throws aimed at {bucket}, "
                 f"{hits} in it", fontsize=10)
    handles = [Line2D([], [], ls="none", marker="o", color=colour[o], markeredgecolor="black", markersize=6)
               for o in objects]
    labels = list(objects)
    for k in ("in_bucket", "other bucket", "short", "long", "hit_bar"):
        if k in kinds_seen:
            handles.append(Line2D([], [], ls="none", marker=_MARKERS[k], color="white", markeredgecolor="black"))
            labels.append({"in_bucket": "in the target", "other bucket": "in the other bucket"}.get(k, k))
    if planned:
        handles.append(Line2D([], [], ls="none", marker="*", markerfacecolor="none", markeredgecolor="black",
                              markersize=10))
        labels.append("planned landing, apex")
    fig.legend(handles, labels, loc="lower center", ncol=min(6, len(handles)), fontsize=7, frameon=False)
    fig.subplots_adjust(left=0.11, right=0.92, top=0.9, bottom=0.12 + 0.045 * (-(-len(handles) // 6)))
    fig.savefig(out)
    return out


def summary_heatmap(report: dict, out: Path, paper_rows: list[dict] | None = None) -> Path | None:
    """Success per cell (object x bucket) as a heat map with n/N and the Wilson 95 % interval in each cell; the
    paper's Table II beside it when ``paper_rows`` (rows of :func:`flickctl.services.report.table2_rows`) carry its
    counts."""
    import numpy as np
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    cells = [c for c in report["cells"] if "bucket" in c["target"]]
    if not cells:
        return None
    objects = list(dict.fromkeys(c["object"] for c in cells))
    buckets = sorted({c["target"]["bucket"] for c in cells})
    paper = {(r["object"], r["bucket"]): r for r in (paper_rows or []) if r.get("paper_successes") is not None}
    panels = 2 if paper else 1
    fig = Figure(figsize=(2.2 + 1.9 * len(buckets) * panels + (1.2 if panels == 2 else 0.6), 1.2 + 0.55 * len(objects)),
                 dpi=120)
    FigureCanvasAgg(fig)
    axes = [fig.add_subplot(1, panels, i + 1) for i in range(panels)]

    def draw(ax, value, text, title):
        grid = np.full((len(objects), len(buckets)), np.nan)
        for i, o in enumerate(objects):
            for j, b in enumerate(buckets):
                v = value(o, b)
                if v is not None:
                    grid[i, j] = v
        im = ax.imshow(grid, vmin=0.0, vmax=1.0, cmap="RdYlGn", aspect="auto")
        for i, o in enumerate(objects):
            for j, b in enumerate(buckets):
                s = text(o, b)
                v = grid[i, j]
                dark = not np.isnan(v) and (v > 0.8 or v < 0.2)  # white on the dark ends of the colour map
                ax.text(j, i, s or "-", ha="center", va="center", fontsize=8, color="white" if dark else "black")
        ax.set_xticks(range(len(buckets)), buckets, fontsize=8)
        ax.set_yticks(range(len(objects)), objects, fontsize=8)
        ax.set_title(title, fontsize=9)
        return im

    by = {(c["object"], c["target"]["bucket"]): c for c in cells}

    def ours_v(o, b):
        c = by.get((o, b))
        return c["successes"] / c["trials"] if c and c["trials"] else None

    def ours_t(o, b):
        c = by.get((o, b))
        if not c:
            return None
        lo, hi = c["success_ci95"]
        return f"{c['successes']}/{c['trials']}\n{lo:.2f}-{hi:.2f}"

    im = draw(axes[0], ours_v, ours_t, "this campaign: hits/trials\n(Wilson 95% interval)")
    if paper:
        def paper_v(o, b):
            r = paper.get((o, b))
            return r["paper_successes"] / r["paper_trials"] if r else None

        def paper_t(o, b):
            r = paper.get((o, b))
            if not r:
                return None
            from .report import wilson

            lo, hi = wilson(r["paper_successes"], r["paper_trials"])
            return f"{r['paper_successes']}/{r['paper_trials']}\n{lo:.2f}-{hi:.2f}"

        draw(axes[1], paper_v, paper_t, "the paper's Table II\n(Wilson 95% interval)")
        axes[1].set_yticks(range(len(objects)), [""] * len(objects))
    cb = fig.colorbar(im, ax=axes, fraction=0.05, pad=0.03)
    cb.set_label("success rate", fontsize=8)
    cb.ax.tick_params(labelsize=7)
    fig.suptitle(f"{report.get('name') or ''} {report['campaign_id']}: success per cell", fontsize=9)
    fig.savefig(out, bbox_inches="tight")
    return out


def campaign_figures(view, folder: str | Path) -> list[Path]:
    """The figures of a campaign (a ``services.batch.CampaignView``) into ``folder``: :func:`plot_campaign` with the
    paper's Table II counts beside ours when the campaign names that table."""
    from ..support.paths import make_output_folder
    from .report import table2_rows

    make_output_folder(folder, "--plot")  # made here, once; the CLI checked it up front (check_output_folder)
    paper_rows = table2_rows(view.report, view.geometry) if view.paper_table == "table2" else None
    return plot_campaign(view.report, view.trials, folder, paper_rows, profile=view.profile,
                         open_table=view.open_table)


def plot_campaign(report: dict[str, Any], trials: list[dict], folder: str | Path,
                  paper_rows: list[dict] | None = None, *, profile: Profile | None = None,
                  open_table: bool = False) -> list[Path]:
    """A campaign's figures (see the module docstring) from its report and its stored ``trials``, over the cell
    ``profile`` (None: no paths are drawn); ``open_table``: the throws had no bar or buckets. ``paper_rows``: the
    Table II rows with the paper's counts, for the heat map."""
    folder = Path(folder)
    if not trials:
        return []
    out: list[Path] = []
    obstacles = not open_table
    # landing scatter per bucket target
    buckets: dict[str, list[dict]] = {}
    for t in trials:
        b = (t.get("target") or {}).get("bucket")
        if b:
            buckets.setdefault(b, []).append(t)
    for b, ts in buckets.items():
        out.append(landing_scatter(profile if obstacles else None, report, b, ts, folder / f"landings-{b}.png"))
    heat = summary_heatmap(report, folder / "summary.png", paper_rows)
    if heat is not None:
        out.append(heat)
    if profile is None:  # no cell to draw the paths over
        return out
    # trajectories of each cell, over the cell's geometry, with the planned flight
    by_cell: dict[int, list[dict]] = {}
    for t in trials:
        by_cell.setdefault(t["cell_index"], []).append(t)
    for ci, ts in sorted(by_cell.items()):
        results = [t["result"] for t in ts]
        obj = ts[0].get("object") or results[0].get("object", "object")
        tgt = ts[0].get("target") or {}
        from .report import short_target

        label = tgt.get("bucket") or "target"
        plan = next((r["plan"] for r in results if r.get("plan")), None)
        p = folder / f"cell{ci:02d}-{obj}-{label}.png"
        plot_throw(profile, results, p, predicted=planned_path(plan), obstacles=obstacles,
                   title=f"cell {ci}: {obj} -> {short_target(tgt) if tgt else label}, {len(results)} throws")
        out.append(p)
    return out
