"""Real loopback sockets for the unit tests of the live path's servers and links: a
newline-delimited JSON client, a one-connection-at-a-time line server, and a free port.
Every read waits for a condition with a deadline, never for a fixed time."""

from __future__ import annotations

import json
import socket
import threading
import time
from typing import Any


def free_port() -> int:
    """A TCP port nobody listens on right now (bound, read and released)."""
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


def _read_line(sock: socket.socket, buffer: bytearray, deadline: float) -> bytes | None:
    """The next line (without its newline), None once the peer closed; TimeoutError at the
    deadline. `buffer` carries what was read past the line."""
    while b'\n' not in buffer:
        remaining = deadline - time.monotonic()
        if remaining <= 0:
            raise TimeoutError('no complete line in time')
        sock.settimeout(remaining)
        try:
            data = sock.recv(65536)
        except ConnectionResetError:
            data = b''
        if not data:
            return None
        buffer += data
    line, _, rest = bytes(buffer).partition(b'\n')
    buffer[:] = rest
    return line


class LineClient:
    """A TCP client of newline-delimited JSON (a phone of the tcp_json protocol)."""

    def __init__(self, port: int, host: str = '127.0.0.1', source: str | None = None) -> None:
        self.sock = socket.socket()
        if source is not None:
            self.sock.bind((source, 0))
        self.sock.connect((host, port))
        self._buffer = bytearray()

    def send(self, data: bytes) -> None:
        self.sock.sendall(data)

    def answer(self, timeout: float = 10.0) -> dict[str, Any]:
        """The next answer line, decoded; AssertionError if the server closed first."""
        line = _read_line(self.sock, self._buffer, time.monotonic() + timeout)
        assert line is not None, 'the server closed the connection'
        return json.loads(line)

    def answers(self, count: int, timeout: float = 10.0) -> list[dict[str, Any]]:
        deadline = time.monotonic() + timeout
        return [self.answer(max(0.0, deadline - time.monotonic())) for _ in range(count)]

    def closed_by_server(self, timeout: float = 10.0) -> bytes:
        """Wait until the server closes the connection; whatever it sent before that."""
        deadline = time.monotonic() + timeout
        received = bytes(self._buffer)
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise TimeoutError('the server kept the connection open')
            self.sock.settimeout(remaining)
            try:
                data = self.sock.recv(65536)
            except ConnectionResetError:
                return received
            if not data:
                return received
            received += data

    def closed_while_sending(self, chunk: bytes, period: float = 0.05,
                             timeout: float = 20.0) -> bytes:
        """Send `chunk` every `period` s from a thread until the server closes the
        connection (a client that keeps talking, but never as it should); what the server
        sent before closing. TimeoutError if it keeps the connection open."""
        closed = threading.Event()

        def keep_sending() -> None:
            while not closed.is_set():
                try:
                    self.send(chunk)
                except OSError:
                    return
                closed.wait(period)

        sender = threading.Thread(target=keep_sending, daemon=True)
        sender.start()
        try:
            return self.closed_by_server(timeout=timeout)
        finally:
            closed.set()
            sender.join()

    def close(self) -> None:
        self.sock.close()


class LineServer:
    """A TCP server reading newline-delimited JSON from one connection at a time (a robot
    controller of the face_retarget.nikola/1 link)."""

    def __init__(self, port: int = 0) -> None:
        self.sock = socket.socket()
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.sock.bind(('127.0.0.1', port))
        self.sock.listen()
        self.port: int = self.sock.getsockname()[1]
        self.conn: socket.socket | None = None
        self._buffer = bytearray()

    def accept(self, timeout: float = 10.0) -> None:
        """Take the next connection (closing the current one, if any)."""
        self.drop()
        self.sock.settimeout(timeout)
        self.conn, _ = self.sock.accept()

    def line(self, timeout: float = 10.0) -> dict[str, Any]:
        assert self.conn is not None, 'no connection accepted'
        line = _read_line(self.conn, self._buffer, time.monotonic() + timeout)
        assert line is not None, 'the client closed the connection'
        return json.loads(line)

    def drop(self) -> None:
        """Close the current connection (the controller hanging up)."""
        if self.conn is not None:
            self.conn.close()
            self.conn = None
            self._buffer.clear()

    def close(self) -> None:
        self.drop()
        self.sock.close()
