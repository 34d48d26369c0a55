"""The library API: what the CLI calls, usable from scripts and notebooks. Returns plain data; prints nothing."""

from __future__ import annotations

import math
import os
from pathlib import Path

from .domain.kinematics import FiveBarKinematics
from .domain.profile import LoadedProfile, load_profile
from .errors import FlickctlError, PlanningError, ProfileError
from .services.planning.planner import check_envelope
from .services.planning.service import load_model, make_plan, model_path, planned_angles
from .support.provenance import provenance

#: the façade's re-exports from the services and the support modules, imported when first used (so that the CLI's
#: --help and --version stay fast): the CLI reaches the layers below only through this module
_REEXPORTS = {
    "code_version": "flickctl.support.provenance",
    "default_store_path": "flickctl.support.store",
    "check_output_file": "flickctl.support.paths",
    "check_output_folder": "flickctl.support.paths",
    "make_output_folder": "flickctl.support.paths",
    "parse_quantity": "flickctl.domain.units",
    "resolve_campaign_id": "flickctl.services.manage",
    "list_campaigns": "flickctl.services.manage",
    "list_trials": "flickctl.services.manage",
    "delete_campaign": "flickctl.services.manage",
    "campaign_summary": "flickctl.services.manage",
    "load_campaign": "flickctl.services.campaign",
    "operator_outcome": "flickctl.services.throwing",
    "cell_geometry": "flickctl.services.report",
    "layout": "flickctl.services.report",
    "render": "flickctl.services.report",
    "table2_rows": "flickctl.services.report",
    "total_line": "flickctl.services.report",
    "totals": "flickctl.services.report",
    "plot_campaign": "flickctl.services.plots",
    "scoop_map": "flickctl.services.scoopmap",
    "plot_scoop_maps": "flickctl.services.scoopmap",
}


def __getattr__(name: str):
    module = _REEXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    import importlib

    return getattr(importlib.import_module(module), name)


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


def run_throws(profile, object_name: str, alpha_i: float | None, alpha_f: float | None, arm_speed: float | None, *,
               backend: str = "sim", seed: int = 0, trials: int = 1, noise: bool = True, noise_file=None, trace=None,
               plot=None, video=None, on_result=None, hardware=None, emulate: bool = False, realtime: bool = False,
               enter_outcome=None, bucket: str | None = None, height: float | None = None,
               range_: float | None = None, stop=lambda: False) -> list[dict]:
    """Throw ``trials`` times with fixed finger parameters; trial k uses seed + k.

    Each finished trial is handed to ``on_result`` (and appended to ``trace``) before the next one starts, so an
    interrupted run keeps what it finished. ``stop()`` is polled before each trial (the CLI sets it on Ctrl-C): when
    it is true no further trial starts. ``plot`` is drawn from the trials that finished, however the run ends (a
    stop, an exception, a KeyboardInterrupt). Returns the trials as JSON-ready dicts.
    """
    from .services.controller import ThrowParams
    from .services.throwing import check_params, load_noise, make_backend, throw_once
    from .support.paths import check_output_file

    for path, opt in ((trace, "--trace"), (plot, "--plot"), (video, "--video")):
        check_output_file(path, opt)
    lp = profile if isinstance(profile, LoadedProfile) else load_profile(profile)
    plan = None
    predicted = None
    if bucket is not None or height is not None:
        if alpha_i is not None or alpha_f is not None:
            raise PlanningError("give either --alpha-i/--alpha-f or a target (--bucket, or --height/--range)")
        plan = make_plan(lp, object_name, bucket=bucket, height=height, range_=range_, arm_speed=arm_speed,
                         require_model=True)
        if plan["alpha_i_deg"] is None:
            raise PlanningError("the planner gave no finger parameters")
        alpha_i, alpha_f = planned_angles(lp, plan)
        arm_speed = plan["arm_speed_mps"]
        predicted = _predicted_path(plan)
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
        from .sim.video import VideoRecorder

        recorder = VideoRecorder()
    out: list[dict] = []
    with_paths: list[dict] = []
    try:
        with make_backend(backend, lp, noise=noise_model, hardware=hardware, emulate=emulate,
                          realtime=realtime) as be:
            for k in range(trials):
                if stop():
                    break
                res = throw_once(be, lp, object_name, params, seed + k, enter_outcome=enter_outcome,
                                 on_step=_video_hook(recorder) if k == 0 and recorder is not None else None,
                                 target_bucket=bucket)
                res.plan = plan
                if plan is not None:  # the model that planned the throw is part of what produced it
                    res.provenance = {**res.provenance, "model_hash": plan["provenance"].get("model_hash")}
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
            from .services.plots import plot_throw

            plot_throw(lp.profile, with_paths, plot, predicted=predicted,
                       title=f"{object_name}: alpha_i {math.degrees(alpha_i):.1f} deg, alpha_f "
                             f"{math.degrees(alpha_f):.1f} deg, arm {arm_speed:.2f} m/s")
    return out


def _append_trace(path, res, first: bool) -> None:
    import csv
    import io
    from dataclasses import asdict, fields

    from .services.controller import LogRow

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


