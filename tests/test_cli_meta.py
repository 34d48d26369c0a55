"""The command tree: every command has help, `--help` works everywhere and stays light (no torch, no pybullet)."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
import typer.main

from flickctl.cli import app, main

ROOT = Path(__file__).resolve().parents[1]
HEAVY = ("torch", "pybullet", "pybullet_data", "pybullet_utils", "pybullet_envs")


def _walk(cmd, path=()):
    yield path, cmd
    for name, sub in sorted(getattr(cmd, "commands", {}).items()):
        yield from _walk(sub, (*path, name))


ROOT_CMD = typer.main.get_command(app)
TREE = list(_walk(ROOT_CMD))
IDS = [" ".join(p) or "flickctl" for p, _ in TREE]


def test_the_tree_has_the_documented_commands():
    paths = {" ".join(p) for p, _ in TREE}
    assert {"plan", "profile", "profile validate", "profile show"} <= paths


@pytest.mark.parametrize(("path", "cmd"), TREE, ids=IDS)
def test_every_command_has_help_text(path, cmd):
    text = (cmd.help or cmd.short_help or "").strip()
    assert text, f"{' '.join(path) or 'flickctl'} has no help text"
    assert not cmd.hidden or path == ()
    for param in cmd.params:
        if param.name in ("help",):
            continue
        assert (getattr(param, "help", None) or "").strip(), f"{' '.join(path)}: {param.name} has no help text"


@pytest.mark.parametrize(("path", "cmd"), TREE, ids=IDS)
def test_help_exits_0(capsys, path, cmd):
    code = main([*path, "--help"])
    out, err = capsys.readouterr()
    assert code == 0, err
    assert "Usage" in out
    first_line = (cmd.help or "").strip().splitlines()[0]
    assert first_line[:30] in " ".join(out.split())  # the help text is shown (rich may re-wrap it)
    for name in getattr(cmd, "commands", {}):
        assert name in out  # groups list their subcommands


# groups that do something of their own without a subcommand (``runs`` lists the campaigns)
LISTING_GROUPS = {("runs",), ("objects",)}


@pytest.mark.parametrize("path", [p for p, c in TREE if getattr(c, "commands", None) and p not in LISTING_GROUPS],
                         ids=lambda p: " ".join(p) or "flickctl")
def test_groups_without_a_subcommand_show_help(capsys, path):
    code = main(list(path))
    out, err = capsys.readouterr()
    assert "Usage" in out + err
    assert code in (0, 2)  # click's no_args_is_help exits 0 or 2 depending on the version; never a crash


def test_short_help_option(capsys):
    assert main(["-h"]) == 0
    assert "plan" in capsys.readouterr().out


def test_unknown_command_is_a_usage_error(capsys):
    assert main(["fly"]) == 2
    _, err = capsys.readouterr()
    assert err.startswith("error: fly: no such command (commands: batch,") and "Traceback" not in err
    assert err.count("\n") == 1


_PROBE = textwrap.dedent(
    """
    import json, sys

    HEAVY = {heavy!r}
    attempted = []

    class Recorder:
        # a meta-path finder that sees every import attempt (even one inside try/except ImportError) and finds nothing
        def find_spec(self, name, path=None, target=None):
            if name.split(".")[0] in HEAVY:
                attempted.append(name)
            return None

    sys.meta_path.insert(0, Recorder())
    already = sorted(m for m in sys.modules if m.split(".")[0] in HEAVY)

    from flickctl.cli import main

    codes = [main(list(a)) for a in {argvs!r}]
    loaded = sorted(m for m in sys.modules if m.split(".")[0] in HEAVY)
    sys.stdout.write("\\n@@PROBE@@" + json.dumps(dict(
        codes=codes, already=already, attempted=attempted, loaded=loaded,
        cli_loaded="flickctl.cli" in sys.modules, typer_loaded="typer" in sys.modules,
    )) + "\\n")
    """
)


def _probe(argvs):
    code = _PROBE.format(heavy=HEAVY, argvs=argvs)
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr
    assert "Traceback" not in proc.stderr
    return json.loads(proc.stdout.rsplit("@@PROBE@@", 1)[1])


def test_help_does_not_import_torch_or_pybullet():
    argvs = [["--help"], *[[*p, "--help"] for p, _ in TREE if p]]
    res = _probe(argvs)
    assert res["codes"] == [0] * len(argvs)
    # the probe itself worked: it ran after the CLI was imported and nothing heavy was preloaded (sitecustomize, .pth)
    assert res["cli_loaded"] and res["typer_loaded"]
    assert res["already"] == []
    assert res["loaded"] == [], f"--help imported {res['loaded']}"
    assert res["attempted"] == [], f"--help tried to import {res['attempted']}"


def test_the_probe_would_see_an_import():
    """Guard against a vacuous check: the same probe does report a heavy import when one happens."""
    code = _PROBE.format(heavy=("json_probe_dummy", "fractions"), argvs=[["--help"]]).replace(
        "codes = [", "import fractions\ncodes = ["
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, cwd=ROOT)
    res = json.loads(proc.stdout.rsplit("@@PROBE@@", 1)[1])
    assert "fractions" in res["attempted"] or "fractions" in res["loaded"]


def test_plan_stays_light_too(tmp_path):
    """The planning path (plan --json) needs no torch/pybullet either."""
    argvs = [["plan", "--profile", str(ROOT / "profiles" / "lab.yaml"), "--object", "disc24", "--bucket", "bucket1",
              "--json"]]
    res = _probe(argvs)
    assert res["codes"] == [0]
    assert res["loaded"] == [] and res["attempted"] == []


def test_python_m_flickctl_help():
    proc = subprocess.run([sys.executable, "-m", "flickctl", "--help"], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert "Usage" in proc.stdout
    for name in ROOT_CMD.commands:
        assert name in proc.stdout
    assert "Traceback" not in proc.stderr


# ---------------------------------------------------------------------------------------- help and errors, one style
# (in the style of sqlite-utils' test_cli_meta: walk the click command tree, check every command and option)

import re  # noqa: E402

OPTIONS = [(path, cmd, prm) for path, cmd in TREE for prm in cmd.params
           if getattr(prm, "param_type_name", "") == "option"]
OPT_IDS = [f"{' '.join(p) or 'flickctl'} {max(prm.opts, key=len)}" for p, _, prm in OPTIONS]
TYPE_TAG = re.compile(r"<(str|bool|int|float|path|text|integer)>", re.I)


def _help(capsys, path) -> str:
    import os

    old = os.environ.get("COLUMNS")
    os.environ["COLUMNS"] = "250"  # wide: one help row, one line
    try:
        assert main([*path, "--help"]) == 0
    finally:
        if old is None:
            os.environ.pop("COLUMNS")
        else:
            os.environ["COLUMNS"] = old
    out = capsys.readouterr().out
    return " ".join(re.sub(r"[│╭╮╰╯─]", " ", out).split())


@pytest.mark.parametrize(("path", "cmd"), TREE, ids=IDS)
def test_help_shows_every_option_help_whole(capsys, path, cmd):
    """Rich reads [m] as markup and drops it: every option's help must come out as written, with its units."""
    text = _help(capsys, path)
    for prm in cmd.params:
        h = " ".join((getattr(prm, "help", None) or "").split())
        assert h in text, f"{' '.join(path)} {prm.name}: help is not shown as written (markup ate part of it?)"
    assert not TYPE_TAG.search(text), f"{' '.join(path) or 'flickctl'}: help shows a type tag {TYPE_TAG.search(text)[0]}"
    # an empty unit or a swallowed bracket leaves ' .' / '()' / '[]' behind
    for empty in (" .", "()", "[]", " ,"):
        assert empty not in text.replace("...", ""), f"{' '.join(path) or 'flickctl'}: help has {empty!r}"


