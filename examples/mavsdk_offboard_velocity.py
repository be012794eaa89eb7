#!/usr/bin/env python3
"""Offboard velocity control with MAVSDK, the flow of MAVSDK-Python's ``offboard_velocity_ned.py`` /
``offboard_velocity_body.py`` examples, written for the native ``mavsdk`` 4.x binding (asyncio API).

Against the emulated autopilot::

    python -m sitl_bridge serve                       # terminal 1 (sends to udp 14540)
    python examples/mavsdk_offboard_velocity.py       # terminal 2 (listens on udpin://0.0.0.0:14540)

It works unchanged against PX4 SITL (``make px4_sitl gz_x500``). With ``sitl_bridge serve --speed N``
pass ``--speed N`` here too: the waits between setpoints are divided by it, so the flight covers the
same ground in sim time. ``--frame body`` flies the body-frame variant. Exits 0 once the vehicle has
landed and disarmed, non-zero if a step failed.
"""

from __future__ import annotations

import argparse
import asyncio
import sys

try:
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk, MavsdkError
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.offboard import OffboardAsync, OffboardError, VelocityBodyYawspeed, VelocityNedYaw
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
except ImportError as e:  # not installed, or the gRPC wrapper (mavsdk < 4), which has no mavsdk.asyncio
    sys.exit(f"this example needs the native MAVSDK 4.x binding: pip install -e '.[mavsdk]' ({e})")

# (what it says, setpoint, seconds of sim time), as in MAVSDK-Python's examples
NED_STEPS = [
    ("Go up 2 m/s", VelocityNedYaw(0.0, 0.0, -2.0, 0.0), 4.0),
    ("Go North 2 m/s, turn to face East", VelocityNedYaw(2.0, 0.0, 0.0, 90.0), 4.0),
    ("Go South 2 m/s, turn to face West", VelocityNedYaw(-2.0, 0.0, 0.0, 270.0), 4.0),
    ("Go West 2 m/s, turn to face East", VelocityNedYaw(0.0, -2.0, 0.0, 90.0), 4.0),
    ("Go East 2 m/s", VelocityNedYaw(0.0, 2.0, 0.0, 90.0), 4.0),
    ("Turn to face South", VelocityNedYaw(0.0, 0.0, 0.0, 180.0), 2.0),
    ("Go down 1 m/s, turn to face North", VelocityNedYaw(0.0, 0.0, 1.0, 0.0), 4.0),
]
# The body-frame flow, with the circles flown at 2 m/s (3.8 m radius) rather than 5 m/s so that they
# stay clear of the houses around the bridge's take-off point.
BODY_STEPS = [
    ("Turn clock-wise and climb", VelocityBodyYawspeed(0.0, 0.0, -1.0, 60.0), 5.0),
    ("Turn back anti-clockwise", VelocityBodyYawspeed(0.0, 0.0, 0.0, -60.0), 5.0),
    ("Wait for a bit", VelocityBodyYawspeed(0.0, 0.0, 0.0, 0.0), 2.0),
    ("Fly a circle", VelocityBodyYawspeed(2.0, 0.0, 0.0, 30.0), 12.0),
    ("Wait for a bit", VelocityBodyYawspeed(0.0, 0.0, 0.0, 0.0), 2.0),
    ("Fly a circle sideways", VelocityBodyYawspeed(0.0, -2.0, 0.0, 30.0), 12.0),
    ("Wait for a bit", VelocityBodyYawspeed(0.0, 0.0, 0.0, 0.0), 4.0),
]


async def run(args) -> int:
    config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(config) as mavsdk:
        await mavsdk.add_any_connection(args.connect)

        print("Waiting for drone to connect...")
        drone = await mavsdk.first_autopilot(timeout_s=args.timeout)
        if drone is None:
            print(f"No autopilot on {args.connect} within {args.timeout:g} s")
            return 1
        print("-- Connected to drone!")
        action, offboard, telemetry = ActionAsync(drone), OffboardAsync(drone), TelemetryAsync(drone)

        print("Waiting for drone to have a global position estimate...")
        async for health in telemetry.subscribe_health():
            if health.is_global_position_ok and health.is_home_position_ok:
                print("-- Global position estimate OK")
                break

        print("-- Arming")
        await action.arm()

        print("-- Setting initial setpoint")
        if args.frame == "ned":
            await offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 0.0))
        else:
            await offboard.set_velocity_body(VelocityBodyYawspeed(0.0, 0.0, 0.0, 0.0))

        print("-- Starting offboard")
        try:
            await offboard.start()
        except OffboardError as error:
            print(f"Starting offboard mode failed with error code: {error.result.name}")
            print("-- Disarming")
            await action.disarm()
            return 1

        for text, setpoint, seconds in (NED_STEPS if args.frame == "ned" else BODY_STEPS):
            print(f"-- {text}")
            if args.frame == "ned":
                await offboard.set_velocity_ned(setpoint)
            else:
                await offboard.set_velocity_body(setpoint)
            await asyncio.sleep(seconds / args.speed)

        print("-- Stopping offboard")
        try:
            await offboard.stop()
        except OffboardError as error:
            print(f"Stopping offboard mode failed with error code: {error.result.name}")
            return 1

        print("-- Landing")
        await action.land()
        try:
            await asyncio.wait_for(_disarmed(telemetry), timeout=args.land_timeout / args.speed)
        except asyncio.TimeoutError:
            print(f"-- Not disarmed {args.land_timeout:g} s (sim) after the land command")
            return 1
        position = await telemetry.position()
        print(f"-- Landed and disarmed at {position.latitude_deg:.7f}, {position.longitude_deg:.7f}")
        return 0


async def _disarmed(telemetry: TelemetryAsync) -> None:
    async for armed in telemetry.subscribe_armed():
        if not armed:
            return


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--connect", default="udpin://0.0.0.0:14540", help="MAVSDK connection URL (default %(default)s)")
    p.add_argument("--frame", choices=("ned", "body"), default="ned", help="velocity frame (default %(default)s)")
    p.add_argument("--speed", type=float, default=1.0,
                   help="the simulator's speed factor (sitl_bridge serve --speed); waits are divided by it")
    p.add_argument("--timeout", type=float, default=30.0,
                   help="seconds to wait for the autopilot (default %(default)s)")
    p.add_argument("--land-timeout", type=float, default=60.0,
                   help="sim seconds from the land command to disarming (default %(default)s)")
    args = p.parse_args(argv)
    if not args.speed > 0:
        p.error("--speed must be > 0")
    try:
        return asyncio.run(run(args))
    except MavsdkError as error:  # ActionError, OffboardError, a connection that could not be opened
        print(f"-- Failed: {error}")
        return 1


if __name__ == "__main__":
    sys.exit(main())
