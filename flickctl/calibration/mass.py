"""Weighing an object with the finger (``flickctl calibrate mass``).

Scoop the object, stop the arm, lift it on the finger to the hold configuration (α_hold, δ_s), let it settle and
average the two motor torque estimates; do the same with the empty finger (the tare) and take the difference: the
object's weight alone. Through the five-bar's Jacobian: a point load F on the distal link at p gives motor torques
τ = J(θ)ᵀ F with ∂p/∂θ1 = ∂A/∂θ1 = l1·(−sin θ1, cos θ1) (only the elbow A moves with θ1) and ∂p/∂θ2 = the
distal link's rotation of p − A. For F = (0, −m·g) the motors hold τ1 = m·g·l1·cos θ1 wherever the object lies on
the distal link (the proximal motor sees the load through the elbow only), and τ2 = m·g·(p − A)_x, which locates it.
So m = Δτ1 / (g·l1·cos θ1), with the uncertainty from the spread of the averaged torque samples.
The same code runs on the simulator and on the hardware backend (whose torques are the ODrives' estimates).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..ballistics import G
from ..controller import ThrowParams, run_throw
from ..errors import FlickctlError
from ..kinematics import FiveBarKinematics

HOLD_ALPHA = math.radians(0.0)


@dataclass(frozen=True)
class Weighing:
    object: str
    mass_kg: float
    uncertainty_kg: float
    catalog_mass_kg: float | None
    lever_m: float  # where the load sits along x from the elbow
    samples: int
    tare_torque_nm: tuple[float, float]
    loaded_torque_nm: tuple[float, float]

    def to_dict(self) -> dict:
        return {"object": self.object, "mass_kg": self.mass_kg, "uncertainty_kg": self.uncertainty_kg,
                "catalog_mass_kg": self.catalog_mass_kg, "lever_m": self.lever_m, "samples": self.samples,
                "tare_torque_nm": list(self.tare_torque_nm), "loaded_torque_nm": list(self.loaded_torque_nm)}


def _averaged(ctl) -> tuple[np.ndarray, np.ndarray, int]:
    rows = [r for r in ctl.log.rows if r.state == "weigh"]
    if len(rows) < 10:
        raise FlickctlError(f"the weighing did not reach its averaging window (ended in {ctl.state.value!r})",
                            field="--object")
    tau = np.array([(r.torque1, r.torque2) for r in rows])
    ang = np.array([(r.alpha, r.delta) for r in rows])
    return tau, ang, len(rows)


def weigh(backend, profile, object_name: str, *, alpha_i: float | None = None, seed: int = 0,
          catalog_mass: float | None = None) -> Weighing:
    """Weigh ``object_name`` on a connected backend (sim or hardware)."""
    f = profile.finger
    ai = alpha_i if alpha_i is not None else f.alpha_i_range[0]
    kin = FiveBarKinematics.from_finger(profile.finger)
    tare_ctl, _ = run_throw(backend, profile, object_name,
                            ThrowParams(ai, 0.0, 0.0, weigh_alpha=HOLD_ALPHA, tare=True), seed=seed,
                            setup_extras={"object_absent": True})
    tau0, _, n0 = _averaged(tare_ctl)
    ctl, _ = run_throw(backend, profile, object_name, ThrowParams(ai, 0.0, 0.0, weigh_alpha=HOLD_ALPHA), seed=seed)
    if ctl.state.value != "done":
        raise FlickctlError(f"the scoop for weighing ended in {ctl.state.value!r}", field="--object")
    tau1, ang, n1 = _averaged(ctl)
    alpha, delta = ang.mean(axis=0)
    th1, th2 = (float(v) for v in kin.motors_from_config(alpha, delta))
    d_tau = tau1.mean(axis=0) - tau0.mean(axis=0)
    scale = G * kin.l1 * math.cos(th1)
    if abs(scale) < 1e-4:
        raise FlickctlError("the hold configuration puts the proximal link vertical; its torque cannot weigh")
    mass = float(d_tau[0] / scale)
    sem = math.sqrt(tau1[:, 0].var(ddof=1) / n1 + tau0[:, 0].var(ddof=1) / n0)
    lever = float(d_tau[1] / (G * mass)) if mass > 1e-6 else float("nan")
    return Weighing(object_name, mass, float(sem / abs(scale)), catalog_mass, lever, n1,
                    tuple(float(v) for v in tau0.mean(axis=0)), tuple(float(v) for v in tau1.mean(axis=0)))


def write_mass(profile_path, object_name: str, mass_kg: float) -> None:
    """Record a calibrated mass in the profile YAML, keeping its comments and layout (ruamel round trip)."""
    from ruamel.yaml import YAML

    yaml = YAML(typ="rt")
    yaml.preserve_quotes = True
    with open(profile_path, encoding="utf-8") as fh:
        data = yaml.load(fh)
    objects = data.get("objects")
    if objects is None or object_name not in objects:
        raise FlickctlError(f"no object {object_name!r} in the catalog", file=str(profile_path), field="objects")
    objects[object_name]["mass"] = f"{mass_kg * 1e3:.1f} g"
    with open(profile_path, "w", encoding="utf-8") as fh:
        yaml.dump(data, fh)
