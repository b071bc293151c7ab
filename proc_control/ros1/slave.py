"""The slave API our node serves over XML-RPC (wiki.ros.org/ROS/Slave_API), on a threading server.

Arguments are checked as rospy's ``apivalidate`` does (rospy/impl/masterslave.py): a wrong arity, a caller_id or
topic that is not a string, publishers that are not a list of URIs answer ``[-1, reason, value]`` with rospy's
wording, and nothing is done. The server serves at most MAX_REQUESTS requests at once; up to WAITING_REQUESTS more
connections wait their turn without a thread (a peer's burst: `rosbag record -a` asks for every topic at once, see
proc_control.ros1.workers), further ones are closed, and a client that sends nothing for REQUEST_TIMEOUT seconds
(waiting included) is dropped.
"""

from __future__ import annotations

import functools
import logging
import os
import threading
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any
from xmlrpc.server import SimpleXMLRPCRequestHandler, SimpleXMLRPCServer

from proc_control.ros1.tcpros import is_publisher_uri
from proc_control.ros1.workers import BoundedWorkers

if TYPE_CHECKING:
    from proc_control.ros1.node import Ros1Node

log = logging.getLogger(__name__)


MAX_REQUESTS = 16  # XML-RPC requests served at once (a thread each)
WAITING_REQUESTS = 128  # connections waiting for one of them (no thread); beyond, closed at once
REQUEST_TIMEOUT = 5.0  # s for a client to send its request
LOUD_REFUSALS = 10  # refused calls logged as warnings; the ones after at debug level (a flood must not flood)


class _Server(SimpleXMLRPCServer):
    """SimpleXMLRPCServer with each request on one of MAX_REQUESTS threads (socketserver.ThreadingMixIn's work, on
    BoundedWorkers instead of a thread per connection)."""

    allow_reuse_address = True
    request_queue_size = 64  # listen backlog (socketserver's 5: connections of a burst beyond it wait SYN retries)

    def __init__(self, *args: Any, **kw: Any) -> None:
        super().__init__(*args, **kw)
        self._workers = BoundedWorkers(MAX_REQUESTS, WAITING_REQUESTS, 'ros1-slave-request', 'XML-RPC connection')

    @property
    def busy_refused(self) -> int:
        """Connections closed at once: MAX_REQUESTS in progress and WAITING_REQUESTS waiting."""
        return self._workers.refused

    def process_request(self, request: Any, client_address: Any) -> None:
        deadline = time.monotonic() + REQUEST_TIMEOUT
        self._workers.submit(
            lambda: self._serve(request, client_address, deadline), lambda: self.shutdown_request(request),
            client_address,
        )  # fmt: skip

    def _serve(self, request: Any, client_address: Any, deadline: float) -> None:
        """socketserver.ThreadingMixIn.process_request_thread, for a connection that did not wait past its
        deadline (an idle one picked after REQUEST_TIMEOUT s in the line is closed, not given a fresh timeout)."""
        try:
            if time.monotonic() < deadline:
                self.finish_request(request, client_address)
        except Exception:
            self.handle_error(request, client_address)
        finally:
            self.shutdown_request(request)

    def server_close(self) -> None:
        self._workers.close()
        super().server_close()


class _QuietHandler(SimpleXMLRPCRequestHandler):
    timeout = REQUEST_TIMEOUT  # StreamRequestHandler: the socket's timeout, so an idle client is dropped

    def log_message(self, format: str, *args: Any) -> None:
        log.debug('xmlrpc: ' + format, *args)


# -- argument checks, as rospy's apivalidate (each returns the reason, or None) -----------------------------------
def _string(name: str, value: Any) -> str | None:
    return None if isinstance(value, str) else f'ERROR: parameter [{name}] must be a string'


def _topic(name: str, value: Any) -> str | None:
    if not isinstance(value, str) or not value:
        return f'ERROR: parameter [{name}] must be a non-empty string'
    return None


def _publishers(name: str, value: Any) -> str | None:
    if type(value) is not list:
        return f'ERROR: param [{name}] must be a list'
    for v in value:
        if not isinstance(v, str):
            return f'ERROR: param [{name}] must be a list of strings'
        if not is_publisher_uri(v):
            return f'ERROR: param [{name}] does not contain valid URLs [{v}]'
    return None


def _protocols(name: str, value: Any) -> str | None:
    if type(value) is not list or not value:
        return f'ERROR: parameter [{name}] must be a non-empty list'
    if not all(type(p) is list for p in value):
        return f'ERROR: parameter [{name}] must be a list of lists'
    return None


