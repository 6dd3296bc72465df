"""An IMU in any orientation (a phone on the dashboard, in a cradle, landscape; a module on
its side or upside down) on a car without wheel speed and with positions only (GPX, GGA
without RMC, a .pos without velocity): the mounting is measured from the log and the drive
fused to the fixes' level, its heading the vehicle's; the causal filter too."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from navtool.model import replace
from navtool.nav import fuse
from navtool.sim import simulate
from navtool.sim.profiles import CONSUMER


def _drive(seed: int):
    rec = simulate("drive", seed=seed, duration_s=120, n_outages=0, profile=CONSUMER)
    return replace(rec, wheel=None, gnss=replace(rec.gnss, vel_n_mps=None, vel_cov_m2ps2=None))


def _mounted(rec, rpy_deg):
    """``rec`` with its IMU and magnetometer turned so that the IMU→vehicle rotation is
    ``rpy_deg`` (xyz Euler)."""
    r_bi = Rotation.from_euler("xyz", rpy_deg, degrees=True).as_matrix().T  # vehicle → IMU
    imu = replace(
        rec.imu,
        accel_b_mps2=np.asarray(rec.imu.accel_b_mps2) @ r_bi.T,
        gyro_b_rps=np.asarray(rec.imu.gyro_b_rps) @ r_bi.T,
    )
    if rec.mag is None:
        return replace(rec, imu=imu)
    mag = replace(rec.mag, field_b_T=np.asarray(rec.mag.field_b_T) @ r_bi.T)
    return replace(rec, imu=imu, mag=mag)


def _errors(rec, sol):
    gt = rec.references["/ground_truth/odom"]
    ref = np.stack([np.interp(sol.t_ns, gt.t_ns, gt.pos_n_m[:, i]) for i in range(2)], 1)
    rms = float(np.sqrt(np.mean(np.sum((sol.pos_n_m[:, :2] - ref) ** 2, axis=1))))
    yaw_t = np.unwrap(Rotation.from_quat(gt.quat_nb_xyzw).as_euler("xyz")[:, 2])
    fwd = Rotation.from_quat(sol.quat_nb_xyzw).apply([1.0, 0.0, 0.0])
    d = np.arctan2(fwd[:, 1], fwd[:, 0]) - np.interp(sol.t_ns, gt.t_ns, yaw_t)
    return rms, float(np.percentile(np.abs(np.degrees(np.angle(np.exp(1j * d)))), 90))


@pytest.mark.parametrize(
    "rpy",
    [
        (0, 0, 135),  # a module turned on the tunnel
        (0, -90, 90),  # a phone in landscape, screen backwards
        (45, 20, 70),  # anyhow
        (180, 0, 90),  # upside down, sideways
    ],
)
def test_any_mounting_positions_only(rpy):
    """Before: the forward axis was assumed the IMU's x (0.2 s chords of 2 m fixes gave the
    speed to 4 m/s, too noisy to find it) and the turns' centripetal direction, fitted on an
    axis carrying the speed changes, was believed at −30° ± 70°: 40–135 m RMS, heading
    15–180° off. Now ±1 s chords find the mounting: 1.2–1.6 m (fixes: 2.1 m)."""
    rec = _mounted(_drive(3), rpy)
    res = fuse(rec)
    rms, head = _errors(rec, res.solutions["fused"])
    assert rms < 2.0 and head < 1.0, (rms, head)
    rms_f, head_f = _errors(rec, res.solutions["filter"])
    assert rms_f < 4.0 and head_f < 3.0, (rms_f, head_f)


def test_causal_filter_of_a_smoothed_run_falls_back_to_a_loose_model():
    """The causal filter of a smoothed run starts wide (4 °/s gyro bias) and, with the
    smoother's model, refused 389 of 600 fixes: 730 m RMS, 2.5 km at its worst. Like a
    --no-smooth run it now takes the looser IMU model, said."""
    rec = _drive(4)
    res = fuse(rec)
    rms, _ = _errors(rec, res.solutions["filter"])
    assert rms < 8.0, rms
    assert any("causal filter refused or down-weighted" in w for w in res.warnings)
    rms_s, _ = _errors(rec, res.solutions["fused"])
    assert rms_s < 2.0, rms_s


@pytest.mark.parametrize("rpy", [(30, 0, 0), (0, -45, 0), (170, 10, 0)])
def test_a_still_sensor_reports_its_own_tilt(rpy):
    """A sensor at rest throughout, tilted (a tilt table, a bench): below 30° its tilt was the
    attitude and the self-check called it diverged ('ground vehicle tilt'); beyond, the
    mounting screen took it for a mounting and reported level. At rest no vehicle's level is
    observable: the attitude is the IMU's own, consistently, said; no check fails."""
    rec0 = simulate("static", seed=2, duration_s=120, profile=CONSUMER)
    rec = _mounted(replace(rec0, mag=None), rpy)
    res = fuse(rec)
    sol = res.solutions["fused"]
    r_true = Rotation.from_euler("xyz", rpy, degrees=True).inv()  # the IMU's attitude (level)
    tilt = lambda r: np.degrees(np.arccos(np.clip(r.apply([0, 0, 1.0])[..., 2], -1, 1)))  # noqa: E731
    got = tilt(Rotation.from_quat(sol.quat_nb_xyzw))
    assert np.abs(got - tilt(r_true)).max() < 1.5, (got.max(), tilt(r_true))
    assert any("the attitude is the IMU's own" in w for w in res.warnings)
    assert not any("the IMU is mounted" in w or "self-check" in w for w in res.warnings)


