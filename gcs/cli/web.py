"""The web view on the command line: ``--web [HOST:]PORT`` and ``--web-token-file`` on ``gcs run``,
``gcs sim`` and ``gcs demo``, and ``gcs view RUN_DIR`` (the replay of a run in the same page).

``--web`` is off by default; a bare port serves on 127.0.0.1, port 0 takes any free port, and the
page's address is printed. The controls' token is made at start and printed (with a link that
carries it in the URL's fragment, which no request sends), or read from ``--web-token-file`` (one
line, at least 16 characters, a file only its owner may read). An address that is not loopback is
refused without a token file: there the view needs the token too.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import secrets
import signal
import stat
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from gcs.common.errors import ConfigError
from gcs.config.files import FileRefused, read_regular_file
from gcs.config.schema import MissionConfig
from gcs.station.ground_station import GroundStation
from gcs.web.live import LiveSource
from gcs.web.scene import build_scene
from gcs.web.server import WebServer, WebSettings, is_loopback

SCENE_FILE = "scene.json"
MIN_TOKEN_CHARS = 16
MAX_TOKEN_BYTES = 1024


def add_web_flags(p: argparse.ArgumentParser) -> None:
    p.add_argument("--web", metavar="[HOST:]PORT", default=None,
                   help="serve the live map and the operator's controls (e.g. 8080, 127.0.0.1:0; default off)")
    p.add_argument("--web-token-file", type=Path, default=None,
                   help="the controls' token (one line, mode 0600; needed to serve a non-loopback address)")


def parse_web_address(text: str, flag: str = "--web") -> tuple[str, int]:
    """``PORT``, ``HOST:PORT`` or ``[IPV6]:PORT`` -> (host, port); a bare port is on 127.0.0.1."""
    text = text.strip()
    host, _, port_text = text.rpartition(":")
    if host.startswith("[") and host.endswith("]"):
        host = host[1:-1]
    elif ":" in host:
        raise ConfigError(flag, f"{text!r}: write an IPv6 host in brackets, e.g. [::1]:8080")
    host = host or "127.0.0.1"
    if not port_text.isdigit() or not 0 <= int(port_text) <= 65535:
        raise ConfigError(flag, f"{text!r}: the port must be a number 0 .. 65535 ([HOST:]PORT)")
    return host, int(port_text)


def read_token_file(path: Path, flag: str = "--web-token-file") -> str:
    """The token in ``path`` (its one line), refused if others may read the file or it is short."""
    try:
        data, mode = read_regular_file(path, MAX_TOKEN_BYTES)
    except FileRefused as exc:
        raise ConfigError(flag, f"{path} {exc}") from None
    if mode & 0o077:
        raise ConfigError(flag, f"{path} is readable by group or others (mode {stat.S_IMODE(mode):04o}); "
                                f"run 'chmod 600 {path}'")
    try:
        lines = data.decode("utf-8").strip().splitlines()
    except UnicodeDecodeError:
        raise ConfigError(flag, f"{path} is not UTF-8 text") from None
    token = lines[0].strip() if len(lines) == 1 else ""
    if len(lines) != 1 or len(token) < MIN_TOKEN_CHARS or any(c.isspace() or not c.isprintable() for c in token):
        raise ConfigError(flag, f"{path} must hold one line: a token of at least {MIN_TOKEN_CHARS} printable "
                                f"characters without spaces")
    return token


def web_settings(args: argparse.Namespace) -> WebSettings | None:
    """The web server's settings from ``--web`` and ``--web-token-file`` (None: no web view);
    ``ConfigError`` naming the flag for bad ones, before anything flies."""
    address, token_file = getattr(args, "web", None), getattr(args, "web_token_file", None)
    if address is None:
        if token_file is not None:
            raise ConfigError("--web-token-file", "needs --web")
        return None
    host, port = parse_web_address(address)
    if token_file is None and not is_loopback(host):
        raise ConfigError("--web", f"{host} is not a loopback address: serving it needs --web-token-file "
                                   f"(the view and the controls then need the token)")
    token = read_token_file(token_file) if token_file is not None else secrets.token_urlsafe(18)
    return WebSettings(host=host, port=port, token=token, token_chosen=token_file is not None)


def announce(server: WebServer, kind: str, controls: bool = True) -> None:
    """Print where the page is (and the controls' token, unless the operator chose it)."""
    s = server.settings
    print(f"gcs {kind}: web view at {server.url}", flush=True)
    if not controls:
        return
    if s.token_chosen:
        print(f"gcs {kind}: web controls: the token in the --web-token-file", flush=True)
    else:
        print(f"gcs {kind}: web controls token {s.token} (or open {server.url}#token={s.token})", flush=True)


def write_scene_file(cfg: MissionConfig, folder: Path) -> None:
    """The run's scene (``scene.json``) beside its events and metrics, for ``gcs view``."""
    with contextlib.suppress(OSError):  # the view of a later replay is not worth failing a mission
        (folder / SCENE_FILE).write_text(json.dumps(build_scene(cfg), separators=(",", ":")) + "\n", encoding="utf-8")


@dataclass
class LiveWeb:
    """A started web view of a live station."""

    server: WebServer
    source: LiveSource

    async def stop(self) -> None:
        await self.server.stop()


async def start_live_web(settings: WebSettings, station: GroundStation, now_s: Any, speedup: float | None,
                         kind: str) -> LiveWeb:
    """Serve the live view of ``station`` (mission clock ``now_s()``, ``speedup`` None on a
    virtual clock) in the running loop, and say where."""
    holder: list[WebServer] = []
    source = LiveSource(station, now_s, speedup, stats=lambda: holder[0].hub.stats() if holder else {})
    server = WebServer(source, settings)
    holder.append(server)
    try:
        await server.start()
    except OSError as exc:
        raise ConfigError("--web", f"cannot serve {settings.host}:{settings.port}: {exc.strerror or exc}") from None
    announce(server, kind)
    return LiveWeb(server, source)


# ----------------------------------------------------------------------------- gcs view
def add_parser(subparsers: Any) -> None:
    view = subparsers.add_parser("view", help="replay a finished or running run (metrics.jsonl, events.jsonl) in the web page")
    view.add_argument("run_dir", type=Path, metavar="RUN_DIR", help="the run folder")
    view.add_argument("--speed", type=float, default=10.0, help="replay speed, mission s per wall s (default 10)")
    view.add_argument("--config", type=Path, default=None,
                      help=f"the mission YAML, for a run folder without {SCENE_FILE} (runs before the web view)")
    view.add_argument("--web", metavar="[HOST:]PORT", default="127.0.0.1:0",
                      help="where to serve the page (default 127.0.0.1:0: any free port on loopback)")
    view.add_argument("--web-token-file", type=Path, default=None,
                      help="a token for the view (needed to serve a non-loopback address)")
    view.set_defaults(func=cmd_view)


def cmd_view(args: argparse.Namespace) -> int:
    from gcs.web.replay import load_replay

    speed = args.speed
    if not (speed == speed and 0.01 <= speed <= 10_000.0):
        raise ConfigError("--speed", f"must be a number in 0.01 .. 10000, got {speed}")
    settings = web_settings(args)
    assert settings is not None
    scene = None
    if args.config is not None:
        from gcs.config.loader import load_config

        scene = build_scene(load_config(args.config))
    source = load_replay(args.run_dir, scene=scene, speed=speed)
    return asyncio.run(_serve_replay(source, settings))


async def _serve_replay(source: Any, settings: WebSettings) -> int:
    server = WebServer(source, settings)
    try:
        await server.start()
    except OSError as exc:
        raise ConfigError("--web", f"cannot serve {settings.host}:{settings.port}: {exc.strerror or exc}") from None
    print(f"gcs view: replaying {source.run_dir} ({source.describe()}) at {server.url}", flush=True)
    if not settings.loopback:
        print("gcs view: the page needs the token in the --web-token-file: open the address with #token=...",
              flush=True)
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        with contextlib.suppress(NotImplementedError, RuntimeError):
            loop.add_signal_handler(sig, stop.set)
    follow = loop.create_task(source.follow(stop))
    try:
        await stop.wait()
    finally:
        follow.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await follow
        await server.stop()
    return 0
