"""Issue 11 finished, over real UDP on 127.0.0.1 and on the virtual clock (``virtual_time``): the
service (``run_service``) and the bundled fleet (``SimFleet``) with the autopilot failsafes on, as
they are by default.

- the setup over a link that requires signing (every PARAM_SET / PARAM_REQUEST_READ / mission
  frame signed), PX4's BAT1_V_EMPTY set per cell;
- a resumed mission (the service killed, rebuilt from its journal): the setup re-runs on the
  ground, a vehicle verified before and flying on is not held;
- a disarm no armed HEARTBEAT came before (all lost): in the launch it is re-armed, in the air
  it is still caught;
- ArduCopter's "Crash: Disarming" releases the vehicle as crashed;
- a read-back that disagrees: RELEASED ('failsafe_readback'), and the status view says why.
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import socket
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from virtual_time import loop_clocks, run_in_virtual_time

from gcs.config.files import read_signing_key
from gcs.config.loader import load_config
from gcs.config.schema import MissionConfig, SigningConfig
from gcs.edge.journal import MissionJournal, load_journal, resume_station
from gcs.edge.outputs import RunOutputs, read_jsonl
from gcs.edge.service import ServiceResult, run_service
from gcs.edge.status import render_status
from gcs.lab.harness import sim_config, sim_setups
from gcs.mavlink.profiles import profile_for
from gcs.mission.types import Phase
from gcs.station.failsafe_setup import failsafe_settings
from gcs.station.ground_station import GroundStation
from vehicle_sim.mavframe import FrameEncoder, mavlink
from vehicle_sim.params import SigningParams
from vehicle_sim.runner import SimFleet

CONFIG_DIR = Path(__file__).resolve().parents[2] / "config"
STRANGER = FrameEncoder(200, 190)
"""Another GCS (system id 200)."""
MSG_HEARTBEAT, MSG_COMMAND_ACK, MSG_STATUSTEXT = 0, 77, 253
ARMED = 0x80  # MAV_MODE_FLAG_SAFETY_ARMED
FORCE = 21196.0  # MAV_CMD_COMPONENT_ARM_DISARM param2: disarm in flight


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def demo() -> MissionConfig:
    return sim_config(load_config(CONFIG_DIR / "demo-3.yaml"), free_udp_port())


def stranger_command(target: int, command: int, *params: float) -> bytes:
    p = list(params) + [0.0] * (7 - len(params))
    return STRANGER.encode(mavlink.MAVLink_command_long_message, target, 1, command, 0, *p)


def frames_of(data: bytes) -> list[bytes]:
    """The MAVLink 2 frames of a datagram (the simulator may send several in one)."""
    out, i = [], 0
    while i + 12 <= len(data) and data[i] == 0xFD:
        n = 12 + data[i + 1] + (13 if data[i + 2] & 0x01 else 0)
        out.append(data[i:i + n])
        i += n
    return out


def frame_of(frame: bytes) -> tuple[int, int, bytes]:
    """(system id, message id, payload) of one MAVLink 2 frame."""
    if frame[:1] != b"\xfd":
        return -1, -1, b""
    return frame[5], int.from_bytes(frame[7:10], "little"), frame[10:10 + frame[1]]


def armed_heartbeat(frame: bytes, sid: int) -> bool:
    system_id, msg_id, payload = frame_of(frame)
    return system_id == sid and msg_id == MSG_HEARTBEAT and len(payload) > 6 and bool(payload[6] & ARMED)


class Mission:
    """The service and a fleet on one loop: ``fly`` runs a service until ``until(station)``
    holds, then stops it (landing everyone) or, with ``kill``, cancels it (nothing more is sent);
    the fleet flies on between services. ``inbound(frame, now_s)``: a filter of the frames the