def hardware_check(profile, hardware=None, *, emulate: bool = False) -> list[dict]:
    """Pre-flight of the hardware: connect, read every device, verify limits and gains."""
    from .hardware.cell import open_backend, preflight
    from .hardware.config import load_hardware

    lp = profile if isinstance(profile, LoadedProfile) else load_profile(profile)
    hw = load_hardware(hardware)
    backend = open_backend(lp.profile, hw, emulate=emulate)
    return preflight(backend, lp.profile)


def calibration_collect(profile, out=None, *, samples: int = 440, seed: int = 0, workers: int = 1, noise: bool = True,
                        on_row=None, protocol: str = "placed") -> dict:
    """Collect (or resume) flick data in the plant; default file calibration/<cell>/flicks.csv."""
    from .services.calibration.collect import collect
    from .support.paths import check_output_file

    lp = profile if isinstance(profile, LoadedProfile) else load_profile(profile)
    out = _dataset(lp, out)
    if samples <= 0:
        raise PlanningError("--samples must be positive")
    # collect appends to the file (resuming a partial one) and makes its missing folders
    check_output_file(out, "--out", parents=True, append=True)
    return collect(lp, out, samples=samples, seed=seed, workers=workers, noise=noise, on_row=on_row, protocol=protocol)


def _dataset(lp: LoadedProfile, path=None) -> Path:
    """A flick dataset: ``path``, else flicks.csv in the cell's own folder (calibration/<profile name>/ beside the
    profiles folder, ``LoadedProfile.calibration_dir``)."""
    return Path(path) if path is not None else _short(lp.calibration_dir / "flicks.csv")


def _short(p: Path) -> Path:
    """``p`` relative to the current folder when it lies inside it (for messages), else as it is."""
    try:
        return Path(os.path.relpath(p)) if not os.path.relpath(p).startswith("..") else Path(os.path.normpath(p))
    except ValueError:  # another drive (Windows)
        return p


def _or_blank(v):
    return "" if v is None else v


def import_tracker(profile, file, *, object_name: str, alpha_i: float, alpha_f: float, append=None,
                   track: str | None = None, x0: float = 0.0, z0: float = 0.0) -> dict:
    """A measured flight from a Tracker project or exported table, as one dataset row (appended if asked)."""
    import numpy as np

    from .domain.ballistics import estimate_drag
    from .services.calibration.dataset import append_row
    from .services.tracker import flight_parabola, read_tracker
    from .support.paths import check_output_file

    check_output_file(append, "--append", append=True)
    lp = profile if isinstance(profile, LoadedProfile) else load_profile(profile)
    obj = lp.profile.object(object_name)
    tr = read_tracker(file, track=track)
    par, rmse = flight_parabola(tr, x0=x0, z0=z0)
    try:
        rng = par.range
    except ValueError:
        rng = None
    row = {
        "sample": "", "object": object_name, "mass_kg": obj.mass, "alpha_i_deg": math.degrees(alpha_i),
        "alpha_f_deg": math.degrees(alpha_f), "a": par.a, "b": par.b, "c": par.c,
        "max_height_m": par.max_height, "range_m": "" if rng is None else rng,
        "flight_time_s": float(tr.t[-1] - tr.t[0]), "fit_rmse_m": rmse,
        "drag_k_per_m": _or_blank(estimate_drag(tr.t, np.asarray(tr.x) - x0, np.asarray(tr.y) - z0)),
        "outcome": "measured" if rng is not None else "no_launch", "seed": "",
        "source": f"tracker:{Path(file).name}:{tr.name}",
    }
    if append is not None:
        append_row(append, row)
    return row


def _predicted_path(plan: dict) -> list[tuple[float, float]]:
    from .domain.ballistics import planned_flight

    c = float(plan.get("launch_c_m", plan["parabola"]["c"]))
    path = planned_flight(plan["predicted_height_m"], plan["stationary_range_m"], c, plan["arm_speed_mps"],
                          plan.get("drag_k_per_m", 0.0))
    return [(float(x), float(z)) for x, z in zip(path[:, 1], path[:, 2], strict=True)]


def flight_rows(profile, flights) -> list[list[float | None]]:
    """The calibration flicks as a model file stores them: (m, α_i, α_f, apex, range, c, drag area factor or None)."""
    from .services.calibration.dataset import flight_table

    return [[float(v) if math.isfinite(v) else None for v in row] for row in flight_table(profile, flights)]


