"""The arm that carries the finger: a small :class:`Arm` interface and a UR driver over ur_rtde.

The controller only needs a 1-D arm: the TCP moves along the flick frame's +x (toward the buckets) at up to
~1.5 m/s, commanded by velocity every control period (500 Hz). :class:`Arm` is that interface, so another arm can be
added without touching the controller. :class:`URArm` implements it over ur_rtde. The emulated cell and the tests
drive it through the real ur_rtde against a fake controller (:mod:`flickctl.hardware.emulated.fake_ur`).

ur_rtde Python API used (signatures from ur_rtde's pybind11 bindings ``src/rtde_python_bindings.cpp`` and header
``include/ur_rtde/rtde_control_interface.h``, as stored from public copies of the ur_rtde repository, e.g.
github.com/medra-ai/ur_rtde and github.com/robinsource/ur_rtde; the ur_rtde docs' Python realtime example shows the
same ``initPeriod`` / ``speedL`` / ``waitPeriod`` / ``speedStop`` / ``stopScript`` loop)::

    rtde_control.RTDEControlInterface(hostname, frequency=-1.0, flags=FLAGS_DEFAULT, ur_cap_port=50002,
                                      rt_priority=0)
        speedL(xd, acceleration=0.25, time=0.0) -> bool     # xd = [vx, vy, vz, wx, wy, wz], base frame, m/s, rad/s
        speedStop(a=10.0) -> bool                           # older bindings have no keyword name: call positionally
        initPeriod() -> steady_clock time point             # pybind11 turns it into a datetime.timedelta: opaque
        waitPeriod(t_cycle_start) -> None                   # sleeps + spins the rest of the 1/frequency period
        setWatchdog(min_frequency=10.0) -> bool             # default action: stop the control script when not kicked
        kickWatchdog() -> bool
        isConnected() -> bool,  reconnect() -> bool,  disconnect() -> None,  stopScript() -> None
        isProgramRunning() -> bool,  reuploadScript() -> bool
    rtde_receive.RTDEReceiveInterface(hostname, frequency=-1.0, variables=[], verbose=False,
                                      use_upper_range_registers=False, rt_priority=0)
        getActualTCPPose() -> [x, y, z, rx, ry, rz]         # m, rotation vector
        getActualTCPSpeed() -> [vx, vy, vz, wx, wy, wz]     # "actual speed of the tool in Cartesian coordinates"
        getTimestamp() -> float                             # s since the controller started
        isConnected() -> bool,  reconnect() -> bool,  disconnect() -> None

Checked against the real ur_rtde 1.6.5 library and its embedded control script, over loopback against
:mod:`flickctl.hardware.emulated.fake_ur` (tests/test_ur_fake.py): ``speedL`` is command 10 (realtime: read once per
2 ms cycle, last write wins), ``kickWatchdog`` writes NO_CMD (0), ``speedStop`` is command 15 (the script runs
``stopl(a)``; ur_rtde returns when the script signals done, i.e. at rest), ``setWatchdog`` is command 35
(``rtde_set_watchdog("input_int_register_0", f, "stop")``: every data package ur_rtde sends feeds it). Failures
return ``False`` (script not running, runtime state stopped) or raise ``RuntimeError`` (both become
:class:`~flickctl.errors.BackendError`); on a lost link ur_rtde reconnects inside the call before it fails. The
bindings release the GIL in the control calls (a second thread runs during ``speedStop``) but not in the
constructor. Hence: one ``speedL`` per period and no kick after it; the watchdog armed per throw
(:meth:`URArm.prepare`); the control calls in their own thread (:class:`_ControlIO`); stops as ``speedL(0)``
(:meth:`URArm.stop`); the loop paced by the controller's data packages (:meth:`URArm.wait_period`).

Nagle's algorithm: ur_rtde 1.6.5 sets ``TCP_NODELAY`` on a socket and then connects with boost::asio's
``connect()``, which closes that socket and connects a fresh one without the option (strace of the constructor:
``socket() = 8; setsockopt(8, TCP_NODELAY, 1); close(8); socket() = 8; connect(8, ...:30004)``; getsockopt on the
connected sockets: 0). With Nagle on, a command sent while the one before is not yet acknowledged waits for that
ACK, which the controller sends with its next data package: every command then reaches the controller one 2 ms
cycle late, and stays so once two sends fall in one cycle (rt19-figures.md). :func:`set_tcp_nodelay` sets the
option on ur_rtde's connected sockets from this process (:meth:`URArm.connect`, :meth:`URArm.prepare`).
"""

from __future__ import annotations

import abc
import logging
import math
import os
import socket
import stat
import sys
import threading
import time
import weakref
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from flickctl.errors import BackendError
from flickctl.hardware.realtime import (
    KeepAwake,
    SchedulingResult,
    pin_thread,
    restore_thread,
    set_thread_fifo,
    thread_ids,
)

__all__ = [
    "Arm",
    "ArmState",
    "URArm",
    "UR_TOOL_SPEED_MAX_MPS",
    "UR_TOOL_ACCEL_MAX_MPS2",
]

UR_TOOL_SPEED_MAX_MPS = 3.0
"""ur_rtde's ``UR_TOOL_VELOCITY_MAX`` (rtde_control_interface.h)."""
UR_TOOL_ACCEL_MAX_MPS2 = 150.0
"""ur_rtde's ``UR_TOOL_ACCELERATION_MAX`` (rtde_control_interface.h)."""

logger = logging.getLogger(__name__)

UR_RTDE_ERRORS: tuple[type[Exception], ...] = (RuntimeError, OSError, TypeError)
"""What ur_rtde raises: RuntimeError with a text reason for its own failures (e.g. "RTDE control script is not
running!"), OSError from boost.asio socket failures, and pybind11's TypeError for arguments the binding does not take
(e.g. an older binding's positional-only speedStop). Anything else is a bug here and propagates."""

MISSING_EXTRA = "the hardware extra is not installed: pip install 'flickctl[hardware]' (ur-rtde)"

Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class ArmState:
    """The TCP along the flick frame's x: position [m], velocity [m/s] and the time [s] it was sampled at."""

    x_m: float
    v_mps: float
    t: float


class Arm(abc.ABC):
    """What the hardware backend needs from the arm that carries the finger (1-D, along the flick frame's +x).

    A control loop looks like::

        with arm:                       # connect() ... disconnect()
            while running:
                token = arm.start_period()
                state = arm.read()
                arm.command_speed_x(v, a)
                dt = arm.wait_period(token)
            arm.stop(decel)
    """

    @abc.abstractmethod
    def connect(self) -> None:
        """Open the connection (a no-op when already connected)."""

    @abc.abstractmethod
    def disconnect(self) -> None:
        """Release the connection; idempotent (a second call does nothing)."""

    @property
    @abc.abstractmethod
    def connected(self) -> bool:
        """True between a successful :meth:`connect` and :meth:`disconnect`."""

    @abc.abstractmethod
    def start_period(self) -> object:
        """Mark the start of a control period; pass the returned token to :meth:`wait_period`."""

    @abc.abstractmethod
    def wait_period(self, token: object) -> float:
        """Wait out the rest of the period begun by ``token``; return how long the period took [s] (wall or virtual)."""

    @abc.abstractmethod
    def command_speed_x(self, v_mps: float, accel_mps2: float) -> None:
        """Move the TCP along +x at ``v_mps``, reaching it with at most ``accel_mps2``."""

    @abc.abstractmethod
    def read(self) -> ArmState:
        """The TCP's flick-frame x position and velocity now."""

    @abc.abstractmethod
    def stop(self, decel_mps2: float) -> None:
        """Decelerate the TCP to rest at ``decel_mps2``."""

    @abc.abstractmethod
    def kick_watchdog(self) -> None:
        """Tell the arm controller the host is alive (for periods without a command)."""

    @abc.abstractmethod
    def healthy(self) -> bool:
        """True when connected and able to take commands; never raises."""

    def prepare(self) -> None:  # noqa: B027 - a hook with a default: an arm without a watchdog needs nothing
        """Before a throw's first period: make the arm ready to take commands and arm its own watchdog (a no-op for
        an arm without one)."""

    def stop_pending(self) -> bool:
        """True while a :meth:`stop` issued without blocking is still bringing the arm to rest."""
        return False

    def __enter__(self) -> Arm:
        self.connect()
        return self

    def __exit__(self, exc_type: object, exc: object, tb: object) -> None:
        try:
            self.disconnect()
        except BackendError:
            if exc_type is None:
                raise  # otherwise the error already in flight is the one to report


