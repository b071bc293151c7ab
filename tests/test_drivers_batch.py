"""drivers.batch: the batch path over a whole capture yields exactly what the stream decoder yields on the same
bytes read in the same chunks (frames, rejections with their offsets and bytes, every counter but the work counter
``scanned``): clean captures, hand-made damage, seeded random mutations; and the CLI's two paths print the same."""

from __future__ import annotations

import functools
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from drivers import batch, pathfinder, vn100
from drivers.framing import Rejected
from proc_control.output import jsonable

ROOT = Path(__file__).resolve().parents[1]
DECODERS = {'vn100': vn100.Vn100Decoder, 'pathfinder': pathfinder.PathfinderDecoder}


def line(item) -> object:
    """What the CLI prints for an item (rejections also compared on their bytes)."""
    text = json.dumps(jsonable(item.to_dict()), separators=(',', ':'), allow_nan=False, default=jsonable)
    return (text, item.raw) if isinstance(item, Rejected) else text


def stream(device: str, data: bytes, chunk: int) -> tuple[list, dict]:
    dec = DECODERS[device]()
    out = []
    for i in range(0, len(data), chunk):
        out += dec.feed(data[i : i + chunk])
    out += dec.flush()
    return [line(x) for x in out], dec.stats.to_dict()


def assert_same(device: str, data: bytes, chunk: int = batch.CHUNK) -> batch.BatchResult:
    want, want_stats = stream(device, data, chunk)
    result = batch.decode(device, data, chunk)
    got = [line(x) for x in result.items()]
    got_stats = result.stats.to_dict()
    del want_stats['scanned'], got_stats['scanned']
    assert got == want, (device, chunk)
    assert got_stats == want_stats
    assert [x for x in result.items(frames=False)] == [x for x in result.items() if isinstance(x, Rejected)]
    return result


# -- captures ------------------------------------------------------------------------------------------------------


def vn_frames(n: int, seed: int = 1) -> list[bytes]:
    rng = np.random.default_rng(seed)
    q = rng.normal(size=(n, 4))
    return [vn100.encode_binary({'common.time_startup': 0xFAFA00 + i, 'common.quaternion': tuple(q[i]),
                                 'common.angular_rate': (0.01, -0.02, 0.03), 'common.accel': (0.1, 0.2, -9.8)})
            for i in range(n)]  # fmt: skip


def pd4_frames(n: int, seed: int = 0) -> list[bytes]:
    # 0.125 m/s = 125 = 0x7D mm/s: a sync byte inside every payload
    return [pathfinder.encode_pd45(pathfinder.pd4_from_velocity((0.125, -0.001 * ((seed + i) % 300), 0.0),
                                                                (2, 2, 1.25, 2))) for i in range(n)]  # fmt: skip


@functools.cache
def vn_pool() -> tuple[bytes, ...]:
    return (
        *vn_frames(3),
        vn100.encode_binary({'imu.temp': 21.5, 'imu.pres': 101.3, 'attitude.ypr': (1.0, 2.0, 3.0)}),
        vn100.encode_vnqmr((0.1, 0.2, 0.3, 0.9), (1, 0, 0), (0, 0, -9.81), (0.01, 0.02, 0.03)),
        vn100.encode_ascii('VNYPR', [10.0, -2.0, 0.5], checksum='crc'),
        vn100.encode_error(3),
    )


@functools.cache
def pd_pool() -> tuple[bytes, ...]:
    ext = pathfinder.Pd5Extra(35, 12, 100, -200, 9000, (1, 2, 3, 4), (5, 6, 7, 8))
    return (
        *pd4_frames(3),
        pathfinder.encode_pd45(pathfinder.pd4_from_velocity((0.1, 0.1, 0.0), pd5=ext)),
        pathfinder.encode_pd0(bottom=pathfinder.bottom_from_velocity((0.2, 0.1, 0.0), (2,) * 4)),
        pathfinder.encode_pd6_line('BI', [24, -6, -20, -4, 'A']),
    )


POOLS = {'vn100': vn_pool, 'pathfinder': pd_pool}
MAIN = {'vn100': vn_frames, 'pathfinder': pd4_frames}
SYNCS = [b'\xfa', b'$', b'\x7d', b'\x7f\x7f', b':', b'\n', b'\xfa\x01', b'\x7d\x00\x2d\x00']


@pytest.mark.parametrize('device', sorted(DECODERS))
@pytest.mark.parametrize('chunk', [batch.CHUNK, 4096, 61])
def test_clean_capture_is_one_block_with_the_stream_decoders_values(device, chunk):
    frames = MAIN[device](1000)
    data = b''.join(frames)
    result = assert_same(device, data, chunk)
    (block,) = result.segments
    assert isinstance(block, batch.Block) and len(block.starts) == 1000 and result.stats.frames == 1000
    # the structured array holds the values the driver's own unpacking gives, frame by frame
    values = block.fmt.arrays(data, block.starts)
    objects = list(result.items())
    if device == 'vn100':
        assert values['v0'].tolist() == [o.fields['common.time_startup'] for o in objects]
        assert values['v4'].astype(float).tolist() == [o.fields['common.quaternion'][3] for o in objects]
    else:
        assert values['v5'].tolist() == [o.velocity[1] for o in objects]
        assert values['v10'].tolist() == [o.ranges[2] for o in objects]