def calibration_train(profile, data=None, out=None, *, epochs: int = 3000, density_weighting: bool = True,
                      seed: int = 0, on_epoch=None, force: bool = False) -> dict:
    """Train planner step 1 on a flick dataset; writes the model with its provenance. Returns a summary.

    An existing model file is not overwritten unless ``force``: it may be the one the profile's planner uses and the
    campaigns in the store were planned with (their model hash names it)."""
    from .services.calibration.dataset import file_hash, flick_basis, load_flights, read_rows
    from .services.calibration.model import flick_key, save_model, train
    from .support.paths import check_output_file

    lp = profile if isinstance(profile, LoadedProfile) else load_profile(profile)
    data = _dataset(lp, data)
    if out is None:  # model.json in the cell's own folder (calibration/<profile name>/)
        out = _short(lp.calibration_dir / "model.json")
    out = Path(out)
    others = [u for u in profiles_using(lp.path.parent, out) if not _same_file(u[0], lp.path)]
    if others and not _inside(out, lp.calibration_dir):
        users = ", ".join(f"{u} points at it (planner.model = {m})" for u, m in others)
        raise FlickctlError(f"this is the finger model of another cell: {users}; {lp.path}'s own folder is "
                            f"{_short(lp.calibration_dir)}/: train into it (the default --out) or give --out a new "
                            "file there", file=str(out), field="--out")
    if not force and out.is_file():
        raise FlickctlError(f"a finger model exists here ({_model_users(lp, out, others)}); give --force to replace "
                            "it, or --out with a new file name", file=str(out), field="--out")
    check_output_file(out, "--out")
    flights = load_flights(data)
    basis = flick_basis(data)
    key = flick_key(lp.profile, basis)
    box = {name: [min(getattr(lp.profile.finger, name)[0], float(vals.min())),
                  max(getattr(lp.profile.finger, name)[1], float(vals.max()))]
           for name, vals in (("alpha_i_range", flights.alpha_i), ("alpha_f_range", flights.alpha_f))}
    result = train(flights, epochs=epochs, density_weighting=density_weighting, seed=seed, on_epoch=on_epoch)
    save_model(out, result, dataset_hash=file_hash(data), profile_hash=lp.hash, flick=key, box=box,
               dataset_file=data,
               meta={"dataset": str(data), "profile": str(lp.path), "seed": seed,
                     "code_version": provenance(profile_hash=lp.hash)["code_version"],
                     # the calibration flicks (m, α_i, α_f, apex, range, c, drag area factor or null): the
                     # planner's forward check, the c its target parabolas take and the drag step 2 allows for
                     "flights": flight_rows(lp.profile, flights)})
    mine = model_path(lp)
    summary = {"model": str(out), "dataset": str(data), "flights": len(flights), "n_train": result.n_train,
               "n_val": result.n_val, "best_epoch": result.best_epoch, "epochs_run": result.epochs_run,
               "val_mae_deg": result.val_mae_deg, "density_weighting": density_weighting, "profile_hash": lp.hash,
               "flick_key": key["hash"], "used_by_profile": mine is not None and _same_file(mine, out)}
    collected = sorted({str(r.get("source") or "")[4:] for r in read_rows(data)
                        if str(r.get("source") or "").startswith("sim:")} - {lp.hash[:12]})
    if collected:
        summary["warning"] = (f"flicks of {data} were collected with profile hash {', '.join(collected)}, not this "
                              f"profile's {lp.hash[:12]}: the model's flick key records {lp.path}'s values, so the "
                              "fields that shape a flick must be as they were at the collection")
    if not summary["used_by_profile"]:
        rel = Path(os.path.relpath(out.resolve(), lp.path.parent.resolve())).as_posix()
        summary["hint"] = (f"{lp.path} plans with {lp.profile.planner.model or 'no model'} (planner.model); set "
                           f"planner.model: {rel} there to plan with this one")
    return summary


def _inside(path: Path, folder: Path) -> bool:
    try:
        return Path(os.path.abspath(path)).is_relative_to(Path(os.path.abspath(folder)))
    except (OSError, ValueError):
        return False


def profiles_using(folder: Path, model: Path) -> list[tuple[Path, str]]:
    """The profiles (YAML files in ``folder``) whose planner.model resolves to ``model``, with the value they give.
    Read as plain YAML: a profile that does not validate still counts as a user of the file it names."""
    from .domain.profile import _plain, read_yaml

    out = []
    for f in sorted(Path(folder).glob("*.yaml")):
        try:
            data = _plain(read_yaml(f))
        except FlickctlError:
            continue
        m = data.get("planner", {}).get("model") if isinstance(data, dict) and isinstance(data.get("planner"),
                                                                                          dict) else None
        if isinstance(m, str) and _same_file(f.parent / m, model):
            out.append((f, m))
    return out


def _model_users(lp: LoadedProfile, path: Path, others=()) -> str:
    """Which profiles use the model file ``path``: the given profile's planner.model, when it resolves there, and
    the other profiles beside it that name it."""
    mine = model_path(lp)
    if mine is not None and _same_file(mine, path):
        text = f"profile {lp.path} points at it: planner.model = {lp.profile.planner.model}"
    elif mine is not None:
        text = f"profile {lp.path} points at {mine} instead (planner.model)"
    else:
        text = f"profile {lp.path} names no model (planner.model)"
    if others:
        text += "; also used by " + ", ".join(str(u) for u, _ in others)
    return text


def _same_file(a: Path, b: Path) -> bool:
    try:
        return a.resolve() == b.resolve() or (a.exists() and b.exists() and os.path.samefile(a, b))
    except OSError:
        return False


def calibration_density(profile, data=None, out="density.png") -> str:
    from .services.calibration.dataset import load_flights
    from .services.calibration.figures import density_figure
    from .support.paths import check_output_file

    check_output_file(out, "--out")
    lp = profile if isinstance(profile, LoadedProfile) else load_profile(profile)
    data = _dataset(lp, data)
    return str(density_figure(load_flights(data), out))


