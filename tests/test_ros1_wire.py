"""ROS 1 transport pieces that need no ROS install: headers, framing, names, parameters, queues and drop policy."""

from __future__ import annotations

import logging
import socket
import struct
import threading
import time
from typing import Any

import numpy as np
import pytest

from proc_control.messages import default_types
from proc_control.ros1 import (
    GraphNameError,
    HeaderError,
    MasterClient,
    MasterUnreachableError,
    flatten,
    node_identity,
    parse_ros_args,
    resolve_name,
)
from proc_control.ros1.header import decode_header, encode_header, frame, read_header, split_frames
from proc_control.ros1.rosout import ros_level
from proc_control.ros1.tcpros import Publication, Subscription


def test_header_round_trip_and_layout() -> None:
    fields = {'callerid': '/n', 'topic': '/t', 'md5sum': '*', 'message_definition': 'a=b\nint32 x\n'}
    wire = encode_header(fields)
    (total,) = struct.unpack_from('<I', wire)
    assert total == len(wire) - 4
    (first,) = struct.unpack_from('<I', wire, 4)
    assert wire[8 : 8 + first] == b'callerid=/n'
    assert decode_header(wire[4:]) == fields  # values may contain '=' and newlines


@pytest.mark.parametrize(
    ('body', 'what'),
    [
        (struct.pack('<I', 50) + b'topic=/t', 'claims 50 bytes'),
        (struct.pack('<I', 5) + b'topic', 'has no "="'),
        (b'\x01\x00', 'truncated'),
    ],
)
def test_header_errors_say_what_is_wrong(body: bytes, what: str) -> None:
    with pytest.raises(HeaderError, match=what):
        decode_header(body)


def test_read_header_refuses_absurd_length_and_early_close() -> None:
    a, b = socket.socketpair()
    with a, b:
        a.sendall(struct.pack('<I', 1 << 30))
        with pytest.raises(HeaderError, match='refused'):
            read_header(b)
    a, b = socket.socketpair()
    with b:
        a.sendall(struct.pack('<I', 10) + b'abc')
        a.close()
        with pytest.raises(HeaderError, match='closed the connection after 3 of 10'):
            read_header(b)


def test_split_frames_keeps_partial_tail() -> None:
    buf = bytearray(frame(b'one') + frame(b'') + frame(b'three')[:6])
    frames, used = split_frames(buf)
    assert frames == [b'one', b'']
    assert used == 7 + 4
    assert split_frames(bytearray(b'\x05\x00'))[0] == []


def test_names_resolve_like_roslib() -> None:
    assert resolve_name('/a//b/', '/ns', '/ns/node') == '/a/b'
    assert resolve_name('a/b', '/ns', '/ns/node') == '/ns/a/b'
    assert resolve_name('~p', '/ns', '/ns/node') == '/ns/node/p'
    assert resolve_name('x', '/', '/node') == '/x'
    with pytest.raises(GraphNameError, match="'1bad'"):
        resolve_name('1bad')


def test_ros_args_and_identity() -> None:
    args, rest = parse_ros_args(['--vehicle', 'auv8', '__name:=pc', 'imu:=/sim/imu', '_private:=1', '__ns:=/sub'])
    assert rest == ['--vehicle', 'auv8']
    assert args.name == 'pc'
    assert args.namespace == '/sub'
    assert dict(args.remaps) == {'imu': '/sim/imu'}
    env = {'ROS_MASTER_URI': 'http://m:1/', 'ROS_IP': '10.0.0.1', 'ROS_HOSTNAME': 'robot'}
    ident = node_identity('proc_control', ['__name:=pc', 'imu:=/sim/imu', '__ns:=/sub'], env)
    assert ident.name == '/sub/pc'
    assert ident.master_uri == 'http://m:1/'
    assert ident.host == 'robot'  # ROS_HOSTNAME wins over ROS_IP, as rosgraph.network
    assert ident.resolve('imu') == '/sim/imu'  # remap applied after resolution in the namespace
    assert ident.resolve('/abs') == '/abs'
    assert node_identity('n', [], {'ROS_IP': '127.0.0.1'}).host == '127.0.0.1'
    assert node_identity('n', ['__ip:=127.0.0.2', '__master:=http://x:2/'], {}).master_uri == 'http://x:2/'
    assert node_identity('n', [], {}, master_uri='http://y:3/').master_uri == 'http://y:3/'
    assert node_identity('n', [], {'ROS_NAMESPACE': 'robot'}).name == '/robot/n'
    for bad in (['__name:=a/b'], ['x:='], ['__bogus:=1']):
        with pytest.raises(GraphNameError):
            parse_ros_args(bad)


