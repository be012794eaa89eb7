"""GNSS error: the position a drone knows, from the position it has (a mission's ``gnss`` block).

A receiver gives a fix every ``FIX_PERIOD_S`` (5 Hz, as PX4's GPS drivers are usually set). Each fix is the
truth plus a bias and white noise: the bias wanders as a first-order Gauss-Markov process (std dev
``bias_std_m`` on north and east, half of it on down, correlation time ``bias_tau_s``), the noise is drawn
afresh for every fix (``horizontal_std_m``, ``vertical_std_m``). During an outage there is no fix: the
position holds its last value. Outages come at given times (``outages``) and, at ``outage_rate_per_min``, at
times drawn from the vehicle's key.

Every number is a counter-based draw from the vehicle's key (``sim.kernels`` hash), by fix index: the same
key gives the same errors in the environment and in the bridge, however each steps its clock. Time is
the flight's: seconds since the environment's reset, or since the bridge's vehicle armed. The physics,
the collision check and the judge keep the truth; what the agent sees (the environments' observation,
the bridge's LOCAL_POSITION_NED, GLOBAL_POSITION_INT and GPS_RAW_INT) carries the error on north and
east. The height the drone knows is the barometer's, as PX4's by default (EKF2_HGT_REF): exact here; the
vertical error shows in the receiver's own altitude (GPS_RAW_INT) alone.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from sim.kernels import JIT, splitmix64, uniform
from sim.mission import Gnss

FIX_PERIOD_S = 0.2
GNSS_KEY_SALT = np.uint64(0x6A09E667F3BCC908)
"""Mixed into a vehicle's depth key to make its GNSS key (so the two never share draws)."""
MAX_RANDOM_OUTAGES = 64


@nb.njit(**JIT)
def _normal(key, counter):
    """A standard normal from the counter-based uniform (Box-Muller): the same (key, counter), the same number."""
    u1 = uniform(key, counter * np.uint64(2))
    u2 = uniform(key, counter * np.uint64(2) + np.uint64(1))
    return math.sqrt(-2.0 * math.log(1.0 - u1)) * math.cos(2.0 * math.pi * u2)


@nb.njit(**JIT)
def _advance(keys, fix_index, target, bias, a, bias_std, out_noise, noise_std):
    """Step each vehicle's bias (N, 3) from fix ``fix_index`` (N,) up to ``target`` (N,), with its decay per fix
    ``a`` (N,) and spread ``bias_std`` (N, 3), and draw the noise (N, 3) of its last fix (std dev ``noise_std``
    (N, 3))."""
    for n in range(keys.shape[0]):
        b = math.sqrt(max(1.0 - a[n] * a[n], 0.0))
        k = fix_index[n]
        while k < target[n]:
            k += 1
            for axis in range(3):
                bias[n, axis] = a[n] * bias[n, axis] + b * bias_std[n, axis] * _normal(keys[n], np.uint64(k * 8 + axis))
        fix_index[n] = k
        for axis in range(3):
            out_noise[n, axis] = noise_std[n, axis] * _normal(keys[n], np.uint64(k * 8 + 3 + axis))


def gnss_keys(depth_key: np.ndarray) -> np.ndarray:
    """(N,) uint64 GNSS keys from the vehicles' depth keys."""
    return np.array([int(splitmix64(np.uint64(k) ^ GNSS_KEY_SALT)) for k in np.asarray(depth_key, dtype=np.uint64)],
                    dtype=np.uint64)