# --------------------------------------------------------------------------------------------------------------------
# helpers


def _vec3(name: str, value: Sequence[float]) -> Vec3:
    try:
        vals = tuple(float(c) for c in value)
    except (TypeError, ValueError):
        raise BackendError(f"must be 3 numbers, got {value!r}", field=name) from None
    if len(vals) != 3 or not all(math.isfinite(c) for c in vals):
        raise BackendError(f"must be 3 finite numbers, got {value!r}", field=name)
    return vals[0], vals[1], vals[2]


def _unit(name: str, value: Sequence[float]) -> Vec3:
    v = _vec3(name, value)
    n = math.sqrt(sum(c * c for c in v))
    if n < 1e-9:
        raise BackendError(f"must be a non-zero direction, got {value!r}", field=name)
    return (v[0] / n, v[1] / n, v[2] / n)


def _dot(a: Sequence[float], b: Sequence[float]) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


@dataclass(frozen=True)
class _Period:
    ur_token: Any
    wall_start: float
    ts: float | None  # the controller's timestamp of the latest package at the period's start (I/O thread only)


def _host_addresses(host: str) -> set[str]:
    try:
        return {str(info[4][0]) for info in socket.getaddrinfo(host, None, proto=socket.IPPROTO_TCP)}
    except OSError:
        return set()


def _fd_dir() -> str | None:
    return next((d for d in ("/proc/self/fd", "/dev/fd") if os.path.isdir(d)), None)


def _tcp_sockets() -> dict[int, socket.socket]:
    """This process's connected TCP sockets, each as a duplicate of its descriptor (the caller closes them): the
    options belong to the socket, not the descriptor. Listed from /proc/self/fd (Linux) or /dev/fd; empty where
    neither lists them."""
    fd_dir = _fd_dir()
    out: dict[int, socket.socket] = {}
    if fd_dir is None:
        return out
    dups: set[int] = set()  # this scan's own duplicates (the listing's own descriptor may come back as one)
    for name in os.listdir(fd_dir):
        try:
            fd = int(name)
            if fd in dups or not stat.S_ISSOCK(os.fstat(fd).st_mode):
                continue
            dup = os.dup(fd)
        except (ValueError, OSError):
            continue  # not a descriptor number, or closed since the listing
        dups.add(dup)
        try:
            sock = socket.socket(fileno=dup)
        except OSError:
            os.close(dup)
            continue
        try:
            if sock.family in (socket.AF_INET, socket.AF_INET6) and sock.type == socket.SOCK_STREAM:
                sock.getpeername()  # connected
                out[fd] = sock
                continue
        except OSError:
            pass
        sock.close()
    return out


def tcp_socket_fds() -> set[int]:
    """The descriptors of this process's connected TCP sockets (see :func:`_tcp_sockets`)."""
    socks = _tcp_sockets()
    for s in socks.values():
        s.close()
    return set(socks)


def set_tcp_nodelay(peers: str | set[str], fds: set[int] | None = None) -> tuple[int, int]:
    """Set ``TCP_NODELAY`` on every TCP socket of this process connected to ``peers`` (a host name or a set of
    addresses), or on the sockets ``fds``; returns ``(sockets found, sockets that had Nagle on)``. ur_rtde opens
    its sockets without it (see the module docstring)."""
    addresses = _host_addresses(peers) if isinstance(peers, str) else set(peers)
    found = fixed = 0
    for fd, sock in _tcp_sockets().items():
        with sock:
            try:
                if not ((fds is not None and fd in fds) or sock.getpeername()[0] in addresses):
                    continue
                found += 1
                if not sock.getsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY):
                    sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                    fixed += 1
            except OSError:
                continue  # closed meanwhile
    return found, fixed


def tcp_peers(fds: set[int]) -> set[str]:
    """The addresses the sockets ``fds`` are connected to."""
    out: set[str] = set()
    for fd, sock in _tcp_sockets().items():
        with sock:
            if fd in fds:
                try:
                    out.add(str(sock.getpeername()[0]))
                except OSError:
                    pass
    return out


UR_RTDE_PORT = 30004
"""The controller's RTDE port (UR's "Real-Time Data Exchange (RTDE) Guide"): both of ur_rtde's interfaces hold one
connection to it."""
_TCP_STATES = {1: "ESTABLISHED", 2: "SYN_SENT", 3: "SYN_RECV", 4: "FIN_WAIT1", 5: "FIN_WAIT2", 6: "TIME_WAIT",
               7: "CLOSE", 8: "CLOSE_WAIT", 9: "LAST_ACK", 10: "LISTEN", 11: "CLOSING"}
"""Linux's TCP states (include/net/tcp_states.h), the first byte of ``struct tcp_info``."""


class _LinkProbe:
    """The TCP state of ur_rtde's control connection (the control interface's RTDE socket), read without ur_rtde.

    Why: when the controller closes the link (FIN or RST: a controller restart, a dropped RTDE server), ur_rtde
    1.6.5 notices it only when a call writes to the socket: that call's ``sendCommand`` fails, then runs
    ``RTDE::disconnect()`` (which resets the socket object) and ``reconnect()`` inside the call, while the
    interface's own receive thread (``receiveCallback``) polls that same socket every 100 us and runs its own
    disconnect and reconnect: two threads tearing down one socket, unsynchronised (ur_rtde's
    src/rtde_control_interface.cpp and src/rtde.cpp, public copies e.g. github.com/medra-ai/ur_rtde). Seen: a
    segmentation fault in one CI run of the emulated dropped link (in a thread of ur_rtde's own, with the host's I/O
    thread inside ``speedL``); and the reconnect inside the call stalls it for the dashboard's timeout.
    The kernel knows at once (the state leaves ESTABLISHED 0.02-0.04 ms after the fake closes the link, measured:
    CLOSE_WAIT); ``isConnected()`` says so only after ur_rtde's own teardown, or never (True 100 ms after the drop
    in 2 of 3 runs). So the driver asks the kernel before every control call (``getsockopt(TCP_INFO)`` on a
    momentary duplicate of the descriptor, a few microseconds) and makes none over a connection that is no longer
    established, or that ur_rtde has closed itself (the descriptor gone or now another socket: ur_rtde tore it down
    and may have reconnected on its own), except ``disconnect``. The receive interface's getters only read what
    its thread received and never write: they are not probed.

    The probe keeps the descriptor's number and the socket's inode, never a descriptor of its own: a kept duplicate
    would keep the connection open after ur_rtde closes it. A cable pulled without FIN or RST leaves the state
    ESTABLISHED: the controller's timestamp stops, which the backend's timestamp watch trips on."""

    def __init__(self, conn: tuple[int, int] | None = None):
        self._conn = conn  # (descriptor, inode) of the control interface's RTDE connection

    @staticmethod
    def find(fds: set[int]) -> _LinkProbe:
        """A probe of the RTDE connection among the descriptors ``fds`` (one that probes nothing where there is none,
        or no TCP_INFO)."""
        if not hasattr(socket, "TCP_INFO"):
            return _LinkProbe()
        found = None
        for fd, sock in _tcp_sockets().items():
            with sock:
                try:
                    if found is None and fd in fds and sock.getpeername()[1] == UR_RTDE_PORT:
                        found = (fd, os.fstat(fd).st_ino)
                except OSError:
                    continue
        return _LinkProbe(found)

    def lost(self) -> str | None:
        """Why the control connection is not usable, or None (also None when there is nothing to probe)."""
        if self._conn is None:
            return None
        fd, inode = self._conn
        try:
            if os.fstat(fd).st_ino != inode:
                raise OSError("another file now")
            with socket.socket(fileno=os.dup(fd)) as sock:
                state = sock.getsockopt(socket.IPPROTO_TCP, socket.TCP_INFO, 1)[0]
        except OSError:
            return ("ur_rtde closed its control connection to the controller (it tears a failed link down, and may "
                    "reconnect by itself): no control call goes over it until the arm is connected again")
        if state == 1:
            return None
        return (f"the controller closed the RTDE control connection (TCP {_TCP_STATES.get(state, state)}): no "
                "control call goes over it (ur_rtde would reconnect inside the call)")


