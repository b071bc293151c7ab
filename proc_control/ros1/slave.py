"""The slave API our node serves over XML-RPC (wiki.ros.org/ROS/Slave_API), on a threading server."""

from __future__ import annotations

import logging
import os
import socketserver
import threading
from typing import TYPE_CHECKING, Any
from xmlrpc.server import SimpleXMLRPCRequestHandler, SimpleXMLRPCServer

if TYPE_CHECKING:
    from proc_control.ros1.node import Ros1Node

log = logging.getLogger(__name__)


class _Server(socketserver.ThreadingMixIn, SimpleXMLRPCServer):
    daemon_threads = True
    allow_reuse_address = True
    block_on_close = False


class _QuietHandler(SimpleXMLRPCRequestHandler):
    def log_message(self, format: str, *args: Any) -> None:
        log.debug('xmlrpc: ' + format, *args)


class SlaveApi:
    """The methods other nodes and the master call on us; each answers ROS's ``[code, status, value]``."""

    def __init__(self, node: Ros1Node) -> None:
        self._node = node

    def getBusInfo(self, caller_id: str) -> list:
        return [1, 'bus info', self._node.bus_info()]

    def getBusStats(self, caller_id: str) -> list:
        return [1, 'bus stats', self._node.bus_stats()]

    def getMasterUri(self, caller_id: str) -> list:
        return [1, '', self._node.master.uri]

    def shutdown(self, caller_id: str, msg: str = '') -> list:
        log.warning('shutdown requested by %s: %s', caller_id, msg)
        threading.Thread(target=self._node._remote_shutdown, args=(f'{caller_id}: {msg}',), daemon=True).start()
        return [1, 'shutdown', 0]

    def getPid(self, caller_id: str) -> list:
        return [1, '', os.getpid()]

    def getSubscriptions(self, caller_id: str) -> list:
        return [1, 'subscriptions', [[s.topic, s.typename] for s in self._node.subscriptions()]]

    def getPublications(self, caller_id: str) -> list:
        return [1, 'publications', [[p.topic, p.typename] for p in self._node.publications()]]

    def paramUpdate(self, caller_id: str, key: str, value: Any) -> list:
        self._node._param_update(key, value)
        return [1, '', 0]

    def publisherUpdate(self, caller_id: str, topic: str, publishers: list[str]) -> list:
        self._node._publisher_update(topic, publishers)
        return [1, '', 0]

    def requestTopic(self, caller_id: str, topic: str, protocols: list) -> list:
        if self._node.publication(topic) is None:
            return [-1, f'not a publisher of {topic}', []]
        for proto in protocols:
            if proto and proto[0] == 'TCPROS':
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
