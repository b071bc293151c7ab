"""TCPROS: the topic connections between nodes (wiki.ros.org/ROS/TCPROS).

Queues and drop policy as rospy's: each outgoing connection has its own queue of ``queue_size`` frames drained by its
own thread, and when it is full the OLDEST frame is dropped, so a slow subscriber never blocks the publisher or the
other subscribers. On the receiving side, frames read from the socket in one go beyond ``queue_size`` are dropped
oldest first before the callback runs, like rospy's receive loop; ``queue_size=None`` keeps them all (rospy's
default for subscribers).
"""

from __future__ import annotations

import contextlib
import itertools
import logging
import socket
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable

from proc_control.ros1 import rpc
from proc_control.ros1.errors import HeaderError, Ros1Error
from proc_control.ros1.header import encode_header, frame, read_header, split_frames
from proc_control.ros1.peers import PeerEvent

log = logging.getLogger(__name__)

ANY = '*'  # rospy's TOPIC_ANYTYPE: rostopic echo and rosbag record subscribe with md5sum '*'
_RECV = 1 << 18
MAX_FRAME = 1 << 28  # bytes; a longer length prefix is garbage: drop the connection instead of buffering forever
PEER_CHECK_PERIOD = 0.5  # s: an idle outgoing connection checks this often whether its subscriber hung up
ERROR_LOG_PERIOD = 10.0  # s between repeated reports of failing callbacks on one topic
_conn_ids = itertools.count(1)
_MISMATCH_WORDS = ('md5sum', 'datatype', 'types do not match')  # in rospy's (and our) refusal messages


def _nodelay(sock: socket.socket) -> None:
    sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)


# ------------------------------------------------------------------------------------------------ publishing
class _OutConnection:
    """One subscriber's connection: a bounded queue of frames and the thread that writes them."""

    def __init__(self, pub: Publication, sock: socket.socket, peer: str, queue_size: int) -> None:
        self.id = next(_conn_ids)
        self.peer = peer
        self.sock = sock
        self.dropped = 0
        self.sent = 0
        self._pub = pub
        self._queue: deque[bytes] = deque(maxlen=queue_size)
        self._cond = threading.Condition()
        self._closed = False
        self._thread = threading.Thread(target=self._run, name=f'tcpros-out-{pub.topic}', daemon=True)

    def start(self) -> None:
        self._thread.start()

    def push(self, data: bytes) -> None:
        with self._cond:
            if len(self._queue) == self._queue.maxlen:
                self.dropped += 1
            self._queue.append(data)
            self._cond.notify()

    def _run(self) -> None:
        while True:
            with self._cond:
                gone = False
                while not self._queue and not self._closed and not gone:
                    # an idle topic (latched status, a bridge never fed) still notices its subscriber leaving
                    gone = not self._cond.wait(PEER_CHECK_PERIOD) and not self.alive()
                if self._closed or gone:
                    break
                # everything queued in one write: fewer syscalls under load, same bytes on the wire
                batch = b''.join(self._queue)
                count = len(self._queue)
                self._queue.clear()
            try:
                self.sock.sendall(batch)
            except OSError as exc:
                log.debug('subscriber %s left %s (%s)', self.peer, self._pub.topic, exc)
                break
            self.sent += count
        self._pub._remove(self)
        self._shut()

    def alive(self) -> bool:
        """False once the subscriber has closed its end (seen without waiting for the next write to fail)."""
        try:
            return self.sock.recv(1, socket.MSG_PEEK | socket.MSG_DONTWAIT) != b''
        except BlockingIOError:
            return True
        except OSError:
            return False

    def _shut(self) -> None:
        with contextlib.suppress(OSError):
            self.sock.shutdown(socket.SHUT_RDWR)
        self.sock.close()

    def close(self) -> None:
        with self._cond:
            self._closed = True
            self._cond.notify()
        with contextlib.suppress(OSError):  # unblocks a sendall() stuck on a subscriber that stopped reading
            self.sock.shutdown(socket.SHUT_RDWR)
        if self._thread.is_alive() and self._thread is not threading.current_thread():
            self._thread.join(2.0)


