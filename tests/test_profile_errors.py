"""Bad profiles and bad names fail loudly and clearly: exit code 2, one message naming file, field and reason.

The CLI runs in-process through ``flickctl.cli.main`` (as in test_planner.py); one case also runs in a subprocess to
see the real console script's stderr.
"""

from __future__ import annotations

import copy
import math
import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from ruamel.yaml import YAML

from flickctl.cli import main
from flickctl.domain.profile import Profile, parse_profile
from flickctl.errors import ProfileError
from flickctl.support.yamlfile import plain, read_yaml

ROOT = Path(__file__).resolve().parents[1]
LAB = ROOT / "profiles" / "lab.yaml"
LAB_TEXT = LAB.read_text(encoding="utf-8")


def run(capsys, *args: str) -> tuple[int, str, str]:
    code = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


def variant(tmp_path: Path, name: str, old: str, new: str, count: int = 1) -> Path:
    """A copy of lab.yaml with ``old`` replaced by ``new`` (``old`` must occur exactly ``count`` times)."""
    assert LAB_TEXT.count(old) == count, f"{old!r} occurs {LAB_TEXT.count(old)} times in lab.yaml"
    p = tmp_path / name
    p.write_text(LAB_TEXT.replace(old, new), encoding="utf-8")
    return p


def edited(tmp_path: Path, name: str, edit) -> Path:
    """A copy of lab.yaml edited through ruamel's round-trip loader (comments kept)."""
    yaml = YAML(typ="rt")
    data = yaml.load(LAB_TEXT)
    edit(data)
    p = tmp_path / name
    with p.open("w", encoding="utf-8") as f:
        yaml.dump(data, f)
    return p


def assert_clean_error(code: int, out: str, err: str, *parts: str) -> str:
    text = out + err
    assert code == 2, text
    assert "Traceback" not in text
    assert err.startswith("error: "), err
    assert err.count("\n") == 1, f"not one short line: {err!r}"
    for part in parts:
        assert part in err, f"{part!r} not in {err!r}"
    return err


def assert_names_the_file(code: int, out: str, err: str, path: Path, *parts: str) -> str:
    """A clean error that starts by naming ``path``, with ``parts`` in what follows the name: the temp path holds the
    test's name (and the file's), so a part matched anywhere in the line could be satisfied by the path alone."""
    assert_clean_error(code, out, err)
    prefix = f"error: {path}: "
    assert err.startswith(prefix), f"{err!r} does not start with {prefix!r}"
    rest = err[len(prefix):]
    for part in parts:
        assert part in rest, f"{part!r} not in {rest!r}"
    return err


def validate(capsys, path: Path, *parts: str) -> str:
    code, out, err = run(capsys, "profile", "validate", path)
    return assert_names_the_file(code, out, err, path, *parts)


def plan_with(capsys, path: Path, *parts: str, obj: str = "disc24") -> str:
    code, out, err = run(capsys, "plan", "--profile", path, "--object", obj, "--bucket", "bucket1", "--json")
    assert out == ""
    return assert_names_the_file(code, out, err, path, *parts)


# --- the default profile is fine -------------------------------------------------------------------------------------


def test_lab_profile_is_valid(capsys):
    code, out, err = run(capsys, "profile", "validate", LAB)
    assert code == 0, err
    assert out.startswith(f"{LAB}: valid (10 objects, 2 buckets, profile hash ")


def test_ruamel_round_trip_keeps_the_profile(tmp_path):
    p = edited(tmp_path, "same.yaml", lambda d: None)
    assert parse_profile(read_yaml(p), str(p)).content_hash() == parse_profile(read_yaml(LAB), str(LAB)).content_hash()


# --- one test per bad input --------------------------------------------------------------------------------------------


def test_malformed_yaml(capsys, tmp_path):
    p = variant(tmp_path, "malformed.yaml", "  bar:\n", "  bar: [\n")
    err = validate(capsys, p, "malformed YAML", "line ", "column ")
    plan_with(capsys, p, "malformed YAML")
    bar_line = LAB_TEXT.splitlines().index("  bar:") + 1
    line = int(err.split("line ", 1)[1].split(",", 1)[0])
    assert bar_line <= line <= bar_line + 3  # near the broken flow sequence


def test_tab_indented_yaml(capsys, tmp_path):
    p = variant(tmp_path, "tabs.yaml", "    height: 50 cm", "\theight: 50 cm")
    validate(capsys, p, "malformed YAML", "line ")


def test_unknown_key(capsys, tmp_path):
    p = edited(tmp_path, "colour.yaml", lambda d: d["cell"]["bar"].insert(1, "colour", "red"))
    validate(capsys, p, "cell.bar.colour", "Extra inputs are not permitted")
    plan_with(capsys, p, "cell.bar.colour")


