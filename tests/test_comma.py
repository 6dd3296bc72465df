"""A real car minute of comma2k19 (highway, phone IMU with a 3.9 °/s vertical gyro bias, a
moving start at 8 m/s while accelerating, CAN speed and steering-wheel angle, 10 Hz u-blox
fixes arriving 0.20 s late on the boot clock), read as the dataset ships it and scored
against the dataset's own reference (a tightly coupled INS/GNSS/vision solution at the
camera) with GNSS hidden for 20 s."""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

import numpy as np
import pytest

from navtool.errors import InputError
from navtool.io import read_recording
from navtool.io.mapping import Mapping
from navtool.io.sniff import sniff

SEG = Path(__file__).parent / "data" / "comma2k19_car_minute"
sys.path.insert(0, str(Path(__file__).parent.parent / "bench"))


def test_comma2k19_segment_reads_as_the_dataset_defines_it():
    assert sniff(SEG) == "comma2k19"
    assert sniff(SEG / "processed_log") == "comma2k19"
    rec = read_recording([SEG], Mapping.load(None))
    imu, w, g = rec.imu, rec.wheel, rec.gnss
    assert len(imu) == 6256 and len(w) == 4974 and len(g) == 579 and len(rec.mag) == 592
    # forward-right-down → FLU: gravity's reaction up (+z), the raw gyro's bias about the
    # vertical −3.9 °/s (the phone's own estimate says 3.92 about its down axis)
    f = np.asarray(imu.accel_b_mps2).mean(axis=0)
    assert f[2] == pytest.approx(9.66, abs=0.1) and abs(f[1]) < 0.3
    assert np.degrees(np.asarray(imu.gyro_b_rps)[:, 2].mean()) == pytest.approx(-3.89, abs=0.05)
    assert float(np.mean(w.speed_mps)) == pytest.approx(16.7, abs=0.3)
    assert np.ptp(np.degrees(w.steering_rad)) == pytest.approx(7.1, abs=0.05)  # wheel angle
    # no σ in the arrays: kept unknown (the fusion measures it), said in a note
    assert np.isnan(np.asarray(g.pos_cov_m2)).all()
    assert any("without covariance" in n for n in rec.provenance["notes"])
    # the reference: camera poses in ENU about the first fix, heading north-north-east
    ref = rec.references["/ground_truth/odom"]
    assert len(ref) == 1200
    d = np.asarray(ref.pos_n_m)[-1] - np.asarray(ref.pos_n_m)[0]
    assert np.degrees(np.arctan2(d[1], d[0])) == pytest.approx(87.0, abs=2.0)
    from scipy.spatial.transform import Rotation

    # its orientation: the camera's forward axis along the velocity
    fwd = Rotation.from_quat(ref.quat_nb_xyzw).apply([1.0, 0.0, 0.0])
    v = np.asarray(ref.vel_n_mps)
    cosang = np.sum(fwd * v, 1) / np.linalg.norm(v, axis=1)
    assert np.median(cosang) > 0.99
    # the reference passes within metres of the fixes
    t = np.asarray(g.t_ns)
    from navtool.geodesy import geodetic_to_enu

    z = geodetic_to_enu(g.lat_deg, g.lon_deg, g.alt_m, rec.origin)
    rx = np.interp(t - 200_000_000, ref.t_ns, ref.pos_n_m[:, 0])  # the fixes' 0.2 s latency
    ry = np.interp(t - 200_000_000, ref.t_ns, ref.pos_n_m[:, 1])
    assert np.median(np.hypot(z[:, 0] - rx, z[:, 1] - ry)) < 3.0


def test_moving_start_heading_and_vertical_gyro_bias_from_the_first_seconds():
    """The log starts at 8 m/s: no standstill to measure the gyro bias. The first 5 s of
    GNSS chords, carried back by the biased gyro, drift by the bias; a line through them gives
    the heading at the start and the vertical bias (the first minute's mean course, carried
    back by the raw gyro, was 72° off)."""
    from scipy.spatial.transform import Rotation

    from navtool.model import replace
    from navtool.nav import FuseConfig
    from navtool.nav.course import MOVING_COURSE_S, gnss_course
    from navtool.nav.init import initialize
    from navtool.nav.inputs import prepare
    from navtool.nav.preint import preintegrate
    from navtool.nav.so3 import level_rotation
    from navtool.nav.standstill import static_intervals

    rec = replace(read_recording([SEG], Mapping.load(None)), mag=None)
    cfg = FuseConfig().with_vehicle(steering_ratio=15.0)
    inp = prepare(rec, cfg)
    z = np.zeros(3)
    pre = preintegrate(inp.t_imu, inp.accel, inp.gyro, inp.bounds, z, z)
    static = static_intervals(inp, pre, cfg)
    assert not static[:50].any()
    R0 = level_rotation(inp.accel[:100].mean(axis=0)).as_matrix()
    psi, sig, b = gnss_course(inp, pre, R0, static, z, np.radians(1.0), MOVING_COURSE_S, True)
    ref = rec.references["/ground_truth/odom"]
    yaw_ref = Rotation.from_quat(ref.quat_nb_xyzw[0]).as_euler("ZYX", degrees=True)[0]
    # (the camera's heading; the phone beside it is mounted within a degree or two)
    assert np.degrees(psi) == pytest.approx(yaw_ref, abs=3.0)
    assert np.degrees(sig) < 3.0
    assert np.degrees(b) == pytest.approx(-3.9, abs=0.4)  # the phone's own estimate: -3.92
    x0, _, info = initialize(inp, pre, static, cfg)
    assert info.moving_start and info.heading_source == "GNSS course"
    assert np.degrees((x0.R @ x0.bg)[2]) == pytest.approx(-3.9, abs=0.4)
    # roll/pitch less the acceleration the wheels show (1.3 m/s² forward: 8° of pitch)
    pitch = Rotation.from_matrix(x0.R).as_euler("xyz", degrees=True)[1]
    assert pitch == pytest.approx(4.6, abs=1.5)  # the smoothed solution's: the mount's 4°


