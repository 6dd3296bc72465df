"""Command-line interface: thin typer commands over the Python API.

Every ``NavtoolError`` becomes one line on stderr and exit code 2; other exceptions are bugs
and keep their traceback.
"""

from __future__ import annotations

import sys
from pathlib import Path

import typer

from navtool.errors import NavtoolError

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    help="Ingest, calibrate, fuse and report vehicle navigation sensor logs.",
)

MappingOpt = typer.Option(
    None, "--mapping", "-m", help="TOML mapping file, or built-in name (xio, neu_vn100)"
)
TopicOpt = typer.Option(
    None, "--topic", "-t", help="STREAM=TOPIC override (streams: imu, mag, gnss, wheel, reference)"
)
MsgDirOpt = typer.Option(None, "--msg-dir", help=".msg definitions dir (DIR or pkg:DIR)")
TimeOpt = typer.Option(None, "--time", help="'header' (default) or 'log' stamps")
DropOpt = typer.Option(False, "--drop-invalid", help="drop NaN samples instead of failing")


def echo(msg: str = "") -> None:
    typer.echo(msg)


def warn(msg: str) -> None:
    typer.echo(f"warning: {msg}", err=True)


def load(
    inputs: list[Path],
    mapping: str | None,
    topic: list[str] | None,
    msg_dir: list[str] | None,
    time: str | None,
    drop_invalid: bool,
    require: tuple[str, ...] = (),
):
    from navtool.io import Mapping, read_recording

    m = Mapping.load(mapping).with_topics(topic)
    if time:
        m.time = time
        m._check()
    rec = read_recording(inputs, m, tuple(msg_dir or ()), drop_invalid, require)
    for note in rec.provenance.get("notes", []):
        warn(note)
    return rec


@app.command()
def info(
    inputs: list[Path] = typer.Argument(..., help="log files (bag, MCAP, CSV)"),
    mapping: str = MappingOpt,
    topic: list[str] = TopicOpt,
    msg_dir: list[str] = MsgDirOpt,
    time: str = TimeOpt,
    drop_invalid: bool = DropOpt,
) -> None:
    """Per stream: topic, type, count, rate, time span, gaps; unit/axis sanity warnings."""
    from navtool.info import sanity_warnings, stream_infos

    rec = load(inputs, mapping, topic, msg_dir, time, drop_invalid)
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
    for c in rec.provenance.get("cleanup", []):
        keys = ("out_of_order", "duplicates_exact", "duplicate_stamps", "dropped_invalid")
        if any(c[k] for k in keys):
            echo("clean-up " + c["topic"] + ": " + ", ".join(f"{k} {c[k]}" for k in keys if c[k]))
    for w in sanity_warnings(rec):
        warn(w)


@app.command()
def ingest(
    inputs: list[Path] = typer.Argument(..., help="log files (bag, MCAP, CSV)"),
    output: Path = typer.Option(..., "-o", "--output", help="canonical MCAP to write"),
    mapping: str = MappingOpt,
    topic: list[str] = TopicOpt,
    msg_dir: list[str] = MsgDirOpt,
    time: str = TimeOpt,
    drop_invalid: bool = DropOpt,
    require: str = typer.Option(
        "imu", help="streams that must be present, comma separated ('' for none)"
    ),
) -> None:
    """Read logs of any supported format and write one canonical MCAP."""
    from navtool.io import write_recording
    from navtool.io.recording import cleanup_reports

    req = tuple(s.strip() for s in require.split(",") if s.strip())
    rec = load(inputs, mapping, topic, msg_dir, time, drop_invalid, req)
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
    profile: str = typer.Option("calibrated", help="sensor errors: calibrated | raw"),
    imu_rate: float = typer.Option(100.0, help="IMU rate, Hz"),
) -> None:
    """Simulate a drive or calibration session with ground truth (seeded, deterministic)."""
    from navtool.io import write_recording
    from navtool.io.bag1 import write_ros1_bag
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


def _window(spec: str) -> tuple[float, float]:
    from navtool.errors import ConfigError

    try:
        a, d = spec.split(":")
        return float(a), float(d)
    except ValueError as exc:
        raise ConfigError(
            f"outage '{spec}': expected START:DURATION in seconds, e.g. 120:45"
        ) from exc


def main() -> None:
    try:
        app()
    except NavtoolError as exc:
        typer.echo(f"navtool: error: {exc}", err=True)
        sys.exit(2)


if __name__ == "__main__":
    main()
