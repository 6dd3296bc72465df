"""Run the logs of a batch: the cache, one worker process per log, its row, and the engines
(a local pool of worker processes, or Ray tasks on a cluster).

Each log runs in ``python -m navtool.batch.worker`` (its own interpreter: a crash, an
out-of-memory kill or a timeout ends that log only). Both engines start the same worker with
the same arguments, so their outputs are the same files. A log's row is written last and
atomically (``OUTDIR/<id>/row.json``) with the cache key: the content hash of every input,
configuration, calibration and mapping file, the job's settings and the navtool version. A
row with the same key is served from the cache; an interrupted batch therefore resumes where
it stopped.
"""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path

from navtool.batch.spec import LogJob
from navtool.errors import ConfigError

ROW_VERSION = 1
# a failure that may not recur (killed, timed out) is not served from the cache
_TRANSIENT = ("timeout", "crashed")


def _hash_path(h, p: Path) -> None:
    files = sorted(q for q in p.rglob("*") if q.is_file()) if p.is_dir() else [p]
    for f in files:
        h.update(str(f.relative_to(p) if p.is_dir() else f.name).encode())
        with f.open("rb") as fh:
            while chunk := fh.read(1 << 22):
                h.update(chunk)


def cache_key(job: LogJob) -> str:
    """Content hash of what the log's result depends on (labels excluded)."""
    from navtool import __version__

    h = hashlib.blake2b(digest_size=16)
    d = job.as_dict()
    d.pop("labels")
    d.pop("fail_if")  # evaluated on the metrics afterwards: no recomputation needed
    h.update(json.dumps({"job": d, "navtool": __version__, "row": ROW_VERSION}).encode())
    paths = [*job.inputs, job.config, job.calib, *(s for _, s in job.calibrate)]
    if job.mapping and Path(job.mapping).is_file():
        paths.append(job.mapping)
    for p in paths:
        if p and Path(p).exists():
            _hash_path(h, Path(p))
    return h.hexdigest()


def _atomic_json(path: Path, obj) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(obj, indent=1, default=str))
    os.replace(tmp, path)


def _error_line(stderr: str) -> str:
    lines = [ln for ln in stderr.splitlines() if ln.startswith("navtool: ")]
    if not lines:
        return (stderr.strip().splitlines() or [""])[-1]
    ln = lines[-1][len("navtool: ") :]
    return ln[len("error: ") :] if ln.startswith("error: ") else ln


def _figures(m: dict) -> dict:
    """The fleet row's figures from a log's metrics.json (None where the log has none)."""
    f = m.get("fused") or {}
    out = f.get("outage") or {}
    drift = out.get("drift_pct") if isinstance(out.get("drift_pct"), dict) else {}
    hz = f.get("horizontal_outside_outages") or f.get("horizontal") or {}
    cons = f.get("consistency") or {}
    nis = {k: v.get("verdict") for k, v in (m.get("nis_consistency") or {}).items()}
    return {
        "duration_s": f.get("duration_s"),
        "distance_km": None if f.get("distance_m") is None else f["distance_m"] / 1000,
        "outages": out.get("count"),
        "drift_median_pct": drift.get("median"),
        "drift_max_pct": drift.get("max"),
        "rms_m": hz.get("rms_m"),
        "reference": m.get("reference"),
        "nees_verdict": cons.get("nees_verdict"),
        "nis_verdicts": nis,
    }


def run_log(job: LogJob, outdir: str, force: bool = False, timeout_s: float | None = None) -> dict:
    """Process one log (or serve it from the cache); its row. Never raises for the log's
    own failures: they are the row's ``status`` and ``error``."""
    logdir = Path(outdir) / job.id
    logdir.mkdir(parents=True, exist_ok=True)
    t = time.perf_counter()
    try:
        key = cache_key(job)
    except OSError as exc:
        key = None
        err = f"cannot read an input: {exc}"
    row_path = logdir / "row.json"
    if key and not force and row_path.exists():
        try:
            old = json.loads(row_path.read_text())
        except (OSError, json.JSONDecodeError):
            old = {}
        if old.get("key") == key and old.get("status") not in _TRANSIENT:
            return {**old, "labels": job.labels, "fail_if": list(job.fail_if), "cached": True}
    for stale in ("row.json", "metrics.json", "track.json", "traceback.txt", "fuse_figures.json"):
        (logdir / stale).unlink(missing_ok=True)
    row = {"id": job.id, "labels": job.labels, "inputs": list(job.inputs), "key": key}
    row["fail_if"] = list(job.fail_if)
    if key is None:
        row.update(status="error", error=err, warnings=[], wall_s=time.perf_counter() - t)
        _atomic_json(row_path, row)
        return {**row, "cached": False}
    _atomic_json(logdir / "job.json", job.as_dict())
    env = {**os.environ, "CI": os.environ.get("CI", "1")}  # no progress bars in a worker
    cmd = [sys.executable, "-m", "navtool.batch.worker", str(logdir / "job.json")]
    try:
        p = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s, env=env)
        code, out, errs = p.returncode, p.stdout, p.stderr
    except subprocess.TimeoutExpired as exc:
        code, out, errs = None, _text(exc.stdout), _text(exc.stderr)
    (logdir / "log.txt").write_text(out + ("\n" if out else "") + errs)
    row["warnings"] = [ln[9:] for ln in errs.splitlines() if ln.startswith("warning: ")]
    rss = [ln for ln in out.splitlines() if ln.startswith("peak_rss_mb=")]
    row["peak_rss_mb"] = float(rss[-1].split("=")[1]) if rss else None
    if code is None:
        row.update(status="timeout", error=f"timed out after {timeout_s:g} s (--timeout)")
    elif code == 0:
        m = json.loads((logdir / "report" / "metrics.json").read_text())
        _atomic_json(logdir / "metrics.json", m)
        row.update(status="ok", error="", **_figures(m))
        sc = (m.get("self_checks") or {}).get("fused") or {}
        row["self_check"] = sc.get("verdict")
    elif code == 2:
        row.update(status="error", error=_error_line(errs))
        ff = logdir / "fuse_figures.json"
        if ff.exists():  # fused, then the report failed: the fusion's figures stay
            row.update(json.loads(ff.read_text()))
            row["error"] = "report failed (the fusion ran): " + row["error"]
    elif code < 0:
        sig = -code
        why = " (killed: out of memory?)" if sig == 9 else ""
        row.update(status="crashed", error=f"the worker died on signal {sig}{why}")
    else:
        row.update(status="crashed", error=_error_line(errs) or f"exit code {code}")
    row["wall_s"] = time.perf_counter() - t
    _atomic_json(row_path, row)
    return {**row, "cached": False}