@pytest.mark.parametrize(("path", "cmd", "prm"), OPTIONS, ids=OPT_IDS)
def test_option_metavars(path, cmd, prm):
    """Flags take no value and show none; every other option says what goes there (QUANTITY, DEG, PATH, ...)."""
    import typer.main as tm

    root = tm.get_command(app)
    ctx = root.make_context("flickctl", list(path) + ["--help"], resilient_parsing=True)
    sub = root
    for name in path:
        sub = sub.commands[name]
    live = next(q for q in sub.get_params(ctx) if q.name == prm.name)
    if getattr(live, "is_flag", False):
        assert live.metavar == "", f"{max(prm.opts, key=len)} is a flag: no metavar"
    else:
        assert live.metavar and live.metavar.isupper() or "," in (live.metavar or ""), live.metavar


QUANTITY_OPTS = {"--height", "--range", "--arm-speed", "--x0", "--z0", "--diameter", "--length", "--width",
                 "--thickness", "--chamfer", "--sim-mass"}


@pytest.mark.parametrize(("path", "cmd", "prm"), [o for o in OPTIONS if max(o[2].opts, key=len) in
                                                  QUANTITY_OPTS | {"--alpha-i", "--alpha-f"}],
                         ids=lambda v: v if isinstance(v, str) else None)
