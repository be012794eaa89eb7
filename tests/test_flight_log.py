"""The vehicle's flight logs (sitl_bridge.flight_log): ULog files as PX4's logger writes them, read by pyulog, served
over MAVLink's log protocol (sitl_bridge.log_protocol) to pymavlink and MAVSDK, and readable after a SIGKILL."""

from __future__ import annotations

import json
import math
import signal
import time
from pathlib import Path

import numpy as np
import pytest
from pyulog import ULog

from sitl_bridge import Bridge
from sitl_bridge.flight_log import log_files
from sitl_bridge.log_protocol import CHUNK_BYTES, TO_THE_END
from sitl_bridge.mavlink import common as M
from sitl_bridge.ports import loopback_config
from sitl_bridge.testing.gcs import command, connect, drain, wait_for
from sitl_bridge.testing.mavsdk_gcs import connect as mavsdk_connect
from sitl_bridge.testing.mavsdk_gcs import wait_until
from sitl_bridge.testing.process import ServeProcess, serve_ports
from sitl_bridge.ulog_topics import TOPICS

LOGGED = {t.name for t in TOPICS}


def fly_d1_logged(tmp_path: Path):
    """D1 flown by ``agent.fly``'s code against the embedded bridge (lockstep), recorded in ``tmp_path/record``:
    (the flight's result, its record folder, the vehicle's log the record names)."""
    from agent.flight.delivery import fly
    result = fly("missions/D1.yaml", model="models/generalist/last.onnx", out=tmp_path / "record", seed=0,
                 log=lambda text: None, plot=False)
    return result, tmp_path / "record", Path(result.vehicle_log["copy"])


def test_a_delivery_leaves_a_ulog_from_arming_to_disarming_that_agrees_with_the_flights_tlog(tmp_path, repo_root):
    """pyulog reads the flight's log: PX4's information and parameters, the logged topics, the vehicle's
    STATUSTEXTs; it starts at arming and ends at the disarm after landing; and its vehicle_local_position agrees
    with the LOCAL_POSITION_NED the agent recorded in its .tlog at the same vehicle times (within 0.1 m)."""
    from pymavlink import mavutil
    result, record, path = fly_d1_logged(tmp_path)
    assert result.outcome == "success"
    assert path.relative_to(record / "vehicle").parts[0] == "log" and path.suffix == ".ulg"
    assert log_files(record / "vehicle") == [path]
    entry = json.loads((record / "result.json").read_text())["vehicle_log"]  # as the log list named it
    assert (entry["id"], entry["size_bytes"], entry["copy"]) == (0, path.stat().st_size, str(path))
    log = ULog(str(path))
    assert not log.file_corruption
    assert log.msg_info_dict["sys_name"] == "PX4" and log.msg_info_dict["ver_data_format"] == 1
    assert log.initial_parameters["PD_GRIPPER_EN"] == 1 and log.initial_parameters["SDLOG_MODE"] == 0
    from sim.mission_loader import resolve_mission
    cruise_alt_m = resolve_mission("missions/D1.yaml").cruise_alt_m  # the bridge's MIS_TAKEOFF_ALT
    assert log.initial_parameters["MIS_TAKEOFF_ALT"] == pytest.approx(cruise_alt_m)
    assert {d.name for d in log.data_list} == LOGGED
    texts = [m.message for m in log.logged_messages]
    assert texts[0] == "Armed by external command" and any("Disarmed" in t for t in texts), texts
    status = log.get_dataset("vehicle_status").data
    assert status["arming_state"][0] == 2 and status["arming_state"][-1] == 1  # armed at the start, not at the end
    assert 14 in status["nav_state"] and 18 in status["nav_state"]  # offboard, then land
    ulog_pos = log.get_dataset("vehicle_local_position").data
    by_ms = {int(t) // 1000: (x, y, z) for t, x, y, z in zip(ulog_pos["timestamp"], ulog_pos["x"], ulog_pos["y"],
                                                             ulog_pos["z"]) if int(t) % 1000 == 0}
    tlog = mavutil.mavlink_connection(str(record / "flight.tlog"))
    matched = []
    while (msg := tlog.recv_match(type="LOCAL_POSITION_NED")) is not None:
        if msg.time_boot_ms in by_ms:
            matched.append(np.subtract(by_ms[msg.time_boot_ms], (msg.x, msg.y, msg.z)))
    assert len(matched) > 200, len(matched)
    assert np.abs(matched).max() < 0.1
    commands = log.get_dataset("vehicle_command").data["command"]
    assert M.MAV_CMD_COMPONENT_ARM_DISARM in commands and M.MAV_CMD_DO_SET_MODE in commands
    assert len(log.get_dataset("vehicle_command_ack").data["command"]) == len(commands)


