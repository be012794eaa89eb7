"""The delivery service: ``python -m agent.serve``, a companion process that takes orders all day.

One vehicle, one autopilot link for the service's whole life (``--connect``; by default an embedded
``sitl_bridge`` in the mission's world, at 1x). ``--world`` bases the vehicle in another world (a
generated one, ``procedural:SEED`` or ``town:SEED``, a real place, ``osm:EXTRACT``, or a world file): its
home pad is then the street point nearest the world's middle that is clear from the ground up, and its
fence the world's bounds (``sim.tasks.based_in``); ``--home LAT,LON[,ALT_M]`` puts the pad's global
position (the local origin) elsewhere -- but for a real place, whose home is its map's origin, so that its
addresses and an order's latitude and longitude are the real ones. Orders come over HTTP/JSON on
loopback (``--http 127.0.0.1:8080``)::

    curl -s -X POST localhost:8080/orders -d '{"address": "9 Main Street", "key": "order-0001"}'
    curl -s localhost:8080/orders          # every order, oldest first
    curl -s localhost:8080/orders/1        # one, with its state, reason and record folder
    curl -s -X DELETE localhost:8080/orders/1   # cancel a queued one
    curl -s localhost:8080/status          # the vehicle and the queue

and are flown one after another: from the home pad (the mission's start) the agent flies to the order's
address with the network (the shipped generalist by default), lands there and disarms (the delivery),
then takes off again and flies itself home the same way and lands. An order with ``"drop": "gripper"``
is loaded on the pad (MAV_CMD_DO_GRIPPER, grab), released from 2 m over the point (release, as PX4's
payload deliverer takes it: IN_PROGRESS, then ACCEPTED) and flown home from the air; the service reads
``PD_GRIPPER_EN`` at its start and refuses gripper orders (422) for a vehicle without one. A failed
delivery leaves the vehicle holding where it stopped, and the agent flies it home from there (one that
crashed, or that the autopilot is landing, is waited for and, once landed, flown home from the ground);
the queue goes on only when the vehicle is on the pad, disarmed and healthy. A vehicle that cannot be
brought home halts the queue (``GET /status`` says why; the orders wait). An order is flown only when the pack holds
its trip there and back above PX4's low-battery reserve, by the charge the autopilot reports
(``agent.energy_check``); until then it waits in the queue and the vehicle on its pad, charging where the pad has a
charger (``GET /status``'s ``battery``: what the trip needs, what the pack has).

Orders live in SQLite (``OUT/orders.sqlite``, ``agent.orders``): a service killed with SIGKILL and
started again marks the order that was flying as failed, brings the vehicle home and goes on with the
queue. Each flight's record is written as ``agent.fly`` writes it, under ``OUT/orders/ID/{delivery,return}/``.
Progress goes to the autopilot as STATUSTEXT ("order 12: delivered to 9 Main Street"), which PX4 forwards
to the ground station where its links forward (``mavlink start -f``, as in its SITL), and so does
``sitl_bridge``.

``--vehicles N`` serves a simulated fleet: the embedded bridge's N vehicles in one airspace (each in the others'
depth cameras and collision checks), each on a pad of its own on the world's streets (``sim.pads``, 20 m apart),
a companion (``Service``) for each, and one dispatcher (``agent.fleet.Fleet``) behind the same orders API: each
order goes to the nearest idle vehicle whose pack holds the trip, once its corridor keeps clear of every vehicle in
the air; ``GET /status`` lists the vehicles and the closest any two have come, and the bridge writes what it saw
(collisions, the closest approach) to ``OUT/bridge_stats.json`` when it stops. Against real autopilots, ``--connect``
once per vehicle, each with its ``--camera`` in the same order, serves them as a fleet the same way: each vehicle's
pad is where it stands when its companion's link comes up. ``--dispatcher URL --vehicle I`` makes this process one
vehicle's companion in a fleet whose dispatcher runs apart (``python -m agent.dispatch``; ``agent.companion``): its
orders come from there, it has no orders API of its own, and its pad is saved in ``OUT/pad_I.json``.

``GET /`` is the page (``agent.page``): the world's map drawn in the browser from ``GET /map``, every vehicle live on
it (where it is, its heading, mode, battery, order and path so far) from the server-sent events of ``GET /events``,
the orders and their states, and a form to order to an address::

    python -m agent.serve --vehicles 4     # then open http://127.0.0.1:8080/

The HTTP side is ``agent.api``.
"""

from __future__ import annotations

import argparse
import math
import signal
import sys
import threading
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
from pymavlink.dialects.v20 import common as M

from agent.api import serve_api
from agent.energy_check import Px4Battery, check_charge
from agent.flight.config import REPO, SHIPPED_MODEL, VEHICLE_LOGS, FlyConfig
from agent.flight.embedded import EMBEDDED_SETTLE_M, EMBEDDED_SETTLE_QUIET_M, EmbeddedBridge, bridge_config
from agent.flight.flight import battery_reading
from agent.flight.link import origin_offset_ned
from agent.flight.records import recorded_flight
from agent.navigator import add_flag as add_navigation_flag
from agent.navigator import navigation_for
from agent.orders import (
    DELIVERED,
    FAILED,
    FLYING,
    RETURNED,
    Order,
    OrderBook,
    OrderError,
    StateError,
    parse_order,
)
from agent.shield import add_flag, shield_for
from agent.tokens import is_loopback, read_token
from agent.vehicle_link import CommandRefused, DepthCamera, LinkError, VehicleLink
from sim.config import ConfigError
from sim.geodesy import MapProjection
from sim.mission import Destination, Home, Mission, Start
from sim.mission_loader import resolve_mission
from sitl_bridge.px4 import VELOCITY_XY_Z_YAW_RATE_MASK, FlightMode
from sitl_bridge.server import speed_label

