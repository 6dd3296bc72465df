"""Fusion: preintegration against direct integration, the filter and smoother on simulated
drives with known truth (statistical: fixed seeds, errors normalized by the filter's own σ),
outage bridging, and the degraded modes."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from navtool.errors import DataError, TopicError
from navtool.io import read_recording, write_recording
from navtool.model import GnssFixes, Recording, replace
from navtool.nav import FuseConfig, fuse
from navtool.nav.preint import preintegrate
from navtool.nav.so3 import exp
from navtool.sim import sim_truth, simulate


def _truth_err(rec, sol):
    gt = rec.references["/ground_truth/odom"]
    e = np.stack([np.interp(sol.t_ns, gt.t_ns, gt.pos_n_m[:, i]) for i in range(3)], 1)
    return e - sol.pos_n_m


def _dist(rec, a_ns, b_ns):
    gt = rec.references["/ground_truth/odom"]
    m = (gt.t_ns >= a_ns) & (gt.t_ns < b_ns)
    return float(np.sum(np.linalg.norm(np.diff(gt.pos_n_m[m], axis=0), axis=1)))


def test_preintegration_matches_sample_by_sample_integration():
    rng = np.random.default_rng(0)
    n = 101
    t = np.arange(n) * 0.01
    acc = rng.normal(0, 1, (n, 3)) + [0, 0, 9.8]
    gyr = rng.normal(0, 0.5, (n, 3))
    ba, bg = np.array([0.1, -0.2, 0.05]), np.array([0.01, 0.02, -0.03])
    pre = preintegrate(t, acc, gyr, np.array([0, 40, 100]), ba, bg)
    R, v, p = np.eye(3), np.zeros(3), np.zeros(3)
    for k in range(40):
        a = R @ (acc[k] - ba)
        p = p + v * 0.01 + 0.5 * a * 1e-4
        v = v + a * 0.01
        R = R @ exp((gyr[k] - bg) * 0.01)
    np.testing.assert_allclose(pre.dR[0], R, atol=1e-12)
    np.testing.assert_allclose(pre.dv[0], v, atol=1e-12)
    np.testing.assert_allclose(pre.dp[0], p, atol=1e-12)
    # the bias Jacobian predicts a re-integration with a perturbed bias to first order
    d = np.array([1e-3, -2e-3, 1.5e-3])
    pre2 = preintegrate(t, acc, gyr, np.array([0, 40, 100]), ba, bg + d)
    np.testing.assert_allclose(pre2.dv[1], pre.dv[1] + pre.Jv_g[1] @ d, atol=2e-6)
    np.testing.assert_allclose(pre2.dp[1], pre.dp[1] + pre.Jp_g[1] @ d, atol=2e-7)
    np.testing.assert_allclose(pre2.dR[1], pre.dR[1] @ exp(pre.JR_g[1] @ d), atol=1e-6)


@pytest.fixture(scope="module")
def drive_results():
    out = []
    for seed in (3, 11):
        rec = simulate("drive", seed=seed, duration_s=420, n_outages=2, outage_s=(30, 45))
        out.append((rec, fuse(rec)))
    return out


def test_smoother_and_filter_accuracy_on_simulated_drives(drive_results):
    drift_s, drift_f, rms_out = [], [], []
    for rec, res in drive_results:
        outs = sim_truth(rec)["extra"]["outages_s"]
        t0 = res.t0_ns
        for name, store in (("smoothed", drift_s), ("filter", drift_f)):
            sol = res.solutions[name]
            h = np.hypot(*_truth_err(rec, sol)[:, :2].T)
            ts = (sol.t_ns - t0) * 1e-9
            inside = np.zeros(len(ts), bool)
            for a, d in outs:
                m = (ts >= a) & (ts < a + d)
                inside |= m
                store.append(100 * h[m].max() / _dist(rec, t0 + a * 1e9, t0 + (a + d) * 1e9))
            if name == "smoothed":
                rms_out.append(np.sqrt(np.mean(h[~inside & (ts > 20)] ** 2)))
    # the bar (median over outages): smoothed ≤ 0.25 %, filter ≤ 1.5 %, RMS ≤ 0.5 m
    assert np.median(drift_s) < 0.25, drift_s
    assert np.median(drift_f) < 1.5, drift_f
    assert max(rms_out) < 0.6, rms_out


def test_covariance_is_honest(drive_results):
    # pyins-style: errors normalized by the filter's own σ have an RMS near 1
    for rec, res in drive_results:
        # and the innovations are in their χ² bands, so no consistency warning is given
        assert res.consistency["gnss"]["verdict"] == "consistent", res.consistency["gnss"]
        assert res.consistency["wheel"]["verdict"] == "consistent"
        assert not [w for w in res.warnings if "overconfident" in w or "pessimistic" in w]
        sol = res.solutions["smoothed"]
        e = _truth_err(rec, sol)
        sd = np.sqrt(np.diagonal(sol.pos_cov_m2, axis1=1, axis2=2))
        z = (e / sd)[20:, :2]
        assert 0.4 < np.sqrt(np.mean(z**2)) < 2.0


def test_drive_calibrates_odometer_and_steering(drive_results):
    for rec, res in drive_results:
        tr = sim_truth(rec)
        k = res.states["odo_scale"][-1]
        assert abs(k / float(tr["odo_scale"]) - 1) < 0.003
        s = res.states["steering_offset_rad"][-1]
        assert abs(s - float(tr["steering_offset_rad"])) < np.radians(0.05)
        # the gyro bias estimate at the start is within 0.02 °/s
        bg = res.states["gyro_bias_rps"][0]
        assert np.all(np.abs(bg - tr["gyro_bias_rps"]) < np.radians(0.02))
        # the gyro's scale error about the vehicle's vertical (measured = (1 + s) true): the
        # simulated part's scale/cross-axis matrix seen along the mounted vehicle-up axis
        # (7 min: σ 0.07–0.19 %; the 1 h drive: 0.33 ± 0.03 % for a true 0.28 %)
        u = Rotation.from_quat(tr["mounting_xyzw"]).as_matrix()[2]
        s_true = u @ np.linalg.inv(tr["gyro_matrix"]) @ u - 1
        s_est, s_sd = res.states["gyro_scale_error"][-1], res.states["sigma_gyro_scale_error"][-1]
        assert abs(s_est - s_true) < 3 * s_sd and s_sd < 0.002, (s_est, s_sd, s_true)
        # a coarse GNSS clock shift the filter then took back is reported as the final figure
        total = res.init["gnss_time_offset_s"]
        for w in res.warnings:
            if "GNSS stamps are" in w:
                assert f"{total:+.2f}" in w, (w, total)


def test_gnss_outliers_rejected(drive_results):
    for rec, res in drive_results:
        g = res.counts["gnss"]
        # robust loss: gross outliers refused, moderate ones down-weighted (Huber)
        assert g["rejected"] + g["downweighted"] >= sim_truth(rec)["extra"]["gnss"]["outliers"]
        assert res.counts["gnss"]["used"] > 0.8 * np.sum(rec.gnss.has_fix)


def test_gnss_outage_option_marks_and_bridges(cli, tmp_path):
    from mcap.reader import make_reader

    rec = simulate("drive", seed=4, duration_s=200, n_outages=0)
    src = write_recording(rec, tmp_path / "d.mcap")
    out = tmp_path / "f.mcap"
    r = cli("fuse", src, "-o", out, "--gnss-outage", "100:40")
    assert r.code == 0, r.err
    assert "masked (--gnss-outage)" in r.out
    counts = {}
    with open(out, "rb") as f:
        s = make_reader(f).get_summary()
        for c in s.channels.values():
            counts[c.topic] = s.statistics.channel_message_counts[c.id]
    assert counts["/navtool/outages"] == 2
    back = read_recording(out)
    assert len(back.imu) == len(rec.imu)  # the input is carried over unchanged
    # the estimated fix goes on through the masked window
    fused = read_fused_fix_times(out)
    win = (fused > rec.t0_ns + 100e9) & (fused < rec.t0_ns + 140e9)
    assert win.sum() >= 390


def read_fused_fix_times(path):
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        return np.array(
            [m.log_time for _, c, m in make_reader(f).iter_messages(topics=["/navtool/fused/fix"])]
        )


def test_no_imu_is_an_error(cli, tmp_path):
    rec = simulate("drive", seed=1, duration_s=60, n_outages=0)
    p = write_recording(Recording(gnss=rec.gnss, wheel=rec.wheel), tmp_path / "noimu.mcap")
    r = cli("fuse", p, "-o", tmp_path / "o.mcap")
    assert r.code == 2 and "no imu stream" in r.err
    with pytest.raises(TopicError):
        fuse(Recording(gnss=rec.gnss))


def test_gnss_never_fixing_is_a_warned_degraded_mode():
    rec = simulate("drive", seed=2, duration_s=90, n_outages=0)
    g = rec.gnss
    nofix = GnssFixes(
        g.t_ns,
        np.full(len(g), np.nan),
        np.full(len(g), np.nan),
        np.full(len(g), np.nan),
        g.pos_cov_m2,
        np.full(len(g), -1),
    )
    res = fuse(replace(rec, gnss=nofix))
    assert any("never has a usable fix" in w for w in res.warnings)
    assert res.outages and res.outages[0]["reason"] == "no usable GNSS fix"


def test_imu_gaps_up_to_3_s_are_bridged_longer_ones_are_an_error():
    """A recorder that dropped 2 s of IMU messages while the car accelerates: bridged by
    interpolation with the covariance opened for it, and said (any gap over 0.5 s stopped
    the fusion before; bridged without the opening, 34 of 60 fixes were refused and the
    path ended 7.6 m off). A gap of 6 s would invent the motion in it: an error."""
    rec = simulate("drive", seed=2, duration_s=60, n_outages=0)
    keep = np.ones(len(rec.imu), bool)
    keep[2000:2200] = False  # 2 s without IMU, 20 s in
    res = fuse(replace(rec, imu=rec.imu.select(keep)))
    assert any("IMU gap(s) over 0.5 s, at 20.0 s (2.01 s): bridged" in w for w in res.warnings)
    gt = rec.references["/ground_truth/odom"]
    sol = res.solutions["fused"]
    ref = np.stack([np.interp(sol.t_ns, gt.t_ns, gt.pos_n_m[:, i]) for i in range(2)], 1)
    err = np.hypot(*(sol.pos_n_m[:, :2] - ref).T)
    assert err.max() < 2.0, err.max()  # measured 1.25 m (0.88 m without the gap)
    assert res.counts["gnss"]["rejected"] <= 1, res.counts["gnss"]
    keep[2000:2600] = False  # 6 s
    with pytest.raises(DataError, match="IMU gap of 6.0") as e:
        fuse(replace(rec, imu=rec.imu.select(keep)))
    # … naming the pieces to fuse apart
    assert "--time-window 0:20, --time-window 26:60" in str(e.value)


def test_time_window_cuts_the_log(cli, tmp_path):
    """``--time-window START:END`` (s from the first IMU sample, as --gnss-outage): what a
    log with a long IMU gap needs (the error names the windows); the fused path spans the
    window only, and bad or empty windows are one line, exit 2."""
    rec = simulate("drive", seed=2, duration_s=60, n_outages=0)
    keep = np.ones(len(rec.imu), bool)
    keep[2000:2600] = False  # 6 s without IMU, 20 s in
    src = write_recording(replace(rec, imu=rec.imu.select(keep)), tmp_path / "gap.mcap")
    r = cli("fuse", src, "-o", tmp_path / "x.mcap")
    assert r.code == 2 and "--time-window 26:60" in r.err
    out = tmp_path / "w.mcap"
    r = cli("fuse", src, "-o", out, "--time-window", "26:60")
    assert r.code == 0, r.err
    from navtool.io import read_recording
    from navtool.io.readers.results import read_fused

    sol = read_fused(out).solutions["fused"]
    t = (sol.t_ns - rec.imu.t_ns[0]) * 1e-9
    assert 25.9 < t[0] < 26.2 and 59.0 < t[-1] < 60.01
    f = read_recording(out)
    assert f.imu.t_ns[0] >= rec.imu.t_ns[0] + 26e9  # the input's streams copied windowed
    r = cli("info", src, "--time-window", "26:60")
    assert r.code == 0 and "6.00+" not in r.out  # the gap is outside the window
    for bad, says in (("26", "expected START:END"), ("100:200", "no samples in it")):
        r = cli("info", src, "--time-window", bad)
        assert r.code == 2 and says in r.err and len(r.err.strip().splitlines()) == 1


def test_frozen_imu_and_magnetometer_samples():
    """A driver re-sending its last IMU message for 1.5 s while the car drives: the repeats
    left out and bridged as a gap, said (they were taken as a car going straight at constant
    speed); frozen for 5 s, or through the log: an error naming the topic. A magnetometer
    frozen for 10 s: its repeats left out; reading 0 in every sample (an ArduPilot log
    without a compass): left out, not a heading (atan2(0, 0) = 0 was one)."""
    rec = simulate("drive", seed=2, duration_s=60, n_outages=0)
    imu = rec.imu

    def frozen(a: int, b: int):
        acc, gyr = np.array(imu.accel_b_mps2), np.array(imu.gyro_b_rps)
        acc[a:b], gyr[a:b] = acc[a - 1], gyr[a - 1]
        return replace(imu, accel_b_mps2=acc, gyro_b_rps=gyr)

    res = fuse(replace(rec, imu=frozen(2000, 2150)))  # 1.5 s at 100 Hz, 20 s in
    assert any("repeats one sample for 1.5 s" in w and "bridged" in w for w in res.warnings)
    gt = rec.references["/ground_truth/odom"]
    sol = res.solutions["fused"]
    ref = np.stack([np.interp(sol.t_ns, gt.t_ns, gt.pos_n_m[:, i]) for i in range(2)], 1)
    assert np.hypot(*(sol.pos_n_m[:, :2] - ref).T).max() < 2.0
    with pytest.raises(DataError, match="repeats one sample for 5.0 s at 20.0 s"):
        fuse(replace(rec, imu=frozen(2000, 2501)))
    with pytest.raises(DataError, match="repeats one sample through the log"):
        fuse(replace(rec, imu=frozen(1, len(imu))))
    # the magnetometer
    f = np.array(rec.mag.field_b_T)
    f[1000:1500] = f[999]  # 10 s at 50 Hz
    res = fuse(replace(rec, mag=replace(rec.mag, field_b_T=f)))
    assert any("magnetometer repeats one sample for 10.0 s" in w for w in res.warnings)
    assert fuse(replace(rec, gnss=None)).counts["mag"]["used"] > 0  # without GNSS: a heading
    res = fuse(replace(rec, gnss=None, mag=replace(rec.mag, field_b_T=np.zeros_like(f))))
    assert any("magnetometer reads 0 in every sample" in w for w in res.warnings)
    assert res.counts["mag"]["used"] == 0 and res.init["heading_source"] != "magnetometer"


def test_config_errors(tmp_path):
    from navtool.errors import ConfigError

    p = tmp_path / "v.toml"
    p.write_text("[vehicle]\nwheelbase = 2.7\n")
    with pytest.raises(ConfigError, match="unknown keys"):
        FuseConfig.load(p)


def test_thesis_method_passes_gps_through_and_is_reported(cli, tmp_path):
    rec = simulate("drive", seed=6, duration_s=240, n_outages=1, outage_s=(30, 40))
    res = fuse(rec, method="thesis")
    th = res.solutions["thesis"]
    assert th.rate_hz == pytest.approx(20.0, rel=0.01)  # the thesis's 0.05 s grid
    e = np.hypot(*_truth_err(rec, th)[:, :2].T)
    ts = (th.t_ns - res.t0_ns) * 1e-9
    a, d = sim_truth(rec)["extra"]["outages_s"][0]
    outside = (ts > 20) & ((ts < a - 2) | (ts > a + d + 2))
    # outside outages it outputs the GPS fixes: error at GNSS noise level (2 m σ + lever arm)
    assert np.median(e[outside]) < 6.0
    # inside the outage the EKF bridges far better than the thesis's staged filters
    inside = (ts >= a) & (ts < a + d)
    ekf = np.hypot(*_truth_err(rec, res.solutions["fused"])[:, :2].T)
    tf = (res.solutions["fused"].t_ns - res.t0_ns) * 1e-9
    assert ekf[(tf >= a) & (tf < a + d)].max() < e[inside].max()
    src = write_recording(rec, tmp_path / "d.mcap")
    r = cli("fuse", src, "-o", tmp_path / "f.mcap", "--method", "thesis")
    assert r.code == 0
    from mcap.reader import make_reader

    with open(tmp_path / "f.mcap", "rb") as f:
        topics = {c.topic for c in make_reader(f).get_summary().channels.values()}
    assert "/navtool/thesis/odom" in topics


def test_calibration_for_another_imu_warns(cli, tmp_path):
    import json

    rec = simulate("drive", seed=2, duration_s=60, n_outages=0)
    src = write_recording(rec, tmp_path / "d.mcap")
    cal = tmp_path / "c.json"
    cal.write_text(
        json.dumps(
            {
                "navtool_calibration": 1,
                "gyro": {"matrix": np.eye(3).tolist(), "bias_rps": [0, 0, 0]},
                "source": {"imu_topic": "/vectornav/imu", "imu_frame": "vn_link"},
            }
        )
    )
    r = cli("fuse", src, "-o", tmp_path / "f.mcap", "--calib", cal)
    assert r.code == 0 and "made for IMU frame 'vn_link'" in r.err


def test_real_husky_mounting_from_turns_and_a_continuous_path():
    """A slow skid-steer robot never accelerates hard in a straight line (99 % of |dv/dt|
    < 0.4 m/s²): the IMU's mounting yaw comes from the horizontal specific force against
    (dv/dt, v·ω) over every moving sample — ≈ 90° as its URDF says (the IMU's x axis points
    left). Measured: 94.7°; with it the smoothed path agrees with the fixes to 1.5 m RMS (3.2 m
    with the x-forward guess) and, with the GNSS off, stays 379 m long (1361 m before)."""
    from conftest import HUSKY

    from navtool.io import Mapping
    from navtool.nav.mounting import mounting

    rec = read_recording(HUSKY)
    m = mounting(rec)
    assert abs(abs(m["rpy_deg"][2]) - 90) < 12 or abs(abs(m["rpy_deg"][2]) - 90) > 168
    wheels = float(np.sum(np.abs(rec.wheel.speed_mps[1:]) * np.diff(rec.wheel.t_ns) * 1e-9))
    with_gnss = fuse(rec)
    # the smoother's mounting comes out 9.8° about the forward axis from the one gravity at
    # rest measured (absorbing the receiver's bad heights?): said
    assert any("mounting came out roll +" in w for w in with_gnss.warnings)
    for r in (with_gnss, fuse(read_recording(HUSKY, Mapping().with_topics(["gnss=none"])))):
        sol = r.solutions["fused"]
        p, v = np.asarray(sol.pos_n_m), np.asarray(sol.vel_n_mps)
        dt = np.diff(sol.t_ns) * 1e-9
        step = np.linalg.norm(np.diff(p, axis=0) - 0.5 * (v[1:] + v[:-1]) * dt[:, None], axis=1)
        assert step.max() < 0.2  # no jumps
        length = np.sum(np.linalg.norm(np.diff(p[:, :2], axis=0), axis=1))
        assert 0.9 * wheels < length < 1.1 * wheels, (length, wheels)
    # with the GNSS off the robot still ends where its fixes say, 13.7 m from its start (5 s
    # means of the fixes at both ends; their noise is metres): 13.8 m measured. The end point
    # robot_localization's test expects, (-40.0, -77.0), is 86.8 m out: the odometry velocity
    # integrated with the IMU's own orientation, which drifts (README, Husky)
    from navtool.geodesy import geodetic_to_enu

    g = rec.gnss
    ok = g.has_fix
    z = np.asarray(geodetic_to_enu(g.lat_deg[ok], g.lon_deg[ok], g.alt_m[ok], rec.origin))
    z = z.T if z.shape[0] == 3 else z
    tg = np.asarray(g.t_ns)[ok] * 1e-9
    a, b = z[tg < tg[0] + 5, :2].mean(0), z[tg > tg[-1] - 5, :2].mean(0)
    end = np.linalg.norm(p[-1, :2] - p[0, :2])
    assert abs(end - np.linalg.norm(b - a)) < 3.0, (end, np.linalg.norm(b - a))


def test_real_jackal_bag_screens_and_bias(cli, tmp_path):
    """robot_localization's EKF ends this bag at (1.0206, 3.4292, 0.7419): the odometry's
    velocity rotated by the IMU's own orientation. That orientation turns 2.25°/s while the
    robot stands (at both ends: the raw gyro's 0.044 and 0.039 rad/s), so fuse leaves it out,
    as it does the skid-steer odometry's yaw rate (1.8× the gyro's); our heading change is
    then the raw gyro integral (275.1°) minus the standstill bias × 61.2 s, not RL's 273.6°."""
    from conftest import JACKAL
    from scipy.spatial.transform import Rotation

    rec = read_recording(JACKAL)
    res = fuse(rec)
    text = " ".join(res.warnings)
    assert "yaw rate is 1.7" in text or "yaw rate is 1.8" in text
    assert "orientation turns +2.2" in text
    assert "the IMU is mounted" not in text  # its yaw is not observable from this skid steer
    assert res.counts["yaw_rate"]["used"] == 0 and res.counts["orientation"]["used"] == 0
    bz = res.states["gyro_bias_rps"][:, 2]
    assert 0.033 < np.median(bz) < 0.047
    yaw = np.unwrap(Rotation.from_quat(res.solutions["fused"].quat_nb_xyzw).as_euler("ZYX")[:, 0])
    turned = np.degrees(yaw[-1] - yaw[0])
    expected = 275.1 - np.degrees(np.median(bz) * 61.2)
    assert turned == pytest.approx(expected, abs=12.0)
    # the wheels count 84 m; the accelerometer (speed after the start and the stops) and the
    # centripetal acceleration say they overstate the body's speed by 1.2–1.45× (slip)
    p = res.solutions["fused"].pos_n_m
    length = np.sum(np.linalg.norm(np.diff(p[:, :2], axis=0), axis=1))
    assert 84 / 1.6 < length < 84 / 1.1
    assert "odometer scale came out 1.3" in text  # found without GNSS: said, with the fix
    # wheel speed kept (σ adapted to this skid-steer robot), not gated out half the time
    w = res.counts["wheel"]
    assert w["rejected"] < 0.05 * (w["used"] + w["rejected"])
    cfg = Path(__file__).parents[1] / "examples" / "jackal.toml"
    r = cli("fuse", JACKAL, "-o", tmp_path / "j.mcap", "--config", cfg)
    assert r.code == 0 and "no wheel" not in r.err


