"""XML-RPC plumbing shared by the master client and calls to other nodes: timeouts, ROS's [code, msg, value]."""

from __future__ import annotations

import http.client
import xmlrpc.client
from typing import Any

from proc_control.ros1.errors import MasterError, MasterUnreachableError


class _TimeoutTransport(xmlrpc.client.Transport):
    """Standard transport with a so a hung peer costs ``timeout`` seconds, not forever."""

    def __init__(self, timeout: float) -> None:
        super().__init__()
        self._timeout = timeout

    def make_connection(self, host: Any) -> http.client.HTTPConnection:
        conn = super().make_connection(host)
        conn.timeout = self._timeout
        return conn


def call(uri: str, method: str, *args: Any, timeout: float = 5.0) -> Any:
    """Call ``method`` on the XML-RPC server at ``uri`` and return the value of a ROS ``[code, msg, value]``.

    A fresh proxy per call: ServerProxy is not thread-safe and calls come from several threads.
    Raises MasterUnreachableError on network errors, MasterError when code != 1.
    """
    proxy = xmlrpc.client.ServerProxy(uri, transport=_TimeoutTransport(timeout), allow_none=False)
    try:
        reply = getattr(proxy, method)(*args)
    except (OSError, http.client.HTTPException, xmlrpc.client.ProtocolError) as exc:
        raise MasterUnreachableError(f'{method} at {uri}: {exc or type(exc).__name__}') from exc
    except xmlrpc.client.Fault as exc:
        raise MasterError(f'{method} at {uri}: fault {exc.faultCode}: {exc.faultString}') from exc
    if not (isinstance(reply, list) and len(reply) == 3):
        raise MasterError(f'{method} at {uri}: malformed reply {reply!r:.200}')
    code, msg, value = reply
    if code != 1:
        raise MasterError(f'{method} at {uri} failed (code {code}): {msg}')
    return value
