"""The arm driver against a protocol-level UR (issue 19): the *real* ur_rtde 1.6.5 library over loopback, talking to
:mod:`flickctl.hardware.emulated.fake_ur`, which models the controller's cycle and ur_rtde's control script.

Each test starts its own fake controller (its own process and loopback address, so tests run in parallel). Real
time: ur_rtde paces its loop on the wall clock, and the fake cycles every 2 ms of wall time.
"""

from __future__ import annotations

import math
import time

import pytest
import rtde_control  # ur-rtde 1.6.5, a test dependency (the test extra): missing, this module errors, never skips

from flickctl.domain.port import SafetyStop
from flickctl.domain.profile import load_profile
from flickctl.hardware import odrive_can as oc
from flickctl.hardware.adapter import HardwareBackend
from flickctl.hardware.arm import URArm
from flickctl.hardware.config import load_hardware
from flickctl.hardware.emulated.emulator import BenchCell
from flickctl.hardware.emulated.fake_ur import FakeURProcess
from flickctl.hardware.ir_sensor import IRSensor
from flickctl.services.controller import throw_setup

PROFILE = load_profile("profiles/lab.yaml").profile
HW = load_hardware("hardware/cell.yaml")
SETUP, _ = throw_setup(PROFILE, "disc24", math.radians(25))
RUN_UP_X = SETUP.tcp_x0 - SETUP.tcp_v0**2 / (2 * PROFILE.arm.max_acceleration)
F = HW.arm.frequency


@pytest.fixture
def fake():
    ur = FakeURProcess()
    yield ur
    ur.close()


def make_arm(ur, **kw) -> URArm:
    kw.setdefault("watchdog_min_frequency", HW.arm.watchdog_frequency)
    return URArm(ur.host, F, **kw)


def speeds(n: int) -> list[float]:
    return [0.2 + 0.0005 * k for k in range(n)]  # all different, so each one can be found at the controller


@pytest.mark.realtime
def test_every_speed_target_reaches_the_controller(fake):
    # timing relaxed for a shared test machine (its scheduling gaps reach 10 ms): the loop may wait up to 20 ms for
    # the controller's cycle, the watchdog allows 100 ms, the idle hold starts after 80 ms of silence. What is
    # tested is that no command overwrites another.
    arm = make_arm(fake, watchdog_min_frequency=10.0, sync_wait_periods=10.0, stall_s=0.1, hold_after_periods=40)
    with arm:
        arm.prepare()
        for v in speeds(500):
            tok = arm.start_period()
            arm.read()
            arm.command_speed_x(v, 4.0)
            arm.wait_period(tok)
        # the loop's period ends on the controller's next package, not once the last command was surely read:
        # let the controller run the cycles that read it
        time.sleep(0.02)
        seen = {round(t, 9) for _, t in fake.speed_targets}
        got = sum(round(v, 9) in seen for v in speeds(500))
        assert got == 500, f"{got} of 500 speed targets reached the controller"
        assert not fake.watchdog_tripped


def test_a_kick_after_each_speedL_loses_speed_targets(fake):
    """What the driver did before issue 19, straight through ur_rtde: the kick writes NO_CMD over the speedL."""
    c = rtde_control.RTDEControlInterface(fake.host, F)
    try:
        for v in speeds(200):
            t = c.initPeriod()
            c.speedL([v, 0, 0, 0, 0, 0], 4.0, 1.0 / F)
            c.kickWatchdog()
            c.kickWatchdog()
            c.waitPeriod(t)
        seen = {round(t, 9) for _, t in fake.speed_targets}
        got = sum(round(v, 9) in seen for v in speeds(200))
        assert got < 150, f"{got} of 200 got through despite the kicks"
    finally:
        c.stopScript()
        c.disconnect()


def loop(arm: URArm, n: int, v: float = 0.05) -> None:
    for _ in range(n):
        tok = arm.start_period()
        arm.read()
        arm.command_speed_x(v, 1.0)
        arm.wait_period(tok)


