"""Fuzz the MAVLink bridge: hostile datagrams on both links, then check that it still flies.

``fuzz_bridge`` sends the datagrams (``sitl_bridge.testing.datagrams``) to a running bridge and counts what
comes back. Most datagrams come from sockets bound to the ports the bridge sends to (its peers stay there); a few
from a stranger's socket, which, as with PX4's UDP link, must be heard but never answered: the link keeps its
first partner (``sitl_bridge.link.UdpLink.peer_set``), and what reaches the stranger is counted.

Four phases (``PHASES``), each on a fresh bridge: ``ground`` (the vehicle on the ground: ``check_bridge``),
``hover`` (armed and hovering at 5 m when the fuzz starts; it may end crashed, landed or disarmed in
the air, so arming is only required to be answered), ``mission`` (``PatrolFlyer`` flies an offboard
mission through the fuzz, over the fuzz's own offboard socket, and takes the vehicle back whenever the
fuzz's valid commands take it; afterwards a fresh client lands it if it is still up and flies it,
``fly_after``), and ``signed`` (the mission on links signed with a key the fuzz does not
have). During the fuzz the process's resident memory is sampled.

``run`` fuzzes one phase on a fresh bridge (the flights around the fuzz: ``sitl_bridge.testing.flyer``;
the checks after it: ``sitl_bridge.testing.checks``) and returns its figures.

The bench's CLI is ``bench/bridge_fuzz.py`` (a long fuzz, a million datagrams by default);
``tests/test_bridge_fuzz.py`` runs short ones.
"""

from __future__ import annotations

import dataclasses
import os
import socket
import threading
import time
from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass, field

from sitl_bridge.link import signing_key
from sitl_bridge.mavlink import common as M
from sitl_bridge.server import Bridge, BridgeConfig
from sitl_bridge.testing.ceiling import CeilingWatch
from sitl_bridge.testing.checks import check_bridge
from sitl_bridge.testing.datagrams import FUZZ_SYSID, KNOWN_COMMANDS, Datagram, Fuzzer
from sitl_bridge.testing.flyer import PatrolFlyer, patrol_square, take_off
from sitl_bridge.testing.gcs import CHECK_SYSID


@dataclass
class FuzzReport:
    sent: int = 0
    kinds: Counter = field(default_factory=Counter)
    wall_s: float = 0.0
    replies: Counter = field(default_factory=Counter)
    acks: Counter = field(default_factory=Counter)
    mission_acks: Counter = field(default_factory=Counter)
    exceptions: list = field(default_factory=list)
    acks_by_command: Counter = field(default_factory=Counter)
    """The fuzz's commands' COMMAND_ACKs by (command, MAV_RESULT)."""
    stranger_replies: Counter = field(default_factory=Counter)
    """What the bridge sent to the stranger's socket (by message type): nothing, as PX4 keeps its partner."""
    receive_drops: dict = field(default_factory=dict)
    """Datagrams the kernel dropped at each fuzz socket (its receive buffer full), by link."""


def udp_drops(sock: socket.socket) -> int | None:
    """Datagrams the kernel dropped at ``sock`` for want of buffer (Linux /proc/net/udp), None elsewhere."""
    port = sock.getsockname()[1]
    try:
        with open("/proc/net/udp") as f:
            for line in f.readlines()[1:]:
                cols = line.split()
                if int(cols[1].split(":")[1], 16) == port:
                    return int(cols[12])
    except (OSError, ValueError, IndexError):
        return None
    return None


