"""URArm over the real ur_rtde library against the fake UR controller (in lockstep: one controller cycle per period,
so the figures are exact whatever the machine's load), and over a recording fake of ur_rtde's control interface."""

from __future__ import annotations

import dataclasses
import math
import sys

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flickctl.errors import BackendError, FlickctlError
from flickctl.hardware.arm import Arm, ArmState, URArm
from flickctl.hardware.emulated.ur_link import URLink

F = 500.0
DT = 1.0 / F
AXIS_30 = (math.cos(math.radians(30)), math.sin(math.radians(30)), 0.0)
ORIGIN = (0.4, -0.2, 0.3)


@pytest.fixture
def links():
    made: list[tuple[URArm, URLink]] = []
    yield made
    for arm, link in made:
        try:
            arm.disconnect()
        except BackendError:
            pass
        link.close()


@pytest.fixture
def make(links):
    def make(prepare: bool = True, **kw) -> tuple[URArm, URLink]:
        link = URLink(axis=kw.get("x_axis", (1.0, 0.0, 0.0)), origin=kw.get("x_origin", (0, 0, 0)))
        arm = URArm("10.0.0.2", F, control_factory=link.control_factory, receive_factory=link.receive_factory,
                    io_thread=False, **kw)
        links.append((arm, link))
        arm.connect()
        if prepare:
            arm.prepare()  # the RTDE watchdog is armed per throw (issue 19)
        return arm, link

    return make


def run(arm: URArm, link: URLink, n: int, v: float | None = None, a: float = 5.0) -> None:
    """n control periods, commanding v (or only kicking the watchdog), each followed by one controller cycle."""
    for _ in range(n):
        tok = arm.start_period()
        if v is None:
            arm.kick_watchdog()
        else:
            arm.command_speed_x(v, a)
        arm.wait_period(tok)
        link.cycle_begin()
        link.cycle_end()


def test_urarm_is_an_arm_and_state_is_frozen(make):
    arm, _ = make()
    assert isinstance(arm, Arm) and arm.connected and arm.healthy()
    st_ = arm.read()
    assert isinstance(st_, ArmState)
    with pytest.raises(dataclasses.FrozenInstanceError):
        st_.x_m = 1.0


def test_speed_command_ramps_at_the_acceleration_limit_then_cruises(make):
    arm, link = make()
    a, v = 5.0, 1.5  # 0.3 s to reach 1.5 m/s
    t0 = arm.read().t
    run(arm, link, 50, v, a)  # 0.1 s: 50 controller cycles
    st1 = arm.read()
    assert st1.t - t0 == pytest.approx(0.1)
    assert st1.v_mps == pytest.approx(a * 0.1, rel=1e-9)
    assert st1.x_m == pytest.approx(0.5 * a * 0.1**2, rel=1e-9)
    run(arm, link, 200, v, a)  # to 0.5 s: 0.3 s ramp + 0.2 s cruise
    st2 = arm.read()
    assert st2.v_mps == pytest.approx(v)
    assert st2.x_m == pytest.approx(0.5 * a * 0.3**2 + v * 0.2, rel=1e-9)
    assert link.commands_missing == 0
    assert link.fake.speed_targets[-1][1] == pytest.approx(v)  # every period's speedL was read by its cycle


def test_read_projects_onto_a_rotated_axis(make):
    arm, link = make(x_axis=AXIS_30, x_origin=ORIGIN)
    run(arm, link, 100, 1.0, 10.0)
    pose, speed = link._receive.getActualTCPPose(), link._receive.getActualTCPSpeed()
    # the base-frame motion really is along the 30 degree axis, off the origin
    assert pose[1] - ORIGIN[1] == pytest.approx((pose[0] - ORIGIN[0]) * math.tan(math.radians(30)))
    assert speed[0] == pytest.approx(math.cos(math.radians(30))) and speed[1] == pytest.approx(0.5)
    state = arm.read()
    assert state.v_mps == pytest.approx(1.0)
    assert state.x_m == pytest.approx(math.dist(pose[:3], ORIGIN))
    assert state.x_m == pytest.approx(0.5 * 10.0 * 0.1**2 + 1.0 * 0.1)


