"""The learned finger model (planner step 1, paper Sec. III-B): f: (m, a, b, c) -> (α_i, α_f).

A three-layer network Linear(4, h) – tanh – Linear(h, h) – tanh – Linear(h, 2) on normalised inputs and outputs,
trained full-batch with Adam on the density-weighted loss

    L = Σ_i w_i e_i / Σ_i w_i,   e_i = mean over (α_i, α_f) of the squared error in normalised units,

where w_i is the inverse of the (Gaussian-smoothed) sample frequency at sample i's (range, height), so flights in
sparse regions of the (range, height) plane count more (:func:`flickctl.services.calibration.training.density_weights`).

The package splits the model's life in four: training (:mod:`.training`, the only module that imports torch), the
file (:mod:`.modelfile`: format, writing, content hash, flick key), the calibration flicks' look-up (:mod:`.flights`)
and, here, the loaded model, which predicts with a pure-numpy forward pass, so the planner needs no torch at all.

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
recorded, so a mismatch names each field that differs. A field since removed from the profile
(``domain.profile.REMOVED_FIELDS``: read by nothing) is left out of the comparison, so the shipped model, keyed
with ``finger.geometry.crank`` and ``wall_angle``, still fits. The bar, the buckets, the rest of the catalog and the
planner settings are not in it. The model's hash (:func:`content_hash`) covers its content, not when or where it
was trained: no creation time is stored, and training is deterministic, so the same data and seed give a
byte-identical file.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from ...domain.ballistics import Parabola
from ...domain.profile import REMOVED_KEYS, fields_hash
from ...errors import ModelUnavailable
from .dataset import file_hash
from .flights import FlightLookup
from .modelfile import (
    _LAYERS,
    FORMAT,
    RETRAIN,
    VERSION,
    _array,
    _box,
    content_hash,
    flick_key,
    key_differences,
    mismatch_message,
)
from .prior import PriorParts, nan_rows, read_prior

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
        #: the model's prior (:mod:`.prior`): kind none (absent in the file), physics, and the init it started from
        self.prior = PriorParts(read_prior(payload, file))
        try:
            self._flights = self.prior.flights(nan_rows(fl)) if isinstance(fl, list) and fl else None
        except (TypeError, ValueError) as e:
            raise ModelUnavailable(f"the stored calibration flights are malformed ({e}); {RETRAIN}", file=file,
                                   field="meta.flights") from None
        self.losses = payload.get("losses", {})
        self.domain = payload.get("domain", {})
        self.val_mae_deg = payload.get("val_mae_deg")
        self.meta = payload.get("meta") or {}
        self._raw_weights, self._raw_norm = weights, norm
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
        # a model keyed before a profile field was removed recorded its value, which never shaped a flick (the
        # field was read by nothing): the key is compared without it
        kept = {k: v for k, v in recorded["fields"].items() if k not in REMOVED_KEYS}
        if len(kept) < len(recorded["fields"]):
            recorded = {**recorded, "fields": kept, "hash": fields_hash(kept)}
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
        if self.prior.physics is not None:
            y = y + self.prior.physics.inverse_batch(np.array([[mass, parabola.a, parabola.b, parabola.c]]))[0]
        off = self.prior.command_offset(np.array([[mass, parabola.a, parabola.b, parabola.c]]))
        if off is not None:
            y = y + off[0]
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
        y = h @ self._W3 + self._b3
        if self.prior.physics is not None:
            y = y + self.prior.physics.inverse_batch(x)
        off = self.prior.command_offset(x)
        if off is not None:
            y = y + off
        return y

    def raw_weights(self) -> dict:
        """The network's weights and normalisation as trained (unfolded): what ``--init`` fine-tunes from."""
        return {"weights": self._raw_weights, "normalisation": self._raw_norm}

    def __repr__(self) -> str:
        return f"LearnedFingerModel({self.path!r}, hash={self.hash[:12]}, hidden={self.hidden})"
