"""Fingertip IR sensor: frame format against a hand-worked example, parser resync, driver + emulated device on a pty.

The driver gets a fake clock, so staleness is tested without sleeping; real time only bounds the short waits for
bytes to cross the pseudo-terminal.
"""

from __future__ import annotations

import ast
import itertools
import os
import subprocess
import sys
import time
from dataclasses import FrozenInstanceError
from pathlib import Path

import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from flickctl.errors import BackendError
from flickctl.hardware import ir_sensor as irs
from flickctl.hardware.emulated.ir_sensor import EmulatedIRSensor
from flickctl.hardware.ir_sensor import FrameParser, IRFrame, IRSensor

MODULE_PATH = Path(irs.__file__).resolve()
PACKAGE_ROOT = MODULE_PATH.parents[2]

pytestmark = pytest.mark.skipif(not hasattr(os, "openpty"), reason="needs POSIX pseudo-terminals")


# --------------------------------------------------------------------------------------------------------------------
# CRC and frame bytes


def test_crc_check_value():
    assert irs.crc16_ccitt(b"123456789") == 0x29B1 == irs.CRC16_CHECK
    assert irs.crc16_ccitt(b"") == 0xFFFF


def _crc16_ccitt_false_by_definition(data: bytes) -> int:
    """The catalogue's definition bit by bit (poly 0x1021, init 0xFFFF, MSB first, no xorout): the reference the
    driver's binascii.crc_hqx(data, 0xFFFF) is checked against."""
    reg = 0xFFFF
    for byte in data:
        reg ^= byte << 8
        for _ in range(8):
            reg = ((reg << 1) ^ 0x1021) & 0xFFFF if reg & 0x8000 else (reg << 1) & 0xFFFF
    return reg


@given(st.binary(max_size=64))
def test_crc_matches_the_definition(data):
    assert irs.crc16_ccitt(data) == _crc16_ccitt_false_by_definition(data)
    assert _crc16_ccitt_false_by_definition(b"123456789") == 0x29B1


# Hand-worked frame: seq 7, 5.12 mm = 512 units = 0x0200 (LE 00 02), flags in_window = 0x01, reserved 00.
#   CRC input: A5 07 00 02 01 00
#   CRC-16/CCITT-FALSE, register starts at 0xFFFF; per byte: reg ^= byte << 8, then 8 times
#   "shift left; if the bit shifted out was 1, xor 0x1021".
#   byte A5: 0xFFFF ^ 0xA500 = 0x5AFF
#            0x5AFF -> 0xB5FE -> 0x6BFC^0x1021=0x7BDD -> 0xF7BA -> 0xEF74^0x1021=0xFF55 -> 0xFEAA^0x1021=0xEE8B
#            -> 0xDD16^0x1021=0xCD37 -> 0x9A6E^0x1021=0x8A4F -> 0x149E^0x1021=0x04BF
#   register after each byte: A5 -> 0x04BF, 07 -> 0x8F63, 00 -> 0x0367, 02 -> 0x7721, 01 -> 0x3F51, 00 -> 0x96BC
#   CRC 0x96BC, little-endian on the wire: BC 96.
HAND_FRAME = bytes.fromhex("a5 07 0002 01 00 bc96")


def test_frame_bytes_hand_computed():
    assert irs.encode_frame(7, 0.00512) == HAND_FRAME
    assert irs.encode_frame(7, 0.00512, irs.FLAG_IN_WINDOW) == HAND_FRAME
    assert irs.crc16_ccitt(HAND_FRAME[:6]) == 0x96BC
    assert irs.decode_frame(HAND_FRAME) == IRFrame(seq=7, distance_m=0.00512, in_window=True)


def test_nothing_in_range_and_flags():
    frame = irs.encode_frame(255, None, irs.FLAG_SATURATED | irs.FLAG_FAULT)
    assert frame[:6] == bytes.fromhex("a5 ff ffff 06 00")
    assert frame[6:] == irs.crc16_ccitt(frame[:6]).to_bytes(2, "little")
    assert irs.decode_frame(frame) == IRFrame(seq=255, distance_m=None, saturated=True, fault=True)
    assert irs.encode_frame(0, None)[4] == 0


