"""Delivery orders: what a dispatcher asks for, checked, and kept in SQLite so that nothing is lost.

An order names its destination by address (``{"address": "3 Main Street"}``, one of the world's, see
``sim.addresses``) or by coordinates (``{"lat_deg": .., "lon_deg": ..}``), with an optional ``drop``
(``land``, the default: the vehicle lands and disarms there; ``gripper``: it hovers low over the point and
releases the parcel, MAV_CMD_DO_GRIPPER) and an optional idempotency ``key`` (the same key again
is the same order, never a second delivery). ``parse_order`` checks the request's shape;
``OrderBook`` stores orders and walks each through its states:

    queued -> flying -> delivered -> returned
                     -> failed
    queued -> cancelled
    queued -> assigned -> flying ...
                       -> queued (given back)

``assigned`` is a dispatcher's, whose companions run in processes of their own (``agent.companions``): the order
is given to a vehicle (written before the companion hears of it), and becomes ``flying`` when its companion
takes off with it, or goes back to the queue if the companion never had it.

``OrderBook`` is one SQLite file in WAL mode with full synchronisation: a state written is on disk when the
call returns, so a service killed with SIGKILL finds every order as it last said it was; ``recover`` marks an
order that was flying when the service stopped.
"""

from __future__ import annotations

import math
import sqlite3
import threading
import time
from dataclasses import asdict, dataclass
from pathlib import Path

QUEUED, ASSIGNED, FLYING, DELIVERED, FAILED, RETURNED, CANCELLED = (
    "queued", "assigned", "flying", "delivered", "failed", "returned", "cancelled")
STATES = (QUEUED, ASSIGNED, FLYING, DELIVERED, FAILED, RETURNED, CANCELLED)
NEXT_STATES = {QUEUED: (ASSIGNED, FLYING, CANCELLED), ASSIGNED: (FLYING, QUEUED, FAILED), FLYING: (DELIVERED, FAILED),
               DELIVERED: (RETURNED,), FAILED: (), RETURNED: (), CANCELLED: ()}
"""The transitions an order may make."""
DROPS = ("land", "gripper")
"""How a parcel is left: ``land`` at the address and disarm, or release it from the ``gripper`` over it."""
KEY_MAX_CHARS = 200
FIELDS = ("address", "lat_deg", "lon_deg", "drop", "key")


class OrderError(ValueError):
    """A request that is not a valid order: the field (None for the whole body) and what was expected."""

    def __init__(self, field: str | None, reason: str, status: int = 400):
        super().__init__(f"{field}: {reason}" if field else reason)
        self.field, self.reason, self.status = field, reason, status


class StateError(RuntimeError):
    """An order asked to make a transition its state does not allow (cancelling one that is flying, say)."""


@dataclass(frozen=True)
class OrderRequest:
    """A checked request: an address or a latitude and longitude (degrees, WGS-84), how to drop, its key."""

    address: str | None = None
    lat_deg: float | None = None
    lon_deg: float | None = None
    drop: str = "land"
    key: str | None = None


@dataclass(frozen=True)
class Order:
    id: int
    state: str
    address: str | None
    lat_deg: float | None
    lon_deg: float | None
    north_m: float
    east_m: float
    """Where it is delivered, in the service's mission frame (north/east metres from home)."""
    drop: str
    key: str | None
    reason: str
    """Why it is in its state: the flight's outcome and reason once flown."""
    record: str | None
    """The folder of its flight records."""
    created_utc: str
    updated_utc: str
    vehicle: int | None = None
    """The fleet's vehicle that flies or flew it (0 for a one-vehicle service), None until one does."""

    def as_json(self) -> dict:
        return asdict(self)

    @property
    def label(self) -> str:
        return self.address or f"{self.lat_deg:.6f}, {self.lon_deg:.6f}"


def parse_order(body) -> OrderRequest:
    """The decoded JSON body of ``POST /orders`` -> an ``OrderRequest``; ``OrderError`` names the field."""
    if not isinstance(body, dict):
        raise OrderError(None, f"expected a JSON object, got {type(body).__name__}")
    unknown = sorted(set(body) - set(FIELDS))
    if unknown:
        raise OrderError(unknown[0], f"unknown field (expected some of {', '.join(FIELDS)})")
    address, lat, lon = body.get("address"), body.get("lat_deg"), body.get("lon_deg")
    if address is not None and (lat is not None or lon is not None):
        raise OrderError("address", "give an address or lat_deg and lon_deg, not both")
    if address is not None:
        if not isinstance(address, str) or not address.strip():
            raise OrderError("address", f"expected a non-empty string, got {address!r}")
        address = address.strip()
    elif lat is None and lon is None:
        raise OrderError("address", "expected an address, or lat_deg and lon_deg")
    else:
        for name, value, limit in (("lat_deg", lat, 90.0), ("lon_deg", lon, 180.0)):
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise OrderError(name, f"expected a number of degrees, got {value!r}")
            if abs(value) > limit:
                raise OrderError(name, f"must be within [-{limit:g}, {limit:g}] (got {value})")
        lat, lon = float(lat), float(lon)
    drop = body.get("drop", "land")
    if drop not in DROPS:
        raise OrderError("drop", f"expected one of {', '.join(DROPS)} (got {drop!r})")
    key = body.get("key")
    if key is not None and (not isinstance(key, str) or not 0 < len(key) <= KEY_MAX_CHARS):
        raise OrderError("key", f"expected a string of 1 to {KEY_MAX_CHARS} characters, got {key!r}")
    return OrderRequest(address, lat, lon, drop, key)


def _utc() -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())


