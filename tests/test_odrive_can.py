"""ODrive CAN Simple (fw 0.6) encode/decode: hand-worked frames, round trips, and a cross-check with the 0.5.6 DBC.

Expected bytes are written out from the protocol tables (little-endian; float32 bit patterns are IEEE-754:
1.5 = 0x3FC00000, -0.5 = 0xBF000000, 20.0 = 0x41A00000, ...), not produced by the code under test.
"""

from __future__ import annotations

import ast
import math
import re
import struct
import subprocess
import sys
from dataclasses import FrozenInstanceError
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flickctl.hardware import odrive_can as oc
from flickctl.hardware.odrive_can import AxisState, CmdId, ControlMode, InputMode, ProcedureResult

DBC_DIR = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "odrive"
DBC_PATH = DBC_DIR / "odrive-cansimple.dbc"
MODULE_DIR = Path(oc.__file__).resolve().parent

f32 = st.floats(width=32, allow_nan=False, allow_infinity=False)
nodes = st.integers(0, 63)


# --------------------------------------------------------------------------------------------------------------------
# Arbitration ids


def test_arbitration_id_examples():
    # node 3 << 5 = 0x60, | 0x0C = 0x6C
    assert oc.arbitration_id(3, CmdId.Set_Input_Pos) == 0x6C
    # the docs' example: axis 0x01, command 0x0C -> 0x2C
    assert oc.arbitration_id(1, 0x0C) == 0x2C
    # 63 << 5 | 31 = 0x7E0 | 0x1F = 0x7FF, the largest 11-bit id
    assert oc.arbitration_id(63, 0x1F) == 0x7FF
    assert oc.split_arbitration_id(0x6C) == (3, 0x0C)
    assert oc.split_arbitration_id(0x7FF) == (63, 31)


@pytest.mark.parametrize("node", [-1, 64, 1000])
def test_node_id_out_of_range(node):
    with pytest.raises(ValueError, match="node_id"):
        oc.arbitration_id(node, CmdId.Heartbeat)


@pytest.mark.parametrize("bad", [1.0, "3", True, None])
def test_node_id_must_be_int(bad):
    with pytest.raises(TypeError):
        oc.arbitration_id(bad, CmdId.Heartbeat)


def test_cmd_and_arbitration_range():
    with pytest.raises(ValueError, match="cmd"):
        oc.arbitration_id(0, 32)
    with pytest.raises(ValueError, match="arbitration_id"):
        oc.split_arbitration_id(0x800)
    with pytest.raises(ValueError):
        oc.split_arbitration_id(-1)


@given(nodes, st.integers(0, 31))
def test_arbitration_round_trip(node, cmd):
    arb = oc.arbitration_id(node, cmd)
    assert 0 <= arb <= 0x7FF
    assert oc.split_arbitration_id(arb) == (node, cmd)


def test_cmd_ids_fw_0_6():
    expected = {
        "Get_Version": 0x00, "Heartbeat": 0x01, "Estop": 0x02, "Get_Error": 0x03, "RxSdo": 0x04, "TxSdo": 0x05,
        "Address": 0x06, "Set_Axis_State": 0x07, "Get_Encoder_Estimates": 0x09, "Set_Controller_Mode": 0x0B,
        "Set_Input_Pos": 0x0C, "Set_Input_Vel": 0x0D, "Set_Input_Torque": 0x0E, "Set_Limits": 0x0F,
        "Set_Traj_Vel_Limit": 0x11, "Set_Traj_Accel_Limits": 0x12, "Set_Traj_Inertia": 0x13, "Get_Iq": 0x14,
        "Get_Temperature": 0x15, "Reboot": 0x16, "Get_Bus_Voltage_Current": 0x17, "Clear_Errors": 0x18,
        "Set_Absolute_Position": 0x19, "Set_Pos_Gain": 0x1A, "Set_Vel_Gains": 0x1B, "Get_Torques": 0x1C,
        "Get_Powers": 0x1D, "Enter_DFU_Mode": 0x1F,
    }  # fmt: skip
    assert {m.name: int(m) for m in CmdId} == expected
    # every 0.6 command has a layout, and no 0.5.6-only name leaked into CmdId
    assert set(oc.LAYOUTS) == set(CmdId)
    assert not set(oc.CMD_IDS_FW_0_5_6_ONLY) & set(CmdId.__members__)