# --------------------------------------------------------------------------------------------------------------------
# UR over ur_rtde


class URArm(Arm):
    """A Universal Robots arm over ur_rtde (``pip install 'flickctl[hardware]'``), moved by ``speedL``.

    ``x_axis`` is the direction in the robot base frame that is the flick frame's +x (normalised here); ``x_origin``
    is the base-frame TCP position that is flick-frame x = 0. Only the translation along ``x_axis`` is commanded;
    orientation and the other two directions get zero speed.

    ``control_factory`` / ``receive_factory`` replace ``rtde_control.RTDEControlInterface`` /
    ``rtde_receive.RTDEReceiveInterface`` (same call signature: ``(hostname, frequency, ...)``), e.g. with an
    :class:`flickctl.hardware.emulated.ur_link.URLink`'s.

    ``watchdog_min_frequency`` [Hz] is the RTDE watchdog set on connect (default: ``frequency / 10``, i.e. ten missed
    periods stop the arm). Every ur_rtde failure, raised or returned as ``False``, becomes a :class:`BackendError`
    whose reason names the ur_rtde method (also on the error's ``method`` attribute).
    """

    def __init__(
        self,
        host: str,
        frequency: float = 500.0,
        x_axis: Sequence[float] = (1.0, 0.0, 0.0),
        x_origin: Sequence[float] = (0.0, 0.0, 0.0),
        *,
        watchdog_min_frequency: float | None = None,
        control_factory: Callable[..., Any] | None = None,
        receive_factory: Callable[..., Any] | None = None,
        io_thread: bool | None = None,
        hold_decel_mps2: float = 4.0,
        sync_wait_periods: float | None = None,
        stall_s: float | None = None,
        hold_after_periods: int | None = None,
        kick_after_periods: float | None = None,
        tcp_nodelay: bool = True,
        rt_priority: int | None = None,
        spin_s: float = 0.0,
        cpus: Sequence[int] | None = None,
        keep_awake: bool = False,
    ):
        if not (isinstance(frequency, (int, float)) and math.isfinite(frequency) and frequency > 0):
            raise BackendError(f"must be a positive number of Hz, got {frequency!r}", field="frequency")
        wd = frequency / 10.0 if watchdog_min_frequency is None else float(watchdog_min_frequency)
        if not (math.isfinite(wd) and 0 < wd <= frequency):
            raise BackendError(
                f"must be in (0, frequency={frequency:g}] Hz, got {watchdog_min_frequency!r}",
                field="watchdog_min_frequency",
            )
        self.host = host
        self.frequency = float(frequency)
        self.period_s = 1.0 / self.frequency
        self.x_axis: Vec3 = _unit("x_axis", x_axis)
        self.x_origin: Vec3 = _vec3("x_origin", x_origin)
        self.watchdog_min_frequency = wd
        self._control_factory = control_factory
        self._receive_factory = receive_factory
        # the real ur_rtde blocks inside speedL/speedStop (it waits for the script, and reconnects inside the call
        # on a lost link): its control calls run in their own thread. io_thread=False runs them inline (a recording
        # fake of the interface in a unit test).
        self.io_thread = (control_factory is None) if io_thread is None else bool(io_thread)
        self.hold_decel_mps2 = float(hold_decel_mps2)  # the idle hold's deceleration (see IDLE_HOLD_PERIODS)
        self.sync_wait_periods = SYNC_WAIT_PERIODS if sync_wait_periods is None else float(sync_wait_periods)
        self.stall_s = IO_STALL_S if stall_s is None else float(stall_s)
        self.hold_after_periods = IDLE_HOLD_PERIODS if hold_after_periods is None else int(hold_after_periods)
        self.kick_after_periods = KICK_AFTER_PERIODS if kick_after_periods is None else float(kick_after_periods)
        self._io: _ControlIO | None = None
        self._c: Any = None
        self._r: Any = None
        self._last_ts: float | None = None
        self.health = "not connected"
        self.watchdog_armed_hz: float | None = None  # the RTDE watchdog set by the last prepare()
        self._ts_arrival: tuple[float, float] = (-1.0, 0.0)  # a controller timestamp and when it was first seen
        self.sync_timeouts = 0  # periods whose wait for the controller's next package ran out (see wait_period)
        # real-time scheduling (hardware/cell.yaml realtime, flickctl/hardware/realtime.py): the loop thread and the
        # I/O thread under SCHED_FIFO at rt_priority and one above, ur_rtde's receive threads two above; None: the
        # OS's default
        self.rt_priority = None if rt_priority is None else int(rt_priority)
        self.spin_s = float(spin_s)  # the end of each wait for the next package busy-polled (with the I/O thread)
        if not (math.isfinite(self.spin_s) and 0.0 <= self.spin_s < self.period_s):
            raise BackendError(f"must be in [0, the period {self.period_s:g} s), got {spin_s!r}", field="spin")
        # hardware/cell.yaml realtime.cpus.host: the loop thread, the I/O thread and ur_rtde's threads on these CPUs
        # (None: any); keep_awake: a SCHED_IDLE poller on each while connected (realtime.KeepAwake)
        self.cpus: frozenset[int] | None = frozenset(cpus) if cpus else None
        self.keep_awake = bool(keep_awake) and self.cpus is not None
        self._awake: KeepAwake | None = None
        self.affinity: dict[str, str] = {}  # what pin_thread did, per thread (hardware check)
        self.scheduling: dict[str, SchedulingResult] = {}  # what set_thread_fifo did, per thread (hardware check)
        self._loop_sched: tuple[int, SchedulingResult] | None = None  # the loop thread's id and its result
        self._loop_affinity: set[int] | None = None  # the loop thread's CPUs before it was pinned (given back)
        self.tcp_nodelay = bool(tcp_nodelay)  # False: leave ur_rtde's sockets as it opens them (a bench's "before")
        self.nodelay: tuple[int, int] = (0, 0)  # sockets to the arm found by the last check, how many it set in all
        self._peers: set[str] = set()  # the addresses ur_rtde's sockets lead to (connect)
        self._probe = _LinkProbe()  # the TCP state of ur_rtde's control connection (connect)
        # the teardown of a control interface whose connection the controller closed, started where the loss is
        # first seen (see _tear_down_lost): its thread and the errors it met; guarded by _teardown_lock, joined by
        # _release
        self._teardown: tuple[Any, list[BackendError]] | None = None
        self._teardown_lock = threading.Lock()

    # -- errors -----------------------------------------------------------------------------------------------------

    def _error(self, method: str, reason: str) -> BackendError:
        err = BackendError(f"UR arm at {self.host}: {method} failed: {reason}")
        err.method = method  # type: ignore[attr-defined]
        return err

    def _call(self, iface: Any, method: str, *args: Any) -> Any:
        """Call a ur_rtde method; an exception or a ``False`` result becomes a BackendError naming the method."""
        if iface is None:
            raise self._error(method, "not connected (call connect() first)")
        if iface is self._c and method != "disconnect":
            lost = self._probe.lost()
            if lost is not None:
                self._tear_down_lost(iface)
                raise self._error(method, lost)
        try:
            result = getattr(iface, method)(*args)
        except BackendError:
            raise
        except UR_RTDE_ERRORS as exc:
            raise self._error(method, f"{type(exc).__name__}: {exc}") from exc
        if result is False:
            raise self._error(method, "returned False (connection lost, or the control script is not running)")
        return result

    # -- connection -------------------------------------------------------------------------------------------------

    def _factories(self) -> tuple[Callable[..., Any], Callable[..., Any]]:
        control, receive = self._control_factory, self._receive_factory
        if control is None or receive is None:
            try:
                import rtde_control  # noqa: PLC0415 - lazy: the hardware extra is optional
                import rtde_receive  # noqa: PLC0415
            except ImportError as exc:
                raise BackendError(MISSING_EXTRA, field="--backend") from exc
            control = control or rtde_control.RTDEControlInterface
            receive = receive or (lambda host, frequency: rtde_receive.RTDEReceiveInterface(
                host, frequency, list(RECEIVE_VARIABLES)))
        return control, receive

    def connect(self) -> None:
        if self.connected:
            return
        control_factory, receive_factory = self._factories()
        threads_before = thread_ids() if self.rt_priority is not None or self.cpus else set()
        sockets_before = tcp_socket_fds()
        try:
            try:
                self._c = control_factory(self.host, self.frequency)
            except UR_RTDE_ERRORS as exc:
                raise self._error("RTDEControlInterface", f"{type(exc).__name__}: {exc}") from exc
            sockets_control = tcp_socket_fds()
            # the control interface's RTDE connection, watched by the kernel's TCP state (see _LinkProbe)
            self._probe = _LinkProbe.find(sockets_control - sockets_before)
            try:
                self._r = receive_factory(self.host, self.frequency)
            except UR_RTDE_ERRORS as exc:
                raise self._error("RTDEReceiveInterface", f"{type(exc).__name__}: {exc}") from exc
            sockets_after = tcp_socket_fds()
            self.nodelay = (0, 0)
            # the sockets ur_rtde's constructors opened, and where they lead (the host, or the address an emulated
            # cell's factories connect to instead): prepare() checks the sockets to those addresses again
            self._peers = _host_addresses(self.host) | (tcp_peers(sockets_after - sockets_before)
                                                        if self.tcp_nodelay else set())
            self._nodelay()
            for tid in sorted(thread_ids() - threads_before):
                if self.cpus:
                    self.affinity[f"ur_rtde thread {tid}"] = pin_thread(self.cpus, tid)
                if self.rt_priority is not None:
                    # the threads ur_rtde's constructors started (its receive threads) above the loop and the I/O
                    # thread: a loop polling for the next package never holds off the thread that delivers it, nor
                    # does the I/O thread waiting inside a control call for the script's state, which ur_rtde polls
                    # without sleeping (at the I/O thread's priority every kickWatchdog after setWatchdog ran out its
                    # 4 s waiting for "ready": rt21-figures.md) (realtime.py)
                    self.scheduling[f"ur_rtde thread {tid}"] = set_thread_fifo(
                        min(self.rt_priority + 2, 98), f"ur_rtde thread {tid}", tid=tid)
            if self.keep_awake and self._awake is None:
                self._awake = KeepAwake(self.cpus)
            # no watchdog yet: it is armed per throw (prepare()), so idle time after connect cannot trip it
            if self.io_thread:
                self._io = _ControlIO(self, self.hold_decel_mps2)
                _shorten_gil_switch()  # given back in _release (GIL_SWITCH_S)
        except BackendError:
            for err in self._release(stop_script=True):  # the first failure is the one worth reporting
                logger.warning("UR arm at %s: releasing after a failed connect: %s", self.host, err.reason)
            raise

    def _nodelay(self) -> None:
        """TCP_NODELAY on ur_rtde's sockets to the arm (see :func:`set_tcp_nodelay`); :attr:`nodelay` records what
        was found, for ``hardware check``."""
        if not self.tcp_nodelay:
            return
        found, fixed = set_tcp_nodelay(self._peers)
        self.nodelay = (found, self.nodelay[1] + fixed)
        if fixed:
            logger.debug("UR arm at %s: TCP_NODELAY set on %d of %d sockets", self.host, fixed, found)

    def _tear_down_lost(self, c: Any) -> None:
        """Disconnect the control interface ``c`` whose connection the controller closed, now, in a thread of its
        own (once per interface; :meth:`_release` joins it).

        Why at once: ur_rtde 1.6.5's control interface reconnects by itself. Its receive thread, on the closed
        socket, runs ``reconnect()`` (dashboard, script and RTDE connections, a new receive thread assigned to the
        interface's thread pointer, the control script uploaded again), and its flag ``should_reconnect`` is never
        cleared, so after a reconnect that succeeds it reconnects again, round after round, until one fails
        (ur_rtde's src/rtde_control_interface.cpp ``receiveCallback``; seen against the fake: the script uploaded a
        second time and "Reconnecting..." again, /work/notes/s11/seg-figures.md). ``disconnect()`` from another
        thread meanwhile stops and joins that thread pointer while the storm replaces it: the segmentation fault of
        CI at 0c7f8c7 (tests/test_link_probe.py, in ur_rtde's disconnect, called by the next throw's prepare after
        the link came back). While the link is still down, the receive thread's reconnect fails (the dashboard's
        connect times out or is refused), ends the thread, and ``disconnect()`` joins it and closes what is left:
        no reconnect can succeed under it. So the teardown starts where the loss is first seen (the probe, in the
        call that would have gone over it), not at the next throw, which may come after the cable is back."""
        with self._teardown_lock:
            if self._teardown is not None or c is None or c is not self._c:
                return
            errors: list[BackendError] = []

            def run() -> None:
                if hasattr(os, "sched_setscheduler"):  # started from the I/O thread: not at its SCHED_FIFO priority
                    try:
                        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
                    except OSError:
                        pass
                try:
                    self._call(c, "disconnect")
                except BackendError as err:
                    errors.append(err)

            logger.warning("UR arm at %s: the control connection is lost: disconnecting the control interface now "
                           "(ur_rtde would otherwise reconnect by itself once the link is back)", self.host)
            self._teardown = (_ur_thread(run, name=f"ur-teardown-{self.host}"), errors)

    def wait_torn_down(self, timeout_s: float) -> bool:
        """True once no teardown of a lost control interface is running (within ``timeout_s``)."""
        teardown = self._teardown  # read once: _release may clear it meanwhile
        if teardown is None:
            return True
        t = teardown[0]
        t.join(timeout_s)
        return not t.is_alive()

    def _link_up(self, iface: Any) -> bool:
        try:
            return bool(iface.isConnected())
        except UR_RTDE_ERRORS:
            return False

    def _release(self, *, stop_script: bool) -> list[BackendError]:
        errors: list[BackendError] = []
        if self._awake is not None:
            self._awake.close()
            self._awake = None
        if self._io is not None:
            io, self._io = self._io, None
            _restore_gil_switch()
            if not io.close(timeout_s=IO_CLOSE_TIMEOUT_S):
                errors.append(self._error("disconnect", f"a control call did not return within "
                                          f"{IO_CLOSE_TIMEOUT_S:g} s"))
                with self._teardown_lock:
                    self._c = self._r = None
                    self._probe = _LinkProbe()
                    self._teardown = None  # a teardown under way goes on by itself (joined at exit)
                return errors  # the stuck call still uses the interfaces: do not close them under it
            if io.error is not None:
                logger.warning("%s", io.error.reason)  # the reason names the arm already
        c, r = self._c, self._r
        control_lost = self._probe.lost()
        if control_lost is not None:
            self._tear_down_lost(c)  # if not begun where the loss was seen
        with self._teardown_lock:
            teardown, self._teardown = self._teardown, None
            self._c = self._r = None
            self._probe = _LinkProbe()
        steps: list[tuple[Any, str]] = []
        if c is not None and teardown is None:
            if stop_script and control_lost is None and self._link_up(c):
                steps.append((c, "stopScript"))
            elif stop_script:
                # ur_rtde 1.6.5's stopScript on a lost link reconnects in a loop that never gives up (measured
                # against the fake with its link dropped: still inside the call after 15 s; disconnect returns in
                # 0.5 s). The script cannot be reached to stop it: the controller's RTDE watchdog stops it once our
                # packages stop (armed per throw, see prepare)
                logger.warning("UR arm at %s: the control link is lost: not stopping the control script over it "
                               "(the controller's RTDE watchdog stops it)", self.host)
            steps.append((c, "disconnect"))
        if r is not None and r is not c:
            steps.append((r, "disconnect"))

        def run() -> None:
            if teardown is not None:  # the lost control interface: disconnected already, or still at it
                thread, teardown_errors = teardown
                thread.join(IO_CLOSE_TIMEOUT_S)
                errors.extend(teardown_errors)
                if thread.is_alive():
                    errors.append(self._error("disconnect", f"ur_rtde's disconnect of the lost control interface "
                                              f"did not return within {IO_CLOSE_TIMEOUT_S:g} s"))
            for iface, method in steps:
                try:
                    self._call(iface, method)
                except BackendError as err:
                    errors.append(err)

        if not self.io_thread:
            run()
            return errors
        # the real ur_rtde: after a lost link its stopScript and disconnect reconnect or join threads that are
        # still reconnecting, for seconds: under a deadline, in a thread of their own, left behind if stuck (and
        # joined at exit)
        t = _ur_thread(run, name=f"ur-release-{self.host}")
        t.join(IO_CLOSE_TIMEOUT_S)
        if t.is_alive():
            errors.append(self._error("disconnect", f"ur_rtde's stopScript/disconnect did not return within "
                                      f"{IO_CLOSE_TIMEOUT_S:g} s (left running in the background)"))
        return list(errors)

    def disconnect(self) -> None:
        """Stop the control script (which stops the arm) and close both interfaces; a second call does nothing.

        Everything is released even if a step fails; the first failure is raised afterwards.
        """
        if self._c is None and self._r is None:
            return
        self._lower_loop_thread()
        errors = self._release(stop_script=True)
        for err in errors[1:]:
            logger.warning("UR arm at %s: disconnect: %s", self.host, err.reason)
        if errors:
            raise errors[0]

    def _lower_loop_thread(self) -> None:
        import threading

        if self._loop_sched is not None and self._loop_sched[0] == threading.get_ident():
            restore_thread(self._loop_sched[1])
            self._loop_sched = None
            previous, self._loop_affinity = self._loop_affinity, None
            if previous is not None:
                pin_thread(previous)

    @property
    def connected(self) -> bool:
        return self._c is not None and self._r is not None

    def healthy(self) -> bool:
        """Both interfaces report ``isConnected()`` (and the control script runs, where the interface can tell), and
        no control call failed or is stuck; :attr:`health` says what was wrong."""
        self.health = self._health()
        return self.health == "ok"

    def _health(self) -> str:
        if not self.connected:
            return "not connected"
        io = self._io
        if io is not None:
            if io.error is not None:
                return f"a control call failed: {io.error.reason}"
            if io.stalled_s() > self.stall_s:
                return f"{io._current} still running after {io.stalled_s() * 1e3:.0f} ms"
        lost = self._probe.lost()
        if lost is not None:
            self._tear_down_lost(self._c)
            return lost
        try:
            if io is not None and io.busy:
                # the control interface is in use by the I/O thread: ask only the receive interface
                return "ok" if self._r.isConnected() else "the receive interface lost its connection"
            if not self._c.isConnected():
                return "the control interface lost its connection"
            if not self._r.isConnected():
                return "the receive interface lost its connection"
            running = getattr(self._c, "isProgramRunning", None)
            if running is not None and not running():
                return "the control script is not running"
            return "ok"
        except UR_RTDE_ERRORS as exc:
            logger.warning("UR arm at %s: health check failed: %s: %s", self.host, type(exc).__name__, exc)
            return f"health check failed: {type(exc).__name__}: {exc}"

    # -- timing -----------------------------------------------------------------------------------------------------

    def start_period(self) -> object:
        """Mark the period's start. With the I/O thread (the real ur_rtde), the period starts on the controller's
        latest data package: its timestamp is kept, and the period ends when the next package arrives (see
        :meth:`wait_period`)."""
        wall = time.perf_counter()
        ts: float | None = None
        if self._io is not None:
            ts = self._timestamp(wall)
            self._io.period_ts = ts
        # ur_rtde's own period token only where its waitPeriod ends the period (inline, or no timestamp to wait on):
        # with the I/O thread the package ends it, and the call (with the link probe before it) was 35 us of the
        # loop's CPU a period (start_period 51 -> 15 us, profiled) for a token nobody read
        # (/work/notes/s12/rt24-figures.md)
        token = self._call(self._c, "initPeriod") if ts is None else None
        return _Period(token, wall, ts)

    @property
    def late_sends(self) -> int:
        """Commands the I/O thread sent after the controller's next package had arrived: the controller read each a
        cycle late, together with the next period's command, which replaced it (last write wins)."""
        return self._io.late if self._io is not None else 0

    def _timestamp(self, now: float) -> float | None:
        """The controller's timestamp of the latest package ur_rtde's receive thread has (None if it cannot say),
        noting when a new one was first seen."""
        try:
            ts = float(self._r.getTimestamp())
        except UR_RTDE_ERRORS:
            return None
        if ts != self._ts_arrival[0]:
            self._ts_arrival = (ts, now)
        return ts

    def wait_period(self, token: object) -> float:
        """Wait for the end of the period. Inline (no I/O thread: a recording fake in a unit test): ur_rtde's
        ``waitPeriod``, the rest of 1/frequency on the host's clock. With the I/O thread (the real ur_rtde): until
        the controller's next data package arrives (its timestamp passes the one the period started on), for at
        most :attr:`sync_wait_periods` periods past the nominal one (then :attr:`sync_timeouts` counts it).

        Why the package is the period's clock: the controller reads its command register at the start of its 2 ms
        cycle and sends its package after that read (UR's RTDE guide: inputs are read and outputs sampled once per
        controller cycle; the fake models it so). A command sent after package k arrived is therefore read by cycle
        k+1 or later, and the next period's command, sent after package k+1 arrived, after cycle k+1's read: two
        commands never meet in one cycle unless one left late (after the next package had arrived: the I/O thread
        counts those, :attr:`_ControlIO.late`), and then the newer one wins, as it should. Nothing is waited for
        beyond the package. The host's own clock could not promise that: two 2 ms clocks drift in phase, and a loop
        that waits out its own period and then the controller's cycle waits up to a whole cycle more."""
        if not isinstance(token, _Period):
            raise self._error("waitPeriod", f"token {token!r} does not come from start_period()")
        if self._io is None or token.ts is None:
            self._call(self._c, "waitPeriod", token.ur_token)
        else:
            self._await_package(token)
        return time.perf_counter() - token.wall_start

    def _await_package(self, token: _Period) -> None:
        """Sleep until shortly before the next package is due (one period after the last one arrived), then poll
        ur_rtde's timestamp until it passes ``token.ts``, or until the period plus :attr:`sync_wait_periods`."""
        io = self._io
        assert io is not None and token.ts is not None
        limit = token.wall_start + (1.0 + self.sync_wait_periods) * self.period_s
        # the spin only under SCHED_FIFO: a loop thread spinning at the OS's default scheduling competes for the CPU
        # with the thread that delivers the package (300 periods at load 2.5 without CAP_SYS_NICE: 17 % missed
        # with the spin, 7 % without; rt19-figures.md)
        spin = self.spin_s if self._loop_sched is not None and self._loop_sched[1].applied else 0.0
        while True:
            now = time.perf_counter()
            ts = self._timestamp(now)
            if ts is None or ts > token.ts:
                return
            io.alive()  # the loop is waiting for the controller, not silent: no idle hold
            if now >= limit:
                self.sync_timeouts += 1
                return
            # ur_rtde's receive interface asks for packages at the loop's frequency (URArm passes it on)
            expected = self._ts_arrival[1] + self.period_s
            if spin > 0.0 and min(expected, limit) - spin <= now < expected + spin:
                continue  # the end of the wait busy-polled (hardware/cell.yaml realtime.spin), for at most 2 x spin:
                # a package later than that is not waited for at a real-time priority (the fake, or a controller's
                # sender, may need this CPU to send it)
            due = min(expected - PACKAGE_POLL_AHEAD_S, limit)
            if spin > 0.0:
                due = min(due, expected - spin, limit - spin)  # never sleep into the spin
            time.sleep(max(PACKAGE_POLL_S, due - now) if now < due else PACKAGE_POLL_S)

    # -- motion -----------------------------------------------------------------------------------------------------

    def _control(self, method: str, *args: Any) -> None:
        """A control call: inline, or handed to the I/O thread (raising the error of an earlier call, or a stall)."""
        if self._io is None:
            self._call(self._c, method, *args)
        else:
            self._io.post(method, args)

    def command_speed_x(self, v_mps: float, accel_mps2: float) -> None:
        """One ``speedL`` with ``time`` = the period, and nothing else: every ``speedL`` feeds the RTDE watchdog, and
        a kick after it would write NO_CMD over it before the controller read it."""
        v, a = float(v_mps), float(accel_mps2)
        if not (math.isfinite(v) and abs(v) <= UR_TOOL_SPEED_MAX_MPS):
            raise self._error("speedL", f"speed {v_mps!r} m/s is outside the UR tool limit ±{UR_TOOL_SPEED_MAX_MPS}")
        if not (math.isfinite(a) and 0 < a <= UR_TOOL_ACCEL_MAX_MPS2):
            raise self._error(
                "speedL",
                f"acceleration {accel_mps2!r} m/s^2 is outside the UR tool limit (0, {UR_TOOL_ACCEL_MAX_MPS2}]"
            )
        ax, ay, az = self.x_axis
        xd = [v * ax, v * ay, v * az, 0.0, 0.0, 0.0]
        self._control("speedL", xd, a, self.period_s)

    def stop(self, decel_mps2: float) -> None:
        """Bring the TCP to rest at ``decel_mps2``. Inline (no I/O thread): ``speedStop(a)``. With the I/O thread:
        ``speedL(0, a)`` every period from the I/O thread until the next command, which returns at once and keeps
        feeding the RTDE watchdog. Not ``speedStop``: ur_rtde's ``speedStop`` returns only at rest (the script runs
        ``stopl(a)``, about v/a: 375 ms from 1.5 m/s at 4 m/s^2) and sends nothing meanwhile, so an armed watchdog
        (8 ms at 125 Hz) would stop the program in the middle of the stop."""
        a = float(decel_mps2)
        if not (math.isfinite(a) and a > 0):
            raise self._error("speedStop", f"deceleration {decel_mps2!r} m/s^2 must be positive")
        if self._io is None:
            self._call(self._c, "speedStop", a)
        else:
            self._io.hold(a)

    def stop_pending(self) -> bool:
        """True while a stop from :meth:`stop` has not brought the TCP to rest (by the receive interface)."""
        if self._io is None or self._io.holding is None or self._r is None:
            return False
        try:
            return abs(_dot(self._vector("getActualTCPSpeed"), self.x_axis)) > 1e-4
        except BackendError:
            return True

    def prepare(self) -> None:
        """Before a throw: a control script stopped since (by its watchdog, ``stopScript`` or the pendant) is
        uploaded again and waited for, then the RTDE watchdog is armed for this throw's loop. A control connection
        the controller closed since (see :class:`_LinkProbe`) is replaced first: both interfaces are connected
        again, as at :meth:`connect` (a failure raises, and the throw does not start)."""
        lost = self._probe.lost()
        if lost is not None and self.connected:
            logger.warning("UR arm at %s: %s; connecting again", self.host, lost)
            for err in self._release(stop_script=False):
                logger.warning("UR arm at %s: releasing the closed connection: %s", self.host, err.reason)
            self.connect()
        # first what needs no control call: from the pause below until setWatchdog the host sends nothing, while the
        # last throw's watchdog may still be armed (the I/O thread's idle hold fed it until here)
        self._nodelay()  # again: a socket ur_rtde opened since connect (a reconnect) has Nagle on
        self._raise_loop_thread()
        if self._io is not None:
            self._io.pause()  # no idle hold or kick from here until the watchdog is armed again (below)
            self._io.wait_idle(PREPARE_TIMEOUT_S)
            stale, self._io.error = self._io.error, None
            if stale is not None:
                # a call that failed since the last throw's loop ended (its idle hold: e.g. the watchdog stopped
                # the script): that throw is over; this one starts from a checked state (the script uploaded again
                # if it is not running, the watchdog set, each failing here if the link is gone)
                logger.warning("UR arm at %s: since the last throw: %s; preparing again", self.host, stale.reason)
        # the control interface is not thread-safe: with the I/O thread, every control call goes through it
        call = self._call_via_io if self._io is not None else (lambda m, *a: self._call(self._c, m, *a))
        running = getattr(self._c, "isProgramRunning", None)
        if running is not None and not running():
            call("reuploadScript")
            deadline = time.monotonic() + PREPARE_TIMEOUT_S
            while not running():
                if time.monotonic() > deadline:
                    raise self._error("reuploadScript", f"the control script is not running {PREPARE_TIMEOUT_S:g} s "
                                      "after the upload")
                time.sleep(0.01)
        call("setWatchdog", self.watchdog_min_frequency)
        # and a kick, waited for: after a non-realtime command (setWatchdog: "done", then ur_rtde's clear) ur_rtde's
        # next command waits inside the call until the script shows "ready" on the control connection's next
        # package. Left to the throw's first speedL, that wait (1.2-3.8 ms, measured) sent it after the next
        # package, where the second speedL overwrote it (the throw's first speed target lost in 7 of 8 runs
        # against the fake). The kick waits it out here and feeds the just-armed watchdog.
        call("kickWatchdog")
        self.watchdog_armed_hz = self.watchdog_min_frequency
        if self._io is not None:
            self._io.armed = True
            self._await_fresh_package()

    def _await_fresh_package(self) -> None:
        """Return just after the receive interface shows a package newer than the one it had on entry (at most 1.5
        periods): the throw's first period then starts on a fresh package, with a whole cycle for its command."""
        ts0 = self._timestamp(time.perf_counter())
        deadline = time.perf_counter() + 1.5 * self.period_s
        while ts0 is not None and time.perf_counter() < deadline:
            ts = self._timestamp(time.perf_counter())
            if ts is None or ts > ts0:
                return
            time.sleep(PACKAGE_POLL_S)

    def _raise_loop_thread(self) -> None:
        """The thread that runs the throws (it calls prepare) under SCHED_FIFO at :attr:`rt_priority`, once; given
        back its scheduling at disconnect (when that thread disconnects)."""
        import threading

        if (self.rt_priority is None and not self.cpus) or (self._loop_sched is not None
                                                             and self._loop_sched[0] == threading.get_ident()):
            return
        if self.cpus:
            previous = os.sched_getaffinity(0) if hasattr(os, "sched_getaffinity") else None
            self.affinity["control loop thread"] = pin_thread(self.cpus)
            self._loop_affinity = previous
        if self.rt_priority is None:
            self._loop_sched = (threading.get_ident(), SchedulingResult(False, "control loop thread", "OS default"))
            return
        result = set_thread_fifo(self.rt_priority, "control loop thread")
        self.scheduling["control loop thread"] = result
        self._loop_sched = (threading.get_ident(), result)
        if not result.applied:
            logger.warning("UR arm at %s: the control loop runs with the OS's default scheduling: %s", self.host,
                           result.detail)

    def _call_via_io(self, method: str, *args: Any) -> None:
        """A control call made by the I/O thread, waited for (prepare: its calls wait for the script)."""
        io = self._io
        assert io is not None
        io.post(method, args, urgent=True)
        if not io.wait_idle(PREPARE_TIMEOUT_S):
            raise self._error(method, f"did not return within {PREPARE_TIMEOUT_S:g} s")
        io.reraise()

    def kick_watchdog(self) -> None:
        self._control("kickWatchdog")

    def read(self) -> ArmState:
        pose = self._vector("getActualTCPPose")
        speed = self._vector("getActualTCPSpeed")
        t = self._call(self._r, "getTimestamp")
        self._last_ts = float(t)
        rel = (pose[0] - self.x_origin[0], pose[1] - self.x_origin[1], pose[2] - self.x_origin[2])
        return ArmState(x_m=_dot(rel, self.x_axis), v_mps=_dot(speed, self.x_axis), t=float(t))

    def _vector(self, method: str) -> list[float]:
        values = self._call(self._r, method)
        try:
            out = [float(c) for c in values]
        except (TypeError, ValueError):
            raise self._error(method, f"returned {values!r}, not a vector") from None
        if len(out) < 3:
            raise self._error(method, f"returned {len(out)} values, expected 6 (no data received yet?)")
        return out


