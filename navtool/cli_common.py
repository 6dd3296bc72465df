"""What every navtool command shares: the typer app, the input options, output helpers and
the reading of the inputs. Its own module so the command modules (``cli``, ``cli_calibrate``,
``cli_batch``) depend on it and not on each other (no import cycle)."""

from __future__ import annotations

import functools
import inspect
from pathlib import Path

import typer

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
DropOpt = typer.Option(
    False, "--drop-invalid", help="drop NaN and out-of-range samples instead of failing"
)
DbcOpt = typer.Option(
    None,
    "--dbc",
    help="DBC file(s) decoding raw CAN inputs (or list the .dbc as an input); without a CAN "
    "signal mapping the signals are taken by their names and units",
)
WindowOpt = typer.Option(
    None,
    "--time-window",
    help="only START:END s from the first IMU sample (or of the log's clock, > 1e8 s)",
)


def echo(msg: str = "") -> None:
    typer.echo(msg)


def warn(msg: str) -> None:
    typer.echo(f"warning: {msg}", err=True)


RateOpt = typer.Option(
    None,
    "--rate-hz",
    help="the rows' rate of a CSV without a time column (a sample counter, or none)",
)


UnitOpt = typer.Option(
    None,
    "--unit",
    help="KIND=UNIT: the unit of a log's accel, gyro, mag, speed or steering where it does not "
    "say (unnamed CSV columns; a [units] entry), e.g. accel=counts:2048, gyro=deg/s",
)


# the options of every command that reads logs: (parameter, type, typer option)
INPUT_OPTIONS = (
    ("mapping", str, MappingOpt),
    ("topic", list[str], TopicOpt),
    ("msg_dir", list[str], MsgDirOpt),
    ("time", str, TimeOpt),
    ("drop_invalid", bool, DropOpt),
    ("dbc", list[Path], DbcOpt),
    ("time_window", str, WindowOpt),
    ("rate_hz", float, RateOpt),
    ("unit", list[str], UnitOpt),
)


def reads_logs(fn):
    """A command that reads logs: the input options (``INPUT_OPTIONS``) appended to its
    parameters, once for all commands, and handed to it as ``read``, the keywords of
    ``navtool.api.read_inputs`` (when it has a ``read`` parameter; ``navtool fuse`` takes
    them from ``ctx.params``)."""
    sig = inspect.signature(fn)
    takes_read = "read" in sig.parameters
    params = [p for p in sig.parameters.values() if p.name != "read"]
    params += [
        inspect.Parameter(n, inspect.Parameter.KEYWORD_ONLY, default=opt, annotation=t)
        for n, t, opt in INPUT_OPTIONS
    ]

    @functools.wraps(fn)
    def command(*args, **kw):
        given = {n: kw.pop(n) for n, _, _ in INPUT_OPTIONS}
        return fn(*args, **kw, read=_read_call(given)) if takes_read else fn(*args, **kw)

    command.__signature__ = sig.replace(parameters=params)  # what typer reads
    command.__annotations__ = {
        **{k: v for k, v in fn.__annotations__.items() if k != "read"},
        **{n: t for n, t, _ in INPUT_OPTIONS},
    }
    return command


def load(inputs: list[Path], read: dict, require: tuple[str, ...] = ()):
    """The inputs of a command as one recording, the readers' notes printed as warnings."""
    from navtool.api import read_inputs

    return read_inputs(inputs, require=require, on_warning=warn, **read)


def fuse_call(p: dict) -> dict:
    """`navtool fuse`'s parameters (as parsed: ``ctx.params``) → the keywords of
    ``navtool.api.fuse_files``: one translation for the command and a batch's logs."""
    from dataclasses import replace

    from navtool.errors import ConfigError
    from navtool.nav import FuseConfig
    from navtool.nav.config import parse_output_point

    if p["time_base"] is not None and p["time_base"] not in ("imu", "gnss"):
        raise ConfigError(f"--time-base {p['time_base']}: use imu or gnss")
    point = p["output_point"]
    cfg = FuseConfig.load(p["config"]).with_vehicle(
        wheelbase_m=p["wheelbase"],
        steering_ratio=p["steering_ratio"],
        output_point_m=None if point is None else parse_output_point(point),
    )
    cfg = cfg.with_filter(
        magnetic_declination_deg=p["declination"],
        gnss_time_offset=p["gnss_time_offset"],
        time_base=p["time_base"],
    )
    if p["gnss_outage"]:
        cfg = replace(cfg, outages_s=windows(p["gnss_outage"]))
    return {
        "inputs": [Path(i) for i in p["inputs"]],
        "output": Path(p["output"]),
        "config": cfg,
        "calib": p["calib"],
        "method": p["method"],
        "smooth": not p["no_smooth"],
        "copy_inputs": not p["no_copy_input"],
        **_read_call(p),
    }