def test_enums():
    assert (AxisState.IDLE, AxisState.CLOSED_LOOP_CONTROL, AxisState.FULL_CALIBRATION_SEQUENCE) == (1, 8, 3)
    assert [int(m) for m in (ControlMode.VOLTAGE, ControlMode.TORQUE, ControlMode.VELOCITY, ControlMode.POSITION)] == [
        0, 1, 2, 3,
    ]  # fmt: skip
    assert ControlMode.POSITION_CONTROL is ControlMode.POSITION
    assert (InputMode.INACTIVE, InputMode.PASSTHROUGH, InputMode.VEL_RAMP, InputMode.POS_FILTER) == (0, 1, 2, 3)
    assert (InputMode.TRAP_TRAJ, InputMode.TUNING) == (5, 8)


# --------------------------------------------------------------------------------------------------------------------
# Encoders, bytes worked out by hand


def test_set_input_pos_example():
    # node 3: arb = 3<<5 | 0x0C = 0x6C
    # pos 1.5 turn  -> float32 0x3FC00000 -> LE 00 00 C0 3F
    # vel_ff 0.25   -> 0.25*1000 = 250 = 0x00FA -> LE FA 00
    # torque_ff -0.1 -> -100 -> int16 0xFF9C -> LE 9C FF
    assert oc.set_input_pos(3, 1.5, 0.25, -0.1) == (0x6C, bytes.fromhex("0000C03F FA00 9CFF"))


def test_set_input_pos_int16_edges():
    # 32.767 turn/s -> 32767 = 0x7FFF -> FF 7F ;  -32.768 Nm -> -32768 = 0x8000 -> 00 80 ; pos 0 -> 00000000
    assert oc.set_input_pos(0, 0.0, 32.767, -32.768) == (0x0C, bytes.fromhex("00000000 FF7F 0080"))
    # 0.0004 turn/s rounds to 0 counts; 0.0006 to 1
    assert oc.set_input_pos(0, 0.0, 0.0004, 0.0006)[1][4:] == bytes.fromhex("0000 0100")


@pytest.mark.parametrize(
    ("vel_ff", "torque_ff"), [(32.768, 0.0), (-32.769, 0.0), (0.0, 40.0), (0.0, -1e9), (1e308, 0.0)]
)
def test_set_input_pos_refuses_int16_overflow(vel_ff, torque_ff):
    with pytest.raises(ValueError, match="int16"):
        oc.set_input_pos(1, 0.0, vel_ff, torque_ff)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_set_input_pos_refuses_non_finite(bad):
    for args in ((bad, 0.0, 0.0), (0.0, bad, 0.0), (0.0, 0.0, bad)):
        with pytest.raises(ValueError, match="finite"):
            oc.set_input_pos(1, *args)


def test_set_input_pos_refuses_float32_overflow():
    with pytest.raises(ValueError, match="float32"):
        oc.set_input_pos(1, 1e39)


def test_set_input_pos_custom_scale():
    # with input_vel_scale = 100 counts per turn/s, 50 turn/s -> 5000 = 0x1388 -> 88 13
    arb, data = oc.set_input_pos(2, 0.0, 50.0, 0.0, vel_scale=100)
    assert data[4:6] == bytes.fromhex("8813")
    assert oc.SetInputPos.decode(arb, data, vel_scale=100).vel_ff_turns_s == 50.0


def test_set_axis_state():
    # node 1: 0x20 | 0x07 = 0x27 ; u32 8 -> 08 00 00 00, padded to the DBC's 8 bytes
    assert oc.set_axis_state(1, AxisState.CLOSED_LOOP_CONTROL) == (0x27, bytes.fromhex("08000000 00000000"))
    assert oc.set_axis_state(1, 1) == (0x27, bytes.fromhex("01000000 00000000"))
    with pytest.raises(ValueError, match="AxisState"):
        oc.set_axis_state(1, 99)


def test_set_controller_mode():
    # node 0: arb 0x0B ; u32 3 (POSITION) | u32 3 (POS_FILTER)
    assert oc.set_controller_mode(0, ControlMode.POSITION, InputMode.POS_FILTER) == (
        0x0B,
        bytes.fromhex("03000000 03000000"),
    )
    # node 2: 0x40 | 0x0B = 0x4B ; TORQUE 1, PASSTHROUGH 1
    assert oc.set_controller_mode(2, ControlMode.TORQUE, InputMode.PASSTHROUGH) == (
        0x4B,
        bytes.fromhex("01000000 01000000"),
    )
    with pytest.raises(ValueError, match="InputMode"):
        oc.set_controller_mode(0, ControlMode.POSITION, 42)


def test_set_input_torque():
    # node 2: 0x40 | 0x0E = 0x4E ; -0.5 = 0xBF000000 -> 00 00 00 BF, padded
    assert oc.set_input_torque(2, -0.5) == (0x4E, bytes.fromhex("000000BF 00000000"))


