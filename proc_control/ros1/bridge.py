"""The bus <-> ROS 1 bridge: chosen bus topics go out over TCPROS, chosen ROS topics come in onto the bus.

Outgoing messages are seen by a bus tap (synchronous, in the publishing thread): it serialises only when a ROS
subscriber is connected or the topic is latched, then hands the bytes to per-connection queues drained by their own
threads, so the control loop never waits on a socket. Incoming messages are deserialised in the connection's thread
and published on the bus (thread-safe); the bus's own queues and drop policy apply from there.
Messages the bridge itself put on the bus are never sent back out (no echo when a topic is bridged both ways).
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any

from proc_control.messages import Bus, Envelope, TopicMap, TopicSpec
from proc_control.ros1.duty import ReadBudget, ReadGuard
from proc_control.ros1.errors import MasterUnreachableError
from proc_control.ros1.node import Publisher, Ros1Node
from proc_control.ros1.params import read_parameters
from proc_control.ros1.rosout import RosoutHandler

log = logging.getLogger(__name__)
RATE_LOG_PERIOD = 10.0  # s between two warnings about one input above its max_rate
RATE_BURST = 1.0  # s of max_rate an input may send at once above it (a sender catching up after a hiccup of ~2 s)


def split_directions(specs: Iterable[TopicSpec]) -> tuple[list[TopicSpec], list[TopicSpec]]:
    """(publish, subscribe) for the bridge of the control process: its outputs ('out') go to ROS, its inputs
    ('in') come from ROS."""
    specs = list(specs)
    return [s for s in specs if s.direction == 'out'], [s for s in specs if s.direction == 'in']


def control_topics(topics: TopicMap | None = None) -> tuple[list[TopicSpec], list[TopicSpec]]:
    """The default bridge: every topic of the map (default TopicMap) by direction -> (publish, subscribe)."""
    return split_directions(topics or TopicMap.default())


def input_budget(spec: TopicSpec) -> ReadBudget:
    """What one connection of input ``spec`` may bring at full speed: its ``max_rate`` (a sensor's expected rate with
    margin) with RATE_BURST s at once; an input without one (the commands) is always held to the reader's share."""
    return ReadBudget(spec.max_rate or 0.0, RATE_BURST)


