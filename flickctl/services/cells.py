"""Cells and profiles: a profile described, a new cell (a profile and a calibration folder of its own), whether
a profile's finger model fits it, the hardware pre-flight."""

from __future__ import annotations

import math
import os
from pathlib import Path

from ..domain.kinematics import FiveBarKinematics
from ..domain.profile import LoadedProfile, load_profile
from ..errors import FlickctlError
from .planning.service import model_path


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


def hardware_check(profile, hardware=None, *, emulate: bool = False) -> list[dict]:
    """Pre-flight of the hardware: connect, read every device, verify limits and gains."""
    from ..hardware.cell import open_backend, preflight
    from ..hardware.config import load_hardware

    lp = profile if isinstance(profile, LoadedProfile) else load_profile(profile)
    hw = load_hardware(hardware)
    backend = open_backend(lp.profile, hw, emulate=emulate)
    return preflight(backend, lp.profile)


#: a cell's name: it names profiles/<name>.yaml and calibration/<name>/, so a plain file name
_CELL_NAME = r"[A-Za-z0-9][A-Za-z0-9_.-]{0,63}"


def new_cell(name: str, source=None) -> dict:
    """Copy the profile ``source`` (default: as for --profile) to ``<its folder>/<name>.yaml`` with ``name: <name>``,
    comments kept, and make the cell's own folder ``calibration/<name>/`` beside the profiles folder. The copy keeps
    pointing at the same finger model (planner.model, re-expressed relative to the new file) while the flick key
    matches; what the new cell writes (masses, flicks, a model of its own) goes to its own folder."""
    import re

    from ruamel.yaml import YAML

    from ..domain.profile import resolve_profile_path
    from ..support.paths import check_output_file
    from ..support.yamlfile import read_yaml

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
    from ..errors import ModelUnavailable
    from .calibration.model import LearnedFingerModel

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
    from .calibration.modelfile import _ABSENT

    return None if v is _ABSENT else v
