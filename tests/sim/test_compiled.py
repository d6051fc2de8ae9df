"""The compiled simulator (vehicle_sim.compiled): used when built and current, never when stale or
switched off, and the same bytes as its sources.

The equality runs the same seeded work twice in fresh interpreters, compiled and with
``ECG_COMPILED=0``: the persistent demo mission through the station (both personalities, every
phase, both directions of the link, in the tlog) and a fleet streaming every firmware stream over
lossy, delaying, duplicating, reordering, blacked-out and dying links, one vehicle signing, a second
ground station with its own rates, arm commands."""

from __future__ import annotations

import importlib.machinery
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from vehicle_sim import compiled

ROOT = Path(__file__).resolve().parents[2]


def test_the_decision() -> None:
    n = len(compiled.MODULES)
    assert compiled.decide(None, "abc\n", "abc", n, n) == (True, f"compiled ({n} modules, mypyc)")
    assert compiled.decide("1", "abc", "abc", n, n)[0]
    assert compiled.decide("0", "abc", "abc", n, n) == (False, "source (ECG_COMPILED=0)")
    assert compiled.decide(None, None, "abc", 0, n) == (False, "source (not compiled: make compiled)")
    assert "incomplete" in compiled.decide(None, "abc", "abc", n - 1, n)[1]
    assert "incomplete" in compiled.decide(None, None, "abc", n, n)[1]  # the stamp is written last
    stale = compiled.decide(None, "abc", "abd", n, n)
    assert stale == (False, "source (the sources changed since the compiled build: make compiled)")
    with pytest.raises(ValueError, match="ECG_COMPILED='yes'"):
        compiled.decide("yes", "abc", "abc", n, n)


def test_the_digest_covers_every_source_it_was_compiled_against(tmp_path: Path) -> None:
    digest = compiled.sources_digest()
    assert digest == compiled.sources_digest() and len(digest) == 64
    covered = set(compiled.digested_sources())
    assert {compiled.source_path(m) for m in compiled.MODULES} <= covered
    assert {ROOT / "vehicle_sim" / "params.py", ROOT / "mavwire" / "frame.py"} <= covered  # imported, not compiled
    a, b = tmp_path / "a.py", tmp_path / "b.py"
    a.write_text("x = 1\n")
    b.write_text("y = 2\n")
    before = compiled.sources_digest([a, b], tmp_path)
    b.write_text("y = 3\n")
    assert compiled.sources_digest([a, b], tmp_path) != before
    b.write_text("y = 2\n")
    assert compiled.sources_digest([a, b], tmp_path) == before
    b.rename(tmp_path / "c.py")
    assert compiled.sources_digest([a, tmp_path / "c.py"], tmp_path) != before  # a name is part of it


def _in_use() -> dict[str, str]:
    return {m: sys.modules[m].__file__ or "" for m in compiled.MODULES if m in sys.modules}


def test_built_and_in_use_wherever_it_can_be_built() -> None:
    """Where this machine can compile (CI can), ``make`` has built it and the tests run it."""
    missing = compiled.missing_prerequisites()
    if missing:
        pytest.skip(f"this machine cannot compile the simulator: {missing}")
    if os.environ.get(compiled.ENV_VAR, "").strip() == "0":
        pytest.skip("ECG_COMPILED=0")
    assert compiled.ACTIVE, f"{compiled.STATUS}: `make test` builds it (tools/build_compiled.py)"
    import vehicle_sim.vehicle  # noqa: F401  (imports every compiled module)

    assert all(path.endswith(tuple(importlib.machinery.EXTENSION_SUFFIXES)) for path in _in_use().values())
    assert set(_in_use()) == set(compiled.MODULES)