RECEIVE_VARIABLES = ("timestamp", "actual_TCP_pose", "actual_TCP_speed")
"""The receive interface's output recipe: what :meth:`URArm.read` and the package wait read (``getTimestamp``,
``getActualTCPPose``, ``getActualTCPSpeed``). ur_rtde's default (no variables) subscribes to every output the
controller has, about 1,180 bytes a package at 500 Hz (strace of its receive thread), each parsed by ur_rtde's
receive thread; these three are 108.
Measured against the fake UR (its own process, 3 s each, alternating, /work/notes/s12/rt24-figures.md): ur_rtde's
receive thread 146-192 -> 131-157 us of CPU per 2 ms, the fake's cycle thread 110-131 -> 60-95 us. On the
emulated cell both run on the host loop's CPU above it; on a cell, ur_rtde's thread does."""

IO_STALL_S = 0.008
"""A control call still running after this long counts as stalled (4 periods at 500 Hz: within the 5-period budget
for a trip); ur_rtde's own RTDE watchdog at 125 Hz stops the arm at the same time."""
IO_CLOSE_TIMEOUT_S = 3.0
"""How long disconnect waits for a control call in flight (ur_rtde's reconnect inside a call takes about 2 s)."""
PREPARE_TIMEOUT_S = 5.0
"""How long a re-uploaded control script may take to run (ur_rtde's own waitForProgramRunning uses 5 s)."""
SYNC_WAIT_PERIODS = 0.5
"""How long wait_period waits past the nominal period for the controller's next package: 1.5 periods in all, the
backend's missed-deadline limit (hardware/cell.yaml ``deadline_factor``); a controller that sends nothing for longer
is frozen or cut off, which the timestamp watch trips on within ``arm_stale_periods``."""
PACKAGE_POLL_AHEAD_S = 0.0005
"""wait_period sleeps in one piece until this long before the next package is due (one period after the last one
was seen), then polls. The next package comes earlier than that by as much as the last one came late: the fake's
packages reach ur_rtde's receive interface 0.32 ms (p50) to 0.64 ms (p99) after their cycle began (measured at load
1.8, hwemu-figures.md), a cell's within its network's latency. Polling earlier only costs CPU."""
PACKAGE_POLL_S = 0.00005
"""The poll interval for the next package (a sleep each: the I/O thread needs the interpreter meanwhile); Linux
sleeps about 50 us longer than asked (the default timer slack), so a package is seen within about 0.1 ms."""
IDLE_HOLD_PERIODS = 3
"""Once the watchdog is armed, a loop silent this many periods has ended (or hangs): from then on the I/O thread
sends ``speedL(0)`` at the stop deceleration every period, which brings the arm to rest and holds it there, and
feeds the RTDE watchdog, so idle time between throws never trips it. A dead host process sends nothing, and the
watchdog stops the arm within its 1/f."""


