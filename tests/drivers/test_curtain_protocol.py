"""The curtain wire format: CRC, framing, and resynchronisation of the decoder."""

from __future__ import annotations

import random

import pytest
from hypothesis import given
from hypothesis import strategies as st

from drivers.curtain.protocol import (
    SOF,
    BadFrame,
    FrameDecoder,
    Garbage,
    ScanFrame,
    crc16_ccitt,
    encode_scan,
)
from drivers.simdev import SimCurtainConfig


def test_crc_is_ccitt_false() -> None:
    """The CRC is CRC-16/CCITT-FALSE: the catalogue check value of b'123456789' is 0x29B1."""
    assert crc16_ccitt(b"123456789") == 0x29B1


def test_frame_layout_matches_the_documented_table() -> None:
    """A 32-beam scan is 18 bytes: SOF, LEN=13, TYPE, SEQ, TICK, BEAMS, 4 mask bytes, CRC."""
    frame = encode_scan(seq=0x1234, tick_ms=0x0A0B0C0D, beams=32, mask=0x0000_00FF)
    assert len(frame) == 18
    assert frame[0] == SOF
    assert frame[1:3] == bytes([13, 0])
    assert frame[3] == 0x01
    assert frame[4:6] == bytes([0x34, 0x12])
    assert frame[6:10] == bytes([0x0D, 0x0C, 0x0B, 0x0A])
    assert frame[10:12] == bytes([32, 0])
    assert frame[12:16] == bytes([0xFF, 0, 0, 0])
    assert int.from_bytes(frame[16:18], "big") == crc16_ccitt(frame[1:16])


scans = st.integers(1, 300).flatmap(
    lambda beams: st.tuples(st.integers(0, 0xFFFF), st.integers(0, 2**32 - 1), st.just(beams),
                            st.integers(0, (1 << beams) - 1))
)


@given(st.lists(scans, min_size=1, max_size=8), st.integers(1, 17))
def test_round_trip_in_any_chunking(frames: list[tuple[int, int, int, int]], chunk: int) -> None:
    """Encoded scans decode to themselves however the byte stream is split."""
    stream = b"".join(encode_scan(*f) for f in frames)
    decoder = FrameDecoder()
    events = []
    for i in range(0, len(stream), chunk):
        events += decoder.feed(stream[i:i + chunk])
    assert events == [ScanFrame(seq=s, tick_ms=t, beams=b, mask=m) for s, t, b, m in frames]


@given(st.lists(scans, min_size=2, max_size=6), st.binary(min_size=1, max_size=60),
       st.integers(0, 2**32 - 1))
def test_resynchronises_after_garbage_and_corruption(
    frames: list[tuple[int, int, int, int]], garbage: bytes, seed: int
) -> None:
    """Garbage between frames and one corrupted frame cost only that frame."""
    rng = random.Random(seed)
    encoded = [bytearray(encode_scan(*f)) for f in frames]
    victim = rng.randrange(len(encoded))
    encoded[victim][rng.randrange(1, len(encoded[victim]))] ^= 1 << rng.randrange(8)
    where = rng.randrange(len(encoded) + 1)
    parts = [bytes(e) for e in encoded]
    parts.insert(where, garbage + bytes([SOF]) if rng.random() < 0.5 else garbage)
    decoder = FrameDecoder()
    # Zero padding longer than any frame resolves a candidate still waiting for bytes
    # (as the next scans would on a live line).
    events = decoder.feed(b"".join(parts)) + decoder.feed(bytes(600))
    got = [e for e in events if isinstance(e, ScanFrame)]
    assert got == [ScanFrame(*f) for i, f in enumerate(frames) if i != victim]
    assert any(isinstance(e, BadFrame | Garbage) for e in events)
    assert decoder.garbage_bytes >= len(garbage)


def test_sof_inside_a_payload_does_not_desynchronise() -> None:
    """A mask full of 0xA5 bytes decodes like any other."""
    mask = int.from_bytes(bytes([SOF]) * 4, "little")
    stream = encode_scan(1, 2, 32, mask) + encode_scan(2, 3, 32, mask)
    events = FrameDecoder().feed(b"\xa5\xa5" + stream)
    assert [e for e in events if isinstance(e, ScanFrame)] == [
        ScanFrame(1, 2, 32, mask), ScanFrame(2, 3, 32, mask)]


def test_valid_crc_with_inconsistent_length_is_a_length_error() -> None:
    """A frame whose CRC checks but whose LEN disagrees with BEAMS is rejected, not decoded."""
    good = bytearray(encode_scan(7, 0, 16, 0b11))  # 16 beams -> 2 mask bytes, LEN 11
    good[10:12] = (24).to_bytes(2, "little")  # claim 24 beams (3 mask bytes)
    good[-2:] = crc16_ccitt(bytes(good[1:-2])).to_bytes(2, "big")
    decoder = FrameDecoder()
    events = decoder.feed(bytes(good) + encode_scan(8, 0, 16, 0b111))
    assert BadFrame("length") in events
    assert [e for e in events if isinstance(e, ScanFrame)] == [ScanFrame(8, 0, 16, 0b111)]
    assert decoder.length_errors == 1


def test_every_curtain_backend_takes_as_many_beams_as_a_frame_carries() -> None:
    """The curtain configs' beam limit is the frame format's: 4096 beams configure and
    round-trip through a frame; 4097 is refused by the config and by the encoder."""
    mask = (1 << 4096) - 1
    frame = encode_scan(1, 2, 4096, mask)
    assert FrameDecoder().feed(frame) == [ScanFrame(1, 2, 4096, mask)]
    assert SimCurtainConfig(beams=4096).beams == 4096
    with pytest.raises(ValueError, match=r"^curtain config 'beams': expected an integer in "
                       r"1\.\.4096, got 4097$"):
        SimCurtainConfig(beams=4097)
    with pytest.raises(ValueError, match="beams"):
        encode_scan(1, 2, 4097, 0)
