"""The arm's link to the controller (rt19): TCP_NODELAY on ur_rtde's sockets, against the real ur_rtde 1.6.5 and the
fake UR controller.

ur_rtde 1.6.5 sets TCP_NODELAY on a socket and then connects with boost::asio's connect(), which closes it and
connects a fresh one without the option: Nagle's algorithm is on, and a command sent while the one before is not yet
acknowledged waits for the controller's next package (one 2 ms cycle late, rt19-figures.md). URArm sets the option.
The default-run tests read the option off the sockets (no timing); the realtime one measures the cycle.
"""

from __future__ import annotations

import os
import socket
import stat
import time

import pytest
import rtde_control  # ur-rtde 1.6.5, a test dependency (the test extra): missing, this module errors, never skips

from flickctl.hardware.arm import URArm, set_tcp_nodelay
from flickctl.hardware.config import load_hardware
from flickctl.hardware.emulated.fake_ur import FakeURProcess

HW = load_hardware("hardware/cell.yaml")
F = HW.arm.frequency


@pytest.fixture
def fake():
    ur = FakeURProcess()
    yield ur
    ur.close()


def sockets_to(host: str) -> dict[int, int]:
    """This process's TCP sockets connected to ``host``: descriptor -> its TCP_NODELAY."""
    out = {}
    for name in os.listdir("/proc/self/fd"):
        fd = int(name)
        try:
            if not stat.S_ISSOCK(os.fstat(fd).st_mode):
                continue  # a duplicate of a pipe or a file would leak: socket() refuses it after the dup
            dup = os.dup(fd)
        except OSError:
            continue  # closed since the listing
        try:
            s = socket.socket(fileno=dup)
        except OSError:
            os.close(dup)
            continue
        with s:
            try:
                if s.type == socket.SOCK_STREAM and s.getpeername()[0] == host:
                    out[fd] = s.getsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY)
            except OSError:
                pass
    return out


def set_nodelay(fd: int, on: bool) -> None:
    with socket.socket(fileno=os.dup(fd)) as s:
        s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, int(on))


def test_ur_rtde_leaves_nagle_on(fake):
    # the library's behaviour the guard below answers (if a later ur_rtde keeps the option, this test says so)
    c = rtde_control.RTDEControlInterface(fake.host, F)
    try:
        socks = sockets_to(fake.host)
        assert len(socks) >= 3, socks  # RTDE, dashboard, script
        assert not any(socks.values()), f"TCP_NODELAY already set by ur_rtde: {socks}"
    finally:
        c.stopScript()
        c.disconnect()


def test_the_arm_sets_tcp_nodelay_on_every_socket_to_the_controller(fake):
    with URArm(fake.host, F, watchdog_min_frequency=HW.arm.watchdog_frequency) as arm:
        socks = sockets_to(fake.host)
        assert len(socks) >= 4, socks  # control RTDE, receive RTDE, dashboard, script
        assert all(socks.values()), f"Nagle still on: {socks}"
        assert arm.nodelay == (len(socks), len(socks))


def test_prepare_sets_it_again_on_a_socket_opened_since(fake):
    # a socket ur_rtde opened after connect (its reconnect) comes without the option: the next prepare() sets it.
    # The RTDE watchdog at 10 Hz (tests/conftest.py STRUCTURE_WATCHDOG_HZ): prepare arms it and kicks, and at 125 Hz
    # a loaded machine's 8 ms between the two stops the free-running fake's program (the kick then fails)
    with URArm(fake.host, F, watchdog_min_frequency=10.0) as arm:
        fd = next(iter(sockets_to(fake.host)))
        set_at_connect = arm.nodelay[1]
        set_nodelay(fd, False)
        arm.prepare()
        assert sockets_to(fake.host)[fd] == 1
        assert arm.nodelay[1] >= set_at_connect + 1


def test_an_emulated_cell_s_arm_gets_it_too():
    # the emulated cell's factories connect ur_rtde to the fake's loopback address, not to the hardware file's host:
    # the sockets the constructors opened are found by their descriptors
    from flickctl.hardware.emulated.ur_link import URLink

    link = URLink(axis=HW.arm.x_axis, origin=HW.arm.x_origin, lockstep=False)
    try:
        arm = URArm(HW.arm.host, F, watchdog_min_frequency=HW.arm.watchdog_frequency, io_thread=True,
                    control_factory=link.control_factory, receive_factory=link.receive_factory)
        with arm:
            socks = sockets_to(link.fake.host)
            assert len(socks) >= 4 and all(socks.values()), socks
    finally:
        link.close()


def test_set_tcp_nodelay_touches_only_sockets_to_that_host():
    with socket.create_server(("127.0.0.1", 0)) as srv:
        with socket.create_connection(srv.getsockname()) as mine:
            assert set_tcp_nodelay("127.0.0.254") == (0, 0)  # nothing connected there
            assert mine.getsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY) == 0
            assert set_tcp_nodelay("127.0.0.1") == (1, 1)
            assert mine.getsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY) == 1


def read_cycles(arm: URArm, fake, n: int) -> list[int | None]:
    """Run ``n`` periods with a distinct speed target each; for each, how many controller cycles after the package
    the period started on the controller took it (None: never)."""
    sent = []
    for k in range(n):
        v = 0.2 + 1e-4 * k
        tok = arm.start_period()
        arm.read()
        arm.command_speed_x(v, 4.0)
        arm.wait_period(tok)
        sent.append((tok.ts, v))
    time.sleep(0.02)
    taken = {round(v, 9): ts for ts, v in fake.speed_targets}
    return [None if round(v, 9) not in taken else round((taken[round(v, 9)] - ts0) / 0.002) for ts0, v in sent]