@pytest.mark.parametrize('device', sorted(DECODERS))
def test_damage_by_hand(device):
    frames = MAIN[device](400)
    other = POOLS[device]()
    f = frames[0]
    bad_crc = bytearray(frames[5])
    bad_crc[-1] ^= 0x40
    parts = [
        b'\x00garbage' + b''.join(frames[:50]),
        bytes(bad_crc),  # bad checksum
        f[: len(f) // 2],  # truncated, then a frame
        b''.join(frames[50:120]),
        b''.join(other),  # the other frame types of the device
        b''.join(frames[120:200]),
        b'\xfa\x7d\x7f\x7f$:' * 30,  # sync bytes without frames
        b'$VNQMR,' + b'1' * 700,  # an ASCII line without end of line, then binary frames
        b''.join(frames[200:400]),
        f[:-3],  # cut at the end of the capture
    ]
    data = b''.join(parts)
    for chunk in (batch.CHUNK, 1000, 97, 7):
        result = assert_same(device, data, chunk)
        assert result.stats.bad_checksums >= 1 and result.stats.truncated >= 1 and result.stats.garbage_bytes > 0
        assert sum(len(b.starts) for b in result.blocks()) > 300  # most frames went through the batch path


def mutated(rng: np.random.Generator, device: str) -> bytes:
    pool = POOLS[device]()
    main = MAIN[device](int(rng.integers(1, 60)), int(rng.integers(1 << 30)))
    parts: list[bytes] = []
    for frame in main:
        r = rng.random()
        if r < 0.08:
            parts.append(pool[int(rng.integers(len(pool)))])
        elif r < 0.12:
            parts.append(SYNCS[int(rng.integers(len(SYNCS)))])
        elif r < 0.15:
            parts.append(rng.integers(0, 256, int(rng.integers(1, 80)), dtype=np.uint8).tobytes())
        parts.append(frame)
    data = bytearray(b''.join(parts))
    for _ in range(int(rng.integers(0, 4))):
        op = rng.random()
        p = int(rng.integers(len(data) + 1))
        if op < 0.4 and len(data):
            data[min(p, len(data) - 1)] ^= 1 << int(rng.integers(8))
        elif op < 0.6:
            del data[p : p + int(rng.integers(1, 60))]
        elif op < 0.8:
            data[p:p] = SYNCS[int(rng.integers(len(SYNCS)))]
        else:
            del data[p:]
    return bytes(data)


def run_mutations(device: str, cases: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    for _ in range(cases):
        data = mutated(rng, device)
        chunk = int(rng.choice([batch.CHUNK, 512, 100, 33, 5]))
        assert_same(device, data, chunk)


@pytest.mark.parametrize('device', sorted(DECODERS))
def test_seeded_mutations(device):
    run_mutations(device, 1000, 17)


@pytest.mark.slow
@pytest.mark.parametrize('device', sorted(DECODERS))
def test_seeded_mutations_long(device):
    run_mutations(device, 50_000, 18)


def test_other_inputs_fall_back_to_the_stream_decoder():
    assert batch.decode('vn100', b'').segments == [] and batch.decode('vn100', b'').stats.frames == 0
    for device, data in (('vn100', b''.join(vn_pool()[4:]) * 3), ('pathfinder', pd_pool()[-1] * 5)):
        result = assert_same(device, data)
        assert result.blocks() == []
    with pytest.raises(batch.BatchError, match='no numpy type'):
        batch.struct_dtype('<3s')


def cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, '-m', 'drivers', 'decode', *args], cwd=ROOT, capture_output=True,
                          timeout=60, check=False)  # fmt: skip


def test_cli_batch_and_streaming_print_the_same(tmp_path):
    rng = np.random.default_rng(3)
    data = b''.join(mutated(rng, 'pathfinder') for _ in range(40)) + b''.join(pd4_frames(2000))
    path = tmp_path / 'dvl.bin'
    path.write_bytes(data)
    fast = cli('pathfinder', str(path), '--stats')
    slow = cli('pathfinder', str(path), '--stats', '--streaming')
    assert fast.returncode == slow.returncode == 0 and fast.stderr == slow.stderr == b''
    a, b = fast.stdout.decode().splitlines(), slow.stdout.decode().splitlines()
    assert a[:-1] == b[:-1] and len(a) > 2000
    sa, sb = json.loads(a[-1])['stats'], json.loads(b[-1])['stats']
    del sa['scanned'], sb['scanned']
    assert sa == sb and sa['frames'] > 2000 and sa['bad_checksums'] + sa['malformed'] > 0
    only = cli('pathfinder', str(path), '--no-frames', '--no-garbage', '--stats').stdout.decode().splitlines()
    rejected = [x for x in b[:-1] if 'type' not in json.loads(x) and json.loads(x)['kind'] != 'garbage']
    assert only[:-1] == rejected and json.loads(only[-1])['stats']['frames'] == sa['frames']


def test_cli_a_fifo_named_as_file_is_streamed(tmp_path):
    """A live source named as FILE (a FIFO here, a serial device in use) is decoded as it comes, a read at a time,
    not read to its end first."""
    import os
    import threading

    fifo = tmp_path / 'imu.fifo'
    os.mkfifo(fifo)
    data = b''.join(vn_frames(1300))  # more than one 64 KiB read
    proc = subprocess.Popen([sys.executable, '-m', 'drivers', 'decode', 'vn100', str(fifo)], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)  # fmt: skip
    with open(fifo, 'wb') as writer:
        writer.write(data)
        writer.flush()
        got: list[bytes] = []
        reader = threading.Thread(target=lambda: got.append(proc.stdout.readline()), daemon=True)
        reader.start()
        reader.join(30)
        first = list(got)  # read while the writer still holds the FIFO open
    proc.communicate(timeout=30)
    assert first and json.loads(first[0])['type'] == 'binary'
