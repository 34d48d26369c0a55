"""Campaigns (``flickctl batch``): a YAML file of cells (object × target) × trials, run into the trial store.

Format (pydantic, unknown keys are errors)::

    name: table2
    profile: ../lab.yaml          # relative to the campaign file
    backend: sim
    trials: 10                    # per cell
    base_seed: 2000               # trial k of the campaign uses seed base_seed + k, whatever the workers
    planner: model                # planner variant: 'model' (step 1 learned, step 2 ballistic)
    open_table: false             # true: no bar or buckets (Table I measures free flights)
    paper_table: table2           # print the paper's numbers beside ours: table1 | table2 | null
    cells:
      - {object: disc24, bucket: bucket1}                         # planned throw into a bucket
      - {object: disc24, height: 30 cm, range: 30 cm, arm_speed: 0.2 m/s}   # planned to a target
      - {object: disc24, alpha_i: 20 deg, alpha_f: 0 deg, arm_speed: 0.5 m/s}  # fixed finger parameters
      - {object: disc24, bucket: bucket1, world: {mass: 26.4 g}}  # the plant's disc weighs 10 % over the catalog

``world:`` (backend sim only) changes the simulated object of a cell (its mass, centre-of-mass offset, drag
coefficient) while the planner and the controller keep the catalog's: a wrong catalog with a known truth.

Every trial is committed to the store when it finishes; ``--resume ID`` runs only the missing ones, with the seeds
they were planned with, so an interrupted campaign ends with the same results as an uninterrupted one.
"""

from __future__ import annotations

import math
import signal
from collections.abc import Callable
from pathlib import Path
from typing import Annotated, Literal, TypeAlias

from pydantic import (
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    PlainSerializer,
    ValidationError,
    ValidationInfo,
    model_validator,
)

from ..domain.profile import (
    ALPHA_MAX_DEG,
    ARM_SPEED_MAX,
    BAR_HEIGHT_MAX,
    OBJECT_MASS_BOUND,
    RANGE_MAX,
    LoadedProfile,
    ObjectSpec,
    format_validation_error,
    load_profile,
    validate_file,
)
from ..domain.units import FILE_CONTEXT, Angle, Length, Speed, parse_quantity, within
from ..errors import FlickctlError, PlanningError
from ..support.yamlfile import plain, read_yaml
from .planning.service import load_model, make_plan, planned_angles


class CampaignError(FlickctlError):
    """A campaign file that cannot be used."""


def _unit_in_file(dimension: str):
    """The parser of a quantity that must carry its unit in a campaign file ("26.4 g", "2 mm"), SI floats in code:
    a world override states the truth a correction is measured against, and a bare 0.0264 next to the profile's
    "24 g" is too easily grams read as kilograms."""

    def parse(v: object, info: ValidationInfo) -> float:
        ctx = info.context
        in_file = isinstance(ctx, dict) and ctx.get("source") == FILE_CONTEXT["source"]
        return parse_quantity(v, dimension, require_unit=in_file)

    return parse


_FileMass: TypeAlias = Annotated[float, BeforeValidator(_unit_in_file("mass")),
                                 PlainSerializer(lambda v: float(v), return_type=float)]
_FileLength: TypeAlias = Annotated[float, BeforeValidator(_unit_in_file("length")),
                                   PlainSerializer(lambda v: float(v), return_type=float)]


