"""The setpoint function against hand computations: the go-to law unsaturated and at saturation,
the altitude hold inside and at its bounds, the NaN policy, rows and their order."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gcs.control.setpoints import (
    ALTITUDE_GAIN_1_S,
    HOLD_CLIMB_M_S,
    HOLD_VEL_NE_M_S,
    MAX_CLIMB_M_S,
    setpoint_velocities,
)

NAN = math.nan


def one(pos: tuple[float, float], goal: tuple[float, float] = (NAN, NAN), alt: float = 2.0, target: float = 2.0,
        on_law: bool = False, law: tuple[float, float] = (0.0, 0.0), kappa: float = 1.0,
        limit: float = 1.0) -> tuple[float, float, float]:
    """The setpoint of a single vehicle."""
    (vel,) = setpoint_velocities(
        [0], np.array([pos]), np.array([alt]), np.array([on_law]), np.array([law]), np.array([goal]),
        np.array([target]), np.array([limit]), kappa)
    return vel


def test_constants_are_the_documented_ones() -> None:
    assert (ALTITUDE_GAIN_1_S, MAX_CLIMB_M_S) == (1.0, 0.5)
    assert HOLD_VEL_NE_M_S == (0.0, 0.0) and HOLD_CLIMB_M_S == 0.0


def test_goto_unsaturated_is_half_kappa_times_the_error() -> None:
    # (kappa / 2)(goal - pos) = 1.0 * (0.5, -0.25): speed 0.559 < 1, sent as is
    assert one((1.0, 1.0), goal=(1.5, 0.75), kappa=2.0) == (0.5, -0.25, -0.0)


def test_goto_at_saturation_keeps_the_direction_at_the_limit() -> None:
    # (1/2)(30, 40) = (15, 20), |.| = 25 > 2: scaled to 2 * (15, 20) / 25 = (1.2, 1.6)
    north, east, _ = one((0.0, 0.0), goal=(30.0, 40.0), limit=2.0)
    assert (north, east) == pytest.approx((1.2, 1.6), rel=1e-15)
    assert math.hypot(north, east) == pytest.approx(2.0, rel=1e-15)


def test_altitude_hold_inside_and_at_its_bounds() -> None:
    assert one((0.0, 0.0), alt=2.0, target=2.3)[2] == pytest.approx(-0.3, abs=1e-15)  # climbs 0.3 m/s
    assert one((0.0, 0.0), alt=2.2, target=2.0)[2] == pytest.approx(0.2, abs=1e-15)  # descends 0.2 m/s
    assert one((0.0, 0.0), alt=0.0, target=5.0)[2] == -MAX_CLIMB_M_S  # 5 m/s asked: climb at the bound
    assert one((0.0, 0.0), alt=9.0, target=2.0)[2] == MAX_CLIMB_M_S


def test_law_velocity_is_sent_as_the_step_gave_it() -> None:
    assert one((3.0, 4.0), goal=(0.0, 0.0), on_law=True, law=(0.25, -0.5))[:2] == (0.25, -0.5)


def test_unknown_position_holds_even_on_a_law() -> None:
    assert one((NAN, 1.0), goal=(5.0, 5.0))[:2] == HOLD_VEL_NE_M_S
    assert one((1.0, NAN), on_law=True, law=(0.3, 0.3))[:2] == HOLD_VEL_NE_M_S


def test_goal_coordinate_without_a_value_is_held() -> None:
    # north held at the position: only east moves, (1/2)(5 - 1) = 2 (under the limit 10)
    assert one((1.0, 1.0), goal=(NAN, 5.0), limit=10.0)[:2] == (0.0, 2.0)
    assert one((1.0, 1.0), goal=(3.0, NAN), limit=10.0)[:2] == (1.0, 0.0)
    assert one((1.0, 1.0))[:2] == (0.0, 0.0)  # no goal at all: hold where it is


def test_unknown_altitude_does_not_climb() -> None:
    down = one((0.0, 0.0), alt=NAN, target=5.0)[2]
    assert down == -HOLD_CLIMB_M_S and math.copysign(1.0, down) == -1.0  # -0.0, as -up always is


def test_rows_pick_vehicles_in_the_order_given() -> None:
    pos = np.array([[0.0, 0.0], [10.0, 0.0], [NAN, NAN]])
    goals = np.array([[0.0, 1.0], [10.0, -1.0], [0.0, 0.0]])
    out = setpoint_velocities([2, 0, 1], pos, np.array([1.0, 2.0, NAN]), np.zeros(3, dtype=bool),
                              np.zeros((3, 2)), goals, np.array([2.0, 2.0, 2.0]), np.ones(3), 1.0)
    assert out == [(0.0, 0.0, -0.0), (0.0, 0.5, -0.5), (0.0, -0.5, -0.0)]
    assert setpoint_velocities([], pos, np.zeros(3), np.zeros(3, dtype=bool), np.zeros((3, 2)), goals,
                               np.zeros(3), np.ones(3), 1.0) == []


def test_inputs_are_not_mutated() -> None:
    pos, goals = np.array([[NAN, 1.0]]), np.array([[NAN, NAN]])
    alts = np.array([NAN])
    setpoint_velocities([0], pos, alts, np.array([False]), np.zeros((1, 2)), goals, np.array([2.0]),
                        np.array([1.0]), 1.0)
    assert np.isnan(pos[0, 0]) and np.isnan(goals).all() and np.isnan(alts[0])