def run_batch(campaign_file=None, *, resume: str | None = None, store=None, trials: int | None = None,
              workers: int = 1, engine: str = "local", address: str | None = None, on_start=None, on_trial=None,
              stop=lambda: False, replan: bool = False, on_notice=None, profile=None) -> dict:
    """Run a campaign (or resume one) into the trial store and return its report.

    A new campaign stores what it was planned with (see :func:`campaign_snapshot`); ``resume`` runs the missing
    trials from that snapshot alone, so it needs none of the files, and reports (``on_notice``, one line) when the
    campaign file, the profile or the model on disk changed since. ``replan`` (with ``resume``) plans a new campaign
    from the current files instead and leaves the old one as it is."""
    from .services.campaign import CampaignError, load_campaign, planned_trials, run_campaign
    from .support.paths import check_store_writable
    from .support.store import open_store

    if engine not in ("local", "ray"):
        raise CampaignError(f"unknown engine {engine!r}; use local or ray", field="--engine")
    if resume is None and campaign_file is None:
        raise CampaignError("give a campaign file, or --resume ID")
    if replan and resume is None:
        raise CampaignError("--replan goes with --resume ID (it plans that campaign again from the current files)",
                            field="--replan")
    if profile is not None and resume is not None and not replan:
        raise CampaignError("--profile plans a new campaign; a resume runs with the profile the campaign stored "
                            "(add --replan to plan it again with this profile)", field="--profile")
    check_store_writable(store, "--store", action="batch records every trial in it")
    replanned_from = None
    if replan and resume is not None:
        campaign_file, trials = _replan_source(store, resume, campaign_file, trials)
        replanned_from, resume = resume, None
    prepared, plans = None, None
    if resume is None:
        # validate and plan everything before the store is touched: a bad campaign writes nothing
        from .services.campaign import cell_plans

        camp, lp, text = load_campaign(campaign_file, trials, profile=profile)
        needs_model = any(c.alpha_i is None for c in camp.cells)
        model = load_model(lp, required=True) if needs_model else None
        plans = cell_plans(camp, lp, model)
        snapshot = campaign_snapshot(camp, lp, model, plans, replanned_from=replanned_from)
        prepared = (camp, lp, text, model, snapshot)
    with open_store(store) as st:
        if resume is not None:
            camp, lp, plans = _resume_state(st, resume, on_notice)
            cid = resume
        else:
            assert prepared is not None
            camp, lp, text, model, snapshot = prepared
            cid = st.create_campaign(name=camp.name, campaign_file=str(Path(campaign_file).resolve()),
                                     campaign_yaml=text, profile_path=str(lp.path), profile_hash=lp.hash,
                                     model_hash=model.hash if model is not None else None,
                                     code_version=provenance(profile_hash=lp.hash)["code_version"],
                                     backend=camp.backend, base_seed=camp.base_seed, planned=planned_trials(camp),
                                     snapshot=snapshot)
            if replanned_from is not None and on_notice is not None:
                on_notice(f"campaign {replanned_from} planned again from the current files as the new campaign {cid}"
                          f" ({replanned_from} is left as it is)")
        if on_start:
            on_start(cid, st.campaign(cid))
        run_campaign(st, cid, camp, lp, workers=workers, engine=engine, address=address, on_trial=on_trial, stop=stop,
                     plans=plans)
        report = _report(st, cid, camp.paper_table)
    report["profile_path"] = str(lp.path)
    report["_profile"] = lp.profile  # the cell it ran in (the paper match, the figures)
    report["open_table"] = camp.open_table
    return report


def _report(st, cid: str, paper_table, trials: list[dict] | None = None) -> dict:
    from .services.report import summarise

    info = st.campaign(cid)
    trials = st.trials(cid) if trials is None else trials
    report = summarise(info, trials, st.planned_trials(cid))
    report["paper_table"] = paper_table
    report["measured_by_hand"] = measured_by_hand(info, st.snapshot(cid), trials)
    return report


# ------------------------------------------------------------------------------------- what a campaign stores

SNAPSHOT_VERSION = 1


def profile_snapshot(lp: LoadedProfile) -> dict:
    """A LoadedProfile as JSON-ready data: the validated profile with the calibrated masses applied (what the
    planner and the controller use), the simulated world (the catalog's masses), and where they came from."""
    return {
        "path": str(lp.path),
        "hash": lp.hash,
        "profile": lp.profile.model_dump(mode="json"),
        "world": None if lp.world_profile is None else lp.world_profile.model_dump(mode="json"),
        "masses_file": None if lp.masses_file is None else str(lp.masses_file),
        "calibrated_masses": dict(lp.calibrated_masses),
        "base_hash": lp.base_hash,
        "added_objects": list(lp.added_objects),
    }


def profile_from_snapshot(snap: dict, *, campaign_id: str | None = None) -> LoadedProfile:
    """The LoadedProfile a :func:`profile_snapshot` was taken of (validated again: the same content and hash)."""
    from pydantic import ValidationError

    from .domain.profile import Profile, format_validation_error
    from .support.store import StoreError

    where = f"the stored profile of campaign {campaign_id}" if campaign_id else "the stored profile"
    try:
        profile = Profile.model_validate(snap["profile"])
        world = None if snap.get("world") is None else Profile.model_validate(snap["world"])
        return LoadedProfile(profile=profile, path=Path(snap["path"]),
                             masses_file=None if snap.get("masses_file") is None else Path(snap["masses_file"]),
                             calibrated_masses=dict(snap.get("calibrated_masses") or {}),
                             base_hash=snap.get("base_hash"), world_profile=world,
                             added_objects=tuple(snap.get("added_objects") or ()))
    except ValidationError as e:
        err = format_validation_error(e, where)
        raise StoreError(f"no longer validates ({err.field}: {err.reason}); start a new campaign with --replan",
                         file=where) from None
    except (KeyError, TypeError) as e:
        raise StoreError(f"is incomplete ({e!r}); start a new campaign with --replan", file=where) from None


