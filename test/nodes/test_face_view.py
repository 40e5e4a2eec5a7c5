"""face_view in a real headless Chromium: the page follows the person and the robot.

Real node processes on a private domain, a real browser (test/support/browser.py) and
screenshots: jawOpen stepped 0 -> 1 on blendshapes/target opens the person's mouth on the page,
and the robot's opens once the virtual face moves. Then bad input: malformed frames on either
topic leave the last good faces, other paths are 404, a browser over the cap is refused.
Set FACE_RETARGET_SCREENSHOT=PATH to keep the page's picture (docs/face_view.png comes from it).
"""

from __future__ import annotations

import os
import re
import threading
import urllib.error
import urllib.request
from pathlib import Path

import numpy as np
import pytest
from matplotlib.image import imsave
from support import node_processes
from support.browser import HeadlessChromium, Tab, region

from face_retarget.face.arkit import NUM_BLENDSHAPES, blendshape_index
from face_retarget.face.robot import load_robot
from face_retarget.testing.observer import GraphObserver, wait_until
from face_retarget.view import CANVAS_HEIGHT, CANVAS_WIDTH, EYES_REGION, MOUTH_REGION

pytestmark = [pytest.mark.process, pytest.mark.graph]


CANVAS = (CANVAS_WIDTH, CANVAS_HEIGHT)
# Mean |pixel difference| of a region that moved, and the most the robot's face jitters with the
# virtual camera's noise (measured: under 0.005). The person's face has no noise: exact.
CHANGED, JITTER = 0.03, 0.012


def shapes(**values: float) -> np.ndarray:
    out = np.zeros(NUM_BLENDSHAPES)
    for name, value in values.items():
        out[blendshape_index(name)] = value
    return out


class Feeder:
    """Publishes the current value of each topic at 30 Hz from a thread (a phone, a driver)."""

    def __init__(self, node) -> None:
        from std_msgs.msg import Float32MultiArray

        from face_retarget.nodes.common import COMMAND_QOS, SENSOR_QOS

        self.msg_type = Float32MultiArray
        self.publishers = {
            topic: node.create_publisher(Float32MultiArray, topic, qos) for topic, qos in (
                ('blendshapes/target', SENSOR_QOS), ('blendshapes/observed', SENSOR_QOS),
                ('commands/applied', COMMAND_QOS), ('commands/direct', COMMAND_QOS))}
        self.current: dict[str, list[list[float]]] = {topic: [] for topic in self.publishers}
        self.lock = threading.Lock()
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def set(self, topic: str, *frames) -> None:
        """Publish these frames in turn from now on (none: stop publishing on the topic)."""
        with self.lock:
            self.current[topic] = [[float(v) for v in frame] for frame in frames]

    def _run(self) -> None:
        tick = 0
        while not self.stop.wait(1 / 30):
            with self.lock:
                current = dict(self.current)
            for topic, frames in current.items():
                if frames:
                    self.publishers[topic].publish(self.msg_type(data=frames[tick % len(frames)]))
            tick += 1

    def close(self) -> None:
        self.stop.set()
        self.thread.join(timeout=2)


def page_url(process) -> str:
    out = process.wait_for_output('in a browser', timeout=60)   # torch loads slowly on a busy host
    return re.search(r'open (http://\S+/) in a browser', out).group(1)


def difference(a: np.ndarray, b: np.ndarray, rect, box) -> float:
    return float(np.abs(region(a, rect, box, CANVAS) - region(b, rect, box, CANVAS)).mean())


def wait_for_picture(tab: Tab, change, timeout: float = 30.0) -> np.ndarray:
    """Screenshots until `change(image)` exceeds CHANGED; the image that did."""
    shot: list[np.ndarray] = []
    seen: list[float] = []

    def check() -> bool:
        shot[:] = [tab.screenshot()]
        seen.append(change(shot[0]))
        return seen[-1] > CHANGED

    assert wait_until(check, timeout, step=0.05), \
        f'the page never changed enough: last differences {seen[-5:]} (need > {CHANGED})'
    return shot[0]


