"""Mission benchmark: the whole persistent experiment on the virtual clock, through MAVLink.

The ground station and the 7 simulated vehicles of config/persistent-7.yaml exchange real MAVLink
bytes (``gcs.simharness.VirtualMission``) on one virtual clock: no sockets, no sleeping. By default
the full mission runs (12 cycles each, about 4 hours, 84 dockings); ``--duration S`` ends it after
S mission seconds (vehicles are then brought home). Prints the wall time, the real-time factor and
the paper's summary (``gcs.experiments.summarize``). The process's CPU time is printed too: on a
machine shared with other work, wall time exceeds CPU time.

The last line is one JSON object with at least ``wall_s``, ``realtime_factor``, ``mean_coverage``,
``dockings``, ``dockings_ok``, ``failsafe``, ``min_air_voltage_v``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from gcs.config.loader import load_config  # noqa: E402
from gcs.control.laws import LAWS  # noqa: E402
from gcs.lab.experiments import run_persistent  # noqa: E402

CONFIG = Path(__file__).resolve().parents[1] / "config" / "persistent-7.yaml"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=None, help="mission seconds (default: the full mission)")
    parser.add_argument("--law", choices=LAWS, default=None, help="control law (default: the config's)")
    parser.add_argument("--handover", choices=("reactive", "predictive"), default=None,
                        help="hand-over mode (default: the config's)")
    parser.add_argument("--config", type=Path, default=CONFIG)
    parser.add_argument("--out", type=Path, default=None, help="also write events/metrics to this folder")
    args = parser.parse_args(argv)

    cfg = load_config(args.config)
    cpu0 = time.process_time()
    result = run_persistent(cfg, duration_s=args.duration, law=args.law,
                            predictive=None if args.handover is None else args.handover == "predictive",
                            out_dir=args.out)
    cpu_s = time.process_time() - cpu0
    s = result.summary
    print(f"mission: {s['mission_s']:.0f} s of mission time ({'finished' if s['finished'] else 'not finished'}), "
          f"law {s['law']}, {s['handover']} hand-over")
    print(f"wall: {s['wall_s']:.1f} s (cpu {cpu_s:.1f} s); real-time factor {s['realtime_factor']:.1f}x "
          f"({s['mission_s'] / max(cpu_s, 1e-9):.1f}x per CPU second)")
    print(f"coverage over the window {s['window_start_s']:.0f}-{s['window_end_s']:.0f} s: mean "
          f"{s['mean_coverage']:.4f}, std {s['std_coverage']:.4f}")
    print(f"dockings {s['dockings_ok']}/{s['dockings']}, fail-safe {s['failsafe']}, "
          f"lowest voltage in the air {s['min_air_voltage_v']:.3f} V")
    out = {k: s[k] for k in ("wall_s", "realtime_factor", "mean_coverage", "std_coverage", "dockings", "dockings_ok",
                             "failsafe", "min_air_voltage_v", "mission_s", "finished", "law", "handover",
                             "window_start_s", "window_end_s")}
    out["cpu_s"] = round(cpu_s, 3)
    out["cpu_realtime_factor"] = round(s["mission_s"] / cpu_s, 2) if cpu_s > 0 else None
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
