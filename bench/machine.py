"""Machine-load readings shared by the benchmarks (so a contended figure says it was contended)."""

from __future__ import annotations

import os


def busy_cpu_s() -> float | None:
    """CPU-seconds spent busy by the whole machine since boot (/proc/stat), None where unavailable."""
    try:
        with open("/proc/stat") as f:
            fields = [int(x) for x in f.readline().split()[1:]]
    except (OSError, ValueError):
        return None
    idle = fields[3] + (fields[4] if len(fields) > 4 else 0)
    return (sum(fields[:8]) - idle) / os.sysconf("SC_CLK_TCK")


def own_cpu_s() -> float:
    """CPU-seconds this process has used."""
    t = os.times()
    return t.user + t.system
