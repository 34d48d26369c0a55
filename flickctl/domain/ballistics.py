"""Ballistics of the flicked object in the flick frame (x toward the buckets, z up, z = 0 on the table).

numpy only. The paper describes a flight by the parabola z = a·x² + b·x + c (Sec. III-A, from Tracker) and plans
with the flight time of a launch and landing at table height, T(H) = 2·sqrt(2H/g) (Sec. IV, Table I). The planner
uses the flight time from z = c at the flick point, sqrt(2(H − c)/g) + sqrt(2H/g) (the paper's T for c = 0), and
``planned_flight`` adds the first-order drag change of a moving-arm launch.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

G = 9.81  # m/s², the value that reproduces the paper's Table I flight durations
AIR_DENSITY = 1.204  # kg/m³ at 20 °C


def flight_time(height: float, g: float = G, c: float = 0.0) -> float:
    """Flight time to the table of a flight whose apex is ``height`` above the table and which passes z = ``c`` at
    the flick point: sqrt(2(H − c)/g) + sqrt(2H/g); 2·sqrt(2H/g) for a launch at table height (c = 0)."""
    if height <= 0:
        raise ValueError("height must be positive")
    if not c < height:
        raise ValueError("c must be below the apex height")
    return math.sqrt(2.0 * (height - c) / g) + math.sqrt(2.0 * height / g)


def range_with_arm(stationary_range: float, arm_speed: float, height: float, g: float = G, c: float = 0.0) -> float:
    """Landing distance from the flick point when the arm moves at ``arm_speed``: R + v_arm·T(H, c)."""
    return stationary_range + arm_speed * flight_time(height, g, c)


@dataclass(frozen=True)
class Parabola:
    """z = a·x² + b·x + c in the flick frame (a < 0 for a real flight)."""

    a: float
    b: float
    c: float

    def z(self, x):
        return self.a * np.asarray(x) ** 2 + self.b * np.asarray(x) + self.c

    @property
    def apex_x(self) -> float:
        return -self.b / (2.0 * self.a)

    @property
    def max_height(self) -> float:
        return self.c - self.b**2 / (4.0 * self.a)

    @property
    def range(self) -> float:
        """The forward root: where the flight comes down to table height (z = 0)."""
        disc = self.b**2 - 4.0 * self.a * self.c
        if self.a >= 0 or disc < 0:
            raise ValueError(f"parabola a={self.a:.4g}, b={self.b:.4g}, c={self.c:.4g} never comes down to the table")
        return (-self.b - math.sqrt(disc)) / (2.0 * self.a)

    def as_dict(self) -> dict[str, float]:
        return {"a": self.a, "b": self.b, "c": self.c}


def parabola_from_height_range(height: float, range_: float, c: float = 0.0) -> Parabola:
    """The parabola with apex ``height`` above the table that passes z = ``c`` at x = 0 and lands at x = ``range_``.

    With c = 0 this is the paper's symmetric target: a = −4H/R², b = 4H/R. A small negative c (the flick frame's
    origin above the fitted flight's start) is allowed too.
    """
    if height <= 0 or range_ <= 0:
        raise ValueError("height and range must be positive")
    if not c < height:
        raise ValueError("c must be below the apex height")
    # z = H − k (x − xv)²;  z(R) = 0 and z(0) = c
    xv = range_ / (1.0 + math.sqrt(height / (height - c)))
    k = height / (range_ - xv) ** 2
    return Parabola(a=-k, b=2.0 * k * xv, c=c)


def fit_parabola(x, z) -> tuple[Parabola, float]:
    """Least-squares z = a·x² + b·x + c; returns the parabola and the RMS residual [m]."""
    x = np.asarray(x, dtype=float)
    z = np.asarray(z, dtype=float)
    if x.shape != z.shape or x.size < 3:
        raise ValueError("need at least three points to fit a parabola")
    if np.ptp(x) <= 0:
        raise ValueError("the points do not spread along x")
    A = np.column_stack([x**2, x, np.ones_like(x)])
    coef, *_ = np.linalg.lstsq(A, z, rcond=None)
    resid = z - A @ coef
    return Parabola(float(coef[0]), float(coef[1]), float(coef[2])), float(np.sqrt(np.mean(resid**2)))


def launch_velocity(height: float, range_: float, arm_speed: float = 0.0, g: float = G,
                    c: float = 0.0) -> tuple[float, float]:
    """Velocity (vx, vz) at the flick point (z = ``c``) of a flight with apex ``height`` and stationary range
    ``range_``; for c = 0 a table-height launch."""
    t = flight_time(height, g, c)
    return range_ / t + arm_speed, math.sqrt(2.0 * g * (height - c))


@dataclass(frozen=True)
class Drag:
    """Quadratic air drag F = −½·ρ·Cd·A·|v|·v on a body of mass ``mass``."""

    mass: float
    cd: float
    area: float
    rho: float = AIR_DENSITY

    @property
    def k(self) -> float:
        return 0.5 * self.rho * self.cd * self.area / self.mass


def sample_trajectory(
    x0: float,
    z0: float,
    vx: float,
    vz: float,
    *,
    drag: Drag | None = None,
    dt: float = 1e-3,
    z_end: float = 0.0,
    t_max: float = 5.0,
    g: float = G,
) -> np.ndarray:
    """Integrate a point-mass flight (RK4) until it comes down through ``z_end``; rows of (t, x, z, vx, vz).

    The last row is interpolated onto z = ``z_end``. Without drag the samples lie on the exact parabola.
    """
    if drag is None or drag.k == 0.0:
        return _sample_vacuum(x0, z0, vx, vz, dt, z_end, t_max, g)
    k = drag.k

    def f(s):
        vx_, vz_ = s[2], s[3]
        sp = math.hypot(vx_, vz_)
        return np.array([vx_, vz_, -k * sp * vx_, -g - k * sp * vz_])

    s = np.array([x0, z0, vx, vz], dtype=float)
    t = 0.0
    rows = [(t, *s)]
    n_max = int(t_max / dt)
    for _ in range(n_max):
        k1 = f(s)
        k2 = f(s + 0.5 * dt * k1)
        k3 = f(s + 0.5 * dt * k2)
        k4 = f(s + dt * k3)
        s_new = s + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        t_new = t + dt
        if s_new[1] < z_end and s_new[3] < 0:
            frac = (s[1] - z_end) / (s[1] - s_new[1]) if s[1] != s_new[1] else 1.0
            last = s + frac * (s_new - s)
            rows.append((t + frac * dt, *last))
            break
        s, t = s_new, t_new
        rows.append((t, *s))
    return np.array(rows)


def _sample_vacuum(x0, z0, vx, vz, dt, z_end, t_max, g) -> np.ndarray:
    """The drag-free flight in closed form, sampled every ``dt`` and ending exactly on z = ``z_end``."""
    disc = vz * vz + 2 * g * (z0 - z_end)
    t_land = (vz + math.sqrt(disc)) / g if disc >= 0 else t_max
    t_land = min(t_land, t_max)
    t = np.arange(0.0, t_land, dt)
    t = np.append(t, t_land) if t_land - (t[-1] if len(t) else 0.0) > 1e-12 else t
    return np.column_stack([t, x0 + vx * t, z0 + vz * t - 0.5 * g * t * t, np.full_like(t, vx), vz - g * t])


def bar_clearance(path: np.ndarray, bar_x: float, bar_height: float, bar_thickness: float, half_size: float) -> float:
    """Smallest vertical gap [m] between the object (a ball of radius ``half_size`` round the path) and the bar top.

    ``path`` has columns (t, x, z, ...). Negative means the object hits the bar. A path that never reaches the bar's
    x-span returns −inf (it falls short of the bar).
    """
    x, z = path[:, 1], path[:, 2]
    lo, hi = bar_x - bar_thickness / 2 - half_size, bar_x + bar_thickness / 2 + half_size
    if x.max() < lo:
        return -math.inf
    # the path's lowest point over the span: the samples inside it and the path interpolated at its two edges
    inside = z[(x >= lo) & (x <= hi)]
    edges = [float(np.interp(e, x, z)) for e in (lo, hi) if x.min() <= e <= x.max()]
    return float(min([*inside.tolist(), *edges]) - half_size - bar_height)


def crossing_x(path: np.ndarray, z_level: float) -> float | None:
    """x where the path comes down through ``z_level`` (None if it never does)."""
    x, z, vz = path[:, 1], path[:, 2], path[:, 4]
    for i in range(1, len(z)):
        if z[i - 1] >= z_level > z[i] or (z[i] == z_level and vz[i] < 0 and i == len(z) - 1):
            if z[i - 1] == z[i]:
                return float(x[i])
            frac = (z[i - 1] - z_level) / (z[i - 1] - z[i])
            return float(x[i - 1] + frac * (x[i] - x[i - 1]))
    return None


def enters_bucket(path: np.ndarray, bucket_range: float, opening_diameter: float, rim_height: float) -> bool:
    """Whether the path comes down through the rim plane inside the opening."""
    xc = crossing_x(path, rim_height)
    return xc is not None and abs(xc - bucket_range) <= opening_diameter / 2


def tumbling_drag(mass: float, cd: float, face_area: float, side_area: float, rho: float = AIR_DENSITY,
                  area_factor: float = 2.0 / math.pi) -> float:
    """k = F / (m·|v|²) of a flat object whose frontal area is ``area_factor``·(face + side): 2/π when it tumbles
    evenly in the flight plane (its face normal turning through every angle to the velocity)."""
    return 0.5 * rho * cd * area_factor * (face_area + side_area) / mass


def _drag_displacement(vx: np.ndarray, vz: float, t: np.ndarray, k: float, g: float) -> np.ndarray:
    """First-order displacement that quadratic drag k adds to vacuum flights launched at (vx[j], vz): the drag
    acceleration along each vacuum path, integrated twice (cumulative trapezoid, uniform t). Rows: δx of each
    launch, then δz of each."""
    ux = np.asarray(vx, dtype=float)[:, None] + 0.0 * t
    uz = np.broadcast_to(vz - g * t, ux.shape)
    sp = np.hypot(ux, uz)
    a = np.vstack([-k * sp * ux, -k * sp * uz])
    h = t[1] - t[0]
    vel = np.zeros_like(a)
    vel[:, 1:] = np.cumsum(0.5 * h * (a[:, 1:] + a[:, :-1]), axis=1)
    disp = np.zeros_like(a)
    disp[:, 1:] = np.cumsum(0.5 * h * (vel[:, 1:] + vel[:, :-1]), axis=1)
    return disp


def planned_flight(height: float, range_: float, c: float, arm_speed: float, drag_k: float = 0.0, *,
                   samples: int = 160, g: float = G) -> np.ndarray:
    """The flight the planner expects, rows of (t, x, z, vx, vz) from the flick point (z = c) down to the table.

    The stationary flight (apex ``height``, range ``range_``, through z = ``c`` at x = 0) is what the calibration
    flicks measured, drag included. Moving the arm at ``arm_speed`` adds v·t and changes the drag: the difference
    between the first-order drag displacement of the faster launch and that of the stationary one is added (with
    ``drag_k`` = 0 this is the paper's v·T and the exact parabola).
    """
    vx0, vz0 = launch_velocity(height, range_, 0.0, g, c)
    t_vac = flight_time(height, g, c)
    t = np.linspace(0.0, 1.3 * t_vac, samples)
    x = vx0 * t + arm_speed * t
    z = c + vz0 * t - 0.5 * g * t * t
    vx = np.full_like(t, vx0 + arm_speed)
    vz = vz0 - g * t
    if drag_k > 0.0 and arm_speed != 0.0:
        d = _drag_displacement(np.array([vx0 + arm_speed, vx0]), vz0, t, drag_k, g)
        x = x + d[0] - d[1]
        z = z + d[2] - d[3]
    below = np.nonzero((z < 0.0) & (t > 0.5 * t_vac))[0]
    if len(below) == 0:
        return np.column_stack([t, x, z, vx, vz])
    i = int(below[0])
    frac = z[i - 1] / (z[i - 1] - z[i])
    end = [v[i - 1] + frac * (v[i] - v[i - 1]) for v in (t, x, z, vx, vz)]
    end[2] = 0.0
    return np.vstack([np.column_stack([t[:i], x[:i], z[:i], vx[:i], vz[:i]]), end])


def estimate_drag(t, x, z, min_samples: int = 10) -> float | None:
    """Effective quadratic drag k [1/m] of a measured flight (samples of time, x, z): the horizontal deceleration of
    a quadratic fit x(t), divided by the mean |v|·vx of the fitted motion. None when the flight is too short or
    does not move forward. Attitude, tumbling and area are all in it, as measured (simulated or from video)."""
    t = np.asarray(t, dtype=float)
    x = np.asarray(x, dtype=float)
    z = np.asarray(z, dtype=float)
    if len(t) < min_samples or not (np.all(np.isfinite(t)) and np.all(np.isfinite(x)) and np.all(np.isfinite(z))):
        return None
    t = t - t[0]
    if t[-1] <= 0:
        return None
    px = np.polyfit(t, x, 2)
    pz = np.polyfit(t, z, 2)
    vx = 2 * px[0] * t + px[1]
    vz = 2 * pz[0] * t + pz[1]
    den = float(np.mean(np.hypot(vx, vz) * vx))
    if den < 0.05:
        return None
    return float(-2 * px[0] / den)
