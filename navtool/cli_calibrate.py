"""``navtool calibrate ...`` commands (thin: each calls one function of ``navtool.calib``)."""

from __future__ import annotations

import sys
from pathlib import Path

import typer

from navtool.cli_common import app, echo, load, reads_logs, warn

calibrate_app = typer.Typer(no_args_is_help=True, help="Sensor calibration into calib.json.")
app.add_typer(calibrate_app, name="calibrate")
CalOut = typer.Option(..., "-o", "--output", help="calibration JSON (sections are merged)")
PlotsOpt = typer.Option(None, "--plots", help="folder for PNG figures")


def _calibrate(kind: str, inputs, output: Path, plots, fail_if, read: dict, **opts):
    """One API call (``navtool.api.calibrate_files``), then what the section says."""
    from navtool.api import calibrate_files, calibration_summary

    new, rec = calibrate_files(kind, inputs, output, read=read, warn=warn, **opts)
    name, sec = next(iter(new.sections.items()))
    for line in calibration_summary(sec):
        echo(line)
    if plots:
        from navtool.report.plots import calibration_plots

        for p in calibration_plots(name, sec, rec, plots):
            echo(f"  plot {p}")
    echo(f"wrote section '{name}' to {output}")
    if fail_if:
        from navtool.report.thresholds import check_cli

        sys.exit(check_cli(fail_if, {name: sec}, echo))


@calibrate_app.command("accel")
@reads_logs
def cal_accel(
    inputs: list[Path] = typer.Argument(...),
    output: Path = CalOut,
    plots: Path = PlotsOpt,
    gravity: float = typer.Option(None, help="m/s² (default 9.80665)"),
    latitude: float = typer.Option(None, help="deg: normal gravity (Somigliana)"),
    altitude: float = typer.Option(0.0, help="m, with --latitude"),
    fail_if: list[str] = typer.Option(None, "--fail-if"),
    read: dict = None,
) -> None:
    """Accelerometer matrix and offset from static poses (≥ 6, well spread)."""
    _calibrate("accel", inputs, output, plots, fail_if, read, gravity_mps2=gravity,
               latitude_deg=latitude, altitude_m=altitude)  # fmt: skip


@calibrate_app.command("gyro")
@reads_logs
def cal_gyro(
    inputs: list[Path] = typer.Argument(...),
    output: Path = CalOut,
    plots: Path = PlotsOpt,
    turn_angle: float = typer.Option(
        None,
        help="known turn angle, deg (e.g. 90); negative: clockwise, right-hand rule about the "
        "axis (a Ferraris session: -360), so the gyro's sign is calibrated too",
    ),
    calib: Path = typer.Option(None, "--calib", help="accel calibration to use"),
    fail_if: list[str] = typer.Option(None, "--fail-if"),
    read: dict = None,
) -> None:
    """Gyro bias, and scale/cross-axis from known turns or a tumble."""
    _calibrate("gyro", inputs, output, plots, fail_if, read, turn_angle_deg=turn_angle,
               accel_from=calib)  # fmt: skip


@calibrate_app.command("mag")
@reads_logs
def cal_mag(
    inputs: list[Path] = typer.Argument(...),
    output: Path = CalOut,
    plots: Path = PlotsOpt,
    fail_if: list[str] = typer.Option(None, "--fail-if"),
    read: dict = None,
) -> None:
    """Magnetometer hard/soft iron (3-D ellipsoid, or 2-D for planar motion)."""
    _calibrate("mag", inputs, output, plots, fail_if, read)


@calibrate_app.command("noise")
@reads_logs
def cal_noise(
    inputs: list[Path] = typer.Argument(...),
    output: Path = CalOut,
    plots: Path = PlotsOpt,
    fail_if: list[str] = typer.Option(None, "--fail-if"),
    read: dict = None,
) -> None:
    """Allan deviation of a static log: random walks, bias instability."""
    _calibrate("noise", inputs, output, plots, fail_if, read)


@calibrate_app.command("odometer")
@reads_logs
def cal_odometer(
    inputs: list[Path] = typer.Argument(...),
    output: Path = CalOut,
    plots: Path = PlotsOpt,
    config: Path = typer.Option(None, "--config"),
    wheelbase: float = typer.Option(None, "--wheelbase"),
    steering_ratio: float = typer.Option(None, "--steering-ratio"),
    fail_if: list[str] = typer.Option(None, "--fail-if"),
    read: dict = None,
) -> None:
    """Wheel-speed scale and steering offset from a drive with GNSS."""
    from navtool.nav import FuseConfig

    cfg = FuseConfig.load(config).with_vehicle(wheelbase_m=wheelbase, steering_ratio=steering_ratio)
    _calibrate("odometer", inputs, output, plots, fail_if, read, config=cfg)


@calibrate_app.command("mounting")
@reads_logs
def cal_mounting(
    inputs: list[Path] = typer.Argument(...),
    output: Path = CalOut,
    plots: Path = PlotsOpt,
    fail_if: list[str] = typer.Option(None, "--fail-if"),
    read: dict = None,
) -> None:
    """IMU-to-vehicle rotation: roll/pitch at standstill, yaw from straight acceleration."""
    _calibrate("mounting", inputs, output, plots, fail_if, read)


@calibrate_app.command("apply")
@reads_logs
def cal_apply(
    log: Path = typer.Argument(...),
    calib: Path = typer.Option(..., "--calib"),
    output: Path = typer.Option(..., "-o", "--output"),
    read: dict = None,
) -> None:
    """Write calibrated /imu and /mag (raw copies under /raw/...) and the calibration."""
    from navtool.calib import Calibration
    from navtool.io.writers.calibrated import write_calibrated

    cal = Calibration.load(calib)
    rec = load([log], read)
    write_calibrated(rec, cal, output)
    echo(f"wrote {output} (calibrated: {', '.join(cal.sections)})")
