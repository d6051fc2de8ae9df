"""The persistent mission on three real ArduCopter SITL instances (config/sitl-3.yaml: two cover,
one waits docked), launched by the project's launcher and flown by ``gcs run``, at each speedup
of ``SITL_SPEEDUPS``.

The instances' packs hold whatever ``SIM_BATT_VOLTAGE`` says, so the bench forces what a pack
does: a ramp below v_s (a low-voltage return), a step below v_crit (the fail-safe), and the
charged voltage again at the base (the swap). The ramp follows the ground's own battery model at
a few model seconds per second: a pack the station measures draining much faster than its model
(a step, a fast ramp) raises v_crit with the measured rate (``gcs.battery.health``) and ends in the
fail-safe instead. So vehicle 1 starts its first sortie on a part-used pack (set during its
launch, before the station measures its discharge) and is ramped from there. Every verdict comes from the run's events, metrics
and tlog; deadlines are mission seconds (the station's clock, at the instances' speedup).
"""

from __future__ import annotations

import signal
import subprocess
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
from sitl_helpers import (
    ARDUCOPTER_MODES,
    SitlMission,
    covering,
    first,
    phase_at,
    sitl_mission,
    speedups,
    tlog_messages,
)

pytestmark = [pytest.mark.sitl, pytest.mark.timeout(1800)]

COVER_BY_S = 240.0
"""Mission seconds by which vehicles 1 and 2 cover: SITL boot and EKF (~30 s), the failsafe setup,
two launches 10 s apart, the climb and the transit (about 70 s when the CPU keeps up)."""
STAGE_S = 120.0
"""Mission seconds each later stage (a return and landing, a swap, a relaunch) has."""
PART_USED_V = 11.1
"""Vehicle 1's pack from its first launch: alpha(11.1) = 0.73, covering (F^-1: 844 model s)."""
RAMP_FLOOR_V = 10.65
"""Where the ramp stops at the latest: alpha(10.65) = 0.03, above v_crit (~10.35 V; ~10.45 V at the
ramp's measured 2 model s per s). The ramp stops earlier, once the vehicle leaves the field: at a
voltage that stops falling the blended target stays alpha |C - x_E| from the access point, and a
return completes only once alpha is below ~0.1 (10.78 V)."""
RAMP_STEP_V = 0.05
RAMP_STEP_S = 7.0
"""F^-1(11.1) -> F^-1(10.65): 122 model s in ~63 mission s, a pack ~2x faster than the model."""
FAILSAFE_MARGIN_V = 0.15
"""The step goes this far below the vehicle's v_crit (and stays above v_empty and BATT_LOW_VOLT, 9.9 V)."""


@pytest.fixture(params=speedups(), ids=lambda s: f"x{s:g}")
def run(request: pytest.FixtureRequest, arducopter_bin: Path, tmp_path: Path,
        spawn: Callable[..., subprocess.Popen[str]]) -> Iterator[SitlMission]:
    yield from sitl_mission(tmp_path, arducopter_bin, float(request.param), spawn)


def _ramp(run: SitlMission, system_id: int, from_v: float, to_v: float, after_s: float) -> float:
    """SIM_BATT_VOLTAGE down from ``from_v`` towards ``to_v``, RAMP_STEP_V every RAMP_STEP_S of mission
    time, until the vehicle leaves the field (phase exit after ``after_s``); the last voltage set."""
    bench, v = run.bench(system_id), from_v
    while v > to_v + 1e-6 and phase_at(run.events(), system_id, "exit", after_s) is None:
        v = round(v - RAMP_STEP_V, 3)
        bench.set_param("SIM_BATT_VOLTAGE", v)
        run.wait_mission_s(run.mission_s() + RAMP_STEP_S)
    return v


def _swap_at_base(run: SitlMission, system_id: int, after_s: float) -> float:
    """Wait for the vehicle's docking, restore the charged voltage, wait for the swap; its t_s."""
    docked = run.wait_until(f"vehicle {system_id} docks", lambda ev: phase_at(ev, system_id, "swap", after_s),
                            after_s + STAGE_S)
    run.bench(system_id).set_param("SIM_BATT_VOLTAGE", run.cfg.mission.charged_voltage_v)
    swap = run.wait_until(f"vehicle {system_id} swapped", lambda ev: first(ev, "swap", system_id, docked["t_s"]),
                          docked["t_s"] + STAGE_S)
    return float(swap["t_s"])


