"""Training the finger model (paper Sec. III-B): the density weights and the full-batch Adam fit of
:func:`train`. torch is imported here and nowhere else in flickctl (inside :func:`train`, so importing this module
costs nothing until a model is trained); the file format is :mod:`.modelfile`, the loaded model :mod:`.model`."""

from __future__ import annotations

import contextlib
import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from .dataset import FlightData
from .model import _fold, _forward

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
# training

#: L2-SP weight of a fine-tune (``train(init=...)``) per squared weight change, in the loss's normalised units: the
#: 4-64-64-2 network has ~4,500 weights, so moving them all by 0.05 costs ~1e-2, about the loss of a fitted model
#: (1e-2-1e-1): a few flicks can bend the map where they are, not rewrite it
INIT_ANCHOR = 1e-3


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
    base: Callable[[np.ndarray], np.ndarray] | None = None,
    init: dict | None = None,
    anchor: float = INIT_ANCHOR,
) -> TrainResult:
    """Fit f: (m, a, b, c) -> (α_i, α_f) to ``data`` (see the module docstring for the network and the loss).

    The validation split (``round(val_fraction · N)`` flights, at least 1 when ``val_fraction`` > 0) comes from a
    permutation seeded by ``seed``; mean/std normalisation comes from the training split. Training stops after
    ``epochs`` epochs or when the validation loss has not improved for ``patience`` epochs; the weights of the best
    validation loss are kept (with ``val_fraction = 0`` the training loss decides). ``on_epoch(epoch, train_loss,
    val_loss)`` is called after every epoch (``val_loss`` is nan without a validation split).

    ``base`` (a prior, :mod:`.prior`): (N, 4) inputs -> (N, 2) the prior's command; the network then learns the
    residual ``targets − base(inputs)`` (its last layer starts at zero, so training starts from the prior plus the
    residuals' mean). ``init`` ({weights, normalisation} of another model, unfolded): fine-tune from those weights in
    that model's normalisation, each weight pulled toward its start by ``anchor``·Σ(w − w₀)² (L2-SP: a few flicks
    adjust the map instead of replacing it). Without both, training is exactly as before.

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
    if base is not None:
        Y_all = Y_all - np.asarray(base(X_all), dtype=float)
    if not (np.all(np.isfinite(X_all)) and np.all(np.isfinite(Y_all))):
        raise ValueError("the flight data holds non-finite values")
    n_val = 0 if val_fraction == 0 else int(min(max(1, round(val_fraction * n)), n - 2))
    if n - n_val < 2:
        raise ValueError(f"only {n} flights: too few to train on")
    perm = np.random.default_rng(seed).permutation(n)
    val_idx, tr_idx = np.sort(perm[:n_val]), np.sort(perm[n_val:])
    tr = data.subset(tr_idx)

    if init is not None:
        nm = init["normalisation"]
        x_mean, x_std, y_mean, y_std = (np.asarray(nm[k], dtype=float) for k in ("x_mean", "x_std", "y_mean",
                                                                                  "y_std"))
        hidden = int(np.asarray(init["weights"]["W1"]).shape[1])
    else:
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
        lin = [m for m in net if isinstance(m, torch.nn.Linear)]
        start: list = []
        if init is not None:
            with torch.no_grad():
                for i, m in enumerate(lin, start=1):
                    m.weight.copy_(torch.tensor(np.asarray(init["weights"][f"W{i}"], dtype=float).T, dtype=dt))
                    m.bias.copy_(torch.tensor(np.asarray(init["weights"][f"b{i}"], dtype=float), dtype=dt))
            start = [q.detach().clone() for q in net.parameters()]
        elif base is not None:
            with torch.no_grad():
                lin[-1].weight.zero_()
                lin[-1].bias.zero_()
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
            if start:
                loss = loss + anchor * sum(((q - q0) ** 2).sum() for q, q0 in zip(net.parameters(), start,
                                                                                  strict=True))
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
