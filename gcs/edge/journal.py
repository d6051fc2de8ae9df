"""The on-disk mission journal: what a killed ground service needs to take its mission back.

The service writes the journal (JSON) after every tick that produced mission events, at most once
per tick: the planner's state (``MissionPlanner.to_dict()``: phases, cycle counts, mission
counters, timers), the station's and the invariants' counters, each slot's bound source address
(``sources``: a resumed station listens to the same addresses at once, so a restart opens no
window for a stranger to claim a slot), the number of events logged so far
(``event_seq``) and the mission time and wall time of the write. Each write is atomic: a temporary
file in the same directory is written, flushed and fsynced, then ``os.replace``d over the journal,
and the directory is fsynced, so a crash at any point leaves either the old or the new journal.

On ``--resume`` (``load_journal`` + ``resume_station``) the planner is rebuilt from the journal,
the mission clock continues from the journaled time plus the time the service was down, every
vehicle starts as LOST with its journaled phase as the phase to resume (so it is taken back by
``VehicleMission._recover`` once its telemetry arrives: mode re-asserted, or the rules for a
vehicle that landed meanwhile), and actions in flight are forgotten (nobody will answer them).
With the autopilot failsafes on, each vehicle's setup state is journaled too; resumed, a vehicle
is launched again only once its setup has run again on the ground, or, heard flying, if it was
verified before (``FailsafeSetup.resume``): a resumed airborne vehicle flies on, it is never held.
A journal of another fleet, or an unreadable one, is refused with a ``ConfigError`` naming it.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from gcs.common.errors import ConfigError
from gcs.config.schema import MissionConfig
from gcs.mission.planner import MissionPlanner
from gcs.mission.types import Observation, Phase
from gcs.station.ground_station import GroundStation, autopilot_profiles

JOURNAL_VERSION = 1


def fleet_signature(cfg: MissionConfig) -> list[dict[str, Any]]:
    """What identifies a fleet in a journal: system id, autopilot and base of every vehicle."""
    return [{"system_id": v.system_id, "autopilot": v.autopilot.value,
             "base_ned_m": [float(v.base_ned_m[0]), float(v.base_ned_m[1])]} for v in cfg.vehicles]


def write_json_atomic(path: Path, data: dict[str, Any]) -> None:
    """Replace ``path`` with ``data`` as JSON, atomically and durably (temp file, fsync, rename,
    directory fsync)."""
    write_text_atomic(path, json.dumps(data, separators=(",", ":")))  # inf/NaN as Python reads them back


def write_text_atomic(path: Path, text: str) -> None:
    """Replace ``path`` with ``text``, atomically and durably (as ``write_json_atomic``)."""
    tmp = path.with_name(f".{path.name}.tmp")
    with open(tmp, "w", encoding="utf-8") as f:
        f.write(text)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
    fd = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


@dataclass(frozen=True)
class JournalRecord:
    """One journal as read back."""

    t_s: float
    """Mission time of the write."""
    wall_time_s: float
    """Wall-clock time (Unix s) of the write."""
    event_seq: int
    """Mission events logged up to and including this write (across restarts)."""
    writes: int
    planner: dict[str, Any]
    station_counters: dict[str, int]
    invariants: dict[str, int]
    restarts: int
    failsafe_setup: dict[int, str] = field(default_factory=dict)
    """Each vehicle's autopilot failsafe setup state at the write (empty: none journaled)."""
    sources: dict[int, Any] = field(default_factory=dict)
    """System id -> the source its slot was bound to (tuples of str/int; absent: unbound)."""


class MissionJournal:
    """Writes the journal at ``path``; ``event_seq`` and ``restarts`` continue a resumed one."""

    def __init__(self, path: str | Path, event_seq: int = 0, writes: int = 0, restarts: int = 0) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.event_seq, self.writes, self.restarts = event_seq, writes, restarts

    @classmethod
    def resuming(cls, path: str | Path, record: JournalRecord) -> MissionJournal:
        """The writer that continues a journal read back with ``load_journal``."""
        return cls(path, record.event_seq, record.writes, record.restarts + 1)

    def write(self, station: GroundStation, now_s: float, wall_time_s: float, new_events: int) -> None:
        """Journal the station's state at mission time ``now_s`` after ``new_events`` more events."""
        self.commit(self.snapshot(station, now_s, wall_time_s, new_events))

    def snapshot(self, station: GroundStation, now_s: float, wall_time_s: float, new_events: int) -> dict[str, Any]:
        """The journal of the station's state now, after ``new_events`` more events (no I/O:
        ``commit`` writes it, possibly later and on another thread)."""
        self.event_seq += new_events
        self.writes += 1
        return {"version": JOURNAL_VERSION, "t_s": now_s, "wall_time_s": wall_time_s,
                "event_seq": self.event_seq, "writes": self.writes, "restarts": self.restarts,
                "fleet": fleet_signature(station.cfg), "planner": station.planner.to_dict(),
                "station_counters": dict(station.counters), "invariants": dict(station.invariants.counts),
                "failsafe_setup": {} if station.failsafe_setup is None else station.failsafe_setup.states(),
                "sources": {str(sid): _plain(r.source) for sid, r in station.fleet.records.items()
                            if _plain(r.source) is not None}}

    def commit(self, data: dict[str, Any] | str) -> None:
        """Write a snapshot (or its JSON text), atomically (``write_json_atomic``); raises ``OSError``."""
        if isinstance(data, str):
            write_text_atomic(self.path, data)
        else:
            write_json_atomic(self.path, data)