def test_read_projection_of_an_arbitrary_base_pose():
    class Recv:
        def getActualTCPPose(self):  # noqa: N802
            return [1.0, 2.0, 0.5, 0.1, 0.2, 0.3]

        def getActualTCPSpeed(self):  # noqa: N802
            return [0.2, -0.4, 9.0, 1.0, 1.0, 1.0]

        def getTimestamp(self):  # noqa: N802
            return 12.5

    arm = URArm("h", x_axis=(2.0, 0.0, 0.0), x_origin=(0.5, 0, 0),
                control_factory=lambda h, f: RecordingControl(), receive_factory=lambda h, f: Recv())
    arm.connect()
    assert arm.read() == ArmState(x_m=0.5, v_mps=0.2, t=12.5)  # axis normalised to (1, 0, 0)
    arm2 = URArm("h", x_axis=AXIS_30, control_factory=lambda h, f: RecordingControl(),
                 receive_factory=lambda h, f: Recv())
    arm2.connect()
    c, sn = AXIS_30[0], AXIS_30[1]
    assert arm2.read().x_m == pytest.approx(1.0 * c + 2.0 * sn)
    assert arm2.read().v_mps == pytest.approx(0.2 * c - 0.4 * sn)


def test_an_inline_stop_is_ur_rtdes_blocking_speedStop_to_rest_at_the_deceleration(make):
    # no watchdog: ur_rtde sends nothing while speedStop blocks, so an armed watchdog (20 ms here) would stop the
    # program in the middle of the stop (why the cell's driver stops with speedL(0) from its I/O thread instead)
    arm, link = make(prepare=False)
    run(arm, link, 250, 1.5, 10.0)  # at 1.5 m/s after 0.15 s
    assert arm.read().v_mps == pytest.approx(1.5)
    x_before = arm.read().x_m
    arm.stop(20.0)  # the script's stopl(20): ur_rtde returns at rest, 75 ms and 56.25 mm later
    st_ = arm.read()
    assert st_.v_mps == 0.0
    # the controller integrates per 2 ms cycle: the last cycle's partial step is off by at most a*dt^2. The call runs
    # with the controller cycling on its own clock (ur_link's free run, as a cell does while speedStop blocks), so
    # the script may read the stop one cycle late, the arm still at 1.5 m/s for it: 0 or 1 whole cycles at 1.5 m/s
    # (seen once in a CI run under load: 59.26 mm = 56.25 + 3.0 + 0.01)
    d = st_.x_m - x_before - 1.5**2 / (2 * 20.0)
    late = round(d / (1.5 * DT))
    assert late in (0, 1) and d - late * 1.5 * DT == pytest.approx(0.0, abs=20.0 * DT**2), d
    assert not link.watchdog_tripped and arm.healthy()


def test_no_watchdog_until_prepare(links):
    link = URLink()
    arm = URArm("10.0.0.2", F, control_factory=link.control_factory, receive_factory=link.receive_factory,
                io_thread=False)
    links.append((arm, link))
    arm.connect()
    with link._free_running():  # 0.2 s of controller time, no command: no watchdog is armed yet
        t0 = link.fake.time_s
        while link.fake.time_s - t0 < 0.2:
            pass
    assert not link.watchdog_tripped and arm.healthy()
    assert link.fake.watchdog_frequency is None
    arm.prepare()
    assert link.fake.watchdog_frequency == pytest.approx(F / 10)  # the default: ten missed periods


def test_the_watchdog_stops_the_program_in_controller_time(make):
    arm, link = make()  # watchdog at frequency / 10 = 50 Hz: 20 ms
    run(arm, link, 20, 0.3, 10.0)
    for _ in range(10):  # 20 ms of controller time with no command: not yet
        link.cycle_begin()
        link.cycle_end()
    assert not link.watchdog_tripped
    link.cycle_begin()
    link.cycle_end()
    assert link.watchdog_tripped and not arm.healthy()
    assert "control script is not running" in arm.health


