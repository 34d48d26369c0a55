"""What a throw's flight does between the flick command and the bar, measured in the plant (issue 16, item 3; the
attitude at the bar for issue 12's bar clearance).

A probe is a throw (``flickctl.controller.run_throw``) with an ``on_step`` hook that reads the plant through its
existing read-only accessors (``object_pose``, ``flight``) and the controller's log. Nothing in the plant changes.
Per throw it records:

- the flick command: time, fingertip x and the arm's measured speed then;
- the release (the plant's last finger contact): time after the command and where the object's centre of mass was,
  both relative to the flick point;
- the object's attitude where its centre of mass crosses the bar's x: the world-z components of its three body axes
  (third row of its rotation matrix), from which :func:`depth_below` gives how far the body reaches below its centre
  of mass for any object's geometry.

:func:`tumble_throw` (``bench/tumble.py``, calibration/<cell>/tumble.csv) samples the pitch of a placed flick or a
moving-arm throw on the open table from the release to the landing, and where the flight crosses the bar's x.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..domain.outcome import measure
from .controller import ThrowParams, run_throw


@dataclass
class Probe:
    object: str
    seed: int
    alpha_i_deg: float
    alpha_f_deg: float
    arm_speed_mps: float
    outcome: str
    flick_t: float | None = None
    flick_tip_x: float | None = None
    flick_arm_speed: float | None = None
    release_dt: float | None = None  # release time − flick command time [s]
    release_x: float | None = None  # COM x at release, flick frame [m]
    release_z: float | None = None
    tip_x_at_release: float | None = None  # the fingertip's x at release [m]
    bar_axes_z: tuple[float, float, float] | None = None  # world-z of the body x, y, z axes at the bar crossing
    bar_z: float | None = None  # COM height at the bar crossing [m]
    apex: float | None = None
    landing_x: float | None = None
    samples: list = field(default_factory=list, repr=False)


def depth_below(obj, axes_z) -> float:
    """How far the object's body reaches below its centre of mass [m] for an attitude whose body x, y, z axes have
    world-z components ``axes_z``: the support function of the (unchamfered) disc or box in −z, less the centre of
    mass's own offset from the geometric centre. A disc of radius r and half thickness h: r·sqrt(1 − n_z²) + h·|n_z|
    (n_z the face normal's z); a box: Σ half-extent_i·|axis_i,z|."""
    ax, ay, az = (float(v) for v in axes_z)
    h = obj.thickness / 2
    if obj.shape == "disc":
        r = obj.diameter / 2
        d = r * math.sqrt(max(0.0, 1.0 - az * az)) + h * abs(az)
    else:
        d = obj.length / 2 * abs(ax) + obj.width / 2 * abs(ay) + h * abs(az)
    # the centre of mass sits com_offset from the geometric centre (in the body's x-y plane); the worst case of its
    # unknown direction (a disc is put down turned any way) lowers the reach by at most |offset|·sqrt(1 − n_z²)
    off = math.hypot(*obj.com_offset)
    return d + off * math.sqrt(max(0.0, 1.0 - az * az))


def axes_z(q) -> tuple[float, float, float]:
    """World-z components of the body x, y, z axes for the quaternion ``q`` = (x, y, z, w) (pybullet's order): the
    third row of its rotation matrix."""
    x, y, z, w = (float(v) for v in q)
    return 2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)


def probe_throw(plant, lp, object_name: str, alpha_i: float, alpha_f: float, arm_speed: float, seed: int,
                bar_x: float | None = None) -> Probe:
    """One probed throw on a connected plant (see the module's docstring)."""
    profile = lp.profile
    bx = profile.cell.bar.x if bar_x is None else bar_x
    rec: dict = {}

    def hook(backend, state):
        f = backend.flight
        if f.release_t is None:
            rec.pop("bar", None)
            return
        if "release" not in rec or rec["release"][0] != f.release_t:
            rec["release"] = (f.release_t, f.samples[0][1] if f.samples else None,
                              f.samples[0][3] if f.samples else None, state.tcp_x)
        if "bar" not in rec and f.landing_t is None:
            pos, q = backend.object_pose()
            if pos[0] >= bx:
                rec["bar"] = (axes_z(q), pos[2])

    ctl, _ = run_throw(plant, profile, object_name, ThrowParams(alpha_i, alpha_f, arm_speed), seed=seed,
                       on_step=hook)
    out = measure(profile, ctl.state.value, plant.flight)
    p = Probe(object_name, seed, math.degrees(alpha_i), math.degrees(alpha_f), arm_speed, out.outcome,
              apex=out.max_height_m, landing_x=out.landing_x_m, samples=list(out.path))
    ft = ctl.log.events.get("flick")
    if ft is not None:
        p.flick_t = ft
        row = next((r for r in ctl.log.rows if r.t >= ft), None)
        p.flick_tip_x = None if row is None else row.tip_x
        p.flick_arm_speed = ctl.flick_arm_speed
    if "release" in rec and ft is not None:
        rt, rx, rz, _ = rec["release"]
        p.release_dt, p.release_x, p.release_z = rt - ft, rx, rz
        row = next((r for r in ctl.log.rows if r.t >= rt - 1e-9), None)
        p.tip_x_at_release = None if row is None else row.tip_x
    if "bar" in rec:
        p.bar_axes_z, p.bar_z = rec["bar"]
    return p


def summarise(probes: list[Probe]) -> dict:
    """Mean and spread of the release delay and the release point's shift, by arm speed."""
    out: dict = {}
    for v in sorted({round(p.arm_speed_mps, 2) for p in probes}):
        ps = [p for p in probes if round(p.arm_speed_mps, 2) == v and p.release_dt is not None]
        if not ps:
            continue
        dt = np.array([p.release_dt for p in ps])
        x = np.array([p.release_x for p in ps])
        out[v] = {"n": len(ps), "release_dt_mean": float(dt.mean()), "release_dt_std": float(dt.std()),
                  "release_x_mean": float(x.mean()), "release_x_std": float(x.std())}
    return out


