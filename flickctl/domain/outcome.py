"""A throw's outcome from what the plant observed: the flight between release and landing, like the paper's Tracker fit.

Release is the last contact with the finger; landing is the first contact with the table, the bar or a bucket after
it. The object's centre-of-mass path in between is fitted with z = a·x² + b·x + c in the flick frame.

Outcome kinds:
  in_bucket     came down inside a bucket
  short / long  landed on the table (or a bucket's rim from outside) before / beyond the target bucket (or, without a
                target, the nearest bucket)
  hit_bar       the first contact after release was the bar
  scoop_failed  the controller never confirmed a scoop
  dropped       the object was lost before the flick
  no_launch     the flick did not put the object into flight (no usable free flight)
  aborted       the backend stopped the cell (a watchdog or a fault); ``abort_reason`` says why
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

from .ballistics import estimate_drag, fit_parabola
from .profile import Profile

OUTCOMES = ("in_bucket", "short", "long", "hit_bar", "scoop_failed", "dropped", "no_launch", "aborted")
MIN_FLIGHT_SAMPLES = 10


@dataclass
class Outcome:
    outcome: str
    scooped: bool
    bucket: str | None = None  # the bucket it landed in, if any
    target_bucket: str | None = None
    max_height_m: float | None = None
    range_m: float | None = None  # forward root of the fitted parabola (table height), flick frame
    flight_time_s: float | None = None  # release to landing
    landing_x_m: float | None = None
    landing_body: str | None = None
    bar_cleared: bool | None = None
    parabola: dict[str, float] | None = None
    fit_rmse_m: float | None = None
    drag_k_per_m: float | None = None  # effective air drag of the flight, measured from its path
    release_t_s: float | None = None
    landing_t_s: float | None = None
    abort_reason: str | None = None
    path: list[tuple[float, float, float, float]] = field(default_factory=list, repr=False)

    def to_dict(self, with_path: bool = False) -> dict:
        d = asdict(self)
        if not with_path:
            d.pop("path")
        return d


def classify_landing(profile: Profile, landing_body: str, landing_x: float, target_bucket: str | None) -> str:
    """in_bucket / hit_bar / short / long from the first body touched after release and where."""
    buckets = profile.cell.buckets
    if landing_body == "bar":
        return "hit_bar"
    for b in buckets:
        if landing_body == b.name and abs(landing_x - b.range) <= b.opening_diameter / 2:
            return "in_bucket"
    if target_bucket is not None:
        ref = profile.cell.bucket(target_bucket).range
    else:
        ref = min(buckets, key=lambda b: abs(b.range - landing_x)).range
    return "short" if landing_x < ref else "long"


def measure(profile: Profile, final_state: str, flight, target_bucket: str | None = None,
            abort_reason: str | None = None) -> Outcome:
    """Turn the controller's final state and the plant's flight record into an :class:`Outcome`."""
    if final_state == "aborted":
        return Outcome("aborted", scooped=False, target_bucket=target_bucket, abort_reason=abort_reason)
    if final_state == "scoop_failed":
        return Outcome("scoop_failed", scooped=False, target_bucket=target_bucket)
    if final_state == "dropped":
        return Outcome("dropped", scooped=True, target_bucket=target_bucket)
    samples = flight.samples
    if flight.release_t is None or flight.landing_t is None or len(samples) < MIN_FLIGHT_SAMPLES:
        return Outcome("no_launch", scooped=True, target_bucket=target_bucket,
                       release_t_s=flight.release_t, landing_t_s=flight.landing_t)
    a = np.asarray(samples)
    par, rmse = fit_parabola(a[:, 1], a[:, 3])
    landing_x = float(flight.landing_pos[0])
    kind = classify_landing(profile, flight.landing_body, landing_x, target_bucket)
    try:
        rng = par.range
    except ValueError:
        rng = None
    max_z = float(a[:, 3].max())
    if max_z - float(a[0, 3]) < 0.02:  # it slid or rolled off rather than flew
        kind = "no_launch"
    bar = profile.cell.bar
    return Outcome(
        outcome=kind,
        scooped=True,
        bucket=flight.landing_body if kind == "in_bucket" else None,
        target_bucket=target_bucket,
        max_height_m=par.max_height if par.a < 0 else max_z,
        range_m=rng,
        flight_time_s=flight.landing_t - flight.release_t,
        landing_x_m=landing_x,
        landing_body=flight.landing_body,
        bar_cleared=_bar_cleared(a, bar.x, bar.height, flight.landing_body),
        parabola=par.as_dict(),
        fit_rmse_m=rmse,
        drag_k_per_m=estimate_drag(a[:, 0], a[:, 1], a[:, 3]),
        release_t_s=flight.release_t,
        landing_t_s=flight.landing_t,
        path=[(float(t), float(x), float(y), float(z)) for t, x, y, z in samples],
    )


def _bar_cleared(a: np.ndarray, bar_x: float, bar_height: float, landing_body: str) -> bool | None:
    """Whether the path passed over the bar (None when it came down before reaching it)."""
    if landing_body == "bar":
        return False
    x, z = a[:, 1], a[:, 3]
    if x.max() < bar_x:
        return None
    return bool(np.interp(bar_x, x, z) > bar_height) if np.all(np.diff(x) > 0) else bool(
        z[np.argmin(np.abs(x - bar_x))] > bar_height
    )


def operator_choices(profile: Profile) -> list[str]:
    """What an operator may answer for where a real cell's throw landed: a bucket's name, short, long, bar or none."""
    return [*(b.name for b in profile.cell.buckets), "short", "long", "bar", "none"]


def outcome_from_operator(profile: Profile, answer: str, target_bucket: str | None) -> Outcome:
    """The outcome an operator's ``answer`` (one of :func:`operator_choices`) records: in a bucket (landing at its
    range, over the bar), short, long, on the bar, or no launch."""
    if answer in [b.name for b in profile.cell.buckets]:
        b = profile.cell.bucket(answer)
        return Outcome("in_bucket", scooped=True, bucket=answer, target_bucket=target_bucket,
                       landing_x_m=b.range, landing_body=answer, bar_cleared=True)
    if answer not in operator_choices(profile):
        raise ValueError(f"not an operator's answer: {answer!r}")
    kind = {"bar": "hit_bar", "none": "no_launch"}.get(answer, answer)
    return Outcome(kind, scooped=True, target_bucket=target_bucket, bar_cleared=False if kind == "hit_bar" else None)
