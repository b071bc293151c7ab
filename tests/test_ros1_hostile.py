"""The ROS 1 slave API and TCPROS under hostile calls (issue 19 item 5), against a real rosmaster and rospy peers.

Forged publisherUpdate calls (thousands of bogus URIs, a string, integers, an empty list) and floods of idle TCP
connections: the node's threads stay bounded, its real connections keep delivering, and its answers are rospy's.
"""

from __future__ import annotations

import os
import socket
import threading
import time
import urllib.parse
import xmlrpc.client
from collections.abc import Callable
from typing import Any

import pytest
import test_ros1_graph as graph
from test_ros1_graph import TALKER, Peer, wait_for

from proc_control.ros1 import Ros1Node, rpc
from proc_control.ros1.slave import MAX_REQUESTS
from proc_control.ros1.tcpros import HANDSHAKE_TIMEOUT, MAX_HANDSHAKES, MAX_PUBLISHERS

pytestmark = pytest.mark.ros1
nodes, peers = graph.nodes, graph.peers  # the real-ROS fixtures of test_ros1_graph (each test stops what it starts)

LISTENER = """
from std_msgs.msg import String
rospy.init_node('hostile_listener', disable_signals=True)
got = []
rospy.Subscriber(sys.argv[1], String, lambda m: got.append(m.data), queue_size=100)
print('READY', rospy.get_node_uri(), flush=True)
n = 0
while not rospy.is_shutdown():
    if len(got) > n:
        n = len(got)
        print('GOT', n, flush=True)
    time.sleep(0.01)
"""


def _slave(uri: str) -> Any:
    return xmlrpc.client.ServerProxy(uri, allow_none=False)


def _talking(node: Ros1Node, got: list[str]) -> Any:
    """Our node subscribed to /chatter, fed by a real rospy talker; returns the subscription once connected."""
    node.subscribe('/chatter', 'std_msgs/String', got.append)
    node.start()
    wait_for(lambda: len(got) > 5, 20, 'messages from the rospy talker')
    return node.subscriptions()[0]


def _still_receiving(got: list[str], seconds: float = 0.5) -> bool:
    before = len(got)
    time.sleep(seconds)
    return len(got) > before


def _bogus_uris(n: int) -> list[str]:
    with socket.socket() as closed:  # bound, never listening: every connection to it is refused
        closed.bind(('127.0.0.1', 0))
        port = closed.getsockname()[1]
    return [f'http://127.0.0.1:{port}/bogus{i}' for i in range(n)]


def test_publisher_update_with_2000_bogus_uris_keeps_threads_bounded(
    nodes: Callable[..., Ros1Node], peers: Callable[..., Peer]
) -> None:
    peers(TALKER, '/chatter', 'real')
    got: list[str] = []
    node = nodes('hostile_sub')
    sub = _talking(node, got)
    (real,) = [c.uri for c in sub.connections]
    baseline = threading.active_count()
    peak = [baseline]
    stop = threading.Event()

    def sample() -> None:
        while not stop.wait(0.005):
            peak[0] = max(peak[0], threading.active_count())

    sampler = threading.Thread(target=sample, daemon=True)
    sampler.start()
    try:
        assert _slave(node.uri).publisherUpdate('/attacker', '/chatter', _bogus_uris(2000)) == [1, '', 0]
        assert sub.ignored == 2000 - (MAX_PUBLISHERS - 1)  # the real connection holds one of the places
        assert _still_receiving(got)
        # every bogus publisher refuses the connection: given up (as rospy does), its place freed
        wait_for(lambda: [c.uri for c in sub.connections] == [real], 20, 'the bogus connections given up')
        assert all(c.connected for c in sub.connections)
        assert _still_receiving(got)
    finally:
        stop.set()
        sampler.join()
    # + the sampler, XML-RPC request threads, a margin for a loaded machine; the unbounded code reached 2 000
    assert peak[0] <= baseline + MAX_PUBLISHERS + 6, (baseline, peak[0])


def test_publisher_update_arguments_are_refused_as_rospy_refuses_them(
    rosmaster: Any, nodes: Callable[..., Ros1Node], peers: Callable[..., Peer]
) -> None:
    peers(TALKER, '/chatter', 'real')
    listener = peers(LISTENER, '/chatter')
    rospy_uri = listener.expect('READY')
    got: list[str] = []
    node = nodes('hostile_sub')
    sub = _talking(node, got)
    conns = [c.id for c in sub.connections]
    bad_calls = [
        ('/attacker', '/chatter', 'http://127.0.0.1:1/'),  # a string: once read one character per URI
        ('/attacker', '/chatter', [1, 2]),  # integers: once crashed the connection thread
        ('/attacker', '/chatter', ['not a uri']),
        ('/attacker', '/chatter', [['http://127.0.0.1:1/']]),
        (7, '/chatter', []),  # caller_id not a string
        ('/attacker', '/chatter'),  # bad arity
    ]
    for call in bad_calls:
        ours = _slave(node.uri).publisherUpdate(*call)
        theirs = _slave(rospy_uri).publisherUpdate(*call)
        assert ours[0] == theirs[0] == -1, (call, ours, theirs)
        assert ours[1] == theirs[1], (call, ours, theirs)  # rospy's wording
    assert [c.id for c in sub.connections] == conns and sub.ignored == 0
    assert _still_receiving(got)
    # the other slave calls check their arguments too (a fault or a crash before)
    assert _slave(node.uri).requestTopic('/attacker', '/chatter', 'TCPROS')[0] == -1
    assert _slave(node.uri).requestTopic('/attacker', '/chatter', [1])[0] == -1
    assert _slave(node.uri).paramUpdate('/attacker', 5, 1)[0] == -1
    assert _slave(node.uri).getPid(3)[0] == -1


