"""Client of the ROS master's XML-RPC API (wiki.ros.org/ROS/Master_API) and parameter server API."""

from __future__ import annotations

from typing import Any

from proc_control.ros1 import rpc
from proc_control.ros1.errors import MasterError


class MasterClient:
    """One node's view of the master: every call carries our caller id. Thread-safe (no shared connection)."""

    def __init__(self, uri: str, caller_id: str, timeout: float = 5.0) -> None:
        self.uri = uri
        self.caller_id = caller_id
        self.timeout = timeout

    def _call(self, method: str, *args: Any) -> Any:
        return rpc.call(self.uri, method, self.caller_id, *args, timeout=self.timeout)

    # -- registration -------------------------------------------------------------------------------------
    def register_publisher(self, topic: str, typename: str, caller_api: str) -> list[str]:
        """Returns the URIs of the topic's current subscribers."""
        return list(self._call('registerPublisher', topic, typename, caller_api))

    def unregister_publisher(self, topic: str, caller_api: str) -> int:
        return int(self._call('unregisterPublisher', topic, caller_api))

    def register_subscriber(self, topic: str, typename: str, caller_api: str) -> list[str]:
        """Returns the XML-RPC URIs of the topic's current publishers."""
        return list(self._call('registerSubscriber', topic, typename, caller_api))

    def unregister_subscriber(self, topic: str, caller_api: str) -> int:
        return int(self._call('unregisterSubscriber', topic, caller_api))

    # -- graph --------------------------------------------------------------------------------------------
    def lookup_node(self, node_name: str) -> str:
        return str(self._call('lookupNode', node_name))

    def get_published_topics(self, subgraph: str = '') -> list[tuple[str, str]]:
        return [(str(t), str(ty)) for t, ty in self._call('getPublishedTopics', subgraph)]

    def get_topic_types(self) -> list[tuple[str, str]]:
        return [(str(t), str(ty)) for t, ty in self._call('getTopicTypes')]

    def get_system_state(self) -> tuple[dict[str, list[str]], dict[str, list[str]], dict[str, list[str]]]:
        """(publishers, subscribers, services), each topic -> node names."""
        pubs, subs, srvs = self._call('getSystemState')
        return tuple({str(name): list(nodes) for name, nodes in part} for part in (pubs, subs, srvs))  # type: ignore[return-value]

    def get_uri(self) -> str:
        return str(self._call('getUri'))

    def get_pid(self) -> int:
        return int(self._call('getPid'))

    # -- parameters ---------------------------------------------------------------------------------------
    def get_param(self, key: str) -> Any:
        return self._call('getParam', key)

    def set_param(self, key: str, value: Any) -> None:
        self._call('setParam', key, value)

    def has_param(self, key: str) -> bool:
        return bool(self._call('hasParam', key))

    def delete_param(self, key: str) -> None:
        self._call('deleteParam', key)

    def get_param_names(self) -> list[str]:
        return [str(n) for n in self._call('getParamNames')]

    def subscribe_param(self, key: str, caller_api: str) -> Any:
        """Have the master call our slave's paramUpdate when ``key`` or anything under it changes; its value now."""
        return self._call('subscribeParam', caller_api, key)

    def unsubscribe_param(self, key: str, caller_api: str) -> int:
        return int(self._call('unsubscribeParam', caller_api, key))

    def search_param(self, key: str) -> str | None:
        try:
            return str(self._call('searchParam', key))
        except MasterError:
            return None
