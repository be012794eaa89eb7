"""Where the bridge's loop spends its wall time: each tick (control, physics, telemetry, camera) and each poll's
handling of what came in, so that an overrun (the loop more than ``OVERRUN_S`` behind the vehicle's clock; it
then starts timing afresh instead of bursting to catch up) comes with what took the time.

``LoopTimes.overrun`` logs, for each of the last ``KEPT`` overruns, the wall time since the first of the
``WINDOW`` ticks before it split into ticking, handling datagrams, waiting for them (``select``, on time) and the
rest: time the loop's thread did not run (other threads of the process holding the interpreter, other processes
holding the cores).
"""

from __future__ import annotations

from collections import deque

OVERRUN_S = 0.25
"""How far behind the vehicle's clock (wall seconds) counts as an overrun."""
WINDOW = 25
"""Ticks looked back over at an overrun (half a second of vehicle time at 50 Hz)."""
KEPT = 20
"""Overruns whose breakdown is kept (the latest)."""


class LoopTimes:
    def __init__(self):
        self.ticks = 0
        self.tick_s = 0.0
        self.handle_s = 0.0
        self.longest_tick_ms = 0.0
        self.longest_handle_ms = 0.0
        self.overruns = 0
        self.log: deque = deque(maxlen=KEPT)
        self._window: deque = deque(maxlen=WINDOW)
        """(wall at the tick's end, tick s, handling s and waiting s since the tick before) of the latest ticks."""
        self._handled_s = 0.0
        self._waited_s = 0.0

    def waited(self, seconds: float) -> None:
        """A poll waited ``seconds`` for datagrams (the loop on time, or nothing to read)."""
        self._waited_s += seconds

    def handled(self, seconds: float) -> None:
        """A poll spent ``seconds`` reading and handling datagrams."""
        self.handle_s += seconds
        self._handled_s += seconds
        self.longest_handle_ms = max(self.longest_handle_ms, seconds * 1e3)

    def ticked(self, seconds: float, wall_end: float) -> None:
        """A tick took ``seconds`` and ended at ``wall_end`` (``time.perf_counter``)."""
        self.ticks += 1
        self.tick_s += seconds
        self.longest_tick_ms = max(self.longest_tick_ms, seconds * 1e3)
        self._window.append((wall_end, seconds, self._handled_s, self._waited_s))
        self._handled_s = self._waited_s = 0.0

    def overrun(self, vehicle_s: float, behind_s: float, wall_now: float) -> None:
        """The loop is ``behind_s`` behind at vehicle time ``vehicle_s``: count it, log what the window took."""
        self.overruns += 1
        if not self._window:
            return
        first = self._window[0]
        span = wall_now - first[0] + first[1]  # from the first tick's start: what came before it is not counted
        after_first = list(self._window)[1:]  # what the first tick's polls took came before the span
        ticking = sum(w[1] for w in self._window)
        handling = sum(w[2] for w in after_first) + self._handled_s
        waiting = sum(w[3] for w in after_first) + self._waited_s
        self.log.append({"vehicle_s": round(vehicle_s, 2), "behind_ms": round(behind_s * 1e3, 1),
                         "ticks": len(self._window), "wall_ms": round(span * 1e3, 1),
                         "ticking_ms": round(ticking * 1e3, 1), "handling_ms": round(handling * 1e3, 1),
                         "waiting_ms": round(waiting * 1e3, 1),
                         "not_running_ms": round(max(span - ticking - handling - waiting, 0.0) * 1e3, 1),
                         "longest_tick_ms": round(max(w[1] for w in self._window) * 1e3, 1)})

    def figures(self) -> dict:
        return {"ticks": self.ticks, "overruns": self.overruns,
                "tick_ms_mean": round(self.tick_s / self.ticks * 1e3, 3) if self.ticks else None,
                "longest_tick_ms": round(self.longest_tick_ms, 1), "handling_s": round(self.handle_s, 1),
                "longest_handling_ms": round(self.longest_handle_ms, 1), "overrun_log": list(self.log)}
