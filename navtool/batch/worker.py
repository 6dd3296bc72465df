"""One log of a batch, in its own process: ``python -m navtool.batch.worker JOB.json``.

Runs what the single-log commands run (``navtool.api``'s calibrate_files, fuse_files and
report_files, the options translated as the commands translate theirs), so a batch's outputs
are those of ``navtool calibrate ...``, ``navtool fuse`` and ``navtool report``. Exit 0 when
all ran, 2 with one ``navtool: error:`` line on stderr for bad input (as the CLI), 3 with the
exception's last line for anything else (the traceback goes to ``traceback.txt`` beside the
outputs). Running each log in a process of its own is what isolates a batch from a log that
crashes the interpreter or exhausts memory.
"""

from __future__ import annotations

import json
import sys
import traceback
from pathlib import Path


def _params(command: str, positional: list[str], args) -> tuple[dict, set[str]]:
    """The parameters of ``navtool COMMAND`` for a job's free-form options (``args``,
    ``report_args``: what a user would add on its command line), parsed by the command's own
    parser, the defaults for the rest; and the names of those the options gave."""
    import typer.main

    from navtool.cli import app  # every command registered
    from navtool.errors import ConfigError

    cmd = typer.main.get_command(app).commands[command]  # type: ignore[attr-defined]
    try:
        ctx = cmd.make_context(command, [*positional, *(args or ())])
    except Exception as exc:  # the parser's usage error (typer's own click): one line
        if not hasattr(exc, "format_message"):
            raise
        opts = " ".join(args or ())
        msg = exc.format_message()
        raise ConfigError(f"batch: `navtool {command}` options '{opts}': {msg}") from None
    # by name: typer's click and the one importable as click need not be one module
    given = {
        k for k in ctx.params if getattr(ctx.get_parameter_source(k), "name", "") == "COMMANDLINE"
    }
    return dict(ctx.params), given


def calls(job: dict, logdir: Path) -> list[tuple[str, dict]]:
    """One log's work as calls of ``navtool.api``: [(function name, keywords)], in order.
    The job's free-form options override its own fields (mapping, config, calibration,
    reference), as when they followed them on a command line; outages add up."""
    from navtool.cli_common import fuse_call, report_call

    fused = str(logdir / "fused.mcap")
    out = []
    calib = job.get("calib")
    if job.get("calibrate"):
        calib = str(logdir / "calib.json")
        for kind, session in job["calibrate"]:
            kw = {"kind": kind, "inputs": [session], "output": calib}
            kw["read"] = {"mapping": job.get("mapping")}
            out.append(("calibrate_files", kw))
    p, given = _params("fuse", [*job["inputs"], "-o", fused], job.get("args"))
    own = {"mapping": job.get("mapping"), "config": job.get("config"), "calib": calib}
    p |= {k: v for k, v in own.items() if k not in given}
    p["gnss_outage"] = (*(job.get("outages") or ()), *p["gnss_outage"])
    out.append(("fuse_files", fuse_call(p)))
    p, given = _params("report", [fused, "-o", str(logdir / "report")], job.get("report_args"))
    if "reference" not in given:
        p["reference"] = job.get("reference")
    out.append(("report_files", report_call(p)))
    return out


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
    from navtool import api
    from navtool.cli_common import echo, warn
    from navtool.errors import NavtoolError

    job = json.loads(job_path.read_text())
    logdir = job_path.parent
    fused = logdir / "fused.mcap"
    try:
        for key in ("args", "report_args"):
            if job.get(key):
                print(f"{key}: " + " ".join(job[key]), flush=True)
        for name, kw in calls(job, logdir):
            shown = ", ".join(f"{k}={v}" for k, v in kw.items() if k != "config")
            print(f"navtool.api.{name}({shown})", flush=True)
            if name == "calibrate_files":
                new, _ = api.calibrate_files(**kw, warn=warn)
                name, sec = next(iter(new.sections.items()))
                for line in api.calibration_summary(sec):
                    echo(line)
                echo(f"wrote section '{name}' to {kw['output']}")
            elif name == "fuse_files":
                res, rec = api.fuse_files(**kw, warn=warn)
                for line in api.fuse_summary(res, rec, kw["smooth"]):
                    echo(line)
                del res, rec  # the report reads the written file
            else:
                # the fusion is done: its figures stay in the row whatever the report says
                _fuse_figures(fused, logdir / "fuse_figures.json")
                echo(api.report_files(**kw)["markdown"])
        try:
            _track(fused, logdir / "track.json")
        except NavtoolError:
            pass  # the map leaves this log out; its row and report stand
    except NavtoolError as exc:
        print(f"navtool: error: {exc}", file=sys.stderr, flush=True)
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