def test_wheel_speed_clock_offset_found_and_not_invented():
    from navtool.nav.timesync import apply_offset, estimate_wheel_offset

    sim = simulate("drive", seed=3, duration_s=300, n_outages=0)
    assert abs(estimate_wheel_offset(sim).offset_s) < 0.03
    assert fuse(sim, smooth=False).init["wheel_time_offset_s"] == 0.0
    late = apply_offset(sim, 0.2, "wheel")  # CAN speed stamped 0.2 s late
    assert estimate_wheel_offset(late).offset_s == pytest.approx(-0.2, abs=0.03)
    res = fuse(late, smooth=False)
    assert res.init["wheel_time_offset_s"] == pytest.approx(-0.2, abs=0.03)
    assert any("wheel-speed stamps are -0.2" in w for w in res.warnings)
    kept = fuse(late, FuseConfig().with_filter(wheel_time_offset=0), smooth=False)
    assert kept.init["wheel_time_offset_s"] == 0.0
    # an IMU slower than the search's 25 Hz grid (20 Hz): the interpolating path finds it too
    k = slice(None, None, 5)
    slow = replace(
        late.imu, t_ns=late.imu.t_ns[k], accel_b_mps2=late.imu.accel_b_mps2[k],
        gyro_b_rps=late.imu.gyro_b_rps[k],
        quat_nb_xyzw=None if late.imu.quat_nb_xyzw is None else late.imu.quat_nb_xyzw[k],
    )  # fmt: skip
    assert estimate_wheel_offset(replace(late, imu=slow)).offset_s == pytest.approx(-0.2, abs=0.03)


def test_compiled_lag_fit_equals_least_squares_per_lag():
    # the clock search's compiled fit against lstsq of the centred design matrix at each lag,
    # built with np.interp on the 25 Hz grid: the same correlations, -1 where < 30 samples
    # overlap, NaN regressor rows left out, and a regressor without variation (singular)
    from navtool.nav.timesync import _grid_fit

    rng = np.random.default_rng(4)
    t0, n = 3.0, 4000
    tg = t0 + 0.04 * np.arange(n)
    h = np.stack([np.sin(tg / 3), np.cos(tg / 7), rng.normal(size=n), np.zeros(n)], axis=1)
    h[1000:1010, 2] = np.nan
    tq = np.sort(rng.uniform(t0 - 5, tg[-1] + 5, 1500))
    y = 0.7 * np.interp(tq + 0.3, tg, h[:, 0]) + 0.1 * rng.normal(size=len(tq))
    lags = np.r_[np.arange(-2.0, 2.0, 0.1), 200.0]
    r = _grid_fit(tq, y, t0, h, lags)
    for i, lag in enumerate(lags):
        x = np.stack([np.interp(tq + lag, tg, c, left=np.nan, right=np.nan) for c in h.T], 1)
        ok = np.isfinite(x).all(axis=1)
        if ok.sum() < 30:
            assert r[i] == -1.0
            continue
        xc, yc = x[ok] - x[ok].mean(axis=0), y[ok] - y[ok].mean()
        w, *_ = np.linalg.lstsq(xc, yc, rcond=None)
        assert r[i] == pytest.approx(np.sqrt(1 - np.var(yc - xc @ w) / np.var(yc)), abs=1e-9)
    assert r[-1] == -1.0 and abs(lags[np.argmax(r)] - 0.3) < 0.05


