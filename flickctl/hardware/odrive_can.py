"""ODrive "CAN Simple" protocol, firmware 0.6: pure encode/decode of frames (stdlib ``struct`` only).

No bus access here and no python-can import: encoders return ``(arbitration_id, data)`` and decoders take the same
pair, so the caller (a python-can backend, a simulator, a log replayer) owns the transport.

Framing (ODrive CAN protocol docs, fw 0.6, and the 0.5.6 DBC agree):

* standard 11-bit identifiers, ``arbitration_id = node_id << 5 | cmd_id``; node id 0..63 (6 bits), command 0..31
  (5 bits). From 0.6.9 node id 0x3F is also the broadcast / unaddressed id.
* every value little-endian (Intel); floats are IEEE-754 float32.
* ``Get_*`` messages (ODrive -> host) are sent cyclically if configured, or on request: the host sends a *remote*
  frame (RTR bit set, no payload) with the same id and the ODrive answers with the data frame. See :func:`request`.

Command ids used here (firmware 0.6; sources: the official ODrive 0.6 CAN protocol page's message table, ODrive's
generated ``can_simple_messages.hpp`` for 0.6 and the 0.6.10 DBC signal tables):

====  =========================  =========  ===================================================================
id    name                       direction  payload (byte offset: type)
====  =========================  =========  ===================================================================
0x00  Get_Version                O -> H     8 x u8 (protocol, hw major/minor/variant, fw major/minor/rev/unrel.)
0x01  Heartbeat                  O -> H     0: u32 Axis_Error, 4: u8 Axis_State, 5: u8 Procedure_Result,
                                            6 bit 0: Trajectory_Done_Flag
0x02  Estop                      H -> O     (none, DLC 0)
0x03  Get_Error                  O -> H     0: u32 Active_Errors, 4: u32 Disarm_Reason
0x04  RxSdo                      H -> O     0: u8 opcode, 1: u16 endpoint id, 3: u8 reserved, 4: value
0x05  TxSdo                      O -> H     0: u8 reserved, 1: u16 endpoint id, 3: u8 reserved, 4: value
0x06  Address                    both       0: u8 Node_ID, 1: 48-bit Serial_Number
0x07  Set_Axis_State             H -> O     0: u32 Axis_Requested_State
0x09  Get_Encoder_Estimates      O -> H     0: f32 Pos_Estimate [turn], 4: f32 Vel_Estimate [turn/s]
0x0B  Set_Controller_Mode        H -> O     0: u32 Control_Mode, 4: u32 Input_Mode
0x0C  Set_Input_Pos              H -> O     0: f32 Input_Pos [turn], 4: i16 Vel_FF x0.001 [turn/s],
                                            6: i16 Torque_FF x0.001 [Nm]
0x0D  Set_Input_Vel              H -> O     0: f32 Input_Vel [turn/s], 4: f32 Input_Torque_FF [Nm]
0x0E  Set_Input_Torque           H -> O     0: f32 Input_Torque [Nm]
0x0F  Set_Limits                 H -> O     0: f32 Velocity_Limit [turn/s], 4: f32 Current_Limit [A]
0x11  Set_Traj_Vel_Limit         H -> O     0: f32 [turn/s]
0x12  Set_Traj_Accel_Limits      H -> O     0: f32 accel, 4: f32 decel [turn/s^2]
0x13  Set_Traj_Inertia           H -> O     0: f32 [Nm/(turn/s^2)]
0x14  Get_Iq                     O -> H     0: f32 Iq_Setpoint [A], 4: f32 Iq_Measured [A]
0x15  Get_Temperature            O -> H     0: f32 FET [degC], 4: f32 motor [degC]
0x16  Reboot                     H -> O     0: u8 Action (DLC 1)
0x17  Get_Bus_Voltage_Current    O -> H     0: f32 Bus_Voltage [V], 4: f32 Bus_Current [A]
0x18  Clear_Errors               H -> O     0: u8 Identify (DLC 1)
0x19  Set_Absolute_Position      H -> O     0: f32 Position [turn]
0x1A  Set_Pos_Gain               H -> O     0: f32 Pos_Gain [(turn/s)/turn]
0x1B  Set_Vel_Gains              H -> O     0: f32 Vel_Gain [Nm/(turn/s)], 4: f32 Vel_Integrator_Gain [Nm/turn]
0x1C  Get_Torques                O -> H     0: f32 Torque_Target [Nm], 4: f32 Torque_Estimate [Nm]
0x1D  Get_Powers                 O -> H     0: f32 Electrical_Power [W], 4: f32 Mechanical_Power [W]
0x1F  Enter_DFU_Mode             H -> O     (none, DLC 0)
====  =========================  =========  ===================================================================

Where firmware 0.6 differs from the 0.5.6 DBC (``shared/data/odrive/odrive-cansimple.dbc``) we follow 0.6:

* 0x03..0x06: 0.5.6 has Get_Motor_Error / Get_Encoder_Error / Get_Sensorless_Error / Set_Axis_Node_ID; 0.6 has
  Get_Error / RxSdo / TxSdo / Address (the node id is set by Address, or over RxSdo).
* 0x0A Get_Encoder_Count and 0x10 Start_Anticogging exist only in 0.5.6 (0.6 calibrates anticogging through
  ``AxisState.ANTICOGGING_CALIBRATION``); 0x15 Get_Sensorless_Estimates -> Get_Temperature; 0x19 Set_Linear_Count
  (i32 counts) -> Set_Absolute_Position (f32 turns); 0x1C Get_ADC_Voltage -> Get_Torques; 0x1D Get_Controller_Error
  -> Get_Powers. 0x00 Get_Version, 0x02 Estop and 0x1F Enter_DFU_Mode are not in the 0.5.6 DBC.
* Heartbeat: 0.5.6 puts Motor/Encoder/Controller error flags at bits 40/48/56 and Trajectory_Done_Flag at bit 63;
  0.6 puts Procedure_Result (u8) at bit 40 and Trajectory_Done_Flag at bit 48. Axis_Error bit meanings differ too
  (0.5.6 ESTOP_REQUESTED = 0x4000, 0.6 = 0x02000000; see :class:`ODriveError`).
* Reboot and Clear_Errors: DLC 0 in 0.5.6; DLC 1 in 0.6 (Action and Identify bytes, added in 0.6.9).
Those 0.5.6-only ids are listed in :data:`CMD_IDS_FW_0_5_6_ONLY`, not in :class:`CmdId`.

Units: ODrive works in turns (the DBC spells them "rev"); our code works in radians, see :func:`rad_to_turns`.
"""

from __future__ import annotations

