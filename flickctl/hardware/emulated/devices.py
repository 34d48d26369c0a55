"""The emulated cell in real time: its devices in processes of their own, beside the host's, as a cell's devices run.

On a cell, the drives, the arm's controller, the sensor and the physical world run beside the host: the host's 2 ms
period holds the controller, the drivers and the wait for the arm's next data package, nothing else. The emulated
cell on its virtual clock runs the devices' side inside the host's period (lockstep, :mod:`.emulator`); in real time
that put the pybullet plant's step (8 substeps, about 1.5 ms of a loaded core) inside the host's period and missed
most deadlines. So ``EmulatedCell(..., realtime=True)`` is a :class:`RealtimeCell`:

* **the devices process** (``python -m flickctl.hardware.emulated.devices``, :class:`_DevicesWorld`): the pybullet
  plant and its link to the fake UR controller. It steps the world once per 2 ms of wall time since the throw's
  start, never ahead of the wall clock (behind, it runs slower than real time, not in bursts): the axes' latest
  setpoints and gains and the arm speed the controller commands in, the plant's TCP out to the fake UR (one binary
  round trip over the fake's plant link, which answers with the commanded speed), the new state to the drives;
* **the drives process** (its child, :class:`_Drives`): the two ODrives (:class:`~.emulator.EmulatedAxis`) and the
  IR sensor's emitting side (:class:`~.ir_sensor.EmulatedIRSensor` on its loopback TCP link,
  :data:`~.ir_sensor.REALTIME_LINK` says why not a pty), on their own 2 ms clock:
  take the CAN frames that arrived, tick the drives' watchdogs, send the axes' telemetry and the sensor's frame of
  the world's latest state (shared with the world through a memfd block, :class:`_Shared`). A process of its own
  because pybullet holds the GIL through each substep: the drives' messages must not wait for the world's step;
* **the host process** keeps the real drivers (FingerMotors over python-can, URArm over the real ur_rtde to the fake
  UR, IRSensor on the pty) and thin adapters: :class:`DevicesBus`, a python-can bus whose frames cross to the
  drives over a SOCK_SEQPACKET socket pair (one packet per frame), and the world the backend asks (``reset(setup)``,
  ``flight``: requests over a control connection to the devices process; ``object_in_flight()``: a byte the world
  publishes after each step, :class:`_InFlight`).

Between a throw's reset and the host's first speed command the world holds at the throw's start (the drives keep
reporting it), as a cell's arm at the end of its run-up holds its speed until the throw's first command; until the
controller runs a speed command of the throw the plant's arm keeps the throw's start speed (the run-up's last
``speedl`` is still held on a cell). After the throw the world runs on until the next reset.

Faults (:class:`~.emulator.Fault`) run on the virtual clock only: a real-time cell refuses them; ``can_tx_error``
(every host send raises ``CanOperationError``) works, as it is the host side's. A devices process that dies
(crash, kill) ends its drives and so closes the CAN socket: the host's next CAN read raises ``CanOperationError``
naming the exit (the backend's CAN-failure stop), a request to the world a :class:`BackendError`. The devices
process runs in its own session (a terminal's Ctrl-C reaches the host only, which stops the cell with its devices
alive and then closes them) and exits when the host's end of the control connection closes (the host exited).
"""

from __future__ import annotations

import collections
import functools
import math
import os
import select
import signal
import socket
import struct
import subprocess
import sys
import threading
import time
from typing import Any, Self

from flickctl.errors import BackendError
from flickctl.hardware.emulated.emulator import EmulatedCell

__all__ = ["RealtimeCell", "DevicesProcess", "CYCLE_S"]

