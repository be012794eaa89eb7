"""A companion's link to its fleet's dispatcher in another process: ``python -m agent.serve --dispatcher URL``.

``DispatcherLink`` stands, for one ``agent.serve.Service``, where an in-process fleet's dispatcher
(``agent.fleet.Fleet``) and order book stand: it asks the dispatcher (``agent.dispatch``; its side is
``agent.companions.RemoteFleet``) for the order to fly, for advice at each of the agent's decisions and for a clear
sky before a take-off, each in a report of where the vehicle is (``POST /companions/I``), and it reports every
``REPORT_INTERVAL_S`` besides so that the dispatcher's page and the other vehicles see it. The moves of the order
it flies are kept here, in order, and sent with each report until one is answered: the companion flies on its own
copy of the order, and the dispatcher's book catches up.

A companion that loses its dispatcher (no answer within ``TIMEOUT_S``) finishes the flight it is on and brings its
vehicle home: its agent flies on without advice, it takes off only to come home, and it takes no new order until
the dispatcher answers again (its moves then sent). A dispatcher that refuses it (a wrong token, a vehicle index it
does not have) halts its queue, saying why.
"""

from __future__ import annotations

import json
import math
import threading
import time
import urllib.error
import urllib.request
import uuid
from dataclasses import asdict, replace

from agent.orders import FAILED, FLYING, NEXT_STATES, Order, StateError

REPORT_INTERVAL_S = 0.25
"""How often a companion reports between its questions, wall seconds."""
TIMEOUT_S = 2.0
"""A dispatcher that does not answer within this, wall seconds, is lost for this request."""
ADVICE_TIMEOUT_S = 0.5
"""An agent's decision waits this long for the dispatcher's advice at most, wall seconds (then it flies on)."""


class DispatcherRefused(RuntimeError):
    """The dispatcher answered with an error (4xx): this companion may not report to it as it is."""


def post_json(url: str, body: dict, token: str | None, timeout_s: float) -> dict:
    """POST ``body`` as JSON to ``url`` (with the bearer ``token``) and return the decoded answer; ``DispatcherRefused``
    for a 4xx, ``OSError`` (``urllib.error.URLError`` among them) when there is no answer."""
    headers = {"Content-Type": "application/json"}
    if token:
        headers["Authorization"] = f"Bearer {token}"
    request = urllib.request.Request(url, data=json.dumps(body).encode(), headers=headers, method="POST")
    try:
        with urllib.request.urlopen(request, timeout=timeout_s) as reply:
            return json.loads(reply.read())
    except urllib.error.HTTPError as e:
        text = e.read().decode(errors="replace")[:300]
        if 400 <= e.code < 500:
            raise DispatcherRefused(f"{url}: {e.code} {text}") from None
        raise OSError(f"{url}: {e.code} {text}") from None