import abc
import math
import struct
from dataclasses import dataclass
from enum import IntEnum, IntFlag
from typing import Any, ClassVar

Frame = tuple[int, bytes]
"""``(arbitration_id, data)`` of one standard-id CAN frame."""

Payload = bytes | bytearray | memoryview

MAX_NODE_ID = 0x3F
MAX_CMD_ID = 0x1F
BROADCAST_NODE_ID = 0x3F  # fw >= 0.6.9
MAX_ARBITRATION_ID = 0x7FF

TAU = 2.0 * math.pi

# Set_Input_Pos feed-forward scaling, counts per unit. The 0.6 DBC marks the 0.001 factors as "(default)": the
# device divides by <axis>.config.can.input_vel_scale / input_torque_scale, both 1000 unless reconfigured.
DEFAULT_INPUT_VEL_SCALE = 1000.0  # counts per turn/s  (factor 0.001 turn/s per count)
DEFAULT_INPUT_TORQUE_SCALE = 1000.0  # counts per Nm  (factor 0.001 Nm per count)

_INT16_MIN, _INT16_MAX = -0x8000, 0x7FFF
_UINT32_MAX = 0xFFFF_FFFF


class CmdId(IntEnum):
    """CAN Simple command ids, firmware 0.6. Member names are spelled as in ODrive's docs and DBC."""

    Get_Version = 0x00
    Heartbeat = 0x01
    Estop = 0x02
    Get_Error = 0x03
    RxSdo = 0x04
    TxSdo = 0x05
    Address = 0x06
    Set_Axis_State = 0x07
    Get_Encoder_Estimates = 0x09
    Set_Controller_Mode = 0x0B
    Set_Input_Pos = 0x0C
    Set_Input_Vel = 0x0D
    Set_Input_Torque = 0x0E
    Set_Limits = 0x0F
    Set_Traj_Vel_Limit = 0x11
    Set_Traj_Accel_Limits = 0x12
    Set_Traj_Inertia = 0x13
    Get_Iq = 0x14
    Get_Temperature = 0x15
    Reboot = 0x16
    Get_Bus_Voltage_Current = 0x17
    Clear_Errors = 0x18
    Set_Absolute_Position = 0x19
    Set_Pos_Gain = 0x1A
    Set_Vel_Gains = 0x1B
    Get_Torques = 0x1C
    Get_Powers = 0x1D
    Enter_DFU_Mode = 0x1F


CMD_IDS_FW_0_5_6_ONLY: dict[str, int] = {
    # 0.5.6 DBC messages whose id is gone or means something else in 0.6 (never sent by this module).
    "Get_Motor_Error": 0x03,  # 0.6: Get_Error
    "Get_Encoder_Error": 0x04,  # 0.6: RxSdo
    "Get_Sensorless_Error": 0x05,  # 0.6: TxSdo
    "Set_Axis_Node_ID": 0x06,  # 0.6: Address
    "Get_Encoder_Count": 0x0A,  # 0.6: unused
    "Start_Anticogging": 0x10,  # 0.6: unused (AxisState.ANTICOGGING_CALIBRATION instead)
    "Get_Sensorless_Estimates": 0x15,  # 0.6: Get_Temperature
    "Set_Linear_Count": 0x19,  # 0.6: Set_Absolute_Position
    "Get_ADC_Voltage": 0x1C,  # 0.6: Get_Torques
    "Get_Controller_Error": 0x1D,  # 0.6: Get_Powers
}


class AxisState(IntEnum):
    """``ODrive.Axis.AxisState`` (fw 0.6)."""

    UNDEFINED = 0
    IDLE = 1
    STARTUP_SEQUENCE = 2
    FULL_CALIBRATION_SEQUENCE = 3
    MOTOR_CALIBRATION = 4
    SENSORLESS_CONTROL = 5  # listed in the 0.6.10 DBC value table; not in ODrive's generated 0.6 enum header
    ENCODER_INDEX_SEARCH = 6
    ENCODER_OFFSET_CALIBRATION = 7
    CLOSED_LOOP_CONTROL = 8
    LOCKIN_SPIN = 9
    ENCODER_DIR_FIND = 10
    HOMING = 11
    ENCODER_HALL_POLARITY_CALIBRATION = 12
    ENCODER_HALL_PHASE_CALIBRATION = 13
    ANTICOGGING_CALIBRATION = 14  # 0.6 only


class ControlMode(IntEnum):
    """``ODrive.Controller.ControlMode``; the ``*_CONTROL`` spellings are ODrive's own and alias the short ones."""

    VOLTAGE = 0
    TORQUE = 1
    VELOCITY = 2
    POSITION = 3
    VOLTAGE_CONTROL = 0
    TORQUE_CONTROL = 1
    VELOCITY_CONTROL = 2
    POSITION_CONTROL = 3


class InputMode(IntEnum):
    """``ODrive.Controller.InputMode``."""

    INACTIVE = 0
    PASSTHROUGH = 1
    VEL_RAMP = 2
    POS_FILTER = 3
    MIX_CHANNELS = 4
    TRAP_TRAJ = 5
    TORQUE_RAMP = 6
    MIRROR = 7
    TUNING = 8


class ProcedureResult(IntEnum):
    """``ODrive.ProcedureResult`` (Heartbeat byte 5, fw 0.6)."""

    SUCCESS = 0
    BUSY = 1
    CANCELLED = 2
    DISARMED = 3
    NO_RESPONSE = 4
    POLE_PAIR_CPR_MISMATCH = 5
    PHASE_RESISTANCE_OUT_OF_RANGE = 6
    PHASE_INDUCTANCE_OUT_OF_RANGE = 7
    UNBALANCED_PHASES = 8
    INVALID_MOTOR_TYPE = 9
    ILLEGAL_HALL_STATE = 10
    TIMEOUT = 11
    HOMING_WITHOUT_ENDSTOP = 12
    INVALID_STATE = 13
    NOT_CALIBRATED = 14
    NOT_CONVERGING = 15


class RebootAction(IntEnum):
    """Reboot message ``Action`` byte (fw >= 0.6.9)."""

    REBOOT = 0
    SAVE_CONFIGURATION = 1
    ERASE_CONFIGURATION = 2
    ENTER_DFU_MODE = 3


