"""Codecs of hardware_interface/PROTOCOL.md: round trips, every corruption, refused values."""

import math
import struct
import zlib

import numpy as np
import pytest

from hardware_interface import protocol as P
from stereo_vs import measurement

RNG_SEED = 20261214


def _command(rng, mode=P.Mode.TORQUE):
    limit = np.array(P.TX90_TORQUE_LIMIT)
    torque = rng.uniform(-limit, limit) if mode == P.Mode.TORQUE else np.zeros(6)
    return P.Command(int(rng.integers(0, 2**32)), int(rng.integers(0, 2**32)), mode, torque)


def _status(rng):
    return P.Status(
        session_id=int(rng.integers(0, 2**32)), sequence=int(rng.integers(0, 2**32)),
        command_echo=int(rng.integers(0, 2**32)), robot_time=float(rng.uniform(0, 1e5)),
        q=rng.uniform(-3, 3, 6), qdot=rng.uniform(-7, 7, 6), torque=rng.uniform(-300, 300, 6),
        flags=P.StatusFlag(int(rng.integers(0, 64))),
    )


def _tracker(rng):
    def vector():
        valid = rng.random(2) < 0.7
        return measurement.pack(rng.uniform(0, 640, 2), valid[0], rng.uniform(0, 10),
                                rng.uniform(0, 640, 2), valid[1], rng.uniform(0, 10))

    return P.TrackerFrame(int(rng.integers(0, 2**32)), int(rng.integers(0, 2**32)),
                          vector(), vector())


KINDS = {
    "command": (_command, P.encode_command, P.decode_command, P.COMMAND_SIZE, P.COMMAND_MAGIC),
    "status": (_status, P.encode_status, P.decode_status, P.STATUS_SIZE, P.STATUS_MAGIC),
    "tracker": (_tracker, P.encode_tracker, P.decode_tracker, P.TRACKER_SIZE, P.TRACKER_MAGIC),
}


def test_sizes_match_the_byte_tables_of_protocol_md():
    # 4 magic + 2 version + body + 4 CRC; bodies from the tables in PROTOCOL.md.
    assert P.COMMAND_SIZE == 6 + (4 + 4 + 1 + 6 * 8) + 4 == 67
    assert P.STATUS_SIZE == 6 + (4 + 4 + 4 + 8 + 18 * 8 + 4) + 4 == 178
    assert P.TRACKER_SIZE == 6 + (4 + 4 + 4 * (8 + 8 + 1 + 8)) + 4 == 118


@pytest.mark.parametrize("kind", KINDS)
def test_round_trip(kind):
    make, encode, decode, size, magic = KINDS[kind]
    rng = np.random.default_rng(RNG_SEED)
    for _ in range(50):
        message = make(rng)
        data = encode(message)
        assert len(data) == size and data[:4] == magic
        assert decode(data) == message
        # The CRC is zlib's CRC-32 over everything before it, little-endian.
        assert struct.unpack("<I", data[-4:])[0] == zlib.crc32(data[:-4])


def test_command_bytes_follow_the_table():
    command = P.Command(0x01020304, 7, P.Mode.TORQUE, [1.5, -2, 3, 0, 0, -11])
    data = P.encode_command(command)
    assert data[:6] == b"SVCM\x01\x00"
    assert data[6:10] == bytes([4, 3, 2, 1])  # little-endian session id
    assert struct.unpack_from("<I", data, 10) == (7,)
    assert data[14] == 1
    assert struct.unpack_from("<6d", data, 15) == (1.5, -2.0, 3.0, 0.0, 0.0, -11.0)


def test_tracker_decodes_to_the_measurement_layout():
    target = measurement.pack([101.5, 202.25], True, 1.25, [0, 0], False, 1.25)
    effector = measurement.pack([5, 6], True, 1.0, [7, 8], True, 1.5)
    frame = P.decode_tracker(P.encode_tracker(P.TrackerFrame(3, 4, target, effector)))
    np.testing.assert_array_equal(frame.stereo_pixels("target"), target)
    np.testing.assert_array_equal(frame.stereo_pixels("end_effector"), effector)
    pixels, valid, times = measurement.unpack(frame.stereo_pixels("target"))
    np.testing.assert_array_equal(pixels, [[101.5, 202.25], [0, 0]])
    np.testing.assert_array_equal(valid, [True, False])
    np.testing.assert_array_equal(times, [1.25, 1.25])
    with pytest.raises(ValueError, match="unknown marker"):
        frame.stereo_pixels("elbow")


def _expected_reason_for_flip(position, size):
    if position < 4:
        return P.Reason.BAD_MAGIC
    if position < 6:
        return P.Reason.BAD_VERSION
    return P.Reason.BAD_CHECKSUM


@pytest.mark.parametrize("kind", KINDS)
def test_every_flipped_byte_is_rejected_with_its_reason(kind):
    make, encode, decode, size, _ = KINDS[kind]
    data = encode(make(np.random.default_rng(RNG_SEED)))
    for position in range(size):
        for mask in (0x01, 0x80, 0xFF):
            corrupt = bytearray(data)
            corrupt[position] ^= mask
            with pytest.raises(P.ProtocolError) as caught:
                decode(bytes(corrupt))
            assert caught.value.reason == _expected_reason_for_flip(position, size), position


