"""Campaigns in the trial store: run or resume one (with what it was planned with: its snapshot), its report,
and a real cell's trial measured afterwards with Tracker."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from ..domain.profile import LoadedProfile, Profile, load_profile
from ..errors import FlickctlError, PlanningError
from ..support.provenance import provenance
from .planning.service import load_model, model_path


def run_batch(campaign_file=None, *, resume: str | None = None, store=None, trials: int | None = None,
              workers: int = 1, engine: str = "local", address: str | None = None, on_start=None, on_trial=None,
              stop=lambda: False, replan: bool = False, on_notice=None, profile=None,
              fidelity: str = "reference", planner: str | None = None, adapt: bool | None = None) -> dict:
    """Run a campaign (or resume one) into the trial store and return its report.

    A new campaign stores what it was planned with (see :func:`campaign_snapshot`); ``resume`` runs the missing
    trials from that snapshot alone, so it needs none of the files, and reports (``on_notice``, one line) when the
    campaign file, the profile or the model on disk changed since. ``replan`` (with ``resume``) plans a new campaign
    from the current files instead and leaves the old one as it is. ``adapt``: False turns the campaign's online
    correction off (a new campaign; None keeps the campaign file's ``adapt``)."""
    from ..support.paths import check_store_writable
    from ..support.store import default_store_path, open_store
    from .campaign import CampaignError, load_campaign, planned_trials, run_campaign

    if engine not in ("local", "ray"):
        raise CampaignError(f"unknown engine {engine!r}; use local or ray", field="--engine")
    from ..sim.plant import PlantSettings

    PlantSettings.named(fidelity)  # an unknown fidelity fails before anything is planned
    if resume is None and campaign_file is None:
        raise CampaignError("give a campaign file, or --resume ID")
    if replan and resume is None:
        raise CampaignError("--replan goes with --resume ID (it plans that campaign again from the current files)",
                            field="--replan")
    if adapt is not None and resume is not None and not replan:
        raise CampaignError("--no-adapt plans a new campaign; a resume runs with the correction the campaign was "
                            "planned with (add --replan to plan it again)", field="--no-adapt")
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
        from .campaign import cell_plans

        camp, lp, text = load_campaign(campaign_file, trials, profile=profile)
        if planner is not None:  # --planner overrides the file's (a new campaign; stored with it)
            from .planning.service import PLANNERS

            if planner not in PLANNERS:
                raise CampaignError(f"unknown planner {planner!r}; use one of {', '.join(PLANNERS)}",
                                    field="--planner")
            camp = camp.model_copy(update={"planner": planner})
        if adapt is not None:
            camp = camp.model_copy(update={"adapt": bool(adapt)})
        needs_model = any(c.alpha_i is None for c in camp.cells)
        model = load_model(lp, required=True) if needs_model else None
        # the flickctl planner's scoop model takes in this store's trials (odds.odds_models): read before any write;
        # with online correction every trial is planned with these same models (kept in the snapshot for a resume)
        store_path = store if store is not None else default_store_path()
        models = None
        if camp.adapt and camp.planner == "flickctl" and model is not None:
            from .planning.odds import odds_models

            models = odds_models(lp, model=model, store=store_path)
        plans = cell_plans(camp, lp, model, store=store_path, models=models)
        snapshot = campaign_snapshot(camp, lp, model, plans, replanned_from=replanned_from, models=models)
        prepared = (camp, lp, text, model, snapshot, models)
    with open_store(store) as st:
        if resume is not None:
            # the snapshot and the finger model are read once each and passed down
            camp, lp, plans, snap = _resume_state(st, resume, on_notice)
            models = _resume_models(snap, lp)
            camp, model = _resume_adapt(camp, lp, snap, resume, on_notice)
            cid = resume
        else:
            assert prepared is not None
            camp, lp, text, model, snapshot, models = prepared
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
                     plans=plans, fidelity=fidelity, adapt_models=models, adapt_model=model)
        report = _report(st, cid)
    return report