def test_gnss_clock_offset_found_on_real_data_and_not_invented():
    from conftest import NEU

    from navtool.io import Mapping
    from navtool.nav.timesync import apply_offset, estimate_gnss_offset

    rec = read_recording(NEU, Mapping.load("neu_vn100"))
    ahead = FuseConfig().vehicle.gnss_lever_m[0]
    est = estimate_gnss_offset(rec, antenna_ahead_m=ahead)
    # the NEU log's GNSS stamps trail its IMU clock by ~4.7 s (motion onset, the yaw-rate and
    # the acceleration correlations agree); the filter then accepts every fix instead of
    # rejecting a quarter
    assert est.offset_s == pytest.approx(4.75, abs=0.3) and est.correlation > 0.9
    res = fuse(rec)
    # the correlation's estimate is applied, then refined by the filter's time-offset state
    assert res.init["gnss_time_offset_prefilter_s"] == pytest.approx(est.offset_s)
    assert res.init["gnss_time_offset_s"] == pytest.approx(est.offset_s, abs=0.15)
    assert res.counts["gnss"]["rejected"] <= 2
    # the causal filter's body axes at its first standstill are its own mounting's (then
    # its prior), not the smoother's final one: "6.2° tilted at rest" was the difference
    rest = [c for c in res.checks["filter"]["checks"] if c["check"] == "tilt_at_rest_vs_gravity"]
    assert rest and rest[0]["passed"] and rest[0]["value"] < 1.0, rest
    # a simulated drive has none: nothing is shifted
    sim = simulate("drive", seed=2, duration_s=300, n_outages=0)
    r_sim = fuse(sim)
    assert r_sim.init["gnss_time_offset_prefilter_s"] == 0.0
    assert abs(r_sim.init["gnss_time_offset_s"]) < 0.05
    # smooth (cm) fixes from an antenna 1 m ahead of the rear axle: its course leads the yaw
    # rate into every turn, which must not pass for a clock offset
    from dataclasses import replace as dc_replace

    from navtool.sim.profiles import PROFILES

    prof = dc_replace(
        PROFILES["calibrated"], gnss_sigma_h_m=0.01, gnss_sigma_v_m=0.01, gnss_outlier_prob=0
    )
    smooth = simulate("drive", seed=12, duration_s=600, n_outages=0, profile=prof)
    # the accelerometer-vs-speed-change signal does not depend on the lever arm
    assert abs(estimate_gnss_offset(smooth).offset_s) < 0.03
    assert abs(estimate_gnss_offset(smooth, antenna_ahead_m=1.0).offset_s) < 0.03
    assert "accelerometer" in estimate_gnss_offset(smooth).signal
    r_s = fuse(smooth)  # the time-offset state finds (almost) nothing either
    assert r_s.init["gnss_time_offset_prefilter_s"] == 0.0
    assert abs(r_s.init["gnss_time_offset_s"]) < 0.01
    assert fuse(apply_offset(smooth, 2.0)).init["gnss_time_offset_s"] == pytest.approx(
        -2.0, abs=0.08
    )
    # an explicit offset undoes a known shift
    shifted = apply_offset(sim, -1.5)
    cfg = FuseConfig().with_filter(gnss_time_offset=1.5)
    e1 = np.hypot(*_truth_err(sim, fuse(shifted, cfg).solutions["fused"])[:, :2].T)
    e0 = np.hypot(*_truth_err(sim, fuse(sim).solutions["fused"])[:, :2].T)
    assert np.sqrt(np.mean(e1**2)) < 1.2 * np.sqrt(np.mean(e0**2)) + 0.05


def test_calibrate_then_fuse_an_uncalibrated_imu():
    """Datasheet-size IMU errors (20 °/s bias, 3 % scale, 2 % cross-axis): the default noise
    model rejects the GNSS, the loose fallback model copes (with a warning), and the tumble
    calibration of the same device (same seed = same device) restores full accuracy."""
    from navtool.calib import Calibration
    from navtool.calib.run import calibrate_accel, calibrate_gyro

    tum = simulate("tumble", seed=5, profile="raw")
    _, acc, _ = calibrate_accel(tum, float(sim_truth(tum)["gravity_mps2"]))
    _, gyr, _ = calibrate_gyro(tum, None, acc)
    rec = simulate("drive", seed=5, duration_s=300, n_outages=1, profile="raw")
    raw = fuse(rec)
    cal = fuse(rec, calib=Calibration({"accel": acc, "gyro": gyr}))
    e_raw = np.hypot(*_truth_err(rec, raw.solutions["fused"])[:, :2].T)
    e_cal = np.hypot(*_truth_err(rec, cal.solutions["fused"])[:, :2].T)
    rms_cal, rms_raw = (np.sqrt(np.mean(e[200:] ** 2)) for e in (e_cal, e_raw))
    assert rms_cal < 0.6
    assert rms_cal < rms_raw < 3.0
    assert any("looser model" in w for w in raw.warnings)
    assert not any("looser model" in w for w in cal.warnings)


def test_real_neu_log_without_any_calibration():
    """IMU + uncalibrated magnetometer + GNSS on another clock, no wheels: the magnetometer is
    screened out (norm wanders 6 %), heading comes from the GNSS course, the clock offset is
    found; every fix is then consistent with the solution."""
    from conftest import NEU

    from navtool.geodesy import geodetic_to_enu, magnetic_declination_deg
    from navtool.io import Mapping

    assert magnetic_declination_deg(42.3377, -71.0899, 10.0, 1_729_521_988 * 10**9) == (
        pytest.approx(-14.06, abs=0.1)
    )
    rec = read_recording(NEU, Mapping.load("neu_vn100"))
    res = fuse(rec)
    assert any("not used for heading" in w for w in res.warnings)
    assert res.init["heading_source"] == "GNSS course"
    assert res.counts["gnss"]["rejected"] <= 2
    f = res.solutions["fused"]
    g = rec.gnss
    t = g.t_ns + int(round(res.init["gnss_time_offset_s"] * 1e9))
    p = geodetic_to_enu(g.lat_deg, g.lon_deg, g.alt_m, res.origin)
    ok = (t > f.t_ns[0]) & (t < f.t_ns[-1])
    est = np.stack([np.interp(t[ok], f.t_ns, f.pos_n_m[:, i]) for i in range(2)], 1)
    assert np.sqrt(np.mean(np.sum((est - p[ok, :2]) ** 2, axis=1))) < 3.0  # measured 1.75 m
    # the car's turning stays in the heading, not in the gyro bias: the fused heading turns
    # as the gyro does (15.39 rad about the vertical; was 10.7 rad before the iterated
    # smoother)
    from scipy.spatial.transform import Rotation

    yaw = np.unwrap(Rotation.from_quat(f.quat_nb_xyzw).as_euler("ZYX")[:, 0])
    up = np.median(rec.imu.accel_b_mps2, axis=0)
    ti = (rec.imu.t_ns - rec.imu.t_ns[0]) * 1e-9
    gyro_turn = np.trapezoid(np.asarray(rec.imu.gyro_b_rps) @ (up / np.linalg.norm(up)), ti)
    assert (yaw[-1] - yaw[0]) == pytest.approx(gyro_turn, rel=0.05)
    # the receiver's 5 s of repeated fixes end 0.19 m from where they began (a position hold
    # of a car creeping at a light, not a frozen output while it drove): kept
    assert not any("fixes repeat the previous position" in w for w in res.warnings)


def test_steering_sign_and_wheelbase_checked_against_the_gyro():
    """A steering angle positive to the right, or a wheelbase that is not the vehicle's, is
    found from the gyro (warning) and corrected: the result stays as good as with the right
    configuration."""
    rec = simulate("drive", seed=5, duration_s=300, n_outages=1)
    base = fuse(rec)
    e0 = np.hypot(*_truth_err(rec, base.solutions["fused"])[:, :2].T)
    assert not any("steering" in w for w in base.warnings)
    flipped = replace(rec, wheel=replace(rec.wheel, steering_rad=-rec.wheel.steering_rad))
    res = fuse(flipped)
    assert any("sign flipped" in w for w in res.warnings)
    e1 = np.hypot(*_truth_err(rec, res.solutions["fused"])[:, :2].T)
    assert np.sqrt(np.mean(e1**2)) < 1.2 * np.sqrt(np.mean(e0**2)) + 0.05
    # the dead reckoning (resampling the wheel stream itself) with the screen's corrections:
    # it had kept the flipped sign / the configured wheelbase, 1.3–3.6 km off, failing
    d0 = np.hypot(*_truth_err(rec, base.solutions["dead_reckoning"])[:, :2].T).max()
    d1 = np.hypot(*_truth_err(rec, res.solutions["dead_reckoning"])[:, :2].T).max()
    assert d1 < 1.1 * d0 + 1.0 and res.checks["dead_reckoning"]["verdict"] == "pass"
    wrong = FuseConfig().with_vehicle(wheelbase_m=3.5)  # the simulated car has 2.7 m
    res = fuse(rec, wrong)
    msg = [w for w in res.warnings if "wheelbase" in w]
    import re

    assert msg and "effective wheelbase of" in msg[0]
    L = float(re.search(r"effective wheelbase of ([\d.]+) m", msg[0]).group(1))
    assert L == pytest.approx(2.7, rel=0.02)  # the simulated car's
    e2 = np.hypot(*_truth_err(rec, res.solutions["fused"])[:, :2].T)
    assert np.sqrt(np.mean(e2**2)) < 1.2 * np.sqrt(np.mean(e0**2)) + 0.05
    d2 = np.hypot(*_truth_err(rec, res.solutions["dead_reckoning"])[:, :2].T).max()
    assert d2 < 1.5 * d0 + 5.0 and res.checks["dead_reckoning"]["verdict"] == "pass"


def test_device_orientation_fused_when_asked_and_screened_when_it_drifts():
    """``imu_orientation = "full"`` fuses the device's roll/pitch/yaw (here: the true attitude
    plus 0.5° noise) and holds the heading of a drive without GNSS and magnetometer; an
    orientation that turns while the car stands is left out by "auto" (warning)."""
    from scipy.spatial.transform import Rotation, Slerp

    rec = simulate("drive", seed=8, duration_s=300, n_outages=0)
    tr = sim_truth(rec)
    gt = rec.references["/ground_truth/odom"]
    R_nv = Slerp(gt.t_ns * 1e-9, Rotation.from_quat(gt.quat_nb_xyzw))
    t_imu = np.clip(rec.imu.t_ns * 1e-9, gt.t_ns[0] * 1e-9, gt.t_ns[-1] * 1e-9)
    R_nb = R_nv(t_imu) * Rotation.from_quat(tr["mounting_xyzw"])
    rng = np.random.default_rng(0)
    noisy = Rotation.from_rotvec(rng.normal(0, np.radians(0.5), (len(t_imu), 3))) * R_nb
    bare = replace(rec, gnss=None, mag=None)
    with_q = replace(bare, imu=replace(rec.imu, quat_nb_xyzw=noisy.as_quat()))

    def heading_err(res):
        s = res.solutions["fused"]
        q_true = R_nv(np.clip(s.t_ns * 1e-9, gt.t_ns[0] * 1e-9, gt.t_ns[-1] * 1e-9))
        d = q_true.inv() * Rotation.from_quat(s.quat_nb_xyzw)  # both: vehicle frame
        return np.degrees(np.abs(d.as_rotvec()[:, 2]))

    cfg = FuseConfig().with_filter(imu_orientation="full")
    full = fuse(with_q, cfg)
    assert full.counts["orientation"]["used"] > 250
    assert np.percentile(heading_err(full), 95) < 1.0
    assert np.max(heading_err(full)) < 2.0
    # a device orientation drifting at 1°/s (an AHRS integrating a biased gyro) is refused
    t = (rec.imu.t_ns - rec.imu.t_ns[0]) * 1e-9
    drift = Rotation.from_euler("z", np.radians(1.0) * t[:, None]) * R_nb
    res = fuse(replace(bare, imu=replace(rec.imu, quat_nb_xyzw=drift.as_quat())))
    assert any("orientation turns +1.0" in w for w in res.warnings)
    assert res.counts["orientation"]["used"] == 0


