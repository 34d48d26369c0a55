"""Campaign reports: success per cell with Wilson 95 % intervals (Table II), height/range MAE per row (Table I)."""

from __future__ import annotations

import csv
import io
import json
import math
from collections import Counter

from ..support import paper

# The paper's numbers (Ahn et al., Tables I and II), to print beside ours, from the package's one copy of its
# tables (flickctl/data/paper/)
PAPER_TABLE2 = paper.table2()  # object -> (bucket1 successes, bucket2 successes) out of 10
PAPER_TABLE1 = [  # (arm speed, height = stationary range, height MAE cm, range MAE cm)
    (v, h, h_mae, r_mae) for v, h, _t, _r, h_mae, r_mae in paper.table1()
]


def wilson(successes: int, n: int, z: float = 1.959963984540054) -> tuple[float, float]:
    """Wilson score interval for a binomial proportion (95 % by default)."""
    if n == 0:
        return (0.0, 1.0)
    p = successes / n
    den = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return (max(0.0, centre - half), min(1.0, centre + half))


def _target_label(target: dict) -> str:
    if "bucket" in target:
        return target["bucket"]
    if "height_m" in target:
        return f"H {target['height_m']:.2f} R {target['range_m']:.2f} v {target['arm_speed_mps']:.2f}"
    return f"ai {target['alpha_i_deg']:.1f} af {target['alpha_f_deg']:.1f} v {target['arm_speed_mps']:.2f}"


def is_hit(result: dict, bucket: str | None) -> bool:
    """A trial that came down in its target bucket (any bucket when the target names none)."""
    return result["outcome"] == "in_bucket" and (bucket is None or result.get("bucket") == bucket)


def summarise(campaign: dict, trials: list[dict], planned: list[dict]) -> dict:
    """The report object: per cell counts, success, intervals, MAE where a target height/range exists."""
    cells: dict[int, dict] = {}
    for p in planned:
        c = cells.setdefault(p["cell_index"], {"cell_index": p["cell_index"], "object": p["object"],
                                              "target": p["target"], "planned": 0, "results": []})
        c["planned"] += 1
    for t in trials:
        cells[t["cell_index"]]["results"].append(t["result"])
    out_cells = []
    for ci in sorted(cells):
        c = cells[ci]
        res = c["results"]
        bucket = c["target"].get("bucket")
        # a landing in another bucket than the target is a failure of its own kind ("in_bucket2")
        outcomes = Counter(r["outcome"] if r["outcome"] != "in_bucket" or is_hit(r, bucket) else f"in_{r.get('bucket')}"
                           for r in res)
        successes = sum(1 for r in res if is_hit(r, bucket))
        lo, hi = wilson(successes, len(res))
        h_err = [abs(r["max_height_m"] - _target_height(r, c["target"])) for r in res
                 if r.get("max_height_m") is not None and _target_height(r, c["target"]) is not None]
        r_err = [abs(r["landing_x_m"] - _target_range(r, c["target"])) for r in res
                 if r.get("landing_x_m") is not None and _target_range(r, c["target"]) is not None]
        out_cells.append({
            "cell_index": ci, "object": c["object"], "target": c["target"], "target_label": _target_label(c["target"]),
            "planned": c["planned"], "trials": len(res), "successes": successes, "success_ci95": [lo, hi],
            "outcomes": dict(sorted(outcomes.items())),
            "height_mae_m": sum(h_err) / len(h_err) if h_err else None,
            "range_mae_m": sum(r_err) / len(r_err) if r_err else None,
        })
    return {
        "campaign_id": campaign["campaign_id"], "name": campaign.get("name"), "status": campaign.get("status"),
        "planned_trials": campaign["planned_trials"], "finished_trials": campaign["finished_trials"],
        "provenance": {k: campaign.get(k) for k in ("profile_hash", "model_hash", "code_version", "backend",
                                                    "base_seed", "campaign_hash")},
        "cells": out_cells,
    }


def _target_height(result: dict, target: dict) -> float | None:
    if "height_m" in target:
        return target["height_m"]
    plan = result.get("plan")
    return plan["target_height_m"] if plan else None


def _target_range(result: dict, target: dict) -> float | None:
    """The landing point of the requested flight at the planned arm speed (R + v·T with step 2's drag allowance),
    the paper's 'predicted range'; plans from before ``target_landing_m`` existed give their predicted landing."""
    plan = result.get("plan")
    if not plan:
        return None
    return plan.get("target_landing_m", plan["predicted_range_m"])


