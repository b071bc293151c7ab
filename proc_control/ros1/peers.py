"""Who is connected to our topics, logged once per peer node: one INFO line when a node first connects to any of
our topics (as subscriber or as publisher), one when its last connection closes; each topic's connection at DEBUG.

A `rostopic echo` then costs two lines however many topics it touches, and `rosbag record -a` two, not forty.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable

log = logging.getLogger('proc_control.ros1.peers')

# (role, peer, topic, connection id, joined): role is 'subscriber' (a node reading our topic) or 'publisher'
PeerEvent = Callable[[str, str, str, int, bool], None]


class PeerLog:
    """Counts live connections per (role, peer node); thread-safe, idempotent per connection id."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._live: dict[tuple[str, str], dict[int, str]] = {}  # (role, peer) -> {connection id: topic}
        self._seen: dict[tuple[str, str], set[str]] = {}  # topics of the peer's current visit

    def __call__(self, role: str, peer: str, topic: str, conn_id: int, joined: bool) -> None:
        key = (role, peer)
        with self._lock:
            live = self._live.setdefault(key, {})
            if joined:
                if conn_id in live:
                    return
                first = not live
                live[conn_id] = topic
                self._seen.setdefault(key, set()).add(topic)
                topics = None
            else:
                if live.pop(conn_id, None) is None:
                    return  # already reported (a failed write and a liveness check can both notice one close)
                first = not live
                topics = self._seen.pop(key, set()) if first else None
                if first:
                    del self._live[key]
        if joined:
            level = logging.INFO if first else logging.DEBUG
            log.log(level, '%s %s joined on %s', role, peer, topic)
        elif topics is not None:
            shown = ', '.join(sorted(topics)) if len(topics) <= 3 else f'{len(topics)} topics'
            log.info('%s %s left (%s)', role, peer, shown)
        else:
            log.debug('%s %s left %s', role, peer, topic)

    def peers(self) -> dict[tuple[str, str], int]:
        """(role, peer) -> number of live connections."""
        with self._lock:
            return {key: len(live) for key, live in self._live.items()}
