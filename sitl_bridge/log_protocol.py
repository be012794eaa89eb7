"""MAVLink's log protocol, as PX4's log handler answers it (``src/modules/mavlink/mavlink_log_handler.cpp``,
v1.14): the vehicle's flight logs (``sitl_bridge.flight_log``) listed, read, and erased, on either link.

- LOG_REQUEST_LIST (start, end): the list is read afresh when ``start`` is 0 (or none was read yet), oldest first,
  ids from 0; one LOG_ENTRY per log from ``start`` to ``end`` (both clamped to the last id), each with the
  number of logs, the last id sent, the log's size in bytes and its time (the file's modification time, UTC
  seconds), ``LOG_DATA_PER_TICK`` a tick; a new list request replaces one being answered. With no logs (or a
  bridge keeping none): one LOG_ENTRY of id 0, 0 logs, size 0 -- the empty list MAVSDK reports at once as "no
  log files".
- LOG_REQUEST_DATA (id, ofs, count): ``count`` bytes from ``ofs`` (0xFFFFFFFF: to the end) as LOG_DATA of 90
  bytes, the last one shorter (none after a last full one); an offset at or past the end, or a count of 0, gets
  one LOG_DATA of count 0. A new request replaces the one being sent (a client re-requests its gaps this way);
  one for an id not in the list read last is not answered. ``LOG_DATA_PER_TICK`` go out per tick (PX4 sends what
  its link's buffer takes; a burst of thousands overruns a client's UDP buffer).
- LOG_REQUEST_END: the sending stops. LOG_ERASE: every log is deleted (the one being written too, as PX4's
  ``_delete_all`` does: it goes on being written, unlisted). Neither is answered.
"""

from __future__ import annotations

import shutil
from dataclasses import dataclass
from pathlib import Path

from sitl_bridge.flight_log import log_files

CHUNK_BYTES = 90
"""LOG_DATA.data's length."""
TO_THE_END = 0xFFFFFFFF
LOG_DATA_PER_TICK = 40
"""LOG_DATA sent per 20 ms tick: 180 kB/s at 1x, a 10 minute flight's log in a few seconds."""


@dataclass
class Transfer:
    """A LOG_REQUEST_DATA being answered: where the next chunk starts and how many bytes are left."""

    link: object
    log_id: int
    path: Path
    ofs: int
    remaining: int


class LogProtocol:
    """The log list and transfers of ``vehicle``'s logs (none without a ``flight_log``)."""

    def __init__(self, vehicle):
        self.vehicle = vehicle
        self.listed: list[Path] | None = None
        """The logs as the last LOG_REQUEST_LIST read them (their ids are their indices)."""
        self.transfer: Transfer | None = None
        self.listing: tuple[object, int, int] | None = None
        """A LOG_REQUEST_LIST being answered: (link, the next id, the last id)."""

    def handlers(self) -> dict:
        return {"LOG_REQUEST_LIST": self.on_log_request_list, "LOG_REQUEST_DATA": self.on_log_request_data,
                "LOG_REQUEST_END": self.on_log_request_end, "LOG_ERASE": self.on_log_erase}

    @property
    def root(self) -> Path | None:
        log = self.vehicle.flight_log
        return None if log is None else log.root

    def _read_list(self) -> list[Path]:
        return [] if self.root is None else log_files(self.root)

    def on_log_request_list(self, msg, link) -> None:
        if self.listed is None or msg.start == 0:
            self.listed = self._read_list()
        logs = self.listed
        if not logs:
            # id, num_logs, last_log_num, time_utc, size
            self.vehicle.send(link, link.mav.log_entry_encode(0, 0, 0, 0, 0))
            return
        first, last = min(msg.start, len(logs) - 1), min(msg.end, len(logs) - 1)
        self.listing = (link, first, last) if first <= last else None  # start past end: nothing, as PX4 v1.15
        if self.listing is not None:
            self._send_entries()

    def _send_entries(self) -> None:
        """The next ``LOG_DATA_PER_TICK`` entries of the list being answered."""
        link, first, last = self.listing
        logs = self.listed
        end = min(first + LOG_DATA_PER_TICK, last + 1)
        for i in range(first, end):
            try:
                stat = logs[i].stat()
                size, mtime = stat.st_size, int(stat.st_mtime)
            except OSError:  # erased meanwhile
                size, mtime = 0, 0
            self.vehicle.send(link, link.mav.log_entry_encode(i, len(logs), last, mtime, size))
        self.listing = (link, end, last) if end <= last else None

    def on_log_request_data(self, msg, link) -> None:
        if self.listed is None or msg.id >= len(self.listed):
            return
        path = self.listed[msg.id]
        try:
            size = path.stat().st_size
        except OSError:
            return
        remaining = 0 if msg.ofs >= size else min(size - msg.ofs, msg.count)
        self.transfer = Transfer(link, msg.id, path, msg.ofs, remaining)
        if remaining == 0:
            self.transfer = None
            self.vehicle.send(link, link.mav.log_data_encode(msg.id, msg.ofs, 0, [0] * CHUNK_BYTES))

    def on_log_request_end(self, msg, link) -> None:
        self.transfer = None

    def on_log_erase(self, msg, link) -> None:
        self.transfer = self.listing = None
        self.listed = None
        if self.root is None:
            return
        base = self.root / "log"
        try:
            for entry in list(base.iterdir()) if base.is_dir() else ():
                if entry.name.startswith("."):
                    continue
                if entry.is_dir():
                    shutil.rmtree(entry, ignore_errors=True)
                else:
                    entry.unlink(missing_ok=True)
        except OSError:  # what cannot be deleted stays, as on PX4; the vehicle flies on
            pass

    def service(self) -> None:
        """Send the next entries of a list and chunks of the transfer under way (once per tick)."""
        if self.listing is not None:
            self._send_entries()
        t = self.transfer
        if t is None:
            return
        try:
            with open(t.path, "rb") as f:
                f.seek(t.ofs)
                for _ in range(LOG_DATA_PER_TICK):
                    data = f.read(min(CHUNK_BYTES, t.remaining))
                    self.vehicle.send(t.link, t.link.mav.log_data_encode(
                        t.log_id, t.ofs, len(data), list(data) + [0] * (CHUNK_BYTES - len(data))))
                    t.ofs += len(data)
                    t.remaining -= len(data)
                    if len(data) < CHUNK_BYTES or t.remaining == 0:
                        self.transfer = None
                        return
        except OSError:
            self.transfer = None
