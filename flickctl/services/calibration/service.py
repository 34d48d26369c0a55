"""The calibration commands: collect flicks in the plant, import a Tracker flight, train the finger model, the
density and learning-curve figures, weigh an object with the finger."""

from __future__ import annotations

import math
import os
from pathlib import Path

from ...domain.profile import LoadedProfile, load_profile
from ...errors import FlickctlError, PlanningError, ProfileError
from ...support.provenance import provenance
from ..planning.planner import check_envelope
from ..planning.service import model_path


def calibration_collect(profile, out=None, *, samples: int = 440, seed: int = 0, workers: int = 1, noise: bool = True,
                        on_row=None, protocol: str = "placed", fidelity: str = "reference") -> dict:
    """Collect (or resume) flick data in the plant; default file calibration/<cell>/flicks.csv."""
    from ...support.paths import check_output_file
    from .collect import collect

    lp = profile if isinstance(profile, LoadedProfile) else load_profile(profile)
    out = _dataset(lp, out)
    if samples <= 0:
        raise PlanningError("--samples must be positive")
    # collect appends to the file (resuming a partial one) and makes its missing folders
    check_output_file(out, "--out", parents=True, append=True)
    return collect(lp, out, samples=samples, seed=seed, workers=workers, noise=noise, on_row=on_row, protocol=protocol,
                   fidelity=fidelity)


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

    from ...domain.ballistics import estimate_drag
    from ...support.paths import check_output_file
    from ..tracker import flight_parabola, read_tracker
    from .dataset import append_row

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


def flight_rows(profile, flights) -> list[list[float | None]]:
    """The calibration flicks as a model file stores them: (m, α_i, α_f, apex, range, c, drag area factor or None)."""
    from .dataset import flight_table
    from .prior import none_rows

    return none_rows(flight_table(profile, flights))


def load_init(path, profile, prior: str | None):
    """The model ``--init`` names, loaded and checked against ``profile`` (:func:`.prior.check_init`); every failure
    is one line naming the file and --init."""
    from ...errors import ModelUnavailable
    from .model import LearnedFingerModel
    from .prior import check_init

    p = Path(path)
    if not p.is_file():
        raise FlickctlError("no finger model here to start from", file=str(p), field="--init")
    try:
        init = LearnedFingerModel.load(p)
    except ModelUnavailable as e:
        raise FlickctlError(e.reason, file=str(p), field="--init") from None
    check_init(init, profile, str(p), prior)
    return init