SCHEMA = """
CREATE TABLE IF NOT EXISTS orders (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    state TEXT NOT NULL,
    address TEXT, lat_deg REAL, lon_deg REAL,
    north_m REAL NOT NULL, east_m REAL NOT NULL,
    drop_kind TEXT NOT NULL,
    key TEXT UNIQUE,
    reason TEXT NOT NULL DEFAULT '',
    record TEXT,
    created_utc TEXT NOT NULL, updated_utc TEXT NOT NULL
)"""
COLUMNS = ("id", "state", "address", "lat_deg", "lon_deg", "north_m", "east_m", "drop_kind", "key", "reason", "record",
           "created_utc", "updated_utc", "vehicle")
MIGRATIONS = (("vehicle", "ALTER TABLE orders ADD COLUMN vehicle INTEGER"),)
"""Columns added since the first schema, each with the statement that adds it to an older book."""


class OrderBook:
    """The orders of one vehicle's service, in an SQLite file (``":memory:"`` for none); thread-safe."""

    def __init__(self, path: str | Path):
        if str(path) != ":memory:":
            Path(path).parent.mkdir(parents=True, exist_ok=True)
        self.path = str(path)
        self._db = sqlite3.connect(self.path, check_same_thread=False, isolation_level=None)
        self._lock = threading.Lock()
        with self._lock:
            self._db.execute("PRAGMA journal_mode=WAL")
            self._db.execute("PRAGMA synchronous=FULL")
            self._db.execute(SCHEMA)
            have = {row[1] for row in self._db.execute("PRAGMA table_info(orders)")}
            for column, statement in MIGRATIONS:
                if column not in have:
                    self._db.execute(statement)

    def close(self) -> None:
        with self._lock:
            self._db.close()

    def _row(self, row) -> Order | None:
        if row is None:
            return None
        d = dict(zip(COLUMNS, row))
        d["drop"] = d.pop("drop_kind")
        return Order(**d)

    def submit(self, request: OrderRequest, north_m: float, east_m: float) -> tuple[Order, bool]:
        """Queue ``request`` (delivered at ``north_m``, ``east_m``); returns the order and whether it is new: a key
        already used returns that key's order, whatever its state, and queues nothing."""
        now = _utc()
        with self._lock:
            if request.key is not None:
                got = self._db.execute(f"SELECT {', '.join(COLUMNS)} FROM orders WHERE key = ?", (request.key,))
                old = self._row(got.fetchone())
                if old is not None:
                    return old, False
            cur = self._db.execute(
                "INSERT INTO orders (state, address, lat_deg, lon_deg, north_m, east_m, drop_kind, key, created_utc, "
                "updated_utc) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                (QUEUED, request.address, request.lat_deg, request.lon_deg, north_m, east_m, request.drop, request.key,
                 now, now))
            return self._get(cur.lastrowid), True  # as queued, before the worker can take it

    def get(self, order_id: int) -> Order | None:
        with self._lock:
            return self._get(order_id)

    def _get(self, order_id: int) -> Order | None:
        got = self._db.execute(f"SELECT {', '.join(COLUMNS)} FROM orders WHERE id = ?", (order_id,))
        return self._row(got.fetchone())

    def list(self, state: str | None = None) -> list[Order]:
        """All orders (of ``state``), oldest first."""
        where, args = ("WHERE state = ?", (state,)) if state else ("", ())
        with self._lock:
            rows = self._db.execute(f"SELECT {', '.join(COLUMNS)} FROM orders {where} ORDER BY id", args).fetchall()
        return [self._row(r) for r in rows]

    def latest(self, n: int) -> list[Order]:
        """The ``n`` newest orders, oldest first."""
        with self._lock:
            rows = self._db.execute(f"SELECT {', '.join(COLUMNS)} FROM orders ORDER BY id DESC LIMIT ?",
                                    (n,)).fetchall()
        return [self._row(r) for r in reversed(rows)]

    def counts(self) -> dict[str, int]:
        """How many orders are in each state (the states with none left out)."""
        with self._lock:
            rows = self._db.execute("SELECT state, COUNT(*) FROM orders GROUP BY state ORDER BY MIN(id)").fetchall()
        return dict(rows)

    def next_queued(self) -> Order | None:
        queued = self.list(QUEUED)
        return queued[0] if queued else None

    def move(self, order_id: int, state: str, reason: str | None = None, record: str | None = None,
             vehicle: int | None = None) -> Order:
        """Move an order to ``state`` (with its reason, record folder and the vehicle that flies it); ``StateError``
        if its state does not allow it, ``KeyError`` if there is no such order. Durable when it returns."""
        if state not in STATES:
            raise ValueError(f"unknown order state {state!r}")
        with self._lock:
            got = self._db.execute("SELECT state FROM orders WHERE id = ?", (order_id,)).fetchone()
            if got is None:
                raise KeyError(order_id)
            if state not in NEXT_STATES[got[0]]:
                raise StateError(f"order {order_id} is {got[0]}: it cannot become {state}")
            self._db.execute(
                "UPDATE orders SET state = ?, reason = COALESCE(?, reason), record = COALESCE(?, record), "
                "vehicle = COALESCE(?, vehicle), updated_utc = ? WHERE id = ?",
                (state, reason, record, vehicle, _utc(), order_id))
            return self._get(order_id)

    def recover(self, reason: str = "the service stopped during this flight (killed or crashed) and the "
                                     "autopilot's failsafe took the vehicle; its record has what was flown"
                ) -> list[Order]:
        """Every order left ``flying`` marked failed with ``reason`` (what is known; its record says how far it
        got): at start, those of a service that was killed; at a stop, the one in the air. Returns them."""
        lost = self.list(FLYING)
        for o in lost:
            try:
                self.move(o.id, FAILED, reason)
            except StateError:  # its flight ended meanwhile (the deliveries' thread moved it first)
                pass
        return [self.get(o.id) for o in lost]
