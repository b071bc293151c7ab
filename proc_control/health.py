"""A local health endpoint: one JSON line on a loopback TCP port, read by ``python -m proc_control status``.

It does not depend on ROS, so a container's HEALTHCHECK can ask the running process itself, not merely whether it
exists. The port comes from --health-port or PROC_CONTROL_HEALTH_PORT (default below); 0 disables it.
"""

from __future__ import annotations

import json
import os
import socket
import socketserver
import threading
from collections.abc import Callable
from typing import Any

DEFAULT_PORT = 11350
ENV_PORT = 'PROC_CONTROL_HEALTH_PORT'


def health_port(value: int | None = None) -> int:
    if value is not None:
        return value
    raw = os.environ.get(ENV_PORT, '')
    try:
        return int(raw) if raw else DEFAULT_PORT
    except ValueError:
        raise ValueError(f'{ENV_PORT}={raw!r} is not a port number') from None


class HealthServer:
    """Serves ``report()`` as one JSON line to every connection on 127.0.0.1:port (threaded, never blocks the node)."""

    def __init__(self, report: Callable[[], dict[str, Any]], port: int, host: str = '127.0.0.1') -> None:
        outer = self

        class Handler(socketserver.BaseRequestHandler):
            def handle(self) -> None:
                try:
                    data = outer.report()
                except Exception as exc:  # the report itself failing is unhealthy, not a crash
                    data = {'healthy': False, 'error': str(exc)}
                self.request.sendall(json.dumps(data, allow_nan=False, default=str).encode() + b'\n')

        class Server(socketserver.ThreadingTCPServer):
            allow_reuse_address = True
            daemon_threads = True

        self.report = report
        self._server = Server((host, port), Handler)
        self.port = self._server.server_address[1]
        self._thread = threading.Thread(target=self._server.serve_forever, name='health', daemon=True)

    def start(self) -> HealthServer:
        self._thread.start()
        return self

    def close(self) -> None:
        if self._thread.is_alive():  # shutdown() waits for serve_forever: never call it on a server not started
            self._server.shutdown()
        self._server.server_close()


def query(port: int, host: str = '127.0.0.1', timeout: float = 2.0) -> dict[str, Any]:
    """Ask a running control process for its health; raises OSError when nothing answers."""
    with socket.create_connection((host, port), timeout=timeout) as sock:
        chunks = []
        while True:
            chunk = sock.recv(65536)
            if not chunk:
                break
            chunks.append(chunk)
    return json.loads(b''.join(chunks).decode())