def test_constants():
    assert irs.FRAME_LEN == 8 and irs.SYNC == 0xA5
    assert irs.LINK_BITRATE_NEEDED == 80_000
    assert irs.BAUD_MARGIN == pytest.approx(1.44)
    assert irs.MAX_FRAME_RATE_HZ == pytest.approx(1440)
    assert irs.FRAME_WIRE_TIME_S == pytest.approx(694.4e-6, rel=1e-3)
    from flickctl.domain.profile import Sensor

    assert irs.DEFAULT_WINDOW_M == (Sensor().window_min, Sensor().window_max)


@pytest.mark.parametrize(
    "args",
    [
        (256, 0.005),
        (-1, 0.005),
        (0, -0.001),
        (0, float("nan")),
        (0, 0.7),
        (0, 0.005, 0),  # a distance without in_window
        (0, None, irs.FLAG_IN_WINDOW),  # in_window without a distance
        (0, 0.005, irs.FLAG_IN_WINDOW | 0x08),  # undefined bit
    ],
)
def test_encode_rejects(args):
    with pytest.raises(ValueError):
        irs.encode_frame(*args)


def test_decode_rejects_bad_frames():
    with pytest.raises(ValueError, match="8 bytes"):
        irs.decode_frame(HAND_FRAME[:7])
    with pytest.raises(ValueError, match="8 bytes"):
        irs.decode_frame(HAND_FRAME + b"\x00")
    with pytest.raises(ValueError, match="sync"):
        irs.decode_frame(b"\x5a" + HAND_FRAME[1:])
    for i in range(1, 8):
        bad = bytearray(HAND_FRAME)
        bad[i] ^= 0x10
        with pytest.raises(ValueError, match="CRC"):
            irs.decode_frame(bytes(bad))


def test_frames_are_frozen():
    frame = irs.decode_frame(HAND_FRAME)
    with pytest.raises(FrozenInstanceError):
        frame.seq = 1


distances = st.one_of(st.none(), st.floats(0.0, irs.DISTANCE_MAX_M))
extra_flags = st.sampled_from([0, irs.FLAG_SATURATED, irs.FLAG_FAULT, irs.FLAG_SATURATED | irs.FLAG_FAULT])


@given(st.integers(0, 255), distances, extra_flags)
def test_round_trip(seq, distance, extra):
    flags = extra | (irs.FLAG_IN_WINDOW if distance is not None else 0)
    data = irs.encode_frame(seq, distance, flags)
    frame = irs.decode_frame(data)
    assert len(data) == 8 and data[0] == 0xA5 and data[5] == 0
    assert frame.seq == seq and frame.flags == flags
    if distance is None:
        assert frame.distance_m is None
    else:
        assert abs(frame.distance_m - distance) <= 0.5e-5 + 1e-12  # quantised to 0.01 mm
    assert irs.encode_frame(frame.seq, frame.distance_m, frame.flags) == data


def test_sequence_delta():
    assert irs.sequence_delta(5, 6) == 1
    assert irs.sequence_delta(255, 0) == 1  # wrap
    assert irs.sequence_delta(250, 3) == 9
    assert irs.sequence_delta(6, 5) == -1
    assert irs.sequence_delta(3, 250) == -9
    assert irs.sequence_delta(5, 5) == 0


# --------------------------------------------------------------------------------------------------------------------
# Parser


def _frames_for(seqs, dists):
    return [irs.encode_frame(s, d) for s, d in zip(seqs, dists, strict=True)]


def _chunks(data: bytes, cuts: list[int]) -> list[bytes]:
    points = sorted({c % (len(data) + 1) for c in cuts} | {0, len(data)})
    return [data[a:b] for a, b in itertools.pairwise(points)]


