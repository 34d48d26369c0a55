"""The learned finger model (planner step 1, paper Sec. III-B): f: (m, a, b, c) -> (α_i, α_f).

A three-layer network Linear(4, h) – tanh – Linear(h, h) – tanh – Linear(h, 2) on normalised inputs and outputs,
trained full-batch with Adam on the density-weighted loss

    L = Σ_i w_i e_i / Σ_i w_i,   e_i = mean over (α_i, α_f) of the squared error in normalised units,

where w_i is the inverse of the (Gaussian-smoothed) sample frequency at sample i's (range, height), so flights in
sparse regions of the (range, height) plane count more (:func:`density_weights`).

torch is imported only inside :func:`train`, :func:`save_model` and :meth:`LearnedFingerModel.load`. A loaded model
predicts with a pure-numpy forward pass, so the planner's inner loop needs no torch at all.

Model file (JSON of plain data only, so loading it needs no torch)::

    format "flickctl-finger-model", version 2, architecture {layers, activation, inputs, outputs},
    normalisation {x_mean, x_std, y_mean, y_std}, weights {W1, b1, W2, b2, W3, b3} (W as in_features x
    out_features nested lists), dataset_hash, dataset_file (relative to the model's folder), profile_hash (the
    profile it was trained with: provenance only), flick_key {hash, objects, simulated, scooped, noise, fields},
    commandable_box {alpha_i_range, alpha_f_range} [rad], query_c, density_weighting, losses {train, val,
    best_epoch, best_val}, n_train, n_val, domain {mass, height, range, c: [min, max]}, meta.

The *flick key* (:func:`flick_key`) is what decides whether a profile can use the model: the hash of exactly the
fields that shape a calibration flick (the finger, the contact, the objects flicked, the arm's approach for scooped
flicks and, for simulated flicks, the plant's settings, noise model and controller parameters), with their values
recorded, so a mismatch names each field that differs. The bar, the buckets, the rest of the catalog and the
planner settings are not in it. The model's hash (:func:`content_hash`) covers its content, not when or where it
was trained: no creation time is stored, and training is deterministic, so the same data and seed give a
byte-identical file.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import os
import tempfile
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ...domain.ballistics import Parabola
from ...domain.profile import fields_hash
from ...errors import FlickctlError, ModelUnavailable
from .dataset import FlightData, file_hash

FORMAT = "flickctl-finger-model"
VERSION = 2
INPUTS = ("mass_kg", "a", "b", "c")
OUTPUTS = ("alpha_i_rad", "alpha_f_rad")
RETRAIN = "retrain with `flickctl calibrate train`"
_LAYERS = ("W1", "b1", "W2", "b2", "W3", "b3")


# --------------------------------------------------------------------------------------------------------------------
# density weighting


def _gaussian_kernel(sigma: float) -> np.ndarray:
    radius = max(1, int(math.ceil(3.0 * sigma)))
    k = np.exp(-0.5 * (np.arange(-radius, radius + 1) / sigma) ** 2)
    return k / k.sum()


def _convolve_axis(a: np.ndarray, k: np.ndarray, axis: int) -> np.ndarray:
    """Zero-padded 'same' convolution of ``a`` with the 1-D kernel ``k`` along ``axis``."""
    r = len(k) // 2
    a = np.moveaxis(a, axis, 0)
    n = a.shape[0]
    padded = np.zeros((n + 2 * r, *a.shape[1:]))
    padded[r:r + n] = a
    out = np.zeros_like(a, dtype=float)
    for j, kj in enumerate(k):
        out += kj * padded[j:j + n]
    return np.moveaxis(out, 0, axis)


def _smooth(counts: np.ndarray, sigma: float) -> np.ndarray:
    """Separable Gaussian smoothing, renormalised at the grid's edges (so a uniform grid stays uniform)."""
    if sigma <= 0:
        return counts.astype(float)
    k = _gaussian_kernel(sigma)
    num = _convolve_axis(_convolve_axis(counts.astype(float), k, 0), k, 1)
    den = _convolve_axis(_convolve_axis(np.ones_like(counts, dtype=float), k, 0), k, 1)
    return num / den