CYCLE_S = 0.002
"""The devices' cycle: the plant's control period (500 Hz, what the ODrives' cyclic messages and the UR's RTDE
packages run at on the lab cell)."""
WORLD_IDLE_S = 0.0001
"""The least time the world's CPU is left idle between two of its steps (it sleeps that long before a step that
is already due). Why: the world runs under SCHED_FIFO on a CPU of its own and, behind in the scoop, back to back;
the kernel's ordinary-class workers stranded on that CPU then wait until it yields. One of them moves the IR sensor's
bytes from the pty's master to its slave (the tty flip buffer's work): its frames reached the host 144 ms late (p50;
a pty written every 2 ms from CPU 0, a FIFO spinner on CPU 1; /tmp/rt21/pty_lat.py, rt21-figures.md), and the
host's sensor watchdog stopped the throw. An idle 0.1 ms every 2 ms: p50 0.034 ms, max 2.3 ms (0.05 ms was not
enough: p50 4.2 ms). A cell's devices are microcontrollers of their own; this is the emulator's world only. Since
rt22 the sensor's frames no longer need that worker (:data:`~.ir_sensor.REALTIME_LINK`: the real-time cell's sensor
streams over loopback TCP; traced, the idle 0.1 ms did not save the pty's worker once the host's CPU was busy too);
the idle stays for the kernel's other ordinary-class work on the world's CPU."""
MAX_BEHIND_S = 0.02
"""A devices process more than this far behind its clock (descheduled) drops the backlog instead of stepping it in a
burst (10 cycles: a burst that long would feed the host 10 periods' telemetry at once)."""
FRAME = struct.Struct("<IBB8s")
"""One CAN frame between the processes: arbitration id, flags (1 remote, 2 extended id), DLC, 8 data bytes."""
START_TIMEOUT_S = 60.0
"""How long the devices process may take to start (an interpreter, pybullet, the profile) on a loaded machine."""
RESET_TIMEOUT_S = 60.0
"""How long a world reset (pybullet rebuilds the cell's bodies) may take on a loaded machine."""
REQUEST_TIMEOUT_S = 10.0
"""Any other request to the devices process: answered between two cycles (well under 10 s unless it hangs)."""
CYCLE_LOG = 60_000
"""The devices' own cycle figures kept: the last 2 minutes of cycles."""
SOCKET_BUFFER = 1 << 20
"""The CAN socket pair's send buffers (asked; the kernel caps it at net.core.wmem_max): frames queued while the host
does not read (before a throw) are dropped past it, as a CAN controller's receive queue overflows."""
FAKE_PRIORITY_ABOVE = 5
"""With ``fifo``: the fake UR's cycle thread this far above the host's loop (as ``bench/loop_timing.py --fake-ur
--realtime`` runs it): it stands for a controller, which no host process deschedules, and costs little."""
DEVICES_PRIORITY_BELOW = 10
"""With ``fifo``: the devices process this far below the host's loop. It stands for devices no host process
deschedules too, but its world thread needs up to a whole core (the plant's step costs more than the 2 ms cycle
during the scoop): above the host it would preempt the loop it is there to serve whenever they share a core; below
it, the host's short periods preempt it, and its lag shows in its own figures."""
READ_TRIES = 200
"""How often a reader of the shared block reads a section the writer is in the middle of before it keeps what it
read last (a write takes a microsecond; 200 reads, about 100 us, outlast it unless the writer was preempted)."""
DRIVES_PHASE_S = 0.001
"""The drives' cycles half a cycle after the fake UR controller's: the real-time cell's fake and drives keep to one
clock grid (``epoch + k * CYCLE_S``, the drives ``DRIVES_PHASE_S`` later). Why: the host's loop reads the CAN bus
once a period, right after the controller's package, and keeps each drive's newest frames; on clocks of their own
the drives' cycle fell at that read in some runs (the phase is whatever the processes' start times made it), and
the host then read two of their cycles in one period and none in the next, every other one: 168 of 612 periods of
a throw advanced two world states (bench/loop_timing.py --record, /work/notes/s11/rt23-figures.md), and a throw
whose one-step contact state was among those not read dropped its object (REPORT_BACKLOG). Half a period apart,
the drives' frames arrive mid-period, one cycle's to each read, as long as neither side jitters by 1 ms. A cell's
drives and controller keep clocks of their own, whose phase drifts; the plant's contact lasts one step, a cell's a
few milliseconds."""
REPORT_BACKLOG = 3
"""The drives report the world's states in order, one a cycle, and fall at most this many behind its latest before
they skip the oldest. Why not its latest state each cycle: the world, the drives and the host's loop run on 2 ms
clocks of their own, and a world that stepped twice between two of the drives' cycles (catching up after a late
step) had one of its states never reported. The plant's contact of the blade with the object is one such state, a
single step's torque departure (183 mN m for one 2 ms step, then back to the noise; the simulator's log, seed 0),
which the controller's contact detection needs; in a throw whose contact state the host never read
(bench/loop_timing.py --record; /work/notes/s11/rt23-figures.md) the finger did not extend at the touch, the object
rode up the blade until the sensor saw it (the fingertip 11 cm further) and fell off: the real-time cell's
"dropped" throws the simulator lands in bucket 1. 3 states (6 ms) at most behind: in the simulator, commands applied
and states read up to 2 periods late changed no outcome of seeds 0-5 (landing within 1.1 cm)."""
RECEIVED_KEPT = 1000
"""How many of the host's frames each of the drives' axes keeps in its record (:attr:`~.emulator.EmulatedAxis.received`:
the newest, 0.7 s of the throw loop's 3 frames a period per axis). Not all, as the axes on the virtual clock keep
them: the drives run from the cell's start to its close, and a record of every frame grew by 1,500 objects a second,
which CPython's cyclic collector walks in each full collection: in a copy of the drives' cycle with 60,000 frames
recorded, collections stopped the cycle for up to 144 ms (/work/notes/s11/rt23-figures.md); at the drives'
priority, above the host's loop on the host's CPU, each such stop is that long a stop of the host's loop."""
ONE_WAY = frozenset({"go"})
"""Requests the devices process does not answer (the host must not wait in its control period)."""


def _pack(arb: int, data: bytes, *, remote: bool = False, extended: bool = False, dlc: int | None = None) -> bytes:
    return FRAME.pack(arb, (1 if remote else 0) | (2 if extended else 0), len(data) if dlc is None else dlc,
                      bytes(data))


def _unpack(packet: bytes) -> tuple[int, int, int, bytes]:
    arb, flags, dlc, data = FRAME.unpack(packet)
    return arb, flags, dlc, data[:min(dlc, 8)]


# ----------------------------------------------------------------------------------------------------------------------
# the host's side


@functools.cache
def _devices_bus_type():
    """The host's CAN bus to the devices process (python-can imported on first use: the hardware extra is optional)."""
    import can

    class DevicesBus(can.BusABC):
        """A python-can bus whose frames cross to the emulated cell's devices process, one SOCK_SEQPACKET packet
        each. ``send`` never blocks (a full socket is python-can's ``CanOperationError("Transmit buffer full")``);
        ``recv`` waits with ``select``. Sends raise ``CanOperationError`` while the cell sets ``can_tx_error``.
        A devices process that has exited shows as ``CanOperationError`` naming the exit. The socket is the cell's:
        ``shutdown`` leaves it open for the next connection's bus."""

        def __init__(self, cell: RealtimeCell, sock: socket.socket):
            self._cell = cell
            self._sock = sock
            self.channel_info = f"emulated devices process (pid {cell.devices.pid}), CAN over a socket pair"
            super().__init__(channel=f"flickctl-devices-{cell.devices.pid}")

        def send(self, msg, timeout=None) -> None:
            if self._is_shutdown:
                raise can.CanOperationError("the bus is shut down")
            error = self._cell.can_tx_error
            if error is not None:
                raise can.CanOperationError(error)
            packet = _pack(msg.arbitration_id, bytes(msg.data), remote=msg.is_remote_frame,
                           extended=msg.is_extended_id, dlc=msg.dlc)
            try:
                self._sock.send(packet, socket.MSG_DONTWAIT)
            except BlockingIOError:
                raise can.CanOperationError("Transmit buffer full (the devices process does not read)") from None
            except OSError as e:
                raise can.CanOperationError(f"{self._cell.devices.exit_reason()} ({e.strerror})") from None

        def _recv_internal(self, timeout):
            try:
                # a read that does not wait (the control loop's, every period: FingerMotors.poll) goes straight to
                # the socket: a select first was one more system call for each of the period's frames
                if timeout is None or timeout > 0:
                    ready, _, _ = select.select([self._sock], [], [], timeout)
                    if not ready:
                        return None, False
                packet = self._sock.recv(FRAME.size, socket.MSG_DONTWAIT)
            except BlockingIOError:
                return None, False
            except (OSError, ValueError) as e:  # ValueError: the socket was closed under us
                raise can.CanOperationError(f"{self._cell.devices.exit_reason()} ({e})") from None
            if not packet:  # the other end closed: the devices process is gone
                raise can.CanOperationError(self._cell.devices.exit_reason())
            arb, flags, dlc, data = _unpack(packet)
            msg = can.Message(timestamp=time.time(), arbitration_id=arb, is_extended_id=bool(flags & 2),
                              is_remote_frame=bool(flags & 1), dlc=dlc, data=b"" if flags & 1 else data,
                              channel=self.channel_info)
            return msg, False

    return DevicesBus