def _read_call(p: dict) -> dict:
    """The input options shared by the reading commands → ``navtool.api.read_inputs``'s."""
    return {
        "mapping": p["mapping"],
        "topics": list(p["topic"] or ()),
        "msg_dirs": list(p["msg_dir"] or ()),
        "time": p["time"],
        "drop_invalid": p["drop_invalid"],
        "dbc": list(p["dbc"] or ()),
        "window": time_window_spec(p.get("time_window")),
        "rate_hz": p.get("rate_hz"),
        "units": unit_spec(p.get("unit")),
    }


def unit_spec(specs: list[str] | None) -> dict[str, str]:
    """``--unit KIND=UNIT`` (repeated) → ``{kind: unit}`` (checked with the mapping's
    ``[units]``: an unknown kind or unit names the valid ones)."""
    from navtool.errors import ConfigError

    out = {}
    for spec in specs or ():
        kind, sep, unit = str(spec).partition("=")
        if not sep or not kind.strip() or not unit.strip():
            raise ConfigError(f"--unit {spec}: expected KIND=UNIT, e.g. accel=g or gyro=deg/s")
        kind, unit = kind.strip(), unit.strip()
        from navtool.io.mapping import UNIT_KEYS
        from navtool.io.units import factor

        if kind not in UNIT_KEYS:
            raise ConfigError(
                f"--unit {spec}: unknown kind {kind!r}; valid: {', '.join(UNIT_KEYS)}"
            )
        try:
            factor(UNIT_KEYS[kind], unit)
        except ConfigError as exc:
            raise ConfigError(f"--unit {spec}: {exc}") from exc
        out[kind] = unit
    return out


def time_window_spec(spec: str | None) -> tuple[float, float] | None:
    """``--time-window START:END`` → (start, end) s, or None when not given."""
    from navtool.errors import ConfigError

    if not spec:
        return None
    try:
        a, b = (float(x) for x in spec.split(":"))
    except ValueError as exc:
        raise ConfigError(
            f"--time-window {spec}: expected START:END in seconds, e.g. 0:74.5"
        ) from exc
    return a, b


def report_call(p: dict) -> dict:
    """`navtool report`'s parameters → the keywords of ``navtool.api.report_files``."""

    def path(k):
        return None if p[k] is None else Path(p[k])

    files = {"json": "json_path", "markdown": "markdown_path", "junit": "junit_path"}
    return {
        "fused": Path(p["fused"]),
        "out_dir": Path(p["out_dir"]),
        "baseline": path("baseline"),
        "max_regression": p["max_regression"],
        "paths": {k: path(v) for k, v in (files | {"html": "html_path"}).items()},
        "write_mcap": path("write_mcap"),
        "reference": p["reference"],
        "reference_origin": triple(p["reference_origin"], "--reference-origin", "LAT,LON,ALT"),
        "alignment": p["alignment"],
        "reference_file": path("reference_file"),
        "reference_point": triple(p["reference_point"], "--reference-point", "X,Y,Z in metres"),
        "fail_if": list(p["fail_if"] or ()),
    }


def triple(value: str | None, option: str, what: str) -> tuple[float, float, float] | None:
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


def windows(specs: list[str]) -> tuple[tuple[float, float], ...]:
    """``--gnss-outage`` values, each START:DURATION or several joined by commas."""
    return tuple(window(w) for s in specs for w in s.split(",") if w.strip())


def window(spec: str) -> tuple[float, float]:
    from navtool.errors import ConfigError

    try:
        a, d = spec.split(":")
        return float(a), float(d)
    except ValueError as exc:
        raise ConfigError(
            f"outage '{spec}': expected START:DURATION in seconds, e.g. 120:45 (several: "
            "120:45,300:30 or the option repeated)"
        ) from exc
