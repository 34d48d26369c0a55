"""Issue 19's acceptance checks in the default run: the real ur_rtde 1.6.5 against the fake UR controller in
lockstep (one controller cycle per control period, so what is counted is controller cycles, not the machine's
scheduling):

* 500 of 500 speed targets through URArm's I/O thread; a kick after each speedL loses every one (the old bug);
* a frozen controller trips within 5 periods in every mode the product runs in lockstep: the real-cell path (the
  move to the run-up point, and the loop after it) and the emulated throw (an ``rtde_freeze`` fault); the guard is
  the backend's timestamp watch;
* 2 s idle gaps (1000 controller cycles) after connect and between throws trip nothing: the controller's clock
  follows what the driver's I/O thread sends by itself.

The dropped link in lockstep is test_hardware_emulator's ``rtde_disconnect`` fault. The wall-clock versions stay
in tests/test_ur_fake.py under the `realtime` marker (the controller on its own 2 ms clock, ur_rtde's reconnect
inside a call on a dropped link): they measure the machine's scheduling as much as the code."""

from __future__ import annotations

import math

import pytest

from flickctl.domain.port import CONTROL_PERIOD, SafetyStop
from flickctl.domain.profile import load_profile
from flickctl.errors import BackendError
from flickctl.hardware import odrive_can as oc
from flickctl.hardware.config import load_hardware
from flickctl.hardware.emulated.emulator import BenchCell, EmulatedCell, Fault
from flickctl.services.controller import ThrowParams, throw_setup
from flickctl.services.throwing import throw_once
from flickctl.sim.noise import NoiseModel

LP = load_profile("profiles/lab.yaml")
PROFILE = LP.profile
HW = load_hardware("hardware/cell.yaml")
SETUP, _ = throw_setup(PROFILE, "disc24", math.radians(25))
RUN_UP_X = SETUP.tcp_x0 - SETUP.tcp_v0**2 / (2 * PROFILE.arm.max_acceleration)


@pytest.fixture
def bench():
    b = BenchCell(PROFILE, HW, finger_at=SETUP.start_motor_pos, arm_x0=RUN_UP_X)
    yield b
    b.close()


def test_every_speed_target_reaches_the_controller_one_per_cycle(bench):
    """500 periods, 500 different targets through URArm's I/O thread and ur_rtde: the controller's cycle takes
    each one (the cell's own 125 Hz watchdog armed throughout, nothing relaxed)."""
    backend = bench.make_backend()
    arm = backend.arm
    with arm:
        arm.prepare()
        targets = [0.2 + 0.0005 * k for k in range(500)]
        for v in targets:
            tok = arm.start_period()
            arm.read()
            arm.command_speed_x(v, 4.0)
            arm.wait_period(tok)
        fake = bench.rtde.fake
        seen = [round(t, 9) for _, t in fake.speed_targets]
        assert seen[-500:] == [round(v, 9) for v in targets]  # each taken, in order, by one cycle
        assert not fake.watchdog_tripped and bench.rtde.commands_missing == 0


FROZEN = "the arm controller's timestamp stayed at"  # the timestamp watch's own words (hardware/adapter.py)


def motors_idle(cell) -> bool:
    if isinstance(cell, BenchCell):
        cell._on_period(0.0)  # the emulated axes take the frames waiting on the bus
    else:
        cell._drain_commands()
    return all(a.state == oc.AxisState.IDLE for a in cell.axes.values())


def test_a_frozen_controller_trips_within_5_periods_in_the_loop(bench):
    backend = bench.make_backend()
    fake = bench.rtde.fake
    try:
        backend.connect()
        backend.reset(SETUP)
        stop = None
        for k in range(200):
            if k == 50:
                fake.freeze()
            backend.send_hold()
            try:
                backend.step()
            except SafetyStop as e:
                stop = e
                break
        assert stop is not None, "no trip within 150 periods of the freeze"
        assert k - 50 + 1 <= 5, f"tripped {k - 50 + 1} periods after the freeze: {stop.reason}"
        assert FROZEN in stop.reason
        assert motors_idle(bench)
    finally:
        fake.unfreeze()
        backend.disconnect()


def test_a_frozen_controller_trips_within_5_periods_on_the_way_to_the_start():
    """The real-cell path before a throw: the arm's approach to the run-up point (5 cm away) runs the watchdog every
    period too; the controller freezes 40 periods into it."""
    bench = BenchCell(PROFILE, HW, finger_at=SETUP.start_motor_pos, arm_x0=RUN_UP_X - 0.05)
    backend = bench.make_backend()
    fake = bench.rtde.fake
    calls = {"n": 0, "frozen_at": None}
    period = bench.period

    def counting_period() -> float:
        calls["n"] += 1
        if calls["n"] == 40:
            fake.freeze()
            calls["frozen_at"] = calls["n"]
        return period()

    bench.period = counting_period
    try:
        backend.connect()
        with pytest.raises(BackendError) as err:
            backend.reset(SETUP)
        assert calls["frozen_at"] is not None, f"the approach ended before the freeze: {err.value.reason}"
        assert FROZEN in err.value.reason
        assert calls["n"] - calls["frozen_at"] <= 5, f"{calls['n'] - calls['frozen_at']} periods after the freeze"
        assert motors_idle(bench)
    finally:
        fake.unfreeze()
        backend.disconnect()
        bench.close()


