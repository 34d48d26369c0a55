"""Hardware cleanup (issue 11, item 8): a failed connect closes what it opened, disconnect and the safe stop halt the
arm and the motors in separate guarded steps, the move to a throw's start has deadlines, and reset ramps the finger.

Every check is made on the emulated devices (the virtual CAN bus's channel table, the RTDE stand-in, the emulated
ODrive axes' received frames), not on the backend's own idea of what it did.
"""

from __future__ import annotations

import logging
import math

import pytest
from can.interfaces import virtual

from flickctl.domain.kinematics import FiveBarKinematics
from flickctl.domain.port import CONTROL_PERIOD
from flickctl.domain.profile import load_profile
from flickctl.errors import BackendError
from flickctl.hardware import odrive_can as oc
from flickctl.hardware.adapter import APPROACH_SPEED_MPS, REDUCED_SPEED_MPS, ConnectError
from flickctl.hardware.config import load_hardware
from flickctl.hardware.emulated.emulator import BenchCell, EmulatedCell
from flickctl.services.controller import throw_setup

LP = load_profile("profiles/lab.yaml")
PROFILE = LP.profile
HW = load_hardware("hardware/cell.yaml")
SETUP, _ = throw_setup(PROFILE, "disc24", math.radians(25))
RUN_UP_X = SETUP.tcp_x0 - SETUP.tcp_v0**2 / (2 * PROFILE.arm.max_acceleration)
LOGGER = "flickctl.hardware.adapter"


def open_queues(channel: str) -> int:
    """How many python-can virtual buses are open on ``channel`` (each open bus holds one queue there)."""
    with virtual.channels_lock:
        return len(virtual.channels.get(channel, []))


@pytest.fixture
def cell():
    c = EmulatedCell(PROFILE, HW)
    yield c
    c.close()


def recorder(calls: list, name: str, fn):
    def wrapped(*args, **kwargs):
        calls.append(name)
        return fn(*args, **kwargs)

    return wrapped


# -- connect ---------------------------------------------------------------------------------------------------------

def test_a_connect_the_arm_refuses_leaves_no_open_bus(cell):
    backend = cell.make_backend()
    cell.rtde.refuse("RTDEControlInterface", "Connection refused")
    assert open_queues(cell.channel) == 1  # the emulated devices' end only
    with pytest.raises(ConnectError) as info:
        backend.connect()
    err = info.value
    assert err.device == "arm" and err.field == "arm"
    assert "cannot connect the arm" in err.message and "Connection refused" in err.message
    assert "\n" not in err.message
    assert backend.connected is False
    assert open_queues(cell.channel) == 1  # the host's bus was shut down
    assert not backend.sensor.is_open and not backend.arm.connected
    cell.rtde.refuse("RTDEControlInterface", None)
    backend.connect()  # nothing half-open stands in the way of the next try
    assert backend.connected and open_queues(cell.channel) == 2
    backend.disconnect()
    assert open_queues(cell.channel) == 1


def test_a_connect_that_fails_last_closes_everything_in_reverse_order(cell, caplog, monkeypatch):
    backend = cell.make_backend()
    calls: list[str] = []
    monkeypatch.setattr(backend.sensor, "close", recorder(calls, "sensor", backend.sensor.close))
    monkeypatch.setattr(backend.arm, "disconnect", recorder(calls, "arm", backend.arm.disconnect))
    make_bus = backend._bus_factory

    def bus_factory():
        bus = make_bus()
        bus.shutdown = recorder(calls, "bus", bus.shutdown)
        return bus

    backend._bus_factory = bus_factory
    cell.can_tx_error = "Transmit buffer full"  # configuring the ODrives is the first CAN traffic
    with caplog.at_level(logging.ERROR, logger=LOGGER), pytest.raises(ConnectError) as info:
        backend.connect()
    assert info.value.device == "ODrive motors"
    assert "Transmit buffer full" in info.value.message
    assert calls == ["sensor", "arm", "bus"]
    assert backend.connected is False and open_queues(cell.channel) == 1
    assert [c[0] for c in cell.rtde.calls].count("disconnect") == 2  # both of the arm's interfaces were released
    # the idle of the undo failed too (the bus still refuses): logged, and named in the error
    assert any("idling the motors failed" in r.getMessage() and "Transmit buffer full" in r.getMessage()
               for r in caplog.records)
    assert "while closing: idling the motors" in info.value.message


# -- disconnect ------------------------------------------------------------------------------------------------------

