"""Figures drawn by forked processes that were started before the figures' data existed.

Why: matplotlib's import (~0.4 s), its layout, text and rasterizing are single-threaded
Python. A report reads the fused log and computes its metrics (~1 s of an hour's log) before
it can draw. ``Painters`` forks the drawing processes first: one imports matplotlib while
this process reads and computes, and forks the others from itself (one import for all);
they receive the data once (pickled through a pipe) and take the next figure not yet
claimed until none is left, on every core. Figures named ``early`` are drawn from the data
given to ``early()`` (the log alone) while this process still computes what the others need
(the metrics): they are claimed first, the others once ``draw()`` has sent the rest. This
process never imports matplotlib unless a painter failed: the figures it left (a crash, a
builder that raised there) are drawn here afterwards, so an error in a builder reaches the
caller.

Forking is done only in a single-threaded process on Linux/macOS with more than one core: a
child forked beside other threads (a rich progress refresher, a batch worker's pool) could
inherit a lock one of them held. Otherwise everything is drawn here, in order.
"""

from __future__ import annotations

import os
import pickle
import threading
from collections.abc import Callable, Sequence
from pathlib import Path

# a figure: (name, builder(plt, *args) → matplotlib Figure or None when there is nothing to show)
Figure = tuple[str, Callable]

_UNCLAIMED, _WRITTEN, _EMPTY = 0, 1, 2