class DevicesProcess:
    """The handle on the devices process: start it, ask it (``request``), tell it (one-way ``go``), close it.
    Requests come from one thread at a time (a lock keeps them whole); each waits for its answer while watching the
    process, so a process that died is a :class:`BackendError` naming its exit, never a hang."""

    def __init__(self, init: dict, *, ctrl: socket.socket, child_fds: tuple[int, ...]):
        from multiprocessing.connection import Connection

        self._lock = threading.Lock()
        self._broken: str | None = None
        self._closed = False
        self._proc = subprocess.Popen(
            [sys.executable, "-m", "flickctl.hardware.emulated.devices", *map(str, child_fds)],
            pass_fds=child_fds, stdin=subprocess.DEVNULL, start_new_session=True)
        self.pid = self._proc.pid
        self.info: dict = {}
        self._conn = Connection(ctrl.detach())
        try:
            self._conn.send(init)
            self.info = self._answer("start", START_TIMEOUT_S)
        except BaseException:
            self.close()
            raise

    def exit_reason(self) -> str:
        """What became of the process, in words (it may still be running)."""
        try:
            rc = self._proc.wait(timeout=0.2)  # its sockets close as it exits, a moment before it can be reaped
        except subprocess.TimeoutExpired:
            return f"the emulated cell's devices process (pid {self.pid}) stopped answering"
        if rc < 0:
            try:
                name = signal.Signals(-rc).name
            except ValueError:
                name = f"signal {-rc}"
            return f"the emulated cell's devices process (pid {self.pid}) was killed by {name}"
        if rc == DRIVES_ENDED:
            return (f"the emulated cell's drives process (pid {self.info.get('drives_pid')}) ended, and its devices "
                    f"process (pid {self.pid}) with it")
        return f"the emulated cell's devices process (pid {self.pid}) exited with code {rc}"

    def _answer(self, op: str, timeout_s: float) -> Any:
        deadline = time.monotonic() + timeout_s
        try:
            while not self._conn.poll(0.05):
                if self._proc.poll() is not None:
                    raise BackendError(f"{self.exit_reason()} (while it was to answer {op!r})")
                if time.monotonic() > deadline:
                    self._broken = f"it did not answer {op!r} within {timeout_s:g} s"
                    raise BackendError(f"the emulated cell's devices process (pid {self.pid}) did not answer {op!r} "
                                       f"within {timeout_s:g} s")
            status, value = self._conn.recv()
        except (EOFError, OSError):
            self._broken = self.exit_reason()
            raise BackendError(f"{self._broken} (while it was to answer {op!r})") from None
        except BaseException:  # Ctrl-C mid-request: the answer would arrive to the next request
            self._broken = f"a request ({op!r}) was interrupted"
            raise
        if status != "ok":
            raise BackendError(f"the emulated cell's devices process failed at {op!r}: {value}")
        return value

    def _send(self, op: str, args: tuple) -> None:
        if self._closed:
            raise BackendError("the emulated cell's devices process is closed")
        if self._broken is not None:
            raise BackendError(f"the link to the emulated cell's devices process is broken: {self._broken}")
        try:
            self._conn.send((op, args))
        except OSError:
            self._broken = self.exit_reason()
            raise BackendError(f"{self._broken} (while it was sent {op!r})") from None

    def request(self, op: str, *args: Any, timeout_s: float = REQUEST_TIMEOUT_S) -> Any:
        with self._lock:
            self._send(op, args)
            if op in ONE_WAY:
                return None
            return self._answer(op, timeout_s)

    @property
    def alive(self) -> bool:
        return self._proc.poll() is None

    def kill(self) -> None:
        """Kill the process now (tests: a devices process that crashes mid-throw)."""
        self._proc.kill()

    def close(self, timeout_s: float = 5.0) -> None:
        """Ask the process to stop, wait for it (``timeout_s``), kill it if it does not; idempotent."""
        if self._closed:
            return
        self._closed = True
        if self._proc.poll() is None and self._broken is None:
            try:
                with self._lock:
                    self._conn.send(("close", ()))
            except OSError:
                pass
        try:
            self._conn.close()  # EOF on its side: it exits even if it missed the request
        except OSError:
            pass
        try:
            self._proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self._proc.kill()
            self._proc.wait()


class _RemotePlant:
    """What the host knows of the devices process's plant: its settings (the backend records the fidelity). The
    plant itself is in the other process: anything else (a camera) is refused with the reason."""

    def __init__(self, settings):
        self.settings = settings

    def __getattr__(self, name: str):
        raise BackendError(f"the emulated cell's plant runs in its devices process in real time; {name!r} is not "
                           "reachable from the host (e.g. --video needs --emulate without --realtime)",
                           field="--realtime")


@functools.cache
def _flight_fields() -> frozenset[str]:
    """The fields of the plant's FlightRecord (what the host may read of the remote one)."""
    import dataclasses

    from flickctl.sim.plant import FlightRecord

    return frozenset(f.name for f in dataclasses.fields(FlightRecord))


class _RemoteFlight:
    """The plant's :class:`~flickctl.sim.plant.FlightRecord` as the devices process has it. Reading a field fetches
    the whole record once and keeps it until the host's next period or request to the world (so that the fields a
    measurement reads come from one snapshot)."""

    def __init__(self, cell: RealtimeCell):
        self._cell = cell

    def __getattr__(self, name: str):
        if name in _flight_fields():
            return getattr(self._cell._flight_snapshot(), name)
        raise AttributeError(name)


class _SensorPort:
    """The host's view of the emulated IR sensor: the pty its driver opens (the emitting side is the devices')."""

    def __init__(self, port: str):
        self.port = port


