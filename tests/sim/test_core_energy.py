"""The pack as the ground station sees it through SimVehicle's telemetry: discharge, wear, swap, depletion."""

from __future__ import annotations

import csv
import math
from dataclasses import replace
from pathlib import Path
from typing import Any

import pytest

from vehicle_sim.autopilot.personality import personality_for
from vehicle_sim.driver import VehicleDriver
from vehicle_sim.mavframe import mavlink as M
from vehicle_sim.params import BatteryParams, VehicleParams
from vehicle_sim.vehicle import SimVehicle

CSV_PATH = Path(__file__).resolve().parents[2] / "gcs" / "data" / "lipo3s-hover-discharge.csv"


def _csv_voltage() -> dict[int, float]:
    with CSV_PATH.open() as fh:
        return {int(float(r["t_s"])): float(r["V_pack"]) for r in csv.DictReader(fh)}


def _pack_v(msg: object) -> float:
    return sum(c for c in msg.voltages if c != 65535) / 1000.0  # type: ignore[attr-defined]


def _flying(personality: str = "arducopter", dt_s: float = 0.5, **kwargs: Any) -> tuple[VehicleDriver, float]:
    """A vehicle hovering at 2 m over home (PX4: MIS_TAKEOFF_ALT 2.5 m) with BATTERY_STATUS at 1 Hz;
    returns (driver, takeoff time: when it leaves the ground, ArduCopter 3.3 s after the command)."""
    d = VehicleDriver(SimVehicle(VehicleParams(personality=personality, **kwargs), seed=2), dt_s=dt_s)
    d.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_BATTERY_STATUS, 1_000_000)
    d.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 1_000_000)
    if personality == "arducopter":
        d.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4)
    d.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    d.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, 2.0)
    while d.vehicle.state.on_ground:  # ArduCopter spools up on the ground first
        d.step()
    t0 = d.now_s
    d.run_for(1.0)
    return d, t0


def _run_recording(d: VehicleDriver, until_s: float, record: list[tuple[float, float]]) -> None:
    """Run to until_s, appending (vehicle time, pack voltage) of each BATTERY_STATUS to record."""
    while d.now_s < until_s - 1e-9:
        for msg in d.step():
            if msg.get_type() == "BATTERY_STATUS":
                record.append((d.vehicle.time_s, _pack_v(msg)))


def _time_at(record: list[tuple[float, float]], v_target: float) -> float:
    for (ta, va), (tb, vb) in zip(record, record[1:]):
        if vb <= v_target < va:
            return ta + (tb - ta) * (va - v_target) / (va - vb)
    raise AssertionError(f"telemetry never showed {v_target} V")


def test_hover_discharge_reaches_9v9_at_1050_s_and_follows_the_csv() -> None:
    d, t0 = _flying()
    record: list[tuple[float, float]] = []
    _run_recording(d, t0 + 1070.0, record)
    t_empty = _time_at(record, 9.9) - t0
    assert t_empty == pytest.approx(1050.0, abs=10.0)
    reference = _csv_voltage()
    worst = 0.0
    compared = 0
    for t, v in record:
        k = t - t0
        if 10.0 <= k <= 900.0:  # the CSV's 1 s samples, interpolated at the telemetry's times
            lo = math.floor(k)
            ref = reference[lo] + (reference[lo + 1] - reference[lo]) * (k - lo)
            worst = max(worst, abs(v - ref))
            compared += 1
    assert compared > 800
    # a few mV: 1 mV per-cell quantisation, the takeoff climb and ArduCopter's 3.3 s spool-up at
    # armed idle before it (charge the CSV's hover from a rested pack does not spend): 7.8 mV at 12 s
    assert worst < 0.009
    assert d.vehicle.counters.depletions == 0
    status = d.last("BATTERY_STATUS")
    assert status.current_battery == pytest.approx(100 * 79.35 / _pack_v(status), rel=0.01)
    assert status.current_consumed == pytest.approx(2100, rel=0.05)


def test_worn_pack_empties_a_quarter_sooner() -> None:
    d, t0 = _flying(battery=BatteryParams(capacity_scale=0.75))
    record: list[tuple[float, float]] = []
    _run_recording(d, t0 + 820.0, record)
    assert (_time_at(record, 9.9) - t0) / 1050.0 == pytest.approx(0.75, abs=0.02)