def campaign_snapshot(camp, lp: LoadedProfile, model, plans: list[dict], *, replanned_from: str | None = None) -> dict:
    """What a new campaign is planned with, stored beside it: the campaign's resolved settings (trials per cell,
    the hardware file), the resolved profile, the finger model's file and hash, and the cell plans."""
    mp = model_path(lp)
    return {
        "version": SNAPSHOT_VERSION,
        "campaign": {"trials": camp.trials, "hardware": camp.hardware, "emulate": camp.emulate,
                     "backend": camp.backend},
        "profile": profile_snapshot(lp),
        "model": {"path": None if mp is None else str(mp.resolve()),
                  "hash": None if model is None else model.hash, "used": model is not None},
        "cell_plans": plans,
        "replanned_from": replanned_from,
    }


def _campaign_from_text(text: str | None, label: str):
    """A campaign validated from its stored YAML text (``label`` names it in errors)."""
    import io

    from pydantic import ValidationError
    from ruamel.yaml import YAML
    from ruamel.yaml.error import YAMLError

    from .domain.profile import _plain, format_validation_error
    from .services.campaign import Campaign, CampaignError

    try:
        data = YAML(typ="safe").load(io.StringIO(text or ""))
    except YAMLError as e:
        raise CampaignError(f"the stored campaign YAML does not parse ({e})", file=label) from None
    if not isinstance(data, dict):
        raise CampaignError("the stored campaign YAML is not a mapping", file=label)
    try:
        return Campaign.model_validate(_plain(data))
    except ValidationError as e:
        raise format_validation_error(e, label) from None


def _file_hash(path: Path) -> str | None:
    import hashlib

    try:
        return hashlib.sha256(path.read_bytes()).hexdigest()
    except OSError:
        return None


def _resume_state(st, cid: str, on_notice):
    """(campaign, profile, cell plans) of a campaign to resume, from what the store holds."""
    from .services.campaign import CampaignError, load_campaign

    info = st.campaign(cid)
    snap = st.snapshot(cid)
    if snap is None:
        # stored by a flickctl before snapshots: the campaign file (or its stored YAML) and the profile on disk,
        # which must still be the one it was planned with; the plans are made again
        src = Path(info["campaign_file"]) if info["campaign_file"] else None
        if src is not None and src.exists():
            camp, lp, _ = load_campaign(src)
        else:
            camp = _campaign_from_text(info["campaign_yaml"], f"stored campaign {cid}")
            lp = load_profile(info["profile_path"])
        if lp.hash != info["profile_hash"]:
            raise CampaignError(f"the profile changed since campaign {cid} started (hash {info['profile_hash'][:12]}"
                                f" -> {lp.hash[:12]}) and the campaign has no stored snapshot (an older flickctl "
                                "stored it); start a new campaign with --replan", field="--resume")
        return camp, lp, None
    camp = _campaign_from_text(info["campaign_yaml"], f"stored campaign {cid}")
    c = snap.get("campaign") or {}
    camp = camp.model_copy(update={"trials": c.get("trials", camp.trials), "hardware": c.get("hardware")})
    lp = profile_from_snapshot(snap["profile"], campaign_id=cid)
    changes = _changes_since(info, snap)
    if lp.hash != info["profile_hash"]:
        changes.append(f"this flickctl reads the stored profile with hash {lp.hash[:12]} (planned with "
                       f"{info['profile_hash'][:12]})")
    if changes and on_notice is not None:
        on_notice(f"since campaign {cid} was planned, " + "; ".join(changes) + "; resuming with the stored "
                  "snapshot (--replan starts a new campaign from the current files)")
    return camp, lp, snap["cell_plans"]


def _changes_since(info: dict, snap: dict) -> list[str]:
    """What differs on disk from what a campaign was planned with: its file, its profile, its finger model."""
    import hashlib

    out = []
    src = Path(info["campaign_file"]) if info.get("campaign_file") else None
    if src is not None and info.get("campaign_hash"):
        try:
            now = hashlib.sha256(src.read_text(encoding="utf-8").encode("utf-8")).hexdigest()
        except (OSError, UnicodeDecodeError):
            now = None
        if now is None:
            out.append(f"the campaign file {src} is gone")
        elif now != info["campaign_hash"]:
            out.append(f"the campaign file {src} changed")
    prof = snap["profile"]
    try:
        current = load_profile(prof["path"]).hash
    except FlickctlError as e:
        out.append(f"the profile {prof['path']} cannot be read ({e.reason})")
    else:
        if current != info["profile_hash"]:
            out.append(f"the profile {prof['path']} changed (hash {info['profile_hash'][:12]} -> {current[:12]})")
    model = snap.get("model") or {}
    if model.get("used") and model.get("path"):
        now = _file_hash(Path(model["path"]))
        if now is None:
            out.append(f"the finger model {model['path']} is gone")
        elif now != model.get("hash"):
            out.append(f"the finger model {model['path']} changed (hash {str(model.get('hash'))[:12]} -> "
                       f"{now[:12]})")
    return out


