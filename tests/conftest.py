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


# the wheel-speed and steering messages of a Toyota's chassis bus as opendbc describes them
# (toyota_nodsu_pt_generated.dbc: big-endian, km/h with an offset, the steering wheel's angle)
TOYOTA_DBC = """VERSION ""

BS_:

BU_: XXX

BO_ 170 WHEEL_SPEEDS: 8 XXX
 SG_ WHEEL_SPEED_FR : 7|16@0+ (0.01,-67.67) [0|250] "km/h" XXX
 SG_ WHEEL_SPEED_FL : 23|16@0+ (0.01,-67.67) [0|250] "km/h" XXX
 SG_ WHEEL_SPEED_RR : 39|16@0+ (0.01,-67.67) [0|250] "km/h" XXX
 SG_ WHEEL_SPEED_RL : 55|16@0+ (0.01,-67.67) [0|250] "km/h" XXX

BO_ 37 STEER_ANGLE_SENSOR: 8 XXX
 SG_ STEER_ANGLE : 3|12@0- (1.5,0) [-500|500] "deg" XXX
 SG_ STEER_FRACTION : 39|4@0- (0.1,0) [-0.7|0.7] "deg" XXX
 SG_ STEER_RATE : 35|12@0- (1,0) [-2000|2000] "deg/s" XXX
"""


def truth_rms(res, rec) -> float:
    """Horizontal RMS (m) of a fused solution against a simulated drive's truth, the
    constant ENU offset between them taken out (runs about different first fixes)."""
    import numpy as np

    gt = rec.references["/ground_truth/odom"]
    sol = res.solutions["fused"]
    ref = np.stack([np.interp(sol.t_ns, gt.t_ns, gt.pos_n_m[:, k]) for k in range(2)], 1)
    e = sol.pos_n_m[:, :2] - ref
    return float(np.sqrt(np.mean(np.sum((e - np.median(e, axis=0)) ** 2, axis=1))))
