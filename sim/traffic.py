"""Moving obstacles: cars that drive along the streets, people who walk their edges and other delivery drones that
fly down them (a mission's ``traffic``).

A vehicle's traffic is drawn from its key (``plan_traffic``): for each car a street (as likely as its
length), a lane (a quarter of the street's width either side of its centre line), a speed within
``car_speed_mps`` and a starting point and direction; for each person the same on the street's edges
(half its width, less ``EDGE_INSET_M``), within ``walk_speed_mps``; for each drone the same anywhere within a
quarter of the street's width of its centre line, within ``drone_speed_mps``, at a height within ``drone_alt_m``
(where a fleet's others cruise). Each goes to the end of its street and back, for ever: where it is at a time is a
pure function of the plan (``traffic_rows``). Cars are oriented boxes 4.5 x 1.8 x 1.5 m along their street, people
cylinders 0.3 m in radius and 1.75 m tall, drones the fleet's bodies (``sim.vehicle_bodies``: 1 m across, 0.4 m
tall). Drones are drawn after the cars and people, so that a mission's cars and people stay where they were without.

``with_traffic`` appends a plan's primitives to a world (labels ``car``, ``person`` and ``drone``) and
``place_traffic`` moves them, in place, to a time, so the camera, the collision check and the bridge see
them with the kernels they use for everything else. The environments move each vehicle's traffic once per
agent step, to its flight time (since its reset); the bridge every tick, to the time since it started.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from sim.addresses import keep_addresses
from sim.kernels import uniform
from sim.mission import Traffic
from sim.vehicle_bodies import vehicle_rows
from sim.world import CYLINDER, LABEL_ID, OBOX, PARAMS_WIDTH, World, primitive_aabb

CAR_SIZE_M = (4.5, 1.8, 1.5)
"""Length, width, height of a car, metres."""
PERSON_RADIUS_M, PERSON_HEIGHT_M = 0.3, 1.75
EDGE_INSET_M = 0.8
"""People walk this far inside the street's edge (its pavement)."""
TRAFFIC_KEY_SALT = np.uint64(0xBB67AE8584CAA73B)
CAR, PERSON, DRONE = 0, 1, 2
"""What a mover is (``TrafficPlan.mover``)."""
MOVER_LABEL = np.array([LABEL_ID["car"], LABEL_ID["person"], LABEL_ID["drone"]], dtype=np.int64)


@dataclass(frozen=True)
class TrafficPlan:
    """M movers: ``mover`` (M,) what each is (``CAR``, ``PERSON``, ``DRONE``), ``start_ne`` (M, 2) the start of the
    line each moves along, ``along_ne`` (M, 2) its unit direction, ``length_m`` (M,), ``s0_m`` (M,) where each is
    at time 0 (along the line, unfolded over a there-and-back of twice the length), ``speed_mps`` (M,), ``yaw_rad``
    (M,) the line's direction, ``alt_m`` (M,) a drone's height above home (0 for the others)."""

    mover: np.ndarray
    start_ne: np.ndarray
    along_ne: np.ndarray
    length_m: np.ndarray
    s0_m: np.ndarray
    speed_mps: np.ndarray
    yaw_rad: np.ndarray
    alt_m: np.ndarray

    def __len__(self) -> int:
        return int(self.mover.shape[0])

    @property
    def is_car(self) -> np.ndarray:
        return self.mover == CAR