class RealtimeCell(EmulatedCell):
    """``EmulatedCell(..., realtime=True)``: the devices in their own process (see the module docstring). The same
    interface for the backend and the bench: ``make_backend()``, ``reset(setup)``, ``object_in_flight()``,
    ``flight``, ``plant.settings``, ``rtde`` (the fake UR and ur_rtde, host side), ``now`` (wall time),
    ``can_tx_error``, ``close()``; and :meth:`cycle_figures` (the devices' own cycles), ``devices`` (the process)."""

    def __init__(self, profile, hw, *, noise=None, settings=None, realtime: bool = True, faults=(),
                 fifo: bool | None = None, sensor_link: str | None = None):
        """The hardware file's scheduling (``realtime:``) as a cell's host would run it, plus the devices' part:

        * ``policy: fifo`` (``fifo`` None: as the file says; False: the OS's default for every process): the host's
          control threads as on a cell (URArm's ``rt_priority`` and ``spin``), the fake UR's cycle thread and the
          drives :data:`FAKE_PRIORITY_ABOVE` above them, the world :data:`DEVICES_PRIORITY_BELOW` below (see there
          why);
        * ``cpus``: the host's control threads, the fake UR and the drives on ``cpus.host``, the world's process on
          ``cpus.world`` (its step needs up to a whole CPU: sharing one with the host's loop made both miss);
        * ``keep_awake``: a SCHED_IDLE poller on each of those CPUs (:class:`~flickctl.hardware.realtime.KeepAwake`).

        ``sensor_link``: the emulated IR sensor's link to the host (:data:`~.ir_sensor.LINKS`; None:
        :data:`~.ir_sensor.REALTIME_LINK`, see there why not the pty; ``"pty"``: as before, for a side-by-side
        measurement, ``bench/loop_timing.py --sensor-link pty``).

        Refused before anything starts (exit 2, naming the file and field): a CPU this host lacks, fifo without the
        privilege (:func:`~flickctl.hardware.realtime.check_scheduling`)."""
        from flickctl.hardware.emulated.ir_sensor import LINKS, REALTIME_LINK
        from flickctl.hardware.emulated.ur_link import URLink
        from flickctl.hardware.realtime import KeepAwake, check_scheduling, pin_process
        from flickctl.sim.plant import PlantSettings

        sensor_link = REALTIME_LINK if sensor_link is None else sensor_link
        if sensor_link not in LINKS:
            raise ValueError(f"sensor_link {sensor_link!r} is not one of {', '.join(LINKS)}")
        self.sensor_link = sensor_link

        if faults:
            raise BackendError("fault injection runs on the emulated cell's virtual clock only: in real time the "
                               "devices run in their own process, which does not inject "
                               f"{', '.join(sorted({f.kind for f in faults}))} (drop --realtime, or the faults)",
                               field="faults")
        if not realtime:
            raise ValueError("RealtimeCell is the real-time emulated cell: realtime must be True")
        rt = hw.realtime
        use_fifo = rt.policy == "fifo" and (fifo is None or bool(fifo))
        if not use_fifo and rt.policy == "fifo":
            hw = hw.model_copy(update={"realtime": rt.model_copy(update={"policy": "none"})})
            rt = hw.realtime
        check_scheduling(hw, emulated=True, highest_priority=rt.priority + FAKE_PRIORITY_ABOVE)
        self.profile = profile
        self.hw = hw
        self.realtime = True
        self.faults = ()
        self.rt_priority: int | None = rt.priority if use_fifo else None
        self.spin_s = rt.spin if self.rt_priority is not None else 0.0
        self.host_cpus = rt.cpus.host
        self.world_cpus = rt.cpus.world
        self.keep_awake = rt.keep_awake
        self.world_awake: KeepAwake | None = None
        self.frozen = False
        self._wall0 = time.perf_counter()
        self.plant = _RemotePlant(settings or PlantSettings())  # type: ignore[assignment]
        self.flight = _RemoteFlight(self)  # type: ignore[assignment]
        self._gen = 0  # bumped by every host period and world request: the flight snapshot's age
        self._flight: tuple[int, Any] | None = None
        self._go_pending = False
        self._closed = False
        self.devices: Any = None
        self.rtde: Any = None
        self._in_flight: _InFlight | None = None
        pairs = []
        try:
            ctrl_host, ctrl_child = socket.socketpair(socket.AF_UNIX, socket.SOCK_STREAM)
            pairs += [ctrl_host, ctrl_child]
            can_host, can_child = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
            pairs += [can_host, can_child]
            link_fake, link_dev = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
            pairs += [link_fake, link_dev]
            for s in (can_host, can_child):
                s.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, SOCKET_BUFFER)
            self._can_sock = can_host
            p = self.rt_priority
            above = None if p is None else min(p + FAKE_PRIORITY_ABOVE, 98)
            epoch = time.perf_counter()  # the cell's clock grid: the fake's cycles on it, the drives' DRIVES_PHASE_S on
            self.rtde = URLink(axis=hw.arm.x_axis, origin=hw.arm.x_origin, external_tcp=True, lockstep=False,
                               plant_link=link_fake, rt_priority=above, epoch=epoch)
            s = profile.finger.sensor
            if self.host_cpus:
                pin_process(self.host_cpus, self.rtde.fake.pid)  # its threads started later inherit it
            init = {"profile": profile, "hw": hw, "noise": noise, "settings": self.plant.settings,
                    "window": (s.window_min, s.window_max), "sensor_link": sensor_link,
                    "rt_priority": None if p is None else max(p - DEVICES_PRIORITY_BELOW, 1),
                    "drives_rt_priority": above, "cpus": self.world_cpus, "drives_cpus": self.host_cpus,
                    "drives_epoch": epoch + DRIVES_PHASE_S}
            self._in_flight = _InFlight.create()
            self.devices = DevicesProcess(init, ctrl=ctrl_host,
                                          child_fds=(ctrl_child.fileno(), can_child.fileno(), link_dev.fileno(),
                                                     self._in_flight.fd))
            if self.keep_awake and self.world_cpus:
                self.world_awake = KeepAwake(self.world_cpus)
        except BaseException:
            self._close_parts()
            for p in pairs:
                p.close()
            raise
        for p in (ctrl_child, can_child, link_fake, link_dev):  # the children have their copies
            p.close()
        self.sensor = _SensorPort(self.devices.info["sensor_port"])  # type: ignore[assignment]

    # -- wiring the real drivers ---------------------------------------------------------------------------------
    def host_bus(self):
        return _devices_bus_type()(self, self._can_sock)

    def period(self) -> float:
        raise RuntimeError("in real time the emulated cell's devices cycle in their own process; period() is the "
                           "virtual clock's")

    # -- the world -------------------------------------------------------------------------------------------------
    def reset(self, setup) -> None:
        self._gen += 1
        start = self.devices.request("reset", setup, timeout_s=RESET_TIMEOUT_S)
        # the arm is where the plant starts it: the controller reports that position before the host's first read
        if not self.rtde.wait_tcp(start["tcp_x"]):
            raise BackendError("the emulated UR controller's start pose did not reach ur_rtde's receive interface "
                               "(the link is down, or the machine is too loaded)")
        self._go_pending = True

    def go(self) -> None:
        """The host's first speed command of the throw: the world, held at the throw's start since the reset, runs
        from the devices' next cycle (one-way: the host's period does not wait for it)."""
        if self._go_pending:
            self._go_pending = False
            self.devices.request("go")

    def host_period(self) -> None:
        """One of the host's periods went by (the flight snapshot is old)."""
        self._gen += 1

    def object_in_flight(self):
        """The world's object in flight (its last step; :class:`_InFlight` says why not a request); a devices
        process that has exited is a BackendError naming it, as a request would be."""
        self._gen += 1
        flag = self._in_flight
        if flag is None:
            raise BackendError("the emulated cell is closed")
        if not self.devices.alive:
            raise BackendError(self.devices.exit_reason())
        return flag.read()

    def _flight_snapshot(self):
        if self._flight is None or self._flight[0] != self._gen:
            self._flight = (self._gen, self.devices.request("flight"))
        return self._flight[1]

    def cycle_figures(self) -> dict:
        """The devices' own cycles since the last reset's go: ``began``/``ended`` (wall times, perf_counter: the same
        clock in every process), ``due`` (when each was due on the 2 ms clock), ``dropped`` (cycles skipped after
        falling behind), ``frames_dropped`` (telemetry frames the host's full socket refused), ``step`` / ``link`` (each
        cycle's plant step and round trip to the fake UR [s]), ``torque`` (the plant's two motor torques after each
        step [N m]: what the drives could report, to compare with what the host read)."""
        return self.devices.request("figures")

    def _close_parts(self) -> None:
        if self.world_awake is not None:
            self.world_awake.close()
            self.world_awake = None
        if self.devices is not None:
            self.devices.close()
        if self.rtde is not None:
            self.rtde.close()
        sock = getattr(self, "_can_sock", None)
        if sock is not None:
            sock.close()
        if self._in_flight is not None:
            self._in_flight.close()
            self._in_flight = None

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._close_parts()


