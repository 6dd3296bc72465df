"""Report: metrics checked against errors computed independently from the simulator's truth,
thresholds (pass → 0, fail → 1 with JUnit, malformed → 2), HTML and the MCAP written back."""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from navtool.io import write_recording
from navtool.sim import sim_truth, simulate


@pytest.fixture(scope="module")
def fused(tmp_path_factory):
    from navtool.io.writers.fused_out import write_fused
    from navtool.nav import fuse

    d = tmp_path_factory.mktemp("rep")
    rec = simulate("drive", seed=8, duration_s=240, n_outages=1, outage_s=(30, 40))
    src = write_recording(rec, d / "d.mcap")
    from navtool.io import read_recording

    rec2 = read_recording(src)
    res = fuse(rec2)
    out = write_fused(d / "f.mcap", rec2, res, {}, None)
    return rec, res, out, d


def test_metrics_match_independent_truth_errors(cli, fused):
    rec, res, out, d = fused
    r = cli("report", out, "-o", d / "r1")
    assert r.code == 0, r.err
    m = json.loads((d / "r1" / "metrics.json").read_text())
    gt = rec.references["/ground_truth/odom"]
    s = res.solutions["fused"]
    t = s.t_ns
    e = np.hypot(
        *(
            s.pos_n_m[:, :2]
            - np.stack([np.interp(t, gt.t_ns, gt.pos_n_m[:, i]) for i in range(2)], 1)
        ).T
    )
    assert m["fused"]["horizontal"]["rms_m"] == pytest.approx(np.sqrt(np.mean(e**2)), rel=1e-3)
    assert m["fused"]["horizontal"]["max_m"] == pytest.approx(e.max(), rel=1e-3)
    assert m["fused"]["horizontal"]["cep95_m"] == pytest.approx(np.percentile(e, 95), rel=1e-3)
    assert m["fused"]["outage"]["count"] == 1
    assert m["smoothed"]["horizontal"] == m["fused"]["horizontal"]
    for k in ("ape", "rpe", "consistency", "heading", "speed", "vertical", "attitude"):
        assert k in m["fused"]
    # roll/pitch against the truth, recomputed here
    from scipy.spatial.transform import Rotation, Slerp

    qs = Slerp(gt.t_ns.astype(float), Rotation.from_quat(gt.quat_nb_xyzw))(
        np.clip(t.astype(float), gt.t_ns[0], gt.t_ns[-1])
    )
    de = Rotation.from_quat(s.quat_nb_xyzw).as_euler("ZYX") - qs.as_euler("ZYX")
    de = (de + np.pi) % (2 * np.pi) - np.pi
    roll = np.degrees(np.sqrt(np.mean(de[:, 2] ** 2)))
    assert m["fused"]["attitude"]["roll_rms_deg"] == pytest.approx(roll, rel=1e-3)
    html = (d / "r1" / "report.html").read_text()
    assert html.count("data:image/png;base64,") >= 4 and "http" not in html.split("<body>")[1]
    for fig in ("enu_error", "error_cdf", "nees", "outage_zoom", "calibration_states"):
        assert f'alt="{fig}"' in html and (d / "r1" / f"{fig}.png").exists()
    # the per-outage table: the outage's distance and the fused max error, as in the JSON
    o = m["fused"]["outage"]["list"][0]
    assert "<th>fused max m</th>" in html and f"<td>{o['max_error_m']:.2f}</td>" in html
    assert f"<td>{o['distance_m']:.0f}</td>" in html
    # the χ² verdicts: NEES per epoch against its 2-dof band, recomputed here from the truth
    from scipy.stats import chi2

    c = m["smoothed"]["consistency"]
    sm = res.solutions["smoothed"]
    err = sm.pos_n_m[:, :2] - np.stack(
        [np.interp(sm.t_ns, gt.t_ns, gt.pos_n_m[:, i]) for i in range(2)], 1
    )
    C = np.asarray(sm.pos_cov_m2)[:, :2, :2]
    nees = np.einsum("ni,nij,nj->n", err, np.linalg.inv(C), err)
    inside = np.mean((nees >= chi2.ppf(0.025, 2)) & (nees <= chi2.ppf(0.975, 2)))
    assert c["nees_in_band_fraction"] == pytest.approx(inside, abs=0.02)
    assert c["nees_verdict"] in ("consistent", "overconfident", "pessimistic")
    assert m["nis_consistency"]["gnss"]["verdict"] == "consistent"
    md = (d / "r1" / "summary.md").read_text()
    assert f"Input: `{out}` (navtool " in md and "alignment: none" in md
    assert "Consistency" in md and "position NEES" in md and "gnss innovations" in md
    # without --fail-if the JUnit still has test cases (Jenkins fails an empty suite): the
    # report, and each χ² consistency verdict
    suite = ET.parse(d / "r1" / "junit.xml").getroot()
    names = [c.get("name") for c in suite.findall("testcase")]
    assert names[0] == "report generated" and int(suite.get("tests")) == len(names)
    assert any(n.startswith("fused: position NEES") for n in names)
    assert any(n.startswith("gnss innovations") for n in names)
    # the console names the files it wrote
    assert str(d / "r1" / "metrics.json") in r.out


