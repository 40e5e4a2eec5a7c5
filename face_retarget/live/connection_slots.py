"""Who holds tcp_json's `max_clients` connection slots, and whom a new client may evict.

Against slow-loris clients (connections that send half a frame, or nothing, and hold a slot
for as long as they are let): when every slot is taken, a new client takes the slot of the
connection that has gone longest without a valid frame, so no number of half-open or silent
connections can lock a phone out. A streaming connection (a valid frame within
`STREAMING_GAP`) is never evicted: when every slot streams, the new client is refused.
"""

from __future__ import annotations

import contextlib
import socket
import threading
from dataclasses import dataclass, field

STREAMING_GAP = 1.0   # seconds: a connection whose last valid frame is this recent is streaming


@dataclass(eq=False)
class Connection:
    """One client's slot: when it connected and when it last sent a valid frame (monotonic)."""

    client: str                          # "host:port"
    connected_at: float
    sock: socket.socket | None = None    # shut down when evicted, so its reader stops at once
    last_valid: float | None = None      # None: no valid frame yet
    evicted: threading.Event = field(default_factory=threading.Event)

    def quiet_for(self, now: float) -> float:
        """Seconds since its last valid frame (since it connected, before the first)."""
        return now - (self.connected_at if self.last_valid is None else self.last_valid)

    def streaming(self, now: float) -> bool:
        """Whether it sent a valid frame within STREAMING_GAP."""
        return self.last_valid is not None and now - self.last_valid < STREAMING_GAP


@dataclass(frozen=True)
class Admission:
    """What `ConnectionSlots.admit` decided for a new connection."""

    admitted: bool
    evicted: Connection | None = None        # the connection whose slot it took
    held: tuple[tuple[str, float], ...] = ()  # when refused: (client, seconds connected) of all


class ConnectionSlots:
    """The connections holding slots, thread-safe (the accept thread admits, readers release)."""

    def __init__(self) -> None:
        self._held: dict[str, Connection] = {}
        self._lock = threading.Lock()

    def admit(self, new: Connection, max_clients: int, now: float) -> Admission:
        """Give `new` a slot: a free one, else the one of the quietest non-streaming connection
        (which is marked evicted and its socket shut down), else none."""
        with self._lock:
            victim = None
            if len(self._held) >= max_clients:
                idle = [c for c in self._held.values() if not c.streaming(now)]
                if not idle:
                    return Admission(False, held=tuple(
                        (c.client, now - c.connected_at) for c in self._held.values()))
                victim = max(idle, key=lambda c: c.quiet_for(now))
                del self._held[victim.client]
            self._held[new.client] = new
        if victim is not None:
            victim.evicted.set()
            if victim.sock is not None:
                with contextlib.suppress(OSError):  # already closed by its own thread
                    victim.sock.shutdown(socket.SHUT_RDWR)
        return Admission(True, evicted=victim)

    def release(self, connection: Connection) -> None:
        """Give its slot back (nothing if it was evicted: the slot is someone else's now)."""
        with self._lock:
            if self._held.get(connection.client) is connection:
                del self._held[connection.client]

    def ages(self, now: float) -> dict[str, float]:
        """Client -> seconds connected, for every slot holder."""
        with self._lock:
            return {c.client: now - c.connected_at for c in self._held.values()}