def test_empty_publisher_list_keeps_the_real_publishers_like_rospy(
    nodes: Callable[..., Ros1Node], peers: Callable[..., Peer]
) -> None:
    peers(TALKER, '/chatter', 'real')
    listener = peers(LISTENER, '/chatter')
    rospy_uri = listener.expect('READY')
    listener.expect('GOT')
    got: list[str] = []
    node = nodes('hostile_sub')
    sub = _talking(node, got)
    conns = [c.id for c in sub.connections]
    assert _slave(node.uri).publisherUpdate('/attacker', '/chatter', []) == [1, '', 0]
    assert _slave(rospy_uri).publisherUpdate('/attacker', '/chatter', [])[0] == 1
    assert [c.id for c in sub.connections] == conns and all(c.connected for c in sub.connections)
    assert _still_receiving(got)
    # rospy keeps receiving too: its count still grows after the empty update
    first = int(listener.expect('GOT'))
    assert int(listener.expect('GOT')) > first


def test_idle_tcp_connections_are_bounded_and_the_subscriber_keeps_receiving(
    nodes: Callable[..., Ros1Node], peers: Callable[..., Peer]
) -> None:
    node = nodes('hostile_pub')
    pub = node.advertise('/chatter', 'std_msgs/String')
    node.start()
    listener = peers(LISTENER, '/chatter')
    listener.expect('READY')
    stop = threading.Event()

    def talk() -> None:
        i = 0
        while not stop.wait(0.01):
            pub.publish(node.types.new('std_msgs/String', data=f'm{i}'))
            i += 1

    talker = threading.Thread(target=talk, daemon=True)
    talker.start()
    idle: list[socket.socket] = []
    try:
        listener.expect('GOT')
        baseline = threading.active_count()
        host, port = node.tcpros_address
        slave_port = int(node.uri.rsplit(':', 1)[1].strip('/'))
        for i in range(800):  # connect and say nothing: the TCPROS port and the XML-RPC port
            s = socket.create_connection((host, port if i % 4 else slave_port), timeout=5)
            idle.append(s)
        peak = threading.active_count()
        assert peak <= baseline + MAX_HANDSHAKES + MAX_REQUESTS + 4, (baseline, peak)  # unbounded: 800
        assert node._tcpros.busy_refused > 0 and node._slave._server.busy_refused > 0
        got_before = int(listener.expect('GOT'))
        assert int(listener.expect('GOT')) > got_before  # the real subscriber still receives
        # the idle ones are dropped after the handshake timeout, without a log line each
        time.sleep(HANDSHAKE_TIMEOUT + 0.5)
        wait_for(lambda: threading.active_count() <= baseline + 1, 10, 'handshake threads released')
        # and the XML-RPC API answers again
        assert rpc.call(node.uri, 'getPid', '/probe') > 0
    finally:
        for s in idle:
            s.close()
        stop.set()
        talker.join()


BURST = 40  # more than MAX_REQUESTS and MAX_HANDSHAKES: rosbag record -a asks for all of a node's ~20 topics at once


def test_a_burst_of_real_requests_is_served_not_refused(nodes: Callable[..., Ros1Node]) -> None:
    """A burst beyond the threads (issue 19's bound) waits its turn: `rosbag record -a` asks for every topic at once,
    roscpp does not ask again for a topic whose requestTopic was closed, and the live recording had no IMU. Here 40
    XML-RPC clients and 40 TCPROS subscribers connect first and only then speak: each is answered."""
    import http.client

    from proc_control.ros1.header import encode_header, read_header

    node = nodes('burst_pub')
    node.advertise('/chatter', 'std_msgs/String')
    node.start()
    host, port = node.tcpros_address
    slave = urllib.parse.urlsplit(node.uri)
    clients = [http.client.HTTPConnection(slave.hostname, slave.port, timeout=10) for _ in range(BURST)]
    subscribers = [socket.create_connection((host, port), timeout=10) for _ in range(BURST)]
    try:
        for c in clients:
            c.connect()  # all connected, none has sent its request yet
        for i, c in enumerate(clients):
            c.request('POST', '/RPC2', xmlrpc.client.dumps((f'/burst{i}',), 'getPid'), {'Content-Type': 'text/xml'})
        pids = [xmlrpc.client.loads(c.getresponse().read())[0][0] for c in clients]
        assert pids == [[1, '', os.getpid()]] * BURST
        for i, s in enumerate(subscribers):
            s.sendall(encode_header({'callerid': f'/burst{i}', 'topic': '/chatter', 'md5sum': '*', 'type': '*'}))
        answers = [read_header(s) for s in subscribers]
        assert all('error' not in a and a.get('type') == 'std_msgs/String' for a in answers), answers
        assert node._tcpros.busy_refused == 0 and node._slave._server.busy_refused == 0
        assert wait_for(lambda: len(node.publications()[0].connections) == BURST, 10, 'the 40 subscribers')
    finally:
        for c in clients:
            c.close()
        for s in subscribers:
            s.close()