def arm_and_disarm(conn, bridge, times: int) -> None:
    """Arm and disarm ``times`` times, each state held for a few of the bridge's ticks (the logger looks at each
    tick, as PX4's at each of its cycles)."""
    for arm in [1, 0] * times:
        assert command(conn, M.MAV_CMD_COMPONENT_ARM_DISARM, arm) == M.MAV_RESULT_ACCEPTED
        ticks = bridge.ticks
        wait_until(lambda t=ticks: bridge.ticks > t + 2, 10.0, "three ticks")


def test_sdlog_mode_decides_when_logs_start_and_end(tmp_path):
    """SDLOG_MODE 0: a log per arming, ended by the disarm; 1: one from boot to the first disarm, then one per
    arming; 2: one from boot to the bridge's stop; 4: one from the first arming to the stop; -1: none."""
    runs = {}
    for mode in (0, 1, 2, 4, -1):
        cfg = loopback_config(speed=20.0, noise=False, log_dir=str(tmp_path / str(mode)),
                              params={"SDLOG_MODE": mode})
        with Bridge(cfg) as bridge:
            conn = connect(cfg.offboard_port)
            logger = bridge.autopilots[0].flight_log
            arm_and_disarm(conn, bridge, 2)
            while_running = logger.path
        runs[mode] = (log_files(tmp_path / str(mode)), while_running, logger.closed)
    files, open_then, closed = runs[0]
    assert len(files) == 2 and open_then is None and closed == files
    for path in files:
        status = ULog(str(path), ["vehicle_status"]).get_dataset("vehicle_status").data
        assert status["arming_state"][0] == 2
    files, open_then, closed = runs[1]
    assert len(files) == 2 and open_then is None and closed == files
    assert ULog(str(files[0])).start_timestamp < 100_000 < ULog(str(files[1])).start_timestamp  # boot, then arming
    for mode in (2, 4):
        files, open_then, closed = runs[mode]
        assert len(files) == 1 and open_then == files[0] and closed == files
        status = ULog(str(files[0]), ["vehicle_status"]).get_dataset("vehicle_status").data
        assert (status["arming_state"][0] == 2) == (mode == 4)  # 2 from boot (disarmed), 4 from the arming
        assert list(status["arming_state"]).count(2) > 0 and status["arming_state"][-1] == 1
    assert ULog(str(runs[2][0][0])).start_timestamp < 100_000  # from boot
    assert runs[-1][0] == []


