"""No traceback reaches a user from bad input (issue 12, item 5): over a hundred hand-written
hostile configs, files and command lines, each refused by ``gcs`` with exactly one
``gcs: error: <field>: ...`` line on stderr and exit code 2, before anything flies, within 5 s.

Most run the CLI's ``main`` in-process (the same code path as ``python -m gcs``: argv in, exit
code and stderr out); a handful run the real ``python -m gcs`` subprocess to show the two agree."""

from __future__ import annotations

import copy
import os
import shutil
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
import yaml

from gcs.cli.main import main
from gcs.config.files import MAX_CONFIG_BYTES
from gcs.config.limits import LIMITS

ROOT = Path(__file__).resolve().parents[2]
BASE: dict[str, Any] = yaml.safe_load((ROOT / "config" / "demo-3.yaml").read_text())


def _set(doc: dict[str, Any], path: tuple[Any, ...], value: Any) -> dict[str, Any]:
    doc = copy.deepcopy(doc)
    node = doc
    for key in path[:-1]:
        node = node.setdefault(key, {}) if isinstance(node, dict) else node[key]
    node[path[-1]] = value
    return doc


# (case id, YAML text, field the message must name)
Case = tuple[str, str, str]


def _dump(doc: dict[str, Any]) -> str:
    return yaml.safe_dump(doc, sort_keys=False)


