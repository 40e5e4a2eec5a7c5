"""The driver's TCP link to a robot controller, without ROS (`nikola_driver`'s `tcp` backend).

Frame format `face_retarget.nikola/1`, newline-delimited UTF-8 JSON, driver to controller only:

    {"hello": "face_retarget.nikola/1", "robot": NAME, "actuators": [names...]}   on connect
    {"seq": N, "t": unix seconds, "commands": [int, ...]}                          every tick

Commands are integers in the robot description's ranges, in its actuator order, checked once
more after rounding (`SkinSafetyFilter.to_wire`): nothing unsafe is ever queued. The link runs
in its own thread: connecting, backing off (`reconnect_min` doubling to `reconnect_max`) and
writing never block the caller; a frame queued while the link is busy or down replaces the
unsent one (only the newest setpoint matters) and is counted as dropped; `dropped_connected`
counts those replaced while connected (the writer fell behind, e.g. on a starved CPU), and
`close` logs both, so that a gap in the controller's seq can be told from a loss.
"""

from __future__ import annotations

import json
import socket
import threading
import time
from collections.abc import Callable

import numpy as np

from face_retarget.face.robot import RobotDescription
from face_retarget.live.safety import SkinSafetyFilter

PROTOCOL = 'face_retarget.nikola/1'
RECONNECT_MIN = 0.1   # seconds before the first retry
RECONNECT_MAX = 5.0   # the longest backoff (the driver's `reconnect_max` default)

LinkLog = Callable[[str, str], None]  # (level 'info' | 'warn', text)


def _quiet(level: str, text: str) -> None:
    """The default log: say nothing."""


class TcpRobotLink:
    """Newest-frame-wins TCP sender with reconnect and exponential backoff.

    `reconnect_max` may be changed while the link runs; the next backoff uses it.
    """

    def __init__(self, host: str, port: int, robot: RobotDescription, *,
                 reconnect_min: float = RECONNECT_MIN, reconnect_max: float = RECONNECT_MAX,
                 timeout: float = 1.0, log: LinkLog | None = None) -> None:
        self.host, self.port, self.robot = host, port, robot
        self.reconnect_min, self.reconnect_max, self.timeout = reconnect_min, reconnect_max, timeout
        self.log: LinkLog = log or _quiet
        self.safety = SkinSafetyFilter(robot)
        self.connected = False
        self.sent = 0       # frames written to a controller
        self.dropped = 0    # frames replaced by a newer one before they could be written
        self.dropped_connected = 0   # of those, replaced while a controller was connected
        self.connects = 0   # successful connections (each sends the hello)
        self._seq = 0
        self._pending: bytes | None = None
        self._cond = threading.Condition()
        self._stop = False
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def send(self, commands: np.ndarray) -> None:
        """Queue one frame; never blocks. An unsent older frame is replaced (and counted).

        UnsafeCommandError (nothing queued) if the rounded integers break a range or a pair.
        """
        wire = self.safety.to_wire(commands)
        with self._cond:
            self._seq += 1
            line = json.dumps({'seq': self._seq, 't': time.time(), 'commands': wire}) + '\n'
            if self._pending is not None:
                self.dropped += 1
                self.dropped_connected += self.connected
            self._pending = line.encode()
            self._cond.notify()

    def _hello(self) -> bytes:
        return (json.dumps({'hello': PROTOCOL, 'robot': self.robot.name,
                            'actuators': list(self.robot.actuator_names)}) + '\n').encode()

    def _connect(self) -> socket.socket | None:
        """A connected socket that has sent the hello, or None once the link is closed."""
        delay = self.reconnect_min
        while True:
            with self._cond:
                if self._stop:
                    return None
            sock: socket.socket | None = None
            try:
                sock = socket.create_connection((self.host, self.port), timeout=self.timeout)
                sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                sock.sendall(self._hello())
            except OSError as exc:
                if sock is not None:
                    sock.close()
                self.log('warn', f'robot controller {self.host}:{self.port} unreachable '
                         f'({exc.strerror or exc}); retrying in {delay:.1f} s')
            else:
                self.connects += 1
                self.log('info', f'connected to robot controller {self.host}:{self.port}')
                return sock
            with self._cond:
                self._cond.wait_for(lambda: self._stop, timeout=delay)
            delay = min(self.reconnect_max, delay * 2)

    def _run(self) -> None:
        sock: socket.socket | None = None
        while True:
            if sock is None:
                sock = self._connect()
                if sock is None:
                    return
                self.connected = True
            with self._cond:
                self._cond.wait_for(lambda: self._stop or self._pending is not None)
                if self._stop:
                    break
                frame, self._pending = self._pending, None
            if frame is None:  # cannot happen: the wait ends with a frame or a stop
                continue
            try:
                sock.sendall(frame)
                self.sent += 1
            except OSError as exc:
                self.log('warn', f'lost robot controller {self.host}:{self.port} '
                         f'({exc.strerror or exc}); reconnecting')
                self.connected = False
                sock.close()
                sock = None
        sock.close()

    def close(self) -> None:
        """Stop the thread and close the connection (a queued frame is not sent)."""
        with self._cond:
            if self._stop:
                return
            self._stop = True
            self._cond.notify_all()
        self._thread.join(timeout=self.timeout + 1.0)
        self.log('info', f'robot link closed: {self.sent} frames sent, {self.dropped} replaced by '
                 f'a newer one before they could be written ({self.dropped_connected} of them '
                 f'while connected), {self.connects} connections')