class FuzzLinks:
    """The fuzz's sockets on a running bridge: one bound to each port the bridge sends to (``socks``: link name
    to the socket and the bridge's address there), and a stranger's on a free port; each with a parser for
    what comes back."""

    def __init__(self, cfg: BridgeConfig):
        host = cfg.host
        self.socks = {}
        for name, port, bind in (("offboard", cfg.offboard_port, cfg.offboard_bind_port),
                                 ("gcs", cfg.gcs_port, cfg.gcs_bind_port)):
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 8 << 20)  # replies pile up between drains
            s.bind((host, port))
            s.setblocking(False)
            self.socks[name] = (s, (host, bind))
        self.stranger = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.stranger.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 8 << 20)
        self.stranger.bind((host, 0))
        self.stranger.setblocking(False)
        self.stranger_parser = M.MAVLink(None, srcSystem=CHECK_SYSID, srcComponent=1)
        self.stranger_parser.robust_parsing = True
        self.parsers = {name: M.MAVLink(None, srcSystem=CHECK_SYSID, srcComponent=1) for name in self.socks}
        for parser in self.parsers.values():
            parser.robust_parsing = True
        self.restore = Fuzzer(seed=12345)
        """Encodes the valid frames that end the fuzz."""

    def send(self, d: Datagram) -> None:
        """One datagram on its link, from the link's socket or the stranger's."""
        sock, addr = self.socks[d.port]
        try:
            (self.stranger if d.stranger else sock).sendto(d.data, addr)
        except OSError:
            pass

    def hello(self) -> None:
        """A valid frame on each link from its usual socket before anything else, as a ground station connects
        first: the link's partner is there, wherever the fuzz's first stranger comes from."""
        for sock, addr in self.socks.values():
            sock.sendto(self.valid_heartbeat(), addr)
        time.sleep(0.05)

    def valid_heartbeat(self) -> bytes:
        """A valid GCS HEARTBEAT frame."""
        return self.restore.pack(self.restore.mav2.heartbeat_encode(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0))

    def fly(self, flyer: PatrolFlyer | None) -> None:
        """What ``flyer`` (if any) sends now, on the offboard socket."""
        if flyer is not None:
            off_sock, off_addr = self.socks["offboard"]
            flyer.act(lambda msg: off_sock.sendto(msg.pack(flyer.mav), off_addr))

    def drain(self, report: FuzzReport, flyer: PatrolFlyer | None) -> None:
        """The replies waiting on every socket, counted in ``report`` (the offboard link's heard by ``flyer``)."""
        _drain(self.socks, self.parsers, report, flyer)
        _drain({"stranger": (self.stranger, None)}, {"stranger": self.stranger_parser}, report, stranger=True)

    def finish(self, report: FuzzReport, flyer: PatrolFlyer | None) -> None:
        """The last replies and the datagrams the kernel dropped at each socket, into ``report``. (The links' partners
        are the usual sockets since ``hello``: no frame is needed to win them back.)"""
        time.sleep(0.2)
        self.drain(report, flyer)
        report.receive_drops = {name: udp_drops(s) for name, (s, _) in self.socks.items()}
        report.receive_drops["stranger"] = udp_drops(self.stranger)

    def close(self) -> None:
        for s, _ in self.socks.values():
            s.close()
        self.stranger.close()


def fuzz_bridge(bridge: Bridge, datagrams: Iterable[Datagram], rate_hz: float = 4000.0,
                flyer: PatrolFlyer | None = None, every: int = 0, on_progress=None, watch=None) -> FuzzReport:
    """Send ``datagrams`` to the running ``bridge`` at about ``rate_hz``, from the ports it sends to;
    ``flyer``'s messages go out on the offboard socket between them, and it hears that socket's replies.
    ``on_progress(sent)`` is called every ``every`` datagrams (0: never); ``watch()`` every 32 (a
    ``CeilingWatch``'s sample)."""
    links = FuzzLinks(bridge.config)
    links.hello()
    report = FuzzReport()
    t0 = time.perf_counter()
    try:
        for k, d in enumerate(datagrams):
            links.send(d)
            report.sent += 1
            report.kinds[d.kind] += 1
            if k % 32 == 31:
                links.drain(report, flyer)
                links.fly(flyer)
                if watch is not None:
                    watch()
                ahead = (k + 1) / rate_hz - (time.perf_counter() - t0)
                if ahead > 0:
                    time.sleep(ahead)
            if every and report.sent % every == 0 and on_progress is not None:
                on_progress(report.sent)
        links.finish(report, flyer)
    finally:
        links.close()
    report.wall_s = time.perf_counter() - t0
    return report


