"""A dispatcher whose companions run in processes of their own: each reports over HTTP and is given its orders.

A real fleet's companion computer sits beside its autopilot, and the dispatcher elsewhere. ``RemoteFleet`` is the
dispatcher (``agent.fleet.Fleet``: the same assignment and separation) over vehicles it knows only from their
companions' reports: ``RemoteVehicle``, what vehicle I's companion (``agent.companion.DispatcherLink``) said last in
``POST /companions/I`` (``agent.api``). A report says where the vehicle is (the mission frame, one for all), its
state, charge and PX4's battery parameters, the order it holds, and the moves of its orders since its last answered
report; it may ask a question (``ask``): ``order`` (an idle companion on its pad: the order to fly, or none),
``advice`` (an agent's decision: the altitude to hold at while another passes, or none) or ``take_off`` (whether
the air above its pad is clear). The answer acknowledges the moves and answers the question.

Nothing is flown twice, and nothing is lost, whichever process is killed:

- an order given to a vehicle is written ``assigned`` (``agent.orders``) before the answer leaves the dispatcher;
- the first report of a companion's session (a companion started, or this dispatcher started) says which order it
  holds; an order ``assigned`` to that vehicle that it does not hold goes back to the queue (the answer never
  reached it), and one ``flying`` that it does not hold failed, with what is known (its companion was stopped in
  the air and brings its vehicle home first, as a lone service does);
- a companion's moves are written as they come, in order, and a move sent again (its answer lost) is no second
  move;
- a companion not heard from for ``SILENT_S`` is given nothing, and stays where it was last seen in the others'
  separation; one silent for ``WRITE_OFF_S``, longer than a full pack keeps its vehicle in the air, has its orders
  assigned or flying written off (failed, with what is known: whether it delivered is on the companion), so that
  a companion that never comes back leaves no order flying in the book (``RemoteFleet.write_off_silent``, which the
  dispatcher runs every ``WRITE_OFF_EVERY_S``).
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass, field, fields, replace

import numpy as np

from agent.energy_check import Px4Battery, check_charge
from agent.fleet import Fleet
from agent.orders import (
    ASSIGNED,
    CANCELLED,
    DELIVERED,
    FAILED,
    FLYING,
    QUEUED,
    RETURNED,
    STATES,
    Order,
    OrderBook,
    OrderError,
    StateError,
)
from agent.serve import AIRBORNE_M, Dispatcher, submit_order, way_out_of
from sim.battery import DELIVERY_PACK, stored_wh
from sim.energy import DELIVERY_QUAD, hover_power_w
from sim.mission import Mission, Start

SILENT_S = 5.0
"""A companion not heard from for this long, wall seconds, is silent: it is given no order."""
ENDURANCE_S = stored_wh(DELIVERY_PACK, 0.0, 1.0) / hover_power_w(DELIVERY_QUAD, DELIVERY_QUAD.mass_kg) * 3600.0
"""The longest the vehicle class stays in the air: a full pack at hover without a parcel (about 1,000 s)."""
WRITE_OFF_S = 1.5 * ENDURANCE_S
"""A companion silent this long, wall seconds, has no vehicle in the air any more (half as long again as the
class's endurance, for a larger pack): its orders assigned or flying are written off."""
WRITE_OFF_EVERY_S = 10.0
"""How often the dispatcher looks for companions silent that long."""
ASKS = (None, "order", "advice", "take_off")
STAGE = {QUEUED: 0, ASSIGNED: 1, FLYING: 2, DELIVERED: 3, FAILED: 4, CANCELLED: 4, RETURNED: 4}
"""How far along an order is: a move to a stage it has passed is one sent again."""
LOST_IN_FLIGHT = ("vehicle {i}'s companion stopped during this flight (killed or crashed) and the autopilot's "
                  "failsafe took the vehicle; its record, on the companion, has what was flown")
WRITTEN_OFF = ("written off: vehicle {i}'s companion silent for {s:.0f} s, longer than a full pack keeps the "
               "vehicle in the air; whether it was delivered is in the record on the companion")
NEVER_HAD = "given back: vehicle {i}'s companion never had it (the answer did not reach it)"


@dataclass(frozen=True)
class Report:
    """One companion report, checked (``parse_report``)."""

    session: str
    ask: str | None = None
    state: str = "starting"
    halted: str | None = None
    holds: int | None = None
    current: int | None = None
    pad: tuple[float, float] | None = None
    position_ned: tuple[float, float, float] | None = None
    armed: bool = False
    agent_flying: bool = False
    remaining: float = math.nan
    current_a: float = 0.0
    battery: dict = field(default_factory=dict)
    gripper: bool | None = None
    view: dict = field(default_factory=dict)
    status: dict = field(default_factory=dict)
    moves: tuple = ()


def _numbers(value, n: int, name: str) -> tuple | None:
    if value is None:
        return None
    if (not isinstance(value, list) or len(value) != n
            or not all(isinstance(x, (int, float)) and math.isfinite(x) for x in value)):
        raise OrderError(name, f"expected {n} finite numbers, got {value!r}"[:200], 422)
    return tuple(float(x) for x in value)


def parse_report(body) -> Report:
    """A companion's report (the decoded JSON of ``POST /companions/I``) -> ``Report``; ``OrderError`` (422) names
    the field that is wrong."""
    if not isinstance(body, dict):
        raise OrderError(None, f"expected a JSON object, got {type(body).__name__}", 422)
    known = {f.name for f in fields(Report)} - {"remaining", "current_a"} | {"charge"}
    unknown = sorted(set(body) - known)
    if unknown:
        raise OrderError(unknown[0], f"unknown field (expected some of {', '.join(sorted(known))})", 422)
    session = body.get("session")
    if not isinstance(session, str) or not 1 <= len(session) <= 64:
        raise OrderError("session", "expected the companion's session, a string of 1 to 64 characters", 422)
    if body.get("ask") not in ASKS:
        raise OrderError("ask", f"expected one of {ASKS}, got {body.get('ask')!r}"[:200], 422)
    for name, kind in (("state", str), ("halted", str), ("holds", int), ("current", int), ("armed", bool),
                       ("agent_flying", bool), ("gripper", bool), ("battery", dict), ("view", dict), ("status", dict)):
        if body.get(name) is not None and not isinstance(body[name], kind):
            raise OrderError(name, f"expected {kind.__name__}, got {type(body[name]).__name__}", 422)
    charge = body.get("charge") or {}
    remaining, current_a = charge.get("remaining"), charge.get("current_a", 0.0)
    if not (remaining is None or isinstance(remaining, (int, float))) or not isinstance(current_a, (int, float)):
        raise OrderError("charge", "expected {remaining: fraction or null, current_a: amperes}", 422)
    battery = body.get("battery") or {}
    names = {f.name for f in fields(Px4Battery)}
    if set(battery) - names or not all(isinstance(v, (int, float)) for v in battery.values()):
        raise OrderError("battery", f"expected PX4's battery parameters ({', '.join(sorted(names))}) as numbers", 422)
    return Report(session=session, ask=body.get("ask"), state=body.get("state") or "starting",
                  halted=body.get("halted"), holds=body.get("holds"), current=body.get("current"),
                  pad=_numbers(body.get("pad"), 2, "pad"), position_ned=_numbers(body.get("position_ned"), 3,
                                                                                 "position_ned"),
                  armed=bool(body.get("armed")), agent_flying=bool(body.get("agent_flying")),
                  remaining=math.nan if remaining is None else float(remaining), current_a=float(current_a),
                  battery=battery, gripper=body.get("gripper"), view=body.get("view") or {},
                  status=body.get("status") or {}, moves=tuple(_parse_move(m) for m in body.get("moves") or ()))


def _parse_move(move) -> dict:
    if (not isinstance(move, dict) or not isinstance(move.get("order"), int) or move.get("state") not in STATES
            or not all(move.get(k) is None or isinstance(move[k], str) for k in ("reason", "record"))):
        raise OrderError("moves", f"expected {{order: ID, state: one of {STATES}, reason, record}}, got "
                                  f"{move!r}"[:300], 422)
    return move


class RemoteVehicle:
    """What the dispatcher knows of vehicle ``vehicle`` from its companion's reports: shaped as ``agent.serve.Service``
    is for ``agent.fleet.Fleet`` and ``agent.live.LiveMap``."""

    def __init__(self, vehicle: int, base: Mission, world, book: OrderBook):
        self.vehicle, self.base, self.world, self.book = vehicle, base, world, book
        self.pad = base.start
        self.dispatcher = Dispatcher(base, world)
        self.report: Report | None = None
        self.heard = -math.inf
        """When it was last heard from (time.monotonic)."""
        self.flying: Order | None = None
        self.trip_started = 0.0
        self.giving_way_to: int | None = None

    def update(self, report: Report) -> None:
        if report.pad is not None and report.pad != (self.pad.north_m, self.pad.east_m):
            self.pad = Start(report.pad[0], report.pad[1], self.base.start.yaw_deg)
            self.base = replace(self.base, start=self.pad)
            self.dispatcher = Dispatcher(self.base, self.world)
        if report.holds is None:
            self.flying = None
        elif self.flying is None or self.flying.id != report.holds:  # the book read once a trip, not each report
            self.flying = self.book.get(report.holds)
            self.trip_started = time.monotonic()
        self.report, self.heard = report, time.monotonic()

    @property
    def silent_s(self) -> float:
        return time.monotonic() - self.heard

    @property
    def state(self) -> str:
        if self.report is None:
            return "not heard from"
        if self.silent_s > SILENT_S:
            return f"silent for {self.silent_s:.0f} s"
        return self.report.state

    @property
    def halted(self) -> str | None:
        return None if self.report is None else self.report.halted

    @property
    def agent_flying(self) -> bool:
        return self.report is not None and self.report.agent_flying

    @property
    def current(self) -> int | None:
        return None if self.report is None else self.report.current

    @property
    def gripper(self) -> bool | None:
        return None if self.report is None else self.report.gripper

    def where_ned(self) -> np.ndarray | None:
        pos = None if self.report is None else self.report.position_ned
        return None if pos is None else np.array(pos)

    def in_the_air(self) -> np.ndarray | None:
        """Where it was last seen if it was armed and in the air then (silent or not: the others keep away)."""
        pos = self.where_ned()
        if pos is None or not self.report.armed or -pos[2] < AIRBORNE_M:
            return None
        return pos

    def from_pad_m(self, pos_ne) -> float:
        return math.hypot(pos_ne[0] - self.pad.north_m, pos_ne[1] - self.pad.east_m)

    def way_out(self, order: Order) -> tuple[float, float] | None:
        return way_out_of(self.world, order)

    def charge_check(self, order: Order):
        """As ``Service.charge_check``, from the charge and PX4's parameters its companion reported."""
        r = self.report
        return check_charge(r.remaining, self.from_pad_m((order.north_m, order.east_m)), self.base.cruise_alt_m,
                            Px4Battery(**r.battery), r.current_a)

    def submit(self, body) -> tuple[Order, bool]:
        return submit_order(self.book, self.dispatcher, self.gripper, body)

    def status(self) -> dict:
        said = {} if self.report is None else self.report.status
        return {**said, "index": self.vehicle, "vehicle": self.state, "halted": self.halted, "order": self.current,
                "pad": [self.pad.north_m, self.pad.east_m],
                "giving_way_to": self.giving_way_to,
                "heard_s_ago": None if self.report is None else round(self.silent_s, 1)}

    def view(self) -> dict:
        said = {} if self.report is None else self.report.view
        return {**said, "index": self.vehicle, "state": self.state, "halted": self.halted, "order": self.current,
                "pad": [self.pad.north_m, self.pad.east_m], "giving_way_to": self.giving_way_to}


class RemoteFleet(Fleet):
    """The dispatcher of ``vehicles`` companions in processes of their own, over ``book``, in ``base``'s world."""

    def __init__(self, book: OrderBook, base: Mission, world, vehicles: int, log=print):
        super().__init__(book, log)
        for i in range(vehicles):
            self.add(RemoteVehicle(i, base, world, book))
        self._sessions: dict[int, str] = {}
        self._locks = [threading.Lock() for _ in range(vehicles)]
        self.started = time.monotonic()

    def companion_report(self, index: int, body) -> dict:
        """Vehicle ``index``'s report (``POST /companions/I``) taken in; the answer: the moves acknowledged
        (``acked``), the orders' counts, and the answer to its question (``order``, ``give_way_alt_m`` and
        ``giving_way_to``, or ``clear``)."""
        if not 0 <= index < len(self.services):
            raise OrderError(None, f"no vehicle {index}: this dispatcher's are 0 to {len(self.services) - 1} "
                                   f"(agent.dispatch --vehicles)", 404)
        report = parse_report(body)
        me = self.services[index]
        with self._locks[index]:
            for move in report.moves:
                self._apply(me, move)
            if self._sessions.get(index) != report.session:
                self._settle(me, report)
                self._sessions[index] = report.session
            me.update(report)
            answer = {"acked": len(report.moves), "orders": self.book.counts()}
            if report.ask == "order":
                order = self.next_for(me)
                answer["order"] = None if order is None else order.as_json()
            elif report.ask == "advice":
                answer["give_way_alt_m"] = (None if me.where_ned() is None or not report.agent_flying
                                            else self.advise(me, me.where_ned()))
                answer["giving_way_to"] = me.giving_way_to
            elif report.ask == "take_off":
                answer["clear"] = self.clear_for_take_off(me)
        return answer

    def write_off_silent(self) -> list[int]:
        """The orders assigned or flying to vehicles whose companions have been silent ``WRITE_OFF_S`` or more,
        failed (``WRITTEN_OFF``); returns their ids. A companion never heard from in this dispatcher's life is
        silent since it started."""
        written = []
        for me in self.services:
            silent_s = min(me.silent_s, time.monotonic() - self.started)
            if silent_s < WRITE_OFF_S:
                continue
            with self._locks[me.vehicle]:
                for o in self._given_to(me):
                    why = WRITTEN_OFF.format(i=me.vehicle, s=silent_s)
                    try:
                        self.book.move(o.id, FAILED, why)
                    except StateError:
                        continue
                    self.log(f"order {o.id}: failed ({why})")
                    written.append(o.id)
        return written

    def keep_writing_off(self, every_s: float = WRITE_OFF_EVERY_S) -> threading.Thread:
        """``write_off_silent`` every ``every_s`` in a daemon thread of the dispatcher's (started; returned)."""
        def loop():
            while True:
                time.sleep(every_s)
                self.write_off_silent()

        thread = threading.Thread(target=loop, name="write-off", daemon=True)
        thread.start()
        return thread

    def hand_over(self, me, order: Order) -> Order | None:
        """Written ``assigned`` to ``me`` before the answer leaves (under the dispatcher's lock); None if it was
        cancelled meanwhile."""
        try:
            order = self.book.move(order.id, ASSIGNED, f"given to vehicle {me.vehicle}", vehicle=me.vehicle)
        except StateError:
            return None
        self.log(f"order {order.id}: given to vehicle {me.vehicle}")
        return super().hand_over(me, order)

    def _apply(self, me: RemoteVehicle, move: dict) -> None:
        """One of ``me``'s companion's moves written; one sent again (its stage passed) is no second move."""
        try:
            self.book.move(move["order"], move["state"], move.get("reason"), move.get("record"), vehicle=me.vehicle)
        except KeyError:
            self.log(f"vehicle {me.vehicle}: no order {move['order']} to move to {move['state']}")
        except StateError as e:
            now = self.book.get(move["order"]).state
            if STAGE[now] < STAGE[move["state"]]:
                self.log(f"vehicle {me.vehicle}: {e}")

    def _given_to(self, me: RemoteVehicle) -> list[Order]:
        """The orders ``me`` was given and has not ended: assigned to it, or flying."""
        return [o for o in self.book.list(ASSIGNED) + self.book.list(FLYING) if o.vehicle == me.vehicle]

    def _settle(self, me: RemoteVehicle, report: Report) -> None:
        """A session's first report: the orders given to ``me`` that its companion does not hold, settled."""
        for o in self._given_to(me):
            if o.id == report.holds:
                continue
            state, why = (QUEUED, NEVER_HAD) if o.state == ASSIGNED else (FAILED, LOST_IN_FLIGHT)
            try:
                self.book.move(o.id, state, why.format(i=me.vehicle))
                self.log(f"order {o.id}: {state} ({why.format(i=me.vehicle)})")
            except StateError:
                pass
