"""Suite-wide checks."""

from __future__ import annotations

import sys
import time
from pathlib import Path

import pytest


@pytest.fixture(autouse=True)
def _no_arm_left_connected():
    """A test that leaves a URArm's control I/O thread running (an arm never disconnected) fails here, naming the
    thread: the thread would go on calling ur_rtde until the process exits (see tests/test_ur_exit.py)."""
    yield
    arm = sys.modules.get("flickctl.hardware.arm")
    if arm is None:
        return
    deadline = time.perf_counter() + 10.0  # a close in flight may wait for ur_rtde's reconnect (about 2 s)
    while True:
        alive = [io._thread.name for io in list(arm._LIVE_IO) if io._thread.is_alive() and io._closing]
        left = [io._thread.name for io in list(arm._LIVE_IO) if io._thread.is_alive() and not io._closing]
        if left:
            for io in list(arm._LIVE_IO):
                io.close(timeout_s=5.0)  # so one leak does not fail the tests after it
            pytest.fail(f"the test left a URArm connected (control I/O thread {', '.join(left)} still running)")
        if not alive or time.perf_counter() > deadline:
            break
        time.sleep(0.05)


@pytest.fixture(scope="module")
def lp():
    """The lab's profile (profiles/lab.yaml), loaded once per module."""
    from flickctl.domain.profile import load_profile

    return load_profile(Path(__file__).resolve().parents[1] / "profiles" / "lab.yaml")


@pytest.fixture(scope="module")
def hw():
    """The shipped hardware file (hardware/cell.yaml), loaded once per module."""
    from flickctl.hardware.config import load_hardware

    return load_hardware(Path(__file__).resolve().parents[1] / "hardware" / "cell.yaml")


STRUCTURE_WATCHDOG_HZ = 10.0
"""The RTDE watchdog of the default-run tests that drive the real-time emulated cell (or the free-running fake UR)
through a throw's prepare but check structure, not timing (where processes run, that a throw runs through them and
ends, that a kill or a Ctrl-C stops it): 10 Hz, 100 ms, instead of the shipped 125 Hz, 8 ms. The fake's watchdog
counts the host's silence in controller time, which in real time is wall time; on CI's 2 loaded cores the host's I/O
thread went unscheduled for more than 8 ms between prepare's setWatchdog and its kick (CI, 18 Dec: `kickWatchdog
failed: returned False (... the control script is not running)` in tests/test_rt20.py) and in a throw's first
periods (tests/test_rt19c.py). The 8 ms watchdog's timing is the bench's (bench/loop_timing.py) and the `realtime`
tests' to check; the watchdog's logic is exact in lockstep (tests/test_hardware_emulator.py, tests/test_ur_fake.py)."""


@pytest.fixture(scope="module")
def hw_slow_watchdog(hw):
    """hardware/cell.yaml with ``arm.watchdog_frequency`` at :data:`STRUCTURE_WATCHDOG_HZ` (see there why)."""
    return hw.model_copy(update={"arm": hw.arm.model_copy(update={"watchdog_frequency": STRUCTURE_WATCHDOG_HZ})})
