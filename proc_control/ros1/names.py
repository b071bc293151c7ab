"""ROS graph names, command-line remappings and the ROS_* environment, resolved as roslib/rospy do.

``__name:=``, ``__ns:=``, ``__ip:=``, ``__hostname:=``, ``__master:=`` and ``from:=to`` topic remappings come from the
command line; ROS_MASTER_URI, ROS_NAMESPACE, ROS_HOSTNAME and ROS_IP from the environment (ROS_HOSTNAME wins over
ROS_IP, as in rosgraph.network). Private parameters (``_p:=v``) are not handled.
"""

from __future__ import annotations

import os
import re
import socket
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from types import MappingProxyType

from proc_control.ros1.errors import GraphNameError

DEFAULT_MASTER_URI = 'http://localhost:11311/'
_VALID = re.compile(r'^[~/]?[A-Za-z][\w/]*$')


def canonical(name: str) -> str:
    """Collapse repeated slashes and drop a trailing one ('/a//b/' -> '/a/b'); '/' stays '/'."""
    if not name:
        return name
    lead = '/' if name.startswith('/') else ''
    parts = [p for p in name.split('/') if p]
    return lead + '/'.join(parts) if parts else '/'


def resolve_name(name: str, namespace: str = '/', node_name: str = '/') -> str:
    """Resolve a graph name: '/x' global, '~x' private (under the node's name), 'x' relative to ``namespace``."""
    if not name or name == '/':
        return canonical(namespace or '/') if not name else '/'
    if not _VALID.match(name):
        raise GraphNameError(f'invalid ROS graph name {name!r}')
    if name.startswith('/'):
        return canonical(name)
    if name.startswith('~'):
        return canonical(f'{node_name}/{name[1:]}')
    return canonical(f'{namespace}/{name}')


@dataclass(frozen=True)
class RosArgs:
    """What the ROS-specific command-line arguments said (None where they said nothing)."""

    name: str | None = None
    namespace: str | None = None
    ip: str | None = None
    hostname: str | None = None
    master: str | None = None
    remaps: Mapping[str, str] = field(default_factory=lambda: MappingProxyType({}))


def parse_ros_args(argv: Sequence[str]) -> tuple[RosArgs, list[str]]:
    """Split ``argv`` into ROS arguments (``__name:=n``, ``a:=b``, ...) and the rest, like rospy.myargv."""
    special: dict[str, str] = {}
    remaps: dict[str, str] = {}
    rest: list[str] = []
    for arg in argv:
        src, sep, dst = arg.partition(':=')
        if not sep or arg.startswith('-'):
            rest.append(arg)
            continue
        if not src or not dst:
            raise GraphNameError(f'malformed ROS remapping {arg!r}: expected FROM:=TO')
        if src.startswith('__'):
            if src not in ('__name', '__ns', '__ip', '__hostname', '__master', '__log'):
                raise GraphNameError(f'unknown ROS special argument {src!r} in {arg!r}')
            special[src] = dst
        elif src.startswith('_'):
            continue  # private parameter: not supported, but it is a ROS argument, not ours
        else:
            remaps[src] = dst
    name = special.get('__name')
    if name is not None and ('/' in name or not _VALID.match(name)):
        raise GraphNameError(f'__name:={name!r} must be a base name without slashes')
    return (
        RosArgs(
            name=name,
            namespace=special.get('__ns'),
            ip=special.get('__ip'),
            hostname=special.get('__hostname'),
            master=special.get('__master'),
            remaps=MappingProxyType(remaps),
        ),
        rest,
    )


@dataclass(frozen=True)
class NodeIdentity:
    """Who the node is in the graph and where it is reachable."""

    name: str  # fully resolved, e.g. '/proc_control'
    namespace: str
    master_uri: str
    host: str  # advertised in our URIs and bound by our servers
    remaps: Mapping[str, str]
    host_source: str = 'the machine hostname'  # where ``host`` came from, for error messages

    def resolve(self, name: str) -> str:
        """A topic or parameter name resolved against our namespace, then remapped."""
        resolved = resolve_name(name, self.namespace, self.name)
        return self.remaps.get(resolved, resolved)


def node_identity(
    default_name: str,
    argv: Sequence[str] = (),
    env: Mapping[str, str] | None = None,
    master_uri: str | None = None,
) -> NodeIdentity:
    """Combine the default node name, ROS arguments and environment; explicit ``master_uri`` wins over both."""
    env = os.environ if env is None else env
    args, _ = parse_ros_args(argv)
    namespace = canonical(resolve_name(args.namespace or env.get('ROS_NAMESPACE', '') or '/', '/', '/'))
    base = args.name or default_name.strip('/')
    if not base or not _VALID.match(base):
        raise GraphNameError(f'invalid node name {base!r}')
    name = resolve_name(base, namespace, '/')
    sources = (
        ('__hostname:=', args.hostname),
        ('__ip:=', args.ip),
        ('ROS_HOSTNAME', env.get('ROS_HOSTNAME')),
        ('ROS_IP', env.get('ROS_IP')),
        ('the machine hostname', socket.gethostname()),
    )
    host_source, host = next((src, value) for src, value in sources if value)
    uri = master_uri or args.master or env.get('ROS_MASTER_URI') or DEFAULT_MASTER_URI
    remaps = {resolve_name(s, namespace, name): resolve_name(d, namespace, name) for s, d in args.remaps.items()}
    return NodeIdentity(name, namespace, uri, host, MappingProxyType(remaps), host_source)
