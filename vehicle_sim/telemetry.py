"""What one simulated vehicle streams: the message builders, their schedule and the stream requests.

`Telemetry` holds, per vehicle, the stream rates and their schedule, the boot time that time_boot_ms
counts from, and per time instant the measured cells and lat/lon (so SYS_STATUS and BATTERY_STATUS of
one instant agree). Streams of one rate share ticks: aligned to multiples of their interval in
vehicle time (a new stream starts at the next one), or, for ArduCopter with
`VehicleParams.ardupilot_stream_buckets`, as ArduPilot's deferred-message buckets: the first stream
of a rate starts a bucket whose first tick is one interval after the request, a stream asked for at
a rate that already has a bucket joins its ticks, the same rate asked again keeps its schedule. Then
a station that asks for EXTENDED_SYS_STATE at 1 Hz and arms at once has the arm acked before the
first landed state arrives, as against ArduCopter SITL.
`emit_due(t_us, vehicle, out)` appends every frame due at `t_us`; `build(msg_id, vehicle, t_us)` one
on request. Builders read the vehicle through `TelemetrySource` and encode with its `FrameEncoder`
(one sequence counter for everything the vehicle sends).

Streamable (`protocol.STREAMABLE_MESSAGES`): HEARTBEAT, SYS_STATUS, GPS_RAW_INT, ATTITUDE,
LOCAL_POSITION_NED, GLOBAL_POSITION_INT, VFR_HUD, BATTERY_STATUS, HOME_POSITION, EXTENDED_SYS_STATE
the status messages of `status_streams` and the raw sensors of `sensor_streams`; AUTOPILOT_VERSION on
request only. Requests: SET_MESSAGE_INTERVAL, REQUEST_MESSAGE,
REQUEST_AUTOPILOT_CAPABILITIES, GET_HOME_POSITION (`COMMANDS`, with what follows their ack in
`AFTER_ACK`) and REQUEST_DATA_STREAM (`MESSAGES`; ArduCopter only).
"""

from __future__ import annotations

import math
import random
import struct
from collections.abc import Callable
from typing import Any, Protocol

from mavwire import foreign
from vehicle_sim import sensor_streams, status_streams
from vehicle_sim.autopilot.failsafe import Failsafes
from vehicle_sim.autopilot.machine import Autopilot
from vehicle_sim.autopilot.mission_protocol import MissionProtocol
from vehicle_sim.autopilot.personality import ACCEPTED, DENIED
from vehicle_sim.geo import latlon_to_ned, ned_to_latlon
from vehicle_sim.mavframe import FrameEncoder, mavlink
from vehicle_sim.params import VehicleParams
from vehicle_sim.physics import battery as bat
from vehicle_sim.physics.battery import BatteryState
from vehicle_sim.physics.dynamics import DynState
from vehicle_sim.protocol import (
    DATA_STREAMS,
    NO_EXT_CELLS,
    ON_REQUEST_ONLY,
    PX4_SENSORS_ENABLED,
    PX4_SENSORS_HEALTHY,
    PX4_SENSORS_PRESENT,
    SENSORS,
    STREAMABLE_MESSAGES,
    UINT16_MAX,
    UNUSED_CELLS,
    capabilities,
)

__all__ = ["AFTER_ACK", "COMMANDS", "MESSAGES", "Telemetry", "TelemetrySource"]

M = mavlink
_US = 1_000_000
INT16_MAX = 32767
PX4_VOLTAGE_FILTER_S = 1.0
"""lib/battery: ``_voltage_filter_v.setParameters(sample_interval, 1.f)``."""
_F32 = struct.Struct("<f")


def _f32(x: float) -> float:
    """x rounded to float32, as PX4 computes."""
    return float(_F32.unpack(_F32.pack(x))[0])
_NEVER_US = 1 << 62
_GEOFENCE = int(M.MAV_SYS_STATUS_GEOFENCE)


