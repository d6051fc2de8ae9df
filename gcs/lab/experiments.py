"""The paper's experiments (SPEC §6), as runners that return data; plotting is in ``gcs.report``.

- ``run_persistent(cfg, ...)``: the persistent-surveillance mission of §V-B through the whole
  stack on the virtual clock (``gcs.simharness.VirtualMission``: the ground station and the
  simulated vehicles exchange real MAVLink bytes). It collects the events and metrics the station
  emits, writes them to a run folder (``gcs.outputs.RunOutputs``) and summarises the run the way
  the paper does (``summarize``): mean and standard deviation of coverage quality over the paper's
  window (``coverage_window``: from the ``field_count``-th entry into Q to the first final exit),
  dockings attempted and succeeded, fail-safe activations, the lowest voltage in the air, mission
  length, wall time and real-time factor.
- ``run_fig4(...)``: the Lyapunov experiment of Fig. 4, a pure control experiment as in the
  paper: 8 robots at random in the rectangle, 5 above v_crit, voltages falling along the battery
  model, integrated with a fine Euler step through ``gcs.control.compute_step`` for each law; the
  E_C(t) series beside E_C(0) exp(-kappa t).
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from gcs.battery.model import VoltageModel
from gcs.config.schema import MissionConfig
from gcs.control import ControlInputs, ControlParams, compute_step
from gcs.control.laws import LAWS
from gcs.edge.outputs import RunOutputs
from gcs.lab.harness import VirtualMission
from gcs.station.ground_station import GroundStation
from vehicle_sim.faults import Faults

PAPER = {"mean_coverage": 0.95, "std_coverage": 0.03, "dockings": 84, "dockings_ok": 84, "failsafe": 0,
         "window_start_s": 606.62, "window_end_s": 13404.23}
"""The paper's reported figures for the persistent experiment (§V-B; SPEC §6 on its sigma)."""
CEILING_SIX_DISCS_3_2 = 0.967
"""Best coverage of the 3:2 rectangle of area 5 pi by six unit discs (SPEC §6)."""
SUMMARY_FIELDS = ("law", "handover", "mission_s", "finished", "window_start_s", "window_end_s", "window_s",
                  "mean_coverage", "std_coverage", "min_coverage", "dockings", "dockings_ok", "failsafe",
                  "launches", "min_air_voltage_v", "v_empty_v", "wall_s", "realtime_factor", "handovers",
                  "mean_handover_dip", "mean_release_lead_s", "mean_return_s")
ProgressCallback = Callable[[GroundStation, float], None]
CONTROL_FIELDS = ("gamma", "kappa", "gamma_alpha", "eps", "v_s_v")


# ----------------------------------------------------------------------------- the window
@dataclass(frozen=True)
class CoverageWindow:
    """The paper's averaging window: from the ``field_count``-th entry into Q (a vehicle reaching
    COVER from its transit) to the first final exit (the earliest, over vehicles, of each one's
    last departure from Q; known only once the mission is ending). ``partial``: the data holds no
    complete window (fewer entries, or the mission still running), so it spans from the
    ``field_count``-th entry (or the last one) to the end of the data."""

    start_s: float
    end_s: float
    partial: bool = False

    @property
    def length_s(self) -> float:
        return max(0.0, self.end_s - self.start_s)


def entries_and_exits(events: Iterable[dict[str, Any]]) -> tuple[list[tuple[float, int]], list[tuple[float, int]]]:
    """(t_s, system_id) of every entry into Q (transit_in -> cover) and every departure from it
    (cover or failsafe -> exit or land), in event order."""
    entries: list[tuple[float, int]] = []
    exits: list[tuple[float, int]] = []
    for e in events:
        if e.get("event") != "phase":
            continue
        src, dst, sid = e.get("from"), e.get("to"), int(e.get("system_id", -1))
        if src == "transit_in" and dst == "cover":
            entries.append((float(e["t_s"]), sid))
        elif src in ("cover", "failsafe") and dst in ("exit", "land"):
            exits.append((float(e["t_s"]), sid))
    return entries, exits


