"""The throw controller: the 500 Hz state machine of the paper's Sec. IV-A, one for every backend.

  APPROACH  arm at the approach speed, finger held at (α_i, δ_i) with the low gain, blade edge on the table.
            Contact with the object (a motor torque estimate departing from its running baseline, or the proximity
            sensor seeing the object) -> EXTEND.
  EXTEND    finger setpoint (α_s, δ_s), low gain: the blade is pushed under the object, which rides up to the wall.
            The proximity sensor seeing the object confirms the scoop -> CARRY.
  CARRY     the arm changes to the planned speed v_arm (acceleration-limited) so that the fingertip reaches the flick
            point at v_arm. The fingertip x is tracked every period as TCP x + forward kinematics of the measured motor
            angles; the moment it reaches the flick point -> FLICK.
  FLICK     setpoint (α_f, δ_f) with the high gain; the arm holds v_arm for the follow-through time -> DECEL.
  DECEL     the arm brakes at its acceleration limit -> DONE.

Failure exits: SCOOP_FAILED (no scoop confirmed by the end of the approach window) and DROPPED (the sensor loses the
object for longer than ``lost_after`` while carrying). Every period is logged.
"""

from __future__ import annotations

import gc
import math
from dataclasses import dataclass, field
from enum import Enum

from ..domain.kinematics import FiveBarKinematics
from ..domain.port import CONTROL_PERIOD, Backend, CellState, Command, SafetyStop, ThrowSetup
from ..domain.profile import Profile
from ..domain.setup import placed_setup, throw_setup
from ..support.provenance import code_version


class State(str, Enum):
    APPROACH = "approach"
    EXTEND = "extend"
    CARRY = "carry"
    FLICK = "flick"
    DECEL = "decel"
    SETTLE = "settle"
    DONE = "done"
    SCOOP_FAILED = "scoop_failed"
    DROPPED = "dropped"
    ABORTED = "aborted"


TERMINAL = {State.DONE, State.SCOOP_FAILED, State.DROPPED, State.ABORTED}


#: The carry's acceleration limits [m/s^2], measured in the plant (simulation/README.md, "The carry"): speeding up
#: presses the object against the wall, braking throws it forward off the blade (the wall is behind it).
CARRY_ACCEL = 4.0
CARRY_BRAKE = 2.0


@dataclass(frozen=True)
class ThrowParams:
    alpha_i: float
    alpha_f: float
    arm_speed: float  # v_arm at the flick [m/s]
    approach_speed: float | None = None  # the fingertip's speed into the object (the scoop) [m/s]; None: the
    # profile's arm.approach_speed
    contact_torque: float = 0.03  # torque departure that signals contact [N·m]
    lost_after: float = 0.06  # sensor silence that counts as a dropped object [s]
    approach_margin: float | None = None  # past the object's far edge by this without a scoop -> failure [m];
    # default: the blade's length (the object may still be riding up a long blade)
    carry_accel: float | None = None  # speeding up while carrying [m/s^2]; None: CARRY_ACCEL (measured, below)
    carry_brake: float | None = None  # braking while carrying [m/s^2]; None: CARRY_BRAKE (measured, below)
    settle_time: float = 0.06  # the arm holds v_arm this long before the flick, so the object settles on the blade
    extend_after: float = 0.005  # fingertip travel past where the motor torques showed the blade touching the
    # object that starts the extension [m]: extending at the first touch pushes the object along instead of scooping it


@dataclass
class LogRow:
    t: float
    state: str
    tcp_x: float
    tcp_v: float
    tip_x: float
    alpha: float
    delta: float
    cmd_arm_v: float
    cmd_alpha: float
    cmd_delta: float
    kp: float
    torque1: float
    torque2: float
    proximity: float | None


@dataclass
class ThrowLog:
    rows: list[LogRow] = field(default_factory=list)
    events: dict[str, float] = field(default_factory=dict)


