"""The emulated cell in real time: its devices in processes of their own beside the host (flickctl/hardware/emulated/
devices.py), and a drive's watchdog that lapsed between two throws (HardwareBackend._clear_lapsed_watchdog).

The default-run tests check what holds whatever the machine's load: frames cross both ways, the world holds until
the first speed command, a throw runs through the processes and ends, a killed devices process stops the throw with
its reason, an interrupted request breaks the link with a reason, nothing is left running or open. The `realtime`
test asks for what a quiet machine gives: the throw lands where the simulator's does.
"""

from __future__ import annotations

import math
import os
import re
import socket
import threading
import time
from pathlib import Path

# python-can and pyserial are test dependencies (the emulated cell), pybullet a core one: missing, this module errors
import can  # noqa: F401
import pybullet  # noqa: F401
import pytest
import serial  # noqa: F401
from _threads import wait_until
from benches import load_bench

from flickctl.domain.setup import throw_setup
from flickctl.errors import BackendError
from flickctl.hardware import odrive_can as oc
from flickctl.hardware.emulated.emulator import EmulatedCell, Fault
from flickctl.services.controller import ThrowParams
from flickctl.services.throwing import throw_once
from flickctl.sim.noise import NoiseModel

ROOT = Path(__file__).resolve().parents[1]
PARAMS = ThrowParams(math.radians(25), math.radians(-10), 0.85)  # the emulator's acceptance throw (bucket 1)
TIMING_TRIPS = ("missed control deadlines", "no encoder frame", "timestamp stayed", "the IR sensor sent nothing",
                "speedL failed: returned False", "left closed-loop control", "WATCHDOG_TIMER_EXPIRED")
"""What a loaded machine can make the host's watchdog trip on in real time (the machine's, not the code's): the
host's deadlines, a drive or the sensor or the fake UR descheduled, the fake's RTDE watchdog (8 ms) stopping the
program while the host's I/O thread did not run, the drives descheduled for two periods after closed loop was
switched on (their heartbeat still from before it), and an emulated ODrive's own watchdog (hardware/cell.yaml
``watchdog.odrive_timeout``, 20 ms) expiring because no setpoint reached it for that long: the host or the CAN socket
descheduled (a clean clone's CI at 9ab6b2b, 18 Dec 14:45: "node 0 (proximal) reports axis error 0x01000000
(WATCHDOG_TIMER_EXPIRED)"; also 4 of 40 quiet runs of bench/loop_timing.py on main, /work/notes/s10/rt22-figures.md)."""


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:  # a zombie is gone too
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def _children(pid: int) -> set[int]:
    try:
        with open(f"/proc/{pid}/task/{pid}/children") as fh:
            return {int(x) for x in fh.read().split()}
    except OSError:
        return set()


OURS = ("socket:", "/dev/pts/", "/dev/ptmx", "/memfd:")
"""The descriptors the emulated cell opens in this process: socket pairs, ur_rtde's TCP sockets, the sensor's pty.
(ur_rtde keeps each interface's boost::asio event loop, an eventpoll, eventfds and timerfds, after disconnect, on
the lockstep path too: not counted.)"""


def _our_fds() -> dict[str, str]:
    out = {}
    for fd in os.listdir("/proc/self/fd"):
        try:
            target = os.readlink(f"/proc/self/fd/{fd}")
        except OSError:
            continue  # the listing's own descriptor
        if target.startswith(OURS):
            out[fd] = target
    return out


def _frames(bus, seconds: float) -> list:
    out, deadline = [], time.monotonic() + seconds
    while time.monotonic() < deadline:
        msg = bus.recv(timeout=0.05)
        if msg is not None:
            out.append(msg)
    return out


