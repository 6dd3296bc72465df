"""Calibration: recover the parameters the simulator drew (datasheet-size errors, several
seeds), real-data runs, and the bad inputs."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from conftest import JACKAL, NEU, XIO

from navtool.calib import Calibration
from navtool.calib.run import calibrate_accel, calibrate_gyro, calibrate_mag, calibrate_noise
from navtool.errors import CalibrationError, ConfigError, TopicError
from navtool.geodesy import G0_STANDARD
from navtool.io import Mapping, read_recording, write_recording
from navtool.model import replace
from navtool.sim import sim_truth, simulate


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_accel_recovers_simulated_parameters(seed):
    rec = simulate("tumble", seed=seed, profile="raw")
    tr = sim_truth(rec)
    g = float(tr["gravity_mps2"])
    _, sec, _ = calibrate_accel(rec, g)
    M, Mt = np.array(sec["matrix"]), tr["accel_matrix"]
    # the matrix is defined up to a rotation: compare MᵀM
    # within 0.2 % (measured: 0.04–0.08 %)
    assert np.max(np.abs(M.T @ M - Mt.T @ Mt)) < 0.002
    np.testing.assert_allclose(sec["offset_mps2"], tr["accel_offset_mps2"], atol=0.01)
    assert sec["residual_rms_mps2"] < 0.01
    assert "six_face" in sec  # the tumble starts with the six faces


@pytest.mark.parametrize("seed", [4, 5])
def test_gyro_tumble_recovers_bias_and_matrix(seed):
    rec = simulate("tumble", seed=seed, profile="raw")
    tr = sim_truth(rec)
    _, acc, _ = calibrate_accel(rec, float(tr["gravity_mps2"]))
    _, sec, _ = calibrate_gyro(rec, None, acc)
    # bias within 0.02 °/s (Earth rate, ≤ 0.004 °/s, is part of what a static gyro reads)
    np.testing.assert_allclose(sec["bias_rps"], tr["gyro_bias_rps"], atol=np.radians(0.02))
    M = np.array(sec["matrix"])
    np.testing.assert_allclose(np.diag(M) / np.diag(tr["gyro_matrix"]), 1, atol=0.003)


def test_gyro_known_turns_recover_scale():
    rec = simulate("gyro-turns", seed=9, profile="raw")
    tr = sim_truth(rec)
    _, sec, _ = calibrate_gyro(rec, 90.0, None)
    np.testing.assert_allclose(sec["bias_rps"], tr["gyro_bias_rps"], atol=np.radians(0.02))
    # a diagonal-only recipe: cross-axis terms (≤ 2 %) leak into it, so compare loosely
    np.testing.assert_allclose(np.diag(sec["matrix"]), np.diag(tr["gyro_matrix"]), atol=0.01)


@pytest.mark.parametrize("seed", [6, 7])
def test_mag_recovers_hard_and_soft_iron(seed):
    rec = simulate("mag-sphere", seed=seed, profile="raw")
    tr = sim_truth(rec)
    _, sec, _ = calibrate_mag(rec)
    assert sec["mode"] == "3d"
    np.testing.assert_allclose(sec["hard_iron_T"], tr["mag_hard_iron_T"], atol=0.5e-6)
    S, St = np.array(sec["soft_iron"]), tr["mag_soft_iron"]
    # up to rotation and scale: compare SᵀS normalized by its determinant
    a = S.T @ S / np.cbrt(np.linalg.det(S.T @ S))
    b = St.T @ St / np.cbrt(np.linalg.det(St.T @ St))
    assert np.max(np.abs(a - b)) < 0.01
    field = tr["earth_field"]["total_T"]
    assert sec["field_T"] * np.cbrt(np.linalg.det(St)) == pytest.approx(field, rel=0.01)
    assert sec["norm_spread_after_pct"] < sec["norm_spread_raw_pct"] / 3


def test_mag_planar_real_car_circles():
    rec = read_recording(NEU, Mapping.load("neu_vn100"))
    _, sec, warns = calibrate_mag(rec)
    assert sec["mode"] == "2d" and sec["hard_iron_T"][2] is None
    assert sec["norm_spread_after_pct"] < sec["norm_spread_centred_pct"]
    assert any("planar" in w for w in warns)


def test_mag_3d_real_xio():
    rec = read_recording(XIO, Mapping.load("xio"))
    _, sec, warns = calibrate_mag(rec)
    assert sec["mode"] == "3d"
    assert 20e-6 < sec["field_T"] < 70e-6
    assert sec["norm_spread_after_pct"] <= sec["norm_spread_raw_pct"] + 1e-9
    # the hand-moved xio log covers a small cap of orientations: reported, never made up
    assert sec["coverage"] < 0.2 and ("fit" not in sec or any("coverage" in w for w in warns))


def test_noise_on_static_sim_and_real():
    rec = simulate("static", seed=1, duration_s=300)
    prof = sim_truth(rec)["profile"]
    _, sec, warns = calibrate_noise(rec)
    assert np.allclose(sec["gyro_arw_rps_rthz"], prof["gyro_nd_rps_rthz"], rtol=0.15)
    assert np.allclose(sec["accel_vrw_mps2_rthz"], prof["accel_nd_mps2_rthz"], rtol=0.15)
    assert any("min of data" in w for w in warns)
    # real data: the xio CSV's rest at the start (white noise only, with a warning)
    _, real, warns = calibrate_noise(read_recording(XIO, Mapping.load("xio")))
    assert 1e-5 < np.median(real["gyro_arw_rps_rthz"]) < 1e-2
    assert 1e-4 < np.median(real["accel_vrw_mps2_rthz"]) < 1e-1
    assert warns
    with pytest.raises(CalibrationError, match="no static stretch"):
        calibrate_noise(simulate("mag-sphere", seed=1))


def test_too_few_poses_is_a_clear_error(cli, tmp_path):
    rec = simulate("static", seed=2, duration_s=30)
    p = write_recording(rec, tmp_path / "s.mcap")
    r = cli("calibrate", "accel", p, "-o", tmp_path / "c.json")
    assert r.code == 2 and "found 1" in r.err and "-x" in r.err


def test_no_static_segment(tmp_path):
    rec = simulate("mag-sphere", seed=3)  # rests of 0.5 s only
    with pytest.raises(CalibrationError, match="static segment"):
        calibrate_accel(rec, G0_STANDARD)


def test_no_magnetometer(cli, tmp_path):
    rec = simulate("static", seed=2, duration_s=10)
    with pytest.raises(TopicError, match="no magnetometer"):
        calibrate_mag(rec)


def test_saturated_samples_excluded():
    rec = simulate("tumble", seed=1, profile="raw")
    a = np.array(rec.imu.accel_b_mps2)
    a[100:140, 0] = 2 * G0_STANDARD  # a run clipped at a ±2 g part's full scale
    _, sec, warns = calibrate_accel(replace(rec, imu=replace(rec.imu, accel_b_mps2=a)), G0_STANDARD)
    assert sec["saturated_excluded"] >= 40 and any("saturated" in w for w in warns)


def test_calibration_file_versions(tmp_path):
    p = tmp_path / "c.json"
    p.write_text(json.dumps({"navtool_calibration": 99}))
    with pytest.raises(ConfigError, match="version 99"):
        Calibration.load(p)
    p.write_text(json.dumps({"navtool_calibration": 1, "accel": {"matrix": np.eye(3).tolist()}}))
    with pytest.raises(ConfigError, match="lacks offset_mps2"):
        Calibration.load(p)


def test_cli_sections_merge_and_apply(cli, tmp_path):
    from mcap.reader import make_reader

    tum = write_recording(simulate("tumble", seed=1, profile="raw"), tmp_path / "t.mcap")
    out = tmp_path / "calib.json"
    assert cli("calibrate", "accel", tum, "-o", out).code == 0
    assert cli("calibrate", "gyro", tum, "-o", out).code == 0
    d = json.loads(out.read_text())
    assert d["navtool_calibration"] == 1 and {"accel", "gyro"} <= set(d)
    r = cli("calibrate", "apply", tum, "--calib", out, "-o", tmp_path / "cal.mcap")
    assert r.code == 0, r.err
    with open(tmp_path / "cal.mcap", "rb") as f:
        rd = make_reader(f)
        topics = {c.topic for c in rd.get_summary().channels.values()}
        meta = {m.name for m in rd.iter_metadata()}
    assert {"/imu", "/raw/imu", "/mag", "/raw/mag"} <= topics and "navtool.calibration" in meta
    cal = read_recording(tmp_path / "cal.mcap")
    # calibrated accelerometer: |a| = g at the first rest
    assert np.linalg.norm(cal.imu.accel_b_mps2[:200].mean(axis=0)) == pytest.approx(
        G0_STANDARD, abs=0.01
    )
    r = cli("calibrate", "accel", tum, "-o", out, "--fail-if", "accel.residual_rms_mps2 > 1e-6")
    assert r.code == 1


def test_odometer_and_mounting_from_a_drive(cli, tmp_path):
    from scipy.spatial.transform import Rotation

    from navtool.calib.vehicle import mounting, odometer
    from navtool.nav import FuseConfig

    rec = simulate("drive", seed=12, duration_s=300, n_outages=0)
    tr = sim_truth(rec)
    o = odometer(rec, FuseConfig())
    assert abs(o["scale"] / tr["odo_scale"] - 1) < 0.003  # measured: 0.02 %
    assert abs(o["steering_offset_rad"] - tr["steering_offset_rad"]) < np.radians(0.05)
    assert o["wheelbase_check"] == "ok" and o["wheelbase_implied_m"] == pytest.approx(2.7, rel=0.02)
    m = mounting(rec)
    true = Rotation.from_quat(tr["mounting_xyzw"]).as_euler("xyz", degrees=True)
    # roll/pitch at a stop include the road's own slope and the body's (≤ ~0.5° here)
    np.testing.assert_allclose(m["rpy_deg"][:2], true[:2], atol=0.7)
    assert m["rpy_deg"][2] == pytest.approx(true[2], abs=0.5)
    assert 0.0 < m["yaw_sigma_deg"] < 0.5  # flat simulated roads: the stretches agree
    p = write_recording(rec, tmp_path / "d.mcap")
    r = cli("calibrate", "odometer", p, "-o", tmp_path / "c.json")
    assert r.code == 0 and "scale" in json.loads((tmp_path / "c.json").read_text())["odometer"]
    # without a steering angle (a robot's or a car's speed alone) the offset would be its
    # prior, 0 ± 1°: not reported as calibrated
    o2 = odometer(replace(rec, wheel=replace(rec.wheel, steering_rad=None)), FuseConfig())
    assert abs(o2["scale"] / tr["odo_scale"] - 1) < 0.003
    assert "steering_offset_rad" not in o2 and "no steering angle" in o2["note"]


def test_noise_on_a_drive_uses_the_wheels_standstill():
    """On a drive, a smooth cruise looks as quiet as a standstill to the IMU alone; with wheel
    odometry in the log only stretches where the wheels stand still are analysed, and the
    simulator's densities (400 µg/√Hz, 0.005 °/s/√Hz) come back."""
    rec = simulate("drive", seed=4, duration_s=600, n_outages=1)
    _, sec, _ = calibrate_noise(rec)
    w = rec.wheel
    t = (w.t_ns - rec.imu.t_ns[0]) * 1e-9
    a, b = sec["window_s"]
    assert np.all(np.abs(w.speed_mps[(t >= a) & (t <= b)]) < 0.01)
    np.testing.assert_allclose(sec["accel_vrw_mps2_rthz"], 400e-6 * G0_STANDARD, rtol=0.15)
    np.testing.assert_allclose(sec["gyro_arw_rps_rthz"], np.radians(0.005), rtol=0.15)


