"""Configuration of a real cell's hardware (hardware/cell.yaml): bus ids, motor calibration, limits, watchdog."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from ..profile import _plain, format_validation_error, read_yaml
from ..units import Angle, AngularSpeed, Damping, Frequency, Length, Stiffness, Time, Torque

DEFAULT_HARDWARE = Path("hardware") / "cell.yaml"


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class CanBus(_Model):
    interface: str = Field("socketcan", description="python-can interface name (socketcan on a cell).")
    channel: str = Field("can0", description="CAN channel.")
    bitrate: Annotated[int, Field(gt=0)] = Field(1_000_000, description="Bit rate [bit/s].")


class Motor(_Model):
    name: str = Field(description="Which motor (proximal = θ1, crank = θ2).")
    node_id: Annotated[int, Field(ge=0, le=62)] = Field(description="ODrive CAN node id.")
    direction: Literal[1, -1] = Field(1, description="+1 when encoder turns increase with the finger-frame angle.")
    offset: Angle = Field(0.0, description="Finger-frame motor angle when the encoder reads 0 turns [rad].")

    def angle_from_turns(self, turns: float) -> float:
        return self.direction * turns * 2 * math.pi + self.offset

    def turns_from_angle(self, angle: float) -> float:
        return self.direction * (angle - self.offset) / (2 * math.pi)


class ArmConfig(_Model):
    kind: Literal["ur_rtde"] = Field("ur_rtde", description="Arm driver.")
    host: str = Field(description="Address of the arm controller.")
    frequency: Frequency = Field(500.0, description="RTDE control frequency [Hz].")
    watchdog_frequency: Annotated[Frequency, Field(gt=0)] = Field(
        125.0, description="RTDE watchdog: the arm stops itself when kicked less often than this [Hz] (125 Hz = 4 "
        "control periods, so a lost connection stops the arm within the 5-period budget).")
    x_axis: tuple[float, float, float] = Field((1.0, 0.0, 0.0), description="Base-frame direction of flick +x.")
    x_origin: tuple[Length, Length, Length] = Field((0.0, 0.0, 0.0), description="Base-frame point of flick x = 0.")


class SensorConfig(_Model):
    port: str = Field(description="Serial port (or pyserial URL) of the IR proximity sensor.")
    baudrate: Annotated[int, Field(gt=0)] = Field(115200, description="Baud rate.")
    stale_after: Time = Field(0.005, description="A reading older than this is stale [s].")


class Limits(_Model):
    motor_velocity: Annotated[AngularSpeed, Field(gt=0)] = Field(60.0, description="Motor velocity limit [rad/s].")
    torque: Annotated[Torque, Field(gt=0)] = Field(0.6, description="Motor torque limit [N·m].")
    kp_max: Annotated[Stiffness, Field(gt=0)] = Field(48.0, description="Largest P gain sent [N·m/rad].")
    kd_max: Annotated[Damping, Field(gt=0)] = Field(0.6, description="Largest D gain sent [N·m·s/rad].")
    tcp_x: tuple[Length, Length] = Field((-0.6, 0.6), description="TCP workspace along flick x [m].")

    @model_validator(mode="after")
    def _ordered(self) -> Limits:
        if self.tcp_x[0] >= self.tcp_x[1]:
            raise ValueError("tcp_x must be (min, max) with min < max")
        return self


class Watchdog(_Model):
    encoder_timeout_periods: Annotated[int, Field(ge=1, le=5)] = Field(3, description="Encoder silence -> stop.")
    sensor_stale_periods: Annotated[int, Field(ge=1, le=5)] = Field(3, description="Sensor silence -> stop.")
    deadline_factor: Annotated[float, Field(gt=1)] = Field(1.5, description="Period/nominal counted as a miss.")
    max_missed_deadlines: Annotated[int, Field(ge=0)] = Field(5, description="Misses per throw before a stop.")


class HardwareConfig(_Model):
    can: CanBus = Field(default_factory=CanBus, description="The finger motors' CAN bus.")
    motors: tuple[Motor, Motor] = Field(description="Motor 1 (θ1, proximal) and motor 2 (θ2, crank).")
    torque_constant: Annotated[float, Field(gt=0)] = Field(0.04, description="Motor torque constant [N·m/A].")
    arm: ArmConfig = Field(description="The arm.")
    sensor: SensorConfig = Field(description="The IR proximity sensor.")
    limits: Limits = Field(default_factory=Limits, description="Limits enforced at the port.")
    watchdog: Watchdog = Field(default_factory=Watchdog, description="Faults that stop the cell.")

    @model_validator(mode="after")
    def _distinct_nodes(self) -> HardwareConfig:
        if self.motors[0].node_id == self.motors[1].node_id:
            raise ValueError("the two motors need different CAN node ids")
        return self


def load_hardware(path: str | Path | None = None) -> HardwareConfig:
    p = Path(path) if path is not None else DEFAULT_HARDWARE
    data = read_yaml(p)
    if not isinstance(data, dict):
        from ..errors import ProfileError

        raise ProfileError("a hardware file must be a YAML mapping", file=str(p))
    try:
        return HardwareConfig.model_validate(_plain(data))
    except ValidationError as e:
        raise format_validation_error(e, str(p)) from None
