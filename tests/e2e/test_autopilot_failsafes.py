"""The autopilot's own failsafes, armed by the mission (issue 11): real MAVLink bytes between the
ground station and the bundled simulator, on the virtual clock of ``VirtualMission``.

What the vehicles hold is read from the ``SimVehicle`` itself (its settings by the firmware's own
parameter table), the fence by an independent pymavlink client over the mission protocol."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2
from shapely.geometry import Point, Polygon

from gcs.config.loader import load_config
from gcs.config.schema import MissionConfig, without_autopilot_failsafes
from gcs.lab.harness import VirtualMission
from gcs.mavlink.profiles import profile_for
from gcs.station.failsafe_setup import failsafe_settings
from gcs.station.ground_station import GroundStation
from vehicle_sim.driver import VehicleDriver
from vehicle_sim.faults import Faults
from vehicle_sim.geo import latlon_to_ned

ROOT = Path(__file__).resolve().parents[2]
FENCE = int(mavlink2.MAV_MISSION_TYPE_FENCE)


def _cfg() -> MissionConfig:
    cfg = load_config(ROOT / "config" / "demo-3.yaml")
    return dataclasses.replace(cfg, autopilot_failsafes=dataclasses.replace(cfg.autopilot_failsafes, enabled=True))


def _run(vm: VirtualMission, duration_s: float) -> list[dict[str, Any]]:
    events: list[dict[str, Any]] = []

    def on_tick(station: GroundStation, now_s: float) -> None:
        events.extend(station.take_events())

    vm.run(duration_s, on_tick)
    return events


def _held(vehicle: Any, name: str) -> float:
    """The value the simulated autopilot holds for a firmware parameter name."""
    spec = vehicle.autopilot.personality.spec(name)
    assert spec is not None, name
    return float(vehicle.autopilot.settings[spec.key]) * spec.scale


def test_failsafe_params_set_and_verified_before_the_first_launch() -> None:
    cfg = _cfg()
    vm = VirtualMission(cfg)
    events = _run(vm, 15.0)
    kinds = [(e["event"], e.get("system_id")) for e in events]
    first_launch = next(i for i, k in enumerate(kinds) if k[0] == "launch")
    settings = failsafe_settings(cfg)
    for v in cfg.vehicles:
        assert kinds.index(("failsafe_params_verified", v.system_id)) < first_launch
        assert kinds.index(("fence_uploaded", v.system_id)) < first_launch
        wanted = profile_for(v.autopilot).failsafe_params(settings)
        vehicle = vm.vehicles[v.system_id]
        for name, value in wanted.items():
            assert _held(vehicle, name) == pytest.approx(value, rel=1e-6), (v.system_id, name)
    # the careful defaults: GCS loss -> RTL after 5 s, land at v_empty, fence RTL at altitude + 3 m
    ap, px4 = vm.vehicles[1], vm.vehicles[3]
    assert (_held(ap, "FS_GCS_ENABLE"), _held(ap, "FS_GCS_TIMEOUT")) == (1.0, 5.0)
    assert _held(ap, "BATT_LOW_VOLT") == pytest.approx(cfg.control.v_empty_v, rel=1e-6)
    assert (_held(ap, "BATT_FS_LOW_ACT"), _held(ap, "FENCE_ENABLE"), _held(ap, "FENCE_TYPE")) == (1.0, 1.0, 5.0)
    assert _held(ap, "FENCE_ALT_MAX") == pytest.approx(max(v.altitude_m for v in cfg.vehicles) + 3.0)
    assert (_held(px4, "NAV_DLL_ACT"), _held(px4, "COM_DL_LOSS_T"), _held(px4, "GF_ACTION")) == (2.0, 5.0, 3.0)


def test_a_vehicle_whose_read_back_disagrees_is_never_launched() -> None:
    cfg = _cfg()
    vm = VirtualMission(cfg)
    ap = vm.vehicles[1].autopilot
    ap.fixed_settings.add("gcs_failsafe")  # firmware that keeps FS_GCS_ENABLE 0
    events = _run(vm, 60.0)
    mismatch = [e for e in events if e["event"] == "failsafe_params_mismatch"]
    assert mismatch == [{"t_s": mismatch[0]["t_s"], "event": "failsafe_params_mismatch", "system_id": 1,
                         "param": "FS_GCS_ENABLE", "wanted": 1.0, "read": 0.0}]
    assert any(e["event"] == "failsafe_setup_failed" and e["system_id"] == 1 for e in events)
    launched = {e["system_id"] for e in events if e["event"] == "launch"}
    assert 1 not in launched and launched == {2, 3}  # the standby took the slot
    assert not vm.vehicles[1].armed
    assert vm.station.failsafe_setup is not None and vm.station.failsafe_setup.mismatches == 1


def test_a_vehicle_first_heard_after_the_setup_deadline_is_set_up_and_joins_the_standby() -> None:
    cfg = _cfg()  # vehicle 1's radio is out for the first 90 s: not heard by the 60 s deadline
    vm = VirtualMission(cfg, faults={1: Faults(blackout_windows_s=((0.0, 90.0),))})
    events = _run(vm, 150.0)
    setup_kinds = ("failsafe_setup", "failsafe_params", "fence")
    mine = [e for e in events if e.get("system_id") == 1 and e["event"].startswith(setup_kinds)]
    assert [e["event"] for e in mine] == ["failsafe_setup_failed", "failsafe_setup_late",
                                          "failsafe_params_verified", "fence_uploaded"]
    failed, late, verified = mine[0], mine[1], mine[2]
    assert 60.0 <= failed["t_s"] < 61.0 and "waiting" in failed["reason"]
    assert 90.0 <= late["t_s"] < 95.0 and late["deadline_s"] == pytest.approx(late["t_s"] + 60.0)
    assert late["t_s"] < verified["t_s"] < late["t_s"] + 10.0
    station = vm.station
    assert station.failsafe_setup is not None and station.failsafe_setup.describe(1) == "verified"
    assert station.planner.vehicle(1).phase.value == "standby"  # released while unheard, back once ready
    phases = [(e["to"], e["reason"]) for e in events if e["event"] == "phase" and e["system_id"] == 1]
    assert phases[0] == ("released", "failsafe_readback") and phases[-1] == ("standby", "autopilot failsafes verified")
    wanted = profile_for(cfg.vehicles[0].autopilot).failsafe_params(failsafe_settings(cfg))
    for name, value in wanted.items():
        assert _held(vm.vehicles[1], name) == pytest.approx(value, rel=1e-6), name
    launched = {e["system_id"] for e in events if e["event"] == "launch"}
    assert launched == {2, 3}


def test_fence_downloaded_by_an_independent_client_encloses_q_and_the_bases() -> None:
    cfg = _cfg()
    vm = VirtualMission(cfg)
    _run(vm, 3.0)
    margin_m = cfg.autopilot_failsafes.fence.margin_m
    assert cfg.origin is not None
    for v in cfg.vehicles:
        vehicle = vm.vehicles[v.system_id]
        drv = VehicleDriver(vehicle, system_id=200, component_id=190)
        drv.send(mavlink2.MAVLink_mission_request_list_message(v.system_id, 1, FENCE))
        drv.run_for(0.3)
        count = drv.last("MISSION_COUNT").count
        vertices = []
        for seq in range(count):
            drv.send(mavlink2.MAVLink_mission_request_int_message(v.system_id, 1, seq, FENCE))
            drv.run_for(0.3)
            item = drv.last("MISSION_ITEM_INT")
            assert (item.seq, item.command, item.param1) == (seq, 5001, float(count))
            vertices.append(latlon_to_ned(cfg.origin.lat_deg, cfg.origin.lon_deg, item.x / 1e7, item.y / 1e7))
        drv.send(mavlink2.MAVLink_mission_ack_message(v.system_id, 1, 0, FENCE))
        fence = Polygon(vertices)
        assert fence.is_valid and count >= 3
        for p in [*cfg.region.vertices_ned_m, *(w.base_ned_m for w in cfg.vehicles)]:
            assert fence.contains(Point(p))
            assert fence.exterior.distance(Point(p)) >= margin_m - 0.02
        hull = Polygon(np.vstack([cfg.region.vertices_ned_m, [w.base_ned_m for w in cfg.vehicles]])).convex_hull
        # grown by the margin and no more: every fence vertex is within margin * sqrt(2)-ish of Q
        assert max(hull.distance(Point(q)) for q in vertices) <= margin_m / np.cos(np.pi / 4) + 0.02


def test_disabled_sends_no_parameter_or_mission_message() -> None:
    cfg = without_autopilot_failsafes(_cfg())
    vm = VirtualMission(cfg)
    sent: list[bytes] = []
    take = vm.station.take_outbox

    def spy() -> list[tuple[bytes, int | None]]:
        out = take()
        sent.extend(d for d, _ in out)
        return out

    vm.station.take_outbox = spy  # type: ignore[method-assign]
    events = _run(vm, 12.0)
    parser = mavlink2.MAVLink(None)
    ids = {m.get_msgId() for d in sent for m in (parser.parse_buffer(d) or [])}
    assert ids.isdisjoint({20, 23, 44, 73})  # PARAM_REQUEST_READ, PARAM_SET, MISSION_COUNT, ITEM_INT
    assert next(e for e in events if e["event"] == "mission_start")["t_s"] == 0.0  # no setup to wait for
    assert vm.vehicles[1].autopilot.settings["gcs_failsafe"] == 0.0


def test_station_killed_for_good_every_airborne_vehicle_comes_down_by_its_own_failsafe() -> None:
    cfg = _cfg()
    vm = VirtualMission(cfg)
    events = _run(vm, 45.0)
    assert {e["system_id"] for e in events if e["event"] == "launch"} == {1, 2}
    airborne = [sid for sid, v in vm.vehicles.items() if v.armed and not v.landed]
    assert sorted(airborne) == [1, 2]
    # the station is gone: the vehicles go on stepping, nothing reaches them any more
    now_s = vm.now_s
    while now_s < vm.now_s + 90.0:
        now_s += vm.physics_dt_s
        vm.fleet.step(now_s)
    for sid in airborne:
        vehicle = vm.vehicles[sid]
        assert not vehicle.crashed, sid
        assert vehicle.landed and not vehicle.armed, (sid, vehicle.mode_name)
        home_dist_m = float(np.hypot(*vehicle.state.pos_ned_m[:2]))
        assert home_dist_m < 1.0, (sid, home_dist_m)  # RTL: back at its base, not down in Q


def test_config_refuses_a_fence_without_an_origin_and_bad_actions() -> None:
    import yaml

    from gcs.common.errors import ConfigError
    from gcs.config.loader import parse_config

    raw = yaml.safe_load((ROOT / "config" / "demo-3.yaml").read_text())
    raw["battery_model"] = str(ROOT / "config" / "battery" / "lipo3s-hover.yaml")
    no_origin = {k: v for k, v in raw.items() if k != "origin"}
    assert parse_config(no_origin, ROOT).autopilot_failsafes.fence.enabled is False  # default off without origin
    with pytest.raises(ConfigError, match=r"autopilot_failsafes\.fence\.enabled"):
        parse_config({**no_origin, "autopilot_failsafes": {"fence": {"enabled": True}}}, ROOT)
    with pytest.raises(ConfigError, match=r"autopilot_failsafes\.gcs_loss\.action"):
        parse_config({**raw, "autopilot_failsafes": {"gcs_loss": {"action": "loiter"}}}, ROOT)
    with pytest.raises(ConfigError, match=r"autopilot_failsafes\.fence\.max_alt_m"):
        parse_config({**raw, "autopilot_failsafes": {"fence": {"max_alt_m": 1.5}}}, ROOT)
    with pytest.raises(ConfigError, match=r"autopilot_failsafes\.battery\.bogus"):
        parse_config({**raw, "autopilot_failsafes": {"battery": {"bogus": 1}}}, ROOT)
    cfg = parse_config({**raw, "autopilot_failsafes": {"enabled": False}}, ROOT)
    assert dataclasses.replace(cfg.autopilot_failsafes, enabled=True) == _cfg().autopilot_failsafes
