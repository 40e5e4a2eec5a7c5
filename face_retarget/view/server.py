"""The live page's HTTP and WebSocket server (aiohttp), in its own thread and event loop.

`GET /` is the page, `GET /ws` its socket; every other path is 404. At most `max_clients`
sockets are open at once: one more is refused with 503 and a short reason. Frames are pulled,
never pushed: at `refresh_rate` the server asks `frame_source()` for the newest
(version, message) and hands a changed one to each client's slot, replacing whatever that
client has not sent yet. So a slow browser only ever has one frame waiting, holds up no other
browser, and the thread that stores frames (a node's ROS callbacks) never waits for the network.
"""

from __future__ import annotations

import asyncio
import threading
from collections.abc import Callable
from contextlib import suppress
from dataclasses import dataclass, field

from aiohttp import WSMsgType, web

FrameSource = Callable[[], tuple[int, str]]


@dataclass(eq=False)
class _Client:
    ready: asyncio.Event = field(default_factory=asyncio.Event)
    message: str = ''


class FaceViewServer:
    """The page and its WebSocket, served by aiohttp on a thread of its own."""

    def __init__(self, host: str, port: int, *, page: str, frame_source: FrameSource,
                 max_clients: int = 4, refresh_rate: float = 20.0,
                 on_error: Callable[[str], None] | None = None) -> None:
        self.host, self.port, self.page = host, port, page
        self.frame_source, self.max_clients, self.refresh_rate = frame_source, max_clients, refresh_rate
        self.on_error = on_error or (lambda text: None)
        self.refused = 0
        self._clients: set[_Client] = set()
        self._loop: asyncio.AbstractEventLoop | None = None
        self._stop: asyncio.Event | None = None
        self._ready = threading.Event()
        self._failure: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name='face_view_server', daemon=True)

    @property
    def clients(self) -> int:
        """Browsers connected now."""
        return len(self._clients)

    def start(self, timeout: float = 10.0) -> int:
        """Bind and serve; returns the bound port (OSError if the address cannot be bound)."""
        self._thread.start()
        if not self._ready.wait(timeout):
            raise OSError(f'face_view server did not start within {timeout:g} s')
        if self._failure is not None:
            raise self._failure
        return self.port

    def stop(self, timeout: float = 5.0) -> None:
        """Close every socket and end the server thread."""
        if self._loop is not None and self._stop is not None and self._thread.is_alive():
            self._loop.call_soon_threadsafe(self._stop.set)
        self._thread.join(timeout)

    def _run(self) -> None:
        try:
            asyncio.run(self._main())
        except BaseException as exc:  # the bind failed: start() re-raises it in the caller
            self._failure = exc
            self._ready.set()

    async def _main(self) -> None:
        self._loop, self._stop = asyncio.get_running_loop(), asyncio.Event()
        app = web.Application()
        app.router.add_get('/', self._page)
        app.router.add_get('/ws', self._socket)
        runner = web.AppRunner(app, handle_signals=False, access_log=None, shutdown_timeout=1.0)
        await runner.setup()
        try:
            site = web.TCPSite(runner, self.host, self.port)
            await site.start()
            self.port = int(runner.addresses[0][1])     # the port bound when asked for 0
            self._ready.set()
            pump = asyncio.create_task(self._pump())
            await self._stop.wait()
            pump.cancel()
        finally:
            await runner.cleanup()

    async def _page(self, request: web.Request) -> web.Response:
        return web.Response(text=self.page, content_type='text/html', charset='utf-8',
                            headers={'Cache-Control': 'no-store'})

    async def _socket(self, request: web.Request) -> web.StreamResponse:
        if len(self._clients) >= self.max_clients:
            self.refused += 1
            return web.Response(status=503, text=f'face_view: {self.max_clients} browsers are '
                                'already watching (the most it serves); close one and reload\n')
        client = _Client()
        self._clients.add(client)     # before the first await: two requests cannot both pass
        # No per-message deflate: a frame is a few tens of kB, and deflate's background write
        # task outlives a socket that closes under it.
        ws = web.WebSocketResponse(heartbeat=10.0, compress=False)
        sender: asyncio.Task[None] | None = None
        try:
            await ws.prepare(request)
            version, message = self.frame_source()
            if version > 0:
                client.message = message
                client.ready.set()
            sender = asyncio.create_task(self._send(ws, client))
            async for msg in ws:     # the page sends nothing; reading notices the close
                if msg.type == WSMsgType.ERROR:
                    break
        finally:
            self._clients.discard(client)
            if sender is not None:
                sender.cancel()
                with suppress(asyncio.CancelledError):
                    await sender
        return ws

    async def _send(self, ws: web.WebSocketResponse, client: _Client) -> None:
        while not ws.closed:
            await client.ready.wait()
            client.ready.clear()
            try:
                await ws.send_str(client.message)
            except (ConnectionError, RuntimeError):
                return

    async def _pump(self) -> None:
        sent = 0
        while True:
            await asyncio.sleep(1.0 / self.refresh_rate)
            if not self._clients:
                continue
            try:
                version, message = self.frame_source()
            except Exception as exc:  # a bad frame must not end the page: say so, keep serving
                self.on_error(f'could not draw a frame: {exc}')
                continue
            if version == sent:
                continue
            sent = version
            for client in self._clients:
                client.message = message
                client.ready.set()
