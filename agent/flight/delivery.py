"""One delivery end to end, as ``python -m agent.fly`` flies it: the network (``fly`` loads it from its file,
``deliver`` takes it loaded), the embedded bridge unless a link is given, the link and the camera, the record."""

from __future__ import annotations

import math
from pathlib import Path

from agent.checkpoint import ModelMeta
from agent.flight.config import SHIPPED_MODEL, VEHICLE_LOGS, FlightResult, FlyConfig
from agent.flight.embedded import EmbeddedBridge, bridge_config, embedded_settle
from agent.flight.link import VIRTUAL_CAMERA, open_camera
from agent.flight.records import recorded_flight, write_record
from agent.network_file import load_network
from agent.vehicle_link import VehicleLink
from sim.mission import Mission
from sim.mission_loader import resolve_mission
from sim.world_loader import load_mission_world
from sitl_bridge.server import speed_label

DEFAULT_CAMERA = "udp://0.0.0.0:5600"
"""The depth stream a flight over ``--connect`` listens to unless told (the bridge's default)."""


def fly(mission, model: str | Path | None = None, connect: str | None = None, camera: str | None = None,
        out: str | Path | None = None, speed: float = math.inf, seed: int = 0, noise: bool = True,
        dynamics: str = "reduced", config: FlyConfig = FlyConfig(), log=print, plot: bool = True) -> FlightResult:
    """Fly one delivery of the network in the file ``model`` (default ``SHIPPED_MODEL``; ``.onnx``: run by ONNX
    Runtime, with no torch): ``deliver`` with it, on one thread."""
    m = resolve_mission(mission)
    net, meta = load_network(model or SHIPPED_MODEL)
    return deliver(m, net, meta, connect, camera, out, speed, seed, noise, dynamics, config, log, plot)


def deliver(mission, net, meta: ModelMeta, connect: str | None = None, camera: str | None = None,
            out: str | Path | None = None, speed: float = math.inf, seed: int = 0, noise: bool = True,
            dynamics: str = "reduced", config: FlyConfig = FlyConfig(), log=print, plot: bool = True) -> FlightResult:
    """Fly one delivery of the loaded ``net``; with no ``connect`` against an embedded bridge. Writes the record
    into ``out``. ``camera``: the depth stream's URL, or ``virtual`` to render the depth from the mission's world at
    the pose the autopilot reports (``agent.virtual_camera``; the embedded bridge then sends no stream)."""
    m = resolve_mission(mission)
    virtual = camera is not None and camera.strip().lower() == VIRTUAL_CAMERA
    out = Path(out) if out else None
    if out:
        out.mkdir(parents=True, exist_ok=True)
    bridge = logs = None
    if connect is None:
        logs = out / VEHICLE_LOGS if out else None  # the vehicle's ULog files, in the record
        bridge = EmbeddedBridge(bridge_config(m, speed, seed, noise, dynamics=dynamics, camera_stream=not virtual,
                                              log_dir=str(logs) if logs else None))
        bridge.__enter__()
        connect, camera = bridge.connect_url, camera or bridge.camera_url
        config = embedded_settle(config, noise)
        log(f"embedded sitl_bridge: {connect}, camera {camera}, speed {speed_label(speed)}, lockstep")
    world = load_mission_world(m)
    try:
        result = _fly_over_link(m, net, meta, connect, camera, virtual, out, config, log, world, plot, logs)
    finally:
        if bridge is not None:
            bridge.__exit__()
    if bridge is not None:
        result.lockstep_misses = bridge.lockstep_misses[0]
        if out:
            write_record(out, m, result)  # again, with the misses
    return result


def _fly_over_link(m: Mission, net, meta: ModelMeta, connect: str, camera: str | None, virtual: bool,
                   out: Path | None, config: FlyConfig, log, world, plot: bool,
                   vehicle_logs: Path | None = None) -> FlightResult:
    """One recorded flight through a link to ``connect`` (its tlog in ``out``) and the camera (``virtual``: rendered
    from ``world``), both closed at its end."""
    link = cam = None
    try:
        link = VehicleLink(connect, tlog=str(out / "flight.tlog") if out else None)
        cam = open_camera(link, m, camera or DEFAULT_CAMERA, world if virtual else None)
        return recorded_flight(m, net, meta, link, cam, out, config, log, world, plot=plot, vehicle_logs=vehicle_logs)
    finally:
        for closer in (link, cam):
            if closer is not None:
                closer.close()
