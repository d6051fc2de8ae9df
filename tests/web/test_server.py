"""The web server over real HTTP on 127.0.0.1 port 0 (aiohttp's client, no browser), its hub with a
page that does not take its frames, and the live source against a station flown on the virtual
clock: access rules, the controls' token, coalescing, and what a late page is sent."""

from __future__ import annotations

import asyncio
import json
from pathlib import Path
from typing import Any

import aiohttp
import pytest

from gcs.config.loader import load_config
from gcs.config.schema import MissionConfig
from gcs.lab.harness import VirtualMission
from gcs.mission.types import Phase
from gcs.station.ground_station import GroundStation
from gcs.web.hub import Client, Hub
from gcs.web.live import LiveSource
from gcs.web.server import WebServer, WebSettings, is_loopback

CONFIG_DIR = Path(__file__).resolve().parents[2] / "config"
TOKEN = "a-test-token-of-24-chars"


@pytest.fixture(scope="module")
def demo_cfg() -> MissionConfig:
    return load_config(CONFIG_DIR / "demo-3.yaml")


def _covering_mission(cfg: MissionConfig) -> tuple[VirtualMission, LiveSource]:
    """demo-3 flown until vehicles 1 and 2 cover, its records fed to a live source."""
    vm = VirtualMission(cfg)
    source = LiveSource(vm.station, lambda: vm.now_s, None)

    def feed(station: GroundStation, now_s: float) -> bool:
        source.records(station.take_events(), station.take_metrics())
        return all(station.planner.vehicle(s).phase == Phase.COVER for s in (1, 2))

    vm.run(120.0, feed)
    return vm, source


async def _serve(source: Any, fn: Any, settings: WebSettings | None = None) -> Any:
    server = WebServer(source, settings or WebSettings(token=TOKEN), period_s=0.05)
    await server.start()
    try:
        async with aiohttp.ClientSession() as session:
            return await fn(server, session)
    finally:
        await server.stop()


def test_the_page_its_files_and_its_state_are_served(demo_cfg: MissionConfig) -> None:
    vm, source = _covering_mission(demo_cfg)

    async def check(server: WebServer, s: aiohttp.ClientSession) -> None:
        async with s.get(server.url) as r:
            assert r.status == 200 and "text/html" in r.headers["Content-Type"]
            csp = r.headers["Content-Security-Policy"]
            assert "default-src 'self'" in csp and "script-src 'self'" in csp  # nothing from elsewhere
            html = await r.text()
            assert "/app.js" in html and "http" not in html.replace("http://www.w3.org/2000/svg", "")
        for name in ("app.js", "style.css"):
            async with s.get(server.url + name) as r:
                assert r.status == 200 and len(await r.read()) > 1000
        async with s.get(server.url + "api/state") as r:
            state = await r.json()
        assert state["mode"] == "live" and state["scene"]["vehicles"][0]["system_id"] == 1
        assert [v["phase"] for v in state["frame"]["vehicles"]] == ["cover", "cover", "standby"]
        assert len(state["history"]["t"]) == len(source.history) > 5  # the charts' whole history
        assert state["events"][-1]["event"] == "phase" and len(state["events"]) > 10
        async with s.get(server.url + "nothing-here") as r:
            assert r.status == 404

    asyncio.run(_serve(source, check))


def test_controls_need_the_token_and_a_post(demo_cfg: MissionConfig) -> None:
    vm, source = _covering_mission(demo_cfg)
    station = vm.station
    station.take_events()

    async def check(server: WebServer, s: aiohttp.ClientSession) -> None:
        url = server.url + "api/command"
        body = {"command": "return_vehicle", "system_id": 1}
        for headers in ({}, {"X-ECG-Token": "wrong-token-wrong-token"}, {"Authorization": "Bearer nope"}):
            async with s.post(url, json=body, headers=headers) as r:
                assert r.status == 403 and "controls need the token" in (await r.json())["error"]
        async with s.get(url, params=body) as r:
            assert r.status == 405  # no control by GET
        async with s.post(url, json=body, headers={"X-ECG-Token": TOKEN, "Origin": "http://elsewhere.example"}) as r:
            assert r.status == 403
        assert station.planner.vehicle(1).phase == Phase.COVER  # nothing happened
        for bad, field in (({"command": 3}, "command:"), ({"command": "return_vehicle", "system_id": "1"}, "system_id:"),
                           ({"command": "return_vehicle", "system_id": 7}, "system_id: 7"),
                           ({"command": "self_destruct"}, "command: unknown")):
            async with s.post(url, json=bad, headers={"X-ECG-Token": TOKEN}) as r:
                assert r.status == 400 and (await r.json())["error"].startswith(field), bad
        async with s.post(url, data=b"{not json", headers={"X-ECG-Token": TOKEN}) as r:
            assert r.status == 400
        async with s.post(url, json=body, headers={"Authorization": f"Bearer {TOKEN}"}) as r:
            answer = await r.json()
        assert r.status == 200 and answer["accepted"] and answer["event"]["via"].startswith("web 127.0.0.1")
        assert station.planner.vehicle(1).phase == Phase.EXIT

    asyncio.run(_serve(source, check))
    events = station.take_events()
    refused = [e for e in events if e["event"] == "operator_command_refused"]
    assert 1 <= len(refused) < 3 and refused[0]["reason"] == "no token"  # rate-limited (5 s): the next ones counted
    assert source.web_counters == {"commands": 1, "refused": 3}
    assert [e["command"] for e in events if e["event"] == "operator_command"] == ["return_vehicle"]


