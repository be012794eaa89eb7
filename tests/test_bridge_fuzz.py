"""A short fuzz of the bridge's two MAVLink links with ``sitl_bridge.testing.fuzz`` (the long one is
``bench/bridge_fuzz.py``).

5,000 hostile datagrams (random bytes, truncated, bit-flipped and length-lying frames, random payloads
with correct CRCs for every message of the dialect, unknown message ids, fake signatures, valid
frames with NaN/inf/huge values, broken fence uploads) go to both links of a running bridge from
system 77; afterwards the bridge thread must be alive with no exception raised in it, heartbeats must
arrive 1 s apart in sim time on both links, and a fresh client (system 245) must be able to set HOLD,
upload the mission's fence and arm the vehicle. The same fuzz then hits a hovering vehicle, and one that a
client flies on an offboard mission, after which a fresh client must fly it.
"""

from __future__ import annotations

import pytest

from sitl_bridge.loop_times import LoopTimes
from sitl_bridge.ports import loopback_config
from sitl_bridge.testing.datagrams import Fuzzer
from sitl_bridge.testing.fuzz import run

DATAGRAMS = 5_000
SPEED = 5.0


def test_fuzzer_covers_every_kind():
    kinds = {d.kind for d in Fuzzer(seed=3).datagrams(2_000)}
    assert kinds == {"random", "truncated", "bitflip", "lenlie", "payload", "unknown", "signed", "absurd", "fence",
                     "plan", "burst"}
    assert Fuzzer(seed=3).datagrams(50)[-1].data == Fuzzer(seed=3).datagrams(50)[-1].data  # seeded


@pytest.mark.parametrize("seed", [1])
def test_bridge_survives_fuzz(seed):
    fig = run(loopback_config(speed=SPEED), DATAGRAMS, seed, rate_hz=4000.0, heartbeats=4)
    assert not fig["thread_exceptions"], ("an exception escaped the bridge thread:\n"
                                          + "\n".join(fig["thread_exceptions"]))
    assert fig["alive_after_fuzz"]
    assert fig["check_error"] is None, fig["check_error"]
    assert fig["armed_after_fuzz"]
    for link in ("offboard", "gcs"):
        assert all(abs(g - 1000) <= 25 for g in fig[f"{link}_heartbeat_gaps_ms"])
    # the fuzz reached the autopilot, not only the parser
    assert sum(fig["bridge_datagrams"].values()) >= DATAGRAMS * 0.9
    assert fig["commands_received"] > 100 and fig["setpoints_received"] > 50
    assert sum(fig["mission_acks"].values()) > 50


def test_bridge_survives_fuzz_in_flight():
    """The same fuzz at a vehicle hovering at 5 m: it may be crashed or landed (legitimately), not the bridge."""
    fig = run(loopback_config(speed=SPEED), 3_000, 7, rate_hz=4000.0, heartbeats=3, phase="hover")
    assert not fig["thread_exceptions"], ("an exception escaped the bridge thread:\n"
                                          + "\n".join(fig["thread_exceptions"]))
    assert fig["alive_after_fuzz"]
    assert fig["check_error"] is None, fig["check_error"]
    assert fig["arm_result_after_fuzz"] is not None


def test_a_mission_flown_through_the_fuzz_and_a_flight_after_it():
    """A client flies an offboard mission over the fuzz's own socket (the fuzz may take the vehicle from it,
    as any unauthenticated client may); afterwards a fresh client lands it if needed and flies a hop."""
    fig = run(loopback_config(speed=SPEED, world="open"), 6_000, 4, rate_hz=4000.0, heartbeats=3, phase="mission",
              samples=6)
    assert fig["crashes"] == 0, "an exception escaped the bridge thread:\n" + "\n".join(fig["thread_exceptions"])
    assert fig["check_error"] is None, fig["check_error"]
    assert fig["flight_after_fuzz"] == "ok" and fig["hop_miss_m"] < 0.5
    during = fig["mission_during_fuzz"]
    assert during["arm_requests"] >= 1  # it took the vehicle up (how far it got depends on the machine's load)
    assert during["heartbeats"] >= 2 and during["heartbeat_gap_max_ms"] <= 1000 + 25
    assert [m[0] for m in fig["rss_mb"]] == [0, 1000, 2000, 3000, 4000, 5000, 6000]
    assert all(m[2] > 0 for m in fig["rss_mb"])


def test_an_overrun_says_what_took_the_loops_time():
    times = LoopTimes()
    wall = 100.0
    for _ in range(30):  # ticks of 10 ms with 5 ms of handling and 2 ms of waiting before each, 20 ms apart
        times.waited(0.002)
        times.handled(0.005)
        wall += 0.020
        times.ticked(0.010, wall)
    times.overrun(vehicle_s=12.0, behind_s=0.3, wall_now=wall + 0.3)  # then 300 ms with nothing run
    (o,) = times.figures()["overrun_log"]
    assert o["ticks"] == 25 and o["behind_ms"] == 300.0
    assert o["wall_ms"] == 790.0  # from the first of the 25 ticks' start: 24 ticks apart, the first tick, the 300 ms
    assert o["ticking_ms"] == 250.0 and o["handling_ms"] == 120.0 and o["waiting_ms"] == 48.0  # 24 polls in it
    assert o["not_running_ms"] == 372.0
    assert times.figures()["overruns"] == 1 and times.figures()["longest_tick_ms"] == 10.0