class Publication:
    """A topic we publish: the header we answer with, our subscribers' connections and the latched frame."""

    def __init__(
        self, topic: str, typename: str, md5sum: str, definition: str, caller_id: str, latched: bool, queue_size: int
    ) -> None:
        if queue_size < 1:
            raise Ros1Error(f'{topic}: queue_size must be >= 1, got {queue_size}')
        self.topic = topic
        self.typename = typename
        self.md5sum = md5sum
        self.definition = definition
        self.caller_id = caller_id
        self.latched = latched
        self.queue_size = queue_size
        self.published = 0
        self._lock = threading.Lock()
        self._conns: list[_OutConnection] = []
        self._latched: bytes | None = None
        self._closed = False
        self.on_peer: PeerEvent | None = None  # the node's PeerLog: one INFO line per peer joining or leaving

    @property
    def wanted(self) -> bool:
        """True when publishing does something (a subscriber is connected, or the topic is latched): skip work else."""
        return self.latched or bool(self._conns)

    @property
    def connections(self) -> list[_OutConnection]:
        """Live connections (closed ones are noticed and dropped here, not only when a write fails)."""
        with self._lock:
            conns = list(self._conns)
        dead = [c for c in conns if not c.alive()]
        for conn in dead:
            self._remove(conn)
            conn.close()
        return [c for c in conns if c not in dead]

    def publish(self, payload: bytes) -> None:
        """Send one serialised message to every connected subscriber (queued; never blocks)."""
        data = frame(payload)
        with self._lock:
            if self.latched:
                self._latched = data
            conns = self._conns
            self.published += 1
        for conn in conns:
            conn.push(data)

    def accept(self, sock: socket.socket, header: dict[str, str]) -> None:
        """A subscriber connected and sent ``header``: answer and start sending, or refuse with an error header."""
        peer = header.get('callerid', '?')
        error = self._check(header)
        if error:
            log.error('refused subscriber %s on %s: %s', peer, self.topic, error)
            _send_error(sock, error)
            return
        reply = {
            'callerid': self.caller_id,
            'md5sum': self.md5sum,
            'type': self.typename,
            'message_definition': self.definition,
            'latching': '1' if self.latched else '0',
            'topic': self.topic,
        }
        if header.get('tcp_nodelay', '0').strip() == '1':
            _nodelay(sock)
        sock.settimeout(None)
        sock.sendall(encode_header(reply))
        conn = _OutConnection(self, sock, peer, self.queue_size)
        with self._lock:
            if self._closed:
                conn._shut()
                return
            if self._latched is not None:
                conn.push(self._latched)
            self._conns = [*self._conns, conn]  # copy-on-write: publish() iterates without the lock
        conn.start()
        self._peer(conn, True)

    def _check(self, header: dict[str, str]) -> str | None:
        for required in ('topic', 'md5sum', 'callerid'):
            if required not in header:
                return f"missing required '{required}' field in the connection header"
        md5, typename = header['md5sum'], header.get('type', self.typename)
        if md5 != ANY and md5 != self.md5sum:
            return (
                f'client [{header["callerid"]}] wants topic [{self.topic}] to have datatype/md5sum '
                f'[{typename}/{md5}], but our version has [{self.typename}/{self.md5sum}]. Dropping connection.'
            )
        return None

    def _remove(self, conn: _OutConnection) -> None:
        with self._lock:
            self._conns = [c for c in self._conns if c is not conn]
            closing = self._closed
        if not closing:
            self._peer(conn, False)

    def _peer(self, conn: _OutConnection, joined: bool) -> None:
        if self.on_peer is not None:
            self.on_peer('subscriber', conn.peer, self.topic, conn.id, joined)

    def close(self) -> None:
        with self._lock:
            self._closed = True
            conns, self._conns = self._conns, []
        for conn in conns:
            conn.close()


def _send_error(sock: socket.socket, error: str) -> None:
    with contextlib.suppress(OSError):
        sock.sendall(encode_header({'error': error}))
    sock.close()


