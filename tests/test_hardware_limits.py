"""No CAN frame or RTDE command outside the configured limits is ever produced, whatever is asked (hypothesis)."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flickctl.domain.kinematics import FiveBarKinematics
from flickctl.domain.port import Command
from flickctl.domain.profile import load_profile
from flickctl.hardware import odrive_can as oc
from flickctl.hardware.adapter import HardwareBackend
from flickctl.hardware.arm import Arm, ArmState
from flickctl.hardware.config import load_hardware

PROFILE = load_profile("profiles/lab.yaml").profile
HW = load_hardware("hardware/cell.yaml")
KIN = FiveBarKinematics.from_finger(PROFILE.finger)


class RecordingBus:
    def __init__(self):
        self.frames = []

    def send(self, msg):
        self.frames.append((msg.arbitration_id, bytes(msg.data), msg.is_remote_frame))

    def recv(self, timeout=0.0):
        return None

    def shutdown(self):
        pass


class ScriptedArm(Arm):
    def __init__(self):
        self.x = 0.0
        self.v = 0.0
        self.speeds = []
        self._connected = False

    def connect(self):
        self._connected = True

    def disconnect(self):
        self._connected = False

    @property
    def connected(self):
        return self._connected

    def start_period(self):
        return None

    def wait_period(self, token):
        return 0.002

    def command_speed_x(self, v_mps, accel_mps2):
        self.speeds.append((v_mps, accel_mps2))

    def read(self):
        return ArmState(self.x, self.v, 0.0)

    def stop(self, decel_mps2):
        self.speeds.append((0.0, decel_mps2))

    def kick_watchdog(self):
        pass

    def healthy(self):
        return True


class SilentSensor:
    def open(self):
        pass

    def close(self):
        pass

    def poll(self):
        return None


finite = st.floats(allow_nan=False, allow_infinity=False, min_value=-1e3, max_value=1e3)


@settings(max_examples=300, deadline=None)
@given(
    setpoint=st.tuples(st.floats(-20, 20), st.floats(-20, 20)),
    kp=st.floats(0, 1e3),
    kd=st.floats(0, 10),
    v=finite,
    tcp_x=st.floats(-2.0, 2.0),
)
def test_every_frame_and_speed_is_inside_the_limits(setpoint, kp, kd, v, tcp_x):
    bus, arm = RecordingBus(), ScriptedArm()
    be = HardwareBackend(PROFILE, HW, bus_factory=lambda: bus, arm=arm, sensor=SilentSensor())
    be.connect()
    be._last_tcp_x = tcp_x
    be._t = 0.0
    be._last_cmd = Command(0.0, (0.0, 0.0), 12.0, 0.6)
    bus.frames.clear()
    arm.x = tcp_x
    sent = be.send(Command(v, setpoint, kp, kd))
    f = PROFILE.finger
    lim = HW.limits
    gains = {}
    for arb, data, remote in bus.frames:
        assert not remote
        m = oc.decode(arb, data)
        motor = next(mm for mm in HW.motors if mm.node_id == m.node_id)
        if isinstance(m, oc.SetInputPos):
            gains.setdefault("pos", {})[m.node_id] = motor.angle_from_turns(m.input_pos_turns)
            assert m.torque_ff_nm == 0.0 and m.vel_ff_turns_s == 0.0
        elif isinstance(m, oc.SetPosGain):
            gains.setdefault("pos_gain", []).append(m.pos_gain)
        elif isinstance(m, oc.SetVelGains):
            gains.setdefault("vel_gain", []).append(m.vel_gain)
        else:
            pytest.fail(f"unexpected frame {m!r} in a period's commands")
    th = (gains["pos"][HW.motors[0].node_id], gains["pos"][HW.motors[1].node_id])
    alpha, delta = (float(x) for x in KIN.config_from_motors(*th))
    assert f.alpha_limits[0] - 1e-6 <= alpha <= f.alpha_limits[1] + 1e-6
    assert f.delta_limits[0] - 1e-6 <= delta <= f.delta_limits[1] + 1e-6
    for pg, vg in zip(gains.get("pos_gain", []), gains.get("vel_gain", []), strict=True):
        kp_s, kd_s = oc.pd_from_odrive_gains(pg, vg)
        assert kp_s <= lim.kp_max * (1 + 1e-6) and kd_s <= lim.kd_max * (1 + 1e-6)
    (speed, accel), = arm.speeds
    a = PROFILE.arm.max_acceleration
    assert abs(speed) <= PROFILE.arm.max_speed + 1e-12
    assert speed <= math.sqrt(2 * a * max(0.0, lim.tcp_x[1] - tcp_x)) + 1e-12
    assert speed >= -math.sqrt(2 * a * max(0.0, tcp_x - lim.tcp_x[0])) - 1e-12
    assert accel <= a
    assert sent.arm_velocity == speed  # the port returns what it really sent
    # ...and logs every clip of more than 1e-12 (Backend._log_clip's rule: hypothesis found v = 5e-324 clipped to 0 at
    # the workspace's end, which the port rightly does not log and this check required, on main too)
    if any(abs(x - y) > 1e-9 for x, y in zip(sent.setpoint, setpoint, strict=True)) or abs(sent.kp - kp) > 1e-12 \
            or abs(speed - v) > 1e-12:
        assert be.clips


def test_configure_sends_the_limits():
    bus, arm = RecordingBus(), ScriptedArm()
    be = HardwareBackend(PROFILE, HW, bus_factory=lambda: bus, arm=arm, sensor=SilentSensor())
    be.connect()
    limits = [oc.decode(a, d) for a, d, _ in bus.frames if oc.split_arbitration_id(a)[1] == oc.CmdId.Set_Limits]
    assert len(limits) == 2
    for m in limits:
        assert m.vel_limit_turns_s == pytest.approx(HW.limits.motor_velocity / (2 * math.pi))
        assert m.current_limit_a == pytest.approx(HW.limits.torque / HW.torque_constant)