def test_set_pos_gain():
    # node 3: 0x60 | 0x1A = 0x7A ; 20.0 = 0x41A00000 -> 00 00 A0 41
    assert oc.set_pos_gain(3, 20.0) == (0x7A, bytes.fromhex("0000A041 00000000"))


def test_set_vel_gains():
    # node 3: 0x60 | 0x1B = 0x7B ; 0.25 = 0x3E800000 -> 00 00 80 3E ; 2.0 = 0x40000000 -> 00 00 00 40
    assert oc.set_vel_gains(3, 0.25, 2.0) == (0x7B, bytes.fromhex("0000803E 00000040"))
    assert oc.set_vel_gains(3, 0.25) == (0x7B, bytes.fromhex("0000803E 00000000"))


def test_set_limits():
    # node 1: 0x20 | 0x0F = 0x2F ; 10.0 = 0x41200000 ; 20.0 = 0x41A00000
    assert oc.set_limits(1, 10.0, 20.0) == (0x2F, bytes.fromhex("00002041 0000A041"))


@pytest.mark.parametrize(
    "call",
    [
        lambda: oc.set_limits(0, -1.0, 10.0),
        lambda: oc.set_limits(0, 1.0, math.nan),
        lambda: oc.set_pos_gain(0, -20.0),
        lambda: oc.set_vel_gains(0, math.inf),
        lambda: oc.set_vel_gains(0, 1.0, -0.1),
        lambda: oc.set_input_torque(0, math.nan),
    ],
)
def test_gains_and_limits_are_checked(call):
    with pytest.raises(ValueError):
        call()


def test_estop_and_clear_errors():
    # node 5: 0xA0 | 0x02 = 0xA2, no data
    assert oc.estop(5) == (0xA2, b"")
    # node 0: 0x18 ; fw 0.6.9+ Identify byte
    assert oc.clear_errors(0) == (0x18, b"\x00")
    assert oc.clear_errors(0, identify=True) == (0x18, b"\x01")
    # node 1 reboot: 0x20 | 0x16 = 0x36 ; Action 1 = save_configuration
    assert oc.reboot(1, oc.RebootAction.SAVE_CONFIGURATION) == (0x36, b"\x01")


def test_other_setters():
    # node 1 Set_Input_Vel: 0x2D ; 2.0 = 0x40000000 ; -0.5 = 0xBF000000
    assert oc.set_input_vel(1, 2.0, -0.5) == (0x2D, bytes.fromhex("00000040 000000BF"))
    # node 0 Set_Traj_Vel_Limit 0x11 ; 10.0
    assert oc.set_traj_vel_limit(0, 10.0) == (0x11, bytes.fromhex("00002041 00000000"))
    # node 0 Set_Traj_Accel_Limits 0x12 ; 20.0, 10.0
    assert oc.set_traj_accel_limits(0, 20.0, 10.0) == (0x12, bytes.fromhex("0000A041 00002041"))
    # node 0 Set_Absolute_Position 0x19 ; -0.5
    assert oc.set_absolute_position(0, -0.5) == (0x19, bytes.fromhex("000000BF 00000000"))


def test_remote_requests():
    # node 3: 0x60 | 0x09 = 0x69 ; 0x60 | 0x1C = 0x7C ; empty payload, sent with RTR set
    assert oc.request_encoder_estimates(3) == (0x69, b"")
    assert oc.request_torques(3) == (0x7C, b"")
    assert oc.request(0, CmdId.Get_Bus_Voltage_Current) == (0x17, b"")
    with pytest.raises(ValueError, match="request"):
        oc.request(0, CmdId.Set_Input_Pos)
    with pytest.raises(ValueError):
        oc.request(0, 0x0A)  # 0.5.6 Get_Encoder_Count


# --------------------------------------------------------------------------------------------------------------------
# Decoders, bytes worked out by hand


def test_decode_heartbeat():
    # node 1: 0x21 ; Axis_Error 0x02000000 (ESTOP_REQUESTED) -> 00 00 00 02 ; state 8 ; result 0 ; byte 6 bit 0 = 1
    hb = oc.decode_heartbeat(0x21, bytes.fromhex("00000002 08 00 01 00"))
    assert hb == oc.Heartbeat(1, 0x02000000, AxisState.CLOSED_LOOP_CONTROL, ProcedureResult.SUCCESS, True)
    assert oc.ODriveError.ESTOP_REQUESTED in hb.errors
    assert hb.axis_state is AxisState.CLOSED_LOOP_CONTROL