class ThrowController:
    """Turns readings into commands, one call per control period. Knows the cell only through the port."""

    def __init__(self, profile: Profile, params: ThrowParams, setup: ThrowSetup, object_far_x: float):
        self.profile = profile
        self.p = params
        self.kin = FiveBarKinematics.from_finger(profile.finger)
        f = profile.finger
        self.alpha_s = self.kin.alpha_s(params.alpha_i, f.delta_i, f.delta_s)
        self.sp_i = self.kin.motors_from_config(params.alpha_i, f.delta_i)
        self.sp_s = self.kin.motors_from_config(self.alpha_s, f.delta_s)
        self.sp_f = self.kin.motors_from_config(params.alpha_f, f.delta_f)
        self.approach_speed = (params.approach_speed if params.approach_speed is not None
                               else profile.arm.approach_speed)
        self.state = State.APPROACH
        self.log = ThrowLog()
        self.object_far_x = object_far_x
        self._margin = (params.approach_margin if params.approach_margin is not None
                        else profile.finger.geometry.blade_length)
        self._baseline: list[float] | None = None
        self._touch_x: float | None = None  # fingertip x where the motor torques showed the blade touching the object
        self.touch_t: float | None = None  # when they did
        self._last_seen: float | None = None
        self._t_state = 0.0
        self._flick_t: float | None = None
        #: the arm's measured speed when the flick was commanded (below v_arm after a slow scoop left too little
        #: room to speed up)
        self.flick_arm_speed: float | None = None
        self._carry_v: float | None = None  # the carry's last speed command
        self._stopped_since: float | None = None
        self.abort_reason: str | None = None

    # -- helpers --------------------------------------------------------------------------------------------------
    def tip_x(self, s: CellState) -> float:
        """TCP x + the blade edge's x (:meth:`FiveBarKinematics.edge_x`: the float path of ``edge``, same bits,
        tests/test_rt24.py; it runs in every period of a real-time cell's 2 ms loop)."""
        return s.tcp_x + self.kin.edge_x(*s.motor_pos)

    def _arm_profile_to_flick(self, s: CellState, tip_x: float) -> float:
        """Speed command that brings the fingertip to the flick point (x = 0) at v_arm under the acceleration limit.

        The profile is a function of the previous *command*, not of the measured speed: commanding what was measured
        would let any tracking shortfall compound period after period (a 0.5 % slow arm then crawls to a stop)."""
        a_max = self.profile.arm.max_acceleration
        a = min(a_max, CARRY_BRAKE if self.p.carry_brake is None else self.p.carry_brake)
        a_up = min(a_max, CARRY_ACCEL if self.p.carry_accel is None else self.p.carry_accel)
        v_arm = self.p.arm_speed
        v_prev = self._carry_v if self._carry_v is not None else s.tcp_v
        if v_arm >= v_prev:
            # speed up within the carry's tolerance so that v_arm is reached (and held) before the flick point
            v = min(v_prev + a_up * CONTROL_PERIOD, v_arm)
        else:
            # brake at (at most) the carry's tolerance, as late as it still arrives at v_arm: the command never
            # steps down faster than a, so with too little room the arm arrives faster than v_arm rather than
            # throwing the object forward off the blade (the flick records the speed it had)
            # (the curve is planned at 0.8·a, so that the rate-limited command, which the arm follows a period late,
            # can keep up with it)
            v_brake = math.sqrt(v_arm * v_arm + 2 * 0.8 * a * max(0.0, -tip_x - v_arm * self.p.settle_time))
            v = max(v_arm, min(v_prev, max(v_brake, v_prev - a * CONTROL_PERIOD)))
        self._carry_v = v
        # a (near) zero flick speed: creep so that the fingertip still arrives at the flick point
        return max(v, 0.02) if -tip_x > 0.002 else v

    def abort(self, reason: str, t: float) -> None:
        """The backend stopped the cell: record why and when."""
        self.abort_reason = reason
        self._switch(State.ABORTED, t)

    def _switch(self, st: State, t: float) -> None:
        self.state = st
        self._t_state = t
        self.log.events[st.value] = t

    # -- the state machine ------------------------------------------------------------------------------------------
    def update(self, s: CellState) -> Command:
        g = self.profile.finger.gains
        arm = self.profile.arm
        tip = self.tip_x(s)
        seen = s.proximity is not None
        if seen:
            self._last_seen = s.t
        st = self.state
        if st == State.APPROACH:
            if self._baseline is None or s.t < 0.02:
                self._baseline = list(s.motor_torque) if self._baseline is None else [
                    0.9 * b + 0.1 * m for b, m in zip(self._baseline, s.motor_torque, strict=True)
                ]
            dev = max(abs(m - b) for m, b in zip(s.motor_torque, self._baseline, strict=True))
            # contact as the cell senses it: a motor torque estimate departing from its baseline (the blade struck
            # the object) marks where the blade touched it; the blade then slides extend_after further under the
            # object before the extension starts. The sensor seeing the object starts it at once. The object's
            # nominal place is not a trigger: on a real cell it is known only to a few mm.
            if self._touch_x is None and s.t >= 0.02 and dev > self.p.contact_torque:
                self._touch_x = tip
                self.touch_t = s.t
            slid = self._touch_x is not None and tip >= self._touch_x + self.p.extend_after
            if seen or slid:
                self._switch(State.EXTEND, s.t)
            elif tip > self.object_far_x + self._margin:
                self._switch(State.SCOOP_FAILED, s.t)
        elif st == State.EXTEND:
            if seen:
                self._switch(State.CARRY, s.t)
            elif tip > self.object_far_x + self._margin or tip >= 0.0:
                self._switch(State.SCOOP_FAILED, s.t)
        elif st == State.CARRY:
            if self._last_seen is None or s.t - self._last_seen > self.p.lost_after:
                self._switch(State.DROPPED, s.t)
            else:
                if self.p.arm_speed < 0.02 and tip >= -0.002 and abs(s.tcp_v) < 0.03:
                    self._stopped_since = s.t if self._stopped_since is None else self._stopped_since
                if tip >= 0.0 or (self._stopped_since is not None and s.t - self._stopped_since >= self.p.settle_time):
                    self._flick_t = s.t
                    self.flick_arm_speed = s.tcp_v
                    self._switch(State.FLICK, s.t)
        elif st == State.FLICK:
            assert self._flick_t is not None  # set when the state switched to FLICK
            if s.t - self._flick_t >= arm.follow_through:
                self._switch(State.DECEL, s.t)
        elif st == State.DECEL:
            if abs(s.tcp_v) < 1e-3:
                self._switch(State.DONE, s.t)

        st = self.state
        if st == State.APPROACH:
            cmd = Command(self.approach_speed, self.sp_i, g.p_low, g.d)
        elif st == State.EXTEND:
            cmd = Command(self.approach_speed, self.sp_s, g.p_low, g.d)
        elif st == State.CARRY:
            cmd = Command(self._arm_profile_to_flick(s, tip), self.sp_s, g.p_low, g.d)
        elif st == State.FLICK:
            cmd = Command(self.p.arm_speed, self.sp_f, g.p_high, g.d)
        elif st == State.DECEL:
            cmd = Command(0.0, self.sp_f, g.p_high, g.d)
        elif st in (State.SCOOP_FAILED, State.DROPPED):
            cmd = Command(0.0, self.sp_i if st == State.SCOOP_FAILED else self.sp_s, g.p_low, g.d)
        else:
            cmd = Command(0.0, self.sp_f, g.p_high, g.d)
        self._log(s, tip, cmd)
        return cmd

    def _log(self, s: CellState, tip: float, cmd: Command) -> None:
        # (α, δ) of the measured and the commanded motor angles, by the float path of config_from_motors (same
        # bits, tests/test_rt24.py; every period, see tip_x)
        a, d = self.kin.config_from_motor_floats(*s.motor_pos)
        ca, cd = self.kin.config_from_motor_floats(*cmd.setpoint)
        self.log.rows.append(LogRow(s.t, self.state.value, s.tcp_x, s.tcp_v, tip, a, d, cmd.arm_velocity, ca, cd,
                                    cmd.kp, s.motor_torque[0], s.motor_torque[1], s.proximity))