def test_thresholds_pass_fail_and_malformed(cli, fused):
    _, _, out, d = fused
    r = cli("report", out, "-o", d / "r2", "--fail-if", "fused.horizontal.rms_m > 5")
    assert r.code == 0
    # against the GNSS fixes, heading and speed exist too (course and speed of the track)
    r = cli(
        "report",
        out,
        "-o",
        d / "r2g",
        "--reference",
        "/gnss/fix",
        "--fail-if",
        "fused.heading.rms_deg > 20",
        "--fail-if",
        "fused.speed.rms_mps > 3",
    )
    assert r.code == 0, r.err
    r = cli("report", out, "-o", d / "r3", "--fail-if", "fused.horizontal.rms_m > 0.001")
    assert r.code == 1
    cases = ET.parse(d / "r3" / "junit.xml").getroot().findall("testcase")
    fail = [c for c in cases if c.get("classname") == "navtool.thresholds"][0].find("failure")
    assert fail is not None and "limit 0.001" in fail.get("message")
    r = cli("report", out, "-o", d / "r4", "--fail-if", "fused.horizontal.rms_m >> 1")
    assert r.code == 2 and len(r.err.strip().splitlines()) == 1 and "expected METRIC" in r.err
    r = cli("report", out, "-o", d / "r5", "--fail-if", "fused.nope > 1")
    assert r.code == 2 and "no metric" in r.err


def test_baseline_regression(cli, fused):
    _, _, out, d = fused
    assert cli("report", out, "-o", d / "b1").code == 0
    m = json.loads((d / "b1" / "metrics.json").read_text())
    m["fused"]["horizontal"]["rms_m"] /= 2  # pretend the old run was twice as good
    (d / "old.json").write_text(json.dumps(m))
    r = cli("report", out, "-o", d / "b2", "--baseline", d / "old.json", "--max-regression", "10")
    assert r.code == 1 and "regression" in r.out


def test_write_mcap(cli, fused):
    from mcap.reader import make_reader
    from rosbags.highlevel import AnyReader

    _, _, out, d = fused
    dst = d / "with_report.mcap"
    assert cli("report", out, "-o", d / "r6", "--write-mcap", dst).code == 0
    with open(dst, "rb") as f:
        r = make_reader(f)
        s = r.get_summary()
        topics = {c.topic for c in s.channels.values()}
        atts = [a.name for a in r.iter_attachments()]
        meta = [m.name for m in r.iter_metadata()]
    assert "/navtool/plots/trajectory_map" in topics and "/navtool/error/fused" in topics
    assert "report.html" in atts and "trajectory_map.png" in atts
    assert "navtool.metrics" in meta and "navtool.fuse" in meta
    with AnyReader([dst]) as ar:
        c = [c for c in ar.connections if c.topic == "/navtool/plots/trajectory_map"][0]
        for con, _, raw in ar.messages([c]):
            img = ar.deserialize(raw, con.msgtype)
            assert bytes(img.data[:8]) == b"\x89PNG\r\n\x1a\n"


def test_write_mcap_onto_the_input_replaces_it_when_complete(cli, fused, tmp_path):
    import shutil

    from mcap.reader import make_reader

    _, _, out, d = fused
    copy = tmp_path / "copy.mcap"
    shutil.copy(out, copy)
    assert cli("report", copy, "-o", tmp_path / "r", "--write-mcap", copy).code == 0
    with open(copy, "rb") as f:
        r = make_reader(f)
        topics = {c.topic for c in r.get_summary().channels.values()}
    assert "/navtool/plots/trajectory_map" in topics and "/navtool/fused/odom" in topics
    assert not list(tmp_path.glob(".copy.mcap*"))  # no temporary left behind


def test_named_reference_topic_and_se3_alignment(cli, fused):
    _, _, out, d = fused
    r = cli("report", out, "-o", d / "ref", "--reference", "/gnss/fix", "--alignment", "se3")
    assert r.code == 0, r.err
    m = json.loads((d / "ref" / "metrics.json").read_text())
    assert m["reference"].startswith("/gnss/fix") and m["alignment"] == "se3"
    # a named topic is taken whole (degraded fixes in the outage and multipath included)
    assert 1.0 < m["fused"]["horizontal"]["rms_m"] < 10.0
    r = cli("report", out, "-o", d / "ref2", "--reference", "/no/such")
    assert r.code == 2 and "/no/such" in r.err


