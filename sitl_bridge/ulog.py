"""ULog, the file format of PX4's logger, as bytes: pure encoders of its header and messages, no I/O.

The layout (PX4's ``src/modules/logger``, "ULog File Format" in PX4's guide): a 16-byte header (``ULog`` magic,
version 1, the start's timestamp in microseconds), then messages of ``uint16 size, uint8 type, payload``, all
little-endian. The definitions come first -- flag bits ``B``, formats ``F`` (``name:type field;type field;...``),
information ``I`` and parameters ``P`` (``uint8 key length, "type name", value``) -- and the data section starts at
the first subscription ``A`` (``uint8 multi_id, uint16 msg_id, name``); then data ``D`` (``uint16 msg_id``, the
fields packed in their format's order, no implicit padding, the first ``uint64_t timestamp``), logged text ``L``
(``uint8 level`` as the ASCII digit of the syslog level, ``uint64 timestamp``, the text), parameter changes ``P`` and
sync markers ``S``.

A ``Topic`` is a format: its fields, their ``struct`` codes, and an encoder of one sample to a ``D`` message.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field

MAGIC = b"ULog\x01\x12\x35"
VERSION = 1
SYNC_MAGIC = bytes([0x2F, 0x73, 0x13, 0x20, 0x25, 0x0C, 0xBB, 0x12])
TYPES = {"int8_t": "b", "uint8_t": "B", "int16_t": "h", "uint16_t": "H", "int32_t": "i", "uint32_t": "I",
         "int64_t": "q", "uint64_t": "Q", "float": "f", "double": "d", "bool": "?", "char": "c"}
"""ULog's basic types and their ``struct`` codes."""
LEVELS = {"emergency": 0, "alert": 1, "critical": 2, "error": 3, "warning": 4, "notice": 5, "info": 6, "debug": 7}
"""Syslog levels, as MAVLink's MAV_SEVERITY numbers them and ``L`` messages carry them (as ASCII digits)."""


def header(timestamp_us: int) -> bytes:
    """The file's first 16 bytes."""
    return MAGIC + bytes([VERSION]) + struct.pack("<Q", timestamp_us)


def message(kind: str, payload: bytes) -> bytes:
    """One message of type ``kind`` (one ASCII letter)."""
    if len(payload) > 0xFFFF:
        raise ValueError(f"a ULog message holds at most 65535 bytes, got {len(payload)}")
    return struct.pack("<HB", len(payload), ord(kind)) + payload


def flag_bits() -> bytes:
    """``B``: no compatible or incompatible flags, no appended data."""
    return message("B", bytes(16) + struct.pack("<3Q", 0, 0, 0))


def _key_value(key: str, value: bytes) -> bytes:
    k = key.encode()
    if len(k) > 255:
        raise ValueError(f"a ULog key is at most 255 bytes: {key!r}")
    return bytes([len(k)]) + k + value


def info(name: str, value: str | int | float, kind: str | None = None) -> bytes:
    """``I``: a string (``char[len]``), an integer (``int32_t`` unless ``kind`` says another of ``TYPES``) or a
    ``float``."""
    if isinstance(value, str):
        data = value.encode()
        return message("I", _key_value(f"char[{len(data)}] {name}", data))
    kind = kind or ("int32_t" if isinstance(value, int) else "float")
    return message("I", _key_value(f"{kind} {name}", struct.pack("<" + TYPES[kind], value)))


def parameter(name: str, value: int | float) -> bytes:
    """``P``: an ``int32_t`` or ``float`` parameter (in the definitions, or a change in the data section)."""
    if isinstance(value, int) and not isinstance(value, bool):
        return message("P", _key_value(f"int32_t {name}", struct.pack("<i", value)))
    return message("P", _key_value(f"float {name}", struct.pack("<f", float(value))))


def subscription(msg_id: int, name: str, multi_id: int = 0) -> bytes:
    """``A``: topic ``name`` instance ``multi_id`` logged as ``msg_id``."""
    return message("A", struct.pack("<BH", multi_id, msg_id) + name.encode())


def logged_text(level: int, timestamp_us: int, text: str) -> bytes:
    """``L``: text at syslog ``level`` (0 emergency .. 7 debug), as PX4 logs its STATUSTEXTs."""
    return message("L", struct.pack("<BQ", ord("0") + min(max(int(level), 0), 7), timestamp_us) + text.encode())


def sync() -> bytes:
    """``S``: a marker a reader of a damaged file can resynchronise at."""
    return message("S", SYNC_MAGIC)


@dataclass(frozen=True)
class Topic:
    """A logged topic's format: ``fields`` of (ULog type, name), the type with ``[N]`` for an array; the first
    field is ``uint64_t timestamp``. ``interval_ms``: how often it is logged (0: at every change). Trailing
    ``_padding`` fields are in the format but not in the data (as PX4 writes them, and as pyulog reads them)."""

    name: str
    fields: tuple[tuple[str, str], ...]
    interval_ms: int = 0
    _struct: struct.Struct = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not self.fields or self.fields[0] != ("uint64_t", "timestamp"):
            raise ValueError(f"topic {self.name}: the first field must be uint64_t timestamp")
        codes = []
        for kind, _ in self.data_fields:
            base, _, count = kind.partition("[")
            if base not in TYPES:
                raise ValueError(f"topic {self.name}: unknown ULog type {kind!r}")
            n = int(count.rstrip("]")) if count else 1
            codes.append(f"{n}s" if base == "char" else f"{n}{TYPES[base]}")
        object.__setattr__(self, "_struct", struct.Struct("<" + "".join(codes)))

    @property
    def data_fields(self) -> tuple[tuple[str, str], ...]:
        """The fields a sample carries: all but the trailing padding."""
        n = len(self.fields)
        while n and self.fields[n - 1][1].startswith("_padding"):
            n -= 1
        return self.fields[:n]

    @property
    def size(self) -> int:
        """Bytes of one sample."""
        return self._struct.size

    def format(self) -> bytes:
        """``F``: this topic's format message."""
        return message("F", f"{self.name}:{''.join(f'{kind} {name};' for kind, name in self.fields)}".encode())

    def pack(self, sample: dict) -> bytes:
        """The fields of ``sample`` (name -> value; an array a sequence; a missing field zero) packed in order."""
        values = []
        for kind, name in self.data_fields:
            value = sample.get(name, 0)
            base, _, count = kind.partition("[")
            if base == "char":
                values.append(value if isinstance(value, bytes) else str(value or "").encode())
            elif count:
                n = int(count.rstrip("]"))
                seq = list(value) if value is not None and not isinstance(value, (int, float)) else [value or 0] * n
                values.extend((seq + [0] * n)[:n])
            else:
                values.append(value)
        return self._struct.pack(*values)

    def data(self, msg_id: int, sample: dict) -> bytes:
        """``D``: one sample of this topic, subscribed as ``msg_id``."""
        return message("D", struct.pack("<H", msg_id) + self.pack(sample))
