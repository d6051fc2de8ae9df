"""Soak: the persistent mission (config/persistent-7.yaml) for 24 simulated hours with every fault
of issue 6 injected at random (seeded), on the virtual clock (``gcs.simharness.VirtualMission``:
the real ground station and the simulated fleet exchanging MAVLink bytes, no sockets).

Faults (drawn from ``--seed``):
- link knobs per vehicle (``vehicle_sim.faults.Faults``): datagram loss 10% or 30%, delay 200 ms
  with 100 ms jitter, duplication and reordering (20% each), on both directions;
- telemetry blackouts of 10 s, about one per vehicle per ``--blackout-every-h`` hours;
- one vehicle silent for good (a crash / dead radio) somewhere in the middle of the run;
- in-air autopilot reboots (``SimVehicle.reboot``), about ``--reboots-per-h`` per hour fleet-wide;
- one worn pack (capacity -25% against the ground model) and one voltage sensor biased +0.3 V;
- voltage spikes and dropouts in BATTERY_STATUS (single samples, ``--glitch-prob`` per frame).

The mission's cycle limit is lifted and its duration set to the soak's span, so it keeps going
until then and ends with everyone returning home; the run stops once every vehicle still heard
from is on the ground (the silent one is never heard again, so the mission itself never reports
``finished``). Prints a line per simulated hour, then dockings
attempted/succeeded, fail-safe activations, invariant violations (must be 0), vehicles lost and
wall time; the last line is one JSON object (``sim_hours``, ``dockings``, ``dockings_ok``,
``failsafe``, ``violations``, ``wall_s`` and more).

Usage: ``python benchmarks/soak.py [--hours 24] [--seed 1] [--config config/persistent-7.yaml]``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import random
import sys
import time
from collections import Counter
from collections.abc import Callable
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from gcs.config.loader import load_config  # noqa: E402
from gcs.config.schema import MissionConfig, SimVehicleConfig  # noqa: E402
from gcs.lab.harness import VirtualMission  # noqa: E402
from gcs.mission.types import GROUND_PHASES, Phase  # noqa: E402
from gcs.station.ground_station import GroundStation  # noqa: E402
from vehicle_sim.faults import Faults  # noqa: E402
from vehicle_sim.mavframe import FrameEncoder, mavlink, new_parser  # noqa: E402

BLACKOUT_S = 10.0
WORN_CAPACITY_SCALE = 0.75
SENSOR_BIAS_V = 0.3
MSG_ID_BATTERY_STATUS = 147
END_GRACE_S = 1800.0
"""After the mission's end, time for every vehicle to come home (mission seconds)."""
COUNTED_EVENTS = ("link_lost", "link_back", "link_reboot", "mode_reasserted", "lost_slot_released",
                  "fault", "command_failed", "invariant_violation", "voltage_disagreement", "failsafe")


@dataclasses.dataclass(frozen=True)
class SoakPlan:
    """Every fault of one soak run, drawn from its seed (times in mission seconds)."""

    faults: dict[int, Faults]
    worn: int
    biased: int
    silent: int
    silent_after_s: float
    reboots_s: tuple[float, ...]
    glitch_prob: float

    def describe(self) -> dict[str, Any]:
        return {"worn_pack": self.worn, "biased_sensor": self.biased, "silent": self.silent,
                "silent_after_s": round(self.silent_after_s, 1), "reboots_planned": len(self.reboots_s),
                "links": {sid: {k: v for k, v in dataclasses.asdict(f).items()
                                if k in ("loss_prob", "delay_s", "jitter_s", "duplicate_prob", "reorder_prob")
                                and v} | {"blackouts": len(f.blackout_windows_s)}
                          for sid, f in self.faults.items()}}


