"""Progress display: rich bars on an interactive terminal, silent in CI or when piped."""

from __future__ import annotations

import os
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager


def interactive() -> bool:
    return sys.stderr.isatty() and not os.environ.get("CI")


@contextmanager
def task(description: str, total: int | None = None) -> Iterator[Callable[[int], None]]:
    """Yields ``update(done, total=None)``; a no-op unless the terminal is interactive."""
    if not interactive():
        yield lambda done, total=None: None
        return
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    with Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        TextColumn("{task.completed}"),
        TimeElapsedColumn(),
        transient=True,
    ) as p:
        tid = p.add_task(description, total=total)
        yield lambda done, total=None: p.update(
            tid, completed=done, total=total or p.tasks[0].total
        )
