"""``gcs demo`` (the persistent mission with live progress and a report) and ``gcs experiment
fig4 | persistent`` (the paper's experiments, SPEC §6).

``gcs demo`` with no arguments flies config/persistent-7.yaml on the virtual clock (accelerated,
through the MAVLink path), shows a progress bar in mission time with each vehicle's phase and
voltage and the coverage, and writes a report folder (plots, summary.json, report.md).
``--realtime`` flies it over real UDP on 127.0.0.1 instead, at ``--speedup`` (default 1).
"""

from __future__ import annotations

import argparse
import asyncio
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from gcs.cli import sweep
from gcs.cli.mission import add_failsafe_flag, apply_failsafe_flag, check_out_folder
from gcs.cli.web import add_web_flags, start_live_web, web_settings, write_scene_file
from gcs.common.errors import ConfigError
from gcs.config.loader import load_config
from gcs.config.schema import MissionConfig
from gcs.control.laws import LAWS
from gcs.lab.experiments import (
    PersistentResult,
    PersistentRun,
    experiment_config,
    load_persistent,
    run_fig4,
    run_persistent,
    summarize,
)
from gcs.station.ground_station import GroundStation
from gcs.web.server import WebSettings

DEFAULT_CONFIG = "persistent-7.yaml"
WEB_SLICE_S = 0.02
"""With ``--web`` on the virtual clock: wall seconds the mission flies between two turns of the loop."""
HANDOVERS = ("reactive", "predictive")
REGENERATE = ("gcs experiment persistent --law all --handover both --out docs/results\n"
              "gcs experiment fig4 --out docs/results/fig4")


def default_config_path(name: str = DEFAULT_CONFIG) -> Path:
    """The bundled config: next to the package (a source checkout), else under the working dir."""
    here = Path(__file__).resolve().parent
    for folder in (here.parents[1] / "config", Path.cwd() / "config"):
        if (folder / name).is_file():
            return folder / name
    raise ConfigError("<file>", f"cannot find the bundled config {name} (looked in {here.parents[1] / 'config'} and "
                                f"{Path.cwd() / 'config'}); pass --config")


def expected_mission_s(cfg: MissionConfig) -> float:
    """A guess at the mission's length for the progress bar (the bar grows if it is exceeded)."""
    m = cfg.mission
    if m.duration_s is not None:
        return m.duration_s
    sorties = (m.cycles or 1) * len(cfg.vehicles) / max(1, m.field_count)
    return sorties * 945.0 + m.launch_interval_s * (m.field_count - 1) + 60.0


# ----------------------------------------------------------------------------- live progress
class LiveProgress:
    """Progress in mission time, per-vehicle phase and voltage, coverage: a rich live view on a
    terminal (redrawn at most ``redraw_s`` of wall time apart), else a line per ``line_s``."""

    def __init__(self, total_s: float, title: str, live: bool | None = None, redraw_s: float = 0.25,
                 line_s: float = 15.0) -> None:
        self.total_s, self.title = total_s, title
        self.live = sys.stdout.isatty() if live is None else live
        self.redraw_s, self.line_s = redraw_s, line_s
        self._next_wall = 0.0
        self._view: Any = None
        self._progress: Any = None
        self._task: Any = None
        if self.live:
            from rich.live import Live
            from rich.progress import (
                BarColumn,
                Progress,
                TextColumn,
                TimeElapsedColumn,
                TimeRemainingColumn,
            )

            self._progress = Progress(TextColumn("[bold]{task.description}"), BarColumn(),
                                      TextColumn("{task.completed:>7.0f}/{task.total:.0f} s mission"),
                                      TimeElapsedColumn(), TimeRemainingColumn())
            self._task = self._progress.add_task(title, total=total_s)
            self._view = Live(self._progress, refresh_per_second=4, transient=False)
            self._view.start()

    def __call__(self, station: GroundStation, now_s: float) -> None:
        wall = time.perf_counter()
        if wall < self._next_wall:
            return
        if self.live:
            self._next_wall = wall + self.redraw_s
            from rich.console import Group

            if now_s > self.total_s:
                self.total_s = now_s
                self._progress.update(self._task, total=now_s)
            self._progress.update(self._task, completed=now_s)
            self._view.update(Group(self._progress, _fleet_table(station)))
        else:
            self._next_wall = wall + self.line_s
            from gcs.edge.status import summary_line

            phases = " ".join(f"{r['system_id']}:{r['phase']}@{_v(r['voltage_v'])}" for r in station.status_rows())
            print(f"{self.title} {100 * min(1.0, now_s / max(self.total_s, 1e-9)):5.1f}%  "
                  f"{summary_line(station, now_s)}  {phases}", flush=True)

    def close(self) -> None:
        if self._view is not None:
            self._view.stop()
            self._view = None


