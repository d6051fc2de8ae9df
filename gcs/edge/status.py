"""The live status view: one table row per vehicle (phase, mode, voltage, v_crit, alpha, the
battery model disagreement ratio, cycles, link) under a header line with mission time, coverage
quality, E_C, the link's drop counters and the invariant violations (``gcs.station.invariants``),
and with signing the frames it rejected; above it, in bold red, the one warning that the run's
files could not be written (a full disk: the mission goes on). A RELEASED vehicle (someone else flies it) shows why:
override, disarmed_in_air, landed_away, crashed, failsafe_readback; the last column is each
vehicle's autopilot failsafe setup: verified, pending (its step), mismatch <PARAM>, no answer
<PARAM>, fence failed, not heard, not finished, or off.

``render_status(station, now_s)`` builds a rich renderable from the station's state; the service
shows it in a ``rich.live.Live`` on a terminal and prints a one-line summary otherwise.
"""

from __future__ import annotations

import math
from typing import Any

from rich.console import Group
from rich.table import Table
from rich.text import Text

from gcs.station.ground_station import GroundStation

_PHASE_STYLE = {"cover": "green", "failsafe": "bold red", "exit": "yellow", "land": "yellow",
                "swap": "cyan", "standby": "blue", "lost": "bold magenta", "faulted": "bold red",
                "launch": "white", "transit_in": "white", "done": "dim", "released": "bold yellow"}


_FAILSAFE_STYLE = {"verified": "green", "pending": "yellow", "off": "dim"}


def _fmt(value: Any, spec: str) -> str:
    return "-" if value is None or (isinstance(value, float) and not math.isfinite(value)) else format(value, spec)


def summary_line(station: GroundStation, now_s: float) -> str:
    """Mission time, coverage, E_C, dockings and link drops in one line."""
    m = station.last_metrics or {}
    counters = station.planner.counters()
    drops = sum(v for k, v in station.codec.counters.items() if k not in ("frames", "encoded", "mavlink1", "skipped_bytes"))
    drops += station.gate.dropped  # a stranger's datagrams dropped on their header
    signing = "" if station.signing is None else f"  signing_rejected={station.counters['signing_rejected']}"
    return (f"t={now_s:8.1f}s  coverage={_fmt(m.get('coverage'), '.3f')}  E_C={_fmt(m.get('e_c'), '.3g')}  "
            f"dockings={counters['dockings_succeeded']}/{counters['dockings_attempted']}  "
            f"failsafe={counters['failsafe_activations']}  released={counters['released']}  "
            f"overrides={counters['overrides']}  dropped={drops}  "
            f"violations={station.invariants.total}{signing}")


def _model_rate(row: dict[str, Any]) -> Text:
    """The pack's measured discharge rate against the ground model (x1: they agree); red and
    flagged '!' on a battery model disagreement, 'b' when a sensor bias is being corrected."""
    text = _fmt(row.get("model_rate"), ".2f") + ("!" if row.get("battery_model_disagreement") else "")
    if row.get("voltage_bias_v"):
        text += "b"
    return Text(text, style="bold red" if row.get("battery_model_disagreement") else "")


def render_status(station: GroundStation, now_s: float, warning: str | None = None) -> Group:
    """A table of the fleet under a summary line (and ``warning`` in bold red above it: the run's
    outputs failed, ``RunOutputs.warning()``)."""
    table = Table(expand=False, header_style="bold")
    for title in ("sysid", "phase", "mode", "armed", "voltage V", "v_crit V", "alpha", "model x", "cycles", "link",
                  "failsafes"):
        table.add_column(title, justify="right" if title not in ("phase", "mode", "link", "failsafes") else "left")
    for row in station.status_rows():
        phase = row["phase"] + (f" ({row['resume_phase']})" if row.get("resume_phase") else "")
        if row.get("returning"):
            phase += " returning"
        if row.get("release_reason"):
            phase += f" ({row['release_reason']})"
        table.add_row(
            str(row["system_id"]), Text(phase, style=_PHASE_STYLE.get(row["phase"], "")), row["mode"],
            "yes" if row["armed"] else "no", _fmt(row["voltage_v"], ".3f"), _fmt(row["v_crit_v"], ".3f"),
            _fmt(row["alpha"], ".2f"), _model_rate(row), str(row["cycles_done"]),
            Text("ok", style="green") if row["alive"] else Text("LOST", style="bold red"),
            Text(row["failsafes"], style=_FAILSAFE_STYLE.get(row["failsafes"].split(" ")[0], "bold red")))
    lines = [Text(warning, style="bold red")] if warning else []
    return Group(*lines, Text(summary_line(station, now_s)), table)