def _field_cases() -> list[Case]:
    cases: list[Case] = []
    numeric: list[tuple[tuple[Any, ...], str]] = [
        (("mission", "control_rate_hz"), "mission.control_rate_hz"),
        (("mission", "duration_s"), "mission.duration_s"),
        (("mission", "launch_interval_s"), "mission.launch_interval_s"),
        (("mission", "swap_s"), "mission.swap_s"),
        (("mission", "charged_voltage_v"), "mission.charged_voltage_v"),
        (("mission", "altitude_tolerance_m"), "mission.altitude_tolerance_m"),
        (("mission", "action_backoff_s"), "mission.action_backoff_s"),
        (("mission", "action_timeout_s"), "mission.action_timeout_s"),
        (("control", "gamma"), "control.gamma"),
        (("control", "kappa"), "control.kappa"),
        (("control", "gamma_alpha"), "control.gamma_alpha"),
        (("control", "eps"), "control.eps"),
        (("control", "v_s_v"), "control.v_s_v"),
        (("control", "margin_s"), "control.margin_s"),
        (("control", "sensor_radius_m"), "control.sensor_radius_m"),
        (("control", "arrive_radius_m"), "control.arrive_radius_m"),
        (("link", "heartbeat_timeout_s"), "link.heartbeat_timeout_s"),
        (("link", "telemetry_rate_hz"), "link.telemetry_rate_hz"),
        (("link", "command_timeout_s"), "link.command_timeout_s"),
        (("link", "voltage_stale_s"), "link.voltage_stale_s"),
        (("link", "position_stale_s"), "link.position_stale_s"),
        (("origin", "alt_m"), "origin.alt_m"),
        (("vehicles", 0, "altitude_m"), "vehicles[0].altitude_m"),
        (("vehicles", 1, "speed_limit_m_s"), "vehicles[1].speed_limit_m_s"),
        (("sim", "speedup"), "sim.speedup"),
        (("sim", "vehicles", 1, "capacity_scale"), "sim.vehicles.1.capacity_scale"),
        (("sim", "vehicles", 2, "voltage_bias_v"), "sim.vehicles.2.voltage_bias_v"),
    ]
    for path, field in numeric:
        cases.append((f"{field}=1e300", _dump(_set(BASE, path, 1.0e300)), field))
        cases.append((f"{field}=nan", _dump(_set(BASE, path, float("nan"))), field))
        cases.append((f"{field}=string", _dump(_set(BASE, path, "10")), field))
    for path, field in numeric[:8]:
        cases.append((f"{field}=-1", _dump(_set(BASE, path, -1.0)), field))
        cases.append((f"{field}=true", _dump(_set(BASE, path, True)), field))
    integers: list[tuple[tuple[Any, ...], str, Any]] = [
        (("link", "command_retries"), "link.command_retries", 10**9),
        (("link", "gcs_system_id"), "link.gcs_system_id", 256),
        (("vehicles", 2, "system_id"), "vehicles[2].system_id", 0),
        (("sim", "seed"), "sim.seed", 2**70),
        (("sim", "seed"), "sim.seed", -1),
        (("mission", "field_count"), "mission.field_count", 300),
        (("mission", "cycles"), "mission.cycles", 10**12),
        (("mission", "cycles"), "mission.cycles", 2.5),
    ]
    for path, field, value in integers:
        cases.append((f"{field}={value}", _dump(_set(BASE, path, value)), field))
    text = _dump(BASE)
    cases += [
        ("duration 401 digits", text.replace("duration_s: 420", "duration_s: " + "9" * 401), "mission.duration_s"),
        ("control_rate 1.0e+300", text.replace("control_rate_hz: 10", "control_rate_hz: 1.0e+300"),
         "mission.control_rate_hz"),
        ("seed 5001 digits", text.replace("seed: 3", "seed: " + "7" * 5001), "<file>"),
        ("5000 nested [", "mission: " + "[" * 5000 + "\n", "<file>"),
        ("5000 nested {", "mission: " + "{a: " * 5000 + "\n", "<file>"),
        ("python tag", text + "evil: !!python/object/apply:os.system ['true']\n", "<file>"),
        ("billion laughs", "a: &a [x,x,x,x,x,x,x,x,x]\nb: &b [*a,*a,*a,*a,*a,*a,*a,*a,*a]\n"
                           "c: &c [*b,*b,*b,*b,*b,*b,*b,*b,*b]\nd: [*c,*c,*c,*c,*c,*c,*c,*c,*c]\n", "a"),
        ("tab indent", "mission:\n\tduration_s: 5\n", "<file>"),
        ("unclosed quote", 'link: {connection: "udpin:1\n', "<file>"),
        ("empty", "", "<root>"),
        ("a list", "- 1\n- 2\n", "<root>"),
        ("a scalar", "42\n", "<root>"),
        ("unknown key", text + "mision: {}\n", "mision"),
        ("removed key", _dump(_set(BASE, ("mission", "action_retries"), 3)), "mission.action_retries"),
        ("bad law", _dump(_set(BASE, ("control", "law"), "warp")), "control.law"),
        ("bad connection", _dump(_set(BASE, ("link", "connection"), "udpin:999.0.0.1:99999")), "link.connection"),
        ("bad on_error", _dump(_set(BASE, ("outputs", "on_error"), "explode")), "outputs.on_error"),
        ("outputs a list", _dump(_set(BASE, ("outputs",), [1])), "outputs"),
        ("no vehicles", _dump(_set(BASE, ("vehicles",), [])), "vehicles"),
        ("vehicle a string", _dump(_set(BASE, ("vehicles",), ["x"])), "vehicles[0]"),
        ("duplicate ids", _dump(_set(BASE, ("vehicles", 1, "system_id"), 1)), "vehicles[1].system_id"),
        ("inline key", _dump(_set(BASE, ("link", "signing"), {"key": "secret"})), "link.signing.key"),
        ("missing battery model", _dump(_set(BASE, ("battery_model",), "nope.yaml")), "battery_model"),
        ("battery model is a dir", _dump(_set(BASE, ("battery_model",), ".")), "vehicles[0].battery_model"),
        ("latitude 91", _dump(_set(BASE, ("origin", "lat_deg"), 91.0)), "origin.lat_deg"),
        ("coordinate 1e300", _dump(_set(BASE, ("region", "vertices_ned_m", 1, 1), 1e300)), "region.vertices_ned_m[1][1]"),
        ("gaussian sigma 1e300", _dump(_set(BASE, ("density",), {"kind": "gaussian", "components": [
            {"centre_ned_m": [1.0, 1.0], "sigma_m": 1e300}]})), "density.components[0].sigma_m"),
        ("fence timeout", _dump(_set(BASE, ("autopilot_failsafes", "gcs_loss", "timeout_s"), 1e9)),
         "autopilot_failsafes.gcs_loss.timeout_s"),
    ]
    return cases


FIELD_CASES = _field_cases()