# ------------------------------------------------------------------------------------------------ subscribing
class _InConnection:
    """Our connection to one publisher: negotiate over XML-RPC, connect, read frames; retry until told to stop."""

    def __init__(self, sub: Subscription, uri: str) -> None:
        self.id = next(_conn_ids)
        self.uri = uri
        self.peer = uri
        self.connected = False
        self.refused: str | None = None
        self.received = 0
        self._sub = sub
        self._stop = threading.Event()
        self._sock: socket.socket | None = None
        self._thread = threading.Thread(target=self._run, name=f'tcpros-in-{sub.topic}', daemon=True)

    def start(self) -> None:
        self._thread.start()

    def _run(self) -> None:
        backoff = 0.1
        failures = 0
        while not self._stop.is_set():
            try:
                self._session()
            except _RefusedError as exc:
                self.refused = str(exc)
                log.error('%s', exc)
                return  # a type/md5 refusal will not fix itself; a new registration (publisherUpdate) retries
            except (OSError, HeaderError, Ros1Error) as exc:
                if self._stop.is_set():
                    return
                if self.connected:
                    backoff = 0.1  # it had worked: reconnect promptly
                    failures = 1  # its leaving is the peer log's line; the retries are detail
                failures += 1
                # the first failure of a publisher never reached is worth a line; the retries only at debug level
                log.log(
                    logging.INFO if failures == 1 else logging.DEBUG,
                    '%s: publisher %s unavailable (%s); retrying in %.1f s',
                    self._sub.topic,
                    self.uri,
                    exc,
                    backoff,
                )
            finally:
                if self.connected:
                    self.connected = False
                    self._sub._peer(self, False)
                sock, self._sock = self._sock, None
                if sock is not None:
                    sock.close()
            if self._stop.wait(backoff):
                return
            backoff = min(backoff * 2, 2.0)

    def _session(self) -> None:
        sub = self._sub
        proto = rpc.call(self.uri, 'requestTopic', sub.caller_id, sub.topic, [['TCPROS']], timeout=5.0)
        if not (isinstance(proto, list) and len(proto) == 3 and proto[0] == 'TCPROS'):
            raise Ros1Error(f'publisher {self.uri} offered no TCPROS for {sub.topic}: {proto!r}')
        _, host, port = proto
        sock = socket.create_connection((host, int(port)), timeout=5.0)
        self._sock = sock
        if self._stop.is_set():
            return
        request = {
            'callerid': sub.caller_id,
            'topic': sub.topic,
            'md5sum': sub.md5sum,
            'type': sub.typename,
            'message_definition': sub.definition,
            'tcp_nodelay': '1' if sub.tcp_nodelay else '0',
        }
        sock.sendall(encode_header(request))
        header = read_header(sock)
        self.peer = header.get('callerid', self.uri)
        if 'error' in header:
            error = f'publisher {self.peer} refused our subscription to {sub.topic}: {header["error"]}'
            if any(word in header['error'] for word in _MISMATCH_WORDS):
                raise _RefusedError(error)
            raise Ros1Error(error)  # e.g. 'node shutting down' or a race with unadvertise: worth retrying
        theirs = header.get('md5sum', '')
        if sub.md5sum != ANY and theirs not in (sub.md5sum, ANY):
            raise _RefusedError(
                f'refused publisher {self.peer} on {sub.topic}: it sends [{header.get("type")}/{theirs}], '
                f'we expect [{sub.typename}/{sub.md5sum}]'
            )
        if sub.tcp_nodelay:
            _nodelay(sock)
        sock.settimeout(None)
        self.connected = True
        sub._peer(self, True)
        sub._on_header(header)
        buf = bytearray()
        while not self._stop.is_set():
            chunk = sock.recv(_RECV)
            if not chunk:
                raise HeaderError(f'publisher {self.peer} closed the connection')
            buf += chunk
            frames, used = split_frames(buf)
            if used:
                del buf[:used]
                self.received += len(frames)
                sub._deliver(frames)
            if len(buf) >= 4 and int.from_bytes(buf[:4], 'little') > MAX_FRAME:
                raise HeaderError(f'publisher {self.peer} sent a {int.from_bytes(buf[:4], "little")}-byte frame')

    def stop(self) -> None:
        self._stop.set()
        sock = self._sock
        if sock is not None:
            with contextlib.suppress(OSError):
                sock.shutdown(socket.SHUT_RDWR)

    def join(self, timeout: float) -> None:
        if self._thread.is_alive() and self._thread is not threading.current_thread():
            self._thread.join(timeout)


class _RefusedError(Ros1Error):
    """The peer's type or md5sum does not match ours (or it said so)."""


