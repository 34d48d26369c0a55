"""Flick datasets (CSV): one row per flick, failed flicks kept and flagged; columns found by name, never position."""

from __future__ import annotations

import csv
import hashlib
import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ...errors import FlickctlError

COLUMNS = ["sample", "object", "mass_kg", "alpha_i_deg", "alpha_f_deg", "a", "b", "c", "max_height_m", "range_m",
           "flight_time_s", "fit_rmse_m", "drag_k_per_m", "outcome", "seed", "source", "protocol"]
# protocol: how the sample's object came onto the finger, "placed" (the paper's Sec. III-A) or "scooped"
# (flickctl.services.calibration.collect); empty for rows measured elsewhere (Tracker imports)
REQUIRED = ["mass_kg", "alpha_i_deg", "alpha_f_deg", "a", "b", "c", "max_height_m", "range_m", "outcome"]
FLEW = ("short", "long", "in_bucket", "measured")  # outcomes with a usable free flight ("measured": Tracker)


class DatasetError(FlickctlError):
    """A dataset that cannot be read or used."""


def read_rows(path: str | Path) -> list[dict]:
    p = Path(path)
    if not p.exists():
        raise DatasetError("file not found", file=str(p))
    with open(p, newline="") as fh:
        reader = csv.DictReader(fh)
        missing = [c for c in REQUIRED if c not in (reader.fieldnames or [])]
        if missing:
            raise DatasetError(f"missing column(s) {', '.join(missing)}", file=str(p), field="header")
        return list(reader)


def append_row(path: str | Path, row: dict) -> None:
    """Append one row (writing the header first for a new file), flushed to disk at once."""
    p = Path(path)
    new = not p.exists() or p.stat().st_size == 0
    fields = COLUMNS
    if not new:  # a file started with another column set (an older flickctl): keep its header, so rows line up
        with open(p, newline="") as fh:
            header = next(csv.reader(fh), None)
        if header:
            missing = [c for c in REQUIRED if c not in header]
            if missing:
                raise DatasetError(f"cannot append: the file lacks column(s) {', '.join(missing)}", file=str(p),
                                   field="header")
            fields = header
    with open(p, "a", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=fields, extrasaction="ignore")
        if new:
            w.writeheader()
        w.writerow(row)
        fh.flush()