# The paper's Table II cell (Sec. IV-C): the bar at 50 cm, buckets at 115 and 135 cm. Its counts are printed beside
# a cell only when the campaign names paper_table table2 AND the cell's geometry is this one (within half a centimetre,
# well under the 18 cm opening), so a campaign on another bar or other buckets never shows the paper's numbers.
PAPER_TABLE2_BAR_M = 0.50
PAPER_TABLE2_BUCKETS_M = (1.15, 1.35)
_GEOMETRY_TOL_M = 0.005


def cell_geometry(profile) -> dict:
    """What the paper match needs from a cell profile: the bar's height and each bucket's range [m]."""
    cell = profile.cell
    return {"bar_height_m": float(cell.bar.height), "buckets": {b.name: float(b.range) for b in cell.buckets}}


def _paper_bucket_column(geometry: dict | None, bucket: str) -> int | None:
    """Which of the paper's two bucket columns (0: 115 cm, 1: 135 cm) this bucket is, or None when the cell is not
    the paper's (another bar height, a bucket elsewhere, or no geometry known)."""
    if not geometry or abs(geometry.get("bar_height_m", -1.0) - PAPER_TABLE2_BAR_M) > _GEOMETRY_TOL_M:
        return None
    r = (geometry.get("buckets") or {}).get(bucket)
    if r is None:
        return None
    for i, paper_r in enumerate(PAPER_TABLE2_BUCKETS_M):
        if abs(r - paper_r) <= _GEOMETRY_TOL_M:
            return i
    return None


def failures(cell: dict) -> dict[str, int]:
    """A cell's outcomes other than a hit, by name (``in_bucket2``: landed in the other bucket)."""
    return {k: v for k, v in cell["outcomes"].items() if k != "in_bucket"}


def table2_rows(report: dict, geometry: dict | None = None, paper: bool = True) -> list[dict]:
    """Table II layout, one row per (object, bucket) cell: successes of trials with the Wilson 95 % interval, the
    paper's count (only for the paper's own cell, see :func:`_paper_bucket_column`) and the failures by outcome."""
    rows = []
    for c in report["cells"]:
        b = c["target"].get("bucket")
        if b is None:
            continue
        lo, hi = c["success_ci95"]
        col = _paper_bucket_column(geometry, b) if paper else None
        counts = PAPER_TABLE2.get(c["object"])
        rows.append({
            "object": c["object"], "bucket": b, "successes": c["successes"], "trials": c["trials"],
            "ci95_low": round(lo, 3), "ci95_high": round(hi, 3),
            "paper_successes": counts[col] if counts and col is not None else None,
            "paper_trials": 10 if counts and col is not None else None,
            "failures": failures(c),
        })
    return rows


def _paper_table1_row(i: int, target: dict) -> tuple | None:
    """The paper's Table I row i when cell i asks for the same flight (height, range, arm speed), else None."""
    if i >= len(PAPER_TABLE1) or "height_m" not in target:
        return None
    v, h, _, _ = PAPER_TABLE1[i]
    same = (abs(target["height_m"] - h) < 1e-6 and abs(target["range_m"] - h) < 1e-6
            and abs(target["arm_speed_mps"] - v) < 1e-6)
    return PAPER_TABLE1[i] if same else None


def table1_rows(report: dict, paper: bool = True) -> list[dict]:
    """Table I layout, one row per cell: apex and landing errors (MAE, cm) beside the paper's for the same row."""
    rows = []
    for i, c in enumerate(report["cells"]):
        p = _paper_table1_row(i, c["target"]) if paper else None
        rows.append({
            "row": i + 1, "object": c["object"], "target": short_target(c["target"]), "successes": c["successes"],
            "trials": c["trials"],
            "height_mae_cm": None if c["height_mae_m"] is None else round(100 * c["height_mae_m"], 1),
            "range_mae_cm": None if c["range_mae_m"] is None else round(100 * c["range_mae_m"], 1),
            "paper_height_mae_cm": p[2] if p else None,
            "paper_range_mae_cm": p[3] if p else None,
            "outcomes": dict(c["outcomes"]),
        })
    return rows


def short_target(target: dict) -> str:
    """A cell's target in a few characters: the bucket, 'h30 r30 cm 0.2 m/s' or 'ai 20 af -10 deg 0.5 m/s'."""
    if "bucket" in target:
        return target["bucket"]
    v = target.get("arm_speed_mps", 0.0)
    if "height_m" in target:
        return f"h{100 * target['height_m']:.0f} r{100 * target['range_m']:.0f} cm {v:.1f} m/s"
    return f"ai {target['alpha_i_deg']:.0f} af {target['alpha_f_deg']:.0f} deg {v:.1f} m/s"