class ODriveError(IntFlag):
    """``ODrive.Error`` bits (fw 0.6): Heartbeat Axis_Error, Get_Error Active_Errors / Disarm_Reason."""

    NONE = 0
    INITIALIZING = 0x0000_0001
    SYSTEM_LEVEL = 0x0000_0002
    TIMING_ERROR = 0x0000_0004
    MISSING_ESTIMATE = 0x0000_0008
    BAD_CONFIG = 0x0000_0010
    DRV_FAULT = 0x0000_0020
    MISSING_INPUT = 0x0000_0040
    DC_BUS_OVER_VOLTAGE = 0x0000_0100
    DC_BUS_UNDER_VOLTAGE = 0x0000_0200
    DC_BUS_OVER_CURRENT = 0x0000_0400
    DC_BUS_OVER_REGEN_CURRENT = 0x0000_0800
    CURRENT_LIMIT_VIOLATION = 0x0000_1000
    MOTOR_OVER_TEMP = 0x0000_2000
    INVERTER_OVER_TEMP = 0x0000_4000
    VELOCITY_LIMIT_VIOLATION = 0x0000_8000
    POSITION_LIMIT_VIOLATION = 0x0001_0000
    WATCHDOG_TIMER_EXPIRED = 0x0100_0000
    ESTOP_REQUESTED = 0x0200_0000
    SPINOUT_DETECTED = 0x0400_0000
    BRAKE_RESISTOR_DISARMED = 0x0800_0000
    THERMISTOR_DISCONNECTED = 0x1000_0000
    CALIBRATION_ERROR = 0x4000_0000


# --------------------------------------------------------------------------------------------------------------------
# Message layouts (fw 0.6): the table the encoders/decoders below implement, checked against the DBC by the tests.


@dataclass(frozen=True)
class Signal:
    """One signal: little-endian, ``start_bit`` counted from bit 0 of byte 0; kind ``u``/``i`` int, ``f`` float32."""

    name: str
    start_bit: int
    bit_length: int
    kind: str = "f"
    scale: float = 1.0


@dataclass(frozen=True)
class MessageLayout:
    cmd: CmdId
    dlc: int
    signals: tuple[Signal, ...] = ()

    def signal(self, name: str) -> Signal:
        for s in self.signals:
            if s.name == name:
                return s
        raise KeyError(f"{self.cmd.name} has no signal {name!r}")


def _u(name: str, start: int, length: int) -> Signal:
    return Signal(name, start, length, "u")


def _f(name: str, start: int) -> Signal:
    return Signal(name, start, 32, "f")


LAYOUTS: dict[CmdId, MessageLayout] = {
    layout.cmd: layout
    for layout in (
        MessageLayout(
            CmdId.Get_Version,
            8,
            tuple(
                _u(n, 8 * i, 8)
                for i, n in enumerate(
                    (
                        "Protocol_Version",
                        "Hw_Version_Major",
                        "Hw_Version_Minor",
                        "Hw_Version_Variant",
                        "Fw_Version_Major",
                        "Fw_Version_Minor",
                        "Fw_Version_Revision",
                        "Fw_Version_Unreleased",
                    )
                )
            ),
        ),
        MessageLayout(
            CmdId.Heartbeat,
            8,
            (_u("Axis_Error", 0, 32), _u("Axis_State", 32, 8), _u("Procedure_Result", 40, 8),
             _u("Trajectory_Done_Flag", 48, 1)),
        ),
        MessageLayout(CmdId.Estop, 0),
        MessageLayout(CmdId.Get_Error, 8, (_u("Active_Errors", 0, 32), _u("Disarm_Reason", 32, 32))),
        MessageLayout(
            CmdId.RxSdo, 8, (_u("Opcode", 0, 8), _u("Endpoint_ID", 8, 16), _u("Reserved", 24, 8), _u("Value", 32, 32))
        ),
        MessageLayout(
            CmdId.TxSdo,
            8,
            (_u("Reserved0", 0, 8), _u("Endpoint_ID", 8, 16), _u("Reserved1", 24, 8), _u("Value", 32, 32)),
        ),
        MessageLayout(CmdId.Address, 8, (_u("Node_ID", 0, 8), _u("Serial_Number", 8, 48))),
        MessageLayout(CmdId.Set_Axis_State, 8, (_u("Axis_Requested_State", 0, 32),)),
        MessageLayout(CmdId.Get_Encoder_Estimates, 8, (_f("Pos_Estimate", 0), _f("Vel_Estimate", 32))),
        MessageLayout(CmdId.Set_Controller_Mode, 8, (_u("Control_Mode", 0, 32), _u("Input_Mode", 32, 32))),
        MessageLayout(
            CmdId.Set_Input_Pos,
            8,
            (
                _f("Input_Pos", 0),
                Signal("Vel_FF", 32, 16, "i", 1.0 / DEFAULT_INPUT_VEL_SCALE),
                Signal("Torque_FF", 48, 16, "i", 1.0 / DEFAULT_INPUT_TORQUE_SCALE),
            ),
        ),
        MessageLayout(CmdId.Set_Input_Vel, 8, (_f("Input_Vel", 0), _f("Input_Torque_FF", 32))),
        MessageLayout(CmdId.Set_Input_Torque, 8, (_f("Input_Torque", 0),)),
        MessageLayout(CmdId.Set_Limits, 8, (_f("Velocity_Limit", 0), _f("Current_Limit", 32))),
        MessageLayout(CmdId.Set_Traj_Vel_Limit, 8, (_f("Traj_Vel_Limit", 0),)),
        MessageLayout(CmdId.Set_Traj_Accel_Limits, 8, (_f("Traj_Accel_Limit", 0), _f("Traj_Decel_Limit", 32))),
        MessageLayout(CmdId.Set_Traj_Inertia, 8, (_f("Traj_Inertia", 0),)),
        MessageLayout(CmdId.Get_Iq, 8, (_f("Iq_Setpoint", 0), _f("Iq_Measured", 32))),
        MessageLayout(CmdId.Get_Temperature, 8, (_f("FET_Temperature", 0), _f("Motor_Temperature", 32))),
        MessageLayout(CmdId.Reboot, 1, (_u("Action", 0, 8),)),
        MessageLayout(CmdId.Get_Bus_Voltage_Current, 8, (_f("Bus_Voltage", 0), _f("Bus_Current", 32))),
        MessageLayout(CmdId.Clear_Errors, 1, (_u("Identify", 0, 8),)),
        MessageLayout(CmdId.Set_Absolute_Position, 8, (_f("Position", 0),)),
        MessageLayout(CmdId.Set_Pos_Gain, 8, (_f("Pos_Gain", 0),)),
        MessageLayout(CmdId.Set_Vel_Gains, 8, (_f("Vel_Gain", 0), _f("Vel_Integrator_Gain", 32))),
        MessageLayout(CmdId.Get_Torques, 8, (_f("Torque_Target", 0), _f("Torque_Estimate", 32))),
        MessageLayout(CmdId.Get_Powers, 8, (_f("Electrical_Power", 0), _f("Mechanical_Power", 32))),
        MessageLayout(CmdId.Enter_DFU_Mode, 0),
    )
}