def coverage_window(events: Iterable[dict[str, Any]], field_count: int, end_of_data_s: float) -> CoverageWindow:
    """The paper's window from an event list (see :class:`CoverageWindow`)."""
    events = list(events)
    entries, exits = entries_and_exits(events)
    ended = any(e.get("event") == "mission_ending" for e in events)  # before it, no exit is known final
    if len(entries) >= field_count and not ended:
        return CoverageWindow(entries[field_count - 1][0], end_of_data_s, partial=True)
    if len(entries) >= field_count:
        start = entries[field_count - 1][0]
        last_exit: dict[int, float] = {}
        for t, sid in exits:
            last_exit[sid] = t
        finals = [t for t in last_exit.values() if t > start]
        flyers = {sid for _, sid in entries}
        if finals and set(last_exit) >= flyers:
            return CoverageWindow(start, min(finals))
        return CoverageWindow(start, end_of_data_s, partial=True)
    start = entries[-1][0] if entries else 0.0
    return CoverageWindow(start, end_of_data_s, partial=True)


def coverage_in_window(metrics: Sequence[dict[str, Any]], window: CoverageWindow) -> NDArray[np.float64]:
    """Coverage samples (metrics rows are periodic, so their mean is the time average)."""
    return np.array([float(m["coverage"]) for m in metrics
                     if window.start_s <= m["t_s"] <= window.end_s and m.get("coverage") is not None])


# ----------------------------------------------------------------------------- hand-overs
@dataclass(frozen=True)
class Handover:
    """One hand-over: ``leaver`` left Q at ``exit_s``; ``successor`` was released at ``release_s``
    and entered at ``entry_s`` (None if it never did); ``dip``: the lowest coverage between the
    leaver turning for home (or the release, if earlier) and the successor's entry + 5 s."""

    leaver: int
    exit_s: float
    successor: int | None
    release_s: float | None
    entry_s: float | None
    turn_s: float | None
    dip: float | None

    @property
    def release_lead_s(self) -> float | None:
        """How long before the leaver's exit its successor was released (< 0: after)."""
        return None if self.release_s is None else self.exit_s - self.release_s


def handovers(events: Sequence[dict[str, Any]], metrics: Sequence[dict[str, Any]]) -> list[Handover]:
    """Pair each departure from Q with the release that replaced it (reactive: the release at the
    exit; predictive: the ``predictive_release`` naming the leaver)."""
    entries, exits = entries_and_exits(events)
    releases = [(float(e["t_s"]), int(e["system_id"])) for e in events if e.get("event") == "release"]
    predicted: dict[int, list[tuple[float, int]]] = {}  # leaver -> [(t_s, successor)]
    turned: dict[int, list[float]] = {}
    for e in events:
        if e.get("event") == "returning":
            turned.setdefault(int(e["system_id"]), []).append(float(e["t_s"]))
        elif e.get("event") == "predictive_release":
            predicted.setdefault(int(e["system_id"]), []).append((float(e["t_s"]), int(e["successor"])))
    times = np.array([m["t_s"] for m in metrics], dtype=float)
    cov = np.array([np.nan if m.get("coverage") is None else m["coverage"] for m in metrics], dtype=float)
    out: list[Handover] = []
    for t_exit, sid in exits:
        successor, release_s = None, None
        cands = [p for p in predicted.get(sid, []) if p[0] <= t_exit + 1e-9]
        if cands:
            release_s, successor = cands[-1]
            predicted[sid] = [p for p in predicted[sid] if p[0] > t_exit + 1e-9]
        else:
            after = [r for r in releases if t_exit - 1e-6 <= r[0] <= t_exit + 1.0]
            if after:
                release_s, successor = after[0]
        entry_s = None
        if successor is not None and release_s is not None:
            later = [t for t, s in entries if s == successor and t >= release_s]
            entry_s = later[0] if later else None
        turns = [t for t in turned.get(sid, []) if t <= t_exit]
        turn_s = turns[-1] if turns else None
        dip = None
        if len(times):
            lo = min(x for x in (turn_s, release_s, t_exit) if x is not None)
            hi = (entry_s if entry_s is not None else t_exit) + 5.0
            sel = (times >= lo) & (times <= hi)
            if np.any(sel):
                dip = float(np.nanmin(cov[sel]))
        out.append(Handover(sid, t_exit, successor, release_s, entry_s, turn_s, dip))
    return out


