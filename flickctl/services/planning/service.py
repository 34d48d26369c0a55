"""The planning service's entry points for a loaded profile: the finger model the profile names (planner step 1),
a plan as a JSON-ready dict, and the (α_i, α_f) a plan commands. The campaigns, the calibration curves and the API
plan through these."""

from __future__ import annotations

import math
import os
from pathlib import Path

from ...domain.profile import LoadedProfile, load_profile
from ...errors import PlanningError, ProfileError
from ...support.provenance import provenance
from .planner import plan_throw, warn_outside_box

#: the planners a plan, a throw or a campaign can name (issue 16)
PLANNERS = ("flickctl", "paper", "model")


def model_path(lp: LoadedProfile) -> Path | None:
    """The profile's finger model file (planner.model, relative to the profile's folder), or None."""
    m = lp.profile.planner.model
    return None if m is None else Path(os.path.normpath(Path(lp.path).parent / m))


def load_model(lp: LoadedProfile, *, required: bool = False):
    """Planner step 1 for this profile: the learned model, checked against the profile's hash."""
    from ...errors import ModelUnavailable
    from ..calibration.model import LearnedFingerModel

    path = model_path(lp)
    if path is None:
        if required:
            raise ModelUnavailable("the profile names no finger model (planner.model); train one with "
                                   "`flickctl calibrate train`", file=str(lp.path), field="planner.model")
        return None
    if not path.exists():
        if required:
            raise ModelUnavailable("model file not found; train it with `flickctl calibrate train`", file=str(path))
        return None
    return LearnedFingerModel.load(path, profile=lp.profile, profile_file=str(lp.path))


def make_plan(profile: str | os.PathLike | LoadedProfile | None, object_name: str, *, bucket: str | None = None,
              height: float | None = None, range_: float | None = None, arm_speed: float | None = None,
              model=None, require_model: bool = False, drag: bool = True, planner: str = "flickctl",
              store=None, adapt: bool = True, residual=None, models=None) -> dict:
    """Plan a throw and return it as a JSON-ready dict. ``planner``: ``flickctl`` (the default: the command with
    the highest odds, :func:`.odds.plan_odds`), ``paper`` (the paper's two steps, :func:`.paper.plan_paper`) or
    ``model`` (the calibrated look-up cascade, :func:`.planner.plan_throw`). ``store``: a trial store's path whose
    campaign trials of this finger model feed the flickctl planner's scoop model (:func:`.odds.odds_models`; the
    CLI's plan and throw pass the store batch writes); None reads only the scoop map.

    ``adapt`` (issue 17): a bucket plan of the flickctl planner plans on the forward model corrected by the object's
    learned residuals (``residual``, an ``adapt.ResidualState``, else the store's); False plans on the model as it
    is. Either way the plan records, under ``adapt``, the uncorrected prediction its trial's landing is measured
    against and the correction it used. ``models``: the (tumble, scoop) models to plan with instead of reading them
    (a campaign plans every trial with the ones it started with)."""
    lp = profile if isinstance(profile, LoadedProfile) else load_profile(profile)
    adapted = None
    if bucket is not None and (range_ is not None and height is None):
        raise PlanningError("with --bucket, --range needs --height too")
    if planner not in PLANNERS:
        raise PlanningError(f"unknown planner {planner!r}; use one of {', '.join(PLANNERS)}", field="--planner")
    if model is None:
        model = load_model(lp, required=require_model)
    try:
        if planner == "paper":
            from .paper import plan_paper

            plan = plan_paper(lp.profile, object_name, model=model, bucket=bucket, height=height, range_=range_,
                              arm_speed=arm_speed)
            warn_outside_box(plan, model)
        elif planner == "flickctl" and model is not None and drag:  # --no-drag: the cascade without its drag term
            from .odds import launch_offsets, odds_models, plan_odds

            tumble, scoop = odds_models(lp, model=model, store=store) if models is None else models
            launch = launch_offsets(lp)
            on_bucket = bucket is not None and height is None and range_ is None and model.flights is not None
            state = None
            if adapt and on_bucket:
                from .adapt import load_state

                state = residual if residual is not None else load_state(store, lp, object_name, model, launch)
            plan = plan_odds(lp.profile, object_name, bucket=bucket, height=height, range_=range_,
                             arm_speed=arm_speed, model=model, tumble=tumble, scoop=scoop, launch=launch,
                             correction=None if state is None else state.correction())
            warn_outside_box(plan, model)
            if on_bucket:
                adapted = _adapt_record(lp, object_name, bucket, model, tumble, launch, plan, adapt, state)
        else:
            plan = plan_throw(lp.profile, object_name, bucket=bucket, height=height, range_=range_,
                              arm_speed=arm_speed, model=model, drag=drag)
    except ProfileError as e:  # an unknown object or bucket: name the profile it is not in
        if e.file is not None:
            raise
        raise ProfileError(e.reason, file=str(lp.path), field=e.field) from None
    out = plan.to_dict()
    if adapted is not None:
        out["adapt"] = adapted
    # predicted_range_m is where the commanded flight lands (R + v·T with the drag allowance), not its stationary
    # range; the same value under the name that says so
    out["predicted_landing_m"] = out["predicted_range_m"]
    out["provenance"] = provenance(profile_hash=_profile_hash(lp.profile), model_hash=plan.finger_model)
    out["profile"] = str(lp.path)
    return out


