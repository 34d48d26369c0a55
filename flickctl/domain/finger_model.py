"""Planner step 1's contract: the finger model (the learned map of the paper's Eq. (2) and the calibration flicks it
carries). :class:`FingerModel` lists every attribute and method the planner uses; the planner calls nothing outside
it. The model file's implementation is :class:`flickctl.services.calibration.model.LearnedFingerModel`."""

from __future__ import annotations

from typing import Protocol

import numpy as np

from .ballistics import Parabola


class FlightTable(Protocol):
    """The calibration flicks a model carries, as the planner's forward look-up of what a command really does."""

    #: rows of (m, α_i, α_f, apex, stationary range[, c[, drag area factor]]) [kg, rad, rad, m, m, m, 1]
    rows: np.ndarray

    def forward_batch(self, mass: float, alpha_i, alpha_f, cols=(3, 4, 5)) -> np.ndarray | None:
        """Columns ``cols`` of the flights for many commands at once (N, len(cols)); None when they are missing."""
        ...

    def forward_grid(self, mass: float, ai_range: tuple[float, float], af_range: tuple[float, float]
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(α_i grid, α_f grid, (apex, range) table) over the commandable box, for one mass."""
        ...

    def c_range(self) -> tuple[float, float] | None:
        """The span of the stored flights' c (their height at the flick point); None without a c column."""
        ...


class FingerModel(Protocol):
    """Planner step 1: finger parameters for an object of mass ``mass`` and a target parabola, and the calibration
    flicks behind them."""

    #: identifies the model in provenance records (a content hash)
    hash: str
    #: the c (height at the flick point) to query with when nothing better is known [m]
    query_c: float
    #: flicks the model was trained on (None: not recorded)
    n_train: int | None
    #: the training targets' span, e.g. {"height": [lo, hi], "range": [lo, hi]} (None or {}: not recorded)
    domain: dict | None

    @property
    def flights(self) -> FlightTable | None:
        """The calibration flicks stored with the model (None for a model without them)."""
        ...

    def predict(self, mass: float, parabola: Parabola) -> tuple[float, float]:
        """Return (α_i, α_f) in radians."""
        ...

    def predict_batch(self, inputs) -> np.ndarray:
        """(N, 4) rows of (m, a, b, c) -> (N, 2) rows of (α_i, α_f) [rad]."""
        ...

    def forward(self, mass: float, alpha_i: float, alpha_f: float) -> tuple[float, float] | None:
        """(apex, stationary range) of a command from the calibration flicks; None when they cannot tell."""
        ...

    def forward_c(self, mass: float, alpha_i: float, alpha_f: float) -> float | None:
        """The c of a command's calibration flights; None when they cannot tell."""
        ...

    def forward_drag(self, mass: float, alpha_i: float, alpha_f: float) -> float | None:
        """The drag area factor (share of face + side area) a command's flights showed; None when unknown."""
        ...

    def outside_box(self, alpha_i: float, alpha_f: float) -> str | None:
        """Why a command lies outside the box the model's flicks were drawn from (None inside it, or unknown)."""
        ...