# ----------------------------------------------------------------------------------------------------------------------
# the devices' side (the child process)


class _MemBlock:
    """A block of shared memory between the emulated cell's processes: a memfd of ``SIZE`` bytes, mapped. The
    creator makes it (:meth:`create`; the descriptor is close-on-exec, so only the process it is handed to by
    ``pass_fds`` maps it too) and the other side maps the descriptor it was given (``cls(fd)``)."""

    SIZE: int
    NAME: str

    def __init__(self, fd: int):
        import mmap

        self.fd = fd
        self.mem = mmap.mmap(fd, self.SIZE)

    @classmethod
    def create(cls) -> Self:
        fd = os.memfd_create(cls.NAME)
        os.ftruncate(fd, cls.SIZE)
        return cls(fd)

    def close(self) -> None:
        self.mem.close()
        os.close(self.fd)


class _InFlight(_MemBlock):
    """Whether the world's object is in flight, as the world last stepped it: one byte of a memfd the host creates
    and the devices process maps (0 no throw set up yet, 1 no, 2 yes), written by the world after each reset and
    step, read by the host with no request. Why: the host asks it every period from a throw's end until the object
    lands (``drive``'s ``finished``), and as a request its answer waited for the devices process's GIL, which the
    world's plant step holds: 0.37 and 0.75 ms of the host's period per call on average (two profiled runs), up to a
    whole step (/work/notes/s12/rt24-figures.md). A single byte needs no sequence lock."""

    SIZE = 1
    NAME = "flickctl-in-flight"  # the host creates it; pass_fds hands it to the devices process

    def write(self, in_flight: bool | None) -> None:
        self.mem[0] = 0 if in_flight is None else 2 if in_flight else 1

    def read(self) -> bool | None:
        v = self.mem[0]
        return None if v == 0 else v == 2


class _Shared(_MemBlock):
    """The block the world and the drives share (a memfd both map): the world's states, written by the world after
    each plant step into a ring of :data:`STATE_SLOTS` with their count (the drives report them in order:
    :data:`REPORT_BACKLOG` says why); the axes' commands (closed loop, setpoint, gains), written by the drives after
    each of their cycles; the drives' cycle log (a ring of wall times) and counters. Each section has one writer and
    a sequence lock (odd while it is written: the reader reads again), so neither side ever reads half a write."""

    STATE = struct.Struct("<Q8d")  # seq; has_state, pos x2, vel x2, torque x2, proximity (NaN: none)
    WRITTEN = struct.Struct("<QQ")  # seq; how many states the world has written (state k is in slot k % STATE_SLOTS)
    STATE_SLOTS = 16
    AXES = struct.Struct("<Q6d")  # seq; closed loop and setpoint angle of axis 1, of axis 2; kp, kd (motor 1's)
    COUNTERS = struct.Struct("<QQ")  # ticks logged (ring index), telemetry frames dropped
    RING = 8192  # the drives' last 16 s of cycles
    SIZE = WRITTEN.size + STATE_SLOTS * STATE.size + AXES.size + COUNTERS.size + RING * 8

    NAME = "flickctl-devices"  # the devices process creates it; pass_fds hands it to the drives process only

    def __init__(self, fd: int):
        super().__init__(fd)
        self._states_at = self.WRITTEN.size
        self._axes_at = self._states_at + self.STATE_SLOTS * self.STATE.size
        self._counters_at = self._axes_at + self.AXES.size
        self._ring_at = self._counters_at + self.COUNTERS.size
        self._written = 0  # the writer's count (the world's side)

    def _write(self, st: struct.Struct, at: int, values: tuple) -> None:
        (seq,) = struct.unpack_from("<Q", self.mem, at)
        struct.pack_into("<Q", self.mem, at, seq + 1)
        st.pack_into(self.mem, at, seq + 1, *values)
        struct.pack_into("<Q", self.mem, at, seq + 2)

    def _read(self, st: struct.Struct, at: int) -> tuple | None:
        """The section's values, or None if the writer stayed in the middle of a write for :data:`READ_TRIES`
        reads (the writer preempted mid-write: a reader at a higher real-time priority on its core would spin
        forever; the caller keeps what it read before)."""
        for _ in range(READ_TRIES):
            first = st.unpack_from(self.mem, at)
            if first[0] % 2 == 0 and struct.unpack_from("<Q", self.mem, at)[0] == first[0]:
                return first[1:]
        return None

    def _slot_at(self, k: int) -> int:
        return self._states_at + (k % self.STATE_SLOTS) * self.STATE.size

    def write_state(self, s) -> None:
        """The world's next state (the world is the only writer): into its slot, then the count."""
        prox = math.nan if s.proximity is None else float(s.proximity)
        self._write(self.STATE, self._slot_at(self._written), (1.0, *map(float, s.motor_pos), *map(float, s.motor_vel),
                                                               *map(float, s.motor_torque), prox))
        self._written += 1
        self._write(self.WRITTEN, 0, (self._written,))

    def written(self) -> int | None:
        """How many states the world has written (None: it is in the middle of writing the count)."""
        values = self._read(self.WRITTEN, 0)
        return None if values is None else int(values[0])

    def read_state(self, k: int | None = None) -> tuple | None:
        """The world's state ``k`` (None: its latest) as (positions, velocities, torques, proximity); None: no
        throw set up yet, no such state (not yet written, or overwritten: more than :data:`STATE_SLOTS` ago), or
        the world is in the middle of writing it."""
        n = self.written()
        if n is None or n == 0:
            return None
        k = n - 1 if k is None else k
        if not n - self.STATE_SLOTS < k < n:
            return None
        values = self._read(self.STATE, self._slot_at(k))
        if values is None or not values[0]:
            return None
        _, p0, p1, v0, v1, t0, t1, prox = values
        return (p0, p1), (v0, v1), (t0, t1), None if math.isnan(prox) else prox

    def write_axes(self, values: tuple) -> None:
        self._write(self.AXES, self._axes_at, values)

    def read_axes(self) -> tuple | None:
        return self._read(self.AXES, self._axes_at)

    def counters(self) -> tuple[int, int]:
        return self.COUNTERS.unpack_from(self.mem, self._counters_at)

    def set_counters(self, ticks: int, dropped: int) -> None:
        self.COUNTERS.pack_into(self.mem, self._counters_at, ticks, dropped)

    def log_tick(self, k: int, t: float) -> None:
        struct.pack_into("<d", self.mem, self._ring_at + 8 * (k % self.RING), t)

    def ticks(self, since: int) -> list[float]:
        n, _ = self.counters()
        first = max(since, n - self.RING)
        return [struct.unpack_from("<d", self.mem, self._ring_at + 8 * (k % self.RING))[0] for k in range(first, n)]