@pytest.mark.realtime
def test_each_command_is_read_by_the_next_controller_cycle(fake):
    # the machine's scheduling relaxed as in test_ur_fake (a shared box deschedules a process for 10 ms); each run
    # starts with two sends in one cycle (a command, then a kick once it is out), the start of the late state
    arm = URArm(fake.host, F, watchdog_min_frequency=10.0, sync_wait_periods=10.0, stall_s=0.1, hold_after_periods=40)
    with arm:
        arm.prepare()
        tok = arm.start_period()
        arm.command_speed_x(0.1, 4.0)
        assert arm._io.wait_idle(1.0)
        arm.kick_watchdog()
        arm.wait_period(tok)
        cycles = read_cycles(arm, fake, 500)
    nxt = sum(c == 1 for c in cycles)
    assert nxt >= 450, f"{nxt} of 500 read in the next cycle: {sorted(set(cycles), key=str)}"


def test_the_threads_ur_rtde_starts_run_above_the_loop_and_the_io_thread(fake):
    from flickctl.hardware import realtime

    probe = realtime.set_thread_fifo(1, "probe")  # this thread: given back its scheduling at once
    realtime.restore_thread(probe)
    if not probe.applied:
        pytest.skip(f"this host does not permit SCHED_FIFO: {probe.detail}")
    with URArm(fake.host, F, watchdog_min_frequency=HW.arm.watchdog_frequency, rt_priority=80) as arm:
        started = {k: v for k, v in arm.scheduling.items() if k.startswith("ur_rtde thread")}
        assert len(started) >= 2, arm.scheduling  # the receive threads of the control and the receive interface
        for name in started:
            tid = int(name.rsplit(" ", 1)[1])
            assert realtime.current_policy(tid) == (os.SCHED_FIFO, 82), name  # loop 80, I/O thread 81
        assert realtime.current_policy() == (os.SCHED_OTHER, 0)  # connect leaves the calling thread alone


class _Recording:
    """ur_rtde's two interfaces, recording the control calls (each returns at once, as on success)."""

    def __init__(self):
        self.calls: list[str] = []

    def getTimestamp(self) -> float:  # noqa: N802 - ur_rtde's name
        return 0.002 * int(time.perf_counter() / 0.002)

    def __getattr__(self, name):
        def method(*args):
            self.calls.append(name)
            if name in ("getActualTCPPose", "getActualTCPSpeed"):
                return [0.0] * 6
            return None if name in ("waitPeriod", "disconnect", "stopScript") else True

        return method


def test_prepare_ends_with_a_kick_after_arming_the_watchdog():
    # after setWatchdog (a non-realtime command: "done", then ur_rtde's clear) ur_rtde's next command waits inside
    # the call for the script's "ready": prepare takes that wait with a kick, so the throw's first speedL goes out
    # at once (the realtime test below measures it)
    ctl = _Recording()
    with URArm("h", F, control_factory=lambda h, f: ctl, receive_factory=lambda h, f: ctl, io_thread=True) as arm:
        arm.prepare()
        assert arm._io.wait_idle(1.0)
        tail = [c for c in ctl.calls if c in ("setWatchdog", "kickWatchdog", "speedL")]
        assert tail[-2:] == ["setWatchdog", "kickWatchdog"], ctl.calls


@pytest.mark.realtime
def test_the_first_speedL_after_prepare_does_not_wait_for_the_script(fake):
    # measured through ur_rtde itself: without the kick, the first speedL after setWatchdog blocked 1.2-3.8 ms (it
    # then left after the next package and the second command overwrote it); any other speedL returns in ~0.05 ms
    arm = URArm(fake.host, F, watchdog_min_frequency=10.0, stall_s=0.1, hold_after_periods=40)
    with arm:
        arm.prepare()
        c = arm._c
        io = arm._io
        io.pause()  # the I/O thread sends nothing meanwhile (the control interface is not thread-safe)
        assert io.wait_idle(1.0)
        t0 = time.perf_counter()
        assert c.speedL([0.0] * 6, 1.0, 1.0 / F)
        took = time.perf_counter() - t0
    assert took < 0.0005, f"the first speedL took {took * 1e3:.2f} ms"


def test_prepare_returns_just_after_a_fresh_package():
    # the throw's first period starts on a package that has just arrived, with a whole cycle for its command (on
    # a package the receive interface had before setWatchdog's kick, the first command met the second in one
    # cycle). A scripted controller with a 50 ms cycle, prepare called half a cycle after a package.
    cycle = 0.05

    class Slow(_Recording):
        t0 = time.perf_counter()

        def getTimestamp(self) -> float:  # noqa: N802 - ur_rtde's name
            return 0.002 * int((time.perf_counter() - self.t0) / cycle)

    ctl = Slow()
    with URArm("h", 1.0 / cycle, control_factory=lambda h, f: ctl, receive_factory=lambda h, f: ctl,
               io_thread=True) as arm:
        ts = ctl.getTimestamp()
        while ctl.getTimestamp() == ts:
            time.sleep(0.0005)
        time.sleep(0.5 * cycle)
        arm.prepare()
        phase = (time.perf_counter() - ctl.t0) % cycle
    assert phase < 0.25 * cycle, f"prepare returned {phase * 1e3:.1f} ms after the last package"