class TelemetrySource(Protocol):
    """What the builders and the stream requests see of a vehicle (`SimVehicle`)."""

    @property
    def system_id(self) -> int: ...

    @property
    def state(self) -> DynState: ...

    @property
    def battery(self) -> BatteryState: ...

    @property
    def crashed(self) -> bool: ...

    @property
    def autopilot(self) -> Autopilot: ...

    @property
    def encoder(self) -> FrameEncoder: ...

    @property
    def telemetry(self) -> Telemetry: ...

    @property
    def missions(self) -> MissionProtocol: ...

    def set_stream_rate(self, msg_id: int, rate_hz: float) -> bool: ...

    def reply(self, frame: bytes) -> None: ...


Builder = Callable[["Telemetry", TelemetrySource, int], bytes]
CommandHandler = Callable[[TelemetrySource, tuple[float, ...], int, float], int]
AfterAck = Callable[[TelemetrySource, tuple[float, ...], int], None]
MessageHandler = Callable[[TelemetrySource, Any, float], None]


class Telemetry:
    """Stream schedule, boot time and builders of one vehicle; times are vehicle time (us)."""

    def __init__(self, params: VehicleParams, autopilot: Autopilot, failsafes: Failsafes, seed: int) -> None:
        self._params = params
        self._bparams = params.battery
        self._ap = autopilot
        self._fs = failsafes
        self._rng_bat = random.Random(f"{seed}:battery")
        self._cos_lat = math.cos(math.radians(params.home_lat_deg))
        self.boot_us = 0
        self.next_due_us = 0  # earliest due time of any stream
        self._streams: dict[int, int] = {}  # msg_id -> interval (us)
        self._next_due: dict[int, int] = {}
        self._buckets = autopilot.personality.stream_buckets and params.ardupilot_stream_buckets
        self._bucket_phase_us: dict[int, int] = {}  # ArduCopter: interval (us) -> its bucket's first tick
        self._plan: tuple[tuple[int, int, Builder], ...] = ()  # (msg_id, interval_us, builder) by id
        self._cells_t_us = -1
        self._cells: tuple[int, ...] = ()
        self._latlon_t_us = -1
        self._latlon = (0, 0)
        self._px4 = autopilot.personality.autopilot_id == M.MAV_AUTOPILOT_PX4
        self._link_node_t_us = 0
        self.home_alt_m = params.home_alt_m  # what the sensor builders read
        self.earth_field_ned_mgauss = sensor_streams.earth_field_ned_mgauss(params.home_lat_deg)
        self._pack_filtered_v: float | None = None  # PX4: its battery's voltage low-pass (filter_pack)

    # ---- schedule --------------------------------------------------------------------------
    def restart(self, t_us: int) -> None:
        """Boot (or reboot) at t_us: time_boot_ms counts from here, the streams are the defaults
        (VehicleParams.stream_rates_hz, else the personality's; HEARTBEAT 1 Hz, its first now)."""
        self.boot_us = t_us
        self._streams.clear()
        self._next_due.clear()
        self._bucket_phase_us.clear()
        self._plan_streams()
        rates = self._params.stream_rates_hz
        if rates is None:
            rates = self._ap.personality.default_streams_hz
        self.set_rate(M.MAVLINK_MSG_ID_HEARTBEAT, 1.0, t_us)
        for msg_id, hz in rates.items():
            self.set_rate(int(msg_id), float(hz), t_us)
        self._next_due[M.MAVLINK_MSG_ID_HEARTBEAT] = t_us
        self.next_due_us = t_us

    def set_rate(self, msg_id: int, rate_hz: float, t_us: int) -> bool:
        """Stream msg_id at rate_hz from t_us (<= 0 stops it). False if it cannot be streamed."""
        if msg_id not in STREAMABLE_MESSAGES:
            return False
        if rate_hz <= 0.0:
            self._streams.pop(msg_id, None)
            self._next_due.pop(msg_id, None)
        else:
            interval = max(1, round(_US / rate_hz))
            unchanged = (self._buckets and self._streams.get(msg_id) == interval and msg_id in self._next_due
                         and msg_id != M.MAVLINK_MSG_ID_HEARTBEAT)
            self._streams[msg_id] = interval
            if not unchanged:  # ArduPilot leaves a message in its bucket when asked for the same rate again
                self._next_due[msg_id] = self._first_due_us(msg_id, interval, t_us)
        self.next_due_us = min(self._next_due.values()) if self._next_due else _NEVER_US
        self._plan_streams()
        return True

    def _first_due_us(self, msg_id: int, interval: int, t_us: int) -> int:
        """When a stream (re)started at t_us first sends: see the module docstring."""
        if not self._buckets:
            return (t_us // interval + 1) * interval
        hb = M.MAVLINK_MSG_ID_HEARTBEAT
        in_bucket = msg_id != hb and any(iv == interval and m not in (msg_id, hb) for m, iv in self._streams.items())
        if not in_bucket:
            if msg_id == hb:
                return t_us + interval  # HEARTBEAT is a deferred message of its own
            self._bucket_phase_us[interval] = t_us + interval
        phase = self._bucket_phase_us[interval]
        return phase if phase > t_us else phase + ((t_us - phase) // interval + 1) * interval

    def rates_hz(self) -> dict[int, float]:
        return {m: _US / iv for m, iv in self._streams.items()}

    def default_rate_hz(self, msg_id: int) -> float:
        """The rate msg_id streams at after boot (SET_MESSAGE_INTERVAL with interval 0 restores it)."""
        rates = self._params.stream_rates_hz or self._ap.personality.default_streams_hz
        return float(rates.get(msg_id, 1.0 if msg_id == M.MAVLINK_MSG_ID_HEARTBEAT else 0.0))

    def _plan_streams(self) -> None:
        self._plan = tuple((m, iv, _BUILDERS[m]) for m, iv in sorted(self._streams.items()))

    def emit_due(self, t_us: int, v: TelemetrySource, out: list[bytes]) -> None:
        """Append the frames due at t_us (in message-id order) and schedule their next."""
        due = self._next_due
        next_any = _NEVER_US
        for msg_id, iv, build in self._plan:
            d = due[msg_id]
            if d <= t_us:
                out.append(build(self, v, t_us))
                if msg_id == 0 and self._px4:
                    self._px4_extras(v, t_us, out)
                d += iv
                if d <= t_us:
                    d += ((t_us - d) // iv + 1) * iv
                due[msg_id] = d
            if d < next_any:  # noqa: PLR1730 - min() costs a call on the per-frame path
                next_any = d
        self.next_due_us = next_any

    def build(self, msg_id: int, v: TelemetrySource, t_us: int) -> bytes:
        """One frame of msg_id (streamable or on request) as of t_us."""
        return _BUILDERS[msg_id](self, v, t_us)

    def filter_pack(self, battery: BatteryState, dt_s: float) -> None:
        """PX4: feed its battery's voltage filter one sample (each physics step). lib/battery
        reports a 1 s AlphaFilter of the pack voltage (float32) in BATTERY_STATUS and SYS_STATUS;
        after a step up (a swap) it approaches the new voltage from below and stalls there, a few
        tens of uV short (12 V reads 11.999 V for good)."""
        v = _f32(battery.voltage_v + self._bparams.voltage_bias_v)
        vf = self._pack_filtered_v
        if vf is None:
            self._pack_filtered_v = v
        else:
            alpha = _f32(dt_s / (dt_s + PX4_VOLTAGE_FILTER_S))
            self._pack_filtered_v = _f32(vf + _f32(alpha * _f32(v - vf)))

    def _pack_mv_px4(self, v: TelemetrySource) -> int:
        """PX4's reported pack voltage (mV, truncated as its uint16 conversion does)."""
        vf = self._pack_filtered_v
        if vf is None:
            vf = v.battery.voltage_v + self._bparams.voltage_bias_v
        return max(0, min(UINT16_MAX - 1, int(vf * 1000.0)))

    # ---- what several builders share ---------------------------------------------------------
    def _time_boot_ms(self, t_us: int) -> int:
        return ((t_us - self.boot_us) // 1000) & 0xFFFFFFFF

    def _latlon_e7(self, v: TelemetrySource, t_us: int) -> tuple[int, int]:
        """Position as lat/lon degE7 (equirectangular from home), computed once per time instant."""
        if self._latlon_t_us != t_us:
            p = self._params
            pos = v.state.pos_ned_m
            lat, lon = ned_to_latlon(p.home_lat_deg, p.home_lon_deg, pos[0], pos[1], self._cos_lat)
            self._latlon_t_us = t_us
            self._latlon = (round(lat * 1e7), round(lon * 1e7))
        return self._latlon

    def _cells_mv(self, v: TelemetrySource, t_us: int) -> tuple[int, ...]:
        """Measured cell voltages, sampled once per time instant."""
        if self._cells_t_us != t_us:
            self._cells_t_us = t_us
            self._cells = bat.measure_cells_mv(v.battery, self._bparams, self._rng_bat)
        return self._cells

    def _remaining_pct(self, battery: BatteryState) -> int:
        frac = bat.remaining_frac(battery, self._ap.settings["capacity_mah"] / 1000.0)
        return round(100.0 * frac)

    def _system_status(self, v: TelemetrySource) -> int:
        fs, ap = self._fs, self._ap
        if v.battery.depleted or v.crashed:
            return int(M.MAV_STATE_EMERGENCY)
        if fs.battery_critical_warned or fs.battery_failsafe_done or fs.battery_latched or fs.gcs_failsafe:
            return int(M.MAV_STATE_CRITICAL)
        if ap.personality.standby_until_airborne:  # ArduCopter: STANDBY while land_complete
            return int(M.MAV_STATE_STANDBY if ap.landed else M.MAV_STATE_ACTIVE)
        if ap.armed and ap.px4 is not None and ap.px4.in_failsafe:
            return int(M.MAV_STATE_CRITICAL)  # PX4: vehicle_status.failsafe
        return int(M.MAV_STATE_ACTIVE if ap.armed else M.MAV_STATE_STANDBY)

    # ---- builders ----------------------------------------------------------------------------
    def _px4_extras(self, v: TelemetrySource, t_us: int, out: list[bytes]) -> None:
        """What PX4 v1.14 streams unasked beside each HEARTBEAT (messages pymavlink's dialect lacks,
        ``mavwire.foreign``): LINK_NODE_STATUS, CURRENT_EVENT_SEQUENCE, TIME_ESTIMATE_TO_TARGET."""
        enc, extra = v.encoder, foreign.FOREIGN_CRC_EXTRA_BYTE
        out.append(enc.encode_payload(8, struct.pack("<QIIIIIHHHBB", t_us - self.boot_us, 0, 0, 0, 0, 0,
                                                     0, 0, 0, 0, 0), extra[8]))
        out.append(enc.encode_payload(411, struct.pack("<HB", 0, 0), extra[411]))
        out.append(enc.encode_payload(380, struct.pack("<5i", -1, -1, -1, -1, -1), extra[380]))

    def _heartbeat(self, v: TelemetrySource, t_us: int) -> bytes:
        ap = self._ap
        return v.encoder.encode(M.MAVLink_heartbeat_message, M.MAV_TYPE_QUADROTOR,
                                ap.personality.autopilot_id, ap.base_mode(), ap.custom_mode(),
                                self._system_status(v), 3)

    def _sys_status(self, v: TelemetrySource, t_us: int) -> bytes:
        b = v.battery
        fs = self._fs
        since_boot_s = (t_us - self.boot_us) / 1e6
        if self._px4:
            present, enabled, health, pack_mv = PX4_SENSORS_PRESENT, PX4_SENSORS_ENABLED, PX4_SENSORS_HEALTHY, \
                self._pack_mv_px4(v)
            px4 = self._ap.px4
            assert px4 is not None
            if fs.prearm_failure(b, v.state, since_boot_s) is None and px4.mode_armable(self._ap, t_us / 1e6):
                health |= M.MAV_SYS_STATUS_PREARM_CHECK  # health_report.can_arm_mode_flags has its mode
        else:
            present = enabled = health = SENSORS
            if not self._ap.armed and fs.prearm_failure(b, v.state, since_boot_s) is not None:
                health &= ~M.MAV_SYS_STATUS_PREARM_CHECK  # AP_Notify's pre_arm_check: the checks, run while disarmed
            fence_present, fence_enabled, fence_healthy = fs.fence_sensor_bits()
            if fence_present:
                present |= _GEOFENCE
            if fence_enabled:
                enabled |= _GEOFENCE
            if fence_healthy:
                health |= _GEOFENCE
            pack_mv = min(sum(self._cells_mv(v, t_us)), UINT16_MAX - 1)
        if b.depleted or fs.battery_latched:
            health &= ~M.MAV_SYS_STATUS_SENSOR_BATTERY
        return v.encoder.encode(M.MAVLink_sys_status_message, present, enabled, health, 200, pack_mv,
                                round(b.current_a * 100.0), self._remaining_pct(b),
                                0, 0, 0, 0, 0, 0, 0, 0, 0)

    def _battery_status(self, v: TelemetrySource, t_us: int) -> bytes:
        temperature_cdeg = 2500
        voltages: tuple[int, ...]
        ext: tuple[int, ...]
        if self._px4:
            # streams/BATTERY_STATUS.hpp: no cell voltages measured (a power module, or SIH): the
            # filtered pack voltage in the first field, the rest unused; no temperature sensor
            voltages, ext, temperature_cdeg = (self._pack_mv_px4(v),) + UNUSED_CELLS[:9], NO_EXT_CELLS, INT16_MAX
        else:
            cells = self._cells_mv(v, t_us)
            n = len(cells)
            voltages = cells[:10] + UNUSED_CELLS[:10 - n] if n < 10 else cells[:10]
            ext = (cells[10:14] + (0, 0, 0, 0))[:4] if n > 10 else NO_EXT_CELLS
        b = v.battery
        fs = self._fs
        if b.depleted:
            charge_state = M.MAV_BATTERY_CHARGE_STATE_FAILED
        elif fs.battery_critical_warned:
            charge_state = M.MAV_BATTERY_CHARGE_STATE_CRITICAL
        elif fs.battery_low_warned:
            charge_state = M.MAV_BATTERY_CHARGE_STATE_LOW
        else:
            charge_state = M.MAV_BATTERY_CHARGE_STATE_OK
        return v.encoder.encode(M.MAVLink_battery_status_message, 0, M.MAV_BATTERY_FUNCTION_ALL,
                                M.MAV_BATTERY_TYPE_LIPO, temperature_cdeg, voltages,
                                round(b.current_a * 100.0), round(b.consumed_mah),
                                int(b.energy_j / 100.0), self._remaining_pct(b), 0, charge_state,
                                ext, 0, 0)

    def _global_position_int(self, v: TelemetrySource, t_us: int) -> bytes:
        lat, lon = self._latlon_e7(v, t_us)
        if t_us - self.boot_us < self._params.position_fix_s * 1e6:
            lat = lon = 0  # ArduCopter before its position estimate: 0/0
        st = v.state
        p, vel = st.pos_ned_m, st.vel_ned_m_s
        hdg = round(math.degrees(st.yaw_rad) * 100.0) % 36000
        return v.encoder.encode(M.MAVLink_global_position_int_message, self._time_boot_ms(t_us), lat, lon,
                                round((self._params.home_alt_m - p[2]) * 1000.0),
                                round(-p[2] * 1000.0), round(vel[0] * 100.0),
                                round(vel[1] * 100.0), round(vel[2] * 100.0), hdg)

    def _local_position_ned(self, v: TelemetrySource, t_us: int) -> bytes:
        st = v.state
        p, vel = st.pos_ned_m, st.vel_ned_m_s
        return v.encoder.encode(M.MAVLink_local_position_ned_message, self._time_boot_ms(t_us),
                                p[0], p[1], p[2], vel[0], vel[1], vel[2])

    def _gps_raw_int(self, v: TelemetrySource, t_us: int) -> bytes:
        lat, lon = self._latlon_e7(v, t_us)
        st = v.state
        p, vel = st.pos_ned_m, st.vel_ned_m_s
        speed = math.hypot(vel[0], vel[1])
        cog = round(math.degrees(math.atan2(vel[1], vel[0])) * 100.0) % 36000 if speed > 0.1 else UINT16_MAX
        alt_mm = round((self._params.home_alt_m - p[2]) * 1000.0)
        return v.encoder.encode(M.MAVLink_gps_raw_int_message, (t_us - self.boot_us),
                                M.GPS_FIX_TYPE_3D_FIX, lat, lon, alt_mm, 80, 120,
                                round(speed * 100.0), cog, 12, alt_mm, 800, 1200, 300, 0, 0)

    def _attitude(self, v: TelemetrySource, t_us: int) -> bytes:
        """Roll and pitch of a multirotor holding its acceleration against gravity."""
        st = v.state
        roll, pitch = sensor_streams.tilt_rad(st.accel_ned_m_s2, st.yaw_rad)
        return v.encoder.encode(M.MAVLink_attitude_message, self._time_boot_ms(t_us), roll, pitch, st.yaw_rad,
                                0.0, 0.0, st.yaw_rate_rad_s)

    def _vfr_hud(self, v: TelemetrySource, t_us: int) -> bytes:
        st = v.state
        vel = st.vel_ned_m_s
        w = self._params.dynamics.wind_ned_m_s
        hdg = round(math.degrees(st.yaw_rad)) % 360
        throttle = 50 if (self._ap.armed and not st.on_ground) else 0
        return v.encoder.encode(M.MAVLink_vfr_hud_message, math.hypot(vel[0] - w[0], vel[1] - w[1]),
                                math.hypot(vel[0], vel[1]), hdg, throttle,
                                self._params.home_alt_m - st.pos_ned_m[2], -vel[2])

    def _home_position(self, v: TelemetrySource, t_us: int) -> bytes:
        """The reported home (`MissionProtocol.home`; DO_SET_HOME moves it), x, y, z its local NED
        of the boot origin."""
        p, h = self._params, v.missions.home
        north = east = 0.0
        if (h.x, h.y) != (round(p.home_lat_deg * 1e7), round(p.home_lon_deg * 1e7)):
            north, east = latlon_to_ned(p.home_lat_deg, p.home_lon_deg, h.x / 1e7, h.y / 1e7)
        return v.encoder.encode(M.MAVLink_home_position_message, h.x, h.y, round(h.z * 1000.0),
                                north, east, p.home_alt_m - h.z, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0,
                                t_us - self.boot_us)

    def _extended_sys_state(self, v: TelemetrySource, t_us: int) -> bytes:
        return v.encoder.encode(M.MAVLink_extended_sys_state_message, M.MAV_VTOL_STATE_UNDEFINED,
                                self._ap.landed_state(v.state))

    def _autopilot_version(self, v: TelemetrySource, t_us: int) -> bytes:
        uid = 0x53494D0000000000 | v.system_id
        return v.encoder.encode(M.MAVLink_autopilot_version_message, capabilities(self._ap.personality.bytewise_int_params),
                                self._ap.personality.flight_sw_version, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8,
                                0x1209, 0x5741, uid, [0] * 18)


_BUILDERS: dict[int, Builder] = {
    M.MAVLINK_MSG_ID_HEARTBEAT: Telemetry._heartbeat,
    M.MAVLINK_MSG_ID_SYS_STATUS: Telemetry._sys_status,
    M.MAVLINK_MSG_ID_GPS_RAW_INT: Telemetry._gps_raw_int,
    M.MAVLINK_MSG_ID_ATTITUDE: Telemetry._attitude,
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: Telemetry._local_position_ned,
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: Telemetry._global_position_int,
    M.MAVLINK_MSG_ID_VFR_HUD: Telemetry._vfr_hud,
    M.MAVLINK_MSG_ID_BATTERY_STATUS: Telemetry._battery_status,
    M.MAVLINK_MSG_ID_HOME_POSITION: Telemetry._home_position,
    M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: Telemetry._extended_sys_state,
    M.MAVLINK_MSG_ID_AUTOPILOT_VERSION: Telemetry._autopilot_version,
    **status_streams.BUILDERS,
    **sensor_streams.BUILDERS,
}


# ---- stream requests -------------------------------------------------------------------------
def handle_set_message_interval(v: TelemetrySource, p: tuple[float, ...], frame: int, now_s: float) -> int:
    """p1 message id, p2 interval (us; < 0 stops the stream, 0 restores its default rate)."""
    msg_id, interval_us = int(p[0]), p[1]
    if msg_id not in STREAMABLE_MESSAGES:
        return DENIED
    if interval_us < 0:
        v.set_stream_rate(msg_id, 0.0)
    elif interval_us == 0:
        v.set_stream_rate(msg_id, v.telemetry.default_rate_hz(msg_id))
    else:
        v.set_stream_rate(msg_id, _US / interval_us)
    return ACCEPTED


def handle_request_message(v: TelemetrySource, p: tuple[float, ...], frame: int, now_s: float) -> int:
    """p1 message id: sent once, after the ack."""
    mid = int(p[0])
    return ACCEPTED if mid in STREAMABLE_MESSAGES or mid in ON_REQUEST_ONLY else DENIED


def _accept(v: TelemetrySource, p: tuple[float, ...], frame: int, now_s: float) -> int:
    return ACCEPTED


def _sender(msg_id: int | None) -> AfterAck:
    """After the ack: one frame of msg_id (None: of the message id in p1)."""
    def send(v: TelemetrySource, p: tuple[float, ...], t_us: int) -> None:
        v.reply(v.telemetry.build(int(p[0]) if msg_id is None else msg_id, v, t_us))
    return send


def handle_request_data_stream(v: TelemetrySource, msg: Any, now_s: float) -> None:
    """REQUEST_DATA_STREAM (ArduPilot's stream groups; PX4 ignores it)."""
    if not v.autopilot.personality.data_streams:
        return
    group = DATA_STREAMS.get(msg.req_stream_id)
    if group is None:
        return
    rate = float(msg.req_message_rate) if msg.start_stop else 0.0
    for mid in group:
        v.set_stream_rate(mid, rate)


COMMANDS: dict[int, CommandHandler] = {
    M.MAV_CMD_SET_MESSAGE_INTERVAL: handle_set_message_interval,
    M.MAV_CMD_REQUEST_MESSAGE: handle_request_message,
    M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: _accept,
    M.MAV_CMD_GET_HOME_POSITION: _accept,
}
"""MAV_CMD -> handler(vehicle, p1..p7, frame, now_s) -> MAV_RESULT."""
AFTER_ACK: dict[int, AfterAck] = {
    M.MAV_CMD_REQUEST_MESSAGE: _sender(None),
    M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: _sender(M.MAVLINK_MSG_ID_AUTOPILOT_VERSION),
    M.MAV_CMD_GET_HOME_POSITION: _sender(M.MAVLINK_MSG_ID_HOME_POSITION),
}
"""MAV_CMD -> what follows an ACCEPTED ack: handler(vehicle, p1..p7, t_us)."""
MESSAGES: dict[int, MessageHandler] = {
    M.MAVLINK_MSG_ID_REQUEST_DATA_STREAM: handle_request_data_stream,
}
"""Message id -> handler(vehicle, msg, now_s)."""
