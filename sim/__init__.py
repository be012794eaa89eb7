"""Doorstep's simulator: the neighbourhood world, a ray-cast depth camera, PX4-like dynamics and the
gymnasium environment ``doorstep/Delivery-v0`` (registered on import)."""

import os as _os

import numba as _numba

# Numba's OpenMP threading layer spins its workers after each parallel region; next to PyTorch's own
# OpenMP pool (a training loop: env step, then a learning step) the two fight for the cores and the
# loop ran 18x slower (4 vs 75 steps/s on 2 cores). The workqueue layer does not spin. Set here, once,
# before any parallel kernel runs; NUMBA_THREADING_LAYER still overrides it.
if "NUMBA_THREADING_LAYER" not in _os.environ:
    _numba.config.THREADING_LAYER = "workqueue"

import gymnasium as _gym  # noqa: E402

from sim.config import ConfigError
from sim.mission import Mission, MissionError
from sim.mission_loader import load_mission
from sim.world import World, WorldError
from sim.world_loader import load_world

__all__ = ["ConfigError", "Mission", "MissionError", "World", "WorldError", "load_mission", "load_world"]

if "doorstep/Delivery-v0" not in _gym.registry:
    _gym.register(
        id="doorstep/Delivery-v0",
        entry_point="sim.env:DeliveryEnv",
        vector_entry_point="sim.env:DeliveryVecEnv",
        disable_env_checker=False,
    )
