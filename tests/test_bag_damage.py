"""Damaged recordings (issue 19 items 4 and 7): what was lost is reported and the exit code says so.

The sources are real files: SONIA's 2017 recording (written by rosbag on the robot) and its MCAP conversion by this
project; the salvaged outputs are checked by the real ``rosbag info``.
"""

from __future__ import annotations

import json
import re
import struct
import subprocess
import sys
from pathlib import Path

import pytest
from mcap.data_stream import ReadDataStream
from mcap.reader import make_reader
from mcap.records import Chunk, Message
from mcap.stream_reader import breakup_chunk

from bag_tools.reader import open_reader
from conftest import LEGACY_BAG

pytestmark = pytest.mark.skipif(not LEGACY_BAG.exists(), reason=f'legacy recording not found at {LEGACY_BAG}')
TOTAL = 4977  # messages in the legacy recording


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, '-m', 'bag_tools', *args], capture_output=True, text=True, timeout=120)


@pytest.fixture(scope='module')
def mcap_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp('mcap') / 'legacy.mcap'
    proc = _cli('convert', str(LEGACY_BAG), str(out))
    assert proc.returncode == 0, proc.stderr
    return out


def _chunks(path: Path) -> list:
    """The chunk indexes and, per chunk, its message count, read with the mcap library itself."""
    with path.open('rb') as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        chunks = sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)
        out = []
        for ci in chunks:
            f.seek(ci.chunk_start_offset + 9)
            chunk = Chunk.read(ReadDataStream(f))
            out.append((ci, sum(isinstance(r, Message) for r in breakup_chunk(chunk, validate_crc=True))))
    return out


def _rosbag_count(path: Path) -> int:
    check = subprocess.run(['rosbag', 'info', str(path)], capture_output=True, text=True, timeout=60)
    assert check.returncode == 0, check.stderr
    return int(re.search(r'^messages:\s+(\d+)$', check.stdout, re.M).group(1))