class _Drives:
    """The drives process (``python -m flickctl.hardware.emulated.devices --drives``): the two ODrives' and the IR
    sensor's firmware. Every :data:`CYCLE_S` of wall time: take the CAN frames that arrived (the axes' commands),
    tick the axes (their watchdogs), publish the axes' commands to the world, send the axes' telemetry and the
    sensor's frame of the world's latest state. Its own process and clock, as on a cell: a plant step that takes
    longer than a cycle (the scoop's contacts: 2.2 ms p50 on this machine at load 2, 4-6 ms at load 7) delays the
    world, not the drives' cyclic messages, which the host's encoder watchdog would otherwise read as a silent
    drive; and no GIL is shared with pybullet (which holds it through each ``stepSimulation``: a thread of the
    world's process waited up to 6 ms for it, measured)."""

    def __init__(self, hw, window, can_sock: socket.socket, shared: _Shared, sensor_link: str = "tcp",
                 epoch: float | None = None):
        """``epoch``: the wall time the drives' cycles keep to, one at ``epoch + k * CYCLE_S`` (the cell's clock grid
        shifted by :data:`DRIVES_PHASE_S`); None: from when :meth:`run` starts."""
        from flickctl.hardware.emulated.emulator import make_axes
        from flickctl.hardware.emulated.ir_sensor import EmulatedIRSensor

        self.hw = hw
        self.axes = make_axes(hw, keep=RECEIVED_KEPT)
        self.sensor = EmulatedIRSensor(window=window, link=sensor_link)
        self.can = can_sock
        self.can.setblocking(False)
        self.shared = shared
        self.epoch = epoch
        self._state: tuple | None = None
        self._next = 0  # the world's next state to report (its index in the world's count)
        self.skipped = 0  # world states never reported (more than REPORT_BACKLOG behind)
        self.ticks = 0
        self.dropped = 0

    def close(self) -> None:
        self.sensor.close()
        self.can.close()
        self.shared.close()

    def _drain(self) -> None:
        from flickctl.hardware.emulated.emulator import deliver_frame

        while True:
            try:
                packet = self.can.recv(FRAME.size)
            except BlockingIOError:
                return
            if not packet:
                raise EOFError("the host closed the CAN socket")
            arb, flags, _, data = _unpack(packet)
            deliver_frame(self.axes, arb, data, remote=bool(flags & 1))

    def _next_state(self) -> tuple | None:
        """The world's oldest state not yet reported (REPORT_BACKLOG: why not its latest), or None: none new."""
        n = self.shared.written()
        if n is None or n <= self._next:
            return None
        if n - self._next > REPORT_BACKLOG:
            self.skipped += n - REPORT_BACKLOG - self._next
            self._next = n - REPORT_BACKLOG
        state = self.shared.read_state(self._next)
        if state is not None:
            self._next += 1
        return state

    def cycle(self) -> None:
        self._drain()
        state = self._next_state()
        if state is None:
            state = self._state  # none new (the world held, or behind), mid-write, or no throw yet: the last again
        if state is None:
            return  # no throw set up yet: the drives take their configuration, report nothing
        self._state = state
        for ax in self.axes.values():
            ax.tick(CYCLE_S)
        a1, a2 = (self.axes[m.node_id] for m in self.hw.motors)
        kp, kd = a1.gains()  # the port sends both axes the same gains: the plant takes motor 1's (finger_command)
        self.shared.write_axes((float(a1.closed_loop), a1.setpoint_angle(), float(a2.closed_loop),
                                a2.setpoint_angle(), kp, kd))
        pos, vel, tau, prox = state
        for i, m in enumerate(self.hw.motors):
            for arb, data in self.axes[m.node_id].telemetry(pos[i], vel[i], tau[i]):
                try:
                    self.can.send(_pack(arb, data), socket.MSG_DONTWAIT)
                except BlockingIOError:  # the host does not read (before a throw): the frame is lost
                    self.dropped += 1
        self.sensor.emit(prox)

    def run(self, conn) -> None:
        """Until the world's end of ``conn`` closes (the world process ended)."""
        from flickctl.hardware.emulated.fake_ur import _on_grid

        next_t = _on_grid(self.epoch, time.perf_counter())
        while True:
            left = next_t - time.perf_counter()
            if left > 0:
                # select's timeout has microseconds (Connection.poll rounds up to milliseconds); no spin: a drive's
                # cyclic messages jitter by tens of microseconds on a cell too, and a spin at the drives' real-time
                # priority would take the CPU from the host's loop
                if select.select([conn], [], [], left)[0]:
                    return  # the world closed its end (or wrote: it never does): stop
                continue
            next_t += CYCLE_S
            if time.perf_counter() - next_t > MAX_BEHIND_S:
                next_t = _on_grid(self.epoch, time.perf_counter())
            self.cycle()
            self.shared.log_tick(self.ticks, time.perf_counter())
            self.ticks += 1
            self.shared.set_counters(self.ticks, self.dropped)


DRIVES_ENDED = 3
"""The devices process's exit code when its drives process ended under it (killed, crashed)."""


class _DrivesEnded(RuntimeError):
    pass