def _v(value: float | None) -> str:
    return "-" if value is None else f"{value:.2f}V"


def _fleet_table(station: GroundStation) -> Any:
    from rich.table import Table

    from gcs.edge.status import _PHASE_STYLE, summary_line

    table = Table(title=summary_line(station, station.last_metrics["t_s"] if station.last_metrics else 0.0),
                  title_justify="left", header_style="bold")
    for col in ("vehicle", "phase", "voltage", "v_crit", "alpha", "cycles"):
        table.add_column(col, justify="left" if col == "phase" else "right")
    for row in station.status_rows():
        phase = row["phase"] + (" returning" if row.get("returning") else "")
        style = _PHASE_STYLE.get(row["phase"], "")
        table.add_row(str(row["system_id"]), f"[{style}]{phase}[/]" if style else phase, _v(row["voltage_v"]),
                      _v(row["v_crit_v"]), "-" if row["alpha"] is None else f"{row['alpha']:.2f}",
                      str(row["cycles_done"]))
    return table


# ----------------------------------------------------------------------------- commands
def add_parser(subparsers: Any) -> None:
    demo = subparsers.add_parser("demo", help="fly the paper's persistent mission on the simulated fleet and write a report")
    demo.add_argument("--config", type=Path, default=None, help=f"mission YAML (default: the bundled {DEFAULT_CONFIG})")
    demo.add_argument("--out", type=Path, default=None, help="report folder (default: runs/demo-<time>)")
    demo.add_argument("--duration", type=float, default=None, help="mission seconds (default: the full mission)")
    demo.add_argument("--realtime", action="store_true", help="fly over real UDP on 127.0.0.1 in real time")
    demo.add_argument("--speedup", type=float, default=None, help="with --realtime: mission time / wall time (default 1)")
    demo.add_argument("--law", choices=LAWS, default=None, help="control law (default: the config's)")
    demo.add_argument("--predictive", action="store_true", help="predictive hand-over (beyond the paper)")
    demo.add_argument("--no-live", action="store_true", help="print progress lines instead of the live view")
    add_failsafe_flag(demo)
    add_web_flags(demo)
    demo.set_defaults(func=cmd_demo)

    exp = subparsers.add_parser("experiment", help="the paper's experiments: fig4 | persistent | sweep")
    sub = exp.add_subparsers(dest="experiment", metavar="EXPERIMENT", required=True)
    fig4 = sub.add_parser("fig4", help="Lyapunov experiment: E_C(t) against E_C(0) exp(-kappa t), every law")
    fig4.add_argument("--config", type=Path, default=None, help="config for Q, gains and battery model")
    fig4.add_argument("--out", type=Path, default=Path("runs/fig4"))
    fig4.add_argument("--duration", type=float, default=10.0, help="seconds of the experiment (default 10)")
    fig4.add_argument("--dt", type=float, default=1e-3, help="Euler step in s (default 1e-3)")
    fig4.add_argument("--seed", type=int, default=4)
    fig4.set_defaults(func=cmd_fig4)

    per = sub.add_parser("persistent", help="the persistent-surveillance experiment (about 4 mission hours per run)")
    per.add_argument("--config", type=Path, default=None, help=f"mission YAML (default: the bundled {DEFAULT_CONFIG})")
    per.add_argument("--law", default=None, help=f"one of {', '.join(LAWS)}, or 'all' (default: the config's)")
    per.add_argument("--predictive", action="store_true", help="predictive hand-over (same as --handover predictive)")
    per.add_argument("--handover", choices=(*HANDOVERS, "both"), default=None,
                     help="hand-over mode(s) to run (default: reactive, the paper's)")
    per.add_argument("--duration", type=float, default=None, help="mission seconds per run (default: the full mission)")
    per.add_argument("--out", type=Path, default=Path("runs/persistent"),
                     help="report folder: one subfolder per run plus the side-by-side comparison")
    per.add_argument("--runs-dir", type=Path, default=Path("runs"),
                     help="where each run's events.jsonl and metrics.jsonl go (large; default runs/)")
    per.add_argument("--reuse", action="store_true",
                     help="report a run already in --runs-dir (finished, same settings) instead of flying it again")
    per.add_argument("--reuse-partial", action="store_true",
                     help="with --reuse: report a run in --runs-dir that did not finish as it is (partial window)")
    per.add_argument("--no-live", action="store_true", help="print progress lines instead of the live view")
    per.set_defaults(func=cmd_persistent)
    sweep.add_parser(sub)