@pytest.mark.parametrize("start_s", [20.0, 35.0])
def test_real_car_minute_outage_smoothed_and_causal(start_s):
    """Measured (20 s / 330 m outages at 20 and 35 s): smoothed 0.07 % / 0.14 %, RMS outside
    0.27 / 0.25 m (a GTSAM factor graph on this minute: 0.08 %, 0.20 m); causal filter 0.38 %
    / 0.24 % (1.66 % / 0.27 % while the fixes, which carry no σ, were taken at 2.5 m: their
    scatter says ~0.2 m). Before:
    smoothed 0.52-0.68 % (the iterations' re-centred prior let a lateral
    accelerometer bias of −3.6 m/s² and a roll of 22° take up each other), causal 17-51 %
    (a heading 72° off from the first minute's course carried back by the biased gyro, a GNSS
    clock "offset" of −1.02 s)."""
    from score_comma import load_segment, score

    rec, ref = load_segment(SEG)
    s = score(rec, ref, (start_s, 20.0), smooth=True)
    assert s["dist_m"] == pytest.approx(330, abs=10)
    assert s["drift_pct"] < 0.2, s
    assert s["rms_out_m"] < 0.35
    res = s["res"]
    # the fixes lag (0.20 s against the receiver's UTC and the reference's GPS time): found
    # as 0.10 s; on a straight road at near-constant speed the rest is an along-track
    # offset the antenna lever arm and the receiver's slow error state share
    assert 0.05 < -res.init["gnss_time_offset_s"] < 0.3
    # a straight highway with a biased gyro is no evidence against the steering (it was
    # refused as "does not follow the gyro's yaw rate": the bias made every epoch a turn)
    assert not any("steering" in x for x in res.warnings), res.warnings
    w = [x for x in res.warnings if "the fixes carry no covariance" in x]
    assert len(w) == 1, res.warnings
    sigma_h = float(w[0].split("covariance: σ ")[1].split(" m")[0])
    assert 0.05 < sigma_h < 0.5  # a u-blox's scatter, not the 2.5 m stand-in
    assert np.degrees(res.states["gyro_bias_rps"][-1][2]) == pytest.approx(-3.9, abs=0.15)
    # a level car with a plausible accelerometer bias (not a 22° roll against −3.6 m/s²)
    from scipy.spatial.transform import Rotation

    roll = Rotation.from_quat(res.solutions["smoothed"].quat_nb_xyzw).as_euler("xyz", degrees=True)
    assert np.abs(roll[:, 0]).max() < 8.0
    assert np.abs(res.states["accel_bias_mps2"][-1]).max() < 0.5
    c = score(rec, ref, (start_s, 20.0), smooth=False)
    assert c["drift_pct"] < 1.0, c


def test_damaged_comma2k19_segment_is_one_clear_error(tmp_path):
    seg = tmp_path / "seg"
    shutil.copytree(SEG, seg)
    (seg / "processed_log" / "IMU" / "accelerometer" / "value").unlink()
    with pytest.raises(InputError, match="accelerometer/value"):
        read_recording([seg], Mapping.load(None))
    shutil.copytree(SEG, seg, dirs_exist_ok=True)
    v = seg / "processed_log" / "CAN" / "speed" / "value"
    v.write_bytes(v.read_bytes()[:200])  # truncated
    with pytest.raises(InputError, match="speed/value"):
        read_recording([seg], Mapping.load(None))


def test_comma2k19_route_reads_its_segments_in_order(tmp_path):
    # a route directory holds numbered segments; the second here is the first a minute later
    route = tmp_path / "b0c9d2329ad1606b|2018-08-02--08-34-47"
    for n, shift in (("10", 60.0), ("9", 0.0)):  # numeric order, not the names' (9 < 10)
        shutil.copytree(SEG, route / n)
        if shift:
            for f in list((route / n).rglob("t")) + [route / n / "global_pose" / "frame_times"]:
                with open(f, "wb") as fh:
                    np.save(fh, np.load(SEG / f.relative_to(route / n)) + shift)
    rec = read_recording([route], Mapping.load(None))
    assert len(rec.imu) == 2 * 6256 and len(rec.gnss) == 2 * 579
    ref = rec.references["/ground_truth/odom"]
    assert len(ref) == 2400 and np.all(np.diff(ref.t_ns) > 0)
    one = read_recording([SEG], Mapping.load(None)).references["/ground_truth/odom"]
    np.testing.assert_allclose(ref.pos_n_m[:1200], one.pos_n_m, atol=1e-6)


