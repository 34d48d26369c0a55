"""A link the controller closed is seen by the kernel's TCP state before any ur_rtde call goes over it.

ur_rtde 1.6.5 notices a closed RTDE connection only inside a call that writes to it, and then tears the socket down
and reconnects inside that call while its own receive thread polls the same socket (arm.py, ``_LinkProbe``): a
segmentation fault once in CI. These tests drop the emulated controller's link in lockstep (no clock runs) and check
that no control call reaches ur_rtde afterwards, only ``disconnect``."""

from __future__ import annotations

import socket

import pytest

from flickctl.hardware.arm import _LinkProbe, _tcp_sockets
from flickctl.hardware.emulated.emulator import EmulatedCell
from flickctl.sim.noise import NoiseModel

pytestmark = pytest.mark.skipif(not hasattr(socket, "TCP_INFO"), reason="the probe reads Linux's TCP_INFO")


def _dropped(lp, hw):
    cell = EmulatedCell(lp.profile, hw, noise=NoiseModel.default())
    backend = cell.make_backend()
    backend.connect()
    arm = backend.arm
    arm._io.wait_idle(1.0)
    assert arm.healthy(), arm.health
    cell.rtde.drop_link()
    return cell, backend, arm, len(cell.rtde.calls)


def test_no_control_call_goes_over_a_closed_link_and_the_reason_says_why(lp, hw):
    cell, backend, arm, n = _dropped(lp, hw)
    try:
        arm.command_speed_x(0.05, 1.0)
        assert arm._io.wait_idle(1.0)
        err = arm._io.error
        assert err is not None and "closed the control interface's RTDE connection (TCP CLOSE_WAIT)" in err.reason
        assert not arm.healthy() and "RTDE connection" in arm.health
        backend.disconnect()
        after = [c[0] for c in list(cell.rtde.calls)[n:]]
        assert after == ["disconnect", "disconnect"], after  # no speedL, no stopScript: only the two disconnects
    finally:
        try:
            backend.disconnect()
        finally:
            cell.close()


def test_the_probe_follows_its_connection_and_lets_go_of_it(lp, hw):
    cell = EmulatedCell(lp.profile, hw, noise=NoiseModel.default())
    backend = cell.make_backend()
    try:
        backend.connect()
        probe = backend.arm._probe
        assert probe.lost("control") is None and probe.lost("receive") is None
        assert len(_rtde_sockets()) == 2  # one per interface; the probe's duplicates are not listed again
        backend.disconnect()
        assert probe._socks == {}  # the duplicates are closed: ur_rtde's close ends the connections
        assert not _rtde_sockets()
    finally:
        try:
            backend.disconnect()
        finally:
            cell.close()


def _rtde_sockets() -> set[int]:
    out = set()
    for fd, s in _tcp_sockets().items():
        with s:
            if s.getpeername()[1] == 30004:
                out.add(fd)
    return out


def test_a_probe_without_a_connection_stands_aside():
    assert _LinkProbe({}).lost("control") is None