# ----------------------------------------------------------------------------- summary
def summarize(cfg: MissionConfig, events: Sequence[dict[str, Any]], metrics: Sequence[dict[str, Any]], *,
              wall_s: float | None, mission_s: float, finished: bool, counters: dict[str, int] | None = None,
              min_air_voltage_v: float | None = None) -> dict[str, Any]:
    """The summary of one persistent run (keys ``SUMMARY_FIELDS``), from its events and metrics.

    ``counters`` and ``min_air_voltage_v`` default to what the events and metrics record (the
    ``mission_end`` event's counters; the lowest voltage of a vehicle in a flying phase)."""
    end_s = float(metrics[-1]["t_s"]) if metrics else mission_s
    window = coverage_window(events, cfg.mission.field_count, end_s)
    cov = coverage_in_window(metrics, window)
    if counters is None:
        counters = _counters_from_events(events)
    if min_air_voltage_v is None:
        min_air_voltage_v = _min_air_voltage(metrics)
    hos = [h for h in handovers(events, metrics) if window.start_s < h.exit_s < window.end_s]
    dips = [h.dip for h in hos if h.dip is not None]
    leads = [h.release_lead_s for h in hos if h.release_lead_s is not None]
    returns = [h.exit_s - h.turn_s for h in hos if h.turn_s is not None]
    return {
        "law": cfg.control.law, "handover": cfg.mission.handover,
        "mission_s": round(mission_s, 3), "finished": bool(finished),
        "window_start_s": round(window.start_s, 3), "window_end_s": round(window.end_s, 3),
        "window_s": round(window.length_s, 3), "window_partial": window.partial,
        "mean_coverage": float(cov.mean()) if len(cov) else None,
        "std_coverage": float(cov.std()) if len(cov) else None,
        "min_coverage": float(cov.min()) if len(cov) else None,
        "dockings": int(counters.get("dockings_attempted", 0)),
        "dockings_ok": int(counters.get("dockings_succeeded", 0)),
        "failsafe": int(counters.get("failsafe_activations", 0)),
        "launches": int(counters.get("launches", 0)),
        "min_air_voltage_v": None if min_air_voltage_v is None or not math.isfinite(min_air_voltage_v)
        else float(min_air_voltage_v),
        "v_empty_v": cfg.control.v_empty_v, "v_s_v": cfg.control.v_s_v,
        "wall_s": None if wall_s is None else round(wall_s, 3),
        "realtime_factor": None if not wall_s else round(mission_s / wall_s, 2),
        "handovers": len(hos),
        "mean_handover_dip": float(np.mean(dips)) if dips else None,
        "mean_release_lead_s": float(np.mean(leads)) if leads else None,
        "mean_return_s": float(np.mean(returns)) if returns else None,
        "vehicles": len(cfg.vehicles), "field_count": cfg.mission.field_count,
        "cycles": cfg.mission.cycles,
        "control": {k: getattr(cfg.control, k) for k in CONTROL_FIELDS},
    }


