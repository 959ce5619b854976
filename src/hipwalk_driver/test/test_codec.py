"""Frame codec: known answers, shared vectors, and properties (hypothesis)."""
from __future__ import annotations

from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hipwalk_driver.core import codec as C

VECTORS = Path(__file__).resolve().parents[3] / "firmware" / "test" / "vectors.txt"


def bitwise_crc16_ccitt_false(data: bytes) -> int:
    """Reference CRC written from the definition (poly 0x1021, init 0xFFFF), bit by bit."""
    crc = 0xFFFF
    for byte in data:
        for bit in range(7, -1, -1):
            feedback = ((crc >> 15) ^ (byte >> bit)) & 1
            crc = ((crc << 1) & 0xFFFF) ^ (0x1021 if feedback else 0)
    return crc


def reference_cobs_decode(piece: bytes) -> bytes | None:
    """COBS decoding from the paper's description, None if malformed."""
    out, i = [], 0
    while i < len(piece):
        code = piece[i]
        if code == 0 or i + code > len(piece):
            return None
        out.extend(piece[i + 1:i + code])
        i += code
        if code < 0xFF and i < len(piece):
            out.append(0)
    return bytes(out) if piece else None


def crc_is_right(piece: bytes) -> bool:
    raw = reference_cobs_decode(piece)
    if raw is None or len(raw) < 3:
        return False
    return bitwise_crc16_ccitt_false(raw[:-2]) == int.from_bytes(raw[-2:], "big")


# --- known answers -------------------------------------------------------------

def test_crc_check_value_of_the_catalogue():
    assert C.crc16_ccitt_false(b"123456789") == 0x29B1
    assert C.crc16_ccitt_false(b"") == 0xFFFF
    assert bitwise_crc16_ccitt_false(b"123456789") == 0x29B1  # the reference agrees


@pytest.mark.parametrize("data, encoded", [
    (b"\x00", b"\x01\x01"),
    (b"\x00\x00", b"\x01\x01\x01"),
    (b"\x00\x11\x00", b"\x01\x02\x11\x01"),
    (b"\x11\x22\x00\x33", b"\x03\x11\x22\x02\x33"),
    (b"\x11\x22\x33\x44", b"\x05\x11\x22\x33\x44"),
    (b"\x11\x00\x00\x00", b"\x02\x11\x01\x01\x01"),
    (bytes(range(1, 255)), b"\xff" + bytes(range(1, 255))),
    (bytes(range(0, 255)), b"\x01\xff" + bytes(range(1, 255))),
    (bytes(range(1, 256)), b"\xff" + bytes(range(1, 255)) + b"\x02\xff"),
    (bytes(range(2, 256)) + b"\x00", b"\xff" + bytes(range(2, 256)) + b"\x01\x01"),
])
def test_cobs_matches_the_published_examples(data, encoded):
    assert C.cobs_encode(data) == encoded
    assert C.cobs_decode(encoded) == data


def test_a_valid_frame_has_zero_crc_residue_and_no_inner_zero():
    wire = C.encode(C.SensorFrame(7, 7000, 1, 0, 0, 0, 6, ((0, 0, 0, 0), (1023, 0, 0, 1023))))
    assert wire.count(0) == 1 and wire[-1] == 0
    raw = reference_cobs_decode(wire[:-1])
    assert bitwise_crc16_ccitt_false(raw) == 0  # CRC sent MSB first: residue 0
    # 2 legs: 20-byte header + 2 x 8 counts + 2 CRC = 38, + 1 COBS code + 1 delimiter.
    assert len(wire) == 40 == C.wire_size(C.SENSOR_TYPE, 2)


def test_encode_refuses_out_of_range_fields():
    with pytest.raises(ValueError, match="setpoint"):
        C.encode(C.CommandFrame(0, 0, 1, 1, (70000,)))
    with pytest.raises(ValueError, match="legs"):
        C.encode(C.CommandFrame(0, 0, 1, 1, ()))
    with pytest.raises(ValueError, match="heartbeat"):
        C.encode(C.CommandFrame(0, 256, 1, 1, (1,)))


def read_vectors() -> list[tuple[str, bytes]]:
    out = []
    for line in VECTORS.read_text().splitlines():
        if line.strip() and not line.startswith("#"):
            text, wire = line.split(" wire=")
            out.append((text, bytes.fromhex(wire)))
    return out


def test_python_reproduces_every_shared_vector_both_ways():
    vectors = read_vectors()
    assert len(vectors) >= 15
    for text, wire in vectors:
        decoder = C.FrameDecoder(skip_partial=False)
        frames = decoder.feed(wire)
        if text.startswith("error"):
            reason = text.split("reason=")[1]
            assert frames == [] and decoder.errors[reason] == 1, text
        else:
            assert C.encode(C.from_text(text)) == wire, text  # fields -> wire
            assert [C.to_text(f) for f in frames] == [text]   # wire -> fields


