"""The HTTP side of a delivery service: its orders API, its page and, on a dispatcher, its companions' link.

``ApiHandler`` answers JSON (``/orders``, ``/orders/ID``, ``/status``), the page (``agent.page``: ``/``, ``/map``,
``/events``) and, where the service is a dispatcher of companions in processes of their own
(``agent.companions.RemoteFleet``), ``POST /companions/I``: vehicle I's report, answered with what the dispatcher has
for it (``agent.companion``). Every request but the page's own files carries the service's token where it has one;
every request is answered, an exception in a handler with 500. ``serve_api`` runs it beside the services' delivery
threads.

The HTTP side is the standard library's ``http.server``: a few routes of JSON and one event stream for one
dispatcher need no framework, and nothing more to install.
"""

from __future__ import annotations

import json
import threading
import time
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

from agent.live import MAX_STREAMS, LiveMap
from agent.orders import CANCELLED, OrderError, StateError
from agent.page import PAGE_HEADERS, page_file, stream
from agent.tokens import authorized

MAX_ORDER_ID = 2**63 - 1
"""The largest order ID SQLite can hold (a larger one in a path is no order: it was an OverflowError that closed
the connection unanswered)."""
MAX_BODY_BYTES = 65536


class ApiHandler(BaseHTTPRequestHandler):
    """The HTTP API's request handler (JSON in and out) for the class attribute ``service`` (``handler_for``)."""

    server_version = "doorstep-agent-serve/1"
    service: object
    """A ``agent.serve.Service``, an ``agent.fleet.Fleet``, or a dispatcher's ``agent.companions.RemoteFleet``."""
    live: LiveMap
    """What the page shows (``agent.live``)."""
    token: str | None = None
    """The bearer token every request must carry (``agent.tokens``), or None."""

    def log_message(self, fmt, *args) -> None:  # quiet: the service logs what matters
        pass

    def _send(self, status: int, body: dict, headers: tuple[tuple[str, str], ...] = ()) -> None:
        """Reply ``status`` with ``body`` as indented JSON (and ``headers`` besides)."""
        self._send_bytes(status, (json.dumps(body, indent=1) + "\n").encode(), "application/json", headers)

    def _send_bytes(self, status: int, data: bytes, content_type: str,
                    headers: tuple[tuple[str, str], ...] = ()) -> None:
        self._replied = True
        self.send_response(status)
        for name, value in (("Content-Type", content_type), ("Content-Length", str(len(data))), *headers):
            self.send_header(name, value)
        self.end_headers()
        self.wfile.write(data)

    def _error(self, status: int, reason: str, field: str | None = None) -> None:
        """Reply ``status`` with ``{"error": reason, "field": field}``."""
        self._send(status, {"error": reason, "field": field})

    def _order_id(self) -> int | None:
        """The ID of a ``/orders/ID`` path (ASCII digits), else None."""
        parts = self.path.rstrip("/").split("/")
        if len(parts) == 3 and parts[1] == "orders" and parts[2].isascii() and parts[2].isdigit():
            return int(parts[2])
        return None

    def _answered(self, handle) -> None:
        """Run ``handle``; an exception it lets out is answered 500 with what it was (and logged), never left to
        close the connection unanswered."""
        self._replied = False
        try:
            public = self.command == "GET" and page_file(self.path) is not None  # the page's own files: no data
            if not public and not authorized(self.headers.get("Authorization"), self.token):
                return self._refuse()
            handle()
        except Exception as e:  # the last line of defence of every request
            self.service.log(f"HTTP {self.command} {self.path[:200]}: {type(e).__name__}: {e}")
            if not self._replied:
                self._error(500, f"internal error: {type(e).__name__}: {e}")

    def _refuse(self) -> None:
        """401 with the scheme to use; the request changes nothing (a body it sent is left unread, so the
        connection closes)."""
        self._send(HTTPStatus.UNAUTHORIZED, {"error": "this service needs its token: Authorization: Bearer TOKEN",
                                             "field": None},
                   (("WWW-Authenticate", 'Bearer realm="agent.serve"'), ("Connection", "close")))
        self.close_connection = True

    def do_GET(self) -> None:
        self._answered(self._get)

    def do_POST(self) -> None:
        self._answered(self._post)

    def do_DELETE(self) -> None:
        self._answered(self._delete)

    def _get(self) -> None:
        """``/orders`` (every order), ``/orders/ID`` (one), ``/status`` (the vehicles and the queue), the page
        (``/``, ``agent.page``), its map (``/map``) and its event stream (``/events``)."""
        path = self.path.rstrip("/")
        if path == "/orders":
            return self._send(200, {"orders": [o.as_json() for o in self.service.book.list()]})
        if path == "/status":
            return self._send(200, self.service.status())
        page = page_file(self.path)
        if page is not None:
            return self._send_bytes(200, *page, PAGE_HEADERS)
        if path == "/map":
            return self._send(200, self.live.map())
        if path == "/events":
            return self._events()
        order_id = self._order_id()
        if order_id is None:
            return self._error(404, f"no such resource {self.path!r} (GET /, /orders, /orders/ID, /status, /map, "
                                    f"/events)")
        order = self.service.book.get(order_id) if order_id <= MAX_ORDER_ID else None
        if order is None:
            return self._error(404, f"no order {order_id}")
        return self._send(200, order.as_json())

    def _events(self) -> None:
        """The live state as server-sent events until the client goes or the service stops (``agent.page.stream``);
        503 when ``agent.live.MAX_STREAMS`` pages watch already."""
        if not self.live.open_stream():
            return self._error(503, f"{MAX_STREAMS} pages are watching already; try again later",)
        try:
            self._replied = True
            self.send_response(200)
            for name, value in (("Content-Type", "text/event-stream"), ("Cache-Control", "no-store"),
                                ("X-Accel-Buffering", "no")):
                self.send_header(name, value)
            self.end_headers()
            stream(self.wfile, self.live)
        except (BrokenPipeError, ConnectionResetError):
            pass  # the page went away
        finally:
            self.live.close_stream()
            self.close_connection = True

    def _post(self) -> None:
        """``/orders``: a new order (201), or the one its key placed already (200); on a dispatcher of companions,
        ``/companions/I``: vehicle I's report, answered with what the dispatcher has for it."""
        path = self.path.rstrip("/")
        companion = path.removeprefix("/companions/") if path.startswith("/companions/") else None
        report = getattr(self.service, "companion_report", None)
        if path != "/orders" and (companion is None or report is None):
            return self._error(404, f"no such resource {self.path!r} (POST /orders"
                                    f"{', /companions/I' if report is not None else ''})")
        ok, body = self._json_body()
        if not ok:
            return
        if companion is not None:
            if not (companion.isascii() and companion.isdigit() and len(companion) <= 3):
                return self._error(404, f"no such companion {companion!r} (a vehicle's index)")
            try:
                return self._send(200, report(int(companion), body))
            except OrderError as e:
                return self._error(e.status, e.reason, e.field)
        try:
            order, new = self.service.submit(body)
        except OrderError as e:
            return self._error(e.status, e.reason, e.field)
        return self._send(201 if new else 200, order.as_json())

    def _json_body(self) -> tuple[bool, object]:
        """(True, the request's body decoded), or (False, None) with the request answered 400 or 413."""
        try:
            length = int(self.headers.get("Content-Length", "0"))
        except ValueError:
            return False, self._error(400, "Content-Length is not a number")
        if length > MAX_BODY_BYTES:
            return False, self._error(413, f"the body is {length} bytes; at most {MAX_BODY_BYTES}")
        raw = self.rfile.read(length)
        try:
            return True, json.loads(raw)
        except (UnicodeDecodeError, json.JSONDecodeError) as e:
            return False, self._error(400, f"the body is not JSON: {e}")

    def _delete(self) -> None:
        """``/orders/ID``: cancel a queued order."""
        order_id = self._order_id()
        if order_id is None:
            return self._error(404, f"no such resource {self.path!r} (DELETE /orders/ID)")
        if order_id > MAX_ORDER_ID:
            return self._error(404, f"no order {order_id}")
        try:
            order = self.service.book.move(order_id, CANCELLED, "cancelled by the dispatcher")
        except KeyError:
            return self._error(404, f"no order {order_id}")
        except StateError as e:
            return self._error(409, str(e))
        return self._send(200, order.as_json())

    def do_PUT(self) -> None:
        self._answered(lambda: self._error(HTTPStatus.METHOD_NOT_ALLOWED,
                                           "PUT is not supported (POST /orders, DELETE /orders/ID)"))

    do_PATCH = do_PUT