def _counters_from_events(events: Sequence[dict[str, Any]]) -> dict[str, int]:
    for e in reversed(events):
        if e.get("event") == "mission_end":
            return {k: int(e[k]) for k in ("launches", "dockings_attempted", "dockings_succeeded",
                                           "failsafe_activations", "swaps") if k in e}
    kinds = {"launch": "launches", "docking_attempted": "dockings_attempted",
             "docking_succeeded": "dockings_succeeded", "failsafe": "failsafe_activations"}
    out = dict.fromkeys(kinds.values(), 0)
    for e in events:
        if e.get("event") in kinds:
            out[kinds[e["event"]]] += 1
    return out


_FLYING = frozenset({"transit_in", "cover", "failsafe", "exit"})


def _min_air_voltage(metrics: Sequence[dict[str, Any]]) -> float | None:
    lows = [v["voltage_v"] for m in metrics for v in m["vehicles"]
            if v.get("phase") in _FLYING and v.get("voltage_v") is not None]
    return min(lows) if lows else None


# ----------------------------------------------------------------------------- persistent runs
@dataclass
class PersistentResult:
    """A finished persistent run: its summary, the collected events and metrics, where they went."""

    summary: dict[str, Any]
    events: list[dict[str, Any]]
    metrics: list[dict[str, Any]]
    cfg: MissionConfig
    out_dir: Path | None
    station: GroundStation | None = field(default=None, repr=False)


def experiment_config(cfg: MissionConfig, *, law: str | None = None, predictive: bool | None = None,
                      duration_s: float | None = None) -> MissionConfig:
    """``cfg`` with the law, the hand-over mode and the mission duration overridden."""
    if law is not None and law not in LAWS:
        raise ValueError(f"unknown law {law!r}; choose one of {LAWS}")
    control = cfg.control if law is None else dataclasses.replace(cfg.control, law=law)
    mission = cfg.mission
    if predictive is not None:
        mission = dataclasses.replace(mission, handover="predictive" if predictive else "reactive")
    if duration_s is not None:
        mission = dataclasses.replace(mission, duration_s=float(duration_s))
    return dataclasses.replace(cfg, control=control, mission=mission)


def mission_time_limit_s(cfg: MissionConfig) -> float:
    """A bound on the mission's length: its duration plus time to bring everyone home, or for a
    cycles-only mission the cycles' worth of sorties (hover endurance ~1050 s each) and slack."""
    if cfg.mission.duration_s is not None:
        return cfg.mission.duration_s + 900.0
    cycles = cfg.mission.cycles or 1
    sorties = cycles * len(cfg.vehicles) / max(1, cfg.mission.field_count)
    return 1200.0 * sorties + cfg.mission.launch_interval_s * cfg.mission.field_count + 1800.0


def run_persistent(cfg: MissionConfig, *, duration_s: float | None = None, law: str | None = None,
                   predictive: bool | None = None, on_progress: ProgressCallback | None = None,
                   out_dir: str | Path | None = None, tlog: bool = False, physics_dt_s: float | None = None,
                   progress_period_s: float = 1.0, faults: Mapping[int, Faults] | None = None) -> PersistentResult:
    """Fly the persistent mission on the virtual clock through the MAVLink path and summarise it.

    ``duration_s``: end the mission after this many mission seconds (vehicles are then brought
    home); None keeps the config's end (cycles or duration). ``law`` overrides the control law,
    ``predictive`` the hand-over (True: predictive, False: reactive, None: the config's).
    ``on_progress(station, now_s)`` is called
    about every ``progress_period_s`` mission seconds. ``out_dir``: the run folder for
    events.jsonl and metrics.jsonl (and telemetry.tlog with ``tlog``); None writes nothing.
    ``faults``: link faults per system id (``vehicle_sim.faults``; None: perfect links).
    """
    run = PersistentRun(cfg, duration_s=duration_s, law=law, predictive=predictive, on_progress=on_progress,
                        out_dir=out_dir, tlog=tlog, physics_dt_s=physics_dt_s, progress_period_s=progress_period_s,
                        faults=faults)
    try:
        run.advance(run.steps_left)
        return run.result()
    finally:
        run.close()