def density_weights(height, range_, bins: int = 20, sigma_bins: float = 1.0) -> np.ndarray:
    """Per-sample weights, the inverse of the smoothed sample frequency in the (range, height) plane.

    With n_jk the 2-D histogram of the samples over ``bins`` x ``bins`` equal bins spanning the data's range and
    height, and G the Gaussian kernel with standard deviation ``sigma_bins`` bins (truncated at 3σ):

        ñ_jk = Σ_pq G(p) G(q) n_{j+p, k+q} / Σ_pq G(p) G(q) [bin (j+p, k+q) inside the grid]
        w_i  = 1 / ñ_{bin(i)},   then w ← w / mean(w)

    so the weights have mean 1, uniformly spread samples all weigh ≈ 1 and samples in a dense cluster weigh less
    than isolated ones. (The denominator renormalises the kernel at the grid's edges instead of treating the
    outside as empty.) ``sigma_bins = 0`` uses the raw histogram.
    """
    h = np.asarray(height, dtype=float).ravel()
    r = np.asarray(range_, dtype=float).ravel()
    if h.shape != r.shape:
        raise ValueError("height and range must have the same length")
    if h.size == 0:
        raise ValueError("no samples")
    if not (np.all(np.isfinite(h)) and np.all(np.isfinite(r))):
        raise ValueError("height and range must be finite")
    if bins < 1 or sigma_bins < 0:
        raise ValueError("bins must be >= 1 and sigma_bins >= 0")
    counts, r_edges, h_edges = np.histogram2d(r, h, bins=bins)
    smooth = _smooth(counts, float(sigma_bins))
    # the bin of each sample, as np.histogram2d assigns it (the last bin is closed on the right)
    ir = np.clip(np.searchsorted(r_edges, r, side="right") - 1, 0, bins - 1)
    ih = np.clip(np.searchsorted(h_edges, h, side="right") - 1, 0, bins - 1)
    w = 1.0 / smooth[ir, ih]
    return w / w.mean()


# --------------------------------------------------------------------------------------------------------------------
# numpy forward pass


def _forward(x: np.ndarray, p: dict[str, np.ndarray]) -> np.ndarray:
    h = np.tanh(x @ p["W1"] + p["b1"])
    h = np.tanh(h @ p["W2"] + p["b2"])
    return h @ p["W3"] + p["b3"]


