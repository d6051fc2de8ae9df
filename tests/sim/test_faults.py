"""Link faults (vehicle_sim.faults) as pure functions of seed and time; fleet YAML validation."""

from __future__ import annotations

import random
from pathlib import Path

import pytest

from vehicle_sim.faults import Direction, Faults, FaultyChannel
from vehicle_sim.fleet_config import (
    FleetConfigError,
    latlon_to_ned,
    load_fleet_config,
    ned_to_latlon,
    parse_fleet_config,
)

REPO = Path(__file__).resolve().parents[2]
DT_S = 0.01


def _run(faults: Faults, count: int = 2000, seed: int = 3, direction: Direction = Direction.DOWNLINK,
         period_s: float = DT_S, drain_s: float = 5.0) -> tuple[FaultyChannel, list[tuple[float, bytes]]]:
    """Push `count` numbered datagrams one per `period_s`; collect (arrival time, datagram)."""
    channel = FaultyChannel(faults, random.Random(seed), direction)
    arrivals: list[tuple[float, bytes]] = []
    steps = count + int(drain_s / period_s)
    for step in range(steps):
        now_s = step * period_s
        if step < count:
            channel.push(step.to_bytes(4, "big"), now_s)
        arrivals.extend((now_s, datagram) for datagram in channel.pop_ready(now_s))
    return channel, arrivals


def _index(datagram: bytes) -> int:
    return int.from_bytes(datagram, "big")


def test_perfect_link_passes_everything_in_order_at_once() -> None:
    channel, arrivals = _run(Faults(), count=100)
    assert [_index(d) for _, d in arrivals] == list(range(100))
    assert all(abs(t - _index(d) * DT_S) < 1e-12 for t, d in arrivals)
    assert channel.counters.delivered == channel.counters.pushed == 100


def test_loss_drops_about_the_given_fraction() -> None:
    channel, arrivals = _run(Faults(loss_prob=0.3), count=5000)
    assert channel.counters.dropped == 5000 - len(arrivals)
    assert 0.27 < channel.counters.dropped / 5000 < 0.33
    indices = [_index(d) for _, d in arrivals]
    assert indices == sorted(indices)


def test_delay_shifts_every_arrival_and_keeps_order() -> None:
    channel, arrivals = _run(Faults(delay_s=0.25), count=200)
    latencies = [t - _index(d) * DT_S for t, d in arrivals]
    assert len(arrivals) == 200
    assert min(latencies) == pytest.approx(0.25, abs=DT_S + 1e-9)
    assert max(latencies) <= 0.25 + DT_S + 1e-9
    assert channel.counters.delayed == 200
    assert [_index(d) for _, d in arrivals] == list(range(200))


def test_jitter_spreads_latency_without_reordering() -> None:
    channel, arrivals = _run(Faults(delay_s=0.1, jitter_s=0.2), count=2000)
    latencies = [t - _index(d) * DT_S for t, d in arrivals]
    assert min(latencies) >= 0.1 - 1e-9
    assert max(latencies) - min(latencies) > 0.15  # spread by the jitter
    assert [_index(d) for _, d in arrivals] == list(range(2000))
    assert channel.counters.reordered == 0


def test_duplication_delivers_extra_copies() -> None:
    channel, arrivals = _run(Faults(duplicate_prob=0.2), count=5000)
    indices = [_index(d) for _, d in arrivals]
    extra = len(indices) - len(set(indices))
    assert extra == channel.counters.duplicated
    assert 0.17 < extra / 5000 < 0.23
    assert set(indices) == set(range(5000))


def test_reordering_lets_later_datagrams_overtake() -> None:
    channel, arrivals = _run(Faults(reorder_prob=0.1, reorder_window_s=0.05), count=3000)
    indices = [_index(d) for _, d in arrivals]
    assert sorted(indices) == list(range(3000))
    inversions = sum(1 for a, b in zip(indices, indices[1:]) if b < a)
    assert inversions > 100
    assert 0.08 < channel.counters.reordered / 3000 < 0.12


def test_blackout_loses_outgoing_telemetry_only_inside_the_windows() -> None:
    faults = Faults(blackout_windows_s=((1.0, 2.0), (3.0, 3.5)))
    channel, arrivals = _run(faults, count=500)
    sent_s = [_index(d) * DT_S for _, d in arrivals]
    assert not any(1.0 <= t < 2.0 or 3.0 <= t < 3.5 for t in sent_s)
    assert any(t < 1.0 for t in sent_s) and any(2.0 <= t < 3.0 for t in sent_s) and any(t >= 3.5 for t in sent_s)
    assert channel.counters.blacked_out == 150
    # The uplink is not blacked out.
    up, up_arrivals = _run(faults, count=500, direction=Direction.UPLINK)
    assert len(up_arrivals) == 500 and up.counters.blacked_out == 0