def test_gnss_fallback_reference_excludes_outages(cli, fused, tmp_path):
    import shutil

    from mcap.reader import make_reader

    from navtool.io.writers.mcap_write import McapOut

    _, _, out, d = fused
    # the same fused file without its ground truth: the report falls back to the GNSS fixes
    dst = tmp_path / "no_truth.mcap"
    with open(out, "rb") as f, McapOut(dst) as w:
        r = make_reader(f)
        for sch, ch, msg in r.iter_messages():
            if not ch.topic.startswith("/ground_truth"):
                w.write_raw(
                    ch.topic, sch.name, msg.log_time, msg.data, msg.publish_time, sch.data.decode()
                )
        for md in r.iter_metadata():
            w.metadata(md.name, dict(md.metadata))
    shutil.rmtree(tmp_path / "r", ignore_errors=True)
    assert cli("report", dst, "-o", tmp_path / "r").code == 0
    m = json.loads((tmp_path / "r" / "metrics.json").read_text())
    assert "inside GNSS outages excluded" in m["reference"]
    assert "GNSS fixes" in (tmp_path / "r" / "summary.md").read_text()
    # the solutions are moved to the antenna with the estimated lever arm (true (1.0, 0, 1.5)
    # m from base_link in the simulator), so what remains is the fixes' own noise: 2 m σ per
    # axis, median radial 2 m·√(2 ln 2) = 2.35 m
    assert "moved to the GNSS antenna" in m["reference"] and "± (" in m["reference"]
    assert m["reference_point"]["source"] == "GNSS antenna, the filter's estimate"
    assert 2.0 < m["fused"]["horizontal"]["cep50_m"] < 2.8


def test_odometry_reference_in_another_origin(cli, tmp_path):
    # the same truth as nav_msgs/Odometry in another team's map frame (its origin 800 m east
    # and 500 m north of navtool's): refused without the origin, equal metrics with it
    from navtool.geodesy import enu_to_geodetic, geodetic_to_enu
    from navtool.io.writers.fused_out import write_fused
    from navtool.model import Origin, replace
    from navtool.nav import fuse

    rec = simulate("drive", seed=8, duration_s=180, n_outages=1, outage_s=(30, 40))
    res = fuse(rec)
    a = write_fused(tmp_path / "a.mcap", rec, res, {}, None)
    o = rec.origin
    lat2, lon2, alt2 = enu_to_geodetic(np.array([[800.0, 500.0, 3.0]]), o)
    o2 = Origin(float(lat2[0]), float(lon2[0]), float(alt2[0]))
    gt = rec.references["/ground_truth/odom"]
    la, lo, al = enu_to_geodetic(np.asarray(gt.pos_n_m), o)
    shifted = replace(gt, pos_n_m=geodetic_to_enu(la, lo, al, o2), origin=o2)
    foreign = replace(
        rec,
        references={"/ground_truth/odom": shifted},
        provenance={**rec.provenance, "origin_source": "first GNSS fix"},
    )
    b = write_fused(tmp_path / "b.mcap", foreign, res, {}, None)
    # picked automatically, a reference that cannot be placed is skipped (the fixes instead),
    # said in the report; named by the user it is an error with the fix
    r = cli("report", b, "-o", tmp_path / "rb")
    assert r.code == 0, r.err
    m_auto = json.loads((tmp_path / "rb" / "metrics.json").read_text())
    assert (
        "GNSS fixes" in m_auto["reference"] and "/ground_truth/odom skipped" in m_auto["reference"]
    )
    r = cli("report", b, "-o", tmp_path / "rb", "--reference", "/ground_truth/odom")
    assert r.code == 2 and "--reference-origin" in r.err and len(r.err.strip().splitlines()) == 1
    origin_arg = f"{o2.lat_deg!r},{o2.lon_deg!r},{o2.alt_m!r}"
    r = cli("report", b, "-o", tmp_path / "rb", "--reference-origin", origin_arg)
    assert r.code == 0, r.err
    assert cli("report", a, "-o", tmp_path / "ra").code == 0
    ma = json.loads((tmp_path / "ra" / "metrics.json").read_text())
    mb = json.loads((tmp_path / "rb" / "metrics.json").read_text())
    for k in ("rms_m", "max_m"):
        assert mb["fused"]["horizontal"][k] == pytest.approx(ma["fused"]["horizontal"][k], rel=1e-3)
    assert "--reference-origin" in mb["reference"]


