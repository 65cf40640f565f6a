"""Progress of long library calls: the one callback type, and tqdm bars for the CLI.

Every long library call takes ``progress``: a :class:`Progress`, called with one
:class:`ProgressEvent` at a time. An event *is* its message (a ``str``), so a
callback that prints or collects messages (``print``, ``list.append``) works
unchanged; counting callbacks read ``event.advance`` (units finished since the
last event: rows, steps, materials), ``event.total`` and ``event.value`` (the
figure of merit so far, e.g. kappa). Bars (:func:`progress_bar`) are drawn on
stderr, only when asked and on a terminal.
"""

from __future__ import annotations

import contextlib
import sys
from collections.abc import Iterator
from typing import Any, Protocol


class ProgressEvent(str):
    """One progress report: its message, with the counts a bar needs.

    Parameters
    ----------
    message
        What happened, e.g. ``"step 450: kappa 12.3"``.
    advance
        Units finished since the previous event (0: none).
    total
        Units of the whole call, where known.
    value
        A figure of merit so far (kappa, relative error), where there is one.
    part
        Index of the part of the work the event is about (e.g. a channel group).

    Examples
    --------
    >>> ev = ProgressEvent("rows 0:16", advance=16, total=64)
    >>> ev, ev.advance, ev.total
    ('rows 0:16', 16, 64)
    """

    advance: int
    total: int | None
    value: float | None
    part: int | None

    def __new__(
        cls,
        message: str,
        *,
        advance: int = 0,
        total: int | None = None,
        value: float | None = None,
        part: int | None = None,
    ) -> ProgressEvent:
        event = super().__new__(cls, message)
        event.part = None if part is None else int(part)
        event.advance = int(advance)
        event.total = None if total is None else int(total)
        event.value = None if value is None else float(value)
        return event


class Progress(Protocol):
    """The signature of every ``progress`` callback: ``progress(event) -> None``."""

    def __call__(self, event: ProgressEvent, /) -> None:
        """Receive one :class:`ProgressEvent`."""


def notify(progress: Progress | None, message: str, **counts: Any) -> None:
    """Call ``progress`` (if any) with a :class:`ProgressEvent` of ``message`` and ``counts``."""
    if progress is not None:
        progress(ProgressEvent(message, **counts))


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
