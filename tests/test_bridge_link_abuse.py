"""A link nothing silences or floods: hostile but valid traffic over real UDP, answered as PX4's receiver does.

Issue 15, item 1. One unauthenticated SET_MESSAGE_INTERVAL(HEARTBEAT, -1) used to be ACCEPTED and the
vehicle went silent; a stream could be asked for faster than the bridge ticks; a sender flooding one link
could keep the bridge reading that socket.
"""

from __future__ import annotations

import subprocess
import sys
import textwrap

from sitl_bridge import Bridge
from sitl_bridge.mavlink import common as M
from sitl_bridge.mavlink import mavutil
from sitl_bridge.ports import loopback_config
from sitl_bridge.testing.gcs import CHECK_SYSID, command, heartbeat_times, wait_msg

FAST = dict(speed=8.0, noise=False)
HEARTBEAT_GAP_MAX_MS = 1500
"""Heartbeats come every 1 s of vehicle time; a gap over this one is a silenced link."""


def connect(port: int):
    """A pymavlink client where the bridge sends (udpin), as a companion or ground station listens."""
    m = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=CHECK_SYSID)
    assert m.wait_heartbeat(timeout=10.0) is not None, f"no heartbeat on {port}"
    m.target_component = 1
    return m


def wait_for(m, name: str, cond=lambda msg: True, timeout_s: float = 5.0):
    msg = wait_msg(m, name, cond, timeout_s)
    assert msg is not None, f"no {name} within {timeout_s} s"
    return msg


def intervals_ms(m, name: str, n: int) -> list[int]:
    """The time_boot_ms steps between ``n + 1`` consecutive ``name`` messages (read after a drain)."""
    wait_for(m, name)
    stamps = [wait_for(m, name).time_boot_ms for _ in range(n + 1)]
    return [b - a for a, b in zip(stamps, stamps[1:])]


def message_interval(m, msg_id: int, request: bool = False) -> int:
    """The interval (us) MESSAGE_INTERVAL reports for ``msg_id``, asked with GET_MESSAGE_INTERVAL or
    (``request``) REQUEST_MESSAGE(MESSAGE_INTERVAL). The reply comes just before the ack, as PX4 sends it."""
    m.messages.pop("MESSAGE_INTERVAL", None)
    if request:
        assert command(m, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_MESSAGE_INTERVAL, msg_id) == M.MAV_RESULT_ACCEPTED
    else:
        assert command(m, M.MAV_CMD_GET_MESSAGE_INTERVAL, msg_id) == M.MAV_RESULT_ACCEPTED
    reply = m.messages.get("MESSAGE_INTERVAL")
    assert reply is not None and reply.message_id == msg_id, reply
    return reply.interval_us


def test_heartbeat_cannot_be_turned_off_or_changed_and_keeps_coming():
    cfg = loopback_config(**FAST)
    with Bridge(cfg):
        m = connect(cfg.offboard_port)
        for interval_us in (-1, 1, 100_000, 5e6, 0):
            # PX4's MavlinkReceiver::set_message_interval returns an error for HEARTBEAT: FAILED
            assert command(m, M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_HEARTBEAT, interval_us) == \
                M.MAV_RESULT_FAILED, interval_us
        times = heartbeat_times(m, 4, timeout_s=10.0)
        assert len(times) == 4
        assert [b - a for a, b in zip(times, times[1:])] == [1000, 1000, 1000]
        assert message_interval(m, M.MAVLINK_MSG_ID_HEARTBEAT) == 1_000_000