_SCRIPT = """
import hashlib, json, sys, tempfile
from pathlib import Path
from vehicle_sim import compiled
from gcs.config.loader import load_config
from gcs.lab.experiments import run_persistent
sys.path.insert(0, str(Path(sys.argv[1]) / "benchmarks"))
from sim import _setups
from vehicle_sim.runner import VirtualFleet
out = {"status": compiled.STATUS, "modules": {m: sys.modules[m].__file__ for m in compiled.MODULES}}
with tempfile.TemporaryDirectory() as d:
    r = run_persistent(load_config(Path(sys.argv[1]) / "config" / "demo-3.yaml"), duration_s=float(sys.argv[2]),
                       out_dir=d, tlog=True)
    out["tlog"] = hashlib.sha256((Path(d) / "telemetry.tlog").read_bytes()).hexdigest()
    out["events"] = hashlib.sha256(json.dumps(r.events, sort_keys=True, default=str).encode()).hexdigest()
    out["launches"] = sum(e["event"] == "launch" for e in r.events)
    out["dockings"] = r.summary.get("dockings")
import dataclasses
from pymavlink.dialects.v20 import ardupilotmega as mavlink
from vehicle_sim.fault_spec import Faults
from vehicle_sim.fleet import VehicleSetup
from vehicle_sim.params import SigningParams
h = hashlib.sha256()
setups = _setups(6, streams="firmware")
knobs = [Faults(loss_prob=0.2, delay_s=0.1, jitter_s=0.05), Faults(duplicate_prob=0.3, reorder_prob=0.3),
         Faults(blackout_windows_s=((5.0, 9.0),), silent_after_s=25.0)]
setups = [VehicleSetup(s.params, faults=knobs[i % 3]) for i, s in enumerate(setups)]
setups[1] = VehicleSetup(dataclasses.replace(setups[1].params, signing=SigningParams(b"k" * 32, require=False)),
                         faults=setups[1].faults)
fleet = VirtualFleet(setups, seed=3, dt_s=0.1)
peer = mavlink.MAVLink(None, srcSystem=200, srcComponent=190)
for tick in range(300):
    if tick % 10 == 0:  # a second ground station asks for its own rate, and every vehicle is asked to arm
        for sid in fleet.vehicles:
            fleet.stepper.deliver(peer.command_long_encode(sid, 1, 511, 0, 33, 250000, 0, 0, 0, 0, 0).pack(peer),
                                  fleet.now_s(), sid, peer=1)
            fleet.send(peer.command_long_encode(sid, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0).pack(peer), sid)
    for sid, datagram in fleet.step():
        h.update(bytes([sid]) + datagram)
    for sid, link, datagram in fleet.stepper.link_datagrams:
        h.update(bytes([sid, link]) + datagram)
out["fleet"] = h.hexdigest()
out["fleet_counters"] = json.dumps(fleet.counters(), sort_keys=True)
out["fleet_vehicle_counters"] = json.dumps({sid: v.counters.as_dict() for sid, v in fleet.vehicles.items()})
print(json.dumps(out))
"""


