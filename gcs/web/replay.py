"""The replay of a run folder in the same page: ``gcs view RUN_DIR``.

``ReplayTimeline(scene, rows, events)`` (pure) turns a run's metrics rows (``metrics.jsonl``, one
per metrics period) and events (``events.jsonl``) into the page's frames: the frame at time t is
the last metrics row at or before t, as it was written (coverage, E_C, each vehicle's phase,
voltage, v_crit, alpha, position, link), with what the events say up to then (mission counters,
cycles, returning, launches held, the mission's state) and the Voronoi cells of the vehicles that
were covering, recomputed from their positions (``gcs.control.cells``). What the rows do not hold
(link ages, flight modes, altitudes) is None.

``ReplaySource`` serves a timeline to the hub, each page at its own time: a page plays at
``speed`` mission seconds per wall second from the start, and may seek, pause and change speed
(WebSocket messages ``{"seek": t}``, ``{"play": bool}``, ``{"speed": x}``). ``follow(stop)`` reads
what a running mission appends to its files (the page's end moves on, and a page at the end
follows it).
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import math
from bisect import bisect_right
from collections import Counter, OrderedDict
from pathlib import Path
from typing import Any

import numpy as np

from gcs.common.errors import ConfigError
from gcs.control.cells import clip_cells
from gcs.control.region import ConvexRegion
from gcs.web.history import TRAIL_ROWS, row_positions
from gcs.web.hub import Client
from gcs.web.live import dumps
from gcs.web.scene import scene_from_dict

FOLLOW_PERIOD_S = 1.0
"""Wall seconds between two looks at a running run's files."""
EVENTS_SHOWN = 150
MIN_SPEED, MAX_SPEED = 0.01, 10_000.0
_COUNTED = {"launch": "launches", "docking_attempted": "dockings_attempted", "docking_succeeded": "dockings_succeeded",
            "failsafe": "failsafe_activations", "swap": "swaps"}
_FIELD_PHASES = ("cover",)


