"""AUTO.MISSION over MAVLink's mission protocol, as a ground station (pymavlink) runs it against PX4."""

from __future__ import annotations

import math

from sitl_bridge import Bridge
from sitl_bridge.flight_plan import PlanItem
from sitl_bridge.fuzz import upload_mission
from sitl_bridge.geo import MapProjection
from sitl_bridge.mavlink import common as M
from sitl_bridge.ports import loopback_config
from sitl_bridge.px4 import FlightMode
from tests.test_bridge_pymavlink import FAST, command, connect, set_mode, wait_for

REL = M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
NAN = math.nan


def _plan(proj: MapProjection) -> list[PlanItem]:
    """Take off to 6 m, two waypoints (the second after a speed change to 2 m/s), land at the second."""
    def at(north, east):
        lat, lon = proj.reproject(north, east)
        return round(lat * 1e7), round(lon * 1e7)
    return [PlanItem(M.MAV_CMD_NAV_TAKEOFF, REL, NAN, NAN, NAN, NAN, *at(0.0, 0.0), 6.0),
            PlanItem(M.MAV_CMD_NAV_WAYPOINT, REL, 0.5, 1.0, 0.0, NAN, *at(12.0, 0.0), 6.0),
            PlanItem(M.MAV_CMD_DO_CHANGE_SPEED, M.MAV_FRAME_MISSION, 1.0, 2.0, -1.0, 0.0, 0, 0, NAN),
            PlanItem(M.MAV_CMD_NAV_WAYPOINT, REL, 0.0, 1.0, 0.0, NAN, *at(12.0, -8.0), 4.0),
            PlanItem(M.MAV_CMD_NAV_LAND, REL, NAN, NAN, NAN, NAN, 0, 0, NAN)]


def _download(m) -> list:
    m.mav.mission_request_list_send(1, 1, M.MAV_MISSION_TYPE_MISSION)
    count = wait_for(m, "MISSION_COUNT", lambda c: c.mission_type == M.MAV_MISSION_TYPE_MISSION).count
    items = []
    for seq in range(count):
        m.mav.mission_request_int_send(1, 1, seq, M.MAV_MISSION_TYPE_MISSION)
        items.append(wait_for(m, "MISSION_ITEM_INT", lambda i, s=seq: i.seq == s))
    m.mav.mission_ack_send(1, 1, M.MAV_MISSION_ACCEPTED, M.MAV_MISSION_TYPE_MISSION)
    return items


def test_a_mission_uploads_downloads_clears_and_refuses_what_it_cannot_fly():
    cfg = loopback_config(**FAST)
    with Bridge(cfg) as bridge:
        m = connect(cfg.gcs_port)
        assert _download(m) == []
        assert set_mode(m, FlightMode.MISSION) == M.MAV_RESULT_DENIED  # no mission yet
        plan = _plan(MapProjection(bridge.mission.home.lat_deg, bridge.mission.home.lon_deg))
        assert upload_mission(m, plan) == M.MAV_MISSION_ACCEPTED
        back = _download(m)
        key = lambda i: (i.command, i.frame, i.x, i.y, None if math.isnan(i.z) else i.z)
        assert [key(i) for i in back] == [key(p) for p in plan]
        assert [i.current for i in back] == [1, 0, 0, 0, 0]
        current = wait_for(m, "MISSION_CURRENT")
        assert (current.seq, current.total, current.mission_state) == (0, 5, M.MISSION_STATE_NOT_STARTED)

        orbit = PlanItem(M.MAV_CMD_NAV_LOITER_TURNS, REL, 2.0, 0.0, 10.0, NAN, plan[1].x, plan[1].y, 6.0)
        assert upload_mission(m, [*plan[:2], orbit]) == M.MAV_MISSION_UNSUPPORTED
        local = PlanItem(M.MAV_CMD_NAV_WAYPOINT, M.MAV_FRAME_LOCAL_NED, 0.0, 0.0, 0.0, NAN, 10, 0, -5.0)
        assert upload_mission(m, [local]) == M.MAV_MISSION_UNSUPPORTED_FRAME
        assert len(_download(m)) == 5  # the accepted mission stays

        m.mav.mission_clear_all_send(1, 1, M.MAV_MISSION_TYPE_MISSION)
        assert wait_for(m, "MISSION_ACK").type == M.MAV_MISSION_ACCEPTED
        assert _download(m) == []
        assert wait_for(m, "MISSION_CURRENT", lambda c: c.total == 0).mission_state == M.MISSION_STATE_NO_MISSION


def test_mission_start_flies_the_items_in_order_and_lands_at_the_end():
    cfg = loopback_config(**FAST)
    with Bridge(cfg) as bridge:
        m = connect(cfg.gcs_port)
        proj = MapProjection(bridge.mission.home.lat_deg, bridge.mission.home.lon_deg)
        assert upload_mission(m, _plan(proj)) == M.MAV_MISSION_ACCEPTED
        assert command(m, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
        assert command(m, M.MAV_CMD_MISSION_START, 0, 0) == M.MAV_RESULT_ACCEPTED
        wait_for(m, "HEARTBEAT", lambda h: h.custom_mode == FlightMode.MISSION)
        reached = []
        top = 0.0
        while len(reached) < 4:
            msg = wait_for(m, ["MISSION_ITEM_REACHED", "GLOBAL_POSITION_INT"], timeout_s=60.0)
            if msg.get_type() == "GLOBAL_POSITION_INT":
                top = max(top, msg.relative_alt / 1000.0)
                continue
            if not reached or msg.seq != reached[-1]:
                reached.append(msg.seq)
        assert reached == [0, 1, 3, 4]  # the DO_CHANGE_SPEED item (2) is no position: not "reached"
        assert 5.5 < top < 6.5
        done = wait_for(m, "MISSION_CURRENT", lambda c: c.mission_state == M.MISSION_STATE_COMPLETE, timeout_s=10.0)
        assert (done.seq, done.total) == (4, 5)
        wait_for(m, "EXTENDED_SYS_STATE", lambda s: s.landed_state == M.MAV_LANDED_STATE_ON_GROUND, timeout_s=10.0)
        pos = wait_for(m, "LOCAL_POSITION_NED")
        assert math.hypot(pos.x - 12.0, pos.y + 8.0) < 1.5, (pos.x, pos.y)  # landed at the last waypoint
        wait_for(m, "HEARTBEAT", lambda h: not h.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED, timeout_s=15.0)
        # started again after the end, it begins at the first item
        assert command(m, M.MAV_CMD_DO_SET_MISSION_CURRENT, 1) == M.MAV_RESULT_ACCEPTED
        assert wait_for(m, "MISSION_CURRENT", lambda c: c.seq == 1).mission_state == M.MISSION_STATE_PAUSED
        assert command(m, M.MAV_CMD_DO_SET_MISSION_CURRENT, 9) == M.MAV_RESULT_DENIED
