"""The arm's loop is paced by the controller's data packages (URArm.wait_period with the I/O thread, as against the
real ur_rtde): a period ends when the next package arrives, never a whole cycle later for a command the controller
takes in its next cycle anyway, and never later than 1.5 periods when no package comes.

The controller here is scripted on the wall clock with a long cycle (50 ms, the arm's loop at 20 Hz), so that the
machine's scheduling (a loaded 2-core box deschedules a thread for 10 ms now and then) stays small against it.
"""

from __future__ import annotations

import math
import threading
import time

import pytest

from flickctl.hardware.arm import SYNC_WAIT_PERIODS, URArm

FREQ = 20.0
CYCLE = 1.0 / FREQ  # the scripted controller sends a package every CYCLE s (its timestamp: +2 ms per package)
SLACK = 0.25 * CYCLE  # how late the machine may run a thread here


class Controller:
    """ur_rtde's two interfaces, scripted: the receive side's timestamp advances one step per CYCLE of wall time
    (a package), unless frozen; the control side records its calls and answers as ur_rtde does on success."""

    def __init__(self):
        self.t0 = time.perf_counter()
        self.frozen_at: float | None = None
        self.calls: list[tuple] = []
        self._lock = threading.Lock()

    def getTimestamp(self) -> float:  # noqa: N802 - ur_rtde's name
        now = time.perf_counter() if self.frozen_at is None else self.frozen_at
        return 0.002 * math.floor((now - self.t0) / CYCLE)

    def __getattr__(self, name):
        def method(*args):
            with self._lock:
                self.calls.append((name, *args))
            if name in ("getActualTCPPose", "getActualTCPSpeed"):
                return [0.0] * 6
            return None if name in ("waitPeriod", "disconnect", "stopScript") else True

        return method

    def sent(self, name: str) -> int:
        with self._lock:
            return sum(c[0] == name for c in self.calls)


@pytest.fixture
def arm():
    ctl = Controller()
    a = URArm("h", FREQ, control_factory=lambda h, f: ctl, receive_factory=lambda h, f: ctl, io_thread=True)
    a.connect()
    a.ctl = ctl
    yield a
    a.disconnect()


def on_a_package(ctl: Controller) -> None:
    """Return just after the scripted controller's next package."""
    ts = ctl.getTimestamp()
    while ctl.getTimestamp() == ts:
        time.sleep(0.0002)


def test_a_command_sent_late_in_the_cycle_waits_for_the_next_package_only(arm):
    # the command leaves half a cycle after the package the period started on: the controller's next cycle reads
    # it, so the period ends with that cycle's package, one cycle after the last (the phase lock before waited a
    # cycle more for a send this late, and its own period on top)
    ctl = arm.ctl
    on_a_package(ctl)
    tok = arm.start_period()
    time.sleep(0.5 * CYCLE)
    arm.command_speed_x(0.3, 4.0)
    dt = arm.wait_period(tok)
    assert CYCLE - SLACK < dt < CYCLE + SLACK, f"period {dt * 1e3:.1f} ms, the package came after {CYCLE * 1e3:g}"
    assert arm.sync_timeouts == 0
    assert arm._io.wait_idle(1.0) and ctl.sent("speedL") == 1
    assert arm.late_sends == 0


def test_a_command_sent_after_the_next_package_is_counted_late_and_not_waited_for(arm):
    # the loop overran its period: the next package is already there, so the period ends now (the next period's
    # command replaces this one at the controller, last write wins); the I/O thread counts the late send
    ctl = arm.ctl
    on_a_package(ctl)
    tok = arm.start_period()
    time.sleep(1.2 * CYCLE)
    arm.command_speed_x(0.3, 4.0)
    t0 = time.perf_counter()
    dt = arm.wait_period(tok)
    assert time.perf_counter() - t0 < SLACK, f"waited {1e3 * (time.perf_counter() - t0):.1f} ms for nothing"
    assert dt < 1.2 * CYCLE + SLACK
    assert arm._io.wait_idle(1.0)
    assert arm.late_sends == 1 and arm.sync_timeouts == 0


def test_without_packages_the_period_ends_at_one_and_a_half_periods(arm):
    # a frozen controller: no package comes; the loop goes on at the missed-deadline limit (1.5 periods) and counts
    # the timeout, so the backend's watches (timestamp, deadlines) see it and trip
    ctl = arm.ctl
    on_a_package(ctl)
    ctl.frozen_at = time.perf_counter()
    for k in range(3):
        tok = arm.start_period()
        arm.command_speed_x(0.1, 4.0)
        dt = arm.wait_period(tok)
        assert (1 + SYNC_WAIT_PERIODS) * CYCLE <= dt < (1 + SYNC_WAIT_PERIODS) * CYCLE + SLACK
        assert arm.sync_timeouts == k + 1
    assert SYNC_WAIT_PERIODS == 0.5  # 1.5 periods: hardware/cell.yaml's deadline_factor


def test_the_fake_records_its_own_cycles_on_the_wall_clock():
    # the bench measures the fake's own jitter from these: each cycle due, begun, inputs read, packages sent, in
    # that order, one controller cycle (2 ms) apart
    from flickctl.hardware.emulated.fake_ur import CYCLE_S, FakeURProcess

    with FakeURProcess() as ur:
        time.sleep(0.1)
        walls = ur.cycle_walls
    assert len(walls) >= 10
    for due, began, read, sent, _ in walls:
        assert due <= began <= read <= sent
    ts = [w[4] for w in walls]
    assert all(b - a == pytest.approx(CYCLE_S) for a, b in zip(ts, ts[1:], strict=False))