def test_mcap_has_tf_static_and_plots_from_the_start(cli, fused, tmp_path):
    from rosbags.highlevel import AnyReader
    from scipy.spatial.transform import Rotation

    rec, res, out, d = fused
    with AnyReader([out]) as r:
        con = [c for c in r.connections if c.topic == "/tf_static"]
        assert con, "no /tf_static"
        msgs = [r.deserialize(raw, c.msgtype) for c, _, raw in r.messages(connections=con)]
    tfs = {t.child_frame_id: t for t in msgs[0].transforms}
    assert set(tfs) == {"imu_link", "gnss"} and tfs["gnss"].header.frame_id == "base_link"
    tr = tfs["gnss"].transform.translation
    np.testing.assert_allclose([tr.x, tr.y, tr.z], res.states["gnss_lever_m"][-1], atol=1e-9)
    q = tfs["imu_link"].transform.rotation
    est = Rotation.from_quat([q.x, q.y, q.z, q.w])
    true = Rotation.from_quat(sim_truth(rec)["mounting_xyzw"])
    assert np.degrees((est * true.inv()).magnitude()) < 1.0
    rep = tmp_path / "rep.mcap"
    assert cli("report", out, "-o", tmp_path / "r", "--write-mcap", rep).code == 0
    with AnyReader([rep]) as r:
        con = [c for c in r.connections if c.topic.startswith("/navtool/plots/")]
        stamps = sorted(t for _, t, _ in r.messages(connections=con))
    assert stamps[0] == int(res.solutions["fused"].t_ns[0])


def test_ape_and_rpe_equal_evos(fused):
    """evo (the field's trajectory evaluation) on the same fused solution and truth: APE
    translation RMSE without and with SE(3) alignment, and RPE over 100 m (translation part,
    consecutive pairs) agree to 1e-6 relative."""
    evo_metrics = pytest.importorskip("evo.core.metrics")
    from evo.core import sync
    from evo.core.trajectory import PoseTrajectory3D

    from navtool.io.readers.results import read_fused
    from navtool.report.metrics import all_metrics

    _, _, out, _ = fused
    log = read_fused(out, None)

    def traj(t):
        q = np.asarray(t.quat_nb_xyzw)
        return PoseTrajectory3D(np.asarray(t.pos_n_m), q[:, [3, 0, 1, 2]], t.t_ns * 1e-9)

    rel = evo_metrics.PoseRelation.translation_part
    rmse = evo_metrics.StatisticsType.rmse
    for alignment in ("none", "se3"):
        m = all_metrics(log, alignment)["fused"]
        ref, est = sync.associate_trajectories(
            traj(log.reference), traj(log.solutions["fused"]), max_diff=1e-4
        )
        assert est.num_poses == m["samples"]
        if alignment == "se3":
            est.align(ref, correct_scale=False)
        ape = evo_metrics.APE(rel)
        ape.process_data((ref, est))
        assert m["ape"]["translation_rmse_m"] == pytest.approx(ape.get_statistic(rmse), rel=1e-6)
        rpe = evo_metrics.RPE(rel, delta=100, delta_unit=evo_metrics.Unit.meters, all_pairs=False)
        rpe.process_data((ref, est))
        assert m["rpe"]["100m"]["pairs"] == len(rpe.error) > 10
        assert m["rpe"]["100m"]["rmse_m"] == pytest.approx(rpe.get_statistic(rmse), rel=1e-6)
        assert m["rpe"]["100m"]["max_m"] == pytest.approx(float(np.max(rpe.error)), rel=1e-6)


def _truth_files(rec, d, point=(0.0, 0.0, 0.0)):
    """The simulator's truth (moved to ``point`` of the vehicle) as a TUM file (ENU about the
    simulator's origin) and as a WGS-84 CSV."""
    from scipy.spatial.transform import Rotation

    from navtool.geodesy import enu_to_geodetic

    gt = rec.references["/ground_truth/odom"]
    pa = np.asarray(gt.pos_n_m) + Rotation.from_quat(gt.quat_nb_xyzw).apply(point)
    p, q, t = pa.tolist(), np.asarray(gt.quat_nb_xyzw).tolist(), gt.t_ns.tolist()
    tum = d / "truth.tum"
    tum.write_text(
        "# timestamp tx ty tz qx qy qz qw\n"
        + "".join(
            f"{t[i] // 10**9}.{t[i] % 10**9:09d} {p[i][0]!r} {p[i][1]!r} {p[i][2]!r} "
            f"{q[i][0]!r} {q[i][1]!r} {q[i][2]!r} {q[i][3]!r}\n"
            for i in range(len(t))
        )
    )
    lat, lon, alt = (a.tolist() for a in enu_to_geodetic(pa, rec.origin))
    csvp = d / "truth.csv"
    csvp.write_text(
        "timestamp_ns,lat,lon,alt,qx,qy,qz,qw\n"
        + "".join(
            f"{t[i]},{lat[i]!r},{lon[i]!r},{alt[i]!r},{q[i][0]!r},{q[i][1]!r},{q[i][2]!r},"
            f"{q[i][3]!r}\n"
            for i in range(len(t))
        )
    )
    return tum, csvp