def test_decode_heartbeat_fw_0_6_not_0_5_6_bits():
    # 0.5.6 put Trajectory_Done at bit 63 (byte 7, 0x80); in 0.6 that byte is reserved -> not done.
    hb = oc.decode_heartbeat(0x01, bytes.fromhex("00000000 01 00 00 80"))
    assert hb.trajectory_done is False and hb.axis_state is AxisState.IDLE
    # Procedure_Result byte 5 = 0x0C (HOMING_WITHOUT_ENDSTOP); 0.5.6 would read bit 40 as Motor_Error_Flag
    hb = oc.decode_heartbeat(0x01, bytes.fromhex("00000000 01 0C 00 00"))
    assert hb.procedure_result is ProcedureResult.HOMING_WITHOUT_ENDSTOP


def test_decode_heartbeat_unknown_state_kept_raw():
    hb = oc.decode_heartbeat(0x01, bytes.fromhex("00000000 63 63 00 00"))  # 0x63 = 99
    assert hb.axis_state == 99 and not isinstance(hb.axis_state, AxisState)
    assert hb.procedure_result == 99


def test_decode_encoder_estimates():
    # node 3: 0x69 ; pos 1.5 = 0x3FC00000 ; vel -2.0 = 0xC0000000
    est = oc.decode_encoder_estimates(0x69, bytes.fromhex("0000C03F 000000C0"))
    assert est == oc.EncoderEstimates(3, 1.5, -2.0)
    assert est.pos_estimate_rad == pytest.approx(3 * math.pi)
    assert est.vel_estimate_rad_s == pytest.approx(-4 * math.pi)


def test_decode_torques_iq_bus_error():
    # node 0 Get_Torques 0x1C: target 0.5 = 0x3F000000, estimate 0.25 = 0x3E800000
    assert oc.decode_torques(0x1C, bytes.fromhex("0000003F 0000803E")) == oc.Torques(0, 0.5, 0.25)
    # node 1 Get_Iq 0x20|0x14 = 0x34: setpoint 3.0 = 0x40400000, measured 2.5 = 0x40200000
    assert oc.decode_iq(0x34, bytes.fromhex("00004040 00002040")) == oc.Iq(1, 3.0, 2.5)
    # node 0 Get_Bus_Voltage_Current 0x17: 24.0 V = 0x41C00000, 1.5 A = 0x3FC00000
    assert oc.decode_bus_voltage_current(0x17, bytes.fromhex("0000C041 0000C03F")) == oc.BusVoltageCurrent(
        0, 24.0, 1.5
    )
    # node 2 Get_Error 0x40|0x03 = 0x43: active 0x00000800 (DC_BUS_OVER_REGEN_CURRENT), disarm 0x01000000 (WATCHDOG)
    err = oc.decode_error(0x43, bytes.fromhex("00080000 00000001"))
    assert err == oc.ErrorStatus(2, 0x800, 0x01000000)
    assert oc.ODriveError(err.disarm_reason) is oc.ODriveError.WATCHDOG_TIMER_EXPIRED
    # node 0 Get_Temperature 0x15: FET 40.0 = 0x42200000, motor 25.0 = 0x41C80000
    assert oc.decode_temperature(0x15, bytes.fromhex("00002042 0000C841")) == oc.Temperature(0, 40.0, 25.0)
    # node 0 Get_Version 0x00: protocol 2, hw 4.4.58, fw 0.6.11.0
    assert oc.decode_version(0x00, bytes([2, 4, 4, 58, 0, 6, 11, 0])) == oc.Version(0, 2, 4, 4, 58, 0, 6, 11, 0)


def test_decoders_accept_bytearray_and_memoryview():
    data = bytes.fromhex("0000C03F 000000C0")
    assert oc.decode(0x69, bytearray(data)) == oc.decode(0x69, memoryview(data)) == oc.EncoderEstimates(3, 1.5, -2.0)


@pytest.mark.parametrize("length", [0, 4, 7, 9])
def test_decode_wrong_length(length):
    with pytest.raises(ValueError, match="Heartbeat frame must carry 8 bytes"):
        oc.decode_heartbeat(0x01, bytes(length))


def test_decode_empty_remote_frame_hint():
    with pytest.raises(ValueError, match="RTR"):
        oc.decode(0x69, b"")


def test_decode_wrong_command():
    with pytest.raises(ValueError, match=r"0x069 is node 3 command 0x09 \(Get_Encoder_Estimates\), not Heartbeat"):
        oc.decode_heartbeat(0x69, bytes(8))


def test_decode_unknown_and_unsupported():
    with pytest.raises(ValueError, match="0.5.6 used it for Get_Encoder_Count"):
        oc.decode(0x0A, bytes(8))
    with pytest.raises(ValueError, match="no firmware-0.6 command"):
        oc.decode(0x1E, bytes(8))
    with pytest.raises(ValueError, match="no decoder for RxSdo"):
        oc.decode(0x04, bytes(8))
    with pytest.raises(TypeError):
        oc.decode(0x01, 8)  # an int is not a payload (bytes(8) would silently be zeros)