def test_a_foreign_host_or_origin_is_refused(demo_cfg: MissionConfig) -> None:
    source = LiveSource(GroundStation(demo_cfg), lambda: 0.0, 1.0)

    async def check(server: WebServer, s: aiohttp.ClientSession) -> None:
        async with s.get(server.url + "api/state", headers={"Host": f"attacker.example:{server.port}"}) as r:
            assert r.status == 403  # a DNS-rebound name for 127.0.0.1
        with pytest.raises(aiohttp.WSServerHandshakeError) as refused:
            await s.ws_connect(server.url + "ws", origin="http://attacker.example")
        assert refused.value.status == 403
        async with s.ws_connect(server.url + "ws", origin=server.url.rstrip("/")) as ws:
            hello = json.loads((await ws.receive(timeout=10)).data)
        assert hello["mode"] == "live" and hello["scene"]["region_area_m2"] > 15 and hello["history_reset"]

    asyncio.run(_serve(source, check))


def test_a_non_loopback_address_needs_the_operators_token() -> None:
    assert is_loopback("127.0.0.1") and is_loopback("localhost") and is_loopback("[::1]") and is_loopback("127.5.0.1")
    assert not is_loopback("0.0.0.0") and not is_loopback("192.168.1.2") and not is_loopback("example.org")
    with pytest.raises(ValueError, match="not a loopback address"):
        WebServer(None, WebSettings(host="0.0.0.0", token="generated-but-not-chosen"))  # type: ignore[arg-type]


def test_on_a_non_loopback_address_the_view_needs_the_token_too(demo_cfg: MissionConfig) -> None:
    source = LiveSource(GroundStation(demo_cfg), lambda: 0.0, 1.0)
    # 127.0.0.2 is loopback for the kernel; served as if it were not, through the settings
    settings = WebSettings(host="127.0.0.1", token=TOKEN, token_chosen=True)
    object.__setattr__(settings, "host", "0.0.0.0")

    async def check(server: WebServer, s: aiohttp.ClientSession) -> None:
        base = f"http://127.0.0.1:{server.port}/"
        async with s.get(base) as r:
            assert r.status == 200  # the page's own files are no secret
        async with s.get(base + "api/state") as r:
            assert r.status == 403
        async with s.get(base + "api/state", params={"token": TOKEN}) as r:
            assert r.status == 200
        with pytest.raises(aiohttp.WSServerHandshakeError):
            await s.ws_connect(base + "ws")
        async with s.ws_connect(base + "ws", params={"token": TOKEN}) as ws:
            assert json.loads((await ws.receive(timeout=10)).data)["type"] == "frame"

    asyncio.run(_serve(source, check, settings))


def test_a_page_that_takes_no_frames_is_skipped_and_then_gets_the_latest(demo_cfg: MissionConfig) -> None:
    """The hub with a page whose socket does not take its frames: publishing never waits for it,
    nothing queues up, and once it takes one it gets the newest frame and every chart point."""
    vm = VirtualMission(demo_cfg)
    source = LiveSource(vm.station, lambda: vm.now_s, None)
    hub = Hub(source, period_s=0.05)
    sent: list[dict[str, Any]] = []
    gate = asyncio.Event()

    async def slow_send(message: str) -> None:
        sent.append(json.loads(message))
        await gate.wait()  # a browser that stopped reading

    def fly(seconds: float) -> None:
        def feed(station: GroundStation, now_s: float) -> None:
            source.records(station.take_events(), station.take_metrics())

        vm.run(seconds, feed)

    async def turns(n: int = 10) -> None:
        for _ in range(n):
            await asyncio.sleep(0)

    async def scenario() -> None:
        client = Client(peer="slow")
        serving = asyncio.get_running_loop().create_task(hub.serve(client, slow_send))
        await turns()
        assert len(sent) == 1 and "scene" in sent[0]  # the hello went out, and the socket stuck
        for _ in range(20):  # 20 frames while it is stuck: each publish returns at once
            fly(1.0)
            hub.publish_now()
            await turns()
        assert len(sent) == 1 and client.skipped >= 19
        assert source.frames_built == 1  # nothing built for a page that cannot take it
        gate.set()  # the socket takes it...
        await turns()
        assert len(sent) == 1  # ...but the page has not drawn it yet
        client.acked.set()  # it has (its {"ack": n})
        await turns()
        assert len(sent) == 2
        latest = sent[1]
        assert latest["frame"]["t_s"] == pytest.approx(vm.now_s)  # the newest, not the next in a queue
        t_first = sent[0].get("history", {}).get("t", [])
        assert len(t_first) + len(latest["history"]["t"]) == len(source.history)  # no chart point lost
        serving.cancel()
        with pytest.raises(asyncio.CancelledError):
            await serving

    asyncio.run(scenario())