def test_reference_file_tum_and_csv_at_another_point(cli, fused, tmp_path):
    rec, _, out, d = fused
    o = rec.origin
    base = d / "r1" / "metrics.json"
    if not base.exists():
        assert cli("report", out, "-o", d / "r1").code == 0
    m0 = json.loads(base.read_text())["fused"]
    tum, csvp = _truth_files(rec, tmp_path)
    # TUM: local positions, refused without their origin
    r = cli("report", out, "-o", tmp_path / "t", "--reference-file", tum)
    assert r.code == 2 and "--reference-origin" in r.err and len(r.err.strip().splitlines()) == 1
    origin = f"{o.lat_deg!r},{o.lon_deg!r},{o.alt_m!r}"
    r = cli(
        "report", out, "-o", tmp_path / "t", "--reference-file", tum, "--reference-origin", origin
    )
    assert r.code == 0, r.err
    mt = json.loads((tmp_path / "t" / "metrics.json").read_text())
    # CSV in WGS-84: no origin needed
    assert cli("report", out, "-o", tmp_path / "c", "--reference-file", csvp).code == 0
    mc = json.loads((tmp_path / "c" / "metrics.json").read_text())
    for m in (mt["fused"], mc["fused"]):
        for k in ("rms_m", "max_m"):
            assert m["horizontal"][k] == pytest.approx(m0["horizontal"][k], rel=1e-4)
        assert m["rpe"]["100m"]["rmse_m"] == pytest.approx(m0["rpe"]["100m"]["rmse_m"], rel=1e-4)
        assert m["attitude"]["roll_rms_deg"] == pytest.approx(
            m0["attitude"]["roll_rms_deg"], rel=1e-3
        )
    # a reference that measures another point of the vehicle (2 m ahead, 0.5 left, 1 up)
    point = (2.0, 0.5, 1.0)
    tum2, csv2 = _truth_files(rec, tmp_path / "..", point)
    assert cli("report", out, "-o", tmp_path / "p0", "--reference-file", csv2).code == 0
    mp0 = json.loads((tmp_path / "p0" / "metrics.json").read_text())["fused"]
    assert mp0["horizontal"]["rms_m"] > m0["horizontal"]["rms_m"] + 0.5  # the offset shows
    r = cli(
        "report",
        out,
        "-o",
        tmp_path / "p",
        "--reference-file",
        csv2,
        "--reference-point",
        "2,0.5,1",
    )
    assert r.code == 0, r.err
    mp = json.loads((tmp_path / "p" / "metrics.json").read_text())
    # equal up to the solution's own attitude error × 2.3 m (roll ~0.5°: a few mm)
    assert mp["fused"]["horizontal"]["rms_m"] == pytest.approx(m0["horizontal"]["rms_m"], rel=0.02)
    assert mp["reference_point"] == {"point_m": [2.0, 0.5, 1.0], "source": "--reference-point"}
    # bad files: one line naming the file and what is wrong
    bad = tmp_path / "bad.tum"
    bad.write_text("1.0 2 3 4 0 0 0\n")
    r = cli(
        "report", out, "-o", tmp_path / "b", "--reference-file", bad, "--reference-origin", origin
    )
    assert r.code == 2 and "bad.tum line 1" in r.err and "TUM" in r.err
    back = tmp_path / "back.csv"
    back.write_text("t,lat,lon,alt\n2,45.07,7.68,240\n1,45.07,7.68,240\n")
    r = cli("report", out, "-o", tmp_path / "b", "--reference-file", back)
    assert r.code == 2 and "backwards" in r.err
    r = cli("report", out, "-o", tmp_path / "b", "--reference-point", "1,2")
    assert r.code == 2 and "X,Y,Z" in r.err


