"""Calibration figures as PNG files: the sample density over range x height (paper Fig. 5) and learning curves
(paper Fig. 6).

matplotlib is imported inside the functions (Agg canvas via ``matplotlib.figure.Figure``, no pyplot, so no global
backend is changed).
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

import numpy as np

from ...errors import FlickctlError
from .dataset import FlightData

#: line colours of the learning curves, as in the paper's Fig. 6
QUERY_COLOURS = {"low": "tab:blue", "moderate": "tab:green", "high": "tab:orange"}


def _query_points(queries) -> list[tuple[float, float]]:
    """(range, height) of each query: a Parabola-like object (``.range``, ``.max_height``) or a (range, height) pair."""
    pts = []
    for q in queries or []:
        if hasattr(q, "max_height") and hasattr(q, "range"):
            pts.append((float(q.range), float(q.max_height)))
        else:
            r, h = q
            pts.append((float(r), float(h)))
    return pts


def density_figure(data: FlightData, out, queries: Iterable | None = None, *, bins: int = 20) -> Path:
    """Number of flights per bin over range x max height (a 2-D histogram with a colour bar), axes in metres.

    ``queries`` are optional target points, each a (range, height) pair or a Parabola, marked with x.
    """
    p = Path(out)  # checked up front by the command (support.paths.check_output_file)
    if len(data) == 0:
        raise FlickctlError("no flights to draw", file=str(p))
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    pts = _query_points(queries)
    counts, r_edges, h_edges = np.histogram2d(np.asarray(data.range), np.asarray(data.height), bins=bins)
    fig = Figure(figsize=(6.4, 5.0), dpi=110)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    mesh = ax.pcolormesh(r_edges, h_edges, counts.T, cmap="viridis", shading="flat")
    cb = fig.colorbar(mesh, ax=ax)
    cb.set_label("flights per bin")
    if pts:
        qr, qh = zip(*pts, strict=True)
        ax.scatter(qr, qh, marker="x", s=80, linewidths=2.0, color="red", zorder=3, label="query")
        ax.legend(loc="upper left", fontsize=8)
        ax.set_xlim(min(r_edges[0], *qr) - 0.02, max(r_edges[-1], *qr) + 0.02)
        ax.set_ylim(min(h_edges[0], *qh) - 0.02, max(h_edges[-1], *qh) + 0.02)
    ax.set_xlabel("range [m]")
    ax.set_ylabel("max height [m]")
    ax.set_title(f"flick data density ({len(data)} flights)")
    fig.tight_layout()
    fig.savefig(p, format="png")
    return p


#: line styles of the learning curves' priors (rows without a prior are the paper's network: solid)
PRIOR_STYLES = {"none": "o-", "physics": "s--", "init": "^:"}


def learning_curve_figure(rows: list[dict], out) -> Path:
    """Height error (top) and range error (bottom) [m] against the number of training samples, laid out as the
    paper's Fig. 6: one colour per query and, when rows carry a ``prior`` (none / physics / init), one line style per
    prior; the paper's saturation at about 440 samples is marked.

    ``rows``: dicts with n_samples, query ("low"/"moderate"/"high"; others drawn in grey), height_mae_m and
    range_mae_m, optionally prior. Rows of the same query, prior and sample count are averaged.
    """
    p = Path(out)  # checked up front by the command (support.paths.check_output_file)
    need = ("n_samples", "query", "height_mae_m", "range_mae_m")
    if not rows:
        raise FlickctlError("no learning-curve rows to draw", file=str(p))
    series: dict[tuple[str, str], dict[int, list[tuple[float, float]]]] = {}
    for i, r in enumerate(rows):
        missing = [k for k in need if k not in r]
        if missing:
            raise FlickctlError(f"row {i} lacks {', '.join(missing)}", file=str(p), field="rows")
        series.setdefault((str(r["query"]), str(r.get("prior") or "")), {}).setdefault(int(r["n_samples"]), []).append(
            (float(r["height_mae_m"]), float(r["range_mae_m"])))
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6.4, 6.0), dpi=110)
    FigureCanvasAgg(fig)
    ax_h = fig.add_subplot(2, 1, 1)
    ax_r = fig.add_subplot(2, 1, 2, sharex=ax_h)
    priors = sorted({pr for _, pr in series}, key=lambda pr: (list(PRIOR_STYLES).index(pr)
                                                             if pr in PRIOR_STYLES else len(PRIOR_STYLES), pr))
    order = [q for q in QUERY_COLOURS if any(k[0] == q for k in series)]
    order += sorted({q for q, _ in series} - set(order))
    for q in order:
        for pr in priors:
            if (q, pr) not in series:
                continue
            s = series[(q, pr)]
            ns = sorted(s)
            h = [np.mean([v[0] for v in s[n]]) for n in ns]
            rr = [np.mean([v[1] for v in s[n]]) for n in ns]
            colour = QUERY_COLOURS.get(q, "grey")
            style = PRIOR_STYLES.get(pr, "o-")
            label = q if len(priors) == 1 else f"{q}, {'init model' if pr == 'init' else 'prior ' + pr}"
            ax_h.plot(ns, h, style, color=colour, label=label)
            ax_r.plot(ns, rr, style, color=colour, label=label)
    ns_all = [n for s in series.values() for n in s]
    for ax in (ax_h, ax_r):  # the paper's Fig. 6: "approximately 440 samples required" to saturate
        ax.axvline(440, color="0.6", linestyle=":", linewidth=1.0)
        if min(ns_all) > 0 and max(ns_all) >= 10 * min(ns_all):  # 10 ... 440 flicks: a log axis spreads them
            ax.set_xscale("log")
    ax_h.text(440, 0, " paper: ~440", color="0.4", fontsize=7, va="bottom")
    ax_h.set_ylabel("height error [m]")
    ax_r.set_ylabel("range error [m]")
    ax_r.set_xlabel("number of training samples")
    for ax in (ax_h, ax_r):
        ax.grid(True, alpha=0.3)
        ax.set_ylim(bottom=0)
    ax_h.legend(title="query" if len(priors) == 1 else "query, prior", fontsize=7)
    ax_h.tick_params(labelbottom=False)
    fig.tight_layout()
    fig.savefig(p, format="png")
    return p
