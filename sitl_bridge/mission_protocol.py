"""MAVLink's mission protocol for the mission and the geofence: upload (with retries), download, clear, and
the current item.

The mission list (MAV_MISSION_TYPE_MISSION, ``flight_plan``), the fence list (MAV_MISSION_TYPE_FENCE) and
the rally list (MAV_MISSION_TYPE_RALLY, ``rally``: stored, not flown to) hold items. An upload is a
``Transfer`` per link: each item is asked for
with MISSION_REQUEST_INT, again after ``MISSION_RETRY_S`` without an answer, and the upload is cancelled
after ``MISSION_RETRIES``. A list is replaced only when every item has arrived and the whole list is
accepted (the fence's zones parse; the mission's commands and frames are ones this autopilot flies).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import common as mavlink

from sitl_bridge.fence import FenceError, FenceItem, parse_items, without_areas_missing_home
from sitl_bridge.flight_plan import MAX_MISSION_ITEMS, PlanError, PlanItem, check_plan
from sitl_bridge.px4 import FlightMode
from sitl_bridge.rally import MAX_RALLY_ITEMS, RallyError, check_rally
from sitl_bridge.vehicle import Vehicle

M = mavlink
FENCE = M.MAV_MISSION_TYPE_FENCE
MISSION = M.MAV_MISSION_TYPE_MISSION
RALLY = M.MAV_MISSION_TYPE_RALLY
TYPES = (MISSION, FENCE, RALLY)
MISSION_RETRY_S = 0.5
MISSION_RETRIES = 10
MAX_FENCE_ITEMS = 1024
OUT_OF_RANGE_E7 = 2**31 - 1
"""A coordinate ``parse_items`` rejects as out of range (for a MISSION_ITEM with a bad float)."""


@dataclass
class Transfer:
    """A fence upload in progress on one link."""

    link: object
    peer: tuple[int, int]
    mtype: int
    count: int
    items: list = field(default_factory=list)
    deadline_us: int = 0
    retries: int = 0


def _peer(msg) -> tuple[int, int]:
    return msg.get_srcSystem(), msg.get_srcComponent()


def _mission_type(msg) -> int:
    return getattr(msg, "mission_type", 0)


class MissionProtocol:
    """The mission protocol for ``vehicle`` (its ``plan`` and its ``geofence``), one upload at a time per link."""

    def __init__(self, vehicle: Vehicle):
        self.vehicle = vehicle
        self.transfers: dict[int, Transfer] = {}

    def handlers(self) -> dict:
        return {"MISSION_COUNT": self.on_mission_count, "MISSION_ITEM_INT": self.on_mission_item_int,
                "MISSION_ITEM": self.on_mission_item, "MISSION_REQUEST_LIST": self.on_mission_request_list,
                "MISSION_REQUEST_INT": self.on_mission_request_int, "MISSION_REQUEST": self.on_mission_request,
                "MISSION_CLEAR_ALL": self.on_mission_clear_all, "MISSION_ACK": self.on_mission_ack,
                "MISSION_SET_CURRENT": self.on_mission_set_current}

    def _ack(self, link, peer: tuple[int, int], result: int, mtype: int) -> None:
        self.vehicle.send(link, link.mav.mission_ack_encode(*peer, result, mtype))

    def set_plan(self, items: list[PlanItem]) -> None:
        """Replace the mission (raises PlanError, leaving it as it was, for an item this autopilot cannot fly);
        it starts again from its first item. Emptied while the vehicle flies it, the vehicle holds where it is
        (``Modes._fly_mission``)."""
        check_plan(items)
        v = self.vehicle
        v.plan, v.plan_seq, v.plan_started, v.plan_reached = list(items), 0, False, -1
        v.plan_target, v.plan_hold_until_us, v.plan_speed_mps = None, None, math.nan
        if not items and v.mode == FlightMode.MISSION:
            v.hold_pos, v.hold_yaw = v.pos.copy(), v.yaw
        v.announce(M.MAVLINK_MSG_ID_MISSION_CURRENT)

    def _items(self, mtype: int) -> list:
        return {MISSION: self.vehicle.plan, FENCE: self.vehicle.geofence.items, RALLY: self.vehicle.rally}[mtype]

    def _store(self, mtype: int, items: list) -> None:
        {MISSION: self.set_plan, FENCE: self.set_fence, RALLY: self.set_rally}[mtype](items)

    def set_rally(self, items: list[PlanItem]) -> None:
        """Replace the rally points (raises RallyError, leaving them as they were, for an item that is not one)."""
        check_rally(items)
        self.vehicle.rally = list(items)

    def set_fence(self, items: list[FenceItem]) -> None:
        """Replace the fence (raises FenceError, leaving it as it was, if the items do not parse)."""
        v = self.vehicle
        zones, dropped = without_areas_missing_home(parse_items(items, v.projection), v.home_ned)
        if dropped:
            v.statustext(M.MAV_SEVERITY_CRITICAL, "Geofence invalid, doesn't contain Home position")
        v.geofence.zones, v.geofence.items = zones, list(items)
        v.fence_breached = False

    # ------------------------------------------------------------------ upload
    def on_mission_count(self, msg, link) -> None:
        peer, mtype = _peer(msg), _mission_type(msg)
        if mtype not in TYPES:
            self._ack(link, peer, M.MAV_MISSION_UNSUPPORTED, mtype)
            return
        if msg.count == 0:
            self._store(mtype, [])
            self._ack(link, peer, M.MAV_MISSION_ACCEPTED, mtype)
            return
        if msg.count > {MISSION: MAX_MISSION_ITEMS, FENCE: MAX_FENCE_ITEMS, RALLY: MAX_RALLY_ITEMS}[mtype]:
            self._ack(link, peer, M.MAV_MISSION_NO_SPACE, mtype)
            return
        self.transfers[id(link)] = Transfer(link, peer, mtype, int(msg.count))
        self._request_next(self.transfers[id(link)])

    def _request_next(self, tr: Transfer) -> None:
        tr.deadline_us = self.vehicle.now_us + int(MISSION_RETRY_S * 1e6)
        self.vehicle.send(tr.link, tr.link.mav.mission_request_int_encode(*tr.peer, len(tr.items), tr.mtype))

    def on_mission_item_int(self, msg, link) -> None:
        self._mission_item(msg, link, int(msg.x), int(msg.y))

    def on_mission_item(self, msg, link) -> None:
        if not (math.isfinite(msg.x) and math.isfinite(msg.y)) or abs(msg.x) > 90 or abs(msg.y) > 180:
            x = y = OUT_OF_RANGE_E7
        else:
            x, y = round(msg.x * 1e7), round(msg.y * 1e7)
        self._mission_item(msg, link, x, y)

    def _mission_item(self, msg, link, x: int, y: int) -> None:
        tr = self.transfers.get(id(link))
        if tr is None or _mission_type(msg) != tr.mtype:
            return
        if msg.seq != len(tr.items):
            if msg.seq > len(tr.items):
                self._request_next(tr)
            return
        if tr.mtype == MISSION:
            tr.items.append(PlanItem(int(msg.command), int(msg.frame), float(msg.param1), float(msg.param2),
                                     float(msg.param3), float(msg.param4), x, y, float(msg.z), int(msg.autocontinue)))
        elif tr.mtype == RALLY:
            tr.items.append(PlanItem(int(msg.command), int(msg.frame), float(msg.param1), float(msg.param2),
                                     float(msg.param3), float(msg.param4), x, y, float(msg.z), mission_type=RALLY))
        else:
            tr.items.append(FenceItem(int(msg.command), int(msg.frame), float(msg.param1), x, y,
                                      float(msg.z) if math.isfinite(msg.z) else 0.0))
        tr.retries = 0
        if len(tr.items) < tr.count:
            self._request_next(tr)
            return
        del self.transfers[id(link)]
        try:
            self._store(tr.mtype, tr.items)
            result = M.MAV_MISSION_ACCEPTED
        except (FenceError, PlanError, RallyError) as e:
            what = {MISSION: "Mission", FENCE: "Geofence", RALLY: "Rally points"}[tr.mtype]
            self.vehicle.statustext(M.MAV_SEVERITY_CRITICAL, f"{what} upload rejected: {e}")
            result = e.result
        self._ack(link, tr.peer, result, tr.mtype)

    def service_transfers(self) -> None:
        """Ask again for an item not answered in time; cancel an upload after MISSION_RETRIES."""
        for key, tr in list(self.transfers.items()):
            if self.vehicle.now_us >= tr.deadline_us:
                tr.retries += 1
                if tr.retries > MISSION_RETRIES:
                    del self.transfers[key]
                    self._ack(tr.link, tr.peer, M.MAV_MISSION_OPERATION_CANCELLED, tr.mtype)
                else:
                    self._request_next(tr)

    # ------------------------------------------------------------------ download and clear
    def on_mission_request_list(self, msg, link) -> None:
        mtype = _mission_type(msg)
        count = len(self._items(mtype)) if mtype in TYPES else 0
        self.vehicle.send(link, link.mav.mission_count_encode(*_peer(msg), count, mtype))

    def on_mission_request_int(self, msg, link) -> None:
        self._send_item(msg, link, as_int=True)

    def on_mission_request(self, msg, link) -> None:
        self._send_item(msg, link, as_int=False)

    def _send_item(self, msg, link, as_int: bool) -> None:
        peer, mtype = _peer(msg), _mission_type(msg)
        items = self._items(mtype) if mtype in TYPES else []
        if not 0 <= msg.seq < len(items):
            self._ack(link, peer, M.MAV_MISSION_INVALID_SEQUENCE, mtype)
            return
        item = items[msg.seq]
        if mtype == MISSION:
            current = msg.seq == self.vehicle.plan_seq
            message = item.message(link.mav, msg.seq, *peer, current)
            if not as_int:
                message = link.mav.mission_item_encode(*peer, msg.seq, item.frame, item.command, int(current),
                                                       item.autocontinue, item.param1, item.param2, item.param3,
                                                       item.param4, item.x * 1e-7, item.y * 1e-7, item.z, mtype)
            self.vehicle.send(link, message)
        elif as_int:
            self.vehicle.send(link, item.message(link.mav, msg.seq, *peer))
        else:
            params = (item.param1, item.param2, item.param3, item.param4) if mtype == RALLY else (item.param1, 0, 0, 0)
            self.vehicle.send(link, link.mav.mission_item_encode(*peer, msg.seq, item.frame, item.command, 0, 1,
                                                                 *params, item.x * 1e-7, item.y * 1e-7, item.z, mtype))

    def on_mission_clear_all(self, msg, link) -> None:
        mtype = _mission_type(msg)
        if mtype in (FENCE, M.MAV_MISSION_TYPE_ALL):
            self.set_fence([])
        if mtype in (MISSION, M.MAV_MISSION_TYPE_ALL):
            self.set_plan([])
        if mtype in (RALLY, M.MAV_MISSION_TYPE_ALL):
            self.set_rally([])
        self._ack(link, _peer(msg), M.MAV_MISSION_ACCEPTED, mtype)

    def on_mission_set_current(self, msg, link) -> None:
        """MISSION_SET_CURRENT (deprecated for MAV_CMD_DO_SET_MISSION_CURRENT): answered with MISSION_CURRENT."""
        if set_current_item(self.vehicle, int(msg.seq)):
            self.vehicle.send(link, self.vehicle.build(M.MAVLINK_MSG_ID_MISSION_CURRENT, link.mav))
        else:
            self._ack(link, _peer(msg), M.MAV_MISSION_INVALID_SEQUENCE, MISSION)

    def on_mission_ack(self, msg, link) -> None:
        pass  # the end of a download; nothing to do


def set_current_item(vehicle: Vehicle, seq: int) -> bool:
    """Make mission item ``seq`` the current one (the vehicle flies to it next in mission mode); False if there
    is no such item."""
    if not 0 <= seq < len(vehicle.plan):
        return False
    vehicle.plan_seq, vehicle.plan_target, vehicle.plan_hold_until_us = seq, None, None
    vehicle.announce(M.MAVLINK_MSG_ID_MISSION_CURRENT)
    return True
