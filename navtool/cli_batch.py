"""``navtool batch``: calibrate → fuse → report over many logs (see navtool/batch)."""

from __future__ import annotations

import sys
from pathlib import Path

import typer

from navtool.cli_common import app, echo


@app.command()
def batch(
    spec: list[str] = typer.Argument(
        ..., help="log files, directories, globs, or a manifest (.toml / .csv with 'path')"
    ),
    output: Path = typer.Option(..., "-o", "--output", help="folder: one sub-folder per log"),
    jobs: int = typer.Option(None, "--jobs", "-j", help="logs at a time (default: cores)"),
    engine: str = typer.Option("local", "--engine", help="local | ray"),
    ray_address: str = typer.Option(
        None, "--ray-address", help="Ray cluster (default $RAY_ADDRESS, else a local Ray)"
    ),
    task_memory_gb: float = typer.Option(
        None, "--task-memory-gb", help="memory one log's task declares to Ray (default: from size)"
    ),
    timeout: float = typer.Option(
        None, "--timeout", help="s per log; a log over it is an error row"
    ),
    fail_if: list[str] = typer.Option(
        None, "--fail-if", help="per log: METRIC OP N; fleet: fleet.METRIC.median|max OP N"
    ),
    baseline: Path = typer.Option(None, "--baseline", help="a previous batch's output folder"),
    max_regression: float = typer.Option(10.0, "--max-regression", help="percent"),
    json_out: bool = typer.Option(False, "--json", help="write summary.json (always written)"),
    junit_out: bool = typer.Option(False, "--junit", help="write junit.xml"),
    markdown_out: bool = typer.Option(False, "--markdown", help="write summary.md"),
    html_out: bool = typer.Option(False, "--html", help="write index.html + tracks.png"),
    force: bool = typer.Option(False, "--force", help="recompute logs served from the cache"),
) -> None:
    """Run calibrate → fuse → report on every log; one summary; exit 0 all pass, 1 a
    threshold failed, 2 some log could not be processed."""
    from navtool import __version__
    from navtool.batch import load_spec, run_batch
    from navtool.batch.summary import (
        baseline_changes,
        check_thresholds,
        exit_code,
        validate,
        write_outputs,
    )
    from navtool.errors import ConfigError
    from navtool.progress import task

    for e in fail_if or []:
        validate(e)  # a malformed expression fails before any work
    if jobs is not None and jobs < 1:
        raise ConfigError(f"--jobs {jobs}: use 1 or more")
    todo = load_spec(spec)
    for j in todo:
        for e in j.fail_if:
            validate(e)
    formats = {
        k for k, on in (("junit", junit_out), ("markdown", markdown_out), ("html", html_out)) if on
    } or {"junit", "markdown", "html"}
    formats.add("json")  # the cache, the baseline of the next run
    done = []
    with task(f"batch: {len(todo)} logs", total=len(todo)) as update:

        def on_row(r):
            done.append(r)
            update(len(done))
            if not sys.stderr.isatty():
                tag = "cached" if r.get("cached") else f"{r.get('wall_s', 0):.1f} s"
                why = f" — {r['error']}" if r.get("error") else ""
                echo(f"  {r['id']}: {r['status']} ({tag}){why}")

        rows = run_batch(
            todo, str(output), engine, jobs, force, timeout, ray_address, task_memory_gb, on_row
        )
    metrics = {}
    import json

    for r in rows:
        p = output / r["id"] / "metrics.json"
        if r["status"] == "ok" and p.exists():
            metrics[r["id"]] = json.loads(p.read_text())
    verdicts = check_thresholds(rows, list(fail_if or []), metrics)
    if baseline is not None:
        verdicts += baseline_changes(rows, baseline, max_regression)
    meta = {"navtool": __version__, "engine": engine, "spec": list(spec), "fail_if": fail_if or []}
    paths = write_outputs(rows, verdicts, output, meta, formats)
    ok = sum(r["status"] == "ok" for r in rows)
    cached = sum(bool(r.get("cached")) for r in rows)
    failed = [v for v in verdicts if v.failed]
    echo(f"{ok}/{len(rows)} logs processed ({cached} from the cache), {len(failed)} checks failed")
    for v in failed:
        val = "none" if v.value is None else f"{v.value:.4g}"
        echo(f"  FAIL {v.log}: {v.name} (value {val}) {v.note}")
    for r in rows:
        if r["status"] != "ok":
            echo(f"  {r['status'].upper()} {r['id']}: {r['error']}")
    echo("wrote " + ", ".join(str(p) for p in paths))
    sys.exit(exit_code(rows, verdicts))
