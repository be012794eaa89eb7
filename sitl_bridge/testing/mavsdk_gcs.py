"""A MAVSDK client (the native ``mavsdk`` 4.x binding, synchronous) on one of a bridge's links, as the MAVSDK tests
start one: ``connect`` listens on the link's port and yields the first autopilot it hears; ``wait_healthy`` and
``wait_home`` wait for what MAVSDK's examples wait for before they fly. MAVSDK is imported when called (only
the tests that have it use this module)."""

from __future__ import annotations

import math
import time
from collections.abc import Iterator
from contextlib import contextmanager


def wait_until(fn, timeout_s: float, what: str):
    """Poll ``fn`` (wall clock) until it returns something truthy; return that, or fail naming ``what``."""
    end = time.monotonic() + timeout_s
    while True:
        value = fn()
        if value:
            return value
        if time.monotonic() > end:
            raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")
        time.sleep(0.05)


@contextmanager
def connect(port: int, component=None, timeout_s: float = 10.0) -> Iterator:
    """A ``Mavsdk`` of ``component`` (a ``mavsdk.ComponentType``; default ``GROUND_STATION``) listening on
    ``udpin://0.0.0.0:PORT``: yields the first autopilot it finds within ``timeout_s`` (a ``mavsdk.System``;
    AssertionError if none), and destroys the ``Mavsdk`` on leaving."""
    from mavsdk import ComponentType, Configuration, ConnectionResult, Mavsdk

    component = ComponentType.GROUND_STATION if component is None else component
    sdk = Mavsdk(Configuration.create_with_component_type(component))
    try:
        assert sdk.add_any_connection(f"udpin://0.0.0.0:{port}") == ConnectionResult.SUCCESS
        system = sdk.first_autopilot(timeout_s)
        assert system is not None, "MAVSDK found no autopilot"
        yield system
    finally:
        sdk.destroy()


def wait_healthy(telemetry, armable: bool = False, timeout_s: float = 10.0):
    """Wait until ``telemetry`` (a ``mavsdk.plugins.telemetry.Telemetry``) reports the global position and the
    home ok (and the vehicle armable, if ``armable``): each flag comes from its own message, which a loaded
    machine delivers apart. Returns the health."""
    return wait_until(lambda: (h := telemetry.health()).is_global_position_ok and h.is_home_position_ok
                      and (h.is_armable or not armable) and h, timeout_s, "health ok")


def wait_home(telemetry, timeout_s: float = 10.0):
    """Wait until ``telemetry`` knows the home (a finite latitude); returns it."""
    return wait_until(lambda: h if math.isfinite((h := telemetry.home()).latitude_deg) else None, timeout_s, "home")