# --- properties ------------------------------------------------------------------

u8 = st.integers(0, 0xFF)
u16 = st.integers(0, 0xFFFF)
u32 = st.integers(0, 0xFFFFFFFF)
legs = st.integers(1, C.MAX_LEGS)

sensor_frames = legs.flatmap(lambda n: st.builds(
    C.SensorFrame, u32, u32, u8, u8, u8, u16, u32,
    st.lists(st.tuples(u16, u16, u16, u16), min_size=n, max_size=n).map(tuple)))
command_frames = legs.flatmap(lambda n: st.builds(
    C.CommandFrame, u32, u8, u8, u8, st.lists(u16, min_size=n, max_size=n).map(tuple)))
config_frames = legs.flatmap(lambda n: st.builds(
    C.ConfigFrame, u32, u16, u16, st.lists(st.tuples(u16, u16, u16), min_size=n,
                                           max_size=n).map(tuple)))
frames = st.one_of(sensor_frames, command_frames, config_frames)


@given(frames)
def test_encode_then_decode_is_the_identity(frame):
    wire = C.encode(frame)
    assert wire.index(0) == len(wire) - 1  # the only zero is the delimiter
    assert len(wire) == C.wire_size(C.frame_type(frame), C.frame_legs(frame))
    assert C.decode_frame(wire[:-1]) == frame
    assert C.from_text(C.to_text(frame)) == frame


@given(st.binary(max_size=600))
def test_cobs_round_trip_and_no_zero(data):
    encoded = C.cobs_encode(data)
    assert 0 not in encoded
    assert len(encoded) <= len(data) + len(data) // 254 + 1
    assert C.cobs_decode(encoded) == data


@settings(max_examples=300, suppress_health_check=[HealthCheck.too_slow])
@given(st.binary(max_size=2000), st.lists(st.integers(1, 64), max_size=40))
def test_random_bytes_never_crash_and_never_yield_a_frame_with_a_wrong_crc(data, cuts):
    decoder = C.FrameDecoder(skip_partial=False)
    got = []
    for chunk in split(data, cuts):
        got += decoder.feed(chunk)
    # Independently: every complete piece whose CRC (bitwise, here) is wrong is refused,
    # and what is yielded is exactly the pieces that pass.
    pieces = [p for p in data.split(b"\x00")[:-1] if p]
    expected = []
    for piece in pieces:
        if not crc_is_right(piece) or len(piece) > C.MAX_ENCODED_SIZE:
            with pytest.raises(C.FrameError):
                C.decode_frame(piece)
            continue
        try:
            expected.append(C.decode_frame(piece))
        except C.FrameError as exc:
            assert exc.reason in ("version", "type", "length")
    assert got == expected
    assert sum(decoder.errors.values()) + len(got) <= len(pieces) + 1


def split(data: bytes, cuts: list[int]) -> list[bytes]:
    """``data`` in consecutive chunks of the given sizes (the rest in one)."""
    out, i = [], 0
    for size in cuts:
        out.append(data[i:i + size])
        i += size
    out.append(data[i:])
    return out


@settings(max_examples=200)
@given(st.binary(max_size=300), st.lists(frames, min_size=2, max_size=6),
       st.lists(st.integers(1, 50), max_size=30))
def test_after_garbage_the_next_valid_frame_is_found(garbage, sent, cuts):
    stream = garbage + b"".join(C.encode(f) for f in sent)
    decoder = C.FrameDecoder(skip_partial=False)
    got = []
    for chunk in split(stream, cuts):
        got += decoder.feed(chunk)
    # Garbage can only spoil the frame it runs into: every later frame is found, in order.
    assert got[-(len(sent) - 1):] == sent[1:]
    if garbage == b"" or garbage.endswith(b"\x00"):
        assert got[-len(sent):] == sent
    assert len(got) <= len(sent) + garbage.count(0)


def test_a_stream_without_delimiters_does_not_grow_the_buffer():
    decoder = C.FrameDecoder(skip_partial=False)
    frame = C.SensorFrame(1, 2, 0, 0, 0, 0, 0, ((1, 2, 3, 4),))
    assert decoder.feed(b"\x55" * 100_000) == []
    assert len(decoder._buffer) <= C.MAX_ENCODED_SIZE
    assert decoder.feed(b"\x00" + C.encode(frame)) == [frame]
    assert decoder.errors["length"] == 1


def test_a_receiver_joining_mid_frame_drops_the_tail_silently():
    wire = C.encode(C.CommandFrame(3, 1, 1, 1, (2048,)))
    decoder = C.FrameDecoder()  # skip_partial: the first piece may be a tail
    assert decoder.feed(wire[5:] + wire) == [C.decode_frame(wire[:-1])]
    assert sum(decoder.errors.values()) == 0
