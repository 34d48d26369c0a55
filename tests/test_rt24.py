"""The host loop's per-period work, cheaper and the same (rt24).

On the real-time emulated cell the host's 2 ms loop shares its CPU with ur_rtde's receive threads, the arm's I/O
thread, the emulated drives and the fake UR controller, all above it; what the loop itself spends per period is
time those threads take from its busiest periods (/work/notes/s12/rt24-figures.md). Cut, without the loop doing less
than a cell's host: the cyclic CAN telemetry unpacked with odrive_can's layouts instead of its general decoder, the
setpoint packed likewise, no select before a read of the emulated bus that does not wait, no ur_rtde period token
where the controller's package ends the period, and the controller's per-period kinematics without the parts it
does not use. These tests check that each gives the same values (the bits, for the controller shared with the
simulator); the timing is bench/loop_timing.py's.
"""

from __future__ import annotations

import math
import os
import random
import select
import socket
import time
from types import SimpleNamespace

import numpy as np
import pytest
from test_hardware_limits import SilentSensor
from test_rt19_link import _Recording

from flickctl.domain.port import CellState, Command
from flickctl.domain.profile import load_profile
from flickctl.hardware import odrive_can as oc
from flickctl.hardware.arm import URArm
from flickctl.hardware.config import load_hardware
from flickctl.hardware.emulated import devices
from flickctl.hardware.odrive import FingerMotors
from flickctl.services.controller import ThrowController, ThrowParams

HW = load_hardware("hardware/cell.yaml")


class _ListBus:
    """A python-can bus stand-in: recv hands out the queued messages, send records them."""

    def __init__(self, messages=()):
        self.queue = list(messages)
        self.sent = []

    def recv(self, timeout=None):
        return self.queue.pop(0) if self.queue else None

    def send(self, msg, timeout=None):
        self.sent.append(msg)


def _message(arb: int, data: bytes):
    import can

    return can.Message(arbitration_id=arb, data=data, is_extended_id=False)


def _expected(frames, motors) -> dict[int, dict]:
    """The telemetry odrive_can's general decoder gives for ``frames`` (the poll's rules, written out)."""
    out: dict[int, dict] = {m.node_id: {} for m in motors}
    for arb, data in frames:
        node, _ = oc.split_arbitration_id(arb)
        motor = next((m for m in motors if m.node_id == node), None)
        if motor is None:
            continue
        try:
            m = oc.decode(arb, data)
        except ValueError:
            continue
        t = out[node]
        if isinstance(m, oc.EncoderEstimates):
            t.update(pos_rad=motor.angle_from_turns(m.pos_estimate_turns),
                     vel_rad_s=motor.direction * oc.turns_to_rad(m.vel_estimate_turns_s), encoder_period=7)
        elif isinstance(m, oc.Torques):
            t.update(torque_nm=motor.direction * m.torque_estimate_nm,
                     torque_target_nm=motor.direction * m.torque_target_nm)
        elif isinstance(m, oc.Heartbeat):
            t.update(axis_error=m.axis_error, axis_state=int(m.axis_state), heartbeat_period=7)
    return out