def random_outages(spec: Gnss, key: int, horizon_s: float) -> list[tuple[float, float]]:
    """The outages of one vehicle drawn at ``spec.outage_rate_per_min`` (exponential gaps) until ``horizon_s``:
    [(start s, duration s)], from ``key`` alone."""
    if spec.outage_rate_per_min <= 0.0:
        return []
    out, t, lo, hi = [], 0.0, *spec.outage_duration_s
    mean_gap_s = 60.0 / spec.outage_rate_per_min
    key = np.uint64(key) ^ np.uint64(0x3C6EF372FE94F82B)
    for j in range(MAX_RANDOM_OUTAGES):
        t += -mean_gap_s * math.log(1.0 - uniform(key, np.uint64(2 * j)))
        if t >= horizon_s:
            break
        duration = lo + (hi - lo) * uniform(key, np.uint64(2 * j + 1))
        out.append((t, duration))
        t += duration
    return out


class GnssTrack:
    """The GNSS of N vehicles: ``measure`` the known positions from the true ones at each one's flight time. Each
    vehicle has its receiver's ``Gnss`` block (``spec`` for all, or its own from ``reset``)."""

    def __init__(self, spec: Gnss, keys: np.ndarray, horizon_s: float = 3600.0):
        self.horizon_s = horizon_s
        n = len(keys)
        self.specs: list[Gnss] = [spec] * n
        self.keys = np.zeros(n, dtype=np.uint64)
        self.fix_index = np.zeros(n, dtype=np.int64)
        self.bias = np.zeros((n, 3))
        self.last = np.zeros((n, 3))
        self.has_last = np.zeros(n, dtype=bool)
        self.outages: list[list[tuple[float, float]]] = [[] for _ in range(n)]
        self._decay, self._bias_std, self._noise_std = np.zeros(n), np.zeros((n, 3)), np.zeros((n, 3))
        self.reset(np.arange(n), keys)

    def reset(self, rows: np.ndarray, keys: np.ndarray, specs: list[Gnss] | None = None) -> None:
        """Vehicles ``rows`` start a flight (time 0) with GNSS ``keys`` (and blocks ``specs``, one a row; their
        own so far if None): the bias drawn from its stationary spread."""
        for j, (row, key) in enumerate(zip(np.asarray(rows), np.asarray(keys, dtype=np.uint64))):
            s = self.specs[row] = self.specs[row] if specs is None else specs[j]
            self._decay[row] = math.exp(-FIX_PERIOD_S / s.bias_tau_s)
            self._bias_std[row] = (s.bias_std_m, s.bias_std_m, 0.5 * s.bias_std_m)
            self._noise_std[row] = (s.horizontal_std_m, s.horizontal_std_m, s.vertical_std_m)
            self.keys[row] = key
            self.fix_index[row] = 0
            self.bias[row] = self._bias_std[row] * np.array([_normal(np.uint64(key), np.uint64(8 * 10**9 + axis))
                                                             for axis in range(3)])
            self.has_last[row] = False
            given = [(o.start_s, o.duration_s) for o in s.outages]
            self.outages[row] = sorted(given + random_outages(s, int(key), self.horizon_s))

    def in_outage(self, t_s: np.ndarray) -> np.ndarray:
        """(N,) bool: no fix at flight time ``t_s`` (N,)."""
        return np.array([any(a <= t < a + d for a, d in self.outages[i]) for i, t in enumerate(np.asarray(t_s))],
                        dtype=bool)

    def measure(self, truth_ned: np.ndarray, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(known positions (N, 3) NED metres, fix (N,) bool) from the true positions (N, 3) at flight times ``t_s``
        (N,)."""
        t_s = np.asarray(t_s, dtype=np.float64)
        target = np.floor(np.maximum(t_s, 0.0) / FIX_PERIOD_S).astype(np.int64)
        noise = np.zeros((len(self.keys), 3))
        _advance(self.keys, self.fix_index, target, self.bias, self._decay, self._bias_std, noise, self._noise_std)
        fix = ~self.in_outage(t_s)
        measured = np.asarray(truth_ned, dtype=np.float64) + self.bias + noise
        held = ~fix & self.has_last  # in an outage: the last fix (or, with none yet, this one)
        self.last = np.where(held[:, None], self.last, measured)
        self.has_last[:] = True
        return self.last.copy(), fix