def _config(path: Path | None) -> MissionConfig:
    return load_config(path if path is not None else default_config_path())


def _print_summary(s: dict[str, Any], out: Path) -> None:
    def f(key: str, spec: str) -> str:
        v = s.get(key)
        return "n/a" if v is None else format(v, spec)

    print(f"{s['law']}/{s['handover']}: mean coverage {f('mean_coverage', '.3f')} (std {f('std_coverage', '.3f')}) "
          f"over {f('window_start_s', '.0f')}-{f('window_end_s', '.0f')} s; dockings {s['dockings_ok']}/{s['dockings']}; "
          f"fail-safe {s['failsafe']}; min air voltage {f('min_air_voltage_v', '.2f')} V; mission "
          f"{f('mission_s', '.0f')} s in {f('wall_s', '.1f')} s wall ({f('realtime_factor', '.1f')}x)", flush=True)
    print(f"report: {out}", flush=True)


def _with_progress(cfg: MissionConfig, title: str, no_live: bool,
                   run: Callable[[LiveProgress], PersistentResult]) -> PersistentResult:
    progress = LiveProgress(expected_mission_s(cfg), title, live=False if no_live else None)
    try:
        return run(progress)
    finally:
        progress.close()


def cmd_demo(args: argparse.Namespace) -> int:
    from gcs.lab.report import write_run_report

    cfg = experiment_config(apply_failsafe_flag(_config(args.config), args), law=args.law,
                            predictive=True if args.predictive else None,
                            duration_s=args.duration)
    web = web_settings(args)
    out = check_out_folder(args.out or Path("runs") / f"demo-{time.strftime('%Y%m%d-%H%M%S')}")
    write_scene_file(cfg, out)
    if args.realtime or args.speedup is not None:
        result = _demo_udp(cfg, out, args.speedup or 1.0, args.no_live, args)
    else:
        print(f"gcs demo: {len(cfg.vehicles)} vehicles, law {cfg.control.law}, {cfg.mission.handover} hand-over, "
              f"virtual clock through MAVLink; run folder {out}", flush=True)
        if web is None:
            result = _with_progress(cfg, "demo", args.no_live,
                                    lambda p: run_persistent(cfg, on_progress=p, out_dir=out))
        else:
            result = _with_progress(cfg, "demo", args.no_live,
                                    lambda p: asyncio.run(_demo_virtual_web(cfg, out, p, web)))
    write_run_report(result, out)
    _print_summary(result.summary, out)
    return 0 if result.summary["finished"] else 1


async def _demo_virtual_web(cfg: MissionConfig, out: Path, progress: LiveProgress, web: WebSettings) -> PersistentResult:
    """The virtual-clock demo with its web view: the mission flies in slices of about
    ``WEB_SLICE_S`` of wall time, and between them the loop serves the pages (at the hub's rate,
    in wall time, whatever the mission's speed)."""
    run = PersistentRun(cfg, on_progress=progress, out_dir=out)
    try:
        page = await start_live_web(web, run.station, lambda: run.vm.now_s, None, "demo")
        run.on_records = page.source.records
        try:
            steps = 10
            while not run.done:
                started = time.perf_counter()
                run.advance(steps)
                took = time.perf_counter() - started
                steps = max(1, min(10_000, int(steps * WEB_SLICE_S / max(took, 1e-6))))
                await asyncio.sleep(0)
            result = run.result()
        finally:
            await page.stop()
    finally:
        run.close()
    return result