def test_the_polled_telemetry_is_what_odrive_cans_decoder_gives():
    """Both axes' cyclic frames with random values (directions and offsets of both signs), a frame of the wrong
    length, a frame of another command and one of a node that is not ours: the same readings, the same count of
    decode errors, as the general decoder's."""
    rng = random.Random(24)
    motors = tuple(m.model_copy(update={"direction": d, "offset": o}) for m, d, o in
                   zip(HW.motors, (1, -1), (0.3, -1.2), strict=True))
    hw = HW.model_copy(update={"motors": motors})
    frames = []
    for _ in range(50):
        for m in motors:
            frames += [oc.EncoderEstimates(m.node_id, rng.uniform(-3, 3), rng.uniform(-50, 50)).encode(),
                       oc.Torques(m.node_id, rng.uniform(-1, 1), rng.uniform(-1, 1)).encode(),
                       oc.Heartbeat(m.node_id, rng.choice([0, int(oc.ODriveError.WATCHDOG_TIMER_EXPIRED)]),
                                    rng.choice([1, 8, 77]), 0, False).encode()]
    bad = (oc.arbitration_id(motors[0].node_id, oc.CmdId.Get_Torques), b"\x00" * 6)  # 6 bytes: refused
    other = oc.Iq(motors[1].node_id, 0.5, 0.25).encode()  # another telemetry message: not used
    stranger = oc.EncoderEstimates(9, 1.0, 1.0).encode()  # not one of our nodes
    frames += [bad, other, stranger]
    rng.shuffle(frames)
    m = FingerMotors(_ListBus([_message(a, d) for a, d in frames]), hw)
    m.period = 7
    used = m.poll()
    want = _expected(frames, motors)
    assert used == 300
    assert m.decode_errors == 1
    for node, fields in want.items():
        tel = m.telemetry[node]
        for name, value in fields.items():
            assert getattr(tel, name) == value, (node, name)


def test_the_setpoint_frames_are_odrive_cans_set_input_pos_bytes():
    rng = random.Random(7)
    bus = _ListBus()
    m = FingerMotors(bus, HW)
    for _ in range(200):
        angles = (rng.uniform(-4, 4), rng.uniform(-4, 4))
        bus.sent.clear()
        m.set_setpoint(angles)
        want = [oc.set_input_pos(mm.node_id, mm.turns_from_angle(a), 0.0, 0.0) for mm, a in
                zip(HW.motors, angles, strict=True)]
        assert [(msg.arbitration_id, bytes(msg.data)) for msg in bus.sent] == want
        assert list(m.sent)[-2:] == want
    with pytest.raises(ValueError, match="input_pos_turns"):
        m.set_setpoint((math.nan, 0.0))
    with pytest.raises(ValueError, match="float32"):
        m.set_setpoint((1e40, 0.0))


def test_a_read_of_the_emulated_bus_that_does_not_wait_makes_no_select(monkeypatch):
    """The loop's per-period read (timeout 0) goes straight to the socket; a read with a timeout still waits."""
    a, b = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    cell = SimpleNamespace(devices=SimpleNamespace(pid=0, exit_reason=lambda: "gone"), can_tx_error=None)
    bus = devices._devices_bus_type()(cell, a)
    try:
        arb, data = oc.Torques(0, 0.1, 0.2).encode()
        b.send(devices._pack(arb, data))
        real = select.select
        calls = []

        def counting(*args):
            calls.append(args)
            return real(*args)

        monkeypatch.setattr(devices.select, "select", counting)
        msg = bus.recv(timeout=0.0)
        assert msg is not None and msg.arbitration_id == arb and bytes(msg.data) == data
        assert bus.recv(timeout=0.0) is None
        assert calls == []
        t0 = time.perf_counter()
        assert bus.recv(timeout=0.05) is None  # waits (with select) for the timeout
        assert time.perf_counter() - t0 >= 0.04 and len(calls) >= 1
    finally:
        bus.shutdown()
        a.close()
        b.close()


class _Controller(_Recording):
    """ur_rtde's two interfaces, scripted (test_rt19_link's), recording the control calls; ``timestamps`` False: the
    receive interface has none to give."""

    def __init__(self, timestamps: bool = True):
        super().__init__()
        self.timestamps = timestamps

    def getTimestamp(self) -> float:  # noqa: N802 - ur_rtde's name
        if not self.timestamps:
            raise RuntimeError("no data received yet")
        return super().getTimestamp()


