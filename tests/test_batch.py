"""navtool batch: a small fleet of logs (different vehicles and containers, a truncated
file, a log in the wrong unit) on both engines, the cache, thresholds and the baseline."""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET
from dataclasses import replace

import pytest

from navtool.io import write_recording
from navtool.io.writers.bag1 import write_ros1_bag
from navtool.sim import simulate
from navtool.sim.profiles import Vehicle

GOOD = ("car-a", "car-b", "van", "car-a-ros1")


@pytest.fixture(scope="module")
def fleet(tmp_path_factory):
    d = tmp_path_factory.mktemp("fleet")
    logs = d / "logs"
    logs.mkdir()
    write_recording(simulate("drive", seed=1, duration_s=90, n_outages=1), logs / "a.mcap")
    write_recording(
        simulate("drive", seed=2, duration_s=90, n_outages=0, profile="consumer"),
        logs / "b.mcap",
    )
    van = Vehicle(wheelbase_m=3.6, imu_lever_m=(1.8, 0.0, 0.8), gnss_lever_m=(2.0, 0.0, 2.4))
    write_recording(
        simulate("drive", seed=3, duration_s=90, n_outages=1, vehicle=van), logs / "v.mcap"
    )
    (d / "van.toml").write_text(
        "[vehicle]\nwheelbase_m = 3.6\nimu_lever_m = [1.8, 0, 0.8]\ngnss_lever_m = [2.0, 0, 2.4]\n"
    )
    write_ros1_bag(simulate("drive", seed=1, duration_s=90, n_outages=1), logs / "a1.bag")
    # cut before its first chunk ends: nothing to recover
    (logs / "cut.mcap").write_bytes((logs / "a.mcap").read_bytes()[:2_000])
    kmh = simulate("drive", seed=4, duration_s=90, n_outages=0)
    kmh = replace(kmh, wheel=replace(kmh.wheel, speed_mps=kmh.wheel.speed_mps * 3.6))
    write_recording(kmh, logs / "kmh.mcap")
    (d / "fleet.toml").write_text(
        """
[defaults]
fail_if = ["fused.horizontal.rms_m > 3"]

[[log]]
path = "logs/a.mcap"
id = "car-a"
labels = { vehicle = "car", date = "2026-12-16" }

[[log]]
path = "logs/b.mcap"
id = "car-b"
args = ["--steering-ratio", "15"]
labels = { vehicle = "car" }

[[log]]
path = "logs/v.mcap"
id = "van"
config = "van.toml"
outages = ["30:15"]
labels = { vehicle = "van" }

[[log]]
path = "logs/a1.bag"
id = "car-a-ros1"
report_args = ["--reference-origin", "45.07,7.68,240"]  # a ROS 1 bag has no navtool.origin
labels = { vehicle = "car" }

[[log]]
path = "logs/cut.mcap"
id = "truncated"

[[log]]
path = "logs/kmh.mcap"
id = "kmh"
"""
    )
    return d


def _summary(out):
    return json.loads((out / "summary.json").read_text())


def test_batch_local_then_cache_then_ray(fleet, cli):
    out = fleet / "out"
    r = cli("batch", fleet / "fleet.toml", "-o", out, "--jobs", "2")
    assert r.code == 2, r.out + r.err  # two logs could not be processed
    assert "Traceback" not in r.out + r.err
    s = _summary(out)
    rows = {x["id"]: x for x in s["logs"]}
    assert [x["id"] for x in s["logs"]] == [*GOOD, "truncated", "kmh"]  # the manifest's order
    for i in GOOD:
        assert rows[i]["status"] == "ok", rows[i]
        assert rows[i]["rms_m"] < 2.0 and rows[i]["distance_km"] > 0.3
        assert rows[i]["duration_s"] == pytest.approx(90, abs=3)
        assert (out / i / "fused.mcap").exists() and (out / i / "report" / "report.html").exists()
    assert rows["van"]["outages"] >= 1 and rows["van"]["drift_max_pct"] < 2
    assert rows["car-a"]["labels"] == {"vehicle": "car", "date": "2026-12-16"}
    # the same drive as MCAP and as a ROS 1 bag (ENU about the first fix, not the simulator's
    # origin): the same result
    assert rows["car-a-ros1"]["rms_m"] == pytest.approx(rows["car-a"]["rms_m"], rel=1e-3)
    assert rows["truncated"]["status"] == "error" and "truncated" in rows["truncated"]["error"]
    assert rows["kmh"]["status"] == "error" and "km/h" in rows["kmh"]["error"]
    assert s["exit_code"] == 2
    agg = s["aggregates"]
    assert agg["all"]["logs"] == 4 and set(agg["per_vehicle"]) == {"car", "van"}
    # JUnit: one case per log and one per threshold and log
    suite = ET.parse(out / "junit.xml").getroot()
    cases = suite.findall("testcase")
    assert len(cases) == 6 + 4 and suite.get("errors") == "2" and suite.get("failures") == "0"
    assert sum(c.find("error") is not None for c in cases) == 2
    html = (out / "index.html").read_text()
    assert 'href="van/report/report.html"' in html and "data:image/png;base64" in html
    assert "<script" not in html

    # a second run is served from the cache, and says so
    r2 = cli("batch", fleet / "fleet.toml", "-o", out, "--jobs", "2")
    assert r2.code == 2 and "(6 from the cache)" in r2.out
    s2 = _summary(out)
    assert all(x["cached"] for x in s2["logs"])
    assert [x.get("rms_m") for x in s2["logs"]] == [x.get("rms_m") for x in s["logs"]]

    # the same batch on Ray (a local Ray with 2 CPUs): the same metrics
    pytest.importorskip("ray")
    out_ray = fleet / "out_ray"
    r3 = cli("batch", fleet / "fleet.toml", "-o", out_ray, "--engine", "ray", "--jobs", "2")
    assert r3.code == 2, r3.out + r3.err
    s3 = _summary(out_ray)
    assert [x["status"] for x in s3["logs"]] == [x["status"] for x in s["logs"]]
    for i in GOOD:
        a = json.loads((out / i / "metrics.json").read_text())
        b = json.loads((out_ray / i / "metrics.json").read_text())
        a.pop("input"), b.pop("input")
        assert a == b


