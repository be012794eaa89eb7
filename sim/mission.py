"""Missions: where to fly, inside which fence, in which world. Loaded strictly from YAML.

Frames: local NED in metres with the origin at the take-off point on the ground (x north, y east,
z down); YAML uses ``north_m`` / ``east_m`` and altitudes above the ground (``alt_m``, up positive).
Angles in YAML are degrees (``yaw_deg``: 0 = north, positive clockwise).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from sim.config import ConfigError, load_yaml


class MissionError(ConfigError):
    """A mission file is unreadable or invalid; the message names the file, the field and what was expected."""


@dataclass(frozen=True)
class Home:
    """Global position of the local origin (the take-off point), for MAVLink's global frames."""

    lat_deg: float = 41.2757
    """Latitude, degrees north (WGS-84)."""
    lon_deg: float = 1.9871
    """Longitude, degrees east (WGS-84)."""
    alt_m: float = 0.0
    """Altitude of the ground at home above mean sea level, metres."""

    def validate(self) -> None:
        if not -90.0 <= self.lat_deg <= 90.0:
            raise ConfigError("lat_deg", f"must be within [-90, 90] (got {self.lat_deg})")
        if not -180.0 <= self.lon_deg <= 180.0:
            raise ConfigError("lon_deg", f"must be within [-180, 180] (got {self.lon_deg})")


@dataclass(frozen=True)
class Start:
    """Where episodes start: hovering at the cruise altitude above this point."""

    north_m: float = 0.0
    east_m: float = 0.0
    yaw_deg: float = 0.0
    """Initial heading, degrees, 0 = north, clockwise positive."""


@dataclass(frozen=True)
class Destination:
    """The delivery point on the ground (in front of a house): by coordinates, or by the name of one of
    the world's addresses (``sim.addresses.addresses_of``; ``python -m sim.show`` draws them), which the loader
    turns into that address's coordinates."""

    north_m: float | None = None
    east_m: float | None = None
    address: str | None = None

    @property
    def resolved(self) -> bool:
        return self.north_m is not None and self.east_m is not None

    def validate(self) -> None:
        if self.address is None and not self.resolved:
            raise ConfigError("north_m" if self.north_m is None else "east_m",
                              "expected north_m and east_m, or an address")


@dataclass(frozen=True)
class Geofence:
    """The inclusion box. Leaving it ends an episode as a failure; the autopilot also enforces it."""

    north_min_m: float = -10.0
    north_max_m: float = 150.0
    east_min_m: float = -60.0
    east_max_m: float = 10.0
    alt_min_m: float = 1.0
    """Lowest allowed altitude above the ground, metres."""
    alt_max_m: float = 12.0
    """Highest allowed altitude above the ground, metres."""

    def validate(self) -> None:
        for lo, hi in (("north_min_m", "north_max_m"), ("east_min_m", "east_max_m"), ("alt_min_m", "alt_max_m")):
            if not getattr(self, hi) > getattr(self, lo):
                raise ConfigError(hi, f"must be > {lo} (got {getattr(self, hi)} <= {getattr(self, lo)})")
        if self.alt_min_m < 0.0:
            raise ConfigError("alt_min_m", f"must be >= 0 (got {self.alt_min_m})")

    def box_ned(self) -> np.ndarray:
        """The box as the physics checks it: (6,) north_min, east_min, z_min, north_max, east_max, z_max (NED, m)."""
        return np.array([self.north_min_m, self.east_min_m, -self.alt_max_m,
                         self.north_max_m, self.east_max_m, -self.alt_min_m])

    def contains(self, north_m: float, east_m: float, alt_m: float | None = None) -> bool:
        inside = self.north_min_m <= north_m <= self.north_max_m and self.east_min_m <= east_m <= self.east_max_m
        return inside and (alt_m is None or self.alt_min_m <= alt_m <= self.alt_max_m)


