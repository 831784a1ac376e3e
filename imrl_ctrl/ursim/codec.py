"""The RTDE wire format as a UR controller speaks it (see ``shared/UR_EMULATOR.md``, from ur_rtde
1.6.5's source): ``uint16 size`` (header included) + ``uint8 type``, big-endian payloads.

``Recipe`` is one output or input recipe: its variable names, their types, and ``pack``/``unpack``
of a data packet. Unknown names are ``NOT_FOUND`` (the client refuses the recipe), as on a robot.
"""

from __future__ import annotations

import struct
from collections.abc import Iterator
from dataclasses import dataclass

#: packet types
V_PROTOCOL, V_VERSION, MESSAGE, DATA, SETUP_OUT, SETUP_IN, START, PAUSE = (
    ord(c) for c in ("V", "v", "M", "U", "O", "I", "S", "P")
)
HEADER = struct.Struct(">HB")

#: RTDE type name -> struct format (big-endian)
TYPE_FORMATS = {
    "DOUBLE": "d",
    "INT32": "i",
    "UINT32": "I",
    "UINT64": "Q",
    "UINT8": "B",
    "BOOL": "?",
    "VECTOR6D": "6d",
    "VECTOR3D": "3d",
    "VECTOR6INT32": "6i",
    "VECTOR6UINT32": "6I",
}


def _table() -> dict[str, str]:
    t: dict[str, str] = {}
    v6 = (
        "target_q target_qd target_qdd target_current target_moment actual_q actual_qd actual_current "
        "joint_control_output actual_TCP_pose actual_TCP_speed actual_TCP_force target_TCP_pose target_TCP_speed "
        "joint_temperatures actual_joint_voltage ft_raw_wrench payload_inertia actual_current_as_torque "
        "external_force_torque actual_current_window"
    )
    for n in v6.split():
        t[n] = "VECTOR6D"
    for n in ["actual_tool_accelerometer", "payload_cog", "elbow_position", "elbow_velocity"]:
        t[n] = "VECTOR3D"
    doubles = (
        "timestamp actual_execution_time speed_scaling target_speed_fraction actual_momentum actual_main_voltage "
        "actual_robot_voltage actual_robot_current standard_analog_input0 standard_analog_input1 "
        "standard_analog_output0 standard_analog_output1 payload tool_analog_input0 tool_analog_input1 "
        "tool_output_current tool_temperature speed_slider_fraction standard_analog_output_0 standard_analog_output_1"
    )
    for n in doubles.split():
        t[n] = "DOUBLE"
    for n in ["robot_mode", "safety_mode", "safety_status", "tool_mode", "tool_output_voltage"]:
        t[n] = "INT32"
    t["joint_mode"] = "VECTOR6INT32"
    uint32 = (
        "runtime_state robot_status_bits safety_status_bits tool_analog_input_types output_bit_registers0_to_31 "
        "output_bit_registers32_to_63 speed_slider_mask input_bit_registers0_to_31 input_bit_registers32_to_63 "
        "analog_io_types"
    )
    for n in uint32.split():
        t[n] = "UINT32"
    for n in ["actual_digital_input_bits", "actual_digital_output_bits"]:
        t[n] = "UINT64"
    uint8 = (
        "standard_digital_output_mask standard_digital_output configurable_digital_output_mask "
        "configurable_digital_output tool_digital_output_mask tool_digital_output standard_analog_output_mask "
        "standard_analog_output_type tool_output_mode tool_digital_output0_mode tool_digital_output1_mode"
    )
    for n in uint8.split():
        t[n] = "UINT8"
    for i in range(48):
        t[f"input_int_register_{i}"] = t[f"output_int_register_{i}"] = "INT32"
        t[f"input_double_register_{i}"] = t[f"output_double_register_{i}"] = "DOUBLE"
    for i in range(64, 128):
        t[f"input_bit_register_{i}"] = t[f"output_bit_register_{i}"] = "BOOL"
    return t


NAME_TYPES = _table()
NOT_FOUND = "NOT_FOUND"
IN_USE = "IN_USE"


class ProtocolError(ValueError):
    """A packet that does not follow the wire format."""


def frame(kind: int, payload: bytes = b"") -> bytes:
    """One packet: header (size including itself, type) and payload."""
    return HEADER.pack(HEADER.size + len(payload), kind) + payload


class Framer:
    """Splits a byte stream into (type, payload) packets; keeps a partial packet between feeds."""

    def __init__(self) -> None:
        self._buf = bytearray()

    def feed(self, data: bytes) -> Iterator[tuple[int, bytes]]:
        self._buf += data
        while len(self._buf) >= HEADER.size:
            size, kind = HEADER.unpack_from(self._buf)
            if size < HEADER.size:
                raise ProtocolError(f"packet size {size} is smaller than its header")
            if len(self._buf) < size:
                return
            payload = bytes(self._buf[HEADER.size : size])
            del self._buf[:size]
            yield kind, payload


def split_names(payload: str) -> list[str]:
    """Recipe variable names: comma-separated, the client's trailing comma dropped."""
    names = payload.split(",")
    if names and names[-1] == "":
        names.pop()
    return [n.strip() for n in names]


@dataclass(frozen=True)
class Recipe:
    """A recipe: variable names in the client's order and their RTDE types (``NOT_FOUND`` when unknown)."""

    rid: int
    names: tuple[str, ...]
    types: tuple[str, ...]

    @staticmethod
    def of(rid: int, names: list[str], in_use: frozenset[str] = frozenset()) -> Recipe:
        types = tuple(IN_USE if n in in_use else NAME_TYPES.get(n, NOT_FOUND) for n in names)
        return Recipe(rid, tuple(names), types)

    @property
    def ok(self) -> bool:
        return NOT_FOUND not in self.types and IN_USE not in self.types

    @property
    def _struct(self) -> struct.Struct:
        return struct.Struct(">B" + "".join(TYPE_FORMATS[t] for t in self.types))

    def reply(self) -> bytes:
        """The setup reply's payload: recipe id, then the types, comma-separated."""
        return struct.pack(">B", self.rid) + ",".join(self.types).encode()

    def pack(self, values: dict[str, object]) -> bytes:
        """A data packet's payload: the recipe id and each variable (a missing one reads 0)."""
        flat: list[object] = [self.rid]
        for name, kind in zip(self.names, self.types, strict=True):
            v = values.get(name, 0)
            if kind.startswith("VECTOR"):
                n = 3 if kind == "VECTOR3D" else 6
                seq = list(v) if isinstance(v, (list, tuple)) else [v] * n
                flat.extend(seq[:n])
            else:
                flat.append(v)
        return self._struct.pack(*flat)

    def unpack(self, payload: bytes) -> dict[str, object]:
        """A data packet's payload (recipe id first) as name -> value (vectors as tuples)."""
        st = self._struct
        if len(payload) != st.size:
            raise ProtocolError(f"recipe {self.rid} packet is {len(payload)} bytes, expected {st.size}")
        vals = st.unpack(payload)[1:]
        out: dict[str, object] = {}
        i = 0
        for name, kind in zip(self.names, self.types, strict=True):
            n = 3 if kind == "VECTOR3D" else 6 if kind.startswith("VECTOR") else 1
            out[name] = tuple(vals[i : i + n]) if n > 1 else vals[i]
            i += n
        return out
