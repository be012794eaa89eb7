"""What the benchmarks share: machine-load readings (so a contended figure says it was contended) and the
best-of-repeats rate."""

from __future__ import annotations

import os
import time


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


class LoadMeter:
    """Started when created; ``report(result)`` prints how many cores other processes used meanwhile,
    stores it as ``result["other_processes_cores"]`` and returns the wall time in seconds."""

    def __init__(self):
        self.busy0_s, self.own0_s, self.wall0_s = busy_cpu_s(), own_cpu_s(), time.perf_counter()

    def report(self, result: dict) -> float:
        wall_s = time.perf_counter() - self.wall0_s
        busy1_s = busy_cpu_s()
        if self.busy0_s is not None and busy1_s is not None:
            other_cores = max((busy1_s - self.busy0_s) - (own_cpu_s() - self.own0_s), 0.0) / wall_s
            result["other_processes_cores"] = round(other_cores, 3)
            print(f"machine        other processes used {other_cores:.2f} cores on average during the {wall_s:.0f} s "
                  f"run ({os.cpu_count()} CPUs){'  -- figures are contended' if other_cores > 0.2 else ''}")
        return wall_s


def best_rate(run_once, items_per_call: int, min_s: float, repeats: int) -> float:
    """Best over ``repeats`` of (items per second), each repeat calling ``run_once(i)`` for >= min_s."""
    best_per_s = 0.0
    for _ in range(repeats):
        calls = 0
        t0 = time.perf_counter()
        while True:
            run_once(calls)
            calls += 1
            elapsed_s = time.perf_counter() - t0
            if elapsed_s >= min_s:
                break
        best_per_s = max(best_per_s, calls * items_per_call / elapsed_s)
    return best_per_s
