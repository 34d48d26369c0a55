"""The finger model's file: its format and version, writing it (:func:`save_model`), its content hash, and the
flick key that decides which profiles it fits (see :mod:`.model` for the format's fields)."""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import os
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ...domain.profile import fields_hash
from ...errors import ModelUnavailable

if TYPE_CHECKING:
    from .training import TrainResult

FORMAT = "flickctl-finger-model"
VERSION = 2
INPUTS = ("mass_kg", "a", "b", "c")
OUTPUTS = ("alpha_i_rad", "alpha_f_rad")
RETRAIN = "retrain with `flickctl calibrate train`"
_LAYERS = ("W1", "b1", "W2", "b2", "W3", "b3")


# --------------------------------------------------------------------------------------------------------------------
# the model file


def _plain(obj):
    """JSON-like plain data (dict/list/str/int/float/bool/None) for ``meta``; numpy scalars/arrays converted."""
    def default(o):
        if isinstance(o, np.ndarray):
            return o.tolist()
        if isinstance(o, np.generic):
            return o.item()
        if isinstance(o, Path):
            return str(o)
        raise TypeError(f"meta holds a {type(o).__name__}, which a model file cannot store")
    return json.loads(json.dumps(obj, default=default))


# --------------------------------------------------------------------------------------------------------------------
# the flick key


def plant_fields(*, noise: bool = True) -> dict:
    """The simulated flicks' side of the flick key, flat: the plant's settings as ``calibration collect`` builds
    them (the open table), the control period, the air density of the drag, the noise model (``NoiseSpec``'s
    defaults, or None for ``--no-noise``) and the controller's parameters (``ThrowParams``' defaults and the
    numeric constants of ``flickctl.services.controller`` and its controller classes)."""
    import dataclasses

    from ...domain.ballistics import AIR_DENSITY
    from ...domain.port import CONTROL_PERIOD
    from ...sim.noise import NoiseSpec
    from ...sim.plant import PlantSettings
    from .. import controller

    out: dict = {}
    settings = PlantSettings(obstacles=False)  # as flickctl.services.calibration.collect builds the plant
    for f in dataclasses.fields(settings):
        # the fidelity and its multi-rate stepping stay out (issue 18): the fast plant runs the reference's step
        # and solver while the flick's contacts are live, and its free flight is shown equal to the reference's,
        # throw by throw, by bench/fidelity.py (apex and landing within 3 mm on average, 1 cm at most: below the
        # ~1 cm scatter of the flicks a model is fitted to); a model collected at either fidelity describes the
        # same finger. Changing the physics (step, solver, margins, drag) still changes the key.
        if f.metadata.get("flick_key", True):
            out[f"plant.{f.name}"] = _plain(getattr(settings, f.name))
    out["plant.control_period"] = CONTROL_PERIOD
    out["plant.air_density"] = AIR_DENSITY
    if noise:
        for k, v in NoiseSpec().model_dump(mode="json").items():
            out[f"noise.{k}"] = v
    else:
        out["noise"] = None
    for f in dataclasses.fields(controller.ThrowParams):
        if f.default is not dataclasses.MISSING:
            out[f"controller.{f.name}"] = _plain(f.default)

    def numeric(v) -> bool:
        return isinstance(v, (int, float)) and not isinstance(v, bool)

    for name, v in sorted(vars(controller).items()):
        if name.isupper() and numeric(v):
            out[f"controller.{name}"] = v
        elif isinstance(v, type) and v.__module__ == controller.__name__:
            for cname, cv in sorted(vars(v).items()):
                if cname.isupper() and numeric(cv):
                    out[f"controller.{name}.{cname}"] = cv
    return out


def flick_key(profile, basis: dict) -> dict:
    """The flick key of ``profile`` for flicks taken as ``basis`` says (``dataset.flick_basis``: objects,
    simulated, scooped; optional ``noise``, default True): {hash, objects, simulated, scooped, noise, fields}."""
    from ...domain.profile import flick_fields

    objects = sorted(basis.get("objects", []))
    scooped, simulated = bool(basis.get("scooped", True)), bool(basis.get("simulated", True))
    noise = bool(basis.get("noise", True))
    fields = flick_fields(profile, objects, scooped=scooped)
    if simulated:
        fields.update(plant_fields(noise=noise))
    return {"hash": fields_hash(fields), "objects": objects, "simulated": simulated, "scooped": scooped,
            "noise": noise, "fields": fields}


