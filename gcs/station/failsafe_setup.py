"""The autopilot's own failsafes, armed by the mission before any vehicle launches (sans-I/O).

Per vehicle, once it has been heard (its first HEARTBEAT): every parameter its
``AutopilotProfile.failsafe_params`` names is read, set where it differs and verified by a
read-back (``gcs.mavlink.params.ParamClient``), and the per-cell ones (PX4's BAT1_V_EMPTY) once the
cell count (``AutopilotProfile.cells_param``) has been read; then, with the fence enabled, the fence polygon
(the convex hull of Q and every base, grown by ``fence.margin_m``, ``gcs.mavlink.fence``) is
uploaded by the mission protocol. The vehicle is then ``ready``; a read-back that disagrees, a
parameter or an upload that failed after its retries, or a vehicle not heard within
``SETUP_TIMEOUT_S`` makes it ``failed``: the station does not launch it, and shows it RELEASED
('failsafe_readback', ``apply_gates``) with the reason in the status view (``describe``). A vehicle
first heard after that deadline (switched on late, or out of radio range at the start) gets its
own: its setup begins when it is heard and must end within ``SETUP_TIMEOUT_S`` of that; once
ready it is STANDBY like the others (event ``failsafe_setup_late``).

A resumed mission (``resume``, after ``gcs run --resume``) has no setup deadline: each vehicle's
setup runs again once it is heard disarmed (on the ground: its parameters may have been changed or
its pack and autopilot swapped while the station was down), and until then it is not launched; a
vehicle heard armed (flying on) keeps the state the journal gave it (``states``), so a vehicle
verified before is ``ready`` at once and one that was not waits until it is seen on the ground.

Events (``take_events``: ``(t_s, kind, system_id, detail)``): ``failsafe_params_verified``
(params: name -> value), ``failsafe_params_mismatch`` (param, wanted, read; one per parameter),
``failsafe_params_failed`` (param, reason: no answer), ``fence_uploaded`` (vertices),
``fence_failed`` (reason), ``failsafe_setup_failed`` (reason; the vehicle is not launched).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from gcs.common.geo import GeoOrigin, ned_m_to_latlon
from gcs.config.schema import MissionConfig
from gcs.mavlink.codec import MavlinkCodec
from gcs.mavlink.fence import FenceUploader, UploadState, fence_polygon_ned_m
from gcs.mavlink.messages import Message
from gcs.mavlink.params import ParamClient, ParamJob, ParamOutcome
from gcs.mavlink.profiles import AutopilotProfile, FailsafeSettings
from gcs.mission.planner import MissionPlanner
from gcs.mission.types import Phase

SETUP_TIMEOUT_S = 60.0
"""Mission seconds from the start within which each vehicle's setup must end (else: failed)."""
PARAM_TIMEOUT_S, PARAM_RETRIES = 1.0, 20
FENCE_TIMEOUT_S, FENCE_RETRIES = 1.5, 20
"""Each request is sent again until it is answered, within the setup's deadline: on a link that
loses 30 % of the frames each way, half the exchanges fail, and a few retries would fail the
setup of most vehicles."""
FENCE_ALT_HEADROOM_M = 3.0
"""Default fence ceiling above the highest mission altitude."""

Event = tuple[float, str, int, dict[str, Any]]


def failsafe_settings(cfg: MissionConfig) -> FailsafeSettings:
    """The config's ``autopilot_failsafes`` with its defaults resolved (v_empty, max altitude + 3 m)."""
    fs = cfg.autopilot_failsafes
    low_v = cfg.control.v_empty_v if fs.battery.low_voltage_v is None else fs.battery.low_voltage_v
    max_alt = (max(v.altitude_m for v in cfg.vehicles) + FENCE_ALT_HEADROOM_M
               if fs.fence.max_alt_m is None else fs.fence.max_alt_m)
    return FailsafeSettings(fs.gcs_loss.action, fs.gcs_loss.timeout_s, fs.battery.action, low_v,
                            fs.fence.enabled, fs.fence.action, max_alt)


def fence_vertices_e7(cfg: MissionConfig) -> list[tuple[int, int]]:
    """The fence polygon in (lat degE7, lon degE7), from Q's vertices and the bases (needs an origin)."""
    if cfg.origin is None:
        raise ValueError("the fence needs the mission's origin")
    points = np.vstack([np.asarray(cfg.region.vertices_ned_m, dtype=float),
                        np.asarray([v.base_ned_m for v in cfg.vehicles], dtype=float)])
    ring = fence_polygon_ned_m(points, cfg.autopilot_failsafes.fence.margin_m)
    lat, lon = ned_m_to_latlon(ring, GeoOrigin(cfg.origin.lat_deg, cfg.origin.lon_deg, cfg.origin.alt_m))
    return [(round(float(a) * 1e7), round(float(b) * 1e7)) for a, b in zip(lat, lon, strict=True)]


