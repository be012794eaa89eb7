"""The log list (LOG_REQUEST_LIST -> LOG_ENTRY): this autopilot keeps no flight logs, and says so.

PX4's log handler (``src/modules/mavlink/mavlink_log_handler.cpp``, v1.14) answers a list request with
no logs on its card with one LOG_ENTRY of id 0, ``num_logs`` 0, ``last_log_num`` 0: an empty list,
which MAVSDK's log_files plugin reports at once as "no log files". (PX4 from August 2024 sends nothing
instead, and clients wait for their timeout.) Requests for data of a log and erase/end requests have
nothing to act on and get no answer, as in PX4 with an empty log directory.
"""

from __future__ import annotations


class LogProtocol:
    """LOG_REQUEST_LIST of ``vehicle``'s (empty) log directory."""

    def __init__(self, vehicle):
        self.vehicle = vehicle

    def handlers(self) -> dict:
        return {"LOG_REQUEST_LIST": self.on_log_request_list}

    def on_log_request_list(self, msg, link) -> None:
        # id, num_logs, last_log_num, time_utc, size
        self.vehicle.send(link, link.mav.log_entry_encode(0, 0, 0, 0, 0))
