"""Command-line interface: thin typer commands over the Python API.

Every ``NavtoolError`` becomes one line on stderr and exit code 2; other exceptions are bugs
and keep their traceback.
"""

from __future__ import annotations

import gc
import sys
from pathlib import Path

import typer

from navtool.cli_common import (  # noqa: F401  (the shared options, re-exported)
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
from navtool.errors import NavtoolError


@app.command()
def info(
    inputs: list[Path] = typer.Argument(..., help="log files (bag, MCAP, CSV)"),
    mapping: str = MappingOpt,
    topic: list[str] = TopicOpt,
    msg_dir: list[str] = MsgDirOpt,
    time: str = TimeOpt,
    drop_invalid: bool = DropOpt,
    dbc: list[Path] = DbcOpt,
) -> None:
    """Per stream: topic, type, count, rate, time span, gaps; unit/axis sanity warnings."""
    from navtool.info import sanity_warnings, stream_infos

    rec = load(inputs, mapping, topic, msg_dir, time, drop_invalid, dbc=dbc)
    echo(
        f"{'stream':<10} {'topic':<34} {'type':<38} {'count':>7} {'rate Hz':>8} "
        f"{'span s':>15} gaps>3T"
    )
    for s in stream_infos(rec):
        gaps = ", ".join(f"{a:.1f}+{d:.2f}s" for a, d in s.gaps[:4])
        more = f" (+{len(s.gaps) - 4})" if len(s.gaps) > 4 else ""
        echo(
            f"{s.stream:<10} {s.topic[:34]:<34} {s.msgtype[:38]:<38} {s.count:>7} "
            f"{s.rate_hz:>8.2f} {s.start_s:>7.2f}-{s.end_s:<7.2f} {gaps or '-'}{more}"
        )
    if rec.origin:
        o = rec.origin
        echo(f"origin: {o.lat_deg:.7f} N, {o.lon_deg:.7f} E, {o.alt_m:.2f} m")
    g = rec.gnss
    if g is not None and g.vel_n_mps is not None:
        import numpy as np

        n_v = int(np.all(np.isfinite(g.vel_n_mps), axis=1).sum())
        echo(f"gnss velocity (receiver, ENU): on {n_v} of {len(g)} fixes")
    for c in rec.provenance.get("cleanup", []):
        keys = ("out_of_order", "duplicates_exact", "duplicate_stamps", "dropped_invalid")
        if any(c[k] for k in keys):
            echo("clean-up " + c["topic"] + ": " + ", ".join(f"{k} {c[k]}" for k in keys if c[k]))
    for w in sanity_warnings(rec):
        warn(w)


@app.command()
def ingest(
    inputs: list[Path] = typer.Argument(..., help="log files (bag, MCAP, CSV)"),
    output: Path = typer.Option(
        ..., "-o", "--output", help="canonical MCAP to write (a ROS 1 bag if it ends in .bag)"
    ),
    mapping: str = MappingOpt,
    topic: list[str] = TopicOpt,
    msg_dir: list[str] = MsgDirOpt,
    time: str = TimeOpt,
    drop_invalid: bool = DropOpt,
    dbc: list[Path] = DbcOpt,
    require: str = typer.Option(
        "imu", help="streams that must be present, comma separated ('' for none)"
    ),
) -> None:
    """Read logs of any supported format and write one canonical MCAP."""
    from navtool.io import write_recording
    from navtool.io.recording import cleanup_reports

    req = tuple(s.strip() for s in require.split(",") if s.strip())
    rec = load(inputs, mapping, topic, msg_dir, time, drop_invalid, req, dbc=dbc)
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
        "drive", help="drive | tumble | gyro-turns | mag-sphere | circles | static"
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
) -> None:
    """Simulate a drive or calibration session with ground truth (seeded, deterministic)."""
    from navtool.io import write_recording
    from navtool.io.writers.bag1 import write_ros1_bag
    from navtool.sim import simulate as sim

    wins = [_window(o) for o in outage] if outage else None
    rec = sim(
        kind,
        seed=seed,
        duration_s=duration,
        profile=profile,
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
def fuse(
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
        None, "--gnss-outage", help="mask GNSS START:DURATION s (repeatable)"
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
    mapping: str = MappingOpt,
    topic: list[str] = TopicOpt,
    msg_dir: list[str] = MsgDirOpt,
    time: str = TimeOpt,
    drop_invalid: bool = DropOpt,
    dbc: list[Path] = DbcOpt,
) -> None:
    """Fuse IMU, wheel/steering, GNSS and magnetometer; write solutions to MCAP."""
    from dataclasses import replace

    import numpy as np

    from navtool.calib import Calibration
    from navtool.io.writers.fused_out import FusedOutput
    from navtool.nav import FuseConfig
    from navtool.nav import fuse as run_fuse

    if method not in ("ekf", "thesis"):
        from navtool.errors import ConfigError

        raise ConfigError(f"--method {method}: use ekf or thesis")
    from navtool.nav.config import parse_output_point

    cfg = FuseConfig.load(config).with_vehicle(
        wheelbase_m=wheelbase,
        steering_ratio=steering_ratio,
        output_point_m=None if output_point is None else parse_output_point(output_point),
    )
    if time_base is not None and time_base not in ("imu", "gnss"):
        from navtool.errors import ConfigError

        raise ConfigError(f"--time-base {time_base}: use imu or gnss")
    cfg = cfg.with_filter(
        magnetic_declination_deg=declination,
        gnss_time_offset=gnss_time_offset,
        time_base=time_base,
    )
    if gnss_outage:
        cfg = replace(cfg, outages_s=tuple(_window(o) for o in gnss_outage))
    cal = Calibration.load(calib) if calib else None
    # a single MCAP, rosbag2, db3 or ROS 1 input is copied topic by topic into the output: its
    # reference topics need not be decoded
    from navtool.io.readers.containers import copies_whole, keep_for_copy

    raw_copy = len(inputs) == 1 and copies_whole(inputs[0])
    if raw_copy and not no_copy_input:
        keep_for_copy(inputs[0])  # a db3 bag read once, for the fusion and the copy
    # references are only copied into the output, never fused: not decoded when the copy is raw
    skip = ("reference",) if raw_copy or no_copy_input else ()
    # numba sets up its target (~0.3 s, Python) when the first kernel loads: done on a
    # second thread while the log is read (decompression and copies, which release the GIL)
    import threading

    from navtool.nav.kernels import warm_up

    threading.Thread(target=warm_up, name="numba-warm-up", daemon=True).start()
    rec = load(inputs, mapping, topic, msg_dir, time, drop_invalid, ("imu",), skip, dbc)
    if cal is not None:
        for w in cal.check_source(rec.imu.topic, rec.imu.frame_id):
            warn(w)
        from navtool.nav.noise_cal import noise_from_calib

        cfg = noise_from_calib(cfg, cal)
    from navtool.api import fuse_metadata
    from navtool.progress import task

    # the output opened first: the input is copied into it while the log is fused
    with FusedOutput(output, rec, not no_copy_input) as out:
        with task("fusing (filter + smoother)"):
            res = run_fuse(rec, cfg, cal, method=method, smooth=not no_smooth)
        for w in res.warnings:
            warn(w)
        meta = fuse_metadata(cfg, cal, not no_smooth, rec, [str(i) for i in inputs])
        with task(f"writing {output.name}"):
            out.write(res, meta, cal.to_json() if cal else None)
    f = res.solutions["fused"]
    dist = float(np.sum(np.linalg.norm(np.diff(f.pos_n_m[:, :2], axis=0), axis=1)))
    echo(
        f"fused {f.duration_s:.1f} s, {dist / 1000:.2f} km, {len(f)} epochs "
        f"({'smoothed' if not no_smooth else 'causal filter'}); initial heading from "
        f"{res.init['heading_source']}"
    )
    for k, c in res.counts.items():
        echo(f"  {k:<9} " + ", ".join(f"{a} {b}" for a, b in c.items()))
    for w in res.outages:
        echo(f"  GNSS outage {w['start_s']:.1f}–{w['end_s']:.1f} s ({w['reason']})")
    st = res.states
    if res.counts.get("wheel", {}).get("used", 0):  # without wheels they are only the prior
        line = f"  odometer scale {st['odo_scale'][-1]:.4f} ± {st['sigma_odo_scale'][-1]:.4f}"
        if not res.counts.get("gnss", {}).get("used", 0):
            line += " (no GNSS: from the accelerometer in turns and speed changes)"
        if res.counts.get("yaw_rate", {}).get("used", 0) and rec.wheel.steering_rad is not None:
            line += (
                f", steering offset {np.degrees(st['steering_offset_rad'][-1]):.3f} ± "
                f"{np.degrees(st['sigma_steering_offset_rad'][-1]):.3f} deg"
            )
        echo(line)
    echo(f"wrote {output}")
    if fail_if:
        from navtool.report.thresholds import check_cli

        sys.exit(check_cli(fail_if, {"fuse": _fuse_figures(res)}, echo))


def _fuse_figures(res) -> dict:
    import numpy as np

    st = res.states
    used = {k: v.get("used", 0) for k, v in res.counts.items()}
    rej = {k: v.get("rejected", 0) for k, v in res.counts.items()}
    return {
        "odo_scale": float(st["odo_scale"][-1]),
        "steering_offset_deg": float(np.degrees(st["steering_offset_rad"][-1])),
        "outages": len(res.outages),
        "used": used,
        "rejected": rej,
    }


@app.command()
def report(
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
    import json

    from navtool.errors import ConfigError
    from navtool.io import Mapping, read_recording
    from navtool.io.readers.results import read_fused
    from navtool.report import writers
    from navtool.report.metrics import all_metrics, calibration_figures, sensor_health
    from navtool.report.plots import early_plots, figure_painters, report_plots
    from navtool.report.thresholds import evaluate, parse

    if alignment not in ("none", "se3"):
        raise ConfigError(f"--alignment {alignment}: use none or se3")
    for e in fail_if or []:
        parse(e)  # a malformed expression fails before any work
    ro = _triple(reference_origin, "--reference-origin", "LAT,LON,ALT")
    if reference and reference_file:
        raise ConfigError("--reference and --reference-file: give one of them")
    rp = _triple(reference_point, "--reference-point", "X,Y,Z in metres")
    # the painters are forked first: they import matplotlib while the log is read
    with figure_painters() as painters:
        log = read_fused(fused, reference, ro, alignment, reference_file)
        early_plots(log, out_dir, painters)  # drawn while the metrics are computed
        m = all_metrics(log, alignment, rp)
        stored = log.meta.get("navtool.fuse", {}).get("sensors")
        if stored:  # measured by `fuse` on the streams it read
            m["sensors"] = json.loads(stored)
        else:  # a file of an older navtool: the copied input decoded again
            sensors = Mapping()
            sensors.skip = ("reference",)  # the sensors' health only: references not decoded
            m["sensors"] = sensor_health(read_recording(fused, sensors))
        cal = calibration_figures(log.meta)
        if cal:
            m["calibration"] = cal
        checks = evaluate(list(fail_if or []), m)
        checks += _baseline_checks(m, baseline, max_regression)
        plots = report_plots(log, m, out_dir, painters)
    j = writers.atomic_write(json_path or out_dir / "metrics.json", writers.metrics_json(m))
    md = writers.markdown(m, checks)
    mdp = writers.atomic_write(markdown_path or out_dir / "summary.md", md)
    ju = writers.atomic_write(junit_path or out_dir / "junit.xml", writers.junit(checks, m))
    h = writers.atomic_write(
        html_path or out_dir / "report.html", writers.html_report(m, checks, plots)
    )
    if write_mcap:
        from navtool.io.writers.report_out import write_report_mcap

        write_report_mcap(fused, write_mcap, log, m, plots, h)
        echo(f"wrote {write_mcap}")
    echo(md)
    echo("wrote " + ", ".join(str(p) for p in (j, mdp, ju, h)) + f" and the plots in {out_dir}/")
    sys.exit(1 if any(c.failed for c in checks) else 0)


def _triple(value: str | None, option: str, what: str) -> tuple[float, float, float] | None:
    """Three comma-separated numbers, or None when not given; else a ConfigError."""
    from navtool.errors import ConfigError

    if not value:
        return None
    try:
        t = tuple(float(x) for x in value.split(","))
    except ValueError:
        t = ()
    if len(t) != 3:
        raise ConfigError(f"{option} {value}: expected {what}")
    return t  # type: ignore[return-value]


def _baseline_checks(m: dict, baseline, pct: float):
    import json

    from navtool.errors import ConfigError
    from navtool.report.thresholds import Check, flatten

    if baseline is None:
        return []
    try:
        old = flatten(json.loads(Path(baseline).read_text()))
    except (OSError, json.JSONDecodeError) as exc:
        raise ConfigError(f"--baseline {baseline}: cannot read metrics JSON ({exc})") from exc
    new = flatten(m)
    out = []
    for k, v in new.items():
        if (
            not (k.endswith(("rms_m", "max_m", "drift_pct.max", "drift_pct.median")))
            or k not in old
        ):
            continue
        limit = old[k] * (1 + pct / 100) + 1e-9
        out.append(
            Check(
                f"{k} regression ≤ {pct:g} % (baseline {old[k]:.4g})", k, ">", limit, v, v > limit
            )
        )
    return out


def _window(spec: str) -> tuple[float, float]:
    from navtool.errors import ConfigError

    try:
        a, d = spec.split(":")
        return float(a), float(d)
    except ValueError as exc:
        raise ConfigError(
            f"outage '{spec}': expected START:DURATION in seconds, e.g. 120:45"
        ) from exc


from navtool import cli_batch, cli_calibrate  # noqa: E402,F401  (registers `calibrate`, `batch`)


def main() -> None:
    try:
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
