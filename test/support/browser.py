"""A real headless Chromium driven through the DevTools protocol, for the page tests.

Chromium is Debian's `chromium` package (`make test` installs it when missing). The browser
runs as its own process with a private profile; pages are opened as tabs, JavaScript is
evaluated in them and screenshots come back as RGB arrays. Waiting is always for a condition
(`wait_for`), never for a fixed time.
"""

from __future__ import annotations

import asyncio
import base64
import io
import json
import shutil
import subprocess
import tempfile
from pathlib import Path
from typing import Any

import aiohttp
import numpy as np
from matplotlib.image import imread

from face_retarget.testing.waiting import wait_until

WIDTH, HEIGHT = 1000, 720


def chromium_path() -> str:
    path = shutil.which('chromium') or shutil.which('chromium-browser')
    if path is None:
        raise RuntimeError('chromium not found: `make test` installs it (apt-get install chromium); '
                           'the page tests need a real browser')
    return path


class Tab:
    def __init__(self, browser: HeadlessChromium, session: str) -> None:
        self.browser, self.session = browser, session

    def call(self, method: str, **params: Any) -> dict[str, Any]:
        return self.browser.call(method, session=self.session, **params)

    def evaluate(self, expression: str) -> Any:
        result = self.call('Runtime.evaluate', expression=expression, returnByValue=True)
        if 'exceptionDetails' in result:
            raise RuntimeError(f'{expression!r} failed in the page: {result["exceptionDetails"]}')
        return result['result'].get('value')

    def wait_for(self, expression: str, timeout: float = 20.0) -> Any:
        """Poll a JavaScript expression until it is truthy; its value."""
        seen: list[Any] = [None]

        def truthy() -> bool:
            seen[0] = self.evaluate(expression)
            return bool(seen[0])

        if not wait_until(truthy, timeout, step=0.05):
            raise AssertionError(f'page: {expression!r} still {seen[0]!r} after {timeout:g} s')
        return seen[0]

    def screenshot(self) -> np.ndarray:
        """(HEIGHT, WIDTH, 3) floats in [0, 1]."""
        data = self.call('Page.captureScreenshot', format='png')['data']
        return np.asarray(imread(io.BytesIO(base64.b64decode(data)), format='png'))[..., :3]

    def rect(self, selector: str) -> tuple[float, float, float, float]:
        """(x, y, width, height) of an element in CSS pixels (= screenshot pixels)."""
        box = self.evaluate(f"(() => {{ const r = document.querySelector({json.dumps(selector)})"
                            ".getBoundingClientRect(); return [r.x, r.y, r.width, r.height]; })()")
        if not box:
            raise AssertionError(f'no element {selector!r} on the page')
        return tuple(float(v) for v in box)  # type: ignore[return-value]


class HeadlessChromium:
    """`with HeadlessChromium() as browser: tab = browser.open(url)`."""

    def __init__(self, timeout: float = 30.0) -> None:
        self.timeout = timeout
        self.profile = Path(tempfile.mkdtemp(prefix='face_retarget_chromium_'))
        self.log = open(self.profile / 'chromium.log', 'w+')  # noqa: SIM115  # open while it runs
        self.proc = subprocess.Popen(
            [chromium_path(), '--headless', '--no-sandbox', '--disable-gpu', '--hide-scrollbars',
             '--no-first-run', '--disable-extensions', '--mute-audio',
             f'--user-data-dir={self.profile}', '--remote-debugging-port=0',
             f'--window-size={WIDTH},{HEIGHT}', 'about:blank'],
            stdout=self.log, stderr=subprocess.STDOUT, start_new_session=True)
        self.loop = asyncio.new_event_loop()
        self._ids = 0
        port_file = self.profile / 'DevToolsActivePort'
        def ready() -> bool:
            return port_file.exists() and len(port_file.read_text().splitlines()) >= 2

        if not wait_until(lambda: ready() or self.proc.poll() is not None, timeout, step=0.05) \
                or not ready():
            self.close()
            raise RuntimeError(f'chromium did not start:\n{self._output()}')
        port, path = port_file.read_text().splitlines()[:2]
        self.loop.run_until_complete(self._connect(f'ws://127.0.0.1:{port}{path}'))

    def _output(self) -> str:
        self.log.flush()
        return (self.profile / 'chromium.log').read_text(errors='replace')[-3000:]

    async def _connect(self, url: str) -> None:
        self.http = aiohttp.ClientSession()
        self.ws = await self.http.ws_connect(url, max_msg_size=0)

    async def _call(self, method: str, session: str | None, params: dict[str, Any]) -> dict[str, Any]:
        self._ids += 1
        message: dict[str, Any] = {'id': self._ids, 'method': method, 'params': params}
        if session:
            message['sessionId'] = session
        await self.ws.send_str(json.dumps(message))
        while True:   # events in between are not needed: skipped
            reply = json.loads(await self.ws.receive_str(timeout=self.timeout))
            if reply.get('id') == self._ids:
                if 'error' in reply:
                    raise RuntimeError(f'{method}: {reply["error"]}')
                return dict(reply.get('result', {}))

    def call(self, method: str, session: str | None = None, **params: Any) -> dict[str, Any]:
        return self.loop.run_until_complete(self._call(method, session, params))

    def open(self, url: str) -> Tab:
        target = self.call('Target.createTarget', url='about:blank')['targetId']
        session = self.call('Target.attachToTarget', targetId=target, flatten=True)['sessionId']
        tab = Tab(self, session)
        tab.call('Emulation.setDeviceMetricsOverride', width=WIDTH, height=HEIGHT,
                 deviceScaleFactor=1, mobile=False)
        tab.call('Page.navigate', url=url)
        tab.wait_for("document.readyState === 'complete' && location.href !== 'about:blank'")
        return tab

    def close(self) -> None:
        if hasattr(self, 'ws'):
            self.loop.run_until_complete(self.ws.close())
            self.loop.run_until_complete(self.http.close())
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self.loop.close()
        self.log.close()
        shutil.rmtree(self.profile, ignore_errors=True)

    def __enter__(self) -> HeadlessChromium:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def region(image: np.ndarray, face_rect: tuple[float, float, float, float],
           canvas_box: tuple[float, float, float, float], canvas: tuple[float, float]) -> np.ndarray:
    """The pixels of a canvas box (x0, y0, x1, y1 in face canvas units) of one drawn face."""
    x, y, w, h = face_rect
    x0, y0, x1, y1 = canvas_box
    sx, sy = w / canvas[0], h / canvas[1]
    return image[round(y + y0 * sy):round(y + y1 * sy),
                 round(x + x0 * sx):round(x + x1 * sx)]
