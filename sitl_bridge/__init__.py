"""The simulator behind an emulated PX4 autopilot that speaks MAVLink (``sitl_bridge serve``)."""

from sitl_bridge.server import Bridge, BridgeConfig, serve

__all__ = ["Bridge", "BridgeConfig", "serve"]
