"""Kinematics of the parallelogram five-bar finger, shared by the simulator and the hardware backend.

Finger frame: origin on the motors' common axis (the TCP), x toward the buckets, z up; angles lie in the x–z plane
and a positive angle turns +x toward +z.

Motor 1 sets the absolute angle θ1 of the proximal link (length l1). Motor 2 sets the absolute angle θ2 of the
crank; the parallelogram keeps the distal link parallel to the crank, so the distal link's absolute angle is θ2 too.
The distal link runs from the elbow a distance ``distal`` to the fingertip's inner corner C; the blade leaves C at
the angle β = ``blade_angle`` from the distal direction and ends, ``blade_length`` further, at the leading edge E,
the point that touches the table.

The paper's configuration parameters (Fig. 4b):
  α, the angle of attack of the blade with the table:   blade direction = −α, so θ2 = −α − β
  δ, the relative orientation of the two internal links:  δ = θ2 − θ1
Both are linear in the motor angles, so a PD setpoint in (α, δ) is a PD setpoint per motor.
The parallelogram is singular where the links fold onto each other (δ = 0 or π); ``delta_limits`` keep away from it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from .profile import Finger


@dataclass(frozen=True)
class FiveBarKinematics:
    l1: float
    distal: float
    blade_length: float
    blade_angle: float
    alpha_limits: tuple[float, float]
    delta_limits: tuple[float, float]

    @classmethod
    def from_finger(cls, finger: Finger) -> FiveBarKinematics:
        g = finger.geometry
        return cls(g.proximal, g.distal, g.blade_length, g.blade_angle, finger.alpha_limits, finger.delta_limits)

    # --- configuration <-> motor angles -------------------------------------------------------------------------
    def motors_from_config(self, alpha, delta):
        """(α, δ) -> (θ1, θ2) motor angles [rad]."""
        theta2 = -np.asarray(alpha) - self.blade_angle
        return theta2 - delta, theta2

    def config_from_motors(self, theta1, theta2):
        """(θ1, θ2) -> (α, δ)."""
        theta2 = np.asarray(theta2)
        return -theta2 - self.blade_angle, theta2 - np.asarray(theta1)

    def config_from_motor_floats(self, theta1: float, theta2: float) -> tuple[float, float]:
        """:meth:`config_from_motors` for one pair of floats: the same two subtractions (numpy's float64 is IEEE
        double, so the same bits) without its array conversions, for the controller's every-period log of a 2 ms
        real-time loop."""
        return float(-theta2 - self.blade_angle), float(theta2 - theta1)

    # --- forward kinematics ---------------------------------------------------------------------------------------
    @cached_property
    def _tip(self) -> tuple[float, float]:
        """The elbow->edge vector expressed in the distal link's frame: length R at angle γ from the distal line
        (worked out once: the geometry is frozen)."""
        zx = self.distal + self.blade_length * math.cos(self.blade_angle)
        zz = self.blade_length * math.sin(self.blade_angle)
        return math.hypot(zx, zz), math.atan2(zz, zx)

    def elbow(self, theta1):
        return self.l1 * np.cos(theta1), self.l1 * np.sin(theta1)

    def corner(self, theta1, theta2):
        ex, ez = self.elbow(theta1)
        return ex + self.distal * np.cos(theta2), ez + self.distal * np.sin(theta2)

    def edge(self, theta1, theta2):
        """Position (x, z) of the blade's leading edge in the finger frame."""
        r, g = self._tip
        ex, ez = self.elbow(theta1)
        return ex + r * np.cos(np.asarray(theta2) + g), ez + r * np.sin(np.asarray(theta2) + g)

    def edge_x(self, theta1: float, theta2: float) -> float:
        """The leading edge's x for one pair of floats: :meth:`edge`'s x by the same operations on the same numbers
        (the same bits), without its z and array conversions. The 500 Hz controller calls it every period: on the
        real-time emulated cell ``edge`` took 32 us of CPU a call there, this 9 (profiled:
        /work/notes/s12/rt24-figures.md)."""
        r, g = self._tip
        return float(self.l1 * np.cos(theta1) + r * np.cos(theta2 + g))

    def edge_from_config(self, alpha, delta):
        return self.edge(*self.motors_from_config(alpha, delta))

    def jacobian(self, theta1: float, theta2: float) -> np.ndarray:
        """d(edge x, z)/d(θ1, θ2)."""
        r, g = self._tip
        return np.array(
            [
                [-self.l1 * math.sin(theta1), -r * math.sin(theta2 + g)],
                [self.l1 * math.cos(theta1), r * math.cos(theta2 + g)],
            ]
        )

    # --- inverse kinematics ---------------------------------------------------------------------------------------
    def inverse(self, x: float, z: float, elbow_up: bool = True) -> tuple[float, float]:
        """Motor angles that put the leading edge at (x, z); raises ValueError outside the annulus it can reach.

        The finger is a 2R arm with links l1 and R (elbow->edge) whose relative angle is θ2 + γ − θ1.
        """
        r, g = self._tip
        d2 = x * x + z * z
        c = (d2 - self.l1**2 - r**2) / (2 * self.l1 * r)
        if not -1.0 <= c <= 1.0:
            raise ValueError(f"edge position ({x:.4f}, {z:.4f}) m is outside the finger's workspace")
        q = math.acos(c) * (1 if elbow_up else -1)  # angle of the R vector relative to the proximal link
        theta1 = math.atan2(z, x) - math.atan2(r * math.sin(q), self.l1 + r * math.cos(q))
        theta2 = theta1 + q - g
        return theta1, theta2

    # --- limits ---------------------------------------------------------------------------------------------------
    def within_limits(self, alpha: float, delta: float) -> bool:
        return (self.alpha_limits[0] <= alpha <= self.alpha_limits[1]) and (
            self.delta_limits[0] <= delta <= self.delta_limits[1]
        )

    def singularity_margin(self, delta: float) -> float:
        """|sin δ|: 0 where the parallelogram folds flat and loses a degree of freedom."""
        return abs(math.sin(delta))

    # --- the paper's dependent parameter α_s -----------------------------------------------------------------------
    def alpha_for_edge_height(self, z_edge: float, delta: float, near: float) -> float:
        """The α (nearest ``near``) at which the edge sits at height ``z_edge`` in the finger frame for this δ."""
        grid = np.linspace(self.alpha_limits[0], self.alpha_limits[1], 2001)
        _, ez = self.edge_from_config(grid, delta)
        f = ez - z_edge
        roots = []
        for i in np.nonzero(np.sign(f[:-1]) != np.sign(f[1:]))[0]:
            a0, a1 = grid[i], grid[i + 1]
            for _ in range(50):  # bisection to machine precision on the bracket
                am = 0.5 * (a0 + a1)
                fm = float(self.edge_from_config(am, delta)[1]) - z_edge
                f0 = float(self.edge_from_config(a0, delta)[1]) - z_edge
                if (fm < 0) == (f0 < 0):
                    a0 = am
                else:
                    a1 = am
            roots.append(0.5 * (a0 + a1))
        if not roots:
            raise ValueError(f"no α within limits keeps the edge at {z_edge:.4f} m with δ = {math.degrees(delta):.1f}°")
        return min(roots, key=lambda a: abs(a - near))

    def alpha_s(self, alpha_i: float, delta_i: float, delta_s: float) -> float:
        """α_s: the extended configuration's angle of attack with the edge still on the table (paper Sec. III-A)."""
        _, z_i = self.edge_from_config(alpha_i, delta_i)
        return self.alpha_for_edge_height(float(z_i), delta_s, near=alpha_i)

    def tcp_height(self, alpha_i: float, delta_i: float) -> float:
        """Height of the TCP above the table that puts the edge on the table at (α_i, δ_i)."""
        return -float(self.edge_from_config(alpha_i, delta_i)[1])
