"""Parameters from the ROS parameter server in SONIA's flat layout.

SONIA's proc_control reads ``/proc_control/physics/mass``, ``/proc_control/mpc/gains/<set>/ov`` and so on (arrays
often as comma-separated strings). ``read_parameters`` returns exactly that flat layout, which
``proc_control.config.load_vehicle(..., overrides=...)`` accepts as is.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from typing import Any

from proc_control.ros1.errors import MasterError, Ros1Error
from proc_control.ros1.master import MasterClient
from proc_control.ros1.names import canonical

log = logging.getLogger(__name__)


def flatten(tree: Any, prefix: str) -> dict[str, Any]:
    """``{'physics': {'mass': 1}}`` under ``/proc_control`` -> ``{'/proc_control/physics/mass': 1}``."""
    if not isinstance(tree, Mapping):
        return {prefix: tree}
    out: dict[str, Any] = {}
    for key, value in tree.items():
        out.update(flatten(value, f'{prefix}/{key}'))
    return out


def read_parameters(master: MasterClient, namespace: str = '/proc_control') -> dict[str, Any]:
    """Everything under ``namespace`` on the parameter server as flat ``{'/ns/a/b': value}``; {} when none.

    Raises MasterUnreachableError (naming the master URI) when the master does not answer.
    """
    namespace = canonical('/' + namespace.strip('/'))
    if not master.has_param(namespace):
        return {}
    try:
        tree = master.get_param(namespace)
    except MasterError:  # deleted between the two calls
        return {}
    return flatten(tree, namespace)


def nest(flat: Mapping[str, Any], namespace: str) -> dict[str, Any]:
    """``{'/ns/a/b': 1}`` -> ``{'a': {'b': 1}}`` (the inverse of ``flatten`` under ``namespace``)."""
    tree: dict[str, Any] = {}
    prefix = canonical('/' + namespace.strip('/')) + '/'
    for key, value in flat.items():
        parts = key[len(prefix) :].split('/') if key.startswith(prefix) else [key.strip('/')]
        node = tree
        for part in parts[:-1]:
            node = node.setdefault(part, {})
        node[parts[-1]] = value
    return tree


class SharedParameters:
    """Our effective parameters on the parameter server while we run (``rosparam get`` shows them).

    ``share()`` adds ``values`` (flat, ``/ns/...`` keys) to what the server holds under ``namespace`` and subscribes
    ``caller_api`` to later changes (the master then calls its paramUpdate). ``withdraw()`` removes again what we
    added that nobody changed since, so the next start reads the server as the user left it, not our old values.
    """

    def __init__(self, master: MasterClient, values: Mapping[str, Any], namespace: str = '/proc_control') -> None:
        self.master = master
        self.values = dict(values)
        self.namespace = canonical('/' + namespace.strip('/'))
        self._added: dict[str, Any] = {}
        self._caller_api: str | None = None

    def share(self, caller_api: str | None = None) -> None:
        before = read_parameters(self.master, self.namespace)
        self._added = {k: v for k, v in self.values.items() if k not in before}
        self.master.set_param(self.namespace, nest({**before, **self._added}, self.namespace))
        log.debug('%d effective parameters shared under %s', len(self.values), self.namespace)
        if caller_api is not None:
            self.master.subscribe_param(self.namespace + '/', caller_api)
            self._caller_api = caller_api

    def withdraw(self) -> None:
        try:
            if self._caller_api is not None:
                self.master.unsubscribe_param(self.namespace + '/', self._caller_api)
            now = read_parameters(self.master, self.namespace)
            keep = {k: v for k, v in now.items() if not (k in self._added and self._added[k] == v)}
            if keep == now:
                return
            if keep:
                self.master.set_param(self.namespace, nest(keep, self.namespace))
            else:
                self.master.delete_param(self.namespace)
        except Ros1Error as exc:  # the master already gone: nothing left to tidy
            log.warning('could not withdraw our parameters from %s: %s', self.master.uri, exc)