class PlacedFlickController(ThrowController):
    """The paper's calibration flick (Sec. III-A): the object was placed on the finger at (α_s, δ_s) against the wall;
    the arm stays still.

      SETTLE  hold (α_s, δ_s) with the low gain for ``settle_time`` so the placed object comes to rest; the proximity
              sensor must see it at the end (else DROPPED: it slid away from the wall) -> FLICK.
      FLICK   setpoint (α_f, δ_f) with the high gain, arm still, for the follow-through time -> DONE.
    """

    #: long enough for a placed object to come to rest on the finger (measured: simulation/README.md)
    SETTLE_TIME = 0.3

    def __init__(self, profile: Profile, params: ThrowParams, setup: ThrowSetup):
        super().__init__(profile, params, setup, object_far_x=0.0)
        self.state = State.SETTLE

    def update(self, s: CellState) -> Command:
        g = self.profile.finger.gains
        tip = self.tip_x(s)
        if s.proximity is not None:
            self._last_seen = s.t
        st = self.state
        if st == State.SETTLE and s.t >= self.SETTLE_TIME:
            if s.proximity is None:
                self._switch(State.DROPPED, s.t)
            else:
                self._flick_t = s.t
                self.flick_arm_speed = s.tcp_v
                self._switch(State.FLICK, s.t)
        elif st == State.FLICK and self._flick_t is not None and s.t - self._flick_t >= self.profile.arm.follow_through:
            self._switch(State.DONE, s.t)
        st = self.state
        if st in (State.SETTLE, State.DROPPED):
            cmd = Command(0.0, self.sp_s, g.p_low, g.d)
        else:
            cmd = Command(0.0, self.sp_f, g.p_high, g.d)
        self._log(s, tip, cmd)
        return cmd


