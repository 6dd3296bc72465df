"""Command-line interface: thin typer commands over the Python API.

Every ``NavtoolError`` becomes one line on stderr and exit code 2; other exceptions are bugs
and keep their traceback.
"""

from __future__ import annotations

import gc
import sys
from pathlib import Path

import typer

from navtool import cli_common as c
from navtool.cli_common import app, echo, load, warn
from navtool.errors import NavtoolError


@app.command()
@c.reads_logs
def info(
    inputs: list[Path] = typer.Argument(..., help="log files (bag, MCAP, CSV)"),
    read: dict = None,
) -> None:
    """Per stream: topic, type, count, rate, time span, gaps; unit/axis sanity warnings."""
    from navtool.info import report_lines, sanity_warnings

    rec = load(inputs, read)
    for line in report_lines(rec):
        echo(line)
    for w in sanity_warnings(rec):
        warn(w)


@app.command()
@c.reads_logs
def ingest(
    inputs: list[Path] = typer.Argument(..., help="log files (bag, MCAP, CSV)"),
    output: Path = typer.Option(
        ..., "-o", "--output", help="canonical MCAP to write (a ROS 1 bag if it ends in .bag)"
    ),
    require: str = typer.Option(
        "imu", help="streams that must be present, comma separated ('' for none)"
    ),
    read: dict = None,
) -> None:
    """Read logs of any supported format and write one canonical MCAP."""
    from navtool.io import write_recording
    from navtool.io.recording import cleanup_reports

    req = tuple(s.strip() for s in require.split(",") if s.strip())
    rec = load(inputs, read, req)
    if output.suffix == ".bag":
        from navtool.io.writers.bag1 import write_ros1_bag

        write_ros1_bag(rec, output)
    else:
        write_recording(rec, output)
    for r in cleanup_reports(rec):
        echo(r.summary())
    echo(f"wrote {output}")


@app.command()
def simulate(
    kind: str = typer.Argument(
        "drive",
        help="drive | lot (parking lot: tight turns, flat) | tumble | gyro-turns | mag-sphere | "
        "circles | static | flight (a multirotor: body-frame odometry, barometer) | omni (a "
        "mecanum-wheeled base)",
    ),
    output: Path = typer.Option(..., "-o", "--output", help="MCAP (or .bag) to write"),
    seed: int = typer.Option(0, help="random seed (deterministic output)"),
    duration: float = typer.Option(600.0, help="drive/static length, s"),
    outages: int = typer.Option(2, help="number of GNSS outages in a drive"),
    outage: list[str] = typer.Option(None, help="explicit outage START:DURATION s"),
    profile: str = typer.Option(
        "calibrated",
        help="sensor errors: calibrated | raw | consumer (phone-grade IMU, correlated GNSS, "
        "moving start)",
    ),
    imu_rate: float = typer.Option(100.0, help="IMU rate, Hz"),
    reversing: bool = typer.Option(
        False,
        help="drive: back out of the parking space, back up at half of the stops; lot: back "
        "up at half of the stops",
    ),
    unsigned_speed: bool = typer.Option(
        False, help="drive: the wheel speed reads +v in reverse (as many CAN signals)"
    ),
) -> None:
    """Simulate a drive or calibration session with ground truth (seeded, deterministic)."""
    from dataclasses import replace

    from navtool.io import write_recording
    from navtool.io.writers.bag1 import write_ros1_bag
    from navtool.sim import simulate as sim
    from navtool.sim.profiles import PROFILES

    wins = list(c.windows(outage)) if outage else None
    prof = PROFILES.get(profile, profile)
    if (reversing or unsigned_speed) and not isinstance(prof, str):
        prof = replace(prof, reversing=reversing, wheel_speed_signed=not unsigned_speed)
    rec = sim(
        kind,
        seed=seed,
        duration_s=duration,
        profile=prof,
        n_outages=outages,
        outages=wins,
        imu_rate_hz=imu_rate,
    )
    if output.suffix == ".bag":
        write_ros1_bag(rec, output)
    else:
        write_recording(rec, output)
    echo(f"wrote {output}: " + ", ".join(f"{k} {len(v)}" for k, v in rec.streams().items()))