def _report(st, cid: str, trials: list[dict] | None = None) -> dict:
    from .report import summarise

    info = st.campaign(cid)
    trials = st.trials(cid) if trials is None else trials
    report = summarise(info, trials, st.planned_trials(cid))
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

    from ..domain.profile import Profile, format_validation_error, without_removed_fields
    from ..support.store import StoreError

    where = f"the stored profile of campaign {campaign_id}" if campaign_id else "the stored profile"
    try:
        # a snapshot taken before a field was removed still holds it: it never changed a trial, so it is dropped
        profile = Profile.model_validate(without_removed_fields(snap["profile"]))
        world = None if snap.get("world") is None else Profile.model_validate(without_removed_fields(snap["world"]))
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


def campaign_snapshot(camp, lp: LoadedProfile, model, plans: list[dict], *, replanned_from: str | None = None,
                      models=None) -> dict:
    """What a new campaign is planned with, stored beside it: the campaign's resolved settings (trials per cell,
    the hardware file, the planner and online correction), the resolved profile, the finger model's file and hash,
    the cell plans, and with online correction the scoop model's rows every trial is planned with (``models``: the
    (tumble, scoop) models; a resume plans with the same)."""
    mp = model_path(lp)
    return {
        "version": SNAPSHOT_VERSION,
        "campaign": {"trials": camp.trials, "hardware": camp.hardware, "emulate": camp.emulate,
                     "backend": camp.backend, "planner": camp.planner, "adapt": camp.adapt},
        "adapt": None if models is None else {"scoop_rows": [list(r) for r in models[1].rows],
                                              "scoop_prior_n": models[1].prior_n},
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

    from ..domain.profile import format_validation_error
    from ..support.yamlfile import plain
    from .campaign import Campaign, CampaignError

    try:
        data = YAML(typ="safe").load(io.StringIO(text or ""))
    except YAMLError as e:
        raise CampaignError(f"the stored campaign YAML does not parse ({e})", file=label) from None
    if not isinstance(data, dict):
        raise CampaignError("the stored campaign YAML is not a mapping", file=label)
    try:
        return Campaign.model_validate(plain(data))
    except ValidationError as e:
        raise format_validation_error(e, label) from None


def _file_hash(path: Path) -> str | None:
    import hashlib

    try:
        return hashlib.sha256(path.read_bytes()).hexdigest()
    except OSError:
        return None


def _resume_state(st, cid: str, on_notice):
    """(campaign, profile, cell plans, snapshot) of a campaign to resume, from what the store holds (the snapshot
    None for a campaign stored without one)."""
    from .campaign import CampaignError, load_campaign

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
        return camp, lp, None, None
    camp = _campaign_from_text(info["campaign_yaml"], f"stored campaign {cid}")
    c = snap.get("campaign") or {}
    camp = camp.model_copy(update={"trials": c.get("trials", camp.trials), "hardware": c.get("hardware"),
                                   "planner": c.get("planner", camp.planner),
                                   # a campaign stored before online correction planned every trial of a cell alike
                                   "adapt": bool(c.get("adapt", False))})
    lp = profile_from_snapshot(snap["profile"], campaign_id=cid)
    changes = _changes_since(info, snap)
    if lp.hash != info["profile_hash"]:
        changes.append(f"this flickctl reads the stored profile with hash {lp.hash[:12]} (planned with "
                       f"{info['profile_hash'][:12]})")
    if changes and on_notice is not None:
        on_notice(f"since campaign {cid} was planned, " + "; ".join(changes) + "; resuming with the stored "
                  "snapshot (--replan starts a new campaign from the current files)")
    return camp, lp, snap["cell_plans"], snap


def _resume_models(snap: dict | None, lp: LoadedProfile):
    """The (tumble, scoop) models a campaign with online correction was planned with, from its snapshot (None
    without them: the campaign runs with the scoop map alone, see ``campaign._Adapt``)."""
    data = (snap or {}).get("adapt")
    if not data:
        return None
    from .planning.odds import ScoopModel, odds_models

    tumble, _ = odds_models(lp)
    rows = [(str(r[0]), str(r[1]), float(r[2]), float(r[3]), int(r[4]), int(r[5])) for r in data["scoop_rows"]]
    return tumble, ScoopModel(rows=rows, prior_n=float(data.get("scoop_prior_n", 4.0)))


def _resume_adapt(camp, lp: LoadedProfile, snap: dict | None, cid: str, on_notice):
    """(campaign, finger model) of a resume: a resumed campaign keeps its online correction only with the finger
    model it was planned with (correction plans each trial again, with that model): when the model file is gone or
    changed, the missing trials run with the stored cell plans, and the notice says so. The model is the one read
    here (None when correction is off or it cannot be read), for the campaign to plan with."""
    if not camp.adapt:
        return camp, None
    want = ((snap or {}).get("model") or {}).get("hash")
    try:
        model = load_model(lp)
    except FlickctlError:
        model = None
    if want is None or (model is not None and model.hash == want):
        return camp, model
    if on_notice is not None:
        why = "is gone" if model is None else f"changed (hash {want[:12]} -> {model.hash[:12]})"
        on_notice(f"online correction is off for the rest of campaign {cid}: the finger model it was planned with "
                  f"{why}; the missing trials run with the stored cell plans")
    return camp.model_copy(update={"adapt": False}), None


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
    from ..support.store import open_store
    from .campaign import CampaignError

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


@dataclass(frozen=True)
class CampaignView:
    """A campaign's report and what showing it needs. ``report`` is the plain data (what ``--format json`` prints);
    ``paper_table`` and ``geometry`` (the cell's bar and buckets: ``report.cell_geometry``; None when the cell is not
    known) set the match with the paper's table; ``trials`` (the stored results), ``profile`` (the cell as the
    campaign was planned) and ``open_table`` draw the figures."""

    report: dict
    paper_table: str | None
    geometry: dict | None
    trials: list[dict]
    profile: Profile | None
    open_table: bool


def campaign_view(campaign_id: str, store=None) -> CampaignView:
    """A campaign's report with its paper table, its cell and its trials. It only reads, so the store is opened
    read-only (a store nobody may write works)."""
    from ..support.store import open_store
    from .report import cell_geometry

    with open_store(store, readonly=True) as st:
        info = st.campaign(campaign_id)
        snap = st.snapshot(campaign_id)
        try:
            stored = _campaign_from_text(info["campaign_yaml"], campaign_id)
            paper, open_table = stored.paper_table, stored.open_table
        except FlickctlError:  # the report does not need the paper column
            paper, open_table = None, False
        trials = st.trials(campaign_id)
        report = _report(st, campaign_id, trials)
        report["status"] = st.live_status(info)  # a 'running' campaign whose process is gone: interrupted
    # the cell as the campaign was planned, when the campaign stored it; else its profile file, if it still reads
    profile: Profile | None = None
    if snap is not None:
        profile = profile_from_snapshot(snap["profile"], campaign_id=campaign_id).profile
    elif info.get("profile_path"):
        try:
            profile = load_profile(info["profile_path"]).profile
        except FlickctlError:
            profile = None
    geometry = cell_geometry(profile) if profile is not None and paper else None
    return CampaignView(report, paper, geometry, trials, profile, open_table)


def campaign_report(campaign_id: str, store=None) -> dict:
    """A campaign's report as plain data (:func:`campaign_view` has what showing it needs besides)."""
    return campaign_view(campaign_id, store).report


def import_landing(campaign_id: str, trial_index: int, tracker_file, *, store=None, track: str | None = None,
                   x0: float = 0.0, z0: float = 0.0, replace: bool = False) -> dict:
    """A real cell's trial measured afterwards with Tracker: fit its flight and merge apex, range, landing and the
    outcome (from where the fitted flight comes down) into the stored trial.

    A simulated trial (the plant or the emulated cell measured it) is refused, and so is a trial measured with
    Tracker before unless ``replace``; the store keeps every earlier version of the result
    (``TrialStore.measurements``)."""
    from ..domain.outcome import classify_landing
    from ..support.paths import check_store_writable
    from ..support.store import open_store
    from .tracker import flight_parabola, read_tracker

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
        return st.update_landing(campaign_id, trial_index, fields, source=source, replace=replace,
                                 residual=_landing_residual(lp, trial, snap))


def _landing_residual(lp: LoadedProfile, trial: dict, snap: dict | None):
    """For import-landing: what the measured landing teaches the trial's object's residuals (a point, replacing the
    operator's bound), when the trial was planned with online correction on."""
    plan = (trial.get("result") or {}).get("plan") or {}
    if not (plan.get("adapt") or {}).get("on"):
        return None
    from .planning.adapt import residual_row

    model_hash = ((snap or {}).get("model") or {}).get("hash")
    return lambda result: residual_row(lp, trial["object"], result, model_hash, measured=True)