# Messages the host may ask for with a remote (RTR) frame; the ODrive answers with the same id.
REQUESTABLE: frozenset[CmdId] = frozenset(
    {
        CmdId.Get_Version,
        CmdId.Heartbeat,
        CmdId.Get_Error,
        CmdId.Address,
        CmdId.Get_Encoder_Estimates,
        CmdId.Get_Iq,
        CmdId.Get_Temperature,
        CmdId.Get_Bus_Voltage_Current,
        CmdId.Get_Torques,
        CmdId.Get_Powers,
    }
)


# --------------------------------------------------------------------------------------------------------------------
# Arbitration ids


def _check_int(name: str, value: object, lo: int, hi: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise TypeError(f"{name} must be an int, got {type(value).__name__} {value!r}")
    if not lo <= value <= hi:
        raise ValueError(f"{name} must be in {lo}..{hi} (0x{lo:X}..0x{hi:X}), got {value}")
    return int(value)


def arbitration_id(node_id: int, cmd: int) -> int:
    """``node_id << 5 | cmd``: node id 0..63, command id 0..31 (a :class:`CmdId` or a plain int)."""
    node = _check_int("node_id", node_id, 0, MAX_NODE_ID)
    command = _check_int("cmd", cmd, 0, MAX_CMD_ID)
    return node << 5 | command


def split_arbitration_id(arb: int) -> tuple[int, int]:
    """Inverse of :func:`arbitration_id`: ``(node_id, cmd)`` of an 11-bit standard id."""
    arb = _check_int("arbitration_id", arb, 0, MAX_ARBITRATION_ID)
    return arb >> 5, arb & MAX_CMD_ID


def _cmd_name(cmd: int) -> str:
    try:
        return CmdId(cmd).name
    except ValueError:
        return "no 0.6 command"


# --------------------------------------------------------------------------------------------------------------------
# Field packing helpers


def finite(name: str, value: float) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise TypeError(f"{name} must be a number, got {type(value).__name__} {value!r}") from None
    if not math.isfinite(v):
        raise ValueError(f"{name} must be finite, got {v}")
    return v


def _nonneg(name: str, value: float) -> float:
    v = finite(name, value)
    if v < 0.0:
        raise ValueError(f"{name} must be >= 0, got {v}")
    return v


def _f32(name: str, value: float) -> bytes:
    try:
        return struct.pack("<f", value)
    except OverflowError:
        raise ValueError(f"{name}={value!r} is outside the float32 range (|x| <= 3.4e38)") from None


def _scaled_i16(name: str, value: float, counts_per_unit: float) -> int:
    """``round(value * counts_per_unit)`` as int16; a value that does not fit is an error, never wrapped."""
    v = finite(name, value)
    scale = finite(f"{name} scale", counts_per_unit)
    if scale <= 0.0:
        raise ValueError(f"{name} scale must be > 0 counts per unit, got {scale}")
    scaled = v * scale
    raw = round(scaled) if math.isfinite(scaled) else None
    if raw is None or not _INT16_MIN <= raw <= _INT16_MAX:
        raise ValueError(
            f"{name}={v} is {scaled:.6g} counts at {scale:g} counts/unit, outside int16 "
            f"[{_INT16_MIN}, {_INT16_MAX}] (|{name}| <= {_INT16_MAX / scale:g})"
        )
    return raw


def _enum_u32(name: str, value: int, enum: type[IntEnum]) -> int:
    try:
        return int(enum(value))
    except ValueError:
        raise ValueError(f"{name}={value!r} is not a valid {enum.__name__}") from None


def _pad8(payload: bytes) -> bytes:
    return payload.ljust(8, b"\x00")


def _payload(expected: CmdId, arb: int, data: Payload) -> tuple[int, bytes]:
    """Check id and length of a frame to be decoded as ``expected``; return ``(node_id, data)``."""
    node, cmd = split_arbitration_id(arb)
    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise TypeError(f"data must be bytes, bytearray or memoryview, got {type(data).__name__}")
    if cmd != expected:
        raise ValueError(
            f"arbitration id 0x{arb:03X} is node {node} command 0x{cmd:02X} ({_cmd_name(cmd)}), "
            f"not {expected.name} (0x{int(expected):02X})"
        )
    raw = bytes(data)
    dlc = LAYOUTS[expected].dlc
    if len(raw) != dlc:
        hint = " (a remote/RTR request carries no data: do not decode it)" if not raw else ""
        raise ValueError(f"{expected.name} frame must carry {dlc} bytes, got {len(raw)}{hint}")
    return node, raw


def _maybe(enum: type[IntEnum], value: int) -> int:
    """The enum member for ``value`` if there is one, else the raw int (devices may report values newer than us)."""
    try:
        return enum(value)
    except ValueError:
        return value


FLOAT_PAIR = struct.Struct("<ff")  # two float32 (Get_Encoder_Estimates, Get_Torques, ...: _FloatPair)
_II = struct.Struct("<II")
INPUT_POS = struct.Struct("<fhh")  # Set_Input_Pos: f32 pos, i16 Vel_FF, i16 Torque_FF (FingerMotors.set_setpoint)
HEARTBEAT = struct.Struct("<IBBBx")  # Axis_Error u32, Axis_State u8, Procedure_Result u8, flags u8, pad
_VERSION = struct.Struct("<8B")


# --------------------------------------------------------------------------------------------------------------------
# ODrive -> host messages (decoded from the bus; ``encode`` serves simulators and tests)


@dataclass(frozen=True)
class Heartbeat:
    """Heartbeat (0x01), fw 0.6 layout: Axis_Error u32, Axis_State u8, Procedure_Result u8, bit 48 trajectory done.

    A 0.5.6 device would be misread: it sends error flags at bytes 5-7 and Trajectory_Done_Flag at bit 63.
    ``axis_state`` / ``procedure_result`` are enum members when known, else the raw int.
    """

    CMD: ClassVar[CmdId] = CmdId.Heartbeat
    node_id: int
    axis_error: int
    axis_state: AxisState | int
    procedure_result: ProcedureResult | int
    trajectory_done: bool

    @property
    def errors(self) -> ODriveError:
        return ODriveError(self.axis_error)

    def encode(self) -> Frame:
        _check_int("axis_error", self.axis_error, 0, _UINT32_MAX)
        _check_int("axis_state", int(self.axis_state), 0, 0xFF)
        _check_int("procedure_result", int(self.procedure_result), 0, 0xFF)
        data = HEARTBEAT.pack(self.axis_error, int(self.axis_state), int(self.procedure_result),
                               1 if self.trajectory_done else 0)
        return arbitration_id(self.node_id, self.CMD), data

    @classmethod
    def decode(cls, arb: int, data: Payload) -> Heartbeat:
        node, raw = _payload(cls.CMD, arb, data)
        error, state, result, flags = HEARTBEAT.unpack(raw)
        return cls(node, error, _maybe(AxisState, state), _maybe(ProcedureResult, result), bool(flags & 0x01))


@dataclass(frozen=True)
class ErrorStatus:
    """Get_Error (0x03): ``active_errors`` and ``disarm_reason`` as :class:`ODriveError` bit sets (raw ints)."""

    CMD: ClassVar[CmdId] = CmdId.Get_Error
    node_id: int
    active_errors: int
    disarm_reason: int

    def encode(self) -> Frame:
        _check_int("active_errors", self.active_errors, 0, _UINT32_MAX)
        _check_int("disarm_reason", self.disarm_reason, 0, _UINT32_MAX)
        return arbitration_id(self.node_id, self.CMD), _II.pack(self.active_errors, self.disarm_reason)

    @classmethod
    def decode(cls, arb: int, data: Payload) -> ErrorStatus:
        node, raw = _payload(cls.CMD, arb, data)
        return cls(node, *_II.unpack(raw))


@dataclass(frozen=True)
class Version:
    """Get_Version (0x00)."""

    CMD: ClassVar[CmdId] = CmdId.Get_Version
    node_id: int
    protocol_version: int
    hw_version_major: int
    hw_version_minor: int
    hw_version_variant: int
    fw_version_major: int
    fw_version_minor: int
    fw_version_revision: int
    fw_version_unreleased: int

    def encode(self) -> Frame:
        fields = (
            self.protocol_version, self.hw_version_major, self.hw_version_minor, self.hw_version_variant,
            self.fw_version_major, self.fw_version_minor, self.fw_version_revision, self.fw_version_unreleased,
        )
        for i, v in enumerate(fields):
            _check_int(f"version byte {i}", v, 0, 0xFF)
        return arbitration_id(self.node_id, self.CMD), _VERSION.pack(*fields)

    @classmethod
    def decode(cls, arb: int, data: Payload) -> Version:
        node, raw = _payload(cls.CMD, arb, data)
        return cls(node, *_VERSION.unpack(raw))


class _FloatPair(abc.ABC):
    """Mixin for the many messages that are two float32 at bytes 0 and 4."""

    CMD: ClassVar[CmdId]
    node_id: int

    @abc.abstractmethod
    def _values(self) -> tuple[float, float]:
        """The message's two values, in the order of its signals."""

    def encode(self) -> Frame:
        a, b = self._values()
        names = [s.name for s in LAYOUTS[self.CMD].signals]
        return arbitration_id(self.node_id, self.CMD), _f32(names[0], a) + _f32(names[1], b)

    @classmethod
    def decode(cls, arb: int, data: Payload):
        node, raw = _payload(cls.CMD, arb, data)
        return cls(node, *FLOAT_PAIR.unpack(raw))  # type: ignore[call-arg]  # a mixin: the dataclass it joins has the fields


@dataclass(frozen=True)
class EncoderEstimates(_FloatPair):
    """Get_Encoder_Estimates (0x09): position [turn] and velocity [turn/s], float32."""

    CMD: ClassVar[CmdId] = CmdId.Get_Encoder_Estimates
    node_id: int
    pos_estimate_turns: float
    vel_estimate_turns_s: float

    def _values(self) -> tuple[float, float]:
        return self.pos_estimate_turns, self.vel_estimate_turns_s

    @property
    def pos_estimate_rad(self) -> float:
        return turns_to_rad(self.pos_estimate_turns)

    @property
    def vel_estimate_rad_s(self) -> float:
        return turns_to_rad(self.vel_estimate_turns_s)


@dataclass(frozen=True)
class Iq(_FloatPair):
    """Get_Iq (0x14): q-axis current setpoint and measurement [A]."""

    CMD: ClassVar[CmdId] = CmdId.Get_Iq
    node_id: int
    iq_setpoint_a: float
    iq_measured_a: float

    def _values(self) -> tuple[float, float]:
        return self.iq_setpoint_a, self.iq_measured_a


@dataclass(frozen=True)
class Temperature(_FloatPair):
    """Get_Temperature (0x15): FET and motor temperature [degC]."""

    CMD: ClassVar[CmdId] = CmdId.Get_Temperature
    node_id: int
    fet_temperature_c: float
    motor_temperature_c: float

    def _values(self) -> tuple[float, float]:
        return self.fet_temperature_c, self.motor_temperature_c


@dataclass(frozen=True)
class BusVoltageCurrent(_FloatPair):
    """Get_Bus_Voltage_Current (0x17): DC bus voltage [V] and current [A]."""

    CMD: ClassVar[CmdId] = CmdId.Get_Bus_Voltage_Current
    node_id: int
    bus_voltage_v: float
    bus_current_a: float

    def _values(self) -> tuple[float, float]:
        return self.bus_voltage_v, self.bus_current_a


@dataclass(frozen=True)
class Torques(_FloatPair):
    """Get_Torques (0x1C, fw 0.6): torque target and estimate [Nm]."""

    CMD: ClassVar[CmdId] = CmdId.Get_Torques
    node_id: int
    torque_target_nm: float
    torque_estimate_nm: float

    def _values(self) -> tuple[float, float]:
        return self.torque_target_nm, self.torque_estimate_nm


@dataclass(frozen=True)
class Powers(_FloatPair):
    """Get_Powers (0x1D, fw >= 0.6.9): electrical and mechanical power [W]."""

    CMD: ClassVar[CmdId] = CmdId.Get_Powers
    node_id: int
    electrical_power_w: float
    mechanical_power_w: float

    def _values(self) -> tuple[float, float]:
        return self.electrical_power_w, self.mechanical_power_w


# --------------------------------------------------------------------------------------------------------------------
# Host -> ODrive commands. ``encode`` validates; ``decode`` serves simulators, bus sniffers and tests.


@dataclass(frozen=True)
class SetAxisState:
    """Set_Axis_State (0x07): u32 requested state, frame padded to the DBC's 8 bytes."""

    CMD: ClassVar[CmdId] = CmdId.Set_Axis_State
    node_id: int
    requested_state: AxisState | int

    def encode(self) -> Frame:
        state = _enum_u32("requested_state", self.requested_state, AxisState)
        return arbitration_id(self.node_id, self.CMD), _pad8(struct.pack("<I", state))

    @classmethod
    def decode(cls, arb: int, data: Payload) -> SetAxisState:
        node, raw = _payload(cls.CMD, arb, data)
        (state,) = struct.unpack_from("<I", raw)
        return cls(node, _maybe(AxisState, state))


@dataclass(frozen=True)
class SetControllerMode:
    """Set_Controller_Mode (0x0B): u32 control mode, u32 input mode."""

    CMD: ClassVar[CmdId] = CmdId.Set_Controller_Mode
    node_id: int
    control_mode: ControlMode | int
    input_mode: InputMode | int

    def encode(self) -> Frame:
        control = _enum_u32("control_mode", self.control_mode, ControlMode)
        inp = _enum_u32("input_mode", self.input_mode, InputMode)
        return arbitration_id(self.node_id, self.CMD), _II.pack(control, inp)

    @classmethod
    def decode(cls, arb: int, data: Payload) -> SetControllerMode:
        node, raw = _payload(cls.CMD, arb, data)
        control, inp = _II.unpack(raw)
        return cls(node, _maybe(ControlMode, control), _maybe(InputMode, inp))


def pack_input_pos(pos_turns: float, vel_ff: int, torque_ff: int) -> bytes:
    """Set_Input_Pos's payload from a finite position [turn] and the two scaled int16 feed-forwards; a position past
    float32's range is an error, never packed as inf (:meth:`SetInputPos.encode`, ``FingerMotors.set_setpoint``)."""
    try:
        return INPUT_POS.pack(pos_turns, vel_ff, torque_ff)
    except OverflowError:
        raise ValueError(f"input_pos_turns={pos_turns!r} is outside the float32 range") from None


@dataclass(frozen=True)
class SetInputPos:
    """Set_Input_Pos (0x0C): f32 position [turn], i16 Vel_FF, i16 Torque_FF (default 0.001 turn/s, 0.001 Nm)."""

    CMD: ClassVar[CmdId] = CmdId.Set_Input_Pos
    node_id: int
    input_pos_turns: float
    vel_ff_turns_s: float = 0.0
    torque_ff_nm: float = 0.0

    def encode(
        self, *, vel_scale: float = DEFAULT_INPUT_VEL_SCALE, torque_scale: float = DEFAULT_INPUT_TORQUE_SCALE
    ) -> Frame:
        pos = finite("input_pos_turns", self.input_pos_turns)
        vel = _scaled_i16("vel_ff_turns_s", self.vel_ff_turns_s, vel_scale)
        torque = _scaled_i16("torque_ff_nm", self.torque_ff_nm, torque_scale)
        return arbitration_id(self.node_id, self.CMD), pack_input_pos(pos, vel, torque)

    @classmethod
    def decode(
        cls,
        arb: int,
        data: Payload,
        *,
        vel_scale: float = DEFAULT_INPUT_VEL_SCALE,
        torque_scale: float = DEFAULT_INPUT_TORQUE_SCALE,
    ) -> SetInputPos:
        node, raw = _payload(cls.CMD, arb, data)
        pos, vel, torque = INPUT_POS.unpack(raw)
        return cls(node, pos, vel / vel_scale, torque / torque_scale)


@dataclass(frozen=True)
class SetInputVel(_FloatPair):
    """Set_Input_Vel (0x0D): f32 velocity [turn/s], f32 torque feed-forward [Nm]."""

    CMD: ClassVar[CmdId] = CmdId.Set_Input_Vel
    node_id: int
    input_vel_turns_s: float
    torque_ff_nm: float = 0.0

    def _values(self) -> tuple[float, float]:
        return finite("input_vel_turns_s", self.input_vel_turns_s), finite("torque_ff_nm", self.torque_ff_nm)


@dataclass(frozen=True)
class SetLimits(_FloatPair):
    """Set_Limits (0x0F): f32 velocity limit [turn/s], f32 current limit [A]."""

    CMD: ClassVar[CmdId] = CmdId.Set_Limits
    node_id: int
    vel_limit_turns_s: float
    current_limit_a: float

    def _values(self) -> tuple[float, float]:
        return _nonneg("vel_limit", self.vel_limit_turns_s), _nonneg("current_limit", self.current_limit_a)


@dataclass(frozen=True)
class SetVelGains(_FloatPair):
    """Set_Vel_Gains (0x1B): f32 vel_gain [Nm/(turn/s)], f32 vel_integrator_gain [Nm/turn = (Nm/(turn/s))/s]."""

    CMD: ClassVar[CmdId] = CmdId.Set_Vel_Gains
    node_id: int
    vel_gain: float
    vel_integrator_gain: float = 0.0

    def _values(self) -> tuple[float, float]:
        return _nonneg("vel_gain", self.vel_gain), _nonneg("vel_integrator_gain", self.vel_integrator_gain)


@dataclass(frozen=True)
class SetTrajAccelLimits(_FloatPair):
    """Set_Traj_Accel_Limits (0x12): f32 accel and decel limits [turn/s^2]."""

    CMD: ClassVar[CmdId] = CmdId.Set_Traj_Accel_Limits
    node_id: int
    accel_limit: float
    decel_limit: float

    def _values(self) -> tuple[float, float]:
        return _nonneg("accel_limit", self.accel_limit), _nonneg("decel_limit", self.decel_limit)


class _SingleFloat(abc.ABC):
    """Mixin: one float32 at byte 0, frame padded to 8 bytes (the DBC's DLC)."""

    CMD: ClassVar[CmdId]
    node_id: int
    _NONNEG: ClassVar[bool] = False

    @abc.abstractmethod
    def _value(self) -> float:
        """The message's value."""

    def encode(self) -> Frame:
        name = LAYOUTS[self.CMD].signals[0].name
        v = (_nonneg if self._NONNEG else finite)(name, self._value())
        return arbitration_id(self.node_id, self.CMD), _pad8(_f32(name, v))

    @classmethod
    def decode(cls, arb: int, data: Payload):
        node, raw = _payload(cls.CMD, arb, data)
        (value,) = struct.unpack_from("<f", raw)
        return cls(node, value)  # type: ignore[call-arg]  # a mixin: the dataclass it joins has the fields


@dataclass(frozen=True)
class SetInputTorque(_SingleFloat):
    """Set_Input_Torque (0x0E): f32 torque [Nm]."""

    CMD: ClassVar[CmdId] = CmdId.Set_Input_Torque
    node_id: int
    input_torque_nm: float

    def _value(self) -> float:
        return self.input_torque_nm


@dataclass(frozen=True)
class SetPosGain(_SingleFloat):
    """Set_Pos_Gain (0x1A): f32 pos_gain [(turn/s)/turn]."""

    CMD: ClassVar[CmdId] = CmdId.Set_Pos_Gain
    _NONNEG: ClassVar[bool] = True
    node_id: int
    pos_gain: float

    def _value(self) -> float:
        return self.pos_gain


@dataclass(frozen=True)
class SetTrajVelLimit(_SingleFloat):
    """Set_Traj_Vel_Limit (0x11): f32 [turn/s]."""

    CMD: ClassVar[CmdId] = CmdId.Set_Traj_Vel_Limit
    _NONNEG: ClassVar[bool] = True
    node_id: int
    traj_vel_limit: float

    def _value(self) -> float:
        return self.traj_vel_limit


@dataclass(frozen=True)
class SetTrajInertia(_SingleFloat):
    """Set_Traj_Inertia (0x13): f32 [Nm/(turn/s^2)]."""

    CMD: ClassVar[CmdId] = CmdId.Set_Traj_Inertia
    _NONNEG: ClassVar[bool] = True
    node_id: int
    traj_inertia: float

    def _value(self) -> float:
        return self.traj_inertia


@dataclass(frozen=True)
class SetAbsolutePosition(_SingleFloat):
    """Set_Absolute_Position (0x19, fw 0.6; 0.5.6 had Set_Linear_Count in counts here): f32 position [turn]."""

    CMD: ClassVar[CmdId] = CmdId.Set_Absolute_Position
    node_id: int
    position_turns: float

    def _value(self) -> float:
        return self.position_turns


@dataclass(frozen=True)
class Estop:
    """Estop (0x02): no payload. The axis disarms with ESTOP_REQUESTED."""

    CMD: ClassVar[CmdId] = CmdId.Estop
    node_id: int

    def encode(self) -> Frame:
        return arbitration_id(self.node_id, self.CMD), b""

    @classmethod
    def decode(cls, arb: int, data: Payload) -> Estop:
        node, _ = _payload(cls.CMD, arb, data)
        return cls(node)


@dataclass(frozen=True)
class ClearErrors:
    """Clear_Errors (0x18): one ``Identify`` byte (fw >= 0.6.9; 1 = also blink the LED). 0.5.6 sent DLC 0."""

    CMD: ClassVar[CmdId] = CmdId.Clear_Errors
    node_id: int
    identify: bool = False

    def encode(self) -> Frame:
        return arbitration_id(self.node_id, self.CMD), bytes([1 if self.identify else 0])

    @classmethod
    def decode(cls, arb: int, data: Payload) -> ClearErrors:
        node, raw = _payload(cls.CMD, arb, data)
        return cls(node, raw[0] != 0)


@dataclass(frozen=True)
class Reboot:
    """Reboot (0x16): one ``Action`` byte (fw >= 0.6.9). 0.5.6 sent DLC 0."""

    CMD: ClassVar[CmdId] = CmdId.Reboot
    node_id: int
    action: RebootAction | int = RebootAction.REBOOT

    def encode(self) -> Frame:
        action = _enum_u32("action", self.action, RebootAction)
        return arbitration_id(self.node_id, self.CMD), bytes([action])

    @classmethod
    def decode(cls, arb: int, data: Payload) -> Reboot:
        node, raw = _payload(cls.CMD, arb, data)
        return cls(node, _maybe(RebootAction, raw[0]))


Message = (
    Version | Heartbeat | ErrorStatus | EncoderEstimates | Iq | Temperature | BusVoltageCurrent | Torques | Powers
    | SetAxisState | SetControllerMode | SetInputPos | SetInputVel | SetInputTorque | SetLimits | SetTrajVelLimit
    | SetTrajAccelLimits | SetTrajInertia | SetAbsolutePosition | SetPosGain | SetVelGains | Estop | ClearErrors
    | Reboot
)

DECODERS: dict[CmdId, Any] = {  # message classes, each with a classmethod decode
    cls.CMD: cls
    for cls in (
        Version, Heartbeat, ErrorStatus, EncoderEstimates, Iq, Temperature, BusVoltageCurrent, Torques, Powers,
        SetAxisState, SetControllerMode, SetInputPos, SetInputVel, SetInputTorque, SetLimits, SetTrajVelLimit,
        SetTrajAccelLimits, SetTrajInertia, SetAbsolutePosition, SetPosGain, SetVelGains, Estop, ClearErrors, Reboot,
    )
}


def decode(arb: int, data: Payload) -> Message:
    """Decode a data frame by its command id into the matching frozen dataclass.

    Raises ValueError for an id that is no 0.6 command (0.5.6-only ids included), for a 0.6 command without a
    decoder here (RxSdo, TxSdo, Address, Enter_DFU_Mode), and for a payload of the wrong length. Remote (RTR)
    request frames carry no data and must not be passed here.
    """
    node, cmd = split_arbitration_id(arb)
    try:
        command = CmdId(cmd)
    except ValueError:
        legacy = [n for n, i in CMD_IDS_FW_0_5_6_ONLY.items() if i == cmd]
        extra = f" (0.5.6 used it for {legacy[0]})" if legacy else ""
        raise ValueError(f"arbitration id 0x{arb:03X}: command 0x{cmd:02X} is no firmware-0.6 command{extra}") from None
    cls = DECODERS.get(command)
    if cls is None:
        raise ValueError(f"arbitration id 0x{arb:03X}: no decoder for {command.name} (0x{cmd:02X})")
    return cls.decode(arb, data)


# Named decoders (the same as ``<Class>.decode``).
decode_heartbeat = Heartbeat.decode
decode_error = ErrorStatus.decode
decode_version = Version.decode
decode_encoder_estimates = EncoderEstimates.decode
decode_iq = Iq.decode
decode_temperature = Temperature.decode
decode_bus_voltage_current = BusVoltageCurrent.decode
decode_torques = Torques.decode
decode_powers = Powers.decode


# --------------------------------------------------------------------------------------------------------------------
# Command encoders: ``(arbitration_id, data)``


def set_axis_state(node_id: int, state: AxisState | int) -> Frame:
    """Set_Axis_State, e.g. ``AxisState.CLOSED_LOOP_CONTROL`` or ``AxisState.IDLE``."""
    return SetAxisState(node_id, state).encode()


def set_controller_mode(node_id: int, control_mode: ControlMode | int, input_mode: InputMode | int) -> Frame:
    return SetControllerMode(node_id, control_mode, input_mode).encode()


def set_input_pos(
    node_id: int,
    pos_turns: float,
    vel_ff_turns_s: float = 0.0,
    torque_ff_nm: float = 0.0,
    *,
    vel_scale: float = DEFAULT_INPUT_VEL_SCALE,
    torque_scale: float = DEFAULT_INPUT_TORQUE_SCALE,
) -> Frame:
    """Set_Input_Pos. Feed-forwards go out as int16 ``round(value * scale)``; with the default 1000 counts/unit
    that caps them at +-32.767 turn/s and +-32.767 Nm. A value that does not fit raises ValueError (no wrap, no
    clamp). Pass the device's ``config.can.input_vel_scale`` / ``input_torque_scale`` if they were changed."""
    return SetInputPos(node_id, pos_turns, vel_ff_turns_s, torque_ff_nm).encode(
        vel_scale=vel_scale, torque_scale=torque_scale
    )


def set_input_vel(node_id: int, vel_turns_s: float, torque_ff_nm: float = 0.0) -> Frame:
    return SetInputVel(node_id, vel_turns_s, torque_ff_nm).encode()


def set_input_torque(node_id: int, torque_nm: float) -> Frame:
    return SetInputTorque(node_id, torque_nm).encode()


def set_limits(node_id: int, vel_limit: float, current_limit: float) -> Frame:
    """Set_Limits: velocity limit [turn/s] and current limit [A], both finite and >= 0."""
    return SetLimits(node_id, vel_limit, current_limit).encode()


def set_pos_gain(node_id: int, pos_gain: float) -> Frame:
    """Set_Pos_Gain [(turn/s)/turn]; see :func:`odrive_gains_from_pd`."""
    return SetPosGain(node_id, pos_gain).encode()


def set_vel_gains(node_id: int, vel_gain: float, vel_integrator_gain: float = 0.0) -> Frame:
    """Set_Vel_Gains: vel_gain [Nm/(turn/s)], vel_integrator_gain [Nm/turn]; see :func:`odrive_gains_from_pd`."""
    return SetVelGains(node_id, vel_gain, vel_integrator_gain).encode()


def set_traj_vel_limit(node_id: int, limit_turns_s: float) -> Frame:
    return SetTrajVelLimit(node_id, limit_turns_s).encode()


def set_traj_accel_limits(node_id: int, accel: float, decel: float) -> Frame:
    return SetTrajAccelLimits(node_id, accel, decel).encode()


def set_traj_inertia(node_id: int, inertia: float) -> Frame:
    return SetTrajInertia(node_id, inertia).encode()


def set_absolute_position(node_id: int, position_turns: float) -> Frame:
    return SetAbsolutePosition(node_id, position_turns).encode()


def estop(node_id: int) -> Frame:
    """Estop: empty data frame (DLC 0)."""
    return Estop(node_id).encode()


def clear_errors(node_id: int, identify: bool = False) -> Frame:
    """Clear_Errors with the fw >= 0.6.9 Identify byte (DLC 1)."""
    return ClearErrors(node_id, identify).encode()


def reboot(node_id: int, action: RebootAction | int = RebootAction.REBOOT) -> Frame:
    return Reboot(node_id, action).encode()


def request(node_id: int, cmd: CmdId | int) -> Frame:
    """Ask the ODrive for a ``Get_*`` message: returns ``(arbitration_id, b"")`` to be sent as a REMOTE frame.

    CAN Simple answers requests for cyclic/telemetry messages (Get_Encoder_Estimates, Get_Torques, Get_Iq, ...)
    when the host sends a frame with the RTR bit set and the message's own id; the ODrive replies with a data frame
    of the same id. With python-can: ``can.Message(arbitration_id=arb, is_remote_frame=True, is_extended_id=False,
    dlc=LAYOUTS[cmd].dlc)`` (8; a remote frame's DLC conventionally names the length it asks for). ODrive's docs
    also allow a non-RTR frame with an empty payload, but warn that it can collide with the reply.
    """
    command = _check_int("cmd", cmd, 0, MAX_CMD_ID)
    if command not in REQUESTABLE:
        raise ValueError(
            f"command 0x{command:02X} ({_cmd_name(command)}) is not a message the ODrive answers on request"
        )
    return arbitration_id(node_id, command), b""


def request_encoder_estimates(node_id: int) -> Frame:
    """Remote-frame request for Get_Encoder_Estimates (see :func:`request`)."""
    return request(node_id, CmdId.Get_Encoder_Estimates)


def request_torques(node_id: int) -> Frame:
    """Remote-frame request for Get_Torques (see :func:`request`)."""
    return request(node_id, CmdId.Get_Torques)


# --------------------------------------------------------------------------------------------------------------------
# Units and gains


def rad_to_turns(rad: float) -> float:
    return rad / TAU


def turns_to_rad(turns: float) -> float:
    return turns * TAU


def odrive_gains_from_pd(kp_nm_per_rad: float, kd_nm_s_per_rad: float) -> tuple[float, float]:
    """Joint-space PD gains -> ODrive ``(pos_gain, vel_gain)``.

    ODrive's cascade in position control (integrator off, no limit saturating) is, in turns:

        vel_cmd [turn/s] = pos_gain [(turn/s)/turn] * (pos_set - pos) [turn] + vel_ff
        torque  [Nm]     = vel_gain [Nm/(turn/s)]   * (vel_cmd - vel) [turn/s] + torque_ff

    so torque = pos_gain*vel_gain*e_turn - vel_gain*v_turn. With e_turn = e_rad/2π and v_turn = ω/2π:

        torque = (pos_gain*vel_gain/2π) * e_rad - (vel_gain/2π) * ω
        Kp [Nm/rad] = pos_gain*vel_gain/2π,   Kd [Nm·s/rad] = vel_gain/2π

    hence vel_gain = 2π·Kd and pos_gain = 2π·Kp/vel_gain = Kp/Kd [1/s]. vel_gain is torque-based (Nm per turn/s;
    the torque constant sits inside ODrive), so no motor constant appears. Example: Kd 0.6 -> vel_gain 3.770;
    Kp 12 -> pos_gain 20; Kp 48 -> pos_gain 80. The gains are at the motor shaft the encoder measures (through a
    gear of ratio N, joint gains are N² times the shaft gains). Kp >= 0 and Kd > 0 are required.
    """
    kp = _nonneg("kp_nm_per_rad", kp_nm_per_rad)
    kd = finite("kd_nm_s_per_rad", kd_nm_s_per_rad)
    if kd <= 0.0:
        raise ValueError(f"kd_nm_s_per_rad must be > 0 (vel_gain = 2π·Kd, pos_gain = Kp/Kd), got {kd}")
    vel_gain = TAU * kd
    pos_gain = kp / kd
    return pos_gain, vel_gain


def pd_from_odrive_gains(pos_gain: float, vel_gain: float) -> tuple[float, float]:
    """Inverse of :func:`odrive_gains_from_pd`: Kp [Nm/rad] = pos_gain·vel_gain/2π, Kd [Nm·s/rad] = vel_gain/2π."""
    pg = _nonneg("pos_gain", pos_gain)
    vg = _nonneg("vel_gain", vel_gain)
    return pg * vg / TAU, vg / TAU
