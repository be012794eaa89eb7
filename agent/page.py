"""The fleet's page: ``GET /`` on ``agent.serve``, a live map in the browser, nothing fetched from the internet.

The page (``agent/web/``: one HTML file, its script, its style and its icon; no framework, no CDN, no map tiles)
draws the world from ``GET /map`` (``sim.map_view``: streets, buildings, addresses, pads, the fence) as SVG, follows
``GET /events``, a stream of server-sent events (``text/event-stream``): an ``event: state`` every
``STREAM_INTERVAL_S`` with every vehicle (position, heading, mode, battery, its order and its path so far), the
newest orders and their states (``agent.live.LiveMap.snapshot``). Its form posts to ``POST /orders``.

The page's own files carry no data and are served to anyone; every data route asks for the token as
the rest of the API does. The page reads the stream with ``fetch`` (not ``EventSource``, which cannot send an
``Authorization`` header), so that a token given to the page (``http://HOST:PORT/#token=TOKEN``, or typed in) goes
in the header, never in a URL the server logs.
"""

from __future__ import annotations

import json
from importlib import resources

STREAM_INTERVAL_S = 0.25
"""How often the stream sends the state, seconds (4 a second: a vehicle at 3 m/s moves under a metre between)."""
STREAM_RETRY_MS = 1000
"""What the stream tells a client to wait before it reconnects (the SSE ``retry`` field)."""
FILES = {"/": ("index.html", "text/html; charset=utf-8"), "/index.html": ("index.html", "text/html; charset=utf-8"),
         "/map.js": ("map.js", "text/javascript; charset=utf-8"), "/page.css": ("page.css", "text/css; charset=utf-8"),
         "/icon.svg": ("icon.svg", "image/svg+xml")}
"""The page's own files by path: (file in ``agent/web``, its content type)."""
PAGE_HEADERS = (("Cache-Control", "no-cache"), ("X-Content-Type-Options", "nosniff"),
                ("Content-Security-Policy", "default-src 'self'; frame-ancestors 'none'"))
"""Sent with the page's files: the browser loads nothing but from this service (no CDN, no tiles, no inline
script), and the page is never framed by another site's."""


def page_file(path: str) -> tuple[bytes, str] | None:
    """(contents, content type) of the page's file at ``path`` (``FILES``), or None if it is not one."""
    entry = FILES.get(path.split("?", 1)[0])
    if entry is None:
        return None
    name, content_type = entry
    return resources.files("agent").joinpath("web", name).read_bytes(), content_type


def sse_event(event: str, data: dict, event_id: int | None = None) -> bytes:
    """One server-sent event: ``event: NAME``, its ``id`` and its data as one line of JSON, then a blank line."""
    head = f"event: {event}\n" + ("" if event_id is None else f"id: {event_id}\n")
    return (head + "data: " + json.dumps(data, separators=(",", ":"), allow_nan=False) + "\n\n").encode()


def stream(wfile, live, interval_s: float = STREAM_INTERVAL_S) -> None:
    """Write ``live``'s snapshot (``agent.live.LiveMap``) to ``wfile`` as ``state`` events every ``interval_s`` until
    the client goes or ``live`` is closed (the service stops)."""
    wfile.write(f"retry: {STREAM_RETRY_MS}\n\n".encode())
    while True:
        snap = live.snapshot()
        wfile.write(sse_event("state", snap, snap["seq"]))
        wfile.flush()
        if live.closed.wait(interval_s):
            return