KICK_AFTER_PERIODS = 1.5
"""Once the watchdog is armed, after this many periods without a call the I/O thread kicks the watchdog (every such
gap until the next command or the idle hold): a late loop or the idle hold's start (3 periods, checked every half
period) would otherwise leave the RTDE watchdog (8 ms at 125 Hz) unfed for most of its 1/f. Not sooner: a kick writes
NO_CMD, so the last ``speedL`` must have been read by a controller cycle (2 ms) before it (1 ms left for the
network). A kick changes no motion (the script's speed thread keeps its target)."""


GIL_SWITCH_S = 0.0005
"""CPython's GIL switch interval while an arm with an I/O thread is connected (``sys.setswitchinterval``; given
back when the last such arm disconnects). A thread that wants the GIL waits this long before it asks the holder to
drop it: at CPython's default, 5 ms, the I/O thread waited that long for each send whenever the loop's thread
computed (the idle hold's speedL(0) once per 6 ms instead of per period; a kick due after 3 ms of silence out after
8 ms, the watchdog's whole 1/f at 125 Hz). Measured, a thread waking every 1 ms beside one that computes pure
Python, both on one CPU, the waker one SCHED_FIFO priority above: longest gap 6.0 ms at 5 ms, 2.0 ms at 1 ms,
1.5 ms at 0.5 ms (rt21-figures.md). The cost: a thread that holds the GIL hands it over sooner when another waits
for it; nobody waits for it most of the time (ur_rtde's threads run C++ without it)."""
_gil_users = 0  # arms connected with an I/O thread
_gil_before: float | None = None  # the interval before the first of them
_GIL_LOCK = threading.Lock()