def test_a_log_folder_that_cannot_be_written_stops_logging_not_the_vehicle(tmp_path):
    """--log-dir on a path that is a file: the first log cannot be made; the vehicle says so (STATUSTEXT, as PX4's
    logger when its card fails) and arms, flies and answers on."""
    (tmp_path / "not_a_folder").write_text("")
    cfg = loopback_config(speed=20.0, noise=False, log_dir=str(tmp_path / "not_a_folder"))
    texts: list[str] = []
    with Bridge(cfg, log=texts.append) as bridge:
        conn = connect(cfg.offboard_port)
        arm_and_disarm(conn, bridge, 2)
        logger = bridge.autopilots[0].flight_log
        assert logger.failed is not None and "not_a_folder" in logger.failed
        assert bridge.is_alive() and command(conn, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
    assert sum("Logging stopped" in t for t in texts) == 1, texts  # said once; no log tried again


def _entries(conn, start=0, end=0xFFFF):
    drain(conn)
    conn.mav.log_request_list_send(1, 1, start, end)
    first = wait_for(conn, "LOG_ENTRY")
    entries = [first]
    while len(entries) < max(first.last_log_num - start + 1, 1) and first.num_logs:
        entries.append(wait_for(conn, "LOG_ENTRY"))
    return entries


def _data(conn, log_id, ofs, count, timeout_s=10.0):
    """The LOG_DATA answering one request, until the stream's last (a short one, or the bytes asked for)."""
    drain(conn)
    conn.mav.log_request_data_send(1, 1, log_id, ofs, count)
    chunks = []
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        msg = conn.recv_match(type="LOG_DATA", blocking=True, timeout=0.5)
        if msg is None:
            continue
        chunks.append(msg)
        if msg.count < CHUNK_BYTES or sum(c.count for c in chunks) >= count:
            return chunks
    return chunks


def test_the_log_protocol_lists_reads_in_chunks_ends_and_erases_as_px4_does(tmp_path):
    """Over pymavlink: two logs listed from id 0 (oldest first, sizes of the files); a read of a whole log in
    90-byte chunks, the last shorter, the bytes those of the file; a gap read again by offset; a read past the end
    answered with one empty chunk; an unknown id not answered; LOG_REQUEST_END stops a read; LOG_ERASE empties
    the list."""
    cfg = loopback_config(speed=20.0, noise=False, log_dir=str(tmp_path))
    with Bridge(cfg) as bridge:
        conn = connect(cfg.gcs_port)
        arm_and_disarm(conn, bridge, 2)
        assert bridge.autopilots[0].flight_log.path is None  # both ended
        files = log_files(tmp_path)
        entries = _entries(conn)
        assert [(e.id, e.num_logs, e.last_log_num, e.size) for e in entries] == [
            (i, 2, 1, f.stat().st_size) for i, f in enumerate(files)]
        assert [e.id for e in _entries(conn, 1, 5)] == [1]
        data = files[0].read_bytes()
        chunks = _data(conn, 0, 0, TO_THE_END)
        assert [c.ofs for c in chunks] == list(range(0, len(data), CHUNK_BYTES))
        assert b"".join(bytes(c.data[:c.count]) for c in chunks) == data
        assert chunks[-1].count == (len(data) % CHUNK_BYTES or CHUNK_BYTES)
        gap = _data(conn, 0, 900, 200)
        assert [(c.ofs, c.count) for c in gap] == [(900, 90), (990, 90), (1080, 20)]
        assert bytes(gap[1].data[:90]) == data[990:1080]
        (past,) = _data(conn, 0, len(data) + 5, 100)
        assert (past.ofs, past.count) == (len(data) + 5, 0)
        assert _data(conn, 7, 0, 100, timeout_s=1.0) == []
        (none,) = _data(conn, 0, 180, 0)  # a count of 0: one empty chunk
        assert (none.ofs, none.count) == (180, 0)
        assert _data(conn, 0xFFFF, 0xFFFFFFFF, 0xFFFFFFFF, timeout_s=1.0) == []
        drain(conn)
        conn.mav.log_request_list_send(1, 1, 1, 0)  # start past end: nothing (as PX4 v1.15; v1.14 looped)
        assert conn.recv_match(type="LOG_ENTRY", blocking=True, timeout=1.0) is None
        conn.mav.log_request_data_send(1, 1, 1, 0, TO_THE_END)
        conn.mav.log_request_end_send(1, 1)
        time.sleep(0.5)
        drain(conn)
        assert conn.recv_match(type="LOG_DATA", blocking=True, timeout=0.5) is None
        conn.mav.log_erase_send(1, 1)
        time.sleep(0.3)
        (empty,) = _entries(conn)
        assert (empty.id, empty.num_logs, empty.size) == (0, 0, 0) and log_files(tmp_path) == []


def test_mavsdk_lists_downloads_and_erases_the_logs(tmp_path):
    """MAVSDK's LogFiles (the 4.x binding): the log being written from boot (SDLOG_MODE 2) listed with its size,
    downloaded (the file's bytes up to that size, which pyulog reads), then erased (no log files)."""
    from mavsdk.plugins.log_files import LogFiles, LogFilesError, LogFilesResult
    cfg = loopback_config(speed=8.0, noise=False, log_dir=str(tmp_path / "vehicle"), params={"SDLOG_MODE": 2})
    with Bridge(cfg):
        with mavsdk_connect(cfg.gcs_port) as system:
            logs = LogFiles(system)
            (entry,) = logs.get_entries()
            assert entry.id == 0 and entry.size_bytes > 10_000 and entry.date.endswith("Z")
            results = []
            copy = tmp_path / "copy.ulg"
            logs.download_log_file_async(entry, str(copy), lambda r, p, _ud: results.append(r))
            wait_until(lambda: results and results[-1] != LogFilesResult.NEXT, 60.0, "the download")
            assert results[-1] == LogFilesResult.SUCCESS, results[-1]
            (on_vehicle,) = log_files(tmp_path / "vehicle")
            assert copy.read_bytes() == on_vehicle.read_bytes()[:entry.size_bytes]
            assert "vehicle_local_position" in {d.name for d in ULog(str(copy)).data_list}
            logs.erase_all_log_files()
            with pytest.raises(LogFilesError) as err:
                logs.get_entries()
            assert err.value.result == LogFilesResult.NO_LOGFILES


def test_a_log_cut_by_sigkill_of_the_bridge_still_reads(tmp_path):
    off, gcs, cam = serve_ports()
    with ServeProcess("--speed", "4", "--no-noise", "--offboard-port", str(off), "--gcs-port", str(gcs),
                      "--camera-port", str(cam), "--log-dir", str(tmp_path), "--param", "SDLOG_MODE=2") as serve:
        assert serve.ready.wait(60.0), serve.output()
        time.sleep(3.0)
        serve.proc.send_signal(signal.SIGKILL)
        serve.proc.wait(10.0)
    (path,) = log_files(tmp_path)
    log = ULog(str(path))
    assert not log.file_corruption
    t = log.get_dataset("vehicle_local_position").data["timestamp"]
    assert len(t) > 20 and np.all(np.diff(t) > 0)
    assert math.isclose(log.initial_parameters["SDLOG_MODE"], 2)


def test_mavsdk_gripper_example_sequence_is_answered_as_px4s_payload_deliverer_answers_it():
    """MAVSDK's gripper example -- grab, 1 s, release -- with MAVSDK's own Gripper plugin (the 4.x binding), against
    a vehicle with a gripper: the grab of a closed gripper ACCEPTED (SUCCESS), the release IN_PROGRESS and, after
    PD_GRIPPER_TO, ACCEPTED, the parcel released -- PX4's payload deliverer's answers. MAVSDK's plugin maps
    IN_PROGRESS to UNKNOWN and its blocking ``release`` returns at the first answer (``gripper_impl.cpp``: no
    IN_PROGRESS filter, unlike its Action plugin; the final answer then reaches a promise already gone, which
    crashed the process here), so the release is asked for with ``release_async``, whose callback hears both."""
    from mavsdk.plugins.gripper import Gripper, GripperResult
    cfg = loopback_config(speed=4.0, noise=False, params={"PD_GRIPPER_EN": 1})
    with Bridge(cfg) as bridge:
        with mavsdk_connect(cfg.gcs_port) as system:
            gripper = Gripper(system)
            gripper.grab(1)  # raises GripperError on anything but SUCCESS
            time.sleep(1.0)
            answers = []
            gripper.release_async(1, lambda result, _ud: answers.append(result))
            wait_until(lambda: len(answers) >= 2, 10.0, "the release's answers")
            assert answers == [GripperResult.UNKNOWN, GripperResult.SUCCESS]  # IN_PROGRESS, then ACCEPTED
            (drop,) = bridge.autopilots[0].gripper.drops
            assert drop.on_ground