def test_exceptions_from_ur_rtde_become_backend_errors(make):
    arm, link = make()
    link.refuse("speedL", "RTDE control script is not running!")
    with pytest.raises(BackendError, match=r"speedL failed: RuntimeError: RTDE control script is not running!"):
        arm.command_speed_x(0.1, 1.0)

    def refuse(host, frequency, *a, **k):
        raise RuntimeError("Connection refused")

    bad = URArm("10.0.0.9", control_factory=refuse, receive_factory=refuse)
    with pytest.raises(BackendError, match="RTDEControlInterface failed: RuntimeError: Connection refused"):
        bad.connect()
    assert not bad.connected
    assert isinstance(BackendError("x"), FlickctlError)


def test_missing_ur_rtde_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "rtde_control", None)  # `import rtde_control` raises ImportError
    monkeypatch.setitem(sys.modules, "rtde_receive", None)
    arm = URArm("10.0.0.2")
    with pytest.raises(BackendError) as exc:
        arm.connect()
    assert exc.value.field == "--backend"
    assert "flickctl[hardware]" in exc.value.reason and "ur-rtde" in exc.value.reason
    assert not arm.connected and not arm.healthy()
    arm.disconnect()  # nothing to release


def test_commands_need_a_connection_and_disconnect_is_idempotent():
    rec = RecordingControl()
    arm = URArm("h", control_factory=lambda h, f: rec, receive_factory=lambda h, f: rec)
    with pytest.raises(BackendError, match="not connected"):
        arm.command_speed_x(0.1, 1.0)
    with arm:
        assert arm.connected
    assert not arm.connected
    arm.disconnect()
    with pytest.raises(BackendError, match="speedL"):
        arm.command_speed_x(0.1, 1.0)


def test_out_of_range_commands_are_refused_before_reaching_the_robot():
    rec = RecordingControl()
    arm = URArm("h", control_factory=lambda h, f: rec, receive_factory=lambda h, f: rec)
    arm.connect()
    for v, a in [(3.5, 1.0), (math.nan, 1.0), (0.1, 0.0), (0.1, -1.0), (0.1, 200.0)]:
        with pytest.raises(BackendError, match="speedL"):
            arm.command_speed_x(v, a)
    assert [c for c in rec.calls if c[0] == "speedL"] == []
    with pytest.raises(BackendError, match="speedStop"):
        arm.stop(0.0)
    with pytest.raises(BackendError, match="x_axis"):
        URArm("h", x_axis=(0, 0, 0))


class RecordingControl:
    """Records every call; answers like ur_rtde does on success."""

    def __init__(self, *args):
        self.calls: list[tuple] = []

    def __getattr__(self, name):
        def method(*args):
            self.calls.append((name, *args))
            return None if name in ("waitPeriod", "disconnect", "stopScript") else True

        return method


axes = st.tuples(*[st.floats(-1, 1, allow_nan=False)] * 3).filter(lambda v: math.hypot(*v) > 1e-3)


@settings(max_examples=150, deadline=None)
@given(v=st.floats(-3.0, 3.0, allow_nan=False), a=st.floats(1e-3, 150.0, allow_nan=False), axis=axes,
       freq=st.sampled_from([125.0, 500.0]))
def test_command_speed_x_sends_exactly_one_speedL_along_the_axis(v, a, axis, freq):
    rec = RecordingControl()
    arm = URArm("h", freq, x_axis=axis, control_factory=lambda h, f: rec, receive_factory=lambda h, f: rec)
    arm.connect()
    assert rec.calls == []  # no watchdog at connect: it is armed per throw
    arm.prepare()
    assert [c for c in rec.calls if c[0] == "setWatchdog"] == [("setWatchdog", freq / 10)]
    rec.calls.clear()
    arm.command_speed_x(v, a)
    motion = rec.calls
    assert len(motion) == 1  # one speedL and no kick: a kick would write NO_CMD over it (issue 19)
    name, xd, acc, t = motion[0]
    assert name == "speedL" and acc == a and t == pytest.approx(1.0 / freq)
    assert len(xd) == 6 and xd[3:] == [0.0, 0.0, 0.0]
    assert math.hypot(*xd[:3]) == pytest.approx(abs(v), rel=1e-9, abs=1e-12)
    n = math.hypot(*axis)
    unit = [c / n for c in axis]
    # parallel to the axis, with v's sign
    assert sum(x * u for x, u in zip(xd[:3], unit, strict=True)) == pytest.approx(v, rel=1e-9, abs=1e-12)
