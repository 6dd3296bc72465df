"""One log of a batch, in its own process: ``python -m navtool.batch.worker JOB.json``.

Runs the same commands a user would (``navtool calibrate ...``, ``navtool fuse``,
``navtool report``) in this interpreter, so a batch's outputs are those of the single-log
commands. Exit 0 when all ran, 2 with one ``navtool: error:`` line on stderr for bad input
(as the CLI), 3 with the exception's last line for anything else (the traceback goes to
``traceback.txt`` beside the outputs). Running each log in a process of its own is what
isolates a batch from a log that crashes the interpreter or exhausts memory.
"""

from __future__ import annotations

import json
import sys
import traceback
from pathlib import Path


def commands(job: dict, logdir: Path) -> list[list[str]]:
    """The navtool command lines for one log (without the program name)."""
    common: list[str] = []
    if job.get("mapping"):
        common += ["--mapping", job["mapping"]]
    cmds = []
    calib = job.get("calib")
    if job.get("calibrate"):
        calib = str(logdir / "calib.json")
        for kind, session in job["calibrate"]:
            cmds.append(["calibrate", kind, session, "-o", calib, *common])
    fuse = ["fuse", *job["inputs"], "-o", str(logdir / "fused.mcap"), *common]
    if job.get("config"):
        fuse += ["--config", job["config"]]
    if calib:
        fuse += ["--calib", calib]
    for o in job.get("outages") or ():
        fuse += ["--gnss-outage", o]
    fuse += list(job.get("args") or ())
    cmds.append(fuse)
    rep = ["report", str(logdir / "fused.mcap"), "-o", str(logdir / "report")]
    if job.get("reference"):
        rep += ["--reference", job["reference"]]
    rep += list(job.get("report_args") or ())
    cmds.append(rep)
    return cmds


def _track(fused: Path, out: Path, max_points: int = 1500) -> None:
    """A decimated WGS-84 track of the fused solution for the fleet map."""
    import numpy as np

    from navtool.geodesy import enu_to_geodetic
    from navtool.io.readers.results import read_fused

    log = read_fused(fused, None)
    sol = log.solutions.get("fused")
    if sol is None or log.origin is None or len(sol) < 2:
        return
    k = max(1, len(sol) // max_points)
    p = np.asarray(sol.pos_n_m)[::k]
    lat, lon, _ = enu_to_geodetic(p, log.origin)
    out.write_text(json.dumps({"lat": np.round(lat, 7).tolist(), "lon": np.round(lon, 7).tolist()}))


def _fuse_figures(fused: Path, out: Path) -> None:
    """The fused log's own figures (duration, distance, the self-checks' verdicts), for a row
    whose report fails: the fusion's result is not lost with it."""
    import numpy as np

    from navtool.errors import NavtoolError
    from navtool.io.readers.results import read_fused

    try:
        log = read_fused(fused, None)
    except NavtoolError:
        return
    sol = log.solutions["fused"]
    p = np.asarray(sol.pos_n_m)
    fm = log.meta.get("navtool.fuse", {})
    checks = json.loads(fm.get("checks", "{}") or "{}")
    out.write_text(
        json.dumps(
            {
                "duration_s": float(sol.duration_s),
                "distance_km": float(np.sum(np.linalg.norm(np.diff(p[:, :2], axis=0), axis=1)))
                / 1000,
                "self_check": (checks.get("fused") or {}).get("verdict"),
            }
        )
    )


def run(job_path: Path) -> int:
    import click

    from navtool.cli import app
    from navtool.errors import NavtoolError

    job = json.loads(job_path.read_text())
    logdir = job_path.parent
    try:
        for cmd in commands(job, logdir):
            print("$ navtool " + " ".join(cmd), flush=True)
            if cmd[0] == "report":
                # the fusion is done: its figures stay in the row whatever the report says
                _fuse_figures(logdir / "fused.mcap", logdir / "fuse_figures.json")
            try:
                app(cmd, standalone_mode=False)
            except SystemExit as exc:  # report exits 1 on its own thresholds: none given here
                if exc.code not in (0, None):
                    raise
        try:
            _track(logdir / "fused.mcap", logdir / "track.json")
        except NavtoolError:
            pass  # the map leaves this log out; its row and report stand
    except (NavtoolError, click.ClickException) as exc:
        msg = exc.format_message() if isinstance(exc, click.ClickException) else exc
        print(f"navtool: error: {msg}", file=sys.stderr, flush=True)
        return 2
    except Exception as exc:  # noqa: BLE001 - one log's crash must not end the batch
        (logdir / "traceback.txt").write_text(traceback.format_exc())
        line = f"{type(exc).__name__}: {exc}".splitlines()[0][:300]
        print(
            f"navtool: internal error: {line} (traceback in {logdir / 'traceback.txt'})",
            file=sys.stderr,
            flush=True,
        )
        return 3
    finally:
        import resource

        kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss  # KiB on Linux
        print(f"peak_rss_mb={kb / 1024:.0f}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(run(Path(sys.argv[1])))
