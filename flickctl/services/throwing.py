"""Running throws: pick a backend, drive the controller, measure the outcome, record what produced it."""

from __future__ import annotations

import importlib
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from ..domain.outcome import Outcome, measure
from ..domain.port import Backend
from ..domain.profile import LoadedProfile
from ..errors import BackendError, FlickctlError
from ..support.provenance import provenance
from .controller import ThrowController, ThrowParams, run_placed_flick, run_throw

DEFAULT_NOISE_FILE = Path("simulation") / "noise.yaml"


def load_noise(path: str | Path | None, enabled: bool = True):
    """The noise model: none with ``enabled=False``; else ``path``, else simulation/noise.yaml, else the defaults."""
    from ..sim.noise import NoiseModel

    if not enabled:
        return NoiseModel.none()
    if path is not None:
        if not Path(path).exists():
            raise FlickctlError("file not found", file=str(path))
        return NoiseModel.from_file(path)
    if DEFAULT_NOISE_FILE.exists():
        return NoiseModel.from_file(DEFAULT_NOISE_FILE)
    return NoiseModel.default()


#: the backends by name, as python-can's interface table (``can.interfaces.BACKENDS``): the module and the factory
#: ``factory(lp, *, noise, settings, hardware, emulate, realtime) -> Backend``, imported only when chosen (a backend's
#: dependencies, pybullet or python-can, load only for it)
BACKENDS: dict[str, tuple[str, str]] = {
    "sim": ("flickctl.sim", "open_backend"),
    "hardware": ("flickctl.hardware.cell", "open_from_profile"),
}


def make_backend(name: str, lp: LoadedProfile, noise=None, settings=None, *, hardware=None, emulate: bool = False,
                 realtime: bool = False) -> Backend:
    """The backend ``name`` of :data:`BACKENDS` for this profile. ``sim``: the pybullet plant. ``hardware``: the
    cell's drivers (``hardware`` is the hardware file), on the real devices or, with ``emulate``, on an emulated cell
    driven by the plant (``realtime`` paces it like a cell)."""
    if name not in BACKENDS:
        raise BackendError(f"unknown backend {name!r}; available: {', '.join(BACKENDS)}", field="--backend")
    module, factory = BACKENDS[name]
    open_backend = getattr(importlib.import_module(module), factory)
    return open_backend(lp, noise=noise, settings=settings, hardware=hardware, emulate=emulate, realtime=realtime)


@dataclass
class ThrowResult:
    object: str
    params: ThrowParams
    seed: int
    outcome: Outcome
    controller: ThrowController
    sim_time_s: float
    wall_time_s: float
    provenance: dict
    plan: dict | None = None
    extra: dict = field(default_factory=dict)

    def to_dict(self, with_path: bool = False) -> dict:
        d = {
            "object": self.object,
            "alpha_i_deg": math.degrees(self.params.alpha_i),
            "alpha_f_deg": math.degrees(self.params.alpha_f),
            "arm_speed_mps": self.params.arm_speed,
            "approach_speed_mps": self.controller.approach_speed,
            **self.outcome.to_dict(with_path=with_path),
            "events": dict(self.controller.log.events),
            "arm_speed_at_flick_mps": self.controller.flick_arm_speed,
            "seed": self.seed,
            "sim_time_s": self.sim_time_s,
            "wall_time_s": self.wall_time_s,
            "provenance": self.provenance,
        }
        if self.plan is not None:
            d["plan"] = self.plan
        d.update(self.extra)
        return d


def throw_once(backend: Backend, lp: LoadedProfile, object_name: str, params: ThrowParams, seed: int,
               target_bucket: str | None = None, on_step: Callable | None = None,
               enter_outcome: Callable | None = None, placed: bool = False) -> ThrowResult:
    """One throw on a connected backend; ``placed``: the paper's calibration flick instead (the object placed on the
    finger at (α_s, δ_s), arm still, no scoop)."""
    profile = lp.profile
    t0 = time.perf_counter()
    run = run_placed_flick if placed else run_throw
    ctl, state = run(backend, profile, object_name, params, seed=seed, on_step=on_step)
    wall = time.perf_counter() - t0
    flight = backend.flight
    if flight is None and ctl.state.value == "done":
        if enter_outcome is None:
            raise BackendError(f"backend {backend.name!r} cannot see where the object landed; run interactively to "
                               "enter it (bucket / short / long / bar) or import a Tracker file")
        outcome = enter_outcome(profile, target_bucket)
    else:
        outcome = measure(profile, ctl.state.value, flight, target_bucket, abort_reason=ctl.abort_reason)
    return ThrowResult(
        object=object_name,
        params=params,
        seed=seed,
        outcome=outcome,
        controller=ctl,
        sim_time_s=state.t,
        wall_time_s=wall,
        provenance=provenance(profile_hash=lp.hash, seed=seed, backend=backend.name),
        extra={} if backend.timing is None else {"loop_timing": backend.timing.summary()},
    )


def check_params(lp: LoadedProfile, object_name: str, alpha_i: float, alpha_f: float, arm_speed: float) -> None:
    """Reject commands outside the profile's commandable ranges with a message naming the option."""
    p = lp.profile
    p.object(object_name)
    f = p.finger
    for opt, val, (lo, hi) in (("--alpha-i", alpha_i, f.alpha_i_range), ("--alpha-f", alpha_f, f.alpha_f_range)):
        if not lo - 1e-9 <= val <= hi + 1e-9:
            raise FlickctlError(
                f"{math.degrees(val):.2f} deg is outside the commandable range "
                f"{math.degrees(lo):.1f}..{math.degrees(hi):.1f} deg (finger.{opt[2:].replace('-', '_')}_range)",
                file=str(lp.path), field=opt)
    if not 0.0 <= arm_speed <= p.arm.max_speed:
        raise FlickctlError(f"{arm_speed:.3f} m/s is outside 0..{p.arm.max_speed:.3f} m/s (arm.max_speed)",
                            file=str(lp.path), field="--arm-speed")


def operator_outcome(ask: Callable[[str], str]):
    """An ``enter_outcome`` for a real cell: the operator says where the object landed."""

    def enter(profile, target_bucket):
        names = [b.name for b in profile.cell.buckets]
        choices = [*names, "short", "long", "bar", "none"]
        while True:
            answer = ask(f"where did it land? ({' / '.join(choices)})").strip()
            if answer in choices:
                break
        if answer in names:
            b = profile.cell.bucket(answer)
            return Outcome("in_bucket", scooped=True, bucket=answer, target_bucket=target_bucket,
                           landing_x_m=b.range, landing_body=answer, bar_cleared=True)
        kind = {"bar": "hit_bar", "none": "no_launch"}.get(answer, answer)
        return Outcome(kind, scooped=True, target_bucket=target_bucket,
                       bar_cleared=False if kind == "hit_bar" else None)

    return enter