@settings(max_examples=150, deadline=None)
@given(
    frames=st.lists(st.tuples(st.integers(0, 255), distances), min_size=1, max_size=12),
    noise=st.lists(st.binary(max_size=20), min_size=13, max_size=13),
    cuts=st.lists(st.integers(0, 10_000), max_size=30),
)
def test_parser_resyncs_through_noise_and_any_chunking(frames, noise, cuts):
    encoded = [irs.encode_frame(s, d) for s, d in frames]
    stream = bytearray(noise[0])
    starts = []
    for i, data in enumerate(encoded):
        starts.append(len(stream))
        stream += data + noise[i + 1]
    stream = bytes(stream)
    # The property holds unless the noise itself contains (or completes) a frame with a valid CRC; rule that out.
    for i in range(len(stream) - 7):
        if i not in starts and stream[i] == 0xA5:
            assume(irs.crc16_ccitt(stream[i : i + 6]) != int.from_bytes(stream[i + 6 : i + 8], "little"))

    parser = FrameParser()
    got = []
    for chunk in _chunks(stream, cuts):
        got += parser.feed(chunk)
    assert got == [irs.decode_frame(d) for d in encoded]
    assert parser.frames == len(encoded)
    assert parser.pending <= 7
    if any(noise[: len(frames) + 1]):
        assert parser.resyncs >= 1


@given(st.binary(max_size=300), st.lists(st.integers(0, 1000), max_size=10))
def test_parser_never_raises_on_noise(data, cuts):
    parser = FrameParser()
    for chunk in _chunks(data, cuts):
        for frame in parser.feed(chunk):
            assert isinstance(frame, IRFrame)
    assert parser.pending <= 7


def test_parser_counts_crc_error_and_keeps_next_frame():
    good = _frames_for([1, 2, 3], [0.005, 0.006, 0.007])
    bad = bytearray(good[1])
    bad[3] ^= 0x01
    parser = FrameParser()
    got = parser.feed(b"\x00\x13\x37" + good[0] + bytes(bad) + good[2])
    assert [f.seq for f in got] == [1, 3]
    assert parser.crc_errors == 1
    assert parser.resyncs == 2  # the leading garbage, then the damaged frame (one each)
    assert parser.discarded_bytes == 3 + 8


def test_parser_byte_at_a_time():
    data = b"".join(_frames_for(range(10), [0.004 + i * 1e-4 for i in range(10)]))
    parser = FrameParser()
    got = [f for b in data for f in parser.feed(bytes([b]))]
    assert [f.seq for f in got] == list(range(10))
    assert parser.resyncs == 0 and parser.crc_errors == 0


# --------------------------------------------------------------------------------------------------------------------
# Driver + emulated device over a pty


class FakeClock:
    def __init__(self, t: float = 100.0):
        self.t = t

    def __call__(self) -> float:
        return self.t


@pytest.fixture
def rig():
    clock = FakeClock()
    emu = EmulatedIRSensor()
    sensor = IRSensor(emu.port, clock=clock)
    sensor.open()
    yield emu, sensor, clock
    sensor.close()
    emu.close()


def wait_for(sensor: IRSensor, seq: int, timeout: float = 2.0):
    """Poll until the reading with sequence number ``seq`` arrives (bytes cross the pty asynchronously)."""
    deadline = time.monotonic() + timeout
    while True:
        reading = sensor.poll()
        if reading is not None and reading.seq == seq and not reading.stale:
            return reading
        if time.monotonic() > deadline:
            raise AssertionError(f"no reading with seq {seq}; last {reading!r}")
        time.sleep(0.0005)


def test_readings_arrive(rig):
    emu, sensor, clock = rig
    assert sensor.poll() is None
    emu.emit(0.0065)
    r = wait_for(sensor, 0)
    assert r.distance_m == pytest.approx(0.0065)
    assert r.in_window and not r.saturated and not r.fault and not r.stale
    assert r.gaps == 0 and not r.out_of_sequence
    assert r.t_received == clock.t
    for d in (0.005, 0.02, 0.002, None):
        emu.emit(d)
    r = wait_for(sensor, 4)
    assert r.distance_m is None and not r.in_window  # the newest of the batch: nothing in range
    assert sensor.frames == 5 and sensor.missed == 0 and sensor.crc_errors == 0


