"""The library API (navtool.load / fuse / report): the CLI's numbers from Python."""

from __future__ import annotations

import json
from pathlib import Path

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
