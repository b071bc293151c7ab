"""Parameters from the ROS parameter server in SONIA's flat layout.

SONIA's proc_control reads ``/proc_control/physics/mass``, ``/proc_control/mpc/gains/<set>/ov`` and so on (arrays
often as comma-separated strings). ``read_parameters`` returns exactly that flat layout, which
``proc_control.config.load_vehicle(..., overrides=...)`` accepts as is.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from proc_control.ros1.errors import MasterError
from proc_control.ros1.master import MasterClient
from proc_control.ros1.names import canonical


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
