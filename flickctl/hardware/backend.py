"""The hardware backend: the same port as the simulator, over the cell's real drivers.

- finger: two ODrive axes on CAN (:mod:`flickctl.hardware.odrive`), a PD setpoint and gains every period;
- arm: any :class:`flickctl.hardware.arm.Arm` (UR over RTDE on the lab cell), a horizontal speed every period;
- IR sensor: the serial frame stream of :mod:`flickctl.hardware.ir_sensor`.

The port enforces the limits of ``hardware/cell.yaml`` and of the profile: a command outside them is clipped and
logged, never sent, and :meth:`HardwareBackend.send` returns what was really sent. A watchdog (encoder silence, a
heartbeat error or wrong axis state, a stale sensor, an arm failure, too many missed deadlines) stops the arm and
idles the motors in the period it trips and raises :class:`~flickctl.backend.SafetyStop`. The fingertip is tracked
every period from the measured TCP position and the five-bar forward kinematics of the measured motor angles (the
controller does that on the returned :class:`~flickctl.backend.CellState`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..backend import CONTROL_PERIOD, Backend, CellState, Command, SafetyStop, ThrowSetup
from ..errors import BackendError
from ..kinematics import FiveBarKinematics
from ..profile import Profile
from . import odrive_can as oc
from .config import HardwareConfig
from .odrive import FingerMotors


@dataclass
class LoopTiming:
    periods: list[float] = field(default_factory=list)
    missed: int = 0

    def summary(self) -> dict:
        if not self.periods:
            return {"periods": 0, "p50_ms": None, "p99_ms": None, "max_ms": None, "missed": self.missed}
        a = np.asarray(self.periods) * 1e3
        return {"periods": len(a), "p50_ms": float(np.percentile(a, 50)), "p99_ms": float(np.percentile(a, 99)),
                "max_ms": float(a.max()), "missed": self.missed}


@dataclass(frozen=True)
class ClipEvent:
    t: float
    what: str
    requested: float
    sent: float


class HardwareBackend(Backend):
    name = "hardware"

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
        self.clips: list[ClipEvent] = []
        self.timing = LoopTiming()
        self.stopped: tuple[float, str] | None = None
        self.flight = world.flight if world is not None else None
        self.owns_world = False  # the emulator's devices are closed with the backend
        self.realtime = world is None or bool(getattr(world, "realtime", False))

    # -- connection ------------------------------------------------------------------------------------------------
    @property
    def connected(self) -> bool:
        return self.bus is not None

    def connect(self) -> None:
        if self.bus is not None:
            return
        try:
            self.bus = self._bus_factory()
        except ImportError:
            raise BackendError("the hardware extra is not installed: pip install 'flickctl[hardware]' (python-can)",
                               field="--backend") from None
        except Exception as e:  # python-can raises CanError/OSError subclasses for a dead or missing bus
            raise BackendError(f"cannot open CAN bus {self.hw.can.interface}:{self.hw.can.channel}: {e}",
                               field="can") from None
        self.motors = FingerMotors(self.bus, self.hw)
        self.arm.connect()
        self.sensor.open()
        self.motors.configure()

    def disconnect(self) -> None:
        if self.bus is None:
            return
        try:
            if self.motors is not None:
                self.motors.idle()
            self.arm.stop(self.profile.arm.max_acceleration)
        except Exception:  # noqa: BLE001 - disconnecting must not fail because a device already went away
            pass
        finally:
            closers = [self.sensor.close, self.arm.disconnect, self.bus.shutdown]
            if self.owns_world and self.world is not None:
                closers.append(self.world.close)
            for closer in closers:
                try:
                    closer()
                except Exception:  # noqa: BLE001
                    pass
            self.bus = None
            self.motors = None

    # -- the port ----------------------------------------------------------------------------------------------------
    def reset(self, setup: ThrowSetup) -> CellState:
        if self.bus is None:
            self.connect()
        assert self.motors is not None
        self.clips = []
        self.timing = LoopTiming()
        self.stopped = None
        self._t = 0.0
        self._period = 0
        self._missed = 0
        if self.world is not None:
            self.world.reset(setup)
            self.flight = self.world.flight
        else:
            self._move_to_start(setup)
        g = self.profile.finger.gains
        self.motors.set_gains(g.p_low, g.d)
        self.motors.set_setpoint(setup.start_motor_pos)
        self.motors.enable()
        self._last_cmd = Command(setup.tcp_v0, setup.start_motor_pos, g.p_low, g.d)
        self._token = self.arm.start_period()
        self.motors.period = 0
        self._sensor_last_ok = 0
        return self._read(check=False)

    def _move_to_start(self, setup: ThrowSetup) -> None:
        """A real cell: bring the TCP to the run-up point at walking pace, then run up to the approach speed so that
        the throw starts at ``tcp_x0`` moving at ``tcp_v0`` (the simulator starts there directly)."""
        a = self.profile.arm.max_acceleration
        run_up = setup.tcp_v0**2 / (2 * a)
        target = setup.tcp_x0 - run_up
        lo, hi = self.hw.limits.tcp_x
        if not lo <= target <= hi:
            raise BackendError(f"the throw's run-up point x = {target:.3f} m lies outside the TCP workspace "
                               f"{lo:.3f}..{hi:.3f} m", field="limits.tcp_x")
        for _ in range(int(30 / CONTROL_PERIOD)):  # at most 30 s
            tok = self.arm.start_period()
            x = self.arm.read().x_m
            err = target - x
            if abs(err) < 5e-4:
                break
            self.arm.command_speed_x(max(-0.1, min(0.1, 2.0 * err)), 0.5)
            self.arm.wait_period(tok)
        self.arm.stop(a)
        while self.arm.read().x_m < setup.tcp_x0:
            tok = self.arm.start_period()
            self.arm.command_speed_x(setup.tcp_v0, a)
            self.arm.wait_period(tok)

    def send(self, command: Command) -> Command:
        """Clip to the limits, log every clip, send, and return what was sent."""
        assert self.motors is not None
        f = self.profile.finger
        lim = self.hw.limits
        alpha, delta = (float(v) for v in self.kin.config_from_motors(*command.setpoint))
        alpha_c = min(max(alpha, f.alpha_limits[0]), f.alpha_limits[1])
        delta_c = min(max(delta, f.delta_limits[0]), f.delta_limits[1])
        self._clip("alpha", alpha, alpha_c)
        self._clip("delta", delta, delta_c)
        sp = tuple(float(v) for v in self.kin.motors_from_config(alpha_c, delta_c))
        kp = min(max(command.kp, 0.0), lim.kp_max)
        kd = min(max(command.kd, 1e-3), lim.kd_max)
        self._clip("kp", command.kp, kp)
        self._clip("kd", command.kd, kd)
        v = min(max(command.arm_velocity, -self.profile.arm.max_speed), self.profile.arm.max_speed)
        # workspace: never command a speed the arm could not brake from before the workspace's end
        x = self._tcp_x
        a = self.profile.arm.max_acceleration
        v_hi = math.sqrt(2 * a * max(0.0, lim.tcp_x[1] - x))
        v_lo = -math.sqrt(2 * a * max(0.0, x - lim.tcp_x[0]))
        v_c = min(max(v, v_lo), v_hi)
        self._clip("arm_velocity", command.arm_velocity, v_c)
        if self.stopped is not None:
            return Command(0.0, self._last_cmd.setpoint, self._last_cmd.kp, self._last_cmd.kd)
        self.motors.set_gains(kp, kd)
        self.motors.set_setpoint(sp)  # type: ignore[arg-type]
        try:
            self.arm.command_speed_x(v_c, a)
            self.arm.kick_watchdog()
        except BackendError as e:
            self._trip(f"arm failure: {e.reason}")
        sent = Command(v_c, sp, kp, kd)  # type: ignore[arg-type]
        self._last_cmd = sent
        return sent

    def send_hold(self) -> Command:
        """Hold the last setpoint with the arm still (pre-flight checks)."""
        c = self._last_cmd
        return self.send(Command(0.0, c.setpoint, c.kp, c.kd))

    def _clip(self, what: str, requested: float, sent: float) -> None:
        if abs(requested - sent) > 1e-12:
            self.clips.append(ClipEvent(self._t, what, requested, sent))

    def step(self) -> CellState:
        try:
            dt = self.arm.wait_period(self._token)
            self._token = self.arm.start_period()
        except BackendError as e:
            self._trip(f"arm failure: {e.reason}")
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
        if self._period - self._sensor_last_ok >= wd.sensor_stale_periods:
            self._trip(f"the IR sensor sent nothing for {self._period - self._sensor_last_ok} periods")
        if not self.arm.healthy():
            self._trip("the arm reports a fault or lost its connection")
        if self.timing.missed > wd.max_missed_deadlines:
            self._trip(f"{self.timing.missed} missed control deadlines (limit {wd.max_missed_deadlines})")

    def _trip(self, reason: str):
        self.safe_stop(reason)
        raise SafetyStop(reason, self._t)

    def safe_stop(self, reason: str) -> None:
        """Brake the arm at its limit and idle both motors, now."""
        if self.stopped is None:
            self.stopped = (self._t, reason)
        try:
            self.arm.stop(self.profile.arm.max_acceleration)
        except Exception:  # noqa: BLE001 - the motors must still go idle
            pass
        if self.motors is not None:
            self.motors.idle()

    def object_in_flight(self) -> bool | None:
        if self.world is not None and self.stopped is None:
            return self.world.object_in_flight()
        return None
