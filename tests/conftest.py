"""Shared helpers: paths of the real test recordings, and running the CLI in-process."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

DATA = Path(__file__).parent / "data"
JACKAL = DATA / "rl_jackal_test2" / "test2.bag"
HUSKY = DATA / "rl_husky_test1" / "test1.bag"
XIO = DATA / "xio_fusion_sensor_data" / "sensor_data.csv"
NEU = DATA / "neu_car_circles_vn100_csv" / "data_going_in_circles.csv"
XSENS = DATA / "xsens_tilt_laser_bag" / "tilt_laser.bag"
ULOG = DATA / "px4_ulog_small" / "sample_log_small.ulg"


class CliResult:
    def __init__(self, code: int, out: str, err: str):
        self.code, self.out, self.err = code, out, err


@pytest.fixture
def cli(capsys, monkeypatch):
    """Run ``navtool ARGS`` through the real entry point; returns exit code, stdout, stderr."""
    from navtool.cli import main

    def run(*args: str) -> CliResult:
        monkeypatch.setattr(sys, "argv", ["navtool", *map(str, args)])
        code = 0
        try:
            main()
        except SystemExit as e:
            code = e.code if isinstance(e.code, int) else (0 if e.code is None else 1)
        cap = capsys.readouterr()
        return CliResult(code, cap.out, cap.err)

    return run