class PersistentRun:
    """``run_persistent`` in pieces, for a caller that must do other things between them (the web
    view of ``gcs demo`` serves its pages from the same event loop): ``advance(steps)`` flies up
    to that many physics steps more, ``done`` says whether the mission is over, ``result()``
    summarises it, ``close()`` closes the run folder. Flown in pieces or at once, a mission is the
    same, step for step. ``on_records(events, metrics_rows)`` is handed what each tick logged."""

    def __init__(self, cfg: MissionConfig, *, duration_s: float | None = None, law: str | None = None,
                 predictive: bool | None = None, on_progress: ProgressCallback | None = None,
                 out_dir: str | Path | None = None, tlog: bool = False, physics_dt_s: float | None = None,
                 progress_period_s: float = 1.0, faults: Mapping[int, Faults] | None = None,
                 on_records: Callable[[list[dict[str, Any]], list[dict[str, Any]]], None] | None = None) -> None:
        self.cfg = cfg = experiment_config(cfg, law=law, predictive=predictive, duration_s=duration_s)
        self.out_dir = None if out_dir is None else Path(out_dir)
        self.outputs = outputs = RunOutputs(out_dir, tlog=tlog) if out_dir is not None else None
        self.events: list[dict[str, Any]] = []
        self.metrics: list[dict[str, Any]] = []
        self.on_progress, self.progress_period_s, self.on_records = on_progress, progress_period_s, on_records
        self._next_progress_s = 0.0
        try:
            self.vm = VirtualMission(cfg, physics_dt_s=physics_dt_s, faults=faults,
                                     tlog=outputs.tlog if outputs is not None else None)
        except BaseException:
            self.close()
            raise
        self.steps_left = max(0, math.ceil(mission_time_limit_s(cfg) / self.vm.physics_dt_s - 1e-9))
        self._t0: float | None = None
        self.wall_s = 0.0

    @property
    def station(self) -> GroundStation:
        return self.vm.station

    @property
    def done(self) -> bool:
        return self.steps_left <= 0 or self.vm.station.finished

    def _collect(self, station: GroundStation, now_s: float) -> None:
        new_events = station.take_events()
        outputs = self.outputs
        rows: list[dict[str, Any]] = []
        if new_events:
            self.events.extend(new_events)
            if outputs is not None:
                outputs.write_events(new_events)
        if station._metrics:  # noqa: SLF001 - cheap check before the list swap
            rows = station.take_metrics()
            self.metrics.extend(rows)
            if outputs is not None:
                outputs.write_metrics(rows)
        if self.on_records is not None and (new_events or rows):
            self.on_records(new_events, rows)
        if self.on_progress is not None and now_s >= self._next_progress_s:
            self._next_progress_s = now_s + self.progress_period_s
            self.on_progress(station, now_s)

    def advance(self, steps: int) -> bool:
        """Fly up to ``steps`` more physics steps (fewer if the mission ends); returns ``done``."""
        if self.done:
            return True
        if self._t0 is None:
            self._t0 = time.perf_counter()
        steps = min(steps, self.steps_left)
        before = self.vm.stats.steps
        self.vm.run(steps * self.vm.physics_dt_s, self._collect)
        self.steps_left -= self.vm.stats.steps - before
        self.wall_s = time.perf_counter() - self._t0
        return self.done

    def result(self) -> PersistentResult:
        """The summary of the mission flown so far (the last events and rows collected first)."""
        vm = self.vm
        self._collect(vm.station, vm.now_s)
        station = vm.station
        summary = summarize(self.cfg, self.events, self.metrics, wall_s=self.wall_s, mission_s=vm.stats.mission_s,
                            finished=station.finished, counters=station.planner.counters(),
                            min_air_voltage_v=station.min_air_voltage_v)
        return PersistentResult(summary, self.events, self.metrics, self.cfg, self.out_dir, station)

    def close(self) -> None:
        if self.outputs is not None:
            self.outputs.close()