def test_a_frozen_controller_aborts_an_emulated_throw_within_5_periods():
    cell = EmulatedCell(PROFILE, HW, noise=NoiseModel.default(), faults=(Fault("rtde_freeze", at=0.2),))
    backend = cell.make_backend()
    try:
        backend.connect()
        result = throw_once(backend, LP, "disc24", ThrowParams(math.radians(25), math.radians(-10), 0.85), 0)
        assert result.outcome.outcome == "aborted"
        assert FROZEN in result.outcome.abort_reason
        t_stop, _ = backend.stopped
        assert t_stop - 0.2 <= 5 * CONTROL_PERIOD + 1e-9
        assert motors_idle(cell)
    finally:
        cell.unfreeze()
        backend.disconnect()
        cell.close()


@pytest.mark.parametrize("kicks", [0, 2])
def test_a_kick_after_each_speedL_loses_every_target_in_lockstep(kicks):
    """What the driver did before issue 19 (speedL, then two kicks, every period), straight through the real
    ur_rtde in lockstep: the kicks write NO_CMD over the speedL within the cycle, so the controller takes none of
    the targets; without the kicks it takes all of them. The controller's cycle waits for every package the period
    wrote (they arrive spread over a few ms), so this does not depend on the machine's scheduling."""
    from flickctl.hardware.emulated.ur_link import URLink

    link = URLink(lockstep=True)
    c = r = None
    try:
        c = link.control_factory(link.host, HW.arm.frequency)
        r = link.receive_factory(link.host, HW.arm.frequency)
        link.cycle_begin()
        link.cycle_end()
        targets = [0.2 + 0.0005 * k for k in range(50)]
        for v in targets:
            assert c.speedL([v, 0, 0, 0, 0, 0], 4.0, 1.0 / HW.arm.frequency)
            for _ in range(kicks):
                assert c.kickWatchdog()
            link.cycle_begin()
            link.cycle_end()
        seen = {round(t, 9) for _, t in link.fake.speed_targets}
        got = sum(round(v, 9) in seen for v in targets)
        assert link.commands_missing == 0
        assert got == (0 if kicks else 50), f"{got} of 50 speed targets reached the controller with {kicks} kicks"
    finally:
        if c is not None:
            c.stopScript()
            c.disconnect()
        if r is not None:
            r.disconnect()
        link.close()


def _silent_cycles(fake, n: int, *, wait_for_input: bool) -> int:
    """``n`` controller cycles while the host's loop is silent; ``wait_for_input``: each cycle first waits (up to
    0.5 s of wall time) for the next data package the host sends, so controller time follows the pace of what the
    host sends by itself, whatever the machine's scheduling. Returns how many cycles ran with the program running."""
    for k in range(n):
        expected = fake.inputs_received + 1 if wait_for_input else None
        _speed, _accel, _t, running, _inputs = fake.cycle_begin(expected, 0.5)
        fake.cycle_end()
        if not running:
            return k
    return n


def test_idle_gaps_of_2_s_trip_nothing_in_lockstep(bench):
    """2 s of controller time (1000 cycles) with the host's loop silent, after connect (the RTDE watchdog is not armed
    until prepare()) and between two throws (armed: the I/O thread's idle hold sends speedL(0) once a period and
    feeds it). Without the hold, the 125 Hz watchdog stops the program within 4 cycles of the gap."""
    backend = bench.make_backend()
    arm = backend.arm
    fake = bench.rtde.fake
    with arm:
        assert _silent_cycles(fake, 1000, wait_for_input=False) == 1000
        assert fake.program_running and not fake.watchdog_tripped
        for _ in range(2):  # two throws' loops with a gap after each
            arm.prepare()
            assert fake.watchdog_frequency == HW.arm.watchdog_frequency
            for _ in range(100):
                tok = arm.start_period()
                arm.read()
                arm.command_speed_x(0.05, 1.0)
                arm.wait_period(tok)
            arm.stop(PROFILE.arm.max_acceleration)
            ran = _silent_cycles(fake, 1000, wait_for_input=True)
            assert ran == 1000, f"the program stopped {ran} cycles into the idle gap"
            assert not fake.watchdog_tripped
        assert arm.healthy() and bench.rtde.commands_missing == 0