def _as_other_stack_ros2_bag(rec, path, wheelbase_m):
    """``rec`` re-recorded the way another stack would: a ROS 2 sqlite3 bag with Imu (frame
    imu_link, orientation unknown), NavSatFix (covariance known) and nav_msgs/Odometry whose
    twist carries speed and yaw rate (no steering angle); no magnetometer."""
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    T = ts.types

    def hdr(t, fr):
        return T["std_msgs/msg/Header"](
            stamp=T["builtin_interfaces/msg/Time"](sec=t // 10**9, nanosec=t % 10**9), frame_id=fr
        )

    V3, Q = T["geometry_msgs/msg/Vector3"], T["geometry_msgs/msg/Quaternion"]
    q0 = Q(x=0.0, y=0.0, z=0.0, w=1.0)
    msgs = []
    imu = rec.imu
    for t, a, g in zip(imu.t_ns.tolist(), imu.accel_b_mps2, imu.gyro_b_rps):
        m = T["sensor_msgs/msg/Imu"](
            header=hdr(t, "imu_link"),
            orientation=q0,
            orientation_covariance=np.r_[-1.0, np.zeros(8)],
            angular_velocity=V3(x=g[0], y=g[1], z=g[2]),
            angular_velocity_covariance=np.zeros(9),
            linear_acceleration=V3(x=a[0], y=a[1], z=a[2]),
            linear_acceleration_covariance=np.zeros(9),
        )
        msgs.append((t, 0, m, "sensor_msgs/msg/Imu"))
    g = rec.gnss
    for i, t in enumerate(g.t_ns.tolist()):
        st = T["sensor_msgs/msg/NavSatStatus"](status=0 if g.has_fix[i] else -1, service=1)
        m = T["sensor_msgs/msg/NavSatFix"](
            header=hdr(t, "gps"),
            status=st,
            latitude=float(g.lat_deg[i]),
            longitude=float(g.lon_deg[i]),
            altitude=float(g.alt_m[i]),
            position_covariance=np.nan_to_num(np.asarray(g.pos_cov_m2[i])).reshape(9),
            position_covariance_type=3,
        )
        msgs.append((t, 1, m, "sensor_msgs/msg/NavSatFix"))
    w = rec.wheel
    yaw_rate = w.speed_mps / wheelbase_m * np.tan(w.steering_rad)
    G = "geometry_msgs/msg/"
    for i, t in enumerate(w.t_ns.tolist()):
        pose = T[G + "Pose"](position=T[G + "Point"](x=0.0, y=0.0, z=0.0), orientation=q0)
        tw = T[G + "Twist"](
            linear=V3(x=float(w.speed_mps[i]), y=0.0, z=0.0),
            angular=V3(x=0.0, y=0.0, z=float(yaw_rate[i])),
        )
        m = T["nav_msgs/msg/Odometry"](
            header=hdr(t, "odom"),
            child_frame_id="base_link",
            pose=T[G + "PoseWithCovariance"](pose=pose, covariance=np.zeros(36)),
            twist=T[G + "TwistWithCovariance"](twist=tw, covariance=np.zeros(36)),
        )
        msgs.append((t, 2, m, "nav_msgs/msg/Odometry"))
    msgs.sort(key=lambda x: x[0])
    with Writer(path, version=8) as wr:
        conns = [
            wr.add_connection("/sensors/imu", "sensor_msgs/msg/Imu", typestore=ts),
            wr.add_connection("/gps/fix", "sensor_msgs/msg/NavSatFix", typestore=ts),
            wr.add_connection("/odom", "nav_msgs/msg/Odometry", typestore=ts),
        ]
        for t, c, m, ty in msgs:
            wr.write(conns[c], t, ts.serialize_cdr(m, ty))


def test_other_vehicle_other_recorder_ros2_bag(cli, tmp_path):
    """Another car (3.0 m wheelbase, IMU at 200 Hz, lever arms and mounting far from the
    defaults) recorded by another stack (ROS 2 db3, NavSatFix, Odometry yaw rate, no
    magnetometer, standing 20 s before it drives): `navtool fuse` on the bag as it is, only
    --wheelbase given. Heading comes from the GNSS course (the standing car's scatter must not
    pass for one), and the solution is as good as on our own recording."""
    from navtool.geodesy import enu_to_geodetic, geodetic_to_enu
    from navtool.io.readers.results import read_fused
    from navtool.sim.profiles import Vehicle

    veh = Vehicle(
        wheelbase_m=3.0,
        imu_lever_m=(0.8, -0.2, 0.6),
        gnss_lever_m=(1.5, 0.3, 1.7),
        imu_mounting_rpy_deg=(0.5, -1.0, 2.0),
    )
    rec = simulate("drive", seed=4, duration_s=240, n_outages=1, vehicle=veh, imu_rate_hz=200)
    bag = tmp_path / "other_bag"
    _as_other_stack_ros2_bag(rec, bag, 3.0)
    out = tmp_path / "f.mcap"
    r = cli("fuse", bag, "-o", out, "--wheelbase", "3.0")
    assert r.code == 0, r.err
    assert "initial heading from GNSS course" in r.out
    assert "rejected" not in r.err and "looser" not in r.err  # no degraded-mode warnings
    fused = read_fused(out)
    sol = fused.solutions["fused"]
    # the bag has no origin record: fuse took the first fix; compare in the truth's frame
    pos = geodetic_to_enu(*enu_to_geodetic(sol.pos_n_m, fused.origin), rec.origin)
    e = np.hypot(*_truth_err(rec, replace(sol, pos_n_m=pos))[:, :2].T)
    assert np.median(e) < 0.5 and np.max(e) < 3.0


@pytest.mark.parametrize("rpy", [(180.0, 0.0, 0.0), (90.0, 0.0, -90.0)])
def test_imu_mounted_upside_down_or_on_its_side(rpy):
    """An FRD/NED driver's IMU (upside down in FLU terms) or one on its side, with the default
    (level) mounting prior: the mounting is measured from the log (warning) and the solution is
    as good as with a level IMU."""
    from navtool.sim.profiles import Vehicle

    level = simulate("drive", seed=3, duration_s=300, n_outages=1)
    e0 = np.hypot(*_truth_err(level, fuse(level).solutions["fused"])[:, :2].T)
    rec = simulate(
        "drive", seed=3, duration_s=300, n_outages=1, vehicle=Vehicle(imu_mounting_rpy_deg=rpy)
    )
    res = fuse(rec)
    assert any("the IMU is mounted" in w for w in res.warnings)
    from scipy.spatial.transform import Rotation

    est = Rotation.from_euler("xyz", res.states["mounting_rpy_rad"][-1])
    true = Rotation.from_euler("xyz", rpy, degrees=True)
    assert np.degrees((est * true.inv()).magnitude()) < 2.0
    e = np.hypot(*_truth_err(rec, res.solutions["fused"])[:, :2].T)
    assert np.median(e) < 1.6 * np.median(e0) + 0.05
    assert np.max(e) < 2.0 * np.max(e0) + 0.5


@pytest.mark.parametrize("yaw", [90.0, 180.0, -135.0])
def test_imu_facing_sideways_or_backwards_without_wheels(yaw):
    """No wheel speed, fixes without receiver velocity: the mounting screen could not see the
    forward acceleration in the fixes' 0.2 s chords and assumed the IMU's x. The no-sideslip
    constraint holds either way, so an IMU facing backwards fused with its heading 180° off
    (0.7 m RMS: silently); turned 90°, also 180° off. Now the fixes' chords over the span
    their scatter needs give the forward acceleration (where they cannot, the turns'
    centripetal acceleration says where the vehicle's left is): the forward axis corrected,
    said, the heading right."""
    from scipy.spatial.transform import Rotation

    from navtool.sim.profiles import Vehicle

    rec = simulate(
        "drive",
        seed=3,
        duration_s=300,
        n_outages=0,
        vehicle=Vehicle(imu_mounting_rpy_deg=(0, 0, yaw)),
    )
    res = fuse(replace(rec, wheel=None))
    # the mounting from the fixes' ±chords' speed, or the turns' centripetal direction
    assert any("forward axis is" in w or "the IMU is mounted" in w for w in res.warnings)
    est = Rotation.from_euler("xyz", res.states["mounting_rpy_rad"][-1])
    true = Rotation.from_euler("xyz", (0, 0, yaw), degrees=True)
    assert np.degrees((est * true.inv()).magnitude()) < 3.0
    sol = res.solutions["fused"]
    gt = rec.references["/ground_truth/odom"]
    yaw_t = np.unwrap(Rotation.from_quat(gt.quat_nb_xyzw).as_euler("xyz")[:, 2])
    d = Rotation.from_quat(sol.quat_nb_xyzw).as_euler("xyz")[:, 2] - np.interp(
        sol.t_ns, gt.t_ns, yaw_t
    )
    assert np.degrees(np.median(np.abs(np.angle(np.exp(1j * d))))) < 2.0
    assert np.hypot(*_truth_err(rec, sol)[:, :2].T).max() < 2.0


@pytest.mark.parametrize(
    "accel, gyro, says",
    [
        ((-1, -1, -1), (1, 1, 1), "gyro turns against the GNSS course"),  # an iPhone export
        ((1, 1, 1), (1, 1, -1), "gyro turns against the GNSS course"),
        ((1, 1, -1), (1, 1, 1), "gyro turns against the GNSS course"),
        ((-1, 1, 1), (1, 1, 1), "sideways reading points out of the turn"),
        # without wheels: the forward axis from the fixes' speed (or, where they cannot
        # tell, the speed's change against the assumed one)
        ((-1, 1, 1), (1, 1, 1), "horizontal accelerometer axis is mirrored"),
    ],
)
def test_mirrored_imu_axes_are_an_error(accel, gyro, says):
    """A mapping that negates an axis makes the IMU frame left-handed: no mounting absorbs
    it, and fused it came out 16-330 m off with a dozen warnings not naming the cause. One
    line, exit 2 (``axes_check``); the unmirrored log passes (``test_imu_mounted_upside_down
    …`` and the whole suite)."""
    rec = simulate("drive", seed=3, duration_s=300, n_outages=0)
    imu = replace(
        rec.imu,
        accel_b_mps2=np.asarray(rec.imu.accel_b_mps2) * accel,
        gyro_b_rps=np.asarray(rec.imu.gyro_b_rps) * gyro,
    )
    wheels = None if "horizontal accelerometer" in says else rec.wheel
    with pytest.raises(DataError, match=says):
        fuse(replace(rec, imu=imu, wheel=wheels))


@pytest.mark.parametrize(
    "what, match",
    [
        ("accel_g", "look like g"),
        ("gyro_deg", "deg/s"),
        ("gyro_deg_no_wheels", "57.3× it: the unit is deg/s"),
        ("gyro_rad_read_as_deg", "1/57.3 of it: the unit is rad/s"),
        ("imu_swapped", "the accelerometer and gyro are swapped"),
        ("alt_mm", "the altitude's unit is not metres"),
        ("speed_mph", "mph"),
        ("speed_kmh", "km/h"),
        ("steer_deg", "look like degrees"),
    ],
)
def test_wrong_units_stop_the_fusion_with_the_fix(what, match, cli, tmp_path):
    """A stream in the wrong unit (accelerometer in g; gyro in deg/s on a drive whose yaw
    rates stay below 10 rad/s even in deg/s; wheel speed in mph, plausible m/s on its own)
    is an error naming the topic and the mapping fix, not a cascade of rejected
    measurements."""
    rec = simulate("drive", seed=3, duration_s=200, n_outages=0)
    if what == "accel_g":
        rec = replace(rec, imu=replace(rec.imu, accel_b_mps2=rec.imu.accel_b_mps2 / 9.80665))
    elif what.startswith("gyro_deg"):
        rec = replace(rec, imu=replace(rec.imu, gyro_b_rps=np.degrees(rec.imu.gyro_b_rps)))
        assert np.percentile(np.abs(rec.imu.gyro_b_rps), 99) < 10.0  # the plain check misses it
        if what.endswith("no_wheels"):  # nor is there a steering angle to compare (the gyro
            rec = replace(rec, wheel=None)  # against the GNSS course: ``check_gyro_scale``)
    elif what == "alt_mm":  # (was: fused, its heights refused as "worse than it says")
        rec = replace(rec, gnss=replace(rec.gnss, alt_m=rec.gnss.alt_m * 1000.0))
    elif what == "imu_swapped":  # (was: "a linear acceleration with gravity removed")
        imu = rec.imu
        rec = replace(
            rec, imu=replace(imu, accel_b_mps2=imu.gyro_b_rps, gyro_b_rps=imu.accel_b_mps2)
        )
    elif what == "gyro_rad_read_as_deg":  # declared deg/s, converted: 1/57.3 of the rate
        rec = replace(rec, imu=replace(rec.imu, gyro_b_rps=np.radians(rec.imu.gyro_b_rps)))
    elif what == "steer_deg":
        steer = np.degrees(rec.wheel.steering_rad)
        rec = replace(rec, wheel=replace(rec.wheel, steering_rad=steer))
    elif what == "speed_kmh":  # a CAN speed signal decoded without its km/h factor
        rec = replace(rec, wheel=replace(rec.wheel, speed_mps=rec.wheel.speed_mps * 3.6))
    else:
        rec = replace(rec, wheel=replace(rec.wheel, speed_mps=rec.wheel.speed_mps / 0.44704))
        assert rec.wheel.speed_mps.max() < 70  # looks like plausible m/s on its own
    with pytest.raises(DataError, match=match):
        fuse(rec)
    path = tmp_path / "bad.mcap"
    write_recording(rec, path)
    r = cli("fuse", path, "-o", tmp_path / "f.mcap")
    assert r.code == 2 and match in r.err and "Traceback" not in r.err
    assert len(r.err.strip().splitlines()) == 1


def test_gnss_velocity_is_fused_and_helps(tmp_path):
    """The receiver's velocity (0.05 m/s Doppler noise), written to MCAP as /gnss/vel and
    read back, is a consistent measurement (median NIS/3 near χ²'s 0.79) and tightens the
    solution against the same drive without it."""
    rec = simulate("drive", seed=11, duration_s=400, n_outages=1, gnss_vel_sigma_mps=0.05)
    rec = read_recording(write_recording(rec, tmp_path / "v.mcap"))
    assert rec.gnss.vel_n_mps is not None
    with_vel = fuse(rec)
    without = fuse(rec, FuseConfig().with_filter(use_gnss_velocity=False))
    assert with_vel.counts["gnss_vel"]["used"] > 300 and without.counts["gnss_vel"]["used"] == 0
    assert 0.4 < np.median(with_vel.nis["gnss_vel"][:, 1]) < 1.6
    e1, e0 = (
        np.hypot(*_truth_err(rec, r.solutions["filter"])[:, :2].T) for r in (with_vel, without)
    )
    assert np.sqrt(np.mean(e1**2)) < 0.9 * np.sqrt(np.mean(e0**2))


def test_gnss_course_follows_the_direction_of_travel():
    """The start heading from the GNSS track is the travel direction turned by 180° when the
    wheels say the car is backing up (a parking space), and matches the truth otherwise."""
    from dataclasses import replace as dc_replace

    from scipy.spatial.transform import Rotation

    from navtool.nav.course import gnss_course
    from navtool.nav.inputs import prepare
    from navtool.nav.so3 import level_rotation
    from navtool.nav.standstill import static_intervals

    rec = simulate("drive", seed=5, duration_s=200, n_outages=0)
    cfg = FuseConfig()
    inp = prepare(rec, cfg)
    z = np.zeros(3)
    pre = preintegrate(inp.t_imu, inp.accel, inp.gyro, inp.bounds, z, z)
    static = static_intervals(inp, pre, cfg)
    n0 = int(np.argmin(static))
    bias = inp.gyro[: inp.bounds[n0]].mean(axis=0)
    R0 = level_rotation(inp.accel[: inp.bounds[n0]].mean(axis=0)).as_matrix()
    fwd, sig, _ = gnss_course(inp, pre, R0, static, bias)
    gt = rec.references["/ground_truth/odom"]
    yaw_true = Rotation.from_quat(gt.quat_nb_xyzw[0]).as_euler("ZYX")[0]
    # the IMU's heading differs from the car's by the mounting yaw (1.5° in the simulator)
    assert abs(np.angle(np.exp(1j * (fwd - yaw_true)))) < np.radians(1.5) + 3 * sig
    back, _, _ = gnss_course(dc_replace(inp, speed=-inp.speed), pre, R0, static, bias)
    assert abs(np.angle(np.exp(1j * (back - fwd - np.pi)))) < 1e-9


def test_course_of_a_straight_drive_past_an_outlying_fix():
    """A straight 90 s drive without a magnetometer (seed 4: one fix ~50 m out at 52 s):
    the two long chords into and out of it, weighted by their length², made the course's
    chords scatter by 63° — no heading, the car started facing east with σ 0.01°, 138° off,
    and was fused 560 m RMS off its track. Those chords are left out: the course within 2°,
    the fused path within 1 m."""
    from scipy.spatial.transform import Rotation

    from navtool.geodesy import enu_to_geodetic, geodetic_to_enu
    from navtool.model import replace as rreplace

    rec = simulate("drive", seed=4, duration_s=90, n_outages=0)
    res = fuse(rreplace(rec, mag=None))
    assert res.init["heading_source"] == "GNSS course"
    gt = rec.references["/ground_truth/odom"]
    yaw_true = np.degrees(Rotation.from_quat(gt.quat_nb_xyzw[0]).as_euler("ZYX")[0])
    assert abs((res.init["yaw_deg"] - yaw_true + 180) % 360 - 180) < 2.0
    sol = res.solutions["fused"]
    pos = geodetic_to_enu(*enu_to_geodetic(sol.pos_n_m, rec.origin), rec.origin)
    ref = np.stack([np.interp(sol.t_ns, gt.t_ns, gt.pos_n_m[:, i]) for i in range(2)], 1)
    assert np.sqrt(np.mean(np.sum((pos[:, :2] - ref) ** 2, axis=1))) < 1.0
    assert not any("heading at the start is unknown" in w for w in res.warnings)


@pytest.mark.parametrize("kind, source", [("lot", "GNSS course"), ("omni", "GNSS fit")])
def test_start_heading_without_magnetometer_from_noisy_or_sideways_tracks(kind, source):
    """Seed 2 of a parking lot (3–5 m/s, 2 m fixes at 1 Hz: each chord 15° off) and of a
    mecanum base (short legs sideways, turns on the spot), no magnetometer: no course, and
    each started facing east, sure of it — 162° and 166° off, 142 m and 44 m RMS, said only
    as a failed self-check. Now the lot's course comes from chords several fixes long, and a
    heading nothing gives is searched from eight starts against the fixes (said)."""
    from navtool.geodesy import enu_to_geodetic, geodetic_to_enu
    from navtool.model import replace as rreplace

    rec = simulate(kind, seed=2, duration_s=120, n_outages=1)
    res = fuse(rreplace(rec, mag=None))
    assert res.init["heading_source"].startswith(source)
    gt = rec.references["/ground_truth/odom"]
    sol = res.solutions["fused"]
    pos = geodetic_to_enu(*enu_to_geodetic(sol.pos_n_m, rec.origin), rec.origin)
    ref = np.stack([np.interp(sol.t_ns, gt.t_ns, gt.pos_n_m[:, i]) for i in range(2)], 1)
    assert np.sqrt(np.mean(np.sum((pos[:, :2] - ref) ** 2, axis=1))) < 1.0
    said = [w for w in res.warnings if "heading at the start" in w]
    assert bool(said) == (kind == "omni") and all("eight starts" in w for w in said)


@pytest.mark.parametrize("seed", [1, 2])
def test_straight_drives_without_wheels(seed):
    """Simulated 2 min drives with GNSS and a 45–50 s outage, no wheel speed, each found
    wrong: seed 1 drives straight, and its "centripetal" slopes (37.9 ± 80, −1.0 ± 2.2 from
    0.003 m/s² of turning) read as a forward axis 92° off — the IMU turned, 96 m RMS; seed
    2's steady 8.6 m/s cruise late in the outage is as quiet to the IMU as a stop, and the
    no-motion update, forced after ten refusals, stood the car still for 5 s (116 m RMS:
    the smoother bent the drive to it). Now a direction within its slope's noise turns
    nothing, and a rest the IMU alone found is never forced on a filter that refuses it."""
    from navtool.geodesy import enu_to_geodetic, geodetic_to_enu
    from navtool.model import replace as rreplace

    rec = simulate("drive", seed=seed, duration_s=120, n_outages=1)
    res = fuse(rreplace(rec, wheel=None))
    assert not any("forward axis is" in w for w in res.warnings)
    gt = rec.references["/ground_truth/odom"]
    for name, tol in (("fused", 1.5), ("filter", 8.0)):
        sol = res.solutions[name]
        pos = geodetic_to_enu(*enu_to_geodetic(sol.pos_n_m, rec.origin), rec.origin)
        ref = np.stack([np.interp(sol.t_ns, gt.t_ns, gt.pos_n_m[:, i]) for i in range(2)], 1)
        rms = float(np.sqrt(np.mean(np.sum((pos[:, :2] - ref) ** 2, axis=1))))
        assert rms < tol, (name, rms)


def _consumer(seed: int, duration_s: float, n_outages: int):
    return simulate(
        "drive",
        seed=seed,
        duration_s=duration_s,
        profile="consumer",
        n_outages=n_outages,
        outage_s=(30, 60),
    )


# the consumer car has a steering-wheel angle sensor (ratio 15): vehicle geometry, not tuning
CONSUMER_CFG = FuseConfig().with_vehicle(steering_ratio=15.0)


def test_consumer_profile_drive_with_default_settings():
    # phone-grade IMU (biases of degrees per second, 0.3 m/s² offsets, 4° mount pitch), a
    # start at 8 m/s, 5 Hz fixes with 1.5 m correlated error, multipath and 0.15 s latency
    rec = _consumer(1, 600, 2)
    res = fuse(rec, CONSUMER_CFG)
    truth = sim_truth(rec)
    outs = truth["extra"]["outages_s"]
    assert res.init["moving_start"]
    t0 = res.t0_ns
    drift = {}
    for name in ("smoothed", "filter"):
        sol = res.solutions[name]
        h = np.hypot(*_truth_err(rec, sol)[:, :2].T)
        ts = (sol.t_ns - t0) * 1e-9
        inside = np.zeros(len(ts), bool)
        d = []
        for a, dur in outs:
            m = (ts >= a) & (ts < a + dur)
            inside |= m
            d.append(100 * h[m].max() / _dist(rec, t0 + a * 1e9, t0 + (a + dur) * 1e9))
        drift[name] = d
        if name == "smoothed":
            rms_out = float(np.sqrt(np.mean(h[~inside] ** 2)))
    # the absolute error at an outage's start is the receiver's correlated error (1.5 m per
    # axis): 0.3 % of a 600 m outage is all of it
    assert np.median(drift["smoothed"]) < 0.35, drift
    assert np.median(drift["filter"]) < 2.0, drift
    # better than the receiver itself (its horizontal RMS here: 3.1 m)
    g = rec.gnss
    ok = g.has_fix
    from navtool.geodesy import geodetic_to_enu

    z = np.asarray(geodetic_to_enu(g.lat_deg[ok], g.lon_deg[ok], g.alt_m[ok], rec.origin))
    z = z.T if z.shape[0] == 3 else z
    gt = rec.references["/ground_truth/odom"]
    p_ant = np.stack([np.interp(g.t_ns[ok], gt.t_ns, gt.pos_n_m[:, i]) for i in range(2)], 1)
    raw_rms = float(np.sqrt(np.mean(np.sum((z[:, :2] - p_ant) ** 2, 1))))
    assert rms_out < raw_rms, (rms_out, raw_rms)
    # continuous: every step agrees with the smoothed velocity × dt within 0.2 m
    sol = res.solutions["smoothed"]
    step = np.linalg.norm(np.diff(sol.pos_n_m, axis=0), axis=1)
    v = np.linalg.norm(sol.vel_n_mps, axis=1)
    assert np.max(np.abs(step - 0.5 * (v[1:] + v[:-1]) * np.diff(sol.t_ns) * 1e-9)) < 0.2
    # the covariance is honest: the receiver's slow error (fixes white, as configured) is in
    # the reported σ, so the 2-D NEES is in its χ² 95 % band at most epochs (measured 86 %;
    # the rest below it: this receiver reports 2 m for an error of 1.5 m) and never above
    from scipy.stats import chi2

    e = _truth_err(rec, sol)[:, :2]
    C = np.asarray(sol.pos_cov_m2)[:, :2, :2]
    nees = np.einsum("ni,nij,nj->n", e, np.linalg.inv(C), e)
    assert np.mean((nees >= chi2.ppf(0.025, 2)) & (nees <= chi2.ppf(0.975, 2))) >= 0.8
    assert np.mean(nees > chi2.ppf(0.975, 2)) < 0.05
    assert res.init["gnss_slow_error_sigma_m"][0] > 1.0  # measured: most of the 2 m reported
    # the latency is found (0.15 s; sign: the fixes lag), the CAN speed's 1 % too
    assert abs(-res.init["gnss_time_offset_s"] - 0.15) < 0.05, res.init
    assert abs(res.states["odo_scale"][-1] - 0.99) < 0.005


@pytest.mark.parametrize(
    ("bias_dps", "heading_off_deg"), [(0.0, 180.0), (3.0, 90.0), (5.0, 180.0), (5.0, None)]
)
def test_startup_robustness_heading_and_gyro_bias(bias_dps, heading_off_deg):
    # a drive that starts moving; the smoothed path must not depend on how wrong the start
    # was: within 0.1 m RMS of the run told the true heading and gyro bias
    from dataclasses import replace as dc_replace

    from scipy.spatial.transform import Rotation

    rec = _consumer(2, 300, 1)
    truth = sim_truth(rec)
    bias = np.asarray(truth["gyro_bias_rps"], float)
    if bias_dps:
        d = np.radians(bias_dps) * np.array([0.3, -0.5, 1.0]) / np.linalg.norm([0.3, -0.5, 1.0])
        rec = replace(rec, imu=replace(rec.imu, gyro_b_rps=rec.imu.gyro_b_rps + d))
        bias = bias + d
    gt = rec.references["/ground_truth/odom"]
    yaw0 = float(Rotation.from_quat(gt.quat_nb_xyzw[0]).as_euler("ZYX", degrees=True)[0])

    def run(**kw):
        c = CONSUMER_CFG
        return fuse(rec, dc_replace(c, filter=dc_replace(c.filter, **kw)))

    perfect = run(
        initial_heading_deg=yaw0, initial_heading_sigma_deg=0.5, initial_gyro_bias_rps=tuple(bias)
    )
    if heading_off_deg is None:  # defaults: heading from the GNSS course, bias from the log
        res = run()
    else:  # told a heading off by 90° / 180° (and that it is unknown: σ 180°)
        res = run(initial_heading_deg=yaw0 + heading_off_deg, initial_heading_sigma_deg=180.0)
    a, b = perfect.solutions["smoothed"].pos_n_m, res.solutions["smoothed"].pos_n_m
    assert np.sqrt(np.mean(np.sum((a - b)[:, :2] ** 2, 1))) < 0.1
    np.testing.assert_allclose(res.states["gyro_bias_rps"][0], bias, atol=np.radians(0.05))


def test_overconfident_gnss_covariance_is_warned_with_the_fix():
    # fixes whose covariance says 0.7 m while they scatter by 2 m: NIS far above its band,
    # said with the key; at 0.2 m most fixes are refused: their σ is measured instead, said
    rec = simulate("drive", seed=3, duration_s=240, n_outages=0)
    g = rec.gnss
    res = fuse(replace(rec, gnss=replace(g, pos_cov_m2=np.asarray(g.pos_cov_m2) / 9)))
    assert res.consistency["gnss"]["verdict"] == "overconfident"
    w = [x for x in res.warnings if x.startswith("gnss: the filter is overconfident")]
    assert len(w) == 1 and "gnss_sigma_floor_m" in w[0]
    res = fuse(replace(rec, gnss=replace(g, pos_cov_m2=np.asarray(g.pos_cov_m2) * 0.01)))
    assert "less than they scatter about the solution" in res.warnings[0]
    assert res.counts["gnss"]["rejected"] < 0.05 * len(g)


def test_fused_odometry_carries_the_turn_rate_and_dead_reckoning_without_steering(tmp_path):
    # twist.angular of /navtool/fused/odom is the bias-corrected gyro in the vehicle frame;
    # a log with wheel speed but no steering still gets its dead reckoning (wheel + gyro)
    from rosbags.highlevel import AnyReader
    from scipy.spatial.transform import Rotation

    from navtool.io.writers.fused_out import write_fused

    rec = simulate("drive", seed=3, duration_s=240, n_outages=0)
    rec = replace(rec, wheel=replace(rec.wheel, steering_rad=None))
    res = fuse(rec)
    assert "dead_reckoning" in res.solutions
    out = write_fused(tmp_path / "f.mcap", rec, res, {}, None)
    t, wz = [], []
    with AnyReader([out]) as r:
        con = [c for c in r.connections if c.topic == "/navtool/fused/odom"]
        for c, ts, raw in r.messages(connections=con):
            m = r.deserialize(raw, c.msgtype)
            t.append(ts)
            wz.append(m.twist.twist.angular.z)
    gt = rec.references["/ground_truth/odom"]
    yaw = np.unwrap(Rotation.from_quat(gt.quat_nb_xyzw).as_euler("ZYX")[:, 0])
    true_rate = np.gradient(yaw, gt.t_ns * 1e-9)
    ref = np.interp(np.asarray(t), gt.t_ns, true_rate)
    assert np.max(np.abs(ref)) > 0.2  # the drive turns
    assert np.sqrt(np.mean((np.asarray(wz) - ref) ** 2)) < 0.01  # rad/s
    # dead reckoning from wheel speed and gyro: within 3 % of the distance (the INS alone: km)
    dr = res.solutions["dead_reckoning"]
    e = np.hypot(*_truth_err(rec, dr)[:, :2].T)
    assert e.max() < 0.03 * _dist(rec, dr.t_ns[0], dr.t_ns[-1])  # 2-D: hills cost ~1 %


def test_output_point_moves_every_solution_to_that_point(cli, tmp_path):
    from dataclasses import replace as dc_replace

    from scipy.spatial.transform import Rotation

    rec = simulate("drive", seed=3, duration_s=200, n_outages=0)
    base = fuse(rec)
    cfg = FuseConfig()
    ant = fuse(rec, dc_replace(cfg, vehicle=dc_replace(cfg.vehicle, output_point_m="antenna")))
    gt = rec.references["/ground_truth/odom"]
    sol = ant.solutions["fused"]
    q = Rotation.from_quat(gt.quat_nb_xyzw)
    true_ant = gt.pos_n_m + q.apply([1.0, 0.0, 1.5])  # the simulator's antenna
    e = sol.pos_n_m - np.stack([np.interp(sol.t_ns, gt.t_ns, true_ant[:, i]) for i in range(3)], 1)
    e0 = _truth_err(rec, base.solutions["fused"])
    assert (
        np.sqrt(np.mean(np.sum(e[:, :2] ** 2, 1)))
        < np.sqrt(np.mean(np.sum(e0[:, :2] ** 2, 1))) + 0.1
    )
    assert ant.init["output_point"] == "antenna" and len(ant.init["output_point_m"]) == 3
    # the same solution otherwise: 1.8 m apart at every epoch (the lever arm's length)
    d = np.linalg.norm(sol.pos_n_m - base.solutions["fused"].pos_n_m, axis=1)
    assert np.allclose(d, np.linalg.norm(ant.init["output_point_m"]), atol=1e-6)
    path = tmp_path / "d.mcap"
    write_recording(rec, path)
    r = cli("fuse", path, "-o", tmp_path / "f.mcap", "--output-point", "front")
    assert r.code == 2 and "--output-point" in r.err and "rear_axle" in r.err
    r = cli("fuse", path, "-o", tmp_path / "f.mcap", "--output-point", "1.5,0,1.2")
    assert r.code == 0, r.err
    # the report against the GNSS fixes moves the solution from that point to the antenna
    r = cli("report", tmp_path / "f.mcap", "-o", tmp_path / "rep", "--reference", "/gnss/fix")
    assert r.code == 0, r.err
    import json

    m = json.loads((tmp_path / "rep" / "metrics.json").read_text())
    assert cli("fuse", path, "-o", tmp_path / "g.mcap").code == 0
    r = cli("report", tmp_path / "g.mcap", "-o", tmp_path / "rep0", "--reference", "/gnss/fix")
    m0 = json.loads((tmp_path / "rep0" / "metrics.json").read_text())
    rms, rms0 = m["fused"]["horizontal"]["rms_m"], m0["fused"]["horizontal"]["rms_m"]
    assert abs(rms - rms0) < 0.05 * rms0, (rms, rms0)


def test_gnss_error_states_when_asked():
    # [noise] gnss_error_sigma_h_m = "auto": the slow part of the receiver's error becomes
    # Gauss–Markov states (the white part measured from consecutive fixes)
    from dataclasses import replace as dc_replace

    rec = _consumer(2, 300, 1)
    c = CONSUMER_CFG
    cfg = dc_replace(
        c, noise=dc_replace(c.noise, gnss_error_sigma_h_m="auto", gnss_error_sigma_v_m="auto")
    )
    res = fuse(rec, cfg)
    w = [x for x in res.warnings if x.startswith("GNSS: consecutive fixes scatter")]
    assert len(w) == 1
    gm = res.states["gnss_error_m"]
    sd = res.states["sigma_gnss_error_m"]
    assert np.all(sd[:, 0] < 2.5) and np.abs(gm[:, :2]).max() < 4 * sd[:, :2].max()
    white = fuse(rec, CONSUMER_CFG)
    assert "gnss_error_m" not in white.states  # off by default: the filter carries 27 states
    e_gm = np.hypot(*_truth_err(rec, res.solutions["smoothed"])[:, :2].T)
    e_w = np.hypot(*_truth_err(rec, white.solutions["smoothed"])[:, :2].T)
    assert np.sqrt(np.mean(e_gm**2)) < 1.5 * np.sqrt(np.mean(e_w**2))


def test_no_copy_input_writes_only_navtools_topics(cli, tmp_path):
    from rosbags.highlevel import AnyReader

    rec = simulate("drive", seed=3, duration_s=60, n_outages=0)
    path = write_recording(rec, tmp_path / "d.mcap")
    out = tmp_path / "f.mcap"
    assert cli("fuse", path, "-o", out, "--no-copy-input").code == 0
    with AnyReader([out]) as r:
        topics = {c.topic for c in r.connections}
    assert "/navtool/fused/odom" in topics and "/tf_static" in topics
    assert not {"/imu", "/gnss/fix", "/wheel"} & topics


def test_packed_covariances_round_trip():
    """P⁺ is stored as packed lower triangles (kernels.pack_tril); nav.packed gives back the
    blocks, variances and matrices the results need, equal to the dense ones."""
    from navtool.nav import kernels, packed

    rng = np.random.default_rng(3)
    dense = []
    rows = np.zeros((4, 30 * 31 // 2))
    for k in range(4):
        a = rng.normal(size=(30, 30))
        P = a @ a.T
        dense.append(P)
        kernels.pack_tril(P, 30, rows[k])
    dense = np.array(dense)
    out = np.empty((30, 30))
    kernels.unpack_tril(rows[2], out)
    assert np.array_equal(out, dense[2])
    assert np.array_equal(packed.full(rows), dense)
    assert np.array_equal(packed.block(rows, slice(6, 9)), dense[:, 6:9, 6:9])
    assert np.array_equal(packed.block(rows, [20, 3]), dense[:, [20, 3]][:, :, [20, 3]])
    assert np.array_equal(packed.diag(rows, slice(None)), np.diagonal(dense, axis1=1, axis2=2))
    assert np.array_equal(packed.diag(rows[1], 26), dense[1, 26, 26])
    # the leading 9 × 9 block of a larger matrix (the causal pass stores only that)
    nine = np.zeros(45)
    kernels.pack_tril(dense[0], 9, nine)
    assert np.array_equal(packed.full(nine), dense[0, :9, :9])


def test_interval_statistics_equal_numpys_bincounts():
    # the static detector's statistics (navtool.nav.kernels.interval_stats) against the numpy
    # bincount formulation they replaced: bit for bit, an empty interval and a start past 0
    from navtool.nav.kernels import interval_stats

    rng = np.random.default_rng(5)
    acc = rng.normal(0, 1, (3000, 3)) + [0, 0, 9.81]
    gyr = rng.normal(0, 0.01, (3000, 3))
    bounds = np.array([7, 7, 120, 1300, 1301, 2999], np.int64)
    m = len(bounds) - 1
    length = np.diff(bounds)
    idx = np.repeat(np.arange(m), length)
    cnt = np.maximum(length, 1)
    sel = np.arange(bounds[0], bounds[-1])
    gm = np.stack([np.bincount(idx, gyr[sel, i], m) for i in range(3)], 1) / cnt[:, None]
    am = np.stack([np.bincount(idx, acc[sel, i], m) for i in range(3)], 1) / cnt[:, None]
    an = np.linalg.norm(acc[sel], axis=1)
    a_std = np.sqrt(
        np.maximum(np.bincount(idx, an**2, m) / cnt - (np.bincount(idx, an, m) / cnt) ** 2, 0)
    )
    g_std = np.sqrt(np.bincount(idx, np.linalg.norm(gyr[sel] - gm[idx], axis=1) ** 2, m) / cnt)
    for got, want in zip(interval_stats(acc, gyr, bounds), (gm, am, a_std, g_std)):
        assert np.array_equal(got, want)


def test_smoother_blocks_and_threads_give_the_same_bits(monkeypatch):
    # the backward pass prepared on worker threads block by block (navtool.nav.smoother) is
    # the one sequential RTS loop: equal to the bit for any block size and number of workers
    from navtool.nav import smoother

    calls = []
    orig = smoother.rts

    def keep(x_post, P_post, prop, Qadd, gm_tau, with_cov, workers=None):
        calls.append((x_post.copy(), P_post.copy(), prop, Qadd, gm_tau, with_cov))
        return orig(x_post, P_post, prop, Qadd, gm_tau, with_cov, workers)

    monkeypatch.setattr(smoother, "rts", keep)
    fuse(simulate("drive", seed=3, duration_s=60, n_outages=0))
    assert {c[5] for c in calls} == {False, True}  # pass 1 states only, later passes with P
    for x_post, P_post, prop, Qadd, gm_tau, with_cov in calls:
        m = len(prop[0])
        monkeypatch.setattr(smoother, "BLOCK", m + 1)  # one block on this thread: the plain loop
        xs0, Ps0 = orig(x_post.copy(), P_post.copy(), prop, Qadd, gm_tau, with_cov, workers=0)
        for block, workers in ((7, 2), (50, 1), (64, 0)):
            monkeypatch.setattr(smoother, "BLOCK", block)
            x, P = x_post.copy(), P_post.copy()
            xs, Ps = orig(x, P, prop, Qadd, gm_tau, with_cov, workers=workers)
            assert xs is x and (Ps is None or Ps is P)  # in place
            assert np.array_equal(xs, xs0)
            assert (Ps is None) == (Ps0 is None) == (not with_cov)
            if with_cov:
                assert np.array_equal(Ps, Ps0)
        # the smoother moved the states, and never leaves a covariance above the filter's
        assert not np.array_equal(xs0[:-1], x_post[:-1])
        assert np.array_equal(xs0[-1], x_post[-1])
        if with_cov:
            from navtool.nav import packed

            assert np.all(packed.diag(Ps0, slice(None)) <= packed.diag(P_post, slice(None)) + 1e-12)


def test_filter_blown_up_by_its_input_is_one_clear_error():
    """Three seconds of an accelerometer reading 9e5 m/s² (under the readers' garbage limit,
    no glitch: sustained) overflow the INS: a NavtoolError saying what to do, not numpy's
    LinAlgError from inside the compiled filter."""
    from navtool.errors import NavtoolError

    rec = simulate("drive", seed=6, duration_s=60, n_outages=0)
    a = rec.imu.accel_b_mps2.copy()
    a[2000:2300, 0] = 9e5
    bad = replace(rec, imu=replace(rec.imu, accel_b_mps2=a))
    with pytest.raises(NavtoolError, match="non-finite.*navtool info"):
        fuse(bad)


def test_gnss_track_too_short_for_the_clock_search_gives_no_offset():
    """Fixes whose stamps leave no decimation phase of 4 fixes (a damaged or very short
    track: here 3 fixes 0.1 ms apart) give an empty track and no clock offset, not an error."""
    from navtool.nav.timesync import _track

    tr, step = _track(np.array([0.0, 1e-4, 2e-4]), np.zeros((3, 3)), 2.0)
    assert all(len(v) == 0 for v in tr.values()) and tr["moving"].dtype == bool


def test_a_wandering_gyro_bias_raises_its_random_walk_and_says_so():
    """A gyro whose bias wanders 30× the default model's random walk (a consumer part warming
    up, as the RTK car's roof IMU): the bias's own wander about the roll/pitch axes, in units
    of the model's σ, asks for a larger random walk; fused with it and warned. A calibrated
    gyro (the default drive) is left as configured."""
    from dataclasses import replace as dc_replace

    from navtool.nav.noise_adapt import BIAS_WANDER_START
    from navtool.sim.profiles import PROFILES

    prof = dc_replace(PROFILES["calibrated"], gyro_bias_rw_rps_rts=3e-4)
    rec = simulate("drive", seed=4, duration_s=400, profile=prof, n_outages=0)
    res = fuse(rec)
    w = [x for x in res.warnings if x.startswith("the gyro bias wanders more than")]
    assert len(w) == 1, res.warnings
    q = float(w[0].split("fused with ")[1].split(";")[0])
    assert 5e-5 < q < 1e-3  # the simulated 3e-4, from a model 30× below it
    ref = rec.references["/ground_truth/odom"]
    est = res.states["gyro_bias_rps"]
    # the estimate follows the wandering bias (its truth is not in the recording: the
    # solution's attitude is the check) — heading within 2° of the truth all the way
    yaw = Rotation.from_quat(res.solutions["fused"].quat_nb_xyzw).as_euler("ZYX")[:, 0]
    yaw_t = np.interp(res.solutions["fused"].t_ns, ref.t_ns, np.unwrap(
        Rotation.from_quat(ref.quat_nb_xyzw).as_euler("ZYX")[:, 0]))  # fmt: skip
    assert np.degrees(np.max(np.abs(np.angle(np.exp(1j * (yaw - yaw_t)))))) < 2.0
    assert est.shape[1] == 3 and BIAS_WANDER_START > 1
    calm = fuse(simulate("drive", seed=4, duration_s=400, n_outages=0))
    assert not any(x.startswith("the gyro bias wanders") for x in calm.warnings)


def test_a_flat_lag_correlation_is_no_gnss_time_offset():
    """A 60 s consumer minute with one start, one stop and a 20 s outage fits any GNSS lag
    about as well (r 0.72-0.81 over ±10 s): its 'peak' at 4.9 s was applied and the fusion
    diverged (36 % drift, a 34° tilt). A peak that does not stand out of the curve is no
    estimate: the time offset is left to the filter's state (truth: the fixes 0.15 s late)."""
    from dataclasses import replace as dc_replace

    from navtool.nav.timesync import estimate_gnss_offset
    from navtool.sim.profiles import CONSUMER

    prof = dc_replace(CONSUMER, gyro_bias_rps=np.radians(4.0))
    rec = simulate("drive", seed=5, duration_s=60.0, profile=prof, outages=[(20.0, 20.0)],
                   gnss_vel_sigma_mps=0.1)  # fmt: skip
    est = estimate_gnss_offset(rec)
    assert est is None or abs(est.offset_s) < 1.0, est
    res = fuse(rec, CONSUMER_CFG)
    assert abs(res.states["gnss_time_offset_s"][-1]) < 0.3
    gt = rec.references["/ground_truth/odom"]
    sol = res.solutions["fused"]
    ref = np.stack([np.interp(sol.t_ns, gt.t_ns, gt.pos_n_m[:, i]) for i in range(2)], 1)
    assert np.max(np.hypot(*(sol.pos_n_m[:, :2] - ref).T)) < 3.0  # measured 1.4 m (was 70 m)
    # a minute that moves for 25 s (then stands): a lag of -8.2 s fitted its few speed
    # changes (the fusion 80 m off); the lag is sought within a tenth of the time in motion
    rec = simulate("drive", seed=16, duration_s=60.0, profile=prof, outages=[(20.0, 20.0)])
    est = estimate_gnss_offset(rec)
    assert est is None or abs(est.offset_s) < 2.5, est


@pytest.mark.parametrize("seed", [6, 8, 10])
def test_gnss_clock_from_the_wheels_when_the_accelerometer_disagrees(seed):
    """Consumer minutes with fixes 0.15 s late: the accelerometer's lag came out -0.67,
    +0.33 and -0.67 s (braking pitch and road grade in the specific force), the wheel
    speed's -0.15, -0.08 and -0.27 s. Where the two disagree by more than a wheel clock can
    be off (0.2 s) the speeds tell; a shift under 0.25 s is left to the filter's state."""
    from dataclasses import replace as dc_replace

    from navtool.nav.timesync import estimate_gnss_offset
    from navtool.sim.profiles import CONSUMER

    prof = dc_replace(CONSUMER, gyro_bias_rps=np.radians(4.0))
    rec = simulate("drive", seed=seed, duration_s=60.0, profile=prof, outages=[(20.0, 20.0)])
    est = estimate_gnss_offset(rec, antenna_ahead_m=1.0)
    assert est is not None and "wheel speed" in est.signal, est
    assert abs(est.offset_s + 0.15) < 0.15, est


def test_no_wheels_a_steady_cruise_in_an_outage_is_not_a_standstill():
    """A phone in a car without CAN speed: in a GNSS outage a steady straight cruise looks to
    the IMU like a standstill (Galilean), and the no-motion update stopped the solution in
    every outage (drift 57-94 %, 550 m off). A vehicle that entered the gap at speed is at
    rest only once the accelerometer shows it braked."""
    from navtool.model import replace as mreplace

    rec = simulate("drive", seed=2, duration_s=300, profile="consumer", n_outages=2,
                   outage_s=(20.0, 40.0))  # fmt: skip
    rec = mreplace(rec, wheel=None)
    res = fuse(rec)
    gt = rec.references["/ground_truth/odom"]
    sol = res.solutions["fused"]
    ref = np.stack([np.interp(sol.t_ns, gt.t_ns, gt.pos_n_m[:, i]) for i in range(2)], 1)
    assert np.max(np.hypot(*(sol.pos_n_m[:, :2] - ref).T)) < 6.0  # measured 2.5 m
    assert res.checks["fused"]["verdict"] == "pass"


def test_causal_covariance_carries_the_receivers_slow_error():
    """`--no-smooth` on a consumer minute (5 Hz fixes reporting 2 m, whose error is mostly a
    1.5 m Gauss–Markov wander): the filter averaged the fixes as white and claimed 0.6–0.9 m
    after the outage where the truth is 1.8–2.7 m off (2-D NEES median 16–32). The slow error
    measured from the fixes is now in the causal output's σ too, as in the smoothed one."""
    from navtool.sim.profiles import CONSUMER

    prof = replace(CONSUMER, gyro_bias_rps=np.radians(4.0))
    for seed in (2, 3):
        rec = simulate("drive", seed=seed, duration_s=60.0, profile=prof, outages=[(20.0, 20.0)])
        res = fuse(rec, FuseConfig().with_vehicle(steering_ratio=15.0), smooth=False)
        sol = res.solutions["fused"]
        t = (sol.t_ns - res.t0_ns) * 1e-9
        e = _truth_err(rec, sol)[:, :2]
        C = np.asarray(sol.pos_cov_m2)[:, :2, :2]
        nees = np.einsum("ni,nij,nj->n", e, np.linalg.inv(C), e)
        after = (t >= 45.0) & (t < 60.0)
        assert 0.2 < np.median(nees[after]) < 5.0, (seed, np.median(nees[after]))
        assert res.init["gnss_slow_error_sigma_m"] is not None


def test_standstill_without_wheels_behind_a_noisy_white_receiver():
    # no wheel speed; a 1 Hz receiver with white 2 m noise: at rest its consecutive fixes are
    # 2.8 m apart, which the 1 s GNSS veto read as motion — the 15 s standstill at the start
    # was lost (measured: "the log starts moving", 0 ZUPTs, 24 fixes refused, causal RMS
    # 18 m); over a baseline that grows with σ the stop is a stop again
    from navtool.nav.inputs import prepare
    from navtool.nav.preint import preintegrate
    from navtool.nav.standstill import static_intervals

    rec = simulate("drive", seed=2, duration_s=120.0, outages=[])
    rec = replace(rec, wheel=None)
    cfg = FuseConfig()
    inp = prepare(rec, cfg)
    z = np.zeros(3)
    static = static_intervals(
        inp, preintegrate(inp.t_imu, inp.accel, inp.gyro, inp.bounds, z, z), cfg
    )
    t = inp.t_ep[1:]
    gt = rec.references["/ground_truth/odom"]
    speed = np.hypot(*np.asarray(gt.vel_n_mps)[:, :2].T)
    v = np.interp(inp.t0_ns + t * 1e9, gt.t_ns, speed)
    assert static[(t > 1.0) & (t < 14.0)].mean() > 0.9  # the start's standstill
    assert not static[v > 0.5].any()  # never while moving
    res = fuse(rec, cfg, smooth=False)
    assert res.counts["zupt"]["used"] > 100
    assert not any("starts moving" in w for w in res.warnings)


def test_vehicle_covariances_carry_the_mounting_and_the_lever_arm():
    """The output is the vehicle's pose (rear axle, R_nv = R_nb R_vbᵀ), not the IMU's: its
    covariance adds the mounting's and the lever arm's errors. Checked against sampling the
    error state through the exact (nonlinear) pose: within 3 % of the sampled σ (200 000
    draws: their own scatter ~0.3 %)."""
    from scipy.spatial.transform import Rotation as Rot

    from navtool.nav.kernels import pack_tril
    from navtool.nav.solutions import _vehicle_covariances

    rng = np.random.default_rng(3)
    nx = 26
    A = rng.normal(size=(nx, nx)) * 0.004
    A[19] = 0.9 * A[8] + 0.002 * rng.normal(size=nx)  # heading and mounting yaw correlated
    A[8] *= 1.6
    P = A @ A.T + np.eye(nx) * 1e-6
    Pk = np.zeros((1, nx * (nx + 1) // 2))
    pack_tril(P, nx, Pk[0])
    R = Rot.from_euler("ZYX", [40, 3, -2], degrees=True).as_matrix()[None]
    Rvb = Rot.from_euler("ZYX", [3, -4, 2], degrees=True).as_matrix()[None]
    l_imu = np.array([[1.2, 0.1, 0.5]])
    u = -l_imu
    R_nv = R @ np.swapaxes(Rvb, 1, 2)
    lb = np.einsum("nji,nj->ni", Rvb, u)
    C_p, C_a = _vehicle_covariances(Pk, R, R_nv, lb, u)
    idx = np.r_[0:3, 6:9, 17:20, 20:23]
    d = rng.multivariate_normal(np.zeros(12), P[np.ix_(idx, idx)], 200_000)
    Rs = Rot.from_rotvec(d[:, 3:6]).as_matrix() @ R[0]
    Rvbs = Rot.from_rotvec(d[:, 6:9]).as_matrix() @ Rvb[0]
    ls = l_imu[0] + d[:, 9:12]
    pv = d[:, 0:3] + np.einsum("nij,njk,nk->ni", Rs, np.swapaxes(Rvbs, 1, 2), -ls)
    att = Rot.from_matrix(Rs @ np.swapaxes(Rvbs, 1, 2) @ R_nv[0].T).as_rotvec()
    for got, sample in ((C_p[0], np.cov(pv.T)), (C_a[0], np.cov(att.T))):
        np.testing.assert_allclose(np.sqrt(np.diag(got)), np.sqrt(np.diag(sample)), rtol=0.03)
    # the IMU's attitude block alone (what was reported) is off by more than that in yaw
    assert abs(np.sqrt(P[8, 8]) / np.sqrt(C_a[0, 2, 2]) - 1) > 0.1
    # the causal pass stores the same, computed in the kernel from the full P at its state
    from navtool.nav import kernels, packed

    x = np.zeros(kernels.NS if hasattr(kernels, "NS") else 60)
    x[6:15], x[23:32], x[32:35] = R[0].ravel(), Rvb[0].ravel(), l_imu[0]
    out = np.zeros(45)
    kernels.vehicle_pack(P, x, out, np.zeros((9, 15)), np.zeros((9, 15)))
    np.testing.assert_allclose(packed.block(out[None], slice(0, 3))[0], C_p[0], atol=1e-12)
    np.testing.assert_allclose(packed.block(out[None], slice(6, 9))[0], C_a[0], atol=1e-12)
    np.testing.assert_allclose(packed.block(out[None], slice(3, 6))[0], P[3:6, 3:6], atol=1e-15)


def test_an_imu_with_a_magnetometer_alone_is_said_to_be_inspection_only():
    """x-io's sensor data (IMU + magnetometer, no GNSS, no wheels): said to drift, and not
    said to be "aided by GNSS" (it was, beside the IMU-only line)."""
    from conftest import XIO

    res = fuse(read_recording(XIO))
    text = " ".join(res.warnings)
    assert "neither GNSS nor wheel speed" in text and "magnetometer holds its heading" in text
    assert "aided by GNSS" not in text


def test_a_negated_wheel_speed_is_flipped_and_said():
    """A wheel speed whose sign the mapping lost (negative all drive long while the fixes
    move at its size): flipped, said, every wheel speed used — not the steering's sign
    flipped instead and 1423 of 1659 wheel speeds refused."""
    rec = simulate("drive", seed=3, duration_s=200, n_outages=1)
    gt = rec.references["/ground_truth/odom"]
    bad = replace(rec, wheel=replace(rec.wheel, speed_mps=-rec.wheel.speed_mps))
    res = fuse(bad)
    assert any("the wheel speed is negative on 100 %" in w for w in res.warnings)
    assert not any("steering angle turns the vehicle the wrong way" in w for w in res.warnings)
    c = res.counts["wheel"]
    assert c["rejected"] == 0 and c["used"] > 1500
    sol = res.solutions["fused"]
    ref = np.stack([np.interp(sol.t_ns, gt.t_ns, gt.pos_n_m[:, i]) for i in range(2)], 1)
    assert np.sqrt(np.mean(np.sum((sol.pos_n_m[:, :2] - ref) ** 2, axis=1))) < 1.0
    assert res.checks["filter"]["verdict"] == "pass"
    # the dead reckoning, which resamples the wheel stream itself, drives forward too (it
    # drove the flipped speed backwards, thousands of metres off, its check failing)
    e_dr = np.hypot(*_truth_err(rec, res.solutions["dead_reckoning"])[:, :2].T)
    e_dr0 = np.hypot(*_truth_err(rec, fuse(rec).solutions["dead_reckoning"])[:, :2].T)
    assert e_dr.max() < 1.1 * e_dr0.max() + 1.0
    assert res.checks["dead_reckoning"]["verdict"] == "pass"


def test_a_receivers_zeros_before_its_first_fix_are_no_fix(tmp_path):
    """Fixes at 0° N 0° E with a fix status (a driver's zeros before the receiver's first
    fix): the ENU frame about them put the drive 5000 km away ("its state became
    non-finite"; with the origin elsewhere: "the gyro's unit is rad/s, read as the other").
    No fix, said, read from a ROS 1 bag and given through the API alike; one in mid-drive
    too."""
    from navtool.geodesy import enu_to_geodetic, geodetic_to_enu
    from navtool.io.writers.bag1 import write_ros1_bag

    rec = simulate("drive", seed=2, duration_s=150, n_outages=0)
    g = rec.gnss
    lat, lon, alt = g.lat_deg.copy(), g.lon_deg.copy(), g.alt_m.copy()
    lat[:20] = lon[:20] = alt[:20] = 0.0
    lat[100] = lon[100] = 0.0
    bad = replace(rec, gnss=replace(g, lat_deg=lat, lon_deg=lon, alt_m=alt))
    back = read_recording(write_ros1_bag(bad, tmp_path / "zeros.bag"))
    assert any("21 fixes at 0° N 0° E" in n for n in back.provenance["notes"])
    assert int((~back.gnss.has_fix).sum()) == 21
    assert abs(back.origin.lat_deg - rec.origin.lat_deg) < 0.01  # the first real fix's
    gt = rec.references["/ground_truth/odom"]
    for r in (back, replace(bad, origin=None)):
        res = fuse(r)
        if r is not back:
            assert any("21 fixes at 0° N 0° E" in w for w in res.warnings)
        sol = res.solutions["fused"]
        # the truth about the solution's own origin
        la, lo, h = enu_to_geodetic(gt.pos_n_m, rec.origin)
        ref = geodetic_to_enu(la, lo, h, res.origin)
        ref = np.stack([np.interp(sol.t_ns, gt.t_ns, ref[:, i]) for i in range(2)], 1)
        assert np.sqrt(np.mean(np.sum((sol.pos_n_m[:, :2] - ref) ** 2, axis=1))) < 1.5


def _skewed(rec, ppm):
    """``rec`` with its IMU, wheel and magnetometer stamped by a clock ``ppm`` fast (a
    logger's crystal) while the fixes keep the true time."""
    t0 = int(rec.imu.t_ns[0])

    def skew(s):
        t = np.asarray(s.t_ns, np.int64)
        return replace(s, t_ns=(t0 + np.round((t - t0) * (1 + ppm * 1e-6))).astype(np.int64))

    return replace(rec, imu=skew(rec.imu), wheel=skew(rec.wheel), mag=skew(rec.mag))


def test_a_gnss_clock_at_another_rate_is_found_and_restamped():
    """A logger clock 1000 ppm fast against the fixes' GPS time (0.6 s over 10 min): the
    fusion took the mean offset, 1.65 m RMS with every check passing and nothing said. The
    rate is found (a pass whose time offset may walk, regressed on time), the fixes are
    re-stamped and the log fused again, said; `--time-base gnss` then stamps the path on
    the fixes' clock with the rate too. Without the skew nothing is said."""
    rec = simulate("drive", seed=4, duration_s=600, n_outages=1)
    gt = rec.references["/ground_truth/odom"]
    t0 = int(rec.imu.t_ns[0])
    assert not any("clock runs" in w for w in fuse(rec).warnings)
    bad = _skewed(rec, 1000.0)

    def rms(res, clock_ppm):
        sol = res.solutions["fused"]
        t_ref = t0 + (gt.t_ns - t0) * (1 + clock_ppm * 1e-6)  # the truth on that clock
        ref = np.stack([np.interp(sol.t_ns, t_ref, gt.pos_n_m[:, i]) for i in range(2)], 1)
        return float(np.sqrt(np.mean(np.sum((sol.pos_n_m[:, :2] - ref) ** 2, axis=1))))

    cfg = FuseConfig()
    off = fuse(bad, replace(cfg, filter=replace(cfg.filter, gnss_clock_ppm=0)))
    res = fuse(bad)
    said = [w for w in res.warnings if "the IMU's clock runs" in w]
    assert said
    import re

    ppm = float(re.search(r"runs ([+-][\d.]+) ppm", said[0]).group(1))
    assert 750 < ppm < 1150
    assert rms(res, 1000.0) < 0.6 and rms(res, 1000.0) < 0.4 * rms(off, 1000.0)
    on_gnss = fuse(bad, replace(cfg, filter=replace(cfg.filter, time_base="gnss")))
    assert "ppm" in on_gnss.init["time_base"]
    assert rms(on_gnss, 0.0) < 0.6  # the path on the fixes' (true) clock


def test_the_causal_clock_shift_keeps_the_rate_where_it_falls_back_to_one_offset():
    """A causal path stamped on the receiver's clock epoch by epoch falls back to the one
    offset where its estimate runs faster than time: that offset had left the clock's rate
    out (a 15 min drive 1000 ppm fast: 7.3 m RMS on the fixes' clock, 0.85 m now)."""
    from navtool.nav.pipeline import _clock_shift

    t0 = 1_700_000_000_000_000_000
    t = t0 + np.arange(0, 600_000_000_000, 100_000_000, dtype=np.int64)
    ppm = 1000.0
    tau = ppm * 1e-6 * (t - t0) * 1e-9 + 0.1
    tau[3000:] += 0.5  # the estimate jumps: the shifted stamps would go back
    shift = _clock_shift(t, tau, 100_000_000, smooth=False, rate=(ppm, t0))
    want = t - 100_000_000 - np.round((t - t0) * ppm * 1e-6).astype(np.int64)
    np.testing.assert_array_equal(shift(t), want)


def test_a_wheel_speed_dropout_to_zero_at_speed_is_left_out():
    """Five seconds of 0 m/s at 19 m/s (a CAN timeout filled with zeros): the IMU is quiet at
    a steady cruise, so they were a standstill — zero-velocity updates through them, 665 m
    RMS. Entered and left by steps no vehicle makes: left out, said; as without them."""
    rec = simulate("drive", seed=5, duration_s=300, n_outages=1, outage_s=(40, 40))
    w = rec.wheel
    t = (w.t_ns - w.t_ns[0]) * 1e-9
    sp = w.speed_mps.copy()
    gap = (t >= 150) & (t < 155)
    assert sp[gap].min() > 15.0
    sp[gap] = 0.0
    res = fuse(replace(rec, wheel=replace(w, speed_mps=sp)))
    said = [x for x in res.warnings if "steps no vehicle makes" in x]
    assert said and f"{int(gap.sum())} wheel-speed samples in 1 run" in said[0]
    e = np.hypot(*_truth_err(rec, res.solutions["fused"])[:, :2].T)
    assert np.sqrt(np.mean(e**2)) < 1.0 and res.checks["fused"]["verdict"] == "pass"


def test_a_stale_wheel_speed_while_the_fixes_slow_down_is_left_out():
    """A wheel speed frozen at 8.08 m/s for 20 s (a gateway re-sending its last frame) while
    the car brakes to rest: named from the fixes' speed, left out; a cruise's repeated
    speed (the CANedge drive's integer km/h) is not, as the fixes agree with it."""
    rec = simulate("drive", seed=5, duration_s=300, n_outages=1, outage_s=(40, 40))
    w = rec.wheel
    t = (w.t_ns - w.t_ns[0]) * 1e-9
    sp = w.speed_mps.copy()
    stale = (t >= 200) & (t < 220)
    sp[stale] = sp[np.argmax(stale)]
    assert w.speed_mps[stale].min() < 0.5  # the car stopped meanwhile
    res = fuse(replace(rec, wheel=replace(w, speed_mps=sp)))
    assert any("repeats 8.08 m/s exactly for 19.9 s" in x for x in res.warnings)
    e = np.hypot(*_truth_err(rec, res.solutions["fused"])[:, :2].T)
    assert np.sqrt(np.mean(e**2)) < 1.0


def test_a_wheel_speed_lost_for_good_is_left_out_and_not_taken_for_a_unit():
    """The wheel signal drops to 0 at 100 s and stays (the sensor lost, a default decoded)
    while the car drives on: 404 m RMS, "the wheel distance disagrees with the GNSS track
    ×0.39: wrong units". The zeros go (no way back from such a step), the wheel-distance
    check takes only chords the stream covers, the dead reckoning ends with it."""
    rec = simulate("drive", seed=5, duration_s=300, n_outages=1, outage_s=(40, 40))
    w = rec.wheel
    t = (w.t_ns - w.t_ns[0]) * 1e-9
    sp = np.where(t >= 100.0, 0.0, w.speed_mps)
    res = fuse(replace(rec, wheel=replace(w, speed_mps=sp)))
    assert any("steps no vehicle makes" in x for x in res.warnings)
    assert not any("wrong wheel speed units" in x for x in res.warnings)
    e = np.hypot(*_truth_err(rec, res.solutions["fused"])[:, :2].T)
    assert np.sqrt(np.mean(e**2)) < 1.0
    dr = res.solutions["dead_reckoning"]
    assert (dr.t_ns[-1] - w.t_ns[0]) * 1e-9 < 102.5  # (its speed bridged ≤ 2 s)


def test_a_dead_imu_axis_is_named():
    """An accelerometer axis reading exactly 0 throughout (a dead axis, a field the mapping
    does not fill) was "a linear acceleration with gravity removed" (z) or fused 118 m off
    (x); a dead gyro axis fused 38 m off (z) or 2.7 m (x) with nothing said of it."""
    rec = simulate("drive", seed=5, duration_s=120, n_outages=0)
    a = np.asarray(rec.imu.accel_b_mps2).copy()
    a[:, 2] = 0.0
    with pytest.raises(DataError, match="accelerometer axis z reads exactly 0 in every sample"):
        fuse(replace(rec, imu=replace(rec.imu, accel_b_mps2=a)))
    g = np.asarray(rec.imu.gyro_b_rps).copy()
    g[:, 0] = 0.0
    res = fuse(replace(rec, imu=replace(rec.imu, gyro_b_rps=g)))
    assert any("gyro axis x reads exactly 0 in every sample" in w for w in res.warnings)


def test_zeros_at_null_island_only_among_fixes_elsewhere():
    """0° N 0° E is a receiver's zeros among fixes elsewhere, not in a simulator's world
    about it (Gazebo's default spherical coordinates: fixes within metres of 0, 0)."""
    from navtool.model import null_island

    lat = np.array([0.0, 0.0, 45.07, 45.0701])
    lon = np.array([0.0, 0.0, 7.68, 7.6801])
    assert null_island(lat, lon).tolist() == [True, True, False, False]
    world = np.array([0.0, 1e-6, 2e-6, 5e-5])  # a robot driving off from the spawn point
    assert not null_island(world, world).any()


def test_the_report_puts_the_fixes_on_the_imu_clock_with_the_rate(tmp_path):
    """A drive whose IMU clock runs 1000 ppm fast, fused (re-stamped) and reported against its
    own fixes: the report shifted them by the one offset only, 5.5 m RMS for the 3.2 m the
    same drive reports without the skew; with the rate 3.2 m."""
    import navtool

    rec = replace(simulate("drive", seed=4, duration_s=600, n_outages=1), references={})
    base = tmp_path / "base.mcap"
    navtool.fuse(rec).write(base)
    skew = tmp_path / "skew.mcap"
    res = navtool.fuse(_skewed(rec, 1000.0))
    assert res.init["gnss_clock_ppm"] > 700
    res.write(skew)
    m0, m1 = navtool.report(base).metrics, navtool.report(skew).metrics
    assert "ppm" in m1["reference"]
    r0, r1 = m0["fused"]["horizontal"]["rms_m"], m1["fused"]["horizontal"]["rms_m"]
    assert r1 < 1.1 * r0
