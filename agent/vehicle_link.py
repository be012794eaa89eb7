"""The agent's side of MAVLink: a companion-computer client of a PX4 autopilot (ours or a real one).

A thin layer over pymavlink: connect and wait for the autopilot, keep the latest telemetry, send
commands and wait for their COMMAND_ACK (a refusal raises ``CommandRefused`` naming the command and
the autopilot's result), run the mission protocol for the geo-fence, and stream offboard setpoints.
Every message in and out is written to a .tlog when asked.
"""

from __future__ import annotations

import math
import select
import socket
import struct
import time
from dataclasses import dataclass, field

from sitl_bridge.camera_stream import DepthFrame, FrameAssembler
from sitl_bridge.fence import FenceItem
from sitl_bridge.mavlink import STATUSTEXT_CHUNK, mavutil
from sitl_bridge.mavlink import common as M  # pymavlink with MAVLink 2 switched on (mission types, extensions)
from sitl_bridge.px4 import decode_custom_mode, mode_name

COMPANION_SYSID = 1
COMPANION_COMPID = M.MAV_COMP_ID_ONBOARD_COMPUTER
ARMABLE_HEALTH = ((M.MAV_SYS_STATUS_SENSOR_GPS, "GPS"), (M.MAV_SYS_STATUS_PREARM_CHECK, "pre-arm check"))
"""The SYS_STATUS health bits a vehicle needs to be armable (``wait_health``), and their names."""


class LinkError(RuntimeError):
    """The autopilot did not answer, or answered in a way the flight cannot continue from."""


class CommandRefused(LinkError):
    def __init__(self, command: str, result: int):
        name = M.enums["MAV_RESULT"][result].name if result in M.enums["MAV_RESULT"] else str(result)
        super().__init__(f"{command} refused by the autopilot: {name}")
        self.command, self.result = command, result


def command_name(cmd: int) -> str:
    entry = M.enums["MAV_CMD"].get(cmd)
    return entry.name if entry else f"command {cmd}"


@dataclass
class Telemetry:
    """The latest of each message the flight uses, and when (wall clock) anything last arrived."""

    heartbeat: object | None = None
    local: object | None = None
    attitude: object | None = None
    sys_status: object | None = None
    ext_state: object | None = None
    origin: object | None = None
    home: object | None = None
    last_rx_wall: float = 0.0
    statustexts: list[tuple[int, str]] = field(default_factory=list)

    @property
    def armed(self) -> bool:
        return bool(self.heartbeat and self.heartbeat.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)

    @property
    def mode(self) -> int:
        return self.heartbeat.custom_mode if self.heartbeat else 0


