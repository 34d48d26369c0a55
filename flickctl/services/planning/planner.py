"""The two-step planner of the paper (Sec. IV-C).

Step 1: the finger parameters (α_i, α_f) come from the learned map f: (m, a, b, c) -> (α_i, α_f) of Eq. (2), for a
target parabola whose apex clears the bar. Step 2: the flight time T of that parabola gives the arm speed that puts
the landing point on the target, v_arm = (target range − R) / T in the paper (``drag=False``); by default the
moving-arm launch's extra drag (``STEP2_DRAG_GAIN``) and the arm's carry during the flick (``ARM_CARRY_S``) are
included.

Step 1 is the ``FingerModel`` protocol (:mod:`flickctl.domain.finger_model`); the planner never invents finger
parameters: without a model it reports them as not available.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

import numpy as np

from ...domain import ballistics
from ...domain.finger_model import FingerModel
from ...domain.profile import BAR_HEIGHT_MAX, RANGE_MAX, Profile
from ...domain.scoop import scoop_precheck
from ...errors import PlanningError


@dataclass
class Plan:
    object: str
    mass_kg: float
    bucket: str | None
    target_height_m: float
    stationary_range_m: float
    flight_time_s: float  # T of the target parabola from the flick point (drag-free; step 2's v_arm·T)
    arm_speed_mps: float
    predicted_height_m: float
    predicted_range_m: float
    bar_clearance_m: float | None
    enters_bucket: bool | None
    parabola: dict[str, float]
    alpha_i_deg: float | None = None
    alpha_f_deg: float | None = None
    finger_model: str | None = None
    notes: list[str] = field(default_factory=list)
    drag_k_per_m: float = 0.0  # the air drag the planned flight includes (k = F / (m·|v|²))
    launch_c_m: float = 0.0  # height of the planned flight at the flick point (x = 0), where it is drawn from
    target_range_m: float | None = None  # the requested stationary range (stationary_range_m is the flight's)
    target_landing_m: float | None = None  # where the requested flight would land at this arm speed (R + v·T, drag)
    arm_carry_s: float = 0.0  # step 2's carry: the planned path starts v·arm_carry_s further (ARM_CARRY_S; 0: paper)
    approach_speed_mps: float | None = None  # the fingertip's speed into the object (the scoop): arm.approach_speed
    planner: str = "model"  # which planner made it: flickctl (the odds), paper (the baseline), model (the cascade)
    p_success: float | None = None  # planner flickctl: P(scoop)·P(clears the bar)·P(lands inside the opening)
    p_scoop: float | None = None
    p_scoop_sd: float | None = None  # the scoop posterior's standard deviation (the search ranks by mean − sd)
    p_clear: float | None = None
    p_land: float | None = None
    landing_sigma_m: float | None = None  # the forward model's spread of the landing point
    candidates: list[dict] = field(default_factory=list)  # planner flickctl: the best commands, best first

    def to_dict(self) -> dict:
        """A JSON-ready copy (the fields hold plain values; lists and dicts are copied one level, which is all they
        nest: ``asdict``'s deep copy was most of a warm flickctl plan's time)."""
        d = {f.name: getattr(self, f.name) for f in fields(self)}
        d["parabola"] = dict(self.parabola)
        d["notes"] = list(self.notes)
        d["candidates"] = [dict(c) for c in self.candidates]
        return d

    @property
    def alpha_i(self) -> float | None:
        return None if self.alpha_i_deg is None else math.radians(self.alpha_i_deg)

    @property
    def alpha_f(self) -> float | None:
        return None if self.alpha_f_deg is None else math.radians(self.alpha_f_deg)


#: for a bucket, an apex error counts this many times a range error when the planner picks among calibrated flicks
#: (the apex clears the bar; the arm speed makes up the range)
BUCKET_APEX_WEIGHT = 4.0


def target_for_bucket(profile: Profile, height: float | None = None) -> tuple[float, float]:
    """Target apex height (bar + margin unless given) and stationary range (from the profile's range rule)."""
    h = height if height is not None else profile.cell.bar.height + profile.planner.bar_clearance_margin
    rule = profile.planner.range_rule
    if rule == "equal_height":
        r = h
    elif rule == "ratio":
        assert profile.planner.range_ratio is not None  # the profile's validator: rule 'ratio' needs range_ratio
        r = h * float(profile.planner.range_ratio)
    else:
        r = float(profile.planner.fixed_range)  # type: ignore[arg-type]
    return h, r


def object_drag(obj, area_factor: float | None = None) -> float:
    """The planner's drag constant k [1/m] for an object: its catalog drag coefficient over ``area_factor`` of its
    face + side area (as the calibration flicks of the command flew; evenly tumbling, 2/π, when unknown)."""
    side = obj.footprint_length * obj.thickness
    phi = 2.0 / math.pi if area_factor is None or not math.isfinite(area_factor) else max(0.0, area_factor)
    return ballistics.tumbling_drag(obj.mass, obj.drag_coefficient, obj.face_area, side, area_factor=phi)


def _drag_for(model: FingerModel, obj, profile: Profile, ai: float | None, af: float | None) -> float:
    """k for the commanded flick: the area factor its calibration flicks showed, applied to this object."""
    phi = None
    if ai is not None and af is not None:
        phi = model.forward_drag(obj.mass, *profile.finger.commandable(ai, af))
    return object_drag(obj, phi)


#: step 2's arm carry [s]: with the arm moving at v the object lands v·ARM_CARRY_S further than the paper's v·T
#: (before drag), each term measured in the lab's plant (disc24/disc35 scooped on the open table, dev seeds 62000-
#: 62700; /work/notes/s9/prior19-figures.md): the flick is triggered at the flick point and the object leaves the
#: blade t_r = 27-44 ms later (the PD swing: 26.7 / 33.7 / 36.5 / 44.2 ms at Table I's rows 1 and 3-7 and at the
#: bucket commands 24.8/-9.3 and 29.5/-10 deg), carried v·t_r further meanwhile (+2.8-6.5 cm at 1 m/s; the arm's speed
#: reaches the object whole, its launch vx +0.995·v), and its flight ends at the body's first touch-down, its centre
#: of mass 1-3 cm up, ΔT = 3-22 ms before the vacuum T the planner counts: t_r − ΔT = 23.4, 23.9, 22.2, 22.0 ms, one
#: delay whatever the command (the flickctl planner's odds.DEFAULT_TAU_S is the same 0.023 s, from the tumble data).
#: The changed cell (blade −15°) has the same t_r (33.6 against 33.7 ms).
ARM_CARRY_S = 0.023
#: step 2's drag change of the moving-arm launch, × the first-order estimate at the calibration flicks' drag: the
#: plant's faster flights lose more. Fitted with the carry above fixed, by least squares on 12 lab points (the arm
#: at 0.2/0.5/1.0 m/s at Table I's three commands and at the bucket plans' 0.87-1.20 m/s; each the landing's change
#: from the arm still on 12 common seeds): 1.25, residuals ≤ 0.38 cm (rms 0.21; the carry alone, best at 13 ms,
#: left 0.55 cm and missed the bucket plans by −0.4..−0.55 cm); the changed cell's 21 points (not fitted): rms 0.46.
STEP2_DRAG_GAIN = 1.25


def _landing(h: float, r: float, c: float, v: float, k: float, carry: float, samples: int = 160) -> np.ndarray:
    """Step 2's planned path (``ballistics.planned_flight``: the stationary flight, v·t and the drag change), started
    v·``carry`` further along: the arm carries the object that far during the flick (``ARM_CARRY_S``)."""
    path = ballistics.planned_flight(h, r, c, v, k, samples=samples)
    if carry and v:
        path[:, 1] += v * carry
    return path


def _arm_speed_for(target: float, h: float, r: float, c: float, t: float, k: float, carry: float = 0.0,
                   iterations: int = 8) -> float:
    """Step 2: the arm speed whose planned flight lands on ``target``. In vacuum v = (target − R) / T, the paper's
    rule (``carry`` 0), or (target − R) / (T + carry); with drag, the faster launch also loses more range, so v is
    corrected until the planned landing (first-order drag, :func:`_landing`) is on the target."""
    v = (target - r) / (t + carry)
    if k <= 0.0:
        return v
    v_prev, miss_prev = None, None
    for _ in range(iterations):  # secant on the landing point, which is nearly linear in v
        miss = target - float(_landing(h, r, c, v, k, carry, samples=80)[-1, 1])
        if abs(miss) < 1e-4:
            break
        slope = t if v_prev is None or miss_prev is None or miss_prev == miss else (miss_prev - miss) / (v - v_prev)
        v_prev, miss_prev = v, miss
        v = v + miss / (slope if slope > 0.2 * t else t)
    return v


#: step 1 keeps the network's answer only when the look-up also puts its apex within this of the target [m]: twice
#: the look-up's apex error (leave-one-out on the 440 lab flicks, 0.15 cm: ``CalibrationFlights``), as ``tol``'s 1 cm
#: is the range's (1.0 cm). The 1 cm on the hypot alone let 0.7-0.8 cm of apex through that the look-up could see
#: (physics from 40 lab flicks, dev seed 200000: Table I row 2 and, before the physics pull, rows 3-7), while the
#: 440-flick models' answers stay inside it (0.16-0.2 cm at Table I's commands), so their plans are unchanged:
#: taking the look-up's nearest command for those too made their Table I apex worse (0.03-0.06 cm at three dev
#: seeds: the scooped, moving-arm throws fly lower than the placed flicks the look-up is made of)
APEX_TOL = 0.003


def _verified_command(model: FingerModel, profile: Profile, mass: float, ai: float, af: float, h: float, r: float,
                      tol: float = 0.01, span_deg: float = 4.0, apex_weight: float = 1.0,
                      apex_tol: float = APEX_TOL) -> tuple[float, float, float, float]:
    """Check the model's answer against the calibration flicks it was trained on: clip it into the commandable box
    and, when the flicks nearest that command land more than ``tol`` from the target (h, r) or their apex more than
    ``apex_tol`` from h, search the box within ``span_deg`` of it (the 0.5° grid of
    ``CalibrationFlights.forward_grid``) for the command whose calibrated flight comes nearest, then the look-up's
    own nearest command from there by Gauss-Newton (:func:`_refine_on_lookup`). "Nearest" counts an apex error
    ``apex_weight`` times a range error: for a bucket the apex is what clears the bar while step 2's arm speed makes
    up the range. Returns (α_i, α_f, miss of the clipped answer, miss of the returned command) [rad, rad, m, m],
    misses in that metric. Without stored flicks: plain clipping."""
    ai_c, af_c = profile.finger.commandable(ai, af)
    flights = model.flights
    f0 = None if flights is None else flights.forward_batch(mass, np.array([ai_c]), np.array([af_c]), cols=(3, 4))
    if f0 is None:
        return ai_c, af_c, math.nan, math.nan
    m0 = float(math.hypot(apex_weight * (f0[0, 0] - h), f0[0, 1] - r))
    # an answer outside the box says the target is outside the calibrated flicks (the plan's note: "commanding the
    # nearest commandable flick"), so its clipped command is searched from, never kept for being within ``tol``: a
    # 40-flick physics model's answer for Table I row 1 (0.30/0.30 m, past the box's corner), 19.96/4.61 deg clipped
    # to 20.00/4.61, was kept at 0.95 cm on its look-up and flew 1.64 cm long (dev seed 400200; the corner 20/5, the
    # look-up's nearest, flies 0.6-0.9 cm long: /work/notes/s12/prior22-figures.md)
    if m0 <= tol and abs(float(f0[0, 0]) - h) <= apex_tol and (ai_c, af_c) == (ai, af):
        return ai_c, af_c, m0, m0
    assert flights is not None  # f0 came from it
    gi, gf, table = flights.forward_grid(mass, profile.finger.alpha_i_range, profile.finger.alpha_f_range)
    span = math.radians(span_deg)
    si = (gi >= ai_c - span - 1e-9) & (gi <= ai_c + span + 1e-9)
    sf = (gf >= af_c - span - 1e-9) & (gf <= af_c + span + 1e-9)
    sub = table[np.ix_(si, sf)]
    m = np.hypot(apex_weight * (sub[..., 0] - h), sub[..., 1] - r)
    i, j = np.unravel_index(int(np.argmin(m)), m.shape)
    best = (ai_c, af_c, m0)
    if m[i, j] < m0 - 1e-4:
        best = (float(gi[si][i]), float(gf[sf][j]), float(m[i, j]))
    # the grid's 0.5° is ~0.5 cm of apex: from its best point, the look-up's own nearest command
    ai_n, af_n, m_n = _refine_on_lookup(flights, profile, mass, best[0], best[1], h, r, apex_weight,
                                        (ai_c, af_c), span)
    if m_n < best[2] - 1e-4:
        best = (ai_n, af_n, m_n)
    return best[0], best[1], m0, best[2]


#: step 1's refinement on the look-up (``_refine_on_lookup``): the finite-difference step [rad] (the look-up's local
#: fits are smooth over a neighbourhood of ~1 unit = 5°; 0.25° is well inside it and above the ~0.01 cm
#: round-off of its answers times the ~1 cm/° slope), the largest move per iteration [rad] and the iterations
REFINE_DELTA = math.radians(0.25)
REFINE_MAX_STEP = math.radians(1.0)
REFINE_ITERATIONS = 4


def _refine_on_lookup(flights, profile: Profile, mass: float, ai: float, af: float, h: float, r: float,
                      apex_weight: float, origin: tuple[float, float], span: float) -> tuple[float, float, float]:
    """Gauss-Newton on the look-up from (α_i, α_f) toward the command whose looked-up (apex, range) is (h, r) in
    the metric of :func:`_verified_command`, kept in the commandable box and within ``span`` of ``origin`` (the
    network's clipped answer); a step is taken only when it lowers the miss. Returns (α_i, α_f, miss) [rad, m]."""
    (lo, hi), (lo_f, hi_f) = profile.finger.alpha_i_range, profile.finger.alpha_f_range
    w = np.array([apex_weight, 1.0])
    target = np.array([h, r])

    def clip(x):
        x = np.clip(x, np.array(origin) - span, np.array(origin) + span)
        return np.array([min(max(x[0], lo), hi), min(max(x[1], lo_f), hi_f)])

    def look(pts):
        out = flights.forward_batch(mass, pts[:, 0], pts[:, 1], cols=(3, 4))
        return None if out is None else w * (out - target)

    x = np.array([ai, af])
    d = REFINE_DELTA
    res = look(x[None, :])
    if res is None or not np.all(np.isfinite(res)):
        return ai, af, math.inf
    miss = float(np.hypot(*res[0]))
    for _ in range(REFINE_ITERATIONS):
        pts = np.array([x + [d, 0.0], x - [d, 0.0], x + [0.0, d], x - [0.0, d]])
        f = look(pts)
        if f is None or not np.all(np.isfinite(f)):
            break
        jac = np.column_stack([(f[0] - f[1]) / (2 * d), (f[2] - f[3]) / (2 * d)])
        step = np.linalg.lstsq(jac, -res[0], rcond=None)[0]
        n = float(np.hypot(*step))
        if n > REFINE_MAX_STEP:
            step *= REFINE_MAX_STEP / n
        moved = False
        for _ in range(4):  # halve the step until the miss falls
            xn = clip(x + step)
            rn = look(xn[None, :])
            if rn is not None and np.all(np.isfinite(rn)) and float(np.hypot(*rn[0])) < miss - 1e-6:
                x, res, miss, moved = xn, rn, float(np.hypot(*rn[0])), True
                break
            step *= 0.5
        if not moved or miss < 1e-4:
            break
    return float(x[0]), float(x[1]), miss


def calibrated_reach(model: FingerModel) -> tuple[float, float, int] | None:
    """(highest apex, farthest stationary range, number of flicks) among the calibration flicks the finger model
    carries (else its training domain); None for a model that knows neither. This is what the finger has been seen
    to do: the planner answers inside it and refuses a target beyond it."""
    flights = model.flights
    rows = None if flights is None else flights.rows
    if rows is not None and len(rows):
        apex, rng = rows[:, 3], rows[:, 4]
        ok = np.isfinite(apex) & np.isfinite(rng)
        if ok.any():
            return float(apex[ok].max()), float(rng[ok].max()), int(ok.sum())
    dom = model.domain
    if isinstance(dom, dict) and isinstance(dom.get("height"), list) and isinstance(dom.get("range"), list):
        try:
            n = int(model.n_train or 0)
            return float(dom["height"][1]), float(dom["range"][1]), n
        except (TypeError, ValueError, IndexError):
            return None
    return None


def check_reach(profile: Profile, model: FingerModel | None, h: float, r: float, *, height_field: str = "--height",
                range_field: str = "--range") -> None:
    """Refuse a target apex ``h`` or stationary range ``r`` beyond what this finger and arm can do (PlanningError
    naming the option and the limit): above the plausible bounds of a table-top cell always, and beyond the highest
    and farthest calibration flicks of the finger model when there is one. The arm moves horizontally, so it adds no
    height; it carries a flight further than its stationary range (up to arm.max_speed times the flight time), which
    is what a bucket target or --arm-speed asks for, not --range."""
    if h > BAR_HEIGHT_MAX:
        raise PlanningError(f"target apex {h:.3f} m is above {BAR_HEIGHT_MAX:g} m, the plausible maximum of a "
                            "table-top cell (a bare number is metres)", field=height_field)
    if r > RANGE_MAX:
        raise PlanningError(f"target stationary range {r:.3f} m is beyond {RANGE_MAX:g} m, the plausible maximum of a "
                            "table-top cell (a bare number is metres)", field=range_field)
    reach = calibrated_reach(model) if model is not None else None
    if reach is None:
        return
    apex_max, range_max, n = reach
    of = f"of the finger model's {n} calibration flicks" if n else "of the finger model's calibration flicks"
    if h > apex_max:
        raise PlanningError(f"target apex {h:.3f} m is above what this finger can flick: the highest {of} reached "
                            f"{apex_max:.3f} m (the arm moves horizontally and adds no height)", field=height_field)
    if r > range_max:
        v = profile.arm.max_speed
        t = ballistics.flight_time(min(h, apex_max))
        raise PlanningError(f"target stationary range {r:.3f} m is beyond what this finger can flick: the farthest "
                            f"{of} landed {range_max:.3f} m away; with the arm at its limit (arm.max_speed "
                            f"{v:.2f} m/s) a {h:.2f} m high flight lands up to about {range_max + v * t:.2f} m "
                            "away, so "
                            "ask for that landing with --arm-speed and a nearer --range, or with a bucket",
                            field=range_field)


def _check_apex(h: float, c: float) -> None:
    if not h > c + 0.01:
        raise PlanningError(f"target apex {h:.3f} m is not above the height at which this cell's flights pass the "
                            f"flick point ({c:.3f} m); aim higher", field="--height")


#: the commandable box's sampling for the c a command can give (``_c_candidates``) [deg]: coarse, the look-up's c is
#: smooth over the box
C_BOX_STEP_DEG = 2.5


def _c_candidates(flights, profile: Profile, mass: float, cr: tuple[float, float], candidates: int) -> np.ndarray:
    """The c values step 1 tries: ``candidates`` evenly over the stored flights' 5th-95th percentile ``cr``, and, at
    the same spacing, on beyond it up to the c the look-up gives anywhere in the commandable box for this mass. A
    target can need a c the flicks' percentiles leave out (a changed cell from a few flicks: the blade at -15° from
    20 flicks put the (0.40, 0.40) m target's consistent c above their 95th percentile, and the scan's best
    candidate missed by 5 cm of range); a c no command gives is not tried."""
    base = np.linspace(cr[0], cr[1], candidates)
    (lo, hi), (lo_f, hi_f) = profile.finger.alpha_i_range, profile.finger.alpha_f_range
    step = math.radians(C_BOX_STEP_DEG)
    gi = np.linspace(lo, hi, max(2, round((hi - lo) / step) + 1))
    gf = np.linspace(lo_f, hi_f, max(2, round((hi_f - lo_f) / step) + 1))
    ii, ff = np.meshgrid(gi, gf, indexing="ij")
    box = flights.forward_batch(mass, ii.ravel(), ff.ravel(), cols=(5,))
    if box is None or candidates < 2 or not cr[1] > cr[0]:
        return base
    cb = box[:, 0][np.isfinite(box[:, 0])]
    if not len(cb):
        return base
    d = (cr[1] - cr[0]) / (candidates - 1)
    below = cr[0] - d * np.arange(1, int(max(0.0, cr[0] - cb.min()) / d + 1e-9) + 1)
    above = cr[1] + d * np.arange(1, int(max(0.0, cb.max() - cr[1]) / d + 1e-9) + 1)
    return np.concatenate([below[::-1], base, above])


def _consistent_step1(profile: Profile, model: FingerModel, mass: float, h: float, r: float, c: float,
                      candidates: int = 16):
    """Step 1 with a consistent c. The target parabola's c (its height at the flick point) depends on the command,
    and the model answers very differently for different c: a c that no flick to (h, r) has gives an answer for
    the flicks it has seen with that c instead. So the planner asks for (h, r) with each c over the stored flights'
    range (and beyond it, as far as the look-up's c over the box reaches: :func:`_c_candidates`) and keeps the answer
    whose calibration flicks (the k nearest commands) best reproduce the query: apex, range and the c itself; then
    once more between that candidate's neighbours (the network's answer moves ~1° per 2.5 mm of c, the scan's
    spacing: a changed cell's lab model from 20 flicks missed (0.5, 0.5) m by 1.6 cm of range on the look-up at the
    scan's best c, by 0.1 cm after the refinement). Models without stored flicks keep their ``query_c``."""
    _check_apex(h, c)
    flights = model.flights
    cr = flights.c_range() if flights is not None else None
    if cr is not None:
        assert flights is not None  # cr came from it
        lo, hi = profile.finger.alpha_i_range
        lo_f, hi_f = profile.finger.alpha_f_range
        cs = [float(cc) for cc in _c_candidates(flights, profile, mass, cr, candidates) if cc < h - 0.01] or [c]
        best = None
        for _ in range(2):  # the scan, then the same count of candidates between the best one's neighbours
            pars = [ballistics.parabola_from_height_range(h, r, cc) for cc in cs]
            ans = np.asarray(model.predict_batch(np.array([[mass, p.a, p.b, p.c] for p in pars])))
            fwd = flights.forward_batch(mass, np.clip(ans[:, 0], lo, hi), np.clip(ans[:, 1], lo_f, hi_f))
            if fwd is None:
                break
            miss = (fwd[:, 0] - h) ** 2 + (fwd[:, 1] - r) ** 2 + (fwd[:, 2] - np.array(cs)) ** 2
            j = int(np.argmin(miss))
            if best is None or miss[j] < best[0]:
                best = (float(miss[j]), pars[j], float(ans[j, 0]), float(ans[j, 1]))
            if len(cs) < 3:
                break
            # the miss is continuous in c and the network's answer moves ~1 deg per 2.5 mm of c: refine the bracket
            cs = [float(v) for v in np.linspace(cs[max(j - 1, 0)], cs[min(j + 1, len(cs) - 1)], candidates)
                  if v < h - 0.01] or cs
        if best is not None:
            return best[1], best[2], best[3]
    parabola = ballistics.parabola_from_height_range(h, r, c)
    return (parabola, *model.predict(mass, parabola))


def finger_envelope_error(profile: Profile, object_name: str) -> str | None:
    """Why the finger cannot carry ``object_name`` to a flick, from its geometry alone (None when it can).

    After the scoop the object rides up the blade until its rear edge meets the sponge on the wall, where the IR
    sensor (``sensor.height`` above the blade, reading ``window_min``..``window_max`` from the wall) confirms it and
    watches it during the carry. Measured in the plant (lab finger: 70 mm blade, 7 mm sponge, window to 11 mm):

    - shorter along the blade than ``blade_length − sponge_thickness`` (63 mm), an object lies wholly on the blade
      before its rear edge reaches the sponge: the blade's edge slides past its front edge and it stops short of the
      wall, then creeps forward during the carry until the IR sensor loses it (10 mm discs, 18 g, α_i 25/30/35°,
      arm 0.9 m/s, no noise: 60 mm stopped 3 mm short, read 10.0-10.9 mm, dropped 3 of 3; 61 mm stopped 1.4-3.9 mm
      short, dropped 2 of 2). Longer, its front still bears on the table while the wall pushes it: 62 mm (2 of 2,
      so this bound is ~1 mm conservative), 63.5, 65 and 70 mm reached the sponge (read 7.1 mm) and flew;
    - no thicker than ``sensor.height``, it passes under the sensor's ray, which then never sees it;
    - with its centre of mass past the blade's edge when its rear edge is against the sponge, it tips off the blade.
    """
    o = profile.object(object_name)
    g, sensor = profile.finger.geometry, profile.finger.sensor
    length = o.footprint_length
    shortest = g.blade_length - sensor.sponge_thickness
    what = f"a {length * 1e3:.0f} mm {'disc' if o.shape == 'disc' else 'box (length along the blade)'}"
    if length < shortest - 1e-9:
        return (f"{what} is shorter than the blade less the sponge ({g.blade_length * 1e3:.0f} - "
                f"{sensor.sponge_thickness * 1e3:.0f} = {shortest * 1e3:.0f} mm): it lies wholly on the blade, stops "
                f"short of the wall and creeps out of the IR sensor's window (to {sensor.window_max * 1e3:.0f} mm) "
                "in the carry, so the sensor loses it (dropped)")
    if o.thickness <= sensor.height + 1e-9:
        return (f"a {o.thickness * 1e3:.0f} mm thick object passes under the IR sensor's ray "
                f"({sensor.height * 1e3:.0f} mm above the blade, finger.sensor.height): the sensor cannot see it")
    if sensor.sponge_thickness + length / 2 >= g.blade_length:
        return (f"{what} has its centre of mass {(sensor.sponge_thickness + length / 2) * 1e3:.0f} mm from the wall, "
                f"past the {g.blade_length * 1e3:.0f} mm blade's edge: it tips off the blade")
    return None


def check_envelope(profile: Profile, object_name: str) -> None:
    """PlanningError (field ``objects.<name>``) when the finger cannot carry the object
    (:func:`finger_envelope_error`)."""
    why = finger_envelope_error(profile, object_name)
    if why is not None:
        raise PlanningError(f"the finger cannot carry {object_name!r}: {why}", field=f"objects.{object_name}")


class BarClearanceError(PlanningError):
    """A bucket flight whose object would not pass wholly above the bar."""


#: how far the planner may raise a bucket's target apex [m], and lengthen its stationary range (× the rule's), when
#: the profile's target does not carry the object's whole body over the bar (tried in this order, nearest first)
_RAISE_APEX = (0.0, 0.02, 0.04, 0.06, 0.08, 0.10, 0.12)
_LONGER_RANGE = (1.0, 1.15, 1.3, 1.45, 1.6)


def plan_throw(
    profile: Profile,
    object_name: str,
    *,
    bucket: str | None = None,
    height: float | None = None,
    range_: float | None = None,
    arm_speed: float | None = None,
    model: FingerModel | None = None,
    drag: bool = True,
) -> Plan:
    """Plan a throw of ``object_name`` into ``bucket``, or to an explicit (height, range[, arm_speed]) target.

    With ``drag`` (the default) step 2 accounts for the extra air drag of the faster launch a moving arm gives and
    for the arm's carry during the flick (``ARM_CARRY_S``); without it, the paper's drag-free v·T. For a bucket
    whose target comes from the profile (no --height/--range) and whose flight would not carry the object's whole
    body over the bar, the target apex is raised and the stationary range lengthened (within the calibrated flicks)
    until it does; the plan's notes say so. An object
    the finger cannot carry (:func:`finger_envelope_error`) is refused first; a planned α_i that the paper's Eq. (1)
    pre-check calls a failed scoop for the object (:func:`flickctl.domain.scoop.scoop_precheck`) gets a warning in the
    plan's notes."""
    check_envelope(profile, object_name)
    plan = _plan_throw(profile, object_name, bucket=bucket, height=height, range_=range_, arm_speed=arm_speed,
                       model=model, drag=drag)
    if plan.alpha_i is not None:
        pc = scoop_precheck(profile, object_name, plan.alpha_i, approach_speed=plan.approach_speed_mps)
        if not pc.feasible:
            plan.notes.append(f"warning: the scoop pre-check calls this command infeasible: {pc.message}")
    return plan


def _plan_throw(profile: Profile, object_name: str, *, bucket: str | None, height: float | None,
                range_: float | None, arm_speed: float | None, model: FingerModel | None, drag: bool) -> Plan:
    """:func:`plan_throw` without the pre-checks: the target as given, then raised/lengthened for the bar."""
    try:
        first = _plan_once(profile, object_name, bucket=bucket, height=height, range_=range_, arm_speed=arm_speed,
                           model=model, drag=drag)
        if not (bucket is not None and first.bar_clearance_m is not None and first.bar_clearance_m < 0):
            return first
        failure: PlanningError | None = None
    except BarClearanceError as e:
        first, failure = None, e
    if bucket is None or height is not None or range_ is not None or model is None:
        if failure is not None:
            raise failure
        return first  # type: ignore[return-value]
    h0, r0 = target_for_bucket(profile)
    reach = calibrated_reach(model)
    for dh in _RAISE_APEX:
        for fr in _LONGER_RANGE:
            if dh == 0.0 and fr == 1.0:
                continue
            h, r = h0 + dh, r0 * fr
            if reach is not None and (h > reach[0] or r > reach[1]):
                continue
            try:
                plan = _plan_once(profile, object_name, bucket=bucket, height=h, range_=r, model=model, drag=drag)
            except PlanningError:
                continue
            if plan.bar_clearance_m is not None and plan.bar_clearance_m >= 0 and plan.enters_bucket:
                plan.notes.insert(0, f"the profile's target (apex {h0:.3f} m, stationary range {r0:.3f} m) does not "
                                     f"carry {object_name!r}'s whole body (bounding radius "
                                     f"{profile.object(object_name).half_size:.3f} m) over the bar; planned for "
                                     f"apex {h:.3f} m, stationary range {r:.3f} m instead")
                return plan
    if failure is not None:
        raise failure
    return first  # type: ignore[return-value]


def resolve_target(profile: Profile, bucket: str | None, height: float | None, range_: float | None,
                   arm_speed: float | None, bucket_target) -> tuple:
    """(bucket or None, apex H, stationary range R) of a plan's target: a bucket's, from ``bucket_target(profile,
    height)`` (a given ``range_`` kept), or an explicit height and range. Every planner reads its target here."""
    if bucket is not None:
        if arm_speed is not None:
            raise PlanningError("--arm-speed is computed for a bucket target; give it only with --height/--range")
        b = profile.cell.bucket(bucket)
        h, r = bucket_target(profile, height)
        if range_ is not None:
            r = range_
        return b, h, r
    if height is None or range_ is None:
        raise PlanningError("give --bucket, or both --height and --range")
    if height <= 0 or range_ <= 0:
        raise PlanningError("target height and range must be positive")
    return None, height, range_


def _plan_once(
    profile: Profile,
    object_name: str,
    *,
    bucket: str | None = None,
    height: float | None = None,
    range_: float | None = None,
    arm_speed: float | None = None,
    model: FingerModel | None = None,
    drag: bool = True,
) -> Plan:
    """One plan for the target as given (see :func:`plan_throw`)."""
    obj = profile.object(object_name)
    notes: list[str] = []
    b, h, r = resolve_target(profile, bucket, height, range_, arm_speed, target_for_bucket)
    # a bucket's target comes from the profile unless given: name the fields it comes from
    check_reach(profile, model, h, r,
                height_field="--height" if height is not None else "cell.bar.height + planner.bar_clearance_margin",
                range_field="--range" if range_ is not None or b is None else "planner.range_rule")
    # step 1 first: the target parabola in the form the model learned (z = a·x² + b·x + c in the flick frame). Its c,
    # the flight's height at the flick point, depends on where and how the finger releases, i.e. on the command
    # itself, and step 2's flight time is that of this parabola. Without a model: the paper's symmetric target.
    c0 = 0.0 if model is None else float(model.query_c or 0.0)
    if model is None:
        parabola = ballistics.parabola_from_height_range(h, r, c0)
        notes.append("finger parameters not available: no learned finger model (planner step 1) is loaded")
        plan = _step2(profile, object_name, obj, b, arm_speed, h, r, (h, r, 0.0), object_drag(obj) if drag else 0.0,
                      notes, strict=True, drag=drag)
        plan.parabola = parabola.as_dict()
        return plan
    parabola, ai, af = _consistent_step1(profile, model, obj.mass, h, r, c0)
    lo, hi = profile.finger.alpha_i_range
    lo_f, hi_f = profile.finger.alpha_f_range
    inside = lo <= ai <= hi and lo_f <= af <= hi_f
    clipped = profile.finger.commandable(ai, af)
    weight = BUCKET_APEX_WEIGHT if b is not None else 1.0
    ai_c, af_c, miss0, miss = _verified_command(model, profile, obj.mass, ai, af, h, r, apex_weight=weight)
    metric = f" (apex error counted {weight:g}x)" if weight != 1.0 else ""
    moved = (ai_c, af_c) != clipped
    if not inside:
        notes.append(f"the model asks for alpha_i {math.degrees(ai):.1f} deg, alpha_f {math.degrees(af):.1f} deg, "
                     "outside the commandable ranges: the target is outside the calibrated flicks; commanding the "
                     "nearest commandable flick")
    elif moved:
        notes.append(f"the model's answer (alpha_i {math.degrees(ai):.1f} deg, alpha_f {math.degrees(af):.1f} deg) "
                     f"has calibration flicks {100 * miss0:.1f} cm from the target{metric}; commanding the calibrated "
                     f"flick nearest it ({100 * miss:.1f} cm)")
    elif math.isfinite(miss0) and miss0 > 0.01:
        notes.append(f"the calibration flicks of this command land {100 * miss0:.1f} cm from the target{metric}")
    attempts = [(ai_c, af_c, not inside or moved)]
    if inside and moved:  # if the calibrated flick nearest the target fails the bar or the arm, the model's own answer
        attempts.append((clipped[0], clipped[1], False))
    for n, (a_i, a_f, on_flight) in enumerate(attempts):
        last = n == len(attempts) - 1
        flight = (h, r, parabola.c)
        fwd = model.forward(obj.mass, a_i, a_f) if on_flight else None
        if fwd is not None:
            c2 = model.forward_c(obj.mass, a_i, a_f)
            flight = (fwd[0], fwd[1], parabola.c if c2 is None or not c2 < fwd[0] - 0.01 else c2)
            notes.append(f"its calibrated flight: apex {fwd[0]:.3f} m, stationary range {fwd[1]:.3f} m"
                         + ("; arm speed planned for it" if b is not None else ""))
        k = _drag_for(model, obj, profile, a_i, a_f) if drag else 0.0
        try:
            # a flight the model answers for must clear the bar; a target outside the calibrated flicks gets
            # its nearest flick planned, and a bar it cannot clear is reported, not refused
            plan = _step2(profile, object_name, obj, b, arm_speed, h, r, flight, k, notes, strict=inside or not last,
                          drag=drag)
        except PlanningError:
            if last:
                raise
            notes.append("that flick fails the bar or the arm's speed; commanding the model's own answer")
            continue
        break
    plan.parabola = parabola.as_dict()
    plan.finger_model = model.hash
    plan.alpha_i_deg, plan.alpha_f_deg = math.degrees(a_i), math.degrees(a_f)
    warn_outside_box(plan, model, a_i, a_f)
    return plan


def warn_outside_box(plan: Plan, model: FingerModel | None, alpha_i: float | None = None,
                     alpha_f: float | None = None) -> None:
    """A profile whose commandable box reaches past the box the model's flicks were drawn from: say so on each plan
    that goes there (``FingerModel.outside_box``), whichever planner chose the command. (α_i, α_f) in radians,
    default the plan's own."""
    if alpha_i is None or alpha_f is None:
        if model is None or plan.alpha_i_deg is None or plan.alpha_f_deg is None:
            return
        alpha_i, alpha_f = math.radians(plan.alpha_i_deg), math.radians(plan.alpha_f_deg)
    if model is None:
        return
    why = model.outside_box(alpha_i, alpha_f)
    if why:
        plan.notes.append(f"warning: {why}")


def _step2(profile: Profile, name: str, obj, b, arm_speed: float | None, h: float, r: float,
           flight: tuple[float, float, float], k: float, notes: list[str], *, strict: bool, drag: bool = False) -> Plan:
    """Step 2 on the flight (apex, stationary range, c) the command makes: arm speed (for a bucket), the planned
    path, bar clearance and bucket entry. ``strict``: a bucket flight that hits the bar is a PlanningError (else a
    note). (h, r) is the target, for the messages and the target landing. ``drag``: the arm's carry during the
    flick (:data:`ARM_CARRY_S`) and the drag constant k of the moving-arm launch's drag change scaled by
    :data:`STEP2_DRAG_GAIN` (the plan's ``drag_k_per_m`` is the scaled k); without, the paper's v·T."""
    arm = profile.arm
    carry = ARM_CARRY_S if drag else 0.0
    k = k * (STEP2_DRAG_GAIN if drag else 1.0)
    h_e, r_e, c = flight
    t = ballistics.flight_time(h_e, c=c)
    if b is not None:
        v = _arm_speed_for(b.range, h_e, r_e, c, t, k, carry)
        if v < 0:
            raise PlanningError(
                f"bucket {b.name!r} at {b.range:.3f} m is nearer than the stationary range {r_e:.3f} m; "
                f"it would need the arm to move backwards at {-v:.3f} m/s"
            )
        if v > arm.max_speed:
            raise PlanningError(
                f"bucket {b.name!r} at {b.range:.3f} m needs an arm speed of {v:.3f} m/s "
                f"(apex {h_e:.3f} m, stationary range {r_e:.3f} m, flight {t:.3f} s); the arm's limit is "
                f"{arm.max_speed:.3f} m/s (arm.max_speed)"
            )
    else:
        v = 0.0 if arm_speed is None else arm_speed
        if abs(v) > arm.max_speed:
            raise PlanningError(
                f"arm speed {v:.3f} m/s exceeds the arm's limit {arm.max_speed:.3f} m/s (arm.max_speed)")
    path = _landing(h_e, r_e, c, v, k, carry)
    bar = profile.cell.bar
    # the whole body must pass above the bar, whatever its attitude there: the flights tumble and their attitude at
    # the bar is not known, so the planner keeps the centre one bounding radius (ObjectSpec.half_size: half the
    # diagonal of a disc's section, half the box's space diagonal) above the bar's top, over the bar's x-span
    # widened by that radius (ballistics.bar_clearance)
    radius = obj.half_size
    clearance = ballistics.bar_clearance(path, bar.x, bar.height, bar.thickness, radius)
    if b is not None and clearance < 0:
        if strict:
            raise BarClearanceError(
                f"the planned flight (apex {h_e:.3f} m) passes {-clearance:.3f} m too low over the bar for "
                f"{name!r} (its bounding radius {radius:.3f} m must clear the bar); raise "
                "planner.bar_clearance_margin or --height"
            )
        notes.append(f"that flight passes {-clearance:.3f} m too low over the bar (bounding radius "
                     f"{radius:.3f} m): this object cannot clear it")
    elif b is None and clearance < 0 and not math.isinf(clearance):
        notes.append(f"this flight passes {-clearance:.3f} m too low over the bar at x = {bar.x:.3f} m")
    target_path = path if (h_e, r_e) == (h, r) else _landing(h, r, c, v, k, carry)
    return Plan(
        object=name,
        mass_kg=obj.mass,
        bucket=None if b is None else b.name,
        target_height_m=h,
        stationary_range_m=r_e,
        flight_time_s=t,
        arm_speed_mps=v,
        predicted_height_m=h_e,
        predicted_range_m=float(path[-1, 1]),
        bar_clearance_m=None if math.isinf(clearance) else clearance,
        # a flight that meets the bar does not reach the bucket, whatever its path does after it
        enters_bucket=(clearance >= 0 and ballistics.enters_bucket(path, b.range, b.opening_diameter, b.rim_height)
                       if b is not None else None),
        parabola={},
        notes=notes,
        drag_k_per_m=k,
        launch_c_m=c,
        target_range_m=r,
        target_landing_m=float(target_path[-1, 1]),
        arm_carry_s=carry,
        approach_speed_mps=arm.approach_speed,
    )
