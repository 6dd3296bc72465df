"""Aircraft and omnidirectional odometry: a multirotor's bag (an IMU and its odometry's
body-frame twist, as ardrone_autonomy, a VIO or an optical-flow driver publish it) was read
as a car's — its forward speed alone, held by the no-sideslip constraint, so every sideways
leg and every climb was refused or flown forward. Now the twist's sideways and vertical
parts are measured velocities, the log says it is an aircraft's (its topics, its odometry's
climb, a specific force that turns with the IMU) and no ground vehicle's constraint or
check applies; the real ground logs stay ground vehicles."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from conftest import DATA, HUSKY, JACKAL, NEU, XIO, truth_rms

from navtool.io import read_recording
from navtool.nav import fuse
from navtool.nav.config import FuseConfig
from navtool.sim import simulate


def _rms3(res, rec, align: bool = False):
    """Horizontal RMS and the largest height error (m) against the simulator's truth, the
    start's offset taken out (a run without fixes starts from its own origin); ``align``:
    the path turned about the vertical onto the truth first (Umeyama 1991 without scale, as
    evo's APE aligns: without fixes or a magnetometer nothing says where north is)."""
    gt = rec.references["/ground_truth/odom"]
    sol = res.solutions["fused"]
    ref = np.stack([np.interp(sol.t_ns, gt.t_ns, gt.pos_n_m[:, k]) for k in range(3)], 1)
    p = sol.pos_n_m - sol.pos_n_m[0]
    ref = ref - ref[0]
    if align:
        u, _, vt = np.linalg.svd(ref[:, :2].T @ p[:, :2])
        p = np.c_[p[:, :2] @ (u @ vt).T, p[:, 2]]
    e = p - ref
    return float(np.sqrt(np.mean(np.sum(e[:, :2] ** 2, axis=1)))), float(np.abs(e[:, 2]).max())


def _write_flight_bag(
    path, rec, imu_topic: str, odom_topic: str, with_z: bool = True, height: bool = True
):
    """A ROS 1 bag as an aircraft's driver writes it: sensor_msgs/Imu and nav_msgs/Odometry
    (the pose's orientation and, with ``height``, its altimeter's height; the twist in the
    body frame ``base_link``, its z with ``with_z``)."""
    from rosbags.rosbag1 import Writer

    from navtool.io.codecs import ros_msgs as rm
    from navtool.io.codecs.typestore import typestore
    from navtool.io.writers.bag1 import _Bag1Out

    f = rm.MsgFactory(typestore())
    gt, w = rec.references["/ground_truth/odom"], rec.wheel
    q = np.stack([np.interp(w.t_ns, gt.t_ns, gt.quat_nb_xyzw[:, k]) for k in range(4)], 1)
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    with Writer(path) as bag:
        out = _Bag1Out(bag, typestore())
        out.write_many(imu_topic, rm.IMU, rm.imu_msgs(f, rec.imu))
        for i, t in enumerate(w.t_ns.tolist()):
            z = w.height_m[i] if height else 0.0
            pose = f.T["geometry_msgs/msg/Pose"](
                position=f.point((0, 0, z)), orientation=f.quat(q[i])
            )
            v = (w.speed_mps[i], w.vel_left_mps[i], w.vel_up_mps[i] if with_z else 0.0)
            tw = f.T["geometry_msgs/msg/Twist"](
                linear=f.vec3(v), angular=f.vec3((0, 0, w.yaw_rate_rps[i]))
            )
            cov = np.zeros(36)
            m = f.T[rm.ODOM](
                header=f.header(t, "odom"),
                child_frame_id="base_link",
                pose=f.T["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=cov),
                twist=f.T["geometry_msgs/msg/TwistWithCovariance"](twist=tw, covariance=cov),
            )
            out.write(odom_topic, rm.ODOM, t, m)


@pytest.fixture(scope="module")
def flight():
    return simulate("flight", seed=1, duration_s=120, n_outages=0)


def test_drone_odometry_bag_reads_its_sideways_and_vertical_velocity(tmp_path, flight):
    """The bag's twist moves sideways in the body frame (its direction is not the pose's
    heading: not a world-frame twist), read as measured; the log is an aircraft's by its
    odometry's climb; fused without GNSS the path follows the truth within decimetres. It
    was fused as a car: forward speed and the constraint, 9.3 m RMS and warnings of refused
    updates and overconfident constraints."""
    path = tmp_path / "flight.bag"
    _write_flight_bag(path, flight, "/imu", "/odom")
    r = read_recording(path)
    w = flight.wheel
    np.testing.assert_allclose(r.wheel.vel_left_mps, w.vel_left_mps, atol=1e-6)
    np.testing.assert_allclose(r.wheel.vel_up_mps, w.vel_up_mps, atol=1e-6)
    assert any("vehicle's own frame" in n for n in r.provenance["notes"])
    res = fuse(replace(r, references=flight.references))
    assert any('kind = "drone"' in x and "moves vertically" in x for x in res.warnings)
    rms, dz = _rms3(res, flight, align=True)
    assert rms < 0.5 and dz < 0.5  # (measured 0.09 m, 0.15 m; path ~90 m, climbs to 7.8 m)
    assert res.counts["wheel"]["rejected"] == 0 and res.counts["nhc"]["rejected"] == 0
    # no ground vehicle's checks (the climb "steeper than any road", the tilt)
    assert not any("any road" in x or "ground_vehicle_tilt" in x for x in res.warnings)
    # the car it was fused as: the constraint fights every sideways leg and climb
    cfg = FuseConfig()
    cfg = replace(cfg, vehicle=replace(cfg.vehicle, kind="car"))
    fwd = replace(flight, gnss=None, wheel=replace(w, vel_left_mps=None, vel_up_mps=None))
    assert _rms3(fuse(fwd, cfg), flight, align=True)[0] > 3 * rms


def test_aircraft_from_its_driver_topic_or_its_imu_and_the_height_said(tmp_path, flight):
    """Without a vertical velocity the odometry says nothing of the height: the kind from the
    driver's topic (ardrone_autonomy's), else from the IMU alone (the specific force turns
    with the body: thrust), and the unaided height said — it drifts metres in a minute."""
    for imu_topic, odom_topic, why in (
        ("/ardrone/imu", "/ardrone/odometry", "aircraft driver's ('ardrone')"),
        ("/imu", "/odom", "specific force turns with the IMU"),
    ):
        path = tmp_path / f"{odom_topic.strip('/').replace('/', '_')}.bag"
        _write_flight_bag(path, flight, imu_topic, odom_topic, with_z=False, height=False)
        r = read_recording(path)
        assert r.wheel.vel_up_mps is None and r.wheel.vel_left_mps is not None
        res = fuse(r)
        assert any(why in x and 'kind = "drone"' in x for x in res.warnings), why
        assert any("height of the drone is the IMU's alone" in x for x in res.warnings)


def test_drone_height_from_its_odometry_altimeter(tmp_path, flight):
    """ardrone_autonomy's odometry: the body's vx, vy, no vz, and the sonar's altitude as
    its pose's z. The height follows the altimeter (its own origin tied to the state's at
    the first sample), said nothing of as unaided; it was the IMU's alone, 4.2 m below the
    take-off after a 2 min flight."""
    path = tmp_path / "ardrone.bag"
    _write_flight_bag(path, flight, "/ardrone/imu", "/ardrone/odometry", with_z=False)
    r = read_recording(path)
    assert r.wheel.vel_up_mps is None
    np.testing.assert_allclose(r.wheel.height_m, flight.wheel.height_m, atol=1e-9)
    res = fuse(replace(r, references=flight.references))
    assert not any("IMU's alone" in x for x in res.warnings)
    assert res.counts["height"]["used"] > 0.9 * len(flight.wheel) / 2  # (its 10 Hz epochs)
    rms, dz = _rms3(res, flight, align=True)
    assert dz < 0.5 and rms < 0.5  # (the altimeter's σ 5 cm; unaided: 4.2 m)


def test_slow_drone_with_fixes_is_not_refused_for_its_odometry_scale(flight):
    """The wheel-scale check took chords the fixes' noise had lengthened: a drone's 0.5–3 m/s
    legs under 2 m fixes read 0.47× the GNSS (exit 2 on a right odometry). Chosen by the
    odometry's distance: fused, within the fixes' accuracy."""
    rec = simulate("flight", seed=2, duration_s=120, n_outages=0)
    res = fuse(rec)
    rms, _ = _rms3(res, rec)
    assert rms < 0.5  # (measured 0.22 m)


def _kind_of(rec):
    from navtool.nav.kind import aerial_evidence

    return aerial_evidence(rec)


@pytest.mark.parametrize("path", [HUSKY, JACKAL, NEU, XIO, DATA / "css_canedge_car_mf4"])
def test_real_ground_and_hand_logs_are_not_aircraft(path):
    """The specific force of a ground vehicle or a hand turns against the body (ratio 0.9–16
    on these logs, 0.2–0.3 on the simulated flights with rotor vibration): none is taken for
    an aircraft."""
    assert _kind_of(read_recording(path)) is None


@pytest.mark.parametrize("kind", ["drive", "lot"])
def test_simulated_ground_vehicles_are_not_aircraft(kind):
    assert _kind_of(simulate(kind, seed=1, duration_s=200, profile="consumer")) is None


def test_mavros_bag_takes_the_sensors_not_the_autopilots_estimates(tmp_path):
    """A drone recorded through MAVROS: the IMU on /mavros/imu/data_raw beside the FCU's
    /mavros/imu/data, the receiver's fixes on /mavros/global_position/raw/fix beside the
    FCU's fused /mavros/global_position/global, the FCU's /mavros/local_position/odom. It
    was "several gnss topics; choose one"; and chosen, the FCU's odometry would have been
    the wheels (the solution following the autopilot's). Now the sensors, each choice said;
    the kind from MAVROS."""
    from rosbags.rosbag1 import Writer
    from scipy.spatial.transform import Rotation

    from navtool.io.codecs import ros_msgs as rm
    from navtool.io.codecs.typestore import typestore
    from navtool.io.writers.bag1 import _Bag1Out

    rec = simulate("flight", seed=3, duration_s=120, n_outages=0)
    gt, g = rec.references["/ground_truth/odom"], rec.gnss
    f = rm.MsgFactory(typestore())
    path = tmp_path / "mavros.bag"
    with Writer(path) as bag:
        out = _Bag1Out(bag, typestore())
        out.write_many("/mavros/imu/data_raw", rm.IMU, rm.imu_msgs(f, rec.imu))
        fcu = replace(rec.imu, quat_nb_xyzw=np.tile([0.0, 0, 0, 1], (len(rec.imu), 1)))
        out.write_many("/mavros/imu/data", rm.IMU, rm.imu_msgs(f, fcu))
        out.write_many("/mavros/imu/mag", rm.MAG, rm.mag_msgs(f, rec.mag))
        for topic, off in (("/mavros/global_position/raw/fix", 0.0),
                           ("/mavros/global_position/global", 30.0)):  # fmt: skip
            items = [(t, m) for tp, ty, t, m in rm.gnss_msgs(f, g) if ty == rm.NAVSATFIX]
            lat = g.lat_deg + off / 111e3  # (the FCU's: another place, to tell them apart)
            for i, (t, _) in enumerate(items):
                m = rm.navsatfix(f, t, "gps", lat[i], g.lon_deg[i], g.alt_m[i],
                                 g.pos_cov_m2[i], 0)  # fmt: skip
                out.write(topic, rm.NAVSATFIX, t, m)
        r_bn = Rotation.from_quat(gt.quat_nb_xyzw).inv().as_matrix()
        for i in range(len(gt)):
            m = rm.odometry_msg(f, gt, i, r_bn[i] @ gt.vel_n_mps[i], r_bn[i], "base_link", "map")
            out.write("/mavros/local_position/odom", rm.ODOM, int(gt.t_ns[i]), m)
    r = read_recording(path)
    assert r.imu.topic == "/mavros/imu/data_raw" and r.gnss.topic.endswith("raw/fix")
    assert r.wheel is None
    notes = " ".join(r.provenance["notes"])
    assert "/mavros/global_position/global" in notes and "local_position/odom" in notes
    np.testing.assert_allclose(r.gnss.lat_deg, g.lat_deg, atol=1e-9)
    res = fuse(r)
    assert any("aircraft driver's ('mavros')" in x for x in res.warnings)
    # as good as its own streams fused without the odometry (the bag has none)
    own = fuse(replace(rec, wheel=None))
    assert truth_rms(res, rec) < 1.2 * truth_rms(own, rec) + 0.1


def test_drone_fixes_and_imu_with_its_rotor_vibration_measured():
    """A multirotor's IMU shakes in flight (0.8 m/s², 0.03 rad/s RMS in the simulator, none
    on the ground): with the profile's noise its fixes were refused as "the IMU is worse than
    it says" and the path 1.5–4.6 m off its 2 m fixes; the vibration is measured from the
    samples' first differences while moving, said, and the path is within the fixes'
    accuracy."""
    rec = simulate("flight", seed=2, duration_s=120, n_outages=0)
    res = fuse(replace(rec, wheel=None))
    said = [x for x in res.warnings if "shakes in flight" in x]
    assert said and "accel 0.79 m/s²" in said[0]
    assert truth_rms(res, rec) < 1.6  # (measured 0.91 m; 4.55 m with the profile's noise)
    assert res.counts["gnss"]["rejected"] <= 5


def test_drone_without_magnetometer_opens_its_unknown_heading():
    """Fixes, an IMU, no magnetometer: an aircraft's track is not its heading, so nothing
    says it at the start. It was held at the start's guess with σ 0.01° (2.3–3.3 m RMS on
    2 m fixes); now opened (σ 30°) for the accelerations against the fixes to correct, and
    said."""
    rec = simulate("flight", seed=2, duration_s=120, n_outages=0)
    res = fuse(replace(rec, wheel=None, mag=None))
    assert any("heading at the start is unknown" in x for x in res.warnings)
    assert truth_rms(res, rec) < 1.5  # (measured 0.92 m; 3.26 m held)


def test_drone_barometer_holds_its_height(tmp_path, cli):
    """A drone's barometer (sensor_msgs/FluidPressure on /baro in navtool's MCAP, as
    MAVROS' static_pressure) is its altimeter when its odometry has none: the height from
    the pressure's change (U.S. Standard Atmosphere) within decimetres of the truth; from
    the fixes' heights alone 0.4–0.8 m RMS."""
    out = tmp_path / "fl.mcap"
    assert cli("simulate", "flight", "-o", out, "--seed", "3", "--duration", "120").code == 0
    r = read_recording(out)
    assert r.baro is not None and r.baro.topic == "/baro"
    rec = replace(r, wheel=None)
    res = fuse(rec)
    assert res.counts["height"]["used"] > 1000
    gt = r.references["/ground_truth/odom"]

    def z_rms(res):
        sol = res.solutions["fused"]
        ez = sol.pos_n_m[:, 2] - np.interp(sol.t_ns, gt.t_ns, gt.pos_n_m[:, 2])
        return float(np.sqrt(np.mean((ez - np.median(ez)) ** 2)))

    assert z_rms(res) < 0.3  # (measured 0.05 m)
    assert z_rms(fuse(replace(rec, baro=None))) > 2 * z_rms(res)


def test_simulated_flight_mcap_keeps_the_altimeter(tmp_path, cli):
    """``navtool simulate flight`` writes the odometry as nav_msgs/Odometry on /wheel/odom
    (the twist's three components, the altimeter as the pose's z): read back whole, fused
    with the height update."""
    out = tmp_path / "fl.mcap"
    assert cli("simulate", "flight", "-o", out, "--seed", "3", "--duration", "60").code == 0
    r = read_recording(out)
    assert r.wheel.topic == "/wheel/odom" and r.wheel.height_m is not None
    assert r.wheel.vel_left_mps is not None and r.wheel.vel_up_mps is not None
    res = fuse(r)
    assert res.counts["height"]["used"] > 500
    # the altimeter's origin set on the fixes' vertical (their median difference), not tied
    # to the start's one fix: its absolute height (tied there: 1.5 m RMS)
    gt = r.references["/ground_truth/odom"]
    sol = res.solutions["fused"]
    ez = sol.pos_n_m[:, 2] - np.interp(sol.t_ns, gt.t_ns, gt.pos_n_m[:, 2])
    assert np.sqrt(np.mean(ez**2)) < 0.5  # (measured 0.05 m)


def test_omnidirectional_base_fuses_its_sideways_velocity():
    """A mecanum-wheeled base (``navtool simulate omni``): legs in any direction of the body
    on flat ground, its odometry's twist with the sideways velocity. A ground vehicle still
    (no aircraft evidence: its body stays level), the measured sideways velocity takes the
    place of the constraint's zero: without GNSS 0.19 m RMS over its 2 min; as a car's
    forward speed with the constraint 1.45 m."""
    from navtool.nav.kind import aerial_evidence

    rec = simulate("omni", seed=1, duration_s=120, n_outages=0)
    assert aerial_evidence(rec) is None and rec.wheel.vel_up_mps is None
    res = fuse(replace(rec, gnss=None))
    rms, dz = _rms3(res, rec)
    assert rms < 0.5 and dz < 0.3
    fwd = replace(rec, gnss=None, wheel=replace(rec.wheel, vel_left_mps=None))
    assert _rms3(fuse(fwd), rec)[0] > 3 * rms


def test_altimeter_reset_is_re_tied_not_forced(flight):
    """An odometry whose height resets mid-flight (a VIO re-initialised: −5 m from 60 s on)
    is tied to the state's height again after ten refused samples, not forced onto it: the
    height stays within decimetres of the truth."""
    w = flight.wheel
    t = (w.t_ns - w.t_ns[0]) * 1e-9
    h = np.where(t > 60.0, w.height_m - 5.0, w.height_m)
    rec = replace(flight, gnss=None, wheel=replace(w, height_m=h))
    res = fuse(rec)
    _, dz = _rms3(res, flight)
    assert dz < 0.5  # (forced after ten refusals, the reset would pull it 5 m)


def test_calibrate_mounting_of_an_aircraft_says_there_is_none(tmp_path, cli):
    """A ground vehicle's mounting (gravity at rest, the forward acceleration along the
    speed) asked of a drone's log was "the IMU's acceleration does not follow the wheel
    speed's … slip or a noisy wheel speed": now the log is named an aircraft's, exit 2."""
    out = tmp_path / "fl.mcap"
    assert cli("simulate", "flight", "-o", out, "--seed", "2", "--duration", "60").code == 0
    r = cli("calibrate", "mounting", out, "-o", tmp_path / "m.json")
    assert r.code == 2 and "Traceback" not in r.err
    assert "aircraft's" in r.err and "no vehicle mounting to calibrate" in r.err
    assert not (tmp_path / "m.json").exists()
