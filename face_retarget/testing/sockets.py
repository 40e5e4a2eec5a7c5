"""The TCP sockets of this machine, from /proc/net/tcp: what a server is doing, seen from outside.

A test cannot ask a server process whether it has accepted or closed a connection, but the
kernel knows: a connection still in the listening socket's queue has no file (inode 0), one the
server holds is ESTABLISHED (or CLOSE_WAIT once the client has closed), one it has closed is
gone or on its way out. Waiting on these is waiting for the server itself (IPv4 only: every
server here listens on 127.0.0.1).
"""

from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

# The kernel's state codes (include/net/tcp_states.h), as /proc/net/tcp prints them.
STATES = {
    '01': 'ESTABLISHED', '02': 'SYN_SENT', '03': 'SYN_RECV', '04': 'FIN_WAIT1',
    '05': 'FIN_WAIT2', '06': 'TIME_WAIT', '07': 'CLOSE', '08': 'CLOSE_WAIT', '09': 'LAST_ACK',
    '0A': 'LISTEN', '0B': 'CLOSING', '0C': 'NEW_SYN_RECV',
}


class TcpSocket(NamedTuple):
    """One row of /proc/net/tcp: local port, remote port and state."""

    local: tuple[str, int]    # (IPv4 address, port)
    remote: tuple[str, int]
    state: str                # 'LISTEN', 'ESTABLISHED', 'CLOSE_WAIT', ...
    inode: int                # 0: no process holds it yet (still in an accept queue)


def _address(field: str) -> tuple[str, int]:
    """'0100007F:1F90' -> ('127.0.0.1', 8080); the address is in host (little-endian) order."""
    ip, port = field.split(':')
    return '.'.join(str(b) for b in reversed(bytes.fromhex(ip))), int(port, 16)


def tcp_sockets(local_port: int | None = None) -> list[TcpSocket]:
    """Every IPv4 TCP socket, or those bound to `local_port` (a server's side of its port)."""
    found = []
    for line in Path('/proc/net/tcp').read_text().splitlines()[1:]:
        fields = line.split()
        sock = TcpSocket(_address(fields[1]), _address(fields[2]),
                         STATES.get(fields[3], fields[3]), int(fields[9]))
        if local_port is None or sock.local[1] == local_port:
            found.append(sock)
    return found


def server_connections(port: int) -> list[TcpSocket]:
    """Connections a server on `port` holds open: accepted (or queued), not yet closed by it."""
    return [s for s in tcp_sockets(port) if s.state in ('ESTABLISHED', 'CLOSE_WAIT')]


def accept_queue(port: int) -> list[TcpSocket]:
    """Connections to `port` the server has not accepted yet (no process owns them)."""
    return [s for s in server_connections(port) if s.inode == 0]
