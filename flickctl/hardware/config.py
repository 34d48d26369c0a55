"""Configuration of a real cell's hardware (hardware/cell.yaml): bus ids, motor calibration, limits, watchdog."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, PrivateAttr, model_validator

from ..domain.profile import validate_file
from ..domain.units import Angle, AngularSpeed, Damping, Frequency, Length, Stiffness, Time, Torque, within
from ..support.yamlfile import plain, read_yaml

DEFAULT_HARDWARE = Path("hardware") / "cell.yaml"

# plausibility bounds (SI), each with its reason; angles in a hardware file carry their unit ("0 deg")
#: a base-frame point or a TCP position within reach: the largest UR (UR20) reaches 1.75 m
_REACH = within("length", -2.0, 2.0, why="the arm's reach: the largest UR (UR20) reaches 1.75 m")


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class CanBus(_Model):
    interface: str = Field("socketcan", description="python-can interface name (socketcan on a cell).")
    channel: str = Field("can0", description="CAN channel.")
    bitrate: Annotated[int, Field(gt=0, le=1_000_000)] = Field(  # classic CAN (ODrive CAN Simple) tops out at 1 Mbit/s
        1_000_000, description="Bit rate [bit/s]; at most 1 Mbit/s (classic CAN, ODrive CAN Simple).")


class Motor(_Model):
    name: str = Field(description="Which motor (proximal = θ1, crank = θ2).")
    node_id: Annotated[int, Field(ge=0, le=62)] = Field(description="ODrive CAN node id.")
    direction: Literal[1, -1] = Field(1, description="+1 when encoder turns increase with the finger-frame angle.")
    offset: Annotated[Angle, within("angle", -2 * math.pi, 2 * math.pi, why="an encoder's zero lies within one turn "
                                    "of the finger frame's")] = Field(
        0.0, description="Finger-frame motor angle when the encoder reads 0 turns [rad]; with its unit ('0 deg').")

    def angle_from_turns(self, turns: float) -> float:
        return self.direction * turns * 2 * math.pi + self.offset

    def turns_from_angle(self, angle: float) -> float:
        return self.direction * (angle - self.offset) / (2 * math.pi)


class ArmConfig(_Model):
    kind: Literal["ur_rtde"] = Field("ur_rtde", description="Arm driver.")
    host: str = Field(description="Address of the arm controller.")
    frequency: Annotated[Frequency, Field(gt=0), within("frequency", hi=500.0, why="a UR e-Series' RTDE runs at up to "
                                                        "500 Hz (CB3: 125 Hz)")] = Field(
        500.0, description="RTDE control frequency [Hz].")
    watchdog_frequency: Annotated[Frequency, Field(gt=0)] = Field(
        125.0, description="RTDE watchdog: the arm stops itself when kicked less often than this [Hz] (125 Hz = 4 "
        "control periods, so a lost connection stops the arm within the 5-period budget).")
    x_axis: tuple[float, float, float] = Field((1.0, 0.0, 0.0), description="Base-frame direction of flick +x.")
    x_origin: tuple[Annotated[Length, _REACH], Annotated[Length, _REACH], Annotated[Length, _REACH]] = Field(
        (0.0, 0.0, 0.0), description="Base-frame point of flick x = 0.")

    @model_validator(mode="after")
    def _watchdog_below_control(self) -> ArmConfig:
        if self.watchdog_frequency > self.frequency:
            raise ValueError(f"watchdog_frequency {self.watchdog_frequency:g} Hz is above the control frequency "
                             f"{self.frequency:g} Hz: the watchdog would trip though kicked every period")
        if not math.isfinite(n := math.hypot(*self.x_axis)) or abs(n - 1.0) > 0.01:
            raise ValueError(f"x_axis {list(self.x_axis)} is not a unit vector (length {n:.3g})")
        return self


class SensorConfig(_Model):
    port: str = Field(description="Serial port (or pyserial URL) of the IR proximity sensor.")
    baudrate: Annotated[int, Field(gt=0)] = Field(115200, description="Baud rate.")
    stale_after: Annotated[Time, Field(gt=0), within(
        "time", hi=0.1, unit="ms", why="at 1.5 m/s the fingertip moves 15 cm in 0.1 s: an older reading says nothing "
        "of the object")] = Field(
        0.005, description="A reading older than this is stale [s].")


class Limits(_Model):
    motor_velocity: Annotated[AngularSpeed, Field(gt=0), within(
        "angular_speed", hi=1000.0, why="about 9500 rpm, past any gimbal-class finger motor; deg/s or rpm written as "
        "rad/s")] = Field(60.0, description="Motor velocity limit [rad/s].")
    torque: Annotated[Torque, Field(gt=0), within("torque", hi=10.0, why="a gimbal-class finger motor gives 0.1-1 "
                                                  "N·m")] = Field(0.6, description="Motor torque limit [N·m].")
    # as the profile's gains: 1000 N·m/rad saturates a 0.5 N·m motor at 0.03°, 10 N·m·s/rad at 0.05 rad/s
    kp_max: Annotated[Stiffness, Field(gt=0), within("stiffness", hi=1000.0, why="a 0.03° error would saturate a "
                                                     "0.5 N·m motor")] = Field(
        48.0, description="Largest P gain sent [N·m/rad].")
    kd_max: Annotated[Damping, Field(gt=0), within("damping", hi=10.0, why="a 0.05 rad/s motion would saturate a "
                                                   "0.5 N·m motor")] = Field(
        0.6, description="Largest D gain sent [N·m·s/rad].")
    tcp_x: tuple[Annotated[Length, _REACH], Annotated[Length, _REACH]] = Field(
        (-0.6, 0.6), description="TCP workspace along flick x [m].")

    @model_validator(mode="after")
    def _ordered(self) -> Limits:
        if self.tcp_x[0] >= self.tcp_x[1]:
            raise ValueError("tcp_x must be (min, max) with min < max")
        return self


class Watchdog(_Model):
    encoder_timeout_periods: Annotated[int, Field(ge=1, le=5)] = Field(3, description="Encoder silence -> stop.")
    sensor_stale_periods: Annotated[int, Field(ge=1, le=5)] = Field(3, description="Sensor silence -> stop.")
    arm_stale_periods: Annotated[int, Field(ge=1, le=5)] = Field(
        3, description="The arm controller's timestamp not advancing for this many periods -> stop (a frozen "
        "controller or a stalled link; ur_rtde itself keeps returning the last state).")
    odrive_timeout: Annotated[Time, Field(gt=0), within(
        "time", lo=0.004, hi=0.1, unit="ms", why="at least two 2 ms periods (a single late period must not idle the "
        "finger), at most 0.1 s (a finger left in closed loop by a dead host)")] = Field(
        0.02, description="ODrive watchdog (axis.config.watchdog_timeout, set on each drive with enable_watchdog): "
        "an axis that gets no frame for this long goes idle; every period's setpoint feeds it [s].")
    deadline_factor: Annotated[float, Field(gt=1)] = Field(1.5, description="Period/nominal counted as a miss.")
    max_missed_deadlines: Annotated[int, Field(ge=0)] = Field(5, description="Misses per throw before a stop.")


_CpuSet = Annotated[tuple[Annotated[int, Field(ge=0, le=4095)], ...], Field(min_length=1)]


class CpuAffinity(_Model):
    host: _CpuSet | None = Field(
        None, description="CPUs the host's control threads run on (the control loop, the arm's I/O thread, ur_rtde's "
        "receive threads; sched_setaffinity). On a cell: CPUs kept free of other work (isolcpus). None: any CPU.")
    world: _CpuSet | None = Field(
        None, description="Emulated cell only: CPUs of its world process (the pybullet plant, whose step needs up to a "
        "whole CPU); its drives process and the fake UR controller run on the host's CPUs. A real cell has no such "
        "process: ignored there. None: any CPU.")

    @model_validator(mode="after")
    def _apart(self) -> CpuAffinity:
        if self.host and self.world and set(self.host) & set(self.world):
            raise ValueError(f"host {list(self.host)} and world {list(self.world)} share CPU(s) "
                             f"{sorted(set(self.host) & set(self.world))}: the world's step would take them from the "
                             "host's loop (the reason to pin at all)")
        return self


class RealtimeConfig(_Model):
    policy: Literal["fifo", "none"] = Field(
        "none", description="fifo: the control loop under SCHED_FIFO at `priority`, the arm's I/O thread one "
        "above, ur_rtde's receive threads two above (flickctl/hardware/realtime.py); none: the OS's default "
        "scheduling. A cell opened from a hardware file asking fifo on a host that does not permit it is refused "
        "(set none to run on the OS's default).")
    priority: Annotated[int, Field(ge=1, le=98)] = Field(
        80, description="SCHED_FIFO priority of the loop (1-98: the I/O thread takes one more, ur_rtde's threads "
        "two more; 99 is left to the kernel's own threads).")
    spin: Annotated[Time, Field(ge=0), within(
        "time", hi=0.001, unit="ms", why="half a 2 ms period: a longer spin costs a real-time thread's CPU for "
        "nothing, since the next package is due one period after the last")] = Field(
        0.0, description="The end of each wait for the controller's next package busy-polled instead of slept [s].")
    cpus: CpuAffinity = Field(default_factory=CpuAffinity, description="Which CPUs run what (sched_setaffinity).")
    keep_awake: bool = Field(
        False, description="Keep the CPUs of `cpus` from going idle between two periods: a poller at the lowest "
        "priority (SCHED_IDLE) on each, which takes only the time nothing else wants. On a virtual machine an idle "
        "CPU halts (an exit to the hypervisor) and comes back slow: a 2 ms cycle's work took 1.5-1.8 x as long after "
        "a halt (/work/notes/s8/rt20-figures.md). On a cell's own hardware the same as the kernel's idle=poll on "
        "those CPUs, for their C-states.")


class HardwareConfig(_Model):
    can: CanBus = Field(default_factory=CanBus, description="The finger motors' CAN bus.")
    motors: tuple[Motor, Motor] = Field(description="Motor 1 (θ1, proximal) and motor 2 (θ2, crank).")
    torque_constant: Annotated[float, Field(gt=0), within(
        "dimensionless", hi=1.0, why="Kt = 8.27 / KV: 1 N·m/A is a KV 8 motor, none of which an ODrive drives as a "
        "finger")] = Field(0.04, description="Motor torque constant [N·m/A].")
    arm: ArmConfig = Field(description="The arm.")
    sensor: SensorConfig = Field(description="The IR proximity sensor.")
    limits: Limits = Field(default_factory=Limits, description="Limits enforced at the port.")
    watchdog: Watchdog = Field(default_factory=Watchdog, description="Faults that stop the cell.")
    realtime: RealtimeConfig = Field(default_factory=RealtimeConfig, description="The host's scheduling of the "
                                     "control threads.")
    _source: str | None = PrivateAttr(default=None)  # the file it was read from (load_hardware), for error messages

    @property
    def source(self) -> str | None:
        """The hardware file this was read from (None: built in code)."""
        return self._source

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
    hw = validate_file(HardwareConfig, plain(data), str(p))
    hw._source = str(p)
    return hw