def read_jsonl_tolerant(path: str | Path) -> list[dict[str, Any]]:
    """Rows of a JSON-lines file that may still be written to: a cut last line is skipped."""
    import json

    rows: list[dict[str, Any]] = []
    with open(path, encoding="utf-8") as f:
        lines = f.readlines()
    for i, line in enumerate(lines):
        if not line.strip():
            continue
        try:
            rows.append(json.loads(line))
        except json.JSONDecodeError:
            if i == len(lines) - 1:
                break
            raise
    return rows


def load_persistent(cfg: MissionConfig, folder: str | Path) -> PersistentResult:
    """A run read back from its folder (events.jsonl, metrics.jsonl; summary.json if present).

    Without summary.json (a run cut short, or still running) the summary is computed from the
    data: ``finished`` is False unless the events hold ``mission_end``, the window is partial
    if the mission was not ending, and wall time is unknown."""
    import json

    folder = Path(folder)
    events = read_jsonl_tolerant(folder / "events.jsonl")
    metrics = read_jsonl_tolerant(folder / "metrics.jsonl")
    summary_path = folder / "summary.json"
    if summary_path.is_file():
        summary = json.loads(summary_path.read_text(encoding="utf-8"))
    else:
        end = next((e for e in reversed(events) if e.get("event") == "mission_end"), None)
        mission_s = float(metrics[-1]["t_s"]) if metrics else 0.0
        summary = summarize(cfg, events, metrics, wall_s=None, mission_s=mission_s, finished=end is not None)
    return PersistentResult(summary, events, metrics, cfg, folder)


# ----------------------------------------------------------------------------- Fig. 4
@dataclass(frozen=True)
class Fig4Result:
    """E_C(t) per law from the same start; ``bound``: E_C(0) exp(-kappa t); ``decay_rate``: the
    fitted rate -d ln E_C / dt per law over the run (kappa means the bound is met exactly);
    ``max_speed_m_s``: the fastest commanded speed per law."""

    t_s: NDArray[np.float64]
    e_c: dict[str, NDArray[np.float64]]
    bound: NDArray[np.float64]
    kappa: float
    decay_rate: dict[str, float]
    max_speed_m_s: dict[str, float]
    positions0_ned_m: NDArray[np.float64]
    voltages0_v: NDArray[np.float64]
    v_crit_v: float
    switches: dict[str, int]


def fig4_start(cfg: MissionConfig, model: VoltageModel, *, n_robots: int = 8, n_above: int = 5,
               v_crit_v: float = 10.0, seed: int = 4) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Random start: positions (N, 2) in Q, voltages (N,) (``n_above`` in (v_crit + 0.3, F(0)),
    the others just below v_crit), and access points (N, 2) at random on Q's boundary."""
    rng = np.random.default_rng(seed)
    region = cfg.region.shape
    verts = region.vertices_ned_m
    lo, hi = verts.min(axis=0), verts.max(axis=0)
    pos: list[NDArray[np.float64]] = []
    while len(pos) < n_robots:
        p = lo + (hi - lo) * rng.random(2)
        if region.contains(p):
            pos.append(p)
    v_top = float(model.v_full_v)
    volts = np.concatenate([rng.uniform(v_crit_v + 0.3, v_top, n_above),
                            rng.uniform(v_crit_v - 0.1, v_crit_v - 0.01, n_robots - n_above)])
    edges = region.edges
    k = rng.integers(0, len(edges), n_robots)
    s = rng.random(n_robots)[:, None]
    access = edges[k, 0] + s * (edges[k, 1] - edges[k, 0])
    return np.array(pos), volts, access