@dataclass(frozen=True)
class Wind:
    """Steady wind, metres per second, NED (the direction the air moves to), and optionally turbulence and
    one gust.

    Turbulence and the gust act only in the JSBSim dynamics of the SITL bridge
    (``sitl_bridge.jsbsim_dynamics``); the reduced training model (``sim.dynamics``) flies in the steady
    wind alone and ignores them.
    """

    north_mps: float = 0.0
    east_mps: float = 0.0
    down_mps: float = 0.0
    turbulence: str = "none"
    """``none`` or ``dryden``: JSBSim's Dryden (MIL-F-8785C) turbulence. The vehicle moves through a frozen
    turbulence field at its airspeed, so a hover in still air feels none; steady wind makes it felt."""
    turbulence_windspeed_20ft_mps: float = 0.0
    """Dryden intensity: the wind speed 20 ft (6 m) above the ground, m/s (> 0 with ``dryden``, 0 with
    ``none``). At low altitude sigma_w = 0.1 x this; MIL-F-8785C calls 7.7 light, 15.4 moderate, 23 severe."""
    gust_mps: float = 0.0
    """Peak speed of one horizontal 1-cosine gust added to the wind, m/s (0: no gust)."""
    gust_direction_deg: float = 0.0
    """Direction the gust air moves to, degrees, 0 = north, clockwise."""
    gust_start_s: float = 0.0
    """When the gust begins, seconds after the start of the flight."""
    gust_ramp_s: float = 1.0
    """Duration of the 1-cosine rise, and of the fall, seconds (> 0)."""
    gust_duration_s: float = 0.0
    """Duration of the peak between the rise and the fall, seconds."""

    def validate(self) -> None:
        if self.turbulence not in ("none", "dryden"):
            raise ConfigError("turbulence", f"expected one of 'none', 'dryden', got {self.turbulence!r}")
        if self.turbulence == "dryden" and not self.turbulence_windspeed_20ft_mps > 0.0:
            raise ConfigError("turbulence_windspeed_20ft_mps",
                              f"must be > 0 with turbulence 'dryden' (got {self.turbulence_windspeed_20ft_mps})")
        if self.turbulence == "none" and self.turbulence_windspeed_20ft_mps != 0.0:
            raise ConfigError("turbulence_windspeed_20ft_mps",
                              f"has no effect unless turbulence is 'dryden' (got {self.turbulence_windspeed_20ft_mps})")
        for name in ("gust_mps", "gust_start_s", "gust_duration_s"):
            if getattr(self, name) < 0.0:
                raise ConfigError(name, f"must be >= 0 (got {getattr(self, name)})")
        if not self.gust_ramp_s > 0.0:
            raise ConfigError("gust_ramp_s", f"must be > 0 (got {self.gust_ramp_s})")


@dataclass(frozen=True)
class Noise:
    """The simulator's small, seeded randomness, so that test episodes differ (as AirSim's did)."""

    start_pos_m: float = 0.5
    """Start position jitter: uniform in [-v, v] on north and east, metres."""
    start_yaw_deg: float = 3.0
    """Start heading jitter: uniform in [-v, v], degrees."""
    accel_mps2: float = 0.3
    """Velocity-tracking noise: white acceleration noise per physics sub-step, std dev, m/s^2."""
    depth_frac: float = 0.01
    """Depth noise: multiplicative, uniformly distributed, std dev as a fraction of the depth."""

    def validate(self) -> None:
        for f in dataclasses.fields(self):
            if getattr(self, f.name) < 0.0:
                raise ConfigError(f.name, f"must be >= 0 (got {getattr(self, f.name)})")


@dataclass(frozen=True)
class Outage:
    """A GNSS outage: from ``start_s`` seconds after the start of the flight (the environment's reset, the
    bridge's arming), for ``duration_s`` seconds."""

    start_s: float
    duration_s: float

    def validate(self) -> None:
        if not self.start_s >= 0.0:
            raise ConfigError("start_s", f"must be >= 0 (got {self.start_s})")
        if not self.duration_s > 0.0:
            raise ConfigError("duration_s", f"must be > 0 (got {self.duration_s})")


