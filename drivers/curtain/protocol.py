"""The LED curtain's serial protocol: frame layout, encoder, resynchronising decoder.

Sans-I/O (like h11): bytes in, events out; the ``serial`` backend and the firmware
emulator both use it, so there is one definition of the wire format.

Wire format (curtain -> host, streamed at the scan rate; the host sends nothing)
-------------------------------------------------------------------------------
All multi-byte fields little-endian except the CRC, which is sent MSB first.

======  =====  ==========  ==========================================================
offset  size   field       meaning
======  =====  ==========  ==========================================================
0       1      SOF         start of frame, always ``0xA5``
1       2      LEN         number of bytes from TYPE to the end of MASK (u16)
3       1      TYPE        ``0x01`` = SCAN; other values are skipped (forward compat.)
4       2      SEQ         scan sequence number, u16, +1 per scan, wraps at 65536
6       4      TICK        firmware time of the scan, ms, u32, wraps
10      2      BEAMS       number of beams ``n``, u16, 1..4096
12      m      MASK        blocked beams, ``m = ceil(n / 8)`` bytes, bit k = beam k
                           (beam 0 = bit 0 of byte 0, nearest the fence)
12+m    2      CRC         CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection,
                           no final xor) over LEN .. MASK, i.e. bytes 1 .. 11+m
======  =====  ==========  ==========================================================

So a SCAN frame is ``14 + m`` bytes and ``LEN = 9 + m``; a 32-beam scan is 18 bytes.
The CRC check value of ``b"123456789"`` is ``0x29B1``.

Resynchronisation: the decoder scans for SOF; a candidate whose LEN is out of range,
whose CRC does not match, or whose LEN disagrees with BEAMS is rejected and the
search resumes one byte after that SOF, so a corrupted frame costs at most the
frames it overlaps and a SOF value inside a payload cannot desynchronise the stream.
Bytes skipped outside any frame are garbage.
"""

from __future__ import annotations

import binascii
import struct
from dataclasses import dataclass

__all__ = [
    "MAX_BEAMS",
    "SOF",
    "TYPE_SCAN",
    "BadFrame",
    "FrameDecoder",
    "Garbage",
    "ScanFrame",
    "crc16_ccitt",
    "encode_scan",
]

SOF = 0xA5
TYPE_SCAN = 0x01
MAX_BEAMS = 4096
_HEADER = struct.Struct("<BHBHIH")  # SOF, LEN, TYPE, SEQ, TICK, BEAMS
_MIN_LEN = 1  # TYPE only (unknown frame types may be that short)
_MAX_LEN = 9 + MAX_BEAMS // 8


def crc16_ccitt(data: bytes) -> int:
    """CRC-16/CCITT-FALSE of ``data`` (``binascii.crc_hqx`` with init 0xFFFF)."""
    return binascii.crc_hqx(data, 0xFFFF)


@dataclass(frozen=True, slots=True)
class ScanFrame:
    """A decoded SCAN frame.

    Attributes
    ----------
    seq : int
        Sequence number, 0..65535.
    tick_ms : int
        Firmware time, ms (wrapping u32).
    beams : int
        Number of beams.
    mask : int
        Blocked-beam bit mask.
    """

    seq: int
    tick_ms: int
    beams: int
    mask: int


@dataclass(frozen=True, slots=True)
class BadFrame:
    """A frame candidate that failed a check; ``reason`` is ``"crc"`` or ``"length"``."""

    reason: str


@dataclass(frozen=True, slots=True)
class Garbage:
    """``count`` bytes outside any frame."""

    count: int


Event = ScanFrame | BadFrame | Garbage


def encode_scan(seq: int, tick_ms: int, beams: int, mask: int) -> bytes:
    """The SCAN frame for one scan.

    Parameters
    ----------
    seq : int
        Sequence number (taken modulo 65536).
    tick_ms : int
        Firmware time, ms (taken modulo 2**32).
    beams : int
        Number of beams, 1..4096.
    mask : int
        Blocked-beam mask, ``0 <= mask < 2**beams``.
    """
    if not 1 <= beams <= MAX_BEAMS:
        raise ValueError(f"beams: expected 1..{MAX_BEAMS}, got {beams}")
    if not 0 <= mask < 1 << beams:
        raise ValueError(f"mask 0x{mask:X} does not fit in {beams} beams")
    nbytes = (beams + 7) // 8
    body = _HEADER.pack(SOF, 9 + nbytes, TYPE_SCAN, seq & 0xFFFF, tick_ms & 0xFFFFFFFF, beams)
    body += mask.to_bytes(nbytes, "little")
    return body + crc16_ccitt(body[1:]).to_bytes(2, "big")


class FrameDecoder:
    """Incremental decoder: :meth:`feed` bytes, get :class:`ScanFrame` / error events.

    Garbage that directly follows a rejected frame (the rest of that frame) is
    counted in :attr:`garbage_bytes` but not reported as a separate event.
    """

    def __init__(self) -> None:
        self._buf = bytearray()
        self._after_bad = False
        self.frames = 0
        self.crc_errors = 0
        self.length_errors = 0
        self.garbage_bytes = 0
        self.unknown_frames = 0

    def feed(self, data: bytes) -> list[Event]:
        """Consume ``data``; return the events it completes, in order."""
        self._buf += data
        events: list[Event] = []
        buf = self._buf
        garbage = 0
        while True:
            start = buf.find(SOF)
            if start < 0:
                garbage += len(buf)
                buf.clear()
                break
            if start:
                garbage += start
                del buf[:start]
            if len(buf) < 3:
                break
            length = int.from_bytes(buf[1:3], "little")
            if not _MIN_LEN <= length <= _MAX_LEN:
                garbage += 1
                del buf[:1]
                continue
            total = 3 + length + 2
            if len(buf) < total:
                break
            frame = bytes(buf[:total])
            if crc16_ccitt(frame[1:-2]) != int.from_bytes(frame[-2:], "big"):
                self._flush_garbage(events, garbage)
                garbage = 0
                self.crc_errors += 1
                events.append(BadFrame("crc"))
                self._after_bad = True
                del buf[:1]
                continue
            ftype = frame[3]
            if ftype != TYPE_SCAN:
                self._flush_garbage(events, garbage)
                garbage = 0
                self.unknown_frames += 1
                del buf[:total]
                continue
            if length < 9:
                self._reject_length(events, garbage)
                garbage = 0
                del buf[:1]
                continue
            _, _, _, seq, tick, beams = _HEADER.unpack_from(frame)
            if not 1 <= beams <= MAX_BEAMS or length != 9 + (beams + 7) // 8:
                self._reject_length(events, garbage)
                garbage = 0
                del buf[:1]
                continue
            mask = int.from_bytes(frame[12:-2], "little")
            if mask >> beams:
                self._reject_length(events, garbage)
                garbage = 0
                del buf[:1]
                continue
            self._flush_garbage(events, garbage)
            garbage = 0
            self._after_bad = False
            self.frames += 1
            events.append(ScanFrame(seq=seq, tick_ms=tick, beams=beams, mask=mask))
            del buf[:total]
        self._flush_garbage(events, garbage)
        return events

    def _reject_length(self, events: list[Event], garbage: int) -> None:
        self._flush_garbage(events, garbage)
        self.length_errors += 1
        events.append(BadFrame("length"))
        self._after_bad = True

    def _flush_garbage(self, events: list[Event], count: int) -> None:
        if count <= 0:
            return
        self.garbage_bytes += count
        if not self._after_bad:
            events.append(Garbage(count))
