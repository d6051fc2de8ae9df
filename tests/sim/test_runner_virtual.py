"""VirtualFleet: lockstep, no sockets. Same seed -> same bytes; each fault knob seen end to end."""

from __future__ import annotations

import hashlib
from collections.abc import Iterable
from typing import Any

import pytest
from conftest import ARDUCOPTER_MODES, VELOCITY_ONLY_MASK, fleet_setups
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from vehicle_sim.runner import VirtualFleet, run_virtual

TELEMETRY = (mavlink2.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, mavlink2.MAVLINK_MSG_ID_BATTERY_STATUS,
             mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED)


class ScriptedGcs:
    """A lockstep ground station: requests telemetry, arms, takes off, flies north; records all."""

    def __init__(self, system_ids: Iterable[int], rate_hz: float = 10.0, fly: bool = True) -> None:
        self.mav = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
        self.parser = mavlink2.MAVLink(None)
        self.parser.robust_parsing = True
        self.system_ids = list(system_ids)
        self.rate_hz = rate_hz
        self.fly = fly
        self.received: list[tuple[float, int, Any]] = []  # (arrival vehicle time, sysid, message)
        self.raw: list[bytes] = []
        self._next_hb_s = 0.0

    def _cmd(self, sysid: int, command: int, *params: float) -> bytes:
        p = list(params) + [0.0] * (7 - len(params))
        return self.mav.command_long_encode(sysid, 1, command, 0, *p).pack(self.mav)

    def __call__(self, now_s: float, datagrams: list[tuple[int, bytes]]) -> list[tuple[int | None, bytes]]:
        for sysid, datagram in datagrams:
            self.raw.append(datagram)
            for msg in self.parser.parse_buffer(datagram) or []:
                self.received.append((now_s, sysid, msg))
        out: list[tuple[int | None, bytes]] = []
        if now_s >= self._next_hb_s:
            self._next_hb_s += 1.0
            out.append((None, self.mav.heartbeat_encode(6, 8, 0, 0, 0).pack(self.mav)))
        for sysid in self.system_ids:
            if abs(now_s - 0.5) < 1e-9:
                for msg_id in TELEMETRY:
                    out.append((sysid, self._cmd(sysid, 511, msg_id, 1e6 / self.rate_hz)))
            if self.fly and abs(now_s - 1.0) < 1e-9:
                out.append((sysid, self._cmd(sysid, 176, 1, ARDUCOPTER_MODES["GUIDED"])))
                out.append((sysid, self._cmd(sysid, 400, 1)))
            if self.fly and abs(now_s - 1.5) < 1e-9:
                out.append((sysid, self._cmd(sysid, 22, 0, 0, 0, 0, 0, 0, 2.0)))
            if self.fly and 8.0 <= now_s <= 20.0 and round(now_s * 10) % 2 == 0:
                out.append((sysid, self.mav.set_position_target_local_ned_encode(
                    0, sysid, 1, 1, VELOCITY_ONLY_MASK, 0, 0, 0, 0.5, 0.2, 0, 0, 0, 0, 0, 0).pack(self.mav)))
        return out

    def of(self, sysid: int, msg_type: str) -> list[tuple[float, Any]]:
        return [(t, m) for t, s, m in self.received if s == sysid and m.get_type() == msg_type]


def _digest(seed: int, faults: list[dict] | None = None, duration_s: float = 30.0) -> tuple[str, ScriptedGcs]:
    setups = fleet_setups(["arducopter", "px4", "arducopter"], faults=faults, seed=seed,
                          params={"battery": {"cell_noise_v": 0.002}, "dynamics": {"position_noise_m_sqrt_s": 0.01}})
    gcs = ScriptedGcs([1, 2, 3])
    fleet = VirtualFleet(setups, seed=seed, dt_s=0.05)
    fleet.run(duration_s, gcs)
    digest = hashlib.sha256()
    for datagram in gcs.raw:
        digest.update(len(datagram).to_bytes(4, "big"))
        digest.update(datagram)
    return digest.hexdigest(), gcs


NOISY: list[dict[str, Any]] = [{"loss_prob": 0.05, "delay_s": 0.05, "jitter_s": 0.05, "duplicate_prob": 0.05,
          "reorder_prob": 0.05},
         {}, {"blackout_windows_s": [[10.0, 12.0]]}]


