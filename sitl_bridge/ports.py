"""Free loopback UDP ports for bridges started on the fly (tests, ``agent.fly``, benchmarks).

A port found free can be taken by another process before it is bound again; callers bind at once.
"""

from __future__ import annotations

import random
import socket

OFFBOARD_BIND_OFFSET = 14580 - 14540
"""PX4 SITL's offboard link listens on 14580 and sends to 14540: ``serve`` binds 40 ports above its offboard port."""
GCS_BIND_OFFSET = 18570 - 14550
"""PX4 SITL's GCS link listens on 18570 and sends to 14550: ``serve`` binds 4020 ports above its GCS port."""


def bind_ports(offboard_port: int, gcs_port: int) -> tuple[int, int]:
    """The ports ``serve`` binds (listens on) for links that send to ``offboard_port`` and ``gcs_port``."""
    return offboard_port + OFFBOARD_BIND_OFFSET, gcs_port + GCS_BIND_OFFSET


def free_udp_ports(n: int) -> list[int]:
    """``n`` distinct UDP ports that were free on loopback a moment ago (bound together, then released)."""
    socks = []
    for _ in range(n):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", 0))
        socks.append(s)
    ports = [s.getsockname()[1] for s in socks]
    for s in socks:
        s.close()
    return ports


def free_port_blocks(groups: int, n: int) -> list[int]:
    """``groups`` bases b such that b .. b + n - 1 are all free UDP ports on loopback (vehicle i uses b + i)."""
    if n == 1:
        return free_udp_ports(groups)
    rng = random.Random()
    bases: list[int] = []
    while len(bases) < groups:
        base = rng.randrange(20000, 60000 - n)
        if any(abs(base - b) < n for b in bases):
            continue
        socks = []
        try:
            for p in range(base, base + n):
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                socks.append(s)
                s.bind(("127.0.0.1", p))
            bases.append(base)
        except OSError:
            pass
        finally:
            for s in socks:
                s.close()
    return bases


def loopback_config(**overrides):
    """A ``BridgeConfig`` on free loopback ports (offboard, GCS, their bind ports, camera), one vehicle unless
    ``overrides`` say otherwise: a bridge started on the fly next to others (tests, the fuzzer)."""
    from dataclasses import replace

    from sitl_bridge.server import BridgeConfig

    off, off_bind, gcs, gcs_bind, cam = free_udp_ports(5)
    base = BridgeConfig(offboard_port=off, offboard_bind_port=off_bind, gcs_port=gcs, gcs_bind_port=gcs_bind,
                        camera_port=cam)
    return replace(base, **overrides)