def draw_plan(ids: list[int], duration_s: float, rng: random.Random, blackout_every_h: float,
              reboots_per_h: float, glitch_prob: float) -> SoakPlan:
    """Assign the faults to vehicles and times."""
    worn, biased, silent = rng.sample(ids, 3)
    link_kinds: list[dict[str, Any]] = [
        {"loss_prob": 0.10}, {"loss_prob": 0.30}, {"delay_s": 0.2, "jitter_s": 0.1},
        {"duplicate_prob": 0.2, "reorder_prob": 0.2, "reorder_window_s": 0.3}, {}]
    faults = {}
    for sid in ids:
        n_blackouts = max(0, round(rng.expovariate(1.0) * duration_s / 3600.0 / blackout_every_h))
        starts = sorted(rng.uniform(60.0, max(61.0, duration_s - BLACKOUT_S)) for _ in range(n_blackouts))
        windows = tuple((s, s + BLACKOUT_S) for s in starts)
        faults[sid] = Faults(**rng.choice(link_kinds), blackout_windows_s=windows,
                             silent_after_s=None)
    if not any(f.blackout_windows_s for f in faults.values()):  # a short run still gets one
        sid, start_s = rng.choice(ids), rng.uniform(60.0, max(61.0, duration_s - BLACKOUT_S))
        faults[sid] = dataclasses.replace(faults[sid], blackout_windows_s=((start_s, start_s + BLACKOUT_S),))
    silent_after_s = rng.uniform(0.3, 0.7) * duration_s
    faults[silent] = dataclasses.replace(faults[silent], silent_after_s=silent_after_s)
    n_reboots = max(1, round(reboots_per_h * duration_s / 3600.0))
    reboots = tuple(sorted(rng.uniform(300.0, duration_s) for _ in range(n_reboots)))
    return SoakPlan(faults, worn, biased, silent, silent_after_s, reboots, glitch_prob)


def soak_config(base: MissionConfig, plan: SoakPlan, duration_s: float) -> MissionConfig:
    """The persistent mission without a cycle limit, for ``duration_s``, with the battery faults."""
    packs = dict(base.sim.vehicles)
    for sid in (plan.worn, plan.biased):
        packs.setdefault(sid, SimVehicleConfig())
    packs[plan.worn] = dataclasses.replace(packs[plan.worn], capacity_scale=WORN_CAPACITY_SCALE)
    packs[plan.biased] = dataclasses.replace(packs[plan.biased], voltage_bias_v=SENSOR_BIAS_V)
    return dataclasses.replace(base, mission=dataclasses.replace(base.mission, cycles=None, duration_s=duration_s),
                               sim=dataclasses.replace(base.sim, vehicles=packs))


