"""The laws (SPEC §3-4): Fig. 4 decay, the singularity, shared gain, Lloyd, docking, the switch."""

from __future__ import annotations

import numpy as np
import pytest
from control_helpers import (
    RECT,
    RECT_GAUSS,
    Team,
    boundary_access_points,
    check_rate_against_fd,
    random_inside,
    run,
)

from gcs.battery.budget import travel_time_s
from gcs.common.errors import GeometryError
from gcs.control import (
    ControlInputs,
    ControlParams,
    ControlStep,
    UniformDensity,
    compute_partition,
    compute_step,
    goto_velocity,
    goto_velocity_scalar,
    saturate,
)

N = 8
V_CRIT = 10.0
VEHICLE_LIMIT_M_S = 1.0  # a real vehicle's speed limit


def fig4_team(seed: int, slope_v_s: float = -0.02) -> Team:
    """SPEC §6 Fig. 4: 8 robots at random in the rectangle, 5 above v_crit = 10 V, v_s = 11 V."""
    rng = np.random.default_rng(seed)
    x = random_inside(RECT, N, rng, margin_m=0.1)
    v = np.concatenate([rng.uniform(10.8, 12.4, 5), [9.9, 9.95, 9.8]])
    return Team(
        positions_ned_m=x,
        voltages_v=v,
        voltage_slopes_v_s=np.full(N, slope_v_s),
        access_points_ned_m=boundary_access_points(RECT, N),
        v_crit_v=np.full(N, V_CRIT),
        speed_limit_m_s=np.full(N, 1e6),  # unsaturated: the decay law itself is under test
        region=RECT,
        density=UniformDensity(),
    )


def near_cvt_team(seed: int) -> Team:
    """The Fig. 4 team with its 5 generators started 5 cm (rms) from the blended CVT."""
    team = fig4_team(seed, slope_v_s=0.0)
    x = team.positions_ned_m.copy()
    params = ControlParams(law="lloyd", kappa=2.0)  # x <- T: discrete Lloyd on the targets
    for _ in range(300):
        step = team.step_at(x, team.voltages_v, params)
        team.latch(step)
        x = x + step.velocities_ned_m_s
    gen = step.generator_indices
    rng = np.random.default_rng(seed + 1000)
    start = team.positions_ned_m.copy()
    start[gen] = x[gen] + rng.normal(0.0, 0.05, (len(gen), 2))
    fresh = fig4_team(seed, slope_v_s=-0.01)
    fresh.positions_ned_m = start
    return fresh


def test_fig4_paper_law_decays_exactly_then_hits_the_singularity() -> None:
    team = fig4_team(seed=1)
    tr = run(team, ControlParams(law="paper", eps=0.0), dt_s=4e-3, duration_s=3.0, stop_unbounded_m_s=200.0)
    # the 3 robots at or below v_crit were switched to docking (eq 20) and latched
    assert team.docking.tolist() == [False] * 5 + [True] * 3
    t = np.array(tr.t_s)
    e = np.array(tr.e_c) + np.array(tr.e_d)  # Theorem 4.2: E = E_C + E_D
    ratio = np.array(tr.ratio)
    regular = int(np.argmax(ratio < 0.05)) if np.any(ratio < 0.05) else len(ratio)
    assert t[regular - 1] > 1.0  # a real stretch of regular motion
    dev = np.abs(np.log(e[:regular] / e[0]) + t[:regular])
    assert dev.max() <= 1e-3
    check_rate_against_fd(tr, rel_tol=1e-3, upto=regular)
    # near the singularity (d_i -> 0 with e_i != 0) the unregularised speed blows past the limit
    # (after it the eps = 0 trajectory is numerically ill-posed, so only the peak is asserted)
    speed = np.array(tr.max_cover_unbounded_m_s)
    peak = int(np.argmax(speed))
    assert speed[peak] > 20.0 * VEHICLE_LIMIT_M_S
    assert ratio[peak] < 0.01
    assert speed[:regular].max() < 5.0 * VEHICLE_LIMIT_M_S  # while regular it was moderate