def test_realtime_gives_the_devices_process_cell(lp, hw):
    from flickctl.hardware.emulated.devices import RealtimeCell

    cell = EmulatedCell(lp.profile, hw, noise=NoiseModel.default(), realtime=True)
    try:
        assert isinstance(cell, RealtimeCell) and cell.realtime
        assert cell.devices.alive and cell.devices.pid != os.getpid()
        # the sensor's loopback TCP port (rt22), whose emitting side the devices process holds: it accepts
        host, port = cell.sensor.port.removeprefix("socket://").split(":")
        socket.create_connection((host, int(port)), timeout=5.0).close()
    finally:
        cell.close()


def test_faults_are_refused_in_real_time_with_the_reason(lp, hw):
    with pytest.raises(BackendError, match="fault injection runs on the emulated cell's virtual clock only") as e:
        EmulatedCell(lp.profile, hw, realtime=True, faults=(Fault("frame_loss", at=0.1),))
    assert "frame_loss" in str(e.value)


def test_frames_cross_both_ways_and_the_world_holds_until_the_first_speed_command(lp, hw):
    cell = EmulatedCell(lp.profile, hw, noise=NoiseModel.default(), realtime=True)
    bus = cell.host_bus()
    try:
        setup, _ = throw_setup(lp.profile, "disc24", PARAMS.alpha_i, 0)
        assert _frames(bus, 0.05) == []  # before a throw is set up the drives report nothing
        cell.reset(setup)
        node = hw.motors[0]
        # devices -> host: the drives' cyclic telemetry of the world's start state
        got = _frames(bus, 0.3)
        enc = [oc.decode(m.arbitration_id, bytes(m.data)) for m in got
               if m.arbitration_id == oc.EncoderEstimates(node.node_id, 0.0, 0.0).encode()[0]]
        assert len(enc) >= 10, len(got)
        assert math.isclose(node.angle_from_turns(enc[-1].pos_estimate_turns), setup.start_motor_pos[0],
                            abs_tol=1e-6)
        # host -> devices: closed loop asked for on node 0; its heartbeat reports it
        for arb, data in (oc.clear_errors(node.node_id),
                          oc.set_axis_state(node.node_id, oc.AxisState.CLOSED_LOOP_CONTROL)):
            bus.send(can.Message(arbitration_id=arb, data=data, is_extended_id=False))
        hb_id = oc.Heartbeat(node.node_id, 0, oc.AxisState.IDLE, oc.ProcedureResult.SUCCESS, False).encode()[0]
        beats = [oc.decode(m.arbitration_id, bytes(m.data)) for m in _frames(bus, 0.3) if m.arbitration_id == hb_id]
        assert any(int(b.axis_state) == oc.AxisState.CLOSED_LOOP_CONTROL for b in beats), beats
        # nothing fed the drive's watchdog since: on the drives' own clock it idled the axis, the error latched
        assert beats[-1].axis_error == int(oc.ODriveError.WATCHDOG_TIMER_EXPIRED), beats[-1]
        # the world held at the throw's start all along (no speed command yet): no plant step was taken
        assert cell.cycle_figures()["began"] == []
        cell.go()
        assert wait_until(lambda: len(cell.cycle_figures()["began"]) > 0, 5.0)
    finally:
        bus.shutdown()
        cell.close()


def test_a_sent_frame_to_a_full_socket_is_a_transmit_error_and_can_tx_error_still_works(lp, hw):
    cell = EmulatedCell(lp.profile, hw, realtime=True)
    bus = cell.host_bus()
    try:
        cell.can_tx_error = "Transmit buffer full"
        with pytest.raises(can.CanOperationError, match="Transmit buffer full"):
            bus.send(can.Message(arbitration_id=0x001, data=b"", is_extended_id=False))
    finally:
        bus.shutdown()
        cell.close()