def _replan_source(store, cid: str, campaign_file, trials):
    """For --replan: the current campaign file (given, else the one the campaign was started from) and its trials
    per cell (given, else the campaign's)."""
    from .services.campaign import CampaignError
    from .support.store import open_store

    with open_store(store, readonly=True) as st:
        info = st.campaign(cid)
        snap = st.snapshot(cid)
    src = Path(campaign_file) if campaign_file is not None else (
        Path(info["campaign_file"]) if info["campaign_file"] else None)
    if src is None or not src.is_file():
        raise CampaignError(f"--replan plans campaign {cid} again from the current files, but its campaign file is "
                            "gone; give it: flickctl batch CAMPAIGN --resume ID --replan",
                            file=None if src is None else str(src), field="--replan")
    if trials is None and snap is not None:
        trials = (snap.get("campaign") or {}).get("trials")
    return src, trials


# ------------------------------------------------------------------------------------- results measured by hand

def _fidelity(info: dict, snap: dict | None, result: dict | None = None) -> str:
    """'sim' (the pybullet plant), 'emulated' (the hardware drivers on the emulated cell) or 'hardware' (a real
    cell) for a campaign's trial: from the trial's own provenance and the campaign's backend and settings."""
    backend = ((result or {}).get("provenance") or {}).get("backend") or info.get("backend")
    if backend == "sim" or info.get("backend") == "sim":
        return "sim"
    emulate = ((snap or {}).get("campaign") or {}).get("emulate")
    if emulate is None:
        try:
            emulate = _campaign_from_text(info.get("campaign_yaml"), "stored campaign").emulate
        except FlickctlError:
            emulate = False
    return "emulated" if emulate else "hardware"


def measured_by_hand(info: dict, snap: dict | None, trials: list[dict]) -> dict:
    """How many of a campaign's finished trials carry an outcome a person measured: a landing imported from Tracker
    (import-landing), or a real cell's outcome the operator entered at the throw."""
    tracker = operator = 0
    for t in trials:
        r = t["result"] or {}
        if r.get("landing_source"):
            tracker += 1
        elif _fidelity(info, snap, r) == "hardware":
            operator += 1
    return {"trials": tracker + operator, "tracker": tracker, "operator": operator, "of": len(trials)}


def campaign_report(campaign_id: str, store=None) -> dict:
    """A campaign's report. It only reads, so the store is opened read-only (a store nobody may write works)."""
    from .support.store import open_store

    with open_store(store, readonly=True) as st:
        info = st.campaign(campaign_id)
        snap = st.snapshot(campaign_id)
        try:
            stored = _campaign_from_text(info["campaign_yaml"], campaign_id)
            paper, open_table = stored.paper_table, stored.open_table
        except FlickctlError:  # the report does not need the paper column
            paper, open_table = None, False
        trials = st.trials(campaign_id)
        report = _report(st, campaign_id, paper, trials)
        report["status"] = st.live_status(info)  # a 'running' campaign whose process is gone: interrupted
        report["_trials"] = trials
    report["profile_path"] = info["profile_path"]
    report["open_table"] = open_table
    # the cell as the campaign was planned (for the figures), when the campaign stored it
    report["_profile"] = (None if snap is None
                          else profile_from_snapshot(snap["profile"], campaign_id=campaign_id).profile)
    return report


def import_landing(campaign_id: str, trial_index: int, tracker_file, *, store=None, track: str | None = None,
                   x0: float = 0.0, z0: float = 0.0, replace: bool = False) -> dict:
    """A real cell's trial measured afterwards with Tracker: fit its flight and merge apex, range, landing and the
    outcome (from where the fitted flight comes down) into the stored trial.

    A simulated trial (the plant or the emulated cell measured it) is refused, and so is a trial measured with
    Tracker before unless ``replace``; the store keeps every earlier version of the result
    (``TrialStore.measurements``)."""
    from .domain.outcome import classify_landing
    from .services.tracker import flight_parabola, read_tracker
    from .support.paths import check_store_writable
    from .support.store import open_store

    check_store_writable(store, "--store", action="import-landing records the measurement in it")
    with open_store(store, create=False) as st:
        info = st.campaign(campaign_id)
        trial = next((t for t in st.trials(campaign_id) if t["trial_index"] == trial_index), None)
        if trial is None:
            raise PlanningError(f"campaign {campaign_id} has no finished trial {trial_index}", field="TRIAL")
        snap = st.snapshot(campaign_id)
        fidelity = _fidelity(info, snap, trial["result"])
        if fidelity != "hardware":
            where = "the pybullet plant" if fidelity == "sim" else "the emulated cell"
            raise PlanningError(f"trial {trial_index} of campaign {campaign_id} was simulated ({where} measured "
                                "its flight); import-landing records measurements of throws on the real cell",
                                field="TRIAL")
        lp = (profile_from_snapshot(snap["profile"], campaign_id=campaign_id) if snap is not None
              else load_profile(info["profile_path"]))
        tr = read_tracker(tracker_file, track=track)
        par, rmse = flight_parabola(tr, x0=x0, z0=z0)
        target_bucket = (trial.get("target") or {}).get("bucket")
        try:
            landing = par.range
        except ValueError:
            landing = None
        source = f"tracker:{Path(tracker_file).name}"
        fields = {"parabola": par.as_dict(), "fit_rmse_m": rmse, "max_height_m": par.max_height,
                  "range_m": landing, "landing_x_m": landing, "landing_source": source}
        if landing is not None:
            kind = classify_landing(lp.profile, "table", landing, target_bucket)
            for b in lp.profile.cell.buckets:
                if abs(landing - b.range) <= b.opening_diameter / 2:
                    kind, fields["bucket"] = "in_bucket", b.name
            fields["outcome"] = kind
        return st.update_landing(campaign_id, trial_index, fields, source=source, replace=replace)