class Subscription:
    """A topic we subscribe to: one connection per publisher URI the master tells us about."""

    def __init__(
        self,
        topic: str,
        typename: str,
        md5sum: str,
        definition: str,
        caller_id: str,
        callback: Callable[[bytes], None],
        queue_size: int | None,
        tcp_nodelay: bool = True,
        own_uri: str = '',
    ) -> None:
        if queue_size is not None and queue_size < 1:
            raise Ros1Error(f'{topic}: queue_size must be >= 1, got {queue_size}')
        self.topic = topic
        self.typename = typename
        self.md5sum = md5sum
        self.definition = definition
        self.caller_id = caller_id
        self.queue_size = queue_size
        self.tcp_nodelay = tcp_nodelay
        self.dropped = 0
        self.errors = 0
        self.last_header: dict[str, str] = {}
        self._error_logged = 0.0
        self._callback = callback
        self.own_uri = own_uri
        self._lock = threading.Lock()
        self._conns: dict[str, _InConnection] = {}
        self._closed = False
        self.on_peer: PeerEvent | None = None  # as Publication.on_peer

    def _peer(self, conn: _InConnection, joined: bool) -> None:
        if self.on_peer is not None and not (self._closed and not joined):
            self.on_peer('publisher', conn.peer, self.topic, conn.id, joined)

    @property
    def connections(self) -> list[_InConnection]:
        with self._lock:
            return list(self._conns.values())

    def update_publishers(self, uris: Iterable[str]) -> None:
        """The master's current publisher list: connect to new ones, drop those gone (publisherUpdate)."""
        wanted = {u for u in uris if u and u != self.own_uri}
        with self._lock:
            if self._closed:
                return
            gone = [c for u, c in self._conns.items() if u not in wanted]
            # a refused connection is retried when the master lists the publisher again (it may have changed)
            fresh = [u for u in wanted if u not in self._conns or self._conns[u].refused]
            for conn in gone:
                del self._conns[conn.uri]
            started = []
            for uri in fresh:
                conn = self._conns[uri] = _InConnection(self, uri)
                started.append(conn)
        for conn in gone:
            conn.stop()
        for conn in started:
            conn.start()

    def _on_header(self, header: dict[str, str]) -> None:
        self.last_header = header

    def _deliver(self, frames: list[bytes]) -> None:
        excess = len(frames) - self.queue_size if self.queue_size is not None else 0
        if excess > 0:
            self.dropped += excess
            frames = frames[excess:]
        for payload in frames:
            try:
                self._callback(payload)
            except Exception as exc:  # a bad message or a failing callback must not kill the connection
                self.errors += 1
                now = time.monotonic()
                if self.errors == 1:
                    log.exception('%s: callback failed on a %d-byte message', self.topic, len(payload))
                    self._error_logged = now
                elif now - self._error_logged >= ERROR_LOG_PERIOD:  # one line per period, not one per message
                    log.error('%s: %d callback failures so far, latest: %s', self.topic, self.errors, exc)
                    self._error_logged = now

    def close(self) -> None:
        with self._lock:
            self._closed = True
            conns = list(self._conns.values())
            self._conns.clear()
        for conn in conns:
            conn.stop()
        deadline = time.monotonic() + 2.0
        for conn in conns:
            conn.join(max(0.0, deadline - time.monotonic()))


# ------------------------------------------------------------------------------------------------ server
class TcprosServer:
    """Our node's TCPROS listening socket: reads each subscriber's header and hands it to the Publication."""

    def __init__(self, host: str, lookup: Callable[[str], Publication | None], caller_id: str) -> None:
        self._lookup = lookup
        self._caller_id = caller_id
        self._sock = socket.create_server((host, 0))
        self.host = host
        self.port = self._sock.getsockname()[1]
        self._closed = False
        self._thread = threading.Thread(target=self._accept, name='tcpros-server', daemon=True)

    def start(self) -> None:
        self._thread.start()

    def _accept(self) -> None:
        while not self._closed:
            try:
                sock, addr = self._sock.accept()
            except OSError:
                return
            threading.Thread(target=self._handshake, args=(sock, addr), name='tcpros-handshake', daemon=True).start()

    def _handshake(self, sock: socket.socket, addr: tuple) -> None:
        try:
            sock.settimeout(10.0)  # a peer that connects and says nothing must not hold a thread forever
            header = read_header(sock)
        except (OSError, HeaderError) as exc:
            log.warning('inbound TCPROS connection from %s failed: %s', addr, exc)
            sock.close()
            return
        if 'service' in header:
            log.error('refused service call from %s: this node offers no services', header.get('callerid', addr))
            _send_error(sock, f'{self._caller_id} offers no services')
            return
        topic = header.get('topic')
        pub = self._lookup(topic) if topic else None
        if pub is None:
            error = f'[{self._caller_id}] is not a publisher of [{topic}]'
            log.error('refused subscriber %s: %s', header.get('callerid', addr), error)
            _send_error(sock, error)
            return
        try:
            pub.accept(sock, header)
        except OSError as exc:
            log.warning('subscriber %s on %s left during the handshake: %s', header.get('callerid'), topic, exc)
            sock.close()

    def close(self) -> None:
        self._closed = True
        with contextlib.suppress(OSError):
            self._sock.shutdown(socket.SHUT_RDWR)
        self._sock.close()
        if self._thread.is_alive():
            self._thread.join(2.0)