@pytest.mark.realtime
def test_idle_gaps_before_the_first_throw_and_between_throws_trip_nothing(fake):
    # the watchdog at 25 Hz (40 ms) instead of 125 Hz: this shared test machine deschedules a process for 10 ms and
    # more; what is tested is that nothing needs the host's loop to run during an idle gap
    arm = make_arm(fake, watchdog_min_frequency=25.0, stall_s=0.1)
    with arm:
        time.sleep(2.0)  # connect, then 2 s without a command (opening the sensor, planning, ...)
        assert fake.program_running and not fake.watchdog_tripped
        arm.prepare()
        assert fake.watchdog_frequency == 25.0
        loop(arm, 100)
        arm.stop(1.0)
        time.sleep(2.0)  # between two throws
        assert not fake.watchdog_tripped
        arm.prepare()  # uploads the script again if the idle disarm stopped it, and re-arms the watchdog
        assert fake.program_running
        loop(arm, 100)
        assert not fake.watchdog_tripped and arm.healthy()


@pytest.mark.realtime
def test_the_watchdog_stops_the_program_when_the_loop_dies(fake):
    """The controller side of the watchdog: a host that stops sending (its I/O thread gone) is stopped in 8 ms."""
    arm = make_arm(fake, io_thread=False)  # inline: no I/O thread holds the arm when the loop stops
    with arm:
        arm.prepare()
        loop(arm, 50, v=0.3)
        time.sleep(0.2)
        assert fake.watchdog_tripped and not fake.program_running
        assert fake.tcp[1] == pytest.approx(0.0)
        assert not arm.healthy()


def test_speed_stop_blocks_in_ur_rtde_until_the_arm_is_at_rest(fake):
    c = rtde_control.RTDEControlInterface(fake.host, F)
    try:
        for _ in range(400):
            t = c.initPeriod()
            c.speedL([1.0, 0, 0, 0, 0, 0], 4.0, 1.0 / F)
            c.waitPeriod(t)
        assert fake.tcp[1] == pytest.approx(1.0)
        t0 = time.perf_counter()
        assert c.speedStop(4.0)
        took = time.perf_counter() - t0
        assert took >= 0.9 * 1.0 / 4.0  # v/a
        assert fake.tcp[1] == 0.0
    finally:
        c.stopScript()
        c.disconnect()


# -- the backend against the fake: trips ---------------------------------------------------------------------------

class _BenchArm(URArm):
    """URArm that, after each period, lets the bench's emulated CAN and IR devices run theirs (they have no clock)."""

    bench: BenchCell

    def wait_period(self, token):
        dt = super().wait_period(token)
        self.bench._on_period(dt)
        return dt


# the guards that are not under test relaxed for a shared test machine (its scheduling gaps reach 10 ms): missed
# deadlines, the silence of the emulated encoders and sensor (they answer in the host's own loop), the emulated
# ODrives' watchdog (it counts the host's wall-clock periods), the RTDE watchdog. The guard under test, the
# timestamp watch, gets one period more than the cell (4), so that the machine's own stalls before the fault do not
# trip it; the control call stall at 50 ms.
RELAXED = HW.model_copy(update={"watchdog": HW.watchdog.model_copy(update={
    "max_missed_deadlines": 10_000, "encoder_timeout_periods": 5, "sensor_stale_periods": 5, "odrive_timeout": 0.1,
    "arm_stale_periods": 4})})