def calibration_curve(profile, data=None, *, out="curve.png", csv_out=None, sizes=(50, 100, 200, 300, 440),
                      object_name: str = "disc35", trials: int = 5, seed: int = 0, on_row=None) -> dict:
    """The paper's Fig. 6 learning curves, as PNG and CSV."""
    import csv

    from .services.calibration.curve import learning_curve
    from .services.calibration.dataset import load_flights
    from .services.calibration.figures import learning_curve_figure
    from .support.paths import check_output_file

    out = Path(out)
    csv_out = Path(csv_out) if csv_out is not None else out.with_suffix(".csv")
    for p in (out, csv_out):  # the CSV goes beside the PNG
        check_output_file(p, "--out")
    lp = profile if isinstance(profile, LoadedProfile) else load_profile(profile)
    lp.profile.object(object_name)
    data = _dataset(lp, data)
    flights = load_flights(data)
    rows = learning_curve(lp, flights, sizes, object_name=object_name, trials=trials, seed=seed, on_row=on_row)
    with open(csv_out, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    learning_curve_figure([r for r in rows if r["height_mae_m"] is not None], out)
    return {"png": str(out), "csv": str(csv_out), "rows": rows}


def calibration_mass(profile, object_name: str, *, alpha_i: float | None = None, seed: int = 0, write: bool = False,
                     backend: str = "sim", noise: bool = True, noise_file=None, hardware=None, emulate: bool = False,
                     realtime: bool = False, shape: dict | None = None, sim_mass: float | None = None) -> dict:
    """Weigh ``object_name`` with the finger (a tare and a loaded run on one backend); with ``write``, record the
    mass in the profile's mass calibration file. Returns the weighing as a JSON-ready dict.

    An object the catalog lacks is given by ``shape`` (ObjectSpec fields: shape, diameter or length/width,
    thickness, chamfer); in the simulator (or the emulated cell) ``sim_mass`` is the world object's true mass."""
    from pydantic import ValidationError

    from .domain.profile import SHAPE_KEYS, ObjectSpec, format_validation_error
    from .services.calibration.mass import weigh, write_mass
    from .services.throwing import load_noise, make_backend

    given = profile.path if isinstance(profile, LoadedProfile) else profile
    # the world is the catalog's object; the calibration file is what the planner believes about it
    current = load_profile(given)
    lp = LoadedProfile(profile=current.world, path=current.path)
    added_before = object_name in current.added_objects
    simulated = backend == "sim" or emulate
    spec = None
    if shape is not None:
        if object_name in lp.profile.objects:
            raise ProfileError(f"{object_name!r} is in the catalog already; give its name without a shape",
                               file=str(lp.path), field="--shape")
        if simulated and sim_mass is None:
            raise PlanningError("an object the catalog lacks needs --sim-mass in the simulator (the simulated world "
                                "must know what it weighs)", field="--sim-mass")
        if not simulated and sim_mass is not None:
            raise PlanningError("--sim-mass is for the simulator; a real cell's object weighs what it weighs",
                                field="--sim-mass")
        try:
            spec = ObjectSpec.model_validate({**shape, "mass": sim_mass if sim_mass is not None else 0.02})
        except ValidationError as e:
            err = format_validation_error(e, "<command line>")
            option = "--shape" if err.field == "(top level)" else f"--{err.field}"
            raise ProfileError(err.reason, field=option) from None
        lp = LoadedProfile(profile=lp.profile.model_copy(update={"objects": {**lp.profile.objects, object_name: spec}}),
                           path=lp.path)
    elif sim_mass is not None:
        raise PlanningError("--sim-mass goes with --shape (an object the catalog lacks)", field="--sim-mass")
    if alpha_i is not None:
        lo, hi = lp.profile.finger.alpha_i_range
        if not lo <= alpha_i <= hi:
            raise PlanningError(f"alpha_i {math.degrees(alpha_i):.1f} deg is outside the commandable "
                                f"{math.degrees(lo):.0f}..{math.degrees(hi):.0f} deg", field="--alpha-i")
    lp.profile.object(object_name)  # an unknown object is a clear error before any backend starts
    check_envelope(lp.profile, object_name)  # and one the finger cannot carry (issue 12)
    nm = load_noise(noise_file, noise)
    with make_backend(backend, lp, noise=nm, settings=_open_table(backend, emulate), hardware=hardware, emulate=emulate,
                      realtime=realtime) as be:
        w = weigh(be, lp, object_name, alpha_i=alpha_i, seed=seed,
                  catalog_mass=None if spec is not None or added_before else lp.profile.object(object_name).mass)
    out = w.to_dict()
    if spec is not None:
        out["shape"] = spec.model_dump(include=set(SHAPE_KEYS))
    out["calibrated_mass_kg"] = current.calibrated_masses.get(object_name)
    if added_before and spec is None:  # weighed again: keep the shape the calibration file gave it
        spec = lp.profile.object(object_name)
    out["written_to"] = str(write_mass(lp, w, shape=spec)) if write else None
    out["masses_file"] = str(lp.masses_path)
    return out


def _open_table(backend: str, emulate: bool):
    """Weighing moves the arm forward past the flick point: the simulator runs it on the open table."""
    if backend != "sim" and not emulate:
        return None
    from .sim.plant import PlantSettings

    return PlantSettings(obstacles=False)


# --- cells (issue 12): a cell is a profile and a calibration folder of its own -------------------------------------

#: a cell's name: it names profiles/<name>.yaml and calibration/<name>/, so a plain file name
_CELL_NAME = r"[A-Za-z0-9][A-Za-z0-9_.-]{0,63}"


def new_cell(name: str, source=None) -> dict:
    """Copy the profile ``source`` (default: as for --profile) to ``<its folder>/<name>.yaml`` with ``name: <name>``,
    comments kept, and make the cell's own folder ``calibration/<name>/`` beside the profiles folder. The copy keeps
    pointing at the same finger model (planner.model, re-expressed relative to the new file) while the flick key
    matches; what the new cell writes (masses, flicks, a model of its own) goes to its own folder."""
    import re

    from ruamel.yaml import YAML

    from .domain.profile import read_yaml, resolve_profile_path
    from .support.paths import check_output_file

    if not re.fullmatch(_CELL_NAME, name) or name.endswith((".yaml", ".yml")):
        raise FlickctlError(f"{name!r} is not a cell name: letters, digits, '_', '-' or '.', starting with a letter "
                            "or digit, at most 64 (it names profiles/NAME.yaml and calibration/NAME/)", field="NAME")
    src = resolve_profile_path(source)
    lp = load_profile(src, masses=False)  # a source that does not validate is refused here, not copied
    dest = src.parent / f"{name}.yaml"
    if dest.exists():
        raise FlickctlError("a profile of that name exists already; choose another NAME or remove it first",
                            file=str(dest))
    cal = lp.path.parent.parent / "calibration" / name
    if cal.exists() and (not cal.is_dir() or any(cal.iterdir())):
        raise FlickctlError("this cell folder exists and is not empty (another cell's calibration?); choose "
                            "another NAME", file=str(cal))
    check_output_file(dest, "NAME")
    check_output_file(cal / "model.json", "NAME", parents=True)  # the cell's folder can be made and written
    data = read_yaml(src)
    data["name"] = name
    model = model_path(lp)
    if model is not None:
        rel = Path(os.path.relpath(model.resolve(), dest.parent.resolve())).as_posix()
        data["planner"]["model"] = rel
    yaml = YAML(typ="rt")
    yaml.width = 4096  # keep the source's lines as they are
    yaml.indent(mapping=2, sequence=4, offset=2)  # the profiles' style (a list item indented under its key)
    tmp = dest.with_name(f".{dest.name}.tmp")
    with open(tmp, "w", encoding="utf-8") as fh:
        yaml.dump(data, fh)
    try:
        load_profile(tmp, masses=False)  # the copy validates as its source did
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    os.replace(tmp, dest)
    cal.mkdir(parents=True, exist_ok=True)
    fit = profile_fit(dest)
    return {"profile": str(dest), "from": str(src), "calibration_dir": os.path.normpath(cal),
            "model": None if model is None else os.path.normpath(model), **{k: fit[k] for k in ("fits", "differences",
                                                                                  "box_warnings", "error")}}


def profile_fit(profile) -> dict:
    """Whether the profile can plan: it validates, and its finger model (planner.model) loads and fits it (the flick
    keys agree). {profile, hash, objects, buckets, model, model_hash, fits (None without a model), differences
    [(field, model value, profile value)], box_warnings, error (the one-line reason it cannot plan, or None)}."""
    from .errors import ModelUnavailable
    from .services.calibration.model import LearnedFingerModel

    lp = profile if isinstance(profile, LoadedProfile) else load_profile(profile)
    out = {"profile": str(lp.path), "hash": lp.hash, "objects": len(lp.profile.objects),
           "buckets": len(lp.profile.cell.buckets), "model": None, "model_hash": None, "fits": None,
           "differences": [], "box_warnings": [], "error": None}
    path = model_path(lp)
    if path is None:
        return out
    out["model"] = os.path.normpath(path)
    try:
        model = LearnedFingerModel.load(path)  # format, version, dataset hash
        out["model_hash"] = model.hash
        diffs = model.fit(lp.profile)
    except ModelUnavailable as e:
        out.update(fits=False, error=e.message)
        return out
    out["differences"] = [(k, _jsonable(a), _jsonable(b)) for k, a, b in diffs]
    out["fits"] = not diffs
    if diffs:
        try:
            model.check_fits(lp.profile, str(lp.path))
        except ModelUnavailable as e:
            out["error"] = e.message
    out["box_warnings"] = model.box_excess(lp.profile)
    return out


def _jsonable(v):
    from .services.calibration.model import _ABSENT

    return None if v is _ABSENT else v