def _fold(weights: dict[str, np.ndarray], norm: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The weights with the input and output normalisation folded into the first and last layers."""
    xm, xs, ym, ys = (np.asarray(norm[k], dtype=float) for k in ("x_mean", "x_std", "y_mean", "y_std"))
    W1 = weights["W1"] / xs[:, None]
    return {
        "W1": np.ascontiguousarray(W1),
        "b1": weights["b1"] - xm @ W1,
        "W2": np.ascontiguousarray(weights["W2"]),
        "b2": np.asarray(weights["b2"], dtype=float),
        "W3": np.ascontiguousarray(weights["W3"] * ys[None, :]),
        "b3": weights["b3"] * ys + ym,
    }


# --------------------------------------------------------------------------------------------------------------------
# training


@dataclass
class TrainResult:
    """A trained network (the best-validation weights) and how it got there.

    ``weights``: W1 (4, h), b1 (h,), W2 (h, h), b2, W3 (h, 2), b3, applied as x @ W + b to normalised inputs.
    ``normalisation``: x_mean, x_std (4,), y_mean, y_std (2,). Losses are the weighted loss in normalised units,
    one entry per epoch, for the weights at the start of that epoch; ``best_epoch`` indexes them.
    """

    weights: dict[str, np.ndarray]
    normalisation: dict[str, np.ndarray]
    train_loss: list[float]
    val_loss: list[float]
    best_epoch: int
    n_train: int
    n_val: int
    hidden: int
    density_weighting: bool
    seed: int
    epochs_run: int
    stopped_early: bool
    query_c: float  # median c of the training flights
    domain: dict[str, list[float]] = field(default_factory=dict)  # [min, max] of mass, height, range, c (training)
    val_mae_deg: tuple[float, float] | None = None  # (α_i, α_f) mean abs error on the validation split, best weights

    @property
    def best_val_loss(self) -> float:
        losses = self.val_loss if self.n_val else self.train_loss
        return float(losses[self.best_epoch])

    def predict_batch(self, inputs) -> np.ndarray:
        """(N, 4) rows of (m, a, b, c) -> (N, 2) rows of (α_i, α_f) [rad]."""
        x = np.atleast_2d(np.asarray(inputs, dtype=float))
        return _forward(x, _fold(self.weights, self.normalisation))


@contextlib.contextmanager
def _deterministic_torch(seed: int):
    """Seeded, deterministic, single-threaded torch; every global setting restored on exit."""
    import torch

    prev_det = torch.are_deterministic_algorithms_enabled()
    prev_warn = torch.is_deterministic_algorithms_warn_only_enabled()
    prev_threads = torch.get_num_threads()
    try:
        torch.use_deterministic_algorithms(True)
        torch.set_num_threads(1)
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            yield torch
    finally:
        torch.set_num_threads(prev_threads)
        torch.use_deterministic_algorithms(prev_det, warn_only=prev_warn)


def _std(a: np.ndarray) -> np.ndarray:
    s = a.std(axis=0)
    return np.where(s > 1e-12 * np.maximum(1.0, np.abs(a.mean(axis=0))), s, 1.0)


def train(
    data: FlightData,
    *,
    epochs: int = 3000,
    hidden: int = 64,
    lr: float = 3e-3,
    density_weighting: bool = True,
    val_fraction: float = 0.2,
    patience: int = 200,
    seed: int = 0,
    on_epoch: Callable[[int, float, float], object] | None = None,
) -> TrainResult:
    """Fit f: (m, a, b, c) -> (α_i, α_f) to ``data`` (see the module docstring for the network and the loss).

    The validation split (``round(val_fraction · N)`` flights, at least 1 when ``val_fraction`` > 0) comes from a
    permutation seeded by ``seed``; mean/std normalisation comes from the training split. Training stops after
    ``epochs`` epochs or when the validation loss has not improved for ``patience`` epochs; the weights of the best
    validation loss are kept (with ``val_fraction = 0`` the training loss decides). ``on_epoch(epoch, train_loss,
    val_loss)`` is called after every epoch (``val_loss`` is nan without a validation split).

    Deterministic: the same data and seed give bit-identical weights (float64, single thread, deterministic
    algorithms; torch's global settings and RNG state are restored afterwards).
    """
    n = len(data)
    if epochs < 1 or hidden < 1 or lr <= 0 or patience < 1:
        raise ValueError("epochs, hidden and patience must be >= 1 and lr > 0")
    if not 0.0 <= val_fraction < 1.0:
        raise ValueError("val_fraction must lie in [0, 1)")
    X_all = data.inputs().astype(float)
    Y_all = data.targets().astype(float)
    if not (np.all(np.isfinite(X_all)) and np.all(np.isfinite(Y_all))):
        raise ValueError("the flight data holds non-finite values")
    n_val = 0 if val_fraction == 0 else int(min(max(1, round(val_fraction * n)), n - 2))
    if n - n_val < 2:
        raise ValueError(f"only {n} flights: too few to train on")
    perm = np.random.default_rng(seed).permutation(n)
    val_idx, tr_idx = np.sort(perm[:n_val]), np.sort(perm[n_val:])
    tr = data.subset(tr_idx)

    x_mean, x_std = X_all[tr_idx].mean(axis=0), _std(X_all[tr_idx])
    y_mean, y_std = Y_all[tr_idx].mean(axis=0), _std(Y_all[tr_idx])
    Xn = (X_all - x_mean) / x_std
    Yn = (Y_all - y_mean) / y_std

    def weights_of(idx: np.ndarray) -> np.ndarray:
        if not density_weighting or len(idx) == 0:
            return np.ones(len(idx))
        return density_weights(data.height[idx], data.range[idx])

    w_tr, w_val = weights_of(tr_idx), weights_of(val_idx)

    with _deterministic_torch(seed) as torch:
        dt = torch.float64
        net = torch.nn.Sequential(
            torch.nn.Linear(4, hidden, dtype=dt), torch.nn.Tanh(),
            torch.nn.Linear(hidden, hidden, dtype=dt), torch.nn.Tanh(),
            torch.nn.Linear(hidden, 2, dtype=dt),
        )
        opt = torch.optim.Adam(net.parameters(), lr=lr)
        xt, yt = torch.tensor(Xn[tr_idx], dtype=dt), torch.tensor(Yn[tr_idx], dtype=dt)
        wt = torch.tensor(w_tr / w_tr.sum(), dtype=dt)
        xv, yv = torch.tensor(Xn[val_idx], dtype=dt), torch.tensor(Yn[val_idx], dtype=dt)
        wv = torch.tensor(w_val / w_val.sum() if n_val else w_val, dtype=dt)

        def snapshot() -> dict[str, np.ndarray]:
            lin = [m for m in net if isinstance(m, torch.nn.Linear)]
            out = {}
            for i, m in enumerate(lin, start=1):
                out[f"W{i}"] = m.weight.detach().numpy().T.copy()
                out[f"b{i}"] = m.bias.detach().numpy().copy()
            return out

        train_hist: list[float] = []
        val_hist: list[float] = []
        best, best_epoch, best_w = math.inf, 0, snapshot()
        stopped_early = False
        for epoch in range(epochs):
            opt.zero_grad(set_to_none=True)
            e = ((net(xt) - yt) ** 2).mean(dim=1)
            loss = (wt * e).sum()
            loss.backward()
            if n_val:
                with torch.no_grad():
                    v = float((wv * ((net(xv) - yv) ** 2).mean(dim=1)).sum())
            else:
                v = math.nan
            tl = float(loss.detach())
            train_hist.append(tl)
            val_hist.append(v)
            score = v if n_val else tl
            if score < best:
                best, best_epoch, best_w = score, epoch, snapshot()
            opt.step()
            if on_epoch is not None:
                on_epoch(epoch, tl, v)
            if epoch - best_epoch >= patience:
                stopped_early = True
                break

    norm = {"x_mean": x_mean, "x_std": x_std, "y_mean": y_mean, "y_std": y_std}
    result = TrainResult(
        weights=best_w, normalisation=norm, train_loss=train_hist, val_loss=val_hist, best_epoch=best_epoch,
        n_train=len(tr_idx), n_val=n_val, hidden=hidden, density_weighting=density_weighting, seed=seed,
        epochs_run=len(train_hist), stopped_early=stopped_early, query_c=float(np.median(tr.c)),
        domain={k: [float(getattr(tr, k).min()), float(getattr(tr, k).max())]
                for k in ("mass", "height", "range", "c")},
    )
    if n_val:
        err = np.abs(result.predict_batch(X_all[val_idx]) - Y_all[val_idx])
        # a reported figure, rounded so that the last bits of a BLAS sum cannot change the model file
        mae = tuple(round(float(v), 12) for v in np.degrees(err.mean(axis=0)))
        result.val_mae_deg = mae  # type: ignore[assignment]
    return result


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
    from ...domain.profile import fields_hash, flick_fields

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
               dataset_file: str | Path | None = None) -> Path:
    """Write ``result`` as one model file (JSON: plain lists and floats, no torch needed to read it), atomically.

    ``query_c`` is the c the planner should use for target parabolas (normally the median c of the training
    flights, ``result.query_c``, which is used when it is not given). ``flick``: the flick key (:func:`flick_key`);
    ``box``: the commandable box the flicks were drawn from ({alpha_i_range, alpha_f_range} [rad]);
    ``dataset_file``: the dataset, stored relative to the model's folder so that loading can check its hash.
    The same arguments give the same bytes (no creation time is stored).
    """
    p = Path(path)
    if not p.parent.is_dir():
        raise FlickctlError("folder does not exist", file=str(p))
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
        "dataset_file": (None if dataset_file is None else
                         Path(os.path.relpath(Path(dataset_file).resolve(), p.parent.resolve())).as_posix()),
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


#: flicks in each local fit of the planner's forward look-up (``CalibrationFlights``)
NEAREST = 24


class CalibrationFlights:
    """The calibration flicks a model was trained on, rows of (m, α_i, α_f, apex, stationary range[, c[, φ]]): the
    planner's forward look-up of what a command really does. Each answer is a locally weighted linear fit (tricube
    weights, a light ridge on the slopes) over the k flicks nearest the command in (mass / 10 g, α_i / 5°, α_f / 5°),
    evaluated at the command: unlike a mean of the neighbours it is not pulled toward the interior at the edges of the
    commanded box, nor toward the neighbouring training masses for a mass between them. Leave-one-out on the shipped
    flicks: apex 0.15 cm and range 1.0 cm mean error, against 0.9 and 2.0 cm for an inverse-distance mean of 6; a
    training mass left out entirely, 0.6 / 1.0–1.1 cm against 3.3 / 3.7–3.8 cm."""

    _SCALE = np.array([0.01, math.radians(5.0), math.radians(5.0)])

    def __init__(self, rows: np.ndarray):
        rows = np.asarray(rows, dtype=float)
        if rows.ndim != 2 or rows.shape[1] < 5:
            raise ValueError(f"calibration flights must be rows of at least 5 values, got shape {rows.shape}")
        self.rows = rows
        self._scaled = rows[:, :3] / self._SCALE
        self._batch_cache: dict = {}

    def _one(self, cols: tuple[int, ...], mass: float, alpha_i: float, alpha_f: float, k: int = NEAREST
             ) -> np.ndarray | None:
        """``forward_batch`` for a single command: its row of ``cols``, or None."""
        r = self.forward_batch(mass, np.array([alpha_i]), np.array([alpha_f]), cols=cols, k=k)
        return None if r is None else r[0]

    #: ridge on the fitted slopes (per scaled unit): keeps a slope the neighbourhood cannot determine (one mass only)
    #: at zero instead of letting it swing
    _RIDGE = 1e-3

    def forward_batch(self, mass: float, alpha_i, alpha_f, cols=(3, 4, 5), k: int = NEAREST) -> np.ndarray | None:
        """Columns ``cols`` (default apex, range, c) for many commands at once: an (N, len(cols)) array, or None
        when a column is missing or fewer than k flicks have all of them."""
        cols = tuple(cols)
        if self.rows.shape[1] <= max(cols):
            return None
        if cols not in self._batch_cache:
            ok = np.all(np.isfinite(self.rows[:, list(cols)]), axis=1)
            x = self._scaled[ok]
            self._batch_cache[cols] = (x, (x * x).sum(axis=1), self.rows[ok][:, list(cols)])
        x, xx, values = self._batch_cache[cols]
        if len(values) < k:
            return None
        q = np.column_stack([np.full(len(alpha_i), mass), alpha_i, alpha_f]) / self._SCALE
        if len(q) > 4:
            # only flights that can be among a query's k nearest: within 2·r_q + d_k(centre) of the queries' centre,
            # r_q the queries' spread round it and d_k the centre's own k-th neighbour distance (exact pruning)
            centre = q.mean(axis=0)
            dc = np.sqrt(np.maximum(xx - 2.0 * (x @ centre) + centre @ centre, 0.0))
            r_q = float(np.sqrt(((q - centre) ** 2).sum(axis=1)).max())
            keep = dc <= 2.0 * r_q + float(np.partition(dc, k - 1)[k - 1]) + 1e-9
            x, xx, values = x[keep], xx[keep], values[keep]
        d2 = np.maximum((q * q).sum(axis=1)[:, None] + xx[None, :] - 2.0 * (q @ x.T), 0.0)
        idx = np.argpartition(d2, k - 1, axis=1)[:, :k]
        d = np.sqrt(np.take_along_axis(d2, idx, axis=1))
        w = (1.0 - (d / (d.max(axis=1, keepdims=True) * 1.0001 + 1e-12)) ** 3) ** 3  # tricube over the k nearest
        dx = x[idx] - q[:, None, :]  # (N, k, 3) neighbours relative to the query
        design = np.concatenate([np.ones(dx.shape[:2] + (1,)), dx], axis=2)  # (N, k, 4)
        wd = design * w[:, :, None]
        normal = np.einsum("nki,nkj->nij", wd, design) + self._RIDGE * np.diag([0.0, 1.0, 1.0, 1.0])
        rhs = np.einsum("nki,nkc->nic", wd, values[idx])
        return np.linalg.solve(normal, rhs)[:, 0, :]  # the fit's intercept: its value at the query

    def forward_grid(self, mass: float, ai_range: tuple[float, float], af_range: tuple[float, float],
                     step: float = math.radians(0.5)) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(α_i grid, α_f grid, table) with table[i, j] = (apex, range) of ``forward`` at (α_i[i], α_f[j]) over the
        commandable box on a ``step`` grid, for one mass; computed once per mass and kept (the planner's search of
        the calibrated flicks)."""
        key = ("grid", round(mass, 5), ai_range, af_range, step)
        if key not in self._batch_cache:
            gi = np.linspace(ai_range[0], ai_range[1], max(2, round((ai_range[1] - ai_range[0]) / step) + 1))
            gf = np.linspace(af_range[0], af_range[1], max(2, round((af_range[1] - af_range[0]) / step) + 1))
            ii, ff = np.meshgrid(gi, gf, indexing="ij")
            out = np.full(ii.shape + (2,), np.nan)
            for rows in np.array_split(np.arange(ii.size), max(1, ii.size // 256)):  # bounded memory
                res = self.forward_batch(mass, ii.ravel()[rows], ff.ravel()[rows], cols=(3, 4))
                if res is not None:
                    out.reshape(-1, 2)[rows] = res
            self._batch_cache[key] = (gi, gf, out)
        return self._batch_cache[key]

    def c_range(self) -> tuple[float, float] | None:
        """The 5th and 95th percentile of the stored flights' c; None without a c column."""
        if "c_range" not in self._batch_cache:
            c = self.rows[:, 5][np.isfinite(self.rows[:, 5])] if self.rows.shape[1] >= 6 else np.array([])
            self._batch_cache["c_range"] = (None if len(c) == 0 else
                                            (float(np.percentile(c, 5)), float(np.percentile(c, 95))))
        return self._batch_cache["c_range"]

    def forward(self, mass: float, alpha_i: float, alpha_f: float, k: int = NEAREST) -> tuple[float, float] | None:
        """(apex, stationary range) of a command; None with fewer than k flicks."""
        r = self._one((3, 4), mass, alpha_i, alpha_f, k)
        return None if r is None else (float(r[0]), float(r[1]))

    def forward_c(self, mass: float, alpha_i: float, alpha_f: float, k: int = NEAREST) -> float | None:
        """The parabola's c (its height at the flick point, x = 0) of a command's flights; None for flights stored
        without c (models trained before it was kept)."""
        r = self._one((5,), mass, alpha_i, alpha_f, k)
        return None if r is None else float(r[0])

    def forward_drag(self, mass: float, alpha_i: float, alpha_f: float, k: int = NEAREST) -> float | None:
        """The drag area factor φ (share of face + side area) a command's flights showed; None for flights stored
        without it."""
        r = self._one((6,), mass, alpha_i, alpha_f, k)
        return None if r is None else float(r[0])


class FlightLookup:
    """The forward look-ups a finger model offers from the calibration flicks it carries (``_flights``, a
    ``CalibrationFlights`` or None): shared by the model loaded from a file and one trained in memory."""

    _flights: CalibrationFlights | None = None
    #: what the flicks' training recorded (``FingerModel``); unknown unless the model file says
    n_train: int | None = None
    domain: dict | None = None

    @property
    def flights(self) -> CalibrationFlights | None:
        """The calibration flicks stored with the model (None for a model without them)."""
        return self._flights

    def forward(self, mass: float, alpha_i: float, alpha_f: float, k: int = NEAREST) -> tuple[float, float] | None:
        """The flight (apex, stationary range) of a command from the calibration flicks (``CalibrationFlights``)."""
        return None if self._flights is None else self._flights.forward(mass, alpha_i, alpha_f, k)

    def forward_c(self, mass: float, alpha_i: float, alpha_f: float, k: int = NEAREST) -> float | None:
        """The c of a command's flights from the calibration flicks (``CalibrationFlights``)."""
        return None if self._flights is None else self._flights.forward_c(mass, alpha_i, alpha_f, k)

    def forward_drag(self, mass: float, alpha_i: float, alpha_f: float, k: int = NEAREST) -> float | None:
        """The drag area factor of a command's flights from the calibration flicks (``CalibrationFlights``)."""
        return None if self._flights is None else self._flights.forward_drag(mass, alpha_i, alpha_f, k)

    def outside_box(self, alpha_i: float, alpha_f: float) -> str | None:
        """Why a command lies outside the box the model's flicks were drawn from: unknown here (None)."""
        return None


class LearnedFingerModel(FlightLookup):
    """A trained finger model loaded from its file; implements the planner's ``FingerModel`` protocol
    (:mod:`flickctl.domain.finger_model`)."""

    def __init__(self, payload: dict, *, file_hash: str, path: str = "<memory>"):
        file = path
        arch = payload.get("architecture")
        layers = arch.get("layers") if isinstance(arch, dict) else None
        if (not isinstance(layers, list) or len(layers) != 4 or layers[0] != 4 or layers[3] != 2
                or not all(isinstance(v, int) and v > 0 for v in layers) or layers[1] != layers[2]
                or not isinstance(arch, dict) or arch.get("activation") != "tanh"):
            raise ModelUnavailable(f"unsupported architecture {layers!r}; {RETRAIN}", file=file, field="architecture")
        h = layers[1]
        w, nm = payload.get("weights"), payload.get("normalisation")
        if not isinstance(w, dict) or not isinstance(nm, dict):
            raise ModelUnavailable(f"weights or normalisation missing; {RETRAIN}", file=file, field="weights")
        shapes = {"W1": (4, h), "b1": (h,), "W2": (h, h), "b2": (h,), "W3": (h, 2), "b3": (2,)}
        weights = {k: _array(w.get(k), s, f"weights.{k}", file) for k, s in shapes.items()}
        nshapes = {"x_mean": (4,), "x_std": (4,), "y_mean": (2,), "y_std": (2,)}
        norm = {k: _array(nm.get(k), s, f"normalisation.{k}", file) for k, s in nshapes.items()}
        if np.any(norm["x_std"] <= 0) or np.any(norm["y_std"] <= 0):
            raise ModelUnavailable(f"normalisation std must be positive; {RETRAIN}", file=file, field="normalisation")
        qc = payload.get("query_c")
        if not isinstance(qc, (int, float)) or isinstance(qc, bool) or not math.isfinite(qc):
            raise ModelUnavailable(f"query_c is {qc!r}, not a finite number; {RETRAIN}", file=file, field="query_c")
        self.path = path
        self.hash = file_hash
        self.dataset_hash = str(payload.get("dataset_hash", ""))
        self.dataset_file = payload.get("dataset_file") if isinstance(payload.get("dataset_file"), str) else None
        self.profile_hash = str(payload.get("profile_hash", ""))
        fk = payload.get("flick_key")
        if fk is not None and not (isinstance(fk, dict) and isinstance(fk.get("fields"), dict)
                                   and isinstance(fk.get("hash"), str)):
            raise ModelUnavailable(f"flick_key is malformed; {RETRAIN}", file=file, field="flick_key")
        #: the flick key (``flick_key``): the fields that shaped the calibration flicks, their values and hash
        self.flick_key: dict | None = fk
        self.trained_box = _box(payload.get("commandable_box"), file)
        self.query_c = float(qc)
        self.hidden = h
        self.density_weighting = bool(payload.get("density_weighting", False))
        self.n_train = payload.get("n_train")
        self.n_val = payload.get("n_val")
        self.created = payload.get("created")
        raw_meta = payload.get("meta")
        meta = raw_meta if isinstance(raw_meta, dict) else {}
        fl = meta.get("flights")
        try:
            self._flights = (CalibrationFlights(np.array([[math.nan if v is None else v for v in row] for row in fl],
                                                         dtype=float)) if isinstance(fl, list) and fl else None)
        except (TypeError, ValueError) as e:
            raise ModelUnavailable(f"the stored calibration flights are malformed ({e}); {RETRAIN}", file=file,
                                   field="meta.flights") from None
        self.losses = payload.get("losses", {})
        self.domain = payload.get("domain", {})
        self.val_mae_deg = payload.get("val_mae_deg")
        self.meta = payload.get("meta") or {}
        p = _fold(weights, norm)
        self._W1, self._b1, self._W2, self._b2, self._W3, self._b3 = (p[k] for k in _LAYERS)
        self._W1_rows = [self._W1[i].copy() for i in range(4)]

    def fit(self, profile) -> list[tuple[str, object, object]]:
        """The fields whose values differ between the model's flick key and ``profile``'s (empty: it fits).
        ``ModelUnavailable`` for a model that carries no flick key (trained by an older flickctl)."""
        if self.flick_key is None:
            raise ModelUnavailable("this finger model carries no flick key (trained by an older flickctl), so "
                                   "nothing says which cells it fits; re-key it: retrain it on its dataset with "
                                   "`flickctl calibrate train --force`", file=self.path, field="flick_key")
        recorded = self.flick_key
        if fields_hash(recorded["fields"]) != recorded["hash"]:
            raise ModelUnavailable(f"flick_key's hash does not match its recorded fields (the file was edited); "
                                   f"{RETRAIN}", file=self.path, field="flick_key")
        current = flick_key(profile, recorded)
        return [] if current["hash"] == recorded["hash"] else key_differences(recorded, current)

    def check_fits(self, profile, profile_file: str = "the profile") -> None:
        """``ModelUnavailable`` naming each field that differs (both values) when ``profile`` cannot use the model."""
        diffs = self.fit(profile)
        if diffs:
            raise ModelUnavailable(mismatch_message(diffs, profile_file), file=self.path, field=diffs[0][0])

    def box_excess(self, profile) -> list[str]:
        """Where ``profile``'s commandable box reaches past the box the model's flicks were drawn from."""
        out: list[str] = []
        if self.trained_box is None:
            return out
        for name in ("alpha_i_range", "alpha_f_range"):
            lo, hi = getattr(profile.finger, name)
            tlo, thi = self.trained_box[name]
            if lo < tlo - 1e-9 or hi > thi + 1e-9:
                out.append(f"finger.{name} ({math.degrees(lo):.1f}, {math.degrees(hi):.1f}) deg reaches past the "
                           f"model's trained ({math.degrees(tlo):.1f}, {math.degrees(thi):.1f}) deg")
        return out

    def outside_box(self, alpha_i: float, alpha_f: float) -> str | None:
        """Why a command lies outside the box the model's flicks were drawn from (None inside it, or unknown)."""
        b = self.trained_box
        if b is None:
            return None
        (lo, hi), (lo_f, hi_f) = b["alpha_i_range"], b["alpha_f_range"]
        if lo - 1e-9 <= alpha_i <= hi + 1e-9 and lo_f - 1e-9 <= alpha_f <= hi_f + 1e-9:
            return None
        return (f"alpha_i {math.degrees(alpha_i):.1f} deg, alpha_f {math.degrees(alpha_f):.1f} deg lies outside the "
                f"box the finger model was trained on (alpha_i {math.degrees(lo):.1f}..{math.degrees(hi):.1f} deg, "
                f"alpha_f {math.degrees(lo_f):.1f}..{math.degrees(hi_f):.1f} deg): its flight is extrapolated")

    def check_dataset(self) -> None:
        """``ModelUnavailable`` when the dataset the model was trained on is at its recorded place but has changed
        since (the model no longer describes it). A model shipped without its dataset is not checked."""
        if not self.dataset_file or self.path == "<memory>":
            return
        data = Path(self.path).parent / self.dataset_file
        if not data.is_file():
            return
        try:
            now = file_hash(data)
        except OSError:
            return
        if now != self.dataset_hash:
            raise ModelUnavailable(
                f"the dataset {data} changed since the model was trained on it (sha256 {self.dataset_hash[:12]} "
                f"then, {now[:12]} now); retrain with `flickctl calibrate train --force`", file=self.path,
                field="dataset_hash")

    @classmethod
    def load(cls, path, *, profile=None, profile_file: str = "the profile") -> LearnedFingerModel:
        """Read a model file; ``ModelUnavailable`` (naming the file) when it cannot be used.

        The dataset it was trained on is checked when it is at its recorded place (:meth:`check_dataset`). With
        ``profile`` given, the model must fit it: their flick keys agree (:meth:`check_fits`)."""
        p = Path(path)
        file = str(p)
        if not p.is_file():
            raise ModelUnavailable("no finger model here; train one with `flickctl calibrate train`", file=file)
        try:
            raw = p.read_bytes()
        except OSError as e:
            raise ModelUnavailable(f"cannot read the finger model: {e.strerror or e}", file=file) from None
        try:
            payload = json.loads(raw.decode("utf-8"))
        except Exception as e:  # noqa: BLE001 - any unpickling failure means the same to the user
            detail = (str(e).strip().splitlines() or [type(e).__name__])[0][:160]
            raise ModelUnavailable(f"not a readable finger model file ({type(e).__name__}: {detail}); {RETRAIN}",
                                   file=file) from None
        if not isinstance(payload, dict) or payload.get("format") != FORMAT:
            got = payload.get("format") if isinstance(payload, dict) else type(payload).__name__
            raise ModelUnavailable(f"not a flickctl finger model (format {got!r}, expected {FORMAT!r})",
                                   file=file, field="format")
        version = payload.get("version")
        if not isinstance(version, int) or isinstance(version, bool) or version < 1:
            raise ModelUnavailable(f"invalid model version {version!r}; {RETRAIN}", file=file, field="version")
        if version > VERSION:
            raise ModelUnavailable(
                f"model format version {version} is newer than this flickctl reads (up to {VERSION}); upgrade "
                f"flickctl or {RETRAIN}", file=file, field="version")
        model = cls(payload, file_hash=content_hash(payload), path=file)
        model.check_dataset()
        if profile is not None:
            model.check_fits(profile, profile_file)
        return model

    def predict(self, mass: float, parabola: Parabola) -> tuple[float, float]:
        """(α_i, α_f) [rad] for an object of ``mass`` [kg] and the target ``parabola`` (pure numpy)."""
        W1 = self._W1_rows
        z = (self._b1 + mass * W1[0]) + (parabola.a * W1[1] + parabola.b * W1[2] + parabola.c * W1[3])
        h = np.tanh(z)
        h = np.tanh(h @ self._W2 + self._b2)
        y = h @ self._W3 + self._b3
        ai, af = float(y[0]), float(y[1])
        if not (math.isfinite(ai) and math.isfinite(af)):
            raise ValueError(f"non-finite model input: mass {mass!r}, parabola {parabola!r}")
        return ai, af

    def predict_batch(self, inputs) -> np.ndarray:
        """(N, 4) rows of (m, a, b, c) -> (N, 2) rows of (α_i, α_f) [rad]."""
        x = np.asarray(inputs, dtype=float)
        if x.ndim != 2 or x.shape[1] != 4:
            raise ValueError(f"inputs must have shape (N, 4), got {x.shape}")
        h = np.tanh(x @ self._W1 + self._b1)
        h = np.tanh(h @ self._W2 + self._b2)
        return h @ self._W3 + self._b3

    def __repr__(self) -> str:
        return f"LearnedFingerModel({self.path!r}, hash={self.hash[:12]}, hidden={self.hidden})"
