"""What the phone-facing sockets share, without ROS: binding a listening socket, the
callbacks a server is given, and the daemon threads it starts."""

from __future__ import annotations

import socket
import threading
from collections.abc import Callable
from typing import Any

import numpy as np

__all__ = ['POLL', 'DaemonThreads', 'ListenError', 'Publish', 'Warn', 'listening_socket']

POLL = 0.2                  # seconds: how often blocking socket calls look up to see if we stop

Publish = Callable[[np.ndarray], bool]   # 52 blendshapes -> published (False: shutting down)
Warn = Callable[[str, str], None]        # (reason key, text) of a refusal


class ListenError(OSError):
    """The server socket could not be bound; the message names the address and the reason."""


def listening_socket(host: str, port: int, kind: socket.SocketKind) -> socket.socket:
    """A socket bound to host:port (port 0: any free one), polling every POLL seconds."""
    sock = socket.socket(socket.AF_INET6 if ':' in host else socket.AF_INET, kind)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        sock.bind((host, port))
    except OSError as exc:
        sock.close()
        raise ListenError(f'cannot listen on {host}:{port}: {exc.strerror or exc}') from None
    sock.settimeout(POLL)
    return sock


class DaemonThreads:
    """The daemon threads a server starts, joined when it closes."""

    def __init__(self) -> None:
        self._threads: list[threading.Thread] = []

    def spawn(self, target: Callable[..., None], *args: Any) -> None:
        """Start `target(*args)` in a daemon thread (forgetting the ones that ended)."""
        thread = threading.Thread(target=target, args=args, daemon=True)
        thread.start()
        self._threads = [t for t in self._threads if t.is_alive()] + [thread]

    def join(self, timeout: float) -> None:
        """Join each thread, up to `timeout` s each."""
        for thread in self._threads:
            thread.join(timeout=timeout)