def test_a_realtime_throw_runs_through_the_devices_process_and_ends(lp, hw_slow_watchdog):
    # the RTDE watchdog at 10 Hz (tests/conftest.py STRUCTURE_WATCHDOG_HZ): what is checked is the path, not timing
    cell = EmulatedCell(lp.profile, hw_slow_watchdog, noise=NoiseModel.default(), realtime=True)
    backend = cell.make_backend()
    try:
        with backend:
            r = throw_once(backend, lp, "disc24", PARAMS, 0)
            figures = cell.cycle_figures()
            fake_watchdog_stopped = cell.rtde.watchdog_tripped  # the fake's own record: no input for 1/f
    finally:
        cell.close()
    periods = len(backend.timing.periods)
    assert periods > 0 and len(figures["began"]) > 0 and len(figures["drives_at"]) > 0
    if r.outcome.outcome == "aborted":  # a loaded machine: only a timing trip, never a crash or a device error
        # the fake's RTDE watchdog stopping the program (the host's I/O thread silent for 8 ms of controller time)
        # reaches the host as a failed speedL or, when the health check sees it first, as the script not running
        # (CI, 18 Dec 06:45); the latter counts as a timing trip only with the fake's record of the watchdog stop
        watchdog = fake_watchdog_stopped and "the control script is not running" in r.outcome.abort_reason
        assert watchdog or any(w in r.outcome.abort_reason for w in TIMING_TRIPS), r.outcome.abort_reason
    else:  # the throw ran to its end: a measured outcome (where it lands depends on how the world kept up)
        assert r.outcome.outcome in ("in_bucket", "short", "long", "hit_bar", "no_launch", "scoop_failed",
                                     "dropped"), r.outcome
    assert r.provenance["fidelity"] == "reference"  # the host knows the plant's settings


def _bench():
    return load_bench("loop_timing")


@pytest.mark.realtime
def test_a_realtime_throw_lands_where_the_simulator_does(lp, hw):
    """As ``bench/loop_timing.py --throws 1`` runs it (cell.yaml's scheduling: FIFO, the world's process on a CPU
    of its own, no keep-awake pollers, the 125 Hz RTDE watchdog): a timing test, for a quiet machine."""
    from flickctl.sim.plant import BulletPlant

    with BulletPlant(lp.profile, noise=NoiseModel.default()) as plant:
        sim = throw_once(plant, lp, "disc24", PARAMS, 0).outcome
    affinity = os.sched_getaffinity(0)
    cell = EmulatedCell(lp.profile, _bench().with_overrides(hw, realtime=True, pin=True),
                        noise=NoiseModel.default(), realtime=True)
    try:
        backend = cell.make_backend()
        with backend:
            emu = throw_once(backend, lp, "disc24", PARAMS, 0).outcome
    finally:
        cell.close()
        os.sched_setaffinity(0, affinity)
    assert emu.outcome == sim.outcome == "in_bucket" and emu.bucket == sim.bucket == "bucket1", emu
    assert abs(emu.landing_x_m - sim.landing_x_m) < 0.02


def _killed_mid_throw(lp, hw, which: str):
    """A throw whose ``which`` process ("devices" or "drives") is killed in the throw's first period; returns the
    abort reason, the cell (closed) and the killed pid. On a loaded machine the throw can trip for a timing reason
    before the kill (TIMING_TRIPS): then it is tried again on a new cell, up to 3 times."""
    reason = ""
    for _attempt in range(3):
        cell = EmulatedCell(lp.profile, hw, noise=NoiseModel.default(), realtime=True)
        backend = cell.make_backend()
        pids = {"devices": cell.devices.pid, "drives": cell.devices.info["drives_pid"]}
        killed: list[int] = []

        def kill_once(b, state, pid=pids[which], killed=killed):
            if not killed:
                killed.append(pid)
                os.kill(pid, 9)

        try:
            with backend:
                r = throw_once(backend, lp, "disc24", PARAMS, 0, on_step=kill_once)
                reason = r.outcome.abort_reason or ""
                assert backend.stopped is not None  # the safety stop's path, whatever met the kill first
                assert wait_until(lambda cell=cell: not cell.devices.alive)  # the devices process is gone
                after = None
                try:
                    cell.object_in_flight()
                except BackendError as e:
                    after = e.reason
        finally:
            cell.close()
        if killed and r.outcome.outcome == "aborted" and not (r.extra["loop_timing"]["periods"] <= 1
                                                                and any(w in reason for w in TIMING_TRIPS)):
            pid = killed[0]
            assert wait_until(lambda pid=pid: not _alive(pid))
            return reason, after, pids
    pytest.fail(f"3 throws tripped for the machine's timing before the kill (last: {reason})")


