"""The hardware path end to end against the emulated cell: the real drivers, encoders and safety logic."""

from __future__ import annotations

import math

import can  # noqa: F401 - python-can, a test dependency (the emulated CAN bus): missing, this module errors
import pybullet  # noqa: F401 - a core dependency: without it this module errors, it never skips
import pytest
import serial  # noqa: F401 - pyserial, a test dependency (the emulated IR sensor): missing, this module errors

from flickctl.domain.port import CONTROL_PERIOD
from flickctl.hardware import odrive_can as oc
from flickctl.hardware.emulated.emulator import EmulatedCell, Fault
from flickctl.services.controller import ThrowParams
from flickctl.services.throwing import throw_once
from flickctl.sim.noise import NoiseModel
from flickctl.sim.plant import BulletPlant

PARAMS = ThrowParams(math.radians(25), math.radians(-10), 0.85)


def settle_arm(backend, cell) -> None:
    """The arm's controller reads what the host sent last: the I/O thread's call returns, one controller cycle."""
    backend.arm._io.wait_idle(1.0)
    cell.rtde.cycle_begin()
    cell.rtde.cycle_end()


def emulated_throw(lp, hw, faults=(), seed=0, params=PARAMS):
    cell = EmulatedCell(lp.profile, hw, noise=NoiseModel.default(), faults=tuple(faults))
    backend = cell.make_backend()
    try:
        with backend:
            result = throw_once(backend, lp, "disc24", params, seed)
            cell._drain_commands()  # let the emulated devices take what the host sent last
            if cell.rtde.link_up:
                settle_arm(backend, cell)
                cell.arm_after = {"target_speed": cell.rtde.target_speed_mps,
                                  "last_target": cell.rtde.fake.speed_targets[-1][1]}
            else:  # the cable is cut: only the controller's own clock goes on, 5 cycles
                fake = cell.rtde.fake
                for _ in range(5):
                    fake.cycle_begin()
                    fake.cycle_end()
                cell.arm_after = {"watchdog_tripped": fake.watchdog_tripped, "running": fake.program_running}
            return result, backend, cell
    finally:
        cell.close()


def test_emulated_hardware_throw_matches_the_simulator(lp, hw):
    with BulletPlant(lp.profile, noise=NoiseModel.default()) as plant:
        sim = throw_once(plant, lp, "disc24", PARAMS, 0).outcome
    emu, backend, _ = emulated_throw(lp, hw)
    assert sim.outcome == "in_bucket" and sim.bucket == "bucket1"
    assert emu.outcome.outcome == sim.outcome and emu.outcome.bucket == sim.bucket
    assert abs(emu.outcome.landing_x_m - sim.landing_x_m) < 0.02
    t = backend.timing.summary()
    assert t["periods"] > 100 and t["missed"] == 0
    assert backend.stopped is None and not backend.clips


@pytest.mark.parametrize(
    ("fault", "words"),
    [
        (Fault("frame_loss", at=0.2), "no encoder frame"),
        (Fault("frame_delay", at=0.2, delay=6), "no encoder frame"),
        (Fault("motor_error", at=0.2, node=1), "axis error"),
        (Fault("sensor_dropout", at=0.2), "IR sensor"),
        (Fault("rtde_disconnect", at=0.2), "arm"),
    ],
    ids=lambda v: v.kind if isinstance(v, Fault) else None,
)
def test_a_fault_stops_the_cell_within_five_periods(lp, hw, fault, words):
    result, backend, cell = emulated_throw(lp, hw, faults=[fault])
    assert result.outcome.outcome == "aborted"
    assert words in result.outcome.abort_reason
    t_stop, reason = backend.stopped
    assert reason == result.outcome.abort_reason
    assert t_stop - fault.at <= 5 * CONTROL_PERIOD + 1e-9
    # the motors were told to go idle and the arm to stop; an arm that cannot hear the stop any more (RTDE lost)
    # stops itself by its RTDE watchdog, within the same budget
    assert all(a.state == oc.AxisState.IDLE for a in cell.axes.values())
    if fault.kind == "rtde_disconnect":
        assert cell.arm_after == {"watchdog_tripped": True, "running": False}
    else:
        assert cell.arm_after == {"target_speed": 0.0, "last_target": 0.0}


def test_too_many_slow_periods_stop_the_cell(lp, hw):
    strict = hw.model_copy(update={"watchdog": hw.watchdog.model_copy(update={"max_missed_deadlines": 0})})
    result, backend, cell = emulated_throw(lp, strict, faults=[Fault("slow_period", at=0.2, extra_s=0.004)])
    assert result.outcome.outcome == "aborted" and "missed control deadlines" in result.outcome.abort_reason
    assert backend.stopped[0] - 0.2 <= 5 * CONTROL_PERIOD + 1e-9
    assert backend.timing.summary()["missed"] == 1


def test_a_fault_after_the_flight_is_measured_does_not_lose_the_trial(lp, hw):
    # the watchdog still trips after the flick, but the throw has already been thrown: the trial is recorded
    result, _, _ = emulated_throw(lp, hw, faults=[Fault("sensor_dropout", at=2.5)])
    assert result.outcome.outcome == "in_bucket"


def test_ctrl_c_stops_the_arm_and_idles_the_motors(lp, hw):
    from flickctl.services.controller import run_throw

    cell = EmulatedCell(lp.profile, hw, noise=NoiseModel.default())
    backend = cell.make_backend()
    calls = {"n": 0}

    def interrupt(be, state):
        calls["n"] += 1
        if calls["n"] == 100:  # mid-throw, during the carry
            raise KeyboardInterrupt

    try:
        with backend:
            with pytest.raises(KeyboardInterrupt):
                run_throw(backend, lp.profile, "disc24", PARAMS, seed=0, on_step=interrupt)
            cell._drain_commands()
            assert backend.stopped is not None and "Ctrl-C" in backend.stopped[1]
            assert all(a.state == oc.AxisState.IDLE for a in cell.axes.values())
            settle_arm(backend, cell)
            assert cell.rtde.target_speed_mps == 0.0
    finally:
        cell.close()