class VehicleLink:
    """One autopilot over a MAVLink URL (``udpin://0.0.0.0:14540``, ``udpout://host:port``, a serial port)."""

    def __init__(self, url: str, tlog: str | None = None, on_message=None, on_statustext=None):
        """``on_message(msg)`` sees every message of the autopilot; ``on_statustext(severity, text)`` each
        STATUSTEXT whole (MAVLink 2 sends a long one in chunks)."""
        self.url = url
        self.conn = mavutil.mavlink_connection(_pymavlink_url(url), source_system=COMPANION_SYSID,
                                               source_component=COMPANION_COMPID, dialect="common",
                                               autoreconnect=True)
        self.mav = self.conn.mav
        self.telemetry = Telemetry()
        self.on_message = on_message
        self.on_statustext = on_statustext
        self._chunks: dict[int, list[str]] = {}
        self.target_system = 0
        self.target_component = M.MAV_COMP_ID_AUTOPILOT1
        self._acks: list = []
        self._mission: list = []
        self._log_entries: list = []
        self._params: dict = {}
        self.resends = 0
        """Commands and parameter reads sent again because their answer did not come in time."""
        self.camera: DepthCamera | None = None
        self.answer = None
        self.pending: list[DepthFrame] = []
        self._last_frame_us = -1
        self._tlog = open(tlog, "wb") if tlog else None
        self._tlog_epoch_us = int(time.time() * 1e6)
        self._vehicle_us = 0
        if self._tlog:
            self.mav.set_send_callback(self._log_out)

    # ------------------------------------------------------------------ plumbing
    def fileno(self) -> int:
        return self.conn.fd

    def _log(self, buf: bytes) -> None:
        """A .tlog record, stamped in vehicle time: the wall clock when the link opened plus the autopilot's
        ``time_boot_ms`` so far (so log tools read a flight at ``--speed max`` as long as it flew)."""
        self._tlog.write(struct.pack(">Q", self._tlog_epoch_us + self._vehicle_us) + bytes(buf))

    def _clock(self, msg) -> None:
        """Keep the autopilot's clock (the latest ``time_boot_ms`` it sent) for the .tlog stamps."""
        t_ms = getattr(msg, "time_boot_ms", None)
        if t_ms is not None and (not self.target_system or msg.get_srcSystem() == self.target_system):
            self._vehicle_us = max(self._vehicle_us, int(t_ms) * 1000)

    def _log_out(self, msg) -> None:
        self._log(msg.get_msgbuf())

    def close(self) -> None:
        if self.target_system:  # tell a lockstepped bridge not to wait for us any more
            self.mav.heartbeat_send(M.MAV_TYPE_ONBOARD_CONTROLLER, M.MAV_AUTOPILOT_INVALID, 0, 0, M.MAV_STATE_POWEROFF)
        if self._tlog:
            self._tlog.close()
            self._tlog = None
        self.conn.close()

    def pump(self) -> int:
        """Read everything waiting (non-blocking); returns the number of messages."""
        count = 0
        while True:
            msg = self.conn.recv_msg()
            if msg is None:
                return count
            if msg.get_type() == "BAD_DATA":
                continue
            count += 1
            if self._tlog:
                self._clock(msg)
                self._log(msg.get_msgbuf())
            self._on(msg)

    def _on(self, msg) -> None:
        t = msg.get_type()
        if self.target_system and msg.get_srcSystem() != self.target_system:
            return
        tel = self.telemetry
        tel.last_rx_wall = time.monotonic()
        if t == "HEARTBEAT":
            if msg.get_srcComponent() == self.target_component and msg.type != M.MAV_TYPE_GCS:
                tel.heartbeat = msg
        elif t == "LOCAL_POSITION_NED":
            tel.local = msg
        elif t == "ATTITUDE":
            tel.attitude = msg
        elif t == "SYS_STATUS":
            tel.sys_status = msg
        elif t == "EXTENDED_SYS_STATE":
            tel.ext_state = msg
        elif t == "GPS_GLOBAL_ORIGIN":
            tel.origin = msg
        elif t == "HOME_POSITION":
            tel.home = msg
        elif t == "STATUSTEXT":
            self._statustext(msg)
        elif t == "COMMAND_ACK":
            self._acks.append(msg)
        elif t.startswith("MISSION_"):
            self._mission.append(msg)
        elif t == "PARAM_VALUE":
            self._params[msg.param_id] = msg
        elif t == "LOG_ENTRY":
            self._log_entries.append(msg)
        if self.on_message:
            self.on_message(msg)

    def _statustext(self, msg) -> None:
        """A STATUSTEXT, or a chunk of one (``id`` > 0): a text is complete at a chunk shorter than the field."""
        text_id = getattr(msg, "id", 0)
        if text_id:
            parts = self._chunks.setdefault(text_id, [])
            if msg.chunk_seq != len(parts):  # a chunk lost or out of order: start again from this one
                parts.clear()
            parts.append(msg.text)
            if len(msg.text.encode()) >= STATUSTEXT_CHUNK:
                return
            text = "".join(self._chunks.pop(text_id))
        else:
            text = msg.text
        self.telemetry.statustexts.append((msg.severity, text))
        if self.on_statustext:
            self.on_statustext(msg.severity, text)

    def attach_camera(self, camera: DepthCamera, answer) -> None:
        """Read ``camera`` in every ``wait``; ``answer(frames)`` is called with the frames read by the
        previous ``wait`` when the next one starts -- after the caller has acted on them."""
        self.camera, self.answer = camera, answer

    def wait(self, timeout_s: float) -> None:
        """Answer the frames of the last wait, block until something is readable or the timeout passes,
        then read the camera's frames (into ``pending``) and, after them, the telemetry.

        With the bridge in lockstep the clock holds at a frame until it is answered, so whatever the
        caller decides between two waits is decided on exactly the telemetry up to that frame.
        """
        if self.camera is None:
            try:
                select.select([self.conn.fd], [], [], max(timeout_s, 0.0))
            except (OSError, ValueError):
                pass
            self.pump()
            return
        if self.pending and self.target_system:  # frames are answered once the autopilot is known
            self.answer(self.pending)
            self.pending = []
        end = time.monotonic() + max(timeout_s, 0.0)
        while True:  # return at a frame (or the timeout): decisions are made at frames only
            try:
                select.select([self.conn.fd, self.camera.fileno()], [], [], max(end - time.monotonic(), 0.0))
            except (OSError, ValueError):
                pass
            if not self.camera.after_telemetry:
                self._take_frames()  # first: a streamed frame's telemetry was sent before it
            self.pump()
            if self.camera.after_telemetry:
                self._take_frames()  # a frame rendered from that telemetry
            if self.pending or time.monotonic() >= end:
                return

    def _take_frames(self) -> None:
        for frame in self.camera.frames():
            if frame.time_boot_us > self._last_frame_us:
                self.pending.append(frame)  # repeats of a frame already seen (the bridge's boot) are not new
                self._last_frame_us = frame.time_boot_us

    def until(self, cond, timeout_s: float, what: str):
        end = time.monotonic() + timeout_s
        while True:
            got = cond()
            if got:
                return got
            left = end - time.monotonic()
            if left <= 0:
                self.pump()  # a process that stalled past the deadline may have the answer waiting unread:
                got = cond()  # timing out then would resend a command the autopilot has already obeyed
                if got:
                    return got
                raise LinkError(f"timed out after {timeout_s:g} s waiting for {what}")
            self.wait(left if self.camera is not None else min(left, 0.05))

    # ------------------------------------------------------------------ connection
    def wait_autopilot(self, timeout_s: float = 30.0) -> None:
        """Wait for an autopilot's heartbeat (sending ours, as a companion computer does)."""
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            self.mav.heartbeat_send(M.MAV_TYPE_ONBOARD_CONTROLLER, M.MAV_AUTOPILOT_INVALID, 0, 0, M.MAV_STATE_ACTIVE)
            self.wait(0.2)
            hb = self.telemetry.heartbeat
            at_frame = self.camera is None or self.pending  # act at a frame: repeatable against a lockstep bridge
            if hb is not None and hb.autopilot != M.MAV_AUTOPILOT_INVALID and at_frame:
                self.target_system = hb.get_srcSystem()
                return
        if self.telemetry.heartbeat is not None:
            raise LinkError(f"an autopilot answers on {self.url}, but no depth frame came on {self.camera.url} "
                            f"within {timeout_s:g} s")
        raise LinkError(f"no autopilot heartbeat on {self.url} within {timeout_s:g} s")

    def wait_health(self, timeout_s: float = 30.0) -> None:
        """GPS, position estimate and pre-arm checks healthy (SYS_STATUS), as MAVSDK's is_armable."""
        need = sum(bit for bit, _ in ARMABLE_HEALTH)  # distinct bits

        def healthy():
            s = self.telemetry.sys_status
            return s is not None and s.onboard_control_sensors_health & need == need and self.telemetry.local
        try:
            self.until(healthy, timeout_s, "a healthy, armable vehicle (SYS_STATUS)")
        except LinkError as e:
            raise LinkError(f"{e}: {self.why_unhealthy()}") from None

    def why_unhealthy(self) -> str:
        """What keeps the vehicle from being armable, as far as its telemetry says: the health bits, the autopilot's
        system state (EMERGENCY after a crash) and its last STATUSTEXT."""
        t, said = self.telemetry, []
        s = t.sys_status
        if s is None:
            said.append("no SYS_STATUS")
        else:
            health = s.onboard_control_sensors_health
            said += [f"{name} not healthy" for bit, name in ARMABLE_HEALTH if not health & bit]
        if t.local is None:
            said.append("no LOCAL_POSITION_NED")
        if t.heartbeat is not None:
            state = M.enums["MAV_STATE"].get(t.heartbeat.system_status)
            said.append(f"system status {state.name if state else t.heartbeat.system_status}, mode "
                        f"{mode_name(t.mode)}")
        if t.statustexts:
            said.append(f"its last text: {t.statustexts[-1][1]!r}")
        return "; ".join(said) or "nothing said"

    def heartbeat(self) -> None:
        self.mav.heartbeat_send(M.MAV_TYPE_ONBOARD_CONTROLLER, M.MAV_AUTOPILOT_INVALID, 0, 0, M.MAV_STATE_ACTIVE)

    # ------------------------------------------------------------------ commands
    def command(self, cmd: int, *params: float, timeout_s: float = 3.0, retries: int = 3,
                progress_timeout_s: float = 30.0) -> int:
        """COMMAND_LONG until acknowledged; returns MAV_RESULT_ACCEPTED or raises CommandRefused/LinkError. An
        IN_PROGRESS answer is waited through (up to ``progress_timeout_s`` for the final one, without sending
        again: MAVLink's command protocol), as PX4's payload deliverer answers DO_GRIPPER."""
        p = [float(v) for v in params] + [0.0] * (7 - len(params))

        def answer():
            return next((a for a in self._acks if a.command == cmd), None)
        for attempt in range(retries):
            self._acks = [a for a in self._acks if a.command != cmd]
            self.mav.command_long_send(self.target_system, self.target_component, cmd, attempt, *p)
            try:
                ack = self.until(answer, timeout_s, f"the COMMAND_ACK of {command_name(cmd)}")
            except LinkError:
                self.resends += 1
                continue
            while ack.result == M.MAV_RESULT_IN_PROGRESS:
                self._acks.remove(ack)
                ack = self.until(answer, progress_timeout_s, f"the final COMMAND_ACK of {command_name(cmd)} "
                                                             f"(IN_PROGRESS)")
            if ack.result != M.MAV_RESULT_ACCEPTED:
                raise CommandRefused(command_name(cmd), ack.result)
            return ack.result
        raise LinkError(f"no COMMAND_ACK for {command_name(cmd)} after {retries} tries")

    def request_message(self, msg_id: int, timeout_s: float = 3.0) -> None:
        self.command(M.MAV_CMD_REQUEST_MESSAGE, msg_id, timeout_s=timeout_s)

    def read_param(self, name: str, timeout_s: float = 2.0, retries: int = 3) -> float:
        """A REAL32 parameter's value (PARAM_REQUEST_READ by name, answered by PARAM_VALUE); LinkError if the
        autopilot does not answer, or answers with another type (``read_param_int``)."""
        msg = self._param_value(name, M.MAV_PARAM_TYPE_REAL32, timeout_s, retries)
        return float(msg.param_value)

    def read_param_int(self, name: str, timeout_s: float = 2.0, retries: int = 3) -> int:
        """An INT32 parameter's value, which PX4 sends bytewise (PARAM_VALUE's float holds the integer's four
        bytes); LinkError if the autopilot does not answer, or answers with another type."""
        msg = self._param_value(name, M.MAV_PARAM_TYPE_INT32, timeout_s, retries)
        return struct.unpack("<i", struct.pack("<f", msg.param_value))[0]

    def _param_value(self, name: str, param_type: int, timeout_s: float, retries: int):
        for _ in range(retries):
            self._params.pop(name, None)
            self.mav.param_request_read_send(self.target_system, self.target_component, name.encode(), -1)
            try:
                msg = self.until(lambda: self._params.get(name), timeout_s, f"the PARAM_VALUE of {name}")
            except LinkError:
                self.resends += 1
                continue
            if msg.param_type != param_type:
                raise LinkError(f"parameter {name}: expected type {param_type}, the autopilot says type "
                                f"{msg.param_type}")
            return msg
        raise LinkError(f"no PARAM_VALUE for {name} after {retries} tries")

    def set_mode(self, mode: int) -> None:
        main, sub = decode_custom_mode(mode)
        try:
            self.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub)
        except CommandRefused as e:
            raise CommandRefused(f"switch to {mode_name(mode)}", e.result) from None

    def arm(self) -> None:
        self.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)

    def takeoff(self, alt_amsl_m: float) -> None:
        self.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, alt_amsl_m)

    def land(self) -> None:
        self.command(M.MAV_CMD_NAV_LAND, 0, 0, 0, math.nan, math.nan, math.nan, math.nan)

    # ------------------------------------------------------------------ offboard
    def send_setpoint(self, type_mask: int, z_ned: float, vel_ned, yaw_rate_rps: float, time_boot_ms: int) -> None:
        """SET_POSITION_TARGET_LOCAL_NED in the local frame (``time_boot_ms`` stamps what it answers)."""
        self.mav.set_position_target_local_ned_send(
            int(time_boot_ms) & 0xFFFFFFFF, self.target_system, self.target_component, M.MAV_FRAME_LOCAL_NED,
            int(type_mask), 0.0, 0.0, float(z_ned), float(vel_ned[0]), float(vel_ned[1]), float(vel_ned[2]),
            0.0, 0.0, 0.0, 0.0, float(yaw_rate_rps))

    # ------------------------------------------------------------------ geo-fence (mission protocol)
    def _mission_reply(self, types: tuple[str, ...], timeout_s: float, what: str):
        def find():
            for i, m in enumerate(self._mission):
                if m.get_type() in types:
                    return self._mission.pop(i)
            return None
        return self.until(find, timeout_s, what)

    def latest_log(self, timeout_s: float = 3.0) -> dict | None:
        """The autopilot's newest flight log as its log list (LOG_REQUEST_LIST) names it: ``id``, ``size_bytes``
        and ``time_utc`` (seconds) of the entry with the latest time (PX4 lists in its directory's order); of
        those heard within ``timeout_s`` if the whole list is not; None if it lists none or does not answer."""
        self._log_entries.clear()
        try:
            self.mav.log_request_list_send(self.target_system, self.target_component, 0, 0xFFFF)
        except OSError:
            return None

        def listed():
            entries = self._log_entries
            return bool(entries) and (entries[0].num_logs == 0 or len({e.id for e in entries}) >= entries[0].num_logs)
        try:
            self.until(listed, timeout_s, "the log list")
        except (LinkError, OSError):
            pass
        entries = [e for e in self._log_entries if e.num_logs > 0]
        if not entries:
            return None
        newest = max(entries, key=lambda e: (e.time_utc, e.id))
        return {"id": int(newest.id), "size_bytes": int(newest.size), "time_utc": int(newest.time_utc)}

    def upload_fence(self, items: list[FenceItem], timeout_s: float = 5.0) -> None:
        self._mission.clear()
        self.mav.mission_count_send(self.target_system, self.target_component, len(items), M.MAV_MISSION_TYPE_FENCE)
        while True:
            msg = self._mission_reply(("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"), timeout_s,
                                      "the fence upload's next request")
            if msg.get_type() == "MISSION_ACK":
                if msg.type != M.MAV_MISSION_ACCEPTED:
                    name = M.enums["MAV_MISSION_RESULT"][msg.type].name
                    raise LinkError(f"fence upload refused by the autopilot: {name}")
                return
            it = items[msg.seq]
            self.mav.mission_item_int_send(self.target_system, self.target_component, msg.seq, it.frame, it.command,
                                           0, 1, it.param1, 0, 0, 0, it.x, it.y, it.z, M.MAV_MISSION_TYPE_FENCE)

    def download_fence(self, timeout_s: float = 5.0) -> list[FenceItem]:
        self._mission.clear()
        self.mav.mission_request_list_send(self.target_system, self.target_component, M.MAV_MISSION_TYPE_FENCE)
        count = self._mission_reply(("MISSION_COUNT",), timeout_s, "the fence's MISSION_COUNT").count
        items = []
        for seq in range(count):
            self.mav.mission_request_int_send(self.target_system, self.target_component, seq, M.MAV_MISSION_TYPE_FENCE)
            it = self._mission_reply(("MISSION_ITEM_INT",), timeout_s, f"fence item {seq}")
            items.append(FenceItem(it.command, it.frame, it.param1, it.x, it.y, it.z))
        self.mav.mission_ack_send(self.target_system, self.target_component, M.MAV_MISSION_ACCEPTED,
                                  M.MAV_MISSION_TYPE_FENCE)
        return items


