"""What every navtool command shares: the typer app, the input options, output helpers and
the reading of the inputs. Its own module so the command modules (``cli``, ``cli_calibrate``,
``cli_batch``) depend on it and not on each other (no import cycle)."""

from __future__ import annotations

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
    None, "--dbc", help="DBC file(s) decoding raw CAN inputs (or list the .dbc as an input)"
)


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
    skip: tuple[str, ...] = (),
    dbc: list[Path] | None = None,
):
    """The inputs of a command as one recording, the readers' notes printed as warnings."""
    from navtool.api import read_inputs

    return read_inputs(
        inputs, mapping, topic, msg_dir, time, drop_invalid, require, skip, dbc, warn
    )