def test_flatten_gives_sonia_layout() -> None:
    tree = {'physics': {'mass': 35.42, 'rg': '0, 0, 0.02'}, 'mpc': {'gains': {'c10': {'ov': '1,2'}}}}
    assert flatten(tree, '/proc_control') == {
        '/proc_control/physics/mass': 35.42,
        '/proc_control/physics/rg': '0, 0, 0.02',
        '/proc_control/mpc/gains/c10/ov': '1,2',
    }


def test_rosout_levels() -> None:
    assert [ros_level(v) for v in (logging.DEBUG, logging.INFO, logging.WARNING, logging.ERROR, 50)] == [1, 2, 4, 8, 16]


def test_master_unreachable_is_an_error_naming_the_uri() -> None:
    with socket.socket() as closed:  # bound, never listening: connections are refused
        closed.bind(('127.0.0.1', 0))
        uri = f'http://127.0.0.1:{closed.getsockname()[1]}/'
        with pytest.raises(MasterUnreachableError, match=uri.rstrip('/')):
            MasterClient(uri, '/n', timeout=1.0).get_pid()


def _accepted(pub: Publication, queue_size_header: dict[str, str] | None = None) -> socket.socket:
    ours, theirs = socket.socketpair()
    pub.accept(ours, queue_size_header or {'topic': pub.topic, 'md5sum': pub.md5sum, 'callerid': '/peer'})
    return theirs


def _publication(latched: bool = False, queue_size: int = 100) -> Publication:
    types = default_types()
    t = 'std_msgs/UInt8MultiArray'
    return Publication('/t', t, types.md5sum(t), types.definition(t), '/us', latched, queue_size)


def test_publication_answers_with_full_header_and_latched_frame() -> None:
    pub = _publication(latched=True)
    pub.publish(b'latched-bytes')
    peer = _accepted(pub)
    with peer:
        header = read_header(peer)
        assert header['callerid'] == '/us'
        assert header['type'] == 'std_msgs/UInt8MultiArray'
        assert header['md5sum'] == pub.md5sum
        assert header['latching'] == '1'
        assert header['topic'] == '/t'
        assert 'MultiArrayLayout' in header['message_definition']
        assert struct.unpack('<I', peer.recv(4))[0] == 13
        assert peer.recv(13) == b'latched-bytes'
    pub.close()


def test_publication_refuses_md5_mismatch_with_error_header(caplog: pytest.LogCaptureFixture) -> None:
    pub = _publication()
    peer = _accepted(pub, {'topic': '/t', 'md5sum': '0' * 32, 'type': 'std_msgs/String', 'callerid': '/peer'})
    with peer:
        header = read_header(peer)
        assert 'error' in header and '0' * 32 in header['error'] and pub.md5sum in header['error']
        assert peer.recv(1) == b''  # then the connection is closed
    assert any('refused subscriber /peer on /t' in r.getMessage() for r in caplog.records if r.levelno == logging.ERROR)
    assert pub.connections == []


def test_slow_subscriber_drops_oldest_and_never_blocks_publisher() -> None:
    """rospy's policy: a full per-connection queue drops its OLDEST frame; publish() returns at once."""
    pub = _publication(queue_size=2)
    peer = _accepted(pub)
    peer.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    read_header(peer)
    size, count = 1 << 19, 10
    done = threading.Event()

    def publish_all() -> None:
        for i in range(count):
            pub.publish(bytes([i]) * size)
        done.set()

    threading.Thread(target=publish_all).start()
    assert done.wait(10.0), 'publish() blocked on a subscriber that does not read'
    got = []
    buf = bytearray()
    peer.settimeout(2.0)
    conn = pub.connections[0]
    while conn.sent + conn.dropped < count or len(buf) >= 4:
        frames, used = split_frames(buf)
        got += [f[0] for f in frames]
        del buf[:used]
        if conn.sent + conn.dropped == count and not frames and len(got) == conn.sent:
            break
        try:
            chunk = peer.recv(1 << 20)
        except TimeoutError:
            break
        buf += chunk
    assert conn.dropped > 0
    assert len(got) == conn.sent == count - conn.dropped
    assert got == sorted(got) and got[-1] == count - 1  # order kept, newest delivered, oldest dropped
    peer.close()
    pub.close()