class WorldOverride(BaseModel):
    """A cell's ``world:``: the simulated object differs from the catalog's in these fields (the plant builds it;
    the planner and the controller still read the catalog), so that a correction can be measured against a known
    truth (issue 17). Unset fields keep the catalog's value."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    mass: Annotated[_FileMass, Field(gt=0), OBJECT_MASS_BOUND] | None = Field(
        None, description="The plant's object mass, with its unit ('26.4 g') [kg].")
    com_offset: tuple[_FileLength, _FileLength] | None = Field(
        None, description="The plant's centre-of-mass offset (x, y) from the geometric centre, with units "
        "(['2 mm', '0 mm']) [m].")
    # the catalog's bound (ObjectSpec.drag_coefficient)
    drag_coefficient: Annotated[float, Field(ge=0), within(
        "dimensionless", hi=3.0, why="bluff bodies have drag coefficients of 1-2.3 (a flat plate 1.17)")] | None = \
        Field(None, description="The plant's drag coefficient of the broad face.")

    @model_validator(mode="after")
    def _something(self) -> WorldOverride:
        if self.mass is None and self.com_offset is None and self.drag_coefficient is None:
            raise ValueError("world: names at least one of mass, com_offset, drag_coefficient")
        return self

    def fields(self) -> dict:
        """The overridden fields, SI and JSON-ready (what the trial records)."""
        return self.model_dump(mode="json", exclude_none=True)

    def apply(self, spec: ObjectSpec) -> ObjectSpec:
        """``spec`` (the catalog's object) with these fields, validated as an object (a centre of mass outside
        the object is refused); raises ``ValidationError``."""
        return ObjectSpec.model_validate({**spec.model_dump(), **self.fields()})


def world_object(lp: LoadedProfile, name: str, world: dict | WorldOverride) -> ObjectSpec:
    """The object the plant builds for a cell with a ``world:`` override: the simulated world's ``name`` (the
    catalog's own mass, not a calibrated one) with the override's fields."""
    w = world if isinstance(world, WorldOverride) else WorldOverride.model_validate(world)
    return w.apply(lp.world.object(name))


class TableCell(BaseModel):
    """One cell of the campaign's results table (an entry of ``cells:``): an object and one target, thrown
    ``trials`` times; the report's rows are these cells (``cell_index``). Not the robot cell, nor its layout
    (:class:`flickctl.domain.profile.Layout`)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    object: str = Field(description="Object name from the profile's catalog.")
    bucket: str | None = Field(None, description="Target bucket (planned throw).")
    # bounds as the profile's (a table-top cell, the arm's tool speed, a forward blade); the planner also refuses a
    # target beyond the finger model's calibrated flights
    height: Annotated[Length, Field(gt=0), within("length", hi=BAR_HEIGHT_MAX, why="a table-top cell under a lab "
                                                  "ceiling; the flicks reach below 1 m")] | None = Field(
        None, description="Target apex (planned throw to an explicit target) [m].")
    range: Annotated[Length, Field(gt=0), within("length", hi=RANGE_MAX, why="a table-top cell")] | None = Field(
        None, description="Target stationary range, with height [m].")
    arm_speed: Annotated[Speed, within("speed", -ARM_SPEED_MAX, ARM_SPEED_MAX, why="a table-top arm's tool "
                                       "speed")] | None = Field(
        None, description="Arm speed for an explicit target or fixed parameters [m/s].")
    alpha_i: Annotated[Angle, within("angle", -math.radians(ALPHA_MAX_DEG), math.radians(ALPHA_MAX_DEG),
                                     why="beyond ±90° the blade points backwards")] | None = Field(
        None, description="Fixed α_i (no planning) [rad]; with its unit ('20 deg').")
    alpha_f: Annotated[Angle, within("angle", -math.radians(ALPHA_MAX_DEG), math.radians(ALPHA_MAX_DEG),
                                     why="beyond ±90° the blade points backwards")] | None = Field(
        None, description="Fixed α_f (no planning) [rad]; with its unit ('0 deg').")
    world: WorldOverride | None = Field(
        None, description="The simulated object differs from the catalog's (mass, com_offset, drag_coefficient); "
        "the planner plans with the catalog's. Backend sim only.")

    @model_validator(mode="after")
    def _one_target(self) -> TableCell:
        kinds = [self.bucket is not None, self.height is not None or self.range is not None,
                 self.alpha_i is not None or self.alpha_f is not None]
        if sum(kinds) != 1:
            raise ValueError("a cell has exactly one target: bucket, or height and range, or alpha_i and alpha_f")
        if kinds[1] and (self.height is None or self.range is None):
            raise ValueError("an explicit target needs both height and range")
        if kinds[2] and (self.alpha_i is None or self.alpha_f is None):
            raise ValueError("fixed finger parameters need both alpha_i and alpha_f")
        if kinds[0] and self.arm_speed is not None:
            raise ValueError("a bucket target plans its own arm speed; drop arm_speed")
        return self

    def target(self) -> dict:
        """The cell's planned-trial target; with a ``world:`` override, its fields under ``world`` (SI), so the
        override is part of every planned trial the store checks a recorded trial against."""
        world = {} if self.world is None else {"world": self.world.fields()}
        if self.bucket is not None:
            return {"bucket": self.bucket, **world}
        if self.height is not None:
            return {"height_m": self.height, "range_m": self.range, "arm_speed_mps": self.arm_speed or 0.0, **world}
        assert self.alpha_i is not None and self.alpha_f is not None  # _one_target: the third kind has both
        return {"alpha_i_deg": math.degrees(self.alpha_i), "alpha_f_deg": math.degrees(self.alpha_f),
                "arm_speed_mps": self.arm_speed or 0.0, **world}


