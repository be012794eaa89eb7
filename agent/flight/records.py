"""A flight's record in its folder: ``result.json`` (``in_flight`` from the start, the outcome at the end),
``flight.jsonl`` written a line at a time, ``trajectory.png`` over the map, and the autopilot's flight log named."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from agent.checkpoint import ModelMeta, atomic_write
from agent.flight.config import FlightResult, FlyConfig
from agent.flight.flight import Flight
from agent.vehicle_link import VehicleLink
from sim.mission import Mission
from sitl_bridge.flight_log import log_files

IN_FLIGHT = "in_flight"
"""``result.json``'s outcome from the flight's start until its end is written: a record still saying it
after the process is gone is a flight whose process was stopped (killed) in the air, and the
autopilot's failsafe had the vehicle (PX4's offboard loss: hold, then land)."""


def write_started(out: Path, mission: Mission, connect: str) -> None:
    """result.json at the start of the flight: outcome ``IN_FLIGHT`` (replaced, atomically, at its end)."""
    record = {"outcome": IN_FLIGHT, "mission": mission.name, "connect": connect,
              "started_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
              "reason": "the flight has not ended; if its process is gone, it was stopped in the air and the "
                        "autopilot's failsafe took the vehicle (flight.jsonl has what it flew)"}
    atomic_write(out / "result.json", lambda tmp: Path(tmp).write_text(json.dumps(record, indent=1)))


def write_record(out: Path, mission: Mission, result: FlightResult, world=None) -> None:
    """result.json and the trajectory over the map (the simulator's drawing code)."""
    summary = {k: v for k, v in vars(result).items() if k not in ("path_ned",)}
    summary["mission"] = mission.name
    atomic_write(out / "result.json", lambda tmp: Path(tmp).write_text(json.dumps(summary, indent=1)))
    if world is None or len(result.path_ned) < 2:
        return
    try:
        from sim.draw import map_figure, save
    except ImportError:  # a companion install (requirements/companion.txt) has no matplotlib: no picture
        return
    path = np.asarray(result.path_ned)
    fig = map_figure(world, mission, paths=[path], outcomes=[result.outcome],
                     title=f"{mission.name} over MAVLink: {result.outcome}, return {result.episode_return:.1f}")
    save(fig, out / "trajectory.png")


def named_log(entry: dict | None, root: Path | None) -> dict | None:
    """A LOG_ENTRY's description (``VehicleLink.latest_log``) with ``copy``, the file under ``root`` (an embedded
    bridge's log folder) that the entry's id lists, where there is one."""
    if entry is None or root is None:
        return entry
    files = log_files(root)
    return {**entry, "copy": str(files[entry["id"]])} if entry["id"] < len(files) else entry


def recorded_flight(m: Mission, net, meta: ModelMeta, link: VehicleLink, cam, out: Path | None,
                    config: FlyConfig = FlyConfig(), log=print, world=None,
                    depart_ne: tuple[float, float] | None = None, plot: bool = True,
                    vehicle_logs: Path | None = None, traffic=None) -> FlightResult:
    """One ``Flight`` over an open link, recorded in ``out`` (if given): result.json says ``in_flight``
    from the start, flight.jsonl is written a line at a time, and at the end result.json has the outcome,
    the autopilot's log of the flight (``vehicle_log``: its log list's newest entry, and the file under
    ``vehicle_logs``, an embedded bridge's log folder, where given) and, with ``world`` and ``plot``,
    trajectory.png draws the path over it. ``traffic``: as ``Flight``'s."""
    if out is None:
        return Flight(m, net, meta, link, cam, config, log=log, depart_ne=depart_ne, world=world,
                      traffic=traffic).run()
    out.mkdir(parents=True, exist_ok=True)
    write_started(out, m, link.url)
    with open(out / "flight.jsonl", "w", buffering=1) as flight_log:  # a line at a time: a kill keeps them
        result = Flight(m, net, meta, link, cam, config, log=log, flight_log=flight_log, depart_ne=depart_ne,
                        world=world, traffic=traffic).run()
    result.vehicle_log = named_log(link.latest_log(), vehicle_logs)
    write_record(out, m, result, world if plot else None)
    return result