class JsonlTail:
    """The complete lines added to a JSON-lines file since the last read (a cut last line waits)."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self._offset = 0
        self._partial = b""

    def read_new(self) -> list[dict[str, Any]]:
        try:
            with open(self.path, "rb") as f:
                f.seek(self._offset)
                data = f.read()
        except FileNotFoundError:
            return []
        self._offset += len(data)
        data = self._partial + data
        lines = data.split(b"\n")
        self._partial = lines.pop()
        out = []
        for line in lines:
            if line.strip():
                try:
                    record = json.loads(line)
                except ValueError:
                    continue  # a torn line (a disk that failed): the run's own reader skips it too
                if isinstance(record, dict):
                    out.append(record)
        return out


class ReplayTimeline:
    """A run's frames by time (see the module docstring); grows with ``extend``."""

    def __init__(self, scene: dict[str, Any], rows: list[dict[str, Any]] | None = None,
                 events: list[dict[str, Any]] | None = None) -> None:
        self.scene = scene
        self.region = ConvexRegion(scene["region_ned_m"])
        self.ids = [int(v["system_id"]) for v in scene["vehicles"]]
        self.autopilots = {int(v["system_id"]): v.get("autopilot", "") for v in scene["vehicles"]}
        self.rows: list[dict[str, Any]] = []
        self.times: list[float] = []
        self.events: list[dict[str, Any]] = []
        self.event_times: list[float] = []
        self.finished = False
        self._states: list[dict[str, Any]] = []  # per row: what the events said up to its time
        self._cache: OrderedDict[int, str] = OrderedDict()
        self._state = _EventState(self.ids)
        self._next_event = 0
        self.extend(rows or [], events or [])

    @property
    def start_s(self) -> float:
        return self.times[0] if self.times else 0.0

    @property
    def end_s(self) -> float:
        return self.times[-1] if self.times else 0.0

    def extend(self, rows: list[dict[str, Any]], events: list[dict[str, Any]]) -> None:
        """Add rows and events appended to the run's files (each in time order after the last)."""
        for e in events:
            t = float(e.get("t_s", 0.0))
            self.events.append(e)
            self.event_times.append(t)
            if e.get("event") == "mission_end":
                self.finished = True
        for row in rows:
            t = float(row["t_s"])
            if self.times and t < self.times[-1]:
                continue  # a resumed run rewinds nothing: keep time order
            while self._next_event < len(self.events) and self.event_times[self._next_event] <= t:
                self._state.apply(self.events[self._next_event])
                self._next_event += 1
            self.rows.append(row)
            self.times.append(t)
            self._states.append(self._state.snapshot())
        if self.finished and self.rows:  # what came after the last row (the last landings, the end) shows there
            while self._next_event < len(self.events):
                self._state.apply(self.events[self._next_event])
                self._next_event += 1
            self._states[-1] = self._state.snapshot()

    def index_at(self, t_s: float) -> int:
        """The row shown at ``t_s``: the last at or before it (the first before the first)."""
        return max(0, bisect_right(self.times, t_s + 1e-9) - 1)

    def frame_at(self, i: int) -> dict[str, Any]:
        """The frame of row ``i`` (same keys as a live frame; unknowns None)."""
        row, state = self.rows[i], self._states[i]
        by_id = {int(v["system_id"]): v for v in row.get("vehicles", ())}
        vehicles: list[dict[str, Any]] = []
        generators: list[int] = []
        for sid in self.ids:
            v = by_id.get(sid, {})
            phase = v.get("phase", "standby")
            n, e = v.get("north_m"), v.get("east_m")
            if phase in _FIELD_PHASES and v.get("alive", True) and n is not None and e is not None:
                generators.append(len(vehicles))
            vehicles.append({
                "system_id": sid, "autopilot": self.autopilots.get(sid, ""), "phase": phase, "resume_phase": None,
                "returning": bool(state["returning"].get(sid)) and phase == "cover",
                "reason": "", "release_reason": "", "north_m": n, "east_m": e, "altitude_m": None,
                "position_time_boot_ms": None, "position_age_s": None,
                "voltage_v": v.get("voltage_v"), "v_crit_v": v.get("v_crit_v"), "alpha": v.get("alpha"),
                "link_alive": bool(v.get("alive", False)), "link_age_s": None, "mode": "", "armed": None,
                "cycles_done": state["cycles"].get(sid, 0), "model_rate": None,
                "battery_model_disagreement": False, "failsafes": "", "cell": None})
        if generators:
            x = np.array([[vehicles[k]["north_m"], vehicles[k]["east_m"]] for k in generators], dtype=float)
            if len(x) == 1:
                corners = [self.region.vertices_ned_m]
            else:
                poly, counts, _ = clip_cells(x, self.region)
                corners = [poly[j, : counts[j]] for j in range(len(x))]
            for k, cell in zip(generators, corners):
                vehicles[k]["cell"] = [round(c, 4) for c in np.asarray(cell, dtype=float).ravel().tolist()]
        counters = {"mission": dict(state["counters"]),
                    "invariants": {**state["invariants"], "total": int(row.get("violations", 0))},
                    "rejected": dict(row.get("rejected", {}))}
        return {"t_s": row["t_s"], "tick_t_s": row["t_s"], "vehicles": vehicles,
                "coverage": row.get("coverage"), "e_c": row.get("e_c"), "metrics_t_s": row["t_s"],
                "e_c_now": row.get("e_c"), "mission": state["mission"], "counters": counters,
                "clock": {"speedup": None, "measured_speed": None, "built_unix_s": None}}

    def frame_json(self, i: int) -> str:
        cached = self._cache.get(i)
        if cached is None:
            cached = self._cache[i] = dumps(self.frame_at(i))
            if len(self._cache) > 64:
                self._cache.popitem(last=False)
        else:
            self._cache.move_to_end(i)
        return cached

    def trails_at(self, i: int) -> dict[str, list[list[float]]]:
        """Each vehicle's positions in the ``TRAIL_ROWS`` rows up to row ``i``."""
        out: dict[str, list[list[float]]] = {str(s): [] for s in self.ids}
        for row in self.rows[max(0, i - TRAIL_ROWS): i]:
            by_id = {int(v["system_id"]): v for v in row.get("vehicles", ())}
            for sid in self.ids:
                p = row_positions({"vehicles": [by_id.get(sid, {})]})[0]
                if p is not None:
                    out[str(sid)].append(p)
        return out

    def events_up_to(self, t_s: float, limit: int = EVENTS_SHOWN) -> list[dict[str, Any]]:
        k = bisect_right(self.event_times, t_s + 1e-9)
        return self.events[max(0, k - limit): k]

    def history(self) -> dict[str, Any]:
        """Every row's coverage quality and E_C (the charts, whole)."""
        return {"seq": len(self.rows), "t": self.times, "coverage": [r.get("coverage") for r in self.rows],
                "e_c": [r.get("e_c") for r in self.rows]}


