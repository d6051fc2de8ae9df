"""The page's data built from the station's state, on its own (no sockets, no browser): the scene
against the config and closed forms, a frame against the simulator's truth and the metrics row,
the Voronoi cells against their definition, the history and events feed as pages see them."""

from __future__ import annotations

import copy
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from gcs.config.loader import load_config, parse_config
from gcs.config.schema import MissionConfig
from gcs.control.density import GridDensity
from gcs.control.region import ConvexRegion
from gcs.lab.harness import VirtualMission
from gcs.mission.types import Phase
from gcs.station.ground_station import GroundStation
from gcs.web.history import ChartHistory, EventFeed
from gcs.web.scene import build_scene, sample_density, scene_from_dict
from gcs.web.view_model import build_frame

CONFIG_DIR = Path(__file__).resolve().parents[2] / "config"


@pytest.fixture(scope="module")
def demo_cfg() -> MissionConfig:
    return load_config(CONFIG_DIR / "demo-3.yaml")


def _mapping() -> dict[str, Any]:
    return copy.deepcopy(yaml.safe_load((CONFIG_DIR / "demo-3.yaml").read_text()))


# ----------------------------------------------------------------------------- scene
def test_scene_holds_the_region_bases_access_points_and_voltages(demo_cfg: MissionConfig) -> None:
    scene = build_scene(demo_cfg)
    assert json.loads(json.dumps(scene)) == scene  # JSON-ready as it is
    corners = sorted(tuple(c) for c in scene["region_ned_m"])
    assert corners == [(0.0, 0.0), (0.0, 4.854), (3.236, 0.0), (3.236, 4.854)]
    assert scene["region_area_m2"] == pytest.approx(3.236 * 4.854)
    assert [v["system_id"] for v in scene["vehicles"]] == [1, 2, 3]
    assert [v["autopilot"] for v in scene["vehicles"]] == ["arducopter", "arducopter", "px4"]
    assert scene["vehicles"][2]["base_ned_m"] == [4.236, 2.427] and scene["vehicles"][1]["access_ned_m"] == [1.618, 4.854]
    (s, w), (n, e) = scene["bounds_ned_m"]
    assert (s, w, n, e) == (-1.0, 0.0, 4.236, 5.854)  # the bases lie outside Q
    assert (scene["sensor_radius_m"], scene["v_s_v"], scene["v_empty_v"]) == (1.0, 11.0, 9.9)
    assert scene["density"] == {"kind": "uniform"}
    assert scene_from_dict(json.loads(json.dumps(scene))) == scene


def test_gaussian_density_samples_match_the_closed_form() -> None:
    data = _mapping()
    bumps = [((1.0, 1.2), 0.6, 2.0), ((2.5, 3.8), 0.9, 1.0)]
    data["density"] = {"kind": "gaussian", "floor": 0.05,
                       "components": [{"centre_ned_m": list(c), "sigma_m": s, "weight": w} for c, s, w in bumps]}
    cfg = parse_config(data, CONFIG_DIR)
    d = build_scene(cfg)["density"]
    assert d["kind"] == "gaussian" and d["cols"] == 64 and d["rows"] == math.ceil(3.236 / (4.854 / 64))
    cell = d["cell_m"]
    assert cell == pytest.approx(4.854 / 64)
    values = np.array(d["values"]).reshape(d["rows"], d["cols"])
    rng = np.random.default_rng(5)
    expected_max = 0.0
    raw = np.zeros((d["rows"], d["cols"]))
    for r in range(d["rows"]):
        for c in range(d["cols"]):
            q = (d["origin_ned_m"][0] + (r + 0.5) * cell, d["origin_ned_m"][1] + (c + 0.5) * cell)
            raw[r, c] = 0.05 + sum(w * math.exp(-math.dist(q, cc) ** 2 / (2 * s * s)) for cc, s, w in bumps)
            expected_max = max(expected_max, raw[r, c])
    assert d["phi_max"] == pytest.approx(expected_max, rel=1e-12)
    assert d["phi_min"] == pytest.approx(raw.min(), rel=1e-12)
    for r, c in rng.integers(0, (d["rows"], d["cols"]), size=(40, 2)):
        assert values[r, c] == pytest.approx(raw[r, c] / expected_max, abs=6e-5)  # 4 decimals
    peak = np.unravel_index(np.argmax(values), values.shape)
    assert math.dist((d["origin_ned_m"][0] + (peak[0] + 0.5) * cell, d["origin_ned_m"][1] + (peak[1] + 0.5) * cell),
                     bumps[0][0]) < cell  # the brightest cell is at the tallest bump