def test_disconnect_stops_the_arm_even_when_idle_raises(cell, caplog, monkeypatch):
    backend = cell.make_backend()
    backend.connect()
    backend.arm.command_speed_x(0.2, 1.0)
    backend.arm._io.wait_idle(1.0)
    n = len(cell.rtde.calls)
    cell.can_tx_error = "Transmit buffer full"
    with caplog.at_level(logging.ERROR, logger=LOGGER):
        backend.disconnect()
    # the stop: speedL(0) at the profile's deceleration limit (from the I/O thread), then the script stopped
    after = list(cell.rtde.calls)[n:]
    assert ("speedL", [0.0] * 6, PROFILE.arm.max_acceleration, CONTROL_PERIOD) in after
    assert [c[0] for c in after].index("speedL") < [c[0] for c in after].index("stopScript")
    assert any(r.levelno == logging.ERROR and "idling the motors failed" in r.getMessage()
               and "Transmit buffer full" in r.getMessage() for r in caplog.records)
    assert backend.connected is False
    assert open_queues(cell.channel) == 1  # and the bus was still closed


def refuse_arm_stop(backend, monkeypatch) -> None:
    """The arm's stop fails as ur_rtde reports a stopped script (the driver's stop with its I/O thread only hands
    speedL(0) to that thread, so the failure is put on the driver's call itself)."""
    def stop(decel):
        raise BackendError("UR arm at 192.0.2.1: speedL failed: RTDE control script is not running!")

    monkeypatch.setattr(backend.arm, "stop", stop)


def test_disconnect_idles_the_motors_even_when_the_arm_stop_raises(cell, caplog, monkeypatch):
    backend = cell.make_backend()
    backend.connect()
    backend.motors.enable()
    cell._drain_commands()
    assert all(a.state == oc.AxisState.CLOSED_LOOP_CONTROL for a in cell.axes.values())
    refuse_arm_stop(backend, monkeypatch)
    with caplog.at_level(logging.ERROR, logger=LOGGER):
        backend.disconnect()
    cell._drain_commands()
    assert all(a.state == oc.AxisState.IDLE for a in cell.axes.values())
    assert any("stopping the arm failed" in r.getMessage() and "RTDE control script is not running!" in r.getMessage()
               for r in caplog.records)
    assert backend.connected is False and open_queues(cell.channel) == 1


def test_the_safe_stop_idles_the_motors_even_when_the_arm_stop_raises(cell, caplog, monkeypatch):
    backend = cell.make_backend()
    try:
        backend.connect()
        backend.motors.enable()
        cell._drain_commands()
        refuse_arm_stop(backend, monkeypatch)
        with caplog.at_level(logging.ERROR, logger=LOGGER):
            backend.safe_stop("test")
        cell._drain_commands()
        assert all(a.state == oc.AxisState.IDLE for a in cell.axes.values())
        assert any("stopping the arm failed" in r.getMessage() for r in caplog.records)
    finally:
        monkeypatch.undo()
        backend.disconnect()


# -- before a throw: the arm's move and the finger's ramp (the real-cell path, on the plant-free bench) ------------

@pytest.fixture
def bench_factory():
    made = []

    def make(**kw):
        b = BenchCell(PROFILE, HW, **kw)
        made.append(b)
        return b

    yield make
    for b in made:
        b.close()


def test_the_move_to_the_start_past_its_deadline_stops_the_arm_and_raises(bench_factory, monkeypatch):
    bench = bench_factory(finger_at=SETUP.start_motor_pos, arm_x0=RUN_UP_X - 0.02)
    bench.rtde.stalled = True  # commands are taken, the arm does not move
    backend = bench.make_backend()
    deadline = backend.move_deadline(0.02)
    with backend:
        with pytest.raises(BackendError) as info:
            backend.reset(SETUP)
        elapsed = len(bench.arm_speeds) * CONTROL_PERIOD  # the bench's periods (the controller's clock also ran
        # free while ur_rtde's setWatchdog waited for it)
        assert "did not reach the run-up point" in info.value.message and "deadline" in info.value.message
        assert deadline <= elapsed <= deadline + 5 * CONTROL_PERIOD  # gave up at the deadline, not before or long after
        backend.arm._io.wait_idle(1.0)
        bench.period()  # the controller reads the stop: speedL(0) at the profile's deceleration
        assert bench.rtde.target_speed_mps == 0.0
        assert bench.rtde.target_accel_mps2 == PROFILE.arm.max_acceleration
        # it never went on from where the arm stood: no run-up was commanded
        assert max(abs(v) for v in bench.arm_speeds) <= APPROACH_SPEED_MPS + 1e-12
        bench._on_period(0.0)
        assert all(a.state == oc.AxisState.IDLE for a in bench.axes.values())