STOPPED_IN_FLIGHT = ("the service was stopped (SIGTERM or Ctrl-C) during this flight; the autopilot's failsafe "
                     "took the vehicle (offboard lost: hold, then land, as PX4 does); its record has what was flown")
"""Why an order in the air when the service is told to stop is marked failed then, not at the next start."""
HOME_TIMEOUT_S = 300.0
"""Wall seconds allowed for a vehicle in the air at the service's start (or after a failure) to land."""
STATUSTEXT_MAX_CHARS = 50
AIRBORNE_M = 0.5
"""A vehicle armed and this far above home or more is in the air (a fleet's others give way to it, or it to them)."""
LANDING_DRIFT_M = 1.0
"""The vehicle is on the pad within the mission's goal radius (where the agent lands) plus this, metres."""


class Dispatcher:
    """Turns a checked order request into the point it is delivered at (mission frame, metres), or refuses it
    with an ``OrderError`` (422) that names the field: an unknown address, a point outside the fence or on
    the pad."""

    def __init__(self, base: Mission, world):
        self.base, self.world = base, world
        self.projection = MapProjection(base.home.lat_deg, base.home.lon_deg)

    def place(self, request) -> tuple[float, float, str | None]:
        """(north m, east m, the world's spelling of the address or None) of the point the order is delivered at."""
        from sim.addresses import address_named
        f = self.base.geofence
        if request.address is not None:
            try:
                a = address_named(self.world, request.address)
            except KeyError as e:
                raise OrderError("address", e.args[0], 422) from None
            north, east, name, what, field = a.north_m, a.east_m, a.name, f"the address {a.name!r}", "address"
        else:
            name = None
            north, east = self.projection.project(request.lat_deg, request.lon_deg)
            what, field = f"({request.lat_deg}, {request.lon_deg})", "lat_deg"
        if not f.contains(north, east):
            raise OrderError(field, f"{what} is at north {north:.1f} m, east {east:.1f} m from home: outside the "
                                    f"geofence (north [{f.north_min_m:g}, {f.north_max_m:g}], east "
                                    f"[{f.east_min_m:g}, {f.east_max_m:g}])", 422)
        pad = self.base.start
        if math.hypot(north - pad.north_m, east - pad.east_m) <= self.base.goal_radius_m:
            raise OrderError(field, f"{what} is on the home pad (within {self.base.goal_radius_m:g} m)", 422)
        return round(north, 3), round(east, 3), name


def submit_order(book: OrderBook, dispatcher: Dispatcher, gripper: bool | None, body) -> tuple[Order, bool]:
    """``POST /orders``'s body checked (``agent.orders.parse_order``; a gripper drop for a vehicle with ``gripper``
    False refused), placed (``Dispatcher.place``) and queued in ``book``: (the order, whether it is new)."""
    request = parse_order(body)
    if request.drop == "gripper" and gripper is False:
        raise OrderError("drop", "this vehicle has no gripper (its PD_GRIPPER_EN is not 1)", 422)
    north, east, name = dispatcher.place(request)
    return book.submit(replace(request, address=name), north, east)


def way_out_of(world, order: Order) -> tuple[float, float] | None:
    """Where a vehicle that delivered ``order`` in ``world`` first flies after its take-off: for an address, the end
    of its approach on the street (known clear; the agent was trained from starts on streets, not at doors)."""
    if order.address is None:
        return None
    from sim.addresses import address_named
    return address_named(world, order.address).street_ne