def test_paper_law_with_eps_and_limit_stays_bounded() -> None:
    team = fig4_team(seed=4)
    team.speed_limit_m_s = np.full(N, VEHICLE_LIMIT_M_S)
    tr = run(team, ControlParams(law="paper", eps=1e-2), dt_s=1e-2, duration_s=2.0)
    assert max(tr.max_speed_m_s) <= VEHICLE_LIMIT_M_S + 1e-12
    e = np.array(tr.e_c) + np.array(tr.e_d)
    assert e[-1] < 0.5 * e[0]  # still decaying, if slower than exp(-kappa t)
    check_rate_against_fd(tr, rel_tol=1e-2)


def test_shared_gain_from_near_a_cvt_decays_exactly_with_bounded_speed() -> None:
    team = near_cvt_team(seed=4)
    tr = run(team, ControlParams(law="shared-gain"), dt_s=0.02, duration_s=10.0)
    t = np.array(tr.t_s)
    e_c = np.array(tr.e_c)
    e = e_c + np.array(tr.e_d)
    assert t[-1] == pytest.approx(10.0)
    assert np.abs(np.log(e / e[0]) + t).max() <= 1e-3
    assert np.abs(np.log(e_c / e_c[0]) + t).max() <= 1e-3
    assert max(tr.max_cover_unbounded_m_s) <= 1.5
    check_rate_against_fd(tr, rel_tol=1e-3)


def test_lloyd_at_constant_voltage_converges_to_a_cvt() -> None:
    rng = np.random.default_rng(12)
    n = 6
    team = Team(
        positions_ned_m=random_inside(RECT, n, rng),
        voltages_v=np.full(n, 12.6),
        voltage_slopes_v_s=np.zeros(n),
        access_points_ned_m=boundary_access_points(RECT, n),
        v_crit_v=np.full(n, V_CRIT),
        speed_limit_m_s=np.full(n, 5.0),
        region=RECT,
        density=UniformDensity(),
    )
    params = ControlParams(law="lloyd", kappa=1.0)
    short = run(team, params, dt_s=0.01, duration_s=0.5)
    check_rate_against_fd(short, rel_tol=1e-3)
    tr = run(team, params, dt_s=0.25, duration_s=80.0)
    x = tr.positions[-1]
    part = compute_partition(x, RECT)
    dist = np.linalg.norm(part.centroids_ned_m - x, axis=1).max()
    assert dist < 1e-3 * RECT.diameter_m
    assert tr.e_c[-1] < 1e-4 * tr.e_c[0]


@pytest.mark.parametrize("law", ["lloyd", "shared-gain", "paper"])
def test_alpha_to_zero_sends_every_vehicle_to_its_access_point(law: str) -> None:
    rng = np.random.default_rng(13)
    n = 5
    xe = boundary_access_points(RECT, n)
    team = Team(
        positions_ned_m=random_inside(RECT, n, rng),
        voltages_v=np.full(n, 9.6),  # alpha = 1/(1 + e^14) ~ 1e-6; still above v_crit = 9.0
        voltage_slopes_v_s=np.zeros(n),
        access_points_ned_m=xe,
        v_crit_v=np.full(n, 9.0),
        speed_limit_m_s=np.full(n, 1.0),
        region=RECT,
        density=RECT_GAUSS,
    )
    # the paper law's eps slows the final approach (|u| ~ kappa |e|^3 / (2 eps) once |e|^2 < eps):
    # a small eps lets it arrive within the test's horizon
    params = ControlParams(law=law, kappa=2.0, eps=1e-8)  # type: ignore[arg-type]
    tr = run(team, params, dt_s=0.1, duration_s=12.0)
    check_rate_against_fd(tr, rel_tol=2e-2)  # coarse steps: O(dt^2) central differences
    assert not team.docking.any()
    assert np.linalg.norm(tr.positions[-1] - xe, axis=1).max() < 1e-3
    assert max(tr.max_speed_m_s) <= 1.0 + 1e-12