def _drain(socks, parsers, report: FuzzReport, flyer: PatrolFlyer | None = None, stranger: bool = False) -> None:
    for name, (sock, _) in socks.items():
        while True:
            try:
                data = sock.recv(65535)
            except (BlockingIOError, InterruptedError, OSError):
                break
            try:
                msgs = parsers[name].parse_buffer(data) or []
            except Exception:
                continue
            for m in msgs:
                t = m.get_type()
                if stranger:
                    report.stranger_replies[t] += 1
                    continue
                report.replies[t] += 1
                if t == "COMMAND_ACK":
                    report.acks[m.result] += 1
                    if m.target_system == FUZZ_SYSID:  # the fuzz's own commands, not the mission client's
                        report.acks_by_command[(m.command, m.result)] += 1
                elif t == "MISSION_ACK":
                    report.mission_acks[m.type] += 1
                if flyer is not None and name == "offboard":
                    flyer.observe(m)


class ThreadErrors:
    """Collects exceptions escaping any thread (the bridge's) while active."""

    def __init__(self):
        self.errors: list[str] = []

    def __enter__(self):
        self._old = threading.excepthook

        def hook(args):
            import traceback
            self.errors.append("".join(traceback.format_exception(args.exc_type, args.exc_value, args.exc_traceback)))
            self._old(args)

        threading.excepthook = hook
        return self

    def __exit__(self, *exc):
        threading.excepthook = self._old


def _by_command(counts: Counter) -> dict:
    """{command name: {MAV_RESULT name: count}} from (command, result) counts; the random ids the fuzz sends
    beside ``KNOWN_COMMANDS`` go together under "other ids"."""
    out: dict = {}
    for (cmd, result), n in sorted(counts.items()):
        name = M.enums["MAV_CMD"][cmd].name if cmd in KNOWN_COMMANDS else "other ids"
        res = M.enums["MAV_RESULT"][result].name if result in M.enums["MAV_RESULT"] else str(result)
        res = res.removeprefix("MAV_RESULT_")
        out.setdefault(name, {})[res] = out.get(name, {}).get(res, 0) + n
    return out


PHASES = ("ground", "hover", "mission", "signed")
"""What the fuzz hits: a vehicle on the ground; one hovering at 5 m; one flying an offboard mission
(``PatrolFlyer``) whose client shares the offboard link with the fuzz; the same on links signed with a
key (MAVLink 2 signing) that the mission's client and the checker hold and the fuzz does not."""
SIGNED_PHASE_KEY = "00" * 31 + "01"
"""The ``signed`` phase's key, as ``BridgeConfig.signing_key`` takes it (64 hex digits; a test key)."""


def rss_mb() -> float:
    """This process's resident memory now, MB (Linux /proc; 0.0 elsewhere)."""
    try:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 1e6
    except (OSError, ValueError, IndexError):
        return 0.0


def peak_rss_mb() -> float:
    """This process's peak resident memory so far, MB (ru_maxrss counts KiB on Linux)."""
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024 / 1e6