def pitch(q) -> float:
    """The object's pitch in the flight plane [rad]: the angle of its face normal (body z) from world z, positive
    toward +x (atan2 of the normal's x and z components)."""
    x, y, z, w = (float(v) for v in q)
    nx, nz = 2 * (x * z + w * y), 1 - 2 * (x * x + y * y)
    return math.atan2(nx, nz)


#: where, either side of the bar's x [m], a probed flight's height is recorded besides the bar's x itself: the body
#: touches the bar from up to its half length (41-42 mm for the 82-84 mm objects) plus the bar's half thickness
#: (1 cm) either side, and past the apex the path there can sit higher or lower than the forward model's by more than
#: at the bar (thin19 at 35.5/-7.5 deg, cell60, 16 seeds: +1.9 mm about the model at the bar's x, -4.1 mm 6 cm past
#: it; the seeds' spread 7.3 mm there, 12.4 mm past it)
BAR_OFFSETS = (-0.06, -0.04, -0.02, 0.02, 0.04, 0.06)


def tumble_throw(plant, lp, object_name: str, alpha_i: float, alpha_f: float, arm_speed: float, seed: int, *,
                 approach_speed: float | None = None, bar_x: float | None = None, placed: bool = False,
                 min_window: float = 0.25) -> dict | None:
    """One flight with the object's pitch sampled every control period from the release until it lands, on an open
    table (the plant built with ``obstacles=False``: nothing cuts the flight short). ``placed``: a placed
    calibration flick (arm still, ``run_placed_flick``); else a throw as a campaign makes it (``run_throw``: the scoop
    at ``approach_speed``, the arm moving at ``arm_speed`` through the flick).

    Returns None when it did not fly, else {pitch0 (at release, rad), pitch_rate (rad/s), fit_rms (rad) of the line
    θ0 + ω·t over the flight from the release to where the centre of mass is past the bar's x (at least
    ``min_window`` s, never past the landing), release_dt (release − flick command, s), release_x (the centre of
    mass's x then, m), vx (its horizontal speed over the fit, m/s), and at the bar: bar_x (m), t_bar (time since the
    release when the centre of mass crosses the bar's x, s; None if it never gets there), pitch_bar (the measured
    pitch then, rad, unwrapped from the release's, so comparable with θ0 + ω·t_bar), z_bar (the centre of mass's
    height then, m), z_window ({offset: the centre of mass's height where it is that far from the bar's x, m, None
    where the flight does not get there} for each of ``BAR_OFFSETS``)}."""
    from .controller import run_placed_flick

    bx = lp.profile.cell.bar.x if bar_x is None else bar_x
    ts: list[float] = []
    th: list[float] = []
    xs: list[float] = []
    zs: list[float] = []

    def hook(backend, state):
        f = backend.flight
        if f.release_t is None:
            ts.clear()
            th.clear()
            xs.clear()
            zs.clear()
            return
        if f.landing_t is not None:
            return
        pos, q = backend.object_pose()
        ts.append(state.t - f.release_t)
        th.append(pitch(q))
        xs.append(pos[0])
        zs.append(pos[2])

    params = ThrowParams(alpha_i, alpha_f, 0.0 if placed else arm_speed, approach_speed=approach_speed)
    run = run_placed_flick if placed else run_throw
    ctl, _ = run(plant, lp.profile, object_name, params, seed=seed, on_step=hook)
    ft, rt = ctl.log.events.get("flick"), plant.flight.release_t
    if len(ts) < 10 or ft is None or rt is None or not plant.flight.samples:
        return None
    t, a, x, z = np.asarray(ts), np.unwrap(np.asarray(th)), np.asarray(xs), np.asarray(zs)
    past = np.flatnonzero(x >= bx)
    t_bar = pitch_bar = z_bar = None
    if len(past) and past[0] > 0:
        j = int(past[0])
        f = (bx - x[j - 1]) / max(x[j] - x[j - 1], 1e-12)
        t_bar = float(t[j - 1] + f * (t[j] - t[j - 1]))
        pitch_bar = float(a[j - 1] + f * (a[j] - a[j - 1]))
        z_bar = float(z[j - 1] + f * (z[j] - z[j - 1]))
    # the centre of mass's height where it is BAR_OFFSETS from the bar's x: the body reaches the bar from up to its
    # half length either side of it, where the path is higher or lower than at the bar itself
    z_window: dict[float, float | None] = {}
    for d in BAR_OFFSETS:
        k = np.flatnonzero(x >= bx + d)
        if len(k) and k[0] > 0:
            j = int(k[0])
            f = (bx + d - x[j - 1]) / max(x[j] - x[j - 1], 1e-12)
            z_window[d] = float(z[j - 1] + f * (z[j] - z[j - 1]))
        else:
            z_window[d] = None
    t_end = max(min_window, (t_bar or 0.0) + 0.02)
    sel = t <= t_end
    if sel.sum() < 10:
        return None
    w, a0 = np.polyfit(t[sel], a[sel], 1)
    res = a[sel] - (a0 + w * t[sel])
    vx = float(np.polyfit(t[sel], x[sel], 1)[0])
    return {"pitch0": float(a0), "pitch_rate": float(w), "fit_rms": float(np.sqrt(np.mean(res * res))),
            "release_dt": float(rt - ft), "release_x": float(plant.flight.samples[0][1]), "vx": vx,
            "bar_x": float(bx), "t_bar": t_bar, "pitch_bar": pitch_bar, "z_bar": z_bar, "z_window": z_window}
