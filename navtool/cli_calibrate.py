"""``navtool calibrate ...`` commands (thin: each calls one function of ``navtool.calib``)."""

from __future__ import annotations

import sys
from pathlib import Path

import typer

from navtool.cli_common import (
    DbcOpt,
    DropOpt,
    MappingOpt,
    MsgDirOpt,
    TimeOpt,
    TopicOpt,
    app,
    echo,
    load,
    warn,
)

calibrate_app = typer.Typer(no_args_is_help=True, help="Sensor calibration into calib.json.")
app.add_typer(calibrate_app, name="calibrate")
CalOut = typer.Option(..., "-o", "--output", help="calibration JSON (sections are merged)")
PlotsOpt = typer.Option(None, "--plots", help="folder for PNG figures")


def _save_section(output: Path, name: str, sec: dict, rec, inputs, warns, plots, fail_if=None):
    import json

    from navtool.calib import Calibration

    for w in warns:
        warn(w)
    new = Calibration(
        {name: sec},
        {
            "inputs": [str(i) for i in inputs],
            f"{name}_topics": rec.provenance.get("topics", {}),
            "imu_topic": rec.imu.topic if rec.imu is not None else "",
            "imu_frame": rec.imu.frame_id if rec.imu is not None else "",
        },
    )
    cal = Calibration.load(output).merged(new) if output.exists() else new
    cal.save(output)
    skip = ("allan", "windows", "residual_per", "residual_before", "turns", "poses", "stretches")
    for k, v in sec.items():
        if any(s in k for s in skip):
            continue
        echo(f"  {k:<28} {json.dumps(v, default=float)[:110]}")
    for p in sec.get("poses", []):
        echo(
            f"  pose {p['up']:>2} up  at {p['start_s']:7.2f} s for {p['length_s']:5.2f} s, "
            f"accel noise {p['accel_std_mps2']:.4f} m/s²"
        )
    for p in sec.get("stretches", []):
        w = p["window_s"]
        echo(f"  rest {w[0]:8.1f}–{w[1]:8.1f} s ({p['length_s']:6.1f} s): {p['use']}")
    if plots:
        from navtool.report.plots import calibration_plots

        for p in calibration_plots(name, sec, rec, plots):
            echo(f"  plot {p}")
    echo(f"wrote section '{name}' to {output}")
    if fail_if:
        from navtool.report.thresholds import check_cli

        sys.exit(check_cli(fail_if, {name: sec}, echo))


@calibrate_app.command("accel")
def cal_accel(
    inputs: list[Path] = typer.Argument(...),
    output: Path = CalOut,
    plots: Path = PlotsOpt,
    gravity: float = typer.Option(None, help="m/s² (default 9.80665)"),
    latitude: float = typer.Option(None, help="deg: normal gravity (Somigliana)"),
    altitude: float = typer.Option(0.0, help="m, with --latitude"),
    fail_if: list[str] = typer.Option(None, "--fail-if"),
    mapping: str = MappingOpt,
    topic: list[str] = TopicOpt,
    msg_dir: list[str] = MsgDirOpt,
    time: str = TimeOpt,
    drop_invalid: bool = DropOpt,
    dbc: list[Path] = DbcOpt,
) -> None:
    """Accelerometer matrix and offset from static poses (≥ 6, well spread)."""
    from navtool.calib.run import calibrate_accel
    from navtool.geodesy import G0_STANDARD, normal_gravity

    g = gravity or (
        float(normal_gravity(latitude, altitude)) if latitude is not None else G0_STANDARD
    )
    rec = load(inputs, mapping, topic, msg_dir, time, drop_invalid, ("imu",), dbc=dbc)
    name, sec, warns = calibrate_accel(rec, g)
    _save_section(output, name, sec, rec, inputs, warns, plots, fail_if)


@calibrate_app.command("gyro")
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
    mapping: str = MappingOpt,
    topic: list[str] = TopicOpt,
    msg_dir: list[str] = MsgDirOpt,
    time: str = TimeOpt,
    drop_invalid: bool = DropOpt,
    dbc: list[Path] = DbcOpt,
) -> None:
    """Gyro bias, and scale/cross-axis from known turns or a tumble."""
    from navtool.calib import Calibration
    from navtool.calib.run import calibrate_gyro

    acc = None
    src = calib or (output if output.exists() else None)
    if src is not None:
        acc = Calibration.load(src).sections.get("accel")
    rec = load(inputs, mapping, topic, msg_dir, time, drop_invalid, ("imu",), dbc=dbc)
    name, sec, warns = calibrate_gyro(rec, turn_angle, acc)
    _save_section(output, name, sec, rec, inputs, warns, plots, fail_if)