def test_window_flags_from_emulator(rig):
    emu, sensor, _ = rig
    emu.emit(0.002)  # closer than 4 mm
    r = wait_for(sensor, 0)
    assert r.distance_m is None and r.saturated and not r.in_window
    emu.emit(0.012)  # farther than 11 mm
    r = wait_for(sensor, 1)
    assert r.distance_m is None and not r.saturated and not r.in_window
    emu.emit(0.012, window=(0.004, 0.015))
    r = wait_for(sensor, 2)
    assert r.distance_m == pytest.approx(0.012) and r.in_window


def test_gaps_after_drop(rig):
    emu, sensor, _ = rig
    emu.emit(0.005)
    wait_for(sensor, 0)
    emu.drop_next(3)
    for _ in range(4):
        emu.emit(0.006)
    assert emu.dropped == 3
    r = wait_for(sensor, 4)
    assert r.gaps == 3 and not r.out_of_sequence
    assert sensor.missed == 3
    emu.emit(0.006)
    assert wait_for(sensor, 5).gaps == 0
    assert sensor.missed == 3


def test_sequence_wrap_is_not_a_gap():
    clock = FakeClock()
    with EmulatedIRSensor(start_seq=254) as emu, IRSensor(emu.port, clock=clock) as sensor:
        for seq in (254, 255, 0, 1):
            emu.emit(0.005)
            r = wait_for(sensor, seq)
            assert r.gaps == 0 and not r.out_of_sequence
        assert sensor.missed == 0 and sensor.out_of_sequence_count == 0


def test_out_of_sequence_detected(rig):
    emu, sensor, _ = rig
    for seq in range(10):
        emu.emit(0.005)
        wait_for(sensor, seq)
    emu.seq = 5  # goes backwards (device reboot / replayed frame)
    emu.emit(0.007)
    r = wait_for(sensor, 5)
    assert r.out_of_sequence and r.gaps == 0
    assert r.distance_m == pytest.approx(0.007)
    assert sensor.out_of_sequence_count == 1
    emu.emit(0.007)
    r = wait_for(sensor, 6)  # the driver re-baselined on the backwards frame
    assert not r.out_of_sequence and r.gaps == 0
    assert sensor.out_of_sequence_count == 1 and sensor.missed == 0


def test_stale_after_pause(rig):
    emu, sensor, clock = rig
    emu.emit(0.005)
    first = wait_for(sensor, 0)
    emu.paused = True
    assert emu.emit(0.005) == b""
    clock.t += 0.004
    assert sensor.poll() == first  # 4 ms: still fresh
    clock.t += 0.002
    r = sensor.poll()  # 6 ms > 5 ms
    assert r.stale and r.seq == 0 and r.distance_m == pytest.approx(0.005) and r.t_received == first.t_received
    assert sensor.poll().stale
    emu.paused = False
    emu.emit(0.006)
    r = wait_for(sensor, 1)  # pausing does not advance the sequence number
    assert not r.stale and r.gaps == 0 and r.t_received == clock.t


def test_never_a_reading_is_none_even_when_late(rig):
    _, sensor, clock = rig
    clock.t += 10.0
    assert sensor.poll() is None


def test_crc_error_counted(rig):
    emu, sensor, _ = rig
    emu.emit(0.005)
    wait_for(sensor, 0)
    emu.corrupt_next()
    emu.emit(0.006)
    emu.emit(0.007)
    r = wait_for(sensor, 2)
    assert sensor.crc_errors == 1
    assert r.gaps == 1 and sensor.missed == 1  # the damaged frame's sequence number is lost
    assert r.distance_m == pytest.approx(0.007)


def test_noise_on_the_link(rig):
    emu, sensor, _ = rig
    emu.emit_raw(b"\x00\xff\x12")
    emu.emit(0.005)
    emu.emit_raw(b"\x99" * 5)
    emu.emit(0.006)
    r = wait_for(sensor, 1)
    assert r.distance_m == pytest.approx(0.006) and r.gaps == 0
    assert sensor.resyncs == 2 and sensor.crc_errors == 0 and sensor.frames == 2


