"""The real RTK car drive (rtklibexplorer/GNSS_IMU, first 270 s): RTKLIB .pos read with its
σ and fix quality, the IMU CSV on GPS week/TOW, and the fusion scored against RTK fixes
hidden in four 30 s windows, on the GNSS clock."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from navtool.io import read_recording
from navtool.io.mapping import Mapping
from navtool.io.sniff import sniff

RTK = Path(__file__).parent / "data" / "rtklib_car_rtk_half1"
sys.path.insert(0, str(Path(__file__).parent.parent / "bench"))


def test_rtklib_pos_reads_with_its_sigma_and_quality():
    assert sniff(RTK / "gnss_rtk.pos") == "rtklib"
    rec = read_recording([RTK / "imu_gpst.csv", RTK / "gnss_rtk.pos"], Mapping.load("rtklib_car"))
    g = rec.gnss
    assert len(g) == 1080 and np.all(np.asarray(g.status) == 2)  # RTK fix/float: GBAS
    # first epoch 2025/07/08 19:34:18.499 GPST = 19:34:00.499 UTC (18 leap seconds)
    import datetime as dt

    first = dt.datetime.fromtimestamp(g.t_ns[0] * 1e-9, dt.timezone.utc)
    assert first.strftime("%H:%M:%S.%f")[:12] == "19:34:00.499"
    sig = np.sqrt(np.asarray(g.pos_cov_m2)[:, [0, 1, 2], [0, 1, 2]])
    assert np.median(sig[:, 0]) == pytest.approx(0.0099, abs=1e-3)  # sde of a fixed epoch
    assert g.vel_n_mps is not None and np.isfinite(g.vel_n_mps).all()
    # the IMU on the same clock: its first sample 3.36 s before the first fix
    assert (g.t_ns[0] - rec.imu.t_ns[0]) * 1e-9 == pytest.approx(-3.355, abs=0.01)


def test_rtk_car_masked_windows_on_the_gnss_clock():
    """Four 30 s windows of RTK fixes hidden (no wheel speed: the IMU and the no-sideslip
    constraint bridge them). Measured: median drift 0.64 % (max 0.84 %), RMS at the unmasked
    fixes 0.057 m on the GNSS clock (1.6 m on the IMU's: its ticks lag GPS time by ~0.17 s;
    0.14 m while the fixes after an outage were refused ten in a row);
    the car's 89 standing fixes (RTK repeats the position to 1e-7°) are kept; the IMU's 176°
    yaw (mounted facing backwards) is measured without wheels, from the receiver's speed."""
    from score_rtk import score

    sc, res, _ = score(RTK)
    assert len(sc["windows"]) == 4
    assert sc["drift_pct"]["median"] < 1.0, sc["drift_pct"]
    assert sc["drift_pct"]["max"] < 1.0
    assert sc["rms_outside_m"] < 0.08
    # no run of refusals after an outage: the first fix re-anchors (only the start of the
    # motion, 41-44 s, still has some)
    n = res.nis["gnss"]
    t_rej = n[n[:, 2] == 0, 0]
    assert np.sum(t_rej > 60) < 5  # measured: 1 (was 31: runs of 10 after the windows)
    assert res.counts["gnss"]["no_fix"] == 0
    assert res.init["time_base"].startswith("gnss")
    assert res.counts["nhc"]["used"] > 1000
    assert any("mounted 176°" in w for w in res.warnings)


def test_rtk_car_causal_filter_converges_with_its_mounting_and_clock():
    """The causal filter (--no-smooth) on the same windows: 95 % median drift with the IMU
    taken as facing forward and the GNSS clock held at a coarse 0.35 s; 10.7 % with the
    mounting measured and the clock a free state (the issue's bar, 5 %, is not met yet),
    and its self-check says it is not to be trusted where it is not."""
    from score_rtk import score

    sc, res, _ = score(RTK, smooth=False)
    assert sc["drift_pct"]["median"] < 15.0, sc["drift_pct"]
    assert 0.15 < res.states["gnss_time_offset_s"][-1] < 0.25  # the data's 0.18 s


def test_report_scores_either_time_base_alike(cli, tmp_path):
    """The report puts the fixes on the solutions' clock: shifted onto the IMU's by the
    estimated offset, or as they are when `fuse --time-base gnss` stamped the solutions on
    the receiver's (a second shift doubled the error); it says which clock it used."""
    import json

    ins = [RTK / "imu_gpst.csv", RTK / "gnss_rtk.pos", "-m", "rtklib_car"]
    rms = {}
    for tb in ("imu", "gnss"):
        assert cli("fuse", *ins, "--time-base", tb, "-o", tmp_path / f"{tb}.mcap").code == 0
        assert cli("report", tmp_path / f"{tb}.mcap", "-o", tmp_path / tb).code == 0
        m = json.loads((tmp_path / tb / "metrics.json").read_text())
        rms[tb] = m["smoothed"]["horizontal"]["rms_m"]
        assert m["time_base"].startswith(tb)
        assert f"Time base: {tb}" in (tmp_path / tb / "summary.md").read_text()
    assert rms["gnss"] == pytest.approx(rms["imu"], rel=0.05) and rms["gnss"] < 0.05
