"""Copy a recording into another container (.bag <-> .mcap), compression, topic and time window.

Messages are copied as raw bytes with the connection data stored in the source (type, md5sum, full definition,
latching, callerid), so types this project does not know pass through unchanged. A damaged source is copied up
to the damage and the output is still a complete, indexed file.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from bag_tools.decoding import Decoder
from bag_tools.reader import open_reader
from bag_tools.writer import BAG_COMPRESSIONS, MCAP_COMPRESSIONS, BagWriter, ConnectionInfo, container_of
from proc_control.messages import MessageTypes


class ConvertError(Exception):
    """The conversion was refused (same file, bad window, unknown topics); nothing was written."""


@dataclass
class ConvertResult:
    """What a conversion wrote: message counts per topic, topics passed through undecoded, damage, notes."""

    source: str
    output: str
    compression: str
    messages: int = 0
    per_topic: dict[str, int] = field(default_factory=dict)
    passed_through: dict[str, str] = field(default_factory=dict)  # topic -> why it was not decodable
    damage: str | None = None
    notes: list[str] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


def default_compression(source_compression: str, out: Path) -> str:
    allowed = BAG_COMPRESSIONS if container_of(out) == 'bag' else MCAP_COMPRESSIONS
    return source_compression if source_compression in allowed else 'none'


def convert(
    src: str | Path,
    out: str | Path,
    types: MessageTypes,
    compression: str | None = None,
    topics: Iterable[str] | None = None,
    start: float | None = None,
    end: float | None = None,
    progress: Callable[[int], None] | None = None,
) -> ConvertResult:
    """``start``/``end``: seconds from the first message of the source (end exclusive)."""
    src, out = Path(src), Path(out)
    if out.exists() and src.exists() and out.resolve() == src.resolve():
        raise ConvertError(f'{out}: output is the input file; the input is never modified')
    if start is not None and end is not None and end <= start:
        raise ConvertError(f'--end {end} must be after --start {start}')
    container_of(out)
    with open_reader(src) as reader:
        comp = compression or default_compression(reader.compression, out)
        wanted = None if topics is None else set(topics)
        if wanted is not None:
            missing = wanted - {c.topic for c in reader.connections.values()}
            if missing:
                raise ConvertError(f'{src}: no such topic(s): {", ".join(sorted(missing))}')
        checks = Decoder(types, reader.connections).checks
        result = ConvertResult(str(src), str(out), comp)
        t0 = _first_time(reader)
        lo = None if start is None or t0 is None else t0 + round(start * 1e9)
        hi = None if end is None or t0 is None else t0 + round(end * 1e9)
        out_ids: dict[int, int] = {}
        infos: dict[ConnectionInfo, int] = {}
        with BagWriter(out, comp) as writer:
            for n, (t_ns, cid, data) in enumerate(reader.messages(wanted, lo, hi), 1):
                oid = out_ids.get(cid)
                if oid is None:
                    info = reader.connections[cid]
                    check = checks.get(cid)
                    if check is None:  # connection first seen inside a chunk of an unindexed bag
                        check = Decoder(types, {cid: info}).checks[cid]
                    if not info.md5sum:
                        info = replace(info, md5sum=check.md5_file)
                    if check.status not in ('current', 'file-definition'):
                        result.passed_through[info.topic] = check.detail
                    oid = infos.get(info)
                    if oid is None:
                        oid = infos[info] = writer.add_connection(info)
                    out_ids[cid] = oid
                writer.write(oid, t_ns, data)
                topic = reader.connections[cid].topic
                result.per_topic[topic] = result.per_topic.get(topic, 0) + 1
                if progress is not None and n % 1000 == 0:
                    progress(1000)
            result.messages = writer.count
        result.damage = reader.damage
        result.notes = list(reader.notes)
    return result


def _first_time(reader: Any) -> int | None:
    for t_ns, _, _ in reader.messages():
        return t_ns
    return None
