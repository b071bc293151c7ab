"""A tqdm progress bar on an interactive terminal only (never in pipes, logs or --json runs)."""

from __future__ import annotations

import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager


@contextmanager
def progress_bar(
    desc: str, total: float | None, enabled: bool = True, unit: str = 'msg'
) -> Iterator[Callable[[float], None]]:
    """Yields ``update(n)``; a no-op unless stderr is a terminal and ``enabled``."""
    if not (enabled and sys.stderr.isatty()):
        yield lambda n: None
        return
    from tqdm import tqdm

    with tqdm(total=total, desc=desc, unit=unit, file=sys.stderr, leave=False, dynamic_ncols=True) as bar:
        yield bar.update