@app.command()
@c.reads_logs
def fuse(
    ctx: typer.Context,
    inputs: list[Path] = typer.Argument(..., help="log files (bag, MCAP, CSV)"),
    output: Path = typer.Option(..., "-o", "--output", help="fused MCAP to write"),
    calib: Path = typer.Option(None, "--calib", help="calibration JSON"),
    config: Path = typer.Option(None, "--config", help="vehicle/filter TOML"),
    wheelbase: float = typer.Option(None, "--wheelbase", help="m"),
    steering_ratio: float = typer.Option(None, "--steering-ratio"),
    method: str = typer.Option("ekf", "--method", help="ekf | thesis"),
    no_copy_input: bool = typer.Option(
        False, "--no-copy-input", help="write only navtool's topics, not the input's"
    ),
    output_point: str = typer.Option(
        None,
        "--output-point",
        help="pose reported for: rear_axle (default) | imu | antenna | x,y,z (m, vehicle FLU)",
    ),
    no_smooth: bool = typer.Option(False, "--no-smooth", help="causal filter only"),
    gnss_outage: list[str] = typer.Option(
        None,
        "--gnss-outage",
        help="mask GNSS START:DURATION s (repeatable, or comma-separated); START in s from "
        "the first IMU sample (the report's time axis), or a stamp of the log's clock "
        "(UNIX/GPS s, > 1e8)",
    ),
    declination: float = typer.Option(None, "--declination", help="magnetic, deg east"),
    gnss_time_offset: str = typer.Option(
        None, "--gnss-time-offset", help="s added to GNSS stamps, or 'auto' (default)"
    ),
    time_base: str = typer.Option(
        None,
        "--time-base",
        help="stamp the solutions on the imu clock (default) or the gnss receiver's (GPS "
        "time for RTKLIB/NMEA/UBX fixes), by the estimated GNSS time offset",
    ),
    fail_if: list[str] = typer.Option(None, "--fail-if", help="threshold expression"),
) -> None:
    """Fuse IMU, wheel/steering, GNSS and magnetometer; write solutions to MCAP."""
    from navtool.api import fuse_figures, fuse_files, fuse_summary

    res, rec = fuse_files(**c.fuse_call(ctx.params), warn=warn)
    for line in fuse_summary(res, rec, not no_smooth):
        echo(line)
    echo(f"wrote {output}")
    if fail_if:
        from navtool.report.thresholds import check_cli

        sys.exit(check_cli(fail_if, {"fuse": fuse_figures(res)}, echo))


@app.command()
def report(
    ctx: typer.Context,
    fused: Path = typer.Argument(..., help="output of navtool fuse"),
    reference: str = typer.Option(None, "--reference", help="reference topic"),
    out_dir: Path = typer.Option(Path("report"), "-o", help="folder for all outputs"),
    json_path: Path = typer.Option(None, "--json"),
    junit_path: Path = typer.Option(None, "--junit"),
    markdown_path: Path = typer.Option(None, "--markdown"),
    html_path: Path = typer.Option(None, "--html"),
    fail_if: list[str] = typer.Option(None, "--fail-if"),
    baseline: Path = typer.Option(None, "--baseline", help="previous metrics JSON"),
    max_regression: float = typer.Option(10.0, "--max-regression", help="percent"),
    alignment: str = typer.Option("none", "--alignment", help="none | se3"),
    reference_origin: str = typer.Option(
        None,
        "--reference-origin",
        help="LAT,LON,ALT of an Odometry reference's map frame (deg, deg, m WGS-84)",
    ),
    reference_file: Path = typer.Option(
        None,
        "--reference-file",
        help="reference trajectory: TUM (t x y z qx qy qz qw) or CSV (t + lat,lon,alt or x,y,z)",
    ),
    reference_point: str = typer.Option(
        None,
        "--reference-point",
        help="X,Y,Z: the vehicle point (m, FLU) the reference measures; default: the GNSS "
        "antenna for GNSS fixes, else the solutions' own point",
    ),
    write_mcap: Path = typer.Option(None, "--write-mcap"),
) -> None:
    """Metrics, plots, HTML/Markdown/JSON/JUnit; exit 1 when a threshold fails."""
    from navtool.api import report_files

    out = report_files(**c.report_call(ctx.params))
    if write_mcap:
        echo(f"wrote {write_mcap}")
    echo(out["markdown"])
    echo("wrote " + ", ".join(str(p) for p in out["written"]) + f" and the plots in {out_dir}/")
    sys.exit(1 if any(c.failed for c in out["checks"]) else 0)


from navtool import cli_batch, cli_calibrate  # noqa: E402,F401  (registers `calibrate`, `batch`)


def _one_line_warning(message, category, filename, lineno, file=None, line=None) -> None:
    """A library's warning as the CLI's own: one "warning:" line, no source line."""
    typer.echo(f"warning: {message}", err=True)


def main() -> None:
    import warnings

    try:
        with warnings.catch_warnings():  # (restored after: a caller's own handler stands)
            warnings.showwarning = _one_line_warning
            app()
    except NavtoolError as exc:
        typer.echo(f"navtool: error: {exc}", err=True)
        sys.exit(2)
    except OSError as exc:  # the machine, not the log: a full disk, a path not writable
        where = f"{exc.filename}: " if exc.filename else ""
        typer.echo(
            f"navtool: error: {where}{exc.strerror or exc} (check the path, its permissions "
            "and the free space)",
            err=True,
        )
        sys.exit(2)
    finally:
        # the interpreter's last garbage collection walks every object the run made (rosbags'
        # generated types, numba's dispatchers): 0.3 s of a 1 h fuse. The process ends now,
        # so none of them needs collecting
        gc.freeze()


if __name__ == "__main__":
    main()