class DepthCamera:
    """The depth stream's receiving end (a camera driver on the companion): ``udp://0.0.0.0:5600``."""

    after_telemetry = False
    """Its frames come on their own socket, after the telemetry they go with (``VehicleLink.wait``)."""
    collision_reason = "the camera stream reports a collision"

    def __init__(self, url: str):
        host, port = _host_port(url, default_host="0.0.0.0")
        self.url = url
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
        self.sock.bind((host, port))
        self.sock.setblocking(False)
        self.assembler = FrameAssembler()
        self.last_frame_wall = time.monotonic()

    def fileno(self) -> int:
        return self.sock.fileno()

    def align(self, offset_ned) -> None:
        """Nothing to do: the stream's frames are rendered where the vehicle really is."""

    def frames(self) -> list[DepthFrame]:
        """Every complete frame that is waiting, oldest first (non-blocking)."""
        out = []
        while True:
            try:
                data = self.sock.recv(65535)
            except (BlockingIOError, InterruptedError):
                break
            frame = self.assembler.feed(data)
            if frame is not None:
                out.append(frame)
                self.last_frame_wall = time.monotonic()
        return out

    def close(self) -> None:
        self.sock.close()


def _host_port(url: str, default_host: str) -> tuple[str, int]:
    rest = url.split("://", 1)[-1]
    host, _, port = rest.rpartition(":")
    if not port.isdigit():
        raise ValueError(f"expected a URL like udp://0.0.0.0:5600, got {url!r}")
    return host or default_host, int(port)


def _pymavlink_url(url: str) -> str:
    """MAVSDK-style URLs (``udpin://0.0.0.0:14540``, ``udpout://h:p``, ``serial:///dev/ttyACM0:57600``) for
    pymavlink."""
    for scheme, prefix in (("udpin://", "udpin:"), ("udpout://", "udpout:"), ("udp://", "udpin:"),
                           ("tcp://", "tcp:"), ("tcpin://", "tcpin:"), ("serial://", "")):
        if url.startswith(scheme):
            rest = url[len(scheme):]
            if scheme == "serial://":
                dev, _, baud = rest.rpartition(":")
                return f"{dev},{baud}" if baud.isdigit() else rest
            return prefix + rest
    return url
