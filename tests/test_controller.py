"""The throw controller's state machine against a scripted backend (no physics): the paper's Sec. IV-A sequence."""

from __future__ import annotations

import math

import pytest

from flickctl.domain.kinematics import FiveBarKinematics
from flickctl.domain.port import CONTROL_PERIOD, Backend, CellState, Command, ThrowSetup
from flickctl.domain.profile import load_profile
from flickctl.services.controller import State, ThrowController, ThrowParams, run_throw, throw_setup


@pytest.fixture(scope="module")
def profile():
    return load_profile("profiles/lab.yaml").profile


class ScriptedCell(Backend):
    """An ideal cell: the arm follows its command under the acceleration limit, the finger reaches its setpoint at
    once, and the object is 'seen' by the sensor between two fingertip positions (or never)."""

    name = "scripted"

    def __init__(self, profile, seen_from: float | None, seen_until: float = math.inf, contact_at: float | None = None,
                 tracking: float = 1.0):
        self.profile = profile
        self.tracking = tracking  # the arm reaches this share of its speed command (a slow drive's tracking error)
        self.kin = FiveBarKinematics.from_finger(profile.finger)
        self.seen_from, self.seen_until, self.contact_at = seen_from, seen_until, contact_at
        self._connected = False
        self.sent: list[Command] = []

    @property
    def connected(self):
        return self._connected

    def connect(self):
        self._connected = True

    def disconnect(self):
        self._connected = False

    def reset(self, setup: ThrowSetup) -> CellState:
        self.t, self.x, self.v = 0.0, setup.tcp_x0, 0.0
        self.th = setup.start_motor_pos
        self.cmd = Command(0.0, self.th, 0.0, 0.0)
        return self._read()

    def _send_internal(self, command: Command) -> Command:  # the port's template clipped it (Backend.send)
        self.cmd = command
        self.sent.append(command)
        return command

    def _tip(self):
        return self.x + float(self.kin.edge(*self.th)[0])

    def _read(self) -> CellState:
        tip = self._tip()
        seen = self.seen_from is not None and self.seen_from <= tip <= self.seen_until
        torque = 0.1 if (self.contact_at is not None and tip >= self.contact_at) else 0.0
        return CellState(self.t, self.x, self.v, self.th, (0.0, 0.0), (torque, torque), 0.008 if seen else None)

    def step(self) -> CellState:
        a = self.profile.arm.max_acceleration * CONTROL_PERIOD
        self.v += max(-a, min(a, self.tracking * self.cmd.arm_velocity - self.v))
        self.x += self.v * CONTROL_PERIOD
        self.th = self.cmd.setpoint
        self.t += CONTROL_PERIOD
        return self._read()


def test_full_sequence_flicks_at_the_flick_point_and_follows_through(profile):
    near = -profile.arm.object_offset
    cell = ScriptedCell(profile, seen_from=near + 0.02, contact_at=near)
    params = ThrowParams(math.radians(30), math.radians(0), arm_speed=0.5)
    with cell:
        ctl, s = run_throw(cell, profile, "disc24", params)
    ev = ctl.log.events
    assert list(ev) == ["extend", "carry", "flick", "decel", "done"]
    flick_row = next(r for r in ctl.log.rows if r.state == "flick")
    assert 0.0 <= flick_row.tip_x < 0.5 * CONTROL_PERIOD * 2 + 1e-3  # within one period's travel of the flick point
    assert abs(flick_row.tcp_v - 0.5) < 0.02  # arrives at v_arm
    assert ev["decel"] - ev["flick"] == pytest.approx(profile.arm.follow_through, abs=CONTROL_PERIOD * 1.01)
    # the flick used the high gain and the final configuration
    f = next(c for c in cell.sent if c.kp == profile.finger.gains.p_high)
    assert f.setpoint == pytest.approx(ctl.sp_f)


def test_zero_arm_speed_still_reaches_the_flick_point(profile):
    near = -profile.arm.object_offset
    cell = ScriptedCell(profile, seen_from=near + 0.02, contact_at=near)
    with cell:
        ctl, _ = run_throw(cell, profile, "disc24", ThrowParams(math.radians(30), 0.0, arm_speed=0.0))
    flick_row = next(r for r in ctl.log.rows if r.state == "flick")
    assert abs(flick_row.tip_x) < 0.003 and abs(flick_row.tcp_v) < 0.03


@pytest.mark.parametrize("tracking", [0.99, 1.01])
def test_a_tracking_error_does_not_compound_in_the_carry(profile, tracking):
    """The carry's speed profile follows its own last command: an arm 1 % slow (or fast) still arrives at the flick
    point in time (commanding the measured speed let the shortfall compound until the arm crawled)."""
    near = -profile.arm.object_offset
    cell = ScriptedCell(profile, seen_from=near + 0.02, contact_at=near, tracking=tracking)
    with cell:
        ctl, _ = run_throw(cell, profile, "disc24", ThrowParams(math.radians(30), 0.0, arm_speed=0.0))
    assert "flick" in ctl.log.events and ctl.log.events["flick"] - ctl.log.events["carry"] < 1.5


def test_no_scoop_is_a_scoop_failure(profile):
    cell = ScriptedCell(profile, seen_from=None, contact_at=-profile.arm.object_offset)
    with cell:
        ctl, _ = run_throw(cell, profile, "disc24", ThrowParams(math.radians(30), 0.0, 0.5))
    assert ctl.state == State.SCOOP_FAILED
    assert "flick" not in ctl.log.events


def test_losing_the_object_while_carrying_is_a_drop(profile):
    near = -profile.arm.object_offset
    cell = ScriptedCell(profile, seen_from=near + 0.02, seen_until=near + 0.04, contact_at=near)
    with cell:
        ctl, _ = run_throw(cell, profile, "disc24", ThrowParams(math.radians(30), 0.0, 0.5))
    assert ctl.state == State.DROPPED


def test_setup_puts_the_blade_edge_on_the_table_behind_the_object(profile):
    setup, far = throw_setup(profile, "disc24", math.radians(25))
    kin = FiveBarKinematics.from_finger(profile.finger)
    ex, ez = kin.edge(*setup.start_motor_pos)
    assert setup.tcp_height + float(ez) == pytest.approx(0.0, abs=1e-12)
    assert setup.tcp_x0 + float(ex) == pytest.approx(-profile.arm.object_offset - profile.arm.start_gap)
    assert far == pytest.approx(-profile.arm.object_offset + profile.object("disc24").diameter)
    ctl = ThrowController(profile, ThrowParams(math.radians(25), 0.0, 0.0), setup, far)
    assert math.radians(25) < ctl.alpha_s < math.radians(40)


def test_the_extension_starts_after_the_blade_slid_under_the_touched_object(profile):
    """A torque departure marks where the blade touched the object; the extension waits until the blade is
    ``extend_after`` further under it (extending at the first touch pushed the object along instead)."""
    near = -profile.arm.object_offset
    touch = near - 0.02  # the object lies 2 cm nearer than its known place: the torques find it first
    cell = ScriptedCell(profile, seen_from=near + 0.02, contact_at=touch)
    params = ThrowParams(math.radians(30), 0.0, 0.5)
    with cell:
        ctl, _ = run_throw(cell, profile, "disc24", params)
    rows = ctl.log.rows
    first = next(i for i, r in enumerate(rows) if r.state == "extend")
    travel = profile.arm.approach_speed * CONTROL_PERIOD
    assert touch + params.extend_after <= rows[first].tip_x <= touch + params.extend_after + 2 * travel
    assert rows[first - 1].tip_x >= touch  # the approach went on past the touch
