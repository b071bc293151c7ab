"""A ROS 1 node in pure Python: master registration, the slave API, TCPROS publishers and subscribers.

The node keeps itself registered: a watchdog polls the master (``getPid``) every ``master_poll`` seconds; when the
master is unreachable it says so in the log (error at once, a reminder every 10 s; never a silent hang) and when the
master comes back, or is a new master (pid changed, e.g. rosmaster restarted), every publisher and subscriber is
registered again and subscribers reconnect to the publishers the master now lists. ``close()`` unregisters everything.
"""

from __future__ import annotations

import atexit
import logging
import os
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from typing import Any

from proc_control.messages import LEGACY_TYPENAMES, LegacyTypes, MessageTypes, default_types, ros1_name
from proc_control.ros1.duty import ReadBudget, ReadGuard
from proc_control.ros1.errors import LocalAddressError, MasterUnreachableError, Ros1Error
from proc_control.ros1.master import MasterClient
from proc_control.ros1.names import NodeIdentity, node_identity
from proc_control.ros1.peers import PeerLog
from proc_control.ros1.slave import SlaveServer
from proc_control.ros1.tcpros import Publication, Subscription, TcprosServer

log = logging.getLogger(__name__)

REMINDER_PERIOD = 10.0  # s between "still cannot reach the master" messages


class Publisher:
    """What ``Ros1Node.advertise`` returns: ``publish(msg)`` serialises only when someone will receive it."""

    def __init__(self, publication: Publication, types: MessageTypes) -> None:
        self.publication = publication
        self.topic = publication.topic
        self.typename = publication.typename
        self._types = types

    def publish(self, msg: Any) -> None:
        if self.publication.wanted:
            self.publication.publish(self._types.serialize(msg, self.typename))

    def publish_raw(self, payload: bytes) -> None:
        """Already serialised ROS 1 bytes of this topic's type."""
        self.publication.publish(payload)

    @property
    def subscriber_count(self) -> int:
        return len(self.publication.connections)