class VoltageGlitches:
    """Wraps a SimVehicle: single BATTERY_STATUS samples spiked (+1.5 V) or dropped out (cells at
    half their voltage), each with probability ``prob``; the rest of the vehicle is untouched."""

    def __init__(self, vehicle: Any, prob: float, rng: random.Random) -> None:
        self._vehicle, self._prob, self._rng = vehicle, prob, rng
        self._parser = new_parser()
        self._enc = FrameEncoder(vehicle.system_id, 1)
        self.spikes = self.dropouts = 0

    def __getattr__(self, name: str) -> Any:
        return getattr(self._vehicle, name)

    def receive(self, datagram: bytes, now_s: float) -> None:
        self._vehicle.receive(datagram, now_s)

    def advance(self, now_s: float) -> list[bytes]:
        out = self._vehicle.advance(now_s)
        for k, frame in enumerate(out):
            if (frame[0] == 0xFD and int.from_bytes(frame[7:10], "little") == MSG_ID_BATTERY_STATUS
                    and self._rng.random() < self._prob):
                msg = self._parser.parse_char(frame)
                if msg is None:
                    continue
                cells = [c for c in msg.voltages if c != 0xFFFF]
                spike = self._rng.random() < 0.5
                self.spikes += spike
                self.dropouts += not spike
                new = [min(0xFFFE, c + 500) if spike else c // 2 for c in cells]
                voltages = new + [0xFFFF] * (10 - len(new))
                out[k] = self._enc.encode(mavlink.MAVLink_battery_status_message, msg.id, msg.battery_function,
                                          msg.type, msg.temperature, voltages, msg.current_battery,
                                          msg.current_consumed, msg.energy_consumed, msg.battery_remaining,
                                          msg.time_remaining, msg.charge_state, list(msg.voltages_ext),
                                          msg.mode, msg.fault_bitmask)
        return out


def run_soak(hours: float, seed: int, config: Path, blackout_every_h: float, reboots_per_h: float,
             glitch_prob: float, progress: Callable[[str], None]) -> dict[str, Any]:
    """One soak run; returns its summary."""
    rng = random.Random(seed)
    base = load_config(config)
    duration_s = hours * 3600.0
    plan = draw_plan([v.system_id for v in base.vehicles], duration_s, rng, blackout_every_h, reboots_per_h,
                     glitch_prob)
    cfg = soak_config(base, plan, duration_s)
    vm = VirtualMission(cfg, faults=plan.faults)
    glitches = {}
    for sid, link in vm.fleet.links.items():
        glitches[sid] = VoltageGlitches(link.vehicle, glitch_prob, random.Random(seed * 1000 + sid))
        link.vehicle = glitches[sid]  # type: ignore[assignment]
    progress(f"soak: {hours:g} h of {config.name}, seed {seed}: {json.dumps(plan.describe())}")

    counts: Counter[str] = Counter()
    reboots = list(plan.reboots_s)
    reboots_done: list[tuple[float, int]] = []
    state = {"next_report_s": 3600.0}
    wall0 = time.perf_counter()

    def on_tick(station: GroundStation, now_s: float) -> bool:
        """Count events, inject reboots, report hourly; True (stop) once the mission has ended
        and every vehicle still heard from is on the ground (a silent one never is)."""
        for event in station.take_events():
            kind = event["event"]
            if kind in COUNTED_EVENTS:
                counts[kind] += 1
        station.take_metrics()
        while reboots and now_s >= reboots[0]:
            reboots.pop(0)
            flying = [sid for sid, sim in vm.vehicles.items() if not sim.landed and sid != plan.silent]
            if flying:
                sid = rng.choice(flying)
                vm.vehicles[sid].reboot(now_s)
                reboots_done.append((now_s, sid))
        if now_s >= state["next_report_s"]:
            state["next_report_s"] += 3600.0
            c = station.planner.counters()
            progress(f"  t={now_s / 3600.0:5.1f} h  wall {time.perf_counter() - wall0:7.0f} s  dockings "
                     f"{c['dockings_succeeded']}/{c['dockings_attempted']}  failsafe {c['failsafe_activations']}  "
                     f"violations {station.invariants.total}  reboots {len(reboots_done)}  "
                     f"link_lost {counts['link_lost']}")
        mission = station.planner
        return mission.ending and all(vm_.phase in GROUND_PHASES for vm_ in mission.vehicles
                                      if vm_.phase != Phase.LOST)

    vm.run(duration_s + END_GRACE_S, on_tick)
    wall_s = time.perf_counter() - wall0
    station = vm.station
    on_tick(station, vm.now_s)
    c = station.planner.counters()
    phases = {vm_.system_id: vm_.phase for vm_ in station.planner.vehicles}
    sims = vm.vehicles
    return {
        "sim_hours": round(vm.now_s / 3600.0, 3), "seed": seed, "finished": station.finished,
        "home": sorted(sid for sid, p in phases.items() if p in GROUND_PHASES),
        "dockings": c["dockings_attempted"], "dockings_ok": c["dockings_succeeded"],
        "failsafe": c["failsafe_activations"], "launches": c["launches"], "swaps": c["swaps"],
        "violations": station.invariants.total, "invariants": station.invariants.summary(),
        "vehicles_lost": sorted(sid for sid, p in phases.items() if p == Phase.LOST),
        "crashed_in_air": sorted(sid for sid, s in sims.items() if s.counters.depletions_in_air),
        "faulted": sorted(sid for sid, p in phases.items() if p == Phase.FAULTED),
        "reboots": len(reboots_done), "glitches": sum(g.spikes + g.dropouts for g in glitches.values()),
        "events": dict(counts), "wall_s": round(wall_s, 1),
        "sim_per_wall": round(vm.now_s / wall_s, 1) if wall_s > 0 else None,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--hours", type=float, default=24.0, help="simulated hours of mission (default 24)")
    parser.add_argument("--seed", type=int, default=1, help="draws every fault (default 1)")
    parser.add_argument("--config", type=Path, default=ROOT / "config" / "persistent-7.yaml")
    parser.add_argument("--blackout-every-h", type=float, default=4.0,
                        help="mean hours between 10 s blackouts of one vehicle (default 4)")
    parser.add_argument("--reboots-per-h", type=float, default=1.0, help="in-air reboots per hour, fleet-wide")
    parser.add_argument("--glitch-prob", type=float, default=0.002,
                        help="probability of a voltage spike/dropout per BATTERY_STATUS frame")
    args = parser.parse_args(argv)
    if not args.hours > 0:
        parser.error("--hours must be > 0")
    summary = run_soak(args.hours, args.seed, args.config, args.blackout_every_h, args.reboots_per_h,
                       args.glitch_prob, lambda line: print(line, flush=True))
    print(f"dockings attempted/succeeded: {summary['dockings']}/{summary['dockings_ok']}")
    print(f"fail-safe activations: {summary['failsafe']}")
    print(f"invariant violations: {summary['violations']} {summary['invariants']}")
    print(f"vehicles lost: {summary['vehicles_lost']} (crashed in air: {summary['crashed_in_air']}, "
          f"faulted: {summary['faulted']})")
    print(f"wall time: {summary['wall_s']:.1f} s for {summary['sim_hours']:.2f} simulated hours "
          f"({summary['sim_per_wall']}x)")
    print(json.dumps(summary, separators=(",", ":")))
    return 0 if summary["violations"] == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
