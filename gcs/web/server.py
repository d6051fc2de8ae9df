"""The web server of the page, an aiohttp application in the service's own asyncio loop.

aiohttp: one well-kept dependency (HTTP server and WebSocket in one package, asyncio-native), so the
server runs as tasks of the loop that ticks the station, reads its state between ticks without
locks or threads, and applies an operator's command where every other change to the mission is
made. (Starlette needs uvicorn beside it and uvicorn wants to own the loop; websockets alone
has no HTTP routing for the page and the POST controls.)

Routes:

- ``GET /`` (the page), ``GET /app.js``, ``GET /style.css``: the package's own files (no CDN);
- ``GET /ws``: the WebSocket the frames come down (``gcs.web.hub``); a replay page sends its
  seek / play / speed up it;
- ``GET /api/state``: the whole current state at once (what a new page is sent first);
- ``POST /api/command`` (live only): ``{"command": ..., "system_id": ...}`` with the token in
  ``X-ECG-Token`` (or ``Authorization: Bearer``); 403 without it, 400 for a bad command, else
  ``{"accepted", "detail", "event"}``. Nothing changes the mission on a GET.

Access: on a loopback address the view needs no token and the controls need it; on any other
address (allowed only with a token the operator chose, ``--web-token-file``) everything but the
page's own files needs it (``?token=`` on the WebSocket and ``/api/state``). The ``Host`` of a
request to a loopback address must be a loopback name (no DNS rebinding), and a WebSocket or POST
that says where it comes from (``Origin``) must come from the page's own origin.
"""

from __future__ import annotations

import asyncio
import contextlib
import hmac
import ipaddress
import json
import logging
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from aiohttp import WSMsgType, web

from gcs.station.operator import OperatorCommandError
from gcs.web.hub import DEFAULT_PERIOD_S, Client, FrameSource, Hub, cancel

log = logging.getLogger(__name__)

STATIC_DIR = Path(__file__).resolve().parent / "static"
STATIC_FILES = {"/": ("index.html", "text/html"), "/app.js": ("app.js", "text/javascript"),
                "/style.css": ("style.css", "text/css")}
REFUSED_EVENT_PERIOD_S = 5.0
"""At most one ``operator_command_refused`` event per this many wall seconds (all are counted)."""
MAX_BODY_BYTES = 4096
LOOPBACK_NAMES = ("localhost", "127.0.0.1", "[::1]", "::1")


def is_loopback(host: str) -> bool:
    """``host`` is a loopback address or ``localhost``."""
    if host.lower() == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


@dataclass(frozen=True)
class WebSettings:
    """Where to serve and the controls' token (``token_chosen``: the operator's, from a file)."""

    host: str = "127.0.0.1"
    port: int = 0
    token: str = ""
    token_chosen: bool = False

    @property
    def loopback(self) -> bool:
        return is_loopback(self.host)