@dataclass
class _VehicleSetup:
    wanted: dict[str, float]
    per_cell: dict[str, float] = field(default_factory=dict)   # name -> pack value
    cells_param: str | None = None
    state: str = "waiting"             # waiting -> params -> fence -> ready | failed
    jobs: dict[str, ParamJob] = field(default_factory=dict)
    bad: bool = False
    failure: str = ""                  # the first thing that failed, for the status view
    deadline_s: float = math.inf       # its own deadline, when first heard after the mission's


class FailsafeSetup:
    """Failsafe setup of every configured vehicle (see the module docstring)."""

    def __init__(self, cfg: MissionConfig, profiles: Mapping[int, AutopilotProfile], codec: MavlinkCodec) -> None:
        settings = failsafe_settings(cfg)
        self.fence_e7 = fence_vertices_e7(cfg) if settings.fence_enabled else None
        self.params = ParamClient(codec, {sid: p.param_encoding for sid, p in profiles.items()},
                                  timeout_s=PARAM_TIMEOUT_S, retries=PARAM_RETRIES)
        self.fence = FenceUploader(codec, timeout_s=FENCE_TIMEOUT_S, retries=FENCE_RETRIES)
        self._vehicles = {sid: _VehicleSetup(p.failsafe_params(settings), p.failsafe_per_cell_params(settings),
                                             p.cells_param) for sid, p in profiles.items()}
        self._events: list[Event] = []
        self._deadline_s = math.inf
        self.mismatches = 0
        self.resumed = False
        self._gates: dict[int, tuple[bool, str]] = {}
        self._journaled_ready: frozenset[int] = frozenset()

    def start(self, now_s: float) -> None:
        """The mission begins (also one resumed before it began): every vehicle's setup must end
        within ``SETUP_TIMEOUT_S``."""
        self._deadline_s = now_s + SETUP_TIMEOUT_S

    def resume(self, journaled: Mapping[int, str]) -> None:
        """A resumed mission: ``journaled`` is ``states()`` as the journal held it (see the module
        docstring). No deadline: the mission already runs, an unheard vehicle is simply not launched."""
        self.resumed = True
        self._deadline_s = math.inf
        self._journaled_ready = frozenset(sid for sid, st in journaled.items() if st == "ready")

    def describe(self, system_id: int) -> str:
        """The setup of one vehicle for the status view: 'verified', 'pending (<state>)',
        'mismatch <PARAM>', 'no answer <PARAM>', 'fence failed', 'not finished'."""
        vs = self._vehicles[system_id]
        if vs.state == "ready":
            return "verified"
        if vs.state == "failed":
            return vs.failure or "failed"
        return f"pending ({vs.state})"

    def failure(self, system_id: int) -> str:
        """Why the setup of a failed vehicle failed ('' while it has not)."""
        vs = self._vehicles[system_id]
        return (vs.failure or "failed") if vs.state == "failed" else ""

    def states(self) -> dict[int, str]:
        """Each vehicle's setup state: waiting | params | fence | ready | failed."""
        return {sid: vs.state for sid, vs in self._vehicles.items()}

    def state(self, system_id: int) -> str:
        return self._vehicles[system_id].state

    @property
    def settled(self) -> bool:
        """Every vehicle ready or failed."""
        return all(v.state in ("ready", "failed") for v in self._vehicles.values())

    def heard(self, system_id: int, armed: bool, now_s: float) -> None:
        """The vehicle has been heard (a HEARTBEAT): its setup begins (once); resumed, only once it
        is heard disarmed, and an armed vehicle verified before the restart is ready at once."""
        vs = self._vehicles.get(system_id)
        if vs is not None and vs.state == "failed" and not vs.jobs and not self.resumed:
            vs.state, vs.failure, vs.bad = "waiting", "", False  # never heard before: late, not lost
            vs.deadline_s = now_s + SETUP_TIMEOUT_S
            self._events.append((now_s, "failsafe_setup_late", system_id, {"deadline_s": vs.deadline_s}))
        if vs is None or vs.state != "waiting":
            return
        if self.resumed:
            if armed:
                if system_id in self._journaled_ready:
                    vs.state = "ready"
                    self._events.append((now_s, "failsafe_setup_resumed", system_id,
                                         {"state": "ready", "why": "verified before the restart, heard flying"}))
                return
        elif not math.isfinite(self._deadline_s):
            return
        vs.state = "params"
        for name, value in vs.wanted.items():
            vs.jobs[name] = self.params.ensure(system_id, name, value, now_s)
        if vs.per_cell and vs.cells_param is not None:  # the cell count first, then per cell
            vs.jobs[vs.cells_param] = self.params.read(system_id, vs.cells_param, now_s)

    def handle_message(self, message: Message, now_s: float) -> None:
        job = self.params.handle_message(message, now_s)
        if job is not None:
            self._job_done(job, now_s)
        up = self.fence.handle_message(message, now_s)
        if up is not None:
            self._fence_done(up.system_id, up.state, up.reason, now_s)

    def poll(self, now_s: float) -> None:
        for job in self.params.poll(now_s):
            self._job_done(job, now_s)
        for up in self.fence.poll(now_s):
            self._fence_done(up.system_id, up.state, up.reason, now_s)
        if now_s >= self._deadline_s:
            for sid, vs in self._vehicles.items():
                own_s = vs.deadline_s if math.isfinite(vs.deadline_s) else self._deadline_s
                if vs.state not in ("ready", "failed") and now_s >= own_s:
                    self._fail(sid, vs, now_s, f"setup not finished within {SETUP_TIMEOUT_S:g} s ({vs.state})")

    def _job_done(self, job: ParamJob, now_s: float) -> None:
        vs = self._vehicles[job.system_id]
        if vs.state != "params":
            return
        if job.outcome is ParamOutcome.MISMATCH:
            vs.bad = True
            vs.failure = vs.failure or f"mismatch {job.name}"
            self.mismatches += 1
            self._events.append((now_s, "failsafe_params_mismatch", job.system_id,
                                 {"param": job.name, "wanted": job.wanted, "read": job.read_value}))
        elif job.outcome is ParamOutcome.TIMEOUT:
            vs.bad = True
            vs.failure = vs.failure or f"no answer {job.name}"
            self._events.append((now_s, "failsafe_params_failed", job.system_id,
                                 {"param": job.name, "reason": f"no PARAM_VALUE after {job.attempts} tries"}))
        elif job.outcome is ParamOutcome.READ and job.name == vs.cells_param:
            cells = round(job.read_value or 0.0)
            if cells >= 1:
                for name, pack_value in vs.per_cell.items():
                    vs.jobs[name] = self.params.ensure(job.system_id, name, pack_value / cells, now_s)
            else:
                vs.bad = True
                vs.failure = vs.failure or f"no cell count {job.name}"
                self._events.append((now_s, "failsafe_params_failed", job.system_id,
                                     {"param": job.name, "reason": f"cell count {job.read_value}: per-cell "
                                                                   f"{sorted(vs.per_cell)} not set"}))
        if not all(j.done for j in vs.jobs.values()):
            return
        if vs.bad:
            self._fail(job.system_id, vs, now_s, "failsafe parameters not verified")
            return
        self._events.append((now_s, "failsafe_params_verified", job.system_id,
                             {"params": {n: j.read_value for n, j in vs.jobs.items()}}))
        if self.fence_e7 is None:
            vs.state = "ready"
        else:
            vs.state = "fence"
            self.fence.start(job.system_id, self.fence_e7, now_s)

    def _fence_done(self, system_id: int, state: UploadState, reason: str, now_s: float) -> None:
        vs = self._vehicles[system_id]
        if vs.state != "fence":
            return
        if state is UploadState.DONE:
            vs.state = "ready"
            self._events.append((now_s, "fence_uploaded", system_id, {"vertices": len(self.fence_e7 or ())}))
        else:
            self._events.append((now_s, "fence_failed", system_id, {"reason": reason}))
            vs.failure = vs.failure or "fence failed"
            self._fail(system_id, vs, now_s, f"fence upload failed: {reason}")

    def _fail(self, system_id: int, vs: _VehicleSetup, now_s: float, reason: str) -> None:
        vs.state = "failed"
        vs.failure = vs.failure or ("not heard" if not vs.jobs else "not finished")
        self._events.append((now_s, "failsafe_setup_failed", system_id, {"reason": reason, "launch": False}))

    def apply_gates(self, planner: MissionPlanner, now_s: float) -> None:
        """Each vehicle's launch gate follows its setup (``MissionPlanner.set_launch_gate``): open
        once ready; a failed one is refused, and released once it is on the ground (after a
        restart it may be LOST first)."""
        applied = self._gates
        for system_id in self._vehicles:
            gate = (self.state(system_id) == "ready", self.failure(system_id))
            if applied.get(system_id) != gate or (gate[1] and planner.vehicle(system_id).phase
                                                  in (Phase.STANDBY, Phase.SWAP)):
                applied[system_id] = gate
                planner.set_launch_gate(system_id, gate[0], now_s, gate[1])

    def take_outbox(self) -> list[tuple[int, bytes]]:
        return self.params.take_outbox() + self.fence.take_outbox()

    def take_events(self) -> list[Event]:
        out, self._events = self._events, []
        return out
