"""The emulator's RTDE codec against the wire format (shared/UR_EMULATOR.md, from ur_rtde 1.6.5)."""

from __future__ import annotations

import struct

import pytest

from imrl_ctrl.ursim import codec


def test_framing_splits_packets_across_and_within_reads() -> None:
    a = codec.frame(codec.V_VERSION)
    b = codec.frame(codec.SETUP_IN, b"input_int_register_0,")
    assert a == b"\x00\x03v" and struct.unpack(">HB", b[:3]) == (len(b), ord("I"))
    f = codec.Framer()
    stream = a + b
    got = list(f.feed(stream[:2])) + list(f.feed(stream[2:7])) + list(f.feed(stream[7:]))
    assert got == [(codec.V_VERSION, b""), (codec.SETUP_IN, b"input_int_register_0,")]
    with pytest.raises(codec.ProtocolError):
        list(codec.Framer().feed(b"\x00\x01U"))


def test_recipe_names_drop_the_trailing_comma_and_unknown_names_are_not_found() -> None:
    names = codec.split_names("timestamp,actual_q,no_such_thing,")
    assert names == ["timestamp", "actual_q", "no_such_thing"]
    rec = codec.Recipe.of(1, names)
    assert rec.types == ("DOUBLE", "VECTOR6D", codec.NOT_FOUND) and not rec.ok
    assert rec.reply() == b"\x01DOUBLE,VECTOR6D,NOT_FOUND"


def test_types_match_the_clients_table_for_the_fields_it_reads() -> None:
    t = codec.NAME_TYPES
    assert t["runtime_state"] == "UINT32" and t["robot_mode"] == "INT32" and t["safety_mode"] == "INT32"
    assert t["robot_status_bits"] == t["safety_status_bits"] == "UINT32"
    assert t["actual_digital_input_bits"] == "UINT64" and t["joint_mode"] == "VECTOR6INT32"
    assert t["actual_tool_accelerometer"] == t["payload_cog"] == t["elbow_position"] == "VECTOR3D"
    assert t["input_int_register_23"] == "INT32" and t["output_double_register_47"] == "DOUBLE"
    assert t["external_force_torque"] == "VECTOR6D"


def test_data_packets_round_trip_in_recipe_order() -> None:
    out = codec.Recipe.of(1, ["timestamp", "actual_q", "runtime_state", "actual_tool_accelerometer"])
    payload = out.pack({"timestamp": 1.5, "actual_q": [1, 2, 3, 4, 5, 6], "runtime_state": 2})
    assert payload[0] == 1 and len(payload) == 1 + 8 + 48 + 4 + 24
    back = out.unpack(payload)
    assert back["timestamp"] == 1.5 and back["actual_q"] == (1, 2, 3, 4, 5, 6) and back["runtime_state"] == 2
    assert back["actual_tool_accelerometer"] == (0.0, 0.0, 0.0)  # a value nobody set reads 0
    # servoJ's input packet: recipe 2, i0 and d0..d10: 3 + 1 + 4 + 88 = 96 bytes framed
    servo = codec.Recipe.of(2, ["input_int_register_0"] + [f"input_double_register_{i}" for i in range(11)])
    framed = codec.frame(codec.DATA, servo.pack({"input_int_register_0": 11, "input_double_register_9": 0.03}))
    assert len(framed) == 96
    with pytest.raises(codec.ProtocolError):
        servo.unpack(b"\x02\x00")