class Service:
    """One vehicle's delivery service: the order book, the autopilot link and the worker that flies the queue."""

    def __init__(self, base: Mission, book: OrderBook, net, meta, out: Path, connect: str, camera: str,
                 config: FlyConfig = FlyConfig(), log=print, vehicle_logs: Path | None = None, vehicle: int = 0,
                 pad: Start | None = None, pad_here: bool = False):
        """``vehicle_logs``: the embedded bridge's log folder, whose files the flights' records name. In a fleet
        (``agent.fleet``): ``vehicle`` the vehicle's index, ``pad`` its pad (default the mission's start), or, with
        ``pad_here``, where the vehicle stands when its link comes up (a real autopilot on its own pad)."""
        from sim.world_loader import load_mission_world
        base = base if pad is None else replace(base, start=pad)
        self.base, self.book, self.net, self.meta, self.out = base, book, net, meta, Path(out)
        self.vehicle, self.pad, self.pad_here = vehicle, base.start, pad_here
        self.fleet = None
        """The fleet's dispatcher (``agent.fleet.Fleet``) that gives this vehicle its orders; None: it takes the
        queue's oldest itself."""
        self.flying: Order | None = None
        """The order this vehicle was given and flies (its corridor keeps the fleet's others away)."""
        self.trip_started = 0.0
        """When the fleet gave it its order (monotonic seconds): the trip dispatched first has the right of way."""
        self.giving_way_to: int | None = None
        """The vehicle it holds for now (``agent.fleet.Fleet.advise``), or None."""
        self.agent_flying = False
        """Its agent flies it now (offboard): it can give way to another vehicle."""
        self.vehicle_logs = vehicle_logs
        self.connect_url, self.camera_url, self.config, self.log = connect, camera, config, log
        self.world = load_mission_world(base)
        self.dispatcher = Dispatcher(base, self.world)
        self.stop = threading.Event()
        self.state = "starting"
        """What the vehicle does: starting, idle, flying order N, returning, halted."""
        self.halted: str | None = None
        """Why the queue stopped (the vehicle could not be brought home), or None."""
        self.current: int | None = None
        self.gripper: bool | None = None
        """The vehicle has a gripper (PX4's PD_GRIPPER_EN is 1); None until the link is up."""
        self.link: VehicleLink | None = None
        self.camera: DepthCamera | None = None
        self.offset_ned = np.zeros(3)
        self._last_heartbeat = 0.0
        self.px4_battery = Px4Battery()
        """The autopilot's battery parameters, read at the link's start (``agent.energy_check``)."""
        self.battery: dict | None = None
        """The last charge check: the order, what the trip needs and what the pack has above PX4's reserve."""

    # ------------------------------------------------------------------ the dispatcher's side (HTTP threads)
    def submit(self, body) -> tuple[Order, bool]:
        return submit_order(self.book, self.dispatcher, self.gripper, body)

    def status(self) -> dict:
        counts = self.book.counts()
        tel = self.link.telemetry if self.link is not None else None
        pos = self.where_ned() if tel is not None else None
        return {"vehicle": self.state, "halted": self.halted, "order": self.current, "orders": counts,
                "armed": None if tel is None or tel.heartbeat is None else tel.armed, "gripper": self.gripper,
                "north_m": None if pos is None else round(float(pos[0]), 2),
                "east_m": None if pos is None else round(float(pos[1]), 2),
                "alt_m": None if pos is None else round(float(-pos[2]), 2),
                "from_pad_m": None if pos is None else round(self.from_pad_m(pos), 2),
                "battery": self.battery, "mission": self.base.name, "world": self.base.world,
                "index": self.vehicle, "pad": [self.pad.north_m, self.pad.east_m], "giving_way_to": self.giving_way_to}

    def view(self) -> dict:
        """What the page shows of this vehicle (``agent.live.vehicle_view``)."""
        from agent.live import vehicle_view
        return vehicle_view(self)

    # ------------------------------------------------------------------ the worker
    def run(self) -> None:
        """Fly the queue until ``stop`` is set (the worker thread's body)."""
        try:
            self._open()
            for o in self.book.recover() if self.fleet is None else ():  # a fleet recovers its book once
                self.say(f"order {o.id}: failed (the service stopped during its flight)")
            self._come_home(self.out / "recovery" / f"{time.strftime('%Y%m%dT%H%M%S')}{self._suffix}")
            while not self.stop.is_set():
                order = self._next_order()
                if order is None:
                    self._idle(0.2)
                    continue
                try:
                    self._deliver(order)
                finally:
                    self.flying = None
        except (LinkError, OSError) as e:
            self.halted = f"the autopilot link failed: {e}"
            self.state = "halted"
            self.log(f"agent.serve: {self.halted}")
        finally:
            for closer in (self.link, self.camera):
                if closer is not None:
                    closer.close()

    @property
    def _suffix(self) -> str:
        """``_I`` after the names of vehicle I's files in a fleet (none for a lone vehicle's)."""
        return "" if self.fleet is None else f"_{self.vehicle}"

    def _next_order(self) -> Order | None:
        """The order to fly now: the fleet's choice for this vehicle, or the queue's oldest once the pack holds its
        trip; None (the state says why) if none."""
        if self.halted:
            self.state = "halted"
            return None
        if self.fleet is not None:
            order = self.fleet.next_for(self)
            if order is None:
                self.state = "idle"
            return order
        order = self.book.next_queued()
        if order is None:
            self.state = "idle"
            return None
        return order if self._charged_for(order) else None

    def _open(self) -> None:
        self.out.mkdir(parents=True, exist_ok=True)
        self.link = VehicleLink(self.connect_url, tlog=str(self.out / f"service{self._suffix}.tlog"))
        self.camera = DepthCamera(self.camera_url)
        self._attach_idle()
        self.link.wait_autopilot(self.config.connect_timeout_s)
        self.link.wait_health(self.config.connect_timeout_s)
        self.offset_ned = origin_offset_ned(self.link, self.dispatcher.projection, self.base.home.alt_m)
        if self.pad_here:
            self._pad_where_it_stands()
        try:
            self.gripper = self.link.read_param_int("PD_GRIPPER_EN") == 1
        except LinkError as e:
            self.log(f"no gripper: {e}")
            self.gripper = False
        self.px4_battery = Px4Battery.read(self.link.read_param)
        self.log(f"connected to system {self.link.target_system} on {self.link.url}"
                 f"{', with a gripper' if self.gripper else ''}")

    def _pad_where_it_stands(self) -> None:
        """The pad (``pad_here``), in the mission frame, where its flights home land: as saved in ``OUT/pad_I.json`` at
        this companion's first start; else where the vehicle stands, or, if it is in the air (a companion started
        while its vehicle flies), the autopilot's home (HOME_POSITION: where it armed); saved there (atomically)."""
        import json

        from agent.checkpoint import atomic_write
        saved, tel = self.out / f"pad{self._suffix}.json", self.link.telemetry
        try:
            north, east = (float(x) for x in json.loads(saved.read_text())["pad_ne_m"])
            how = f"as {saved} says"
        except FileNotFoundError:
            north = None
        except (ValueError, KeyError, TypeError) as e:
            self.log(f"{saved}: pad_ne_m: expected [north, east] metres ({type(e).__name__}: {e}); taken anew")
            north = None
        if north is None:
            self.link.until(lambda: tel.local is not None, self.config.connect_timeout_s, "the local position")
            north, east = self.where_ne()
            how = "where it stands"
            if tel.armed and -self.where_ned()[2] >= AIRBORNE_M:
                self.link.request_message(M.MAVLINK_MSG_ID_HOME_POSITION)
                self.link.until(lambda: tel.home is not None, self.config.connect_timeout_s, "HOME_POSITION")
                north, east, how = tel.home.x + self.offset_ned[0], tel.home.y + self.offset_ned[1], "its home"
            atomic_write(saved, lambda tmp: tmp.write_text(json.dumps({"pad_ne_m": [round(north, 2),
                                                                                   round(east, 2)]}) + "\n"))
        self.pad = Start(round(float(north), 2), round(float(east), 2), self.pad.yaw_deg)
        self.base = replace(self.base, start=self.pad)
        self.dispatcher = Dispatcher(self.base, self.world)
        self.log(f"its pad: {how}, north {self.pad.north_m:g} m, east {self.pad.east_m:g} m")

    def _attach_idle(self) -> None:
        """Between flights: every depth frame answered with "hold where you are" (a lockstep bridge waits for
        an answer), telemetry kept, STATUSTEXT logged."""
        link = self.link
        link.on_message = None
        link.on_statustext = lambda severity, text: self.log(f"autopilot: {text}")

        def hold(frames):
            local = link.telemetry.local
            z = local.z if local is not None else 0.0
            for frame in frames:
                link.send_setpoint(VELOCITY_XY_Z_YAW_RATE_MASK, z, np.zeros(3), 0.0, frame.time_boot_us // 1000)
        link.attach_camera(self.camera, hold)

    def _idle(self, wait_s: float) -> None:
        now = time.monotonic()
        if now - self._last_heartbeat >= 1.0:
            self.link.heartbeat()  # a companion computer's heartbeat, 1 Hz
            self._last_heartbeat = now
        self.link.wait(wait_s)

    def say(self, text: str, severity: int = M.MAV_SEVERITY_INFO) -> None:
        """Log ``text`` and send it to the autopilot as STATUSTEXT (forwarded to the ground station)."""
        self.log(text)
        if self.link is not None and self.link.target_system:
            self.link.mav.statustext_send(severity, text.encode()[:STATUSTEXT_MAX_CHARS])

    @property
    def pad_radius_m(self) -> float:
        return self.base.goal_radius_m + LANDING_DRIFT_M

    def from_pad_m(self, pos_ne) -> float:
        """Horizontal distance from the home pad (the mission's start) to ``pos_ne``, metres."""
        pad = self.base.start
        return math.hypot(pos_ne[0] - pad.north_m, pos_ne[1] - pad.east_m)

    def where_ne(self) -> tuple[float, float] | None:
        """The vehicle's north/east in the mission frame (metres), from LOCAL_POSITION_NED."""
        pos = self.where_ned()
        return None if pos is None else (float(pos[0]), float(pos[1]))

    def where_ned(self) -> np.ndarray | None:
        """The vehicle's position in the mission frame (north, east, down metres), from LOCAL_POSITION_NED."""
        local = self.link.telemetry.local if self.link is not None else None
        if local is None:
            return None
        return np.array([local.x, local.y, local.z]) + self.offset_ned

    def in_the_air(self) -> np.ndarray | None:
        """The vehicle's position (mission frame NED, metres) if it is armed and ``AIRBORNE_M`` up or more, else
        None."""
        pos = self.where_ned()
        if pos is None or not self.link.telemetry.armed or -pos[2] < AIRBORNE_M:
            return None
        return pos

    def _traffic(self, pos_ned) -> float | None:
        """The flight's question at each decision (``agent.flight.Flight.traffic``), put to the fleet."""
        self.agent_flying = pos_ned is not None
        if pos_ned is None:
            self.giving_way_to = None
            return None
        return self.fleet.advise(self, pos_ned)

    def _wait_for_clear_air(self) -> None:
        """In a fleet, on the ground: wait (answering the camera, charging) until no other vehicle is in the air
        near enough to meet this one's climb (``agent.fleet.Fleet.clear_for_take_off``), ``HOME_TIMEOUT_S`` at most."""
        if self.fleet is None or self.link.telemetry.armed:
            return
        end, said = time.monotonic() + HOME_TIMEOUT_S, False
        while not self.fleet.clear_for_take_off(self) and not self.stop.is_set() and time.monotonic() < end:
            if not said:
                self.log("waiting for the air above to clear before taking off")
                said = True
            self._idle(0.2)

    def _fly(self, mission: Mission, out: Path, depart_ne=None, drop: str = "land", land_failed: bool = True):
        config = replace(self.config, drop=drop, land_failed=land_failed)
        self._wait_for_clear_air()
        result = recorded_flight(mission, self.net, self.meta, self.link, self.camera, out, config, log=self.log,
                                 world=self.world, depart_ne=depart_ne, vehicle_logs=self.vehicle_logs,
                                 traffic=None if self.fleet is None else self._traffic)
        self._attach_idle()
        self.log(result.line(mission.name))
        return result

    def reported_charge(self) -> tuple[float, float]:
        """(remaining 0..1, NaN unknown; current A, negative charging) as SYS_STATUS says."""
        sys_status = self.link.telemetry.sys_status if self.link is not None else None
        if sys_status is None:
            return math.nan, 0.0
        pct = battery_reading(sys_status)["remaining_pct"]
        return (math.nan if pct is None else pct / 100.0,
                0.0 if sys_status.current_battery == -1 else sys_status.current_battery / 100.0)

    def charge_check(self, order: Order):
        """Whether the pack holds ``order``'s trip from this vehicle's pad and back (``agent.energy_check``)."""
        reported, current_a = self.reported_charge()
        return check_charge(reported, self.from_pad_m((order.north_m, order.east_m)), self.base.cruise_alt_m,
                            self.px4_battery, current_a)

    def _charged_for(self, order: Order) -> bool:
        """Whether the pack holds the delivery's energy there and back above PX4's reserve (``agent.energy_check``,
        by SYS_STATUS's remaining charge; unknown: yes). If not, the order waits in the queue and the vehicle on its
        pad (charging, where the pad has a charger), said once."""
        check, reported = self.charge_check(order), self.reported_charge()[0]
        waited = self.battery is not None and self.battery["order"] == order.id and not self.battery["ok"]
        self.battery = {"order": order.id, "ok": check.ok, "need_wh": round(check.need_wh, 1),
                        "have_wh": None if math.isinf(check.have_wh) else round(check.have_wh, 1),
                        "remaining_pct": None if math.isnan(reported) else round(reported * 100)}
        if check.ok:
            if waited:
                self.say(f"order {order.id}: charged enough, flying")
            return True
        if not waited:
            self.say(f"order {order.id}: waits on the pad, battery low")
            self.log(f"order {order.id}: {check.why()}")
        self.state = f"charging for order {order.id}"
        return False

    def _deliver(self, order: Order) -> None:
        record = self.out / "orders" / str(order.id)
        try:
            self.book.move(order.id, FLYING, "flying to the address", str(record), vehicle=self.vehicle)
        except StateError:
            return  # cancelled since it was read from the queue
        self.current = order.id
        if order.drop == "gripper" and not self._load_parcel(order):
            self.current = None
            return
        self.state = f"flying order {order.id}"
        self.say(f"order {order.id}: flying to {order.label}")
        mission = replace(self.base, name=f"order {order.id}",
                          destination=Destination(order.north_m, order.east_m, order.address))
        result = self._fly(mission, record / "delivery", drop=order.drop, land_failed=False)  # held: flown home
        if result.ok and (result.landed or result.dropped):
            how = (f"released by the gripper {result.drop_miss_m:.1f} m from the point" if result.dropped
                   else "landed and disarmed")
            self.book.move(order.id, DELIVERED, f"delivered: {result.reason}, {how}")
            self.say(f"order {order.id}: delivered to {order.label}")
        else:
            if result.ok:
                why = (f"{result.reason}, but the gripper did not release: {result.drop_error or 'no answer'}"
                       if order.drop == "gripper" else f"{result.reason}, but did not land there")
            else:
                why = f"{result.outcome}: {result.reason}"
            self.book.move(order.id, FAILED, why)
            self.say(f"order {order.id}: failed ({result.outcome})", M.MAV_SEVERITY_WARNING)
        self.state = f"returning from order {order.id}"
        # from the point (landed there, or holding over it after a drop): out by the address's approach first;
        # from anywhere else, straight from where it holds
        home = self._come_home(record / "return", self.way_out(order) if result.ok else None,
                               from_the_air=result.holding)
        delivered = self.book.get(order.id)
        if home and delivered.state == DELIVERED:
            self.book.move(order.id, RETURNED, f"{delivered.reason}; the vehicle is home")
            self.say(f"order {order.id}: home again")
        self.current = None

    def _load_parcel(self, order: Order) -> bool:
        """On the pad, close the gripper on the order's parcel (DO_GRIPPER grab; ACCEPTED at once if it is closed
        already). False, and the order failed without a flight, if the vehicle has no gripper or it refuses."""
        try:
            if not self.gripper:
                raise LinkError("this vehicle has no gripper (its PD_GRIPPER_EN is not 1)")
            self.link.command(M.MAV_CMD_DO_GRIPPER, 1, M.GRIPPER_ACTION_GRAB)
        except LinkError as e:  # CommandRefused too
            self.book.move(order.id, FAILED, f"not flown: the parcel could not be loaded: {e}")
            self.say(f"order {order.id}: failed (the parcel could not be loaded)", M.MAV_SEVERITY_WARNING)
            return False
        return True

    def way_out(self, order: Order) -> tuple[float, float] | None:
        """Where a vehicle that delivered ``order`` first flies after its take-off: for an address, the end of
        its approach on the street (known clear; the agent was trained from starts on streets, not at doors)."""
        return way_out_of(self.world, order)

    def _come_home(self, out: Path, depart_ne=None, from_the_air: bool = False) -> bool:
        """Bring the vehicle to the pad, landed and disarmed: wait for a vehicle in the air to land (or land
        it), then, if it is not on the pad, fly it home with the agent (by ``depart_ne`` first, if given).
        ``from_the_air``: a vehicle holding in the air (after a gripper drop) is flown home from there.
        False (and the queue halted) if it cannot be."""
        link, tel = self.link, self.link.telemetry
        try:
            if tel.armed and not from_the_air:
                if tel.mode != FlightMode.LAND:
                    link.land()
                link.until(lambda: not tel.armed, HOME_TIMEOUT_S, "the vehicle to land and disarm")
            pos = self.where_ne()
            pad = self.base.start
            if pos is not None and self.from_pad_m(pos) > self.pad_radius_m:
                self.state = "returning"
                start = pos if depart_ne is None else depart_ne
                mission = replace(self.base, name="home", start=Start(start[0], start[1], pad.yaw_deg),
                                  destination=Destination(pad.north_m, pad.east_m))
                result = self._fly(mission, out, depart_ne)
                if not (result.ok and result.landed):
                    raise LinkError(f"the flight home ended {result.outcome}: {result.reason}")
            link.wait_health(self.config.connect_timeout_s)
        except (CommandRefused, LinkError, ConfigError) as e:
            self.halted = f"the vehicle is not home: {e}"
            self.state = "halted"
            self.say(f"queue halted: {self.halted}"[:200], M.MAV_SEVERITY_CRITICAL)
            return False
        self.state = "idle"
        return True


def parse_http(text: str, token_file: str | None = None) -> tuple[str, int]:
    """``--http HOST:PORT`` -> (host, port); ValueError for a bad one, or for an address beyond loopback without
    ``token_file`` (``--token-file``)."""
    host, sep, port = text.rpartition(":")
    if not sep or not port.isdigit() or not 0 <= int(port) <= 65535:
        raise ValueError(f"--http: expected HOST:PORT, e.g. 127.0.0.1:8080 (got {text!r})")
    host = host or "127.0.0.1"
    if token_file is None and not is_loopback(host):
        raise ValueError(f"--http {text}: serving beyond loopback needs --token-file (anyone who can reach it "
                         f"could send the vehicles anywhere)")
    return host, int(port)


def parse_home(text: str) -> Home:
    """``LAT,LON`` or ``LAT,LON,ALT_M`` (degrees WGS-84, metres above mean sea level) -> a checked ``Home``."""
    parts = text.split(",")
    try:
        values = [float(x) for x in parts]
    except ValueError:
        values = []
    if len(values) not in (2, 3) or not all(math.isfinite(v) for v in values):
        raise ValueError(f"--home: expected LAT,LON or LAT,LON,ALT_M in degrees and metres, e.g. 41.2757,1.9871,0 "
                         f"(got {text!r})")
    home = Home(*values)
    try:
        home.validate()
    except ConfigError as e:
        raise ValueError(f"--home: {e.field} {e.reason}") from None
    return home


def service_mission(mission: str, world: str | None = None, home: str | None = None) -> Mission:
    """The service's base: ``mission`` (its home, pad = its start, fence and rules), based in ``world`` if given
    and not its own (``sim.tasks.based_in``; a real place, ``osm:FILE``, brings its own home), with its home at
    ``home`` (``parse_home``) if given."""
    from sim.tasks import based_in
    from sim.world_loader import osm_ref
    if world is not None and home is not None and osm_ref(world) is not None:
        raise ValueError("--home: a real place's home is the origin its map is projected about (leave --home out)")
    base = resolve_mission(mission)
    if world is not None and world != base.world:
        try:
            base = based_in(base, world)
        except ValueError as e:
            raise ValueError(f"--world: {e}") from None
    return base if home is None else replace(base, home=parse_home(home))


def service_pads(base: Mission, vehicles: int) -> tuple[tuple[float, float], ...]:
    """The pads (north, east metres) of a simulated fleet of ``vehicles`` based on ``base``: its start, and the others
    on the world's streets (``sim.pads.fleet_pads``) 3 m inside the fence at least."""
    from sim.pads import fleet_pads
    from sim.world_loader import load_mission_world
    f = base.geofence
    return fleet_pads(load_mission_world(base), (base.start.north_m, base.start.east_m), vehicles, base.cruise_alt_m,
                      bounds_ne=(f.north_min_m + 3, f.east_min_m + 3, f.north_max_m - 3, f.east_max_m - 3))


def stop_on_sigterm(signum, frame) -> None:
    """The SIGTERM handler of ``agent.serve`` and ``agent.dispatch``: SIGTERM stops them as Ctrl-C does."""
    signal.signal(signal.SIGTERM, signal.SIG_IGN)  # once: a second one must not break the stopping
    raise KeyboardInterrupt


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        host, port, speed, base = _settings(args)
        token = read_token(args.token_file) if args.token_file else None
    except (ValueError, ConfigError) as e:
        print(f"agent.serve: {e}", file=sys.stderr)
        return 2
    try:
        net, meta = _load_network(args.model)
        shield = shield_for(meta.task, args.collision_prevention)
        navigation = navigation_for(meta.task, args.navigation, base.camera.model)
    except ValueError as e:
        print(f"agent.serve: {e}", file=sys.stderr)
        return 2
    print(f"network: {args.model or SHIPPED_MODEL} ({type(net).__name__})", flush=True)
    out = Path(args.out or REPO / "runs" / "serve")
    config, bridge = FlyConfig(prevention=shield, navigation=navigation), None
    signal.signal(signal.SIGTERM, stop_on_sigterm)
    if args.dispatcher is not None:
        return _serve_companion(args, base, net, meta, out, config, token)
    book = OrderBook(out / "orders.sqlite")
    try:
        if args.vehicles > 1:
            return _serve_fleet(args, base, book, net, meta, out, config, speed, host, port, token)
        if args.connect is not None and len(args.connect) > 1:
            links = list(zip(args.connect, args.camera))
            return serve_api(*_fleet_of(base, book, net, meta, out, config, links), host, port, out, token)
        if args.connect is None:
            bridge = EmbeddedBridge(bridge_config(base, speed, args.seed, args.noise, log_dir=str(out / VEHICLE_LOGS),
                                                  battery_charge=args.battery_charge),
                                    stats_path=out / "bridge_stats.json").__enter__()
            connect, camera, config = _embedded_link(bridge, args, speed, config)
        else:
            connect, camera = args.connect[0], (args.camera or ["udp://0.0.0.0:5600"])[0]
        service = Service(base, book, net, meta, out, connect, camera, config, vehicle_logs=(
                              out / VEHICLE_LOGS if bridge is not None else None),
                          log=lambda text: print(text, flush=True))
        return serve_api(service, None, host, port, out, token)
    except KeyboardInterrupt:
        lost = book.recover(STOPPED_IN_FLIGHT)
        said = "".join(f"; order {o.id}, in the air, marked {o.state}" for o in lost)
        print(f"agent.serve: stopping{said}", flush=True)
        return 0
    finally:
        if bridge is not None:
            bridge.__exit__()
        book.close()


def _parser() -> argparse.ArgumentParser:
    """The command line's flags (the module docstring its description)."""
    p = argparse.ArgumentParser(prog="python -m agent.serve", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--connect", default=None, action="append", metavar="URL",
                   help="autopilot MAVLink URL, e.g. udpin://0.0.0.0:14540; default: an embedded sitl_bridge. Given "
                        "again, a fleet of real autopilots: a companion per URL, each vehicle's pad where it stands "
                        "when its link comes up, one dispatcher")
    p.add_argument("--camera", default=None, action="append", metavar="URL",
                   help="depth stream URL (default: the bridge's, udp://0.0.0.0:5600); with several --connect, one "
                        "--camera for each, in the same order")
    p.add_argument("--mission", default="missions/D1.yaml",
                   help="the service's world, home, home pad (its start), fence and cruise altitude "
                        "(default %(default)s)")
    p.add_argument("--world", default=None,
                   help="base the vehicle in this world: procedural:SEED, town:SEED, osm:EXTRACT (a real place, its "
                        "home the map's origin) or a world file (its pad: the street point nearest its middle; its "
                        "fence: its bounds)")
    p.add_argument("--home", default=None, metavar="LAT,LON[,ALT_M]",
                   help="the pad's global position (default the mission's home)")
    p.add_argument("--model", default=None, help="network file, .pt or its ONNX export .onnx (flown by ONNX Runtime, "
                                                "without torch; default: the shipped generalist)")
    p.add_argument("--http", default="127.0.0.1:8080", help="where the orders API listens (port 0: any free port); "
                                                             "an address other than loopback needs --token-file")
    p.add_argument("--token-file", default=None, metavar="PATH",
                   help="a file whose first line is the token every request must carry (Authorization: Bearer "
                        "TOKEN; 16 characters at least); without it the API is open, on loopback only")
    p.add_argument("--out", default=None, help="folder for orders.sqlite and the flight records (default runs/serve)")
    p.add_argument("--speed", default="1", help="embedded bridge: sim-time factor or 'max' (default 1)")
    p.add_argument("--seed", type=int, default=0, help="embedded bridge: seed of the start jitter and noise")
    p.add_argument("--no-noise", dest="noise", action="store_false", help="embedded bridge: no noise")
    p.add_argument("--vehicles", type=int, default=1,
                   help="a simulated fleet: an embedded bridge with this many vehicles in one airspace, each on a pad "
                        "of its own (sim.pads), a companion for each and one dispatcher (agent.fleet) behind the "
                        "one orders API (default 1)")
    p.add_argument("--dispatcher", default=None, metavar="URL",
                   help="a companion of a fleet whose dispatcher (python -m agent.dispatch) is at URL "
                        "(http://HOST:PORT; its token from --token-file): its orders come from there, its vehicle the "
                        "one of --connect, its pad where it stands; no orders API of its own")
    p.add_argument("--vehicle", type=int, default=None, metavar="I",
                   help="with --dispatcher: this vehicle's index in the dispatcher's fleet (0 to its --vehicles - 1)")
    p.add_argument("--battery-charge", type=float, default=1.0, metavar="FRACTION",
                   help="embedded bridge: the pack's charge at the start, of full (default 1; it charges on the pad)")
    add_flag(p)
    add_navigation_flag(p)
    return p


def _settings(args: argparse.Namespace) -> tuple[str, int, float, Mission]:
    """The flags checked: (HTTP host, port, the embedded bridge's sim-time factor (inf: as fast as it goes), the
    service's base mission). Raises ValueError or ConfigError for a bad one."""
    host, port = parse_http(args.http, args.token_file)
    speed = math.inf if args.speed in ("max", "inf") else float(args.speed)
    if not 1 <= args.vehicles <= 16:
        raise ValueError(f"--vehicles {args.vehicles}: expected 1 to 16")
    if args.vehicles > 1 and args.connect is not None:
        raise ValueError("--vehicles is a simulated fleet (an embedded bridge): it cannot be given with --connect (a "
                         "fleet of real autopilots is one --connect per vehicle)")
    connects, cameras = len(args.connect or ()), len(args.camera or ())
    if connects > 16:
        raise ValueError(f"--connect given {connects} times: at most 16 vehicles")
    if connects > 1 and cameras != connects:
        raise ValueError(f"--connect given {connects} times and --camera {cameras}: a fleet of real autopilots needs "
                         f"one --camera per --connect, in the same order")
    if connects <= 1 and cameras > 1:
        raise ValueError(f"--camera given {cameras} times for one vehicle")
    if args.dispatcher is not None and (connects != 1 or args.vehicles > 1 or args.vehicle is None):
        raise ValueError("--dispatcher makes this a companion of one vehicle: give it one --connect (and its "
                         "--camera) and its index in the fleet, --vehicle I")
    if args.dispatcher is None and args.vehicle is not None:
        raise ValueError("--vehicle is a companion's index in a dispatcher's fleet: give it with --dispatcher URL")
    if args.vehicle is not None and not 0 <= args.vehicle < 16:
        raise ValueError(f"--vehicle {args.vehicle}: expected 0 to 15")
    if not 0.0 <= args.battery_charge <= 1.0:
        raise ValueError(f"--battery-charge {args.battery_charge}: expected a fraction of full in [0, 1]")
    base = service_mission(args.mission, args.world, args.home)
    return host, port, speed, base


def _load_network(model: str | None):
    """(network, ``ModelMeta``) of the file ``model`` (None: the shipped generalist; ``.onnx``: ONNX Runtime, no
    torch), on one thread."""
    from agent.network_file import load_network

    return load_network(model or SHIPPED_MODEL)


def _embedded_link(bridge: EmbeddedBridge, args: argparse.Namespace, speed: float,
                   config: FlyConfig) -> tuple[str, str, FlyConfig]:
    """The started embedded ``bridge``'s (MAVLink URL, camera URL (``--camera`` if given), ``config`` with the
    bridge's settle thresholds), announced on stdout."""
    connect, camera = bridge.connect_url, args.camera or bridge.camera_url
    settle = EMBEDDED_SETTLE_M if args.noise else EMBEDDED_SETTLE_QUIET_M
    config = replace(config, settle_alt_m=settle, settle_speed_mps=settle)
    print(f"embedded sitl_bridge: {connect}, camera {camera}, speed {speed_label(speed)}, lockstep", flush=True)
    return connect, camera, config


def _serve_companion(args, base: Mission, net, meta, out: Path, config: FlyConfig, token: str | None) -> int:
    """``--dispatcher URL``: the companion of the vehicle at ``--connect``, its orders from the dispatcher
    (``agent.companion``), until told to stop (0: an order in the air marked failed first) or refused (1)."""
    from agent.companion import DispatcherLink

    def log(text: str) -> None:
        print(text, flush=True)
    link = DispatcherLink(args.dispatcher, args.vehicle, token, log=log)
    service = Service(base, link, net, meta, out, args.connect[0], (args.camera or ["udp://0.0.0.0:5600"])[0],
                      config, log=log, vehicle=args.vehicle, pad_here=True)
    link.attach(service)
    print(f"companion of vehicle {args.vehicle}, its dispatcher {args.dispatcher} (records in {out})", flush=True)
    worker = threading.Thread(target=service.run, daemon=True, name="deliveries")
    worker.start()
    threading.Thread(target=link.run, daemon=True, name="reports").start()
    try:
        while worker.is_alive() and link.refused is None:
            worker.join(0.2)
        return 1 if link.refused or service.halted else 0
    except KeyboardInterrupt:
        service.stop.set()
        lost = link.recover(STOPPED_IN_FLIGHT)
        said = "".join(f"; order {o.id}, in the air, marked {o.state}" for o in lost)
        print(f"agent.serve: stopping{said}", flush=True)
        return 0
    finally:
        link.stop.set()


def _serve_fleet(args, base: Mission, book: OrderBook, net, meta, out: Path, config: FlyConfig, speed: float,
                 host: str, port: int, token: str | None) -> int:
    """``--vehicles N``: the embedded bridge's N vehicles in one airspace on N pads, a companion (``Service``) for
    each, one dispatcher (``agent.fleet.Fleet``) behind the orders API, until the deliveries stop."""
    pads = service_pads(base, args.vehicles)
    cfg = replace(bridge_config(base, speed, args.seed, args.noise, vehicles=args.vehicles,
                                log_dir=str(out / VEHICLE_LOGS), battery_charge=args.battery_charge),
                  shared_airspace=True, pads=pads)
    with EmbeddedBridge(cfg, stats_path=out / "bridge_stats.json"):
        settle = EMBEDDED_SETTLE_M if args.noise else EMBEDDED_SETTLE_QUIET_M
        config = replace(config, settle_alt_m=settle, settle_speed_mps=settle)
        print(f"embedded sitl_bridge: {args.vehicles} vehicles in one airspace, pads "
              f"{', '.join(f'({n:g}, {e:g})' for n, e in pads)}, speed {speed_label(speed)}, lockstep", flush=True)
        links = [(f"udpin://127.0.0.1:{cfg.offboard_port + i}", f"udp://127.0.0.1:{cfg.camera_port + i}")
                 for i in range(args.vehicles)]
        return serve_api(*_fleet_of(base, book, net, meta, out, config, links, pads), host, port, out, token)


def _fleet_of(base: Mission, book: OrderBook, net, meta, out: Path, config: FlyConfig, links: list[tuple[str, str]],
              pads=None):
    """(the dispatcher, ``agent.fleet.Fleet``, and its companions) of one vehicle per (MAVLink URL, camera URL) of
    ``links``, on ``pads`` (north, east; None: each where its vehicle stands when its link comes up, as real
    autopilots on their pads), the book's order lost in the air marked."""
    from agent.fleet import Fleet
    fleet = Fleet(book, log=lambda text: print(text, flush=True))
    for i, (connect, camera) in enumerate(links):
        pad = None if pads is None else Start(pads[i][0], pads[i][1], base.start.yaw_deg)
        fleet.add(Service(base, book, net, meta, out, connect, camera, config,
                          log=lambda text, i=i: print(f"[vehicle {i}] {text}", flush=True),
                          vehicle_logs=None if pads is None else out / VEHICLE_LOGS / str(i), vehicle=i, pad=pad,
                          pad_here=pads is None))
    for o in book.recover():
        print(f"order {o.id}: failed (the service stopped during its flight)", flush=True)
    return fleet, fleet.services


if __name__ == "__main__":
    sys.exit(main())