def test_quantity_help_says_the_bare_unit(capsys, path, cmd, prm):
    text = _help(capsys, path)
    long = max(prm.opts, key=len)
    expected = "DEG" if long.startswith("--alpha") else "QUANTITY"
    assert re.search(rf"{re.escape(long)} (?:-\w )?{expected} ", text), f"{long} should show {expected}"
    assert "a bare number is" in prm.help


def _one_line_error(capsys, argv, *, names):
    code = main(argv)
    out, err = capsys.readouterr()
    assert code == 2, (argv, code, err)
    assert err.count("\n") == 1 and err.startswith("error: "), (argv, err)
    assert "Traceback" not in err and "╭" not in err and "Usage" not in err
    assert any(err.startswith(f"error: {n}: ") for n in names), (argv, err)
    return err


@pytest.mark.parametrize(("path", "cmd"), [t for t in TREE if t[0]], ids=IDS[1:])
def test_unknown_option_is_one_line(capsys, path, cmd):
    err = _one_line_error(capsys, [*path, "--no-such-option"], names=["--no-such-option"])
    assert "no such option" in err


@pytest.mark.parametrize(("path", "cmd", "prm"), [o for o in OPTIONS if not getattr(o[2], "is_flag", False)
                                                  and o[2].name != "help"], ids=lambda v: v if isinstance(v, str) else None)
def test_option_without_its_value_is_one_line(capsys, path, cmd, prm):
    long = max(prm.opts, key=len)
    err = _one_line_error(capsys, [*path, long], names=[long])
    assert "needs a value" in err


RANGED = [o for o in OPTIONS if getattr(o[2], "min", None) is not None]


@pytest.mark.parametrize(("path", "cmd", "prm"), RANGED, ids=lambda v: v if isinstance(v, str) else None)
def test_out_of_range_is_one_line_naming_the_flag(capsys, path, cmd, prm):
    long = max(prm.opts, key=len)
    err = _one_line_error(capsys, [*path, long, str(prm.min - 1)], names=[long])
    assert f"greater than or equal to {prm.min}" in err


def test_ranged_options_exist():
    assert {max(p.opts, key=len) for _, _, p in RANGED} >= {"--trials", "--workers", "--epochs"}


@pytest.mark.parametrize(("path", "cmd"), [t for t in TREE if any(getattr(q, "required", False) for q in t[1].params)],
                         ids=lambda v: v if isinstance(v, str) else None)
def test_missing_required_is_one_line(capsys, path, cmd):
    first = next(q for q in cmd.params if q.required)
    name = max(first.opts, key=len) if first.param_type_name == "option" else (first.metavar or first.name).upper()
    err = _one_line_error(capsys, list(path), names=[name])
    assert "missing" in err


def test_a_bad_integer_is_one_line(capsys):
    _one_line_error(capsys, ["throw", "--object", "disc24", "--trials", "many"], names=["--trials"])


def test_version(capsys):
    from flickctl import __version__

    assert main(["--version"]) == 0
    out = capsys.readouterr().out
    assert out.startswith(f"flickctl {__version__}") and out.count("\n") == 1


def test_python_m_version():
    proc = subprocess.run([sys.executable, "-m", "flickctl", "--version"], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0 and proc.stdout.startswith("flickctl "), proc.stderr


RESULT_COMMANDS = {("plan",), ("throw",), ("batch",), ("report",), ("runs",), ("runs", "rm"), ("trials",),
                   ("import-landing",), ("calibrate", "collect"), ("calibrate", "import-tracker"),
                   ("calibrate", "train"), ("calibrate", "mass"), ("calibrate", "curve"), ("calibrate", "density"),
                   ("hardware", "check"), ("profile", "show"), ("profile", "validate"),
                   ("cell", "new"), ("sim", "scoop-map"), ("objects",), ("objects", "reset")}


@pytest.mark.parametrize("path", sorted(RESULT_COMMANDS), ids=" ".join)
def test_every_command_that_prints_a_result_has_json(path):
    """Every leaf command prints a result, so every leaf is in the list (a new command must be added to it)."""
    leaves = {p for p, c in TREE if p and not getattr(c, "commands", None)}
    assert leaves <= RESULT_COMMANDS | {("runs",)}, leaves - RESULT_COMMANDS
    cmd = ROOT_CMD
    for name in path:
        cmd = cmd.commands[name]
    assert any("--json" in getattr(q, "opts", ()) for q in cmd.params), f"{' '.join(path)} has no --json"
