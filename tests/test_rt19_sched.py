"""Real-time scheduling of the control threads (rt19; hardware/cell.yaml ``realtime``, flickctl/hardware/realtime.py):
SCHED_FIFO for the loop thread and the arm's I/O thread where the host permits it, a warning where it does not, and
the end of the wait for the controller's package busy-polled.

The arm here talks to a scripted controller (the two ur_rtde interfaces on a 50 ms wall-clock cycle, as in
tests/test_looptime.py), so nothing depends on the machine's scheduling; every URArm is disconnected, and every
thread raised is given back its scheduling, inside the test.
"""

from __future__ import annotations

import logging
import math
import os
import time

import pytest
from _threads import fifo_permitted, in_thread

from flickctl.hardware import arm as arm_mod
from flickctl.hardware import realtime
from flickctl.hardware.arm import PACKAGE_POLL_S, URArm
from flickctl.hardware.cell import scheduling_row
from flickctl.hardware.config import load_hardware

HW = load_hardware("hardware/cell.yaml")
FREQ = 20.0
CYCLE = 1.0 / FREQ


class Controller:
    """ur_rtde's two interfaces, scripted: a package (timestamp + 2 ms) every CYCLE of wall time."""

    def __init__(self):
        self.t0 = time.perf_counter()

    def getTimestamp(self) -> float:  # noqa: N802 - ur_rtde's name
        return 0.002 * math.floor((time.perf_counter() - self.t0) / CYCLE)

    def __getattr__(self, name):
        def method(*args):
            if name in ("getActualTCPPose", "getActualTCPSpeed"):
                return [0.0] * 6
            return None if name in ("waitPeriod", "disconnect", "stopScript") else True

        return method


def make_arm(**kw) -> URArm:
    ctl = Controller()
    return URArm("h", FREQ, control_factory=lambda h, f: ctl, receive_factory=lambda h, f: ctl, io_thread=True, **kw)


def refuse(monkeypatch) -> None:
    def no(*args):
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(realtime.os, "sched_setscheduler", no)


def test_a_refusal_comes_back_as_a_reason_not_an_error(monkeypatch):
    refuse(monkeypatch)
    r = realtime.set_thread_fifo(80, "loop")
    assert not r.applied and "not permitted" in r.detail and "CAP_SYS_NICE" in r.detail


@pytest.mark.skipif(not hasattr(os, "sched_setscheduler"), reason="SCHED_FIFO is Linux's")
def test_the_loop_and_io_threads_run_fifo_and_the_loop_thread_gets_its_scheduling_back():
    if not fifo_permitted():
        pytest.skip("this host does not permit SCHED_FIFO (no CAP_SYS_NICE, no rtprio limit)")

    def scenario():
        before = realtime.current_policy()
        arm = make_arm(rt_priority=80)
        try:
            arm.connect()
            arm.prepare()
            during = realtime.current_policy()
            io = arm.scheduling["arm I/O thread"]
        finally:
            arm.disconnect()
        return before, during, io, realtime.current_policy()

    before, during, io, after = in_thread(scenario)
    assert during == (os.SCHED_FIFO, 80)
    assert io.applied and io.detail == "SCHED_FIFO priority 81"  # one above the loop (tests/test_rt21.py)
    assert after == before


def test_where_fifo_is_refused_the_cell_runs_on_and_hardware_check_warns(monkeypatch, caplog):
    refuse(monkeypatch)
    arm = make_arm(rt_priority=80)
    with caplog.at_level(logging.WARNING, logger="flickctl.hardware.arm"), arm:
        arm.prepare()
        tok = arm.start_period()
        arm.command_speed_x(0.1, 4.0)
        arm.wait_period(tok)
        assert arm._io.wait_idle(1.0)
        sched = dict(arm.scheduling)
    assert not sched["control loop thread"].applied and not sched["arm I/O thread"].applied
    assert any("default scheduling" in r.getMessage() for r in caplog.records)
    row = scheduling_row(HW, arm)
    assert row["ok"] and row["warning"] and "not permitted" in row["detail"]


def test_without_realtime_nothing_is_raised():
    with make_arm() as arm:
        arm.prepare()
        assert arm.scheduling == {}
        assert realtime.current_policy() in (None, (os.SCHED_OTHER, 0))


def test_the_end_of_the_wait_for_the_package_is_spun_not_slept(monkeypatch):
    # spin 10 ms of the 50 ms cycle: no sleep may reach into the last 10 ms before the package is due (one cycle
    # after the last one was seen); before the spin, the wait polled with 50 us sleeps up to the package
    # (the spin runs only where the loop thread got SCHED_FIFO: granted here without asking the OS)
    spin = 0.01
    monkeypatch.setattr(arm_mod, "set_thread_fifo", lambda prio, what, tid=0: realtime.SchedulingResult(
        True, what, f"SCHED_FIFO priority {prio} (not asked of the OS: test)"))
    arm = make_arm(spin_s=spin, rt_priority=80)
    late: list[float] = []
    real_sleep = time.sleep

    def sleep(d):
        expected = arm._ts_arrival[1] + arm.period_s
        end = time.perf_counter() + d
        if end > expected - spin + PACKAGE_POLL_S + 1e-4:
            late.append(end - (expected - spin))
        real_sleep(d)

    with arm:
        arm.prepare()
        tok = arm.start_period()
        arm.wait_period(tok)  # the first period: a package arrival seen
        monkeypatch.setattr(arm_mod.time, "sleep", sleep)
        for _ in range(4):
            tok = arm.start_period()
            arm.command_speed_x(0.1, 4.0)
            dt = arm.wait_period(tok)
            assert dt < 1.5 * CYCLE
        monkeypatch.setattr(arm_mod.time, "sleep", real_sleep)
    assert not late, f"{len(late)} sleeps reached into the spin, by up to {max(late) * 1e3:.2f} ms"


def test_without_sched_fifo_the_wait_does_not_spin(monkeypatch):
    # where the OS refuses SCHED_FIFO, the wait polls with sleeps (about 10 polls in its last 0.5 ms); a spin of
    # 10 ms would poll the timestamp thousands of times
    refuse(monkeypatch)
    with make_arm(spin_s=0.01, rt_priority=80) as arm:
        arm.prepare()
        tok = arm.start_period()
        arm.wait_period(tok)
        polls = [0]
        ts = arm._r.getTimestamp

        def counted():
            polls[0] += 1
            return ts()

        monkeypatch.setattr(arm._r, "getTimestamp", counted, raising=False)
        tok = arm.start_period()
        arm.wait_period(tok)
    assert 0 < polls[0] < 200, f"{polls[0]} polls in one period"


def test_hardware_check_reports_the_scheduling_line():
    from flickctl.api import hardware_check

    rows = hardware_check(None, None, emulate=True)
    row = next(r for r in rows if r["check"] == "real-time scheduling")
    assert row["ok"] and "SCHED_FIFO 80 asked" in row["detail"] and "emulated" in row["detail"]