def test_batch_thresholds_baseline_and_timeout(fleet, cli):
    logs = fleet / "logs"
    out = fleet / "good"
    args = ("batch", logs / "a.mcap", logs / "v.mcap", "-o", out, "--jobs", "2")
    r = cli(*args, "--fail-if", "row.wall_s > 1000")
    assert r.code == 0, r.out + r.err
    # a fleet threshold that fails: exit 1, named in the JUnit
    r = cli(*args, "--fail-if", "fleet.fused.horizontal.rms_m.max > 0.01")
    assert r.code == 1 and "FAIL fleet" in r.out
    suite = ET.parse(out / "junit.xml").getroot()
    assert suite.get("failures") == "1"
    # a metric the logs do not have fails its threshold (a CI must not pass on nothing)
    r = cli(*args, "--fail-if", "fused.no_such.metric > 1")
    assert r.code == 1 and "has no metric" in (out / "summary.md").read_text()
    # against itself as baseline: no regression
    base = fleet / "base"
    import shutil

    shutil.copytree(out, base)
    r = cli(*args, "--baseline", base)
    assert r.code == 0 and "regression" in (out / "summary.md").read_text()
    # a baseline whose figures were better: the log got worse, by how much
    s = json.loads((base / "summary.json").read_text())
    s["logs"][0]["rms_m"] *= 0.5
    (base / "summary.json").write_text(json.dumps(s))
    r = cli(*args, "--baseline", base)
    assert r.code == 1 and "+100.0 %" in r.out
    # a CSV manifest: labels from the extra columns, outages ';'-separated, fuse args
    (fleet / "m.csv").write_text(
        "path,id,vehicle,outages,args\n"
        "logs/a.mcap,a-masked,car,20:10;50:10,\n"
        "logs/v.mcap,v-long,van,,--wheelbase 3.6\n"
    )
    r = cli("batch", fleet / "m.csv", "-o", fleet / "csv", "--jobs", "2")
    assert r.code == 0, r.out + r.err
    rows = {x["id"]: x for x in json.loads((fleet / "csv" / "summary.json").read_text())["logs"]}
    assert rows["a-masked"]["labels"] == {"vehicle": "car"} and rows["a-masked"]["outages"] >= 2
    assert "--wheelbase 3.6" in (fleet / "csv" / "v-long" / "log.txt").read_text()
    # the free-form option reached the fusion (its configuration in the fused MCAP)
    from navtool.io.readers.results import read_fused

    fm = read_fused(fleet / "csv" / "v-long" / "fused.mcap", None).meta["navtool.fuse"]
    assert json.loads(fm["config"])["vehicle"]["wheelbase_m"] == 3.6
    (fleet / "bad.csv").write_text("path,id\nlogs/nope.mcap,x\n")
    r = cli("batch", fleet / "bad.csv", "-o", fleet / "x")
    assert r.code == 2 and "bad.csv row 2" in r.err and "no such file" in r.err
    # a log over its time budget is a row, not the end of the batch
    r = cli("batch", logs / "v.mcap", "-o", fleet / "slow", "--timeout", "0.5", "--force")
    assert r.code == 2 and "timed out after 0.5 s" in r.out
    # bad usage is one line
    r = cli("batch", fleet / "nothing-here", "-o", fleet / "x")
    assert r.code == 2 and "no such file" in r.err
    r = cli("batch", logs / "a.mcap", "-o", fleet / "x", "--fail-if", "fleet.fused.rms > 1")
    assert r.code == 2 and "fleet.<metric>" in r.err