def docking_time(d0_m: float, tol_m: float, kappa: float, limit_m_s: float, dt_s: float) -> float:
    """Integrate the docking law of compute_step (RK4) until within tol of x_E; return the time."""
    team = Team(
        positions_ned_m=np.array([[1.5, 2.0]]),
        voltages_v=np.array([9.0]),
        voltage_slopes_v_s=np.zeros(1),
        access_points_ned_m=np.array([[1.5 - d0_m * 0.6, 2.0 - d0_m * 0.8]]),
        v_crit_v=np.array([10.0]),
        speed_limit_m_s=np.array([limit_m_s]),
        region=RECT,
        density=UniformDensity(),
        covering=np.array([False]),
        docking=np.array([True]),
    )
    params = ControlParams(law="lloyd", kappa=kappa)
    goal = team.access_points_ned_m[0]
    tr = run(
        team, params, dt_s=dt_s, duration_s=200.0 / kappa,
        stop=lambda x: bool(np.linalg.norm(x[0] - goal) <= tol_m),
    )
    dist = np.array([np.linalg.norm(p - goal) for p in tr.positions])
    k = int(np.argmax(dist <= tol_m))
    assert dist[k] <= tol_m < dist[k - 1]
    # interpolate the crossing in log-distance between samples
    f = (np.log(dist[k - 1]) - np.log(tol_m)) / (np.log(dist[k - 1]) - np.log(dist[k]))
    return tr.t_s[k - 1] + f * dt_s


@pytest.mark.parametrize("kappa", [1.0, 2.5])
def test_docking_time_matches_eq_23_without_limit(kappa: float) -> None:
    got = docking_time(3.0, 0.01, kappa, limit_m_s=1e6, dt_s=0.02)
    assert got == pytest.approx(2.0 / kappa * np.log(3.0 / 0.01), rel=0.02)


@pytest.mark.parametrize(("kappa", "limit"), [(1.0, 0.5), (2.0, 0.3)])
def test_docking_time_with_speed_limit_matches_closed_form(kappa: float, limit: float) -> None:
    d0, tol = 4.0, 0.01
    got = docking_time(d0, tol, kappa, limit_m_s=limit, dt_s=0.02)
    d_sat = 2.0 * limit / kappa
    closed = (d0 - d_sat) / limit + 2.0 / kappa * np.log(d_sat / tol)
    assert got == pytest.approx(closed, rel=0.02)
    assert got == pytest.approx(float(travel_time_s(d0, kappa, limit, tol)), rel=0.02)
    assert got > 1.1 * 2.0 / kappa * np.log(d0 / tol)  # the limit matters here


def _one_step(
    law: str, covering: list[bool], docking: list[bool], v: list[float]
) -> tuple[ControlStep, np.ndarray, np.ndarray]:
    x = np.array([[0.5, 0.5], [2.5, 4.0], [1.6, 2.5], [2.9, 1.0]])
    xe = boundary_access_points(RECT, 4)
    inp = ControlInputs(
        positions_ned_m=x,
        voltages_v=np.array(v),
        voltage_slopes_v_s=np.full(4, -0.001),
        access_points_ned_m=xe,
        covering=np.array(covering),
        docking=np.array(docking),
        v_crit_v=np.full(4, 10.0),
        speed_limit_m_s=np.array([0.2, 0.3, 0.4, 0.5]),
        region=RECT,
        density=UniformDensity(),
    )
    return compute_step(inp, ControlParams(law=law)), x, xe  # type: ignore[arg-type]


@pytest.mark.parametrize("law", ["paper", "shared-gain", "lloyd"])
def test_switch_phases_zero_rows_and_limits(law: str) -> None:
    step, x, xe = _one_step(
        law, covering=[True, True, True, False], docking=[False, False, False, False],
        v=[12.0, 9.99, 11.5, 12.0],
    )
    # vehicle 1 is covering at v <= v_crit: switched now, docking law, not a generator
    assert step.switched_to_docking.tolist() == [False, True, False, False]
    assert step.generator_indices.tolist() == [0, 2]
    assert np.isnan(step.centroids_ned_m[1]).all() and np.isnan(step.centroids_ned_m[3]).all()
    assert step.cells[1] is None and step.cells[3] is None and step.cells[0] is not None
    np.testing.assert_array_equal(step.velocities_ned_m_s[3], [0.0, 0.0])
    speeds = np.linalg.norm(step.velocities_ned_m_s, axis=1)
    assert np.all(speeds <= np.array([0.2, 0.3, 0.4, 0.5]) + 1e-12)
    u1 = step.velocities_ned_m_s[1]
    direction = (xe[1] - x[1]) / np.linalg.norm(xe[1] - x[1])
    np.testing.assert_allclose(u1 / np.linalg.norm(u1), direction, atol=1e-12)
    assert step.e_d == pytest.approx(np.sum((xe[1] - x[1]) ** 2))
    # the masses of the two generators' cells cover Q
    assert step.partition is not None and step.partition.masses.sum() == pytest.approx(RECT.area_m2)