def test_unknown_key_with_a_newline_stays_one_line(capsys, tmp_path):
    p = tmp_path / "newline.yaml"
    p.write_text(LAB_TEXT.replace("  bar:\n", '  bar:\n    "col\\nour": red\n'), encoding="utf-8")
    err = validate(capsys, p, "cell.bar.'col\\nour'", "Extra inputs are not permitted")
    assert err.count("\n") == 1


def test_unknown_top_level_key(capsys, tmp_path):
    p = variant(tmp_path, "toplevel.yaml", "name: lab\n", "name: lab\nbukets: []\n")
    validate(capsys, p, "bukets", "Extra inputs are not permitted")


def test_zero_mass(capsys, tmp_path):
    p = variant(tmp_path, "zero.yaml", "    mass: 24 g", "    mass: 0 g")
    validate(capsys, p, "objects.disc24.mass", "greater than 0")
    plan_with(capsys, p, "objects.disc24.mass")


def test_negative_mass(capsys, tmp_path):
    p = variant(tmp_path, "negative.yaml", "    mass: 24 g", "    mass: -24 g")
    validate(capsys, p, "objects.disc24.mass", "greater than 0")


def test_negative_plain_mass(capsys, tmp_path):
    p = variant(tmp_path, "negative_si.yaml", "    mass: 24 g", "    mass: -0.024")
    validate(capsys, p, "objects.disc24.mass", "greater than 0")


def test_wrong_unit_for_a_mass(capsys, tmp_path):
    p = variant(tmp_path, "24m.yaml", "    mass: 24 g", "    mass: 24 m")
    validate(capsys, p, "objects.disc24.mass: '24 m' has a unit of length ('m'); this field is a mass")
    plan_with(capsys, p, "objects.disc24.mass: '24 m' has a unit of length")


def test_unknown_unit(capsys, tmp_path):
    p = variant(tmp_path, "furlong.yaml", "    height: 50 cm", "    height: 50 furlong")
    validate(capsys, p, "cell.bar.height", "unknown unit 'furlong'")


def test_bucket_nearer_than_the_bar(capsys, tmp_path):
    p = variant(tmp_path, "near.yaml", "      range: 115 cm", "      range: 55 cm")
    validate(capsys, p, "cell", "bucket1", "not beyond the bar")
    plan_with(capsys, p, "not beyond the bar")


def test_duplicate_bucket_names(capsys, tmp_path):
    p = variant(tmp_path, "dup.yaml", "    - name: bucket2", "    - name: bucket1")
    validate(capsys, p, "cell", "unique")


def test_unordered_range(capsys, tmp_path):
    p = variant(tmp_path, "unordered.yaml", "alpha_i_range: [20 deg, 40 deg]", "alpha_i_range: [40 deg, 20 deg]")
    validate(capsys, p, "finger.alpha_i_range: (min, max) must be ordered, got (40.0°, 20.0°)")


def test_unknown_object_name(capsys):
    code, out, err = run(capsys, "plan", "--profile", LAB, "--object", "disc99", "--bucket", "bucket1")
    assert_clean_error(code, out, err, "objects", "unknown object 'disc99'", "disc24")


def test_unknown_bucket_name(capsys):
    code, out, err = run(capsys, "plan", "--profile", LAB, "--object", "disc24", "--bucket", "bucket9")
    assert_clean_error(code, out, err, "cell.buckets", "unknown bucket 'bucket9'", "bucket1, bucket2")


@pytest.mark.parametrize(("obj", "bucket"), [("disc99", "bucket1"), ("disc24", "bucket9")], ids=["object", "bucket"])
def test_unknown_name_message_names_the_file(capsys, obj, bucket):
    code, out, err = run(capsys, "plan", "--profile", LAB, "--object", obj, "--bucket", bucket)
    assert_clean_error(code, out, err, str(LAB))


def test_missing_profile_file(capsys, tmp_path):
    p = tmp_path / "nope.yaml"
    validate(capsys, p, "file not found")
    plan_with(capsys, p, "file not found")


def test_profile_is_a_directory(capsys, tmp_path):
    validate(capsys, tmp_path, "cannot read")


def test_top_level_list(capsys, tmp_path):
    p = tmp_path / "list.yaml"
    p.write_text("- name: lab\n- cell: {}\n", encoding="utf-8")
    validate(capsys, p, "top level", "mapping")
    plan_with(capsys, p, "top level")


def test_empty_file(capsys, tmp_path):
    p = tmp_path / "empty.yaml"
    p.write_text("# nothing here\n", encoding="utf-8")
    validate(capsys, p, "top level", "mapping")