def test_decode_dispatch_all_directions():
    assert oc.decode(*oc.set_input_pos(3, 1.5, 0.25, -0.1)) == oc.SetInputPos(3, 1.5, 0.25, -0.1)
    assert oc.decode(*oc.estop(5)) == oc.Estop(5)
    assert oc.decode(*oc.clear_errors(4, True)) == oc.ClearErrors(4, True)
    assert oc.decode(*oc.set_axis_state(1, AxisState.IDLE)) == oc.SetAxisState(1, AxisState.IDLE)
    assert oc.decode(0x21, bytes.fromhex("00000000 08 00 01 00")).trajectory_done is True


def test_messages_are_frozen():
    hb = oc.Heartbeat(0, 0, AxisState.IDLE, ProcedureResult.SUCCESS, False)
    with pytest.raises(FrozenInstanceError):
        hb.axis_state = AxisState.CLOSED_LOOP_CONTROL


# --------------------------------------------------------------------------------------------------------------------
# Round trips


@settings(max_examples=200, deadline=None)
@given(nodes, f32, st.integers(-32768, 32767), st.integers(-32768, 32767))
def test_set_input_pos_round_trip(node, pos, vel_counts, torque_counts):
    vel, torque = vel_counts / 1000.0, torque_counts / 1000.0
    arb, data = oc.set_input_pos(node, pos, vel, torque)
    assert len(data) == 8
    # the raw int16 counts are exactly what we asked for
    assert struct.unpack("<fhh", data) == (pos, vel_counts, torque_counts)
    msg = oc.decode(arb, data)
    assert msg == oc.SetInputPos(node, pos, vel_counts / 1000.0, torque_counts / 1000.0)


@settings(deadline=None)
@given(nodes, st.floats(-32.767, 32.767), st.floats(-32.767, 32.767))
def test_set_input_pos_feedforward_quantisation(node, vel, torque):
    msg = oc.decode(*oc.set_input_pos(node, 0.0, vel, torque))
    assert abs(msg.vel_ff_turns_s - vel) <= 0.0005 + 1e-12
    assert abs(msg.torque_ff_nm - torque) <= 0.0005 + 1e-12


@given(nodes, f32, f32)
def test_telemetry_round_trips(node, a, b):
    for cls in (oc.EncoderEstimates, oc.Torques, oc.Iq, oc.BusVoltageCurrent, oc.Temperature, oc.Powers):
        msg = cls(node, a, b)
        arb, data = msg.encode()
        assert oc.split_arbitration_id(arb) == (node, cls.CMD)
        assert oc.decode(arb, data) == msg


@given(
    nodes,
    st.integers(0, 0xFFFF_FFFF),
    st.sampled_from(list(AxisState)),
    st.sampled_from(list(ProcedureResult)),
    st.booleans(),
)
def test_heartbeat_round_trip(node, error, state, result, done):
    msg = oc.Heartbeat(node, error, state, result, done)
    assert oc.decode(*msg.encode()) == msg


@given(nodes, st.integers(0, 0xFFFF_FFFF), st.integers(0, 0xFFFF_FFFF))
def test_error_round_trip(node, active, disarm):
    msg = oc.ErrorStatus(node, active, disarm)
    assert oc.decode(*msg.encode()) == msg


@given(st.binary(min_size=8, max_size=8), nodes)
def test_any_heartbeat_payload_decodes(data, node):
    hb = oc.decode_heartbeat(oc.arbitration_id(node, CmdId.Heartbeat), data)
    assert hb.axis_error == int.from_bytes(data[:4], "little")
    assert hb.trajectory_done == bool(data[6] & 1)


@given(nodes, st.sampled_from(list(ControlMode)), st.sampled_from(list(InputMode)), f32.filter(lambda x: x >= 0))
def test_command_round_trips(node, control, inp, gain):
    assert oc.decode(*oc.set_controller_mode(node, control, inp)) == oc.SetControllerMode(node, control, inp)
    assert oc.decode(*oc.set_pos_gain(node, gain)) == oc.SetPosGain(node, gain)
    assert oc.decode(*oc.set_vel_gains(node, gain, gain)) == oc.SetVelGains(node, gain, gain)
    assert oc.decode(*oc.set_limits(node, gain, gain)) == oc.SetLimits(node, gain, gain)
    assert oc.decode(*oc.set_input_torque(node, -gain)) == oc.SetInputTorque(node, -gain)


# --------------------------------------------------------------------------------------------------------------------
# The layout table is what the encoders write