def _adapt_record(lp, object_name, bucket, model, tumble, launch, plan, adapt: bool, state) -> dict:
    """A bucket plan's ``adapt`` record: whether correction was on, the residual's state it planned with, and the
    uncorrected forward model's landing and apex for its command (what the trial's landing is measured against)."""
    from .adapt import base_prediction

    land, apex = base_prediction(lp.profile, object_name, bucket, model, tumble, launch, plan.alpha_i_deg,
                                 plan.alpha_f_deg, plan.arm_speed_mps)
    rec = {"on": bool(adapt), "base_landing_m": land, "base_apex_m": apex, "cell": lp.profile.name}
    if state is not None:
        corr = state.correction()
        rec.update(trials=len(state.trials), landing_offset_rel=state.landing.mean, landing_sd_rel=state.landing.sd,
                   landing_offset_m=state.landing.mean * land, landing_sd_m=state.landing.sd * land,
                   apex_offset_m=state.apex.mean, apex_sd_m=state.apex.sd, applied=corr is not None)
        if corr is not None:
            plan.notes.append(f"online correction: the landing {100 * corr.landing_rel:+.1f} % further "
                              f"({100 * state.landing.mean * land:+.1f} +- {100 * state.landing.sd * land:.1f} cm "
                              f"here) and the height {100 * corr.apex_mean:+.1f} cm (+- "
                              f"{100 * state.apex.sd:.1f}), learned from {len(state.trials)} trials of "
                              f"{object_name} (flickctl objects)")
    return rec


_HASHES: dict[int, tuple[object, str]] = {}


def _profile_hash(profile) -> str:
    """``profile.content_hash()``, once per profile object: a Profile is frozen, so its hash cannot change, and
    hashing its JSON dump is most of a warm plan's time (0.4 of 0.5 ms)."""
    hit = _HASHES.get(id(profile))
    if hit is not None and hit[0] is profile:
        return hit[1]
    if len(_HASHES) > 64:
        _HASHES.clear()
    h = profile.content_hash()
    _HASHES[id(profile)] = (profile, h)
    return h


def planned_angles(profile: LoadedProfile, plan: dict) -> tuple[float, float]:
    """The (α_i, α_f) [rad] a plan from :func:`make_plan` commands, inside the commandable box."""
    return profile.profile.finger.commandable(math.radians(plan["alpha_i_deg"]), math.radians(plan["alpha_f_deg"]))