def test_compiled_and_source_give_the_same_bytes() -> None:
    if not compiled.ACTIVE:
        pytest.skip(f"the simulator is not compiled here: {compiled.STATUS}")
    runs = {}
    procs = {}
    for switch in ("1", "0"):
        env = {**os.environ, compiled.ENV_VAR: switch}
        procs[switch] = subprocess.Popen([sys.executable, "-c", _SCRIPT, str(ROOT), "420"], env=env, cwd=ROOT,
                                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    for switch, proc in procs.items():
        out, err = proc.communicate(timeout=600)
        assert proc.returncode == 0, err
        runs[switch] = json.loads(out.splitlines()[-1])
    fast, source = runs["1"], runs["0"]
    assert fast["status"].startswith("compiled") and source["status"] == "source (ECG_COMPILED=0)"
    assert all(path.endswith(tuple(importlib.machinery.EXTENSION_SUFFIXES)) for path in fast["modules"].values())
    assert all(path.endswith(".py") for path in source["modules"].values())
    assert fast["launches"] >= 3 and fast["dockings"] >= 1  # the run flew: launches, a docking
    for key in ("tlog", "events", "fleet", "fleet_counters", "fleet_vehicle_counters", "launches", "dockings"):
        assert fast[key] == source[key], key


_STATUS = """
import json, sys
import vehicle_sim.vehicle as v
from vehicle_sim import compiled
print(json.dumps({"status": compiled.STATUS, "file": v.__file__}))
"""


def _status_with(directory: Path) -> dict[str, str]:
    env = {**os.environ, compiled.DIR_ENV_VAR: str(directory)}
    env.pop(compiled.ENV_VAR, None)
    done = subprocess.run([sys.executable, "-c", _STATUS], env=env, cwd=ROOT, capture_output=True, text=True,
                          timeout=120, check=True)
    result: dict[str, str] = json.loads(done.stdout)
    return result


def test_a_stale_or_partial_build_is_never_imported(tmp_path: Path) -> None:
    """Through the import itself (fresh interpreters): a copy of the build runs from where it is; with
    its stamp of other sources, or without its group library, the sources run."""
    if not compiled.ACTIVE:
        pytest.skip(f"the simulator is not compiled here: {compiled.STATUS}")
    copy = tmp_path / "build"
    shutil.copytree(compiled.build_dir(), copy)
    good = _status_with(copy)
    assert good["status"].startswith("compiled") and good["file"].startswith(str(copy))
    (copy / compiled.STAMP_NAME).write_text("0" * 64 + "\n")
    stale = _status_with(copy)
    assert stale == {"status": "source (the sources changed since the compiled build: make compiled)",
                     "file": str(ROOT / "vehicle_sim" / "vehicle.py")}
    shutil.copy(compiled.build_dir() / compiled.STAMP_NAME, copy / compiled.STAMP_NAME)
    compiled.extension_path(copy, compiled.GROUP_LIBRARY).unlink()
    partial = _status_with(copy)
    assert partial["status"] == "source (the compiled build is incomplete: make compiled)"
    assert partial["file"] == str(ROOT / "vehicle_sim" / "vehicle.py")
    assert _status_with(tmp_path / "nothing")["status"] == "source (not compiled: make compiled)"


def test_what_the_compiled_code_reads_as_an_int_is_refused_by_name_when_it_is_not_one() -> None:
    from vehicle_sim.params import BatteryParams, VehicleParams

    with pytest.raises(ValueError, match=r"BatteryParams.cells must be an integer, got 4.0"):
        BatteryParams(cells=4.0)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"VehicleParams.gcs_system_id must be an integer, got True"):
        VehicleParams(gcs_system_id=True)


def test_a_datagram_may_be_any_bytes_like_object() -> None:
    from pymavlink.dialects.v20 import ardupilotmega as mavlink

    from vehicle_sim.params import VehicleParams
    from vehicle_sim.vehicle import SimVehicle

    mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    frame = mav.heartbeat_encode(6, 8, 0, 0, 0, 3).pack(mav)
    vehicle = SimVehicle(VehicleParams(system_id=1))
    for datagram in (frame, bytearray(frame), memoryview(frame)):
        vehicle.receive(datagram, 0.0)
    assert vehicle.counters.received_messages == 3 and vehicle.counters.garbage_bytes == 0


def test_an_in_place_builds_leftovers_are_found(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """What an in-place build left beside the sources (a plain import would prefer it) is found, for
    the build to remove; a source alone is not."""
    package = tmp_path / "vehicle_sim"
    package.mkdir()
    (package / "geo.py").write_text("")
    (package / "telemetry.py").write_text("")
    suffix = importlib.machinery.EXTENSION_SUFFIXES[0]
    (package / f"geo{suffix}").write_bytes(b"")
    (tmp_path / f"{compiled.GROUP_LIBRARY}{suffix}").write_bytes(b"")
    monkeypatch.setattr(compiled, "ROOT", tmp_path)
    monkeypatch.setattr(compiled, "PACKAGE_DIR", package)
    assert sorted(compiled.stray_extensions()) == sorted([package / f"geo{suffix}",
                                                          tmp_path / f"{compiled.GROUP_LIBRARY}{suffix}"])