def layout(report: dict, paper_table: str | None, geometry: dict | None = None) -> tuple[str, list[dict]]:
    """('table2', rows) when every cell targets a bucket, else ('table1', rows). The paper's numbers fill in only
    when the campaign names that paper table (and, for Table II, the cell is the paper's)."""
    if report["cells"] and all("bucket" in c["target"] for c in report["cells"]):
        return "table2", table2_rows(report, geometry, paper=paper_table == "table2")
    return "table1", table1_rows(report, paper=paper_table == "table1")


def totals(kind: str, rows: list[dict]) -> dict:
    """Hits over trials for the whole campaign, and the paper's over the cells it has (Table II layout)."""
    out = {"successes": sum(r["successes"] for r in rows), "trials": sum(r["trials"] for r in rows)}
    paper = [r for r in rows if r.get("paper_successes") is not None]
    if kind == "table2" and paper:
        out.update(paper_successes=sum(r["paper_successes"] for r in paper),
                   paper_trials=sum(r["paper_trials"] for r in paper), paper_cells=len(paper), cells=len(rows))
    return out


def _counts_text(counts: dict[str, int], sep: str = ", ") -> str:
    return sep.join(f"{k} {v}" for k, v in counts.items()) or "-"


def csv_columns(kind: str) -> list[str]:
    """The CSV header of each layout (one row per cell)."""
    if kind == "table2":
        return ["object", "bucket", "successes", "trials", "ci95_low", "ci95_high", "paper_successes",
                "paper_trials", "failures"]
    return ["row", "object", "target", "successes", "trials", "height_mae_cm", "range_mae_cm",
            "paper_height_mae_cm", "paper_range_mae_cm", "outcomes"]


def render(report: dict, fmt: str, paper_table: str | None, geometry: dict | None = None) -> str:
    """The report as a document: ``json`` (the report object), ``csv`` (one row per cell, numbers in their own
    columns, outcome counts as ``name n; name n``) or ``markdown`` (the console table's layout on one line a row)."""
    if fmt == "json":
        return json.dumps(report, indent=2)
    kind, rows = layout(report, paper_table, geometry)
    if fmt == "csv":
        buf = io.StringIO()
        w = csv.DictWriter(buf, fieldnames=csv_columns(kind), lineterminator="\n")
        w.writeheader()
        for r in rows:
            flat = dict(r)
            key = "failures" if kind == "table2" else "outcomes"
            flat[key] = "; ".join(f"{k} {v}" for k, v in r[key].items())
            w.writerow(flat)
        return buf.getvalue()
    if fmt == "markdown":
        if kind == "table2":
            paper = any(r["paper_successes"] is not None for r in rows)
            cols = ["object", "bucket", "hits (Wilson 95 %)", *(["paper"] if paper else []), "failures"]
            cells = [[r["object"], r["bucket"],
                      f"{r['successes']}/{r['trials']} ({r['ci95_low']:.2f}-{r['ci95_high']:.2f})",
                      *([_ratio(r["paper_successes"], r["paper_trials"])] if paper else []),
                      _counts_text(r["failures"])] for r in rows]
        else:
            paper = any(r["paper_height_mae_cm"] is not None for r in rows)
            cols = ["row", "object", "target", "n", "apex MAE cm", *(["paper"] if paper else []), "landing MAE cm",
                    *(["paper"] if paper else []), "outcomes"]
            cells = [[str(r["row"]), r["object"], r["target"], str(r["trials"]), _num(r["height_mae_cm"]),
                      *([_num(r["paper_height_mae_cm"])] if paper else []), _num(r["range_mae_cm"]),
                      *([_num(r["paper_range_mae_cm"])] if paper else []), _counts_text(r["outcomes"])]
                     for r in rows]
        lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
        lines += ["| " + " | ".join(row) + " |" for row in cells]
        if kind == "table2":
            lines += ["", total_line(totals(kind, rows))]
        return "\n".join(lines) + "\n"
    raise ValueError(fmt)


def _num(v) -> str:
    return "" if v is None else f"{v:.1f}"


def _ratio(a, b) -> str:
    return "" if a is None else f"{a}/{b}"


def total_line(t: dict) -> str:
    """'total 107/140 in the target bucket (the paper: 120/140 over the same 14 cells)'."""
    line = f"total {t['successes']}/{t['trials']} in the target bucket"
    if t.get("paper_trials"):
        over = "the same" if t["paper_cells"] == t["cells"] else f"{t['paper_cells']} of the"
        line += f" (the paper: {t['paper_successes']}/{t['paper_trials']} over {over} {t['cells']} cells)"
    return line