CAN_FAILURE = r"CAN failure: CAN (receive|send to node \d \(command 0x[0-9A-F]{2}\)) failed: CanOperationError: "
"""The backend's stop when the host's next CAN read (the socket's end of file) or send (a broken pipe) meets it."""


SENSOR_HANGUP = (r"IR sensor failure: IR sensor port \S+ read failed: (device reports readiness to read but returned "
                 r"no data|socket disconnected|read failed: \[Errno 104\] Connection reset by peer)")
"""The host's sensor read meeting the kill first (pyserial's words for a pty whose other end, the devices process's,
closed; since rt22 the sensor's loopback TCP link: its end of file, or a reset): the killed process's descriptors
close in the kernel's order, the CAN socket's not always first (CI, 18 Dec 08:10: 1 of 5 runs)."""

SILENT_DRIVES = ("no encoder frame from node", "left closed-loop control")
"""The watchdog's trips on drives gone quiet: the CAN socket closes only once the killed process (or the drives, after
the world's end) is torn down, which on a loaded machine takes more than the 3 periods the encoder watchdog allows
(measured: 3 of 6 kills were met by it first)."""


def test_a_killed_devices_process_stops_the_throw_and_is_named(lp, hw_slow_watchdog):
    reason, after, pids = _killed_mid_throw(lp, hw_slow_watchdog, "devices")  # 10 Hz RTDE watchdog: conftest.py
    words = rf"the emulated cell's devices process \(pid {pids['devices']}\) was killed by SIGKILL"
    assert re.match(CAN_FAILURE + words, reason) or re.match(SENSOR_HANGUP, reason) \
        or any(w in reason for w in SILENT_DRIVES + TIMING_TRIPS), reason
    assert after is not None and re.search(words, after), after  # the world's next request names it either way


def test_a_killed_drives_process_stops_the_throw_and_is_named(lp, hw_slow_watchdog):
    reason, after, pids = _killed_mid_throw(lp, hw_slow_watchdog, "drives")  # 10 Hz RTDE watchdog: conftest.py
    words = (rf"the emulated cell's drives process \(pid {pids['drives']}\) ended, and its devices process "
             rf"\(pid {pids['devices']}\) with it")
    assert re.match(CAN_FAILURE + words, reason) or re.match(SENSOR_HANGUP, reason) \
        or any(w in reason for w in SILENT_DRIVES + TIMING_TRIPS), reason
    assert after is not None and re.search(words, after), after


def test_an_interrupted_request_breaks_the_link_with_the_reason(lp, hw, monkeypatch):
    cell = EmulatedCell(lp.profile, hw, realtime=True)
    try:
        conn = cell.devices._conn

        def interrupted(timeout=0.0):
            raise KeyboardInterrupt

        monkeypatch.setattr(conn, "poll", interrupted, raising=False)
        with pytest.raises(KeyboardInterrupt):
            cell.cycle_figures()  # a request (object_in_flight reads the world's published flag since rt24)
        monkeypatch.undo()
        with pytest.raises(BackendError, match=r"link to the emulated cell's devices process is broken: a request "
                                               r"\('figures'\) was interrupted"):
            cell.cycle_figures()
    finally:
        cell.close()
    assert not cell.devices.alive


