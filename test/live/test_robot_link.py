"""The driver's TCP link to a robot controller on real loopback sockets, without ROS: hello,
frames in order, newest-wins while down, backoff, reconnects, and nothing unsafe on the wire."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest
from support.sockets import LineServer, free_port

from face_retarget.live.robot_link import PROTOCOL, TcpRobotLink
from face_retarget.live.safety import UnsafeCommandError
from face_retarget.testing.observer import wait_until


class LinkLog:
    """The link's log lines with their times."""

    def __init__(self) -> None:
        self.lines: list[tuple[float, str, str]] = []

    def __call__(self, level: str, text: str) -> None:
        self.lines.append((time.monotonic(), level, text))

    def times(self, words: str) -> list[float]:
        return [t for t, _, text in self.lines if words in text]


@pytest.fixture
def links():
    made: list[TcpRobotLink] = []

    def make(port: int, robot, **kwargs) -> TcpRobotLink:
        made.append(TcpRobotLink('127.0.0.1', port, robot, **kwargs))
        return made[-1]

    yield make
    for link in made:
        link.close()


def test_the_link_says_hello_then_sends_every_frame_in_order(links, robot):
    server = LineServer()
    try:
        link = links(server.port, robot)
        server.accept()
        assert server.line() == {'hello': PROTOCOL, 'robot': robot.name,
                                 'actuators': list(robot.actuator_names)}
        rng = np.random.default_rng(0)
        sent = [robot.make_safe(robot.sample_commands(rng, 1)[0]) for _ in range(5)]
        for commands in sent:  # one at a time, so none is replaced
            link.send(commands)
            frame = server.line()
            assert frame['commands'] == [int(c) for c in np.rint(commands)]
            assert all(isinstance(c, int) for c in frame['commands'])
            assert abs(frame['t'] - time.time()) < 60
        assert wait_until(lambda: link.sent == 5, 10)
        assert link.dropped == 0 and link.connects == 1 and link.connected
        # Sent faster than a blocked writer can write: each queued frame replaces the unsent
        # one, counted as dropped while connected (a seq gap the controller sees).
        with link._cond:                       # the writer cannot take a frame meanwhile
            for commands in sent[:3]:
                link.send(commands)
        assert link.dropped == link.dropped_connected == 2
        assert server.line()['seq'] == 8      # 6 and 7 were replaced by 8
    finally:
        server.close()


def test_close_logs_what_the_link_sent_and_replaced(links, robot):
    server = LineServer()
    log = LinkLog()
    try:
        link = links(server.port, robot, log=log)
        server.accept()
        server.line()
        link.send(robot.rest)
        server.line()
        assert wait_until(lambda: link.sent == 1, 10)
        link.close()
        assert log.lines[-1][2] == ('robot link closed: 1 frames sent, 0 replaced by a newer one '
                                    'before they could be written (0 of them while connected), '
                                    '1 connections')
    finally:
        server.close()


def test_while_the_controller_is_down_the_link_backs_off_and_keeps_only_the_newest_frame(
        links, robot):
    port = free_port()
    log = LinkLog()
    link = links(port, robot, reconnect_min=0.05, reconnect_max=0.2, log=log)
    assert wait_until(lambda: len(log.times('unreachable')) >= 6, 20)
    commands = [robot.make_safe(robot.rest + k) for k in range(30)]
    for c in commands:
        link.send(c)
    assert link.dropped == 29 and link.sent == 0 and link.dropped_connected == 0
    tries = log.times('unreachable')
    gaps = np.diff(tries)
    # Waits of 0.05, 0.1, 0.2, then capped at reconnect_max = 0.2.
    for gap, delay in zip(gaps, [0.05, 0.1, 0.2, 0.2, 0.2], strict=False):
        assert gap >= delay * 0.95, gaps
    server = LineServer(port)
    try:
        server.accept()
        assert server.line()['hello'] == PROTOCOL
        frame = server.line()
        assert frame['seq'] == 30, 'only the newest frame is sent after reconnecting'
        assert frame['commands'] == [int(c) for c in np.rint(commands[-1])]
        assert wait_until(lambda: link.sent == 1, 10)
    finally:
        server.close()


def test_unsafe_commands_are_refused_and_never_reach_the_wire(links, robot):
    server = LineServer()
    try:
        link = links(server.port, robot)
        server.accept()
        server.line()  # hello
        i, j = robot.antagonistic_pairs[0]
        tearing = robot.rest.copy()
        tearing[i], tearing[j] = robot.upper[i], robot.upper[j]
        beyond = robot.upper + 1
        for bad in (tearing, beyond, robot.rest[:-1]):
            with pytest.raises(UnsafeCommandError):
                link.send(bad)
        link.send(robot.rest)
        frame = server.line()
        assert frame['seq'] == 1 and frame['commands'] == [int(c) for c in robot.rest]
        assert link.dropped == 0
    finally:
        server.close()


def test_the_link_reconnects_when_the_controller_hangs_up(links, robot):
    server = LineServer()
    log = LinkLog()
    stop = threading.Event()
    try:
        link = links(server.port, robot, reconnect_min=0.05, log=log)
        server.accept()
        server.line()  # hello
        link.send(robot.rest)
        first = server.line()

        def ticks() -> None:  # the driver's control loop, 50 Hz
            while not stop.is_set():
                link.send(robot.rest)
                stop.wait(0.02)

        ticker = threading.Thread(target=ticks, daemon=True)
        ticker.start()
        server.drop()  # the controller hangs up; the link notices on a write
        server.accept()
        assert server.line()['hello'] == PROTOCOL
        after = server.line()
        assert after['seq'] > first['seq']
        assert link.connects == 2 and log.times('lost robot controller')
    finally:
        stop.set()
        server.close()


def test_close_ends_the_link_at_once_even_during_a_long_backoff(robot):
    log = LinkLog()
    link = TcpRobotLink('127.0.0.1', free_port(), robot, reconnect_min=30.0, log=log)
    assert wait_until(lambda: log.times('retrying in 30.0 s'), 10)
    started = time.monotonic()
    link.close()
    assert time.monotonic() - started < 5.0
    assert not link.connected
