"""The paper's Table I and Table II, read from the package's one copy (``flickctl/data/paper/*.csv``)."""

from __future__ import annotations

import csv
import functools
from decimal import Decimal
from pathlib import Path

DATA = Path(__file__).resolve().parent.parent / "data" / "paper"


def _rows(name: str) -> list[dict[str, str]]:
    with open(DATA / name, newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


@functools.cache
def table1() -> tuple[tuple[float, float, float, float, float, float], ...]:
    """Table I's rows: (arm speed [m/s], target height = stationary range [m], flight time [s], predicted landing
    [m], height MAE [cm], range MAE [cm])."""
    def metres(cm: str) -> float:  # the printed decimal in metres, without a binary rounding step between
        return float(Decimal(cm) / 100)

    return tuple((float(r["arm_speed_mps"]), metres(r["predicted_height_cm"]), float(r["flight_duration_s"]),
                  metres(r["predicted_range_cm"]), float(r["height_mae_cm"]), float(r["range_mae_cm"]))
                 for r in _rows("table1.csv"))


@functools.cache
def table2() -> dict[str, tuple[int, int]]:
    """Table II: catalog object -> (bucket1 successes, bucket2 successes), each out of 10 trials."""
    out = {}
    for r in _rows("table2.csv"):
        if (r["bucket1_trials"], r["bucket2_trials"]) != ("10", "10"):
            raise ValueError(f"{DATA / 'table2.csv'}: {r['catalog_object']} was not thrown 10 times per bucket")
        out[r["catalog_object"]] = (int(r["bucket1_success"]), int(r["bucket2_success"]))
    return out