@pytest.mark.parametrize('how', ['zeroed', 'crc'])
def test_mcap_damaged_chunk_is_reported_with_what_was_lost(
    ros1: str, mcap_file: Path, tmp_path: Path, how: str
) -> None:
    chunks = _chunks(mcap_file)
    assert len(chunks) >= 3 and sum(n for _, n in chunks) == TOTAL
    ci, lost = chunks[1]
    data = bytearray(mcap_file.read_bytes())
    if how == 'zeroed':  # issue 19: a zeroed chunk gave exit 0 and no damage, its 1 429 messages gone
        data[ci.chunk_start_offset : ci.chunk_start_offset + ci.chunk_length] = bytes(ci.chunk_length)
    else:  # one flipped byte in the chunk's records: only the CRC can tell
        data[ci.chunk_start_offset + ci.chunk_length // 2] ^= 0x20
    bad = tmp_path / 'bad.mcap'
    bad.write_bytes(bytes(data))
    proc = _cli('info', str(bad), '--json')
    assert proc.returncode == 1, proc.stderr
    info = json.loads(proc.stdout)
    assert info['messages'] == TOTAL - lost
    assert f'damaged chunk 2 at byte {ci.chunk_start_offset}' in info['damage']
    assert f'{lost} messages lost (/proc_navigation/odom)' in info['damage']
    assert f'{TOTAL - lost} of the {TOTAL} messages the summary counts were read' in info['damage']
    assert ('CRC' in info['damage']) == (how == 'crc')
    out = tmp_path / 'salvaged.bag'
    proc = _cli('convert', str(bad), str(out))
    assert proc.returncode == 1 and f'{lost} messages lost' in proc.stderr
    assert _rosbag_count(out) == TOTAL - lost  # every other chunk copied, checked by the real rosbag


def test_mcap_with_every_chunk_damaged_is_unusable(mcap_file: Path, tmp_path: Path) -> None:
    data = bytearray(mcap_file.read_bytes())
    for ci, _ in _chunks(mcap_file):
        data[ci.chunk_start_offset : ci.chunk_start_offset + ci.chunk_length] = bytes(ci.chunk_length)
    bad = tmp_path / 'bad.mcap'
    bad.write_bytes(bytes(data))
    proc = _cli('info', str(bad))
    assert proc.returncode == 2 and 'damaged before its first message' in proc.stderr
    out = tmp_path / 'out.bag'
    proc = _cli('convert', str(bad), str(out))
    assert proc.returncode == 2 and 'damaged before its first message' in proc.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ['bad.mcap']  # no output, no temporary file


def test_truncated_bag_counts_the_messages_read_before_the_damage(ros1: str, tmp_path: Path) -> None:
    # issue 19 item 7: the message said "0 messages read before it" when 1 046 were (the chunk merge's look-ahead)
    cut = tmp_path / 'cut.bag'
    cut.write_bytes(LEGACY_BAG.read_bytes()[:2_000_000])
    with open_reader(cut) as reader:
        delivered = sum(1 for _ in reader.messages())
        damage = reader.damage
    assert 0 < delivered < TOTAL
    assert f'; {delivered} messages read before it, last at t=' in damage
    proc = _cli('info', str(cut), '--json')
    assert proc.returncode == 1
    assert json.loads(proc.stdout)['messages'] == delivered
    out = tmp_path / 'salvaged.bag'
    proc = _cli('convert', str(cut), str(out))
    assert proc.returncode == 1 and f'{delivered} messages read before it' in proc.stderr
    assert _rosbag_count(out) == delivered


def test_bag_damaged_before_its_first_message_is_exit_2_and_no_output(tmp_path: Path) -> None:
    # issue 19 item 7: exit 1 and an empty output file before
    cut = tmp_path / 'cut.bag'
    cut.write_bytes(LEGACY_BAG.read_bytes()[:5000])  # the bag header and the start of the first chunk
    proc = _cli('info', str(cut))
    assert proc.returncode == 2, proc.stdout
    assert 'damaged before its first message' in proc.stderr and 'Traceback' not in proc.stderr
    out = tmp_path / 'out.mcap'
    proc = _cli('convert', str(cut), str(out))
    assert proc.returncode == 2 and 'damaged before its first message' in proc.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ['cut.bag']


def _index_records(data: bytes) -> list[tuple[int, dict[bytes, bytes], int, int]]:
    """(position, header fields, data position, data length) of the records of a bag's index section."""

    def record(pos: int) -> tuple[dict[bytes, bytes], int, int]:
        (hlen,) = struct.unpack_from('<I', data, pos)
        fields, p = {}, pos + 4
        while p < pos + 4 + hlen:
            (n,) = struct.unpack_from('<I', data, p)
            name, _, value = data[p + 4 : p + 4 + n].partition(b'=')
            fields[name] = value
            p += 4 + n
        (dlen,) = struct.unpack_from('<I', data, p)
        return fields, p + 4, dlen

    header, _, _ = record(13)  # after '#ROSBAG V2.0\n'
    pos = struct.unpack('<Q', header[b'index_pos'])[0]
    out = []
    while pos < len(data):
        fields, dpos, dlen = record(pos)
        out.append((pos, fields, dpos, dlen))
        pos = dpos + dlen
    return out


def test_bag_chunk_count_against_its_index(tmp_path: Path) -> None:
    data = bytearray(LEGACY_BAG.read_bytes())
    infos = [r for r in _index_records(bytes(data)) if r[1][b'op'] == b'\x06']  # chunk info records
    _, fields, dpos, _ = infos[1]
    chunk_pos = struct.unpack('<Q', fields[b'chunk_pos'])[0]
    listed = struct.unpack_from('<I', data, dpos + 4)[0] + 1
    struct.pack_into('<I', data, dpos + 4, listed)  # the index now counts one message more than chunk 2 holds
    bad = tmp_path / 'miscounted.bag'
    bad.write_bytes(bytes(data))
    proc = _cli('info', str(bad), '--json')
    assert proc.returncode == 1, proc.stderr
    info = json.loads(proc.stdout)
    assert info['messages'] == TOTAL  # every record still read
    assert f'chunk 2 at byte {chunk_pos} holds {listed - 1} messages, its index entry lists {listed}' in info['damage']
