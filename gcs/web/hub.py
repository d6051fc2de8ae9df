"""Frames to the connected pages, coalesced: at most one message waits per page (drop to latest),
so a slow or dead browser costs the service nothing but its own socket.

``Hub.run()`` wakes every ``period_s`` of wall time (10 Hz by default) and, while a page is
connected, tells its ``FrameSource`` a new period began (``publish``: the live source builds the
one shared frame of the period when the first page that is ready asks for it, so no frame is built
while every page is still busy with the last), then wakes every page's sender. ``Hub.serve(client,
send)`` is a page's sender: it takes the newest message the source has for that page
(``message_for``: the latest frame plus the chart points and events it has not had yet; the first
one also the scene), sends it, and waits until the page says it has drawn it (``ack``: the page
sends ``{"ack": n}`` once its DOM shows the message) and the next wake-up. So at most one message
is in flight per page, end to end (not only in the server: a socket's buffers would otherwise
queue seconds of frames for a page slower than 10 Hz), and a page that is still busy with the last
one is not queued another: its wake-ups are counted in ``skipped`` and it gets the newest frame
when it is ready. A send that takes longer than ``send_timeout_s``, or a page that has not
acknowledged for ``ack_timeout_s``, ends that page's connection (the page connects again and gets
everything anew).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import time
from collections.abc import Awaitable, Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

log = logging.getLogger(__name__)

DEFAULT_PERIOD_S = 0.1
"""Wall seconds between frames (10 Hz)."""
SEND_TIMEOUT_S = 10.0
ACK_TIMEOUT_S = 30.0


@dataclass(eq=False)
class Client:
    """One connected page and what it has been sent."""

    peer: str
    history_seq: int = 0
    event_seq: int = 0
    hello_sent: bool = False
    sent: int = 0
    skipped: int = 0
    state: dict[str, Any] = field(default_factory=dict)
    """What the source keeps per page (a replay's time, speed, play/pause)."""
    wake: asyncio.Event = field(default_factory=asyncio.Event)
    acked: asyncio.Event = field(default_factory=asyncio.Event)
    """The page has drawn the last message it was sent (set: it may be sent the next)."""

    def __post_init__(self) -> None:
        self.acked.set()


class FrameSource(Protocol):
    """Where the frames come from: the live station, or a run folder being replayed."""

    mode: str

    def publish(self, wall_s: float) -> None:
        """Build what every page is to be sent now (called at most once per hub period)."""

    def message_for(self, client: Client, wall_s: float) -> str | None:
        """The next message (JSON text) for ``client`` (its first: the hello with the scene), or
        None if there is nothing new; records what the page has now been sent."""

    def client_message(self, client: Client, data: dict[str, Any]) -> None:
        """A message a page sent (a replay's seek, play, pause, speed); ValueError if it is bad."""


class Hub:
    """The pages connected to one source, woken at the hub's rate."""

    def __init__(self, source: FrameSource, period_s: float = DEFAULT_PERIOD_S,
                 send_timeout_s: float = SEND_TIMEOUT_S, ack_timeout_s: float = ACK_TIMEOUT_S,
                 wall: Callable[[], float] = time.time) -> None:
        self.source, self.period_s, self.wall = source, period_s, wall
        self.send_timeout_s, self.ack_timeout_s = send_timeout_s, ack_timeout_s
        self.clients: set[Client] = set()
        self.periods = 0
        self.timeouts = 0

    def stats(self) -> dict[str, int]:
        """Pages connected, periods published, messages sent, wake-ups skipped (a page still busy)."""
        return {"pages": len(self.clients), "periods": self.periods,
                "sent": sum(c.sent for c in self.clients), "skipped": sum(c.skipped for c in self.clients),
                "timeouts": self.timeouts}

    def publish_now(self) -> None:
        """Begin a period and wake every page (the periodic step; also the last frame at the end)."""
        if not self.clients:
            return
        self.source.publish(self.wall())
        self.periods += 1
        for client in self.clients:
            if client.wake.is_set():
                client.skipped += 1
            client.wake.set()

    async def run(self) -> None:
        """Publish every ``period_s`` until cancelled; a failing publish is logged and the next
        period tries again."""
        loop = asyncio.get_running_loop()
        next_s = loop.time()
        while True:
            next_s += self.period_s
            delay = next_s - loop.time()
            if delay < 0.0:  # far behind (a long tick): skip, don't burst
                next_s, delay = loop.time(), 0.0
            await asyncio.sleep(delay)
            try:
                self.publish_now()
            except Exception:
                log.exception("building a web frame failed")

    async def serve(self, client: Client, send: Callable[[str], Awaitable[None]]) -> None:
        """Send ``client`` its messages until its socket fails or a send times out (then return)."""
        self.clients.add(client)
        try:
            client.wake.set()  # the hello at once, not at the next period
            while True:
                await client.wake.wait()
                try:
                    await asyncio.wait_for(client.acked.wait(), self.ack_timeout_s)
                except asyncio.TimeoutError:
                    self.timeouts += 1
                    log.warning("web page %s drew no frame for %.0f s: closed", client.peer, self.ack_timeout_s)
                    return
                client.wake.clear()
                message = self.source.message_for(client, self.wall())
                if message is None:
                    continue
                client.acked.clear()
                try:
                    await asyncio.wait_for(send(message), self.send_timeout_s)
                except asyncio.TimeoutError:
                    self.timeouts += 1
                    log.warning("web page %s took more than %.0f s to take a frame: closed", client.peer,
                                self.send_timeout_s)
                    return
                client.sent += 1
        except (ConnectionError, RuntimeError):  # the page went away mid-send
            return
        finally:
            self.clients.discard(client)


async def cancel(task: asyncio.Task[Any] | None) -> None:
    """Cancel ``task`` and wait for it."""
    if task is None:
        return
    task.cancel()
    with contextlib.suppress(asyncio.CancelledError):
        await task