def test_gnss_reference_with_latency_is_not_flattering(cli, tmp_path):
    """Fixes stamped 0.2 s late: the report against them must not look better than the
    solution's true error at the antenna (a lever estimate that absorbed the latency would)."""
    from dataclasses import replace as dc_replace

    from scipy.spatial.transform import Rotation

    from navtool.io.writers.fused_out import write_fused
    from navtool.nav import fuse
    from navtool.sim.profiles import PROFILES

    prof = dc_replace(
        PROFILES["calibrated"], gnss_latency_s=0.2, gnss_sigma_h_m=0.3, gnss_outlier_prob=0
    )
    rec = simulate("drive", seed=5, duration_s=240, n_outages=0, profile=prof)
    res = fuse(rec)
    # a log without ground truth: the report scores against the fixes (on the IMU clock by
    # the filter's latency estimate, at the antenna by its lever estimate)
    from navtool.model import replace

    out = write_fused(tmp_path / "f.mcap", replace(rec, references={}), res, {}, None)
    r = cli("report", out, "-o", tmp_path / "r")
    assert r.code == 0, r.err
    m = json.loads((tmp_path / "r" / "metrics.json").read_text())
    assert "GNSS fixes" in m["reference"] and "shifted by -0.2" in m["reference"]
    assert m["reference_point"]["sigma_m"] is not None  # the lever used, with its σ
    reported = m["fused"]["horizontal"]["rms_m"]
    # the true error at the true antenna
    gt = rec.references["/ground_truth/odom"]
    sol = res.solutions["fused"]
    lever_true = np.array(sim_truth(rec)["vehicle"]["gnss_lever_m"])
    lever_est = np.asarray(res.states["gnss_lever_m"][-1])
    p_est = np.asarray(sol.pos_n_m) + Rotation.from_quat(sol.quat_nb_xyzw).apply(lever_est)
    t = sol.t_ns
    p_gt = np.stack([np.interp(t, gt.t_ns, gt.pos_n_m[:, i]) for i in range(3)], 1)
    from scipy.spatial.transform import Slerp

    r_gt = Slerp(gt.t_ns.astype(float), Rotation.from_quat(gt.quat_nb_xyzw))(
        np.clip(t.astype(float), gt.t_ns[0], gt.t_ns[-1])
    )
    e = np.hypot(*(p_est - (p_gt + r_gt.apply(lever_true)))[:, :2].T)
    true_rms = float(np.sqrt(np.mean(e**2)))
    assert reported >= true_rms, (reported, true_rms)  # measured: 0.43 m vs 0.11 m
    # and no worse than the fixes' own 0.3 m σ per axis on top of it
    assert reported < 1.3 * np.hypot(true_rms, 0.3 * np.sqrt(2))


def test_figures_drawn_by_painters_forked_before_the_data_or_here(tmp_path):
    """Painters forked before the data exist draw every figure once, from the data sent to
    them afterwards; with other threads running nothing is forked and all is drawn here; a
    builder with nothing to show (None) leaves no file and no entry; a builder that fails in
    a painter is built again here and its error reaches the caller; painters left without
    data end with the block."""
    import os
    import threading

    from navtool.report.painters import Painters
    from navtool.report.plots import _draw, _plt

    parent = os.getpid()

    def line(k):
        def build(plt, tag, out):
            (out / f"who_f{k}").write_text(str(os.getpid()))
            fig, ax = plt.subplots()
            ax.plot([0, 1], [k, -k])
            ax.set_title(f"{tag} {k}")
            return fig

        return build

    figs = [(f"f{k}", line(k)) for k in range(5)] + [("nothing", lambda plt, tag, out: None)]
    for case, busy in (("fork", False), ("threads", True)):
        stop = threading.Event()
        th = threading.Thread(target=stop.wait) if busy else None
        if th:
            th.start()
        out = tmp_path / case
        out.mkdir()
        try:
            with Painters(figs, _plt, _draw, processes=2) as p:
                data = (case, out)  # made after the fork: it reaches the painters by pipe
                paths = p.draw(data, out)
        finally:
            stop.set()
            if th:
                th.join()
        assert list(paths) == [f"f{k}" for k in range(5)], case
        assert all(p.exists() and p.stat().st_size > 1000 for p in paths.values()), case
        assert not (out / "nothing.png").exists()
        assert not list(out.glob(".*.tmp"))  # written atomically, nothing left over
        who = {int((out / f"who_f{k}").read_text()) for k in range(5)}
        assert (parent in who) is busy, case  # forked: drawn by the painters only

    def fails_in_child(plt, tag, out):
        if os.getpid() != parent:
            raise RuntimeError("child")
        return line(9)(plt, tag, out)

    out = tmp_path / "lost"
    out.mkdir()
    with Painters([(f"g{k}", fails_in_child) for k in range(4)], _plt, _draw, 2) as p:
        paths = p.draw(("x", out), out)
    assert sorted(paths) == [f"g{k}" for k in range(4)] and all(p.exists() for p in paths.values())
    figs = [("a", line(1)), ("b", line(2)), ("c", lambda plt, tag, out: 1 / 0)]
    with pytest.raises(ZeroDivisionError), Painters(figs, _plt, _draw, 2) as p:
        p.draw(("x", out), out)
    with Painters(figs, _plt, _draw, 2) as p:
        first = list(p._pids)
    assert len(first) == 1  # one painter forked here; it forked the other after its import
    kids = list(p._kids)
    assert kids[0] == first[0] and len(set(kids)) == 2 and parent not in kids and all(kids)
    for pid in kids:  # waited for: gone
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)