def test_subscription_drops_oldest_beyond_queue_size() -> None:
    seen: list[bytes] = []
    sub = Subscription('/t', 'std_msgs/String', '*', '', '/us', seen.append, queue_size=3)
    sub._deliver([b'1', b'2', b'3', b'4', b'5'])
    assert seen == [b'3', b'4', b'5']
    assert sub.dropped == 2
    unbounded: list[bytes] = []
    sub = Subscription('/t', 'std_msgs/String', '*', '', '/us', unbounded.append, queue_size=None)
    sub._deliver([b'1', b'2', b'3', b'4', b'5'])
    assert unbounded == [b'1', b'2', b'3', b'4', b'5'] and sub.dropped == 0


def test_subscription_survives_a_failing_callback(caplog: pytest.LogCaptureFixture) -> None:
    def bad(payload: bytes) -> None:
        raise ValueError('corrupt')

    sub = Subscription('/t', 'std_msgs/String', '*', '', '/us', bad, queue_size=3)
    sub._deliver([b'x', b'y'])
    assert sub.errors == 2
    assert 'callback failed' in caplog.text


class GarbagePublisher:
    """Test double of a misbehaving ROS 1 publisher (real rospy never sends corrupt frames): XML-RPC requestTopic
    plus a TCPROS socket that answers the header and then sends whatever ``frames_bytes`` says."""

    def __init__(self, typename: str, stream: bytes) -> None:
        from xmlrpc.server import SimpleXMLRPCServer

        types = default_types()
        self.listener = socket.create_server(('127.0.0.1', 0))
        port = self.listener.getsockname()[1]
        self.rpc = SimpleXMLRPCServer(('127.0.0.1', 0), logRequests=False)
        self.rpc.register_function(lambda caller, topic, protos: [1, '', ['TCPROS', '127.0.0.1', port]], 'requestTopic')
        self.uri = f'http://127.0.0.1:{self.rpc.server_address[1]}/'
        self.reply = encode_header(
            {'callerid': '/garbage', 'md5sum': types.md5sum(typename), 'type': typename, 'topic': '/t'}
        )
        self.stream = stream
        self.sessions = 0
        threading.Thread(target=self.rpc.serve_forever, args=(0.1,), daemon=True).start()
        threading.Thread(target=self._serve, daemon=True).start()

    def _serve(self) -> None:
        while True:
            try:
                sock, _ = self.listener.accept()
            except OSError:
                return
            with sock:
                self.sessions += 1
                try:
                    read_header(sock)
                    sock.sendall(self.reply + self.stream)
                    sock.recv(1)  # until the subscriber hangs up
                except (HeaderError, OSError):
                    continue  # the subscriber hung up first (it reconnects or the test is over)

    def close(self) -> None:
        self.rpc.shutdown()
        self.rpc.server_close()
        self.listener.shutdown(socket.SHUT_RDWR)
        self.listener.close()


def test_corrupt_messages_and_frames_do_not_stop_the_subscriber(caplog: pytest.LogCaptureFixture) -> None:
    types = default_types()
    good = types.serialize(types.new('std_msgs/Float64MultiArray', data=np.array([1.0, 2.0])))
    corrupt = good[:-5]  # truncated payload: deserialisation fails
    absurd = struct.pack('<I', 0x7FFFFFFF)  # a frame that claims 2 GB
    pub = GarbagePublisher('std_msgs/Float64MultiArray', frame(good) + frame(corrupt) + frame(good) + absurd)
    got: list[Any] = []
    t = 'std_msgs/Float64MultiArray'
    sub = Subscription(
        '/t', t, types.md5sum(t), types.definition(t), '/us', lambda b: got.append(types.deserialize(b, t)), 10
    )
    try:
        sub.update_publishers([pub.uri])
        deadline = time.monotonic() + 10
        while pub.sessions < 2 and time.monotonic() < deadline:  # dropped on the absurd frame, then reconnected
            time.sleep(0.02)
    finally:
        sub.close()
        pub.close()
    assert pub.sessions >= 2
    assert [list(m.data) for m in got[:2]] == [[1.0, 2.0], [1.0, 2.0]]
    assert sub.errors >= 1
    assert 'callback failed' in caplog.text