@calibrate_app.command("mag")
def cal_mag(
    inputs: list[Path] = typer.Argument(...),
    output: Path = CalOut,
    plots: Path = PlotsOpt,
    fail_if: list[str] = typer.Option(None, "--fail-if"),
    mapping: str = MappingOpt,
    topic: list[str] = TopicOpt,
    msg_dir: list[str] = MsgDirOpt,
    time: str = TimeOpt,
    drop_invalid: bool = DropOpt,
    dbc: list[Path] = DbcOpt,
) -> None:
    """Magnetometer hard/soft iron (3-D ellipsoid, or 2-D for planar motion)."""
    from navtool.calib.run import calibrate_mag

    rec = load(inputs, mapping, topic, msg_dir, time, drop_invalid, (), dbc=dbc)
    name, sec, warns = calibrate_mag(rec)
    _save_section(output, name, sec, rec, inputs, warns, plots, fail_if)


@calibrate_app.command("noise")
def cal_noise(
    inputs: list[Path] = typer.Argument(...),
    output: Path = CalOut,
    plots: Path = PlotsOpt,
    fail_if: list[str] = typer.Option(None, "--fail-if"),
    mapping: str = MappingOpt,
    topic: list[str] = TopicOpt,
    msg_dir: list[str] = MsgDirOpt,
    time: str = TimeOpt,
    drop_invalid: bool = DropOpt,
    dbc: list[Path] = DbcOpt,
) -> None:
    """Allan deviation of a static log: random walks, bias instability."""
    from navtool.calib.run import calibrate_noise

    rec = load(inputs, mapping, topic, msg_dir, time, drop_invalid, ("imu",), dbc=dbc)
    name, sec, warns = calibrate_noise(rec)
    _save_section(output, name, sec, rec, inputs, warns, plots, fail_if)


@calibrate_app.command("odometer")
def cal_odometer(
    inputs: list[Path] = typer.Argument(...),
    output: Path = CalOut,
    plots: Path = PlotsOpt,
    config: Path = typer.Option(None, "--config"),
    wheelbase: float = typer.Option(None, "--wheelbase"),
    steering_ratio: float = typer.Option(None, "--steering-ratio"),
    fail_if: list[str] = typer.Option(None, "--fail-if"),
    mapping: str = MappingOpt,
    topic: list[str] = TopicOpt,
    msg_dir: list[str] = MsgDirOpt,
    time: str = TimeOpt,
    drop_invalid: bool = DropOpt,
    dbc: list[Path] = DbcOpt,
) -> None:
    """Wheel-speed scale and steering offset from a drive with GNSS."""
    from navtool.calib.vehicle import odometer
    from navtool.nav import FuseConfig

    cfg = FuseConfig.load(config).with_vehicle(wheelbase_m=wheelbase, steering_ratio=steering_ratio)
    rec = load(inputs, mapping, topic, msg_dir, time, drop_invalid, ("imu",), dbc=dbc)
    _save_section(output, "odometer", odometer(rec, cfg), rec, inputs, [], plots, fail_if)


@calibrate_app.command("mounting")
def cal_mounting(
    inputs: list[Path] = typer.Argument(...),
    output: Path = CalOut,
    plots: Path = PlotsOpt,
    fail_if: list[str] = typer.Option(None, "--fail-if"),
    mapping: str = MappingOpt,
    topic: list[str] = TopicOpt,
    msg_dir: list[str] = MsgDirOpt,
    time: str = TimeOpt,
    drop_invalid: bool = DropOpt,
    dbc: list[Path] = DbcOpt,
) -> None:
    """IMU-to-vehicle rotation: roll/pitch at standstill, yaw from straight acceleration."""
    from navtool.calib.vehicle import mounting

    rec = load(inputs, mapping, topic, msg_dir, time, drop_invalid, ("imu",), dbc=dbc)
    _save_section(output, "mounting", mounting(rec), rec, inputs, [], plots, fail_if)


@calibrate_app.command("apply")
def cal_apply(
    log: Path = typer.Argument(...),
    calib: Path = typer.Option(..., "--calib"),
    output: Path = typer.Option(..., "-o", "--output"),
    mapping: str = MappingOpt,
    topic: list[str] = TopicOpt,
    msg_dir: list[str] = MsgDirOpt,
    time: str = TimeOpt,
    drop_invalid: bool = DropOpt,
    dbc: list[Path] = DbcOpt,
) -> None:
    """Write calibrated /imu and /mag (raw copies under /raw/...) and the calibration."""
    from navtool.calib import Calibration
    from navtool.io.writers.calibrated import write_calibrated

    cal = Calibration.load(calib)
    rec = load([log], mapping, topic, msg_dir, time, drop_invalid, (), dbc=dbc)
    write_calibrated(rec, cal, output)
    echo(f"wrote {output} (calibrated: {', '.join(cal.sections)})")