@pytest.mark.parametrize("reference", [None, "/ground_truth/fix", "/gnss/fix"])
def test_fused_log_reads_the_same_whole_topic_and_message_by_message(fused, monkeypatch, reference):
    """read_fused decodes NavSatFix and /navtool/states topics at once: the trajectories,
    fixes and states equal those of rosbags' deserializer message by message."""
    import dataclasses

    import navtool.io.codecs.cdr_fast as cdr
    import navtool.io.codecs.layout as layout
    from navtool.io.readers.results import read_fused

    out = fused[2]
    fast = read_fused(out, reference=reference)
    monkeypatch.setattr(cdr, "decode_navsatfix", lambda rows: None)
    monkeypatch.setattr(layout, "decode_rows", lambda *a, **k: None)
    slow = read_fused(out, reference=reference)
    assert fast.reference_name == slow.reference_name
    for name in ("gnss", "reference"):
        a, b = getattr(fast, name), getattr(slow, name)
        assert a is not None and b is not None, name
        for f in dataclasses.fields(a):
            va, vb = getattr(a, f.name), getattr(b, f.name)
            if isinstance(va, np.ndarray):
                np.testing.assert_array_equal(va, vb, err_msg=f"{name}.{f.name}")
    np.testing.assert_array_equal(fast.states["values"], slow.states["values"])
    np.testing.assert_array_equal(fast.states["t_ns"], slow.states["t_ns"])
    assert fast.states["values"].shape[1] >= 38