def test_gyro_on_a_drive_gives_the_standstill_bias_not_a_tumble_fit():
    """The Jackal's drive (real data): its standstills all see gravity the same way, so no
    tumble matrix is fitted (it had fitted a 'scale' of -0.04 on x to noise), and only the
    stretches where the wheels stand still give the bias: the 0.04 rad/s on z that both of
    the robot's standstills show."""
    _, sec, warns = calibrate_gyro(read_recording(JACKAL), None, None)
    assert sec["matrix"] == np.eye(3).tolist()
    assert any("differ by" in w for w in warns)
    assert 0.035 < sec["bias_rps"][2] < 0.045


def test_calibrate_takes_drop_invalid_like_every_command(cli, tmp_path):
    # a magnetometer publishing every other sample as NaN (phidgets): refused without
    # --drop-invalid with the fix named, calibrated with it
    rec = simulate("mag-sphere", seed=2)
    t = (rec.mag.t_ns - rec.mag.t_ns[0]) * 1e-9
    f = np.array(rec.mag.field_b_T) * 1e6
    rows = [f"{t[i]:.3f},{f[i, 0]:.4f},{f[i, 1]:.4f},{f[i, 2]:.4f}" for i in range(len(t))]
    for i in range(0, len(rows), 2):
        rows[i] = f"{t[i]:.3f},nan,nan,nan"
    p = tmp_path / "mag.csv"
    p.write_text("t,mx,my,mz\n" + "\n".join(rows) + "\n")
    m = tmp_path / "m.toml"
    m.write_text(
        '[csv]\ntime = { column = "t", unit = "s" }\n[csv.mag]\n'
        'field = { columns = ["mx", "my", "mz"], unit = "uT" }\n'
    )
    r = cli("calibrate", "mag", p, "-m", m, "-o", tmp_path / "c.json")
    assert r.code == 2 and "--drop-invalid" in r.err and len(r.err.strip().splitlines()) == 1
    r = cli("calibrate", "mag", p, "-m", m, "-o", tmp_path / "c.json", "--drop-invalid")
    assert r.code == 0, r.err
    assert "mag" in json.loads((tmp_path / "c.json").read_text())


