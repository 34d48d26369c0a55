"""The backend port: what the throw controller needs from a cell, once per control period.

The pybullet plant (:mod:`flickctl.sim.plant`) and the hardware drivers are two adapters of this port; nothing above
it knows which one it talks to. Angles are motor angles in the finger frame (see :mod:`flickctl.domain.kinematics`).
"""

from __future__ import annotations

import abc
from dataclasses import dataclass, field

CONTROL_RATE_HZ = 500.0
CONTROL_PERIOD = 1.0 / CONTROL_RATE_HZ


@dataclass(frozen=True)
class CellState:
    """One control period's readings."""

    t: float  # time since the throw started [s]
    tcp_x: float  # TCP position along x in the flick frame [m]
    tcp_v: float  # TCP velocity along x [m/s]
    motor_pos: tuple[float, float]  # θ1, θ2 [rad]
    motor_vel: tuple[float, float]  # [rad/s]
    motor_torque: tuple[float, float]  # torque estimates [N·m]
    proximity: float | None  # IR distance [m] inside the sensor's window, else None


@dataclass(frozen=True)
class Command:
    """One control period's commands: arm velocity and a PD setpoint per motor with its gains."""

    arm_velocity: float  # [m/s] along x
    setpoint: tuple[float, float]  # θ1, θ2 [rad]
    kp: float  # [N·m/rad]
    kd: float  # [N·m·s/rad]


@dataclass(frozen=True)
class ThrowSetup:
    """What a backend must arrange before a throw: the object and the finger's start."""

    object_name: str
    start_motor_pos: tuple[float, float]
    tcp_height: float  # TCP above the table that puts the blade's edge on the table at the start [m]
    tcp_x0: float  # TCP x in the flick frame at the start [m]
    object_x0: float  # object's centre x in the flick frame at the start [m]
    tcp_v0: float = 0.0  # TCP speed along x at the start (the approach is already under way) [m/s]
    seed: int = 0
    extras: dict = field(default_factory=dict)


class SafetyStop(Exception):
    """A backend stopped the cell (watchdog, fault, interrupt): the arm is braking and the motors are safe."""

    def __init__(self, reason: str, t: float | None = None):
        self.reason = reason
        self.t = t
        super().__init__(reason)


class Backend(abc.ABC):
    """A cell the throw controller can drive. Use as a context manager; connect/disconnect are idempotent."""

    name: str = "backend"
    period: float = CONTROL_PERIOD
    #: paced by a real clock: the throw loop then runs with Python's garbage collector paused (a full collection of
    #: a throw's logs takes milliseconds, longer than a control period)
    realtime: bool = False

    def __enter__(self) -> Backend:
        self.connect()
        return self

    def __exit__(self, *exc) -> None:
        self.disconnect()

    @abc.abstractmethod
    def connect(self) -> None: ...

    @abc.abstractmethod
    def disconnect(self) -> None: ...

    @property
    @abc.abstractmethod
    def connected(self) -> bool: ...

    @abc.abstractmethod
    def reset(self, setup: ThrowSetup) -> CellState:
        """Arrange a throw (place the object, move the finger to its start) and return the first reading."""

    @abc.abstractmethod
    def send(self, command: Command) -> Command:
        """Apply ``command`` for the coming period; return what was really sent after clipping to the limits."""

    @abc.abstractmethod
    def step(self) -> CellState:
        """Advance one control period and return the new reading."""

    def object_in_flight(self) -> bool | None:
        """Whether the object is still in the air (None when the backend cannot tell, e.g. on hardware)."""
        return None

    def safe_stop(self, reason: str) -> None:  # noqa: B027 - a hook, not abstract: the plant has nothing to stop
        """Stop the arm and put the motors in a safe state."""
