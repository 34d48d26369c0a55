"""The flickctl command line: a thin typer layer over the library. Rich output lives here and in ``flickctl.console``.

Every user error (FlickctlError) becomes one line on stderr and exit code 2; heavy modules (torch, pybullet) are
imported only inside the commands that need them, so ``flickctl --help`` stays fast.
"""

from __future__ import annotations

import json
import math
import signal
import sys
import threading
from contextlib import contextmanager
from pathlib import Path

import typer
import typer.core

from .errors import FlickctlError


class _Style:
    """Help in one style for every command: flags show no metavar (they take no value), options say what goes there
    (QUANTITY, DEG, PATH, N, ...) instead of typer's ``<str>``/``<bool>``."""

    def get_params(self, ctx):  # noqa: D102 - click's
        params = super().get_params(ctx)
        for prm in params:
            _set_metavar(prm)
        return params


# what goes after each option (quantities take a unit: '50 cm', '0.5 m/s', '30 g'; angles a bare number of degrees)
_METAVARS = {
    "--height": "QUANTITY", "--range": "QUANTITY", "--arm-speed": "QUANTITY", "--x0": "QUANTITY", "--z0": "QUANTITY",
    "--diameter": "QUANTITY", "--length": "QUANTITY", "--width": "QUANTITY", "--thickness": "QUANTITY",
    "--chamfer": "QUANTITY", "--sim-mass": "QUANTITY", "--alpha-i": "DEG", "--alpha-f": "DEG",
    "--object": "NAME", "--bucket": "NAME", "--track": "NAME", "--shape": "SHAPE",
    "--seed": "N", "--trials": "N", "--workers": "N", "--samples": "N", "--epochs": "N", "--sizes": "N,N,...",
    "--format": "FORMAT", "--engine": "ENGINE", "--backend": "BACKEND", "--address": "ADDRESS", "--resume": "ID",
    "--status": "STATUS",
}


def _set_metavar(prm) -> None:
    if prm.metavar is not None:
        return
    if getattr(prm, "param_type_name", "") == "argument":
        prm.metavar = prm.name.upper()  # CAMPAIGN_ID, TRIAL, PATH: the usage line names what goes there
        desc = getattr(prm, "type_descriptor", None)
        kind = ("PATH" if getattr(desc, "is_path", False) else "N" if getattr(desc, "annotation", None) is int
                else "")
        prm.display_type_rich = lambda ctx, kind=kind: kind  # the type column: PATH, N or nothing (not <str>)
        return
    if getattr(prm, "param_type_name", "") != "option":
        return
    if getattr(prm, "is_flag", False) or getattr(prm, "count", False):
        prm.metavar = ""  # a flag takes no value
        return
    long = max(prm.opts, key=len)
    desc = getattr(prm, "type_descriptor", None)
    if long in _METAVARS:
        prm.metavar = _METAVARS[long]
    elif desc is not None and getattr(desc, "is_path", False):
        prm.metavar = "PATH"
    elif desc is not None and getattr(desc, "annotation", None) is int:
        prm.metavar = "N"
    else:
        prm.metavar = "TEXT"


class _Command(_Style, typer.core.TyperCommand):
    pass


class _Group(_Style, typer.core.TyperGroup):
    pass


app = typer.Typer(
    cls=_Group,
    name="flickctl",
    help="Job runner for a dynamic scoop-and-flick cell: plan, throw and measure flicks of thin objects "
    "into buckets over a bar, in the pybullet plant or on the hardware.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    context_settings={"help_option_names": ["-h", "--help"]},
)
profile_app = typer.Typer(cls=_Group, help="Validate and inspect cell profiles.", no_args_is_help=True)
app.add_typer(profile_app, name="profile")


def _version(value: bool) -> None:
    if value:
        from .api import code_version

        typer.echo(f"flickctl {code_version()}")
        raise typer.Exit(0)


@app.callback()
def _root(
    version: bool = typer.Option(False, "--version", is_eager=True, callback=_version,
                                 help="Print the version (with the git commit of a checkout) and exit."),
) -> None:
    """Job runner for a dynamic scoop-and-flick cell: plan, throw and measure flicks of thin objects into buckets over
    a bar, in the pybullet plant or on the hardware."""


def _campaign_id(given: str, store) -> str:
    """A whole campaign id from the id or a unique prefix of it (see ``flickctl runs``)."""
    from .api import resolve_campaign_id

    return resolve_campaign_id(given, store)

ProfileOpt = typer.Option(
    None,
    "--profile",
    "-p",
    help="Cell profile YAML. Default: profiles/lab.yaml in the current directory, then $FLICKCTL_PROFILE.",
    show_default=False,
)


def _emit_json(obj) -> None:
    sys.stdout.write(json.dumps(obj, indent=2, default=_json_default) + "\n")


def _json_default(o):
    if isinstance(o, Path):
        return str(o)
    if hasattr(o, "tolist"):
        return o.tolist()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def _quantity_option(value: str | None, dimension: str, option: str) -> float | None:
    from .api import parse_quantity

    if value is None:
        return None
    try:
        return parse_quantity(value, dimension)
    except ValueError as e:
        raise FlickctlError(str(e), field=option) from None