def key_differences(recorded: dict, current: dict) -> list[tuple[str, object, object]]:
    """(field, the model's value, the profile's value) for every field that differs; ``_ABSENT`` where one side
    lacks it."""
    a, b = recorded.get("fields", {}), current.get("fields", {})
    # an object the profile lacks (``flick_fields`` records it as None): one entry, not one per field
    gone = {k for k, v in b.items() if k.startswith("objects.") and k.count(".") == 1 and v is None}
    out: list[tuple[str, object, object]] = []
    for k in sorted(set(a) | set(b)):
        if k in gone:
            out.append((k, "flicked for the model", _ABSENT))
        elif any(k.startswith(g + ".") for g in gone):
            continue
        elif a.get(k, _ABSENT) != b.get(k, _ABSENT):
            out.append((k, a.get(k, _ABSENT), b.get(k, _ABSENT)))
    return out


class _Absent:
    def __repr__(self) -> str:
        return "(absent)"


_ABSENT = _Absent()


def _value(v) -> str:
    if v is _ABSENT:
        return "(absent)"
    if v is None:
        return "none"
    if isinstance(v, float):
        return repr(v)
    return json.dumps(v) if not isinstance(v, str) else v


def mismatch_message(diffs: list[tuple[str, object, object]], profile_file: str, *, shown: int = 4) -> str:
    """The one-line reason a model does not fit a profile: each differing field with both values, and what to do."""
    parts = []
    for k, mine, theirs in diffs[:shown]:
        where = "this flickctl" if k.split(".")[0] in ("plant", "noise", "controller") else profile_file
        if theirs is _ABSENT and k.startswith("objects."):
            parts.append(f"{k} was flicked for the model but {profile_file} has no object of that name")
        else:
            parts.append(f"{k} is {_value(mine)} in the model, {_value(theirs)} in {where}")
    more = len(diffs) - shown
    text = "the finger model does not fit this profile: " + "; ".join(parts)
    if more > 0:
        text += f" (and {more} more field{'s' if more > 1 else ''}: {', '.join(k for k, _, _ in diffs[shown:])})"
    code = any(k.split(".")[0] in ("plant", "noise", "controller") for k, _, _ in diffs)
    prof = any(k.split(".")[0] not in ("plant", "noise", "controller") for k, _, _ in diffs)
    todo = []
    if prof:
        todo.append("set the profile's values back to the model's, or give this cell a finger model of its own "
                    f"(flickctl calibrate collect --profile {profile_file}, then flickctl calibrate train --profile "
                    f"{profile_file}, then point planner.model at it)")
    if code:
        todo.append("the plant or controller changed since these flicks were taken: collect them again with this "
                    "flickctl and retrain (flickctl calibrate collect, then flickctl calibrate train --force)")
    return text + "; " + "; ".join(todo)


#: top-level keys and ``meta`` keys that record where and with which code a model was trained, not what it is
_PROVENANCE_KEYS = ("created", "dataset_file")
_PROVENANCE_META = ("code_version", "dataset", "profile")


def content_hash(payload: dict) -> str:
    """The model's hash: sha256 of its content as canonical JSON, without the provenance-only fields (paths, code
    version, a creation time in older files), so the same data and seed give the same hash wherever trained."""
    body = {k: v for k, v in payload.items() if k not in _PROVENANCE_KEYS}
    if isinstance(body.get("meta"), dict):
        body["meta"] = {k: v for k, v in body["meta"].items() if k not in _PROVENANCE_META}
    blob = json.dumps(body, sort_keys=True, separators=(",", ":"), allow_nan=True)
    return hashlib.sha256(blob.encode()).hexdigest()