def test_the_person_and_then_the_robot_open_their_mouths(ros_domain, tmp_path: Path) -> None:
    robot = load_robot()
    jaw_open = robot.rest.copy()
    jaw_open[list(robot.actuator_names).index('jaw_open')] = 255
    specs = [('face_view', {'port': 0, 'refresh_rate': 30.0}),
             ('nikola_driver', {'watchdog_timeout': 3600.0, 'control_rate': 50.0}),
             ('virtual_face', {'camera_rate': 30.0})]
    with node_processes(ros_domain, specs, tmp_path) as procs, HeadlessChromium() as browser:
        observer = GraphObserver(ros_domain, name='face_view_test', background=True)
        feeder = Feeder(observer.node)
        try:
            feeder.set('blendshapes/target', shapes())
            tab = browser.open(page_url(procs['face_view']))
            # The robot default is measured once the driver has held rest for its settle time.
            tab.wait_for("document.body.dataset.robotCalibrated === 'true' && "
                         "Number(document.body.dataset.targetFrames) > 0 && "
                         "document.querySelector('#robot svg') !== null", timeout=60)
            person, face = tab.rect('#person svg'), tab.rect('#robot svg')
            before = tab.screenshot()

            feeder.set('blendshapes/target', shapes(jawOpen=1.0))
            opened = wait_for_picture(
                tab, lambda img: difference(img, before, person, MOUTH_REGION))
            assert difference(opened, before, person, EYES_REGION) == 0.0
            still = difference(opened, before, face, MOUTH_REGION)
            assert still < JITTER, f'the robot moved before it was told to ({still:.4f})'

            feeder.set('commands/direct', jaw_open)
            followed = wait_for_picture(
                tab, lambda img: difference(img, before, face, MOUTH_REGION))
            assert difference(followed, opened, person, MOUTH_REGION) == 0.0
            keep = os.environ.get('FACE_RETARGET_SCREENSHOT')
            if keep:
                tab.wait_for("document.getElementById('response').textContent.includes(' ms')",
                             timeout=20)
                imsave(keep, tab.screenshot()[:470])
        finally:
            feeder.close()
            observer.close()


def test_bad_input_keeps_the_last_good_faces(ros_domain, tmp_path: Path) -> None:
    robot = load_robot()
    resting, opened = np.full(NUM_BLENDSHAPES, 0.05), np.full(NUM_BLENDSHAPES, 0.05)
    opened[blendshape_index('jawOpen')] = 0.85
    specs = [('face_view', {'port': 0, 'max_clients': 1, 'rest_frames': 5})]
    with node_processes(ros_domain, specs, tmp_path) as procs, HeadlessChromium() as browser:
        url = page_url(procs['face_view'])
        observer = GraphObserver(ros_domain, name='face_view_test', background=True)
        feeder = Feeder(observer.node)
        try:
            # This test is the driver and the camera: at rest, then the jaw opens.
            feeder.set('commands/applied', robot.rest)
            feeder.set('blendshapes/observed', resting)
            feeder.set('blendshapes/target', shapes())
            tab = browser.open(url)
            tab.wait_for("document.body.dataset.robotCalibrated === 'true'", timeout=30)
            person, face = tab.rect('#person svg'), tab.rect('#robot svg')
            before = tab.screenshot()
            feeder.set('blendshapes/observed', opened)
            feeder.set('blendshapes/target', shapes(jawOpen=1.0))
            good = wait_for_picture(tab, lambda img: min(
                difference(img, before, person, MOUTH_REGION),
                difference(img, before, face, MOUTH_REGION)))
            # From now on only bad frames: wrong lengths, NaN, inf.
            feeder.set('blendshapes/target', np.zeros(51), shapes(jawOpen=np.nan))
            feeder.set('blendshapes/observed', np.zeros(53), np.full(NUM_BLENDSHAPES, np.inf))
            tab.wait_for("Number(document.body.dataset.refusedTarget) >= 10 && "
                         "Number(document.body.dataset.refusedObserved) >= 10")
            after = tab.screenshot()
            feeder.set('blendshapes/target')
            feeder.set('blendshapes/observed')
            for rect in (person, face):       # every frame shown since was a refused one
                assert difference(after, good, rect, (0, 0, *CANVAS)) == 0.0
            assert 'refused' in tab.evaluate("document.getElementById('counts').textContent")

            # A second browser over the cap of 1 is told why, and keeps trying.
            extra = browser.open(url)
            status = extra.wait_for("document.body.dataset.connected === 'false' && "
                                    "document.getElementById('status').textContent.includes("
                                    "'at most 1 browsers') && document.getElementById('status')"
                                    ".textContent")
            assert 'retrying' in status
            request = urllib.request.Request(url + 'ws', headers={
                'Connection': 'Upgrade', 'Upgrade': 'websocket', 'Sec-WebSocket-Version': '13',
                'Sec-WebSocket-Key': 'dGhlIHNhbXBsZSBub25jZQ=='})
            try:
                urllib.request.urlopen(request, timeout=10)
                raise AssertionError('a socket over the cap was accepted')
            except urllib.error.HTTPError as refused:
                assert refused.code == 503 and b'already watching' in refused.read()
            for path in ('favicon.ico', 'index.html', 'ws/../secret', 'static/app.js'):
                try:
                    urllib.request.urlopen(url + path, timeout=10)
                    raise AssertionError(f'/{path} was served')
                except urllib.error.HTTPError as missing:
                    assert missing.code == 404, path
            assert tab.evaluate("document.body.dataset.connected") == 'true'
        finally:
            feeder.close()
            observer.close()
    _, log = procs['face_view'].stop()
    target_lines = [line for line in log.splitlines() if 'blendshapes/target:' in line]
    observed_lines = [line for line in log.splitlines() if 'blendshapes/observed:' in line]
    assert 1 <= len(target_lines) < 10 and 1 <= len(observed_lines) < 10   # rate-limited
    assert 'keeping the last good face' in target_lines[0]


