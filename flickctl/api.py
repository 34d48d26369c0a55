"""The library API: what the CLI calls, usable from scripts and notebooks. Returns plain data; prints nothing."""

from __future__ import annotations

import math
import os
from pathlib import Path

from .errors import PlanningError
from .kinematics import FiveBarKinematics
from .planner import plan_throw
from .profile import LoadedProfile, load_profile
from .errors import ProfileError
from .provenance import provenance


def make_plan(profile: str | os.PathLike | LoadedProfile | None, object_name: str, *, bucket: str | None = None,
              height: float | None = None, range_: float | None = None, arm_speed: float | None = None) -> dict:
    """Plan a throw (see :func:`flickctl.planner.plan_throw`) and return it as a JSON-ready dict."""
    lp = profile if isinstance(profile, LoadedProfile) else load_profile(profile)
    if bucket is not None and (range_ is not None and height is None):
        raise PlanningError("with --bucket, --range needs --height too")
    try:
        plan = plan_throw(lp.profile, object_name, bucket=bucket, height=height, range_=range_, arm_speed=arm_speed)
    except ProfileError as e:  # an unknown object or bucket: name the profile it is not in
        if e.file is not None:
            raise
        raise ProfileError(e.reason, file=str(lp.path), field=e.field) from None
    out = plan.to_dict()
    out["provenance"] = provenance(profile_hash=lp.hash, model_hash=plan.finger_model)
    out["profile"] = str(lp.path)
    return out


def describe_profile(profile: str | os.PathLike | LoadedProfile | None) -> dict:
    """The validated profile in SI units plus derived quantities (α_s range, TCP heights)."""
    lp = profile if isinstance(profile, LoadedProfile) else load_profile(profile)
    p = lp.profile
    kin = FiveBarKinematics.from_finger(p.finger)
    f = p.finger
    derived = {}
    for name, ai in (("alpha_i_min", f.alpha_i_range[0]), ("alpha_i_max", f.alpha_i_range[1])):
        a_s = kin.alpha_s(ai, f.delta_i, f.delta_s)
        derived[name] = {
            "alpha_i_deg": math.degrees(ai),
            "alpha_s_deg": math.degrees(a_s),
            "tcp_height_m": kin.tcp_height(ai, f.delta_i),
        }
    return {
        "path": str(Path(lp.path)),
        "profile_hash": lp.hash,
        "profile": p.model_dump(mode="json"),
        "derived": derived,
    }
