"""Self-checks of the fused solutions (navtool.nav.selfcheck): each check passes on a right
solution of a real log and fails on a deliberately broken one; a static sensor with a
wandering receiver is fused as a standstill."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest
from conftest import XSENS
from scipy.spatial.transform import Rotation

from navtool.io import read_recording
from navtool.io.mapping import Mapping
from navtool.nav import fuse
from navtool.nav.selfcheck import check_solution, evidence

XSENS_MAPPING = """
[topics]
wheel = "none"
mag = "/magnetic_vector"
[fields.mag]
field = "vector"
[units]
mag = "gauss"
"""


@pytest.fixture(scope="module")
def sample():
    """The shipped sample drive (simulated car, wheels + GNSS), fused; and its evidence."""
    from pathlib import Path

    from navtool.nav.config import FuseConfig
    from navtool.nav.inputs import prepare
    from navtool.nav.preint import preintegrate
    from navtool.nav.standstill import static_intervals

    rec = read_recording(Path(__file__).parent.parent / "sample_logs" / "drive.mcap")
    res = fuse(rec)
    cfg = FuseConfig()
    inp = prepare(rec, cfg, None)
    z = np.zeros(3)
    pre = preintegrate(inp.t_imu, inp.accel, inp.gyro, inp.bounds, z, z)
    ev = evidence(inp, static_intervals(inp, pre, cfg), rec.wheel)
    return rec, res, ev


def _failed(r: dict) -> set[str]:
    return {c["check"] for c in r["checks"] if not c["passed"]}


def test_every_solution_carries_a_verdict_and_the_right_ones_pass(sample):
    rec, res, ev = sample
    assert set(res.checks) == set(res.solutions)
    for name in ("fused", "smoothed", "filter", "dead_reckoning"):
        assert res.checks[name]["verdict"] == "pass", (name, res.checks[name])
        assert len(res.checks[name]["checks"]) >= 6
    # the unaided INS drifts (2.5× the distance after 25 min): flagged, not passed
    assert res.checks["ins"]["verdict"] == "fail"
    assert "path_vs_gnss_track" in _failed(res.checks["ins"])
    assert not any("self-check of the ins" in w for w in res.warnings)


def test_each_check_fails_on_a_broken_solution(sample):
    rec, res, ev = sample
    good = res.solutions["smoothed"]
    mount = res.states["mounting_rpy_rad"][-1]
    t = (good.t_ns - res.t0_ns) * 1e-9
    R = Rotation.from_quat(good.quat_nb_xyzw)
    p, v = np.asarray(good.pos_n_m), np.asarray(good.vel_n_mps)
    base = _failed(check_solution(ev, good, res.t0_ns, mount))
    assert base == set()

    def broken(**kw):
        return _failed(check_solution(ev, replace(good, **kw), res.t0_ns, mount))

    # a heading turning 1°/s more than the gyro (a diverged heading)
    spin = Rotation.from_euler("z", np.radians(1.0) * t[:, None]) * R
    assert "heading_rate_offset" in broken(quat_nb_xyzw=spin.as_quat())
    # a heading that turns 1.5× as far as the gyro in every turn (a wrong aiding heading)
    yaw = np.unwrap(R.as_euler("xyz")[:, 2])
    scaled = Rotation.from_euler("z", 0.5 * (yaw - yaw[0])[:, None]) * R
    assert {"heading_change_vs_gyro", "heading_window_vs_gyro"} & broken(
        quat_nb_xyzw=scaled.as_quat()
    )
    # a 40° heading step half-way: only the window check and the total see it
    step = Rotation.from_euler("z", np.radians(40.0) * (t > t[len(t) // 2])[:, None]) * R
    assert "heading_window_vs_gyro" in broken(quat_nb_xyzw=step.as_quat())
    # roll 10° off: at rest against gravity
    tilted = Rotation.from_euler("x", np.radians(10.0) * np.ones((len(t), 1))) * R
    assert "tilt_at_rest_vs_gravity" in broken(quat_nb_xyzw=tilted.as_quat())
    tilted = Rotation.from_euler("x", np.radians(40.0) * np.ones((len(t), 1))) * R
    assert "ground_vehicle_tilt" in broken(quat_nb_xyzw=tilted.as_quat())
    # everything 1.3× as far and fast (a wheel unit or scale taken up)
    far = broken(pos_n_m=p * 1.3, vel_n_mps=v * 1.3)
    assert {"speed_vs_wheel", "path_vs_wheel_distance", "path_vs_gnss_track"} <= far
    # a climbing height (the vertical channel diverging): 30 m over the drive
    z = p.copy()
    z[:, 2] += 30.0 * t / t[-1] * np.sin(t / 30.0)
    vz = v.copy()
    vz[:, 2] = np.gradient(z[:, 2], t)
    assert "height_vs_gnss" in broken(pos_n_m=z)
    steep = v.copy()
    steep[:, 2] = 0.5 * np.linalg.norm(v[:, :2], axis=1)
    assert "climb_vs_speed" in broken(vel_n_mps=steep)
    # a causal filter 20 m off the smoothed solution with a σ of decimetres
    off = p + np.array([20.0, 0.0, 0.0])
    filt = replace(
        res.solutions["filter"],
        pos_n_m=np.interp(res.solutions["filter"].t_ns, good.t_ns, off[:, 0])[:, None] * [1, 0, 0]
        + np.asarray(res.solutions["filter"].pos_n_m) * [0, 1, 1],
    )
    r = check_solution(ev, filt, res.t0_ns, mount, reference=good)
    assert "filter_vs_smoothed" in _failed(r)
    # a filter 0.8 s behind (a latency it has not estimated): failed, and the lag named
    late = replace(
        res.solutions["filter"], t_ns=np.asarray(res.solutions["filter"].t_ns) + 800_000_000
    )
    r = check_solution(ev, late, res.t0_ns, mount, reference=good)
    c = next(c for c in r["checks"] if c["check"] == "filter_vs_smoothed")
    assert not c["passed"] and "0.8 s behind" in c["cause"]
    assert "filter_vs_smoothed" not in _failed(
        check_solution(ev, res.solutions["filter"], res.t0_ns, mount, reference=good)
    )


def test_report_carries_the_verdicts(sample, cli, tmp_path):
    out = tmp_path / "f.mcap"
    from pathlib import Path

    drive = Path(__file__).parent.parent / "sample_logs" / "drive.mcap"
    assert cli("fuse", drive, "-o", out).code == 0
    r = cli("report", out, "-o", tmp_path / "rep")
    assert r.code == 0
    m = json.loads((tmp_path / "rep" / "metrics.json").read_text())
    assert m["self_checks"]["fused"]["verdict"] == "pass"
    assert m["self_checks"]["ins"]["verdict"] == "fail"
    md = (tmp_path / "rep" / "summary.md").read_text()
    assert "| fused | ✅ pass |" in md and "| ins | ❌ fail |" in md
    ju = (tmp_path / "rep" / "junit.xml").read_text()
    assert 'name="fused: pass"' in ju and 'name="ins: fail"' in ju
    assert "Self-checks against the inputs" in (tmp_path / "rep" / "report.html").read_text()


def test_static_xsens_is_a_level_standstill(tmp_path):
    """A static Xsens MTi-G whose receiver wanders 19 m in 18 s (PlotJuggler's sample bag):
    was fused as a drive (roll/pitch 24°/21°, up to 32° off the accelerometer's level, "the
    log starts moving"). Measured: 1.4°/0.8° at most, path extent 0.01 m."""
    m = tmp_path / "xsens.toml"
    m.write_text(XSENS_MAPPING)
    rec = read_recording(XSENS, Mapping.load(m))
    res = fuse(rec)
    f = np.asarray(rec.imu.accel_b_mps2).mean(axis=0)
    level = np.degrees([np.arctan2(f[1], f[2]), np.arctan2(-f[0], np.hypot(f[1], f[2]))])
    sol = res.solutions["fused"]
    rp = Rotation.from_quat(sol.quat_nb_xyzw).as_euler("xyz", degrees=True)[:, :2]
    assert np.max(np.hypot(*(rp - level).T)) < 0.5  # measured 0.1° (was 0.4° before the
    assert np.ptp(np.asarray(sol.pos_n_m)[:, :2], axis=0).max() < 1.0  # fixes' median)
    assert not any("starts moving" in w for w in res.warnings)
    assert any("receiver wander" in w for w in res.warnings)
    assert res.checks["fused"]["verdict"] == "pass"
    assert not res.init["moving_start"]
    # its magnetometer and its own orientation disagree on the heading by 79°: said
    assert any("orientation puts the start's heading -79°" in w for w in res.warnings)


def test_static_xsens_without_magnetometer_holds_level_and_heading():
    """The same bag as a new user fuses it (no mapping but the wheels left out): the fixes'
    wander pulled what nothing at rest observes — the filter's heading turned 11° in 18 s
    (self-check failed), the smoothed one sat 115° from the device's orientation, roll 2.1°
    off gravity's level (the accelerometer bias took 0.36 m/s²). Now the fixes' median is
    the position, the device's yaw holds the heading (the GNSS has none to give at rest):
    0.1° off level, heading steady to 1.4° (the filter settling on the device's yaw)."""
    from navtool.io.mapping import Mapping as M

    rec = read_recording(XSENS, M.load(None).with_topics(["wheel=none"]))
    res = fuse(rec)
    f = np.asarray(rec.imu.accel_b_mps2).mean(axis=0)
    level = np.degrees([np.arctan2(f[1], f[2]), np.arctan2(-f[0], np.hypot(f[1], f[2]))])
    dev_yaw = Rotation.from_quat(np.asarray(rec.imu.quat_nb_xyzw)[0]).as_euler("xyz")[2]
    for k in ("filter", "fused"):
        e = Rotation.from_quat(res.solutions[k].quat_nb_xyzw).as_euler("xyz", degrees=True)
        assert np.max(np.hypot(*(e[:, :2] - level).T)) < 0.5, k
        yaw = np.unwrap(np.radians(e[:, 2]))
        assert np.degrees(np.ptp(yaw)) < 2.0, k  # the gyro says it never turned (was 11°)
        assert abs(np.degrees(np.angle(np.exp(1j * (yaw[0] - dev_yaw))))) < 2.0, k
        assert res.checks[k]["verdict"] == "pass", k
    assert not any("pessimistic" in w and w.startswith("gnss") for w in res.warnings)
    assert not any("orientation puts" in w for w in res.warnings)  # no magnetometer
    # the position's σ is the fixes' scatter (4.8 m), not their scatter over √n nor √n times
    sd = np.sqrt(np.asarray(res.solutions["fused"].pos_cov_m2)[:, 0, 0])
    assert 2.0 < np.median(sd) < 10.0, np.median(sd)


@pytest.mark.parametrize("seconds", [40, 120])
def test_kmh_wheels_caught_on_a_short_slow_log(seconds):
    """A slow robot (the real Husky run, ~1 m/s) with fixes of 2.5 m σ: 5 s chords are within
    the fixes' noise, so km/h read as m/s was accepted (a rover: ×3.4, scale 1.58, an 89 m
    path where the GNSS says 30–39 m). Longer chords catch it; the right unit still passes."""
    from conftest import HUSKY

    from navtool.errors import DataError
    from navtool.model import replace as mreplace
    from navtool.nav.config import FuseConfig
    from navtool.nav.inputs import prepare
    from navtool.nav.screen import check_wheel_speed_scale

    rec = read_recording(HUSKY)

    def cut(s):
        keep = s.t_ns < rec.imu.t_ns[0] + int(seconds * 1e9)
        n = len(s.t_ns)
        kw = {
            k: (v[keep] if isinstance(v, np.ndarray) and v.shape[:1] == (n,) else v)
            for k in s.__dataclass_fields__
            if (v := getattr(s, k)) is not None or True
        }
        return type(s)(**kw)

    g = rec.gnss
    g = mreplace(g, pos_cov_m2=np.tile(np.diag([6.25, 6.25, 25.0]), (len(g), 1, 1)))
    rec = mreplace(rec, imu=cut(rec.imu), wheel=cut(rec.wheel), gnss=cut(g))
    check_wheel_speed_scale(prepare(rec, FuseConfig(), None), "odom")
    kmh = mreplace(rec, wheel=mreplace(rec.wheel, speed_mps=np.asarray(rec.wheel.speed_mps) * 3.6))
    with pytest.raises(DataError, match="km/h"):
        check_wheel_speed_scale(prepare(kmh, FuseConfig(), None), "odom")


@pytest.mark.parametrize("gnss", ["frozen", "none"])
def test_circles_with_imu_and_magnetometer_without_a_usable_gnss(gnss):
    """A car lapping a roundabout (simulated, consumer IMU + magnetometer, no wheels) whose
    receiver freezes after the start, or is absent: the standstill detector took the steady
    turn for rest (ZUPTs all round) and the fused yaw turned −6.3 rad where the truth turns
    +20.3, roll/pitch 12° off. Measured: 20.44 rad, roll/pitch within 2.4°."""
    from navtool.model import replace as mreplace
    from navtool.sim import simulate

    rec = simulate("circles", seed=1, profile="consumer")
    g = rec.gnss
    n = len(g)
    if gnss == "frozen":
        g = mreplace(
            g,
            lat_deg=np.full(n, g.lat_deg[0]),
            lon_deg=np.full(n, g.lon_deg[0]),
            alt_m=np.full(n, g.alt_m[0]),
        )
    else:
        g = None
    rec = mreplace(rec, wheel=None, gnss=g)
    res = fuse(rec)
    gt = rec.references["/ground_truth/odom"]
    e_t = Rotation.from_quat(gt.quat_nb_xyzw).as_euler("xyz")
    yaw_t = np.unwrap(e_t[:, 2])
    sol = res.solutions["fused"]
    e = Rotation.from_quat(sol.quat_nb_xyzw).as_euler("xyz")
    yaw = np.unwrap(e[:, 2])
    assert yaw[-1] - yaw[0] == pytest.approx(yaw_t[-1] - yaw_t[0], rel=0.1)
    i = np.clip(np.searchsorted(gt.t_ns, sol.t_ns), 0, len(gt.t_ns) - 1)
    assert np.degrees(np.abs(e[:, :2] - e_t[i, :2])).max() < 15.0
    assert res.checks["fused"]["verdict"] == "pass"


def test_real_neu_car_without_its_gnss_keeps_the_gyros_heading():
    """The real VN-100 car (three roundabout laps) with its GNSS switched off: the heading
    change follows the gyro (15.36 rad against 15.35), roll/pitch stay small, checks pass."""
    from conftest import NEU

    rec = read_recording(NEU, Mapping.load("neu_vn100").with_topics(["gnss=none"]))
    res = fuse(rec)
    sol = res.solutions["fused"]
    e = Rotation.from_quat(sol.quat_nb_xyzw).as_euler("xyz")
    yaw = np.unwrap(e[:, 2])
    t = (rec.imu.t_ns - rec.imu.t_ns[0]) * 1e-9
    a = np.asarray(rec.imu.accel_b_mps2)
    up = a.mean(axis=0) / np.linalg.norm(a.mean(axis=0))
    w = np.asarray(rec.imu.gyro_b_rps) @ up
    gyro_turn = float(np.sum(0.5 * (w[1:] + w[:-1]) * np.diff(t)))
    assert yaw[-1] - yaw[0] == pytest.approx(gyro_turn, rel=0.1)
    assert np.degrees(np.abs(e[:, :2])).max() < 10.0
    assert res.checks["fused"]["verdict"] == "pass"
    assert any("no-sideslip" in w for w in res.warnings)


def test_static_xsens_velocity_twist_is_no_wheel_speed(cli, tmp_path):
    """The same bag with navtool's automatic mapping: its /velocity TwistStamped (the MTi-G
    filter's velocity, 0.4 m/s on a sensor at rest) reads as wheel speed; against the
    receiver's wander it was "0.22x the speed along the GNSS track (check the unit)", then a
    refusal naming it. The IMU never moves: it is left out, said, and the log fused as the
    still log it is (as with --topic wheel=none); chosen as the wheels by the user, refused."""
    from navtool.io.readers.results import read_fused

    r = cli("fuse", XSENS, "-o", tmp_path / "x.mcap")
    assert r.code == 0 and "/velocity" in r.err and "no motion" in r.err and "left out" in r.err
    assert cli("fuse", XSENS, "--topic", "wheel=none", "-o", tmp_path / "y.mcap").code == 0
    fa, fb = (read_fused(tmp_path / f).solutions["fused"] for f in ("x.mcap", "y.mcap"))
    np.testing.assert_allclose(fa.pos_n_m, fb.pos_n_m, atol=1e-6)
    assert np.ptp(fa.pos_n_m[:, :2], axis=0).max() < 1.0  # m: a still sensor stays put
    r = cli("fuse", XSENS, "--topic", "wheel=/velocity", "-o", tmp_path / "z.mcap")
    assert r.code == 2 and "Traceback" not in r.err
    assert "/velocity" in r.err and "no motion" in r.err and "--topic wheel=none" in r.err


def test_static_xsens_calibrations_name_the_velocity_and_level_the_sensor(cli, tmp_path):
    """The same bag through the calibrations: with its /velocity read as wheel speed, every
    rest was a cruise ("no static segment", "record the vehicle parked with the engine
    running" on a log at rest from start to end); each now leaves it out as the fusion does,
    said (chosen by the user, refused naming it). The mounting is then the level (gravity's
    direction, roll/pitch within 0.5° of the mean specific force's) with the yaw said to be
    unobserved (it was "no acceleration or turning ... to observe the yaw": nothing)."""
    for kind in ("gyro", "noise", "mounting"):
        r = cli("calibrate", kind, XSENS, "-o", tmp_path / f"{kind}.json")
        assert r.code == 0 and "Traceback" not in r.err, (kind, r.err)
        assert "/velocity" in r.err and "left out" in r.err, (kind, r.err)
        r = cli("calibrate", kind, XSENS, "-t", "wheel=/velocity", "-o", tmp_path / "x.json")
        assert r.code == 2 and "--topic wheel=none" in r.err, (kind, r.err)
    out = tmp_path / "m.json"
    r = cli("calibrate", "mounting", XSENS, "--topic", "wheel=none", "-o", out)
    assert r.code == 0, r.err
    assert "yaw" in r.err and "not observed" in r.err
    m = json.loads(out.read_text())["mounting"]
    assert m["yaw_observed"] is False and m["static_samples"] > 300
    rec = read_recording(XSENS, Mapping.load(None).with_topics(["wheel=none"]))
    f = np.asarray(rec.imu.accel_b_mps2).mean(axis=0)
    up = Rotation.from_quat(m["rotation_xyzw"]).apply(f / np.linalg.norm(f))
    assert np.degrees(np.arccos(up[2])) < 0.5  # the IMU's mean specific force maps to +z
    # its magnetometer is a Vector3Stamped (gauss): named with the mapping that reads it
    r = cli("calibrate", "mag", XSENS, "--topic", "wheel=none", "-o", tmp_path / "g.json")
    assert r.code == 2 and "/magnetic_vector" in r.err and 'field = "vector"' in r.err
    mp = tmp_path / "mag.toml"
    mp.write_text('[topics]\nmag = "/magnetic_vector"\n[fields.mag]\nfield = "vector"\n'
                  '[units]\nmag = "gauss"\n')  # fmt: skip
    rm = read_recording(XSENS, Mapping.load(mp))
    assert len(rm.mag) > 300
    assert 20e-6 < np.median(np.linalg.norm(rm.mag.field_b_T, axis=1)) < 100e-6  # tesla, not gauss


def test_gnss_track_length_is_not_lengthened_by_the_fixes_noise():
    """A 1 Hz receiver with white 2 m noise (the simulated calibrated car, no wheels): chords
    chosen on the fixes themselves kept the ones their noise lengthened, and each chord's noise
    adds σ²/d — the GNSS "track" read 3-7 % longer than the path (0.93-0.99; a slower car
    0.87). Chosen on averaged fixes and less the noise's share, a right path reads ~1."""
    from navtool.nav.selfcheck import _chord_len, white_sigma_m
    from navtool.sim import simulate

    # the white σ measured beside a slow error and a curved, accelerating track (a robot at
    # 1.5 m/s); 5 s chords of ~7.5 m are 2-7 % longer with the noise, ±3 % less its share
    rng = np.random.default_rng(1)
    t = np.arange(0.0, 300.0, 1.0)
    ang = 0.075 * t + 0.0001 * t**2
    track = np.c_[20 * np.cos(ang), 20 * np.sin(ang)]
    slow = np.cumsum(rng.normal(0, 0.2, (len(t), 2)), axis=0)
    p = track + slow + rng.normal(0, 2.0, (len(t), 2))
    s = white_sigma_m(t, p)
    assert s == pytest.approx(2.0, rel=0.1)
    k = slice(None, None, 5)
    every = np.ones(len(t[k]) - 1, bool)
    true_len = _chord_len(track[k], every)
    assert _chord_len(p[k], every) > 1.06 * true_len
    assert _chord_len(p[k], every, np.full(len(t[k]), s)) == pytest.approx(true_len, rel=0.03)
    assert white_sigma_m(t[:20], p[:20]) is None  # too few to tell

    rec = simulate("drive", seed=3, duration_s=300.0, outages=[])
    res = fuse(replace(rec, wheel=None))
    (c,) = [c for c in res.checks["fused"]["checks"] if c["check"] == "path_vs_gnss_track"]
    assert c["value"] == pytest.approx(1.0, abs=0.02)  # was 0.928


def test_gnss_track_check_is_as_wide_as_the_tracks_own_noise():
    """A slow simulated flight (2 min, 1.7 m fixes): its eleven moving chords of 2–13 m are
    known to ±12 % only, and its right smoothed path (0.40 m RMS) read 0.88 of the GNSS
    track: "failed". The ±10 % is widened to 3 σ of the track's own noise there; a long
    drive keeps ±10 %."""
    from navtool.sim import simulate

    res = fuse(simulate("flight", seed=2, duration_s=120, n_outages=0))
    c = {x["check"]: x for x in res.checks["fused"]["checks"]}["path_vs_gnss_track"]
    assert c["passed"] and c["limit"][1] > 1.2, c
    assert res.checks["fused"]["verdict"] == "pass"
    car = fuse(simulate("drive", seed=20, duration_s=600, n_outages=0))
    c = {x["check"]: x for x in car.checks["fused"]["checks"]}["path_vs_gnss_track"]
    assert c["limit"] == [0.9, 1.1] and c["passed"], c
