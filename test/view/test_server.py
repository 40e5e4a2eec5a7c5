"""The live page's server over real sockets: page, 404, client cap, newest frame only."""

from __future__ import annotations

import asyncio
import base64
import itertools
import os
import socket
import threading
import time
from collections.abc import Iterator

import aiohttp
import pytest

from face_retarget.view.server import FaceViewServer


class Frames:
    """A frame source that a 'ROS' thread updates as fast as it likes."""

    def __init__(self, size: int = 100) -> None:
        self.size, self.version, self.lock = size, 0, threading.Lock()

    def bump(self) -> None:
        with self.lock:
            self.version += 1

    def __call__(self) -> tuple[int, str]:
        with self.lock:
            v = self.version
        return v, f'{v:010d}' + 'x' * self.size


@pytest.fixture
def served() -> Iterator[tuple[FaceViewServer, Frames]]:
    frames = Frames(size=400_000)      # big frames: a non-reading client's buffers fill at once
    server = FaceViewServer('127.0.0.1', 0, page='<html>the page</html>', frame_source=frames,
                            max_clients=2, refresh_rate=50.0)
    server.start()
    yield server, frames
    server.stop()


def test_page_404_and_the_client_cap(served: tuple[FaceViewServer, Frames]) -> None:
    server, frames = served
    frames.bump()
    base = f'http://127.0.0.1:{server.port}'

    async def check() -> None:
        async with aiohttp.ClientSession() as session:
            async with session.get(base + '/') as page:
                assert page.status == 200 and await page.text() == '<html>the page</html>'
            for path in ('/index.html', '/ws/x', '/favicon.ico', '/../etc/passwd'):
                async with session.get(base + path) as missing:
                    assert missing.status == 404, path
            async with session.get(base + '/ws', headers={}) as plain:   # not an upgrade
                assert plain.status in (400, 426)
            first = await session.ws_connect(base + '/ws')
            second = await session.ws_connect(base + '/ws')
            assert (await first.receive_str()).startswith(f'{frames.version:010d}')
            with pytest.raises(aiohttp.WSServerHandshakeError) as refused:
                await session.ws_connect(base + '/ws')
            assert refused.value.status == 503
            await first.close()
            deadline = time.monotonic() + 10
            while server.clients > 1 and time.monotonic() < deadline:
                await asyncio.sleep(0.02)
            third = await session.ws_connect(base + '/ws')      # the slot came back
            await third.close()
            await second.close()
            assert server.refused == 1

    asyncio.run(check())


def _stalled_socket(port: int) -> socket.socket:
    """A WebSocket client that completes the handshake and then never reads a byte."""
    sock = socket.socket()
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    sock.connect(('127.0.0.1', port))
    key = base64.b64encode(os.urandom(16)).decode()
    sock.sendall((f'GET /ws HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nUpgrade: websocket\r\n'
                  f'Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\n'
                  'Sec-WebSocket-Version: 13\r\n\r\n').encode())
    return sock


def test_a_stalled_browser_holds_up_nobody(served: tuple[FaceViewServer, Frames]) -> None:
    server, frames = served
    frames.bump()
    stalled = _stalled_socket(server.port)
    stop = threading.Event()

    def ros_thread() -> None:       # stores frames as fast as a node's callbacks would
        while not stop.is_set():
            frames.bump()
            time.sleep(0.001)   # pacing the producer, not waiting for anything

    producer = threading.Thread(target=ros_thread)
    producer.start()
    try:
        async def watch() -> list[int]:
            seen: list[int] = []
            async with aiohttp.ClientSession() as session:
                ws = await session.ws_connect(f'http://127.0.0.1:{server.port}/ws',
                                              max_msg_size=0)
                deadline = time.monotonic() + 20
                while len(seen) < 30 and time.monotonic() < deadline:
                    seen.append(int((await ws.receive_str(timeout=10))[:10]))
                await ws.close()
            return seen

        seen = asyncio.run(watch())
    finally:
        stop.set()
        producer.join()
        stalled.close()
    assert len(seen) == 30
    assert all(b > a for a, b in itertools.pairwise(seen))      # only ever newer frames
    # Frames were skipped, not queued: far fewer sent than the producer made.
    assert seen[-1] - seen[0] > 3 * len(seen)