def _field(data: bytes, sig: oc.Signal) -> float | int:
    word = int.from_bytes(data.ljust(8, b"\0"), "little")
    raw = (word >> sig.start_bit) & ((1 << sig.bit_length) - 1)
    if sig.kind == "f":
        return struct.unpack("<f", raw.to_bytes(4, "little"))[0]
    if sig.kind == "i" and raw >= 1 << (sig.bit_length - 1):
        raw -= 1 << sig.bit_length
    return raw * sig.scale if sig.scale != 1.0 else raw


SAMPLES = [
    (oc.set_input_pos(1, 1.5, 0.25, -0.1), {"Input_Pos": 1.5, "Vel_FF": 0.25, "Torque_FF": -0.1}),
    (oc.set_axis_state(1, 8), {"Axis_Requested_State": 8}),
    (oc.set_controller_mode(1, 3, 5), {"Control_Mode": 3, "Input_Mode": 5}),
    (oc.set_input_vel(1, 2.0, -0.5), {"Input_Vel": 2.0, "Input_Torque_FF": -0.5}),
    (oc.set_input_torque(1, -0.5), {"Input_Torque": -0.5}),
    (oc.set_limits(1, 10.0, 20.0), {"Velocity_Limit": 10.0, "Current_Limit": 20.0}),
    (oc.set_pos_gain(1, 20.0), {"Pos_Gain": 20.0}),
    (oc.set_vel_gains(1, 0.25, 2.0), {"Vel_Gain": 0.25, "Vel_Integrator_Gain": 2.0}),
    (oc.set_traj_vel_limit(1, 10.0), {"Traj_Vel_Limit": 10.0}),
    (oc.set_traj_accel_limits(1, 20.0, 10.0), {"Traj_Accel_Limit": 20.0, "Traj_Decel_Limit": 10.0}),
    (oc.set_traj_inertia(1, 0.5), {"Traj_Inertia": 0.5}),
    (oc.set_absolute_position(1, -0.5), {"Position": -0.5}),
    (oc.clear_errors(1, True), {"Identify": 1}),
    (oc.reboot(1, 2), {"Action": 2}),
    (oc.estop(1), {}),
    (oc.Heartbeat(1, 0x1234, 8, 12, True).encode(),
     {"Axis_Error": 0x1234, "Axis_State": 8, "Procedure_Result": 12, "Trajectory_Done_Flag": 1}),
    (oc.ErrorStatus(1, 0x800, 0x01000000).encode(), {"Active_Errors": 0x800, "Disarm_Reason": 0x01000000}),
    (oc.EncoderEstimates(1, 1.5, -2.0).encode(), {"Pos_Estimate": 1.5, "Vel_Estimate": -2.0}),
    (oc.Torques(1, 0.5, 0.25).encode(), {"Torque_Target": 0.5, "Torque_Estimate": 0.25}),
    (oc.Iq(1, 3.0, 2.5).encode(), {"Iq_Setpoint": 3.0, "Iq_Measured": 2.5}),
    (oc.BusVoltageCurrent(1, 24.0, 1.5).encode(), {"Bus_Voltage": 24.0, "Bus_Current": 1.5}),
    (oc.Temperature(1, 40.0, 25.0).encode(), {"FET_Temperature": 40.0, "Motor_Temperature": 25.0}),
    (oc.Powers(1, 12.0, 10.0).encode(), {"Electrical_Power": 12.0, "Mechanical_Power": 10.0}),
    (oc.Version(1, 2, 4, 4, 58, 0, 6, 11, 0).encode(), {"Hw_Version_Variant": 58, "Fw_Version_Revision": 11}),
]  # fmt: skip


@pytest.mark.parametrize(("frame", "fields"), SAMPLES, ids=lambda v: None)
def test_encoders_follow_layout_table(frame, fields):
    arb, data = frame
    _, cmd = oc.split_arbitration_id(arb)
    layout = oc.LAYOUTS[CmdId(cmd)]
    assert len(data) == layout.dlc
    for name, value in fields.items():
        assert _field(data, layout.signal(name)) == pytest.approx(value), name


# --------------------------------------------------------------------------------------------------------------------
# Cross-check with the 0.5.6 DBC (messages shared by id and name with 0.6)

_BO = re.compile(r"^BO_\s+(\d+)\s+(\w+)\s*:\s*(\d+)\s+\w+")
_SG = re.compile(r"^\s+SG_\s+(\w+)\s*:\s*(\d+)\|(\d+)@([01])([+-])\s*\(([^,]+),([^)]+)\)")
_VT = re.compile(r"^SIG_VALTYPE_\s+(\d+)\s+(\w+)\s*:\s*(\d)\s*;")

