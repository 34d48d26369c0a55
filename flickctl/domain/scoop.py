"""The scoop pre-check of the paper's Eq. (1): does a thin object struck at corner C ride onto the effector?

Derivation (paper Sec. II-A, Fig. 2a), in the frame moving with the effector. The object is a segment of length ℓ
lying on the ground, approaching the corner C with velocity v0 = (−v, 0); the effector's flat surface leaves C at the
angle of attack α, so its unit tangent (up the blade, away from the object) is t = (−cos α, sin α) and its normal
toward the object is n = (sin α, cos α). The collision is short; only the impulse P at C counts. With Coulomb
friction μ opposing the object's slide up the blade, P = J·(n − μ·t), J > 0.

  linear momentum:         m·v1 = m·v0 + P
  angular momentum about C (Eq. (1)): H_C = I·ω1 + r_C × m·v1 = 0, i.e. I·ω1 = −(ℓ/2)·P_z
  plastic contact:          the object's end at C keeps no velocity into the blade, v_C · n = 0,
                            with v_C = v1 + ω1 × (C − CM).

With k = m·ℓ²/(4·I) (k = 3 for a thin rod, 4 for a thin disc about its diameter), solving gives

  J/m  = v·sin α / D,   D = sin²α + (1+k)·cos²α − k·μ·sin α·cos α
  v1,x = −v·(1+k)·cos α·(cos α − μ·sin α) / D.

In the effector's frame the object keeps approaching (v1,x < 0: it slides onto the blade) while
cos α − μ·sin α > 0, i.e. tan α < 1/μ. Past that angle the horizontal component of v1 reverses and the object is
pushed away: the scoop fails (paper: "if α is too steep, the horizontal component of v1 may reverse direction").
Frictionless contact (μ = 0) always scoops in this model; friction at C is what makes steep angles fail.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class ScoopImpact:
    feasible: bool
    v1x: float  # horizontal post-impact velocity of the CM in the effector frame [m/s]; < 0 is toward the blade
    v1z: float
    omega1: float  # post-impact angular velocity [rad/s]
    impulse: float  # J [N·s]
    critical_alpha: float  # the angle of attack where v1x changes sign [rad]


def scoop_impact(alpha: float, friction: float, speed: float = 1.0, mass: float = 1.0, length: float = 0.07,
                 inertia_ratio: float = 4.0) -> ScoopImpact:
    """Post-impact twist of Eq. (1) for angle of attack ``alpha`` [rad], friction μ at C and approach ``speed``.

    ``inertia_ratio`` is k = m·ℓ²/(4·I): 3 for a thin rod, 4 for a thin disc.
    """
    if not 0 < alpha < math.pi / 2:
        raise ValueError("alpha must lie in (0, 90°)")
    if friction < 0 or speed <= 0 or mass <= 0 or length <= 0 or inertia_ratio <= 0:
        raise ValueError("friction must be >= 0 and speed, mass, length, inertia_ratio > 0")
    k = inertia_ratio
    s, c = math.sin(alpha), math.cos(alpha)
    d = s * s + (1 + k) * c * c - k * friction * s * c
    crit = math.atan(1.0 / friction) if friction > 0 else math.pi / 2
    if d <= 0:
        # the friction cone jams the corner: no sliding solution, the object is shoved ahead of the effector
        return ScoopImpact(False, math.inf, 0.0, 0.0, math.inf, crit)
    j_over_m = speed * s / d
    pz = j_over_m * (c - friction * s)  # per unit mass
    v1x = -speed + j_over_m * (s + friction * c)
    inertia = mass * length**2 / (4 * k)
    omega1 = -(length / 2) * mass * pz / inertia
    return ScoopImpact(v1x < 0, v1x, pz, omega1, j_over_m * mass, crit)


def scoop_feasible(alpha: float, friction: float) -> bool:
    """Eq. (1)'s verdict: True when an object struck at angle of attack ``alpha`` rides onto the effector."""
    return scoop_impact(alpha, friction).feasible


#: Eq. (1)'s premise: the impact's momentum m·v0 dominates what gravity (and with it table friction) delivers over
#: the scoop, W·t_scoop. With t_scoop ≈ s/v0 for the blade to travel s under the object, the ratio is
#: m·v0 / (m·g·s/v0) = v0²/(g·s), a Froude number. Below 1 the scoop is a quasi-static wedge, which Eq. (1) does not
#: describe (its outcome is then set by the table's friction, which Eq. (1) does not contain); this many times
#: above 1 counts as "dominates".
IMPACT_PREMISE_RATIO = 3.0


@dataclass(frozen=True)
class ScoopPrecheck:
    feasible: bool  # Eq. (1)'s verdict
    critical_alpha: float  # atan(1/μ) [rad]
    friction: float  # μ at C: the blade's friction against the object
    premise_ratio: float  # m·v0 / (W·t_scoop) = v0²/(g·s)
    premise_holds: bool  # premise_ratio >= IMPACT_PREMISE_RATIO
    message: str


def scoop_precheck(profile, object_name: str, alpha: float, approach_speed: float | None = None) -> ScoopPrecheck:
    """Eq. (1) for ``object_name`` struck at angle of attack ``alpha`` [rad] at the approach speed (default the
    profile's), with the finger's real blade friction (``contact.finger_friction``; the object side is 1.0 in the
    plant, whose pair friction is the product). States whether the impact premise holds.

    The scoop distance s is half the object's footprint: the blade must get under its centre of mass."""
    o = profile.object(object_name)
    mu = profile.contact.finger_friction
    v0 = profile.arm.approach_speed if approach_speed is None else approach_speed
    ell = o.footprint_length
    k = 3.0 if o.shape == "box" else 4.0  # thin rod / thin disc about its diameter
    r = scoop_impact(alpha, mu, speed=v0, mass=o.mass, length=ell, inertia_ratio=k)
    s = ell / 2
    ratio = v0 * v0 / (9.81 * s)
    holds = ratio >= IMPACT_PREMISE_RATIO
    verdict = "scoops" if r.feasible else "pushes the object away"
    msg = (f"Eq. (1): {object_name} at {math.degrees(alpha):.1f} deg {verdict} (blade friction {mu:.2f}, limit "
           f"{math.degrees(r.critical_alpha):.1f} deg); impact premise m*v0/(W*t_scoop) = {ratio:.2f} at "
           f"{v0:.2f} m/s")
    if not holds:
        msg += (f" < {IMPACT_PREMISE_RATIO:.0f}: the premise does not hold, the scoop is partly a quasi-static wedge "
                "whose limit is set by the table's friction, which Eq. (1) does not contain")
    return ScoopPrecheck(r.feasible, r.critical_alpha, mu, ratio, holds, msg)