def test_report_reads_and_scores_without_numba_or_writers(fused):
    """The report's own path (read_fused, all_metrics, the figures' data) imports neither
    numba (~0.3 s) nor navtool's writers, nor builds rosbags' Humble typestore (~0.2 s: the
    file's own schemas define its /navtool/states): a fresh interpreter shows what it
    loaded."""
    import subprocess
    import sys

    _, _, out, _ = fused
    code = (
        "import sys\n"
        "from navtool.io.readers.results import read_fused\n"
        "from navtool.report.metrics import all_metrics\n"
        f"m = all_metrics(read_fused({str(out)!r}, '/ground_truth/fix'))\n"
        "assert m['solutions'], m\n"
        "bad = [k for k in sys.modules if k == 'numba' or k.startswith('navtool.io.writers')\n"
        "       or k.startswith('rosbags.typesys.stores.ros2')]\n"
        "print(','.join(bad))\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "", f"the report path imported {r.stdout.strip()}"


def test_painters_whose_import_fails_leave_every_figure_to_this_process(tmp_path):
    """The first painter's pyplot import failing (so no painter is forked from it): every
    figure is drawn here, none lost, no error."""
    import os

    from navtool.report.painters import Painters
    from navtool.report.plots import _draw, _plt

    parent = os.getpid()

    def load():
        if os.getpid() != parent:
            raise ImportError("no matplotlib in the painter")
        return _plt()

    def fig(plt, out, _):
        f, ax = plt.subplots()
        ax.plot([0, 1], [1, 0])
        return f

    with Painters([(f"f{k}", fig) for k in range(3)], load, _draw, processes=2) as p:
        paths = p.draw((tmp_path, None), tmp_path)
    assert sorted(paths) == ["f0", "f1", "f2"] and all(q.exists() for q in paths.values())


def test_rpe_pairs_are_evos_running_sum():
    # the windowed cumulative sums pick the same pair indices as evo's one-step-at-a-time
    # running sum (zero steps, a NaN step, short and long windows)
    from navtool.report.metrics import _pair_starts

    def loop(steps, L):
        ids, acc = [0], 0.0
        for k, st in enumerate(steps, start=1):
            acc += float(st)
            if acc >= L:
                ids.append(k)
                acc = 0.0
        return ids

    rng = np.random.default_rng(1)
    for trial in range(60):
        steps = np.abs(rng.normal(1, 1, int(rng.integers(1, 3000)))) * rng.choice([0.01, 1, 10])
        steps[rng.integers(0, len(steps), 3)] = 0.0
        if trial % 5 == 0:
            steps[rng.integers(0, len(steps))] = np.nan
        for L in (0.5, 100.0, 800.0):
            assert _pair_starts(steps, L) == loop(steps, L)


def test_early_figures_start_from_the_log_before_the_rest_of_the_data(tmp_path):
    """Figures named ``early`` are drawn from what ``early()`` sent, before ``draw()`` (they
    exist while the parent still "computes the metrics"); the others from ``draw()``'s data
    (the log, unchanged, not sent again); without painters ``draw`` builds them all."""
    import threading
    import time

    from navtool.report.painters import Painters
    from navtool.report.plots import _draw, _plt

    def build(k):
        def b(plt, log, metrics):
            (log["out"] / f"got_{k}").write_text(repr(sorted(metrics)))
            fig, ax = plt.subplots()
            ax.plot([0, 1], [k, -k])
            return fig

        return b

    figs = [(f"f{k}", build(k)) for k in range(5)]
    for case, busy in (("fork", False), ("threads", True)):
        out = tmp_path / case
        out.mkdir()
        log = {"out": out, "big": bytes(1 << 20)}  # > a pipe's buffer
        stop = threading.Event()
        th = threading.Thread(target=stop.wait) if busy else None
        if th:
            th.start()
        try:
            with Painters(figs, _plt, _draw, processes=2, early=("f1", "f3")) as p:
                p.early((log, {}), out)
                if not busy:  # the early figures appear before draw() is called
                    t = time.monotonic()
                    while not all((out / f"f{k}.png").exists() for k in (1, 3)):
                        assert time.monotonic() - t < 60, "early figures not drawn"
                        time.sleep(0.05)
                    assert not (out / "f0.png").exists()
                paths = p.draw((log, {"rmse": 1.0}), out)
        finally:
            stop.set()
            if th:
                th.join()
        assert list(paths) == [f"f{k}" for k in range(5)], case
        got = {k: (out / f"got_{k}").read_text() for k in range(5)}
        if busy:  # nothing forked: all drawn here, from draw()'s data
            assert set(got.values()) == {"['rmse']"}
        else:
            assert got[1] == got[3] == "[]" and got[0] == got[2] == got[4] == "['rmse']"


def test_slerp_is_scipys():
    """The report's numpy slerp equals scipy's ``Slerp`` (to 1e-12 rad) on a random walk
    with sign-flipped quaternions, a standstill, steps near 180°, at and between the knots."""
    from scipy.spatial.transform import Rotation, Slerp

    from navtool.report.metrics import slerp

    rng = np.random.default_rng(3)
    n = 2000
    tr = np.cumsum(rng.uniform(0.05, 0.15, n))
    t = np.sort(np.r_[rng.uniform(tr[0], tr[-1], 5000), tr[:50], tr[-1]])
    walk = Rotation.from_rotvec(np.cumsum(rng.normal(0, 0.05, (n, 3)), axis=0)).as_quat()
    walk[::7] *= -1  # q and -q: the same rotation, the shorter arc either way
    still = np.repeat(walk[:1], n, axis=0)
    flips = Rotation.from_rotvec(np.outer(np.arange(n), [0.0, 0.0, 3.1])).as_quat()
    for q in (walk, still, flips):
        want = Slerp(tr, Rotation.from_quat(q))(t)
        got = Rotation.from_quat(slerp(tr, q, t))
        assert (want.inv() * got).magnitude().max() < 1e-12


def test_damaged_fused_file_is_one_clear_line(cli, fused, tmp_path):
    """A fused MCAP whose chunks were damaged after writing (bytes changed inside each
    chunk's compressed records): report exits 2 naming the file, no traceback from zstd or
    rosbags' deserializer."""
    from mcap.reader import make_reader

    path = fused[2]
    data = bytearray(path.read_bytes())
    with open(path, "rb") as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    for ci in chunks:
        mid = ci.chunk_start_offset + ci.chunk_length // 2
        data[mid : mid + 16] = bytes(16)
    bad = tmp_path / "damaged.mcap"
    bad.write_bytes(bytes(data))
    r = cli("report", bad, "-o", tmp_path / "rep")
    assert r.code == 2, r.err
    assert "damaged.mcap" in r.err and "Traceback" not in r.err
    assert len(r.err.strip().splitlines()) == 1


def test_a_fused_mcap_cut_short_is_said_to_be(cli, fused, tmp_path):
    """A fused MCAP copied or downloaded only in part (its metadata, written last, lost):
    one line saying the file is cut off, exit 2 — not "is this the output of navtool fuse?"."""
    data = fused[2].read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) * 7 // 10])
    r = cli("report", cut, "-o", tmp_path / "rep")
    assert r.code == 2, r.err
    assert "cut.mcap: the file is cut off (no MCAP footer" in r.err and "Traceback" not in r.err
    assert len(r.err.strip().splitlines()) == 1


def test_the_report_carries_what_the_fusion_said(cli, tmp_path):
    """An IMU-only log (no GNSS, no wheels): its report showed an empty metric table and
    every self-check passing, nothing else — the fusion's "an IMU-only solution drifts
    within seconds; the result is for inspection only" was on the fuse's stderr alone. The
    report (Markdown, HTML, JSON) now says there is no reference and lists the fusion's
    warnings."""
    from navtool.model import replace

    rec = simulate("drive", seed=2, duration_s=60.0)
    p = write_recording(replace(rec, gnss=None, wheel=None, mag=None, references={}),
                        tmp_path / "imu.mcap")  # fmt: skip
    assert cli("fuse", p, "-o", tmp_path / "f.mcap").code == 0
    r = cli("report", tmp_path / "f.mcap", "-o", tmp_path / "r")
    assert r.code == 0, r.err
    md = (tmp_path / "r" / "summary.md").read_text()
    assert "no reference" in md and "| metric |" not in md
    assert "The fusion's warnings" in md and "for inspection only" in md
    assert "for inspection only" in (tmp_path / "r" / "report.html").read_text()
    m = json.loads((tmp_path / "r" / "metrics.json").read_text())
    assert any("for inspection only" in w for w in m["fusion_warnings"])
