"""The hardware backend: the same port as the simulator, over the cell's real drivers.

- finger: two ODrive axes on CAN (:mod:`flickctl.hardware.odrive`), a PD setpoint and gains every period;
- arm: any :class:`flickctl.hardware.arm.Arm` (UR over RTDE on the lab cell), a horizontal speed every period;
- IR sensor: the serial frame stream of :mod:`flickctl.hardware.ir_sensor`.

The port enforces the limits of ``hardware/cell.yaml`` and of the profile: a command outside them is clipped and
logged, never sent, and :meth:`HardwareBackend.send` returns what was really sent. A watchdog (encoder silence, a
heartbeat error or wrong axis state, a stale sensor, an arm failure or a frozen arm controller, a CAN error, too
many missed deadlines) idles the motors in the period it trips, then stops the arm without waiting for it (the arm
decelerates at the profile's limit), and raises :class:`~flickctl.domain.port.SafetyStop`. The fingertip is tracked
every period from the measured TCP position and the five-bar forward kinematics of the measured motor angles (the
controller does that on the returned :class:`~flickctl.domain.port.CellState`).

Before a throw (:meth:`HardwareBackend.reset`) the finger is switched to closed loop at its measured pose and ramped
to the start pose, and on a real cell the arm moves to the run-up point and runs up; both run the watchdog every
period, and the arm's moves have deadlines. A failed :meth:`~HardwareBackend.connect` closes what it opened, in
reverse order; :meth:`~HardwareBackend.disconnect` and the safe stop try every step whatever the others do. Device
failures met on the way are logged on this module's logger.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from ..domain.kinematics import FiveBarKinematics
from ..domain.port import CONTROL_PERIOD, Backend, CellState, Command, SafetyStop, ThrowSetup
from ..domain.profile import Profile
from ..errors import BackendError
from . import odrive_can as oc
from .arm import ArmState
from .config import HardwareConfig
from .odrive import AxisTelemetry, FingerMotors, can_errors

logger = logging.getLogger(__name__)

REDUCED_SPEED_MPS = 0.25
"""ISO 10218-1:2011 §5.6 "reduced speed": at most 250 mm/s at the TCP for motion near people. The moves before a
throw (the finger's ramp to its start pose, the arm's approach) stay below it."""

APPROACH_SPEED_MPS = 0.1
"""The arm's pace to a throw's run-up point (walking pace, below :data:`REDUCED_SPEED_MPS`)."""
APPROACH_GAIN = 2.0
"""[1/s] proportional gain of the approach: the commanded speed is ``APPROACH_GAIN * error``, clipped to the pace."""
APPROACH_ACCEL_MPS2 = 0.5
"""The approach's acceleration: the pace is reached in 0.2 s."""
APPROACH_TOLERANCE_M = 5e-4
"""The run-up point counts as reached within 0.5 mm."""
DEADLINE_FACTOR = 2.0
DEADLINE_SLACK_S = 1.0
"""A move before a throw gets ``DEADLINE_FACTOR`` x its ideal duration + ``DEADLINE_SLACK_S``. The ideal duration
assumes the arm follows each ``speedL`` at once; a UR reaches the commanded speed at the given acceleration and its
pose reaches us one RTDE period late, which costs a fraction of the ideal time, not as much again. So the margin
covers a healthy arm, while a stalled or blocked one is stopped within about twice the time the move should take."""


class ConnectError(BackendError):
    """A device of the cell could not be connected; everything opened before it has been closed again."""

    def __init__(self, reason: str, *, device: str, field: str | None = None):
        self.device = device
        super().__init__(reason, field=field)


def _device_errors() -> tuple[type[Exception], ...]:
    """What a device of the cell raises when it fails: our BackendError (URArm and IRSensor wrap ur_rtde's and
    pyserial's errors in it), python-can's CanError family, OSError (serial.SerialException is one; a dead
    SocketCAN interface raises one) and RuntimeError (ur_rtde's own failures)."""
    return (BackendError, OSError, RuntimeError, *can_errors())


