"""Running throws: pick a backend, drive the controller, measure the outcome, record what produced it."""

from __future__ import annotations

import importlib
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from ..domain.outcome import Outcome, measure, operator_choices, outcome_from_operator
from ..domain.port import Backend
from ..domain.profile import LoadedProfile, load_profile
from ..errors import BackendError, FlickctlError, PlanningError
from ..support.provenance import provenance
from .controller import ThrowController, ThrowParams, run_placed_flick, run_throw
from .planning.planner import check_envelope
from .planning.service import make_plan, planned_angles
from .plots import planned_path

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
        provenance={**provenance(profile_hash=lp.hash, seed=seed, backend=backend.name),
                    "fidelity": backend.fidelity()},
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
    """An ``enter_outcome`` for a real cell: ``ask`` (the interface's prompt) asks the operator where the object
    landed until the answer is one of :func:`flickctl.domain.outcome.operator_choices`."""

    def enter(profile, target_bucket):
        choices = operator_choices(profile)
        while True:
            answer = ask(f"where did it land? ({' / '.join(choices)})").strip()
            if answer in choices:
                return outcome_from_operator(profile, answer, target_bucket)

    return enter


def run_throws(profile, object_name: str, alpha_i: float | None, alpha_f: float | None, arm_speed: float | None, *,
               backend: str = "sim", seed: int = 0, trials: int = 1, noise: bool = True, noise_file=None, trace=None,
               plot=None, video=None, on_result=None, hardware=None, emulate: bool = False, realtime: bool = False,
               enter_outcome=None, bucket: str | None = None, height: float | None = None,
               range_: float | None = None, stop=lambda: False, fidelity: str = "reference",
               planner: str = "flickctl", store=None, adapt: bool = True) -> list[dict]:
    """Throw ``trials`` times with fixed finger parameters; trial k uses seed + k.

    Each finished trial is handed to ``on_result`` (and appended to ``trace``) before the next one starts, so an
    interrupted run keeps what it finished. ``stop()`` is polled before each trial (the CLI sets it on Ctrl-C): when
    it is true no further trial starts. ``plot`` is drawn from the trials that finished, however the run ends (a
    stop, an exception, a KeyboardInterrupt). Returns the trials as JSON-ready dicts. ``store`` (a trial store's
    path): its campaign trials feed the flickctl planner's scoop model for a target (read only; throws are not
    recorded in it). ``adapt``: a bucket target is planned on the object's learned residuals in ``store`` (False:
    on the forward model as it is); the trials' provenance says which.
    """
    from ..support.paths import check_output_file

    for path, opt in ((trace, "--trace"), (plot, "--plot"), (video, "--video")):
        check_output_file(path, opt)
    settings = plant_settings(fidelity)
    if video is not None and fidelity != "reference":
        raise PlanningError("--video draws the finger, which the fast plant takes out of the simulation after "
                            "release; use --fidelity reference with --video")
    lp = profile if isinstance(profile, LoadedProfile) else load_profile(profile)
    plan = None
    predicted = None
    if bucket is not None or height is not None:
        if alpha_i is not None or alpha_f is not None:
            raise PlanningError("give either --alpha-i/--alpha-f or a target (--bucket, or --height/--range)")
        plan = make_plan(lp, object_name, bucket=bucket, height=height, range_=range_, arm_speed=arm_speed,
                         require_model=True, planner=planner, store=store, adapt=adapt)
        if plan["alpha_i_deg"] is None:
            raise PlanningError("the planner gave no finger parameters")
        alpha_i, alpha_f = planned_angles(lp, plan)
        arm_speed = plan["arm_speed_mps"]
        predicted = planned_path(plan)
    elif alpha_i is None or alpha_f is None:
        raise PlanningError("give --alpha-i and --alpha-f, or a target (--bucket, or --height/--range)")
    arm_speed = 0.0 if arm_speed is None else arm_speed
    check_params(lp, object_name, alpha_i, alpha_f, arm_speed)
    check_envelope(lp.profile, object_name)  # before any throw: an object the finger cannot carry (issue 12)
    noise_model = load_noise(noise_file, enabled=noise)
    params = ThrowParams(alpha_i, alpha_f, arm_speed,
                         approach_speed=None if plan is None else plan.get("approach_speed_mps"))
    if backend == "hardware" and not emulate and video is not None:
        raise PlanningError("--video renders the simulator's camera; it needs --backend sim or --emulate")
    recorder = None
    if video is not None:
        from ..sim.video import VideoRecorder

        recorder = VideoRecorder()
    out: list[dict] = []
    with_paths: list[dict] = []
    try:
        with make_backend(backend, lp, noise=noise_model, hardware=hardware, emulate=emulate,
                          realtime=realtime, settings=settings if backend == "sim" or emulate else None) as be:
            for k in range(trials):
                if stop():
                    break
                res = throw_once(be, lp, object_name, params, seed + k, enter_outcome=enter_outcome,
                                 on_step=_video_hook(recorder) if k == 0 and recorder is not None else None,
                                 target_bucket=bucket)
                res.plan = plan
                if plan is not None:  # the model that planned the throw is part of what produced it
                    res.provenance = {**res.provenance, "model_hash": plan["provenance"].get("model_hash")}
                    if plan.get("adapt") is not None:  # and whether online correction was on, with what state
                        res.provenance["adapt"] = {k: plan["adapt"].get(k) for k in (
                            "on", "applied", "trials", "landing_offset_rel", "landing_sd_rel", "landing_offset_m",
                            "landing_sd_m", "apex_offset_m", "apex_sd_m")}
                d = res.to_dict()
                d["noise"] = noise
                out.append(d)
                with_paths.append(res.to_dict(with_path=True))
                if trace is not None:
                    _append_trace(trace, res, first=(k == 0))
                if on_result is not None:
                    on_result(d)
                if k == 0 and recorder is not None:
                    recorder.save(video)
    finally:
        if plot is not None and with_paths:
            from .plots import plot_throw

            plot_throw(lp.profile, with_paths, plot, predicted=predicted,
                       title=f"{object_name}: alpha_i {math.degrees(alpha_i):.1f} deg, alpha_f "
                             f"{math.degrees(alpha_f):.1f} deg, arm {arm_speed:.2f} m/s")
    return out


def _append_trace(path, res, first: bool) -> None:
    import csv
    import io
    from dataclasses import asdict, fields

    from .controller import LogRow

    names = ["seed", *[f.name for f in fields(LogRow)]]
    buf = io.StringIO()  # one write per trial: an abort between trials leaves no half-written trial
    w = csv.DictWriter(buf, fieldnames=names)
    if first:
        w.writeheader()
    for row in res.controller.log.rows:
        w.writerow({"seed": res.seed, **asdict(row)})
    with open(path, "w" if first else "a", newline="") as fh:
        fh.write(buf.getvalue())


def _video_hook(recorder):
    """The recorder films the plant: the simulator itself, or the emulated cell's plant."""

    def hook(backend, state):
        recorder(backend.simulation(), state)

    return hook


def plant_settings(fidelity: str, **kw):
    """The plant's settings of ``fidelity`` (``--fidelity``: reference or fast, issue 18)."""
    from ..sim.plant import PlantSettings

    return PlantSettings.named(fidelity, **kw)