@pytest.mark.parametrize("vel", [None, 0.3])
@pytest.mark.parametrize("mistake", ["swapped", "west"])
def test_a_mirrored_gnss_track_is_named(mistake, vel):
    """Latitude and longitude swapped in a mapping, or west longitudes without their minus:
    the track is a mirror image. Fused as it came: 90 of 120 fixes refused, lever arms 5 m
    and the mounting 12° off, a dozen warnings none naming it. With the receiver's velocity
    the track turns against it (named as the track's mirror image); without, against the
    gyro (named, the track given as the other possibility). One line, exit 2."""
    from navtool.errors import DataError
    from navtool.model import Origin

    rec = simulate("drive", seed=3, duration_s=300, n_outages=0, gnss_vel_sigma_mps=vel)
    g = rec.gnss
    if mistake == "swapped":
        g = replace(g, lat_deg=np.asarray(g.lon_deg).copy(), lon_deg=np.asarray(g.lat_deg).copy())
    else:
        g = replace(g, lon_deg=-np.asarray(g.lon_deg))
    origin = Origin(float(g.lat_deg[0]), float(g.lon_deg[0]), float(g.alt_m[0]))
    bad = replace(rec, gnss=g, origin=origin, references={})
    says = "turns against the receiver's own velocity" if vel else "GNSS track is a mirror"
    with pytest.raises(DataError, match=says):
        fuse(bad)


@pytest.mark.parametrize("yaw", [90.0, -45.0])
def test_turned_imu_on_a_straight_drive_with_coarse_fixes(yaw):
    """A straight simulated 2 min drive (seed 1), no wheels, 1 Hz 2 m fixes without
    velocity, the IMU turned about the vertical: the fixes' speed change correlates only
    0.48 with the IMU's forward force (their noise), while its straight stretches agree on the
    yaw to 0.6°; refused at a correlation of 0.7, the turn went unseen (the axes check has no
    turns to tell it by) and the drive was fused 51 m off. Now the stretches' agreement is
    the evidence: the yaw within 1°, the drive within 1.5 m."""
    from navtool.geodesy import enu_to_geodetic, geodetic_to_enu
    from navtool.nav.mounting import mounting
    from navtool.sim.profiles import Vehicle

    rec = simulate("drive", seed=1, duration_s=120, n_outages=1,
                   vehicle=Vehicle(imu_mounting_rpy_deg=(0.0, 0.0, yaw)))  # fmt: skip
    rec = replace(rec, wheel=None)
    m = mounting(rec)
    assert abs((m["rpy_deg"][2] - yaw + 180) % 360 - 180) < 1.0
    assert m["accel_correlation"] < 0.7 and m["yaw_sigma_deg"] < 5.0
    res = fuse(rec)
    gt = rec.references["/ground_truth/odom"]
    sol = res.solutions["fused"]
    pos = geodetic_to_enu(*enu_to_geodetic(sol.pos_n_m, rec.origin), rec.origin)
    ref = np.stack([np.interp(sol.t_ns, gt.t_ns, gt.pos_n_m[:, i]) for i in range(2)], 1)
    assert np.sqrt(np.mean(np.sum((pos[:, :2] - ref) ** 2, axis=1))) < 1.5


@pytest.mark.parametrize(
    "k, says",
    [(3.6, r"3\.[5-7]\d× the fixes' own speed: km/h read as m/s"),
     (1.944, r"1\.9\d× the fixes' own speed: knots read as m/s"),
     (-1.0, "points against the fixes' track")],
)  # fmt: skip
def test_a_gnss_velocity_in_the_wrong_unit_or_sign_is_named(k, says):
    """The receiver's velocity in km/h or knots (NMEA's RMC speed) read as m/s, or with its
    sign lost: fused as it came (km/h: 93 of 130 fixes refused, 260 m off, every self-check
    failed naming wheels and IMU). Against the fixes' own track: one line, exit 2; the
    right velocity fuses."""
    from navtool.errors import DataError

    rec = simulate("drive", seed=2, duration_s=180, n_outages=0, gnss_vel_sigma_mps=0.1)
    g = rec.gnss
    assert g.vel_n_mps is not None
    fuse(rec)  # the right velocity: no error
    with pytest.raises(DataError, match=says):
        fuse(replace(rec, gnss=replace(g, vel_n_mps=np.asarray(g.vel_n_mps) * k)))