def run_fig4(cfg: MissionConfig, *, laws: Sequence[str] = LAWS, duration_s: float = 10.0, dt_s: float = 1e-3,
             n_robots: int = 8, n_above: int = 5, v_crit_v: float = 10.0, v_s_v: float = 11.0,
             speed_limit_m_s: float = 1e6, seed: int = 4, record_every: int = 10) -> Fig4Result:
    """The Lyapunov experiment (SPEC §6, paper Fig. 4) for each law, from one random start.

    Robots above v_crit cover (generators), the others dock on eq 21; each voltage follows the
    battery model F from where it starts (v(t) = F(F^-1(v0) + t)) and its slope is F'; a covering
    robot that reaches v_crit switches to docking (eq 20, latched). Explicit Euler with ``dt_s``;
    E_C is recorded every ``record_every`` steps. ``speed_limit_m_s`` defaults to no practical
    limit (the paper's Fig. 4 has none). No MAVLink: this is the control law alone.
    """
    model = cfg.vehicles[0].voltage_model
    region, density = cfg.region.shape, cfg.density.phi
    ctl = cfg.control
    x0, v0, access = fig4_start(cfg, model, n_robots=n_robots, n_above=n_above, v_crit_v=v_crit_v, seed=seed)
    t_batt0 = np.asarray(model.time_at_voltage_s(v0), dtype=float)
    n_steps = int(round(duration_s / dt_s))
    t_rec: NDArray[np.float64] = np.arange(0, n_steps + 1, record_every, dtype=float) * dt_s
    v_crit = np.full(n_robots, v_crit_v)
    limit = np.full(n_robots, speed_limit_m_s)
    out: dict[str, NDArray[np.float64]] = {}
    rates: dict[str, float] = {}
    speeds: dict[str, float] = {}
    switches: dict[str, int] = {}
    for law in laws:
        params = ControlParams(law=law, gamma=ctl.gamma, kappa=ctl.kappa,  # type: ignore[arg-type]
                               gamma_alpha=ctl.gamma_alpha, v_s_v=v_s_v, eps=ctl.eps)
        x = x0.copy()
        docking = v0 <= v_crit
        covering = ~docking
        series = np.empty(len(t_rec))
        top_speed, n_switch = 0.0, 0
        for k in range(n_steps + 1):
            tb = t_batt0 + k * dt_s
            volts = np.asarray(model.voltage_v(tb), dtype=float)
            slopes = np.asarray(model.dvoltage_dt_v_s(tb), dtype=float)
            step = compute_step(ControlInputs(
                positions_ned_m=x, voltages_v=volts, voltage_slopes_v_s=slopes, access_points_ned_m=access,
                covering=covering, docking=docking, v_crit_v=v_crit, speed_limit_m_s=limit,
                region=region, density=density), params)
            if k % record_every == 0:
                series[k // record_every] = step.e_c
            if np.any(step.switched_to_docking):
                n_switch += int(np.sum(step.switched_to_docking))
                docking = docking | step.switched_to_docking
                covering = covering & ~step.switched_to_docking
            u = step.velocities_ned_m_s
            top_speed = max(top_speed, float(np.max(np.linalg.norm(u, axis=1))))
            x = x + dt_s * u
        out[law] = series
        speeds[law] = top_speed
        switches[law] = n_switch
        rates[law] = _decay_rate(t_rec, series)
    bound = out[laws[0]][0] * np.exp(-ctl.kappa * t_rec) if laws else np.zeros(0)
    return Fig4Result(t_rec, out, bound, ctl.kappa, rates, speeds, x0, v0, v_crit_v, switches)


def _decay_rate(t_s: NDArray[np.float64], e: NDArray[np.float64]) -> float:
    """Least-squares slope of -ln E over the samples where E is still resolvable (> 1e-12 E(0))."""
    ok = e > max(e[0] * 1e-12, 1e-300)
    if np.sum(ok) < 2:
        return math.nan
    slope = np.polyfit(t_s[ok], np.log(e[ok]), 1)[0]
    return float(-slope)
