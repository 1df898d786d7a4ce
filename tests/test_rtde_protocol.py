"""RTDE wire format: header, big-endian fields, recipes, reassembly from a byte stream."""

from __future__ import annotations

import struct

import pytest

from cfpc_mj.rtde import protocol as P


def test_header_counts_itself_and_is_big_endian():
    pkg = P.pack(P.REQUEST_PROTOCOL_VERSION, struct.pack(">H", 2))
    assert pkg == bytes([0x00, 0x05, 86, 0x00, 0x02])


def test_version_reply_is_four_uint32():
    pkg = P.version_reply(5, 15, 0, 11)
    assert len(pkg) == 3 + 16
    assert struct.unpack(">HB4I", pkg) == (19, ord("v"), 5, 15, 0, 11)


def test_doubles_are_big_endian_ieee754():
    r = P.Recipe(1, ("timestamp",), ("DOUBLE",))
    body = r.pack([1.0])
    assert body == bytes([1, 0x3F, 0xF0, 0, 0, 0, 0, 0, 0])


def test_recipe_round_trip_all_types():
    names = ("a", "b", "c", "d", "e", "f", "g", "h")
    types = ("DOUBLE", "VECTOR6D", "VECTOR3D", "INT32", "UINT32", "UINT64", "VECTOR6INT32", "BOOL")
    r = P.Recipe(3, names, types)
    vals = [0.5, [1, 2, 3, 4, 5, 6], [7, 8, 9], -4, 2**32 - 1, 2**63, [253] * 6, True]
    body = r.pack(vals)
    assert len(body) == 1 + 8 + 48 + 24 + 4 + 4 + 8 + 24 + 1
    out = r.unpack(body)
    assert out["a"] == 0.5 and out["b"] == (1, 2, 3, 4, 5, 6) and out["d"] == -4 and out["f"] == 2**63
    with pytest.raises(ValueError):
        P.Recipe(4, names, types).unpack(body)  # wrong recipe id


def test_vector_width_is_checked():
    with pytest.raises(ValueError):
        P.Recipe(1, ("q",), ("VECTOR6D",)).pack([[1, 2, 3]])


def test_names_drop_ur_rtde_trailing_comma():
    assert P.split_names(b"timestamp,actual_q,") == ["timestamp", "actual_q"]
    freq, names = P.parse_setup_outputs(struct.pack(">d", 500.0) + b"timestamp,actual_q,")
    assert freq == 500.0 and names == ["timestamp", "actual_q"]


def test_types_table():
    assert P.output_type("actual_q") == "VECTOR6D"
    assert P.output_type("ft_raw_wrench") == "VECTOR6D"
    assert P.output_type("actual_tool_accelerometer") == "VECTOR3D"
    assert P.output_type("actual_digital_input_bits") == "UINT64"
    assert P.output_type("robot_mode") == "INT32"
    assert P.output_type("joint_mode") == "VECTOR6INT32"
    assert P.output_type("runtime_state") == "UINT32"
    assert P.output_type("output_int_register_43") == "INT32"
    assert P.output_type("output_double_register_12") == "DOUBLE"
    assert P.output_type("output_int_register_48") is None
    assert P.output_type("no_such_thing") is None
    assert P.input_type("input_int_register_0") == "INT32"
    assert P.input_type("input_double_register_17") == "DOUBLE"
    assert P.input_type("external_force_torque") == "VECTOR6D"
    assert P.input_type("actual_q") is None  # outputs are not inputs


def test_reader_reassembles_split_and_joined_packages():
    a = P.pack(P.CONTROL_PACKAGE_START)
    b = P.version_reply(5, 15, 0, 11)
    c = P.text_message("hello")
    stream = a + b + c
    rd = P.PackageReader()
    got = []
    for i in range(0, len(stream), 2):  # two bytes at a time
        got += rd.feed(stream[i:i + 2])
    assert [t for t, _ in got] == [ord("S"), ord("v"), ord("M")]
    assert got[2][1] == bytes([5]) + b"hello" + bytes([13]) + b"cfpc-emulator" + bytes([3])
    with pytest.raises(ValueError):
        P.PackageReader().feed(b"\x00\x01U")