@pytest.fixture(scope="module")
def config_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("hostile")
    shutil.copytree(ROOT / "config" / "battery", d / "battery")
    return d


def refused(argv: list[str], field: str, capsys: pytest.CaptureFixture[str]) -> str:
    """Run ``gcs argv`` in-process; assert one ``gcs: error: <field>`` line, exit 2, in 5 s."""
    started = time.monotonic()
    code = main(argv)
    elapsed_s = time.monotonic() - started
    out, err = capsys.readouterr()
    assert code == 2, (code, err)
    assert err.count("\n") == 1 and err.startswith("gcs: error: "), err[:2000]
    assert f"gcs: error: {field}" in err, err
    assert "Traceback" not in out + err
    assert elapsed_s < 5.0, elapsed_s
    return err


@pytest.mark.parametrize(("text", "field"), [(t, f) for _, t, f in FIELD_CASES], ids=[c for c, _, _ in FIELD_CASES])
def test_hostile_config(config_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], text: str,
                        field: str) -> None:
    path = config_dir / f"case-{os.getpid()}-{abs(hash(text))}.yaml"
    path.write_text(text)
    try:
        refused(["sim", "--config", str(path), "--out", str(tmp_path / "out")], field, capsys)
    finally:
        path.unlink()
    assert not (tmp_path / "out" / "events.jsonl").exists()  # nothing flew, nothing was logged


def _config_file(config_dir: Path, tmp_path: Path) -> Path:
    path = tmp_path / "demo.yaml"
    path.write_text(_dump(_set(BASE, ("battery_model",), str(config_dir / "battery" / "lipo3s-hover.yaml"))))
    return path


def _file_case(kind: str, tmp_path: Path) -> Path:
    target = tmp_path / f"cfg-{kind}"
    if kind == "fifo":
        os.mkfifo(target)
    elif kind == "dev-zero":
        target.symlink_to("/dev/zero")
    elif kind == "directory":
        target.mkdir()
    elif kind == "huge":
        target.write_bytes(b"#" * (MAX_CONFIG_BYTES + 1))
    elif kind == "binary":
        target.write_bytes(bytes(range(256)) * 4)
    elif kind == "dangling":
        target.symlink_to(tmp_path / "nowhere")
    return target