class Ros1Node:
    """One node in a ROS 1 graph. Thread-safe; callbacks run in the connection threads (keep them short).

    ``name`` is the default node name (``__name:=`` in ``argv`` overrides it); ``argv`` may carry ROS remappings;
    ``env`` defaults to ``os.environ`` (ROS_MASTER_URI, ROS_IP / ROS_HOSTNAME, ROS_NAMESPACE); ``master_uri`` wins
    over both. ``on_shutdown(reason)`` is called when the master (or anyone) calls our slave ``shutdown``; without
    it the node closes itself. ``on_param(key, value)`` receives ``paramUpdate`` calls. ``guard``: a ReadGuard the
    process's control loop keeps informed (proc_control.ros1.duty); while the loop is late every incoming connection
    is held to a share of the interpreter.
    """

    def __init__(
        self,
        name: str = 'proc_control',
        types: MessageTypes | None = None,
        *,
        argv: Sequence[str] = (),
        env: Mapping[str, str] | None = None,
        master_uri: str | None = None,
        master_poll: float = 1.0,
        timeout: float = 5.0,
        on_shutdown: Callable[[str], None] | None = None,
        on_param: Callable[[str, Any], None] | None = None,
        guard: ReadGuard | None = None,
    ) -> None:
        self.identity: NodeIdentity = node_identity(name, argv, env, master_uri)
        self.guard = guard  # shared by every subscription's readers: held while the process's control loop is late
        self.name = self.identity.name
        self.types = types or default_types()
        self.master = MasterClient(self.identity.master_uri, self.name, timeout)
        self.master_poll = master_poll
        self._on_shutdown = on_shutdown
        self._on_param = on_param
        self._lock = threading.RLock()
        self._pubs: dict[str, Publication] = {}
        self._subs: dict[str, Subscription] = {}
        self._slave: SlaveServer | None = None
        self._tcpros: TcprosServer | None = None
        self._watchdog: threading.Thread | None = None
        self._stop = threading.Event()
        self._registered = threading.Event()
        self._master_pid: int | None = None
        self._reminded = 0.0
        self._closed = False
        self.peers = PeerLog()  # the nodes connected to our topics, one log line per arrival and departure
        self._legacy_types: LegacyTypes | None = None  # built on the first subscription to a type that has one

    # -- lifecycle ----------------------------------------------------------------------------------------
    @property
    def uri(self) -> str:
        if self._slave is None:
            raise Ros1Error('node not started')
        return self._slave.uri

    @property
    def tcpros_address(self) -> tuple[str, int]:
        if self._tcpros is None:
            raise Ros1Error('node not started')
        return self._tcpros.host, self._tcpros.port

    @property
    def registered(self) -> bool:
        """True while the master knows all our topics (as far as the last poll could tell)."""
        return self._registered.is_set()

    def start(self, wait_master: float = 0.0) -> bool:
        """Serve the slave API and TCPROS, register with the master; True when registered.

        When the master is unreachable this logs an error and keeps retrying in the background; ``wait_master`` > 0
        blocks up to that many seconds for it and raises MasterUnreachableError (naming the URI) when it never answers.
        """
        with self._lock:
            if self._slave is not None:
                raise Ros1Error(f'node {self.name} already started')
            tcpros, slave = self._bind_servers()
            for sub in self._subs.values():
                sub.own_uri = slave.uri  # never connect to ourselves when we also publish the topic
            tcpros.start()
            slave.start()
        log.info('node %s at %s (TCPROS %s:%d), master %s', self.name, self.uri, *self.tcpros_address, self.master.uri)
        atexit.register(self.close)  # orderly unregistration when the interpreter exits without close()
        self._poll_master(first=True)
        self._watchdog = threading.Thread(target=self._watch, name='ros1-master-watchdog', daemon=True)
        self._watchdog.start()
        if wait_master > 0 and not self._registered.wait(wait_master):
            raise MasterUnreachableError(
                f'no ROS master answered at {self.master.uri} within {wait_master:g} s (check ROS_MASTER_URI)'
            )
        return self.registered

    def _bind_servers(self) -> tuple[TcprosServer, SlaveServer]:
        """Listen for TCPROS and the slave API on our host before the master hears of us (nothing to undo there)."""
        host = self.identity.host
        try:
            self._tcpros = tcpros = TcprosServer(host, self.publication, self.name)
            self._slave = slave = SlaveServer(self, host)
            return tcpros, slave
        except OSError as exc:
            if self._tcpros is not None:
                self._tcpros.close()
                self._tcpros = None
            reason = os.strerror(exc.errno) if exc.errno else str(exc)
            raise LocalAddressError(
                f'cannot listen on {host!r} ({reason}): {host!r} comes from {self.identity.host_source}, '
                'which must name an address of this machine (set ROS_IP or ROS_HOSTNAME, or __ip:=)'
            ) from None

    def close(self) -> None:
        """Unregister every topic (if the master is there), then stop all connections and servers."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            pubs, subs = list(self._pubs.values()), list(self._subs.values())
        atexit.unregister(self.close)
        self._stop.set()
        if self._watchdog is not None and self._watchdog is not threading.current_thread():
            self._watchdog.join(self.master.timeout + 1.0)
        if self._slave is not None and self._registered.is_set():
            quick = MasterClient(self.master.uri, self.name, timeout=2.0)
            try:
                for pub in pubs:
                    quick.unregister_publisher(pub.topic, self.uri)
                for sub in subs:
                    quick.unregister_subscriber(sub.topic, self.uri)
                log.info('node %s unregistered %d publications, %d subscriptions', self.name, len(pubs), len(subs))
            except Ros1Error as exc:
                log.warning('node %s could not unregister from %s: %s', self.name, self.master.uri, exc)
        self._registered.clear()
        for sub in subs:
            sub.close()
        for pub in pubs:
            pub.close()
        if self._tcpros is not None:
            self._tcpros.close()
        if self._slave is not None:
            self._slave.close()

    def __enter__(self) -> Ros1Node:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- topics -------------------------------------------------------------------------------------------
    def advertise(self, topic: str, typename: str, latched: bool = False, queue_size: int = 100) -> Publisher:
        """Publish ``topic`` (resolved and remapped) as ``typename``; registered with the master now or on reconnect."""
        name = self.identity.resolve(topic)
        typename = ros1_name(typename)
        md5, definition = self.types.md5sum(typename), self.types.definition(typename)
        with self._lock:
            if name in self._pubs:
                raise Ros1Error(f'{self.name} already publishes {name}')
            pub = self._pubs[name] = Publication(name, typename, md5, definition, self.name, latched, queue_size)
            pub.on_peer = self.peers
        self._register_one(lambda: self.master.register_publisher(name, typename, self.uri))
        return Publisher(pub, self.types)

    def subscribe(
        self,
        topic: str,
        typename: str,
        callback: Callable[[Any], None],
        queue_size: int | None = None,
        raw: bool = False,
        tcp_nodelay: bool = True,
        sole_release: float | None = None,
        budget: ReadBudget | None = None,
    ) -> Subscription:
        """Subscribe to ``topic``; ``callback(msg)`` (``callback(bytes)`` with ``raw``) runs in a connection thread.

        ``queue_size`` as rospy's: None (the default) keeps every message; N drops the oldest beyond N per read.
        ``sole_release``: take one publisher only (see tcpros.Subscription._admit); None takes every publisher.
        ``budget``: the traffic one connection may bring before its reader is held to a share of the interpreter
        (proc_control.ros1.duty.ReadBudget); None: held only while the node's guard says the control loop is late.
        """
        name = self.identity.resolve(topic)
        typename = ros1_name(typename)
        md5, definition = self.types.md5sum(typename), self.types.definition(typename)
        types = self.types
        # older definitions of the type (the seed's 2021 AddPose) are accepted too, upgraded on arrival
        alternates = self._legacy().upgraders(typename) if typename in LEGACY_TYPENAMES else {}

        _, decode = types.decoder(typename)

        def deliver(payload: bytes) -> None:
            try:
                msg = decode(payload)  # frames are bytes: the decoder itself, without deserialize's wrapping
            except Exception:
                msg = types.deserialize(payload, typename)  # raises the MessageError that names type and size
            callback(msg)

        with self._lock:
            if name in self._subs:
                raise Ros1Error(f'{self.name} already subscribes to {name}')
            sub = Subscription(
                name,
                typename,
                md5,
                definition,
                self.name,
                callback if raw else deliver,
                queue_size,
                tcp_nodelay,
                own_uri=self._slave.uri if self._slave else '',
                sole_release=sole_release,
                alternates=alternates,
                budget=budget,
                guard=self.guard,
            )
            sub.on_peer = self.peers
            self._subs[name] = sub
        self._register_one(lambda: sub.update_publishers(self.master.register_subscriber(name, typename, self.uri)))
        return sub

    def _legacy(self) -> LegacyTypes:
        with self._lock:
            if self._legacy_types is None:
                self._legacy_types = LegacyTypes(self.types)
            return self._legacy_types

    def publications(self) -> list[Publication]:
        with self._lock:
            return list(self._pubs.values())

    def subscriptions(self) -> list[Subscription]:
        with self._lock:
            return list(self._subs.values())

    def publication(self, topic: str) -> Publication | None:
        return self._pubs.get(topic)

    def bus_info(self) -> list[list[Any]]:
        """getBusInfo rows: [connectionId, destinationId, direction, transport, topic, connected, info]."""
        rows: list[list[Any]] = []
        for pub in self.publications():
            rows += [[c.id, c.peer, 'o', 'TCPROS', pub.topic, True, f'dropped {c.dropped}'] for c in pub.connections]
        for sub in self.subscriptions():
            rows += [[c.id, c.uri, 'i', 'TCPROS', sub.topic, c.connected, c.peer] for c in sub.connections]
        return rows

    def bus_stats(self) -> list[Any]:
        pubs = [[p.topic, 0, [[c.id, 0, c.sent, True] for c in p.connections]] for p in self.publications()]
        subs = [
            [s.topic, [[c.id, 0, c.received, s.dropped, c.connected] for c in s.connections]]
            for s in self.subscriptions()
        ]
        return [pubs, subs, []]

    # -- master bookkeeping -------------------------------------------------------------------------------
    def _register_one(self, register: Callable[[], Any]) -> None:
        if self._slave is None or not self._registered.is_set():
            return  # start() or the watchdog registers everything
        try:
            register()
        except Ros1Error as exc:
            log.error(
                'registration with the ROS master %s failed (%s); retrying every %.1f s',
                self.master.uri,
                exc,
                self.master_poll,
            )
            self._registered.clear()
            self._master_pid = None

    def _register_all(self) -> None:
        for pub in self.publications():
            self.master.register_publisher(pub.topic, pub.typename, self.uri)
        for sub in self.subscriptions():
            sub.update_publishers(self.master.register_subscriber(sub.topic, sub.typename, self.uri))

    def _watch(self) -> None:
        while not self._stop.wait(self.master_poll):
            self._poll_master()

    def _poll_master(self, first: bool = False) -> None:
        try:
            pid = self.master.get_pid()
        except Ros1Error as exc:
            now = time.monotonic()
            if self._master_pid is not None or first:
                log.error(
                    'ROS master %s unreachable (%s); retrying every %.1f s (is rosmaster running? ROS_MASTER_URI?)',
                    self.master.uri,
                    exc,
                    self.master_poll,
                )
                self._reminded = now
            elif now - self._reminded >= REMINDER_PERIOD:
                log.error('still no ROS master at %s (%s); %s keeps retrying', self.master.uri, exc, self.name)
                self._reminded = now
            self._master_pid = None
            self._registered.clear()
            return
        if pid == self._master_pid and self._registered.is_set():
            return
        previous = self._master_pid
        try:
            with self._lock:  # held until set(): a topic added meanwhile is either in this round or registers itself
                if self._closed:
                    return
                self._register_all()
                self._master_pid = pid
                self._registered.set()
        except Ros1Error as exc:
            log.error('registration with the ROS master %s failed (%s); retrying', self.master.uri, exc)
            self._master_pid = None
            self._registered.clear()
            return
        what = f'{len(self._pubs)} publications, {len(self._subs)} subscriptions'
        if previous is None and not first:
            log.warning('ROS master %s is back (pid %d): re-registered %s', self.master.uri, pid, what)
        elif previous is not None:
            log.warning(
                'ROS master %s restarted (pid %d -> %d): re-registered %s', self.master.uri, previous, pid, what
            )
        else:
            log.info('registered %s with the ROS master %s: %s', self.name, self.master.uri, what)

    # -- slave callbacks ----------------------------------------------------------------------------------
    def _publisher_update(self, topic: str, publishers: list[str]) -> None:
        sub = self._subs.get(topic)
        if sub is not None:
            sub.update_publishers(publishers)

    def _param_update(self, key: str, value: Any) -> None:
        if self._on_param is not None:
            self._on_param(key, value)

    def _remote_shutdown(self, reason: str) -> None:
        if self._on_shutdown is not None:
            self._on_shutdown(reason)
        else:
            self.close()