def test_report_scores_the_segment_against_the_datasets_reference(tmp_path):
    # fuse → MCAP → report: the dataset's poses are the report's reference by themselves
    # (placed in navtool's ENU frame when read), not the receiver's fixes
    from dataclasses import replace

    import navtool
    from navtool.nav import FuseConfig

    cfg = replace(FuseConfig().with_vehicle(steering_ratio=15.0), outages_s=((20.0, 20.0),))
    r = navtool.fuse(navtool.load([SEG]), config=cfg)
    out = tmp_path / "out.mcap"
    r.write(out)
    m = navtool.report(out).metrics
    assert m["reference"].startswith("/ground_truth/odom (put in navtool's ENU frame")
    f = m["fused"]
    # the dataset's poses are the phone's, which holds the IMU: compared at the IMU (the
    # filter's lever estimate), not at the rear axle the solutions carry, where a constant
    # ~0.8 m stayed in them (RMS 0.84 m, outage drift 0.31 %; now 0.43 m, 0.15 %)
    assert m["reference_point"]["source"].startswith("the IMU")
    assert f["horizontal"]["rms_m"] < 0.6
    assert f["outage"]["drift_pct"]["median"] < 0.25
    # the report's error topics (and figures) are of the same point as its metrics: they
    # were the rear axle's against the reference at the IMU
    from rosbags.highlevel import AnyReader

    from navtool.report.run import report_files

    rep = tmp_path / "rep.mcap"
    report_files(out, tmp_path / "rep", write_mcap=rep)
    with AnyReader([rep]) as ar:
        c = [c for c in ar.connections if c.topic == "/navtool/error/fused"]
        e = np.array([[v.vector.x, v.vector.y] for v in (ar.deserialize(r, x.msgtype)
                      for x, _, r in ar.messages(c))])  # fmt: skip
    assert np.sqrt(np.mean(np.sum(e**2, axis=1))) == pytest.approx(f["horizontal"]["rms_m"], 0.05)


def test_gyro_on_its_own_stamps_is_interpolated_to_the_accelerometers(tmp_path):
    # another phone may log its gyro apart from its accelerometer: one IMU stream all the same
    seg = tmp_path / "seg"
    shutil.copytree(SEG, seg)
    g = seg / "processed_log" / "IMU" / "gyro_uncalibrated"
    t = np.load(g / "t")
    with open(g / "t", "wb") as fh:
        np.save(fh, t + 0.004)  # 4 ms later, every sample
    rec = read_recording([seg], Mapping.load(None))
    assert len(rec.imu) == 6256 - 1  # the first accelerometer sample is before the gyro's
    assert any("gyro interpolated" in n for n in rec.provenance["notes"])
    ref = read_recording([SEG], Mapping.load(None))
    d = np.asarray(rec.imu.gyro_b_rps)[:, 2] - np.asarray(ref.imu.gyro_b_rps)[1:, 2]
    assert np.median(np.abs(d)) < 0.01  # the same rates, 4 ms apart


def test_fixes_without_a_position_are_no_fix(tmp_path):
    # a receiver's rows before its first fix: NaN or 0°/0°, not a position in the Atlantic
    seg = tmp_path / "seg"
    shutil.copytree(SEG, seg)
    f = seg / "processed_log" / "GNSS" / "live_gnss_ublox" / "value"
    v = np.load(f)
    v[:5, :2] = np.nan
    v[5:10, :2] = 0.0
    with open(f, "wb") as fh:
        np.save(fh, v)
    rec = read_recording([seg], Mapping.load(None))
    g = rec.gnss
    assert int(np.sum(~g.has_fix)) == 10 and g.has_fix[10:].all()
    assert abs(rec.origin.lat_deg - 37.72) < 0.01  # the origin from the first real fix


def test_steering_wheel_angle_without_its_ratio_is_said_and_left_out():
    # no steering_ratio: the steering-wheel angle read as the road wheels' implies ~20× the
    # gyro's yaw rate; too little turning on a highway to fit a wheelbase, but not too
    # little to see that (was fused without a word: causal RMS 3.9 m instead of 1.3 m)
    from score_comma import load_segment, score

    rec, ref = load_segment(SEG)
    c = score(rec, ref, (20.0, 20.0), smooth=False, ratio=0)
    w = [x for x in c["res"].warnings if "the steering implies yaw rates" in x]
    assert len(w) == 1 and "steering_ratio" in w[0], c["res"].warnings
    assert c["drift_pct"] < 1.0 and c["rms_out_m"] < 2.0, c