def test_robot_default_from_the_model_file_and_startup_errors(ros_domain, tmp_path: Path,
                                                              trained_model) -> None:
    import asyncio
    import json
    import socket

    import aiohttp

    from face_retarget.method.model import load_model
    from face_retarget.testing.processes import NodeProcess

    default = load_model(trained_model).robot_default
    reading = default.copy()
    reading[blendshape_index('jawOpen')] += 0.5
    specs = [('face_view', {'port': 0, 'model': str(trained_model)})]
    with node_processes(ros_domain, specs, tmp_path) as procs:
        url = page_url(procs['face_view'])
        observer = GraphObserver(ros_domain, name='face_view_test', background=True)
        feeder = Feeder(observer.node)
        feeder.set('blendshapes/observed', reading)    # no driver: the model's default is used
        feeder.set('blendshapes/target', shapes())

        async def first_robot_frame() -> dict:
            async with aiohttp.ClientSession() as session:
                ws = await session.ws_connect(url + 'ws', max_msg_size=0)
                while True:
                    message = json.loads(await ws.receive_str(timeout=20))
                    if message['robot_svg'] and message['differences']:
                        await ws.close()
                        return message
        try:
            message = asyncio.run(first_robot_frame())
        finally:
            feeder.close()
            observer.close()
        assert message['robot_calibrated'] and f'from the model file {trained_model}' in message['robot_note']
        assert message['differences'][0][0] == 'jawOpen'
        assert abs(message['differences'][0][2] - 0.5) < 1e-3

    missing = NodeProcess('face_view', ros_domain, {'model': str(tmp_path / 'none.pt'), 'port': 0},
                          log_dir=tmp_path)
    missing.proc.wait(30)
    code, out = missing.stop()
    assert code == 1 and 'face_view: cannot start:' in out and 'no such model file' in out
    with socket.socket() as taken:
        taken.bind(('127.0.0.1', 0))
        taken.listen()
        busy = NodeProcess('face_view', ros_domain, {'port': taken.getsockname()[1]},
                           log_dir=tmp_path)
        busy.proc.wait(30)
        code, out = busy.stop()
    assert code == 1 and 'face_view: cannot start:' in out and 'Traceback' not in out
