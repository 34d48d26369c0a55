"""A throw the watchdog trips, then the next throw on the same connection (lockstep emulation, a fault injected).

The trip latches (HardwareBackend._trip: ODrive's Estop, ESTOP_REQUESTED until Clear_Errors, which only connect
sends): the next reset refuses, naming the trip. Nothing may end in a traceback: ``flickctl throw`` shows the aborted
trial, then stops the run with one line naming the trip, exit 2; bench/loop_timing.py reports each throw.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

# python-can and pyserial are test dependencies (the emulated cell): missing, this module errors, it never skips
import can  # noqa: F401
import serial  # noqa: F401
from benches import load_bench

from flickctl.cli import main

ROOT = Path(__file__).resolve().parents[1]
LAB = ROOT / "profiles" / "lab.yaml"
HW = ROOT / "hardware" / "cell.yaml"
TRIP = "node 1 (crank) reports axis error 0x00000020 (<ODriveError.DRV_FAULT: 32>)"
"""The watchdog's reason for the injected fault (the drive's error word, named by flickctl.hardware.odrive_can)."""
REFUSAL = "the finger was e-stopped by the watchdog ({}) and stays disarmed until the cell is connected again"


def _motor_fault():
    from flickctl.hardware.emulated.emulator import Fault

    # node 1's heartbeat reports a drive fault 0.2 s into the throw (the finger is still scooping): the watchdog trips
    return Fault("motor_error", at=0.2, node=1)


def _faulted_cells(monkeypatch):
    """``flickctl throw --backend hardware --emulate`` on an emulated cell with the fault injected (the CLI has no
    option for faults: the factory behind the backend registry gets them)."""
    from flickctl.hardware import cell as hc

    real = hc.open_backend

    def with_fault(*args, **kw):
        kw["faults"] = (_motor_fault(),)
        return real(*args, **kw)

    monkeypatch.setattr(hc, "open_backend", with_fault)


def _throw_twice(capsys, *extra):
    code = main(["throw", "--profile", str(LAB), "--object", "disc24", "--alpha-i", "25", "--alpha-f", "-10",
                 "--arm-speed", "0.85", "--seed", "0", "--trials", "2", "--backend", "hardware", "--emulate",
                 "--hardware", str(HW), *extra])
    out, err = capsys.readouterr()
    return code, out, err


def test_the_cli_shows_the_tripped_trial_then_stops_the_run_naming_the_trip(capsys, monkeypatch):
    _faulted_cells(monkeypatch)
    code, out, err = _throw_twice(capsys)
    assert code == 2, err
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0] == f"error: motors: {REFUSAL.format(TRIP)}: check the cell, then run the command again", err
    # the finished trial is shown before the refusal: one row, seed 0, aborted; the second trial never ran
    rows = [ln for ln in out.splitlines() if re.match(r"^\s*\d+\s+\S", ln)]
    assert len(rows) == 1 and re.match(r"^\s*0\s+aborted\s", rows[0]), out


def test_the_cli_records_the_tripped_trial_with_its_reason_as_json(capsys, monkeypatch):
    _faulted_cells(monkeypatch)
    code, out, err = _throw_twice(capsys, "--json")
    assert code == 2, err
    trials = [json.loads(ln) for ln in out.splitlines()]
    assert len(trials) == 1 and trials[0]["seed"] == 0 and trials[0]["outcome"] == "aborted"
    reason = trials[0]["abort_reason"]
    assert reason == TRIP
    assert err.strip() == "error: motors: " + REFUSAL.format(reason) + ": check the cell, then run the command again"


def _bench():
    return load_bench("loop_timing")


def test_the_loop_timing_bench_reports_the_trip_per_throw():
    from flickctl.domain.profile import load_profile
    from flickctl.hardware.config import load_hardware
    from flickctl.hardware.emulated.emulator import EmulatedCell
    from flickctl.sim.noise import NoiseModel

    lp = load_profile(LAB)
    cell = EmulatedCell(lp.profile, load_hardware(HW), noise=NoiseModel.default(), faults=(_motor_fault(),))
    lines: list[str] = []
    try:
        periods, missed, refused = _bench().timed_throws(cell, lp, 3, out=lines.append)
    finally:
        cell.close()
    assert len(lines) == 3, lines
    first = re.match(r"throw 0: aborted +(\d+) periods, \d+ missed \((.*)\)$", lines[0])
    assert first is not None, lines[0]
    reason = first.group(2)
    assert reason == TRIP
    for k in (1, 2):
        assert lines[k].startswith(f"throw {k}: refused    (motors: {REFUSAL.format(reason)}"), lines[k]
    assert refused == 2 and len(periods) == int(first.group(1)) > 0


def test_a_trip_at_the_throws_first_read_is_one_line_not_a_traceback(capsys, monkeypatch):
    """The last step of reset reads every device once; a device failing there trips the watchdog (the cell is
    stopped, the finger e-stopped), and that stop leaves reset as the BackendError its docstring promises, not as
    the loop's SafetyStop (which only the throw's loop turns into an aborted trial)."""
    from flickctl.hardware.arm import URArm
    from flickctl.hardware.odrive import FingerMotors

    lost = []
    real_rebase, real_read = FingerMotors.rebase_periods, URArm.read

    def rebase_periods(self, *args, **kw):  # reset's last steps: the throw's period count starts at 0 ...
        lost.append(True)  # ... and the arm's receive link goes down then
        return real_rebase(self, *args, **kw)

    def read(self):
        if lost:
            raise self._error("getActualTCPPose", "RuntimeError: the receive interface lost its connection")
        return real_read(self)

    monkeypatch.setattr(FingerMotors, "rebase_periods", rebase_periods)
    monkeypatch.setattr(URArm, "read", read)
    code, out, err = _throw_twice(capsys, "--json")
    assert code == 2, err
    assert out == ""  # no trial ran
    assert err.strip() == ("error: the cell stopped at the throw's start: arm failure: UR arm at ur-arm.local: "
                           "getActualTCPPose failed: RuntimeError: the receive interface lost its connection"), err