def run_placed_flick(backend: Backend, profile: Profile, object_name: str, params: ThrowParams, seed: int = 0,
                     t_max: float = 4.0, on_step=None) -> tuple[ThrowController, CellState]:
    """One placed calibration flick on ``backend`` (arm still); stepping goes on while the object is in flight."""
    setup = placed_setup(profile, object_name, params.alpha_i, seed)
    ctl = PlacedFlickController(profile, params, setup)
    s = drive(backend, setup, ctl, lambda: ctl.state in TERMINAL and backend.object_in_flight() is not True,
              t_max=t_max, on_step=on_step)
    return ctl, s


def run_throw(backend: Backend, profile: Profile, object_name: str, params: ThrowParams, seed: int = 0,
              t_max: float = 4.0, on_step=None) -> tuple[ThrowController, CellState]:
    """Drive one throw to its end on ``backend``; keep stepping while the backend reports the object in flight."""
    setup, far_x = throw_setup(profile, object_name, params.alpha_i, seed, approach_speed=params.approach_speed)
    # everything slow happens before the backend starts its clock at reset: the controller's set-up, a collection
    ctl = ThrowController(profile, params, setup, far_x)
    s = drive(backend, setup, ctl, lambda: ctl.state in TERMINAL and backend.object_in_flight() is not True,
              t_max=t_max, on_step=on_step)
    return ctl, s


def drive(backend: Backend, setup: ThrowSetup, ctl, finished, *, t_max: float, on_step=None) -> CellState:
    """The 500 Hz loop shared by every procedure: reset the backend, then read -> ``ctl.update`` -> send -> step
    until ``finished()`` or ``t_max``. A backend's SafetyStop becomes ``ctl.abort``; Ctrl-C stops the cell safely
    and propagates. Real-time backends run with Python's garbage collector paused (its pauses miss deadlines)."""
    if backend.realtime:
        # the trial's record names the code that ran (provenance.code_version, cached per process), and its first
        # call forks `git describe`: from here, before the throw, not from the record after it, when the calling
        # thread is the real-time loop's, whose SCHED_FIFO priority and CPU the child inherits (about 85 ms at
        # priority 80 on the control CPU after the first emulated throw, traced: /work/notes/s10/rt22-report.md)
        code_version()
    paused_gc = backend.realtime and gc.isenabled()
    if paused_gc:
        gc.collect()
        # and what survives into the permanent generation: a full collection of this process's heap held the GIL
        # 27-46 ms (the emulated cell's host, 52,000 objects), between two throws, while a real-time arm's I/O
        # thread had to feed the controller's 8 ms watchdog (it stopped the program); once frozen, the next
        # throw's collect and any automatic one between throws traverse only what was allocated since (0.06 ms)
        gc.freeze()
        gc.disable()
    try:
        s = backend.reset(setup)
    except BaseException:
        if paused_gc:
            gc.enable()
        raise
    try:
        while s.t < t_max:
            cmd = ctl.update(s)
            backend.send(cmd)
            if finished():
                break
            s = backend.step()
            if on_step is not None:
                on_step(backend, s)
    except SafetyStop as stop:
        ctl.abort(stop.reason, stop.t if stop.t is not None else s.t)
    except KeyboardInterrupt:
        backend.safe_stop("interrupted (Ctrl-C)")
        raise
    finally:
        if paused_gc:
            gc.enable()
    return s
