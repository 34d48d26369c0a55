"""Disconnecting after the arm's link is lost: the driver must not leave a thread inside ur_rtde for good.

Measured against the fake controller with its link dropped (the real ur_rtde 1.6.5): ``stopScript`` reconnects in a
loop that never gives up (still inside the call after 15 s, and after 120 s in a test run), ``disconnect`` returns in
0.5 s. A thread left inside ur_rtde returns whenever a controller answers again, at interpreter exit an abort
(tests/test_ur_exit.py).
"""

from __future__ import annotations

import threading
import time

import rtde_control  # noqa: F401 - ur-rtde 1.6.5, a test dependency (the test extra): missing, this module errors

from flickctl.errors import BackendError
from flickctl.hardware.arm import URArm
from flickctl.hardware.emulated.fake_ur import FakeURProcess


def test_disconnect_after_a_dropped_link_returns_and_leaves_no_thread_in_ur_rtde():
    ur = FakeURProcess()
    try:
        arm = URArm(ur.host, 500.0, watchdog_min_frequency=10.0)
        arm.connect()
        ur.drop_link()
        deadline = time.perf_counter() + 10.0
        while arm._c.isConnected() and time.perf_counter() < deadline:
            time.sleep(0.01)
        assert not arm._c.isConnected()
        t0 = time.perf_counter()
        try:
            arm.disconnect()
        except BackendError:
            pass  # a failing step is reported; what matters is that it ends
        took = time.perf_counter() - t0
        assert not arm.connected
        stuck = [t.name for t in threading.enumerate() if t.name.startswith("ur-release") and t.is_alive()]
        assert not stuck, f"still inside ur_rtde after disconnect ({took:.1f} s): {stuck}"
    finally:
        ur.close()
