"""Weighing an object with the finger (``flickctl calibrate mass``).

The procedure, one state machine over the backend port (so the simulator and the hardware run the same code):

1. **Scoop** as a throw with the arm still: approach, extend to (α_s, δ_s), carry to the flick point and settle.
   The scooped object rests on the blade *and* on the table (its front overhangs the edge), and at α_s the blade
   slopes toward its edge more steeply than friction holds, so simply lifting it lets it slide off.
2. **Tilt**: rotate the fingertip to the hold configuration (α_hold < 0: the blade slopes back toward the wall, the
   edge lifts off the table) while the arm accelerates forward at its limit; in the finger's frame the arm's
   acceleration presses the object against the wall until the blade has passed level.
3. **Brake** gently (below what friction and the backward slope hold), **settle**, then **measure**: average the two
   motor torques over a window.
4. The same manoeuvre with nothing on the finger is the **tare**.

The load through the five-bar: a weight m·g acting at x on the distal link (the blade is fixed to it) needs motor
torques τ = Jᵀ F, which for the parallelogram five-bar are τ1 = m·g·l1·cos θ1 (motor 1 carries the load through
the elbow only, wherever it lies on the fingertip) and τ2 = m·g·(x − x_elbow). The loaded minus the tare torques give
m from τ1 and the load's lever from τ2; a lever outside the fingertip or a near-zero mass means the object did not
stay on the finger. The uncertainty comes from the spread of block means of the torque samples.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ...domain.ballistics import G
from ...domain.kinematics import FiveBarKinematics
from ...domain.port import CONTROL_PERIOD, Command
from ...domain.profile import SHAPE_KEYS
from ...errors import FlickctlError
from ..controller import State as ThrowState
from ..controller import ThrowController, ThrowParams, drive, throw_setup


@dataclass(frozen=True)
class WeighSettings:
    hold_alpha: float = math.radians(-5.0)  # blade sloping back toward the wall
    hold_delta: float | None = None  # default: δ_s
    tilt_time: float = 0.15  # s, while the arm accelerates at its limit
    brake_ratio: float = 0.5  # share of the arm's acceleration limit used to stop
    settle_time: float = 0.5
    measure_time: float = 1.5
    blocks: int = 10  # block means for the uncertainty (samples are correlated within a block)
    min_mass: float = 0.002  # kg: less than this left on the finger means it fell off


class Phase(str, enum.Enum):
    SCOOP = "scoop"
    EXTEND = "extend"  # the tare's stand-in for the scoop: extend to (α_s, δ_s) in place
    TILT = "tilt"
    BRAKE = "brake"
    SETTLE = "settle"
    MEASURE = "measure"
    DONE = "done"
    FAILED = "failed"


class WeighController:
    """One weighing (or tare) run, one ``update`` per control period."""

    def __init__(self, profile, alpha_i: float, setup, far_x: float, *, tare: bool = False,
                 settings: WeighSettings | None = None):
        self.profile = profile
        self.cfg = settings or WeighSettings()
        self.kin = FiveBarKinematics.from_finger(profile.finger)
        self.tare = tare
        self.throw = ThrowController(profile, ThrowParams(alpha_i, 0.0, 0.0), setup, far_x)
        f = profile.finger
        self.sp_hold = np.array(self.kin.motors_from_config(self.cfg.hold_alpha, self.cfg.hold_delta or f.delta_s))
        self.phase = Phase.EXTEND if tare else Phase.SCOOP
        self.failure: str | None = None
        self.samples: list[tuple[float, float, float, float]] = []  # (τ1, τ2, θ1, θ2)
        self._t0: float | None = None
        self._sp0: np.ndarray | None = None
        self._v = 0.0

    @property
    def finished(self) -> bool:
        return self.phase in (Phase.DONE, Phase.FAILED)

    def abort(self, reason: str, t: float) -> None:
        self.failure = f"the backend stopped the cell at t = {t:.3f} s: {reason}"
        self.phase = Phase.FAILED

    def _enter(self, phase: Phase, s) -> None:
        self.phase = phase
        self._t0 = s.t

    def update(self, s) -> Command:
        g = self.profile.finger.gains
        a_max = self.profile.arm.max_acceleration
        cfg = self.cfg
        if self.phase == Phase.SCOOP:
            cmd = self.throw.update(s)
            st = self.throw.state
            if st in (ThrowState.SCOOP_FAILED, ThrowState.DROPPED, ThrowState.ABORTED):
                self.failure = f"the scoop ended in {st.value!r}" + (
                    f" ({self.throw.abort_reason})" if self.throw.abort_reason else "")
                self.phase = Phase.FAILED
                return Command(0.0, self.throw.sp_s, g.p_low, g.d)
            if st != ThrowState.FLICK:
                return cmd
            # settled at the flick point with the object seen: the weighing takes over instead of the flick
            self._start_tilt(s)
        elif self.phase == Phase.EXTEND:
            if self._t0 is None:
                self._t0 = s.t
            if s.t - self._t0 < cfg.settle_time:
                return Command(0.0, self.throw.sp_s, g.p_low, g.d)
            self._start_tilt(s)
        t = s.t - self._t0
        if self.phase == Phase.TILT:
            if t >= cfg.tilt_time:
                self._enter(Phase.BRAKE, s)
            else:
                self._v += a_max * CONTROL_PERIOD
        if self.phase == Phase.BRAKE:
            self._v = max(0.0, self._v - cfg.brake_ratio * a_max * CONTROL_PERIOD)
            if self._v == 0.0 and abs(s.tcp_v) < 1e-3:
                self._enter(Phase.SETTLE, s)
        elif self.phase == Phase.SETTLE and t >= cfg.settle_time:
            self._enter(Phase.MEASURE, s)
        elif self.phase == Phase.MEASURE:
            self.samples.append((s.motor_torque[0], s.motor_torque[1], s.motor_pos[0], s.motor_pos[1]))
            if t >= cfg.measure_time:
                self.phase = Phase.DONE
        u = 1.0 if self.phase != Phase.TILT else min(1.0, t / cfg.tilt_time)
        u = u * u * (3.0 - 2.0 * u)
        sp = self._sp0 + (self.sp_hold - self._sp0) * u
        return Command(self._v, (float(sp[0]), float(sp[1])), g.p_low, g.d)

    def _start_tilt(self, s) -> None:
        a, d = self.kin.config_from_motors(*s.motor_pos)
        self._sp0 = np.array(self.kin.motors_from_config(float(a), float(d)))
        self._v = max(0.0, s.tcp_v)
        self._enter(Phase.TILT, s)


@dataclass(frozen=True)
class Weighing:
    object: str
    mass_kg: float
    uncertainty_kg: float
    catalog_mass_kg: float | None
    lever_m: float  # where the load acts, along x from the elbow
    samples: int
    tare_torque_nm: tuple[float, float]
    loaded_torque_nm: tuple[float, float]
    hold_motor_angles_rad: tuple[float, float]
    alpha_i_deg: float
    seed: int
    provenance: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return {"object": self.object, "mass_kg": self.mass_kg, "uncertainty_kg": self.uncertainty_kg,
                "catalog_mass_kg": self.catalog_mass_kg, "lever_m": self.lever_m, "samples": self.samples,
                "tare_torque_nm": list(self.tare_torque_nm), "loaded_torque_nm": list(self.loaded_torque_nm),
                "hold_motor_angles_rad": list(self.hold_motor_angles_rad), "alpha_i_deg": self.alpha_i_deg,
                "seed": self.seed, "provenance": self.provenance}


class WeighingFailed(FlickctlError):
    pass


def run_weigh(backend, profile, object_name: str, alpha_i: float, *, seed: int = 0, tare: bool = False,
              settings: WeighSettings | None = None, t_max: float = 8.0) -> WeighController:
    setup, far_x = throw_setup(profile, object_name, alpha_i, seed)
    if tare:
        setup.extras["object_absent"] = True
    ctl = WeighController(profile, alpha_i, setup, far_x, tare=tare, settings=settings)
    drive(backend, setup, ctl, lambda: ctl.finished, t_max=t_max)
    if ctl.phase != Phase.DONE:
        what = "tare" if tare else f"weighing of {object_name!r}"
        raise WeighingFailed(f"the {what} did not finish: {ctl.failure or f'stopped in phase {ctl.phase.value!r}'}",
                             field="--object")
    return ctl


def _block_sem(x: np.ndarray, blocks: int) -> float:
    if len(x) < 4:
        raise WeighingFailed(f"only {len(x)} torque samples in the averaging window; lengthen measure_time")
    parts = np.array_split(x, max(2, min(blocks, len(x) // 2)))
    means = np.array([p.mean() for p in parts])
    return float(means.std(ddof=1) / math.sqrt(len(means)))


_CATALOG = object()


def weigh(backend, lp, object_name: str, *, alpha_i: float | None = None, seed: int = 0,
          settings: WeighSettings | None = None, catalog_mass=_CATALOG) -> Weighing:
    """Weigh ``object_name`` on a backend (sim or hardware): a tare run, then the loaded run. ``catalog_mass`` is
    reported beside the result (default: the profile's mass of the object; None for an object it lacks)."""
    from ...support.provenance import provenance

    profile = lp.profile
    spec = profile.object(object_name)
    f = profile.finger
    cfg = settings or WeighSettings()
    ai = alpha_i if alpha_i is not None else 0.5 * (f.alpha_i_range[0] + f.alpha_i_range[1]) - math.radians(5.0)
    kin = FiveBarKinematics.from_finger(f)
    tare = np.array(run_weigh(backend, profile, object_name, ai, seed=seed, tare=True, settings=cfg).samples)
    loaded = np.array(run_weigh(backend, profile, object_name, ai, seed=seed, settings=cfg).samples)
    th1, th2 = loaded[:, 2].mean(), loaded[:, 3].mean()
    # the torque map τ = Jᵀ F (domain.kinematics.jacobian): for the weight F = (0, -m·g) on the fingertip, motor 1
    # carries m·g·∂z/∂θ1, the same for every point of the distal link (it moves with the elbow): l1·cos θ1
    scale = G * float(kin.jacobian(th1, th2)[1, 0])
    if abs(scale) < 1e-3:
        raise WeighingFailed("the hold configuration puts the proximal link vertical; motor 1 cannot weigh there")
    d_tau = loaded[:, :2].mean(axis=0) - tare[:, :2].mean(axis=0)
    mass = float(d_tau[0] / scale)
    sem = math.sqrt(_block_sem(loaded[:, 0], cfg.blocks) ** 2 + _block_sem(tare[:, 0], cfg.blocks) ** 2)
    elbow_x = float(kin.elbow(th1)[0])
    lever = float(d_tau[1] / (G * mass)) if mass > 0 else float("nan")
    edge_x = float(kin.edge(th1, th2)[0])
    if mass < cfg.min_mass:
        raise WeighingFailed(f"{object_name!r} did not stay on the finger for the weighing (only {mass * 1e3:.1f} g "
                             "measured on it); this finger cannot weigh it", field="--object")
    if not min(elbow_x, edge_x) - 0.01 <= elbow_x + lever <= max(elbow_x, edge_x) + 0.01:
        raise WeighingFailed(f"the load of {object_name!r} acts {lever * 1e3:.0f} mm from the elbow, outside the "
                             "fingertip: it did not rest on the finger", field="--object")
    cat = spec.mass if catalog_mass is _CATALOG else catalog_mass
    return Weighing(object_name, mass, sem / abs(scale), cat, lever, len(loaded),
                    (float(tare[:, 0].mean()), float(tare[:, 1].mean())),
                    (float(loaded[:, 0].mean()), float(loaded[:, 1].mean())), (float(th1), float(th2)),
                    math.degrees(ai), seed, provenance(profile_hash=lp.hash, seed=seed, backend=backend.name))


# --- the mass calibration file (where it lives: flickctl.domain.profile.masses_path) ----------------------------
def shape_entry(spec) -> dict:
    """The shape fields of an object spec as unit strings, for the mass calibration file."""
    out = {"shape": spec.shape}
    for key in SHAPE_KEYS[1:]:  # the dimensions after the shape
        v = getattr(spec, key)
        if v is not None:
            out[key] = f"{v * 1e3:.2f} mm"
    return out


def write_mass(lp, weighing: Weighing, shape=None) -> Path:
    """Record a calibrated mass in the profile's mass calibration file (other entries and comments kept); ``shape``
    (an ObjectSpec) for an object the catalog lacks."""
    from ruamel.yaml import YAML

    path = lp.masses_path  # checked up front by calibration_mass (support.paths.check_output_file)
    yaml = YAML(typ="rt")
    data = yaml.load(path.read_text(encoding="utf-8")) if path.exists() else None
    if data is None:
        from ruamel.yaml.comments import CommentedMap

        data = CommentedMap()
        data.yaml_set_start_comment("Object masses weighed by the finger (flickctl calibrate mass --write); the "
                                    "profile loader\nreads them over the catalog's masses.")
    if data.get("masses") is None:
        data["masses"] = {}
    masses = data["masses"]
    entry = {}
    if shape is not None:  # an object the catalog lacks: the loader adds it with this shape
        entry.update(shape_entry(shape))
    masses[weighing.object] = {**entry, "mass": f"{weighing.mass_kg * 1e3:.2f} g",
                               "uncertainty": f"{weighing.uncertainty_kg * 1e3:.2f} g",
                               "catalog_mass": None if weighing.catalog_mass_kg is None else
                               f"{weighing.catalog_mass_kg * 1e3:.2f} g",
                               "seed": weighing.seed, "backend": weighing.provenance.get("backend"),
                               "profile_hash": weighing.provenance.get("profile_hash")}
    tmp = path.with_suffix(".yaml.tmp")
    with open(tmp, "w", encoding="utf-8") as fh:
        yaml.dump(data, fh)
    tmp.replace(path)
    return path
