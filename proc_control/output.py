"""What a command writes: files written atomically, and one JSON sanitiser.

``write_atomic`` writes a temporary file in the destination's folder, flushes it to disk and renames it onto the
destination: a crash or an exception never leaves a half-written file under the final name, and a reader (a
resumed campaign, another process) sees either the old file or the new one. ``temp_path`` is that temporary name,
for writers that stream (the bag writer). ``jsonable`` turns what the project's objects hold (numpy arrays and
scalars, bytes, dataclasses, messages) into plain JSON values.
"""

from __future__ import annotations

import math
import os
import secrets
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np


def temp_path(path: Path) -> Path:
    """A unique hidden name beside ``path`` (same folder, so the final rename is atomic)."""
    return path.with_name(f'.{path.name}.{os.getpid()}.{secrets.token_hex(4)}.part')


def write_atomic(path: str | Path, data: bytes | str) -> Path:
    """Write ``data`` (str: UTF-8) to ``path`` atomically (see the module docstring); returns ``path``."""
    path = Path(path)
    tmp = temp_path(path)
    raw = data.encode('utf-8') if isinstance(data, str) else data
    try:
        with open(tmp, 'xb') as fh:
            fh.write(raw)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def jsonable(obj: Any) -> Any:
    """Plain JSON values: NaN/inf -> None, bytes -> hex, numpy -> lists and numbers, mappings, sequences and
    dataclasses (messages) -> dicts and lists of their fields; anything else -> its str."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, (bool, int, str)) or obj is None:
        return obj
    if isinstance(obj, (bytes, bytearray)):
        return bytes(obj).hex()
    if isinstance(obj, np.ndarray):
        return [jsonable(v) for v in obj.tolist()]
    if isinstance(obj, np.generic):
        return jsonable(obj.item())
    if isinstance(obj, Mapping):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    fields = getattr(obj, '__dataclass_fields__', None)
    if fields is not None:
        return {name: jsonable(getattr(obj, name)) for name in fields if not name.startswith('__')}
    return str(obj)