class _EventState:
    """What the events have said so far: mission counters, per-vehicle cycles and returning, the
    invariant violations by kind, launches held, the mission's state."""

    def __init__(self, ids: list[int]) -> None:
        self.counters: Counter[str] = Counter({name: 0 for name in (*_COUNTED.values(), "released")})
        self.cycles: dict[int, int] = {}
        self.returning: dict[int, bool] = {}
        self.invariants: Counter[str] = Counter()
        self.mission = {"state": "not started", "started": False, "ending": False, "finished": False,
                        "end_reason": "", "end_mode": "", "launches_held": False, "pending_releases": None,
                        "field_count": None, "start_s": None}

    def apply(self, e: dict[str, Any]) -> None:
        kind, sid = e.get("event"), e.get("system_id")
        if kind in _COUNTED:
            self.counters[_COUNTED[kind]] += 1
        if kind == "docking_succeeded" and sid is not None:
            self.cycles[sid] = int(e.get("cycles_done", self.cycles.get(sid, 0) + 1))
        elif kind in ("returning", "covering") and sid is not None:
            self.returning[sid] = kind == "returning"
        elif kind == "phase" and sid is not None:
            if e.get("to") != "cover":
                self.returning[sid] = False
            if e.get("to") == "released":
                self.counters["released"] += 1
        elif kind == "invariant_violation":
            self.invariants[str(e.get("invariant", "unknown"))] += 1
        elif kind == "operator_command" and e.get("accepted") and e.get("command") in ("hold_launches", "resume_launches"):
            self.mission["launches_held"] = e["command"] == "hold_launches"
        elif kind == "mission_start":
            self.mission.update(state="running", started=True, start_s=e.get("t_s"), field_count=e.get("field_count"))
        elif kind == "mission_ending":
            self.mission.update(state="ending", ending=True, end_reason=e.get("reason", ""), end_mode=e.get("mode", ""))
        elif kind == "mission_end":
            self.mission.update(state="finished", finished=True)

    def snapshot(self) -> dict[str, Any]:
        return {"counters": dict(self.counters), "cycles": dict(self.cycles), "returning": dict(self.returning),
                "invariants": dict(self.invariants), "mission": dict(self.mission)}