def _plain(source: object) -> object:
    """A source key as JSON (nested lists of str/int), None if it is not one (a TCP connection's)."""
    if isinstance(source, (str, int)) and not isinstance(source, bool):
        return source
    if isinstance(source, tuple):
        items = [_plain(item) for item in source]
        return None if any(item is None for item in items) else items
    return None


def _source_key(value: object) -> object:
    """The source key a journaled one stands for (lists back to tuples)."""
    return tuple(_source_key(item) for item in value) if isinstance(value, list) else value


def load_journal(path: str | Path, cfg: MissionConfig) -> JournalRecord:
    """Read and check a journal against the mission config (``ConfigError`` naming it otherwise)."""
    path = Path(path)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise ConfigError("journal", f"cannot read {path}: {exc}") from exc
    except json.JSONDecodeError as exc:
        raise ConfigError("journal", f"{path} is not a valid journal (JSON: {exc})") from exc
    if not isinstance(data, dict) or data.get("version") != JOURNAL_VERSION:
        raise ConfigError("journal", f"{path}: not a version {JOURNAL_VERSION} mission journal")
    ours = fleet_signature(cfg)
    if data.get("fleet") != ours:
        theirs = [v.get("system_id") for v in data.get("fleet") or [] if isinstance(v, dict)]
        raise ConfigError("journal", f"{path} is for another fleet (vehicles {theirs}, or other "
                          f"autopilots/bases) than the config's {[v['system_id'] for v in ours]}")
    try:
        record = JournalRecord(
            t_s=float(data["t_s"]), wall_time_s=float(data["wall_time_s"]),
            event_seq=int(data["event_seq"]), writes=int(data["writes"]), planner=data["planner"],
            station_counters={str(k): int(v) for k, v in data["station_counters"].items()},
            invariants={str(k): int(v) for k, v in data["invariants"].items()},
            restarts=int(data.get("restarts", 0)),
            failsafe_setup={int(k): str(v) for k, v in data.get("failsafe_setup", {}).items()},
            sources={int(k): _source_key(v) for k, v in (data.get("sources") or {}).items()})
        MissionPlanner.from_dict(cfg, record.planner, launch=autopilot_profiles(cfg))  # refuses another fleet's
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        raise ConfigError("journal", f"{path}: invalid journal: {exc}") from exc
    return record


def resume_mission_time_s(record: JournalRecord, wall_time_s: float, speedup: float = 1.0) -> float:
    """Mission time to continue from: the journaled time plus the downtime (scaled)."""
    return record.t_s + max(0.0, wall_time_s - record.wall_time_s) * speedup


def resume_station(station: GroundStation, record: JournalRecord, now_s: float,
                   logged_events: int | None = None) -> MissionPlanner:
    """Put the journaled mission into a freshly built station at mission time ``now_s``.

    Every vehicle becomes LOST over its journaled phase until its telemetry arrives; pending
    actions are reset; the station's and the invariants' counters continue; each slot is bound to
    its journaled source again (a pinned one keeps its pin). ``logged_events``:
    how many events the log holds; more than the journal's ``event_seq`` means the service died
    between the two writes of its last tick (the ``resumed`` event says how many are unjournaled:
    that tick's transitions may be logged again)."""
    cfg = station.cfg
    plan = MissionPlanner.from_dict(cfg, record.planner, launch=station.profiles)
    unjournaled = 0 if logged_events is None else max(0, logged_events - record.event_seq)
    plan.event(now_s, "resumed", None, {"journal_t_s": record.t_s, "down_s": now_s - record.t_s,
                                        "event_seq": record.event_seq, "unjournaled_events": unjournaled,
                                        "restarts": record.restarts + 1,
                                        "counters": plan.counters(),
                                        "cycles_done": {vm.system_id: vm.cycles_done for vm in plan.vehicles}})
    for vm in plan.vehicles:
        if vm.phase != Phase.LOST:
            plan.event(now_s, "phase", vm.system_id, {"from": vm.phase.value, "to": Phase.LOST.value,
                                                      "reason": "service restarted"})
            vm.resume_phase, vm.phase = vm.phase, Phase.LOST
            vm.lost_since_s = now_s  # lost from now: a standby vehicle replaces it only if it stays silent
        vm.reason = "service restarted"
        vm.obs = Observation(system_id=vm.system_id, alive=False)
    plan.reset_pending_actions(now_s)
    station.planner = plan
    station.started = plan.started
    station.counters.update(record.station_counters)
    for system_id, source in record.sources.items():
        if system_id in station.fleet.records:
            station.fleet.restore_source(system_id, source)
    station.invariants.restore(record.invariants)
    if station.failsafe_setup is not None:
        station.failsafe_setup.resume(record.failsafe_setup)
    return plan