class _DevicesWorld:
    """The devices process: the plant and its link to the fake UR, with the drives (:class:`_Drives`) in a process
    of their own beside it (see the module docstring). Two threads:

    * **the world** (the main thread, :meth:`run`): one plant step of 2 ms per 2 ms of wall time since the throw's
      go, never ahead of the wall clock: step with the axes' latest commands (from the drives) and the arm speed the
      fake UR commands, publish the TCP to the fake (one round trip) and the new state to the drives. Behind by more
      than :data:`MAX_BEHIND_S`, it drops the backlog (it runs slower than real time, it does not run in bursts);
    * **the control connection** (:meth:`_control_loop`): the host's requests, answered at once where they read what
      the world published (``figures``, ``go``), or handed to the world thread between two steps where
      they touch the plant (``reset``, ``flight``)."""

    def __init__(self, init: dict, can_sock: socket.socket, link: socket.socket, in_flight: _InFlight):
        from multiprocessing.connection import Connection

        from flickctl.hardware.realtime import pin_process
        from flickctl.sim.plant import BulletPlant

        self.profile = init["profile"]
        self.hw = init["hw"]
        self.rt_priority = init.get("rt_priority")
        self.affinity = pin_process(init.get("cpus"))  # before its own threads and child (the drives pin themselves)
        self.scheduling = "OS default"
        self.link = link
        self.shared = _Shared.create()
        mine, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_STREAM)
        try:
            self._drives = subprocess.Popen(
                [sys.executable, "-m", "flickctl.hardware.emulated.devices", "--drives", str(theirs.fileno()),
                 str(can_sock.fileno()), str(self.shared.fd)],
                pass_fds=(theirs.fileno(), can_sock.fileno(), self.shared.fd), stdin=subprocess.DEVNULL)
        finally:
            theirs.close()
            can_sock.close()  # the drives' now
        self._drives_conn = Connection(mine.detach())
        try:
            self._drives_conn.send({"hw": self.hw, "window": init["window"], "sensor_link": init["sensor_link"],
                                    "rt_priority": init.get("drives_rt_priority"), "cpus": init.get("drives_cpus"),
                                    "epoch": init.get("drives_epoch")})
            if not self._drives_conn.poll(START_TIMEOUT_S):
                raise RuntimeError("the drives process did not start")
            status, info = self._drives_conn.recv()
            if status != "ok":
                raise RuntimeError(f"the drives process failed to start: {info}")
            self.sensor_port = info["sensor_port"]
            self.drives_scheduling = info["scheduling"]
            self.plant = BulletPlant(self.profile, settings=init["settings"], noise=init["noise"])
            self.plant.connect()
        except BaseException:
            self._stop_drives()
            self.shared.close()
            raise
        self.state: Any = None  # the world's latest state
        self.setup: Any = None
        self.running = False  # the world steps (after the host's go); before: held at the throw's start
        self.go_at: float | None = None
        self.steps = 0  # plant steps since the go
        self.in_flight: bool | None = None
        self._in_flight = in_flight  # published for the host (_InFlight)
        self.speed_seen = False
        self.arm_speed = 0.0
        self.dropped_cycles = 0
        self._ticks_from = 0
        self._frames_from = 0
        self.step_s = self.link_s = 0.0  # the last cycle's plant step and round trip to the fake UR [s]
        self._axes: tuple = (0.0,) * 6  # the drives' last commands (idle until they publish)
        self.cycles: collections.deque[tuple[float, ...]] = collections.deque(maxlen=CYCLE_LOG)
        self.failed: BaseException | None = None  # what stopped the control thread (the process then exits)
        self._stop = threading.Event()
        self._wake = threading.Event()  # the world thread has a job or a go
        self._jobs: collections.deque[tuple[str, tuple, Any]] = collections.deque()
        self._send_lock = threading.Lock()

    def _stop_drives(self) -> None:
        try:
            self._drives_conn.close()  # EOF: the drives stop
        except OSError:
            pass
        try:
            self._drives.wait(timeout=2.0)
        except subprocess.TimeoutExpired:
            self._drives.kill()
            self._drives.wait()

    def close(self) -> None:
        self._stop.set()
        self._stop_drives()
        self.plant.disconnect()
        self.link.close()
        self.shared.close()
        self._in_flight.close()

    # -- the control connection's thread ---------------------------------------------------------------------------
    def _reply(self, conn, op: str, value: Any) -> None:
        if op in ONE_WAY:
            return
        with self._send_lock:
            if isinstance(value, Exception):
                conn.send(("error", f"{type(value).__name__}: {value}"))
            else:
                conn.send(("ok", value))

    def _control_loop(self, conn) -> None:
        try:
            while not self._stop.is_set():
                try:
                    if not conn.poll(0.1):
                        continue
                    op, args = conn.recv()
                except (EOFError, OSError):
                    op, args = "close", ()
                if op == "close":
                    return
                if op in ("reset", "flight"):  # the plant's: between two steps of the world thread
                    self._jobs.append((op, args, conn))
                    self._wake.set()
                    continue
                try:
                    value = getattr(self, f"op_{op}")(*args)
                except Exception as e:  # reported to the host (a BackendError there), the process goes on
                    value = e
                self._reply(conn, op, value)
        except BaseException as e:
            self.failed = e
        finally:
            self._stop.set()
            self._wake.set()

    def op_go(self) -> None:
        if self.state is not None and not self.running:
            self.go_at = time.perf_counter()
            self.steps = 0
            self.running = True
            self._wake.set()

    def op_figures(self) -> dict:
        c = list(self.cycles)
        _, frames = self.shared.counters()
        return {"due": [x[0] for x in c], "began": [x[1] for x in c], "ended": [x[2] for x in c],
                "step": [x[3] for x in c], "link": [x[4] for x in c], "torque": [x[5:7] for x in c],
                "dropped": self.dropped_cycles,
                "frames_dropped": frames - self._frames_from, "drives_at": self.shared.ticks(self._ticks_from),
                "scheduling": self.scheduling, "drives_scheduling": self.drives_scheduling}

    # -- the world's thread ----------------------------------------------------------------------------------------
    def op_reset(self, setup) -> dict:
        from flickctl.hardware.realtime import freeze_heap

        self.running = False
        state = self.plant.reset(setup)
        self.setup = setup
        self.speed_seen = False
        self.arm_speed = float(setup.tcp_v0)
        self.in_flight = self.plant.object_in_flight()
        self._in_flight.write(self.in_flight)
        self.cycles.clear()
        self.dropped_cycles = 0
        self._link(state.tcp_x, state.tcp_v)
        self.state = state
        self.shared.write_state(state)
        self._ticks_from, self._frames_from = self.shared.counters()
        freeze_heap()  # the rebuilt world's objects out of the throw's collections (freeze_heap: why)
        return {"tcp_x": float(state.tcp_x), "tcp_v": float(state.tcp_v)}

    def op_flight(self):
        return self.plant.flight

    def _link(self, x: float, v: float) -> None:
        """Publish the TCP to the fake UR; take the speed it commands (for the next step)."""
        from flickctl.hardware.emulated.fake_ur import PLANT_REPLY, PLANT_REQUEST

        self.link.send(PLANT_REQUEST.pack(x, v))
        reply = self.link.recv(PLANT_REPLY.size)
        if len(reply) != PLANT_REPLY.size:
            raise EOFError("the fake UR controller closed the plant link")
        speed, speed_on, _ = PLANT_REPLY.unpack(reply)
        if self.running:
            # until the controller runs a speed command of this throw, the run-up's speed holds (see the docstring)
            self.speed_seen = self.speed_seen or bool(speed_on)
            self.arm_speed = float(speed) if self.speed_seen else float(self.setup.tcp_v0)

    def _step(self) -> None:
        from flickctl.domain.port import Command
        from flickctl.hardware.emulated.emulator import finger_command

        axes = self.shared.read_axes()
        if axes is not None:  # None: the drives are mid-write; the last commands hold
            self._axes = axes
        on1, sp1, on2, sp2, kp, kd = self._axes
        setpoint, kp, kd = finger_command((bool(on1), bool(on2)), (sp1, sp2), (kp, kd), self.state.motor_pos)
        self.plant.send(Command(self.arm_speed, setpoint, kp, kd))
        t0 = time.perf_counter()
        state = self.plant.step()
        self.step_s = time.perf_counter() - t0
        self.shared.write_state(state)
        t0 = time.perf_counter()
        self._link(state.tcp_x, state.tcp_v)
        self.link_s = time.perf_counter() - t0
        self.in_flight = self.plant.object_in_flight()
        self._in_flight.write(self.in_flight)
        self.state = state

    def _run_jobs(self) -> None:
        while self._jobs:
            op, args, conn = self._jobs.popleft()
            try:
                value = getattr(self, f"op_{op}")(*args)
            except Exception as e:
                value = e
            self._reply(conn, op, value)

    def run(self, conn) -> None:
        """The world's clock, with the control connection's thread beside it, until the host closes the connection,
        the control thread fails or the drives process ends."""
        p = self.rt_priority
        if p is not None:  # before the control thread starts: it inherits the main thread's policy
            from flickctl.hardware.realtime import set_thread_fifo

            self.scheduling = set_thread_fifo(p, "devices process").detail
        self.scheduling += f", {self.affinity}"
        control = threading.Thread(target=self._control_loop, args=(conn,), name="devices-control", daemon=True)
        control.start()
        last_end = 0.0  # when the last step ended
        try:
            while not self._stop.is_set():
                if self._drives.poll() is not None:
                    raise _DrivesEnded(f"the drives process ended (exit code {self._drives.returncode})")
                self._run_jobs()
                if not self.running or self.go_at is None:
                    self._wake.wait(0.05)
                    self._wake.clear()
                    continue
                due = self.go_at + self.steps * CYCLE_S
                now = time.perf_counter()
                if due > now:
                    self._wake.wait(due - now)  # a job or a new throw wakes it early
                    self._wake.clear()
                    continue
                if now - due > MAX_BEHIND_S:  # fell behind: it runs slower than real time, not in bursts
                    skipped = math.floor((now - due) / CYCLE_S)
                    self.dropped_cycles += skipped
                    self.go_at += skipped * CYCLE_S
                    due += skipped * CYCLE_S
                idle = WORLD_IDLE_S - (time.perf_counter() - last_end)
                if idle > 0:  # back to back (behind): leave the CPU to ordinary-class work a moment first
                    time.sleep(idle)
                began = time.perf_counter()
                self._step()
                self.steps += 1
                last_end = time.perf_counter()
                tau = self.state.motor_torque
                self.cycles.append((due, began, last_end, self.step_s, self.link_s, float(tau[0]), float(tau[1])))
        finally:
            self._stop.set()
            control.join(timeout=2.0)
        if self.failed is not None:
            raise self.failed


