"""pymavlink, switched once for the whole project: import ``mavutil`` and the dialect from here.

pymavlink reads its switches from the environment: ``MAVLINK20`` when ``mavutil`` is first imported
(it picks the dialect module, v1 or v2) and again on each connection. The bridge, the agent and the
tests speak MAVLink 2 (mission types, extensions, signing), so this module sets ``MAVLINK20`` before
``mavutil`` is imported; a connection made through it speaks MAVLink 2 from its first frame instead
of switching when the first MAVLink 2 frame arrives. ``MAVLINK_DIALECT`` is left to pymavlink
(``all``). Everything that uses ``mavutil`` (``agent.vehicle_link``, the fuzzer, the tests, the
benchmarks) imports it from here, so the switch does not depend on which module happened to import
pymavlink first.

    from sitl_bridge.mavlink import common as M, mavutil
"""

from __future__ import annotations

import os

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import common  # noqa: E402

STATUSTEXT_CHUNK = 50
"""STATUSTEXT's text field, bytes: a longer text goes in chunks (MAVLink 2's ``id`` and ``chunk_seq``)."""

__all__ = ["STATUSTEXT_CHUNK", "common", "mavutil"]