def _run_guarded(context: str, steps: list[tuple[str, Callable[[], object]]]) -> list[str]:
    """Run every step even if an earlier one fails. A device failure is logged and listed (returned as
    ``"what: reason"``); anything else is a bug: it is logged too, the remaining steps still run, then it is raised."""
    device_errors = _device_errors()
    failures: list[str] = []
    bug: Exception | None = None
    for what, step in steps:
        try:
            step()
        except device_errors as e:
            logger.error("%s: %s failed: %s", context, what, e)
            failures.append(f"{what}: {e}")
        except Exception as e:  # not a device failure: it must not skip the steps after it, and is re-raised below
            logger.exception("%s: %s failed unexpectedly", context, what)
            if bug is None:
                bug = e
    if bug is not None:
        raise bug
    return failures


@dataclass
class LoopTiming:
    periods: list[float] = field(default_factory=list)
    missed: int = 0
    # per period, for a reader of a missed one: when it began (perf_counter, the clock of the emulated cell's
    # records) and how much of it was the host's own work before the wait for the controller's next package
    began: list[float] = field(default_factory=list)
    work: list[float] = field(default_factory=list)

    def summary(self) -> dict:
        if not self.periods:
            return {"periods": 0, "p50_ms": None, "p99_ms": None, "max_ms": None, "missed": self.missed}
        a = np.asarray(self.periods) * 1e3
        return {"periods": len(a), "p50_ms": float(np.percentile(a, 50)), "p99_ms": float(np.percentile(a, 99)),
                "max_ms": float(a.max()), "missed": self.missed}


