"""The flickctl command line: a thin typer layer over the library. Rich output lives here and in ``flickctl.console``.

Every user error (FlickctlError) becomes one line on stderr and exit code 2; heavy modules (torch, pybullet) are
imported only inside the commands that need them, so ``flickctl --help`` stays fast.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Optional

import typer

from .errors import FlickctlError

app = typer.Typer(
    name="flickctl",
    help="Job runner for a dynamic scoop-and-flick cell: plan, throw and measure flicks of thin objects "
    "into buckets over a bar, in the pybullet plant or on the hardware.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    context_settings={"help_option_names": ["-h", "--help"]},
)
profile_app = typer.Typer(help="Validate and inspect cell profiles.", no_args_is_help=True)
app.add_typer(profile_app, name="profile")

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
    from .units import parse_quantity

    if value is None:
        return None
    try:
        return parse_quantity(value, dimension)
    except ValueError as e:
        raise FlickctlError(str(e), field=option) from None


@app.command()
def plan(
    object: str = typer.Option(..., "--object", "-o", help="Object name from the profile's catalog."),
    bucket: Optional[str] = typer.Option(None, "--bucket", "-b", help="Target bucket; plans apex and arm speed."),
    height: Optional[str] = typer.Option(None, "--height", help="Target apex above the table, e.g. 0.5 or '50 cm'."),
    range_: Optional[str] = typer.Option(
        None, "--range", help="Target stationary range (arm still), e.g. 0.5 or '50 cm'."
    ),
    arm_speed: Optional[str] = typer.Option(None, "--arm-speed", help="Arm speed for an explicit target [m/s]."),
    profile: Optional[Path] = ProfileOpt,
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object instead of a table."),
) -> None:
    """Plan a throw: apex, flight time, arm speed, landing point and bar clearance (the two-step planner).

    Example: flickctl plan --object disc24 --bucket bucket1
    """
    from .api import make_plan

    h = _quantity_option(height, "length", "--height")
    r = _quantity_option(range_, "length", "--range")
    v = _quantity_option(arm_speed, "speed", "--arm-speed")
    result = make_plan(profile, object, bucket=bucket, height=h, range_=r, arm_speed=v)
    if as_json:
        _emit_json(result)
    else:
        from .console import print_plan

        print_plan(result)


@profile_app.command("validate")
def profile_validate(path: Path = typer.Argument(..., help="Profile YAML to check.")) -> None:
    """Check a profile against the schema; exit code 2 with the file, field and reason when it is invalid.

    Example: flickctl profile validate profiles/lab.yaml
    """
    from .profile import load_profile

    lp = load_profile(path)
    typer.echo(f"{path}: valid ({len(lp.profile.objects)} objects, {len(lp.profile.cell.buckets)} buckets, "
               f"profile hash {lp.hash[:12]})")


@profile_app.command("show")
def profile_show(
    path: Optional[Path] = typer.Argument(None, help="Profile YAML (default: as for --profile)."),
    as_json: bool = typer.Option(False, "--json", help="Print the validated profile in SI units as JSON."),
) -> None:
    """Show a validated profile in SI units: cell, finger, derived α_s and the object catalog.

    Example: flickctl profile show profiles/lab.yaml
    """
    from .api import describe_profile

    desc = describe_profile(path)
    if as_json:
        _emit_json(desc)
    else:
        from .console import print_profile

        print_profile(desc)


def main(argv: list[str] | None = None) -> int:
    try:
        app(args=argv, standalone_mode=True)
    except SystemExit as e:  # typer/click exit
        code = e.code if isinstance(e.code, int) else (0 if e.code is None else 1)
        return code
    except FlickctlError as e:
        sys.stderr.write(f"error: {e.message}\n")
        return e.exit_code
    except KeyboardInterrupt:
        sys.stderr.write("interrupted\n")
        return 130
    return 0
