"""Seeded noise of the simulated cell; the model and its default magnitudes are documented in simulation/README.md.

One ``NoiseSample`` is drawn per trial from ``numpy.random.default_rng(seed)``: the same seed gives the same sample,
and the plant's per-step noise (torque, sensor) comes from a generator seeded by the same seed, so a trial is
bit-identical for a seed.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from ..domain.units import Angle


class NoiseSpec(BaseModel):
    """Standard deviations (SI) of the cell's variations; all zero is the nominal plant."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    object_dx: float = Field(0.002, ge=0, description="Object placement along x [m] (std).")
    object_dy: float = Field(0.002, ge=0, description="Object placement along y [m] (std).")
    object_yaw: Annotated[Angle, Field(ge=0)] = Field(0.05, description="Object yaw [rad] (std); in a file with its "
                                                      "unit ('3 deg').")
    table_friction_rel: float = Field(0.05, ge=0, description="Relative spread of the table friction (std).")
    finger_friction_rel: float = Field(0.05, ge=0, description="Relative spread of the finger friction (std).")
    torque_noise: float = Field(0.005, ge=0, description="Motor torque noise per control period [N·m] (std).")
    sensor_noise: float = Field(0.0003, ge=0, description="IR distance noise [m] (std).")
    sensor_latency_periods: int = Field(1, ge=0, description="IR sensor latency in control periods.")
    arm_speed_rel: float = Field(0.005, ge=0, description="Relative arm speed tracking error (std).")
    mass_rel: float = Field(0.01, ge=0, description="Relative mass tolerance of the object (std).")
    random_spin: bool = Field(True, description="Discs are put down turned at random about their axis (uniform "
                                                 "0-360 deg): an off-centre mass (nut27's nut) points anywhere.")


@dataclass(frozen=True)
class NoiseSample:
    object_dx: float = 0.0
    object_dy: float = 0.0
    object_yaw: float = 0.0
    table_friction_scale: float = 1.0
    finger_friction_scale: float = 1.0
    torque_noise_std: float = 0.0
    sensor_noise_std: float = 0.0
    sensor_latency_periods: int = 0
    arm_speed_scale: float = 1.0
    mass_scale: float = 1.0
    object_spin: float = 0.0  # the object's turn about its own axis as put down [rad] (moves an off-centre COM)

    def sensor_noise(self, rng: np.random.Generator) -> float:
        return float(rng.normal(0.0, self.sensor_noise_std)) if self.sensor_noise_std else 0.0


class NoiseModel:
    def __init__(self, spec: NoiseSpec | None):
        self.spec = spec

    @classmethod
    def none(cls) -> NoiseModel:
        return cls(None)

    @classmethod
    def default(cls) -> NoiseModel:
        return cls(NoiseSpec())

    @classmethod
    def from_file(cls, path: str | Path) -> NoiseModel:
        from ..domain.profile import validate_file
        from ..support.yamlfile import plain, read_yaml

        return cls(validate_file(NoiseSpec, plain(read_yaml(Path(path)) or {}), str(path)))

    def sample(self, seed: int) -> NoiseSample:
        s = self.spec
        if s is None:
            return NoiseSample()
        rng = np.random.default_rng([seed, 1])
        clip = lambda x: float(np.clip(x, -3, 3))  # noqa: E731  truncate at 3 sigma
        return NoiseSample(
            object_dx=s.object_dx * clip(rng.standard_normal()),
            object_dy=s.object_dy * clip(rng.standard_normal()),
            object_yaw=s.object_yaw * clip(rng.standard_normal()),
            table_friction_scale=1.0 + s.table_friction_rel * clip(rng.standard_normal()),
            finger_friction_scale=1.0 + s.finger_friction_rel * clip(rng.standard_normal()),
            torque_noise_std=s.torque_noise,
            sensor_noise_std=s.sensor_noise,
            sensor_latency_periods=s.sensor_latency_periods,
            arm_speed_scale=1.0 + s.arm_speed_rel * clip(rng.standard_normal()),
            mass_scale=1.0 + s.mass_rel * clip(rng.standard_normal()),
            # its own stream, so that adding it left every other draw of a seed as it was
            object_spin=float(np.random.default_rng([seed, 3]).uniform(0.0, 2 * np.pi)) if s.random_spin else 0.0,
        )