def test_cover_return_failsafe_swap_redeploy_and_ctrl_c(run: SitlMission) -> None:
    for sid in (1, 2):
        run.bench(sid)  # connected while the instances boot
    launch = run.wait_until("vehicle 1 launches", lambda ev: phase_at(ev, 1, "launch"), COVER_BY_S)
    run.bench(1).set_param("SIM_BATT_VOLTAGE", PART_USED_V)
    assert phase_at(run.events(), 1, "transit_in", launch["t_s"]) is None, "the launch ended before the pack was set"
    ev = run.wait_until("vehicles 1 and 2 cover", lambda ev: covering(ev) >= {1, 2}, COVER_BY_S)
    t_cover = max(phase_at(ev, sid, "cover")["t_s"] for sid in (1, 2))  # type: ignore[index]

    # a low-voltage return: vehicle 1's pack ramped below v_s
    last_v = _ramp(run, 1, PART_USED_V, RAMP_FLOOR_V, t_cover)
    returning = run.wait_until("vehicle 1 returns", lambda ev: first(ev, "returning", 1, t_cover), run.mission_s() + STAGE_S)
    assert returning["voltage_v"] < run.cfg.control.v_s_v
    run.wait_until("vehicle 1 leaves the field", lambda ev: first(ev, "docking_attempted", 1, returning["t_s"],
                                                                  reason="returned to access point"),
                   run.mission_s() + STAGE_S)
    t_swap1 = _swap_at_base(run, 1, returning["t_s"])
    ev = run.events()
    assert first(ev, "docking_succeeded", 1, returning["t_s"]) is not None
    assert first(ev, "failsafe", 1) is None  # a return on alpha, not the fail-safe
    assert first(ev, "launch", 3, t_cover) is not None  # the standby vehicle took vehicle 1's slot

    # the fail-safe: vehicle 2's pack stepped below its v_crit
    run.wait_until("vehicle 3 covers", lambda ev: 3 in covering(ev), t_swap1 + STAGE_S)
    v_crit = run.vehicle_row(2)["v_crit_v"]
    step_v = max(v_crit - FAILSAFE_MARGIN_V, run.cfg.control.v_empty_v + 0.1)
    assert step_v < v_crit
    t_step = run.mission_s()
    run.bench(2).set_param("SIM_BATT_VOLTAGE", step_v)
    fs = run.wait_until("vehicle 2 fail-safe", lambda ev: first(ev, "failsafe", 2, t_step), t_step + STAGE_S)
    assert fs["voltage_v"] <= fs["v_crit_v"]
    _swap_at_base(run, 2, fs["t_s"])

    # the redeploy: vehicle 1, swapped, takes vehicle 2's slot for its second cycle
    relaunch = run.wait_until("vehicle 1 redeployed", lambda ev: first(ev, "launch", 1, t_swap1, cycle=2), fs["t_s"] + STAGE_S)
    run.wait_until("vehicle 1 covers again", lambda ev: phase_at(ev, 1, "cover", relaunch["t_s"]), relaunch["t_s"] + STAGE_S)

    # Ctrl-C: every airborne vehicle is brought home before the service exits
    airborne = covering(run.events())
    assert airborne >= {1, 3}
    t_sigint = run.mission_s()
    run.proc.send_signal(signal.SIGINT)
    out, _ = run.proc.communicate(timeout=300)
    assert run.proc.returncode == 0, out
    ev = run.events()
    assert ev[-1]["event"] == "mission_end" and ev[-1]["reason"] == "shutdown", ev[-1]
    for sid in airborne:
        assert phase_at(ev, sid, "swap", t_sigint) is not None, f"vehicle {sid} not landed at its base"

    # metrics: nobody in the air below v_empty, the forced voltages seen by the station
    metrics = run.metrics()
    assert all(r["violations"] == 0 for r in metrics)
    v1 = [v["voltage_v"] for r in metrics for v in r["vehicles"] if v["system_id"] == 1 and v["voltage_v"] is not None]
    assert min(v1) <= last_v + 0.05
    # the tlog: the station heard each vehicle fly GUIDED and, at the end, disarmed
    beats = [m for m in tlog_messages(run.out / "telemetry.tlog", ("HEARTBEAT",)) if m.get_srcComponent() == 1]
    for sid in (1, 2, 3):
        mine = [m for m in beats if m.get_srcSystem() == sid]
        assert any(m.custom_mode == ARDUCOPTER_MODES["GUIDED"] and m.base_mode & 128 for m in mine), sid
        assert not mine[-1].base_mode & 128, f"vehicle {sid} still armed at the end"
    assert first(ev, "action_failed") is None, first(ev, "action_failed")