def _shorten_gil_switch() -> None:
    global _gil_users, _gil_before
    with _GIL_LOCK:
        if _gil_users == 0:
            _gil_before = sys.getswitchinterval()
            sys.setswitchinterval(min(GIL_SWITCH_S, _gil_before))
        _gil_users += 1


def _restore_gil_switch() -> None:
    global _gil_users, _gil_before
    with _GIL_LOCK:
        _gil_users = max(0, _gil_users - 1)
        if _gil_users == 0 and _gil_before is not None:
            sys.setswitchinterval(_gil_before)
            _gil_before = None


EXIT_JOIN_S = 10.0
"""How long the process, at exit, waits for threads still inside an ur_rtde call. A daemon thread that returns from
a C++ call while the interpreter finalizes is ended by CPython 3.11 with ``pthread_exit``, whose forced unwind through
ur_rtde's pybind11 frames calls ``std::terminate``: the process aborts (exit 134, measured with a ``disconnect()``
in flight at exit, tests/test_ur_exit.py). A reconnect inside a call gives up after about 2 s, ``disconnect`` sleeps
0.5 s per interface: 10 s covers both several times over."""

_UR_THREADS: set[Any] = set()  # threads started here that call into ur_rtde, until they end
_LIVE_IO: weakref.WeakSet[_ControlIO] = weakref.WeakSet()  # the control I/O threads' owners, closed at exit
_exit_hook = False


