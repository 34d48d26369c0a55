"""The finger's two ODrive axes over CAN Simple (python-can bus; SocketCAN on a cell, ``virtual`` in the emulator).

The host side only: configuration (controller mode, limits, gains), the per-period setpoint, and the telemetry the
ODrives send cyclically (Get_Encoder_Estimates, Get_Torques, Heartbeat). Frames are built by
:mod:`flickctl.hardware.odrive_can`; this module owns the bus traffic and the motor calibration (turns <-> the
finger-frame motor angles of :mod:`flickctl.domain.kinematics`).
"""

from __future__ import annotations

import functools
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

from ..errors import BackendError
from . import odrive_can as oc
from .config import HardwareConfig, Motor


@dataclass
class AxisTelemetry:
    """The newest telemetry of one axis, with the period counter at which each part arrived."""

    pos_rad: float | None = None
    vel_rad_s: float | None = None
    torque_nm: float | None = None
    torque_target_nm: float | None = None
    axis_error: int = 0
    axis_state: int | None = None
    encoder_period: int | None = None
    heartbeat_period: int | None = None


SENT_LOG_FRAMES = 4096
"""How many of the newest sent frames :attr:`FingerMotors.sent` keeps (about 4 s of a throw)."""

_ENCODER, _TORQUES, _HEARTBEAT = 0, 1, 2
"""The telemetry :meth:`FingerMotors.poll` unpacks itself (see there)."""
_TELEMETRY_DLC = 8
"""Get_Encoder_Estimates, Get_Torques and Heartbeat all carry 8 bytes (odrive_can.LAYOUTS)."""


def can_errors() -> tuple[type[Exception], ...]:
    """python-can's error family (``can.CanError``: CanOperationError, CanInitializationError, ...), if installed
    (the hardware extra is optional: imported here)."""
    try:
        import can
    except ImportError:
        return ()
    return (can.CanError,)


def _bus_errors() -> tuple[type[Exception], ...]:
    """What a send or a receive on the bus raises: python-can's errors, and OSError for a dead interface."""
    return (*can_errors(), OSError)


@functools.cache
def _message_type():
    """python-can's Message class (the hardware extra is optional: imported when a frame is first sent)."""
    import can

    return can.Message