def _demo_udp(cfg: MissionConfig, out: Path, speedup: float, no_live: bool,
              args: argparse.Namespace | None = None) -> PersistentResult:
    """The service and the bundled fleet over UDP on 127.0.0.1 at ``speedup``, then read back."""
    from gcs.cli.mission import fly_simulated
    from gcs.lab.harness import sim_config

    cfg = sim_config(cfg, 0)
    print(f"gcs demo: real UDP on 127.0.0.1 at {speedup:g}x real time", flush=True)
    # the `gcs sim` command's own defaults, so that options it gains later keep working here
    from gcs.cli.main import build_parser

    ns = build_parser().parse_args(["sim", "--config", str(cfg.base_dir)])
    ns.out, ns.duration, ns.no_live = out, None, no_live
    if args is not None:
        ns.web, ns.web_token_file = args.web, args.web_token_file
    t0 = time.perf_counter()
    service = asyncio.run(fly_simulated(cfg, ns, speedup))
    wall_s = time.perf_counter() - t0
    result = load_persistent(cfg, out)
    result.summary = summarize(cfg, result.events, result.metrics, wall_s=wall_s, mission_s=service.mission_s,
                               finished=service.finished)
    return result


def cmd_fig4(args: argparse.Namespace) -> int:
    from gcs.lab.report import write_fig4_report

    cfg = _config(args.config)
    check_out_folder(args.out)
    print(f"gcs experiment fig4: 8 robots, 5 above v_crit = 10 V, v_s = 11 V; {args.duration:g} s at dt = {args.dt:g} s",
          flush=True)
    result = run_fig4(cfg, duration_s=args.duration, dt_s=args.dt, seed=args.seed)
    paths = write_fig4_report(result, args.out)
    for law, rate in result.decay_rate.items():
        print(f"  {law:12s} decay rate {rate:.3f} (kappa {result.kappa:g}), max speed {result.max_speed_m_s[law]:.3g} m/s, "
              f"E_C {result.e_c[law][0]:.3g} -> {result.e_c[law][-1]:.3g}", flush=True)
    print(f"report: {paths['fig4']}", flush=True)
    return 0


def _reusable(folder: Path, cfg: MissionConfig) -> bool:
    import json

    summary = folder / "summary.json"
    if not (summary.is_file() and (folder / "events.jsonl").is_file() and (folder / "metrics.jsonl").is_file()):
        return False
    s = json.loads(summary.read_text(encoding="utf-8"))
    return bool(s.get("finished")) and s.get("law") == cfg.control.law and s.get("handover") == cfg.mission.handover


def cmd_persistent(args: argparse.Namespace) -> int:
    import json

    from gcs.lab.report import write_comparison, write_run_report

    base = _config(args.config)
    check_out_folder(args.out)
    if args.law in (None, ""):
        laws = [base.control.law]
    elif args.law == "all":
        laws = list(LAWS)
    elif args.law in LAWS:
        laws = [args.law]
    else:
        raise ConfigError("--law", f"unknown law {args.law!r}; choose one of {', '.join(LAWS)} or 'all'")
    handover = args.handover or ("predictive" if args.predictive else "reactive")
    modes = list(HANDOVERS) if handover == "both" else [handover]
    summaries: list[dict[str, Any]] = []
    for law in laws:
        for mode in modes:
            cfg = experiment_config(base, law=law, predictive=mode == "predictive", duration_s=args.duration)
            name = f"{law}-{mode}"
            run_dir = args.runs_dir / f"persistent-{name}"
            if args.reuse and _reusable(run_dir, cfg):
                print(f"gcs experiment persistent: {name}: reusing {run_dir}", flush=True)
                result = load_persistent(cfg, run_dir)
            elif args.reuse and args.reuse_partial and (run_dir / "metrics.jsonl").is_file():
                result = load_persistent(cfg, run_dir)
                print(f"gcs experiment persistent: {name}: reusing {run_dir} as it is "
                      f"({result.summary['mission_s']:.0f} s, finished: {result.summary['finished']})", flush=True)
            else:
                for stale in ("events.jsonl", "metrics.jsonl", "summary.json"):
                    (run_dir / stale).unlink(missing_ok=True)
                print(f"gcs experiment persistent: {name}: flying (run folder {run_dir})", flush=True)
                def fly(p: LiveProgress, cfg: MissionConfig = cfg, run_dir: Path = run_dir) -> PersistentResult:
                    return run_persistent(cfg, on_progress=p, out_dir=run_dir)

                result = _with_progress(cfg, name, args.no_live, fly)
                (run_dir / "summary.json").write_text(json.dumps(result.summary, indent=2) + "\n", encoding="utf-8")
            write_run_report(result, args.out / name)
            _print_summary(result.summary, args.out / name)
            summaries.append(result.summary)
    paths = write_comparison(summaries, args.out, REGENERATE)
    print(f"comparison: {paths['summary']}, {paths['comparison']}, {paths['readme']}", flush=True)
    return 0 if all(s["finished"] for s in summaries) else 1