def test_same_seed_gives_the_same_bytes() -> None:
    first, gcs = _digest(seed=5, faults=NOISY)
    second, _ = _digest(seed=5, faults=NOISY)
    assert first == second
    assert len(gcs.raw) > 1000
    # The vehicles did fly: vehicle 1 (ArduCopter) climbed and moved north.
    local = gcs.of(1, "LOCAL_POSITION_NED")
    assert local[-1][1].x > 1.0 and local[-1][1].z < -1.5


def test_a_different_seed_gives_different_bytes() -> None:
    assert _digest(seed=5, faults=NOISY)[0] != _digest(seed=6, faults=NOISY)[0]


def test_virtual_time_is_exact_and_run_virtual_returns_the_fleet() -> None:
    fleet = run_virtual(fleet_setups(["arducopter"]), duration_s=10.0, dt_s=0.1)
    assert fleet.now_s() == pytest.approx(10.0, abs=1e-9)
    assert fleet.counters()[1]["downlink"]["delivered"] >= 10  # 1 Hz heartbeats at least


def _heartbeat_times(faults: dict, duration_s: float = 20.0, personality: str = "arducopter") -> tuple[ScriptedGcs, VirtualFleet]:
    gcs = ScriptedGcs([1], fly=False)
    fleet = VirtualFleet(fleet_setups([personality], faults=[faults]), dt_s=0.05)
    fleet.run(duration_s, gcs)
    return gcs, fleet


def test_blackout_window_leaves_a_gap_in_telemetry() -> None:
    gcs, fleet = _heartbeat_times({"blackout_windows_s": [[5.0, 9.0]]})
    times = [t for t, _ in gcs.of(1, "GLOBAL_POSITION_INT")]
    assert not [t for t in times if 5.0 <= t < 9.0]
    assert [t for t in times if t < 5.0] and [t for t in times if t >= 9.0]
    assert fleet.counters()[1]["downlink"]["blacked_out"] > 30


def test_silence_ends_all_traffic_both_ways() -> None:
    gcs, fleet = _heartbeat_times({"silent_after_s": 6.0})
    assert max(t for t, _ in gcs.of(1, "HEARTBEAT")) < 6.0
    assert fleet.counters()[1]["uplink"]["silenced"] > 0  # the GCS's heartbeats went nowhere


def test_delay_shows_as_age_of_the_stamped_telemetry() -> None:
    gcs, _ = _heartbeat_times({"delay_s": 0.5, "directions": ["downlink"]})
    ages_s = [t - m.time_boot_ms / 1000.0 for t, m in gcs.of(1, "GLOBAL_POSITION_INT")]
    assert min(ages_s) >= 0.5 - 1e-6
    assert max(ages_s) < 0.5 + 0.1


def test_duplication_repeats_sequence_numbers() -> None:
    gcs, fleet = _heartbeat_times({"duplicate_prob": 0.3, "directions": ["downlink"]})
    seqs = [m.get_seq() for _, m in gcs.of(1, "GLOBAL_POSITION_INT")]
    assert len(seqs) - len(set(seqs)) > 10
    assert fleet.counters()[1]["downlink"]["duplicated"] > 10


def test_reordering_shows_as_sequence_numbers_going_backwards() -> None:
    gcs, _ = _heartbeat_times({"reorder_prob": 0.2, "reorder_window_s": 0.3, "directions": ["downlink"]})
    seqs = [m.get_seq() for _, s, m in gcs.received if s == 1]
    backwards = sum(1 for a, b in zip(seqs, seqs[1:]) if (b - a) % 256 > 128)
    assert backwards > 5


def test_loss_shows_as_gaps_in_sequence_numbers() -> None:
    gcs, fleet = _heartbeat_times({"loss_prob": 0.2, "directions": ["downlink"]})
    seqs = [m.get_seq() for _, s, m in gcs.received if s == 1]
    gaps = sum(1 for a, b in zip(seqs, seqs[1:]) if (b - a) % 256 != 1)
    assert gaps > 20
    assert fleet.counters()[1]["downlink"]["dropped"] == pytest.approx(0.2 * fleet.counters()[1]["downlink"]["pushed"], rel=0.3)