@pytest.mark.parametrize("kind", ["fifo", "dev-zero", "directory", "huge", "binary", "dangling", "missing"])
def test_hostile_config_files(kind: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    refused(["sim", "--config", str(_file_case(kind, tmp_path)), "--out", str(tmp_path / "out")], "<file>", capsys)


def _out_case(kind: str, tmp_path: Path) -> Path:
    if kind == "existing file":
        (tmp_path / "f").write_text("x")
        return tmp_path / "f"
    if kind == "under a file":
        (tmp_path / "f").write_text("x")
        return tmp_path / "f" / "sub" / "run"
    if kind == "in /proc":
        return Path("/proc/self/gcs-run")
    if kind == "dev null":
        return Path("/dev/null")
    raise AssertionError(kind)


@pytest.mark.parametrize("kind", ["existing file", "under a file", "in /proc", "dev null"])
def test_hostile_out(kind: str, config_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    cfg = _config_file(config_dir, tmp_path)
    refused(["sim", "--config", str(cfg), "--out", str(_out_case(kind, tmp_path)), "--no-live"], "--out", capsys)


def test_read_only_out_folder(config_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A read-only folder (for root, whom permissions do not stop: a read-only bind mount)."""
    ro = tmp_path / "ro"
    ro.mkdir()
    if os.geteuid() == 0:
        try:
            subprocess.run(["mount", "--bind", "-o", "ro", str(ro), str(ro)], check=True, capture_output=True, timeout=10)
        except (OSError, subprocess.SubprocessError) as exc:
            pytest.skip(f"root and cannot bind-mount read-only here: {exc}")
    else:
        ro.chmod(0o500)
    try:
        err = refused(["sim", "--config", str(_config_file(config_dir, tmp_path)), "--out", str(ro / "run")], "--out",
                      capsys)
        assert "cannot write" in err
    finally:
        if os.geteuid() == 0:
            subprocess.run(["umount", str(ro)], check=True, capture_output=True, timeout=10)
        ro.chmod(0o700)


ARG_CASES: list[tuple[str, list[str], str]] = [
    ("speedup 0", ["--speedup", "0"], "--speedup"),
    ("speedup nan", ["--speedup", "nan"], "--speedup"),
    ("speedup inf", ["--speedup", "inf"], "--speedup"),
    ("speedup 1e300", ["--speedup", "1e300"], "--speedup"),
    ("duration -5", ["--duration", "-5"], "--duration"),
    ("duration nan", ["--duration", "nan"], "--duration"),
    ("duration 1e300", ["--duration", "1e300"], "--duration"),
    ("port 70000", ["--port", "70000"], "--port"),
    ("port -1", ["--port", "-1"], "--port"),
    ("resume without out", ["--resume"], "--resume"),
]


@pytest.mark.parametrize(("extra", "field"), [(a, f) for _, a, f in ARG_CASES], ids=[c for c, _, _ in ARG_CASES])
def test_hostile_arguments(extra: list[str], field: str, config_dir: Path, tmp_path: Path,
                           capsys: pytest.CaptureFixture[str]) -> None:
    argv = ["sim", "--config", str(_config_file(config_dir, tmp_path))]
    if "--resume" not in extra:
        argv += ["--out", str(tmp_path / "out")]
    refused(argv + extra, field, capsys)


def _battery_log(tmp_path: Path, scale: float) -> Path:
    path = tmp_path / "log.csv"
    path.write_text("t_s,voltage\n" + "".join(f"{i},{(12.6 - 0.002 * i) * scale}\n" for i in range(400)))
    return path


BATTERY_CASES: list[tuple[str, Callable[[Path], list[str]]]] = [
    ("millivolts", lambda p: [str(_battery_log(p, 1000.0))]),
    ("per cell", lambda p: [str(_battery_log(p, 1 / 3))]),
    ("bad bound", lambda p: [str(_battery_log(p, 1.0)), "--max-rmse-mv", "nan"]),
    ("cells 99", lambda p: [str(_battery_log(p, 1.0)), "--cells", "99"]),
]


@pytest.mark.parametrize("make", [m for _, m in BATTERY_CASES], ids=[c for c, _ in BATTERY_CASES])
def test_hostile_battery_logs(make: Callable[[Path], list[str]], tmp_path: Path,
                              capsys: pytest.CaptureFixture[str]) -> None:
    refused(["battery", "fit", *make(tmp_path)], "battery fit", capsys)


def test_there_are_over_a_hundred_cases() -> None:
    n = len(FIELD_CASES) + 7 + 4 + 1 + len(ARG_CASES) + len(BATTERY_CASES)
    assert n >= 100, n
    assert {f.split("[")[0] for _, _, f in FIELD_CASES} & {k.split("[")[0] for k in LIMITS}


@pytest.mark.parametrize(("name", "make", "field"), [
    ("control_rate 1e300", lambda d, t: ["sim", "--config", str(_write(t, FIELD_CASES[0][1]))], "mission.control_rate_hz"),
    ("dev zero", lambda d, t: ["sim", "--config", str(_file_case("dev-zero", t))], "<file>"),
    ("deep nesting", lambda d, t: ["sim", "--config", str(_write(t, "m: " + "[" * 5000))], "<file>"),
    ("out is a file", lambda d, t: ["sim", "--config", str(_config_file(d, t)), "--out", str(_out_case("existing file", t))],
     "--out"),
])
def test_real_subprocess_agrees(name: str, make: Callable[[Path, Path], list[str]], field: str, config_dir: Path,
                                tmp_path: Path) -> None:
    shutil.copytree(ROOT / "config" / "battery", tmp_path / "battery")
    argv = make(config_dir, tmp_path)
    if "--out" not in argv:
        argv += ["--out", str(tmp_path / "out")]
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.run([sys.executable, "-m", "gcs", *argv], capture_output=True, text=True, timeout=60,
                          env=env, cwd=tmp_path)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.count("\n") == 1 and proc.stderr.startswith(f"gcs: error: {field}"), proc.stderr[:2000]


def _write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "case.yaml"
    path.write_text(text)
    return path
