"""What an ArduCopter says and does on the wire, measured the same way on real SITL and on the
bundled simulator's personality (``test_personality.py`` compares them; run as a script it prints
the measurements of one firmware as JSON):

    python tests/sitl/probe.py --firmware arducopter --binary ARDUPILOT/build/sitl/bin/arducopter
    python tests/sitl/probe.py --firmware vehicle-sim --binary .venv/bin/python

One instance (system id 1) sends to a UDP port this probe listens on, as a ground station (system
255). Times are vehicle seconds: ``time_boot_ms`` of the position stream it asks for.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path
from typing import Any

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mav

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from gcs.lab.sitl.firmware import Firmware, Home, Instance, firmware_named  # noqa: E402
from gcs.lab.sitl.fleet import SitlFleet  # noqa: E402
from gcs.lab.sitl.vehiclesim import VehicleSim  # noqa: E402
from gcs.mavlink.autopilots import AutopilotKind  # noqa: E402

SYSID = 1
HOME = Home(47.3977, 8.5456, 0.0)
UNASKED_S = 4.0
STREAMS_HZ = {mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 10.0, mav.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 1.0,
              mav.MAVLINK_MSG_ID_BATTERY_STATUS: 1.0, mav.MAVLINK_MSG_ID_SYS_STATUS: 1.0}
RATE_WINDOW_S = 6.0
UNKNOWN_COMMAND = 42999
ARMABLE_BY_S = 120.0
PARAMS = ("SYSID_THISMAV", "SYSID_MYGCS", "WPNAV_SPEED", "WPNAV_SPEED_UP", "WPNAV_SPEED_DN", "LAND_SPEED",
          "RTL_ALT", "GUID_TIMEOUT", "DISARM_DELAY", "BATT_CAPACITY", "BATT_LOW_VOLT", "BATT_CRT_VOLT",
          "BATT_LOW_TIMER", "BATT_FS_LOW_ACT", "BATT_FS_CRT_ACT", "FS_GCS_ENABLE", "FS_GCS_TIMEOUT", "FS_OPTIONS",
          "FENCE_ENABLE", "FENCE_TYPE", "FENCE_ACTION", "FENCE_ALT_MAX", "FENCE_RADIUS", "FENCE_MARGIN",
          "ARMING_CHECK", "SIM_BATT_VOLTAGE", "BATT_MONITOR", "LAND_ALT_LOW", "WPNAV_RADIUS", "FS_EKF_ACTION")


class Probe:
    """A ground station on ``udpin:127.0.0.1:PORT`` talking to system SYSID."""

    def __init__(self, port: int) -> None:
        self.conn: Any = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255,
                                                    source_component=190, dialect="ardupilotmega")
        self.boot_ms = 0
        self.log: list[tuple[float, Any]] = []  # (vehicle s, message) of everything read
        self.texts: list[tuple[float, str]] = []

    def close(self) -> None:
        self.conn.close()

    def now_s(self) -> float:
        return self.boot_ms / 1000.0

    def read(self, wall_s: float) -> list[Any]:
        """Every message from the vehicle for ``wall_s`` wall seconds."""
        out = []
        deadline = time.monotonic() + wall_s
        while (left := deadline - time.monotonic()) > 0:
            msg = self.conn.recv_match(blocking=True, timeout=min(left, 0.2))
            if msg is None or msg.get_srcSystem() != SYSID or msg.get_type() == "BAD_DATA":
                continue
            if hasattr(msg, "time_boot_ms") and msg.get_type() in ("GLOBAL_POSITION_INT", "SYSTEM_TIME", "ATTITUDE"):
                self.boot_ms = max(self.boot_ms, int(msg.time_boot_ms))
            if msg.get_type() == "STATUSTEXT":
                self.texts.append((self.now_s(), str(msg.text)))
            self.log.append((self.now_s(), msg))
            out.append(msg)
        return out

    def wait(self, kind: str, wall_s: float, pred: Any = None) -> Any:
        deadline = time.monotonic() + wall_s
        while time.monotonic() < deadline:
            for msg in self.read(0.05):
                if msg.get_type() == kind and (pred is None or pred(msg)):
                    return msg
        return None

    def command(self, command: int, *params: float, wall_s: float = 3.0) -> int | None:
        p = (tuple(params) + (0.0,) * 7)[:7]
        for _ in range(3):
            self.conn.mav.command_long_send(SYSID, 1, command, 0, *p)
            ack = self.wait("COMMAND_ACK", wall_s / 3, lambda m: m.command == command)
            if ack is not None:
                return int(ack.result)
        return None

    def heartbeat(self) -> None:
        self.conn.mav.heartbeat_send(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0)


def probe(port: int, speedup: float) -> dict[str, Any]:
    """The measurements (module docstring) of the vehicle sending to ``port``."""
    p = Probe(port)
    out: dict[str, Any] = {}
    try:
        first = p.wait("HEARTBEAT", 60.0)
        assert first is not None, "no HEARTBEAT"
        unasked = Counter(m.get_type() for m in p.read(UNASKED_S / speedup))
        unasked["HEARTBEAT"] += 1
        out["unasked"] = sorted(unasked)
        out["heartbeat"] = {"type": first.type, "autopilot": first.autopilot, "base_mode": first.base_mode,
                            "custom_mode": first.custom_mode, "mavlink_version": first.mavlink_version}
        p.heartbeat()
        out["interval_acks"] = {str(mid): p.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, mid, 1e6 / hz)
                                for mid, hz in STREAMS_HZ.items()}
        t0 = None
        counts: Counter[str] = Counter()
        deadline = time.monotonic() + 3 * RATE_WINDOW_S / speedup + 10
        while time.monotonic() < deadline:
            for m in p.read(0.2):
                if t0 is None and p.boot_ms:
                    t0 = p.now_s()
                elif t0 is not None and p.now_s() - t0 <= RATE_WINDOW_S:
                    counts[m.get_type()] += 1
            p.heartbeat()
            if t0 is not None and p.now_s() - t0 > RATE_WINDOW_S:
                break
        out["rates_hz"] = {k: round(counts[k] / RATE_WINDOW_S, 1) for k in
                           ("GLOBAL_POSITION_INT", "EXTENDED_SYS_STATE", "BATTERY_STATUS", "SYS_STATUS", "HEARTBEAT")}
        params: dict[str, Any] = {}
        for name in PARAMS:
            p.conn.mav.param_request_read_send(SYSID, 1, name.encode(), -1)
            pv = p.wait("PARAM_VALUE", 1.5, lambda m, n=name: m.param_id == n)
            params[name] = None if pv is None else {"type": pv.param_type, "value": round(float(pv.param_value), 4)}
        out["params"] = params
        out["unknown_command_ack"] = p.command(UNKNOWN_COMMAND)
        out["unknown_mode_ack"] = p.command(mav.MAV_CMD_DO_SET_MODE, 1, 99)
        out["guided_ack"] = p.command(mav.MAV_CMD_DO_SET_MODE, 1, 4)
        out["disarm_when_disarmed_ack"] = p.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 0)
        # arm until accepted (the EKF needs GPS first): the refusals' results on the way
        refusals: Counter[int] = Counter()
        deadline = time.monotonic() + ARMABLE_BY_S / speedup + 30
        arm = None
        while time.monotonic() < deadline:
            p.heartbeat()
            arm = p.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1)
            if arm == mav.MAV_RESULT_ACCEPTED:
                break
            refusals[-1 if arm is None else arm] += 1
            p.read(1.0 / speedup)
        out["arm_refusals"] = {str(k): v for k, v in sorted(refusals.items())}
        out["arm_ack"] = arm
        t_arm = p.now_s()
        out["armed_at_s"] = round(t_arm, 1)
        disarmed = None
        landed: list[Any] = []
        deadline = time.monotonic() + 40.0 / speedup + 10
        while time.monotonic() < deadline and disarmed is None:
            p.heartbeat()
            for m in p.read(0.2):
                if m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1 and not m.base_mode & 128:
                    disarmed = p.now_s()
                if m.get_type() == "EXTENDED_SYS_STATE":
                    landed.append(m.landed_state)
        out["auto_disarm_after_s"] = None if disarmed is None else round(disarmed - t_arm, 1)
        out["landed_states_while_armed_on_ground"] = sorted(set(landed))
        # takeoff and land
        assert p.command(mav.MAV_CMD_DO_SET_MODE, 1, 4) == 0
        assert p.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0
        t_arm = p.now_s()
        out["takeoff_ack"] = p.command(mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 2.0)
        t_take = p.now_s()
        transitions: list[tuple[float, int]] = []
        alt_m = 0.0
        deadline = time.monotonic() + 40.0 / speedup + 10
        while time.monotonic() < deadline and alt_m < 1.9:
            p.heartbeat()
            for m in p.read(0.2):
                if m.get_type() == "EXTENDED_SYS_STATE" and (not transitions or transitions[-1][1] != m.landed_state):
                    transitions.append((round(p.now_s() - t_take, 1), m.landed_state))
                if m.get_type() == "GLOBAL_POSITION_INT":
                    alt_m = m.relative_alt / 1000.0
        out["takeoff_landed_states"] = transitions
        out["takeoff_to_1_9m_s"] = round(p.now_s() - t_take, 1)
        out["takeoff_in_air_ack"] = p.command(mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 2.0)
        out["land_ack"] = p.command(mav.MAV_CMD_DO_SET_MODE, 1, 9)
        t_land = p.now_s()
        transitions, touchdown, disarmed = [], None, None
        deadline = time.monotonic() + 60.0 / speedup + 10
        while time.monotonic() < deadline and disarmed is None:
            p.heartbeat()
            for m in p.read(0.2):
                if m.get_type() == "EXTENDED_SYS_STATE" and (not transitions or transitions[-1][1] != m.landed_state):
                    transitions.append((round(p.now_s() - t_land, 1), m.landed_state))
                if m.get_type() == "GLOBAL_POSITION_INT" and touchdown is None and m.relative_alt < 100:
                    touchdown = p.now_s()
                if m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1 and not m.base_mode & 128:
                    disarmed = p.now_s()
        out["land_landed_states"] = transitions
        out["land_disarm_after_touchdown_s"] = (None if disarmed is None or touchdown is None
                                                else round(disarmed - touchdown, 1))
        out["mode_after_land_disarm"] = p.wait("HEARTBEAT", 3.0, lambda m: m.get_srcComponent() == 1).custom_mode
        out["arm_since_boot_s"] = round(t_arm, 1)
        out["texts"] = sorted({t for _, t in p.texts})
        out.update(timelines(p.log, t_take, t_land))
    finally:
        p.close()
    return out


def timelines(log: list[tuple[float, Any]], t_take: float, t_land: float) -> dict[str, Any]:
    """Changes over the whole probe: HEARTBEAT (system_status, armed, mode), the pre-arm bit of
    SYS_STATUS, when positions stopped being 0/0; altitude traces after the takeoff and the LAND."""
    hb: list[tuple[float, int, bool, int]] = []
    prearm: list[tuple[float, str]] = []
    fix_s = None
    climb: list[tuple[float, float]] = []
    descent: list[tuple[float, float]] = []
    for t, m in log:
        kind = m.get_type()
        if kind == "HEARTBEAT" and m.get_srcComponent() == 1:
            row = (round(t, 1), int(m.system_status), bool(m.base_mode & 128), int(m.custom_mode))
            if not hb or hb[-1][1:] != row[1:]:
                hb.append(row)
        elif kind == "SYS_STATUS":
            bit = mav.MAV_SYS_STATUS_PREARM_CHECK
            state = "".join("1" if v & bit else "0" for v in (m.onboard_control_sensors_present,
                                                             m.onboard_control_sensors_enabled,
                                                             m.onboard_control_sensors_health))
            if not prearm or prearm[-1][1] != state:
                prearm.append((round(t, 1), state))
        elif kind == "GLOBAL_POSITION_INT":
            if fix_s is None and (m.lat != 0 or m.lon != 0):
                fix_s = round(t, 1)
            alt = round(m.relative_alt / 1000.0, 2)
            for t0, trace in ((t_take, climb), (t_land, descent)):
                if 0 <= t - t0 <= 12.0 and (not trace or round(t - t0, 1) >= trace[-1][0] + 0.5):
                    trace.append((round(t - t0, 1), alt))
    status: list[tuple[int, bool]] = []  # (system_status, armed) changes after the boot's first HEARTBEAT
    for _, st, armed, _ in hb[1:]:
        if not status or status[-1] != (st, armed):
            status.append((st, armed))
    return {"heartbeats": hb, "status_sequence": status, "prearm_present_enabled_health": prearm,
            "prearm_sequence": [state for _, state in prearm], "position_fix_s": fix_s,
            "takeoff_alt_trace": climb, "land_alt_trace": descent}


SIM_BOOT = {"position_fix_s": 10.0, "prearm_wait_s": 42.0}
"""The simulator's boot knobs set to what ArduCopter 4.5.4 SITL measured at 1x (``--firmware vehicle-sim``)."""


def run_probe(firmware: Firmware, binary: Path, speedup: float, workdir: Path) -> dict[str, Any]:
    """Start one instance of ``firmware`` through the launcher and probe it."""
    import socket
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = int(s.getsockname()[1])
    inst = Instance(index=9, system_id=SYSID, autopilot=AutopilotKind.ARDUCOPTER, home=HOME, gcs_host="127.0.0.1",
                    gcs_port=port, speedup=speedup, workdir=workdir / "0")
    params = {"SIM_BATT_VOLTAGE": 12.0} if firmware.name == "arducopter" else {}
    with SitlFleet(firmware, binary, [inst], params, workdir):
        return probe(port, speedup)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--firmware", default="arducopter")
    ap.add_argument("--binary", type=Path, required=True)
    ap.add_argument("--speedup", type=float, default=1.0)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        firmware = VehicleSim(SIM_BOOT) if args.firmware == "vehicle-sim" else firmware_named(args.firmware)
    print(json.dumps(run_probe(firmware, args.binary, args.speedup, Path(d)), indent=1))


if __name__ == "__main__":
    main()