@pytest.mark.parametrize(("factor", "says"), [(3.6, "km/h"), (1.35, "outside the plausible")])
def test_odometer_in_a_wrong_unit_is_refused_with_the_fix(cli, tmp_path, factor, says):
    # a CAN speed decoded without its km/h factor, and a wheel radius 35 % off: refused, not
    # "calibrated" into a scale no tyre has
    rec = simulate("drive", seed=12, duration_s=200, n_outages=0)
    rec = replace(rec, wheel=replace(rec.wheel, speed_mps=rec.wheel.speed_mps * factor))
    p = write_recording(rec, tmp_path / "d.mcap")
    r = cli("calibrate", "odometer", p, "-o", tmp_path / "c.json")
    assert r.code == 2 and says in r.err and len(r.err.strip().splitlines()) == 1
    assert not (tmp_path / "c.json").exists()


def test_normalized_magnetometer_is_refused(cli, tmp_path):
    # an AHRS driver publishing |B| ≡ 100 µT: the direction only, no hard/soft iron to find
    rec = simulate("mag-sphere", seed=4)
    f = np.array(rec.mag.field_b_T)
    f = 100e-6 * f / np.linalg.norm(f, axis=1, keepdims=True)
    p = write_recording(replace(rec, mag=replace(rec.mag, field_b_T=f)), tmp_path / "n.mcap")
    r = cli("calibrate", "mag", p, "-o", tmp_path / "c.json")
    assert r.code == 2 and "normalized" in r.err and "100.000 µT" in r.err
    assert len(r.err.strip().splitlines()) == 1 and not (tmp_path / "c.json").exists()


