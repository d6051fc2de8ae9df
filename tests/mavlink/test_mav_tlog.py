"""The .tlog writer, read back with pymavlink and with mavlogdump.py."""

from __future__ import annotations

import io
import json
import subprocess
import sys
from pathlib import Path

import pytest
from mav_helpers import VehicleEncoder
from pymavlink import mavutil

from gcs.edge.tlog import TlogWriter, encode_tlog_record
from gcs.mavlink.codec import MavlinkCodec

T0_S = 1_765_000_000.0  # a wall-clock epoch for mission time 0


def write_log(path: Path) -> list[bytes]:
    vehicle = VehicleEncoder(3)
    codec = MavlinkCodec()
    frames = [vehicle.heartbeat(custom_mode=4), vehicle.global_position(1000, 47.0, 8.0),
              vehicle.battery([4000, 4000, 4000])]
    with TlogWriter(path, time_offset_s=T0_S) as log:
        for k, frame in enumerate(frames):
            log.write_frames(codec.decode_frames(b"noise" + frame), timestamp_s=0.5 * k)
        log.write_datagram(codec.encode_heartbeat() + codec.encode_velocity_setpoint(3, (0.1, 0.0, 0.0), 7), 2.0)
        assert log.frames_written == 5
    return frames


def test_record_layout() -> None:
    record = encode_tlog_record(b"\xfd\x00", 1.5)
    assert record[:8] == (1_500_000).to_bytes(8, "big") and record[8:] == b"\xfd\x00"
    with pytest.raises(ValueError, match=">= 0"):
        encode_tlog_record(b"", -1.0)


def test_read_back_with_mavutil(tmp_path: Path) -> None:
    path = tmp_path / "mission.tlog"
    write_log(path)
    mlog = mavutil.mavlink_connection(str(path), dialect="ardupilotmega")
    got = []
    while (msg := mlog.recv_match()) is not None:
        got.append((msg.get_type(), msg.get_srcSystem(), round(msg._timestamp - T0_S, 6)))
    mlog.close()
    assert got == [("HEARTBEAT", 3, 0.0), ("GLOBAL_POSITION_INT", 3, 0.5), ("BATTERY_STATUS", 3, 1.0),
                   ("HEARTBEAT", 255, 2.0), ("SET_POSITION_TARGET_LOCAL_NED", 255, 2.0)]


def test_read_back_with_mavlogdump(tmp_path: Path) -> None:
    path = tmp_path / "mission.tlog"
    write_log(path)
    script = Path(sys.executable).with_name("mavlogdump.py")
    result = subprocess.run([sys.executable, str(script), "--format", "json", str(path)],
                            capture_output=True, text=True, timeout=60, check=True)
    types = [json.loads(line)["meta"]["type"] for line in result.stdout.splitlines() if line.startswith("{")]
    assert types == ["HEARTBEAT", "GLOBAL_POSITION_INT", "BATTERY_STATUS", "HEARTBEAT", "SET_POSITION_TARGET_LOCAL_NED"]


def test_writer_on_a_file_object_leaves_it_open() -> None:
    buffer = io.BytesIO()
    log = TlogWriter(buffer)
    log.write_frame(VehicleEncoder(1).heartbeat(), 3.0)
    log.close()
    assert not buffer.closed and buffer.getvalue()[:8] == (3_000_000).to_bytes(8, "big")
