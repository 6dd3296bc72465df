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
    from navtool.batch.fleet import batch as run
    from navtool.progress import task

    formats = [
        k for k, on in (("junit", junit_out), ("markdown", markdown_out), ("html", html_out)) if on
    ] or ["junit", "markdown", "html"]
    with task("batch", total=None) as update:
        done = []

        def on_row(r, n):
            done.append(r)
            update(len(done), total=n)
            if not sys.stderr.isatty():
                tag = "cached" if r.get("cached") else f"{r.get('wall_s', 0):.1f} s"
                why = f" — {r['error']}" if r.get("error") else ""
                echo(f"  {r['id']}: {r['status']} ({tag}){why}")

        res = run(
            spec, output, engine, jobs, force=force, timeout_s=timeout, ray_address=ray_address,
            task_memory_gb=task_memory_gb, fail_if=fail_if or (), baseline=baseline,
            max_regression_pct=max_regression, formats=formats, on_row=on_row,
        )  # fmt: skip
    rows = res.rows
    ok = sum(r["status"] == "ok" for r in rows)
    cached = sum(bool(r.get("cached")) for r in rows)
    n_failed = len(res.failed)
    echo(f"{ok}/{len(rows)} logs processed ({cached} from the cache), {n_failed} checks failed")
    for v in res.failed:
        val = "none" if v.value is None else f"{v.value:.4g}"
        echo(f"  FAIL {v.log}: {v.name} (value {val}) {v.note}")
    for r in rows:
        if r["status"] != "ok":
            echo(f"  {r['status'].upper()} {r['id']}: {r['error']}")
    echo("wrote " + ", ".join(str(p) for p in res.paths))
    sys.exit(res.exit_code)