def test_batch_skips_an_unplaceable_automatic_reference_and_keeps_fuse_figures(cli, tmp_path):
    """Logs whose /ground_truth/odom lies in a map frame of unknown origin (a ROS 1 bag has
    no navtool.origin): every log of the batch ended as an error row (0 processed), because
    the report refused the *automatically picked* reference. Now it is skipped for the
    fixes, said in the row's reference; named by the user it is an error row that still
    carries the fusion's figures."""
    logs = tmp_path / "logs"
    logs.mkdir()
    for i in (1, 2):
        write_ros1_bag(simulate("drive", seed=i, duration_s=60, n_outages=0), logs / f"{i}.bag")
    spec = tmp_path / "fleet.toml"
    spec.write_text(
        '[[log]]\npath = "logs/1.bag"\nid = "one"\n[[log]]\npath = "logs/2.bag"\nid = "two"\n'
    )
    r = cli("batch", spec, "-o", tmp_path / "out")
    rows = {x["id"]: x for x in _summary(tmp_path / "out")["logs"]}
    assert r.code == 0, r.err
    for x in rows.values():
        assert x["status"] == "ok", x
        assert "GNSS fixes" in x["reference"] and "/ground_truth/odom skipped" in x["reference"]
        assert x["rms_m"] is not None and x["distance_km"] > 0.1
    named = tmp_path / "named.toml"
    named.write_text('[[log]]\npath = "logs/1.bag"\nid = "one"\nreference = "/ground_truth/odom"\n')
    r = cli("batch", named, "-o", tmp_path / "out2")
    row = _summary(tmp_path / "out2")["logs"][0]
    assert row["status"] == "error" and "--reference-origin" in row["error"]
    assert "report failed (the fusion ran)" in row["error"]
    assert row["distance_km"] > 0.1 and row["duration_s"] > 50


def test_batch_finds_every_kind_of_log_in_a_folder(tmp_path):
    """A fleet folder as teams fill it: a zipped phone export (Sensor Logger), a comma2k19
    segment directory, a GPX track, an RTKLIB .pos, a GnssLogger .txt and a candump .log
    among the logs — each one log (the zips were skipped, a segment's arrays or an export's
    CSVs would have been logs each; .txt/.log files were never taken); a README is none."""
    import shutil
    import zipfile

    from conftest import DATA

    from navtool.batch.spec import _expand

    root = tmp_path / "fleet"
    root.mkdir()
    shutil.copytree(DATA / "comma2k19_car_minute", root / "segment")
    export = tmp_path / "export"
    export.mkdir()
    (export / "Gyroscope.csv").write_text("time,seconds_elapsed,z,y,x\n1,0,0,0,0\n")
    (export / "Accelerometer.csv").write_text("time,seconds_elapsed,z,y,x\n1,0,0,0,0\n")
    with zipfile.ZipFile(root / "phone.zip", "w") as z:
        for p in export.iterdir():
            z.write(p, p.name)
    with zipfile.ZipFile(root / "photos.zip", "w") as z:  # not a log
        z.writestr("a.txt", "x")
    (root / "track.gpx").write_text("<gpx></gpx>")
    (root / "rover.POS").write_text("% x\n")
    # text logs known by their content (a GnssLogger log, a candump CAN log), not a README
    (root / "gnss_log_2026_01_01.txt").write_text("# Fix,Provider,LatitudeDegrees\n")
    (root / "can0.log").write_text("(1767225600.000000) can0 123#0011223344556677\n")
    (root / "README.txt").write_text("the test drives of week 52\n")
    names = sorted(p.name for p in _expand(str(root)))
    want = ["can0.log", "gnss_log_2026_01_01.txt", "phone.zip", "rover.POS", "segment",
            "track.gpx"]  # fmt: skip
    assert names == want, names


def test_batch_takes_a_folder_of_an_imu_log_and_its_receivers_as_one_drive(tmp_path, cli):
    """A fleet folder with one sub-folder per drive, each an IMU CSV and its receiver's
    RTKLIB .pos (the shared RTK car's two files): one log per drive, fused as `navtool fuse
    DIR` reads it — each file had been a log of its own ("no imu stream" for the .pos, the
    CSV fused without GNSS). Two bags beside one .pos stay logs each."""
    import shutil

    from conftest import DATA

    from navtool.batch.spec import _expand

    root = tmp_path / "fleet"
    shutil.copytree(DATA / "rtklib_car_rtk_half1", root / "drive_0708")
    (root / "robots").mkdir()
    for n in ("a.bag", "b.bag"):
        shutil.copy(DATA / "rl_jackal_test2" / "test2.bag", root / "robots" / n)
    shutil.copy(DATA / "rtklib_car_rtk_half1" / "gnss_rtk.pos", root / "robots" / "base.pos")
    names = sorted(str(p.relative_to(root)) for p in _expand(str(root)))
    assert names == ["drive_0708", "robots/a.bag", "robots/b.bag", "robots/base.pos"], names
    assert [p.name for p in _expand(str(root / "drive_0708"))] == ["drive_0708"]
    r = cli("batch", root / "drive_0708", "-o", tmp_path / "out", "-j", "1")
    assert r.code == 0, r.err + r.out
    assert "1/1 logs processed" in r.out + r.err