def test_grid_density_samples_reproduce_a_linear_field() -> None:
    # bilinear interpolation of a plane is the plane: samples inside the outermost centres are exact
    region = ConvexRegion([[0.0, 0.0], [0.0, 4.0], [2.0, 4.0], [2.0, 0.0]])
    cell_m, origin = 0.5, (-1.0, -1.0)
    rows, cols = 10, 14
    north = origin[0] + (np.arange(rows) + 0.5) * cell_m
    east = origin[1] + (np.arange(cols) + 0.5) * cell_m
    plane = lambda n, e: 1.0 + 0.5 * n + 0.25 * e  # noqa: E731
    grid = GridDensity(origin, cell_m, plane(north[:, None], east[None, :]))
    d = sample_density(grid, region, cells=8)
    assert (d["rows"], d["cols"], d["cell_m"]) == (4, 8, 0.5)
    top = plane(2.0 - 0.25, 4.0 - 0.25)
    assert d["phi_max"] == pytest.approx(top)
    for k, value in enumerate(d["values"]):
        r, c = divmod(k, d["cols"])
        assert value * d["phi_max"] == pytest.approx(plane(0.25 + 0.5 * r, 0.25 + 0.5 * c), abs=1e-3)


@pytest.mark.parametrize(("field", "change", "message"), [
    ("version", 99, "version: scene version 99"),
    ("region_ned_m", [[0, 0], [1, 1]], "region_ned_m:"),
    ("vehicles", [], "vehicles:"),
    ("v_s_v", "high", "v_s_v: a number"),
])
def test_a_bad_scene_file_is_refused_naming_the_field(demo_cfg: MissionConfig, field: str, change: Any,
                                                      message: str) -> None:
    scene = build_scene(demo_cfg)
    scene[field] = change
    with pytest.raises(ValueError, match=message):
        scene_from_dict(scene)


# ----------------------------------------------------------------------------- frames
@pytest.fixture(scope="module")
def flying(demo_cfg: MissionConfig) -> tuple[VirtualMission, dict[str, Any], dict[str, Any]]:
    """demo-3 flown until both field vehicles cover and 10 s more; the frame built right after the
    tick that wrote the latest metrics row, with that row."""
    vm = VirtualMission(demo_cfg)
    state: dict[str, Any] = {}

    def watch(station: GroundStation, now_s: float) -> bool:
        rows = station.take_metrics()
        station.take_events()
        covering = all(station.planner.vehicle(s).phase == Phase.COVER for s in (1, 2))
        if covering and "since" not in state:
            state["since"] = now_s
        if rows and "since" in state and now_s >= state["since"] + 10.0:
            state["row"], state["frame"] = rows[-1], build_frame(station, now_s)
            return True
        return False

    vm.run(200.0, watch)
    assert "frame" in state, "the field vehicles never covered"
    return vm, state["frame"], state["row"]


def test_frame_positions_are_the_simulators_within_one_telemetry_period(flying: Any, demo_cfg: MissionConfig) -> None:
    vm, frame, _ = flying
    assert json.loads(json.dumps(frame)) == frame
    for v, cfg_v in zip(frame["vehicles"], demo_cfg.vehicles):
        sim = vm.vehicles[v["system_id"]]
        truth = (cfg_v.base_ned_m[0] + sim.state.pos_ned_m[0], cfg_v.base_ned_m[1] + sim.state.pos_ned_m[1])
        speed = math.hypot(*sim.state.vel_ned_m_s[:2])
        # the telemetry is at most one period (0.1 s) old; GLOBAL_POSITION_INT's 1e-7 degrees are ~1.1 cm
        assert math.dist((v["north_m"], v["east_m"]), truth) <= speed * 0.1 + 0.012, v
        assert v["position_age_s"] <= 0.1 + 1e-9 and v["position_time_boot_ms"] > 0
        assert v["link_alive"] and v["link_age_s"] <= 1.0


def test_frame_agrees_with_the_metrics_row_of_its_tick(flying: Any) -> None:
    vm, frame, row = flying
    assert frame["metrics_t_s"] == row["t_s"] == frame["tick_t_s"]
    assert frame["coverage"] == row["coverage"] and frame["e_c"] == row["e_c"]
    for v, r in zip(frame["vehicles"], row["vehicles"]):
        assert v["system_id"] == r["system_id"] and v["phase"] == r["phase"]
        for key in ("voltage_v", "v_crit_v", "alpha"):
            assert v[key] == pytest.approx(r[key], abs=6e-5), key
    phases = [v["phase"] for v in frame["vehicles"]]
    assert phases == ["cover", "cover", "standby"]
    assert frame["vehicles"][2]["cell"] is None and frame["vehicles"][2]["north_m"] == pytest.approx(4.236, abs=0.05)
    assert frame["mission"]["state"] == "running" and not frame["mission"]["launches_held"]
    assert frame["counters"]["invariants"]["total"] == 0
    assert frame["counters"]["mission"]["launches"] == 2
    assert set(frame["counters"]["rejected"]) == set(vm.station.rejection_counters())