class Campaign(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    name: str = Field(min_length=1, description="Campaign name.")
    profile: str = Field(description="Cell profile, relative to the campaign file.")
    backend: Literal["sim", "hardware"] = Field("sim", description="Backend: the pybullet plant, or the hardware "
                                                "drivers (on the emulated cell with emulate: true).")
    emulate: bool = Field(False, description="With backend hardware: the emulated cell instead of the real devices.")
    hardware: str | None = Field(None, description="Hardware file, relative to the campaign file (default "
                                 "hardware/cell.yaml).")
    trials: int = Field(gt=0, description="Trials per cell.")
    base_seed: int = Field(0, ge=0, description="Trial k uses seed base_seed + k.")
    planner: Literal["flickctl", "paper", "model"] = Field(
        "flickctl", description="Planner: flickctl (the command with the highest odds of landing in the bucket), "
        "paper (the paper's two steps, Sec. IV-C, the baseline) or model (the calibrated look-up cascade).")
    open_table: bool = Field(False, description="Throw on the open table (no bar or buckets).")
    adapt: bool = Field(True, description="Online correction (issue 17): the flickctl planner plans each bucket "
                        "trial on the forward model corrected by its object's residuals, learned from every earlier "
                        "trial with a known landing (flickctl objects); false plans every trial of a cell alike.")
    paper_table: Literal["table1", "table2"] | None = Field(None, description="Paper table to compare with.")
    cells: list[TableCell] = Field(min_length=1, description="Object × target cells of the results table.")


def load_campaign(path: str | Path, trials: int | None = None,
                  profile: str | Path | None = None) -> tuple[Campaign, LoadedProfile, str]:
    """Read and validate a campaign file, its profile (``profile`` overrides the file's) and every cell's object and
    bucket."""
    p = Path(path)
    data = read_yaml(p)
    if not isinstance(data, dict):
        raise CampaignError("a campaign must be a YAML mapping", file=str(p))
    camp = validate_file(Campaign, plain(data), str(p))
    if trials is not None:
        if trials <= 0:
            raise CampaignError("--trials must be positive", file=str(p), field="trials")
        camp = camp.model_copy(update={"trials": trials})
    if profile is not None:
        lp = load_profile(profile)
    else:
        lp = load_profile((p.parent / camp.profile).resolve() if not Path(camp.profile).is_absolute()
                          else camp.profile)
    names = {b.name for b in lp.profile.cell.buckets}
    for i, c in enumerate(camp.cells):
        if c.object not in lp.profile.objects:
            raise CampaignError(f"unknown object {c.object!r}; the catalog has {', '.join(sorted(lp.profile.objects))}",
                                file=str(p), field=f"cells[{i}].object")
        if c.bucket is not None and c.bucket not in names:
            raise CampaignError(f"unknown bucket {c.bucket!r}; the cell has {', '.join(sorted(names))}",
                                file=str(p), field=f"cells[{i}].bucket")
        f, vmax = lp.profile.finger, lp.profile.arm.max_speed
        for key, v, (lo, hi) in (("alpha_i", c.alpha_i, f.alpha_i_range), ("alpha_f", c.alpha_f, f.alpha_f_range)):
            if v is not None and not lo - 1e-9 <= v <= hi + 1e-9:  # fixed finger parameters the finger cannot take
                raise CampaignError(f"{math.degrees(v):.1f} deg is outside the commandable range {math.degrees(lo):.1f}"
                                    f"..{math.degrees(hi):.1f} deg (finger.{key}_range)", file=str(p),
                                    field=f"cells[{i}].{key}")
        if c.arm_speed is not None and abs(c.arm_speed) > vmax:
            raise CampaignError(f"{c.arm_speed:.3f} m/s exceeds the arm's limit {vmax:.3f} m/s (arm.max_speed)",
                                file=str(p), field=f"cells[{i}].arm_speed")
        if c.world is not None:
            _check_world(camp, lp, c.object, c.world, str(p), f"cells[{i}].world")
    if camp.hardware is not None and not Path(camp.hardware).is_absolute():
        camp = camp.model_copy(update={"hardware": str((p.parent / camp.hardware).resolve())})
    return camp, lp, p.read_text(encoding="utf-8")


def _check_world(camp: Campaign, lp: LoadedProfile, name: str, world: WorldOverride, file: str | None,
                 field: str) -> None:
    """A ``world:`` override the plant can build: on the simulated backend, as a valid object."""
    if camp.backend != "sim":
        raise CampaignError("a world: override changes the simulated object, and backend hardware throws a real one "
                            "(or the emulated cell's, which has no override); a real object cannot be overridden: "
                            "use backend: sim", file=file, field=field)
    try:
        world_object(lp, name, world)
    except ValidationError as e:
        err = format_validation_error(e, file or "campaign", ObjectSpec)
        sub = err.field if err.field and err.field != "(top level)" else ""
        raise CampaignError(f"the plant's {name} would be {err.reason}", file=file,
                            field=field + (f".{sub}" if sub else "")) from None


def planned_trials(camp: Campaign) -> list[dict]:
    out = []
    k = 0
    for ci, c in enumerate(camp.cells):
        for _ in range(camp.trials):
            out.append({"trial_index": k, "cell_index": ci, "object": c.object, "target": c.target(),
                        "seed": camp.base_seed + k})
            k += 1
    return out


def cell_plans(camp: Campaign, lp: LoadedProfile, model=None, store=None, models=None) -> list[dict]:
    """Finger parameters and arm speed per cell (planned once; the same for every trial of a cell). ``model``: the
    profile's finger model if already loaded (else loaded when a cell needs it); ``store``: the trial store whose
    trials' scoop outcomes the flickctl planner's scoop model takes in (``odds.odds_models``)."""

    plans = []
    for i, c in enumerate(camp.cells):
        if c.alpha_i is not None:
            plans.append({"alpha_i": c.alpha_i, "alpha_f": c.alpha_f, "arm_speed": c.arm_speed or 0.0, "plan": None,
                          "approach_speed": None})
            continue
        if model is None:
            model = load_model(lp, required=True)
        try:
            plan = make_plan(lp, c.object, bucket=c.bucket, height=c.height, range_=c.range, arm_speed=c.arm_speed,
                             model=model, planner=camp.planner, store=store, adapt=camp.adapt, models=models)
        except PlanningError as e:  # name the campaign's field, not the command line's
            field = {"--height": "height", "--range": "range", "--arm-speed": "arm_speed"}.get(e.field or "")
            raise PlanningError(e.reason, file=e.file, field=f"cells[{i}]" + (f".{field}" if field else "")) from None
        ai, af = planned_angles(lp, plan)
        plans.append({"alpha_i": ai, "alpha_f": af, "arm_speed": plan["arm_speed_mps"], "plan": plan,
                      "approach_speed": plan.get("approach_speed_mps")})
    return plans


_worker: dict = {}


def _init_worker(lp: LoadedProfile, open_table: bool, backend: dict | None = None, *, child: bool = True) -> None:
    """Set up a trial runner. ``child``: this is a worker process of ours, so Ctrl-C (which the terminal sends to the
    whole process group) is ignored here: it is the parent's, which stops after the trials in flight. The in-process
    runner (one worker) passes ``child=False`` and leaves the caller's signal handling alone."""
    if child:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    _worker.clear()
    _worker.update(lp=lp, open_table=open_table, backend=backend or {"name": "sim"})


def _close_worker() -> None:
    plant = _worker.pop("plant", None)
    if plant is not None:
        plant.disconnect()


def _run_trial(job: dict) -> dict:
    from ..sim.noise import NoiseModel
    from ..sim.plant import PlantSettings
    from .controller import ThrowParams
    from .throwing import make_backend, throw_once

    lp = _worker["lp"]
    plant = _worker.get("plant")
    spec = _worker["backend"]
    world = job["target"].get("world")
    if world is not None and spec["name"] != "sim":  # load_campaign refuses it; this is for a Campaign built in code
        raise CampaignError("a world: override changes the simulated object; a real object cannot be overridden: "
                            "use backend: sim", field=f"cells[{job['cell_index']}].world")
    settings = PlantSettings.named(spec.get("fidelity", "reference"), obstacles=not _worker["open_table"])
    if plant is None:
        plant = make_backend(spec["name"], lp, noise=NoiseModel.default(), settings=settings,
                             hardware=spec.get("hardware"), emulate=spec.get("emulate", False))
        plant.connect()
        _worker["plant"] = plant
    if spec["name"] == "sim":
        from ..sim.plant import BulletPlant

        assert isinstance(plant, BulletPlant)  # the sim backend is the pybullet plant
        # the cell's world: override: the plant builds this object, the controller and the plan keep the catalog's
        plant.world_objects = {} if world is None else {job["object"]: world_object(lp, job["object"], world)}
    target_bucket = job["target"].get("bucket")
    enter = None
    if spec["name"] == "hardware" and not spec.get("emulate"):
        from .throwing import operator_outcome

        enter = operator_outcome(input)
    r = throw_once(plant, lp, job["object"], ThrowParams(job["alpha_i"], job["alpha_f"], job["arm_speed"],
                                                         approach_speed=job.get("approach_speed")),
                   job["seed"], target_bucket=target_bucket, enter_outcome=enter)
    r.plan = job.get("plan")
    if world is not None:  # what the plant threw, beside what the plan assumed
        r.provenance = {**r.provenance, "world": world}
    adapted = (r.plan or {}).get("adapt")
    if adapted is not None:  # whether online correction was on, and the residual's state the plan used
        r.provenance = {**r.provenance, "adapt": {k: adapted.get(k) for k in (
            "on", "applied", "trials", "landing_offset_rel", "landing_sd_rel", "landing_offset_m", "landing_sd_m",
            "apex_offset_m", "apex_sd_m")}}
    d = r.to_dict()
    path = r.outcome.path
    d["path"] = [list(p) for p in path[:: max(1, len(path) // 150)]] if path else []
    return d


def died_result(job: dict, lp: LoadedProfile, backend: str, reason: str, wall_time_s: float) -> dict:
    """The stored result of a trial whose worker process died under it (segfault, OOM kill, os._exit): outcome
    ``aborted`` with ``abort_reason`` saying how it died, in the same fields as a thrown trial's result."""
    from ..domain.outcome import Outcome
    from ..support.provenance import provenance

    d = {"object": job["object"], "alpha_i_deg": math.degrees(job["alpha_i"]),
         "alpha_f_deg": math.degrees(job["alpha_f"]), "arm_speed_mps": job["arm_speed"],
         **Outcome("aborted", scooped=False, target_bucket=job["target"].get("bucket"),
                   abort_reason=reason).to_dict(),
         "events": {}, "arm_speed_at_flick_mps": None, "seed": job["seed"], "sim_time_s": None,
         "wall_time_s": wall_time_s, "provenance": provenance(profile_hash=lp.hash, seed=job["seed"], backend=backend),
         "path": []}
    if job.get("plan") is not None:
        d["plan"] = job["plan"]
    return d


def run_campaign(store, campaign_id: str, camp: Campaign, lp: LoadedProfile, *, workers: int = 1,
                 engine: str = "local", address: str | None = None, on_trial: Callable[[dict], None] | None = None,
                 stop: Callable[[], bool] = lambda: False, plans: list[dict] | None = None,
                 fidelity: str = "reference", adapt_models=None, adapt_model=None) -> int:
    """Run the missing trials of a campaign; every finished trial is committed before the next result is taken.

    Returns the number of trials run. ``stop()`` is polled between trials (the CLI sets it on Ctrl-C): the trials in
    flight finish and are recorded, no new ones start, and the campaign ends ``interrupted``. ``plans``: the
    campaign's ``cell_plans`` if already made. This function installs no signal handlers; the caller owns SIGINT.

    The campaign's status says how the run ended: ``finished`` (every planned trial recorded), ``interrupted``
    (stopped, or a KeyboardInterrupt: a second Ctrl-C), or ``failed`` (an exception, whose text is stored in the
    campaign's ``error``). A worker process that dies mid-trial does not fail the campaign: that trial is recorded
    as ``aborted`` with ``abort_reason`` "worker died: ..." (see :func:`died_result`), a new worker takes the rest,
    and a campaign whose every trial is recorded is ``finished``, with that trial counted as a failure.

    Online correction (``camp.adapt``, issue 17; ``adapt_models``: the (tumble, scoop) models the campaign was
    planned with; ``adapt_model``: the finger model the caller read, else it is read here): each bucket trial of the
    flickctl planner is planned just before it starts, on the residuals its object's earlier trials taught
    (:class:`_Adapt`), and its own observation is recorded with it. A trial's plan then depends on the trials of the
    same object before it, in the campaign's order, and on nothing else: so the trials of one object run one at a
    time in that order (each starts when the one before it is recorded), trials of other objects beside them, and
    ``--workers N`` gives the results of ``--workers 1``.
    """
    missing = store.missing_trials(campaign_id)
    if not missing:
        if store.campaign(campaign_id)["status"] != "finished":
            store.set_status(campaign_id, "finished")
        return 0
    if engine == "ray" and camp.backend != "sim":
        raise CampaignError("--engine ray runs simulated campaigns only", field="--engine")
    if plans is None:
        plans = cell_plans(camp, lp)
    gate = None
    if camp.adapt and camp.planner == "flickctl":
        gate = _Adapt(store, camp, lp, plans, adapt_models, adapt_model)
    if gate is not None and not gate.cells:
        gate = None
    jobs = []
    for t in missing:
        p = plans[t["cell_index"]]
        jobs.append({**t, "alpha_i": p["alpha_i"], "alpha_f": p["alpha_f"], "arm_speed": p["arm_speed"],
                     "approach_speed": p.get("approach_speed"), "plan": p["plan"]})
    ran = 0
    backend = {"name": camp.backend, "emulate": camp.emulate, "hardware": camp.hardware, "fidelity": fidelity}
    if camp.backend == "hardware" and not camp.emulate:
        workers = 1  # a real cell is one cell, and its operator answers in this terminal

    def record(job, result):
        nonlocal ran
        residual = None if gate is None else gate.observation(job, result)
        store.record_trial(campaign_id, {k: job[k] for k in ("trial_index", "cell_index", "object", "target", "seed")},
                           result, result.get("wall_time_s", 0.0), residual=residual)
        if gate is not None:
            gate.release(job)
        ran += 1
        if on_trial:
            on_trial({**result, "trial_index": job["trial_index"], "cell_index": job["cell_index"]})

    def died(job, reason, wall):
        record(job, died_result(job, lp, camp.backend, reason, wall))

    store.set_status(campaign_id, "running")
    try:
        if engine == "ray":
            _run_ray(jobs, lp, camp.open_table, address, record, stop, gate)
        elif workers <= 1:
            _init_worker(lp, camp.open_table, backend, child=False)
            try:
                for job in jobs:
                    if stop():
                        break
                    if gate is not None:
                        gate.prepare(job)
                    record(job, _run_trial(job))
            finally:
                _close_worker()
        else:
            _run_pool(jobs, workers, (lp, camp.open_table, backend), record, died, stop, gate)
    except Exception as e:
        _end(store, campaign_id, "failed", e)
        raise
    except BaseException as e:  # KeyboardInterrupt (a second Ctrl-C), SystemExit
        _end(store, campaign_id, "interrupted", e)
        raise
    done = store.campaign(campaign_id)
    store.set_status(campaign_id, "finished" if done["missing_trials"] == 0 else "interrupted")
    return ran


def _end(store, campaign_id: str, status: str, exc: BaseException) -> None:
    """Record how a run that raised ended, without hiding what it raised if the store cannot take the status."""
    if isinstance(exc, FlickctlError):
        text = exc.message
    elif isinstance(exc, KeyboardInterrupt):
        text = "aborted (Ctrl-C twice)"
    else:
        text = f"{type(exc).__name__}: {exc}"
    try:
        store.set_status(campaign_id, status, error=text)
    except Exception as e:  # noqa: BLE001 - the original error is what the user must see; this one rides along
        exc.add_note(f"(campaign {campaign_id} could not be marked {status}: {e})")


class _Adapt:
    """Online correction in a campaign (issue 17): which jobs it plans (the flickctl planner's bucket cells), the plan
    of each just before it starts (on its object's residuals as the store holds them then, with the tumble and scoop
    models the campaign was planned with), the observation each finished trial adds, and the order: a job waits
    while another job of its object is in flight."""

    def __init__(self, store, camp: Campaign, lp: LoadedProfile, plans: list[dict], models, model=None):
        """``model``: the profile's finger model if the caller read it already (else read here when a job needs
        it)."""
        from .planning.service import load_model

        self.store, self.camp, self.lp = store, camp, lp
        self.cells = {i for i, (c, p) in enumerate(zip(camp.cells, plans, strict=True))
                      if c.bucket is not None and (p.get("plan") or {}).get("adapt") is not None}
        self.busy: set[str] = set()
        self.model = (model if model is not None else load_model(lp, required=True)) if self.cells else None
        if models is None and self.cells:
            from .planning.odds import odds_models

            models = odds_models(lp, model=self.model, store=None)
        self.models = models
        self.measured = camp.backend == "sim" or camp.emulate

    def ready(self, job: dict) -> bool:
        return job["cell_index"] not in self.cells or job["object"] not in self.busy

    def prepare(self, job: dict) -> None:
        """Plan the job on its object's residuals now (its object is then in flight until :meth:`release`)."""
        if job["cell_index"] not in self.cells:
            return
        from .planning.adapt import cell_name, object_state
        from .planning.odds import launch_offsets

        self.busy.add(job["object"])
        c = self.camp.cells[job["cell_index"]]
        state = object_state(self.lp, c.object, self.store.residual_observations(cell_name(self.lp), c.object),
                             self.model, launch_offsets(self.lp))
        plan = make_plan(self.lp, c.object, bucket=c.bucket, model=self.model, planner="flickctl", residual=state,
                         models=self.models)
        ai, af = planned_angles(self.lp, plan)
        job.update(alpha_i=ai, alpha_f=af, arm_speed=plan["arm_speed_mps"],
                   approach_speed=plan.get("approach_speed_mps"), plan=plan)

    def release(self, job: dict) -> None:
        if job["cell_index"] in self.cells:
            self.busy.discard(job["object"])

    def observation(self, job: dict, result: dict) -> dict | None:
        """The row the finished trial adds to its object's residuals (None when it says nothing)."""
        if job["cell_index"] not in self.cells:
            return None
        from .planning.adapt import residual_row

        if self.model is None:
            return None
        return residual_row(self.lp, job["object"], result, self.model.hash, measured=self.measured)


def _next_job(pending, gate) -> dict | None:
    """The first pending job that may start now (removed from ``pending``), or None."""
    if gate is None:
        return pending.popleft() if pending else None
    for k, job in enumerate(pending):
        if gate.ready(job):
            del pending[k]
            return job
    return None


# ------------------------------------------------------------------------------------------------- the worker pool
#
# One job at a time per worker process, over its own Pipe; the parent waits on every busy worker's pipe and its
# process sentinel (multiprocessing.connection.wait), so a worker that dies (segfault, OOM kill, os._exit) is seen at
# once: its trial is recorded as aborted and a fresh worker takes the remaining jobs. multiprocessing.Pool would hang
# on such a death (the task's result never arrives), and concurrent.futures fails every task in flight with
# BrokenProcessPool. Which worker runs a trial does not matter: a trial's result depends on its job (seed, plan) only.

_STOP_TIMEOUT_S = 10.0  # a worker told to stop gets this long to close its plant before it is killed


def _worker_main(conn, initargs: tuple) -> None:
    import pickle
    import traceback

    _init_worker(*initargs)  # ignores SIGINT, then it may arrive: the parent blocked it around the fork
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})
    try:
        while True:
            try:
                job = conn.recv()
            except (EOFError, OSError):  # the parent is gone
                return
            if job is None:
                return
            msg: tuple
            try:
                msg = ("ok", _run_trial(job))
            except BaseException as e:  # noqa: BLE001 - every failure goes back to the parent, which raises it
                text = traceback.format_exc()
                try:
                    pickle.loads(pickle.dumps(e))
                    msg = ("error", e, text)
                except Exception:  # noqa: BLE001 - an exception that does not pickle travels as its text
                    msg = ("error", None, text)
            try:
                conn.send(msg)
            except (BrokenPipeError, OSError):  # the parent is gone
                return
    finally:
        _close_worker()


class _Worker:
    def __init__(self, ctx, initargs: tuple):
        self.conn, child = ctx.Pipe()
        # block SIGINT across the fork: the child must not run the parent's handler before it ignores Ctrl-C
        old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
        try:
            self.proc = ctx.Process(target=_worker_main, args=(child, initargs), name="flickctl-worker", daemon=True)
            self.proc.start()
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, old)
        child.close()
        self.job: dict | None = None
        self.t0 = 0.0

    def death(self) -> str:
        self.proc.join(_STOP_TIMEOUT_S)
        code = self.proc.exitcode
        if code is None:
            self.proc.kill()
            self.proc.join()
            return "worker died: it closed its pipe and was killed"
        if code < 0:
            try:
                name = signal.Signals(-code).name
            except ValueError:
                name = "unknown signal"
            return f"worker died: killed by signal {-code} ({name})"
        return f"worker died: exit code {code}"

    def close(self, force: bool) -> None:
        if not force and self.proc.is_alive():
            try:
                self.conn.send(None)
            except OSError:
                pass  # it died on its own: joined below
            self.proc.join(_STOP_TIMEOUT_S)
        if self.proc.is_alive():
            self.proc.kill()
        self.proc.join()
        self.conn.close()


def _run_pool(jobs: list[dict], workers: int, initargs: tuple, record, died, stop, gate=None) -> None:
    import multiprocessing as mp
    import time
    from collections import deque
    from multiprocessing.connection import wait

    ctx = mp.get_context("fork")
    pending = deque(jobs)
    pool: list[_Worker] = []
    failed = True
    try:
        while True:
            while pending and not stop():
                w = next((w for w in pool if w.job is None), None)
                if w is not None and not w.proc.is_alive():  # died idle: it held no trial
                    pool.remove(w)
                    w.close(force=True)
                    continue
                if w is None and len(pool) >= workers:
                    break
                job = _next_job(pending, gate)
                if job is None:  # every pending trial waits for one in flight (online correction's order)
                    break
                if w is None:
                    w = _Worker(ctx, initargs)
                    pool.append(w)
                if gate is not None:
                    gate.prepare(job)
                w.job, w.t0 = job, time.perf_counter()
                try:
                    w.conn.send(job)
                except OSError:  # died between the check and the send; its sentinel reports it below
                    pass
            busy = [w for w in pool if w.job is not None]
            if not busy:
                break
            ready = set(wait([w.conn for w in busy] + [w.proc.sentinel for w in busy]))
            for w in busy:
                if w.conn not in ready and w.proc.sentinel not in ready:
                    continue
                held, w.job = w.job, None
                assert held is not None  # busy workers hold a job
                job = held
                msg = None
                try:
                    if w.conn.poll():
                        msg = w.conn.recv()
                except (EOFError, OSError):
                    msg = None
                if msg is None:  # the pipe closed without a result: the worker died under this trial
                    pool.remove(w)
                    reason = w.death()
                    w.conn.close()
                    died(job, reason, time.perf_counter() - w.t0)
                    continue
                if not w.proc.is_alive():  # sent its result, then died
                    pool.remove(w)
                    w.close(force=True)
                if msg[0] == "ok":
                    record(job, msg[1])
                    continue
                exc, text = msg[1], msg[2]
                if exc is None:
                    raise RuntimeError(f"trial {job['trial_index']} failed in a worker:\n{text}")
                if isinstance(exc, FlickctlError):
                    raise exc
                raise exc from RuntimeError(f"in the worker that ran trial {job['trial_index']}:\n{text}")
        failed = False
    finally:
        for w in pool:
            w.close(force=failed)


#: CPUs of the local Ray runtime that ``--engine ray`` starts without ``--address``: the two cores of the machine
#: this cell's campaigns run on (as ``--workers 2``); a bigger run goes to a cluster with ``--address``
RAY_LOCAL_CPUS = 2
#: object store of that runtime [bytes]: it holds one profile and each trial's result (kilobytes), far below
#: Ray's default of 30 % of the RAM; 256 MiB is well above Ray's own minimum (75 MiB)
RAY_LOCAL_STORE_BYTES = 256 * 1024**2


def _run_ray(jobs, lp, open_table, address, record, stop, gate=None) -> None:
    """Run the jobs as Ray tasks: on the cluster at ``address`` (``auto``, ``HOST:PORT`` or ``ray://HOST:10001``), or
    on a local runtime started here and shut down at the end. The profile goes into Ray's object store once; each
    worker process fetches it once and keeps its plant for the trials it runs. As with the local pool, at most two
    trials per CPU are in flight, each result is recorded as it arrives, and ``stop()`` (Ctrl-C) lets the trials in
    flight finish and be recorded but starts no new one."""
    try:
        import ray
    except ImportError:
        raise CampaignError("--engine ray needs Ray: pip install 'flickctl[ray]'", field="--engine") from None
    started = _ray_connect(ray, address)
    try:
        box = [ray.put(lp)]  # in a list: Ray hands the task the reference, and the worker fetches it only once
        spec = {"name": "sim"}  # run_campaign sends only simulated campaigns to Ray
        task = ray.remote(num_cpus=1)(_ray_trial)
        window = max(1, int(2 * ray.cluster_resources().get("CPU", 1)))
        from collections import deque

        pending = deque(jobs)
        in_flight: dict = {}
        while pending or in_flight:
            while pending and len(in_flight) < window and not stop():
                job = _next_job(pending, gate)
                if job is None:
                    break
                if gate is not None:
                    gate.prepare(job)
                in_flight[task.remote(job, box, open_table, spec)] = job
            if not in_flight:
                break
            done, _ = ray.wait(list(in_flight), num_returns=1)
            job = in_flight.pop(done[0])
            try:
                result = ray.get(done[0])
            except ray.exceptions.RayTaskError as e:
                if isinstance(e.cause, FlickctlError):
                    raise e.cause from None  # a user error raised in the worker keeps its one-line message
                raise
            record(job, result)
    finally:
        if started:
            ray.shutdown()


def _ray_connect(ray, address: str | None) -> bool:
    """Connect this process to Ray; True when it was not connected before (the caller then shuts down what it
    opened: the local runtime, or its connection to a cluster). A runtime the caller already has (``ray.init`` in a
    notebook or a test) is used as it is."""
    import logging
    import socket
    import threading

    if ray.is_initialized():
        return False
    option = "--address" if address else "--engine"
    if address and address != "auto":
        hostport = address.removeprefix("ray://")
        host, _, port = hostport.rpartition(":")
        if not host or not port.isdigit():
            raise CampaignError(f"{address!r} is not a Ray address; use auto, HOST:PORT or ray://HOST:10001",
                                field=option)
        if address.startswith("ray://"):
            import importlib.util

            if importlib.util.find_spec("grpc") is None:
                raise CampaignError("a ray:// address needs the Ray Client: pip install 'flickctl[ray]'", field=option)
        # a closed port would otherwise keep ray.init retrying for a minute or more before it gives up
        try:
            socket.create_connection((host.strip("[]"), int(port)), timeout=5).close()
        except OSError as e:
            raise CampaignError(f"no Ray cluster answers at {hostport} ({e.strerror or e})", field=option) from None
    kwargs: dict = {"log_to_driver": False, "logging_level": logging.WARNING}
    if address:
        kwargs["address"] = address
    else:
        # "local": always a runtime of our own, never one that `ray start` left running on this machine
        kwargs.update(address="local", num_cpus=RAY_LOCAL_CPUS, include_dashboard=False,
                      object_store_memory=RAY_LOCAL_STORE_BYTES)
    main = threading.current_thread() is threading.main_thread()
    term = signal.getsignal(signal.SIGTERM) if main else None
    try:
        ray.init(**kwargs)
    except Exception as e:  # by case Ray raises ConnectionError, RuntimeError, ValueError, TimeoutError ...
        ray.shutdown()  # whatever part of a runtime it had started
        reason = (str(e).strip().splitlines() or [type(e).__name__])[0]
        what = "could not connect to the Ray cluster" if address else "could not start a local Ray runtime"
        raise CampaignError(f"{what}: {reason}", field=option) from None
    finally:
        if term is not None:  # None: a handler not set from Python, which cannot be put back
            signal.signal(signal.SIGTERM, term)  # ray.init sets its own; library code leaves the process's alone
    return True


def _ray_trial(job: dict, box: list, open_table: bool, backend: dict) -> dict:
    """One trial in a Ray worker process. ``box[0]`` is the profile's object reference: fetched on the first trial
    this process runs (with its plant set up as the local pool's workers do), kept for the next ones."""
    import ray

    key = box[0].hex()
    if _worker.get("ray_profile") != key:
        _close_worker()
        _worker.clear()
        _worker.update(lp=ray.get(box[0]), open_table=open_table, backend=backend, ray_profile=key)
    return _run_trial(job)