def test_fault_flag(rig):
    emu, sensor, _ = rig
    emu.fault = True
    emu.emit(0.005)
    r = wait_for(sensor, 0)
    assert r.fault and r.distance_m is None and not r.in_window
    assert sensor.faults == 1


def test_fault_frame_with_distance_is_not_used():
    # A device that sets the fault flag but still fills in a distance: the driver reports no distance.
    clock = FakeClock()
    with EmulatedIRSensor() as emu, IRSensor(emu.port, clock=clock) as sensor:
        emu.emit_raw(irs.encode_frame(0, 0.005, irs.FLAG_IN_WINDOW | irs.FLAG_FAULT))
        r = wait_for(sensor, 0)
        assert r.fault and r.in_window and r.distance_m is None


def test_open_close_idempotent_and_reopen():
    clock = FakeClock()
    with EmulatedIRSensor() as emu:
        sensor = IRSensor(emu.port, clock=clock)
        assert not sensor.is_open
        assert sensor.open() is sensor and sensor.open() is sensor and sensor.is_open
        emu.emit(0.005)
        wait_for(sensor, 0)
        sensor.close()
        sensor.close()
        assert not sensor.is_open
        with pytest.raises(BackendError, match="not open"):
            sensor.poll()
        with sensor:
            assert sensor.poll() is None  # a new connection starts without a reading
            emu.emit(0.006)
            assert wait_for(sensor, 1).gaps == 0
        assert not sensor.is_open
        assert sensor.frames == 2


def test_device_gone_is_backend_error(rig):
    emu, sensor, _ = rig
    emu.close()
    emu.close()
    with pytest.raises(BackendError) as info:
        deadline = time.monotonic() + 2.0
        while time.monotonic() < deadline:
            sensor.poll()
            time.sleep(0.001)
    assert info.value.field == "sensor.port"


def test_emulator_does_not_block_when_host_does_not_read():
    with EmulatedIRSensor() as emu:
        for _ in range(20_000):  # 160 kB, far more than the pty buffer holds
            emu.emit(0.005)
        assert emu.overruns > 0
        assert emu.sent + emu.overruns == 20_000


def test_nonexistent_port_is_backend_error():
    with pytest.raises(BackendError) as info:
        IRSensor("/dev/does-not-exist-flickctl-ir").open()
    err = info.value
    assert err.field == "sensor.port"
    assert "cannot open IR sensor port /dev/does-not-exist-flickctl-ir" in err.reason
    assert err.message.startswith("sensor.port: cannot open IR sensor port")


def test_bad_url_is_backend_error():
    with pytest.raises(BackendError, match="cannot open IR sensor port nosuch://x"):
        IRSensor("nosuch://x").open()


def test_stale_after_must_be_positive():
    with pytest.raises(ValueError):
        IRSensor("/dev/null", stale_after_s=0)


# --------------------------------------------------------------------------------------------------------------------
# Import hygiene: stdlib at import time, pyserial only when a port is opened


def test_module_imports_stdlib_and_flickctl_errors_only():
    allowed = {"__future__", "binascii", "errno", "logging", "os", "struct", "threading", "time", "dataclasses",
               "typing", "collections",
               "flickctl", "tty",
               "serial"}
    lazy = {"tty", "serial"}
    tree = ast.parse(MODULE_PATH.read_text(encoding="utf-8"))
    for node in tree.body:  # module level: no third-party imports
        if isinstance(node, ast.Import):
            names = {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            names = {(node.module or "").split(".")[0]}
        else:
            continue
        assert names <= allowed - lazy, f"module-level import of {names}"
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("flickctl"):
            assert node.module == "flickctl.errors"


def test_importing_does_not_load_pyserial():
    code = "import sys, flickctl.hardware.ir_sensor; sys.exit(1 if 'serial' in sys.modules else 0)"
    result = subprocess.run([sys.executable, "-c", code], cwd=PACKAGE_ROOT, capture_output=True, timeout=30)
    assert result.returncode == 0, result.stderr.decode()