def file_hash(path: str | Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def flick_basis(path: str | Path) -> dict:
    """What a dataset's usable flicks were taken with, for the finger model's flick key: the objects (catalog
    names), whether any flick is simulated (``source`` sim:...; then the plant's settings count) and whether any was
    scooped onto the finger (then the arm's approach counts). A row without a ``protocol`` column is scooped when
    simulated (the only protocol of older files) and placed when measured (the paper's Sec. III-A protocol)."""
    rows = [r for r in read_rows(path) if r.get("outcome") in FLEW]
    sim = [str(r.get("source") or "").startswith("sim:") for r in rows]
    protocols = {(r.get("protocol") or ("scooped" if s else "placed")) for r, s in zip(rows, sim, strict=True)}
    return {"objects": sorted({str(r.get("object") or "") for r in rows} - {""}), "simulated": any(sim),
            "scooped": "scooped" in protocols}


@dataclass(frozen=True)
class FlightData:
    """The usable flights of a dataset as arrays (SI, angles in radians)."""

    mass: np.ndarray
    a: np.ndarray
    b: np.ndarray
    c: np.ndarray
    alpha_i: np.ndarray
    alpha_f: np.ndarray
    height: np.ndarray
    range: np.ndarray
    drag_k: np.ndarray | None = None  # effective drag per flight [1/m]; NaN where a row lacks it (optional column)
    objects: np.ndarray | None = None  # the object of each flight (catalog name)

    def __len__(self) -> int:
        return len(self.mass)

    def inputs(self) -> np.ndarray:
        return np.column_stack([self.mass, self.a, self.b, self.c])

    def targets(self) -> np.ndarray:
        return np.column_stack([self.alpha_i, self.alpha_f])

    def subset(self, idx) -> FlightData:
        return replace(self, **{f: getattr(self, f)[idx] for f in self.__dataclass_fields__
                                if getattr(self, f) is not None})


#: flights a dataset needs for a model of its own; a fine-tune from another model (``--init``) needs only
#: ``MIN_FLIGHTS_INIT`` (the network keeps two to train on and one to validate)
MIN_FLIGHTS = 10
MIN_FLIGHTS_INIT = 3


def load_flights(path: str | Path, *, min_flights: int = MIN_FLIGHTS) -> FlightData:
    """The flights of a dataset, validated: every used value finite, at least ``min_flights`` flights."""
    rows = read_rows(path)

    def order(i_r):  # collected rows by sample number (parallel workers append them as they finish), others after
        i, r = i_r
        try:
            return (0, int(r.get("sample") or ""), i)
        except ValueError:
            return (1, 0, i)

    used = [r for _, r in sorted(enumerate(rows), key=order) if r["outcome"] in FLEW]
    names = ("mass_kg", "a", "b", "c", "alpha_i_deg", "alpha_f_deg", "max_height_m", "range_m")
    cols: dict[str, list[float]] = {k: [] for k in names}
    for r in used:
        for k in cols:
            try:
                v = float(r[k])
            except (TypeError, ValueError):
                v = math.nan
            if not math.isfinite(v):
                raise DatasetError(f"row {rows.index(r) + 2}: {k} is {r[k]!r}, not a finite number", file=str(path),
                                   field=k)
            cols[k].append(v)
    drag = []
    for r in used:
        try:
            v = float(r.get("drag_k_per_m") or "nan")
        except ValueError:
            v = math.nan
        drag.append(v if math.isfinite(v) else math.nan)
    if len(used) < min_flights:
        raise DatasetError(f"only {len(used)} usable flights (at least {min_flights} are needed)", file=str(path))
    return FlightData(
        mass=np.array(cols["mass_kg"]), a=np.array(cols["a"]), b=np.array(cols["b"]), c=np.array(cols["c"]),
        alpha_i=np.radians(cols["alpha_i_deg"]), alpha_f=np.radians(cols["alpha_f_deg"]),
        height=np.array(cols["max_height_m"]), range=np.array(cols["range_m"]), drag_k=np.array(drag, dtype=float),
        objects=np.array([str(r.get("object") or "") for r in used], dtype=object),
    )


def flight_table(profile, flights: FlightData) -> np.ndarray:
    """The flights as the planner's look-up table: rows of (m, α_i, α_f, apex, range, c, drag area factor), NaN
    where the factor is unknown (``flickctl.services.calibration.flights.CalibrationFlights``)."""
    return np.column_stack([flights.mass, flights.alpha_i, flights.alpha_f, flights.height, flights.range,
                            flights.c, drag_area_factors(profile, flights)])


def drag_area_factors(profile, flights: FlightData) -> np.ndarray:
    """Each flight's measured drag as a share of its object's face + side area: φ = k·m / (½·ρ·Cd·(face + side)),
    the attitude it flew in (2/π for an object tumbling evenly in the flight plane). NaN where unknown."""
    from ...domain.ballistics import AIR_DENSITY

    out = np.full(len(flights), np.nan)
    if flights.drag_k is None or flights.objects is None:
        return out
    for i, (name, k, m) in enumerate(zip(flights.objects, flights.drag_k, flights.mass, strict=True)):
        o = profile.objects.get(name)
        if o is None or not math.isfinite(k) or o.drag_coefficient <= 0:
            continue
        # ballistics.tumbling_drag's formula with area factor 1, written out in this order: the shipped model stores
        # these factors, and tumbling_drag's order of operations differs in the last bit for 132 of 1,760 lab values,
        # so the shipped model would no longer be what its dataset retrains to (tests/test_flick_key.py)
        out[i] = k * m / (0.5 * AIR_DENSITY * o.drag_coefficient * (o.face_area + o.footprint_length * o.thickness))
    return out
