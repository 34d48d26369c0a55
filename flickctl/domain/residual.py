"""The Gaussian posterior of one residual of the forward model (issue 17): how far an object's flights land (or
peak) from where the forward model says, learned from the trials with a known landing.

The residual δ has a Gaussian prior N(μ0, s0²). A trial observes X = δ + ε, ε ~ N(0, σ²) the trial-to-trial noise,
either as a point (the plant, the emulated cell or a Tracker fit measured the landing: X = x) or as a bound (an
operator's "short", "long" or "in the bucket": lo <= X <= hi, either end open). δ and X are jointly Gaussian
(gain k = s²/(s² + σ²)), and what is learned is about X alone, so the posterior of δ is the average over X given
the observation of N(μ + k·(X − μ), s²·(1 − k)):

    mean = μ + k·(E[X | obs] − μ),   var = s²·(1 − k) + k²·Var[X | obs].

For a point E[X | obs] = x and Var = 0: the conjugate Gaussian update, exactly. For a bound, E and Var are the
moments of the Gaussian N(μ, s² + σ²) truncated to [lo, hi], so the update matches the posterior's first two moments
(assumed-density filtering): a "short" says the landing lies somewhere below the near rim, not at it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

SQRT2 = math.sqrt(2.0)
SQRT2PI = math.sqrt(2.0 * math.pi)


def _pdf(z: float) -> float:
    return math.exp(-0.5 * z * z) / SQRT2PI if math.isfinite(z) else 0.0


def _cdf(z: float) -> float:
    if z == math.inf:
        return 1.0
    if z == -math.inf:
        return 0.0
    return 0.5 * math.erfc(-z / SQRT2)


def truncated_moments(mu: float, sd: float, lo: float, hi: float) -> tuple[float, float]:
    """(mean, variance) of N(mu, sd²) truncated to [lo, hi] (either end may be infinite). Where the interval holds
    almost no mass (beyond about 37 sd) the moments of the nearer end's limit: mean at the bound, variance 0."""
    a, b = (lo - mu) / sd, (hi - mu) / sd
    # the tail's mass from the side the interval lies on, so that a bound far out in one tail keeps its digits
    if a > 0:
        z = _cdf(-a) - _cdf(-b)
    else:
        z = _cdf(b) - _cdf(a)
    if z < 1e-300:
        edge = lo if abs(a) < abs(b) else hi
        return edge, 0.0
    pa, pb = _pdf(a), _pdf(b)
    ta = a * pa if math.isfinite(a) else 0.0
    tb = b * pb if math.isfinite(b) else 0.0
    m = (pa - pb) / z
    var = sd * sd * max(0.0, 1.0 + (ta - tb) / z - m * m)
    return mu + sd * m, var


@dataclass(frozen=True)
class Gaussian:
    """A residual's posterior: mean and variance [m, m²]."""

    mean: float
    var: float

    @property
    def sd(self) -> float:
        return math.sqrt(self.var)

    def update(self, noise_sd: float, lo: float, hi: float | None = None) -> Gaussian:
        """The posterior after one trial's observation of X = δ + noise: a point ``lo`` (``hi`` None or equal), or
        the bound lo <= X <= hi (``-inf``/``inf`` for an open end)."""
        if noise_sd <= 0 or self.var < 0:
            raise ValueError("the noise sd must be positive and the variance not negative")
        s2, n2 = self.var, noise_sd * noise_sd
        k = s2 / (s2 + n2)
        if hi is None or hi == lo:
            ex, vx = float(lo), 0.0
        else:
            if not lo < hi:
                raise ValueError(f"a bound needs lo < hi (got {lo}, {hi})")
            ex, vx = truncated_moments(self.mean, math.sqrt(s2 + n2), float(lo), float(hi))
        return Gaussian(self.mean + k * (ex - self.mean), s2 * (1.0 - k) + k * k * vx)


def replay(prior: Gaussian, observations, noise_sd: float) -> Gaussian:
    """The posterior after ``observations`` in order: each ``(lo, hi)`` (a point has lo == hi)."""
    g = prior
    for lo, hi in observations:
        g = g.update(noise_sd, lo, hi)
    return g


@dataclass(frozen=True)
class Correction:
    """What the planner's forward model takes from an object's residuals: the posterior means by which its mean
    landing (through the bucket's rim plane, from the flick point) is scaled (``landing_rel``: a fraction of the
    landing's distance) and its height shifted (``apex_mean`` [m]), and their posterior variances (``landing_var``
    [fraction²], ``apex_var`` [m²]), which join the landing's and the height's spread, so P(lands inside) and
    P(clears the bar) carry the residual's uncertainty. The default (nothing learned) changes nothing."""

    landing_rel: float = 0.0
    landing_var: float = 0.0
    apex_mean: float = 0.0
    apex_var: float = 0.0
