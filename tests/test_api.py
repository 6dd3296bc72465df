"""The library API (navtool.load / fuse / report): the CLI's numbers from Python."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import navtool

SAMPLE = Path(__file__).parent.parent / "sample_logs" / "drive.mcap"


def test_api_gives_the_clis_numbers(cli, tmp_path):
    rec = navtool.load([SAMPLE])
    with pytest.warns(navtool.NavtoolWarning, match="lever arm"):  # as res.warnings, via warnings
        r = navtool.fuse(rec)
    assert set(r.checks) == set(r.solutions) and r.checks["fused"]["verdict"] == "pass"
    out = r.write(tmp_path / "api.mcap")
    rep = navtool.report(out)
    assert rep.verdicts["fused"] == "pass"
    assert cli("fuse", SAMPLE, "-o", tmp_path / "cli.mcap").code == 0
    assert cli("report", tmp_path / "cli.mcap", "-o", tmp_path / "rep").code == 0
    m = json.loads((tmp_path / "rep" / "metrics.json").read_text())
    for k in ("rms_m", "max_m", "cep95_m"):
        assert rep.metrics["smoothed"]["horizontal"][k] == m["smoothed"]["horizontal"][k]
    files = rep.write(tmp_path / "apirep")
    assert {p.name for p in files} == {"metrics.json", "summary.md", "junit.xml", "report.html"}
    assert (tmp_path / "apirep" / "trajectory_map.png").exists()
    assert "navtool report" in rep._repr_markdown_()
    html = rep._repr_html_()  # a notebook's view: the figures inline
    assert html.count("data:image/png;base64,") >= 5 and "Self-checks against the inputs" in html


@pytest.mark.filterwarnings("ignore::navtool.NavtoolWarning")
def test_api_frame_and_unbound_write(tmp_path):
    pytest.importorskip("pandas")
    from navtool.nav import fuse

    rec = navtool.load(SAMPLE)
    res = fuse(rec)  # the numerical function: no recording bound, write says so
    with pytest.raises(navtool.NavtoolError, match="navtool.fuse"):
        res.write(tmp_path / "x.mcap")
    df = navtool.fuse(rec).frame("fused")
    imu = rec.frame("imu")  # the input streams too, units in the column names
    assert list(imu.columns[:4]) == ["t_s", "accel_x_mps2", "accel_y_mps2", "accel_z_mps2"]
    assert len(imu) == len(rec.imu) and imu["accel_z_mps2"].mean() > 9.0
    assert {"lat_deg", "sigma_e_m", "status"} <= set(rec.frame("gnss").columns)
    with pytest.raises(KeyError, match="streams"):
        rec.frame("radar")
    assert {"t_s", "east_m", "north_m", "yaw_deg"} <= set(df.columns) and len(df) == len(
        res.solutions["fused"]
    )


def test_the_example_script_runs(tmp_path):
    """examples/api_sample.py, the README's API section, runs on a fresh install."""
    import subprocess
    import sys

    script = Path(__file__).parent.parent / "examples" / "api_sample.py"
    r = subprocess.run(
        [sys.executable, str(script), str(tmp_path)], capture_output=True, text=True, timeout=300
    )
    assert r.returncode == 0, r.stderr
    assert "smoothed: horizontal RMS" in r.stdout and "'fused': 'pass'" in r.stdout
    assert (tmp_path / "fused.mcap").exists() and (tmp_path / "report" / "report.html").exists()


def test_api_calibrate_recovers_parameters_and_writes_the_clis_file(cli, tmp_path):
    from navtool.io import write_recording
    from navtool.sim import sim_truth, simulate

    rec = simulate("tumble", seed=2, profile="raw")
    tr = sim_truth(rec)
    cal = navtool.calibrate("accel", rec, gravity_mps2=float(tr["gravity_mps2"]))
    M, Mt = np.array(cal.sections["accel"]["matrix"]), tr["accel_matrix"]
    assert np.max(np.abs(M.T @ M - Mt.T @ Mt)) < 0.002  # up to a rotation, within 0.2 %
    np.testing.assert_allclose(cal.sections["accel"]["offset_mps2"], tr["accel_offset_mps2"],
                               atol=0.01)  # fmt: skip
    # the file API = the command's file (gyro then uses the accel section already in it)
    log = write_recording(rec, tmp_path / "tumble.mcap")
    g = str(float(tr["gravity_mps2"]))
    assert cli("calibrate", "accel", log, "-o", tmp_path / "cli.json", "--gravity", g).code == 0
    assert cli("calibrate", "gyro", log, "-o", tmp_path / "cli.json").code == 0
    from navtool.api import calibrate_files

    calibrate_files("accel", [log], tmp_path / "api.json", gravity_mps2=float(g))
    calibrate_files("gyro", [log], tmp_path / "api.json")
    a, b = (json.loads((tmp_path / f).read_text()) for f in ("cli.json", "api.json"))
    for d in (a, b):
        d["source"].pop("navtool_version")
    assert a == b and {"accel", "gyro"} <= set(a)
    with pytest.raises(navtool.NavtoolError, match="use one of accel"):
        navtool.calibrate("compass", rec)


def test_api_batch_and_the_workers_calls(tmp_path):
    from navtool.batch.worker import calls

    res = navtool.batch(
        [str(SAMPLE)], tmp_path / "b", jobs=1, fail_if=["fused.horizontal.rms_m > 0"]
    )
    assert [r["status"] for r in res.rows] == ["ok"] and res.exit_code == 1
    assert [v.name for v in res.failed] == ["fused.horizontal.rms_m > 0"]
    assert (
        res.metrics["drive"]["fused"]["horizontal_outside_outages"]["rms_m"] == res.rows[0]["rms_m"]
    )
    assert {p.name for p in res.paths} >= {"summary.json", "junit.xml", "index.html"}
    # a job as API calls: its free-form options override its fields, outages add up
    job = {"inputs": [str(SAMPLE)], "mapping": "xio", "config": None, "calib": "c.json",
           "outages": ["10:5"], "args": ["--calib", "mine.json", "--gnss-outage", "50:5",
                                         "--no-smooth"],
           "reference": "/ground_truth", "report_args": ["--alignment", "se3"]}  # fmt: skip
    (fuse_name, fk), (report_name, rk) = calls(job, tmp_path)
    assert (fuse_name, report_name) == ("fuse_files", "report_files")
    assert fk["mapping"] == "xio" and fk["calib"] == "mine.json" and fk["smooth"] is False
    assert fk["config"].outages_s == ((10.0, 5.0), (50.0, 5.0))
    assert rk["reference"] == "/ground_truth" and rk["alignment"] == "se3"
    job["args"] = ["--wheelbase", "two"]
    with pytest.raises(navtool.NavtoolError, match="options '--wheelbase two'.*two"):
        calls(job, tmp_path)


@pytest.mark.filterwarnings("ignore::navtool.NavtoolWarning")
def test_progress_reaches_a_listener():
    import navtool.progress

    events = []
    with navtool.progress.listen(lambda what, done, total, state: events.append((what, state))):
        navtool.load(SAMPLE)
    assert ("reading drive.mcap", "start") in events and ("reading drive.mcap", "end") in events
    n = len(events)
    navtool.load(SAMPLE)  # outside the block: not called
    assert len(events) == n
    got = []
    with navtool.progress.listen(lambda *e: got.append(e)):
        with navtool.progress.task("batch") as update:  # a total known only later
            update(1, total=3)
            update(2)
    assert got == [("batch", 0, None, "start"), ("batch", 1, 3, "update"),
                   ("batch", 2, 3, "update"), ("batch", 2, 3, "end")]  # fmt: skip