class FingerMotors:
    """Two ODrive axes driven in position control with passthrough input and a per-period PD setpoint."""

    def __init__(self, bus, hw: HardwareConfig, clock: Callable[[], float] = time.monotonic):
        self.bus = bus
        self.hw = hw
        self.motors: tuple[Motor, Motor] = hw.motors
        self.clock = clock
        self.telemetry = {m.node_id: AxisTelemetry() for m in self.motors}
        self.period = 0
        self._gains: tuple[float, float] | None = None
        # the newest frames this driver put on the bus, for logs and tests (about 1,000 a second: bounded)
        self.sent: deque[tuple[int, bytes]] = deque(maxlen=SENT_LOG_FRAMES)
        self.decode_errors = 0
        self.flushed = 0
        # the per-period frames' ids worked out once (poll, set_setpoint): the cyclic telemetry of our two axes by
        # arbitration id -> (kind, node id, motor), and each axis's Set_Input_Pos id
        self._telemetry_ids = {oc.arbitration_id(m.node_id, cmd): (kind, m.node_id, m) for m in self.motors
                               for kind, cmd in ((_ENCODER, oc.CmdId.Get_Encoder_Estimates),
                                                 (_TORQUES, oc.CmdId.Get_Torques), (_HEARTBEAT, oc.CmdId.Heartbeat))}
        self._input_pos_ids = tuple(oc.arbitration_id(m.node_id, oc.CmdId.Set_Input_Pos) for m in self.motors)

    # -- bus -----------------------------------------------------------------------------------------------------
    def _send(self, frame: tuple[int, bytes], remote: bool = False) -> None:
        arb, data = frame
        msg = _message_type()(arbitration_id=arb, data=data, is_extended_id=False, is_remote_frame=remote,
                              dlc=8 if remote else len(data))
        try:
            self.bus.send(msg)
        # CanOperationError: "Transmit buffer full", no ACK, bus off; OSError: a dead interface
        except _bus_errors() as e:
            node, cmd = oc.split_arbitration_id(arb)
            raise BackendError(f"CAN send to node {node} (command 0x{cmd:02X}) failed: {type(e).__name__}: {e}",
                               field="can") from e
        self.sent.append(frame)

    def _recv(self):
        try:
            return self.bus.recv(timeout=0.0)
        except _bus_errors() as e:
            raise BackendError(f"CAN receive failed: {type(e).__name__}: {e}", field="can") from e

    def flush(self) -> int:
        """Drop every frame waiting on the bus (at connect and before a throw: frames queued while nobody read them,
        e.g. during the arm's move to the start, are old, and would be read as fresh); returns how many."""
        n = 0
        while self._recv() is not None:
            n += 1
        self.flushed += n
        return n

    def poll(self) -> int:
        """Read every frame waiting on the bus (never blocks); returns how many telemetry frames were used.

        The cyclic telemetry of our two axes (Get_Encoder_Estimates, Get_Torques, Heartbeat: six frames a period)
        is unpacked here with odrive_can's layouts (``FLOAT_PAIR``, ``HEARTBEAT``: the same values as
        ``odrive_can.decode``, tests/test_rt24.py), every other frame through ``odrive_can.decode``. Why: this runs
        in every control period, and the message objects, the enum lookups and the checks of the general decoder
        were 3-4 us a frame of the loop's CPU on this machine (/work/notes/s12/rt24-figures.md)."""
        used = 0
        fast = self._telemetry_ids
        while True:
            msg = self._recv()
            if msg is None:
                return used
            if msg.is_remote_frame or msg.is_extended_id:
                continue
            known = fast.get(msg.arbitration_id)
            if known is not None:
                kind, node, motor = known
                data = msg.data
                if len(data) != _TELEMETRY_DLC:
                    self.decode_errors += 1  # odrive_can.decode refuses a payload of the wrong length
                    continue
                axis = self.telemetry[node]
                if kind == _ENCODER:
                    pos, vel = oc.FLOAT_PAIR.unpack(data)
                    axis.pos_rad = motor.angle_from_turns(pos)
                    axis.vel_rad_s = motor.direction * oc.turns_to_rad(vel)
                    axis.encoder_period = self.period
                elif kind == _TORQUES:
                    target, estimate = oc.FLOAT_PAIR.unpack(data)
                    axis.torque_nm = motor.direction * estimate
                    axis.torque_target_nm = motor.direction * target
                else:
                    error, state, _, _ = oc.HEARTBEAT.unpack(data)
                    axis.axis_error = error
                    axis.axis_state = state
                    axis.heartbeat_period = self.period
                used += 1
                continue
            # any other frame of our axes (replies, errors): decoded only to count the malformed ones; the cyclic
            # telemetry the controller reads is all in the table above
            node, _ = oc.split_arbitration_id(msg.arbitration_id)
            if node not in self.telemetry:
                continue
            try:
                oc.decode(msg.arbitration_id, bytes(msg.data))
            except ValueError:
                self.decode_errors += 1

    def reset_telemetry(self) -> None:
        """Forget every reading (a new throw's pose must come from a fresh encoder frame)."""
        self.telemetry = {m.node_id: AxisTelemetry() for m in self.motors}

    def rebase_periods(self, offset: int) -> None:
        """Shift the period stamps of the readings by ``-offset`` (a new period count starts at 0 now)."""
        for tel in self.telemetry.values():
            if tel.encoder_period is not None:
                tel.encoder_period -= offset
            if tel.heartbeat_period is not None:
                tel.heartbeat_period -= offset

    # -- commands ------------------------------------------------------------------------------------------------
    def configure(self) -> None:
        """Position control with passthrough input, the velocity and current limits, errors cleared."""
        lim = self.hw.limits
        self.flush()
        for m in self.motors:
            self._send(oc.clear_errors(m.node_id))
            self._send(oc.set_controller_mode(m.node_id, oc.ControlMode.POSITION_CONTROL, oc.InputMode.PASSTHROUGH))
            self._send(oc.set_limits(m.node_id, oc.rad_to_turns(lim.motor_velocity),
                                     lim.torque / self.hw.torque_constant))

    def clear_errors(self, node_id: int) -> None:
        """Clear_Errors on one axis (a latched error: the drive refuses closed loop until it is cleared)."""
        self._send(oc.clear_errors(node_id))

    def enable(self) -> None:
        for m in self.motors:
            self._send(oc.set_axis_state(m.node_id, oc.AxisState.CLOSED_LOOP_CONTROL))

    def idle(self) -> None:
        """The safe state: both axes idle (no torque)."""
        for m in self.motors:
            self._send(oc.set_axis_state(m.node_id, oc.AxisState.IDLE))

    def estop(self) -> None:
        """ODrive's Estop on both axes: disarmed at once, ESTOP_REQUESTED latched until Clear_Errors
        (:meth:`configure`). The watchdog's stop sends it (``HardwareBackend._trip``)."""
        for m in self.motors:
            self._send(oc.estop(m.node_id))

    def set_gains(self, kp: float, kd: float) -> None:
        """Send the PD gains as ODrive pos_gain / vel_gain, only when they change."""
        if self._gains == (kp, kd):
            return
        pos_gain, vel_gain = oc.odrive_gains_from_pd(kp, kd)
        for m in self.motors:
            self._send(oc.set_pos_gain(m.node_id, pos_gain))
            self._send(oc.set_vel_gains(m.node_id, vel_gain, 0.0))
        self._gains = (kp, kd)

    def set_setpoint(self, angles: tuple[float, float]) -> None:
        """Set_Input_Pos to both axes, no feed-forward: the bytes of ``odrive_can.set_input_pos(node, turns, 0.0,
        0.0)`` (tests/test_rt24.py), packed here by its packer: every period, and the general encoder's message
        object and checks cost the loop about 3 us a frame (see :meth:`poll`)."""
        for arb, m, a in zip(self._input_pos_ids, self.motors, angles, strict=True):
            self._send((arb, oc.pack_input_pos(oc.finite("input_pos_turns", m.turns_from_angle(a)), 0, 0)))