@pytest.mark.parametrize("timestamps", [True, False])
def test_a_period_ended_by_the_controllers_package_takes_no_ur_rtde_period_token(timestamps):
    """With the I/O thread the controller's next package ends the period, and ur_rtde's initPeriod token is never
    read: no call for it. Where there is no timestamp to wait on, ur_rtde's waitPeriod ends the period, with the
    token from initPeriod, as before."""
    ctl = _Controller(timestamps)
    arm = URArm("h", 200.0, control_factory=lambda h, f: ctl, receive_factory=lambda h, f: ctl, io_thread=True)
    arm.connect()
    try:
        arm.prepare()
        ctl.calls.clear()
        for _ in range(5):
            tok = arm.start_period()
            arm.wait_period(tok)
        periods = [c for c in ctl.calls if c in ("initPeriod", "waitPeriod")]
    finally:
        arm.disconnect()
    assert periods == ([] if timestamps else ["initPeriod", "waitPeriod"] * 5)


def _controller() -> ThrowController:
    lp = load_profile("profiles/lab.yaml")
    from flickctl.domain.setup import throw_setup

    params = ThrowParams(math.radians(25), math.radians(-10), 0.85)
    setup, far_x = throw_setup(lp.profile, "disc24", params.alpha_i, 0)
    return ThrowController(lp.profile, params, setup, far_x)


def test_the_controllers_fingertip_and_logged_angles_are_the_kinematics_bits():
    """The controller is the simulator's too: its fingertip x and its logged (α, δ) are FiveBarKinematics.edge's x and
    config_from_motors's, to the last bit, for floats and numpy floats (the plant's readings) alike."""
    ctl = _controller()
    kin = ctl.kin
    rng = np.random.default_rng(24)
    for k in range(3000):
        t1, t2, x = rng.uniform(-3.5, 3.5), rng.uniform(-3.5, 3.5), rng.uniform(-0.6, 0.6)
        pos = (float(t1), float(t2)) if k % 2 else (np.float64(t1), np.float64(t2))
        s = CellState(0.1, float(x), 0.5, pos, (0.0, 0.0), (0.0, 0.0), None)
        ex, _ = kin.edge(*pos)
        assert ctl.tip_x(s) == x + float(ex)
        c1, c2 = rng.uniform(-3.5, 3.5, 2)
        cmd = Command(0.5, (np.float64(c1), np.float64(c2)) if k % 3 else (float(c1), float(c2)), 12.0, 0.1)
        ctl.log.rows.clear()
        ctl._log(s, 0.0, cmd)
        row = ctl.log.rows[0]
        a, d = kin.config_from_motors(*pos)
        ca, cd = kin.config_from_motors(*cmd.setpoint)
        assert (row.alpha, row.delta, row.cmd_alpha, row.cmd_delta) == (float(a), float(d), float(ca), float(cd))
        assert all(type(v) is float for v in (row.alpha, row.delta, row.cmd_alpha, row.cmd_delta))


# -- the first-period ODrive watchdog trip (a heartbeat from before Clear_Errors) -----------------------------------