def _text(b) -> str:
    if b is None:
        return ""
    return b.decode(errors="replace") if isinstance(b, bytes) else b


def task_memory_bytes(job: LogJob) -> int:
    """What one log's worker may need, for the Ray scheduler: measured ~1 GB for a 1 h drive
    of 150 MB (the filter's and smoother's per-epoch storage), so 0.5 GB + 6× the input."""
    size = 0
    for p in job.inputs:
        q = Path(p)
        size += (
            sum(f.stat().st_size for f in q.rglob("*") if f.is_file())
            if q.is_dir()
            else (q.stat().st_size if q.exists() else 0)
        )
    return int(min(0.5e9 + 6 * size, 32e9))


def run_local(
    jobs: list[LogJob], outdir: str, n: int, force: bool, timeout_s: float | None
) -> Iterator[dict]:
    """Rows as the logs finish, ``n`` worker processes at a time."""
    from concurrent.futures import ThreadPoolExecutor, as_completed

    # threads only wait on the worker processes: the work is in the processes
    with ThreadPoolExecutor(max_workers=max(1, n)) as ex:
        futs = [ex.submit(run_log, j, outdir, force, timeout_s) for j in jobs]
        for f in as_completed(futs):
            yield f.result()


def run_ray(
    jobs: list[LogJob],
    outdir: str,
    n: int | None,
    force: bool,
    timeout_s: float | None,
    address: str | None,
    memory_gb: float | None = None,
) -> Iterator[dict]:
    """Rows as the Ray tasks finish: one task per log, declaring 1 CPU and its memory."""
    try:
        import ray
    except ImportError as exc:
        raise ConfigError(
            "--engine ray needs Ray: pip install 'navtool[ray]' (or use --engine local)"
        ) from exc
    address = address or os.environ.get("RAY_ADDRESS")
    started = False
    if not ray.is_initialized():
        kw = {"address": address} if address else {"num_cpus": n or os.cpu_count()}
        ray.init(include_dashboard=False, log_to_driver=False, logging_level="ERROR", **kw)
        started = True
    try:
        remote = ray.remote(run_log)
        refs = []
        for j in jobs:
            mem = int(memory_gb * 1e9) if memory_gb else task_memory_bytes(j)
            opts = {"num_cpus": 1, "memory": mem, "max_retries": 0}
            refs.append(remote.options(**opts).remote(j, outdir, force, timeout_s))
        while refs:
            done, refs = ray.wait(refs, num_returns=1)
            yield ray.get(done[0])
    finally:
        if started:
            ray.shutdown()


def run_batch(
    jobs: list[LogJob],
    outdir: str,
    engine: str = "local",
    n: int | None = None,
    force: bool = False,
    timeout_s: float | None = None,
    address: str | None = None,
    memory_gb: float | None = None,
    on_row: Callable[[dict], None] | None = None,
) -> list[dict]:
    """All rows, in the jobs' order (whatever order they finished in)."""
    outdir = str(Path(outdir).resolve())
    Path(outdir).mkdir(parents=True, exist_ok=True)
    if engine == "local":
        it = run_local(jobs, outdir, n or os.cpu_count() or 1, force, timeout_s)
    elif engine == "ray":
        it = run_ray(jobs, outdir, n, force, timeout_s, address, memory_gb)
    else:
        raise ConfigError(f"--engine {engine}: use local or ray")
    rows = {}
    for r in it:
        rows[r["id"]] = r
        if on_row:
            on_row(r)
    return [rows[j.id] for j in jobs]
