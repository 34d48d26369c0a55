"""The backend port: what the throw controller needs from a cell, once per control period.

The pybullet plant (:mod:`flickctl.sim.plant`) and the hardware drivers (:mod:`flickctl.hardware.adapter`) are two
adapters of this port; nothing above it knows which one it talks to. Angles are motor angles in the finger frame (see
:mod:`flickctl.domain.kinematics`).

:class:`Backend` is a template in python-can's style (``BusABC.recv`` calling ``_recv_internal``): the public
:meth:`Backend.send` clips a command to the limits, logs each clip and hands the clipped command to the adapter's
``_send_internal``, which returns what really went out. What a backend can see of the object after release
(``flight``) and of its loop's timing (``timing``) are part of the contract, ``None`` when it sees nothing.
"""

from __future__ import annotations

import abc
import logging
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Protocol

if TYPE_CHECKING:
    from .kinematics import FiveBarKinematics
    from .profile import Profile

logger = logging.getLogger(__name__)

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


@dataclass(frozen=True)
class ClipEvent:
    """One clipped command value: at ``t`` [s], ``what`` was asked ``requested`` and ``sent`` went out."""

    t: float
    what: str
    requested: float
    sent: float


class Flight(Protocol):
    """What a backend saw of the object after release (the plant's record, or the emulated cell's plant's)."""

    release_t: float | None
    landing_t: float | None
    landing_body: str | None
    landing_pos: tuple[float, float, float] | None
    samples: list[tuple[float, float, float, float]]  # (t, x, y, z) of the object's centre of mass


class Timing(Protocol):
    """A real-time backend's loop timing."""

    def summary(self) -> dict:
        """{periods, p50_ms, p99_ms, max_ms, missed}."""
        ...


class Backend(abc.ABC):
    """A cell the throw controller can drive. Use as a context manager; connect/disconnect are idempotent.

    An adapter implements connect/disconnect/connected/reset/step and ``_send_internal``; it has the ``profile``
    (the limits :meth:`send` clips to) and the finger's ``kin`` (motor angles <-> (α, δ))."""

    name: str = "backend"
    period: float = CONTROL_PERIOD
    #: paced by a real clock: the throw loop then runs with Python's garbage collector paused (a full collection of
    #: a throw's logs takes milliseconds, longer than a control period)
    realtime: bool = False
    #: what the backend sees of the object after release; None when it cannot see it (a real cell: the operator or
    #: a Tracker file says where it landed)
    flight: Flight | None = None
    #: the loop's timing (a real-time backend); None when the backend keeps none
    timing: Timing | None = None
    profile: Profile
    kin: FiveBarKinematics

    def __enter__(self) -> Backend:
        try:
            self.connect()
        except BaseException:
            # a connect that failed half-way: let the adapter close what it opened (disconnect is idempotent and
            # tolerates a backend that never connected); the connect's own error is the one raised
            try:
                self.disconnect()
            except Exception:  # noqa: BLE001 - logged; the connect's failure is what the caller needs
                logger.exception("%s: cleaning up after a failed connect failed", self.name)
            raise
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
        """Arrange a throw (place the object, move the finger to its start) and return the first reading. An
        adapter clears :attr:`clips` here."""

    def send(self, command: Command) -> Command:
        """Apply ``command`` for the coming period: clip the finger's setpoint to the profile's (α, δ) limits, the
        gains to :meth:`_gain_limits` and the arm's velocity to :meth:`_arm_velocity_limits`, log every clip in
        :attr:`clips`, and return what ``_send_internal`` really sent."""
        f = self.profile.finger
        alpha, delta = self.kin.config_from_motors(*command.setpoint)
        alpha_c = float(min(max(alpha, f.alpha_limits[0]), f.alpha_limits[1]))
        delta_c = float(min(max(delta, f.delta_limits[0]), f.delta_limits[1]))
        self._log_clip("alpha", alpha, alpha_c)
        self._log_clip("delta", delta, delta_c)
        sp = tuple(float(v) for v in self.kin.motors_from_config(alpha_c, delta_c))
        kp, kd = command.kp, command.kd
        gains = self._gain_limits()
        if gains is not None:
            (kp_lo, kp_hi), (kd_lo, kd_hi) = gains
            kp, kd = min(max(kp, kp_lo), kp_hi), min(max(kd, kd_lo), kd_hi)
            self._log_clip("kp", command.kp, kp)
            self._log_clip("kd", command.kd, kd)
        v_lo, v_hi = self._arm_velocity_limits()
        v = float(min(max(command.arm_velocity, v_lo), v_hi))
        self._log_clip("arm_velocity", command.arm_velocity, v)
        return self._send_internal(Command(v, sp, kp, kd))  # type: ignore[arg-type]

    @abc.abstractmethod
    def _send_internal(self, command: Command) -> Command:
        """Send a command already inside the limits; return what was really sent (e.g. a hold after a stop)."""

    def _gain_limits(self) -> tuple[tuple[float, float], tuple[float, float]] | None:
        """((kp_lo, kp_hi), (kd_lo, kd_hi)) the gains are clipped to; None: sent as given (the plant)."""
        return None

    def _arm_velocity_limits(self) -> tuple[float, float]:
        """(lowest, highest) arm velocity [m/s] to send now: the profile's arm.max_speed either way."""
        v = self.profile.arm.max_speed
        return -v, v

    @property
    def clips(self) -> list[ClipEvent]:
        """The clips of the current throw, in order."""
        if "_clips" not in self.__dict__:
            self._clips: list[ClipEvent] = []
        return self._clips

    @clips.setter
    def clips(self, value: list[ClipEvent]) -> None:
        self._clips = value

    def _clip_time(self) -> float:
        """The time [s] a clip is logged at: the throw's clock."""
        return 0.0

    def _log_clip(self, what: str, requested: float, sent: float) -> None:
        if abs(requested - sent) > 1e-12:
            self.clips.append(ClipEvent(self._clip_time(), what, float(requested), float(sent)))

    @abc.abstractmethod
    def step(self) -> CellState:
        """Advance one control period and return the new reading."""

    def object_in_flight(self) -> bool | None:
        """Whether the object is still in the air (None when the backend cannot tell, e.g. on hardware)."""
        return None

    def simulation(self) -> object | None:
        """The simulated plant behind this backend, for a camera to film (None on a real cell)."""
        return None

    def fidelity(self) -> str | None:
        """The fidelity of the simulated plant behind this backend (``reference`` or ``fast``), recorded in every
        result's provenance; None on a real cell."""
        return None

    def safe_stop(self, reason: str) -> None:  # noqa: B027 - a hook, not abstract: the plant has nothing to stop
        """Stop the arm and put the motors in a safe state."""