def _ur_thread(target: Any, name: str) -> Any:
    """A daemon thread that calls into ur_rtde, started and registered so that the process joins it at exit
    (:func:`_join_at_exit`, registered with :mod:`atexit` on first use) instead of aborting."""
    import threading

    def run() -> None:
        try:
            target()
        finally:
            _UR_THREADS.discard(threading.current_thread())

    global _exit_hook
    if not _exit_hook:
        import atexit

        atexit.register(_join_at_exit)
        _exit_hook = True
    t = threading.Thread(target=run, name=name, daemon=True)
    _UR_THREADS.add(t)
    t.start()
    return t


def _join_at_exit() -> None:
    """At interpreter exit (atexit runs before daemon threads are cut off): close every open control I/O thread, then
    wait up to :data:`EXIT_JOIN_S` for the threads still inside an ur_rtde call."""
    deadline = time.perf_counter() + EXIT_JOIN_S
    for io in list(_LIVE_IO):
        io.close(timeout_s=max(0.0, deadline - time.perf_counter()))
    for t in list(_UR_THREADS):
        t.join(max(0.0, deadline - time.perf_counter()))
    stuck = [t.name for t in _UR_THREADS if t.is_alive()]
    if stuck:
        logger.warning("at exit, still inside an ur_rtde call after %g s: %s (the process may abort)",
                       EXIT_JOIN_S, ", ".join(stuck))


