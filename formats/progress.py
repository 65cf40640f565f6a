"""Progress bars for long library calls: tqdm on stderr, silent unless asked and on a TTY."""

from __future__ import annotations

import contextlib
import sys
from collections.abc import Iterator
from typing import Any


class _Silent:
    def update(self, n: int = 1) -> None:
        pass


@contextlib.contextmanager
def progress_bar(total: int, desc: str, *, enabled: bool, unit: str = "it") -> Iterator[Any]:
    """A tqdm bar when ``enabled`` and stderr is a terminal, else an object that ignores updates."""
    if not enabled or not sys.stderr.isatty():
        yield _Silent()
        return
    from tqdm import tqdm

    with tqdm(total=total, desc=desc, unit=unit, unit_scale=True, leave=False) as bar:
        yield bar