def plan_traffic(world: World, spec: Traffic, key: int) -> TrafficPlan:
    """The traffic of one vehicle (or one bridge) in ``world`` from ``key`` alone (no street: no traffic)."""
    streets = list(world.spec.streets)
    n_cars, n_people, n_drones = (spec.cars, spec.people, spec.drones) if streets else (0, 0, 0)
    key = np.uint64(key) ^ TRAFFIC_KEY_SALT
    lengths = np.array([math.hypot(s.to_m[0] - s.from_m[0], s.to_m[1] - s.from_m[1]) for s in streets])
    cum = np.cumsum(lengths) / lengths.sum() if streets else np.zeros(0)
    rows = []
    for j in range(n_cars + n_people + n_drones):
        mover = CAR if j < n_cars else PERSON if j < n_cars + n_people else DRONE

        def u(k: int, j: int = j) -> float:
            return float(uniform(key, np.uint64(8 * j + k)))
        st = streets[min(int(np.searchsorted(cum, u(0), side="right")), len(streets) - 1)]
        a, b = np.asarray(st.from_m, float), np.asarray(st.to_m, float)
        length = float(np.linalg.norm(b - a))
        along = (b - a) / length
        across = np.array([-along[1], along[0]])
        if mover == DRONE:
            offset, (lo, hi) = st.width_m / 4 * (2 * u(1) - 1), spec.drone_speed_mps
            alt_lo, alt_hi = spec.drone_alt_m
            alt = alt_lo + (alt_hi - alt_lo) * u(4)
        else:
            edge = st.width_m / 4 if mover == CAR else max(st.width_m / 2 - EDGE_INSET_M, 0.0)
            offset, (lo, hi), alt = edge * (1 if u(1) < 0.5 else -1), (
                spec.car_speed_mps if mover == CAR else spec.walk_speed_mps), 0.0
        rows.append((mover, a + offset * across, along, length, u(2) * 2 * length, lo + (hi - lo) * u(3),
                     math.atan2(along[1], along[0]), alt))
    if not rows:
        z = np.zeros(0)
        return TrafficPlan(np.zeros(0, np.int64), np.zeros((0, 2)), np.zeros((0, 2)), z, z, z, z, z)
    cols = list(zip(*rows))
    return TrafficPlan(np.array(cols[0], np.int64), np.array(cols[1]), np.array(cols[2]),
                       *(np.array(c, dtype=float) for c in cols[3:]))


def traffic_positions(plan: TrafficPlan, t_s: float) -> np.ndarray:
    """(M, 2) north/east of each mover at time ``t_s``: to the end of its line and back, at its speed."""
    s = np.mod(plan.s0_m + plan.speed_mps * t_s, 2 * plan.length_m)
    s = np.where(s > plan.length_m, 2 * plan.length_m - s, s)
    return plan.start_ne + s[:, None] * plan.along_ne


def traffic_rows(plan: TrafficPlan, t_s: float) -> tuple[np.ndarray, np.ndarray]:
    """(kind (M,), params (M, PARAMS_WIDTH)) of the movers at time ``t_s``, as ``sim.world`` lays out primitives."""
    ne = traffic_positions(plan, t_s)
    length, width, height = CAR_SIZE_M
    kind = np.where(plan.is_car, OBOX, CYLINDER).astype(np.int64)
    params = np.zeros((len(plan), PARAMS_WIDTH))
    car, walk, drone = plan.mover == CAR, plan.mover == PERSON, plan.mover == DRONE
    params[car] = np.column_stack([ne[car, 0], ne[car, 1], np.full(car.sum(), -height), np.full(car.sum(), length / 2),
                                   np.full(car.sum(), width / 2), np.zeros(car.sum()), plan.yaw_rad[car],
                                   np.zeros(car.sum())])
    params[walk] = np.column_stack([ne[walk, 0], ne[walk, 1], np.full(walk.sum(), PERSON_RADIUS_M),
                                    np.full(walk.sum(), -PERSON_HEIGHT_M), np.zeros((walk.sum(), PARAMS_WIDTH - 4))])
    if drone.any():
        kind[drone], params[drone] = vehicle_rows(np.column_stack([ne[drone], -plan.alt_m[drone]]))
    return kind, params


def with_traffic(world: World, plan: TrafficPlan, t_s: float = 0.0) -> World:
    """``world`` with ``plan``'s movers appended (at time ``t_s``); its last ``len(plan)`` rows are theirs."""
    if not len(plan):
        return world
    kind, params = traffic_rows(plan, t_s)
    label = MOVER_LABEL[plan.mover]
    moving = dataclasses.replace(world, kind=np.concatenate([world.kind, kind]),
                                 params=np.concatenate([world.params, params]),
                                 aabb=np.concatenate([world.aabb, primitive_aabb(kind, params)]),
                                 label=np.concatenate([world.label, label]))
    return keep_addresses(moving, world)


def place_traffic(world: World, rows: slice, plan: TrafficPlan, t_s: float) -> None:
    """Move ``plan``'s movers (``world``'s primitive ``rows``) to time ``t_s``, in place."""
    if not len(plan):
        return
    kind, params = traffic_rows(plan, t_s)
    world.params[rows] = params
    world.aabb[rows] = primitive_aabb(kind, params)