def calibration_train(profile, data=None, out=None, *, epochs: int = 3000, density_weighting: bool = True,
                      seed: int = 0, on_epoch=None, force: bool = False, prior: str | None = None,
                      init=None) -> dict:
    """Train planner step 1 on a flick dataset; writes the model with its provenance. Returns a summary.

    ``prior`` (:mod:`.prior`): ``none`` (the default: the paper's network alone) or ``physics`` (the flick's physics
    model inverted, the network learning its residual). ``init``: a model file to start from (its network and,
    for a physics prior, its physics parameters), fine-tuned on these flicks (a changed cell); it must be a model of
    the same finger, and its prior is kept (a different --prior is refused).

    An existing model file is not overwritten unless ``force``: it may be the one the profile's planner uses and the
    campaigns in the store were planned with (their model hash names it)."""
    from ...support.paths import check_output_file
    from .dataset import file_hash, flick_basis, load_flights, read_rows
    from .modelfile import flick_key, save_model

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
    from .dataset import MIN_FLIGHTS, MIN_FLIGHTS_INIT
    from .prior import check_prior, fit_prior

    check_prior(prior)
    init_model = None if init is None else load_init(init, lp.profile, prior)
    kind = (prior or "none") if init_model is None else init_model.prior.kind
    flights = load_flights(data, min_flights=MIN_FLIGHTS if init_model is None else MIN_FLIGHTS_INIT)
    basis = flick_basis(data)
    key = flick_key(lp.profile, basis)
    box = {name: [min(getattr(lp.profile.finger, name)[0], float(vals.min())),
                  max(getattr(lp.profile.finger, name)[1], float(vals.max()))]
           for name, vals in (("alpha_i_range", flights.alpha_i), ("alpha_f_range", flights.alpha_f))}
    result, record = fit_prior(lp.profile, flights, prior=kind, init=init_model, seed=seed, epochs=epochs,
                               density_weighting=density_weighting, on_epoch=on_epoch)
    save_model(out, result, dataset_hash=file_hash(data), profile_hash=lp.hash, flick=key, box=box,
               dataset_file=data, prior=record,
               meta={"dataset": str(data), "profile": str(lp.path), "seed": seed,
                     "code_version": provenance(profile_hash=lp.hash)["code_version"],
                     # the calibration flicks (m, α_i, α_f, apex, range, c, drag area factor or null): the
                     # planner's forward check, the c its target parabolas take and the drag step 2 allows for
                     "flights": flight_rows(lp.profile, flights)})
    mine = model_path(lp)
    summary = {"model": str(out), "dataset": str(data), "flights": len(flights), "n_train": result.n_train,
               "n_val": result.n_val, "best_epoch": result.best_epoch, "epochs_run": result.epochs_run,
               "val_mae_deg": result.val_mae_deg, "density_weighting": density_weighting, "profile_hash": lp.hash,
               "flick_key": key["hash"], "used_by_profile": mine is not None and _same_file(mine, out),
               "prior": kind, "init": None if init_model is None else str(init),
               "physics": None if record is None or "physics" not in record else
               {"params": record["physics"]["params"], "fit_rms_m": record["fit"]["rms_m"]}}
    collected = sorted({str(r.get("source") or "").split(":")[1] for r in read_rows(data)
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
    from ...support.yamlfile import plain, read_yaml

    out = []
    for f in sorted(Path(folder).glob("*.yaml")):
        try:
            data = plain(read_yaml(f))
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
    from ...support.paths import check_output_file
    from .dataset import load_flights
    from .figures import density_figure

    check_output_file(out, "--out")
    lp = profile if isinstance(profile, LoadedProfile) else load_profile(profile)
    data = _dataset(lp, data)
    return str(density_figure(load_flights(data), out))


def calibration_curve(profile, data=None, *, out="curve.png", csv_out=None, sizes=(50, 100, 200, 300, 440),
                      object_name: str = "disc35", trials: int = 5, seed: int = 0, on_row=None,
                      priors=("none", "physics"), init=None) -> dict:
    """The paper's Fig. 6 learning curves, as PNG and CSV: one curve per prior in ``priors`` (:mod:`.prior`) and,
    with ``init`` (a model file of the same finger, checked as ``calibrate train --init`` checks it), one for
    fine-tuning that model on the subsets."""
    import csv

    from ...support.paths import check_output_file
    from .curve import learning_curve
    from .dataset import load_flights
    from .figures import learning_curve_figure

    out = Path(out)
    csv_out = Path(csv_out) if csv_out is not None else out.with_suffix(".csv")
    for p in (out, csv_out):  # the CSV goes beside the PNG
        check_output_file(p, "--out")
    lp = profile if isinstance(profile, LoadedProfile) else load_profile(profile)
    lp.profile.object(object_name)
    from .prior import PRIORS

    bad = [p for p in priors if p not in PRIORS]
    if bad or not priors:
        raise FlickctlError(f"unknown prior {', '.join(bad) or '(none given)'}; use none and/or physics",
                            field="--prior")
    init_model = None if init is None else load_init(init, lp.profile, None)
    data = _dataset(lp, data)
    flights = load_flights(data)
    rows = learning_curve(lp, flights, sizes, object_name=object_name, trials=trials, seed=seed, on_row=on_row,
                          priors=tuple(priors), init=init_model)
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

    from ...domain.profile import SHAPE_KEYS, ObjectSpec, format_validation_error
    from ...support.paths import check_output_file
    from ..throwing import load_noise, make_backend
    from .mass import weigh, write_mass

    given = profile.path if isinstance(profile, LoadedProfile) else profile
    # the world is the catalog's object; the calibration file is what the planner believes about it
    current = load_profile(given)
    lp = LoadedProfile(profile=current.world, path=current.path)
    if write:  # the cell's mass calibration file, before the weighing
        check_output_file(lp.masses_path, "--write")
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
    from ...sim.plant import PlantSettings

    return PlantSettings(obstacles=False)


# --- cells (issue 12): a cell is a profile and a calibration folder of its own -------------------------------------
