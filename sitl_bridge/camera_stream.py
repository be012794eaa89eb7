"""The depth camera's UDP stream: a small binary format, split by rows over datagrams.

Each datagram is self-contained: a 52-byte little-endian header, then ``row_count`` rows of depth in
millimetres (uint16, row-major; the clip range where nothing is hit; values are clipped to 65535). A frame is
complete when all its rows have arrived; see docs/camera_stream.md.

    offset size field
    0      4    magic b"DPTH"
    4      1    version (1)
    5      1    encoding (1 = uint16 millimetres)
    6      1    vehicle id (0-based)
    7      1    flags: bit 0 ``FLAG_COLLIDED`` (the vehicle has crashed into something, at or before
                capture: the simulator's own verdict, which no MAVLink message carries); others 0
    8      4    frame counter (uint32, per vehicle, from 0)
    12     8    time_boot_us at capture (uint64, the autopilot's clock)
    20     2    width, pixels
    22     2    height, pixels
    24     2    first row in this datagram
    26     2    rows in this datagram
    28     24   pose at capture, float32: north, east, down (m, local NED), roll, pitch, yaw (rad)
"""

from __future__ import annotations

import struct
import time
from dataclasses import dataclass

import numpy as np

MAGIC = b"DPTH"
VERSION = 1
ENCODING_UINT16_MM = 1
HEADER = struct.Struct("<4sBBBBIQHHHH6f")
FLAG_COLLIDED = 0x01
MAX_DATAGRAM_BYTES = 1472
"""Datagrams stay within one Ethernet MTU (1500 - IP and UDP headers)."""


@dataclass
class DepthFrame:
    vehicle_id: int
    frame: int
    time_boot_us: int
    depth_m: np.ndarray  # (height, width) float32 metres (the clip range where nothing is hit)
    pose: tuple[float, float, float, float, float, float]  # north, east, down, roll, pitch, yaw
    received_s: float = 0.0  # receiver's time.monotonic() when the last datagram arrived
    flags: int = 0

    @property
    def collided(self) -> bool:
        """The simulator says the vehicle has crashed into something (``FLAG_COLLIDED``)."""
        return bool(self.flags & FLAG_COLLIDED)


def encode_frame(vehicle_id: int, frame: int, time_boot_us: int, depth_m: np.ndarray, pose,
                 max_datagram: int = MAX_DATAGRAM_BYTES, flags: int = 0) -> list[bytes]:
    """Depth (H, W) metres -> datagrams."""
    height, width = depth_m.shape
    mm = np.clip(np.rint(np.nan_to_num(depth_m, nan=0.0, posinf=0.0) * 1000.0), 0, 65535).astype("<u2")
    rows_per = max(1, (max_datagram - HEADER.size) // (2 * width))
    out = []
    for r0 in range(0, height, rows_per):
        rows = min(rows_per, height - r0)
        head = HEADER.pack(MAGIC, VERSION, ENCODING_UINT16_MM, vehicle_id, flags, frame & 0xFFFFFFFF, time_boot_us,
                           width, height, r0, rows, *pose)
        out.append(head + mm[r0:r0 + rows].tobytes())
    return out


class FrameAssembler:
    """Collects datagrams into frames; ``feed`` returns a frame when its last row arrives.

    Out-of-order datagrams within a frame are fine; a newer frame drops an older incomplete one.
    Malformed datagrams are counted in ``rejected`` and ignored.
    """

    def __init__(self):
        self.rejected = 0
        self._partial: dict[int, tuple] = {}

    def feed(self, datagram: bytes) -> DepthFrame | None:
        if len(datagram) < HEADER.size:
            self.rejected += 1
            return None
        (magic, version, encoding, vid, flags, frame, t_us, width, height, r0, rows,
         *pose) = HEADER.unpack_from(datagram)
        if (magic != MAGIC or version != VERSION or encoding != ENCODING_UINT16_MM or width == 0 or height == 0
                or r0 + rows > height or len(datagram) != HEADER.size + 2 * width * rows):
            self.rejected += 1
            return None
        key = (vid, frame)
        entry = self._partial.get(key)
        if entry is None:
            for old in [k for k in self._partial if k[0] == vid and k[1] < frame]:
                del self._partial[old]
            entry = (np.zeros((height, width), dtype=np.uint16), np.zeros(height, dtype=bool), t_us, tuple(pose), flags)
            self._partial[key] = entry
        mm, seen, _, _, _ = entry
        if mm.shape != (height, width):
            self.rejected += 1
            return None
        mm[r0:r0 + rows] = np.frombuffer(datagram, dtype="<u2", offset=HEADER.size).reshape(rows, width)
        seen[r0:r0 + rows] = True
        if not seen.all():
            return None
        del self._partial[key]
        return DepthFrame(vid, frame, t_us, mm.astype(np.float32) / 1000.0, entry[3], time.monotonic(), entry[4])