def test_docking_vehicles_are_not_generators() -> None:
    step, x, xe = _one_step(
        "lloyd", covering=[True, False, True, True], docking=[False, True, False, False],
        v=[12.0, 10.5, 12.0, 12.0],
    )
    assert step.generator_indices.tolist() == [0, 2, 3]
    assert not step.switched_to_docking.any()
    np.testing.assert_allclose(step.velocities_ned_m_s[1], saturate(0.5 * (xe[1] - x[1]), 0.3))


def test_no_generators_gives_zero_energy() -> None:
    step, _, _ = _one_step("paper", [False] * 4, [False] * 4, [12.0] * 4)
    assert step.e_c == 0.0 and step.partition is None
    np.testing.assert_array_equal(step.velocities_ned_m_s, np.zeros((4, 2)))


def test_saturate_and_goto_keep_direction() -> None:
    u = np.array([[3.0, 4.0], [0.3, 0.4], [0.0, 0.0]])
    out = saturate(u, np.array([1.0, 1.0, 1.0]))
    np.testing.assert_allclose(out, [[0.6, 0.8], [0.3, 0.4], [0.0, 0.0]])
    g = goto_velocity(np.array([0.0, 0.0]), np.array([10.0, 0.0]), kappa=1.0, speed_limit_m_s=2.0)
    np.testing.assert_allclose(g, [2.0, 0.0])
    g = goto_velocity(np.array([0.0, 0.0]), np.array([1.0, 1.0]), kappa=1.0, speed_limit_m_s=2.0)
    np.testing.assert_allclose(g, [0.5, 0.5])


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"law": "pid"}, "unknown control law"),
        ({"kappa": 0.0}, "kappa"),
        ({"gamma": -1.0}, "gamma"),
        ({"eps": -1e-3}, "eps"),
    ],
)
def test_bad_params_raise(kwargs: dict[str, object], match: str) -> None:
    with pytest.raises(GeometryError, match=match):
        ControlParams(**kwargs)  # type: ignore[arg-type]


def test_bad_inputs_raise() -> None:
    base = dict(
        positions_ned_m=np.zeros((2, 2)) + 1.0,
        voltages_v=np.full(2, 12.0),
        voltage_slopes_v_s=np.zeros(2),
        access_points_ned_m=np.zeros((2, 2)),
        covering=np.array([True, True]),
        docking=np.array([False, False]),
        v_crit_v=np.full(2, 10.0),
        speed_limit_m_s=np.ones(2),
        region=RECT,
        density=UniformDensity(),
    )
    for key, value, match in [
        ("voltages_v", np.full(3, 12.0), "voltages_v must have shape"),
        ("access_points_ned_m", np.zeros((3, 2)), "access_points_ned_m"),
        ("docking", np.array([True, False]), "both covering and docking"),
        ("speed_limit_m_s", -np.ones(2), ">= 0"),
        ("positions_ned_m", np.full((2, 2), np.nan), "finite"),
    ]:
        with pytest.raises(GeometryError, match=match):
            compute_step(ControlInputs(**{**base, key: value}), ControlParams())  # type: ignore[arg-type]


def test_a_step_with_no_vehicles_returns_empty_arrays() -> None:
    empty = np.zeros((0, 2))
    step = compute_step(
        ControlInputs(
            positions_ned_m=empty, voltages_v=np.zeros(0), voltage_slopes_v_s=np.zeros(0),
            access_points_ned_m=empty, covering=np.zeros(0, dtype=bool), docking=np.zeros(0, dtype=bool),
            v_crit_v=np.zeros(0), speed_limit_m_s=np.zeros(0), region=RECT, density=UniformDensity(),
        ),
        ControlParams(),
    )
    assert step.velocities_ned_m_s.shape == (0, 2) and step.centroids_ned_m.shape == (0, 2)
    assert step.targets_ned_m.shape == (0, 2) and step.partition is None and step.cells == []


def test_scalar_goto_velocity_gives_the_array_bits() -> None:
    rng = np.random.default_rng(4)
    for _ in range(500):
        pos, goal = rng.normal(0, 5, 2), rng.normal(0, 5, 2)
        limit = float(rng.uniform(0.1, 3.0))
        ref = goto_velocity(pos, goal, kappa=1.3, speed_limit_m_s=limit)
        got = goto_velocity_scalar(tuple(pos.tolist()), tuple(goal.tolist()), 1.3, limit)
        assert got == tuple(ref.tolist())