class _Drives:
    """The finger's two ODrives on a scripted CAN bus, cycling when the host's period waits for the controller's
    package (:class:`_PackageArm`), as the real-time cell's drives do between two of the host's reads: each cycle
    takes the host's frames, then sends each axis's encoder, torque and heartbeat frames. Two ways a cycle can go,
    both seen in the real-time cell (rt24's trace of the host's CAN traffic, /work/notes/s12/rt24-figures.md): the
    cycle in which a Clear_Errors arrives sends a heartbeat from before it took the clear (it was on its way
    already), and a host period that ends before the drives' next cycle sees no cycle at all (``skip``)."""

    def __init__(self, hw, pose):
        self.hw = hw
        self.pose = pose  # the motor angles the encoders report
        self.inbox: list = []
        self.outbox: list = []
        self.state = {m.node_id: [int(oc.AxisState.IDLE), 0] for m in hw.motors}  # node -> [state, error]
        self.skip = 0
        self.refuse_clear = False  # a drive whose lapse stays (e.g. the clear never reaches it)

    # the python-can bus
    def send(self, msg, timeout=None):
        self.inbox.append((msg.arbitration_id, bytes(msg.data)))

    def recv(self, timeout=None):
        return self.outbox.pop(0) if self.outbox else None

    def shutdown(self):
        pass

    def cycle(self) -> None:
        if self.skip:
            self.skip -= 1
            return
        clearing = any(oc.split_arbitration_id(a)[1] == oc.CmdId.Clear_Errors for a, _ in self.inbox)
        if clearing:  # this cycle's heartbeats were sent before the clear was taken
            self._report()
        for arb, data in self.inbox:
            m = oc.decode(arb, data)
            st = self.state[m.node_id]
            if isinstance(m, oc.ClearErrors) and not self.refuse_clear:
                st[1] = 0
            elif isinstance(m, oc.SetAxisState) and not st[1]:
                st[0] = int(m.requested_state)
        self.inbox.clear()
        if not clearing:
            self._report()

    def lapse(self) -> None:
        """What the drives' watchdogs do when no setpoint comes after a throw: idle, WATCHDOG_TIMER_EXPIRED."""
        for st in self.state.values():
            st[:] = [int(oc.AxisState.IDLE), int(oc.ODriveError.WATCHDOG_TIMER_EXPIRED)]

    def _report(self) -> None:
        for m, angle in zip(self.hw.motors, self.pose, strict=True):
            state, error = self.state[m.node_id]
            for arb, data in (oc.EncoderEstimates(m.node_id, m.turns_from_angle(angle), 0.0).encode(),
                              oc.Torques(m.node_id, 0.0, 0.0).encode(),
                              oc.Heartbeat(m.node_id, error, state, 0, False).encode()):
                self.outbox.append(_message(arb, data))


class _PackageArm:
    """An arm whose period ends on the controller's package; the drives cycle in each wait for it."""

    def __init__(self, drives: _Drives):
        self.drives = drives
        self.t = 0.0
        self.connected = False

    def connect(self):
        self.connected = True

    def disconnect(self):
        self.connected = False

    def prepare(self):
        pass

    def start_period(self):
        return None

    def wait_period(self, token):
        self.drives.cycle()
        self.t += 0.002
        return 0.002

    def read(self):
        from flickctl.hardware.arm import ArmState

        return ArmState(0.0, 0.0, self.t)

    def command_speed_x(self, v, a):
        pass

    def kick_watchdog(self):
        pass

    def stop(self, a):
        pass

    def healthy(self):
        return True


class _World:
    realtime = True
    flight = None

    def reset(self, setup):
        pass


def _backend(drives: _Drives):
    from flickctl.hardware.adapter import HardwareBackend

    be = HardwareBackend(load_profile("profiles/lab.yaml").profile, HW, bus_factory=lambda: drives,
                         arm=_PackageArm(drives), sensor=SilentSensor(), world=_World())
    be.connect()
    drives.cycle()  # the configuration taken
    return be


def _setup():
    from flickctl.domain.setup import throw_setup

    return throw_setup(load_profile("profiles/lab.yaml").profile, "disc24", math.radians(25), 0)[0]


def test_a_heartbeat_from_before_the_clear_does_not_stop_the_throw_in_its_first_period():
    """Between two throws the drives' watchdogs lapse (no setpoints), and the next reset clears them. The heartbeat
    of the drives' cycle that took the clear was sent before it, and reached the host after the clear; when the
    throw's first period then ended before the drives' next cycle, the first check read that heartbeat and stopped
    the throw on WATCHDOG_TIMER_EXPIRED (a real ODrive's cyclic heartbeat is as old). The reset reads until the
    heartbeats show the clear."""
    from flickctl.domain.port import SafetyStop

    setup = _setup()
    drives = _Drives(HW, setup.start_motor_pos)
    be = _backend(drives)
    drives.lapse()
    be.reset(setup)
    drives.skip = 1  # the throw's first period ends before the drives' next cycle
    try:
        be.step()
    except SafetyStop as e:
        pytest.fail(f"the throw stopped in its first period: {e.reason}")
    drives.cycle()  # and the drives then run in closed loop, cleared
    assert all(drives.state[m.node_id] == [int(oc.AxisState.CLOSED_LOOP_CONTROL), 0] for m in HW.motors)