# Expected differences, each one named in odrive_can's module docstring.
DLC_DIFF = {"Reboot": (0, 1), "Clear_Errors": (0, 1)}  # name: (0.5.6, 0.6)
SIGNALS_ONLY_0_5_6 = {("Heartbeat", "Motor_Error_Flag"), ("Heartbeat", "Encoder_Error_Flag"),
                      ("Heartbeat", "Controller_Error_Flag")}  # fmt: skip
SIGNALS_ONLY_0_6 = {("Heartbeat", "Procedure_Result"), ("Reboot", "Action"), ("Clear_Errors", "Identify")}
SIGNALS_MOVED = {("Heartbeat", "Trajectory_Done_Flag"): ((63, 1), (48, 1))}  # (0.5.6, 0.6) start|length
SHARED = {"Heartbeat", "Set_Axis_State", "Get_Encoder_Estimates", "Set_Controller_Mode", "Set_Input_Pos",
          "Set_Input_Vel", "Set_Input_Torque", "Set_Limits", "Set_Traj_Vel_Limit", "Set_Traj_Accel_Limits",
          "Set_Traj_Inertia", "Get_Iq", "Reboot", "Get_Bus_Voltage_Current", "Clear_Errors", "Set_Pos_Gain",
          "Set_Vel_Gains"}  # fmt: skip


def _parse_dbc(text: str):
    messages: dict[int, dict] = {}
    current: dict | None = None
    for line in text.splitlines():
        if m := _BO.match(line):
            current = {"name": m[2], "dlc": int(m[3]), "signals": {}}
            messages[int(m[1])] = current
        elif (m := _SG.match(line)) and current is not None:
            current["signals"][m[1]] = {
                "start": int(m[2]), "length": int(m[3]), "little_endian": m[4] == "1", "signed": m[5] == "-",
                "scale": float(m[6]), "offset": float(m[7]), "float": False,
            }  # fmt: skip
        elif not line.strip():
            current = None
        elif m := _VT.match(line):
            messages[int(m[1])]["signals"][m[2]]["float"] = m[3] == "1"
    return messages


@pytest.fixture(scope="module")
def dbc():
    if not DBC_PATH.is_file():
        pytest.skip(f"ODrive 0.5.6 DBC not found at {DBC_PATH} (shared data absent)")
    return _parse_dbc(DBC_PATH.read_text(encoding="utf-8"))


def test_dbc_is_the_expected_file(dbc):
    assert 'VERSION "0.5.6"' in DBC_PATH.read_text(encoding="utf-8")
    names = {m["name"].split("_", 1)[1] for m in dbc.values()}
    assert "Estop" not in names and "Get_Version" not in names  # as the brief says: no Estop in this DBC
    assert len(dbc) == 8 * 27  # Axis0..Axis7, 27 messages each (ids 1, 3-7, 9-29)


def test_dbc_matches_fw_0_6_where_shared(dbc):
    shared_seen: set[str] = set()
    for arb, msg in sorted(dbc.items()):
        axis_name, name = msg["name"].split("_", 1)
        node = int(axis_name.removeprefix("Axis"))
        assert 0 <= node <= 7
        cmd = arb & 0x1F
        if name in CmdId.__members__ and CmdId[name] == cmd:
            shared_seen.add(name)
            command = CmdId[name]
            assert oc.arbitration_id(node, command) == arb, msg["name"]
            layout = oc.LAYOUTS[command]
            if name in DLC_DIFF:
                assert (msg["dlc"], layout.dlc) == DLC_DIFF[name], msg["name"]
            else:
                assert layout.dlc == msg["dlc"], msg["name"]
            ours = {s.name: s for s in layout.signals}
            for sig_name, sig in msg["signals"].items():
                key = (name, sig_name)
                if key in SIGNALS_ONLY_0_5_6:
                    assert sig_name not in ours
                    continue
                assert sig_name in ours, f"{msg['name']}.{sig_name} missing from the 0.6 layout"
                mine = ours[sig_name]
                assert sig["little_endian"], key
                if key in SIGNALS_MOVED:
                    old, new = SIGNALS_MOVED[key]
                    assert (sig["start"], sig["length"]) == old, key
                    assert (mine.start_bit, mine.bit_length) == new, key
                    continue
                assert (mine.start_bit, mine.bit_length) == (sig["start"], sig["length"]), key
                assert sig["float"] == (mine.kind == "f"), key
                if mine.kind != "f":
                    assert sig["signed"] == (mine.kind == "i"), key
                assert mine.scale == pytest.approx(sig["scale"]) and sig["offset"] == 0.0, key
            for sig_name in ours.keys() - msg["signals"].keys():
                assert (name, sig_name) in SIGNALS_ONLY_0_6, f"{msg['name']}.{sig_name} not in the DBC"
        else:
            # not shared: must be a known 0.5.6-only message with the same id
            assert oc.CMD_IDS_FW_0_5_6_ONLY.get(name) == cmd, f"unaccounted DBC message {msg['name']} (0x{arb:03X})"
    assert shared_seen == SHARED