def test_a_fit_that_does_not_improve_the_data_is_refused():
    # a field that is disturbance, not iron: the spread of its norm is not the ellipsoid's,
    # and a fit on one half of the session does not lower it on the other half
    from navtool.calib.mag import check_improves, fit_mag

    rng = np.random.default_rng(3)
    u = rng.normal(size=(3000, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    raw = u * (45e-6 * (1 + 0.2 * rng.standard_normal((3000, 1))))
    with pytest.raises(CalibrationError, match="does not improve"):
        check_improves(raw, fit_mag)
    # a real hard/soft iron on the same directions is fitted, with its held-out figures
    good = (u * 45e-6) @ np.diag([1.1, 0.95, 1.0]).T + [5e-6, -3e-6, 2e-6]
    sec = check_improves(good + rng.normal(0, 0.2e-6, good.shape), fit_mag)
    assert sec["heldout_spread_after_pct"] < 0.2 * sec["heldout_spread_before_pct"]


def test_six_face_session_starting_and_ending_in_a_pose_lists_every_pose(cli, tmp_path):
    # the simulator's tumble starts with its first hold at sample 0 and ends in its last one
    rec = simulate("tumble", seed=6, profile="raw")
    _, sec, _ = calibrate_accel(rec, G0_STANDARD)
    poses = sec["poses"]
    assert poses[0]["start_s"] == 0.0 and len(poses) == 18  # 6 faces + 12 random poses
    assert {p["up"] for p in poses[:6]} == {"+x", "-x", "+y", "-y", "+z", "-z"}
    tr = sim_truth(rec)
    np.testing.assert_allclose(sec["offset_mps2"], tr["accel_offset_mps2"], atol=0.02)
    p = write_recording(rec, tmp_path / "t.mcap")
    r = cli("calibrate", "accel", p, "-o", tmp_path / "c.json")
    assert r.code == 0 and r.out.count("  pose ") == 18 and "up  at    0.00 s" in r.out


def test_noise_says_which_stretch_it_used(cli, tmp_path):
    rec = simulate("static", seed=2, duration_s=120)
    _, sec, _ = calibrate_noise(rec)
    assert sec["stretches"] and sec["stretches"][0]["use"].startswith("used")
    a = sec["gyro_allan"]
    assert len(a["adev_sigma"]) == len(a["adev"])
    # the confidence widens with τ (fewer independent clusters)
    rel = np.asarray(a["adev_sigma"])[:, 0] / np.asarray(a["adev"])[:, 0]
    assert rel[0] < 0.05 and rel[-1] > rel[0]


def test_noise_pools_every_rest_of_a_static_log():
    """A static log with two bumps (a door closed, a foot on the table) splits into three
    rests: the longest alone was used (233 of 655 s on a real one). Every rest of ≥ 5 s is
    pooled into one Allan curve; the densities stay right and no sample is "saturated"."""
    rec = simulate("static", seed=5, duration_s=300)
    tr = sim_truth(rec)
    prof = tr["profile"]
    a = np.array(rec.imu.accel_b_mps2)
    for i0 in (9000, 19000):  # 100 Hz: bumps at 90 s and 190 s
        a[i0 : i0 + 50] += np.array([3.0, -2.0, 4.0])
    rec = replace(rec, imu=replace(rec.imu, accel_b_mps2=a))
    _, sec, warns = calibrate_noise(rec)
    used = [x for x in sec["stretches"] if x["use"] == "used"]
    assert len(used) == 3 and sum(x["length_s"] for x in used) > 280
    assert len(sec["windows_s"]) == 3
    assert np.allclose(sec["gyro_arw_rps_rthz"], prof["gyro_nd_rps_rthz"], rtol=0.15)
    assert np.allclose(sec["accel_vrw_mps2_rthz"], prof["accel_nd_mps2_rthz"], rtol=0.15)
    assert sec.get("saturated_excluded", 0) == 0
    assert not any("saturated" in w for w in warns)


FERRARIS = Path(__file__).parent / "data" / "imucal_ferraris_session"
FERRARIS_COUNTS = """
[csv]
time = { column = "samples", rate_hz = 204.8 }   # a sample counter; rows grouped by label
[csv.imu]
accel = { columns = ["acc_x", "acc_y", "acc_z"], unit = "counts:2048" }
gyro = { columns = ["gyr_x", "gyr_y", "gyr_z"], unit = "counts:16.4" }
"""


def _imucal_reference():
    """imucal's result in navtool's model (calibrated = M (raw − offset)), raw in the
    declared nominal units: imucal maps counts by (K R)⁻¹ (counts − b)."""
    ref = json.loads((FERRARIS / "imucal_reference_calibration.json").read_text())
    sa, sg = 2048 / G0_STANDARD, 16.4
    Ka, Ra, Kg, Rg = (np.array(ref[k]) for k in ("K_a", "R_a", "K_g", "R_g"))
    return (
        np.linalg.inv(Ka @ Ra) * sa,
        np.array(ref["b_a"]) / sa,
        np.linalg.inv(Kg @ Rg) * sg,
        np.array(ref["b_g"]) / sg,
    )


def test_ferraris_session_in_counts_matches_imucal(tmp_path):
    """The real Ferraris session (imucal's example) in raw counts: every face is found (the
    first hold starts at sample 0, the moves between holds are cut out), the accelerometer's
    main result is the six-face model (the norm fit is underdetermined with 6 poses) and the
    gyro's the Ferraris matrix from the three −360° turns. Measured against imucal: matrices
    within 0.04 % (accel) / 0.04 % (gyro), offsets within 0.04 m/s², biases within 0.002 °/s."""
    m = tmp_path / "ferraris.toml"
    m.write_text(FERRARIS_COUNTS)
    rec = read_recording(FERRARIS / "annotated_session.csv", Mapping.load(m))
    Ma, oa, Mg, bg = _imucal_reference()
    _, acc, _ = calibrate_accel(rec, G0_STANDARD)
    assert sorted(p["up"] for p in acc["poses"]) == ["+x", "+y", "+z", "-x", "-y", "-z"]
    assert acc["poses"][0]["start_s"] == 0.0
    assert "six-face" in acc["model"] and "underdetermined" in acc["method_choice"]
    assert acc["condition"] < 1e3
    assert acc["residual_rms_mps2"] < 0.1 * acc["residual_rms_before_mps2"]
    np.testing.assert_allclose(acc["matrix"], Ma, atol=0.01)
    np.testing.assert_allclose(acc["offset_mps2"], oa, atol=0.05)
    _, gyr, _ = calibrate_gyro(rec, -360.0, acc)
    assert gyr["model"].startswith("full matrix") and len(gyr["turns"]) == 3
    np.testing.assert_allclose(gyr["matrix"], Mg, atol=0.01)
    np.testing.assert_allclose(np.degrees(gyr["bias_rps"]), bg, atol=0.1)  # °/s
    # the tumble recipe cannot work on holds whose moves were cut out: refused, not written
    with pytest.raises(CalibrationError, match="gyro tumble"):
        calibrate_gyro(rec, None, acc)


def test_ferraris_session_without_a_mapping_units_from_the_command_line(tmp_path):
    """The same session as a new user runs it, without a mapping: refused naming the unit
    the data say (|acc| ≈ 2048: counts:2048) and the gyro's to take from its datasheet; with
    --rate-hz and --unit it reads sample for sample as the mapped file (so calibrates the
    same)."""
    from navtool.api import read_inputs

    path = FERRARIS / "annotated_session.csv"
    with pytest.raises(ConfigError, match=r"--unit: accel=counts:2048: .*median is 20\d\d, gyro="):
        read_inputs([path], rate_hz=204.8)
    with pytest.raises(ConfigError, match=r"carry no unit: gyr_x, gyr_y, gyr_z; .* gyro=UNIT"):
        read_inputs([path], rate_hz=204.8, units={"accel": "counts:2048"})
    rec = read_inputs([path], rate_hz=204.8, units={"accel": "counts:2048", "gyro": "counts:16.4"})
    (tmp_path / "m.toml").write_text(FERRARIS_COUNTS)
    ref = read_recording(path, Mapping.load(tmp_path / "m.toml"))
    np.testing.assert_array_equal(rec.imu.t_ns, ref.imu.t_ns)
    np.testing.assert_allclose(rec.imu.accel_b_mps2, ref.imu.accel_b_mps2, rtol=1e-12)
    np.testing.assert_allclose(rec.imu.gyro_b_rps, ref.imu.gyro_b_rps, rtol=1e-12)
    assert abs(np.median(np.linalg.norm(rec.imu.accel_b_mps2, axis=1)) - 9.81) < 0.15


def test_unit_option_checked_and_filling_a_mapped_column_without_unit(tmp_path):
    """--unit names a kind and a unit navtool knows (else one line with the valid ones); a
    [csv] column the mapping gives no unit takes it (an accel read in g, not as m/s²), one
    with its own unit keeps that; a single-letter print (ax … gz) is an IMU."""
    from navtool.api import read_inputs
    from navtool.cli_common import unit_spec

    with pytest.raises(ConfigError, match="unknown kind 'acel'; valid: accel, gyro"):
        unit_spec(["acel=g"])
    with pytest.raises(ConfigError, match="--unit accel=furlong: unknown accel unit"):
        unit_spec(["accel=furlong"])
    with pytest.raises(ConfigError, match="expected KIND=UNIT"):
        unit_spec(["g"])
    assert unit_spec(["accel=g", "gyro=deg/s"]) == {"accel": "g", "gyro": "deg/s"}
    rng = np.random.default_rng(3)
    n = 400
    t = np.arange(n) / 100.0
    acc_g = np.c_[rng.normal(0, 0.01, (n, 2)), 1 + rng.normal(0, 0.01, n)]
    gyr_dps = rng.normal(0, 0.5, (n, 3))
    rows = np.c_[t, acc_g, gyr_dps]
    f = tmp_path / "print.csv"
    np.savetxt(f, rows, delimiter=",", header="t_s,ax,ay,az,gx,gy,gz", comments="")
    with pytest.raises(ConfigError, match=r"accel=g: their magnitude's median is 1\.0"):
        read_inputs([f])
    rec = read_inputs([f], units={"accel": "g", "gyro": "deg/s"})
    np.testing.assert_allclose(rec.imu.accel_b_mps2, acc_g * 9.80665, rtol=1e-9)
    np.testing.assert_allclose(rec.imu.gyro_b_rps, np.radians(gyr_dps), rtol=1e-9)
    mp = tmp_path / "m.toml"
    mp.write_text(
        '[csv]\ntime = { column = "t_s", unit = "s" }\n[csv.imu]\n'
        'accel = { columns = ["ax", "ay", "az"] }\n'
        'gyro = { columns = ["gx", "gy", "gz"], unit = "deg/s" }\n'
    )
    rec = read_inputs([f], mapping=mp, units={"accel": "g", "gyro": "rad/s"})
    np.testing.assert_allclose(rec.imu.accel_b_mps2, acc_g * 9.80665, rtol=1e-9)
    np.testing.assert_allclose(rec.imu.gyro_b_rps, np.radians(gyr_dps), rtol=1e-9)


def test_ferraris_unlabelled_recording_main_result_is_the_best_fit(tmp_path):
    """The unlabelled recording (9 holds, SI after the nominal scale): the main matrix was a
    norm fit with offsets of −58…−139 m/s² (condition 1e10) while the six-face sub-field was
    right. Now the main result is the determined, well-conditioned fit and says why."""
    m = tmp_path / "si.toml"
    m.write_text(
        '[csv]\ntime = { column = "n_samples", rate_hz = 204.8 }\n[csv.imu]\n'
        'accel = { columns = ["acc_x", "acc_y", "acc_z"], unit = "m/s^2" }\n'
        'gyro = { columns = ["gyr_x", "gyr_y", "gyr_z"], unit = "deg/s" }\n'
    )
    rec = read_recording(FERRARIS / "example_ferraris_session.csv", Mapping.load(m))
    _, acc, _ = calibrate_accel(rec, G0_STANDARD)
    assert acc["condition"] < 1e3 and "method_choice" in acc
    assert np.all(np.abs(acc["offset_mps2"]) < 1.0)
    assert np.all(np.abs(np.diag(acc["matrix"]) - 1) < 0.05)
    assert acc["residual_rms_mps2"] < 0.05 < acc["residual_rms_before_mps2"]


def test_counts_unit_is_checked(tmp_path):
    from navtool.io.units import factor

    assert factor("accel", "counts:2048") == pytest.approx(G0_STANDARD / 2048)
    assert factor("gyro", "counts:16.4") == pytest.approx(np.radians(1 / 16.4))
    for bad in ("counts:", "counts:-3", "counts:x"):
        with pytest.raises(ConfigError, match="counts:SCALE"):
            factor("accel", bad)


def test_implausible_matrices_are_refused():
    from navtool.calib.plausible import check_matrix

    check_matrix("x", np.diag([1.02, 0.98, 1.0]), "")
    with pytest.raises(CalibrationError, match="implausible scale"):
        check_matrix("accel", np.diag([1.0, 1.0, 1 / 2048]), "declare the counts")
    with pytest.raises(CalibrationError, match="cross-axis"):
        check_matrix("gyro", [[1, 0.3, 0], [0, 1, 0], [0, 0, 1]], "")


def test_sample_counter_column_is_named_with_the_rate_to_give(cli, tmp_path):
    """imucal's example session as a new user gives it (columns n_samples, gyr_x, …, no
    time): the refusal names the counter and the mapping key that makes it a time."""
    csv = FERRARIS / "example_ferraris_session.csv"
    r = cli("calibrate", "accel", csv, "-o", tmp_path / "x.json")
    assert r.code == 2 and "Traceback" not in r.err
    assert "'n_samples' looks like a sample counter" in r.err and "--rate-hz" in r.err


def test_rate_hz_makes_a_sample_counter_or_the_row_number_a_time(tmp_path):
    """``--rate-hz`` (``read_inputs(rate_hz=…)``): a CSV whose rows carry a sample counter,
    or no time at all, read at that rate — its columns' own units (here in their names)."""
    from navtool.api import read_inputs
    from navtool.errors import ConfigError

    rows = [[k, 0.01 * k, 0.0, 9.81, 0.1, 0.0, 0.0] for k in range(300)]
    names = ["acc_x_mps2", "acc_y_mps2", "acc_z_mps2", "gyr_x_rps", "gyr_y_rps", "gyr_z_rps"]
    for head in (["n_samples", *names], None):
        path = tmp_path / ("counter.csv" if head else "rows.csv")
        with open(path, "w") as f:
            f.write(",".join(head or names) + "\n")
            for r in rows:
                f.write(",".join(map(str, r if head else r[1:])) + "\n")
        with pytest.raises(ConfigError, match="--rate-hz"):
            read_inputs([path])
        rec = read_inputs([path], rate_hz=204.8)
        dt = np.diff(rec.imu.t_ns) * 1e-9
        np.testing.assert_allclose(dt, 1 / 204.8, atol=2e-9)
        np.testing.assert_allclose(rec.imu.accel_b_mps2[:, 2], 9.81)
        with pytest.raises(ConfigError, match="--rate-hz"):
            read_inputs([path], rate_hz=0.0)


def test_gyro_bias_of_a_drive_that_never_stops():
    """A phone-grade car minute cut while moving (no standstill: "found 0 static segments",
    nothing calibrated): the bias is the fusion's smoothed state over the drive, said so.
    Measured against the simulator's 4 °/s-class bias: within 0.01 °/s on each axis."""
    from navtool import api
    from navtool.nav import FuseConfig
    from navtool.sim.profiles import CONSUMER

    prof = replace(CONSUMER, gyro_bias_rps=np.radians(4.0))
    rec = simulate("drive", seed=3, duration_s=120.0, profile=prof)
    t0 = int(rec.imu.t_ns[0])
    rec = rec.window(t0 + 5_000_000_000, t0 + 100_000_000_000)  # moving all along
    with pytest.warns(Warning, match="never stands still"):
        cal = api.calibrate("gyro", rec, config=FuseConfig().with_vehicle(steering_ratio=15.0))
    g = cal.sections["gyro"]
    err = np.degrees(np.asarray(g["bias_rps"]) - sim_truth(rec)["gyro_bias_rps"])
    assert np.all(np.abs(err) < 0.01), err
    assert "over the drive" in g["method"]


@pytest.mark.parametrize(
    ("kind", "sim", "stream", "field", "factor", "says"),
    [
        ("accel", "tumble", "imu", "accel_b_mps2", 1 / 9.80665, "data look like g"),
        ("gyro", "tumble", "imu", "gyro_b_rps", np.degrees(1.0), "data look like deg/s"),
        ("mag", "mag-sphere", "mag", "field_b_T", 1e6, "data look like µT"),
        ("mag", "mag-sphere", "mag", "field_b_T", 1e4, "data look like gauss"),
    ],
)
def test_calibration_of_a_stream_in_the_wrong_unit_is_refused(
    kind, sim, stream, field, factor, says
):
    """The fusion stops on these units; the calibrations did not: a tumble's gyro in deg/s
    fitted a matrix of ≈ 1 with a bias of 0.41 "rad/s" (23 °/s) and wrote it; a
    magnetometer sphere in µT was "too little coverage" (0.91). Now the unit's fix, exit 2."""
    from navtool import api
    from navtool.errors import DataError

    rec = simulate(sim, seed=2)
    s = getattr(rec, stream)
    rec = replace(rec, **{stream: replace(s, **{field: np.asarray(getattr(s, field)) * factor})})
    with pytest.raises(DataError, match=says):
        api.calibrate(kind, rec)
    api.calibrate(kind, simulate(sim, seed=2))  # the same session in SI units calibrates


@pytest.mark.parametrize("seed", [3, 4])
def test_mounting_pitch_and_yaw_from_the_fused_drive(cli, tmp_path, seed):
    """Simulated drives that stop on 1-2 % grades: gravity at the stops put the mounting's
    pitch there (seed 3: -0.05°, seed 4: +0.29° for the true -1.0°). The fusion started from
    it pins pitch and yaw along the whole drive (the no-climb / no-sideslip constraints with
    GNSS): within 0.2° and 0.15°; the roll stays gravity's (nothing while driving tells it
    from the road's camber), said."""
    from scipy.spatial.transform import Rotation

    rec = simulate("drive", seed=seed, duration_s=300)
    true = Rotation.from_quat(sim_truth(rec)["mounting_xyzw"]).as_euler("xyz", degrees=True)
    p = write_recording(rec, tmp_path / "d.mcap")
    r = cli("calibrate", "mounting", p, "-o", tmp_path / "m.json")
    assert r.code == 0, r.err
    m = json.loads((tmp_path / "m.json").read_text())["mounting"]
    assert abs(m["rpy_gravity_accel_deg"][1] - true[1]) > 0.6  # the grade at the stops
    assert m["rpy_deg"][1] == pytest.approx(true[1], abs=0.2)
    assert m["rpy_deg"][2] == pytest.approx(true[2], abs=0.15)
    assert m["rpy_deg"][0] == m["rpy_gravity_accel_deg"][0]
    assert "pitch and yaw: the fusion" in m["pitch_yaw_from"] and "camber" in m["roll_from"]