def test_jitter_spreads_the_age_of_telemetry() -> None:
    gcs, _ = _heartbeat_times({"delay_s": 0.1, "jitter_s": 0.4, "directions": ["downlink"]})
    ages_s = [t - m.time_boot_ms / 1000.0 for t, m in gcs.of(1, "GLOBAL_POSITION_INT")]
    assert min(ages_s) >= 0.1 - 1e-6 and max(ages_s) - min(ages_s) > 0.2


def _battery_mv(battery: dict, duration_s: float = 5.0) -> float:
    gcs = ScriptedGcs([1], fly=False)
    setups = fleet_setups(["arducopter"], params={"battery": battery})
    VirtualFleet(setups, dt_s=0.05).run(duration_s, gcs)
    msg = gcs.of(1, "BATTERY_STATUS")[-1][1]
    return float(sum(v for v in msg.voltages[:10] if v != 65535))


def test_voltage_bias_from_the_fleet_yaml_reaches_battery_status() -> None:
    fresh_mv = _battery_mv({})
    biased_mv = _battery_mv({"voltage_bias_v": 0.3})
    assert biased_mv - fresh_mv == pytest.approx(300.0, abs=30.0)


def test_worn_pack_from_the_fleet_yaml_sags_sooner_in_a_hover() -> None:
    def hover_voltage_v(capacity_scale: float) -> float:
        setups = fleet_setups(["arducopter"], params={"battery": {"capacity_scale": capacity_scale}})
        gcs = ScriptedGcs([1])
        VirtualFleet(setups, dt_s=0.1).run(600.0, gcs)
        msg = gcs.of(1, "BATTERY_STATUS")[-1][1]
        return sum(v for v in msg.voltages[:10] if v != 65535) / 1000.0

    assert hover_voltage_v(0.75) < hover_voltage_v(1.0) - 0.05


def test_bare_vehicle_params_fly_on_a_perfect_link() -> None:
    from vehicle_sim.params import VehicleParams

    fleet = VirtualFleet([VehicleParams(system_id=3, personality="px4")], dt_s=0.1)
    gcs = ScriptedGcs([3], fly=False)
    fleet.run(3.0, gcs)
    assert gcs.of(3, "HEARTBEAT") and fleet.counters()[3]["downlink"]["dropped"] == 0


def test_a_vehicle_that_breaks_in_its_step_does_not_stop_the_others() -> None:
    """With isolate_failures (SimFleet's), one vehicle raising in advance() (here from its 3rd step
    on) is counted and skipped; its teammate streams on."""
    from vehicle_sim.vehicle import SimVehicle

    class Breaks:
        def __init__(self, params: Any, seed: int) -> None:
            self.inner, self.steps = SimVehicle(params, seed), 0

        def __getattr__(self, name: str) -> Any:
            return getattr(self.inner, name)

        def receive(self, datagram: bytes, now_s: float) -> None:
            self.inner.receive(datagram, now_s)

        def advance(self, now_s: float) -> list[bytes]:
            self.steps += 1
            if self.steps >= 3 and self.inner.system_id == 1:
                raise ZeroDivisionError("broken")
            return self.inner.advance(now_s)

    strict = VirtualFleet(fleet_setups(["arducopter", "px4"]), dt_s=0.1, vehicle_factory=Breaks)
    with pytest.raises(ZeroDivisionError):  # by default (tests, virtual runs) it propagates
        for _ in range(5):
            strict.step()
    fleet = VirtualFleet(fleet_setups(["arducopter", "px4"]), dt_s=0.1, vehicle_factory=Breaks, isolate_failures=True)
    got: dict[int, int] = {1: 0, 2: 0}
    for _ in range(50):
        for sid, _datagram in fleet.step():
            got[sid] += 1
    assert fleet.counters()[1]["advance_errors"] == 48 and fleet.counters()[2]["advance_errors"] == 0
    assert got[2] > 10 * got[1] > 0
    # ... and vehicle-sim's status line says so
    from vehicle_sim.__main__ import status_line
    from vehicle_sim.runner import SimFleet

    sim = SimFleet(fleet_setups(["arducopter", "px4"]), vehicle_factory=Breaks)
    for tick in range(5):
        sim.stepper.step(0.1 * tick)
    line = status_line(sim)
    assert "[1 " in line and "FAILING: 3 steps raised" in line and line.count("FAILING") == 1  # steps 3, 4, 5
