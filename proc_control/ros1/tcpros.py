"""TCPROS: the topic connections between nodes (wiki.ros.org/ROS/TCPROS).

Queues and drop policy as rospy's: each outgoing connection has its own queue of ``queue_size`` frames drained by its
own thread, and when it is full the OLDEST frame is dropped, so a slow subscriber never blocks the publisher or the
other subscribers. On the receiving side, frames read from the socket in one go beyond ``queue_size`` are dropped
oldest first before the callback runs, like rospy's receive loop; ``queue_size=None`` keeps them all (rospy's
default for subscribers). An incoming connection above its topic's budget, or any while the process's control loop
is late, may keep the interpreter busy (framing, decoding, the callbacks) at most 10 % of the time: past that its
reader pauses and TCP holds the sender back, so a flood on one topic cannot starve the control step of the GIL, and
a legitimate fast stream is not slowed (see proc_control.ros1.duty).
A subscription may take one publisher only (``sole_release``, the sensors': issue 19, a second publisher's flood of
plausible values pinned the estimate): see Subscription.
"""

from __future__ import annotations

import contextlib
import functools
import itertools
import logging
import socket
import threading
import time
import urllib.parse
from collections import deque
from collections.abc import Callable, Iterable, Mapping
from typing import Any

from proc_control.ros1 import rpc
from proc_control.ros1.duty import ReadBudget, ReadGuard, ReadMeter
from proc_control.ros1.errors import HeaderError, Ros1Error
from proc_control.ros1.header import encode_header, frame, read_header, split_frames
from proc_control.ros1.peers import PeerEvent
from proc_control.ros1.workers import BoundedWorkers

log = logging.getLogger(__name__)