@dataclass(frozen=True)
class Gnss:
    """The error of the position the drone knows (``sim.gnss``): white noise on every fix, a slowly wandering bias
    (first-order Gauss-Markov), and outages during which the position holds its last value and the autopilot
    reports no fix. The physics and the collision check keep the truth. All zero by default: the exact position."""

    horizontal_std_m: float = 0.0
    """White noise on north and east of each fix, std dev, metres."""
    vertical_std_m: float = 0.0
    """White noise on down, std dev, metres."""
    bias_std_m: float = 0.0
    """The wandering bias on north and east (half of it on down), std dev, metres."""
    bias_tau_s: float = 60.0
    """Its correlation time, seconds."""
    outages: tuple[Outage, ...] = ()
    """Outages at given times."""
    outage_rate_per_min: float = 0.0
    """Outages drawn at random too (from the vehicle's seed), this many a minute on average ..."""
    outage_duration_s: tuple[float, float] = (2.0, 8.0)
    """... each lasting uniformly between these, seconds."""

    @property
    def active(self) -> bool:
        return bool(self.horizontal_std_m or self.vertical_std_m or self.bias_std_m or self.outages
                    or self.outage_rate_per_min)

    def validate(self) -> None:
        for name in ("horizontal_std_m", "vertical_std_m", "bias_std_m", "outage_rate_per_min"):
            if not getattr(self, name) >= 0.0:
                raise ConfigError(name, f"must be >= 0 (got {getattr(self, name)})")
        if not self.bias_tau_s > 0.0:
            raise ConfigError("bias_tau_s", f"must be > 0 (got {self.bias_tau_s})")
        lo, hi = self.outage_duration_s
        if not 0.0 < lo <= hi:
            raise ConfigError("outage_duration_s", f"expected [min, max] with 0 < min <= max (got {[lo, hi]})")


@dataclass(frozen=True)
class Traffic:
    """Moving obstacles (``sim.traffic``): ``cars`` driving along the streets, ``people`` walking their edges and
    other delivery ``drones`` flying down them at a height within ``drone_alt_m`` (above home), each at a speed
    drawn within its range, from the vehicle's seed. None by default."""

    cars: int = 0
    car_speed_mps: tuple[float, float] = (2.0, 6.0)
    people: int = 0
    walk_speed_mps: tuple[float, float] = (0.8, 1.6)
    drones: int = 0
    drone_speed_mps: tuple[float, float] = (1.0, 3.0)
    drone_alt_m: tuple[float, float] = (4.0, 6.0)

    @property
    def active(self) -> bool:
        return self.cars + self.people + self.drones > 0

    def validate(self) -> None:
        for name in ("cars", "people", "drones"):
            if not 0 <= getattr(self, name) <= 200:
                raise ConfigError(name, f"must be within [0, 200] (got {getattr(self, name)})")
        for name in ("car_speed_mps", "walk_speed_mps", "drone_speed_mps"):
            lo, hi = getattr(self, name)
            if not 0.0 <= lo <= hi <= 30.0:
                raise ConfigError(name, f"expected [min, max] with 0 <= min <= max <= 30 (got {[lo, hi]})")
        lo, hi = self.drone_alt_m
        if not 0.5 <= lo <= hi <= 120.0:
            raise ConfigError("drone_alt_m", f"expected [min, max] metres above home with 0.5 <= min <= max <= 120 "
                                             f"(got {[lo, hi]})")


CAMERA_MODELS = ("raycast", "stereo", "stereo_fit")


@dataclass(frozen=True)
class Camera:
    """The forward depth camera: ``raycast`` (exact ray-cast depth with the ``noise`` block's ``depth_frac``: the
    default and the reference) or ``stereo`` (``sim.stereo``: a rendered pair ``baseline_m`` apart matched by
    OpenCV's StereoSGBM; its own errors and holes, and no added noise) or ``stereo_fit`` (``sim.stereo_fit``: the
    exact band with the stereo camera's errors drawn from a model fitted to it, for training: 300 x faster)."""

    model: str = "raycast"
    baseline_m: float = 0.095
    """Stereo: between the two cameras, metres."""
    texture_threshold: float = 1.0
    """Stereo: a pixel whose window of the left image varies by less than this many grey levels (std dev) is a
    hole, as a real depth camera's texture check makes it (``sim.stereo.StereoModel.texture_threshold``); 0: none."""

    def validate(self) -> None:
        if self.model not in CAMERA_MODELS:
            raise ConfigError("model", f"expected one of {', '.join(CAMERA_MODELS)} (got {self.model!r})")
        if not 0.01 <= self.baseline_m <= 1.0:
            raise ConfigError("baseline_m", f"must be within [0.01, 1] metres (got {self.baseline_m})")
        if not 0.0 <= self.texture_threshold <= 64.0:
            raise ConfigError("texture_threshold", f"must be within [0, 64] grey levels (got {self.texture_threshold})")