def test_a_lapse_the_clear_does_not_lift_refuses_the_throw_naming_the_drive():
    from flickctl.errors import BackendError

    setup = _setup()
    drives = _Drives(HW, setup.start_motor_pos)
    be = _backend(drives)
    drives.lapse()
    drives.refuse_clear = True
    with pytest.raises(BackendError, match=r"node 0 \(proximal\), node 1 \(crank\): WATCHDOG_TIMER_EXPIRED still"):
        be.reset(setup)


def test_the_receive_interface_subscribes_to_what_the_arm_reads(monkeypatch):
    """URArm's receive interface asks the controller for the three outputs it reads, not ur_rtde's default of every
    output (about 1,180 bytes a package at 500 Hz, parsed on the host's CPU): on a cell (ur_rtde's own class) and on
    the emulated cell (URLink's factory)."""
    import rtde_receive

    from flickctl.hardware import arm as arm_mod
    from flickctl.hardware.emulated.ur_link import URLink

    made = []

    class _Receive:
        def __init__(self, *args):
            made.append(args)

        def __getattr__(self, name):
            return lambda *a: True

    link = URLink(lockstep=True)
    try:
        monkeypatch.setattr(rtde_receive, "RTDEReceiveInterface", _Receive)
        ctl = _Controller()
        arm = URArm("h", 500.0, control_factory=lambda h, f: ctl, io_thread=False)
        arm.connect()
        arm.disconnect()
        link.receive_factory(link.host, 500.0)
    finally:
        monkeypatch.undo()
        link.close()
    want = list(arm_mod.RECEIVE_VARIABLES)
    assert made == [("h", 500.0, want), (link.host, 500.0, want)]


def test_the_fake_ur_serves_the_arms_recipe():
    """The fake controller answers ur_rtde's receive interface with the arm's three outputs."""
    from flickctl.hardware.emulated.ur_link import URLink

    link = URLink(lockstep=True)
    try:
        r = link.receive_factory(link.host, 500.0)
        for _ in range(3):
            link.cycle_begin()
            link.cycle_end()
        pose, speed, t = r.getActualTCPPose(), r.getActualTCPSpeed(), r.getTimestamp()
        r.disconnect()
    finally:
        link.close()
    assert len(pose) == 6 and len(speed) == 6 and t > 0.0


def test_the_host_reads_whether_the_object_is_in_flight_without_a_request_to_the_devices_process(monkeypatch):
    """From a throw's end until the object lands, the host's loop asks every period whether it is in flight; the
    world publishes it after each step and the host reads it there, with no request (a request's answer waited for
    the devices process's GIL, held through each plant step). A devices process that has exited is still named."""
    from flickctl.errors import BackendError
    from flickctl.hardware.emulated.emulator import EmulatedCell

    cell = EmulatedCell(load_profile("profiles/lab.yaml").profile, HW, realtime=True)
    try:
        assert cell.object_in_flight() is None  # no throw set up yet
        cell.reset(_setup())
        asked = []
        real = cell.devices.request

        def request(op, *args, **kw):
            asked.append(op)
            return real(op, *args, **kw)

        monkeypatch.setattr(cell.devices, "request", request)
        assert cell.object_in_flight() is False  # held at the throw's start, on the finger
        assert asked == []
        cell.devices.kill()
        deadline = time.monotonic() + 10.0
        while cell.devices.alive and time.monotonic() < deadline:
            time.sleep(0.01)
        with pytest.raises(BackendError, match=r"devices process \(pid \d+\) was killed by SIGKILL"):
            cell.object_in_flight()
    finally:
        cell.close()


def test_the_in_flight_byte_round_trips():
    flag = devices._InFlight.create()
    other = devices._InFlight(os.dup(flag.fd))  # the devices process's mapping of the same memfd
    try:
        assert flag.read() is None
        for v in (True, False, None, True):
            other.write(v)
            assert flag.read() is v
    finally:
        other.close()
        flag.close()