def test_dbc_set_input_pos_scale_factors(dbc):
    sig = dbc[0x0C]["signals"]
    assert (sig["Vel_FF"]["scale"], sig["Torque_FF"]["scale"]) == (0.001, 0.001)
    assert sig["Vel_FF"]["signed"] and sig["Torque_FF"]["signed"]


def test_dbc_enum_value_tables(dbc):
    text = DBC_PATH.read_text(encoding="utf-8")

    def table(arb: int, signal: str) -> dict[int, str]:
        m = re.search(rf"^VAL_ {arb} {signal} (.*);", text, re.M)
        assert m, (arb, signal)
        return {int(k): v for k, v in re.findall(r'(\d+) "(\w+)"', m[1])}

    for value, name in table(1, "Axis_State").items():  # 0.5.6 lists 0..13 without 5; 0.6 adds 14
        assert AxisState[name] == value
    for value, name in table(11, "Input_Mode").items():
        assert InputMode[name] == value
    for value, name in table(11, "Control_Mode").items():
        assert ControlMode[name] == value


# --------------------------------------------------------------------------------------------------------------------
# Gains and units


def test_gains_from_project_spec():
    # Kd 0.6 -> vel_gain = 2π·0.6 = 3.7699 ; Kp 12 -> pos_gain = 12/0.6 = 20 ; Kp 48 -> 80
    pos_gain, vel_gain = oc.odrive_gains_from_pd(12.0, 0.6)
    assert vel_gain == pytest.approx(3.77, abs=5e-3)
    assert pos_gain == pytest.approx(20.0)
    assert oc.odrive_gains_from_pd(48.0, 0.6)[0] == pytest.approx(80.0)
    # inverse: Kp = pos_gain·vel_gain/2π, Kd = vel_gain/2π
    assert oc.pd_from_odrive_gains(20.0, vel_gain) == pytest.approx((12.0, 0.6))


def test_gain_cascade_equals_pd_law():
    # simulate the ODrive cascade in turns and compare with the PD law in radians
    kp, kd = 12.0, 0.6
    pos_gain, vel_gain = oc.odrive_gains_from_pd(kp, kd)
    err_rad, omega = 0.1, -2.0
    vel_cmd = pos_gain * oc.rad_to_turns(err_rad)  # turn/s
    torque = vel_gain * (vel_cmd - oc.rad_to_turns(omega))  # Nm
    assert torque == pytest.approx(kp * err_rad - kd * omega)


@given(st.floats(0.0, 1e4), st.floats(1e-4, 1e3))
def test_gain_round_trip(kp, kd):
    assert oc.pd_from_odrive_gains(*oc.odrive_gains_from_pd(kp, kd)) == pytest.approx((kp, kd), rel=1e-9, abs=1e-12)


@pytest.mark.parametrize(("kp", "kd"), [(12.0, 0.0), (12.0, -0.6), (-1.0, 0.6), (math.nan, 0.6)])
def test_gain_inputs_checked(kp, kd):
    with pytest.raises(ValueError):
        oc.odrive_gains_from_pd(kp, kd)


def test_units():
    assert oc.rad_to_turns(2 * math.pi) == pytest.approx(1.0)
    assert oc.turns_to_rad(0.25) == pytest.approx(math.pi / 2)


@given(st.floats(-1e6, 1e6))
def test_units_round_trip(x):
    assert oc.turns_to_rad(oc.rad_to_turns(x)) == pytest.approx(x, rel=1e-12, abs=1e-9)


# --------------------------------------------------------------------------------------------------------------------
# Import hygiene: stdlib only, no python-can


def test_module_imports_stdlib_only():
    allowed = {"__future__", "abc", "math", "struct", "dataclasses", "enum", "typing"}
    for path in (MODULE_DIR / "__init__.py", MODULE_DIR / "odrive_can.py"):
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                names = {a.name.split(".")[0] for a in node.names}
            elif isinstance(node, ast.ImportFrom):
                names = {(node.module or "").split(".")[0]}
            else:
                continue
            assert names <= allowed, f"{path.name} imports {names - allowed}"


def test_importing_does_not_load_python_can():
    code = "import sys, flickctl.hardware.odrive_can; sys.exit(1 if 'can' in sys.modules else 0)"
    result = subprocess.run([sys.executable, "-c", code], cwd=MODULE_DIR.parents[1], capture_output=True, timeout=30)
    assert result.returncode == 0, result.stderr.decode()