@dataclass(frozen=True)
class Mission:
    """One delivery task: a world, a start, a destination and the rules of the episode."""

    name: str
    """Short name used in logs and plots (D1, D2, ...)."""
    destination: Destination
    world: str = "neighborhood"
    """A built-in world name (``neighborhood``), ``procedural:SEED`` or ``town:SEED`` for a generated one, or a path to
    a world YAML file (relative to the mission file)."""
    home: Home = field(default_factory=Home)
    start: Start = field(default_factory=Start)
    goal_radius_m: float = 3.0
    """Success when the horizontal distance to the destination is at most this, metres."""
    cruise_alt_m: float = 5.0
    """Flight altitude of the horizontal action set and the start altitude of every episode, metres."""
    geofence: Geofence = field(default_factory=Geofence)
    """The inclusion box. A mission file in a generated world that gives none gets the world's bounds widened by
    5 m (``generated_world_fence``); elsewhere the default is the built-in neighbourhood's."""
    time_limit_steps: int = 120
    """Episodes are truncated (not terminated) after this many agent steps."""
    step_s: float = 1.0
    """Duration of one agent step, seconds of flight."""
    depth_max_m: float = 20.0
    """Depth camera clip range, metres."""
    camera: Camera = field(default_factory=Camera)
    gnss: Gnss = field(default_factory=Gnss)
    traffic: Traffic = field(default_factory=Traffic)
    wind: Wind = field(default_factory=Wind)
    noise: Noise = field(default_factory=Noise)

    def validate(self) -> None:
        fence = self.geofence
        if self.destination.resolved and not fence.contains(self.destination.north_m, self.destination.east_m):
            raise ConfigError(
                "destination",
                f"must lie inside the geofence box north [{fence.north_min_m}, {fence.north_max_m}], "
                f"east [{fence.east_min_m}, {fence.east_max_m}] (got north {self.destination.north_m}, "
                f"east {self.destination.east_m})",
            )
        if not fence.contains(self.start.north_m, self.start.east_m):
            raise ConfigError("start", "must lie inside the geofence box")
        if not fence.alt_min_m < self.cruise_alt_m < fence.alt_max_m:
            raise ConfigError(
                "cruise_alt_m",
                f"must be strictly inside the fence altitudes ({fence.alt_min_m}, {fence.alt_max_m}) "
                f"(got {self.cruise_alt_m})",
            )
        if not self.goal_radius_m > 0.0:
            raise ConfigError("goal_radius_m", f"must be > 0 (got {self.goal_radius_m})")
        if self.time_limit_steps < 1:
            raise ConfigError("time_limit_steps", f"must be >= 1 (got {self.time_limit_steps})")
        if not 0.02 <= self.step_s <= 10.0 or abs(round(self.step_s * 50) - self.step_s * 50) > 1e-6:
            raise ConfigError("step_s", f"must be a multiple of the 0.02 s physics step within [0.02, 10] "
                                        f"seconds (got {self.step_s})")
        if not self.depth_max_m > 0.0:
            raise ConfigError("depth_max_m", f"must be > 0 (got {self.depth_max_m})")
        if not self.world:
            raise ConfigError("world", "must name a world")
        if not self.destination.resolved:
            return  # an address: checked once the loader has placed it
        start_to_goal = math.hypot(
            self.destination.north_m - self.start.north_m, self.destination.east_m - self.start.east_m
        )
        if start_to_goal <= self.goal_radius_m:
            raise ConfigError("destination", f"must be farther than goal_radius_m from the start "
                              f"(got {start_to_goal:.2f} m)")


@dataclass(frozen=True)
class Sensors:
    """A sensor overlay (``--sensors FILE``): the ``camera``, ``gnss`` and ``traffic`` blocks to fly missions with,
    in place of their own (a block left out keeps the mission's)."""

    camera: Camera | None = None
    gnss: Gnss | None = None
    traffic: Traffic | None = None


def load_sensors(path: str | Path) -> Sensors:
    """A sensor overlay YAML file, strictly (a ``ConfigError`` naming the file and the field)."""
    return load_yaml(Sensors, path, error=MissionError)


def with_sensors(mission: Mission, sensors: Sensors | None) -> Mission:
    """``mission`` with the overlay's blocks in place of its own."""
    if sensors is None:
        return mission
    changes = {name: getattr(sensors, name) for name in ("camera", "gnss", "traffic")
               if getattr(sensors, name) is not None}
    return dataclasses.replace(mission, **changes)


def with_camera(mission: Mission, model: str | None) -> Mission:
    """``mission`` with its camera's model replaced by ``model`` (``CAMERA_MODELS``), unchanged for None: the
    ``--camera-model`` of the command lines."""
    if model is None:
        return mission
    camera = dataclasses.replace(mission.camera, model=model)
    camera.validate()
    return dataclasses.replace(mission, camera=camera)
