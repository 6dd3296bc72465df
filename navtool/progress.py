"""Progress: rich bars on an interactive terminal (silent in CI or when piped), and the same
events for a caller that listens (a notebook, a pipeline's own logger)::

    with navtool.progress.listen(lambda what, done, total, state: print(what, state)):
        navtool.fuse(navtool.load("drive.mcap"))

``state`` is "start", "update" or "end"; ``done``/``total`` are counts (``total`` None when
not known).
"""

from __future__ import annotations

import os
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager

Listener = Callable[[str, int, "int | None", str], None]
_listeners: list[Listener] = []


def interactive() -> bool:
    return sys.stderr.isatty() and not os.environ.get("CI")


@contextmanager
def listen(fn: Listener) -> Iterator[None]:
    """Call ``fn(description, done, total, state)`` for every task while in the block."""
    _listeners.append(fn)
    try:
        yield
    finally:
        _listeners.remove(fn)


def _tell(what: str, done: int, total: int | None, state: str) -> None:
    for fn in list(_listeners):
        fn(what, done, total, state)


@contextmanager
def task(description: str, total: int | None = None) -> Iterator[Callable[..., None]]:
    """Yields ``update(done, total=None)``: a rich bar when the terminal is interactive, the
    listeners' events always."""
    n = {"total": total, "done": 0}

    def told(done: int, total: int | None = None) -> None:
        n["done"], n["total"] = done, total or n["total"]
        _tell(description, done, n["total"], "update")

    _tell(description, 0, total, "start")
    try:
        if not interactive():
            yield told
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

            def update(done: int, total: int | None = None) -> None:
                told(done, total)
                p.update(tid, completed=done, total=n["total"])

            yield update
    finally:
        _tell(description, n["done"], n["total"], "end")