class DispatcherLink:
    """Vehicle ``vehicle``'s link to the dispatcher at ``url`` (``http://HOST:PORT``): a ``Service``'s fleet and
    order book both (``attach``)."""

    def __init__(self, url: str, vehicle: int, token: str | None = None, log=print, timeout_s: float = TIMEOUT_S):
        self.url = f"{url.rstrip('/')}/companions/{vehicle}"
        self.vehicle, self.token, self.log, self.timeout_s = vehicle, token, log, timeout_s
        self.session = uuid.uuid4().hex
        """This companion's run: the dispatcher settles the orders given to the vehicle at a session's first report."""
        self.service = None
        self.held: Order | None = None
        """The order this companion was given last, as it has moved it since."""
        self.reachable: bool | None = None
        self.refused: str | None = None
        """Why the dispatcher refused this companion (a 4xx answer), if it did: the companion stops."""
        self._counts: dict = {}
        self._moves: list[dict] = []
        self._lock = threading.Lock()
        self.stop = threading.Event()

    def attach(self, service) -> None:
        """Be ``service``'s fleet and order book."""
        service.fleet, service.book, self.service = self, self, service

    # ------------------------------------------------------------------ the dispatcher's side of a Fleet
    def next_for(self, me) -> Order | None:
        """The order the dispatcher gives ``me`` now, marked as its own, or None (none, or no dispatcher)."""
        answer = None if self.reachable is False else self._request("order")
        if answer is None or answer.get("order") is None:
            return None
        order = Order(**answer["order"])
        me.flying, me.trip_started, self.held = order, time.monotonic(), order
        return order

    def advise(self, me, pos_ned) -> float | None:
        """The altitude to hold at while another vehicle passes, or None: fly on (also with no dispatcher)."""
        answer = None if self.reachable is False else self._request("advice", ADVICE_TIMEOUT_S)
        if answer is None:
            return None
        me.giving_way_to = answer.get("giving_way_to")
        return answer.get("give_way_alt_m")

    def clear_for_take_off(self, me) -> bool:
        """Whether ``me`` may take off; with no dispatcher, only to come home (not on its pad, or returning)."""
        answer = self._request("take_off")
        if answer is not None:
            return bool(answer.get("clear"))
        here = me.where_ne()
        return me.state.startswith("returning") or (here is not None and me.from_pad_m(here) > me.pad_radius_m)

    # ------------------------------------------------------------------ the order book's side
    def move(self, order_id: int, state: str, reason: str | None = None, record: str | None = None,
             vehicle: int | None = None) -> Order:
        """Move the held order to ``state`` here at once, and in the dispatcher's book as soon as it answers."""
        held = self.held
        if held is None or held.id != order_id:
            raise KeyError(order_id)
        if state not in NEXT_STATES[held.state]:
            raise StateError(f"order {order_id} is {held.state}: it cannot become {state}")
        self.held = replace(held, state=state, reason=reason or held.reason, record=record or held.record,
                            vehicle=self.vehicle)
        self._moves.append({"order": order_id, "state": state, "reason": reason, "record": record})
        self._request(None)
        return self.held

    def get(self, order_id: int) -> Order | None:
        return self.held if self.held is not None and self.held.id == order_id else None

    def counts(self) -> dict[str, int]:
        """The dispatcher's orders by state, as it last said."""
        return dict(self._counts)

    def recover(self, reason: str) -> list[Order]:
        """The held order, if in the air, marked failed with ``reason`` (a companion told to stop in a flight)."""
        if self.held is None or self.held.state != FLYING:
            return []
        return [self.move(self.held.id, FAILED, reason)]

    # ------------------------------------------------------------------ the reports
    @property
    def pending(self) -> list[dict]:
        """The moves the dispatcher has not yet answered, oldest first."""
        return list(self._moves)

    def flush(self) -> bool:
        """Report now, with the moves not yet answered; whether the dispatcher answered."""
        return self._request(None) is not None

    def run(self) -> None:
        """Report every ``REPORT_INTERVAL_S`` until ``stop`` is set (a thread's body)."""
        while not self.stop.wait(REPORT_INTERVAL_S):
            self._request(None)

    def _report(self, ask: str | None) -> dict:
        s = self.service
        pos = s.where_ned()
        remaining, current_a = s.reported_charge()
        tel = s.link.telemetry if s.link is not None else None
        return {"session": self.session, "ask": ask, "state": s.state, "halted": s.halted,
                "holds": None if s.flying is None else s.flying.id, "current": s.current,
                "pad": [s.pad.north_m, s.pad.east_m], "position_ned": None if pos is None else [float(x) for x in pos],
                "armed": bool(tel is not None and tel.heartbeat is not None and tel.armed),
                "agent_flying": bool(s.agent_flying),
                "charge": {"remaining": None if math.isnan(remaining) else remaining, "current_a": current_a},
                "battery": asdict(s.px4_battery), "gripper": s.gripper, "view": s.view(), "status": s.status(),
                "moves": list(self._moves)}

    def _request(self, ask: str | None, timeout_s: float | None = None) -> dict | None:
        """One report (asking ``ask``) with the moves not yet answered; the answer, or None with no dispatcher (or
        none within ``timeout_s``, the lock's wait included: an agent's decision is not held up longer)."""
        timeout_s = self.timeout_s if timeout_s is None else timeout_s
        if self.service.halted and ask is not None:
            return None
        if not self._lock.acquire(timeout=timeout_s):
            return None
        try:
            body = self._report(ask)
            try:
                answer = post_json(self.url, body, self.token, timeout_s)
            except DispatcherRefused as e:
                self.refused = self.service.halted = f"the dispatcher refused this companion: {e}"
                self.service.state = "halted"
                self.log(f"agent.serve: {self.refused}")
                return None
            except (OSError, ValueError) as e:
                if self.reachable is not False:
                    self.log(f"the dispatcher is lost ({e}): finishing this flight, home, no new order")
                self.reachable = False
                return None
            del self._moves[:answer.get("acked", 0)]
            self._counts = answer.get("orders", self._counts)
            if self.reachable is False:
                self.log("the dispatcher answers again")
            self.reachable = True
            return answer
        finally:
            self._lock.release()