def test_depleted_in_the_air_falls_and_is_counted() -> None:
    d, t0 = _flying("px4", low_battery_action="none")
    _run_recording(d, t0 + 1100.0, [])
    v = d.vehicle
    assert v.counters.depletions == 1 and v.counters.depletions_in_air == 1
    assert [e.kind for e in v.events if e.kind in ("depleted", "crash")] == ["depleted", "crash"]
    assert v.state.on_ground and not v.armed
    assert any("depleted" in t.lower() for t in d.texts())
    assert d.last("HEARTBEAT").system_status == M.MAV_STATE_EMERGENCY
    d.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    d.run_for(1.0)
    assert d.acks(M.MAV_CMD_COMPONENT_ARM_DISARM)[-1][1] != M.MAV_RESULT_ACCEPTED


@pytest.mark.parametrize("personality", ["arducopter", "px4"])
def test_swap_at_base_restores_a_fresh_pack(personality: str) -> None:
    d, t0 = _flying(personality, dt_s=0.25)
    _run_recording(d, t0 + 600.0, [])
    assert _pack_v(d.last("BATTERY_STATUS")) < 11.6
    d.command(M.MAV_CMD_NAV_LAND)
    d.run_for(10.0)   # PX4: from MIS_TAKEOFF_ALT 2.5 m, then COM_DISARM_LAND
    assert d.vehicle.landed and not d.vehicle.armed
    landed_at = d.vehicle.time_s
    d.run_until(landed_at + 20.0)
    assert d.vehicle.counters.swaps == 0
    d.run_until(landed_at + 27.0)
    assert d.vehicle.counters.swaps == 1
    assert "Battery swapped" in d.texts()
    idle_v = _pack_v(d.last("BATTERY_STATUS"))
    assert 12.3 <= idle_v <= 12.65
    # Flying again, the fresh pack follows the start of the hover curve (12.36 V at t = 0).
    if personality == "arducopter":
        d.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4)
    d.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    d.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, 2.0)
    d.run_for(8.0 + personality_for(personality).takeoff_spool_s)  # 8 s in the air
    assert _pack_v(d.last("BATTERY_STATUS")) == pytest.approx(_csv_voltage()[8], abs=0.01)
    d.run_for(60.0)
    assert d.vehicle.counters.swaps == 1     # no swap while flying


def test_no_swap_away_from_base() -> None:
    d, t0 = _flying(dt_s=0.25)
    d.run_for(5.0, lambda drv: drv.velocity(1.0, 0.0, 0.0))
    d.command(M.MAV_CMD_NAV_LAND)
    d.run_for(60.0)
    assert d.vehicle.landed and not d.vehicle.armed
    assert d.vehicle.counters.swaps == 0


@pytest.mark.parametrize("personality", ["arducopter", "px4"])
def test_low_battery_warns_and_failsafe_is_off_by_default(personality: str) -> None:
    d, t0 = _flying(personality)
    _run_recording(d, t0 + 1000.0, [])
    assert d.vehicle.counters.low_battery_warnings == 1
    assert any("low" in t.lower() for t in d.texts())
    assert d.vehicle.counters.failsafes == 0
    assert d.vehicle.mode_name in ("GUIDED", "AUTO.LOITER")


def test_low_battery_failsafe_lands_when_enabled() -> None:
    d, t0 = _flying("arducopter", low_battery_action="land")
    _run_recording(d, t0 + 1030.0, [])
    assert d.vehicle.counters.failsafes == 1
    assert d.vehicle.landed and not d.vehicle.armed
    assert d.vehicle.counters.depletions == 0


def test_voltage_bias_shows_in_telemetry_only() -> None:
    base = replace(VehicleParams().battery, voltage_bias_v=-0.3)
    d, t0 = _flying(battery=base)
    d.run_for(20.0)
    assert _pack_v(d.last("BATTERY_STATUS")) == pytest.approx(d.vehicle.voltage_v - 0.3, abs=0.004)


def test_hovering_in_wind_costs_energy() -> None:
    calm, t0 = _flying()
    windy, _ = _flying(dynamics=replace(VehicleParams().dynamics, wind_ned_m_s=(4.0, 0.0, 0.0)))
    calm.run_for(300.0)
    windy.run_for(300.0)
    assert windy.vehicle.battery.used_as > 1.05 * calm.vehicle.battery.used_as
    assert windy.vehicle.state.pos_ned_m == pytest.approx(calm.vehicle.state.pos_ned_m, abs=1e-6)