def test_ctrl_c_mid_throw_stops_the_cell_and_closing_leaves_nothing_behind(lp, hw_slow_watchdog):
    fds_before = _our_fds()
    threads_before = threading.active_count()
    kids_before = _children(os.getpid())
    # the RTDE watchdog at 10 Hz (conftest.py): prepare's setWatchdog and kick, then the Ctrl-C, whatever the load
    cell = EmulatedCell(lp.profile, hw_slow_watchdog, noise=NoiseModel.default(), realtime=True)
    ours = _children(os.getpid()) - kids_before
    grandchildren = _children(cell.devices.pid)
    pollers = set(cell.world_awake.pids) if cell.world_awake is not None else set()  # cell.yaml keep_awake
    assert cell.devices.pid in ours and ours - pollers == {cell.devices.pid, cell.rtde.fake.pid}
    assert len(grandchildren) == 1  # the drives process
    backend = cell.make_backend()
    backend.owns_world = True  # as open_backend hands it out: disconnect closes the cell

    def interrupt(b, state):
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        with backend:
            throw_once(backend, lp, "disc24", PARAMS, 0, on_step=interrupt)
    assert backend.stopped is not None and backend.stopped[1] == "interrupted (Ctrl-C)"
    for pid in ours | grandchildren:
        assert wait_until(lambda pid=pid: not _alive(pid)), pid
    assert _children(os.getpid()) - kids_before == set()
    assert wait_until(lambda: threading.active_count() <= threads_before), threading.enumerate()
    assert wait_until(lambda: _our_fds().items() <= fds_before.items()), \
        dict(_our_fds().items() - fds_before.items())


def test_the_devices_process_exits_when_the_host_goes_away(lp, hw):
    """The host killed (no close): its end of the control connection closes, and the devices process and its drives
    exit on their own (they run in their own session, so nothing else would stop them)."""
    import subprocess
    import sys

    code = ("import sys, time; from flickctl.domain.profile import load_profile; "
            "from flickctl.hardware.config import load_hardware; "
            "from flickctl.hardware.emulated.emulator import EmulatedCell; "
            f"c = EmulatedCell(load_profile({str(ROOT / 'profiles' / 'lab.yaml')!r}).profile, "
            f"load_hardware({str(ROOT / 'hardware' / 'cell.yaml')!r}), realtime=True); "
            "print(c.devices.pid, flush=True); time.sleep(60)")
    host = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        pid = int(host.stdout.readline())
        drives = _children(pid)
        assert len(drives) == 1
    finally:
        host.kill()
        host.wait()
        host.stdout.close()
    assert wait_until(lambda: not _alive(pid), 10.0)
    assert wait_until(lambda: not any(_alive(d) for d in drives), 10.0)


# -- a drive whose watchdog lapsed between two throws (lockstep: exact) ----------------------------------------------

def _lapse(cell, error: int) -> None:
    """What the drives do when nothing feeds their watchdog after a throw: idle, the error latched."""
    for ax in cell.axes.values():
        ax.state = oc.AxisState.IDLE
        ax.error |= error


@pytest.mark.parametrize(("error", "second"), [
    (int(oc.ODriveError.WATCHDOG_TIMER_EXPIRED), "runs"),
    (int(oc.ODriveError.DRV_FAULT), "trips"),
])
def test_a_lapsed_drive_watchdog_is_cleared_for_the_next_throw_and_nothing_else_is(lp, hw, error, second):
    cell = EmulatedCell(lp.profile, hw, noise=NoiseModel.default())
    backend = cell.make_backend()
    try:
        with backend:
            first = throw_once(backend, lp, "disc24", PARAMS, 0)
            assert first.outcome.outcome == "in_bucket", first.outcome
            _lapse(cell, error)
            again = throw_once(backend, lp, "disc24", PARAMS, 1)
    finally:
        cell.close()
    if second == "runs":
        assert again.outcome.outcome == "in_bucket", again.outcome
        assert backend.stopped is None
    else:
        assert again.outcome.outcome == "aborted"
        assert "reports axis error 0x00000020 (<ODriveError.DRV_FAULT: 32>)" in again.outcome.abort_reason