@pytest.mark.parametrize("kind", KINDS)
def test_truncated_or_extended_datagrams_are_wrong_size(kind):
    make, encode, decode, size, _ = KINDS[kind]
    data = encode(make(np.random.default_rng(RNG_SEED)))
    for length in range(size):
        with pytest.raises(P.WrongSizeError):
            decode(data[:length])
    with pytest.raises(P.WrongSizeError):
        decode(data + b"\x00")


def _reseal(data: bytes) -> bytes:
    return data[:-4] + struct.pack("<I", zlib.crc32(data[:-4]))


@pytest.mark.parametrize("kind", KINDS)
def test_other_kinds_and_versions_are_rejected_even_with_a_valid_crc(kind):
    make, encode, decode, _, _ = KINDS[kind]
    data = encode(make(np.random.default_rng(RNG_SEED)))
    with pytest.raises(P.BadMagicError):
        decode(_reseal(b"XXXX" + data[4:]))
    with pytest.raises(P.BadVersionError):
        decode(_reseal(data[:4] + struct.pack("<H", P.VERSION + 1) + data[6:]))
    for other in KINDS:
        if other != kind:
            other_data = KINDS[other][1](KINDS[other][0](np.random.default_rng(RNG_SEED)))
            with pytest.raises(P.BadMagicError):
                decode(other_data)


def test_sealed_but_meaningless_fields_are_bad_field():
    good = P.encode_command(P.Command(1, 2, P.Mode.TORQUE, [1, 0, 0, 0, 0, 0]))
    unknown_mode = _reseal(good[:14] + b"\x07" + good[15:])
    nan_torque = _reseal(good[:15] + struct.pack("<d", math.nan) + good[23:])
    hold_with_torque = _reseal(good[:14] + bytes([P.Mode.HOLD]) + good[15:])
    for data in (unknown_mode, nan_torque, hold_with_torque):
        with pytest.raises(P.BadFieldError):
            P.decode_command(data)

    status = P.encode_status(_status(np.random.default_rng(RNG_SEED)))
    inf_q = _reseal(status[:26] + struct.pack("<d", math.inf) + status[34:])
    undefined_flag = _reseal(status[:-8] + struct.pack("<I", 1 << 6) + status[-4:])
    for data in (inf_q, undefined_flag):
        with pytest.raises(P.BadFieldError):
            P.decode_status(data)

    tracker = P.encode_tracker(_tracker(np.random.default_rng(RNG_SEED)))
    valid_offset = 6 + 8 + 16  # first sample's valid byte
    bad_valid = _reseal(tracker[:valid_offset] + b"\x02" + tracker[valid_offset + 1 :])
    nan_time = _reseal(
        tracker[: valid_offset + 1] + struct.pack("<d", math.nan) + tracker[valid_offset + 9 :]
    )
    for data in (bad_valid, nan_time):
        with pytest.raises(P.BadFieldError):
            P.decode_tracker(data)


def test_nan_pixels_on_the_wire_arrive_flagged_invalid_and_zeroed():
    frame = P.encode_tracker(P.TrackerFrame(1, 1, measurement.pack([1, 2], True, 0, [3, 4],
                                                                   True, 0), np.zeros(8)))
    nan_pixel = _reseal(frame[:14] + struct.pack("<d", math.nan) + frame[22:])
    decoded = P.decode_tracker(nan_pixel)
    assert np.all(np.isfinite(decoded.target))
    _, valid, _ = measurement.unpack(decoded.target)
    np.testing.assert_array_equal(valid, [False, True])


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_torques_never_encode(bad):
    with pytest.raises(ValueError, match="finite"):
        P.Command(1, 1, P.Mode.TORQUE, [0, 0, bad, 0, 0, 0])


def test_torques_beyond_the_limit_are_refused_at_encode():
    limit = np.array(P.TX90_TORQUE_LIMIT)
    at_limit = P.Command(1, 1, P.Mode.TORQUE, -limit)
    assert P.decode_command(P.encode_command(at_limit)).torque == tuple(-limit)
    for joint in range(6):
        torque = np.zeros(6)
        torque[joint] = limit[joint] * (1 + 1e-9)
        with pytest.raises(ValueError, match="beyond the limit"):
            P.encode_command(P.Command(1, 1, P.Mode.TORQUE, torque))
    # The limit is a parameter.
    small = P.Command(1, 1, P.Mode.TORQUE, [2, 0, 0, 0, 0, 0])
    with pytest.raises(ValueError, match="beyond the limit"):
        P.encode_command(small, torque_limit=[1] * 6)
    with pytest.raises(ValueError, match="positive"):
        P.encode_command(small, torque_limit=[0] * 6)


def test_out_of_range_integers_and_shapes_are_refused():
    with pytest.raises(ValueError, match="session_id"):
        P.Command(2**32, 1, P.Mode.HOLD)
    with pytest.raises(ValueError, match="sequence"):
        P.Command(1, -1, P.Mode.HOLD)
    with pytest.raises(ValueError, match="sequence"):
        P.Command(1, math.inf, P.Mode.HOLD)
    with pytest.raises(ValueError):
        P.Command(1, 1, 9)
    with pytest.raises(ValueError, match="6 entries"):
        P.Command(1, 1, P.Mode.TORQUE, [0] * 5)
    with pytest.raises(ValueError, match="zero torques"):
        P.Command(1, 1, P.Mode.STOP, [1, 0, 0, 0, 0, 0])
    with pytest.raises(ValueError, match="capture time"):
        P.TrackerFrame(1, 1, measurement.pack([1, 1], True, math.nan, [1, 1], True, 0),
                       np.zeros(8))