def test_missing_required_field(capsys, tmp_path):
    p = edited(tmp_path, "nomass.yaml", lambda d: d["objects"]["disc24"].pop("mass"))
    validate(capsys, p, "objects.disc24.mass", "Field required")


def test_several_errors_are_counted(capsys, tmp_path):
    def edit(d):
        d["objects"]["disc24"]["mass"] = "0 g"
        d["objects"]["disc35"]["mass"] = "-1 g"

    p = edited(tmp_path, "two.yaml", edit)
    validate(capsys, p, "objects.disc24.mass", "(and 1 more error)")


def test_profile_show_reports_the_same_error(capsys, tmp_path):
    p = variant(tmp_path, "show.yaml", "    mass: 24 g", "    mass: 24 m")
    code, out, err = run(capsys, "profile", "show", p)
    assert_names_the_file(code, out, err, p, "objects.disc24.mass: '24 m' has a unit of length")


def test_real_console_stderr(tmp_path):
    p = variant(tmp_path, "sub.yaml", "    mass: 24 g", "    mass: 24 m")
    proc = subprocess.run([sys.executable, "-m", "flickctl", "profile", "validate", str(p)],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert proc.stdout == ""
    assert proc.stderr.startswith(f"error: {p}: objects.disc24.mass: '24 m' has a unit of length")
    assert "Traceback" not in proc.stderr


def test_huge_integer_mass(capsys, tmp_path):
    p = variant(tmp_path, "huge.yaml", "    mass: 24 g", "    mass: 1" + "0" * 400)
    validate(capsys, p, "objects.disc24.mass")


# --- random mutations never produce a traceback -------------------------------------------------------------------------

BASE = plain(read_yaml(LAB))
assert isinstance(parse_profile(copy.deepcopy(BASE), "x.yaml"), Profile)


def _paths(node, prefix=()):
    """Every path (tuple of keys / indices) to a node below ``node``."""
    out = []
    if isinstance(node, dict):
        items = node.items()
    elif isinstance(node, list):
        items = enumerate(node)
    else:
        return out
    for k, v in items:
        out.append((*prefix, k))
        out.extend(_paths(v, (*prefix, k)))
    return out


def _containers(node, prefix=()):
    out = [prefix] if isinstance(node, dict) else []
    if isinstance(node, dict):
        for k, v in node.items():
            out.extend(_containers(v, (*prefix, k)))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            out.extend(_containers(v, (*prefix, i)))
    return out


PATHS = _paths(BASE)
CONTAINERS = _containers(BASE)

scalars = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(min_value=-(10**500), max_value=10**500),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=12),
    st.sampled_from(["24 g", "24 m", "50 cm", "-1 cm", "0", "20 deg", "1.0 m/s", "nan", "inf g", "1e400 m", "disc",
                     "box", "equal_height", "fixed", "", " ", "0.6 Nm s/rad"]),
)
values = st.recursive(scalars, lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=6), inner,
                                                                                           max_size=3), max_leaves=6)

mutation = st.one_of(
    st.tuples(st.just("delete"), st.sampled_from(PATHS), st.none()),
    st.tuples(st.just("set"), st.sampled_from(PATHS), values),
    st.tuples(st.just("add"), st.sampled_from(CONTAINERS), st.tuples(st.text(min_size=1, max_size=8), values)),
    st.tuples(st.just("root"), st.just(()), values),
)


def _apply(data, op, path, arg):
    if op == "root":
        return arg
    node = data
    for key in path[:-1] if op != "add" else path:
        try:
            node = node[key]
        except (KeyError, IndexError, TypeError):
            return data  # an earlier mutation removed or replaced this path
    if op == "add":
        if isinstance(node, dict):
            key, value = arg
            node[key] = value
        return data
    key = path[-1]
    try:
        if op == "delete":
            del node[key]
        else:
            node[key] = arg
    except (KeyError, IndexError, TypeError):
        pass
    return data


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(mutations=st.lists(mutation, min_size=1, max_size=3))
def test_random_mutations_never_raise_anything_but_profile_error(mutations):
    data = copy.deepcopy(BASE)
    for op, path, arg in mutations:
        data = _apply(data, op, path, arg)
    try:
        prof = parse_profile(data, "x.yaml")
    except ProfileError as e:
        assert e.file == "x.yaml"
        assert e.message.startswith("x.yaml: ")
        assert e.reason
        assert "\n" not in e.message  # one line
    else:
        assert isinstance(prof, Profile)
        # a profile that validates is usable: finite SI numbers, hashable content
        assert len(prof.content_hash()) == 64
        assert all(math.isfinite(o.mass) and o.mass > 0 for o in prof.objects.values())