class Ros1Bridge:
    """Join a ROS 1 graph as node ``node_name`` and bridge ``publish`` (bus -> ROS) and ``subscribe`` (ROS -> bus).

    ``argv`` may carry ROS arguments (``__name:=x``, ``/a:=/b`` remappings); ``master_uri`` overrides
    ROS_MASTER_URI; ``env`` replaces os.environ for ROS_* variables. The bus topic keeps the spec's name; the ROS
    topic is that name after ROS remapping. ``queue_size`` is per outgoing ROS connection (oldest dropped when
    full); ``in_queue_size`` bounds incoming messages per socket read for every topic; None (default): each topic's
    ``TopicSpec.in_queue`` (None there: keep all, the bus's queues then decide). An input with
    ``TopicSpec.sole_release`` takes one publisher only; ``on_refused(key, reason, n)`` hears of the messages refused
    from another (the node's ``input_refused``: health). Each input's connections read at full speed within
    ``input_budget`` and are held to 10 % of the interpreter beyond it, or while ``guard`` (one is made when None;
    ``bridge.guard.follow`` it to the control loop) says the control loop is late: see proc_control.ros1.duty.
    """

    def __init__(
        self,
        bus: Bus,
        node_name: str = 'proc_control',
        publish: Sequence[TopicSpec] = (),
        subscribe: Sequence[TopicSpec] = (),
        master_uri: str | None = None,
        *,
        argv: Sequence[str] = (),
        env: Mapping[str, str] | None = None,
        queue_size: int = 100,
        in_queue_size: int | None = None,
        master_poll: float = 1.0,
        on_shutdown: Callable[[str], None] | None = None,
        on_param: Callable[[str, Any], None] | None = None,
        on_refused: Callable[[str, str, int], None] | None = None,
        guard: ReadGuard | None = None,
    ) -> None:
        self.bus = bus
        # the process's control loop tells it when it is late (guard.follow): every input is then held
        self.guard = guard if guard is not None else ReadGuard()
        self.node = Ros1Node(
            node_name,
            bus.types,
            argv=argv,
            env=env,
            master_uri=master_uri,
            master_poll=master_poll,
            on_shutdown=on_shutdown,
            on_param=on_param,
            guard=self.guard,
        )
        self.publish_specs = tuple(publish)
        self.subscribe_specs = tuple(subscribe)
        self.queue_size = queue_size
        self.in_queue_size = in_queue_size
        self._out: dict[str, Publisher] = {}
        self._inbound = threading.local()  # set while the bridge publishes onto the bus
        self.rate_dropped: dict[str, int] = {}  # per input: messages above its TopicSpec.max_rate, not decoded
        self.size_dropped: dict[str, int] = {}  # per input: messages longer than its TopicSpec.max_bytes, not decoded
        self.foreign_dropped: dict[str, int] = {}  # per input: messages of a second publisher (TopicSpec.sole_release)
        # on_refused(key, reason, n): n messages of input ``key`` refused from a second publisher (the node's health)
        self.on_refused = on_refused
        self._started = False

    # -- lifecycle ----------------------------------------------------------------------------------------
    def start(self, wait_master: float = 0.0) -> bool:
        """Advertise and subscribe everything, start the node; True when the master has registered us.

        See Ros1Node.start for ``wait_master`` (the master being down is logged and retried, never silent).
        """
        if self._started:
            return self.node.registered
        self._started = True
        for spec in self.publish_specs:
            self._out[spec.name] = self.node.advertise(spec.name, spec.typename, spec.latched, self.queue_size)
        for spec in self.subscribe_specs:
            bus_pub = self.bus.advertise(spec.name, spec.typename, spec.latched)
            in_queue = spec.in_queue if self.in_queue_size is None else self.in_queue_size
            inbound = self._make_inbound(bus_pub.publish, spec)
            ros_sub = self.node.subscribe(
                spec.name,
                spec.typename,
                inbound,
                in_queue,
                raw=True,
                sole_release=spec.sole_release,
                budget=input_budget(spec),
            )
            ros_sub.on_foreign = self._make_foreign(spec)
        self.bus.add_tap(self._tap)
        for spec in self.publish_specs:  # a latched output published before we started
            if spec.latched:
                held = self.bus.subscribe(spec.name, spec.typename, queue_size=1)
                for env in held.take():
                    self._tap(env)
                held.close()
        return self.node.start(wait_master)

    def close(self) -> None:
        """Stop bridging, unregister from the master, close every connection."""
        self.bus.remove_tap(self._tap)
        self.node.close()

    def __enter__(self) -> Ros1Bridge:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- helpers for the process ------------------------------------------------------------------------
    def parameters(self, namespace: str = '/proc_control') -> dict[str, Any]:
        """Flat SONIA parameters from the parameter server, for ``load_vehicle(..., overrides=...)``.

        {} when the server has none, and also when the master is unreachable (logged as a warning naming the
        master: the YAML configuration then stands). Use ``read_parameters(bridge.node.master)`` to get the error.
        """
        try:
            return read_parameters(self.node.master, namespace)
        except MasterUnreachableError as exc:
            log.warning('no parameters from the ROS master (%s): using the YAML configuration', exc)
            return {}

    def rosout_handler(self, level: int = logging.INFO) -> RosoutHandler:
        """A logging.Handler publishing on /rosout from this node (attach it to the loggers you want)."""
        return RosoutHandler(self.node, level)

    # -- data paths -----------------------------------------------------------------------------------------
    def _tap(self, env: Envelope) -> None:
        pub = self._out.get(env.topic)
        if pub is None or getattr(self._inbound, 'on', False):
            return
        try:
            pub.publish(env.msg)
        except Exception as exc:  # a message we cannot serialise must not break the publisher's loop
            log.error('cannot send %s to ROS: %s', env.topic, exc)

    def _make_foreign(self, spec: TopicSpec) -> Callable[[str, str, int], None]:
        """Messages of a second publisher on a sole-publisher input: counted, logged once per RATE_LOG_PERIOD and
        reported through ``on_refused``."""
        logged = [-float('inf')]

        def foreign(peer: str, owner: str, n: int) -> None:
            dropped = self.foreign_dropped[spec.name] = self.foreign_dropped.get(spec.name, 0) + n
            reason = f'second publisher {peer} refused ({owner} publishes {spec.name})'
            now = time.monotonic()
            if now - logged[0] >= RATE_LOG_PERIOD:
                logged[0] = now
                log.warning('%s: %d messages dropped so far', reason, dropped)
            if self.on_refused is not None:
                self.on_refused(spec.key, reason, n)

        return foreign

    def _make_inbound(self, publish: Callable[[Any], None], spec: TopicSpec) -> Callable[[bytes], None]:
        """Decode and publish on the bus; above ``spec.max_rate`` or ``spec.max_bytes`` a message is dropped
        undecoded (counted, logged once per RATE_LOG_PERIOD): one input costs at most max_rate decodes a second,
        each of at most max_bytes."""
        local = self._inbound
        types, typename, topic = self.bus.types, spec.typename, spec.name
        rate = spec.max_rate
        burst = max(1.0, rate * RATE_BURST) if rate else 0.0
        # token bucket: bursts of RATE_BURST s worth pass (a sender's hiccup), a sustained flood is cut to the rate
        bucket = [burst, time.monotonic(), -float('inf')]  # tokens, their time, last warning (monotonic s)
        size_logged = [-float('inf')]  # last warning about a message too long (monotonic s)

        def inbound(payload: bytes) -> None:
            if spec.max_bytes is not None and len(payload) > spec.max_bytes:
                dropped = self.size_dropped[topic] = self.size_dropped.get(topic, 0) + 1
                now = time.monotonic()
                if now - size_logged[0] >= RATE_LOG_PERIOD:
                    size_logged[0] = now
                    log.warning(
                        '%s: a %d-byte message dropped undecoded (limit %d), %d so far',
                        topic,
                        len(payload),
                        spec.max_bytes,
                        dropped,
                    )
                return
            if rate:
                now = time.monotonic()
                tokens = min(burst, bucket[0] + (now - bucket[1]) * rate)
                bucket[1] = now
                if tokens < 1.0:
                    bucket[0] = tokens
                    dropped = self.rate_dropped[topic] = self.rate_dropped.get(topic, 0) + 1
                    if now - bucket[2] >= RATE_LOG_PERIOD:
                        bucket[2] = now
                        log.warning('%s: above %g msg/s, %d messages dropped so far', topic, rate, dropped)
                    return
                bucket[0] = tokens - 1.0
            msg = types.deserialize(payload, typename)
            local.on = True
            try:
                publish(msg)
            finally:
                local.on = False

        return inbound
