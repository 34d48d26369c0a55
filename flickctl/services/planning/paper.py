"""``planner: paper``: the paper's two-step method (Sec. IV-C) and nothing else, the baseline of issue 16.

Step 1 asks the learned map f: (m, a, b, c) -> (α_i, α_f) of Eq. (2) for the target parabola whose apex H clears the
bar (the bar's height plus the profile's ``planner.bar_clearance_margin``) and whose range equals its height
("We set the target range equal to the target height", Sec. IV-C): the symmetric parabola z = a·x² + b·x + c with
a = −4H/R², b = 4H/R, c = 0 (Sec. III-A's form, launched and landing at table height). Step 2 takes that parabola's
flight time T = 2·sqrt(2H/g) (the flight durations of Table I: 0.495, 0.571, 0.639 s for H = 30, 40, 50 cm) and sets
the arm speed v_arm = (bucket − R)/T (Sec. IV-B: "0.495 s × 0.2 m/s = 9.9 cm"), so the landing coincides with the
bucket's centre. There is no check against the calibration flicks, no drag term, no bar-clearance search and no
fallback; the only refusals are the cell's physical limits (a commanded angle outside the commandable box is clipped
into it, as the cell does to any command, and said so; an arm speed beyond ``arm.max_speed`` or backwards is refused).
For an explicit (height, range[, arm speed]) target, step 1 is the same and the arm speed is the one given.
"""

from __future__ import annotations

import math

from ...domain import ballistics
from ...errors import PlanningError
from .planner import Plan, check_envelope, check_reach


def paper_target(profile, height: float | None = None) -> tuple[float, float]:
    """The paper's target: apex H (bar + margin unless given) and range R = H."""
    h = height if height is not None else profile.cell.bar.height + profile.planner.bar_clearance_margin
    return h, h


def paper_arm_speed(bucket_range: float, h: float, r: float) -> tuple[float, float]:
    """Step 2: (v_arm, T) with T = 2·sqrt(2H/g) and v_arm = (bucket − R)/T."""
    t = ballistics.flight_time(h)
    return (bucket_range - r) / t, t


def plan_paper(profile, object_name: str, *, model, bucket: str | None = None, height: float | None = None,
               range_: float | None = None, arm_speed: float | None = None) -> Plan:
    """The paper's plan (see the module's docstring)."""
    check_envelope(profile, object_name)
    obj = profile.object(object_name)
    if model is None:
        raise PlanningError("planner 'paper' needs the learned finger model (planner.model): its step 1 is the model")
    b = None
    if bucket is not None:
        if arm_speed is not None:
            raise PlanningError("--arm-speed is computed for a bucket target; give it only with --height/--range")
        b = profile.cell.bucket(bucket)
        h, r = paper_target(profile, height)
        if range_ is not None:
            r = range_
    else:
        if height is None or range_ is None:
            raise PlanningError("give --bucket, or both --height and --range")
        h, r = height, range_
    check_reach(profile, model, h, r, height_field="--height" if height is not None or b is None
                else "cell.bar.height + planner.bar_clearance_margin", range_field="--range")
    parabola = ballistics.parabola_from_height_range(h, r, 0.0)
    ai, af = model.predict(obj.mass, parabola)
    notes = ["planner 'paper': the paper's two steps (Sec. IV-C), no calibration check, drag term or fallback"]
    ai_c, af_c = profile.finger.commandable(ai, af)
    if (ai_c, af_c) != (ai, af):
        notes.append(f"the model asks for alpha_i {math.degrees(ai):.1f} deg, alpha_f {math.degrees(af):.1f} deg, "
                     "outside the commandable ranges: clipped into them")
    if b is not None:
        v, t = paper_arm_speed(b.range, h, r)
        if v < 0:
            raise PlanningError(f"bucket {b.name!r} at {b.range:.3f} m is nearer than the target range {r:.3f} m; it "
                                f"would need the arm to move backwards at {-v:.3f} m/s")
        if v > profile.arm.max_speed:
            raise PlanningError(f"bucket {b.name!r} at {b.range:.3f} m needs an arm speed of {v:.3f} m/s (flight "
                                f"{t:.3f} s); the arm's limit is {profile.arm.max_speed:.3f} m/s (arm.max_speed)")
    else:
        v = 0.0 if arm_speed is None else arm_speed
        t = ballistics.flight_time(h)
        if abs(v) > profile.arm.max_speed:
            raise PlanningError(f"arm speed {v:.3f} m/s exceeds the arm's limit {profile.arm.max_speed:.3f} m/s "
                                "(arm.max_speed)")
    path = ballistics.planned_flight(h, r, 0.0, v, 0.0)
    bar = profile.cell.bar
    clearance = ballistics.bar_clearance(path, bar.x, bar.height, bar.thickness, obj.half_size)
    return Plan(
        object=object_name, mass_kg=obj.mass, bucket=None if b is None else b.name, target_height_m=h,
        stationary_range_m=r, flight_time_s=t, arm_speed_mps=v, predicted_height_m=h,
        predicted_range_m=r + v * t,
        bar_clearance_m=None if math.isinf(clearance) else clearance,
        enters_bucket=(clearance >= 0 and ballistics.enters_bucket(path, b.range, b.opening_diameter, b.rim_height)
                       if b is not None else None),
        parabola=parabola.as_dict(), alpha_i_deg=math.degrees(ai_c), alpha_f_deg=math.degrees(af_c),
        finger_model=model.hash, notes=notes, drag_k_per_m=0.0, launch_c_m=0.0, target_range_m=r,
        target_landing_m=r + v * t, approach_speed_mps=profile.arm.approach_speed, planner="paper",
    )
