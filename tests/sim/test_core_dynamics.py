"""vehicle_sim/physics/dynamics.py: first-order tracking against its closed form, limits, ground, noise."""

from __future__ import annotations

import ast
import math
import random
from dataclasses import replace
from pathlib import Path

import pytest

from vehicle_sim.params import DynamicsParams
from vehicle_sim.physics import dynamics as dyn
from vehicle_sim.physics.dynamics import Command, CommandKind, DynState

P = DynamicsParams(max_accel_m_s2=100.0)   # effectively unsaturated unless a test says otherwise
AIR = DynState(pos_ned_m=(0.0, 0.0, -5.0), on_ground=False)


def _run(state: DynState, cmd: Command, t_s: float, dt_s: float, params: DynamicsParams = P,
         rng: random.Random | None = None) -> DynState:
    for _ in range(int(round(t_s / dt_s))):
        state = dyn.step(state, cmd, dt_s, params, rng)
    return state


@pytest.mark.parametrize("dt_s", [0.02, 0.1, 0.5])
def test_velocity_tracking_matches_the_first_order_closed_form(dt_s: float) -> None:
    cmd = Command(CommandKind.VELOCITY, (2.0, -1.0, 0.5))
    tau = P.time_constant_s
    t = 1.5
    s = _run(AIR, cmd, t, dt_s)
    e = math.exp(-t / tau)
    for axis, vc in enumerate(cmd.vel_ned_m_s):
        assert s.vel_ned_m_s[axis] == pytest.approx(vc * (1.0 - e), abs=1e-9)
        x = vc * (t - tau * (1.0 - e))
        assert s.pos_ned_m[axis] - AIR.pos_ned_m[axis] == pytest.approx(x, abs=1e-9)


def test_acceleration_limit_caps_the_velocity_change() -> None:
    params = DynamicsParams(max_accel_m_s2=2.0)
    s = dyn.step(AIR, Command(CommandKind.VELOCITY, (5.0, 0.0, 0.0)), 0.1, params)
    assert s.vel_ned_m_s[0] == pytest.approx(0.2)
    assert s.accel_ned_m_s2[0] == pytest.approx(2.0)


def test_speed_limits_horizontal_and_vertical() -> None:
    params = DynamicsParams(max_speed_xy_m_s=3.0, max_speed_up_m_s=1.0, max_speed_down_m_s=0.5)
    s = _run(AIR, Command(CommandKind.VELOCITY, (10.0, 10.0, -10.0)), 5.0, 0.1, params)
    assert math.hypot(*s.vel_ned_m_s[:2]) == pytest.approx(3.0, abs=1e-3)
    assert s.vel_ned_m_s[2] == pytest.approx(-1.0, abs=1e-3)
    s = _run(AIR, Command(CommandKind.VELOCITY, (0.0, 0.0, 10.0)), 3.0, 0.1, params)
    assert s.vel_ned_m_s[2] == pytest.approx(0.5, abs=1e-3)
    limited = Command(CommandKind.VELOCITY, (5.0, 0.0, 0.0), speed_xy_m_s=1.0)
    assert _run(AIR, limited, 5.0, 0.1).vel_ned_m_s[0] == pytest.approx(1.0, abs=1e-3)


def test_position_hold_converges_and_stays() -> None:
    moving = replace(AIR, vel_ned_m_s=(2.0, 0.0, 0.0))
    cmd = Command(CommandKind.POSITION, pos_ned_m=(1.0, 2.0, -3.0))
    s = _run(moving, cmd, 15.0, 0.1)
    assert s.pos_ned_m == pytest.approx((1.0, 2.0, -3.0), abs=1e-3)
    assert max(abs(v) for v in s.vel_ned_m_s) < 1e-3


def test_ground_contact() -> None:
    ground = DynState()
    idle = Command(CommandKind.VELOCITY, (1.0, 0.0, 0.0))
    s = _run(ground, idle, 2.0, 0.1)
    assert s.on_ground and s.pos_ned_m == (0.0, 0.0, 0.0)           # no climb demand: stays put
    down = _run(AIR, Command(CommandKind.VELOCITY, (0.0, 0.0, 1.5)), 10.0, 0.1)
    assert down.on_ground and down.pos_ned_m[2] == 0.0 and down.vel_ned_m_s == (0.0, 0.0, 0.0)
    up = _run(ground, Command(CommandKind.VELOCITY, (0.0, 0.0, -1.0)), 2.0, 0.1)
    assert not up.on_ground and up.pos_ned_m[2] < -1.0


def test_motors_off_falls_to_the_ground() -> None:
    s = AIR
    lowest = 0.0
    for _ in range(40):
        s = dyn.step(s, Command(CommandKind.MOTORS_OFF), 0.1, P)
        lowest = max(lowest, s.pos_ned_m[2])
    assert s.on_ground and s.pos_ned_m[2] == 0.0 and lowest <= 0.0
    assert dyn.step(s, Command(CommandKind.MOTORS_OFF), 0.1, P) == replace(s, accel_ned_m_s2=(0.0, 0.0, 0.0))


def test_yaw_turns_at_the_rate_limit() -> None:
    cmd = Command(CommandKind.VELOCITY, yaw_rad=math.pi / 2)
    s = dyn.step(AIR, cmd, 0.5, P)
    assert s.yaw_rad == pytest.approx(P.max_yaw_rate_rad_s * 0.5)
    s = _run(s, cmd, 2.0, 0.1)
    assert s.yaw_rad == pytest.approx(math.pi / 2)


def test_noise_is_seeded() -> None:
    noisy = DynamicsParams(gust_std_m_s=0.5, position_noise_m_sqrt_s=0.05)
    hold = Command(CommandKind.POSITION, pos_ned_m=AIR.pos_ned_m)
    a = _run(AIR, hold, 10.0, 0.1, noisy, random.Random(1))
    b = _run(AIR, hold, 10.0, 0.1, noisy, random.Random(1))
    c = _run(AIR, hold, 10.0, 0.1, noisy, random.Random(2))
    assert a == b and a != c
    assert 0.0 < math.dist(a.pos_ned_m, AIR.pos_ned_m) < 2.0       # disturbed, held nearby
    quiet = _run(AIR, hold, 10.0, 0.1, noisy, None)
    assert quiet.pos_ned_m == pytest.approx(AIR.pos_ned_m)


def test_step_returns_a_new_state_and_leaves_inputs_alone() -> None:
    cmd = Command(CommandKind.VELOCITY, (1.0, 0.0, 0.0))
    before = (AIR, cmd)
    new = dyn.step(AIR, cmd, 0.1, P)
    assert (AIR, cmd) == before and new is not AIR
    assert dyn.step(AIR, cmd, 0.0, P) is AIR


@pytest.mark.parametrize("module", ["dynamics.py", "battery.py"])
def test_pure_modules_import_no_io_and_no_mavlink(module: str) -> None:
    tree = ast.parse((Path(__file__).resolve().parents[2] / "vehicle_sim" / "physics" / module).read_text())
    imported = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            imported |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            imported.add((node.module or "").split(".")[0])
    assert imported <= {"__future__", "math", "random", "dataclasses", "enum", "typing", "vehicle_sim"}