def _any(name: str, value: Any) -> str | None:
    return None


def _api(error_value: Any, *checks: tuple[str, Callable[[str, Any], str | None]], optional: int = 0) -> Any:
    """rospy's apivalidate: arity, caller_id a string, each parameter checked; ``[-1, reason, error_value]``."""

    def wrap(method: Callable[..., list]) -> Callable[..., list]:
        @functools.wraps(method)
        def api(self: SlaveApi, *args: Any) -> list:
            if not args:
                return [-1, 'missing required caller_id parameter', error_value]
            if not len(checks) - optional <= len(args) - 1 <= len(checks):
                return [-1, 'Error: bad call arity', error_value]
            if not isinstance(args[0], str):
                return [-1, 'caller_id must be a string', error_value]
            for (name, check), value in zip(checks, args[1:], strict=False):
                reason = check(name, value)
                if reason:
                    self.refused_calls += 1
                    log.log(
                        logging.WARNING if self.refused_calls <= LOUD_REFUSALS else logging.DEBUG,
                        '%s from %r refused: %s', method.__name__, args[0][:100], reason,
                    )  # fmt: skip
                    return [-1, reason, error_value]
            return method(self, *args)

        return api

    return wrap


class SlaveApi:
    """The methods other nodes and the master call on us; each answers ROS's ``[code, status, value]``."""

    def __init__(self, node: Ros1Node) -> None:
        self._node = node
        self.refused_calls = 0  # calls answered -1 because an argument was not what the API says

    @_api([])
    def getBusInfo(self, caller_id: str) -> list:
        return [1, 'bus info', self._node.bus_info()]

    @_api([])
    def getBusStats(self, caller_id: str) -> list:
        return [1, 'bus stats', self._node.bus_stats()]

    @_api('')
    def getMasterUri(self, caller_id: str) -> list:
        return [1, '', self._node.master.uri]

    @_api(0, ('msg', _string), optional=1)
    def shutdown(self, caller_id: str, msg: str = '') -> list:
        log.warning('shutdown requested by %s: %s', caller_id, msg)
        threading.Thread(target=self._node._remote_shutdown, args=(f'{caller_id}: {msg}',), daemon=True).start()
        return [1, 'shutdown', 0]

    @_api(-1)
    def getPid(self, caller_id: str) -> list:
        return [1, '', os.getpid()]

    @_api([])
    def getSubscriptions(self, caller_id: str) -> list:
        return [1, 'subscriptions', [[s.topic, s.typename] for s in self._node.subscriptions()]]

    @_api([])
    def getPublications(self, caller_id: str) -> list:
        return [1, 'publications', [[p.topic, p.typename] for p in self._node.publications()]]

    @_api(0, ('parameter_key', _topic), ('parameter_value', _any))
    def paramUpdate(self, caller_id: str, key: str, value: Any) -> list:
        self._node._param_update(key, value)
        return [1, '', 0]

    @_api(0, ('topic', _topic), ('publishers', _publishers))
    def publisherUpdate(self, caller_id: str, topic: str, publishers: list[str]) -> list:
        # rospy (masterslave.py) only connects to the URIs listed: an empty list changes nothing
        if publishers:
            self._node._publisher_update(topic, publishers)
        return [1, '', 0]

    @_api([], ('topic', _topic), ('protocols', _protocols))
    def requestTopic(self, caller_id: str, topic: str, protocols: list) -> list:
        if self._node.publication(topic) is None:
            return [-1, f'not a publisher of {topic}', []]
        for proto in protocols:
            if proto and proto[0] == 'TCPROS':  # lists, checked above
                host, port = self._node.tcpros_address
                return [1, f'ready on {host}:{port}', ['TCPROS', host, port]]
        return [0, 'no supported protocol (we speak TCPROS)', []]


class SlaveServer:
    """The XML-RPC server bound to our advertised host on a free port; ``uri`` is what the master stores."""

    def __init__(self, node: Ros1Node, host: str) -> None:
        self._server = _Server((host, 0), requestHandler=_QuietHandler, allow_none=False, logRequests=False)
        self._server.register_instance(SlaveApi(node))
        self._server.register_introspection_functions()
        self.uri = f'http://{host}:{self._server.server_address[1]}/'
        self._thread = threading.Thread(target=self._server.serve_forever, args=(0.2,), name='ros1-slave', daemon=True)

    def start(self) -> None:
        self._thread.start()

    def close(self) -> None:
        if self._thread.is_alive():
            self._server.shutdown()
            self._thread.join(2.0)
        self._server.server_close()