@pytest.mark.parametrize("direction", [Direction.UPLINK, Direction.DOWNLINK])
def test_silence_stops_both_directions_including_datagrams_in_flight(direction: Direction) -> None:
    channel, arrivals = _run(Faults(delay_s=0.5, silent_after_s=2.0), count=400, direction=direction)
    assert arrivals and max(t for t, _ in arrivals) < 2.0
    # Pushed before 1.5 s arrive (0.5 s delay); those in flight at 2.0 s and after never do.
    assert {_index(d) for _, d in arrivals} == set(range(150))
    assert channel.counters.silenced == 400 - 150


def test_direction_flags_confine_the_random_knobs() -> None:
    faults = Faults(loss_prob=0.5, directions=frozenset({Direction.UPLINK}))
    down, down_arrivals = _run(faults, count=1000, direction=Direction.DOWNLINK)
    up, up_arrivals = _run(faults, count=1000, direction=Direction.UPLINK)
    assert len(down_arrivals) == 1000 and down.counters.dropped == 0
    assert 400 < len(up_arrivals) < 600


def test_same_seed_same_output_different_seed_different_output() -> None:
    faults = Faults(loss_prob=0.1, delay_s=0.02, jitter_s=0.05, duplicate_prob=0.05, reorder_prob=0.05)
    _, a = _run(faults, seed=11)
    _, b = _run(faults, seed=11)
    _, c = _run(faults, seed=12)
    assert a == b
    assert a != c


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"loss_prob": 1.5}, "loss_prob"),
        ({"duplicate_prob": -0.1}, "duplicate_prob"),
        ({"delay_s": -1.0}, "delay_s"),
        ({"jitter_s": float("nan")}, "jitter_s"),
        ({"blackout_windows_s": ((5.0, 4.0),)}, "blackout"),
    ],
)
def test_faults_reject_bad_values(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        Faults(**kwargs)


# --------------------------------------------------------------------------- fleet YAML


def _doc(**vehicle_overrides: object) -> dict:
    vehicle = {"system_id": 1, "home": {"ned_m": [-1.0, 0.8]}}
    vehicle.update(vehicle_overrides)
    return {"origin": {"lat_deg": 47.3977, "lon_deg": 8.5456}, "vehicles": [vehicle]}


@pytest.mark.parametrize("name", ["fleet-3.yaml", "fleet-7.yaml"])
def test_shipped_fleets_load(name: str) -> None:
    fleet = load_fleet_config(REPO / "config" / name)
    assert len(fleet.vehicles) == int(name.split("-")[1].split(".")[0])
    assert len({v.system_id for v in fleet.vehicles}) == len(fleet.vehicles)
    if name == "fleet-3.yaml":
        assert {v.personality for v in fleet.vehicles} == {"arducopter", "px4"}


def test_home_from_ned_and_from_latlon_agree() -> None:
    fleet = parse_fleet_config(_doc())
    vehicle = fleet.vehicles[0]
    north_m, east_m = latlon_to_ned(vehicle.home_lat_deg, vehicle.home_lon_deg, fleet.origin)
    assert (north_m, east_m) == pytest.approx((-1.0, 0.8), abs=1e-6)
    lat_deg, lon_deg = ned_to_latlon(-1.0, 0.8, fleet.origin)
    again = parse_fleet_config(_doc(home={"lat_deg": lat_deg, "lon_deg": lon_deg, "alt_m": 2.0}))
    assert again.vehicles[0].home_ned_m == pytest.approx((-1.0, 0.8), abs=1e-6)
    assert again.vehicles[0].home_alt_m == 2.0


def test_faults_and_battery_and_defaults_are_read() -> None:
    doc = _doc(faults={"loss_prob": 0.2, "blackout_windows_s": [[10, 20]], "directions": ["downlink"]},
               battery={"capacity_scale": 0.75})
    doc["defaults"] = {"battery": {"voltage_bias_v": 0.1}, "personality": "px4"}
    vehicle = parse_fleet_config(doc).vehicles[0]
    assert vehicle.faults.loss_prob == 0.2
    assert vehicle.faults.blackout_windows_s == ((10.0, 20.0),)
    assert vehicle.faults.directions == frozenset({Direction.DOWNLINK})
    assert vehicle.battery.capacity_scale == 0.75 and vehicle.battery.voltage_bias_v == 0.1
    assert vehicle.personality == "px4"


@pytest.mark.parametrize(
    ("mutate", "field"),
    [
        (lambda d: d.pop("origin"), "origin"),
        (lambda d: d["origin"].update(lat_deg=95), "origin.lat_deg"),
        (lambda d: d.update(vehicles=[]), "vehicles"),
        (lambda d: d["vehicles"][0].update(system_id=0), "vehicles[0].system_id"),
        (lambda d: d["vehicles"][0].update(personality="inav"), "vehicles[0].personality"),
        (lambda d: d["vehicles"][0].update(colour="red"), "vehicles[0].colour"),
        (lambda d: d["vehicles"][0].pop("home"), "vehicles[0].home"),
        (lambda d: d["vehicles"][0].update(home={"ned_m": [1.0]}), "vehicles[0].home.ned_m"),
        (lambda d: d["vehicles"][0].update(home={"ned_m": [0, 0], "lat_deg": 1.0}), "vehicles[0].home"),
        (lambda d: d["vehicles"][0].update(faults={"loss_prob": 2}), "vehicles[0].faults.loss_prob"),
        (lambda d: d["vehicles"][0].update(faults={"blackout_windows_s": [[5, 1]]}),
         "vehicles[0].faults.blackout_windows_s[0]"),
        (lambda d: d["vehicles"][0].update(faults={"directions": ["sideways"]}), "vehicles[0].faults.directions[0]"),
        (lambda d: d["vehicles"][0].update(battery={"capacity_scale": 0}), "vehicles[0].battery.capacity_scale"),
        (lambda d: d["vehicles"][0].update(port="x"), "vehicles[0].port"),
        (lambda d: d["vehicles"].append({"system_id": 1, "home": {"ned_m": [0, 0]}}), "vehicles[1].system_id"),
        (lambda d: d.update(speed=3), "speed"),
    ],
)
def test_fleet_errors_name_the_field(mutate, field: str) -> None:
    doc = _doc()
    mutate(doc)
    with pytest.raises(FleetConfigError) as info:
        parse_fleet_config(doc)
    assert info.value.field == field
    assert isinstance(info.value, ValueError)


def test_unreadable_and_invalid_yaml_files(tmp_path: Path) -> None:
    with pytest.raises(FleetConfigError, match="cannot read"):
        load_fleet_config(tmp_path / "missing.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("origin: [unclosed\n")
    with pytest.raises(FleetConfigError, match="not valid YAML"):
        load_fleet_config(bad)


def test_params_pass_through_to_vehicle_params() -> None:
    doc = _doc(battery={"capacity_scale": 0.75, "voltage_bias_v": 0.05, "cell_noise_v": 0.003},
               params={"takeoff_alt_m": 2.0, "dynamics": {"max_speed_xy_m_s": 2.0}, "battery": {"quantum_v": 0.0},
                       "firmware_params": {"FS_GCS_ENABLE": 5, "FENCE_ALT_MAX": 12.5}})
    params = parse_fleet_config(doc).vehicles[0].vehicle_params
    assert params.takeoff_alt_m == 2.0 and params.dynamics.max_speed_xy_m_s == 2.0
    assert params.firmware_params == {"FS_GCS_ENABLE": 5.0, "FENCE_ALT_MAX": 12.5}
    assert params.battery.capacity_scale == 0.75 and params.battery.voltage_bias_v == 0.05
    assert params.battery.cell_noise_v == 0.003 and params.battery.quantum_v == 0.0
    assert params.home_lat_deg == parse_fleet_config(doc).vehicles[0].home_lat_deg


@pytest.mark.parametrize(
    ("params", "field"),
    [
        ({"warp_factor": 9}, "vehicles[0].params.warp_factor"),
        ({"system_id": 3}, "vehicles[0].params.system_id"),
        ({"dynamics": {"max_speed_xy_m_s": -1.0}}, "vehicles[0].params"),
        ({"dynamics": {"gravity": 1.0}}, "vehicles[0].params.dynamics.gravity"),
        ({"low_battery_action": "explode"}, "vehicles[0].params"),
        ({"firmware_params": {"NAV_DLL_ACT": 2}}, "vehicles[0].params.firmware_params.NAV_DLL_ACT"),  # a PX4 name
        ({"firmware_params": {"FS_GCS_ENABLE": "on"}}, "vehicles[0].params.firmware_params.FS_GCS_ENABLE"),
    ],
)
def test_bad_params_name_the_field(params: dict, field: str) -> None:
    with pytest.raises(FleetConfigError) as info:
        parse_fleet_config(_doc(params=params))
    assert info.value.field == field


@pytest.mark.parametrize("faults", [Faults(), Faults(loss_prob=0.2, delay_s=0.03, reorder_prob=0.1),
                                    Faults(blackout_windows_s=((0.2, 0.4),)), Faults(silent_after_s=0.5)])
def test_push_many_equals_pushing_one_by_one(faults: Faults) -> None:
    one = FaultyChannel(faults, random.Random(4))
    many = FaultyChannel(faults, random.Random(4))
    out_one: list[bytes] = []
    out_many: list[bytes] = []
    for step in range(100):
        now_s = step * DT_S
        batch = [bytes([step, k]) for k in range(3)]
        for datagram in batch:
            one.push(datagram, now_s)
        many.push_many(batch, now_s)
        out_one += one.pop_ready(now_s)
        out_many += many.pop_ready(now_s)
    assert out_one == out_many and one.counters == many.counters
