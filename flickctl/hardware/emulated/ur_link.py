"""The emulated cell's UR arm: a fake UR controller (:mod:`.fake_ur`, in its own process) and the *real* ur_rtde
library talking to it, with a thin client around ur_rtde's two interfaces for the emulator's needs.

:class:`URLink` replaces the old ``RTDEStandIn`` (an object that copied ur_rtde's method names but not its
behaviour). :class:`~flickctl.hardware.arm.URArm` gets :meth:`URLink.control_factory` /
:meth:`URLink.receive_factory`, which open ``rtde_control.RTDEControlInterface`` / ``rtde_receive.
RTDEReceiveInterface`` on the fake's loopback address (whatever host the hardware file names) and wrap them in
:class:`_Interface`, which passes every call through to ur_rtde and adds two things only:

* ``calls``: the last 2,000 ur_rtde calls made through it (method and arguments), for tests;
* ``refuse(method, reason)``: from then on the call raises ``RuntimeError(reason)`` as ur_rtde does for its own
  failures (``"RTDEControlInterface"`` / ``"RTDEReceiveInterface"``: the constructors, i.e. the arm refuses a
  connect), for tests of the driver's error handling;
* in lockstep (the emulated cell's virtual clock), the calls that wait for the controller (the constructors,
  ``setWatchdog``, ``reuploadScript``, ``stopScript``, ``speedStop``, ``disconnect``) let the controller cycle on
  its own clock while they run (:meth:`FakeURController.free_run`), since nobody steps it meanwhile.

Lockstep: one controller cycle per control period, driven by the cell (:meth:`cycle_begin`, the plant's step,
:meth:`cycle_end`); controller time is then exactly one 2 ms cycle per period, so an emulated throw is the same
whatever the machine's load. Free-running (``lockstep=False``, the emulated cell's real-time mode): the fake cycles
every 2 ms of wall time, as a cell does.
"""

from __future__ import annotations

import collections
import time
from collections.abc import Sequence
from typing import Any

from flickctl.hardware.emulated.fake_ur import CYCLE_S, FakeURProcess

__all__ = ["URLink"]

WAITS_FOR_CONTROLLER = frozenset({"setWatchdog", "reuploadScript", "stopScript", "speedStop", "stopL", "disconnect",
                                  "reconnect"})
"""ur_rtde calls that block until the control script answers (a non-realtime command waits for "done")."""
ENDS_WITH_CLEAR = frozenset({"setWatchdog", "speedStop", "stopL"})
"""Of those, the non-realtime commands: the script signals "done", ur_rtde writes NO_CMD (its clear) and returns.
In lockstep the controller runs free until its script has read that clear (FakeURController.free_run)."""
FREE_RUN_TAIL_S = 0.006
"""After any other such call (the constructors, ``reuploadScript``, ``stopScript``, ``disconnect``), the controller
runs free 3 cycles more (no watchdog is armed after them)."""
RECEIVE_WAIT_S = 1.0
"""How long a lockstep cycle waits at most for ur_rtde's receive thread to take the cycle's data package (it returns
as soon as it has; 50 ms was exceeded three periods running under a full test run on 2 loaded cores, and the
host's timestamp watch then saw a frozen controller)."""
PLACE_WAIT_S = 0.5
"""How long placing the TCP waits for ur_rtde to report it (one 2 ms cycle, on a loaded machine much longer)."""
ONE_PACKAGE = frozenset({"speedL", "kickWatchdog"})
"""ur_rtde calls that write the command register with one data package (realtime commands; ``True``: it was sent)."""
COMMAND_WAIT_S = 0.5
"""How long a lockstep cycle waits at most for the packages the host sent that period to arrive at the controller
(see cycle_begin; it returns as soon as they have)."""


class _Interface:
    """One of ur_rtde's interfaces, passed through (see the module docstring for what is added)."""

    def __init__(self, link: URLink, iface: Any):
        self._link = link
        self._iface = iface

    def __getattr__(self, name: str) -> Any:
        attr = getattr(self._iface, name)
        if not callable(attr):
            return attr
        link = self._link

        def call(*args: Any) -> Any:
            link.calls.append((name, *args))
            link._check_refused(name)
            if name in WAITS_FOR_CONTROLLER:
                with link._free_running(until_clear=name in ENDS_WITH_CLEAR):
                    return attr(*args)
            result = attr(*args)
            if name in ONE_PACKAGE and result:
                link._sent += 1
            return result

        return call


