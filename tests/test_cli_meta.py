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


@pytest.mark.parametrize("path", [p for p, c in TREE if getattr(c, "commands", None)], ids=lambda p: " ".join(p) or "flickctl")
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
    assert "No such command" in err and "Traceback" not in err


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
