"""The frame datagram and the command line at their edges, against the layout written
here by hand from docs/streaming.md: ``<4sHHQQdib3x`` header (magic, version, flags,
seq, send_ns, t, module, swing_side, padding), then 11 pose and optionally 12 joint
little-endian doubles."""

from __future__ import annotations

import re
import struct

import numpy as np
import pytest

from harmonic_gait.realtime.protocol import (
    Command,
    CommandError,
    FrameEncoder,
    ProtocolError,
    decode_frame,
    encode_frame,
    parse_command,
)

LAYOUT = struct.Struct("<4sHHQQdib3x")  # 40 bytes, docs/streaming.md
POSE = np.linspace(-1.0, 1.0, 11)
JOINTS = np.linspace(0.1, 1.2, 12)


def header(data: bytes) -> tuple:
    return LAYOUT.unpack_from(data, 0)


def test_send_ns_defaults_to_zero_and_flags_say_whether_joints_follow() -> None:
    plain = encode_frame(7, 1.5, 3, -1, POSE)
    assert len(plain) == 40 + 8 * 11
    magic, version, flags, seq, send_ns, t, module, side = header(plain)
    assert (magic, version, flags, seq, send_ns, t, module, side) == (
        b"HGF1",
        1,
        0,
        7,
        0,
        1.5,
        3,
        -1,
    )
    assert struct.unpack_from("<11d", plain, 40) == tuple(POSE)
    full = encode_frame(8, 2.0, 4, 1, POSE, JOINTS, send_ns=123)
    assert len(full) == 40 + 8 * 23
    assert header(full)[2] == 1 and header(full)[4] == 123
    assert struct.unpack_from("<12d", full, 128) == tuple(JOINTS)
    assert decode_frame(plain).flags == 0 and decode_frame(full).flags == 1
    assert decode_frame(full).send_ns == 123 and decode_frame(plain).send_ns == 0
    assert FrameEncoder().encode(1, 0.0, 0, 1, POSE).tobytes()[16:24] == bytes(8)


@pytest.mark.parametrize("module", [-(2**31), 2**31 - 1, 0])
def test_module_fills_an_int32(module: int) -> None:
    assert decode_frame(encode_frame(0, 0.0, module, 1, POSE)).module == module


@pytest.mark.parametrize("module", [-(2**31) - 1, 2**31])
def test_module_outside_int32_is_refused(module: int) -> None:
    with pytest.raises(ProtocolError, match=rf"^module = {module} does not fit an int32$"):
        encode_frame(0, 0.0, module, 1, POSE)


def test_shape_errors_name_what_was_given() -> None:
    with pytest.raises(ProtocolError) as info:
        encode_frame(0, 0.0, 0, 1, list(POSE))
    assert str(info.value) == "pose has shape list, expected (11,)"
    with pytest.raises(ProtocolError) as info:
        encode_frame(0, 0.0, 0, 1, POSE, joints=list(JOINTS))
    assert str(info.value) == "joints has shape list, expected (12,) or None"
    with pytest.raises(ProtocolError) as info:
        encode_frame(0, 0.0, 0, 1, POSE, joints=np.zeros(11))
    assert str(info.value) == "joints has shape (11,), expected (12,) or None"


def _datagram(flags: int, n_doubles: int) -> bytes:
    return LAYOUT.pack(b"HGF1", 1, flags, 1, 0, 0.0, 0, 1) + bytes(8 * n_doubles)


def test_a_header_alone_or_less_is_refused_with_the_sizes() -> None:
    with pytest.raises(ProtocolError) as info:
        decode_frame(_datagram(0, 0)[:39])
    assert str(info.value) == (
        "datagram of 39 bytes is shorter than the 40-byte header (frames are 128 or 224 bytes)"
    )
    with pytest.raises(ProtocolError) as info:
        decode_frame(_datagram(0, 0))
    assert str(info.value) == "datagram of 40 bytes, expected 128 (without joints, flags 0x0000)"
    with pytest.raises(ProtocolError) as info:
        decode_frame(_datagram(1, 11))
    assert str(info.value) == "datagram of 128 bytes, expected 224 (with joints, flags 0x0001)"


def test_decoded_arrays_are_independent_float64_copies() -> None:
    data = bytearray(encode_frame(3, 0.5, 1, 1, POSE, JOINTS))
    frame = decode_frame(data)
    data[40:48] = struct.pack("<d", 99.0)
    assert frame.pose[0] == POSE[0] and frame.pose.dtype == np.float64
    assert frame.joints is not None and frame.joints.dtype == np.float64
    np.testing.assert_array_equal(frame.joints, JOINTS)


def test_command_text_form() -> None:
    assert str(Command("stop")) == "stop"
    assert str(Command("speed", 0.1)) == "speed 0.1"
    assert str(Command("turn", -0.25)) == "turn -0.25"
    assert str(parse_command("SPEED 0.2")) == "speed 0.2"


@pytest.mark.parametrize("kind", [str, bytes])
def test_a_command_line_of_512_is_read_and_513_refused(kind) -> None:
    line = "ping" + " " * 508
    assert parse_command(kind(line, "utf-8") if kind is bytes else line) == Command("ping")
    unit = "bytes" if kind is bytes else "characters"
    with pytest.raises(CommandError, match=rf"^command of 513 {unit}, at most 512$"):
        parse_command(kind(line + " ", "utf-8") if kind is bytes else line + " ")


@pytest.mark.parametrize("text", ['{"cmd": 5}', '{"cmd": null}', '{"value": 0.1}'])
def test_json_without_a_string_cmd_is_refused_with_the_rule(text: str) -> None:
    with pytest.raises(CommandError) as info:
        parse_command(text)
    assert str(info.value) == 'JSON command must be an object with a string "cmd" field'


def test_utf8_bytes_and_their_errors() -> None:
    assert parse_command(b"stop\n") == Command("stop")
    with pytest.raises(CommandError, match=re.escape("command is not UTF-8 text")):
        parse_command(b"\xff\xfe")