class WebServer:
    """The page, its WebSocket and its controls for one ``FrameSource``; ``start``/``stop``."""

    def __init__(self, source: FrameSource, settings: WebSettings, period_s: float = DEFAULT_PERIOD_S) -> None:
        if not settings.token:
            raise ValueError("the web server needs a token for its controls")
        if not settings.loopback and not settings.token_chosen:
            raise ValueError(f"{settings.host} is not a loopback address: a token of the operator's is needed")
        self.source, self.settings = source, settings
        self.hub = Hub(source, period_s)
        self.files = {path: ((STATIC_DIR / name).read_bytes(), ctype) for path, (name, ctype) in STATIC_FILES.items()}
        self.app = web.Application(middlewares=[self._guard], client_max_size=MAX_BODY_BYTES)
        for path in STATIC_FILES:
            self.app.router.add_get(path, self._static)
        self.app.router.add_get("/ws", self._websocket)
        self.app.router.add_get("/api/state", self._state)
        if hasattr(source, "command"):
            self.app.router.add_post("/api/command", self._command)
        self._runner: web.AppRunner | None = None
        self._hub_task: asyncio.Task[None] | None = None
        self._sockets: set[web.WebSocketResponse] = set()
        self._last_refused_event = -1e9
        self.port = 0
        self.bad_messages = 0

    @property
    def url(self) -> str:
        host = self.settings.host
        shown = f"[{host}]" if ":" in host else host
        return f"http://{shown}:{self.port}/"

    async def start(self) -> None:
        runner = web.AppRunner(self.app, access_log=None, handle_signals=False, shutdown_timeout=1.0)
        await runner.setup()
        site = web.TCPSite(runner, self.settings.host, self.settings.port)
        await site.start()
        self._runner = runner
        self.port = int(runner.addresses[0][1])
        self._hub_task = asyncio.get_running_loop().create_task(self.hub.run())

    async def stop(self) -> None:
        """Send every page the last frame (best effort, 1 s at most), then close."""
        with contextlib.suppress(Exception):
            self.hub.publish_now()
            await asyncio.sleep(0.05)
        await cancel(self._hub_task)
        for ws in list(self._sockets):
            with contextlib.suppress(Exception):
                await asyncio.wait_for(ws.close(message=b"service ended"), 1.0)
        if self._runner is not None:
            await self._runner.cleanup()
            self._runner = None

    # ----------------------------------------------------------------- access
    def _host_ok(self, request: web.Request) -> bool:
        if not self.settings.loopback:
            return True
        host = request.host.lower()
        name = host.rsplit(":", 1)[0] if not host.endswith("]") else host
        return name in LOOPBACK_NAMES or name == self.settings.host.lower()

    @staticmethod
    def _origin_ok(request: web.Request) -> bool:
        origin = request.headers.get("Origin")
        return origin is None or origin == f"{request.scheme}://{request.host}"

    def _token_of(self, request: web.Request, query: bool) -> str:
        token = request.headers.get("X-ECG-Token", "")
        auth = request.headers.get("Authorization", "")
        if not token and auth.startswith("Bearer "):
            token = auth[7:].strip()
        if not token and query:
            token = request.query.get("token", "")
        return token

    def _token_ok(self, request: web.Request, query: bool = False) -> bool:
        token = self._token_of(request, query)
        return bool(token) and hmac.compare_digest(token.encode(), self.settings.token.encode())

    def _view_ok(self, request: web.Request) -> bool:
        return self.settings.loopback or self._token_ok(request, query=True)

    @web.middleware
    async def _guard(self, request: web.Request, handler: Any) -> web.StreamResponse:
        if not self._host_ok(request):
            return web.json_response({"error": f"Host {request.host!r} is not this server's loopback name"}, status=403)
        response: web.StreamResponse = await handler(request)
        response.headers.setdefault("X-Content-Type-Options", "nosniff")
        response.headers.setdefault("Referrer-Policy", "no-referrer")
        response.headers.setdefault("Cache-Control", "no-store")
        return response

    # ----------------------------------------------------------------- handlers
    async def _static(self, request: web.Request) -> web.Response:
        body, ctype = self.files[request.path]
        response = web.Response(body=body, content_type=ctype, charset="utf-8")
        if request.path == "/":
            response.headers["Content-Security-Policy"] = (
                f"default-src 'self'; connect-src 'self' ws://{request.host}; img-src 'self' data:; "
                "style-src 'self'; script-src 'self'; frame-ancestors 'none'; base-uri 'none'; form-action 'none'")
        return response

    async def _state(self, request: web.Request) -> web.Response:
        if not self._view_ok(request):
            return web.json_response({"error": "this view needs the token (?token=)"}, status=403)
        hello = getattr(self.source, "hello", None)
        if hello is None:
            return web.json_response({"error": "no state here"}, status=404)
        return web.Response(text=hello(), content_type="application/json")

    async def _websocket(self, request: web.Request) -> web.StreamResponse:
        if not self._origin_ok(request):
            return web.json_response({"error": "a WebSocket from another origin"}, status=403)
        if not self._view_ok(request):
            return web.json_response({"error": "this view needs the token (?token=)"}, status=403)
        ws = web.WebSocketResponse(heartbeat=10.0, compress=False, max_msg_size=MAX_BODY_BYTES)
        await ws.prepare(request)
        client = Client(peer=str(request.remote))
        self._sockets.add(ws)
        loop = asyncio.get_running_loop()
        sender = loop.create_task(self.hub.serve(client, ws.send_str))
        reader = loop.create_task(self._read(ws, client))
        try:  # until the page goes (reader) or stops taking frames (sender)
            await asyncio.wait({sender, reader}, return_when=asyncio.FIRST_COMPLETED)
        finally:
            self._sockets.discard(ws)
            await cancel(sender)
            await cancel(reader)
            if not ws.closed:
                with contextlib.suppress(Exception):
                    await asyncio.wait_for(ws.close(), 1.0)
        return ws

    async def _read(self, ws: web.WebSocketResponse, client: Client) -> None:
        """A page's messages to the source (a replay's seek, play, speed) until it closes."""
        async for msg in ws:
            if msg.type != WSMsgType.TEXT:
                continue
            try:
                data = json.loads(msg.data)
                if not isinstance(data, dict):
                    raise ValueError("a message is a JSON object")
                if "ack" in data:  # the page has drawn the last frame
                    client.acked.set()
                    continue
                self.source.client_message(client, data)
            except ValueError as exc:
                self.bad_messages += 1
                log.debug("web page %s sent a bad message: %s", client.peer, exc)
                continue
            client.wake.set()  # answer a seek at once

    async def _command(self, request: web.Request) -> web.Response:
        source: Any = self.source
        via = f"web {request.remote}"
        if request.method != "POST":  # routing allows POST only; kept as a guard
            return web.json_response({"error": "controls are POST only"}, status=405)
        if not self._origin_ok(request):
            return web.json_response({"error": "a control from another origin"}, status=403)
        if not self._token_ok(request):
            reason = "wrong token" if self._token_of(request, query=False) else "no token"
            now = time.monotonic()
            log_event = now - self._last_refused_event >= REFUSED_EVENT_PERIOD_S
            if log_event:
                self._last_refused_event = now
            source.refused(reason, via, log_event)
            return web.json_response({"error": f"controls need the token ({reason})"}, status=403)
        try:
            body = await request.json()
        except (ValueError, UnicodeDecodeError):
            return web.json_response({"error": "body: not a JSON object"}, status=400)
        if not isinstance(body, dict):
            return web.json_response({"error": "body: not a JSON object"}, status=400)
        command, system_id = body.get("command"), body.get("system_id")
        if not isinstance(command, str):
            return web.json_response({"error": "command: a string is needed"}, status=400)
        if system_id is not None and (not isinstance(system_id, int) or isinstance(system_id, bool)):
            return web.json_response({"error": f"system_id: an integer is needed, got {system_id!r}"}, status=400)
        try:
            record = source.command(command, system_id, via)
        except OperatorCommandError as exc:
            return web.json_response({"error": str(exc)}, status=400)
        return web.json_response({"accepted": record["accepted"], "detail": record["detail"], "event": record})
