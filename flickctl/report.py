"""Campaign reports: success per cell with Wilson 95 % intervals (Table II), height/range MAE per row (Table I)."""

from __future__ import annotations

import csv
import io
import json
import math
from collections import Counter

# The paper's numbers (Ahn et al., Tables I and II), to print beside ours.
PAPER_TABLE2 = {  # object -> (bucket1 successes, bucket2 successes) out of 10
    "disc24": (10, 10), "disc35": (10, 10), "thin19": (10, 9), "pcb1": (10, 9), "pcb2": (8, 8), "nut27": (4, 3),
    "carton": (9, 7),
}
PAPER_TABLE1 = [  # (arm speed, height = stationary range, height MAE cm, range MAE cm)
    (0.2, 0.30, 2.2, 3.7), (0.2, 0.40, 1.2, 1.3), (0.2, 0.50, 0.6, 1.9), (0.0, 0.50, 1.4, 0.7), (0.2, 0.50, 0.6, 1.9),
    (0.5, 0.50, 0.3, 5.7), (1.0, 0.50, 0.9, 5.2),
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


def table2_rows(report: dict) -> list[dict]:
    """Table II layout: one row per object, a column pair per bucket, the paper's counts beside ours."""
    by_obj: dict[str, dict] = {}
    for c in report["cells"]:
        b = c["target"].get("bucket")
        if b is None:
            continue
        by_obj.setdefault(c["object"], {})[b] = c
    rows = []
    for obj, buckets in by_obj.items():
        row = {"object": obj}
        for i, b in enumerate(sorted(buckets)):
            c = buckets[b]
            lo, hi = c["success_ci95"]
            row[b] = f"{c['successes']}/{c['trials']} [{lo:.2f}, {hi:.2f}]"
            fails = {k: v for k, v in c["outcomes"].items() if k != "in_bucket"}
            row[f"{b} failures"] = ", ".join(f"{k} {v}" for k, v in fails.items()) or "-"
            paper = PAPER_TABLE2.get(obj)
            row[f"{b} paper"] = f"{paper[i]}/10" if paper and i < 2 else "-"
        rows.append(row)
    return rows


def table1_rows(report: dict) -> list[dict]:
    rows = []
    for i, c in enumerate(report["cells"]):
        t = c["target"]
        paper = PAPER_TABLE1[i] if i < len(PAPER_TABLE1) else None
        rows.append({
            "row": i + 1, "object": c["object"], "target": c["target_label"], "trials": c["trials"],
            "height MAE cm": None if c["height_mae_m"] is None else round(100 * c["height_mae_m"], 1),
            "range MAE cm": None if c["range_mae_m"] is None else round(100 * c["range_mae_m"], 1),
            "paper height MAE cm": paper[2] if paper and "height_m" in t else None,
            "paper range MAE cm": paper[3] if paper and "height_m" in t else None,
            "outcomes": ", ".join(f"{k} {v}" for k, v in c["outcomes"].items()),
        })
    return rows


def rows_for(report: dict, paper_table: str | None) -> list[dict]:
    if paper_table == "table2" or (paper_table is None and all("bucket" in c["target"] for c in report["cells"])):
        return table2_rows(report)
    return table1_rows(report)


def table_cells(rows: list[dict]) -> tuple[list[str], list[list[str]]]:
    """The report table's columns (in first-seen order) and each row's cells as text (blank for None)."""
    cols = list(dict.fromkeys(k for r in rows for k in r))
    return cols, [["" if r.get(c) is None else str(r.get(c)) for c in cols] for r in rows]


def render(report: dict, fmt: str, paper_table: str | None) -> str:
    if fmt == "json":
        return json.dumps(report, indent=2)
    rows = rows_for(report, paper_table)
    cols, cells = table_cells(rows)
    if fmt == "csv":
        buf = io.StringIO()
        w = csv.DictWriter(buf, fieldnames=cols)
        w.writeheader()
        w.writerows(rows)
        return buf.getvalue()
    if fmt == "markdown":
        lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
        lines += ["| " + " | ".join(row) + " |" for row in cells]
        return "\n".join(lines) + "\n"
    raise ValueError(fmt)