class Painters:
    """``with Painters(figures, load_plt, draw) as p: ...; paths = p.draw(args, out_dir)``.

    ``load_plt()`` imports and returns pyplot (called in each painter as soon as it is
    forked); ``draw(fig, path)`` writes one figure atomically. Leaving the block without
    ``draw`` (an error while the data were read) ends the painters. ``early``: names of
    figures whose builders need only the arguments ``p.early(args, out_dir)`` is given
    before ``draw``."""

    def __init__(
        self,
        figures: Sequence[Figure],
        load_plt: Callable,
        draw: Callable,
        processes: int | None = None,
        early: Sequence[str] = (),
    ):
        self.figures = list(figures)
        self._load_plt, self._draw = load_plt, draw
        n = len(self.figures)
        self._early = frozenset(i for i, (name, _) in enumerate(self.figures) if name in early)
        self._order = sorted(range(n), key=lambda i: i not in self._early)  # early ones first
        self._early_args: tuple | None = None
        cores = os.cpu_count() or 1
        k = min(processes or min(cores, 4), n)
        self._pids: list[int] = []
        self._pipes: list[int] = []  # write ends, one per painter
        self._status = None
        if k < 2 or cores < 2 or not hasattr(os, "fork") or threading.active_count() != 1:
            return
        import multiprocessing

        ctx = multiprocessing.get_context("fork")
        self._claim = ctx.Value("i", 0)
        self._status = ctx.Array("b", n, lock=False)
        # one painter is forked, imports pyplot, and forks the others from itself: the
        # import (~0.5 s of CPU) is done once, not once per painter, on a machine whose
        # second core is busy reading the log
        pipes = [os.pipe() for _ in range(k)]
        self._kids = ctx.Array("q", k, lock=False)  # the painters' pids, for the tests
        try:
            pid = os.fork()
        except OSError:
            pid = -1
        if pid == 0:  # the first painter: never returns
            for _, w in pipes:
                os.close(w)
            self._first(pipes)
        for r, w in pipes:
            os.close(r)
            if pid < 0:
                os.close(w)
        if pid > 0:
            self._pids = [pid]
            self._pipes = [w for _, w in pipes]
        else:
            self._status = None

    def __enter__(self) -> Painters:
        return self

    def __exit__(self, *exc) -> None:
        self._finish()

    def early(self, args: tuple, out_dir: Path) -> None:
        """The ``early`` figures may start, built with ``args`` into ``out_dir`` (the same
        directory ``draw`` is given); without painters they are drawn by ``draw``."""
        if self._pipes and self._early and self._early_args is None:
            self._early_args = args
            self._send(("early", args, str(out_dir)))

    def draw(self, args: tuple, out_dir: Path) -> dict[str, Path]:
        """Every figure built with ``args`` (the ``early`` ones with what ``early`` gave, if it
        was called) and written to ``out_dir/<name>.png``; returns name → path of those
        written, in the figures' order."""
        out_dir = Path(out_dir)
        status = self._status if self._status is not None else [_UNCLAIMED] * len(self.figures)
        if self._pipes:
            if self._early_args is None:
                self._send(("all", args, str(out_dir)))
            else:  # what the painters hold already is not sent again (the log: ~20 MB an hour)
                early = self._early_args
                same = tuple(k < len(early) and a is early[k] for k, a in enumerate(args))
                self._send(("rest", same, tuple(None if k else a for k, a in zip(same, args))))
            self._finish()
        plt = None
        for i, (name, builder) in enumerate(self.figures):
            if status[i] == _UNCLAIMED:  # no painters, or one that failed
                plt = plt or self._load_plt()
                status[i] = _one(plt, builder, args, out_dir / f"{name}.png", self._draw)
        return {
            name: out_dir / f"{name}.png"
            for i, (name, _) in enumerate(self.figures)
            if status[i] == _WRITTEN
        }

    def _send(self, message: tuple) -> None:
        data = pickle.dumps(message, protocol=pickle.HIGHEST_PROTOCOL)
        head = len(data).to_bytes(8, "little")
        for w in self._pipes:
            try:
                _write_all(w, head)
                _write_all(w, data)
            except OSError:
                pass  # that painter is gone (or done): its figures are drawn by ``draw``

    def _finish(self) -> None:
        """Close the pipes (a painter still waiting sees their end and leaves) and wait for
        every painter: none is left writing into the output directory."""
        for w in self._pipes:
            os.close(w)
        self._pipes = []
        for pid in self._pids:
            os.waitpid(pid, 0)
        self._pids = []

    def _first(self, pipes: list[tuple[int, int]]) -> None:
        """The first painter: pyplot imported, the other painters forked (they inherit it),
        its own figures drawn, the others waited for; then out."""
        kids: list[int] = []
        try:
            plt = self._load_plt()
        except BaseException:  # noqa: BLE001 - no painter then: the parent draws everything
            os._exit(1)
        self._kids[0] = os.getpid()
        for j in range(1, len(pipes)):
            try:
                pid = os.fork()
            except OSError:
                break
            if pid == 0:
                for i, (r, _) in enumerate(pipes):
                    if i != j:
                        os.close(r)
                self._paint(pipes[j][0], plt)
            self._kids[j] = pid
            kids.append(pid)
        for i, (r, _) in enumerate(pipes):
            if i:
                os.close(r)  # a sibling not forked: the parent's write fails, it draws them
        self._paint(pipes[0][0], plt, kids)

    def _paint(self, r: int, plt, kids: Sequence[int] = ()) -> None:
        """A painter's life: the data awaited, figures claimed until none is left (and the
        painters it forked waited for); then out, without the parent's exit handlers."""
        code = 0
        try:
            data = _read_msg(r)
            if data is not None:  # None: the report ended before drawing
                stage, args, out_dir = pickle.loads(data)
                first, rest = args, (None if stage == "early" else args)
                while (i := self._take()) is not None:
                    if i not in self._early and rest is None:
                        more = _read_msg(r)  # the rest of the data, when the parent has it
                        if more is None:
                            break
                        _, same, values = pickle.loads(more)
                        rest = tuple(
                            first[k] if s else v for k, (s, v) in enumerate(zip(same, values))
                        )
                    name, builder = self.figures[i]
                    use = first if i in self._early else rest
                    self._status[i] = _one(
                        plt, builder, use, Path(out_dir) / f"{name}.png", self._draw
                    )
            os.close(r)
        except BaseException:  # noqa: BLE001 - its figures stay unclaimed: the parent draws them
            code = 1
        for pid in kids:
            try:
                os.waitpid(pid, 0)
            except ChildProcessError:
                pass
        os._exit(code)

    def _take(self) -> int | None:
        with self._claim.get_lock():
            k = self._claim.value
            self._claim.value += 1
        return self._order[k] if k < len(self.figures) else None


def _one(plt, builder: Callable, args: tuple, path: Path, draw: Callable) -> int:
    fig = builder(plt, *args)
    if fig is None:
        return _EMPTY
    try:
        draw(fig, path)
    finally:
        plt.close(fig)
    return _WRITTEN


def _write_all(fd: int, data: bytes) -> None:
    view = memoryview(data)
    while view:
        view = view[os.write(fd, view) :]


def _read_exactly(fd: int, n: int) -> bytes | None:
    parts, got = [], 0
    while got < n:
        chunk = os.read(fd, min(n - got, 1 << 20))
        if not chunk:
            return None  # the parent closed the pipe first
        parts.append(chunk)
        got += len(chunk)
    return b"".join(parts)


def _read_msg(fd: int) -> bytes | None:
    """One message the parent sent (8-byte length, then the pickle), or None at the end."""
    head = _read_exactly(fd, 8)
    return None if head is None else _read_exactly(fd, int.from_bytes(head, "little"))