class _ControlIO:
    """The control interface's calls in their own thread, with a queue of one: the newest command replaces one not
    yet sent (a speed target is only worth its period), a stop replaces anything. The loop never waits for ur_rtde:
    an error comes back on the next post, and a call that runs longer than :data:`IO_STALL_S` raises a stall."""

    def __init__(self, arm: URArm, hold_decel_mps2: float = 4.0):
        import threading

        self.hold_decel_mps2 = hold_decel_mps2
        self.arm = arm
        self._cv = threading.Condition()
        self._slot: tuple[str, tuple] | None = None
        self._current: str | None = None
        self._started = 0.0
        self._last_post = time.perf_counter()
        self._closing = False
        self.error: BackendError | None = None
        self.armed = False
        self.calls = 0
        self.holds = 0
        self.kicks = 0
        self._last_done = time.perf_counter()
        self.holding: float | None = None  # a stop in progress (its deceleration), see hold()
        self.ts_before_last: float | None = None  # the controller's timestamp just before the last call went out
        self.sent_at = 0.0
        self.period_ts: float | None = None  # the timestamp the host's current period started on (start_period)
        self._slot_ts: float | None = None  # ... and the one of the period that posted the command in the slot
        self.late = 0  # commands that went out after the next package had arrived (see URArm.wait_period)
        _LIVE_IO.add(self)
        self._thread = _ur_thread(self._run, name=f"ur-io-{arm.host}")

    @property
    def busy(self) -> bool:
        return self._current is not None or self._slot is not None

    def busy_with(self, method: str) -> bool:
        with self._cv:
            return self._current == method or (self._slot is not None and self._slot[0] == method)

    def stalled_s(self) -> float:
        return time.perf_counter() - self._started if self._current is not None else 0.0

    def alive(self) -> None:
        self._last_post = time.perf_counter()

    def reraise(self) -> None:
        if self.error is not None:
            err, self.error = self.error, None
            raise err

    def pause(self) -> None:
        """Send nothing by itself (no idle hold, no kick) until :attr:`armed` is set again."""
        with self._cv:
            self.armed = False
            self.holding = None

    def hold(self, decel_mps2: float) -> None:
        """From now until the next command: ``speedL(0, decel)`` every period (a stop that feeds the watchdog)."""
        with self._cv:
            self.holding = float(decel_mps2)
            self._slot = ("speedL", ([0.0] * 6, self.holding, self.arm.period_s))
            self._slot_ts = None
            self._cv.notify()

    def post(self, method: str, args: tuple, *, urgent: bool = False) -> None:
        with self._cv:
            self.holding = None
            if self.error is not None and not urgent:
                err, self.error = self.error, None
                raise err
            if not urgent and self.stalled_s() > self.arm.stall_s:
                raise self.arm._error(self._current or method, f"still running after "
                                      f"{self.stalled_s() * 1e3:.0f} ms (the arm's link is stalled)")
            self._slot = (method, args)
            self._slot_ts = None if urgent else self.period_ts
            self._last_post = time.perf_counter()
            self._cv.notify()

    def wait_idle(self, timeout_s: float) -> bool:
        deadline = time.perf_counter() + timeout_s
        with self._cv:
            while self.busy:
                left = deadline - time.perf_counter()
                if left <= 0:
                    return False
                self._cv.wait(left)
        return True

    def close(self, timeout_s: float) -> bool:
        with self._cv:
            self._closing = True
            self._cv.notify()
        self._thread.join(timeout_s)
        return not self._thread.is_alive()

    def _run(self) -> None:
        period = self.arm.period_s
        if self.arm.cpus:
            self.arm.affinity["arm I/O thread"] = pin_thread(self.arm.cpus)
        if self.arm.rt_priority is not None:
            # one above the loop's thread: SCHED_FIFO never preempts among equals, and at the loop's priority on the
            # loop's CPU this thread did not run while the loop's thread computed (between a throw's last period
            # and the next prepare: the outcome, the store, the next plan), so neither the idle hold nor a kick went
            # out and the controller's watchdog stopped the program (tests/test_rt21.py; rt21-figures.md)
            result = set_thread_fifo(min(self.arm.rt_priority + 1, 98), "arm I/O thread")
            self.arm.scheduling["arm I/O thread"] = result
            if not result.applied:
                logger.warning("UR arm at %s: the arm's I/O thread runs with the OS's default scheduling: %s",
                               self.arm.host, result.detail)
        while True:
            with self._cv:
                while self._slot is None and not self._closing:
                    self._cv.wait(period / 2)
                    now = time.perf_counter()
                    silent_s = now - self._last_post
                    if self._slot is not None or self._closing:
                        break
                    if self.holding is not None or (self.armed and silent_s > self.arm.hold_after_periods * period):
                        if now - self._last_done < period:
                            continue  # the hold sends once a period
                        # a stop in progress, or the loop has ended or hangs: bring the arm to rest and hold it
                        # there, feeding the watchdog
                        decel = self.holding if self.holding is not None else self.hold_decel_mps2
                        self._slot = ("speedL", ([0.0] * 6, decel, period))
                        self.holds += 1
                    elif self.armed and now - max(self._last_post, self._last_done) > \
                            self.arm.kick_after_periods * period:
                        self._slot = ("kickWatchdog", ())  # see KICK_AFTER_PERIODS
                        self.kicks += 1
                if self._slot is None:
                    return  # closing, nothing left to send
                method, args = self._slot
                posted_in = self._slot_ts
                self._slot, self._slot_ts = None, None
                self._current = method
                self._started = time.perf_counter()
            try:
                try:
                    self.ts_before_last = float(self.arm._r.getTimestamp())
                    self.sent_at = time.perf_counter()
                    if posted_in is not None and self.ts_before_last > posted_in:
                        self.late += 1  # the controller reads it a cycle late, where the next command replaces it
                except UR_RTDE_ERRORS:
                    self.ts_before_last = None
                self.arm._call(self.arm._c, method, *args)
            except BackendError as e:
                with self._cv:
                    if self.error is None:
                        self.error = e
            finally:
                with self._cv:
                    self._current = None
                    self._last_done = time.perf_counter()
                    self.calls += 1
                    self._cv.notify_all()
