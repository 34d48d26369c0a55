"""``planner: paper``: the paper's two-step method (Sec. IV-C) and nothing else, the baseline of issue 16.

Step 1 asks the learned map f: (m, a, b, c) -> (α_i, α_f) of Eq. (2) for the target parabola z = a·x² + b·x + c
whose apex H clears the bar (the bar's height plus the profile's ``planner.bar_clearance_margin``) and whose range
equals its height ("We set the target range equal to the target height", Sec. IV-C). Step 2 takes that parabola's
flight time T and sets the arm speed v_arm = (bucket − R)/T (Sec. IV-B: "0.495 s × 0.2 m/s = 9.9 cm"), so the
landing coincides with the bucket's centre. There is no check against the calibration flicks, no drag term, no
bar-clearance search and no fallback; the only refusals are the cell's physical limits (a commanded angle outside the
commandable box is clipped into it, as the cell does to any command, and said so; an arm speed beyond
``arm.max_speed`` or backwards is refused). For an explicit (height, range[, arm speed]) target, step 1 is the same
and the arm speed is the one given.

The frame of the query (c). f is a fit to the flights (a, b, c) as they were recorded, "with respect to the
reference frame shown in Fig. 4c" (Sec. IV-A); its inputs mean nothing outside that frame. c is the flight's height
at x = 0, and it is not the planner's to choose: the finger's geometry sets where the object leaves it. In the paper's
frame c is about 0 (Table I's flight durations are exactly 2·sqrt(2H/g), the time of a flight launched and landing at
one level), so its symmetric target (a = −4H/R², b = 4H/R, c = 0) is a flight the finger does fly. Our frame puts x = 0,
z = 0 at the flick point on the table, where every calibration flight passes 0.007-0.08 m above the origin; there a
query at c = 0 asks f for a flight starting at the table's surface, which no training flight does, and f's answer is
an extrapolation caused by the change of frame, not the paper's method. So the faithful baseline queries f in the
frame it was trained in: c = the training flights' typical height at the flick point (``model.query_c``, the median
c the model file records), with the target's apex H and its landing at x = R on the table; T is that parabola's own
flight time, sqrt(2(H − c)/g) + sqrt(2H/g) (2·sqrt(2H/g) when c = 0, the paper's frame). ``query_c=0.0`` gives the
other reading (the paper's formulas taken literally in our frame); ``bench/planners.py`` reports it as a sensitivity
row, not as the baseline.
"""

from __future__ import annotations

import math

from ...domain import ballistics
from ...errors import PlanningError
from .planner import Plan, check_envelope, check_reach, resolve_target


def paper_target(profile, height: float | None = None) -> tuple[float, float]:
    """The paper's target: apex H (bar + margin unless given) and range R = H."""
    h = height if height is not None else profile.cell.bar.height + profile.planner.bar_clearance_margin
    return h, h


def paper_arm_speed(bucket_range: float, h: float, r: float, c: float = 0.0) -> tuple[float, float]:
    """Step 2: (v_arm, T) with T the target parabola's flight time (2·sqrt(2H/g) at c = 0) and
    v_arm = (bucket − R)/T."""
    t = ballistics.flight_time(h, c=c)
    return (bucket_range - r) / t, t


def plan_paper(profile, object_name: str, *, model, bucket: str | None = None, height: float | None = None,
               range_: float | None = None, arm_speed: float | None = None, query_c: float | None = None) -> Plan:
    """The paper's plan (see the module's docstring). ``query_c``: the c of the target parabola (default: the model's
    ``query_c``, the frame f was trained in; 0.0 is the sensitivity reading)."""
    check_envelope(profile, object_name)
    obj = profile.object(object_name)
    if model is None:
        raise PlanningError("planner 'paper' needs the learned finger model (planner.model): its step 1 is the model")
    b, h, r = resolve_target(profile, bucket, height, range_, arm_speed, paper_target)
    check_reach(profile, model, h, r, height_field="--height" if height is not None or b is None
                else "cell.bar.height + planner.bar_clearance_margin", range_field="--range")
    c = float(model.query_c) if query_c is None else float(query_c)
    parabola = ballistics.parabola_from_height_range(h, r, c)
    ai, af = model.predict(obj.mass, parabola)
    notes = ["planner 'paper': the paper's two steps (Sec. IV-C), no calibration check, drag term or fallback",
             f"step 1 asks f for the target parabola with c {c:.3f} m (" + ("the frame f was trained in)" if query_c
                                                                            is None else "given)")]
    ai_c, af_c = profile.finger.commandable(ai, af)
    if (ai_c, af_c) != (ai, af):
        notes.append(f"the model asks for alpha_i {math.degrees(ai):.1f} deg, alpha_f {math.degrees(af):.1f} deg, "
                     "outside the commandable ranges: clipped into them")
    if b is not None:
        v, t = paper_arm_speed(b.range, h, r, c)
        if v < 0:
            raise PlanningError(f"bucket {b.name!r} at {b.range:.3f} m is nearer than the target range {r:.3f} m; it "
                                f"would need the arm to move backwards at {-v:.3f} m/s")
        if v > profile.arm.max_speed:
            raise PlanningError(f"bucket {b.name!r} at {b.range:.3f} m needs an arm speed of {v:.3f} m/s (flight "
                                f"{t:.3f} s); the arm's limit is {profile.arm.max_speed:.3f} m/s (arm.max_speed)")
    else:
        v = 0.0 if arm_speed is None else arm_speed
        t = ballistics.flight_time(h, c=c)
        if abs(v) > profile.arm.max_speed:
            raise PlanningError(f"arm speed {v:.3f} m/s exceeds the arm's limit {profile.arm.max_speed:.3f} m/s "
                                "(arm.max_speed)")
    path = ballistics.planned_flight(h, r, c, v, 0.0)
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
        finger_model=model.hash, notes=notes, drag_k_per_m=0.0, launch_c_m=c, target_range_m=r,
        target_landing_m=r + v * t, approach_speed_mps=profile.arm.approach_speed, planner="paper",
    )