def save_model(path, result: TrainResult, *, dataset_hash: str, profile_hash: str, query_c: float | None = None,
               meta: dict | None = None, flick: dict | None = None, box: dict | None = None,
               dataset_file: str | Path | None = None, prior: dict | None = None) -> Path:
    """Write ``result`` as one model file (JSON: plain lists and floats, no torch needed to read it), atomically.

    ``query_c`` is the c the planner should use for target parabolas (normally the median c of the training
    flights, ``result.query_c``, which is used when it is not given). ``flick``: the flick key (:func:`flick_key`);
    ``box``: the commandable box the flicks were drawn from ({alpha_i_range, alpha_f_range} [rad]);
    ``dataset_file``: the dataset, stored relative to the model's folder so that loading can check its hash.
    ``prior``: the model's prior record (:mod:`.prior`; None for prior none without init, written as before).
    The same arguments give the same bytes (no creation time is stored).
    """
    p = Path(path)  # checked up front by calibration_train (support.paths.check_output_file)
    payload = model_payload(result, dataset_hash=dataset_hash, profile_hash=profile_hash, query_c=query_c, meta=meta,
                            flick=flick, box=box, dataset_file=(None if dataset_file is None else Path(
                                os.path.relpath(Path(dataset_file).resolve(), p.parent.resolve())).as_posix()),
                            prior=prior)
    fd, tmp = tempfile.mkstemp(dir=p.parent, prefix=f".{p.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            json.dump(payload, fh)
        os.replace(tmp, p)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    return p


def model_payload(result: TrainResult, *, dataset_hash: str = "", profile_hash: str = "", query_c: float | None = None,
                  meta: dict | None = None, flick: dict | None = None, box: dict | None = None,
                  dataset_file: str | None = None, prior: dict | None = None) -> dict:
    """The model file's content as plain data (what :func:`save_model` writes; a model in memory is built from it
    too, so both predict alike). ``dataset_file`` relative to the model's folder."""
    qc = result.query_c if query_c is None else float(query_c)
    if not math.isfinite(qc):
        raise ValueError("query_c must be finite")
    payload = {
        "format": FORMAT,
        "version": VERSION,
        "architecture": {"type": "mlp", "layers": [4, result.hidden, result.hidden, 2], "activation": "tanh",
                         "inputs": list(INPUTS), "outputs": list(OUTPUTS)},
        "normalisation": {k: np.asarray(v, dtype=float).tolist() for k, v in result.normalisation.items()},
        "weights": {k: np.asarray(result.weights[k], dtype=float).tolist() for k in _LAYERS},
        "dataset_hash": str(dataset_hash),
        "dataset_file": dataset_file,
        "profile_hash": str(profile_hash),
        "flick_key": None if flick is None else _plain(flick),
        "commandable_box": None if box is None else _plain(box),
        "query_c": qc,
        "density_weighting": bool(result.density_weighting),
        "losses": {"train": [float(v) for v in result.train_loss], "val": [float(v) for v in result.val_loss],
                   "best_epoch": int(result.best_epoch), "best_val": result.best_val_loss},
        "n_train": int(result.n_train),
        "n_val": int(result.n_val),
        "seed": int(result.seed),
        "epochs_run": int(result.epochs_run),
        "val_mae_deg": None if result.val_mae_deg is None else [float(v) for v in result.val_mae_deg],
        "domain": _plain(result.domain),
        "meta": _plain(meta or {}),
    }
    if prior is not None:  # absent for prior none without init: such a model's file is as it always was
        payload["prior"] = _plain(prior)
    return payload


def _box(raw, file: str) -> dict[str, tuple[float, float]] | None:
    """The stored commandable box, checked: {alpha_i_range: (lo, hi), alpha_f_range: (lo, hi)} [rad], or None."""
    if raw is None:
        return None
    out = {}
    for name in ("alpha_i_range", "alpha_f_range"):
        v = raw.get(name) if isinstance(raw, dict) else None
        if (not isinstance(v, list) or len(v) != 2 or not all(isinstance(x, (int, float)) and not isinstance(x, bool)
                                                              and math.isfinite(x) for x in v) or v[0] > v[1]):
            raise ModelUnavailable(f"commandable_box.{name} is {v!r}, not an ordered [min, max] in radians; {RETRAIN}",
                                   file=file, field=f"commandable_box.{name}")
        out[name] = (float(v[0]), float(v[1]))
    return out


def _array(raw, shape: tuple[int, ...], name: str, file: str) -> np.ndarray:
    try:
        a = np.asarray(raw, dtype=float)
    except (TypeError, ValueError):
        raise ModelUnavailable(f"{name} is not numeric; {RETRAIN}", file=file, field=name) from None
    if a.shape != shape:
        raise ModelUnavailable(f"{name} has shape {a.shape}, expected {shape}; {RETRAIN}", file=file, field=name)
    if not np.all(np.isfinite(a)):
        raise ModelUnavailable(f"{name} holds non-finite values; {RETRAIN}", file=file, field=name)
    return a
