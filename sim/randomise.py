"""Sensor randomisation: each training episode flies with its own camera, GNSS error and traffic.

A training config's ``randomise:`` block (``SensorRandomisation``; not in the paper, domain randomisation
over ``sim.mission``'s ``camera``, ``gnss`` and ``traffic`` blocks). When a vehicle's episode begins, after
its task, a generator of its own (``sim.env``: a stream apart from its tasks' and starts', so that the same
seed flies the same tasks with and without randomisation) draws, in this order and always all of them
(so one setting's share does not shift
the others' draws): whether its camera is the fitted stereo camera (``stereo_fit``, ``sim.stereo_fit``; else
the exact ``raycast``) and the baseline; whether its GNSS errs, and the noise, bias and outage rate; whether
it meets traffic, and how many cars and people; then, only where ``drones`` allows any (so that a block without
them draws as blocks did before drones were there), how many other drones fly in its streets (in traffic
episodes; ``sim.traffic``, at the ``Traffic`` defaults' speeds and heights). The drawn blocks replace the
mission's own. The real stereo
camera (``stereo``, ``sim.stereo``) is 300 x too slow to train with; the fitted one stands in for it, and
evaluation uses the real one (``bench/robustness.py``).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from sim.config import ConfigError
from sim.mission import Camera, Gnss, Mission, Traffic


@dataclass(frozen=True)
class SensorRandomisation:
    """What each episode's sensors are drawn from (module docstring). Valid on construction."""

    stereo_share: float = 0.5
    """The share of episodes seen through ``stereo_fit`` (the rest through the exact ray-cast camera)."""
    baseline_m: tuple[float, float] = (0.05, 0.12)
    """[min, max] of the stereo baseline, metres (uniform): 5 cm doubles 9.5 cm's error."""
    gnss_share: float = 0.5
    """The share of episodes whose position carries GNSS error (the rest know it exactly)."""
    gnss_horizontal_std_m: tuple[float, float] = (0.0, 0.5)
    """[min, max] of each fix's white noise on north and east (and down), std dev, metres."""
    gnss_bias_std_m: tuple[float, float] = (0.0, 2.0)
    """[min, max] of the wandering bias's spread, metres (its correlation time the ``Gnss`` default)."""
    gnss_outage_rate_per_min: tuple[float, float] = (0.0, 1.0)
    """[min, max] of the outages a minute (each 2-8 s)."""
    traffic_share: float = 0.5
    """The share of episodes with traffic."""
    cars: tuple[int, int] = (0, 12)
    """[min, max] cars (uniform over the integers, both included)."""
    people: tuple[int, int] = (0, 20)
    """[min, max] people."""
    drones: tuple[int, int] = (0, 0)
    """[min, max] other drones in an episode with traffic (none by default: then not drawn at all)."""

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        for name in ("stereo_share", "gnss_share", "traffic_share"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ConfigError(name, f"must be within [0, 1] (got {getattr(self, name)})")
        for name, low, high in (("baseline_m", 0.01, 1.0), ("gnss_horizontal_std_m", 0.0, 100.0),
                                ("gnss_bias_std_m", 0.0, 100.0), ("gnss_outage_rate_per_min", 0.0, 60.0),
                                ("cars", 0, 200), ("people", 0, 200), ("drones", 0, 200)):
            lo, hi = getattr(self, name)
            if not low <= lo <= hi <= high:
                raise ConfigError(name, f"expected [min, max] with {low} <= min <= max <= {high} (got {[lo, hi]})")

    def draw(self, mission: Mission, rng: np.random.Generator) -> Mission:
        """``mission`` with its camera, GNSS and traffic blocks drawn from ``rng`` (nine draws, always; a tenth, the
        drones, where ``drones`` allows any)."""
        stereo, baseline = rng.random() < self.stereo_share, rng.uniform(*self.baseline_m)
        erring, noise, bias, rate = (rng.random() < self.gnss_share, rng.uniform(*self.gnss_horizontal_std_m),
                                     rng.uniform(*self.gnss_bias_std_m), rng.uniform(*self.gnss_outage_rate_per_min))
        busy = rng.random() < self.traffic_share
        cars = int(rng.integers(self.cars[0], self.cars[1] + 1))
        people = int(rng.integers(self.people[0], self.people[1] + 1))
        camera = Camera("stereo_fit", round(float(baseline), 4)) if stereo else Camera()
        gnss = (Gnss(horizontal_std_m=round(float(noise), 4), vertical_std_m=round(float(noise), 4),
                     bias_std_m=round(float(bias), 4), outage_rate_per_min=round(float(rate), 4)) if erring else Gnss())
        drones = int(rng.integers(self.drones[0], self.drones[1] + 1)) if self.drones[1] > 0 else 0
        traffic = Traffic(cars=cars, people=people, drones=drones) if busy else Traffic()
        return dataclasses.replace(mission, camera=camera, gnss=gnss, traffic=traffic)