def test_gnss_velocity_switched_off_drops_a_fix_rows_own(tmp_path, cli):
    """``--topic gnss_vel=none`` (the error's advice) leaves out a velocity carried in the
    fixes' own rows (a CSV's vel columns), not only a separate velocity topic."""
    rec = simulate("drive", seed=2, duration_s=120, n_outages=0, gnss_vel_sigma_mps=0.1)
    g = rec.gnss
    bad = replace(rec, gnss=replace(g, vel_n_mps=np.asarray(g.vel_n_mps) * 3.6))
    bad.frame("gnss").to_csv(tmp_path / "gps.csv", index=False)
    bad.frame("imu").to_csv(tmp_path / "imu.csv", index=False)
    files = (tmp_path / "imu.csv", tmp_path / "gps.csv")
    r = cli("fuse", *files, "-o", tmp_path / "a.mcap")
    assert r.code == 2 and "km/h read as m/s" in r.err, r.err
    r = cli("fuse", *files, "--topic", "gnss_vel=none", "-o", tmp_path / "b.mcap")
    assert r.code == 0, r.err


@pytest.mark.parametrize(
    "accel, gyro", [((1, 1, 1), (1, 1, -1)), ((1, -1, -1), (1, 1, 1))], ids=["gyro-z", "accel-frd"]
)
def test_a_mirrored_gyro_is_not_taken_for_a_steering_sign(accel, gyro):
    """Steering and gyro turning opposite ways: the steering's sign was flipped whatever
    the cause. With the gyro's z negated, or the accelerometer FRD beside a FLU gyro (seed
    2: its turns inside GNSS outages, where the course check sees none), that fused 407-451
    m off, every check failed, the steering blamed. The turns' centripetal force sides with
    the steering: the gyro named, one line, exit 2; a steering really mirrored is still
    flipped (``test_nav``), and the IMU all FRD fuses."""
    from navtool.errors import DataError

    rec = simulate("drive", seed=2, duration_s=180.0)
    i = rec.imu
    bad = replace(rec, imu=replace(i, accel_b_mps2=np.asarray(i.accel_b_mps2) * accel,
                                   gyro_b_rps=np.asarray(i.gyro_b_rps) * gyro))  # fmt: skip
    with pytest.raises(DataError, match="the gyro turns against both the steering and the"):
        fuse(bad)
    f = (1, -1, -1)  # a device all FRD: accelerometer, gyro and magnetometer
    frd = replace(rec, imu=replace(i, accel_b_mps2=np.asarray(i.accel_b_mps2) * f,
                                   gyro_b_rps=np.asarray(i.gyro_b_rps) * f),
                  mag=replace(rec.mag, field_b_T=np.asarray(rec.mag.field_b_T) * f))  # fmt: skip
    assert fuse(frd).checks["fused"]["verdict"] == "pass"


@pytest.mark.parametrize("seed", [2, 3])
def test_a_steering_in_radians_declared_degrees_is_named(seed):
    """A steering angle in rad declared deg (its values 1/57.3): the gyro turns ~57× what the
    steering says, which was taken for a gyro in deg/s ('map the gyro as deg/s', the right
    gyro). The centripetal force agrees with the gyro (slope 1.05-1.07): the steering
    named; a gyro really in deg/s is still named as such."""
    from navtool.errors import DataError

    rec = simulate("drive", seed=seed, duration_s=180.0)
    w, i = rec.wheel, rec.imu
    bad = replace(rec, wheel=replace(w, steering_rad=np.asarray(w.steering_rad) / 57.2958))
    with pytest.raises(DataError, match="the steering angle is in radians read as degrees"):
        fuse(bad)
    bad = replace(rec, imu=replace(i, gyro_b_rps=np.asarray(i.gyro_b_rps) * 57.2958))
    with pytest.raises(DataError, match="angular velocity looks like deg/s"):
        fuse(bad)


@pytest.mark.parametrize("swap", ["frd", "xy"])
def test_a_mirrored_magnetometer_is_named(swap):
    """A magnetometer whose axes are mirrored against the IMU's (FRD beside a FLU IMU, or x
    and y swapped): without GNSS its heading steered the drive 1051-1263 m off, the fused
    verdict passing. Its heading turns against the gyro (slope -0.93 / -0.95): one line,
    exit 2; the right magnetometer fuses (2.1 m)."""
    from navtool.errors import DataError

    rec = replace(simulate("drive", seed=2, duration_s=180.0), gnss=None)
    f = np.asarray(rec.mag.field_b_T)
    bad = f * (1, -1, -1) if swap == "frd" else f[:, [1, 0, 2]]
    with pytest.raises(DataError, match="magnetometer's heading turns against the gyro"):
        fuse(replace(rec, mag=replace(rec.mag, field_b_T=bad)))
    assert fuse(rec).checks["fused"]["verdict"] == "pass"