def test_coverage_shown_is_the_area_of_the_discs_in_q(flying: Any, demo_cfg: MissionConfig) -> None:
    """Monte Carlo over Q of the union of the flying vehicles' sensor discs at the row's positions."""
    _, frame, row = flying
    centres = np.array([[v["north_m"], v["east_m"]] for v in row["vehicles"] if v["phase"] == "cover"])
    rng = np.random.default_rng(11)
    q = rng.uniform((0.0, 0.0), (3.236, 4.854), size=(200_000, 2))
    inside = (np.linalg.norm(q[:, None, :] - centres[None, :, :], axis=2) <= demo_cfg.control.sensor_radius_m).any(axis=1)
    assert frame["coverage"] == pytest.approx(inside.mean(), abs=4e-3)
    assert 0.3 < frame["coverage"] < 0.41  # two unit discs in a 3.236 x 4.854 m rectangle: at most 0.40


def test_cells_are_the_voronoi_cells_of_the_covering_vehicles(flying: Any, demo_cfg: MissionConfig) -> None:
    vm, frame, _ = flying
    snap = vm.station.last_snapshot
    assert snap is not None
    gens = [(v["system_id"], np.array(v["cell"]).reshape(-1, 2)) for v in frame["vehicles"] if v["cell"] is not None]
    assert [s for s, _ in gens] == [1, 2]
    x = {s: snap.positions_ned_m[snap.index_of(s)] for s, _ in gens}  # the tick's generators
    area = 0.0
    for s, cell in gens:
        n, e = cell[:, 0], cell[:, 1]
        area += 0.5 * abs(np.dot(n, np.roll(e, -1)) - np.dot(e, np.roll(n, -1)))
        for corner in cell:  # each corner is at least as close to its own generator as to any other
            own = np.linalg.norm(corner - x[s])
            assert all(own <= np.linalg.norm(corner - x[o]) + 1e-3 for o in x), (s, corner)
            assert demo_cfg.region.shape.contains(corner, tol_m=1e-3)
    assert area == pytest.approx(demo_cfg.region.shape.area_m2, rel=1e-3)  # the cells tile Q


def test_a_lost_vehicle_shows_its_phase_under_the_loss(demo_cfg: MissionConfig) -> None:
    station = GroundStation(demo_cfg)
    vm = station.planner.vehicle(2)
    vm.resume_phase, vm.phase = Phase.COVER, Phase.LOST
    frame = build_frame(station, 5.0)
    v = frame["vehicles"][1]
    assert (v["phase"], v["resume_phase"]) == ("lost", "cover")
    assert v["north_m"] is None and v["position_age_s"] is None and not v["link_alive"]
    assert frame["coverage"] is None and frame["mission"]["state"] == "not started"


# ----------------------------------------------------------------------------- history
def _row(t: float, coverage: float, positions: list[tuple[float, float] | None]) -> dict[str, Any]:
    return {"t_s": t, "coverage": coverage, "e_c": 2 * coverage,
            "vehicles": [{"north_m": None if p is None else p[0], "east_m": None if p is None else p[1]}
                         for p in positions]}


def test_history_sends_each_page_only_what_it_has_not_had() -> None:
    h = ChartHistory(max_points=100, trail_rows=3)
    h.add_rows([_row(float(t), t / 10, [(t, 0.0), None]) for t in range(5)])
    first = h.since(0)
    assert first is not None and first["seq"] == 5
    assert first["t"] == [0, 1, 2, 3, 4] and first["e_c"] == pytest.approx([0, 0.2, 0.4, 0.6, 0.8])
    assert first["trail_t"] == [2, 3, 4] and first["trail"][0] == [[2.0, 0.0], None]
    assert h.since(5) is None
    h.add_rows([_row(5.0, 0.5, [(5, 1.0), (1, 1)])])
    delta = h.since(5)
    assert delta is not None and delta["t"] == [5] and delta["trail"] == [[[5.0, 1.0], [1.0, 1.0]]]


def test_history_thins_old_points_but_keeps_the_newest_and_every_seq() -> None:
    h = ChartHistory(max_points=10, trail_rows=2)
    h.add_rows([_row(float(t), 0.1, [None]) for t in range(11)])
    assert len(h) <= 10 and h.seq == 11
    full = h.since(0)
    assert full is not None and full["t"][-5:] == [6, 7, 8, 9, 10] and full["t"][0] == 0
    assert full["t"] == sorted(full["t"])
    later = h.since(9)
    assert later is not None and later["t"] == [9, 10]


def test_event_feed_gives_the_newest_events_after_a_seq() -> None:
    feed = EventFeed(max_events=5)
    feed.add([{"t_s": float(i), "event": "phase"} for i in range(8)])
    assert [e["t_s"] for e in feed.since(0)] == [3, 4, 5, 6, 7]  # only 5 kept
    assert [e["t_s"] for e in feed.since(6)] == [6, 7]  # seq 7 and 8
    assert [e["t_s"] for e in feed.since(0, limit=2)] == [6, 7]
    assert feed.since(8) == []
