"""``logging`` -> /rosout (rosgraph_msgs/Log), as rospy does for its loggers."""

from __future__ import annotations

import logging
import threading
import time
from typing import TYPE_CHECKING

from proc_control.messages import header

if TYPE_CHECKING:
    from proc_control.ros1.node import Publisher, Ros1Node

ROSOUT = '/rosout'
_LEVELS = ((logging.CRITICAL, 16), (logging.ERROR, 8), (logging.WARNING, 4), (logging.INFO, 2))  # Log.FATAL..INFO


def ros_level(levelno: int) -> int:
    """Python logging level -> rosgraph_msgs/Log level constant (DEBUG=1, INFO=2, WARN=4, ERROR=8, FATAL=16)."""
    return next((ros for py, ros in _LEVELS if levelno >= py), 1)


class RosoutHandler(logging.Handler):
    """A logging.Handler that publishes each record on /rosout from ``node``.

    Attach it to the loggers you want on /rosout (``logging.getLogger('proc_control').addHandler(h)``). Records
    emitted while publishing (the transport's own logs about /rosout) are not sent again.
    """

    def __init__(self, node: Ros1Node, level: int = logging.INFO) -> None:
        super().__init__(level)
        self._node = node
        self._types = node.types
        self._pub: Publisher = node.advertise(ROSOUT, 'rosgraph_msgs/Log', latched=True, queue_size=100)
        self._busy = threading.local()

    def emit(self, record: logging.LogRecord) -> None:
        if getattr(self._busy, 'on', False):
            return
        self._busy.on = True
        try:
            msg = self._types.new(
                'rosgraph_msgs/Log',
                header=header(self._types, record.created or time.time()),
                level=ros_level(record.levelno),
                name=self._node.name,
                msg=record.getMessage(),
                file=record.pathname,
                function=record.funcName,
                line=record.lineno,
                topics=[p.topic for p in self._node.publications()],
            )
            self._pub.publish(msg)
        except Exception:
            self.handleError(record)
        finally:
            self._busy.on = False