ANY = '*'  # rospy's TOPIC_ANYTYPE: rostopic echo and rosbag record subscribe with md5sum '*'
_RECV = 1 << 18
MAX_FRAME = 1 << 28  # bytes; a longer length prefix is garbage: drop the connection instead of buffering forever
PEER_CHECK_PERIOD = 0.5  # s: an idle outgoing connection checks this often whether its subscriber hung up
ERROR_LOG_PERIOD = 10.0  # s between repeated reports of failing callbacks on one topic
# Bounds against a hostile or broken graph (issue 19: 2 000 bogus publisher URIs started 2 000 threads retrying
# forever; 800 idle TCP connections held 800 threads). Each limit costs nothing in a sane graph.
MAX_PUBLISHERS = 32  # publisher connections per subscribed topic; further URIs are ignored and counted
CONNECT_ATTEMPTS = 6  # consecutive failures (backoff 0.1 s doubling to 2 s) before a publisher is given up
CONNECT_SLOTS = 4  # connection attempts running at once per subscription; the others wait their turn
MAX_SUBSCRIBERS = 64  # subscriber connections per published topic; more are refused with an error header
MAX_HANDSHAKES = 16  # inbound connections read at once (a thread each) until their header is in
WAITING_HANDSHAKES = 128  # accepted connections waiting for one of them (no thread); beyond, closed at once
HANDSHAKE_TIMEOUT = 3.0  # s for a connecting peer to send its header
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
        self.refused = 0  # subscribers refused because MAX_SUBSCRIBERS were connected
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
        with self._lock:
            full = len(self._conns) >= MAX_SUBSCRIBERS
            self.refused += full
        if full:
            log.log(
                logging.WARNING if self.refused == 1 else logging.DEBUG,
                'refused subscriber %s on %s: %d subscribers already (the limit)', peer, self.topic, MAX_SUBSCRIBERS,
            )  # fmt: skip
            _send_error(sock, f'{self.topic} has {MAX_SUBSCRIBERS} subscribers already')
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
    """Our connection to one publisher: negotiate over XML-RPC, connect, read frames.

    Failed attempts are retried with a doubling backoff, at most CONNECT_ATTEMPTS in a row (a session that worked
    resets the count); then, or at once when the publisher's XML-RPC port refuses the connection (as rospy does:
    the node is gone), the publisher is given up until the master lists it again.
    """

    def __init__(self, sub: Subscription, uri: str) -> None:
        self.id = next(_conn_ids)
        self.uri = uri
        self.peer = uri
        self.connected = False
        self.refused: str | None = None
        self.gave_up = False
        self.attempts = 0
        self.received = 0
        self.throttled = 0  # pauses taken to keep within the duty of proc_control.ros1.duty
        self._sub = sub
        self.upgrade: Callable[[bytes], bytes] | None = None  # an older definition's bytes -> current bytes
        self._stop = threading.Event()
        self._sock: socket.socket | None = None
        self._thread = threading.Thread(target=self._run, name=f'tcpros-in-{sub.topic}', daemon=True)

    def start(self) -> None:
        self._thread.start()

    def _run(self) -> None:
        backoff = 0.1
        failures = 0
        left = False  # it was connected and left: the peer log said so, the rest is detail
        while not self._stop.is_set():
            self.attempts += 1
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
                    left = True
                failures += 1
                gone = isinstance(exc.__cause__, ConnectionRefusedError) and not self.connected
                if gone or failures >= CONNECT_ATTEMPTS:
                    why = 'its node refuses connections' if gone else f'{failures} failed attempts'
                    log.log(
                        logging.DEBUG if left else logging.INFO,
                        '%s: giving up on publisher %s (%s: %s)',
                        self._sub.topic,
                        self.uri,
                        why,
                        exc,
                    )
                    self.gave_up = True
                    self._sub._forget(self)
                    return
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
        with sub._connect_slots:  # a bounded number of negotiations at once, however many URIs the master lists
            if self._stop.is_set():
                return
            sock, header = self._negotiate()
        self._read(sock, header)

    def _negotiate(self) -> tuple[socket.socket, dict[str, str]]:
        sub = self._sub
        proto = rpc.call(self.uri, 'requestTopic', sub.caller_id, sub.topic, [['TCPROS']], timeout=5.0)
        if not (isinstance(proto, list) and len(proto) == 3 and proto[0] == 'TCPROS'):
            raise Ros1Error(f'publisher {self.uri} offered no TCPROS for {sub.topic}: {proto!r}')
        _, host, port = proto
        if not isinstance(host, str) or not isinstance(port, int):
            raise Ros1Error(f'publisher {self.uri} offered a bad TCPROS address for {sub.topic}: {proto!r}')
        sock = socket.create_connection((host, port), timeout=5.0)
        self._sock = sock
        request = {
            'callerid': sub.caller_id,
            'topic': sub.topic,
            # with older definitions accepted, ask for any md5sum (as rostopic does) and check the answer below
            'md5sum': ANY if sub.alternates else sub.md5sum,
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
        older = theirs in sub.alternates and header.get('type', sub.typename) == sub.typename
        if sub.md5sum != ANY and theirs not in (sub.md5sum, ANY) and not older:
            accepted = ' or '.join([sub.md5sum, *sub.alternates])
            raise _RefusedError(
                f'refused publisher {self.peer} on {sub.topic}: it sends [{header.get("type")}/{theirs}], '
                f'we expect [{sub.typename}/{accepted}]'
            )
        self.upgrade = sub.alternates[theirs] if older else None
        if older:
            # str(upgrade) says what the older definition lacks and the values it gets
            log.info('%s: publisher %s sends an older %s (md5 %s): %s', sub.topic, self.peer, sub.typename, theirs,
                     self.upgrade)  # fmt: skip
        return sock, header

    def _read(self, sock: socket.socket, header: dict[str, str]) -> None:
        sub = self._sub
        if sub.tcp_nodelay:
            _nodelay(sock)
        sock.settimeout(None)
        self.connected = True
        sub._peer(self, True)
        sub._on_header(header)
        buf = bytearray()
        meter = ReadMeter(sub.budget, sub.guard)
        clock = time.monotonic
        done = clock()
        while not self._stop.is_set():
            chunk = sock.recv(_RECV)
            if not chunk:
                raise HeaderError(f'publisher {self.peer} closed the connection')
            start = clock()
            buf += chunk
            frames, used = split_frames(buf)
            if used:
                del buf[:used]
                self.received += len(frames)
                sub._deliver(frames, self)
            if len(buf) >= 4 and int.from_bytes(buf[:4], 'little') > MAX_FRAME:
                raise HeaderError(f'publisher {self.peer} sent a {int.from_bytes(buf[:4], "little")}-byte frame')
            end = clock()
            pause = meter.pause(len(frames), used, start, end, start - done)
            if pause > 0.001:
                self.throttled += 1
                self._stop.wait(pause)
                done = clock()
            else:
                done = end

    def stop(self) -> None:
        self._stop.set()
        sock = self._sock
        if sock is not None:
            with contextlib.suppress(OSError):
                sock.shutdown(socket.SHUT_RDWR)

    def join(self, timeout: float) -> None:
        if self._thread.is_alive() and self._thread is not threading.current_thread():
            self._thread.join(timeout)


def is_publisher_uri(value: Any) -> bool:
    """An XML-RPC URI a publisher can have (scheme and host, as rospy's is_publishers_list checks)."""
    if not isinstance(value, str):
        return False
    try:
        parsed = urllib.parse.urlparse(value)
        return parsed.scheme in ('http', 'https') and bool(parsed.hostname)
    except ValueError:  # e.g. an unclosed IPv6 bracket
        return False


class _RefusedError(Ros1Error):
    """The peer's type or md5sum does not match ours (or it said so)."""


def _upgraded(upgrade: Callable[[bytes], bytes], callback: Callable[[bytes], None]) -> Callable[[bytes], None]:
    def call(payload: bytes) -> None:
        callback(upgrade(payload))

    return call


class Subscription:
    """A topic we subscribe to: one connection per publisher URI the master tells us about.

    ``budget`` and ``guard`` (proc_control.ros1.duty): when each connection's reader is held to a share of the
    interpreter; neither (the default): never.
    """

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
        sole_release: float | None = None,
        alternates: Mapping[str, Callable[[bytes], bytes]] | None = None,
        budget: ReadBudget | None = None,
        guard: ReadGuard | None = None,
    ) -> None:
        if queue_size is not None and queue_size < 1:
            raise Ros1Error(f'{topic}: queue_size must be >= 1, got {queue_size}')
        self.topic = topic
        self.typename = typename
        self.md5sum = md5sum
        # older md5sums of the type accepted from a publisher -> their bytes to the current definition's bytes
        self.alternates: Mapping[str, Callable[[bytes], bytes]] = dict(alternates or {})
        self.definition = definition
        self.caller_id = caller_id
        self.queue_size = queue_size
        # when a connection's reader is held to a share of the interpreter (proc_control.ros1.duty): above its
        # budget, or while the guard's control loop is late; neither: never
        self.budget = budget
        self.guard = guard
        self.tcp_nodelay = tcp_nodelay
        self.dropped = 0
        self.errors = 0
        self.last_header: dict[str, str] = {}
        self._error_logged = 0.0
        self._callback = callback
        self.own_uri = own_uri
        self.ignored = 0  # publisher URIs not connected to: MAX_PUBLISHERS reached, or not an http URI
        self._lock = threading.Lock()
        self._connect_slots = threading.BoundedSemaphore(CONNECT_SLOTS)
        self._conns: dict[str, _InConnection] = {}
        self._closed = False
        self.on_peer: PeerEvent | None = None  # as Publication.on_peer
        # sole publisher: frames of any publisher but the owner are dropped undecoded, counted and reported
        self.sole_release = sole_release
        self.owner: str | None = None  # caller id of the publisher whose frames are taken
        self._owner_gone: float | None = None  # monotonic time the owner's last connection ended
        self.foreign = 0  # frames refused from other publishers
        # on_foreign(publisher, owner, frames): called for each refused batch (the bridge reports it to the node)
        self.on_foreign: Callable[[str, str, int], None] | None = None

    def _peer(self, conn: _InConnection, joined: bool) -> None:
        if not joined and conn.peer == self.owner:
            with self._lock:
                if not any(c.connected and c.peer == self.owner for c in self._conns.values() if c is not conn):
                    self._owner_gone = time.monotonic()
        if self.on_peer is not None and not (self._closed and not joined):
            self.on_peer('publisher', conn.peer, self.topic, conn.id, joined)

    def _admit(self, conn: _InConnection) -> bool:
        """Sole-publisher policy: the first publisher to deliver owns the topic (by caller id, so the driver
        restarted under its name, which the master lets only one node have, gets it back at once). Another one's
        frames are refused while the owner is connected and for ``sole_release`` s after its last connection ended
        (a restarting driver is not pre-empted by whoever waits); then the first to deliver owns it."""
        peer = conn.peer
        if self.sole_release is None or peer == self.owner:
            if self._owner_gone is not None and peer == self.owner:
                self._owner_gone = None
            return True
        with self._lock:
            owner = self.owner
            if owner is not None:
                if any(c.connected and c.peer == owner for c in self._conns.values()):
                    return False
                now = time.monotonic()
                if self._owner_gone is None:  # its end not seen yet (a race with _peer): the release starts now
                    self._owner_gone = now
                if now - self._owner_gone < self.sole_release:
                    return False
            self.owner, self._owner_gone = peer, None
        if owner is not None:
            log.warning('%s: taken from %s now (%s gone for %g s)', self.topic, peer, owner, self.sole_release)
        return True

    @property
    def connections(self) -> list[_InConnection]:
        with self._lock:
            return list(self._conns.values())

    def update_publishers(self, uris: Iterable[Any]) -> None:
        """The master's publisher list (registerSubscriber, publisherUpdate): connect to the new ones.

        As rospy does, a publisher missing from the list is not dropped (its connection ends when the publisher
        closes it or stops answering), so an empty or forged list cannot cut us from the real publishers. At
        most MAX_PUBLISHERS connections per topic; the URIs beyond are ignored, counted and logged.
        """
        wanted = [u for u in dict.fromkeys(u for u in uris if is_publisher_uri(u)) if u != self.own_uri]
        started = []
        with self._lock:
            if self._closed:
                return
            ignored = 0
            for uri in wanted:
                old = self._conns.get(uri)
                # a refused or given-up connection is retried when the master lists the publisher again
                if old is not None and not old.refused:
                    continue
                if old is None and len(self._conns) >= MAX_PUBLISHERS:
                    ignored += 1
                    continue
                conn = self._conns[uri] = _InConnection(self, uri)
                started.append(conn)
            self.ignored += ignored
        if ignored:
            log.warning(
                '%s: %d publisher URIs ignored: %d connections already (the limit)', self.topic, ignored, MAX_PUBLISHERS
            )
        for conn in started:
            conn.start()

    def _forget(self, conn: _InConnection) -> None:
        """A connection gave up: free its place (a later update for the same URI starts a new one)."""
        with self._lock:
            if self._conns.get(conn.uri) is conn:
                del self._conns[conn.uri]

    def _on_header(self, header: dict[str, str]) -> None:
        self.last_header = header

    def _deliver(self, frames: list[bytes], conn: _InConnection | None = None) -> None:
        if conn is not None and not self._admit(conn):
            self.foreign += len(frames)
            if self.on_foreign is not None:
                self.on_foreign(conn.peer, self.owner or '?', len(frames))
            return
        excess = len(frames) - self.queue_size if self.queue_size is not None else 0
        if excess > 0:
            self.dropped += excess
            frames = frames[excess:]
        upgrade = conn.upgrade if conn is not None else None  # a publisher of an older definition of the type
        callback = self._callback
        if upgrade is not None:
            callback = _upgraded(upgrade, callback)
        for payload in frames:
            try:
                callback(payload)
            except Exception as exc:  # a bad message or a failing callback must not kill the connection
                self._failed(payload, exc)

    def _failed(self, payload: bytes, exc: Exception) -> None:
        self.errors += 1
        now = time.monotonic()
        if self.errors == 1:
            log.exception('%s: callback failed on a %d-byte message', self.topic, len(payload), exc_info=exc)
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
        # a burst of subscribers (rosbag record -a connects to every topic at once) waits its turn; a flood of
        # connections that say nothing holds at most MAX_HANDSHAKES threads, each for HANDSHAKE_TIMEOUT s
        self._workers = BoundedWorkers(MAX_HANDSHAKES, WAITING_HANDSHAKES, 'tcpros-handshake', 'TCPROS connection')
        self.failed_handshakes = 0
        self._thread = threading.Thread(target=self._accept, name='tcpros-server', daemon=True)

    def start(self) -> None:
        self._thread.start()

    def _accept(self) -> None:
        while not self._closed:
            try:
                sock, addr = self._sock.accept()
            except OSError:
                return
            deadline = time.monotonic() + HANDSHAKE_TIMEOUT  # waiting in the line included
            self._workers.submit(functools.partial(self._handshake, sock, addr, deadline), sock.close, addr)

    @property
    def busy_refused(self) -> int:
        """Connections closed at once: MAX_HANDSHAKES in progress and WAITING_HANDSHAKES waiting."""
        return self._workers.refused

    def _handshake(self, sock: socket.socket, addr: tuple, deadline: float) -> None:
        try:
            # a peer that connects and says nothing must not hold a thread: HANDSHAKE_TIMEOUT s from its connect
            remaining = deadline - time.monotonic()
            if remaining <= 0.0:
                raise TimeoutError(f'no header within {HANDSHAKE_TIMEOUT} s (waited for a free handshake)')
            sock.settimeout(remaining)
            header = read_header(sock)
        except (OSError, HeaderError) as exc:
            self.failed_handshakes += 1
            # one line for the first, then at debug: hundreds of them must not flood the log (nor the GIL)
            log.log(
                logging.WARNING if self.failed_handshakes == 1 else logging.DEBUG,
                'inbound TCPROS connection from %s failed: %s', addr, exc,
            )  # fmt: skip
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
        self._workers.close()
        with contextlib.suppress(OSError):
            self._sock.shutdown(socket.SHUT_RDWR)
        self._sock.close()
        if self._thread.is_alive():
            self._thread.join(2.0)