class HardwareBackend(Backend):
    name = "hardware"
    timing: LoopTiming  # the port's ``timing``: the loop's periods and missed deadlines

    def __init__(self, profile: Profile, hw: HardwareConfig, *, bus_factory, arm, sensor, world=None):
        """``bus_factory()`` opens the python-can bus; ``arm`` is an Arm; ``sensor`` an IRSensor. ``world`` is the
        emulator (it can place the cell at a throw's start); a real cell moves there with the arm."""
        self.profile = profile
        self.hw = hw
        self.kin = FiveBarKinematics.from_finger(profile.finger)
        self._bus_factory = bus_factory
        self.arm = arm
        self.sensor = sensor
        self.world = world
        self.bus = None
        self.motors: FingerMotors | None = None
        self.clips = []
        self.timing = LoopTiming()
        self.stopped: tuple[float, str] | None = None
        #: why the watchdog e-stopped the finger in this connection (None: it did not): the axes stay disarmed, with
        #: ESTOP_REQUESTED latched, until the cell is connected again (configure() clears the errors)
        self.estopped: str | None = None
        self.flight = world.flight if world is not None else None
        self.owns_world = False  # the emulator's devices are closed with the backend
        self.realtime = world is None or bool(getattr(world, "realtime", False))
        self._hold: tuple[float, float] | None = None  # the finger's setpoint before a throw (None: not closed loop)
        self._period = 0
        self._began = 0.0  # when the current period began (perf_counter; LoopTiming.began)
        self._t = 0.0  # a safe stop before the first reset has a time too

    # -- connection ------------------------------------------------------------------------------------------------
    @property
    def connected(self) -> bool:
        return self.bus is not None

    def connect(self) -> None:
        """Open the CAN bus, the arm and the IR sensor, and configure the motors, in this order. If a step fails,
        what was opened before it is closed again in reverse order, ``connected`` stays False, and the failure is
        raised as a :class:`ConnectError` naming the device and the reason."""
        if self.connected:
            return
        can = self.hw.can
        # python-can raises CanError subclasses (CanInitializationError, CanInterfaceNotImplementedError) or OSError
        # for a dead or missing bus, and ValueError for a configuration it cannot use
        bus_errors: tuple[type[Exception], ...] = (*can_errors(), OSError, ValueError)
        try:
            bus = self._bus_factory()
        except ImportError:
            raise BackendError("the hardware extra is not installed: pip install 'flickctl[hardware]' (python-can)",
                               field="--backend") from None
        except bus_errors as e:
            raise ConnectError(f"cannot open CAN bus {can.interface}:{can.channel}: {e}", device="CAN bus",
                               field="can") from None
        motors = FingerMotors(bus, self.hw)
        undo: list[tuple[str, Callable[[], object]]] = [("closing the CAN bus", bus.shutdown)]
        # (device, field, open it, how to undo it). The undo is registered before the step runs: a step that fails
        # half-way may have opened something, and each undo is a no-op on a device that is not open (Arm.disconnect
        # and IRSensor.close are idempotent; idling an axis that was never configured is harmless).
        steps: list[tuple[str, str, Callable[[], object], tuple[str, Callable[[], object]]]] = [
            ("arm", "arm", self.arm.connect, ("disconnecting the arm", self.arm.disconnect)),
            ("IR sensor", "sensor.port", self.sensor.open, ("closing the IR sensor", self.sensor.close)),
            ("ODrive motors", "motors", motors.configure, ("idling the motors", motors.idle)),
        ]
        for device, fld, step, undo_step in steps:
            undo.append(undo_step)
            try:
                step()
            except _device_errors() as e:
                failed = _run_guarded(f"connect ({device} failed)", list(reversed(undo)))
                reason = e.reason if isinstance(e, BackendError) else f"{type(e).__name__}: {e}"
                extra = f" (and while closing: {'; '.join(failed)})" if failed else ""
                raise ConnectError(f"cannot connect the {device}: {reason}{extra}", device=device,
                                   field=fld) from e
        self.bus = bus
        self.motors = motors
        self.estopped = None  # configure() sent Clear_Errors: a latched Estop is lifted by connecting again

    def disconnect(self) -> None:
        """Idle the motors and stop the arm (each tried even if the other fails), then close the IR sensor, the
        arm's connection and the CAN bus (and an emulated world the backend owns), each guarded. Every failure is
        logged (``flickctl.hardware.adapter``); ``connected`` is False afterwards whatever failed."""
        if self.bus is None:
            return
        bus, motors = self.bus, self.motors
        self.bus = None
        self.motors = None
        try:
            self._halt(motors, "disconnect")
        finally:
            closers: list[tuple[str, Callable[[], object]]] = [
                ("closing the IR sensor", self.sensor.close),
                ("disconnecting the arm", self.arm.disconnect),
                ("closing the CAN bus", bus.shutdown),
            ]
            if self.owns_world and self.world is not None:
                closers.append(("closing the emulated cell", self.world.close))
            _run_guarded("disconnect", closers)

    def _halt(self, motors: FingerMotors | None, context: str, *, estop: bool = False) -> list[str]:
        """Idle both motors, then stop the arm at its deceleration limit: guarded steps, each tried whatever the
        others do; returns the failures (logged). The motors go first: their Set_Axis_State frames leave in this
        period whatever the arm does, and the arm's stop (ur_rtde's ``speedStop`` returns only at rest, about v/a:
        375 ms from 1.5 m/s at 4 m/s^2) runs in the arm's I/O thread without holding them up. ``estop``: ODrive's
        Estop frames follow the idle (see :meth:`_trip`)."""
        steps: list[tuple[str, Callable[[], object]]] = []
        if motors is not None:
            steps.append(("idling the motors", motors.idle))
            if estop:
                steps.append(("e-stopping the motors", motors.estop))
        steps.append(("stopping the arm", lambda: self.arm.stop(self.profile.arm.max_acceleration)))
        return _run_guarded(context, steps)

    # -- the port ----------------------------------------------------------------------------------------------------
    @property
    def finger_ramp_speed(self) -> float:
        """[rad/s] the fastest either motor's setpoint moves on the way to a throw's start pose: the blade's edge
        then moves at most (l1 + R) * ω (l1 the proximal link, R the elbow-to-edge distance: the edge's speed is at
        most l1 |ω1| + R |ω2|), which is kept at :data:`REDUCED_SPEED_MPS`; never above the port's motor limit."""
        g = self.profile.finger.geometry
        r = math.hypot(g.distal + g.blade_length * math.cos(g.blade_angle), g.blade_length * math.sin(g.blade_angle))
        return min(self.hw.limits.motor_velocity, REDUCED_SPEED_MPS / (g.proximal + r))

    def reset(self, setup: ThrowSetup) -> CellState:
        """Bring the cell to a throw's start: read the finger's measured pose, switch closed loop on there and ramp
        the setpoint to the start pose within :attr:`finger_ramp_speed`; on a real cell then move the arm to the
        run-up point and run up (:meth:`_move_to_start`). The emulated world places the cell at the start itself.
        A fault on the way stops the cell and raises a :class:`BackendError`."""
        if self.bus is None:
            self.connect()
        assert self.motors is not None
        if self.estopped is not None:
            raise BackendError(f"the finger was e-stopped by the watchdog ({self.estopped}) and stays disarmed until "
                               "the cell is connected again: check the cell, then run the command again",
                               field="motors")
        self.clips = []
        self.timing = LoopTiming()
        self.stopped = None
        self._t = 0.0
        self._period = 0
        self._missed = 0
        self._arm_ts: tuple[float, int] | None = None
        if self.world is not None:
            self.world.reset(setup)
            self.flight = self.world.flight
        try:
            self.motors.flush()  # frames queued since the last read are old (e.g. the 30 s move to the start)
            flush = getattr(self.sensor, "flush", None)
            if flush is not None:
                flush()
        except BackendError as e:
            self.safe_stop(e.reason)
            raise
        self.motors.reset_telemetry()
        try:
            self.arm.prepare()  # the arm's watchdog is armed for this throw only (idle time before it cannot trip it)
            self._hold = None
            self._clear_lapsed_watchdog()  # first: a clear forgets the readings, the pose is measured after it
            pose = self._measured_pose()
            self._ramp_finger(pose, setup.start_motor_pos)
            if self.world is None:
                self._move_to_start(setup)
        except SafetyStop as e:  # the watchdog tripped (and stopped the cell)
            raise BackendError(f"the cell stopped on its way to the throw's start: {e.reason}") from None
        except BackendError as e:  # an arm failure, a missed deadline, a pose that cannot be read: leave it safe
            if self.stopped is None:
                self.safe_stop(e.reason)
            raise
        g = self.profile.finger.gains
        self._last_cmd = Command(setup.tcp_v0, setup.start_motor_pos, g.p_low, g.d)
        # and the sensor's frames of the finger's ramp and the move to the start (no period before the throw reads
        # the sensor): old, and all parsed at once they made the throw's first periods 4-14 ms long (the real-time
        # emulated cell's tcp link, 500 frames a second; a cell's sensor sends 1000: rt22-figures.md)
        try:
            if flush is not None:
                flush()
        except BackendError as e:
            self.safe_stop(e.reason)
            raise
        self.motors.rebase_periods(self._period)  # the throw's period count starts at 0 with what was read so far
        if self._arm_ts is not None:
            self._arm_ts = (self._arm_ts[0], self._arm_ts[1] - self._period)
        self._period = 0
        self._token = self.arm.start_period()
        self._began = time.perf_counter()
        self.motors.period = 0
        self._sensor_last_ok = 0
        try:
            return self._read(check=False)
        except SafetyStop as e:  # a device failed at the throw's first read (the watchdog stopped the cell)
            raise BackendError(f"the cell stopped at the throw's start: {e.reason}") from None

    def _prethrow_period(self, speed: Callable[[ArmState], float | None] | None = None,
                         accel: float = APPROACH_ACCEL_MPS2) -> ArmState:
        """One control period before a throw's clock starts: read and watch the motors and the arm, re-send the
        finger's setpoint (:attr:`_hold`, once closed loop is on), and give the arm ``speed(state)``, or, in a period
        without a speed command, a watchdog kick, so that the arm's RTDE watchdog is fed every period."""
        assert self.motors is not None
        tok = self.arm.start_period()
        self.motors.period = self._period
        self.motors.poll()
        state = self.arm.read()
        if self._hold is not None:
            self._watch_motors()
        self._watch_arm(state)
        if self._hold is not None:
            self.motors.set_setpoint(self._hold)
        v = speed(state) if speed is not None else None
        if v is None:
            self.arm.kick_watchdog()
        else:
            self.arm.command_speed_x(v, accel)
        self.arm.wait_period(tok)
        self._period += 1
        return state

    def _await_telemetry(self, have: Callable[[AxisTelemetry], bool]) -> bool:
        """Read the motors, one pre-throw period at a time, until ``have(telemetry)`` holds for both axes, at most
        the watchdog's encoder timeout; True if it did."""
        assert self.motors is not None
        wait = self.hw.watchdog.encoder_timeout_periods
        for k in range(wait + 1):
            self.motors.period = self._period
            self.motors.poll()
            if all(have(self.motors.telemetry[m.node_id]) for m in self.hw.motors):
                return True
            if k < wait:
                self._prethrow_period()
        return False

    def _measured_pose(self) -> tuple[float, float]:
        """The motors' angles from their encoder frames (waiting up to the watchdog's encoder timeout)."""
        assert self.motors is not None
        if self._await_telemetry(lambda t: t.pos_rad is not None):
            p1, p2 = (self.motors.telemetry[m.node_id].pos_rad for m in self.hw.motors)
            assert p1 is not None and p2 is not None  # what was waited for
            return (p1, p2)
        silent = ", ".join(f"node {m.node_id} ({m.name})" for m in self.hw.motors
                           if self.motors.telemetry[m.node_id].pos_rad is None)
        wait = self.hw.watchdog.encoder_timeout_periods
        raise BackendError(f"no encoder frame from {silent} within {wait} periods: the finger's pose is unknown, so "
                           "it cannot be ramped to the throw's start", field="motors")

    def _clear_lapsed_watchdog(self) -> bool:
        """Between two throws nothing feeds the ODrives' watchdogs (setpoints go out in a throw's periods only), so
        each drive idles itself ``watchdog.odrive_timeout`` after the throw's end with WATCHDOG_TIMER_EXPIRED
        latched, and refuses closed loop until Clear_Errors: every throw after the first on a connection then
        tripped at its first check (found by the real-time emulated cell, whose drives run on their own clock).
        That is the drive's watchdog doing its job, not a fault: an axis whose heartbeat reports exactly that error
        is cleared here, before closed loop is switched on, and its readings are forgotten until a heartbeat shows
        the cleared state. Any other error is left for the watchdog's check, which trips on it as before.
        Waits for a heartbeat of each axis, and after a clear for one without the lapse (the encoder timeout's
        periods at most each; a lapse still reported then raises a BackendError). True if it cleared one."""
        assert self.motors is not None
        tel = self.motors.telemetry
        self._await_telemetry(lambda t: t.heartbeat_period is not None)
        expired = int(oc.ODriveError.WATCHDOG_TIMER_EXPIRED)
        lapsed = [m for m in self.hw.motors if tel[m.node_id].axis_error == expired]
        for m in lapsed:
            logger.info("node %d (%s): the drive's watchdog expired since the last throw (no setpoints between "
                        "throws): cleared", m.node_id, m.name)
            self.motors.clear_errors(m.node_id)
        if not lapsed:
            return False
        self.motors.reset_telemetry()
        # and the readings from after the clear: a heartbeat the drive sent before it took Clear_Errors can reach us
        # after it (the drive's cyclic frames of the cycle in which the clear arrived). Forgotten, it came back with
        # the next read, still reporting the lapse, and when the drive's next heartbeat did not arrive before the
        # throw's first check (the first period ends on the controller's next package, the drives' frames come
        # mid-period), the check tripped on it: the real-time emulated cell's "throw stopped in its first period"
        # (node 0 or node 1 WATCHDOG_TIMER_EXPIRED, 2 of 21 throw starts traced, /work/notes/s12/rt24-figures.md).
        # So the heartbeats are read until each cleared axis reports the lapse gone.
        if not self._await_telemetry(lambda t: t.heartbeat_period is not None and t.axis_error != expired):
            still = ", ".join(f"node {m.node_id} ({m.name})" for m in lapsed
                              if self.motors.telemetry[m.node_id].axis_error == expired)
            raise BackendError(f"{still or 'a drive'}: WATCHDOG_TIMER_EXPIRED still reported "
                               f"{self.hw.watchdog.encoder_timeout_periods} periods after Clear_Errors",
                               field="motors")
        return True

    def _ramp_finger(self, pose: tuple[float, float], start: tuple[float, float]) -> None:
        """Closed loop at the measured ``pose``, then the setpoint in a straight line (in motor angles, so also in
        (α, δ)) to ``start``, each motor at most :attr:`finger_ramp_speed`. A gap within one period's step is
        closed at once (closed loop is switched on at the start pose)."""
        assert self.motors is not None
        g = self.profile.finger.gains
        self.motors.set_gains(g.p_low, g.d)
        step = self.finger_ramp_speed * CONTROL_PERIOD
        gap = max(abs(s - p) for s, p in zip(start, pose, strict=True))
        n = math.ceil(gap / step - 1e-9)
        if n <= 1:
            self.motors.set_setpoint(start)
            self.motors.enable()
            self._hold = start
            return
        self.motors.set_setpoint(pose)
        self.motors.enable()
        for k in range(1, n + 1):
            f = k / n
            self._hold = (pose[0] + f * (start[0] - pose[0]), pose[1] + f * (start[1] - pose[1]))
            self._prethrow_period()
        self._hold = start

    def move_deadline(self, distance_m: float) -> float:
        """[s] the time allowed for the approach over ``distance_m``: the ideal P-controlled approach (reach the pace,
        cruise until the error is pace/gain, then decay exponentially to the tolerance) with the margin of
        :data:`DEADLINE_FACTOR` and :data:`DEADLINE_SLACK_S`."""
        d = abs(distance_m)
        knee = APPROACH_SPEED_MPS / APPROACH_GAIN
        ideal = (APPROACH_SPEED_MPS / APPROACH_ACCEL_MPS2 + max(0.0, d - knee) / APPROACH_SPEED_MPS
                 + math.log(max(min(d, knee), APPROACH_TOLERANCE_M) / APPROACH_TOLERANCE_M) / APPROACH_GAIN)
        return DEADLINE_FACTOR * ideal + DEADLINE_SLACK_S

    def _move_to_start(self, setup: ThrowSetup) -> None:
        """A real cell: bring the TCP to the run-up point at walking pace, then run up to the approach speed so that
        the throw starts at ``tcp_x0`` moving at ``tcp_v0`` (the simulator starts there directly). Each phase has a
        deadline (:meth:`move_deadline`; the run-up gets the same margin on v0/a); every period runs the
        watchdog (:meth:`_prethrow_period`). Past a deadline the arm is stopped and a BackendError raised."""
        a = self.profile.arm.max_acceleration
        v0 = max(0.0, setup.tcp_v0)
        run_up = v0**2 / (2 * a)
        target = setup.tcp_x0 - run_up
        lo, hi = self.hw.limits.tcp_x
        if not lo <= target <= hi:
            raise BackendError(f"the throw's run-up point x = {target:.3f} m lies outside the TCP workspace "
                               f"{lo:.3f}..{hi:.3f} m", field="limits.tcp_x")
        def approach(s: ArmState) -> float:
            return max(-APPROACH_SPEED_MPS, min(APPROACH_SPEED_MPS, APPROACH_GAIN * (target - s.x_m)))

        x = self.arm.read().x_m
        self._deadline_phase("the run-up point", target, self.move_deadline(target - x), approach,
                             APPROACH_ACCEL_MPS2, done=lambda s: abs(target - s.x_m) < APPROACH_TOLERANCE_M)
        self.arm.stop(a)
        if v0 > 0:
            self._deadline_phase("the throw's start", setup.tcp_x0, DEADLINE_FACTOR * v0 / a + DEADLINE_SLACK_S,
                                 lambda s: v0, a, done=lambda s: s.x_m >= setup.tcp_x0)

    def _deadline_phase(self, what: str, goal: float, deadline_s: float, speed: Callable[[ArmState], float],
                        accel: float, *, done: Callable[[ArmState], bool]) -> None:
        """Command ``speed(state)`` every period until ``done(state)``; past ``deadline_s`` stop the cell and raise."""
        for _ in range(math.ceil(deadline_s / CONTROL_PERIOD)):
            state = self._prethrow_period(lambda s: None if done(s) else speed(s), accel)
            if done(state):
                return
        x = self.arm.read().x_m
        reason = (f"the arm did not reach {what} x = {goal:.4f} m within its deadline of {deadline_s:.1f} s "
                  f"(it is at x = {x:.4f} m); the arm was stopped")
        self.safe_stop(reason)
        raise BackendError(reason, field="arm")

    def _gain_limits(self) -> tuple[tuple[float, float], tuple[float, float]]:
        """The port's gains: kp in 0..kp_max, kd in 1e-3..kd_max (hardware/cell.yaml's limits)."""
        lim = self.hw.limits
        return (0.0, lim.kp_max), (1e-3, lim.kd_max)

    def _arm_velocity_limits(self) -> tuple[float, float]:
        """arm.max_speed, and never a speed the arm could not brake from before the workspace's end (at
        arm.max_acceleration, from the TCP's x now to the ends of the port's tcp_x)."""
        v_max = self.profile.arm.max_speed
        x = self._tcp_x
        a = self.profile.arm.max_acceleration
        lim = self.hw.limits
        v_hi = math.sqrt(2 * a * max(0.0, lim.tcp_x[1] - x))
        v_lo = -math.sqrt(2 * a * max(0.0, x - lim.tcp_x[0]))
        return max(-v_max, v_lo), min(v_max, v_hi)

    def _clip_time(self) -> float:
        return self._t

    def _send_internal(self, command: Command) -> Command:
        """Send a command inside the limits (``Backend.send`` clipped and logged it); after a safety stop, hold."""
        assert self.motors is not None
        if self.stopped is not None:
            return Command(0.0, self._last_cmd.setpoint, self._last_cmd.kp, self._last_cmd.kd)
        try:
            self.motors.set_gains(command.kp, command.kd)
            self.motors.set_setpoint(command.setpoint)  # also feeds the ODrives' watchdogs
        except BackendError as e:  # python-can's send errors: a cell fault, the safety stop's path
            self._trip(f"CAN failure: {e.reason}")
        try:
            # one command per period: it feeds the arm's watchdog too
            self.arm.command_speed_x(command.arm_velocity, self.profile.arm.max_acceleration)
        except BackendError as e:
            self._trip(f"arm failure: {e.reason}")
        self._last_cmd = command
        return command

    def send_hold(self) -> Command:
        """Hold the last setpoint with the arm still (pre-flight checks)."""
        c = self._last_cmd
        return self.send(Command(0.0, c.setpoint, c.kp, c.kd))

    def step(self) -> CellState:
        waits = time.perf_counter()
        try:
            dt = self.arm.wait_period(self._token)
            self._token = self.arm.start_period()
        except BackendError as e:
            self._trip(f"arm failure: {e.reason}")
        self.timing.began.append(self._began)
        self.timing.work.append(waits - self._began)
        self._began = time.perf_counter()
        self._t += CONTROL_PERIOD
        self._period += 1
        self.timing.periods.append(dt)
        if dt > self.hw.watchdog.deadline_factor * CONTROL_PERIOD:
            self.timing.missed += 1
        return self._read(check=True)

    # -- readings and the watchdog ---------------------------------------------------------------------------------
    @property
    def _tcp_x(self) -> float:
        return getattr(self, "_last_tcp_x", 0.0)

    def _read(self, check: bool) -> CellState:
        assert self.motors is not None
        self.motors.period = self._period
        try:
            self.motors.poll()
        except BackendError as e:
            self._trip(f"CAN failure: {e.reason}")
        try:
            arm = self.arm.read()
        except BackendError as e:
            self._trip(f"arm failure: {e.reason}")
        try:
            reading = self.sensor.poll()
        except BackendError as e:
            self._trip(f"IR sensor failure: {e.reason}")
        if reading is not None and not reading.stale:
            self._sensor_last_ok = self._period
        self._last_tcp_x = arm.x_m
        if check:
            self._watchdog(arm, reading)
        tel = [self.motors.telemetry[m.node_id] for m in self.hw.motors]
        pos = tuple(t.pos_rad if t.pos_rad is not None else self._last_cmd.setpoint[i] for i, t in enumerate(tel))
        vel = tuple(t.vel_rad_s or 0.0 for t in tel)
        tau = tuple(t.torque_nm or 0.0 for t in tel)
        prox = reading.distance_m if reading is not None and not reading.stale else None
        return CellState(self._t, arm.x_m, arm.v_mps, pos, vel, tau, prox)  # type: ignore[arg-type]

    def _watchdog(self, arm, reading) -> None:
        wd = self.hw.watchdog
        self._watch_motors()
        if self._period - self._sensor_last_ok >= wd.sensor_stale_periods:
            self._trip(f"the IR sensor sent nothing for {self._period - self._sensor_last_ok} periods")
        self._watch_arm(arm)
        if self.timing.missed > wd.max_missed_deadlines:
            self._trip(f"{self.timing.missed} missed control deadlines (limit {wd.max_missed_deadlines})")

    def _watch_motors(self) -> None:
        wd = self.hw.watchdog
        assert self.motors is not None
        for m in self.hw.motors:
            tel = self.motors.telemetry[m.node_id]
            last = tel.encoder_period if tel.encoder_period is not None else 0
            if self._period - last >= wd.encoder_timeout_periods:
                self._trip(f"no encoder frame from node {m.node_id} ({m.name}) for {self._period - last} periods")
            if tel.axis_error:
                self._trip(f"node {m.node_id} ({m.name}) reports axis error 0x{tel.axis_error:08X} "
                           f"({oc.ODriveError(tel.axis_error)!r})")
            if tel.axis_state is not None and tel.axis_state != oc.AxisState.CLOSED_LOOP_CONTROL \
                    and tel.heartbeat_period is not None and tel.heartbeat_period > 1:
                self._trip(f"node {m.node_id} ({m.name}) left closed-loop control (state {tel.axis_state})")

    def _watch_arm(self, state: ArmState | None = None) -> None:
        if not self.arm.healthy():
            why = getattr(self.arm, "health", None)
            self._trip("the arm reports a fault or lost its connection" + (f" ({why})" if why else ""))
        if state is None:
            return
        # a frozen controller keeps its socket open and ur_rtde keeps returning the last state: only the
        # controller's own clock (its timestamp, 2 ms per cycle) shows it
        last = getattr(self, "_arm_ts", None)
        if last is None or state.t > last[0]:
            self._arm_ts = (state.t, self._period)
        elif self._period - last[1] >= self.hw.watchdog.arm_stale_periods:
            self._trip(f"the arm controller's timestamp stayed at {state.t:.3f} s for {self._period - last[1]} "
                       "periods (a frozen controller or a stalled link)")

    def _trip(self, reason: str):
        """The watchdog's stop: a device stopped reporting or reports a fault (an encoder, a drive, the sensor, the
        arm, the loop's deadlines). Idling alone does not make that safe, because Set_Axis_State(IDLE) latches
        nothing: the next throw's reset would send CLOSED_LOOP_CONTROL and re-arm an axis whose encoder or drive has
        just failed. So the motors are also sent ODrive's Estop, which disarms the axis and latches
        ESTOP_REQUESTED: it refuses closed loop until Clear_Errors, which only :meth:`connect` sends
        (``configure``); :meth:`reset` refuses until then, naming the trip. An operator's Ctrl-C, a move past its
        deadline and a normal disconnect idle only (nothing failed that the next connect would not see)."""
        if self.stopped is None:
            self.stopped = (self._t, reason)
        self.estopped = reason
        self._halt(self.motors, f"safety stop ({reason})", estop=True)
        raise SafetyStop(reason, self._t)

    def safe_stop(self, reason: str) -> None:
        """Brake the arm at its limit and idle both motors, now (each tried whatever the other does; failures are
        logged)."""
        if self.stopped is None:
            self.stopped = (self._t, reason)
        self._halt(self.motors, f"safe stop ({reason})")

    def simulation(self) -> object | None:
        """The emulated cell's plant (None on a real cell)."""
        return None if self.world is None else self.world.plant

    def fidelity(self) -> str | None:
        """The emulated cell's plant fidelity (None on a real cell)."""
        return None if self.world is None else self.world.plant.settings.fidelity

    def object_in_flight(self) -> bool | None:
        if self.world is not None and self.stopped is None:
            return self.world.object_in_flight()
        return None