class URLink:
    """A fake UR controller (``self.fake``, a :class:`FakeURProcess`) and the factories that open the real ur_rtde on
    it. ``external_tcp``: the TCP is the plant's (set each cycle by :meth:`cycle_end`); otherwise the fake integrates
    the commanded speed from ``x0``. Close with :meth:`close`."""

    REFUSABLE = ("RTDEControlInterface", "RTDEReceiveInterface", "speedL", "speedStop", "stopScript", "kickWatchdog",
                 "disconnect", "getActualTCPPose", "setWatchdog")

    def __init__(self, *, axis: Sequence[float] = (1.0, 0.0, 0.0), origin: Sequence[float] = (0.0, 0.0, 0.0),
                 x0: float = 0.0, external_tcp: bool = False, lockstep: bool = True, plant_link: Any = None,
                 rt_priority: int | None = None, epoch: float | None = None):
        """``plant_link``: one end of a SOCK_SEQPACKET socket pair the fake serves as its plant link (the emulated
        cell's devices process drives the TCP over the other end, :mod:`.devices`); ``rt_priority``: the fake's
        cycle thread under SCHED_FIFO at this priority (None: the OS's default); ``epoch``: the wall time its
        free-running cycles keep to (:class:`~.fake_ur.FakeURController`'s)."""
        self.lockstep = bool(lockstep)
        n = sum(float(c) ** 2 for c in axis) ** 0.5
        self._axis = tuple(float(c) / n for c in axis)
        self._origin = tuple(float(c) for c in origin)
        self.fake = FakeURProcess(axis=list(axis), origin=list(origin), x0=float(x0), lockstep=self.lockstep,
                                  external_tcp=bool(external_tcp), plant_link=plant_link,
                                  **({} if rt_priority is None else {"rt_priority": int(rt_priority)}),
                                  **({} if epoch is None else {"epoch": float(epoch)}))
        self.host = self.fake.host
        self._refused: dict[str, str] = {}
        self.calls: collections.deque[tuple] = collections.deque(maxlen=2000)  # the ur_rtde calls made, newest last
        self._receive: Any = None
        self._control: Any = None
        self._running = True  # the program's state as of the last lockstep cycle
        self._free = 0
        self.link_up = True
        self.now = 0.0  # controller time [s] of the last lockstep cycle
        self.target_speed_mps = 0.0  # what the controller commands the TCP to reach, as of the last cycle
        self.target_accel_mps2 = 0.0
        self.cycles = 0
        self.commands_missing = 0  # lockstep cycles whose period's command had not arrived within COMMAND_WAIT_S
        self._inputs: int | None = None
        self._sent = 0  # data packages the host has sent since the last lockstep cycle (ONE_PACKAGE calls)

    # -- ur_rtde's constructors ----------------------------------------------------------------------------------

    def control_factory(self, hostname: str, frequency: float = -1.0, *args: Any) -> _Interface:
        """``rtde_control.RTDEControlInterface`` on the fake (the hardware file's host stands for it)."""
        import rtde_control  # noqa: PLC0415 - the hardware extra

        self._check_refused("RTDEControlInterface")
        with self._free_running():
            iface = rtde_control.RTDEControlInterface(self.host, frequency, *args)
        self._control = iface
        return _Interface(self, iface)

    def receive_factory(self, hostname: str, frequency: float = -1.0, *args: Any) -> _Interface:
        """ur_rtde's receive interface to the fake; with no further arguments, subscribed to what URArm reads
        (arm.RECEIVE_VARIABLES), as URArm's own factory does on a cell."""
        import rtde_receive  # noqa: PLC0415

        from flickctl.hardware.arm import RECEIVE_VARIABLES

        self._check_refused("RTDEReceiveInterface")
        with self._free_running():
            iface = rtde_receive.RTDEReceiveInterface(self.host, frequency, *(args or (list(RECEIVE_VARIABLES),)))
        self._receive = iface
        return _Interface(self, iface)

    # -- fault injection -----------------------------------------------------------------------------------------

    def refuse(self, method: str, reason: str | None = "refused by the emulated controller") -> None:
        """Make the ur_rtde call ``method`` raise ``RuntimeError(reason)`` from now on (``reason=None``: no longer)."""
        if method not in self.REFUSABLE:
            raise ValueError(f"cannot refuse {method!r}; one of {', '.join(self.REFUSABLE)}")
        if reason is None:
            self._refused.pop(method, None)
        else:
            self._refused[method] = reason

    def _check_refused(self, method: str) -> None:
        if self._refused and method in self._refused:
            raise RuntimeError(self._refused[method])

    def drop_link(self) -> None:
        """The cable is pulled: the fake closes every connection and refuses new ones."""
        self.link_up = False
        self.fake.drop_link()

    @property
    def stalled(self) -> bool:
        return bool(self.fake.stalled)

    @stalled.setter
    def stalled(self, value: bool) -> None:
        """Commands are taken but the TCP does not move (a blocked joint)."""
        self.fake.set_stalled(bool(value))

    @property
    def watchdog_tripped(self) -> bool:
        return bool(self.fake.watchdog_tripped)

    # -- lockstep ------------------------------------------------------------------------------------------------

    class _Free:
        def __init__(self, link: URLink, until_clear: bool):
            self.link = link
            self.until_clear = until_clear

        def __enter__(self) -> None:
            link = self.link
            link._free += 1
            if link.lockstep and link._free == 1 and link.link_up:
                link.fake.free_run(True, self.until_clear)

        def __exit__(self, *exc: object) -> None:
            link = self.link
            link._free -= 1
            if link.lockstep and link._free == 0 and link.link_up:
                # ur_rtde writes NO_CMD just before a non-realtime command's call returns, and the script must read
                # it before the next lockstep cycle reads the first command of the loop: the fake ended (or ends)
                # that free run itself at the first cycle that has, in controller time (free_run's until_clear)
                if not self.until_clear:
                    time.sleep(FREE_RUN_TAIL_S)
                link.fake.free_run(False)
                link._inputs = None  # the free cycles took what was sent
                link._sent = 0
                # the last free cycle's package may still be on its way to ur_rtde's receive thread: the host's next
                # read would give the cycle before it (a CI run under load read a lockstep clock one cycle behind)
                link._running = bool(link.fake.program_running)  # the free cycles may have stopped it
                link._wait_received(float(link.fake.time_s))

    def _free_running(self, until_clear: bool = False) -> URLink._Free:
        return URLink._Free(self, until_clear)

    def cycle_begin(self) -> tuple[float, float]:
        """The controller's half of a period before the plant steps: it reads the command the host sent this period
        (waiting for it to arrive: the command and this request travel over two channels) and runs its script.
        Returns the speed [m/s] and acceleration [m/s^2] the arm is told to reach."""
        if not self.link_up:
            return 0.0, self.target_accel_mps2  # a cut cable: the cell's model sees the arm commanded to nothing
        # every package the host wrote this period (a speedL and whatever followed it): the controller reads the
        # register once per cycle, so it must see them all, the last one winning (they travel over a TCP stream
        # and arrive spread over a few milliseconds: waiting for the first one only let a later one land in the
        # next cycle instead, where a real controller would have read it in this one)
        expected = None if self._inputs is None or self._sent == 0 else self._inputs + self._sent
        self._sent = 0
        speed, accel, t, running, inputs = self.fake.cycle_begin(expected, COMMAND_WAIT_S)
        self._running = bool(running)
        if expected is not None and inputs < expected:
            self.commands_missing += 1
        self._inputs = inputs
        self.now, self.target_speed_mps, self.target_accel_mps2 = float(t), float(speed), float(accel)
        self.cycles += 1
        return self.target_speed_mps, self.target_accel_mps2

    def cycle_end(self, x: float | None = None, v: float | None = None) -> None:
        """The rest of the cycle: the TCP is at ``(x, v)`` (None: the fake integrates), the data packages go out;
        returns once ur_rtde's receive thread has the package (so the next period reads this cycle's state)."""
        if not self.link_up:
            return
        self._wait_received(float(self.fake.cycle_end(x, v)))

    def _wait_received(self, t: float) -> None:
        """Wait until ur_rtde's receive interface has the package of controller time ``t`` (and its control
        interface the program's state of that cycle)."""
        r = self._receive
        if r is None:
            return
        deadline = time.perf_counter() + RECEIVE_WAIT_S
        while time.perf_counter() < deadline:
            try:
                if float(r.getTimestamp()) >= t - 1e-9:
                    break
            except RuntimeError:
                return
            time.sleep(0.00002)
        # the control interface reads the same packages on a connection (and a thread) of its own: when the
        # program's state changed this cycle (the watchdog stopped it), wait until it has seen that too, or
        # isProgramRunning() answers from the cycle before
        c = self._control
        if c is None:
            return
        while time.perf_counter() < deadline:
            try:
                if bool(c.isProgramRunning()) == self._running:
                    return
            except RuntimeError:
                return
            time.sleep(0.00002)

    def place_tcp(self, x: float, v: float, timeout_s: float = PLACE_WAIT_S) -> bool:
        """Put the TCP at ``x`` moving at ``v`` (the emulated world placing the cell at a throw's start) and wait
        until ur_rtde's receive interface reports the new position, so that the host's first read of the throw sees
        it (the package that carries it leaves within a cycle). Returns False if it did not arrive in time."""
        self.fake.set_tcp(x, v)
        return self.wait_tcp(x, timeout_s)

    def wait_tcp(self, x: float, timeout_s: float = PLACE_WAIT_S) -> bool:
        """Wait until ur_rtde's receive interface reports the TCP at ``x`` (placed by whoever drives the fake's
        TCP); False if it did not within ``timeout_s``."""
        r = self._receive
        if r is None or not self.link_up:
            return True
        deadline = time.perf_counter() + timeout_s
        while True:
            try:
                pose = r.getActualTCPPose()
                at = sum((pose[i] - self._origin[i]) * self._axis[i] for i in range(3))
            except (RuntimeError, IndexError, TypeError):
                return False
            if abs(at - x) < 1e-9:
                return True
            if time.perf_counter() > deadline:
                return False
            time.sleep(0.0001)

    def period_s(self) -> float:
        return CYCLE_S

    def close(self) -> None:
        self.fake.close()
