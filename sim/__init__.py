"""Doorstep's simulator: the neighbourhood world, a ray-cast depth camera, PX4-like dynamics and the
gymnasium environment ``doorstep/Delivery-v0`` (registered on import)."""

import gymnasium as _gym

from sim.config import ConfigError
from sim.mission import Mission, MissionError, load_mission
from sim.world import World, WorldError, load_world

__all__ = ["ConfigError", "Mission", "MissionError", "World", "WorldError", "load_mission", "load_world"]

if "doorstep/Delivery-v0" not in _gym.registry:
    _gym.register(
        id="doorstep/Delivery-v0",
        entry_point="sim.env:DeliveryEnv",
        vector_entry_point="sim.env:DeliveryVecEnv",
        disable_env_checker=False,
    )
