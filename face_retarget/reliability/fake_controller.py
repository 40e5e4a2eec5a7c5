"""A stand-in robot controller for fault injection: a real TCP server in its own process.

``python -m face_retarget.reliability.fake_controller PORT LOG`` listens on 127.0.0.1:PORT,
serves one driver connection at a time and appends every line it receives to LOG (flushed per
line), after a ``{"listening": PORT}`` line. A check kills it with SIGKILL and starts it again.
"""

from __future__ import annotations

import json
import socket
import sys


def main(argv: list[str]) -> int:
    """`python -m ...fake_controller PORT LOG`: serve drivers, log every line received."""
    port, log_path = int(argv[0]), argv[1]
    server = socket.socket()
    server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    server.bind(('127.0.0.1', port))
    server.listen(1)
    with open(log_path, 'a') as log:
        log.write(json.dumps({'listening': port}) + '\n')
        log.flush()
        while True:
            conn, _ = server.accept()
            buffer = b''
            with conn:
                while True:
                    chunk = conn.recv(65536)
                    if not chunk:
                        break
                    buffer += chunk
                    *lines, buffer = buffer.split(b'\n')
                    for line in lines:
                        log.write(line.decode() + '\n')
                    log.flush()


if __name__ == '__main__':
    sys.exit(main(sys.argv[1:]))
