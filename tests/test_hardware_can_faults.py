"""CAN errors are cell faults (issue 19, deliver 4): python-can's send and receive errors take the safety-stop path,
stale frames are flushed, the sent-frame log is bounded, a SocketCAN interface at the wrong bit rate is refused."""

from __future__ import annotations

import math
import subprocess

import pytest
from can import CanOperationError

from flickctl.domain.port import CONTROL_PERIOD
from flickctl.domain.profile import load_profile
from flickctl.errors import BackendError
from flickctl.hardware import odrive_can as oc
from flickctl.hardware.cell import check_socketcan_bitrate, socketcan_bitrate
from flickctl.hardware.config import load_hardware
from flickctl.hardware.emulated.emulator import EmulatedCell, Fault
from flickctl.hardware.odrive import SENT_LOG_FRAMES, FingerMotors
from flickctl.services.controller import ThrowParams
from flickctl.services.throwing import throw_once
from flickctl.sim.noise import NoiseModel
from flickctl.support.store import open_store

LP = load_profile("profiles/lab.yaml")
HW = load_hardware("hardware/cell.yaml")
PARAMS = ThrowParams(math.radians(25), math.radians(-10), 0.85)


def test_a_full_transmit_buffer_aborts_the_trial_and_the_store_records_why(tmp_path):
    cell = EmulatedCell(LP.profile, HW, noise=NoiseModel.default(), faults=(Fault("can_tx_error", at=0.2),))
    backend = cell.make_backend()
    try:
        with backend:
            result = throw_once(backend, LP, "disc24", PARAMS, 0)
            t_stop, reason = backend.stopped
            backend.arm._io.wait_idle(1.0)  # the controller reads what the host sent last
            cell.rtde.cycle_begin()
            cell.rtde.cycle_end()
    finally:
        cell.close()
    assert result.outcome.outcome == "aborted"
    assert "Transmit buffer full" in result.outcome.abort_reason and "CAN" in result.outcome.abort_reason
    assert reason == result.outcome.abort_reason
    assert t_stop - 0.2 <= 5 * CONTROL_PERIOD + 1e-9
    assert cell.rtde.target_speed_mps == 0.0  # the arm was still stopped though idling the motors failed
    with open_store(tmp_path / "trials.db") as st:
        cid = st.create_campaign(name="can-fault", campaign_file=None, campaign_yaml=None, profile_path=None,
                                 profile_hash=None, model_hash=None, code_version=None, backend="hardware",
                                 base_seed=0, planned=[{"trial_index": 0, "cell_index": 0, "object": "disc24",
                                                        "target": {}, "seed": 0}])
        st.record_trial(cid, {"trial_index": 0, "cell_index": 0, "object": "disc24", "target": {}, "seed": 0},
                        result.to_dict(), 0.0)
        stored = st.trials(cid)[0]["result"]
    assert stored["outcome"] == "aborted"
    assert "Transmit buffer full" in stored["abort_reason"]


class _FailingBus:
    def __init__(self, *, send=None, recv=None):
        self._send, self._recv = send, recv

    def send(self, msg, timeout=None):
        if self._send:
            raise self._send

    def recv(self, timeout=None):
        if self._recv:
            raise self._recv
        return None


def test_send_and_receive_errors_become_backend_errors_naming_the_frame():
    m = FingerMotors(_FailingBus(send=CanOperationError("Transmit buffer full")), HW)
    with pytest.raises(BackendError) as e:
        m.idle()
    assert "Transmit buffer full" in e.value.reason and f"node {HW.motors[0].node_id}" in e.value.reason
    m = FingerMotors(_FailingBus(recv=OSError("Network is down")), HW)
    with pytest.raises(BackendError, match="CAN receive failed: OSError: Network is down"):
        m.poll()


def test_stale_frames_are_flushed_before_a_throw_and_the_sent_log_is_bounded():
    cell = EmulatedCell(LP.profile, HW)
    backend = cell.make_backend()
    try:
        with backend:
            # frames that sat on the bus while nobody read them (e.g. during a move to the start)
            for _ in range(7):
                cell._send(*oc.Heartbeat(HW.motors[0].node_id, 0x1, oc.AxisState.IDLE, oc.ProcedureResult.SUCCESS,
                                         False).encode())
            before = backend.motors.flushed
            from flickctl.services.controller import throw_setup

            setup, _ = throw_setup(LP.profile, "disc24", math.radians(25))
            backend.reset(setup)
            assert backend.motors.flushed - before >= 7
            assert backend.motors.telemetry[HW.motors[0].node_id].axis_error == 0  # not the stale error frame
            for _ in range(SENT_LOG_FRAMES):
                backend.motors.set_setpoint(setup.start_motor_pos)
            assert len(backend.motors.sent) == SENT_LOG_FRAMES
    finally:
        cell.close()


IP_OUTPUT = """3: can0: <NOARP,UP,LOWER_UP,ECHO> mtu 16 qdisc pfifo_fast state UP mode DEFAULT group default qlen 10
    link/can  promiscuity 0 minmtu 0 maxmtu 0
    can state ERROR-ACTIVE (berr-counter tx 0 rx 0) restart-ms 0
          bitrate {rate} sample-point 0.750
          tq 12 prop-seg 29 phase-seg1 30 phase-seg2 20 sjw 1
"""


def fake_ip(rate: int | None, rc: int = 0):
    def run(cmd, **kw):
        assert cmd == ["ip", "-details", "link", "show", "can0"]
        out = IP_OUTPUT.format(rate=rate) if rate is not None else "4: vcan0: <NOARP,UP,LOWER_UP> mtu 72\n"
        return subprocess.CompletedProcess(cmd, rc, out if rc == 0 else "", "" if rc == 0 else
                                           'Device "can0" does not exist.')
    return run


def test_the_socketcan_bitrate_is_read_from_ip_link_and_a_mismatch_is_refused():
    assert socketcan_bitrate("can0", fake_ip(1_000_000)) == 1_000_000
    assert check_socketcan_bitrate("can0", 1_000_000, fake_ip(1_000_000)) == 1_000_000
    with pytest.raises(BackendError) as e:
        check_socketcan_bitrate("can0", 1_000_000, fake_ip(500_000))
    assert "runs at 500000 bit/s but the hardware file says 1000000 bit/s" in e.value.reason
    assert e.value.field == "can.bitrate" and "\n" not in e.value.message
    with pytest.raises(BackendError, match="reports no bit rate"):
        check_socketcan_bitrate("can0", 1_000_000, fake_ip(None))
    with pytest.raises(BackendError, match='Device "can0" does not exist'):
        check_socketcan_bitrate("can0", 1_000_000, fake_ip(None, rc=1))


def test_a_trip_idles_the_motors_before_it_stops_the_arm(monkeypatch):
    cell = EmulatedCell(LP.profile, HW)
    backend = cell.make_backend()
    order: list[str] = []
    try:
        with backend:
            from flickctl.services.controller import throw_setup

            setup, _ = throw_setup(LP.profile, "disc24", math.radians(25))
            backend.reset(setup)
            idle, stop = backend.motors.idle, backend.arm.stop
            monkeypatch.setattr(backend.motors, "idle", lambda: (order.append("idle motors"), idle())[1])
            monkeypatch.setattr(backend.arm, "stop", lambda a: (order.append("stop arm"), stop(a))[1])
            backend.safe_stop("test")
            assert order == ["idle motors", "stop arm"]
    finally:
        cell.close()