def handler_for(service, live: LiveMap, token: str | None = None):
    """The request handler class of ``service``'s HTTP API (JSON in and out) and page (``live``'s): ``ApiHandler``
    bound to them, asking every request but the page's own files for ``token`` where given."""
    return type("Handler", (ApiHandler,), {"service": service, "live": live, "token": token})


def serve_api(service, workers, host: str, port: int, out: Path, token: str | None = None,
              deliveries: bool = True) -> int:
    """The orders API of ``service`` (a ``Service``, a ``Fleet`` or a ``RemoteFleet``) on ``host:port`` and the
    page of ``workers``'s vehicles (None: the service); with ``deliveries``, each worker's deliveries on a thread of
    its own until they stop (a halted queue: 1, else 0), else until told to stop (Ctrl-C and SIGTERM raise
    KeyboardInterrupt)."""
    workers = [service] if workers is None else workers
    live = LiveMap(workers, service.book, fleet=None if service in workers else service)
    server = ThreadingHTTPServer((host, port), handler_for(service, live, token))
    server.daemon_threads = True
    threading.Thread(target=server.serve_forever, daemon=True, name="http").start()
    url = f"http://{host}:{server.server_address[1]}"
    print(f"orders: {url}/orders (records and orders.sqlite in {out}"
          f"{'; every request needs the token' if token else ''})", flush=True)
    print(f"page: {url}/ (the live map{'; give it the token: /#token=TOKEN' if token else ''})", flush=True)
    threads = [threading.Thread(target=w.run, daemon=True, name=f"deliveries {i}")
               for i, w in enumerate(workers if deliveries else ())]
    for t in threads:
        t.start()
    threading.Thread(target=live.run, daemon=True, name="live map").start()
    watch = getattr(service, "watch", None)
    try:
        while not deliveries or any(t.is_alive() for t in threads):
            time.sleep(0.2)
            if watch is not None:
                watch()
    finally:
        live.closed.set()  # every page's stream ends
    return 1 if any(w.halted for w in workers) else 0