class ReplaySource:
    """A run folder replayed to the hub, each page at its own time (see the module docstring)."""

    mode = "replay"

    def __init__(self, run_dir: Path, scene: dict[str, Any], speed: float) -> None:
        self.run_dir, self.speed = run_dir, speed
        self._metrics = JsonlTail(run_dir / "metrics.jsonl")
        self._events = JsonlTail(run_dir / "events.jsonl")
        self.timeline = ReplayTimeline(scene, self._metrics.read_new(), self._events.read_new())
        self._scene_json = dumps(scene)

    def describe(self) -> str:
        t = self.timeline
        return (f"{len(t.rows)} metrics rows, {len(t.events)} events, t = {t.start_s:.1f} .. {t.end_s:.1f} s"
                f"{'' if t.finished else ', still running or cut short'}")

    def poll_files(self) -> bool:
        """Read what the run appended; whether anything was."""
        rows, events = self._metrics.read_new(), self._events.read_new()
        if rows or events:
            self.timeline.extend(rows, events)
        return bool(rows or events)

    async def follow(self, stop: asyncio.Event) -> None:
        """Poll the run's files every ``FOLLOW_PERIOD_S`` until ``stop``."""
        while not stop.is_set():
            with contextlib.suppress(asyncio.TimeoutError):
                await asyncio.wait_for(stop.wait(), FOLLOW_PERIOD_S)
            self.poll_files()

    def publish(self, wall_s: float) -> None:
        return None  # every page has its own time: its message is built when it is sent

    def _state(self, client: Client, wall_s: float | None) -> dict[str, Any]:
        """The page's replay state, its time moved on to ``wall_s`` if it plays (None: as it is)."""
        st = client.state
        if not st:
            st.update(t_s=self.timeline.start_s, playing=True, speed=self.speed, wall_s=wall_s, index=None,
                      end_s=None)
        if wall_s is None:
            return st
        if st["wall_s"] is None:
            st["wall_s"] = wall_s
        t = self.timeline
        if st["playing"]:
            st["t_s"] = min(st["t_s"] + (wall_s - st["wall_s"]) * st["speed"], t.end_s)
            if st["t_s"] >= t.end_s and t.finished:
                st["playing"] = False
        st["wall_s"] = wall_s
        return st

    def message_for(self, client: Client, wall_s: float) -> str | None:
        t = self.timeline
        if not t.rows:
            return None
        st = self._state(client, wall_s)
        i = t.index_at(st["t_s"])
        replay = {"t_s": round(st["t_s"], 3), "start_s": t.start_s, "end_s": t.end_s, "playing": st["playing"],
                  "speed": st["speed"], "running": not t.finished, "row_t_s": t.times[i]}
        hello = not client.hello_sent
        changed = st.pop("changed", False)
        if not hello and i == st["index"] and st["end_s"] == t.end_s and not changed:
            return None
        st["end_s"] = t.end_s
        parts = ['{"type":"frame"']
        if hello:
            client.hello_sent = True
            parts.append(f',"mode":"replay","history_reset":true,"scene":{self._scene_json},'
                         f'"controls":{{"available":false}},"history":{dumps(t.history())}')
            client.history_seq = len(t.rows)
        elif client.history_seq < len(t.rows):  # the run went on: the charts' new points
            k = client.history_seq
            parts.append(',"history":' + dumps({"seq": len(t.rows), "t": t.times[k:],
                                                "coverage": [r.get("coverage") for r in t.rows[k:]],
                                                "e_c": [r.get("e_c") for r in t.rows[k:]]}))
            client.history_seq = len(t.rows)
        if i != st["index"] or hello:
            parts.append(f',"events_reset":true,"events":{dumps(t.events_up_to(t.times[i]))}'
                         f',"trails":{dumps(t.trails_at(i))}')
        st["index"] = i
        parts.append(f',"replay":{dumps(replay)},"frame":{t.frame_json(i)}}}')
        return "".join(parts)

    def client_message(self, client: Client, data: dict[str, Any]) -> None:
        st = self._state(client, None)
        t = self.timeline
        if "seek" in data:
            value = data["seek"]
            if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value):
                raise ValueError(f"seek: a mission time in s is needed, got {value!r}")
            st["t_s"] = min(max(float(value), t.start_s), t.end_s)
        if "play" in data:
            if not isinstance(data["play"], bool):
                raise ValueError(f"play: true or false, got {data['play']!r}")
            st["playing"] = data["play"]
            if st["playing"] and st["t_s"] >= t.end_s and t.finished:
                st["t_s"] = t.start_s  # play again from the start
        if "speed" in data:
            value = data["speed"]
            if not isinstance(value, (int, float)) or isinstance(value, bool) or not MIN_SPEED <= value <= MAX_SPEED:
                raise ValueError(f"speed: a number in {MIN_SPEED:g} .. {MAX_SPEED:g}, got {value!r}")
            st["speed"] = float(value)
        st["changed"] = True


def load_replay(run_dir: Path, scene: dict[str, Any] | None = None, speed: float = 10.0) -> ReplaySource:
    """A replay of ``run_dir`` (``ConfigError`` naming what is missing): its ``scene.json``, else
    ``scene`` (from ``--config``)."""
    if not run_dir.is_dir():
        raise ConfigError("RUN_DIR", f"{run_dir} is not a folder")
    if not (run_dir / "metrics.jsonl").is_file():
        raise ConfigError("RUN_DIR", f"{run_dir} has no metrics.jsonl (not a run folder, or a run that wrote none)")
    if scene is None:
        path = run_dir / "scene.json"
        if not path.is_file():
            raise ConfigError("--config", f"{run_dir} has no scene.json (a run from before the web view): "
                                          f"pass the mission's YAML with --config")
        try:
            scene = scene_from_dict(json.loads(path.read_text(encoding="utf-8")))
        except ValueError as exc:
            raise ConfigError("RUN_DIR", f"{path}: {exc}") from None
    source = ReplaySource(run_dir, scene, speed)
    if not source.timeline.rows:
        raise ConfigError("RUN_DIR", f"{run_dir / 'metrics.jsonl'} holds no metrics row yet")
    return source