station receives (False: that frame is lost)."""

    def __init__(self, cfg: MissionConfig, out: Path) -> None:
        self.cfg, self.out = cfg, out
        self.fleet: SimFleet | None = None
        self.events: list[dict[str, Any]] = []
        self.inbound: Callable[[bytes, float], bool] = lambda data, now_s: True
        self.setups = sim_setups(cfg)

    def loop_now_s(self) -> float:
        return self.clock.now_s()

    async def start_fleet(self) -> SimFleet:
        self.clock, self.fleet_clock = loop_clocks()  # on the running (virtual-time) loop
        fleet = SimFleet(self.setups, gcs=("127.0.0.1", int(self.cfg.link.connection.rsplit(":", 1)[1])),
                         clock=self.fleet_clock, seed=self.cfg.sim.seed)
        await fleet.start()
        self.fleet = fleet
        return fleet

    async def fly(self, station: GroundStation, until: Callable[[GroundStation], bool], *, kill: bool = False,
                  journal: MissionJournal | None = None, timeout_s: float = 300.0) -> ServiceResult | None:
        stop = asyncio.Event()
        handle = station.handle_bytes

        def filtered(data: bytes, source: Any, now_s: float, stream: bool = False) -> None:
            kept = [f for f in frames_of(data) if self.inbound(f, now_s)]
            if kept:
                handle(b"".join(kept), source, now_s, stream)

        station.handle_bytes = filtered  # type: ignore[method-assign]

        def watch(now_s: float) -> None:
            self.events.extend(station.take_events())
            if until(station):
                stop.set()

        n = sum(1 for _ in self.out.glob("run*"))
        with RunOutputs(self.out / f"run{n}") as outputs:
            task = asyncio.get_running_loop().create_task(run_service(
                station, self.clock, duration_s=timeout_s, outputs=outputs, stop=stop, status=watch,
                status_period_s=0.1, shutdown_grace_s=120.0, install_signal_handlers=False, journal=journal))
            if not kill:
                result = await task
                self.events.extend(read_jsonl(self.out / f"run{n}" / "events.jsonl")[len(self.events):])
                return result
            waiter = asyncio.get_running_loop().create_task(stop.wait())
            await asyncio.wait([task, waiter], return_when=asyncio.FIRST_COMPLETED)
            waiter.cancel()
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await task
            return None

    def kinds(self, kind: str, sid: int | None = None, after_s: float = -1.0) -> list[dict[str, Any]]:
        return [e for e in self.events if e["event"] == kind and (sid is None or e.get("system_id") == sid)
                and e["t_s"] >= after_s]


def run_mission(cfg: MissionConfig, tmp_path: Path, body: Callable[[Mission], Any]) -> Mission:
    mission = Mission(cfg, tmp_path)

    async def main() -> None:
        await mission.start_fleet()
        try:
            await body(mission)
        finally:
            assert mission.fleet is not None
            await mission.fleet.stop()

    run_in_virtual_time(main())
    return mission


def phase(station: GroundStation, sid: int) -> Phase:
    return station.planner.vehicle(sid).phase


def held(fleet: SimFleet, sid: int, name: str) -> float:
    """The value vehicle ``sid`` holds for a firmware parameter name."""
    ap = fleet.vehicles[sid].autopilot
    spec = ap.personality.spec(name)
    assert spec is not None, name
    return float(ap.settings[spec.key]) * spec.scale


# ----------------------------------------------------------------------------- signing, PX4 battery
def test_setup_over_a_link_that_requires_signing_and_px4_battery_per_cell(tmp_path: Path) -> None:
    base = demo()
    key_file = tmp_path / "mission.key"
    key_file.write_text("the fleet's passphrase\n")
    key_file.chmod(0o600)
    signing = SigningConfig(key_file=key_file, key=read_signing_key(key_file), require=True)
    cfg = dataclasses.replace(base, link=dataclasses.replace(base.link, signing=signing))
    assert cfg.autopilot_failsafes.enabled  # the default
    mission = Mission(cfg, tmp_path)
    mission.setups = [dataclasses.replace(s, params=dataclasses.replace(
        s.params, signing=SigningParams(key=signing.key.secret, require=True))) for s in mission.setups]

    async def main() -> GroundStation:
        fleet = await mission.start_fleet()
        station = GroundStation(cfg)
        try:
            await mission.fly(station, lambda st: phase(st, 1) is Phase.COVER and phase(st, 2) is Phase.COVER)
        finally:
            await fleet.stop()
        return station

    station = run_in_virtual_time(main())
    fleet = mission.fleet
    assert fleet is not None
    settings = failsafe_settings(cfg)
    for v in cfg.vehicles:
        sid = v.system_id
        assert mission.kinds("failsafe_params_verified", sid) and mission.kinds("fence_uploaded", sid)
        for name, value in profile_for(v.autopilot).failsafe_params(settings).items():
            assert held(fleet, sid, name) == pytest.approx(value, rel=1e-6), (sid, name)
        vehicle = fleet.vehicles[sid]
        assert vehicle.signer is not None and vehicle.counters.signing_rejected == 0
        assert vehicle.signer.counters["verified"] > 0
    assert station.counters["signing_rejected"] == 0
    # PX4 (vehicle 3): BAT1_V_EMPTY is the battery failsafe's v_empty over BAT1_N_CELLS cells
    cells = held(fleet, 3, "BAT1_N_CELLS")
    assert cells == 3.0
    assert held(fleet, 3, "BAT1_V_EMPTY") == pytest.approx(cfg.control.v_empty_v / cells, rel=1e-6)
    verified = mission.kinds("failsafe_params_verified", 3)[0]["params"]
    assert verified["BAT1_V_EMPTY"] == pytest.approx(cfg.control.v_empty_v / 3.0, rel=1e-6)
    assert not mission.kinds("failsafe_setup_failed")


# ----------------------------------------------------------------------------- resume
def test_resume_reruns_the_setup_on_the_ground_and_never_holds_a_flying_vehicle(tmp_path: Path) -> None:
    base = demo()
    cfg = dataclasses.replace(base, mission=dataclasses.replace(base.mission, field_count=2))
    path = tmp_path / "journal.json"
    out: dict[str, Any] = {}

    async def body(m: Mission) -> None:
        first = GroundStation(cfg)
        await m.fly(first, lambda st: phase(st, 1) is Phase.COVER and phase(st, 2) is Phase.COVER,
                    kill=True, journal=MissionJournal(path))
        assert m.fleet is not None and phase(first, 3) is Phase.STANDBY
        killed_s = m.loop_now_s()
        # while nobody watches, vehicle 3's GCS-loss failsafe is switched off (someone on the field)
        m.fleet.vehicles[3].autopilot.set_setting("gcs_failsafe", 0.0)
        await asyncio.sleep(2.0)  # shorter than the GCS-loss timeout: the others hover on
        record = load_journal(path, cfg)
        assert record.failsafe_setup == {1: "ready", 2: "ready", 3: "ready"}
        second = GroundStation(cfg)
        resume_station(second, record, m.loop_now_s())
        out["resumed_s"], out["killed_s"] = m.loop_now_s(), killed_s

        def back(st: GroundStation) -> bool:
            return (phase(st, 1) is Phase.COVER and phase(st, 2) is Phase.COVER
                    and st.failsafe_setup is not None and st.failsafe_setup.state(3) == "ready")

        await m.fly(second, back, journal=MissionJournal.resuming(path, record), timeout_s=60.0)
        out["station"] = second

    mission = run_mission(cfg, tmp_path, body)
    resumed_s = out["resumed_s"]
    assert mission.fleet is not None
    # vehicle 3 (PX4) on the ground: its setup ran again and set NAV_DLL_ACT back
    assert mission.kinds("failsafe_params_verified", 3, after_s=resumed_s)
    assert held(mission.fleet, 3, "NAV_DLL_ACT") == 2.0  # PX4: Return
    # 1 and 2, flying on, verified before: ready at once, never set up again in the air
    for sid in (1, 2):
        assert mission.kinds("failsafe_setup_resumed", sid, after_s=resumed_s)
        assert not mission.kinds("failsafe_params_verified", sid, after_s=resumed_s)
        back_s = next(e["t_s"] for e in mission.kinds("phase", sid, after_s=resumed_s) if e["to"] == "cover")
        assert back_s - resumed_s < 5.0
    assert not mission.kinds("failsafe_setup_failed") and not mission.kinds("fault")
    assert not [e for e in mission.kinds("phase", after_s=resumed_s) if e["to"] in ("released", "faulted")]
    station = out["station"]
    assert station.planner.launch_gate == {1: True, 2: True, 3: True}


# ----------------------------------------------------------------------------- no armed HEARTBEAT seen
def test_disarmed_in_launch_before_any_armed_heartbeat_is_rearmed(tmp_path: Path) -> None:
    cfg = demo()
    state: dict[str, Any] = {"disarmed_s": None}

    async def body(m: Mission) -> None:
        assert m.fleet is not None
        fleet = m.fleet
        station = GroundStation(cfg)

        def inbound(data: bytes, now_s: float) -> bool:
            sid, msg_id, payload = frame_of(data)
            if state["disarmed_s"] is None and sid == 1 and msg_id == MSG_COMMAND_ACK \
                    and payload[:2] == (400).to_bytes(2, "little") and payload[2] == 0 and fleet.vehicles[1].armed:
                # the arm was accepted: a stranger disarms it before its takeoff goes out
                state["disarmed_s"] = now_s
                fleet.stepper.deliver(stranger_command(1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0.0), now_s, 1)
            # every HEARTBEAT that shows vehicle 1 armed is lost, until it is re-armed
            return not (armed_heartbeat(data, 1) and station.planner.vehicle(1).rearms == 0)

        m.inbound = inbound
        await m.fly(station, lambda st: phase(st, 1) in (Phase.COVER, Phase.FAULTED, Phase.RELEASED), timeout_s=120.0)

    mission = run_mission(cfg, tmp_path, body)
    assert state["disarmed_s"] is not None
    rearm = mission.kinds("rearm", 1)
    assert rearm and rearm[0]["t_s"] > state["disarmed_s"]
    assert any(e["to"] == "cover" for e in mission.kinds("phase", 1))
    assert not mission.kinds("fault", 1) and not mission.kinds("disarmed_in_air", 1)


def test_disarmed_in_the_air_before_any_armed_heartbeat_is_caught(tmp_path: Path) -> None:
    base = demo()
    # a link timeout longer than the launch: the station hears vehicle 1 only from before its arm
    cfg = dataclasses.replace(base, link=dataclasses.replace(base.link, heartbeat_timeout_s=30.0))
    state: dict[str, Any] = {}

    async def body(m: Mission) -> None:
        assert m.fleet is not None
        fleet = m.fleet

        def inbound(data: bytes, now_s: float) -> bool:
            if frame_of(data)[:2] == (1, MSG_HEARTBEAT) and not armed_heartbeat(data, 1) and "disarm_s" in state:
                state.setdefault("disarmed_rx_s", now_s)
            return not armed_heartbeat(data, 1)  # every HEARTBEAT showing vehicle 1 armed is lost

        m.inbound = inbound
        station = GroundStation(cfg)

        def until(st: GroundStation) -> bool:
            vm = st.planner.vehicle(1)
            if "disarm_s" not in state and vm.phase is Phase.TRANSIT_IN and fleet.vehicles[1].state.pos_ned_m[2] < -1.5:
                state["armed_seen"] = vm.armed_seen
                state["disarm_s"] = m.loop_now_s()
                fleet.stepper.deliver(stranger_command(1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0.0, FORCE),
                                      m.loop_now_s(), 1)
            return "disarm_s" in state and m.loop_now_s() - state["disarm_s"] > 10.0

        await m.fly(station, until, timeout_s=120.0)

    mission = run_mission(cfg, tmp_path, body)
    assert state["armed_seen"] is False  # the station never saw it armed before the disarm
    released = [e for e in mission.kinds("phase", 1) if e["to"] == "released"]
    # within 1 s of the first disarmed HEARTBEAT (the fall from 2 m may end first: crashed)
    assert released and released[0]["reason"] in ("disarmed_in_air", "crashed")
    assert 0.0 <= released[0]["t_s"] - state["disarmed_rx_s"] <= 1.0
    # before the stranger's disarm the old, pre-arm HEARTBEAT released nothing
    assert released[0]["t_s"] >= state["disarm_s"]
    relaunch = [e for e in mission.kinds("launch", after_s=released[0]["t_s"]) if e["system_id"] != 1]
    assert relaunch and relaunch[0]["t_s"] - released[0]["t_s"] <= 1.0  # its slot went to another vehicle


# ----------------------------------------------------------------------------- crash report
def test_arducopter_crash_report_releases_the_vehicle_as_crashed(tmp_path: Path) -> None:
    cfg = demo()
    state: dict[str, Any] = {}

    async def body(m: Mission) -> None:
        assert m.fleet is not None
        fleet = m.fleet

        def inbound(data: bytes, now_s: float) -> bool:
            sid, msg_id, payload = frame_of(data)
            if sid == 1 and msg_id == MSG_STATUSTEXT and b"Crash: Disarming" in payload:
                state.setdefault("report_rx_s", now_s)
                state["severity"] = payload[0]
            if "report_rx_s" not in state and armed_heartbeat(data, 1) and "emptied_s" in state:
                state["armed_while_falling"] = True
            return True

        m.inbound = inbound
        station = GroundStation(cfg)

        def until(st: GroundStation) -> bool:
            if "emptied_s" not in state and phase(st, 1) is Phase.COVER:
                vehicle = fleet.vehicles[1]
                bp = vehicle.params.battery
                empty_as = bp.capacity_ah * bp.capacity_scale * 3600.0
                vehicle.battery = dataclasses.replace(vehicle.battery, used_as=empty_as)  # the pack is empty
                state["emptied_s"] = m.loop_now_s()
            return "report_rx_s" in state and m.loop_now_s() - state["report_rx_s"] > 3.0

        await m.fly(station, until, timeout_s=150.0)
        state["station"] = station

    mission = run_mission(cfg, tmp_path, body)
    assert state["severity"] == mavlink.MAV_SEVERITY_EMERGENCY
    assert state.get("armed_while_falling")  # ArduCopter stays armed until its crash check
    crashed = mission.kinds("crashed", 1)
    assert crashed and crashed[0]["report"] == "autopilot"
    assert 0.0 <= crashed[0]["t_s"] - state["report_rx_s"] <= 1.0
    assert state["station"].planner.vehicle(1).release_reason == "crashed"
    assert mission.fleet is not None and mission.fleet.vehicles[1].crashed


# ----------------------------------------------------------------------------- read-back mismatch
def test_failsafe_read_back_mismatch_is_released_on_the_ground_and_shown(tmp_path: Path) -> None:
    cfg = demo()
    out: dict[str, Any] = {}

    async def body(m: Mission) -> None:
        assert m.fleet is not None
        ap = m.fleet.vehicles[1].autopilot
        ap.fixed_settings.add("gcs_failsafe")  # firmware that keeps FS_GCS_ENABLE 0
        station = GroundStation(cfg)
        out["armed"] = False

        def inbound(data: bytes, now_s: float) -> bool:
            out["armed"] = out["armed"] or armed_heartbeat(data, 1)
            return True

        m.inbound = inbound

        def until(st: GroundStation) -> bool:
            if phase(st, 2) is Phase.COVER and "rows" not in out:
                out["rows"] = st.status_rows()
                out["render"] = render_status(st, m.loop_now_s())
            return phase(st, 2) is Phase.COVER and phase(st, 3) is Phase.COVER

        out["result"] = await m.fly(station, until, timeout_s=150.0)
        out["station"] = station

    mission = run_mission(cfg, tmp_path, body)
    station = out["station"]
    vm = station.planner.vehicle(1)
    assert vm.phase is Phase.RELEASED and vm.release_reason == "failsafe_readback"
    event = mission.kinds("failsafe_readback", 1)
    assert event and event[0]["why"] == "mismatch FS_GCS_ENABLE"
    assert {e["system_id"] for e in mission.kinds("launch")} == {2, 3}
    assert not out["armed"]  # vehicle 1 never armed
    rows = {r["system_id"]: r for r in out["rows"]}
    assert rows[1]["failsafes"] == "mismatch FS_GCS_ENABLE" and rows[1]["release_reason"] == "failsafe_readback"
    assert rows[2]["failsafes"] == rows[3]["failsafes"] == "verified"
    from rich.console import Console

    console = Console(width=200, record=True)
    console.print(out["render"])
    text = console.export_text()
    assert "released (failsafe_readback)" in text and "mismatch FS_GCS_ENABLE" in text
    # the stop ended the mission: nobody waited for the released vehicle
    assert out["result"].reason == "stopped" and station.finished
