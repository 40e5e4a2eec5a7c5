"""The Live Link Face UDP receiver that `blendshape_ingest` runs for ``livelink_udp``.

Every datagram is validated with `live.ingest` before it is handed to `publish`; refusals go
to `warn(reason, text)`. One background thread reads the socket.
"""

from __future__ import annotations

import socket
import threading

from face_retarget.live.ingest import ClientFilter, IngestError, decode_livelink_datagram
from face_retarget.live.listening import POLL, Publish, Warn, listening_socket


class LiveLinkUdpReceiver:
    """Live Link Face datagrams in; face-less packets are skipped silently."""

    def __init__(self, host: str, port: int, publish: Publish, warn: Warn, *,
                 allowed: ClientFilter | None = None) -> None:
        self.allowed = allowed or ClientFilter()
        self.accepted = 0   # frames published
        self._publish, self._warn = publish, warn
        self._stop = threading.Event()
        self.sock = listening_socket(host, port, socket.SOCK_DGRAM)
        self.port: int = self.sock.getsockname()[1]
        self._thread = threading.Thread(target=self._receive_loop, daemon=True)
        self._thread.start()

    def _receive_loop(self) -> None:
        while not self._stop.is_set():
            try:
                data, addr = self.sock.recvfrom(65536)
            except TimeoutError:
                continue
            except OSError:
                return
            client = f'{addr[0]}:{addr[1]}'
            try:
                self.allowed.check(addr[0])
                frame = decode_livelink_datagram(data)
            except IngestError as exc:
                self._warn(exc.reason, f'dropped frame from {client}: {exc}')
                continue
            if frame is not None and self._publish(frame.blendshapes):
                self.accepted += 1

    def close(self) -> None:
        """Stop receiving: the socket is closed and the thread ends."""
        self._stop.set()
        self.sock.close()
        self._thread.join(timeout=2 * POLL)