@app.command()
def plan(
    object: str = typer.Option(..., "--object", "-o", help="Object name from the profile's catalog."),
    bucket: str | None = typer.Option(None, "--bucket", "-b", help="Target bucket; plans apex and arm speed."),
    height: str | None = typer.Option(None, "--height", help="Target apex above the table: 0.5 or '50 cm'; a bare "
                                                             "number is metres."),
    range_: str | None = typer.Option(
        None, "--range", help="Target stationary range (arm still): 0.5 or '50 cm'; a bare number is metres."
    ),
    arm_speed: str | None = typer.Option(None, "--arm-speed", help="Arm speed for an explicit target: 0.5 or '50 "
                                                                   "cm/s'; a bare number is m/s."),
    profile: Path | None = ProfileOpt,
    no_drag: bool = typer.Option(False, "--no-drag", help="Step 2 without air drag: the paper's v_arm·T."),
    planner: str = typer.Option("flickctl", "--planner", help="flickctl (the highest odds), paper (the paper's two "
                                "steps) or model (the calibrated look-up)."),
    explain: bool = typer.Option(False, "--explain", help="With --planner flickctl: print the five best commands "
                                 "with their odds."),
    store: Path | None = typer.Option(None, "--store", help="Trial store whose campaign trials feed the flickctl "
                                      "planner's scoop model, as batch's do (default runs/flickctl.sqlite, or "
                                      "$FLICKCTL_STORE; a missing file adds nothing).", show_default=False),
    no_adapt: bool = typer.Option(False, "--no-adapt", help="Plan on the forward model as it is, without the "
                                  "object's learned residuals (flickctl objects)."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object instead of a table."),
) -> None:
    """Plan a throw: apex, flight time, arm speed, landing point and bar clearance (the two-step planner).

    Example: flickctl plan --object disc24 --bucket bucket1
    """
    from .api import make_plan

    h = _quantity_option(height, "length", "--height")
    r = _quantity_option(range_, "length", "--range")
    v = _quantity_option(arm_speed, "speed", "--arm-speed")
    result = make_plan(profile, object, bucket=bucket, height=h, range_=r, arm_speed=v, drag=not no_drag,
                       planner=planner, store=_scoop_store(store), adapt=not no_adapt)
    _show(result, as_json, "print_plan")
    if explain and not as_json:
        _show(result, False, "print_candidates")


@app.command()
def throw(
    object: str = typer.Option(..., "--object", "-o", help="Object name from the profile's catalog."),
    alpha_i: str | None = typer.Option(None, "--alpha-i", help="Initial angle of attack α_i: 30 or '0.5 rad'; a bare "
                                                               "number is degrees."),
    alpha_f: str | None = typer.Option(None, "--alpha-f", help="Final angle of attack α_f: -5 or '-0.1 rad'; a bare "
                                                               "number is degrees."),
    arm_speed: str | None = typer.Option(None, "--arm-speed", help="Arm speed at the flick: 0.5 or '50 cm/s'; a bare "
                                                                   "number is m/s (default 0; planned for --bucket)."),
    bucket: str | None = typer.Option(None, "--bucket", "-b", help="Plan the throw into this bucket (needs the "
                                                                   "finger model)."),
    height: str | None = typer.Option(None, "--height", help="Plan for this apex (with --range): 0.5 or '50 cm'; a "
                                                             "bare number is metres."),
    range_: str | None = typer.Option(None, "--range", help="Plan for this stationary range (with --height): 0.5 or "
                                                            "'50 cm'; a bare number is metres."),
    backend: str = typer.Option("sim", "--backend", help="Where to throw: 'sim' (the pybullet plant) or 'hardware' "
                                "(the cell's CAN/RTDE/serial drivers)."),
    emulate: bool = typer.Option(False, "--emulate", help="With --backend hardware: run the real drivers against "
                                 "emulated devices driven by the plant."),
    realtime: bool = typer.Option(False, "--realtime", help="With --emulate: pace the loop in real time (500 Hz)."),
    hardware: Path | None = typer.Option(None, "--hardware", help="Hardware file (default hardware/cell.yaml)."),
    seed: int = typer.Option(0, "--seed", help="Seed of the first trial; trial k uses seed + k."),
    trials: int = typer.Option(1, "--trials", min=1, help="Number of trials."),
    no_noise: bool = typer.Option(False, "--no-noise", help="The nominal plant: no placement, friction, torque or "
                                                            "sensor noise."),
    noise: Path | None = typer.Option(None, "--noise", help="Noise model YAML (default: simulation/noise.yaml, else "
                                                            "built in)."),
    profile: Path | None = ProfileOpt,
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object per trial (one per line)."),
    trace: Path | None = typer.Option(None, "--trace", help="Write the controller's 500 Hz log of every trial as CSV."),
    plot: Path | None = typer.Option(None, "--plot", help="Draw the side view of the throws as PNG."),
    video: Path | None = typer.Option(None, "--video", help="Render the first trial from pybullet's camera as GIF."),
    yes: bool = typer.Option(False, "--yes", "-y", help="Do not ask before throws estimated at over 10 minutes."),
    fidelity: str = typer.Option("reference", "--fidelity", help="The plant's fidelity: reference (the ground "
                                 "truth) or fast (multi-rate stepping, simulation/README.md); recorded with "
                                 "every result."),
    planner: str = typer.Option("flickctl", "--planner", help="With a target: flickctl (the highest odds), paper "
                                "(the paper's two steps) or model (the calibrated look-up)."),
    store: Path | None = typer.Option(None, "--store", help="With a target: the trial store whose campaign trials "
                                      "feed the flickctl planner's scoop model, as batch's do (default "
                                      "runs/flickctl.sqlite, or $FLICKCTL_STORE; read only, the throws are not "
                                      "recorded in it).", show_default=False),
    no_adapt: bool = typer.Option(False, "--no-adapt", help="Plan on the forward model as it is, without the "
                                  "object's learned residuals (flickctl objects)."),
) -> None:
    """Throw an object and measure where it lands (apex, range, bucket): with given finger parameters, or planned.

    Examples: flickctl throw --object disc24 --alpha-i 20 --alpha-f 0 --arm-speed 0.5 --trials 5 --plot throws.png;
    flickctl throw --object disc14 --bucket bucket1 --trials 5 (plans α_i, α_f and the arm speed first)
    """
    from .api import run_throws

    ai = _angle_option(alpha_i, "--alpha-i") if alpha_i is not None else None
    af = _angle_option(alpha_f, "--alpha-f") if alpha_f is not None else None
    v = _quantity_option(arm_speed, "speed", "--arm-speed")
    h = _quantity_option(height, "length", "--height")
    r = _quantity_option(range_, "length", "--range")
    _confirm_duration(trials, "sim" if backend == "sim" or (emulate and not realtime) else "hardware", yes=yes)
    progress = None
    if trials > 1 and not as_json:
        from .console import trial_progress

        progress = trial_progress(trials)
    results = []
    aborted = False

    def on_result(res: dict) -> None:
        results.append(res)
        if as_json:
            sys.stdout.write(json.dumps(res, default=_json_default) + "\n")
            sys.stdout.flush()
        if progress is not None:
            progress.advance(res)

    try:
        enter = None
        if backend == "hardware" and not emulate and sys.stdin.isatty():
            from .api import operator_outcome

            enter = operator_outcome(lambda q: typer.prompt(q))
        with _ctrl_c("throw") as stop:
            run_throws(profile, object, ai, af, v, backend=backend, seed=seed, trials=trials, noise=not no_noise,
                       noise_file=noise, trace=trace, plot=plot, video=video, on_result=on_result,
                       hardware=hardware, emulate=emulate, realtime=realtime, enter_outcome=enter, bucket=bucket,
                       height=h, range_=r, stop=stop, fidelity=fidelity, planner=planner,
                       store=_scoop_store(store), adapt=not no_adapt)
    except KeyboardInterrupt:  # the second Ctrl-C: the finished throws are still shown (and plotted by run_throws)
        aborted = True
    except FlickctlError:
        # the run stopped part-way (e.g. the next trial refused by a cell whose watchdog tripped in the last one:
        # the finger stays e-stopped until the cell is connected again): the finished trials are still shown, then
        # main() prints the reason as one line, exit 2 (with --json they were printed as they finished)
        if progress is not None:
            progress.stop()
            progress = None
        if results and not as_json:
            from .console import print_throws

            print_throws(results)
        raise
    finally:
        if progress is not None:
            progress.stop()
    if not as_json:
        from .console import print_throws

        print_throws(results)
    if aborted or len(results) < trials:
        from .console import print_interrupted

        print_interrupted(len(results), trials)
        raise typer.Exit(130)


@contextmanager
def _ctrl_c(what: str):
    """SIGINT for a run of trials, as a ``stop`` callable for the library: the first Ctrl-C sets the flag (the trial
    in flight finishes and is kept, no new one starts); the second raises KeyboardInterrupt (abort at once). The
    previous handler is restored on the way out. Off the main thread (where no handler can be set) the run simply
    cannot be stopped this way."""
    state = {"stop": False}

    def on_sigint(signum, frame):
        if state["stop"]:
            raise KeyboardInterrupt
        state["stop"] = True
        sys.stderr.write(f"stopping after the {what} in flight (Ctrl-C again to abort)\n")
        sys.stderr.flush()

    if threading.current_thread() is not threading.main_thread():
        yield lambda: state["stop"]
        return
    old = signal.signal(signal.SIGINT, on_sigint)
    try:
        yield lambda: state["stop"]
    finally:
        signal.signal(signal.SIGINT, old)


def _angle_option(value: str, option: str) -> float:
    """Angles on the command line: a plain number is degrees (as --help says); a unit string ('0.5 rad', '20 deg')
    is converted."""
    try:
        deg = float(value)
    except ValueError:
        result = _quantity_option(value, "angle", option)
        assert result is not None
        return result
    if not math.isfinite(deg):
        raise FlickctlError(f"{value!r} is not a finite angle", field=option)
    return math.radians(deg)


StoreOpt = typer.Option(None, "--store", help="Trial store (default runs/flickctl.sqlite, or $FLICKCTL_STORE).",
                        show_default=False)
# the Tracker frame of a measured flight (import-landing, calibrate import-tracker)
TrackOpt = typer.Option(None, "--track", help="Point-mass track name (default: the first).")
X0Opt = typer.Option("0", "--x0", help="Tracker x of the flick point (moves the track into the flick frame): 0.12 or "
                                       "'12 cm'; a bare number is metres.")
Z0Opt = typer.Option("0", "--z0", help="Tracker y of the table surface: 0.03 or '3 cm'; a bare number is metres.")


@app.command()
def batch(
    campaign: Path | None = typer.Argument(None, help="Campaign YAML (profiles/campaigns/table2.yaml, ...)."),
    resume: str | None = typer.Option(None, "--resume", help="Run only the missing trials of this campaign id, "
                                         "with what it was planned with (stored; the files are not needed)."),
    replan: bool = typer.Option(False, "--replan", help="With --resume: plan a new campaign from the current "
                                "campaign file, profile and model instead (the old one is left as it is)."),
    trials: int | None = typer.Option(None, "--trials", min=1, help="Trials per cell (overrides the file; new "
                                         "campaigns)."),
    workers: int = typer.Option(1, "--workers", min=1, help="Worker processes (one pybullet client each)."),
    engine: str = typer.Option("local", "--engine", help="local (process pool) or ray."),
    address: str | None = typer.Option(None, "--address", help="Ray cluster address (with --engine ray)."),
    store: Path | None = StoreOpt,
    profile: Path | None = typer.Option(None, "--profile", "-p", help="Cell profile YAML for a new campaign "
                                           "(overrides the campaign file's; stored with the campaign).",
                                           show_default=False),
    fmt: str = typer.Option("table", "--format", help="Report format at the end: table, markdown, csv or json "
                            "(only the document goes to stdout; progress and notes go to stderr)."),
    as_json: bool = typer.Option(False, "--json", help="Print the report as JSON (same as --format json)."),
    yes: bool = typer.Option(False, "--yes", "-y", help="Do not ask before a campaign estimated at over 10 minutes."),
    fidelity: str = typer.Option("reference", "--fidelity", help="The plant's fidelity: reference (the ground "
                                 "truth) or fast (multi-rate stepping, simulation/README.md); recorded with "
                                 "every result."),
    planner: str | None = typer.Option(None, "--planner", help="flickctl, paper or model (overrides the campaign "
                                       "file's; new campaigns)."),
    no_adapt: bool = typer.Option(False, "--no-adapt", help="No online correction: every trial of a cell is planned "
                                  "alike, on the forward model as it is (overrides the campaign file's adapt; new "
                                  "campaigns)."),
) -> None:
    """Run a campaign of throws into the trial store and print its report (the paper's Table I/II layout).

    Every trial is committed when it finishes; a killed campaign loses nothing and `--resume ID` runs the rest.
    Ctrl-C stops after the trials in flight (exit code 130; a second Ctrl-C aborts at once).
    Example: flickctl batch profiles/campaigns/table2.yaml --trials 2
    """
    from .api import run_batch
    from .console import print_interrupted

    fmt = "json" if as_json else fmt
    _check_format(fmt)
    if resume is not None:
        resume = _campaign_id(resume, store)  # a unique prefix works, as everywhere
    _confirm_duration(*_batch_size(campaign, resume, trials, store, profile), workers=workers, yes=yes)
    progress = {}
    started: dict = {}

    def on_start(cid, info):
        started["id"] = cid
        _note(f"campaign {cid}: {info['missing_trials']} of {info['planned_trials']} trials to run, store "
              f"{_store_path(store)}")
        from .console import trial_progress

        progress["bar"] = trial_progress(info["missing_trials"]) if info["missing_trials"] else None

    def on_trial(res):
        bar = progress.get("bar")
        if bar is not None:
            bar.advance(res)

    try:
        with _ctrl_c("trials") as stop:
            report = run_batch(campaign, resume=resume, store=store, trials=trials, workers=workers, engine=engine,
                               address=address, on_start=on_start, on_trial=on_trial, stop=stop,
                               replan=replan, on_notice=_notice, profile=profile, fidelity=fidelity, planner=planner,
                               adapt=False if no_adapt else None)
    except KeyboardInterrupt:  # the second Ctrl-C: what is committed stays; say how far it got
        if progress.get("bar") is not None:
            progress["bar"].stop()
            progress["bar"] = None
        if "id" not in started:
            sys.stderr.write("interrupted before the campaign started\n")
            raise typer.Exit(130) from None
        from .api import campaign_summary

        row = campaign_summary(started["id"], store)
        print_interrupted(row["finished_trials"], row["planned_trials"], started["id"])
        raise typer.Exit(130) from None
    finally:
        if progress.get("bar") is not None:
            progress["bar"].stop()
    cid = report["campaign_id"]
    from .api import campaign_view

    view = campaign_view(cid, store)
    total = _total_line(view)
    _print_report(view, fmt)
    if total and fmt in ("csv", "json"):
        _note(total)  # the table and markdown carry it; a CSV or JSON document stays the document
    _note(f"store: {_store_path(store)}")
    if report["status"] != "finished":
        print_interrupted(report["finished_trials"], report["planned_trials"], cid)
        raise typer.Exit(130)
    _note(f"next: flickctl report {cid} --plot figures/    (landing scatter, paths, summary)")
    _note(f"      flickctl trials {cid}    (every trial: seed, outcome, apex, landing)")


def _show(data, as_json: bool, printer: str) -> None:
    """``data`` as JSON on stdout with --json, else as the console's table (``console.<printer>``)."""
    if as_json:
        _emit_json(data)
        return
    from . import console

    getattr(console, printer)(data)


def _note(line: str) -> None:
    """A line for the person at the terminal, on stderr (stdout carries only the result)."""
    sys.stderr.write(line + "\n")


def _scoop_store(store: Path | None) -> Path:
    """The store whose trials feed plan's and throw's scoop model: the one batch writes (``--store``, else the
    default store), so a plan on the command line and a campaign's plan see the same scoop outcomes."""
    from .api import default_store_path

    return store if store is not None else default_store_path()


def _store_path(store) -> str:
    from .api import default_store_path

    return str(store if store is not None else default_store_path())


def _total_line(view) -> str | None:
    """'total 107/140 in the target bucket (the paper: ...)' for a Table II layout, else None."""
    from .api import layout, total_line, totals

    kind, rows = layout(view.report, view.paper_table, view.geometry)
    return total_line(totals(kind, rows)) if kind == "table2" and rows else None


# Estimated wall time of one trial [s]. Simulation: the README's Table II campaign, 140 throws in about 45 s on 2
# workers, is 0.65 s of one core per throw. A real cell: tens of seconds per trial (the store's docstring: reset,
# approach, scoop, flick, and the operator's entry), taken as 30 s.
SIM_TRIAL_S = 0.65
HARDWARE_TRIAL_S = 30.0
LONG_RUN_S = 600.0  # over ten minutes: say so first, and ask on a terminal


def _batch_size(campaign, resume, trials, store, profile) -> tuple[int, str]:
    """(trials to run, backend) of a batch, read before it starts (for the estimate)."""
    if resume is not None:
        from .api import campaign_summary

        try:
            row = campaign_summary(resume, store)
        except FlickctlError:
            return 0, "sim"  # run_batch says what is wrong with the id
        return row["planned_trials"] - row["finished_trials"], "sim"
    if campaign is None:
        return 0, "sim"
    from .api import load_campaign

    camp, _, _ = load_campaign(campaign, trials, profile=profile)
    backend = "sim" if camp.backend == "sim" or camp.emulate else "hardware"
    return camp.trials * len(camp.cells), backend


def _confirm_duration(n: int, backend: str, *, workers: int = 1, yes: bool = False) -> None:
    """A run estimated over LONG_RUN_S says its estimate first (stderr) and, on a terminal, asks (--yes skips)."""
    import os

    if n <= 0:
        return
    per = SIM_TRIAL_S if backend == "sim" else HARDWARE_TRIAL_S
    parallel = max(1, min(workers, os.cpu_count() or 1)) if backend == "sim" else 1
    est = n * per / parallel
    if est <= LONG_RUN_S:
        return
    h, m = divmod(round(est / 60), 60)
    _note(f"estimate: {n} trials take about {f'{h} h {m} min' if h else f'{m} min'} "
          f"({per:g} s a trial{f' on {parallel} workers' if parallel > 1 else ''})")
    if yes or not sys.stdin.isatty():
        return
    if not typer.confirm("go on?", default=False, err=True):
        _note("nothing run")
        raise typer.Exit(1)


def _notice(message: str) -> None:
    sys.stderr.write(f"note: {message}\n")


FORMATS = ("table", "markdown", "csv", "json")


def _check_format(fmt: str) -> None:
    if fmt not in FORMATS:
        raise FlickctlError(f"unknown format {fmt!r}; use table, markdown, csv or json", field="--format")


def _print_report(view, fmt: str) -> None:
    """A campaign's report (an ``api.CampaignView``) on stdout in ``fmt``."""
    from .api import render

    _check_format(fmt)
    report = view.report
    if fmt == "table":
        from .console import print_report

        print_report(report, view.paper_table, view.geometry)
    else:
        sys.stdout.write(render(report, fmt, view.paper_table, view.geometry))
        if fmt == "json":
            sys.stdout.write("\n")
    line = _hand_measured_line(report.get("measured_by_hand"))
    if line and fmt in ("table", "markdown"):
        sys.stdout.write(("\n" if fmt == "markdown" else "") + line + "\n")


def _hand_measured_line(counts: dict | None) -> str | None:
    """The report's line on results a person measured (none: no line)."""
    if not counts or not counts.get("trials"):
        return None
    parts = [f"{counts[k]} {label}" for k, label in (("tracker", "imported from Tracker"),
                                                      ("operator", "entered by the operator")) if counts.get(k)]
    return f"measured by hand: {counts['trials']} of {counts['of']} trials ({', '.join(parts)})"


@app.command()
def report(
    campaign_id: str = typer.Argument(..., help="Campaign id (see flickctl runs)."),
    store: Path | None = StoreOpt,
    fmt: str = typer.Option("table", "--format", help="table, markdown, csv or json."),
    plot: Path | None = typer.Option(None, "--plot", help="Folder for landing-scatter and trajectory PNGs (made "
                                        "if missing)."),
    as_json: bool = typer.Option(False, "--json", help="Print the report as JSON (same as --format json)."),
) -> None:
    """Report a campaign: success per object and bucket with Wilson 95% intervals, or height/range errors.

    Example: flickctl report c-20261213-150102-ab12 --format markdown
    """
    from .api import campaign_view, check_output_folder

    _check_format(fmt)
    check_output_folder(plot, "--plot")  # a missing folder is made (in an existing, writable parent)
    view = campaign_view(_campaign_id(campaign_id, store), store)
    if plot is not None:
        from .api import campaign_figures

        for p in campaign_figures(view, plot):
            sys.stderr.write(f"wrote {p}\n")
    _print_report(view, "json" if as_json else fmt)


runs_app = typer.Typer(cls=_Group, invoke_without_command=True)  # its help is the callback's docstring
app.add_typer(runs_app, name="runs")


@runs_app.callback(invoke_without_command=True)
def runs(
    ctx: typer.Context,
    store: Path | None = StoreOpt,
    status: str | None = typer.Option(None, "--status", help="Only campaigns with this status: running, "
                                         "interrupted, failed or finished."),
    as_json: bool = typer.Option(False, "--json", help="Print the campaigns as JSON."),
) -> None:
    """List the campaigns in the trial store (the default), or delete one (runs rm).

    Each campaign: its whole id, name, status, finished/planned trials and file.
    A campaign whose process is gone shows as interrupted.
    Every command that takes a campaign id also takes a prefix of it that only one campaign has.
    Example: flickctl runs --status interrupted
    """
    if ctx.invoked_subcommand is not None:
        return
    from .api import list_campaigns

    rows = list_campaigns(store, status=status)
    _show(rows, as_json, "print_runs")


@runs_app.command("rm")
def runs_rm(
    campaign_id: str = typer.Argument(..., help="Campaign id (or a unique prefix)."),
    store: Path | None = StoreOpt,
    yes: bool = typer.Option(False, "--yes", "-y", help="Delete without asking."),
    as_json: bool = typer.Option(False, "--json", help="Print what was deleted as JSON."),
) -> None:
    """Delete a campaign with its plan and trials (asks first unless --yes; a running campaign is refused).

    Example: flickctl runs rm c-20261213-151103-541d --yes
    """
    from .api import campaign_summary, delete_campaign

    row = campaign_summary(campaign_id, store)
    if not yes:
        if not sys.stdin.isatty():
            raise FlickctlError("deleting needs a confirmation: give --yes (stdin is not a terminal)", field="--yes")
        if not typer.confirm(f"delete campaign {row['campaign_id']} ({row['name']}, {row['status']}, "
                             f"{row['finished_trials']} finished trials)?", default=False, err=True):
            sys.stderr.write("nothing deleted\n")
            raise typer.Exit(1)
    res = delete_campaign(row["campaign_id"], store)
    if as_json:
        _emit_json(res)
    else:
        typer.echo(f"deleted campaign {res['campaign_id']} and its {res['trials']} trials")


@app.command("trials")
def trials_cmd(
    campaign_id: str = typer.Argument(..., help="Campaign id (or a unique prefix)."),
    store: Path | None = StoreOpt,
    as_json: bool = typer.Option(False, "--json", help="Print the trials as JSON."),
) -> None:
    """List a campaign's finished trials: index, object, target, seed, outcome, apex, landing, who measured it.

    The index is what import-landing takes. Example: flickctl trials c-20261213-151103-541d
    """
    from .api import list_trials

    rows = list_trials(campaign_id, store)
    _show(rows, as_json, "print_trials")


@app.command("import-landing")
def import_landing_cmd(
    campaign_id: str = typer.Argument(..., help="Campaign id."),
    trial: int = typer.Argument(..., help="Trial index within the campaign."),
    tracker_file: Path = typer.Argument(..., help="Tracker project (.trk) or exported table of the flight."),
    track: str | None = TrackOpt,
    x0: str = X0Opt,
    z0: str = Z0Opt,
    store: Path | None = StoreOpt,
    replace: bool = typer.Option(False, "--replace", help="Replace a landing imported before (the store keeps the "
                                 "earlier one in the trial's measurement history)."),
    as_json: bool = typer.Option(False, "--json", help="Print the updated trial result as JSON."),
) -> None:
    """Measure a real cell's trial afterwards: fit the Tracker flight and record apex, landing and outcome.

    Simulated trials are refused (the plant measured them). Every earlier version of the result stays in the store.

    Example: flickctl import-landing c-20261213-151103-541d 4 trial4.trk --x0 0.12 --z0 0.03
    """
    from .api import import_landing

    res = import_landing(_campaign_id(campaign_id, store), trial, tracker_file, store=store, track=track,
                         replace=replace, x0=_quantity_option(x0, "length", "--x0") or 0.0,
                         z0=_quantity_option(z0, "length", "--z0") or 0.0)
    if as_json:
        _emit_json(res)
    else:
        typer.echo(f"trial {trial}: {res.get('outcome')} (apex {res['max_height_m']:.3f} m, landing "
                   f"{res['landing_x_m'] if res['landing_x_m'] is None else round(res['landing_x_m'], 3)} m)")


objects_app = typer.Typer(cls=_Group, invoke_without_command=True)  # its help is the callback's docstring
app.add_typer(objects_app, name="objects")


@objects_app.callback(invoke_without_command=True)
def objects(
    ctx: typer.Context,
    profile: Path | None = ProfileOpt,
    store: Path | None = StoreOpt,
    as_json: bool = typer.Option(False, "--json", help="Print the objects as JSON."),
) -> None:
    """Show what online correction learned per object (the default), or forget it (objects reset).

    Each object of the cell's catalog: its landing and apex offsets from the forward model, their uncertainty, and
    the trials behind them (learned from every campaign trial with a known landing; the plant's, a Tracker import or
    the operator's in/short/long).
    Example: flickctl objects --json
    """
    if ctx.invoked_subcommand is not None:
        return
    from .api import list_objects

    _show(list_objects(profile, store), as_json, "print_objects")


@objects_app.command("reset")
def objects_reset(
    object: str = typer.Argument(..., help="Object name from the profile's catalog."),
    profile: Path | None = ProfileOpt,
    store: Path | None = StoreOpt,
    as_json: bool = typer.Option(False, "--json", help="Print what was forgotten as JSON."),
) -> None:
    """Forget an object's learned residuals on this cell (its trials stay in the store).

    Example: flickctl objects reset carton
    """
    from .api import reset_object

    res = reset_object(object, profile, store)
    if as_json:
        _emit_json(res)
    else:
        typer.echo(f"forgot {res['dropped']} observations of {res['object']} on cell {res['cell']}")


calibrate_app = typer.Typer(cls=_Group, help="Calibration: flick data, Tracker import, the finger model, figures.",
                            no_args_is_help=True)
app.add_typer(calibrate_app, name="calibrate")


@calibrate_app.command("collect")
def calibrate_collect(
    profile: Path | None = ProfileOpt,
    samples: int = typer.Option(440, "--samples", min=1, help="Number of flicks (the paper's data set has 440)."),
    out: Path | None = typer.Option(None, "--out", help="Dataset CSV (default calibration/<cell>/flicks.csv)."),
    workers: int = typer.Option(1, "--workers", min=1, help="Parallel worker processes (one pybullet client each)."),
    seed: int = typer.Option(0, "--seed", help="Seed of the sample plan; sample k always gets the same flick."),
    no_noise: bool = typer.Option(False, "--no-noise", help="Collect on the nominal plant."),
    protocol: str = typer.Option("placed", "--protocol",
                                 help="placed: the object put on the finger at (α_s, δ_s), the paper's Sec. III-A; "
                                      "scooped: scooped first, then flicked."),
    as_json: bool = typer.Option(False, "--json", help="Print a JSON summary at the end."),
    fidelity: str = typer.Option("reference", "--fidelity", help="The plant's fidelity: reference (the ground "
                                 "truth) or fast (multi-rate stepping, simulation/README.md); recorded with "
                                 "every result."),
) -> None:
    """Collect flick data in the plant, appending rows as they finish; resumes a partial file.

    Example: flickctl calibrate collect --samples 440 --workers 2
    """
    from .api import calibration_collect

    progress = None
    if not as_json:
        from .console import trial_progress

        progress = trial_progress(samples)
    try:
        summary = calibration_collect(profile, out, samples=samples, seed=seed, workers=workers, noise=not no_noise,
                                      on_row=progress.advance if progress else None, protocol=protocol,
                                      fidelity=fidelity)
    finally:
        if progress is not None:
            progress.stop()
    if as_json:
        _emit_json(summary)
    else:
        typer.echo(f"{summary['file']}: {summary['ran']} flicks run, {summary['already_done']} were already there, "
                   f"{summary['planned']} planned")


@calibrate_app.command("import-tracker")
def calibrate_import_tracker(
    file: Path = typer.Argument(..., help="Tracker project (.trk) or exported data table."),
    object: str = typer.Option(..., "--object", "-o", help="Object name from the profile's catalog."),
    alpha_i: str = typer.Option(..., "--alpha-i", help="α_i of the flick: 30 or '0.5 rad'; a bare number is degrees."),
    alpha_f: str = typer.Option(..., "--alpha-f", help="α_f of the flick: -5 or '-0.1 rad'; a bare number is degrees."),
    append: Path | None = typer.Option(None, "--append", help="Dataset CSV to append the row to."),
    track: str | None = TrackOpt,
    x0: str = X0Opt,
    z0: str = Z0Opt,
    profile: Path | None = ProfileOpt,
    as_json: bool = typer.Option(False, "--json", help="Print the row as JSON."),
) -> None:
    """Fit the flight parabola of a Tracker track and add it as a measured flick.

    Example: flickctl calibrate import-tracker throw7.trk --object disc24 --alpha-i 30 --alpha-f 0 --append data.csv
    """
    from .api import import_tracker

    row = import_tracker(profile, file, object_name=object, alpha_i=_angle_option(alpha_i, "--alpha-i"),
                         alpha_f=_angle_option(alpha_f, "--alpha-f"), append=append, track=track,
                         x0=_quantity_option(x0, "length", "--x0") or 0.0,
                         z0=_quantity_option(z0, "length", "--z0") or 0.0)
    if as_json:
        _emit_json(row)
    else:
        typer.echo(f"{row['source']}: a={row['a']:.4f} b={row['b']:.4f} c={row['c']:.4f}, "
                   f"apex {row['max_height_m']:.3f} m, "
                   f"fit rms {row['fit_rmse_m'] * 1e3:.2f} mm" + (f", appended to {append}" if append else ""))


@calibrate_app.command("train")
def calibrate_train(
    profile: Path | None = ProfileOpt,
    data: Path | None = typer.Option(None, "--data", help="Flick dataset (default calibration/<cell>/flicks.csv)."),
    out: Path | None = typer.Option(None, "--out", help="Model file (default the profile's planner.model)."),
    epochs: int = typer.Option(3000, "--epochs", min=1, help="Most epochs (early stopping on the validation loss)."),
    no_density_weighting: bool = typer.Option(False, "--no-density-weighting", help="Plain mean loss instead of Eq. "
                                                                                    "(3)."),
    seed: int = typer.Option(0, "--seed", help="Seed of the split and the initial weights."),
    force: bool = typer.Option(False, "--force", help="Overwrite an existing model file (without it, an existing "
                               "file is refused: give --out with a new name)."),
    as_json: bool = typer.Option(False, "--json", help="Print the training summary as JSON."),
    prior: str | None = typer.Option(None, "--prior", help="'none' (the default: the paper's network alone) or "
                                     "'physics' (a fitted physics model of the flick, the network learning its "
                                     "residual)."),
    init: Path | None = typer.Option(None, "--init", help="Start from this model (its network and physics "
                                     "parameters) and fine-tune on the flicks: a changed cell of the same finger."),
) -> None:
    """Train the finger model f: (m, a, b, c) -> (α_i, α_f) (paper Eq. (2), density-weighted loss Eq. (3)).

    Example: flickctl calibrate train --data calibration/lab/flicks.csv --out calibration/lab/model.json
    """
    from .api import calibration_train

    summary = calibration_train(profile, data, out, epochs=epochs, density_weighting=not no_density_weighting,
                                seed=seed, force=force, prior=prior, init=init)
    if as_json:
        _emit_json(summary)
    else:
        mae = summary["val_mae_deg"] or (float("nan"), float("nan"))
        typer.echo(f"{summary['model']}: {summary['flights']} flights ({summary['n_train']} train, {summary['n_val']} "
                   f"validation), best epoch {summary['best_epoch']} of {summary['epochs_run']}, validation MAE "
                   f"alpha_i {mae[0]:.2f} deg, alpha_f {mae[1]:.2f} deg; prior {summary['prior']}"
                   + (f", from {summary['init']}" if summary.get("init") else ""))
        if summary.get("physics"):
            rms = summary["physics"]["fit_rms_m"]
            typer.echo("physics fit: " + ", ".join(f"{k} {v:.4g}" for k, v in summary["physics"]["params"].items())
                       + f"; rms apex {100 * rms[0]:.1f} cm, range {100 * rms[1]:.1f} cm, c {100 * rms[2]:.1f} cm")
        if summary.get("warning"):
            typer.echo(f"warning: {summary['warning']}", err=True)
        if summary.get("hint"):
            typer.echo(f"note: {summary['hint']}")


@calibrate_app.command("mass")
def calibrate_mass(
    object: str = typer.Option(..., "--object", "-o", help="Object name from the profile's catalog."),
    profile: Path | None = ProfileOpt,
    alpha_i: str | None = typer.Option(None, "--alpha-i", help="α_i of the scoop: 25 or '0.45 rad'; a bare number is "
                                                               "degrees (default 25)."),
    write: bool = typer.Option(False, "--write", help="Record the mass in the profile's mass calibration file "
                               "(masses.yaml beside the finger model), which the profile loader reads."),
    seed: int = typer.Option(0, "--seed", help="Seed of the simulated cell's noise."),
    backend: str = typer.Option("sim", "--backend", help="'sim' (the pybullet plant) or 'hardware' (the drivers)."),
    emulate: bool = typer.Option(False, "--emulate", help="With --backend hardware: emulated devices driven by the "
                                                          "plant."),
    realtime: bool = typer.Option(False, "--realtime", help="With --emulate: pace the loop in real time (500 Hz)."),
    hardware: Path | None = typer.Option(None, "--hardware", help="Hardware file (default hardware/cell.yaml)."),
    no_noise: bool = typer.Option(False, "--no-noise", help="The nominal plant: no noise."),
    noise: Path | None = typer.Option(None, "--noise", help="Noise model YAML (default: simulation/noise.yaml)."),
    shape: str | None = typer.Option(None, "--shape", help="For an object not in the catalog: 'disc' or 'box'."),
    diameter: str | None = typer.Option(None, "--diameter", help="With --shape disc: the diameter, '70 mm' or 0.07; "
                                                                 "a bare number is metres."),
    length: str | None = typer.Option(None, "--length", help="With --shape box: length along x, '84 mm' or 0.084; a "
                                                             "bare number is metres."),
    width: str | None = typer.Option(None, "--width", help="With --shape box: width, '60 mm' or 0.06; a bare number "
                                                           "is metres."),
    thickness: str | None = typer.Option(None, "--thickness", help="With --shape: thickness, '12 mm' or 0.012; a "
                                                                   "bare number is metres."),
    chamfer: str | None = typer.Option(None, "--chamfer", help="With --shape: edge chamfer (default 0), '2 mm' or "
                                                               "0.002; a bare number is metres."),
    sim_mass: str | None = typer.Option(None, "--sim-mass", help="With --shape in the simulator: the simulated "
                                           "object's true mass, '30 g' or 0.03; a bare number is kg."),
    as_json: bool = typer.Option(False, "--json", help="Print the weighing as JSON."),
) -> None:
    """Weigh an object with the finger: scoop it, tilt it back onto the fingertip off the table, hold still and
    average the motor torques; minus an empty-finger tare, through the five-bar's Jacobian, that is its weight.

    Needs about half a metre of free table ahead of the flick point (the arm moves forward while tilting).
    Example: flickctl calibrate mass --object disc24 --write
    Example: flickctl calibrate mass --object lid --shape disc --diameter 68mm --thickness 12mm --chamfer 3mm
    --sim-mass 30g
    """
    from .api import calibration_mass

    dims = {"diameter": diameter, "length": length, "width": width, "thickness": thickness, "chamfer": chamfer}
    shape_fields = None
    if shape is not None:
        shape_fields = {"shape": shape, **{k: _quantity_option(v, "length", f"--{k}") for k, v in dims.items()
                                           if v is not None}}
    elif any(v is not None for v in dims.values()):
        raise FlickctlError("dimensions describe an object the catalog lacks: give --shape too", field="--shape")
    res = calibration_mass(profile, object, alpha_i=_angle_option(alpha_i, "--alpha-i") if alpha_i else None,
                           seed=seed, write=write, backend=backend, noise=not no_noise, noise_file=noise,
                           hardware=hardware, emulate=emulate, realtime=realtime, shape=shape_fields,
                           sim_mass=_quantity_option(sim_mass, "mass", "--sim-mass"))
    if as_json:
        _emit_json(res)
        return
    cat = res["catalog_mass_kg"]
    typer.echo(f"{res['object']}: {res['mass_kg'] * 1e3:.2f} ± {res['uncertainty_kg'] * 1e3:.2f} g"
               + (f" (catalog {cat * 1e3:.1f} g)" if cat is not None else "")
               + f", load {res['lever_m'] * 1e3:.0f} mm from the elbow, {res['samples']} torque samples"
               + (f"; written to {res['written_to']}" if res["written_to"] else ""))


@calibrate_app.command("density")
def calibrate_density(
    profile: Path | None = ProfileOpt,
    data: Path | None = typer.Option(None, "--data", help="Flick dataset (default calibration/<cell>/flicks.csv)."),
    out: Path = typer.Option(Path("density.png"), "--out", help="PNG to write."),
    as_json: bool = typer.Option(False, "--json", help="Print the file written as JSON."),
) -> None:
    """Draw the data density over range x height (the paper's Fig. 5).

    Example: flickctl calibrate density --out density.png
    """
    from .api import calibration_density

    written = calibration_density(profile, data, out)
    if as_json:
        _emit_json({"png": written})
    else:
        typer.echo(written)


@calibrate_app.command("curve")
def calibrate_curve(
    profile: Path | None = ProfileOpt,
    data: Path | None = typer.Option(None, "--data", help="Flick dataset (default calibration/<cell>/flicks.csv)."),
    out: Path = typer.Option(Path("curve.png"), "--out", help="PNG to write (the CSV goes beside it)."),
    sizes: str = typer.Option("50,100,200,300,440", "--sizes", help="Training-set sizes, comma separated."),
    object: str = typer.Option("disc35", "--object", help="Object thrown (its mass should not be in the training "
                                                          "set)."),
    trials: int = typer.Option(5, "--trials", min=1, help="Throws per query and size."),
    seed: int = typer.Option(0, "--seed", help="Seed of the subsets, the training and the throws."),
    as_json: bool = typer.Option(False, "--json", help="Print the rows as JSON."),
    prior: str = typer.Option("none,physics", "--prior", help="The priors to draw a curve for, comma separated: "
                              "none, physics."),
    init: Path | None = typer.Option(None, "--init", help="Also draw the curve of fine-tuning this model (a changed "
                                     "cell of the same finger) on the subsets."),
) -> None:
    """Learning curves (the paper's Fig. 6): apex and range errors of a low-, a moderate- and a high-density query
    against the number of training flicks, each the mean absolute error of simulated throws.

    Example: flickctl calibrate curve --out curve.png --sizes 50,100,200,440
    """
    from .api import calibration_curve

    try:
        size_list = [int(v) for v in sizes.split(",") if v.strip()]
    except ValueError:
        raise FlickctlError(f"{sizes!r} is not a comma-separated list of numbers", field="--sizes") from None
    if not size_list or min(size_list) < 10:
        raise FlickctlError("training-set sizes must be at least 10", field="--sizes")
    priors = tuple(v.strip() for v in prior.split(",") if v.strip())
    res = calibration_curve(profile, data, out=out, sizes=size_list, object_name=object, trials=trials, seed=seed,
                            priors=priors, init=init)
    if as_json:
        _emit_json(res)
    else:
        for r in res["rows"]:
            h = "n/a" if r["height_mae_m"] is None else f"{100 * r['height_mae_m']:.1f} cm"
            rr = "n/a" if r["range_mae_m"] is None else f"{100 * r['range_mae_m']:.1f} cm"
            typer.echo(f"n {r['n_samples']:4d} {r['prior']:7s} {r['query']:9s} apex MAE {h:>8}, range MAE {rr:>8}")
        typer.echo(f"wrote {res['png']} and {res['csv']}")


hardware_app = typer.Typer(cls=_Group, help="The cell's hardware: pre-flight checks.", no_args_is_help=True)
app.add_typer(hardware_app, name="hardware")


@hardware_app.command("check")
def hardware_check(
    hardware: Path | None = typer.Option(None, "--hardware", help="Hardware file (default hardware/cell.yaml)."),
    emulate: bool = typer.Option(False, "--emulate", help="Check the drivers against the emulated cell."),
    profile: Path | None = ProfileOpt,
    as_json: bool = typer.Option(False, "--json", help="Print the checks as JSON."),
) -> None:
    """Pre-flight: connect to the ODrives, the arm and the IR sensor, read each, verify limits and gains.

    Exit code 2 when any check fails. Example: flickctl hardware check --emulate
    """
    from .api import hardware_check as run_check

    rows = run_check(profile, hardware, emulate=emulate)
    _show(rows, as_json, "print_checks")
    if not all(r["ok"] for r in rows):
        raise typer.Exit(2)


@profile_app.command("validate")
def profile_validate(
    path: Path = typer.Argument(..., help="Profile YAML to check."),
    as_json: bool = typer.Option(False, "--json", help="Print the result as JSON."),
) -> None:
    """Check a profile against the schema; exit code 2 with the file, field and reason when it is invalid.

    Example: flickctl profile validate profiles/lab.yaml
    """
    from .api import profile_fit

    fit = profile_fit(path)
    if fit["error"] is not None:  # it validates, but every plan would fail: not "valid"
        raise FlickctlError(f"its schema checks pass, but no plan can use its finger model: {fit['error']}",
                            file=str(path))
    if as_json:
        _emit_json({"path": str(path), "valid": True, "objects": fit["objects"], "buckets": fit["buckets"],
                    "profile_hash": fit["hash"], "model": fit["model"], "box_warnings": fit["box_warnings"]})
        return
    model = ("no finger model (planner.model is not set: plans give no finger parameters)" if fit["model"] is None
             else f"finger model {fit['model']} fits (flick key matches)")
    typer.echo(f"{path}: valid ({fit['objects']} objects, {fit['buckets']} buckets, profile hash {fit['hash'][:12]}); "
               f"{model}")
    for w in fit["box_warnings"]:
        typer.echo(f"warning: {w}: plans there are extrapolated")


@profile_app.command("show")
def profile_show(
    path: Path | None = typer.Argument(None, help="Profile YAML (default: as for --profile)."),
    as_json: bool = typer.Option(False, "--json", help="Print the validated profile in SI units as JSON."),
) -> None:
    """Show a validated profile in SI units: cell, finger, derived α_s and the object catalog.

    Example: flickctl profile show profiles/lab.yaml
    """
    from .api import describe_profile

    desc = describe_profile(path)
    _show(desc, as_json, "print_profile")


sim_app = typer.Typer(cls=_Group, help="The simulated cell: measured maps of the plant.", no_args_is_help=True)
app.add_typer(sim_app, name="sim")


def _list_option(value: str, option: str, parse) -> list[float]:
    items = [v.strip() for v in value.split(",") if v.strip()]
    if not items:
        raise FlickctlError("give at least one value (comma-separated)", field=option)
    return [parse(v) for v in items]


@sim_app.command("scoop-map")
def sim_scoop_map(
    object_: str = typer.Option(..., "--object", "-o", help="Object name from the profile's catalog."),
    profile: Path | None = ProfileOpt,
    speeds: str = typer.Option("0.3,0.5,0.8", "--speeds", help="Approach speeds, comma-separated, e.g. 0.3,0.5,0.8 "
                                                               "or '30 cm/s'; a bare number is m/s."),
    alpha_i: str = typer.Option("20,25,30,35", "--alpha-i", help="α_i values, comma-separated, e.g. 20,30 or '0.35 "
                                                                 "rad'; a bare number is degrees."),
    seeds: int = typer.Option(20, "--seeds", min=1, help="Trials per point: seeds from the base seed on, the same "
                                                         "seeds at every point."),
    base_seed: int = typer.Option(0, "--base-seed", help="First trial seed (the same seeds at every point)."),
    arm_speed: str = typer.Option("0.5", "--arm-speed", help="Arm speed at the flick that the carry goes to, e.g. "
                                                             "0.5 or '50 cm/s'; a bare number is m/s."),
    workers: int = typer.Option(1, "--workers", min=1, help="Parallel worker processes."),
    no_noise: bool = typer.Option(False, "--no-noise", help="The nominal plant (every seed the same)."),
    plot: Path | None = typer.Option(None, "--plot", help="Write the map as a figure (PNG/SVG/PDF)."),
    as_json: bool = typer.Option(False, "--json", help="Print the map as JSON."),
) -> None:
    """Scoop success over approach speed × α_i in the plant (stopped at the flick command; default noise).

    Example: flickctl sim scoop-map --object pcb1 --speeds 0.3,0.5,0.8 --alpha-i 20,30,35 --seeds 20
    """
    from .api import load_profile, scoop_map

    v = _list_option(speeds, "--speeds", lambda x: _quantity_option(x, "speed", "--speeds"))
    if any(x <= 0 for x in v):
        raise FlickctlError("approach speeds must be positive", field="--speeds")
    a = _list_option(alpha_i, "--alpha-i", lambda x: _angle_option(x, "--alpha-i"))
    lp = load_profile(profile)
    va = _quantity_option(arm_speed, "speed", "--arm-speed")
    assert va is not None  # the option has a default
    from .api import check_output_file

    check_output_file(plot, "--plot")  # before the map's trials, as every other output path
    try:
        lp.profile.object(object_)
    except FlickctlError as e:
        raise FlickctlError(e.reason, file=str(lp.path), field="--object") from None
    result = scoop_map(lp.world, object_, v, a, seeds=seeds, base_seed=base_seed, arm_speed=va, workers=workers,
                       noise=not no_noise)
    if plot is not None:
        from .api import plot_scoop_maps

        plot_scoop_maps([result], plot)
    if as_json:
        _emit_json(result)
        return
    head = "approach m/s " + " ".join(f"{d:>7.1f}°" for d in result["alpha_i_deg"])
    typer.echo(f"{object_}: scooped of {seeds} (seeds {base_seed}..{base_seed + seeds - 1}), arm {va:.2f} m/s at the "
               "flick")
    typer.echo(head)
    for sp, row in zip(result["speeds_mps"], result["scooped"], strict=True):
        typer.echo(f"{sp:>12.2f} " + " ".join(f"{c:>4d}/{seeds:<3d}" for c in row))
    if plot is not None:
        typer.echo(f"figure: {plot}")


cell_app = typer.Typer(cls=_Group, help="Cells: a profile and a calibration folder of their own.", no_args_is_help=True)
app.add_typer(cell_app, name="cell")


@cell_app.command("new")
def cell_new(
    name: str = typer.Argument(..., help="Name of the new cell: profiles/NAME.yaml and calibration/NAME/."),
    source: Path | None = typer.Option(None, "--from", help="Profile to copy. Default: as for --profile "
                                          "(profiles/lab.yaml, then $FLICKCTL_PROFILE).", show_default=False),
    as_json: bool = typer.Option(False, "--json", help="Print what was written as JSON."),
) -> None:
    """Make a new cell from a profile: NAME.yaml beside it (comments kept) and calibration/NAME/ for what it writes.

    The copy keeps planning with the same finger model while its flick key matches (move the bar and the buckets,
    edit the catalog freely). Example: flickctl cell new cell2 --from profiles/lab.yaml
    """
    from .api import new_cell

    out = new_cell(name, source)
    if as_json:
        _emit_json(out)
        return
    typer.echo(f"{out['profile']}: a copy of {out['from']}; its own folder {out['calibration_dir']}/")
    if out["model"] is not None:
        typer.echo(f"plans with {out['model']} while the flick key matches" + ("" if out["fits"] else
                                                                              f" (it does not now: {out['error']})"))


def _styled(typer_app: typer.Typer) -> None:
    """Every command of the tree in the help style of :class:`_Style`."""
    for info in typer_app.registered_commands:
        if info.cls is None or info.cls is typer.core.TyperCommand:
            info.cls = _Command
    for group in typer_app.registered_groups:
        if group.typer_instance is not None:
            _styled(group.typer_instance)


_styled(app)


def usage_line(e) -> str:
    """A click/typer usage error as one line, ``error: OPTION: reason`` (the option, argument or command at fault)."""
    from typer._click import exceptions as ce

    def hint(param) -> str:
        if param is None:
            return ""
        if getattr(param, "param_type_name", "") == "option":
            return max(param.opts, key=len)
        return (param.metavar or param.name or "").upper()

    name, reason = "", e.format_message()
    if isinstance(e, ce.NoSuchOption):
        name = e.option_name
        reason = "no such option"
        if e.possibilities:
            reason += f" (did you mean {', '.join(sorted(e.possibilities))}?)"
    elif isinstance(e, ce.MissingParameter):
        name = hint(e.param) or str(e.param_hint or "")
        reason = "missing (required)"
    elif isinstance(e, ce.BadParameter):
        name = hint(e.param) or str(e.param_hint or "").strip("'")
        reason = e.message
    elif isinstance(e, ce.BadOptionUsage):
        name, reason = e.option_name, e.message
        if "requires an argument" in reason:
            reason = "needs a value"
    else:
        import re

        m = re.match(r"No such command '(.+?)'\.?", e.message)
        if m:
            ctx = getattr(e, "ctx", None)
            names = sorted(getattr(ctx.command, "commands", {})) if ctx is not None else []
            name, reason = m.group(1), "no such command" + (f" (commands: {', '.join(names)})" if names else "")
        else:
            ctx = getattr(e, "ctx", None)
            name, reason = (ctx.command_path if ctx is not None else ""), e.message
    reason = " ".join(str(reason).split())
    if reason[:1].isupper() and not reason[1:2].isupper():
        reason = reason[0].lower() + reason[1:]
    return f"error: {name}: {reason}" if name else f"error: {reason}"


def main(argv: list[str] | None = None) -> int:
    """The console entry point: runs the app, turns every usage error (typer's included) and every FlickctlError into
    one line on stderr with exit code 2."""
    from typer._click import exceptions as ce

    try:
        code = app(args=argv, standalone_mode=False)
    except ce.NoArgsIsHelpError as e:  # a group without a subcommand: its help
        sys.stdout.write(e.format_message() + "\n")
        return 0
    except ce.UsageError as e:
        sys.stderr.write(usage_line(e) + "\n")
        return 2
    except ce.ClickException as e:
        sys.stderr.write(f"error: {' '.join(e.format_message().split())}\n")
        return e.exit_code
    except SystemExit as e:  # typer/click exit
        return e.code if isinstance(e.code, int) else (0 if e.code is None else 1)
    except typer.Abort:
        sys.stderr.write("aborted\n")
        return 1
    except FlickctlError as e:
        sys.stderr.write(f"error: {e.message}\n")
        return e.exit_code
    except KeyboardInterrupt:
        sys.stderr.write("interrupted\n")
        return 130
    return code if isinstance(code, int) else 0