def run(config: BridgeConfig, n: int, seed: int, rate_hz: float, heartbeats: int = 5, phase: str = "ground",
        samples: int = 20, progress=None) -> dict:
    """Fuzz a fresh bridge with ``config`` (``n`` datagrams of ``seed``, generated as they are sent), check it.
    Returns the figures (raises on a failure of the bridge's start, not of a check: ``check_error``).

    ``phase`` (``PHASES``): ``hover`` arms and takes off first; ``mission`` flies ``PatrolFlyer`` through
    the fuzz. ``samples`` times during the fuzz, the process's resident memory is recorded (``rss_mb``:
    datagrams sent, vehicle s, MB) and passed to ``progress(sent, n, vehicle_s, rss_mb)`` if given."""
    if phase not in PHASES:
        raise ValueError(f"phase must be one of {PHASES}, got {phase!r}")
    key = signing_key(SIGNED_PHASE_KEY) if phase == "signed" else None
    if key is not None:
        config = dataclasses.replace(config, signing_key=SIGNED_PHASE_KEY)
    with ThreadErrors() as te, Bridge(config) as bridge:
        if phase == "hover":
            take_off(bridge)
        flyer = None
        if phase in ("mission", "signed"):
            flyer = PatrolFlyer(bridge.mission.home.alt_m, *patrol_square(bridge.mission.geofence), key=key)
        sim0 = bridge.now_us
        memory = [[0, 0.0, round(rss_mb(), 1)]]

        def sample(sent: int) -> None:
            memory.append([sent, round((bridge.now_us - sim0) / 1e6, 1), round(rss_mb(), 1)])
            if progress is not None:
                progress(sent, n, *memory[-1][1:])

        ceiling = CeilingWatch(bridge.autopilots[0])
        report = fuzz_bridge(bridge, Fuzzer(seed).stream(n), rate_hz, flyer, every=max(n // max(samples, 1), 1),
                             on_progress=sample, watch=ceiling.sample)
        stats = bridge.stats()
        watched = ceiling.figures()
        sim_s = (bridge.now_us - sim0) / 1e6
        ap = bridge.autopilots[0]
        alive_after_fuzz = bridge.is_alive()
        checks, check_error = checks_after_fuzz(bridge, alive_after_fuzz, heartbeats, phase, key)
        figures = {
            **fuzz_figures(phase, report, stats, sim_s),
            "commands_received": ap.commands_received, "setpoints_received": ap.setpoints_received,
            "setpoints_rejected": ap.setpoints_rejected, "alive_after_fuzz": alive_after_fuzz,
            "crashes": len(te.errors) + (not alive_after_fuzz),
            "thread_exceptions": te.errors, "check_error": check_error,
            "rss_mb": memory, "peak_rss_mb": round(max(peak_rss_mb(), *(m[2] for m in memory)), 1),
            "ceiling": watched, **checks,
        }
        if flyer is not None:
            figures["mission_during_fuzz"] = flyer.figures()
    return figures


def checks_after_fuzz(bridge: Bridge, alive: bool, heartbeats: int, phase: str, key: bytes | None
                      ) -> tuple[dict, str | None]:
    """``check_bridge`` after a fuzz of ``phase`` (the ``signed`` one checked as ``mission``), if the bridge is
    ``alive``: its figures (those measured before a failed check) and the failure's message (None if none)."""
    checks: dict = {}
    check_error = None
    try:
        if alive:
            check_bridge(bridge, heartbeats, "mission" if phase == "signed" else phase, out=checks, key=key)
    except AssertionError as e:
        check_error = str(e)
    return checks, check_error


def fuzz_figures(phase: str, report: FuzzReport, stats: dict, sim_s: float) -> dict:
    """The figures of the fuzz of one phase: what was sent (``report``) and what the bridge made of it
    (``stats``, ``Bridge.stats()`` after the fuzz; ``sim_s`` of vehicle time it ran meanwhile)."""
    return {
        "phase": phase, "datagrams": report.sent, "send_wall_s": round(report.wall_s, 2),
        "send_rate_hz": round(report.sent / report.wall_s, 1), "fuzz_sim_s": round(sim_s, 2),
        "kinds": dict(report.kinds),
        "bridge_datagrams": {k: v["datagrams"] for k, v in stats["links"][0].items()},
        "bridge_messages": {k: v["messages"] for k, v in stats["links"][0].items()},
        "bridge_bad_frames": {k: v["bad_frames"] for k, v in stats["links"][0].items()},
        "overruns": stats["overruns"], "loop": stats["loop"], "replies": dict(report.replies.most_common(12)),
        "replies_to_stranger": dict(report.stranger_replies.most_common()),
        "receive_drops": report.receive_drops,
        "bridge_send_errors": {k: v["send_errors"] for k, v in stats["links"][0].items()},
        "command_acks": {int(k): v for k, v in sorted(report.acks.items())},
        "command_acks_by_command": _by_command(report.acks_by_command),
        "mission_acks": {int(k): v for k, v in sorted(report.mission_acks.items())},
    }
