"""Online correction per object (issue 17): a residual model of what the forward model (:mod:`.odds`) gets wrong,
learned from every trial with a known landing, and planned on.

Per (cell, object) two residuals, each a Gaussian posterior (:mod:`flickctl.domain.residual`): the landing's, where
the flight comes down through the target bucket's rim plane (from the flick point) minus where the forward model put
it, as a fraction of the model's landing distance; and the apex's, the flight's highest point minus the model's [m].
The landing's is relative because what a wrong catalog does to a flight grows with it: the carton with 1.5x its drag
coefficient came down 11.7 cm short of bucket 1's 1.15 m and 14.0 cm short of bucket 2's 1.35 m (10 development
seeds each, 28000-: ratio 1.20 against 1.17 of the distances), so an offset learned into bucket 1 carries to bucket 2
as a fraction, not as centimetres (an additive offset left the bucket-2 throws 5 cm short). The planner scales its
mean landing and shifts its height by the posterior means and adds the posterior variances to its spreads
(``Correction``), so P(lands inside) and P(clears the bar) carry the residual's uncertainty; with no trial behind a
residual the plan is the uncorrected one.

The prior: mean 0, sd the calibration flicks' residual spread, i.e. the forward model's own measured systematic
spread: the RMS of the cross-fitted residuals of the local fit (:func:`.odds.fit_residuals`: each flick predicted by
the fit over the other folds; the lab's 440 flicks: range 2.36 % of the flick's range (1.63 cm at their mean 0.66 m),
apex 0.24 cm), with the object's launch offset's uncertainty (:class:`.odds.LaunchOffsets`, over the cell's mean
bucket distance) added to the landing's. At bucket 1 (1.15 m) that is 2.7 cm against the 2.06 cm a throw scatters:
one odd throw moves the plan by about 0.6 of its miss, and four consistent ones by 0.87.

The observations, each against the forward model without correction at the trial's own command (recorded in the
plan as ``adapt.base_landing_m``/``base_apex_m``):
- a point (the plant's or the emulated cell's measured flight; a Tracker fit from ``import-landing``): the landing
  where the measured path (or its fitted parabola) comes down through the rim plane, the apex of the fitted parabola,
  each with the trial-to-trial noise sd (``NOISE_LAND_M``, ``NOISE_APEX_M``: what one throw of the same command
  scatters, not the model's total spread);
- a bound (a real cell's operator entry): ``short`` says the landing lies below the target bucket's near rim, ``long``
  beyond its far rim, a bucket's name that it lies within that bucket's opening; the apex is not observed.
  Bar hits, scoop failures, drops and no-launches say nothing about either residual and are not counted.

Each observation is stored with the trial's id (``TrialStore.residual_observations``), so a re-run or a resume never
counts a trial twice, a measurement imported later replaces the operator's bound, and the posterior is the replay of
the observations in the order they were recorded (:func:`flickctl.domain.residual.replay`). Observations made with
another finger model (its hash) are left out: they are residuals of another forward model.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ...domain.residual import Correction, Gaussian, replay
from .odds import SPREAD, ForwardModel, fit_residuals

#: the landing's trial-to-trial noise [m]: SPREAD['land_m'], where the centre of mass comes down through the rim
#: plane, its sd about its cell's mean over 14 cells x 16 seeds (pooled 2.06 cm; /work/notes/odds3-figures.md)
NOISE_LAND_M = SPREAD["land_m"]
#: the apex's trial-to-trial noise [m]: the same 14 x 16 throws' apex sd about its cell's mean, pooled 0.40 cm (the
#: value measured beside SPREAD['apex_m'] in odds.py; nut27 0.9 cm, the others 0.16-0.32 cm)
NOISE_APEX_M = 0.0040
#: the prior sds where a model has too few calibration flicks for the cross-fitted residuals: the lab model's (440
#: flicks, fit_residuals: RMS range residual 2.36 % of the flick's stationary range, apex 0.24 cm)
FALLBACK_PRIOR_LAND_REL = 0.0236
FALLBACK_PRIOR_APEX_M = 0.0024
#: outcomes whose flight says nothing about where it would have come down
_SILENT = ("hit_bar", "scoop_failed", "dropped", "no_launch", "aborted")


def prior_sds(model, launch_sd: float = 0.0, distance: float = 1.0) -> tuple[float, float]:
    """(landing [fraction of the landing distance], apex [m]) prior sds: the RMS cross-fitted residuals of the model's
    calibration flicks (the range's relative to each flick's stationary range; see the module's docstring), the
    landing's with the object's launch-offset uncertainty ``launch_sd`` [m] over ``distance`` [m] in quadrature."""
    land, apex = FALLBACK_PRIOR_LAND_REL, FALLBACK_PRIOR_APEX_M
    if model is not None and model.flights is not None:
        land, apex = _calibration_spread(model.flights) or (land, apex)
    return math.hypot(land, launch_sd / distance), apex


_CACHE: dict = {}


def _calibration_spread(flights) -> tuple[float, float] | None:
    """(RMS cross-fitted range residual / the flick's stationary range, RMS apex residual [m]) of the calibration
    flicks (:func:`.odds.fit_residuals`), once per flight table; None with too few."""
    key = ("spread", id(flights))
    hit = _CACHE.get(key)
    if hit is not None and hit[0] is flights:
        return hit[1]
    out = None
    table = fit_residuals(flights)
    if table is not None:
        rows = np.asarray(flights.rows, dtype=float)
        rows = rows[np.all(np.isfinite(rows[:, :5]), axis=1)]
        ranges = {tuple(np.round(r[:3], 9)): float(r[4]) for r in rows}
        r = np.asarray(table.rows, dtype=float)
        R = np.array([ranges.get(tuple(np.round(row[:3], 9)), np.nan) for row in r])
        ok = np.isfinite(R) & (R > 0)
        if ok.sum() >= 24:
            out = (float(math.sqrt((r[ok, 4] / R[ok] ** 2).mean())), float(math.sqrt(r[:, 3].mean())))
    _CACHE[key] = (flights, out)
    return out


def mean_distance(profile) -> float:
    """The cell's mean bucket distance [m] (the distance a launch offset's uncertainty is taken relative to)."""
    return float(np.mean([b.range for b in profile.cell.buckets])) if profile.cell.buckets else 1.0


@dataclass
class ResidualState:
    """An object's residuals on one cell: the posteriors, their priors and the trials behind them."""

    cell: str
    object: str
    landing: Gaussian
    apex: Gaussian
    prior_landing: Gaussian
    prior_apex: Gaussian
    trials: list[tuple[str, int]] = field(default_factory=list)
    points: int = 0
    bounds: int = 0
    apex_trials: int = 0

    def correction(self) -> Correction | None:
        """The planner's correction; None without a trial behind it (the plan is the uncorrected one)."""
        if not self.trials:
            return None
        # rounded so that the plan cache sees one key per state (1e-5 of the distance: 0.01 mm at 1 m; 0.1 mm; the
        # variances to 1e-9)
        return Correction(landing_rel=round(self.landing.mean, 5), landing_var=round(self.landing.var, 9),
                          apex_mean=round(self.apex.mean, 4) if self.apex_trials else 0.0,
                          apex_var=round(self.apex.var, 9) if self.apex_trials else 0.0)

    def as_dict(self, buckets=()) -> dict:
        """JSON-ready; ``buckets`` (the cell's): the landing's offset and sd in metres at each bucket's distance."""
        return {"cell": self.cell, "object": self.object, "trials": len(self.trials), "points": self.points,
                "bounds": self.bounds, "landing_offset": self.landing.mean, "landing_sd": self.landing.sd,
                "landing_prior_sd": self.prior_landing.sd,
                "at_buckets": {b.name: {"offset_m": self.landing.mean * b.range, "sd_m": self.landing.sd * b.range}
                               for b in buckets},
                "apex_offset_m": self.apex.mean, "apex_sd_m": self.apex.sd, "apex_prior_sd_m": self.prior_apex.sd,
                "apex_trials": self.apex_trials, "trial_ids": [f"{c}:{i}" for c, i in self.trials]}


def cell_name(lp) -> str:
    """The cell a residual belongs to: the profile's ``name`` (its calibration folder)."""
    return lp.profile.name


def state_from(cell: str, obj: str, observations: list[dict], model, launch_sd: float = 0.0,
               distance: float = 1.0) -> ResidualState:
    """The posterior after ``observations`` (store rows, oldest first) of this finger model. A landing observation
    [m] counts as a fraction of its ``scale_m`` (the model's landing distance for that trial), with the noise
    ``NOISE_LAND_M`` over the same distance."""
    s_land, s_apex = prior_sds(model, launch_sd, distance)
    p_land, p_apex = Gaussian(0.0, s_land ** 2), Gaussian(0.0, s_apex ** 2)
    mh = None if model is None else model.hash
    use = [{**o, "observation": decode(o["observation"])} for o in observations if o.get("model_hash") == mh]
    land = p_land
    for o in use:
        ob = o["observation"]
        if ob.get("landing") and ob.get("scale_m"):
            sc = float(ob["scale_m"])
            land = land.update(NOISE_LAND_M / sc, ob["landing"][0] / sc, ob["landing"][1] / sc)
    apex_obs = [tuple(o["observation"]["apex"]) for o in use if o["observation"].get("apex")]
    apex = replay(p_apex, apex_obs, NOISE_APEX_M)
    return ResidualState(cell, obj, land, apex, p_land, p_apex,
                         trials=[(o["campaign_id"], int(o["trial_index"])) for o in use],
                         points=sum(o["observation"].get("kind") == "point" for o in use),
                         bounds=sum(o["observation"].get("kind") == "bound" for o in use),
                         apex_trials=len(apex_obs))


def object_state(lp, obj: str, observations: list[dict], model, launch) -> ResidualState:
    """An object's residuals on the profile's cell after ``observations`` (its store rows, oldest first: see
    :func:`state_from`), the landing's prior widened by the object's launch-offset uncertainty in ``launch`` (the
    cell's :class:`.odds.LaunchOffsets`; None or an object without an offset: none) over the cell's mean bucket
    distance. The one assembly of a plan's, a campaign trial's and ``flickctl objects``'s state."""
    off = None if launch is None else launch.get(obj)
    return state_from(cell_name(lp), obj, observations, model, 0.0 if off is None else off[1],
                      mean_distance(lp.profile))


def load_state(store, lp, obj: str, model, launch) -> ResidualState:
    """An object's residuals from the store (its path; a missing file or a store without residuals: the prior), as
    :func:`object_state` assembles them."""
    from pathlib import Path

    from ...support.store import open_store

    rows: list[dict] = []
    if store is not None and Path(store).is_file():
        with open_store(store, create=False, readonly=True) as st:
            rows = st.residual_observations(cell_name(lp), obj)
    return object_state(lp, obj, rows, model, launch)


def base_prediction(profile, obj: str, bucket: str, model, tumble, launch, alpha_i_deg: float, alpha_f_deg: float,
                    arm_speed: float) -> tuple[float, float]:
    """(landing through the bucket's rim plane, apex) [m] the forward model predicts for this command without any
    correction: the residuals are measured against these. :meth:`.odds.ForwardModel.base_prediction`, on the path
    the planner's odds are read from; the apex is the path's highest point moved, as the bar's odds move it, by the
    object's own measured bar-height residual (tumble.csv, held within its lowest and highest), so the residual
    learns only what the planner does not know already. Cached per command."""
    key = ("base", model.hash, id(profile), obj, bucket, id(tumble), id(launch), round(alpha_i_deg, 9),
           round(alpha_f_deg, 9), round(float(arm_speed), 9))
    hit = _CACHE.get(key)
    if hit is not None and hit[0] is profile:
        return hit[1]
    fm = ForwardModel(profile, obj, model.flights, tumble=tumble, scoop=None, launch=launch).for_bucket(bucket)
    land, apex = fm.base_prediction(np.array([alpha_i_deg]), np.array([alpha_f_deg]), np.array([float(arm_speed)]))
    out = float(land[0]), float(apex[0])
    if len(_CACHE) > 4096:
        _CACHE.clear()
    _CACHE[key] = (profile, out)
    return out


def measured_landing(result: dict, rim: float) -> float | None:
    """Where a measured flight came down through the rim plane z = ``rim`` [m]: on its stored path (the samples
    after the apex, linearly; a path that ends above the rim, as a landing on a bucket's floor cut short by the
    stored sampling, extended along its last segment), else on its fitted parabola; None without either."""
    path = result.get("path") or []
    if len(path) >= 3:
        a = np.asarray(path, dtype=float)
        x, z = a[:, 1], a[:, 3]
        j = int(np.argmax(z))
        if j < len(z) - 1:
            below = np.flatnonzero(z[j:] < rim)
            if len(below):
                k = j + int(below[0])
                f = (z[k - 1] - rim) / (z[k - 1] - z[k])
                return float(x[k - 1] + f * (x[k] - x[k - 1]))
            dz = z[-1] - z[-2]
            if dz < 0 and z[-1] - rim < 0.15:  # still falling, within 15 cm of the rim: its last slope carries it
                return float(x[-1] + (rim - z[-1]) / dz * (x[-1] - x[-2]))
    par = result.get("parabola")
    if isinstance(par, dict) and all(k in par for k in ("a", "b", "c")) and par["a"] < 0:
        a_, b_, c_ = par["a"], par["b"], par["c"] - rim
        disc = b_ * b_ - 4 * a_ * c_
        if disc >= 0:
            return float((-b_ - math.sqrt(disc)) / (2 * a_))  # the far root of a downward parabola
    return None


def observation(profile, result: dict, *, measured: bool) -> dict | None:
    """What one trial says about its object's residuals, against its plan's uncorrected prediction
    (``plan.adapt``): ``{"kind": "point"|"bound", "landing": [lo, hi] | None, "apex": [lo, hi] | None, "scale_m",
    "outcome"}`` ([m]; a point has lo == hi; ``scale_m`` the model's landing distance the landing's residual is a
    fraction of), or None when it says nothing. ``measured``: the flight was measured
    (plant, emulated cell, Tracker): a point; else (an operator's entry on a real cell) a bound from the outcome."""
    plan = result.get("plan") or {}
    base = plan.get("adapt") or {}
    bl, ba, bucket = base.get("base_landing_m"), base.get("base_apex_m"), plan.get("bucket")
    outcome = result.get("outcome")
    if bl is None or bucket is None or outcome is None or outcome in _SILENT:
        return None
    b = profile.cell.bucket(bucket)
    if measured:
        x = measured_landing(result, b.rim_height)
        apex = result.get("max_height_m")
        if x is None:
            return None
        return {"kind": "point", "outcome": outcome, "landing": [x - bl, x - bl], "scale_m": bl,
                "apex": None if apex is None or ba is None else [apex - ba, apex - ba]}
    half = b.opening_diameter / 2
    if outcome == "short":
        lo, hi = -math.inf, b.range - half
    elif outcome == "long":
        lo, hi = b.range + half, math.inf
    elif outcome == "in_bucket":
        into = profile.cell.bucket(result.get("bucket") or bucket)
        lo, hi = into.range - into.opening_diameter / 2, into.range + into.opening_diameter / 2
    else:
        return None
    return {"kind": "bound", "outcome": outcome, "landing": [lo - bl, hi - bl], "apex": None, "scale_m": bl}


def residual_row(lp, obj: str, result: dict, model_hash: str | None, *, measured: bool) -> dict | None:
    """The store row a finished trial of ``obj`` adds to its cell's residuals (None when its result says nothing):
    what a campaign records after each trial and import-landing records in its place."""
    obs = observation(lp.profile, result, measured=measured)
    if obs is None:
        return None
    return {"cell": cell_name(lp), "object": obj, "model_hash": model_hash, "observation": encode(obs)}


def _finite(v):
    """JSON has no infinity: an open end of a bound is stored as None."""
    return [None if not math.isfinite(e) else e for e in v]


def encode(obs: dict) -> dict:
    return {**obs, "landing": None if obs.get("landing") is None else _finite(obs["landing"]),
            "apex": None if obs.get("apex") is None else _finite(obs["apex"])}


def decode(obs: dict) -> dict:
    def ends(v):
        return None if v is None else [-math.inf if v[0] is None else v[0], math.inf if v[1] is None else v[1]]

    return {**obs, "landing": ends(obs.get("landing")), "apex": ends(obs.get("apex"))}


def _objects_context(profile, store):
    from ...domain.profile import LoadedProfile, load_profile
    from ...support.store import default_store_path
    from .service import load_model

    lp = profile if isinstance(profile, LoadedProfile) else load_profile(profile)
    return lp, load_model(lp), store if store is not None else default_store_path()


def list_objects(profile=None, store=None) -> list[dict]:
    """Every catalog object's residuals on the profile's cell (``flickctl objects``): landing and apex offsets with
    their posterior sd, the prior sd, and the trials behind them (their ids, ``campaign:index``). A store that does
    not exist yet holds none: every object at its prior."""
    from .odds import launch_offsets

    lp, model, path = _objects_context(profile, store)
    launch = launch_offsets(lp) if model is not None else None
    return [load_state(path, lp, name, model, launch).as_dict(lp.profile.cell.buckets) for name in lp.profile.objects]


def reset_object(obj: str, profile=None, store=None) -> dict:
    """Forget one object's residuals on the profile's cell (``flickctl objects reset``): {cell, object, dropped}.
    An object not in the catalog is refused (FlickctlError naming it)."""
    from pathlib import Path

    from ...errors import FlickctlError
    from ...support.store import open_store

    lp, _, path = _objects_context(profile, store)
    if obj not in lp.profile.objects:
        raise FlickctlError(f"unknown object {obj!r}; the catalog has {', '.join(sorted(lp.profile.objects))}",
                            file=str(lp.path), field="OBJECT")
    dropped = 0
    if Path(path).is_file():
        with open_store(path, create=False) as st:
            dropped = st.reset_residuals(cell_name(lp), obj)
    return {"cell": cell_name(lp), "object": obj, "dropped": dropped}
