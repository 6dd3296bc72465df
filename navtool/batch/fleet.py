"""A whole batch as one call (``navtool.batch(spec, out_dir)``): the logs run, their
thresholds and the baseline judged, the summary files written. ``navtool batch`` is this
function and its printout."""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path


@dataclass
class BatchResult:
    """``rows``: one dict per log in the spec's order (status, error, figures, labels);
    ``verdicts``: every threshold and baseline check (``summary.Verdict``); ``metrics``: the
    report metrics of each log processed, by id; ``paths``: the summary files written;
    ``exit_code``: 0 all pass, 1 a threshold failed, 2 some log could not be processed."""

    rows: list[dict]
    verdicts: list
    metrics: dict[str, dict] = field(default_factory=dict)
    paths: list[Path] = field(default_factory=list)
    exit_code: int = 0

    @property
    def failed(self) -> list:
        return [v for v in self.verdicts if v.failed]


def batch(
    spec: str | Path | Sequence[str | Path],
    out_dir: str | Path,
    engine: str = "local",
    jobs: int | None = None,
    *,
    force: bool = False,
    timeout_s: float | None = None,
    ray_address: str | None = None,
    task_memory_gb: float | None = None,
    fail_if: Sequence[str] = (),
    baseline: str | Path | None = None,
    max_regression_pct: float = 10.0,
    formats: Sequence[str] = ("junit", "markdown", "html"),
    on_row: Callable[[dict, int], None] | None = None,
) -> BatchResult:
    """Run calibrate → fuse → report on every log of ``spec`` (files, directories, globs or
    a TOML/CSV manifest, see ``navtool.batch.spec``), each in a worker process of its own, on
    a local pool (``jobs`` at a time, default: the cores) or as Ray tasks (``engine="ray"``).
    Logs whose inputs and options are unchanged are served from ``out_dir``'s cache unless
    ``force``. ``fail_if``: per log ``METRIC OP N``, fleet ``fleet.METRIC.median|max OP N``;
    ``baseline``: a previous batch's folder, a figure growing by ``max_regression_pct`` fails.
    ``on_row(row, n_logs)`` is called with each log's row as it finishes (progress). summary.json is
    always written (the cache, the next run's baseline), ``formats`` besides."""
    from navtool import __version__
    from navtool.batch.runner import run_batch
    from navtool.batch.spec import load_spec
    from navtool.batch.summary import (
        baseline_changes,
        check_thresholds,
        exit_code,
        validate,
        write_outputs,
    )
    from navtool.errors import ConfigError

    items = [str(spec)] if isinstance(spec, (str, Path)) else [str(s) for s in spec]
    for e in fail_if:
        validate(e)  # a malformed expression fails before any work
    if jobs is not None and jobs < 1:
        raise ConfigError(f"--jobs {jobs}: use 1 or more")
    todo = load_spec(items)
    for j in todo:
        for e in j.fail_if:
            validate(e)
    out = Path(out_dir)
    rows = run_batch(
        todo,
        str(out),
        engine,
        jobs,
        force,
        timeout_s,
        ray_address,
        task_memory_gb,
        None if on_row is None else (lambda r: on_row(r, len(todo))),
    )
    metrics = {}
    for r in rows:
        p = out / r["id"] / "metrics.json"
        if r["status"] == "ok" and p.exists():
            metrics[r["id"]] = json.loads(p.read_text())
    verdicts = check_thresholds(rows, list(fail_if), metrics)
    if baseline is not None:
        verdicts += baseline_changes(rows, Path(baseline), max_regression_pct)
    meta = {"navtool": __version__, "engine": engine, "spec": items, "fail_if": list(fail_if)}
    paths = write_outputs(rows, verdicts, out, meta, {"json", *formats})
    return BatchResult(rows, verdicts, metrics, paths, exit_code(rows, verdicts))