def test_a_stream_asked_faster_than_the_tick_runs_at_the_tick_and_says_so():
    cfg = loopback_config(**FAST)
    with Bridge(cfg) as bridge:
        m = connect(cfg.offboard_port)
        tick_ms = bridge.tick_us // 1000
        assert command(m, M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 1) == \
            M.MAV_RESULT_ACCEPTED
        assert message_interval(m, M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT) == bridge.tick_us
        assert message_interval(m, M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, request=True) == bridge.tick_us
        assert set(intervals_ms(m, "GLOBAL_POSITION_INT", 5)) == {tick_ms}
        # off, then the default rate back (0); a message with no stream here reads -1
        assert command(m, M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_VFR_HUD, -1) == M.MAV_RESULT_ACCEPTED
        assert message_interval(m, M.MAVLINK_MSG_ID_VFR_HUD) == -1
        assert command(m, M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_VFR_HUD, 0) == M.MAV_RESULT_ACCEPTED
        assert message_interval(m, M.MAVLINK_MSG_ID_VFR_HUD) > 0
        assert message_interval(m, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION) == -1
        # PX4 supports none of params 3, 4 (stream options) and 7 (response target): FAILED, nothing changed
        before = message_interval(m, M.MAVLINK_MSG_ID_ATTITUDE)
        for params in ((500_000, 1), (500_000, 0, 2), (500_000, 0, 0, 0, 0, 2)):
            assert command(m, M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, *params) == \
                M.MAV_RESULT_FAILED, params
        assert message_interval(m, M.MAVLINK_MSG_ID_ATTITUDE) == before
        # absurd values: NaN DENIED, an id out of range DENIED, 36 min at most (MESSAGE_INTERVAL's int32)
        assert command(m, M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, float("nan")) == \
            M.MAV_RESULT_DENIED
        assert command(m, M.MAV_CMD_GET_MESSAGE_INTERVAL, 1e9) == M.MAV_RESULT_DENIED
        assert command(m, M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_SYS_STATUS, 1e30) == M.MAV_RESULT_ACCEPTED
        assert message_interval(m, M.MAVLINK_MSG_ID_SYS_STATUS) == 2**31 - 1


def test_the_gcs_and_offboard_links_keep_their_own_streams():
    cfg = loopback_config(**FAST)
    with Bridge(cfg):
        off = connect(cfg.offboard_port)
        gcs = connect(cfg.gcs_port)
        off_attitude = message_interval(off, M.MAVLINK_MSG_ID_ATTITUDE)
        assert command(gcs, M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, -1) == M.MAV_RESULT_ACCEPTED
        assert command(gcs, M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 1_000_000) == \
            M.MAV_RESULT_ACCEPTED
        assert message_interval(gcs, M.MAVLINK_MSG_ID_ATTITUDE) == -1
        assert message_interval(off, M.MAVLINK_MSG_ID_ATTITUDE) == off_attitude
        assert set(intervals_ms(off, "ATTITUDE", 3)) == {off_attitude // 1000}
        assert set(intervals_ms(gcs, "LOCAL_POSITION_NED", 2)) == {1000}
        off_local = message_interval(off, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED)
        assert off_local != 1_000_000 and set(intervals_ms(off, "LOCAL_POSITION_NED", 3)) == {off_local // 1000}


FLOOD = textwrap.dedent("""
    import socket, sys, time
    from pymavlink.dialects.v20 import common as M
    port, seconds = int(sys.argv[1]), float(sys.argv[2])
    mav = M.MAVLink(None, srcSystem=255, srcComponent=190)
    frame = mav.heartbeat_encode(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0).pack(mav)
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sent, end = 0, time.monotonic() + seconds
    while time.monotonic() < end:
        for _ in range(1000):
            try:
                s.sendto(frame, ("127.0.0.1", port))
                sent += 1
            except OSError:
                pass
    print(sent)
""")


def test_a_sender_flooding_the_gcs_link_does_not_silence_the_offboard_link():
    """A separate process sends valid GCS heartbeats to the GCS link as fast as it can (hundreds of
    thousands a second, more than the bridge can parse) while the companion on the offboard link times
    its heartbeats and gets its commands answered."""
    cfg = loopback_config(speed=2.0, noise=False)
    with Bridge(cfg) as bridge:
        off = connect(cfg.offboard_port)
        flood = subprocess.Popen([sys.executable, "-c", FLOOD, str(cfg.gcs_bind_port), "6"], stdout=subprocess.PIPE,
                                 text=True)
        try:
            times = heartbeat_times(off, 5, timeout_s=8.0)
            answered = command(off, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, timeout_s=2.0)
            flooded = bridge.stats()["links"][0]["gcs"]["datagrams"]
        finally:
            sent = int(flood.communicate(timeout=30)[0])
        assert sent > 100_000 and flooded > 1000, (sent, flooded)
        assert len(times) == 5, f"{len(times)} offboard heartbeats while the GCS link was flooded"
        gaps = [b - a for a, b in zip(times, times[1:])]
        assert max(gaps) <= HEARTBEAT_GAP_MAX_MS, gaps
        assert answered == M.MAV_RESULT_ACCEPTED