@pytest.fixture
def bench_backend(fake):
    fake.set_tcp(RUN_UP_X, 0.0)
    bench = BenchCell(PROFILE, RELAXED, finger_at=SETUP.start_motor_pos, arm_x0=RUN_UP_X)
    arm = _BenchArm(fake.host, F, x_axis=HW.arm.x_axis, x_origin=HW.arm.x_origin, watchdog_min_frequency=10.0,
                    stall_s=0.05)
    arm.bench = bench
    sensor = IRSensor(bench.sensor.port, baudrate=HW.sensor.baudrate, stale_after_s=0.05)
    backend = HardwareBackend(PROFILE, RELAXED, bus_factory=bench.host_bus, arm=arm, sensor=sensor)
    yield backend, bench
    if fake.frozen:
        fake.unfreeze()  # let ur_rtde's own threads finish their reconnect attempts before it is closed
    backend.disconnect()
    bench.close()


def run_until_trip(backend, fault, at_period: int = 50, limit: int = 400) -> tuple[int, SafetyStop]:
    backend.reset(SETUP)
    for k in range(limit):
        if k == at_period:
            fault()
        backend.send_hold()
        try:
            backend.step()
        except SafetyStop as stop:
            return k - at_period + 1, stop
    raise AssertionError(f"no trip within {limit} periods")


def motors_idle(bench) -> bool:
    bench._on_period(0.0)  # the emulated axes take the frames waiting on the bus
    return all(a.state == oc.AxisState.IDLE for a in bench.axes.values())


@pytest.mark.realtime
def test_a_frozen_controller_trips_within_5_periods(bench_backend, fake):
    backend, bench = bench_backend
    periods, stop = run_until_trip(backend, fake.freeze)
    assert periods <= 5, f"tripped {periods} periods after the freeze: {stop.reason}"
    assert "timestamp" in stop.reason
    assert motors_idle(bench)


def _dropped_link_scenario() -> None:
    """Run in a child process by the test below: after a lost link, ur_rtde 1.6.5's own threads reconnect and its
    calls can block the interpreter for a long time (seen here: waitPeriod and the I/O thread's call both stuck),
    so the scenario reports its result and leaves with os._exit, and the test bounds it with a timeout."""
    import json
    import os

    fake = FakeURProcess()
    fake.set_tcp(RUN_UP_X, 0.0)
    bench = BenchCell(PROFILE, RELAXED, finger_at=SETUP.start_motor_pos, arm_x0=RUN_UP_X)
    arm = _BenchArm(fake.host, F, x_axis=HW.arm.x_axis, x_origin=HW.arm.x_origin, watchdog_min_frequency=10.0,
                    stall_s=0.05)
    arm.bench = bench
    sensor = IRSensor(bench.sensor.port, baudrate=HW.sensor.baudrate, stale_after_s=0.05)
    backend = HardwareBackend(PROFILE, RELAXED, bus_factory=bench.host_bus, arm=arm, sensor=sensor)
    out: dict = {}
    try:
        backend.connect()
        periods, stop = run_until_trip(backend, fake.drop_link)
        out = {"periods": periods, "reason": stop.reason, "motors_idle": motors_idle(bench)}
    except BaseException as e:  # reported to the test process
        out = {"error": f"{type(e).__name__}: {e}"}
    print("RESULT " + json.dumps(out), flush=True)
    fake.close()
    os._exit(0)


@pytest.mark.realtime
def test_a_dropped_link_trips_within_5_periods_and_idles_the_motors_while_the_arm_stops():
    import json
    import subprocess
    import sys
    from pathlib import Path

    code = ("import sys; sys.path.insert(0, 'tests'); import test_ur_fake as t; t._dropped_link_scenario()")
    try:
        proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                              cwd=Path(__file__).resolve().parent.parent)
    except subprocess.TimeoutExpired:
        pytest.fail("the dropped-link scenario did not finish within 120 s (ur_rtde blocked the process)")
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT ")]
    assert lines, f"no result from the scenario: {proc.stdout[-500:]} {proc.stderr[-1500:]}"
    out = json.loads(lines[-1][len("RESULT "):])
    assert "error" not in out, out.get("error")
    assert out["periods"] <= 5, f"tripped {out['periods']} periods after the drop: {out['reason']}"
    assert out["motors_idle"]  # the idle frames went out in the period it tripped, not after the arm's stop