def test_reset_ramps_the_finger_from_its_measured_pose_within_the_speed_limit(bench_factory):
    start = SETUP.start_motor_pos
    rest = (start[0] + 0.6, start[1] - 0.4)
    bench = bench_factory(finger_at=rest, arm_x0=RUN_UP_X - 0.01)
    backend = bench.make_backend()
    with backend:
        state = backend.reset(SETUP)
    sp = bench.setpoints
    # closed loop came on at the measured pose: the last setpoint before the enable frame is where the finger was
    for m, r in zip(HW.motors, rest, strict=True):
        rx = bench.axes[m.node_id].received
        enable = next(i for i, f in enumerate(rx) if isinstance(f, oc.SetAxisState)
                      and f.requested_state == oc.AxisState.CLOSED_LOOP_CONTROL)
        before = [f for f in rx[:enable] if isinstance(f, oc.SetInputPos)]
        assert m.angle_from_turns(before[-1].input_pos_turns) == pytest.approx(r, abs=1e-5)
    # the first period in closed loop is one ramp step away from there
    first_step = max(abs(a - b) for a, b in zip(sp[0], rest, strict=True))
    assert first_step <= backend.finger_ramp_speed * CONTROL_PERIOD + 1e-5
    assert sp[-1] == pytest.approx(start, abs=1e-5)
    kin = FiveBarKinematics.from_finger(PROFILE.finger)
    edges = [kin.edge(*p) for p in sp]
    for p0, p1, e0, e1 in zip(sp, sp[1:], edges, edges[1:], strict=False):
        for a0, a1 in zip(p0, p1, strict=True):  # each motor within the port's velocity limit
            assert abs(a1 - a0) <= HW.limits.motor_velocity * CONTROL_PERIOD + 1e-6
        # the blade's edge within the reduced speed (the setpoints are float32 turns on the wire: 1e-6 rad slack)
        assert math.hypot(e1[0] - e0[0], e1[1] - e0[1]) / CONTROL_PERIOD <= REDUCED_SPEED_MPS * (1 + 1e-3)
    ramp_periods = (max(abs(s - r) for s, r in zip(start, rest, strict=True))
                    / (backend.finger_ramp_speed * CONTROL_PERIOD))
    reached = next(i for i, p in enumerate(sp) if p == pytest.approx(start, abs=1e-5))
    assert reached >= ramp_periods - 1  # a ramp, not a jump
    # the arm stood still while the finger ramped, then moved no faster than its pace and the approach speed
    assert all(v == 0.0 for v in bench.arm_speeds[:reached])
    assert max(abs(v) for v in bench.arm_speeds) <= max(APPROACH_SPEED_MPS, SETUP.tcp_v0) + 1e-12
    assert state.tcp_x >= SETUP.tcp_x0 and state.tcp_v == pytest.approx(SETUP.tcp_v0, abs=1e-9)
    assert state.motor_pos == pytest.approx(start, abs=1e-5)


def test_reset_refuses_when_the_finger_pose_cannot_be_read(bench_factory):
    bench = bench_factory(finger_at=SETUP.start_motor_pos, arm_x0=RUN_UP_X)
    backend = bench.make_backend()
    with backend:
        bench._emit()  # one round of telemetry reaches the host...
        backend.motors.poll()
        assert all(t.pos_rad is not None for t in backend.motors.telemetry.values())
        bench._emit = lambda: None  # ...then the ODrives fall silent (CAN unplugged on the motors' side)
        with pytest.raises(BackendError) as info:
            backend.reset(SETUP)
        assert "no encoder frame from node 0 (proximal), node 1 (crank)" in info.value.message
        assert not any(isinstance(f, oc.SetAxisState) and f.requested_state == oc.AxisState.CLOSED_LOOP_CONTROL
                       for a in bench.axes.values() for f in a.received)


# -- the drivers' own handlers: narrow, and logged -------------------------------------------------------------------

def test_a_port_that_fails_to_close_is_logged_not_raised(caplog):
    from flickctl.hardware.ir_sensor import IRSensor

    class DeadPort:
        def close(self):
            raise OSError(5, "Input/output error")

    sensor = IRSensor("/dev/ttyACM9")
    sensor._serial = DeadPort()
    with caplog.at_level(logging.WARNING, logger="flickctl.hardware.ir_sensor"):
        sensor.close()
    assert not sensor.is_open
    assert any("close failed" in r.getMessage() and "Input/output error" in r.getMessage() for r in caplog.records)

    class Buggy:
        def close(self):
            raise ZeroDivisionError("a bug, not a dead port")

    sensor._serial = Buggy()
    with pytest.raises(ZeroDivisionError):  # only a port's failure is swallowed
        sensor.close()


def test_a_health_check_that_raises_is_logged_and_unhealthy(caplog, monkeypatch):
    from flickctl.hardware.arm import URArm

    class Interface:  # answers like ur_rtde does when all is well
        def isConnected(self):  # noqa: N802
            return True

        def isProgramRunning(self):  # noqa: N802
            return True

    rtde = Interface()
    arm = URArm("10.0.0.2", control_factory=lambda h, f: rtde, receive_factory=lambda h, f: rtde)
    arm.connect()

    def broken():
        raise RuntimeError("RTDE receive interface is not connected")

    monkeypatch.setattr(rtde, "isConnected", broken)
    with caplog.at_level(logging.WARNING, logger="flickctl.hardware.arm"):
        assert arm.healthy() is False
    assert any("health check failed" in r.getMessage() and "is not connected" in r.getMessage()
               for r in caplog.records)