def _drives_main(argv: list[str]) -> int:
    from multiprocessing.connection import Connection

    conn_fd, can_fd, mem_fd = (int(a) for a in argv)
    conn = Connection(conn_fd)
    try:
        init = conn.recv()
    except EOFError:
        return 0
    from flickctl.hardware.realtime import freeze_heap, pin_process, set_thread_fifo

    scheduling = "OS default"
    if init.get("rt_priority") is not None:
        scheduling = set_thread_fifo(init["rt_priority"], "drives process").detail
    scheduling += f", {pin_process(init.get('cpus'))}"
    drives = _Drives(init["hw"], init["window"], socket.socket(fileno=can_fd), _Shared(mem_fd),
                     sensor_link=init["sensor_link"], epoch=init.get("epoch"))
    freeze_heap()  # its set-up's objects out of every later collection (freeze_heap: why)
    try:
        conn.send(("ok", {"sensor_port": drives.sensor.port, "scheduling": scheduling}))
        drives.run(conn)
    except (EOFError, BrokenPipeError, ConnectionResetError):
        return 0  # the host or the world went away
    finally:
        drives.close()
        conn.close()
    return 0


def _child_main(argv: list[str]) -> int:
    from multiprocessing.connection import Connection

    if argv and argv[0] == "--drives":
        return _drives_main(argv[1:])
    ctrl_fd, can_fd, link_fd, flag_fd = (int(a) for a in argv)
    conn = Connection(ctrl_fd)
    can_sock = socket.socket(fileno=can_fd)
    link = socket.socket(fileno=link_fd)
    in_flight = _InFlight(flag_fd)
    try:
        init = conn.recv()
    except EOFError:
        return 0
    try:
        world = _DevicesWorld(init, can_sock, link, in_flight)
    except Exception as e:
        conn.send(("error", f"{type(e).__name__}: {e}"))
        return 1
    try:
        conn.send(("ok", {"sensor_port": world.sensor_port, "pid": os.getpid(), "drives_pid": world._drives.pid}))
        world.run(conn)
    except (EOFError, BrokenPipeError, ConnectionResetError):
        return 0  # the host went away
    except _DrivesEnded:
        return DRIVES_ENDED
    finally:
        world.close()
        conn.close()
    return 0


if __name__ == "__main__":
    sys.exit(_child_main(sys.argv[1:]))
