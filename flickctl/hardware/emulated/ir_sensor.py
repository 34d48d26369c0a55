"""The IR sensor's microcontroller, emulated on a pseudo-terminal: it streams the frames of
:mod:`flickctl.hardware.ir_sensor` (the driver's wire format), with faults to inject. Only the standard library."""

from __future__ import annotations

import errno
import os

from flickctl.hardware.ir_sensor import (
    DEFAULT_WINDOW_M,
    FLAG_FAULT,
    FLAG_IN_WINDOW,
    FLAG_SATURATED,
    SEQ_MODULUS,
    Payload,
    encode_frame,
)

__all__ = ["EmulatedIRSensor"]


class EmulatedIRSensor:
    """The microcontroller's side, on a pseudo-terminal: open :attr:`port` with :class:`IRSensor`.

    ``emit(distance)`` sends one frame with the next sequence number. Fault injection:

    * ``drop_next(n)``: the next n emits advance the sequence number but send nothing (frames lost on the link);
    * ``paused = True``: emits send nothing and do not advance the sequence number (the device stalled);
    * ``corrupt_next()``: the next frame goes out with a payload byte flipped, so its CRC fails;
    * ``fault = True``: frames carry the fault flag and no distance;
    * ``seq``: the next sequence number; set it backwards to emulate a reboot or a replayed frame;
    * ``emit_raw(data)``: put arbitrary bytes (line noise) on the link.

    The master side is non-blocking: when the host does not read and the pty buffer fills, frames are lost
    (``overruns``), as on a UART whose receiver overflows, instead of blocking the emulator.
    Counters: ``sent``, ``dropped``, ``overruns``.
    """

    def __init__(self, window: tuple[float, float] = DEFAULT_WINDOW_M, *, start_seq: int = 0):
        import tty  # stdlib, POSIX only: imported here so the module itself stays importable everywhere

        if not 0 <= start_seq < SEQ_MODULUS:
            raise ValueError(f"sequence number {start_seq} is outside 0..255")
        self.window = _check_window(window)
        self.seq = start_seq
        self.paused = False
        self.fault = False
        self.sent = 0
        self.dropped = 0
        self.overruns = 0
        self._drop = 0
        self._corrupt = 0
        self._master, self._slave = os.openpty()
        try:
            # Raw mode before anyone writes: no echo, no CR/LF translation, no line buffering of binary frames.
            tty.setraw(self._slave)
            os.set_blocking(self._master, False)
            self.port = os.ttyname(self._slave)
        except BaseException:
            os.close(self._master)
            os.close(self._slave)
            raise

    @property
    def closed(self) -> bool:
        return self._master < 0

    def drop_next(self, n: int = 1) -> None:
        if n < 0:
            raise ValueError("n must be >= 0")
        self._drop += n

    def corrupt_next(self, n: int = 1) -> None:
        if n < 0:
            raise ValueError("n must be >= 0")
        self._corrupt += n

    def frame_for(self, distance_m: float | None, window: tuple[float, float] | None = None) -> bytes:
        """The frame ``emit`` would send for ``distance_m`` with the current sequence number (nothing advances)."""
        lo, hi = self.window if window is None else _check_window(window)
        if self.fault:
            return encode_frame(self.seq, None, FLAG_FAULT)
        if distance_m is None or distance_m > hi:
            return encode_frame(self.seq, None, 0)
        if distance_m < lo:
            return encode_frame(self.seq, None, FLAG_SATURATED)
        return encode_frame(self.seq, distance_m, FLAG_IN_WINDOW)

    def emit(self, distance_m: float | None, window: tuple[float, float] | None = None) -> bytes:
        """Send one frame; returns the bytes put on the link (b"" when paused, dropped or overrun).

        Inside ``window`` (default: the emulator's window, the profile's 4-11 mm) the distance is sent with
        ``in_window``; closer than the window is "nothing in range" + ``saturated``; farther, or None, is "nothing
        in range".
        """
        self._check_open()
        if self.paused:
            return b""
        frame = self.frame_for(distance_m, window)
        self.seq = (self.seq + 1) % SEQ_MODULUS
        if self._drop:
            self._drop -= 1
            self.dropped += 1
            return b""
        if self._corrupt:
            self._corrupt -= 1
            damaged = bytearray(frame)
            damaged[2] ^= 0xFF  # distance low byte: a burst of 8 bits, which CRC-16 always detects
            frame = bytes(damaged)
        written = self._write(frame)
        if written == len(frame):
            self.sent += 1
        return frame[:written]

    def emit_raw(self, data: Payload) -> int:
        self._check_open()
        return self._write(bytes(data))

    def _write(self, data: bytes) -> int:
        try:
            written = os.write(self._master, data)
        except BlockingIOError:
            written = 0
        except OSError as exc:  # EIO once the slave side hung up; treat as a lost frame
            if exc.errno != errno.EIO:
                raise
            written = 0
        if written < len(data):
            self.overruns += 1
        return written

    def _check_open(self) -> None:
        if self.closed:
            raise ValueError("emulated IR sensor is closed")

    def close(self) -> None:
        for name in ("_master", "_slave"):
            fd = getattr(self, name)
            if fd >= 0:
                setattr(self, name, -1)
                try:
                    os.close(fd)
                except OSError:
                    pass

    def __enter__(self) -> EmulatedIRSensor:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self) -> None:
        try:
            self.close()
        except (AttributeError, TypeError):  # a half-built object, or module globals already gone at interpreter exit
            pass  # nothing is left to close then, and logging may no longer work


def _check_window(window: tuple[float, float]) -> tuple[float, float]:
    lo, hi = window
    if not 0.0 <= lo < hi:
        raise ValueError(f"window {window!r} must satisfy 0 <= min < max")
    return (float(lo), float(hi))

