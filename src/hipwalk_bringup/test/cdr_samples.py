"""Hand-written CDR encodings of hipwalk messages, for the bag tests.

Written from the OMG CDR rules (little-endian encapsulation ``00 01 00 00``,
each primitive aligned to its size, at most 8, counted from the end of the
4-byte encapsulation header; strings as uint32 length incl. the NUL), not
with the library that writes the bags, so a round trip through a bag and an
independent reader checks the bytes and not one library against itself.
"""
from __future__ import annotations

import struct

_FORMATS = {"int32": "<i", "uint32": "<I", "float64": "<d", "bool": "<?"}


class _Cdr:
    def __init__(self) -> None:
        self.body = bytearray()

    def _align(self, size: int) -> None:
        while len(self.body) % min(size, 8):
            self.body.append(0)

    def put(self, kind: str, value) -> "_Cdr":
        if kind == "string":
            data = value.encode() + b"\0"
            self.put("uint32", len(data))
            self.body += data
            return self
        fmt = _FORMATS[kind]
        self._align(struct.calcsize(fmt))
        self.body += struct.pack(fmt, value)
        return self

    def header(self, stamp_ns: int, frame_id: str) -> "_Cdr":
        return (self.put("int32", stamp_ns // 1_000_000_000)
                .put("uint32", stamp_ns % 1_000_000_000).put("string", frame_id))

    def bytes(self) -> bytes:
        return b"\x00\x01\x00\x00" + bytes(self.body)


def hip_sensors(stamp_ns: int, sequence: int, p1: float, p2: float, piston: float, knee: float,
                frame_id: str = "hip") -> bytes:
    cdr = _Cdr().header(stamp_ns, frame_id).put("uint32", sequence)
    for value in (p1, p2, piston, knee):
        cdr.put("float64", value)
    return cdr.bytes()


def hip_torque(stamp_ns: int, sequence: int, *, torque: float, theta1d: float, theta1: float,
               error: float, dtheta1: float, theta2: float, s: float, phi: float, gain: float,
               saturated: bool = False, frame_id: str = "hip") -> bytes:
    cdr = _Cdr().header(stamp_ns, frame_id).put("uint32", sequence)
    for value in (torque, theta1d, theta1, error, dtheta1, theta2, s, phi, gain):
        cdr.put("float64", value)
    return cdr.put("bool", saturated).bytes()


def force_state(stamp_ns: int, sequence: int, *, desired: float, measured: float, s: float,
                phi: float, p1: float = 3e5, p2: float = 3e5, valve_saturated: bool = False,
                frame_id: str = "hip") -> bytes:
    cdr = _Cdr().header(stamp_ns, frame_id).put("uint32", sequence)
    for value in (desired, measured, measured - desired, s, phi):
        cdr.put("float64", value)
    cdr.put("bool", abs(s) <= phi).put("bool", False).put("bool", valve_saturated)
    return cdr.put("float64", p1).put("float64", p2).bytes()


def clock(stamp_ns: int) -> bytes:
    return _Cdr().put("int32", stamp_ns // 1_000_000_000).put(
        "uint32", stamp_ns % 1_000_000_000).bytes()
