"""A process that exits while a thread is inside an ur_rtde call must exit, not abort.

CPython 3.11 ends a daemon thread that comes back from a C++ call while the interpreter finalizes with
``pthread_exit``; its forced unwind through ur_rtde's pybind11 frames calls ``std::terminate``, and the whole process
aborts (exit 134). It happened to a CI run of the whole suite, after every test had passed. The arm driver starts
every thread that calls into ur_rtde through ``_ur_thread``, and joins them at exit.
"""

from __future__ import annotations

import subprocess
import sys
import textwrap

import rtde_control  # noqa: F401 - ur-rtde 1.6.5, a test dependency (the test extra): missing, this module errors

SCRIPT = textwrap.dedent("""
    import time

    import pybullet  # noqa: F401 - what a test or CLI process has loaded (a finalization of some 100 ms)
    import rtde_control
    import torch  # noqa: F401
    from flickctl.hardware import arm
    from flickctl.hardware.emulated.fake_ur import FakeURProcess

    ur = FakeURProcess()
    c = rtde_control.RTDEControlInterface(ur.host)
    # ur_rtde's disconnect sleeps 0.5 s per interface: the call is in flight when the main thread ends
    arm._ur_thread(c.disconnect, name="ur-release-test")
    time.sleep(0.3)
    print("main thread done", flush=True)
""")


def test_exit_with_a_thread_inside_an_ur_rtde_call_does_not_abort():
    p = subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True, timeout=60)
    assert "main thread done" in p.stdout, p.stderr
    assert p.returncode == 0, f"rc {p.returncode}: {p.stderr[-500:]}"
    assert "terminate called" not in p.stderr
