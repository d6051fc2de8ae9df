"""The live source of the page: the running ground station, as a ``FrameSource`` for the hub.

``LiveSource(station, now_s, speedup)`` builds one frame per hub period from the station
(``gcs.web.view_model``), in the service's own loop between ticks; ``records(events, rows)`` is
handed every tick's events and metrics rows (the service's ``on_records``), which feed the charts'
history and the events feed. ``command(...)`` applies an operator command through the station's
one entry point (``GroundStation.operator_command``) at the mission time of the moment.

Each message to a page is ``{"type": "frame", "frame": ..., "history": ..., "events": [...]}``;
the first (``hello``) also has ``scene``, ``mode`` and ``controls``, and ``history_reset``.
``frame.clock`` has the set speed (mission s per wall s, None when the mission runs on a
virtual clock as fast as it can), the measured one, and ``built_unix_s``: with each vehicle's
``position_age_s`` the page computes the telemetry-to-screen latency.
"""

from __future__ import annotations

import json
import time
from collections import deque
from collections.abc import Callable
from typing import Any

from gcs.edge.outputs import json_safe
from gcs.station.ground_station import GroundStation
from gcs.station.operator import OPERATOR_COMMANDS
from gcs.web.history import ChartHistory, EventFeed
from gcs.web.hub import Client
from gcs.web.scene import build_scene
from gcs.web.view_model import build_frame

SPEED_WINDOW_S = 3.0
"""Wall seconds over which the measured speed is averaged."""


def dumps(value: Any) -> str:
    """Compact JSON; NaN and infinities (rare: not worth a pass when there are none) as null."""
    try:
        return json.dumps(value, separators=(",", ":"), allow_nan=False)
    except ValueError:
        return json.dumps(json_safe(value), separators=(",", ":"), allow_nan=False)


class SpeedMeter:
    """Mission seconds per wall second over the last ``window_s`` of wall time."""

    def __init__(self, window_s: float = SPEED_WINDOW_S) -> None:
        self.window_s = window_s
        self._samples: deque[tuple[float, float]] = deque()

    def add(self, wall_s: float, mission_s: float) -> float | None:
        samples = self._samples
        samples.append((wall_s, mission_s))
        while len(samples) > 2 and wall_s - samples[1][0] >= self.window_s:
            samples.popleft()
        (w0, m0), (w1, m1) = samples[0], samples[-1]
        return None if w1 - w0 < 0.2 else round((m1 - m0) / (w1 - w0), 3)


class LiveSource:
    """The page's data from a running ``GroundStation`` (see the module docstring)."""

    mode = "live"

    def __init__(self, station: GroundStation, now_s: Callable[[], float], speedup: float | None,
                 controls: bool = True, stats: Callable[[], dict[str, int]] | None = None) -> None:
        self.station, self.now_s, self.speedup = station, now_s, speedup
        self.scene = build_scene(station.cfg)
        self._scene_json = dumps(self.scene)
        self.history = ChartHistory()
        self.events = EventFeed()
        self.controls = {"available": controls, "commands": list(OPERATOR_COMMANDS)}
        self.stats = stats
        self.web_counters: dict[str, int] = {"commands": 0, "refused": 0}
        self._speed = SpeedMeter()
        self._frame: str | None = None
        self._stale = True
        self.frames_built = 0

    def records(self, events: list[dict[str, Any]], rows: list[dict[str, Any]]) -> None:
        """A tick's events and metrics rows (the service's ``on_records``)."""
        if events:
            self.events.add(events)
        if rows:
            self.history.add_rows(rows)

    def publish(self, wall_s: float) -> None:
        """A new period: the next page that is ready gets a frame built then (``message_for``), and
        the pages ready in the same period share it; none is built while every page is busy."""
        self._stale = True

    def build(self, wall_s: float) -> None:
        """Build the frame of the moment (shared by every page sent it until the next period)."""
        self._stale = False
        now_s = self.now_s()
        frame = build_frame(self.station, now_s)
        frame["clock"] = {"speedup": self.speedup, "measured_speed": self._speed.add(wall_s, now_s),
                          "built_unix_s": wall_s}
        frame["counters"]["web"] = {**(self.stats() if self.stats is not None else {}), **self.web_counters}
        self._frame = dumps(frame)
        self.frames_built += 1

    def message_for(self, client: Client, wall_s: float) -> str | None:
        if self._frame is None or self._stale:
            self.build(wall_s)
        assert self._frame is not None
        parts = ['{"type":"frame"']
        if not client.hello_sent:
            client.hello_sent = True
            parts.append(f',"mode":"live","history_reset":true,"scene":{self._scene_json},'
                         f'"controls":{dumps(self.controls)}')
        parts.append(f',"frame":{self._frame}')
        history = self.history.since(client.history_seq)
        if history is not None:
            client.history_seq = history["seq"]
            parts.append(f',"history":{dumps(history)}')
        events = self.events.since(client.event_seq)
        if events:
            client.event_seq = self.events.seq
            parts.append(f',"events":{dumps(events)}')
        parts.append("}")
        return "".join(parts)

    def client_message(self, client: Client, data: dict[str, Any]) -> None:
        raise ValueError("a live view takes no messages from the page (controls are POST /api/command)")

    def hello(self) -> str:
        """Everything a page needs at once (``GET /api/state``): what a new page's first message
        holds, with a frame built now."""
        self.build(time.time())
        message = self.message_for(Client(peer="api"), time.time())
        assert message is not None
        return message

    def command(self, command: str, system_id: int | None, via: str) -> dict[str, Any]:
        """Apply an operator command now (``OperatorCommandError`` for a bad one)."""
        record = self.station.operator_command(command, self.now_s(), system_id, via)
        self.web_counters["commands"] += 1
        return record

    def refused(self, reason: str, via: str, log_event: bool) -> None:
        """A control request refused before it reached the station (no or a wrong token); with
        ``log_event`` it also goes to the events log (the server rate-limits that)."""
        self.web_counters["refused"] += 1
        if log_event:
            self.station._event(self.now_s(), "operator_command_refused", None,
                                {"reason": reason, "via": via, "refused_so_far": self.web_counters["refused"]})
