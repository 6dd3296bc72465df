"""CSV logs without a mapping: the columns read from their own names when they say quantity,
axis and unit (navtool's own frames written out, loggers' exports); refused, naming what is
missing, when they do not."""

from __future__ import annotations

import csv
import warnings
from pathlib import Path

import numpy as np
import pytest
from conftest import DATA, HUSKY, XIO

import navtool
from navtool.io.readers.csv_infer import _parse, infer_csv_map

RTK = DATA / "rtklib_car_rtk_half1"


@pytest.mark.parametrize(
    "name, want",
    [
        ("accel_x_mps2", ("accel", "x", "m/s^2")),
        ("acc_z_g", ("accel", "z", "g")),
        ("Accelerometer Y (g)", ("accel", "y", "g")),
        ("gyro_x_dps", ("gyro", "x", "deg/s")),
        ("gyro_y_rps", ("gyro", "y", "rad/s")),
        ("angular_velocity_z [rad/s]", ("gyro", "z", "rad/s")),
        ("field_x_T", ("mag", "x", "T")),
        ("Magnetometer Z (uT)", ("mag", "z", "uT")),
        ("t_s", ("time", "", "s")),
        ("stamp_ns", ("time", "", "ns")),
        ("Time (s)", ("time", "", "s")),
        ("gps_tow_s", ("tow", "", "s")),
        ("speed_kmh", ("speed", "", "km/h")),
        ("steering_deg", ("steering", "", "deg")),
        ("sigma_e_m", ("sigma", "e", "m")),
        # ROS messages written out: the message defines the unit (REP-103)
        ("field.linear_acceleration.x", ("accel", "x", "m/s^2")),
        ("/imu/data/angular_velocity/z", ("gyro", "z", "rad/s")),
        ("magnetic_field_y", ("mag", "y", "T")),
        ("/odom/twist/twist/linear/x", ("odom_vel", "x", "m/s")),
        ("%time", ("time", "", "ns")),  # rostopic echo -p: integer ns
        ("field.header.stamp", ("time", "", "ns")),
        ("__time", ("time", "", "s")),  # PlotJuggler: float s
        ("/fix/latitude", ("lat", "", "deg")),
        ("AccX (m/s^2)", ("accel", "x", "m/s^2")),  # axis run into the name
        ("GyroZ (deg/sec)", ("gyro", "z", "deg/s")),
        ("MagY (μT)", ("mag", "y", "uT")),  # Greek mu as well as the micro sign
        # the ASL dataset format (EuRoC MAV, TUM-VI, Kalibr)
        ("#timestamp [ns]", ("time", "", "ns")),
        ("w_RS_S_x [rad s^-1]", ("gyro", "x", "rad/s")),
        ("a_RS_S_z [m s^-2]", ("accel", "z", "m/s^2")),
        ("tx_s", None),  # not a time "t" along x
        ("max", None),
        ("acc_x", ("accel", "x", None)),  # no unit: never guessed
        ("acc_x_furlongs", None),
        ("temperature_c", None),
        # a microcontroller's print, phyphox's export
        ("ax", ("accel", "x", None)),
        ("gz", ("gyro", "z", None)),
        ("mx", ("mag", "x", None)),
        ("Latitude (°)", ("lat", "", "deg")),
        ("Horizontal Accuracy (m)", ("sigma", "e", "m")),
        ("Vertical Accuracy (m)", ("sigma", "u", "m")),
        ("datetime", ("time", "", None)),
    ],
)
def test_column_names(name, want):
    assert _parse(name) == want


def test_unitless_or_clockless_headers_are_refused_naming_the_columns(cli, tmp_path):
    m, why = infer_csv_map(["time_s", "acc_x", "acc_y", "acc_z", "gx", "gy", "gz"])
    assert m is None and "acc_x, acc_y, acc_z" in why
    m, why = infer_csv_map(["time", "acc_x_g", "acc_y_g", "acc_z_g"])  # a time without unit
    assert m is None and "time column" in why
    imu = ["t_s", "acc_x_g", "acc_y_g", "acc_z_g", "gyro_x_dps", "gyro_y_dps", "gyro_z_dps"]
    m, said = infer_csv_map([*imu, "speed"])  # a speed without unit: left out, and said
    assert "wheel" not in m and "imu" in m and "left out for want of a unit: speed" in said
    ts = ["timestamp", *imu[1:]]
    m, why = infer_csv_map(ts, ["12.5", "0", "0", "1", "0", "0", "0"])  # from the start: no
    assert m is None and "time column" in why
    for v, unit in (("1703376000.25", "s"), ("1703376000250", "ms"), ("1703376000250000000", "ns")):
        m, said = infer_csv_map(ts, [v, "0", "0", "1", "0", "0", "0"])  # plainly Unix time: yes
        assert m["time"] == {"column": "timestamp", "unit": unit} and "Unix time" in said
        assert "left out" not in said
    p = tmp_path / "imu.csv"
    p.write_text("t,ax,ay,az,gx,gy,gz\n0,0,0,9.8,0,0,0\n")
    r = cli("fuse", p, "-o", tmp_path / "o.mcap")
    assert r.code == 2 and str(p) in r.err and "--mapping" in r.err and "rtklib_car" in r.err
    assert "Traceback" not in r.err and len(r.err.strip().splitlines()) == 1
    assert not (tmp_path / "o.mcap").exists()


def test_navtool_frames_written_to_csv_read_back_and_fuse_alike(tmp_path):
    """The sample drive's streams as ``rec.frame(...).to_csv`` writes them: read back without
    a mapping, the same samples, and the same fused path (its ENU origin aside)."""
    rec = navtool.load(["sample_logs/drive.mcap"])
    paths = []
    for s in ("imu", "gnss", "wheel", "mag"):
        paths.append(tmp_path / f"{s}.csv")
        rec.frame(s).to_csv(paths[-1], index=False)
    back = navtool.load(paths)
    assert back.t0_ns == rec.t0_ns  # stamp_ns kept the log's clock, not t_s from its start
    np.testing.assert_array_equal(back.imu.t_ns, rec.imu.t_ns)
    np.testing.assert_allclose(back.imu.accel_b_mps2, rec.imu.accel_b_mps2, atol=1e-12)
    np.testing.assert_allclose(back.wheel.steering_rad, rec.wheel.steering_rad, atol=1e-12)
    fix = np.isfinite(rec.gnss.lat_deg)  # the no-fix rows are empty in the CSV
    np.testing.assert_array_equal(back.gnss.num_sats, rec.gnss.num_sats[fix])
    np.testing.assert_allclose(back.gnss.pos_cov_m2, rec.gnss.pos_cov_m2[fix], rtol=1e-9)
    assert any("no --mapping" in n and "imu.csv" in n for n in back.provenance["notes"])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        a, b = navtool.fuse(rec), navtool.fuse(back)
    d = a.solutions["fused"].pos_n_m - b.solutions["fused"].pos_n_m
    assert np.abs(d - d.mean(axis=0)).max() < 0.01  # m; the origins differ by a constant


def test_real_exports_read_as_their_mappings_do():
    """The RTK car's IMU CSV (gps_week, gps_tow_s, acc_x_g, gyro_x_dps) and x-io's CSV
    ('Time (s)', 'Accelerometer X (g)', a magnetometer held between its ~10 Hz updates):
    without a mapping, what their built-in mappings read."""
    for path, name in ((RTK / "imu_gpst.csv", "rtklib_car"), (XIO, "xio")):
        want, got = navtool.load([path], mapping=name), navtool.load([path])
        np.testing.assert_array_equal(got.imu.t_ns, want.imu.t_ns)
        np.testing.assert_allclose(got.imu.accel_b_mps2, want.imu.accel_b_mps2, atol=1e-12)
        np.testing.assert_allclose(got.imu.gyro_b_rps, want.imu.gyro_b_rps, atol=1e-12)
    assert len(got.mag) == len(want.mag) == 2669  # copies dropped, as held = true does


def test_a_ros2_export_with_a_clock_per_sensor():
    """The NEU car's CSV (a ROS 2 bag exported to one table: timestamp_sec_imu / _gps +
    nanosec, sensor_msgs field names, a VN-100 in FRD axes): without a mapping each sensor on
    its own clock, in its message's units; the FRD axes are left to the mounting the fusion
    finds (180° in roll), and the fused path is the built-in mapping's to a tenth of the
    fixes' scatter about it (4.7 m RMS): the mounting found is the flip to 0.2°, its yaw
    5.8° off at the start, so the two runs start from different IMU headings."""
    neu = DATA / "neu_car_circles_vn100_csv" / "data_going_in_circles.csv"
    want, got = navtool.load([neu], mapping="neu_vn100"), navtool.load([neu])
    for s in ("imu", "mag", "gnss"):
        np.testing.assert_array_equal(got.streams()[s].t_ns, want.streams()[s].t_ns)
    frd = np.array([1.0, -1.0, -1.0])
    np.testing.assert_allclose(got.imu.accel_b_mps2 * frd, want.imu.accel_b_mps2, atol=1e-12)
    np.testing.assert_allclose(got.mag.field_b_T * frd, want.mag.field_b_T, atol=1e-15)
    assert got.imu.quat_nb_xyzw is None  # a bare orientation_x … may be NED: not taken
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        a, b = navtool.fuse(want), navtool.fuse(got)
    d = (a.solutions["fused"].pos_n_m - b.solutions["fused"].pos_n_m)[:, :2]
    assert np.sqrt(np.mean(d**2)) < 0.6 and np.abs(d).max() < 1.5  # m
    assert b.checks["fused"]["verdict"] == a.checks["fused"]["verdict"] == "pass"


def _rostopic_csv(bag: Path, topic: str, path: Path) -> None:
    """``rostopic echo -p``'s CSV of one topic: ``%time`` (arrival, ns), the message's fields
    flattened as ``field.a.b``, stamps as integer ns, arrays as ``name0, name1 …``."""
    from rosbags.highlevel import AnyReader

    def flat(msg, prefix="field"):
        out = {}
        for name in msg.__dataclass_fields__:
            if name.startswith("__") or name.isupper():
                continue
            v, key = getattr(msg, name), f"{prefix}.{name}"
            if hasattr(v, "sec") and hasattr(v, "nanosec"):
                out[key] = v.sec * 1_000_000_000 + v.nanosec
            elif hasattr(v, "__dataclass_fields__"):
                out.update(flat(v, key))
            elif hasattr(v, "__len__") and not isinstance(v, str):
                out.update({f"{key}{i}": x for i, x in enumerate(v)})
            else:
                out[key] = v
        return out

    with AnyReader([bag]) as r:
        conns = [c for c in r.connections if c.topic == topic]
        rows = [
            {"%time": t, **flat(r.deserialize(raw, c.msgtype))} for c, t, raw in r.messages(conns)
        ]
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)


def test_ros_topics_written_by_rostopic_read_as_the_bag(tmp_path):
    """The real Husky bag's /imu/data, /fix and wheel odometry as rostopic echo -p writes them:
    without a mapping, the bag's samples (header stamps, the IMU's orientation, the fixes'
    covariance and status) and the same fused path."""
    bag = navtool.load([HUSKY])
    paths = []
    for topic, name in (
        ("/imu/data", "imu"),
        ("/fix", "fix"),
        ("/husky_velocity_controller/odom", "odom"),
    ):
        paths.append(tmp_path / f"{name}.csv")
        _rostopic_csv(HUSKY, topic, paths[-1])
    back = navtool.load(paths)
    folder = navtool.load([tmp_path])  # the folder of exports: the same one log
    for s in ("imu", "gnss", "wheel"):
        np.testing.assert_array_equal(back.streams()[s].t_ns, bag.streams()[s].t_ns)
        np.testing.assert_array_equal(folder.streams()[s].t_ns, bag.streams()[s].t_ns)
    np.testing.assert_allclose(back.imu.gyro_b_rps, bag.imu.gyro_b_rps, atol=1e-12)
    np.testing.assert_allclose(back.imu.quat_nb_xyzw, bag.imu.quat_nb_xyzw, atol=1e-12)
    np.testing.assert_allclose(back.gnss.pos_cov_m2, bag.gnss.pos_cov_m2, rtol=1e-9)
    np.testing.assert_array_equal(back.gnss.status, bag.gnss.status)
    np.testing.assert_allclose(back.wheel.speed_mps, bag.wheel.speed_mps, atol=1e-12)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        a, b = navtool.fuse(bag), navtool.fuse(back)
    np.testing.assert_allclose(
        b.solutions["fused"].pos_n_m, a.solutions["fused"].pos_n_m, atol=1e-6
    )


def test_asl_dataset_imu_csv_reads_without_a_mapping(tmp_path):
    """The ASL format's imu0/data.csv (EuRoC MAV, TUM-VI, Kalibr): '#timestamp [ns]',
    'w_RS_S_x [rad s^-1]', 'a_RS_S_x [m s^-2]'; it was 'its columns do not say what they
    are'."""
    from navtool.io import read_recording
    from navtool.sim import simulate

    imu = simulate("drive", seed=3, duration_s=20, n_outages=0).imu
    p = tmp_path / "data.csv"
    rows = ["#timestamp [ns],w_RS_S_x [rad s^-1],w_RS_S_y [rad s^-1],w_RS_S_z [rad s^-1],"
            "a_RS_S_x [m s^-2],a_RS_S_y [m s^-2],a_RS_S_z [m s^-2]"]  # fmt: skip
    rows += [
        ",".join([str(int(t))] + [f"{v:.12g}" for v in (*w, *a)])
        for t, w, a in zip(imu.t_ns, imu.gyro_b_rps, imu.accel_b_mps2)
    ]
    p.write_text("\n".join(rows) + "\n")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = read_recording(p)
    np.testing.assert_array_equal(r.imu.t_ns, imu.t_ns)
    np.testing.assert_allclose(r.imu.gyro_b_rps, imu.gyro_b_rps, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(r.imu.accel_b_mps2, imu.accel_b_mps2, rtol=1e-10, atol=1e-12)


def test_headerless_csv_by_column_number_and_a_gpst_clock(tmp_path, cli):
    """A raw logger's CSV without a header row (rtklibexplorer's imu_*_sf.csv: GPST seconds,
    accel g, gyro rad/s): its first row was taken for a header; now columns by number from
    1, the GPS time scale turned into UTC (18 s behind since 2017). Without a mapping: one
    line saying to name the columns by number."""
    from navtool.io import read_recording
    from navtool.io.mapping import Mapping
    from navtool.sim import simulate

    imu = simulate("drive", seed=3, duration_s=10, n_outages=0).imu
    p = tmp_path / "imu_sf.csv"
    rows = [
        ",".join([f"{t * 1e-9 + 18:.7f}"] + [f"{v:.9f}" for v in (*(a / 9.80665), *w)] + ["0"])
        for t, a, w in zip(imu.t_ns, imu.accel_b_mps2, imu.gyro_b_rps)
    ]
    p.write_text("\n".join(rows) + "\n")
    m = tmp_path / "m.toml"
    m.write_text(
        '[csv]\ntime = { column = 1, unit = "s", clock = "gpst" }\n[csv.imu]\n'
        'accel = { columns = [2, 3, 4], unit = "g" }\n'
        'gyro = { columns = [5, 6, 7], unit = "rad/s" }\n'
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = read_recording(p, Mapping.load(m))
    assert len(r.imu) == len(imu)  # the first row is a sample, not a header
    assert np.abs(r.imu.t_ns - imu.t_ns).max() < 1000  # ns: 18 s of GPS − UTC taken off
    np.testing.assert_allclose(r.imu.accel_b_mps2, imu.accel_b_mps2, atol=1e-7)
    np.testing.assert_allclose(r.imu.gyro_b_rps, imu.gyro_b_rps, atol=1e-8)
    res = cli("info", p)
    assert res.code == 2 and "without a header row" in res.err and "by number" in res.err


def test_kf_gins_text_files_with_imu_increments(tmp_path):
    """KF-GINS' dataset format (i2Nav-WHU, a navigation-grade IMU's output): whitespace-
    separated text without a header, GPS seconds of week, the IMU as increments per sample
    (Δθ rad, Δv m/s, forward-right-down), the GNSS as time, lat, lon, h, σ N/E/D. Read with a
    mapping (increment = true, columns by number, delimiter found) and fused: as the
    simulated log it was written from."""
    from navtool.geodesy import enu_to_geodetic, geodetic_to_enu
    from navtool.io import read_recording
    from navtool.io.mapping import Mapping
    from navtool.nav import fuse
    from navtool.sim import simulate

    rec = simulate("drive", seed=4, duration_s=120, n_outages=0)
    imu, g = rec.imu, rec.gnss
    t0 = int(imu.t_ns[0])
    tow = lambda t: 456300.0 + (np.asarray(t, np.int64) - t0) * 1e-9  # noqa: E731
    ti = tow(imu.t_ns)
    dt = np.diff(ti, prepend=ti[0] - (ti[1] - ti[0]))
    frd = np.array([1.0, -1.0, -1.0])
    dth = np.asarray(imu.gyro_b_rps) * frd * dt[:, None]
    dv = np.asarray(imu.accel_b_mps2) * frd * dt[:, None]
    (tmp_path / "imu.txt").write_text(
        "\n".join(
            f"{a:.6f}   " + "  ".join(f"{x:.12e}" for x in (*b, *c)) for a, b, c in zip(ti, dth, dv)
        )
        + "\n"
    )
    s = np.sqrt(np.asarray(g.pos_cov_m2)[:, 0, 0])
    (tmp_path / "gnss.txt").write_text(
        "\n".join(
            f"{a:.3f} {la:.10f} {lo:.10f} {h:.4f} {x:.4f} {x:.4f} {2 * x:.4f}"
            for a, la, lo, h, x in zip(tow(g.t_ns), g.lat_deg, g.lon_deg, g.alt_m, s)
        )
        + "\n"
    )
    m = tmp_path / "kfgins.toml"
    m.write_text(
        """[csv]
time = { column = 1, unit = "s" }
[csv.files."imu.txt".imu]
gyro = { columns = [2, 3, 4], unit = "rad", increment = true }
accel = { columns = [5, 6, 7], unit = "m/s", increment = true }
axes = "frd"
[csv.files."gnss.txt".gnss]
lat = 2
lon = 3
alt = 4
sigma_h = { column = 5, unit = "m" }
sigma_up = { column = 7, unit = "m" }
"""
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = read_recording([tmp_path / "imu.txt", tmp_path / "gnss.txt"], Mapping.load(m))
    assert len(r.imu) == len(imu) and len(r.gnss) == len(g)
    np.testing.assert_allclose(r.imu.gyro_b_rps, imu.gyro_b_rps, atol=1e-9)
    np.testing.assert_allclose(r.imu.accel_b_mps2, imu.accel_b_mps2, atol=1e-7)
    res = fuse(r)
    sol = res.solutions["fused"]
    pos = geodetic_to_enu(*enu_to_geodetic(sol.pos_n_m, r.origin), rec.origin)
    gt = rec.references["/ground_truth/odom"]
    # the stamps: GPS seconds of week from the log's start, the truth's on the simulator's clock
    t_sol = (sol.t_ns - sol.t_ns[0]) + int(round((tow(imu.t_ns[0]) - 456300.0) * 1e9)) + t0
    ref = np.stack([np.interp(t_sol, gt.t_ns, gt.pos_n_m[:, i]) for i in range(2)], 1)
    e = np.hypot(*(pos[:, :2] - ref).T)
    assert np.median(e) < 1.5, np.median(e)


def test_linear_acceleration_without_gravity_is_named(tmp_path, cli):
    """A phone app's 'Linear Acceleration' (gravity removed; Phyphox's header style) taken
    as the accelerometer: fused it would be an IMU in free fall. One line naming it, exit 2
    ('check the unit and scale' before)."""
    from navtool.sim import simulate

    imu = simulate("drive", seed=3, duration_s=60, n_outages=0).imu
    k = 50  # gravity as the app removes it: the low-passed specific force
    f = np.asarray(imu.accel_b_mps2)
    c = np.cumsum(np.vstack([np.zeros((1, 3)), f]), axis=0)
    g = np.vstack([np.repeat(((c[k:] - c[:-k]) / k)[:1], k, 0), (c[k:] - c[:-k]) / k])[: len(f)]
    lin = f - g
    p = tmp_path / "Raw Data.csv"
    rows = ['"Time (s)","Linear Acceleration x (m/s^2)","Linear Acceleration y (m/s^2)",'
            '"Linear Acceleration z (m/s^2)","Gyroscope x (rad/s)","Gyroscope y (rad/s)",'
            '"Gyroscope z (rad/s)"']  # fmt: skip
    t = (np.asarray(imu.t_ns) - imu.t_ns[0]) * 1e-9
    rows += [
        ",".join(f"{v:.9g}" for v in (ti, *a, *w))
        for ti, a, w in zip(t, lin, np.asarray(imu.gyro_b_rps))
    ]
    p.write_text("\n".join(rows) + "\n")
    r = cli("fuse", p, "-o", tmp_path / "f.mcap")
    assert r.code == 2 and "gravity removed" in r.err, r.err
    assert len(r.err.strip().splitlines()) <= 2  # (the column note, then the error)


def test_xsens_mt_manager_export_reads_without_a_mapping(tmp_path):
    """An Xsens MT Manager CSV export: '//' notes before the header, PacketCounter and
    SampleTimeFine (10 kHz ticks), Acc_* m/s², Gyr_* rad/s, FreeAcc_* (gravity removed: left
    out), Mag_* in arbitrary units. It was 'its columns do not say what they are' (Acc_X has
    no unit in its name: MT Manager's documentation gives them)."""
    from navtool.io import read_recording
    from navtool.sim import simulate

    rec = simulate("drive", seed=3, duration_s=20, n_outages=0)
    imu, mag = rec.imu, rec.mag
    f = np.asarray(imu.accel_b_mps2)
    fm = np.stack(
        [np.interp(imu.t_ns, mag.t_ns, np.asarray(mag.field_b_T)[:, i]) for i in range(3)], 1
    )
    tick = (np.asarray(imu.t_ns) - imu.t_ns[0]) // 100_000 + 123456  # 10 kHz, its own start
    rows = [
        "// Start Time: Unknown",
        "// Update Rate: 100.0Hz",
        "// Filter Profile: general",
        "PacketCounter,SampleTimeFine,Acc_X,Acc_Y,Acc_Z,FreeAcc_X,FreeAcc_Y,FreeAcc_Z,"
        "Gyr_X,Gyr_Y,Gyr_Z,Mag_X,Mag_Y,Mag_Z,Roll,Pitch,Yaw",
    ]
    for k, (tk, a, w, b) in enumerate(zip(tick, f, np.asarray(imu.gyro_b_rps), fm / 5e-5)):
        free = a - [0, 0, 9.81]
        rows.append(",".join(str(x) for x in (k, tk, *a, *free, *w, *b, 0, 0, 0)))
    p = tmp_path / "MT_01234567_000.csv"
    p.write_text("\n".join(rows) + "\n")
    r = read_recording(p)
    assert any("Xsens MT Manager export" in n for n in r.provenance.get("notes", []))
    np.testing.assert_allclose(r.imu.accel_b_mps2, f, atol=1e-9)  # Acc_*, not FreeAcc_*
    np.testing.assert_allclose(r.imu.gyro_b_rps, imu.gyro_b_rps, atol=1e-12)
    dt = np.diff(r.imu.t_ns) * 1e-9
    np.testing.assert_allclose(dt, 0.01, atol=1e-4)  # 10 kHz ticks
    np.testing.assert_allclose(r.mag.field_b_T, fm, rtol=1e-9)  # a.u. × 50 µT


def test_semicolon_csv_with_decimal_commas(tmp_path):
    """A European spreadsheet's or Phyphox's export: ';' between columns, ',' as the decimal
    mark ('0,0123'); it was 'holds non-numeric text'."""
    from navtool.io import read_recording
    from navtool.sim import simulate

    imu = simulate("drive", seed=3, duration_s=10, n_outages=0).imu
    t = (np.asarray(imu.t_ns) - imu.t_ns[0]) * 1e-9
    rows = ['"Time (s)";"Acceleration x (m/s^2)";"Acceleration y (m/s^2)";'
            '"Acceleration z (m/s^2)";"Gyroscope x (rad/s)";"Gyroscope y (rad/s)";'
            '"Gyroscope z (rad/s)"']  # fmt: skip
    rows += [
        ";".join(f"{v:.9f}".replace(".", ",") for v in (ti, *a, *w))
        for ti, a, w in zip(t, np.asarray(imu.accel_b_mps2), np.asarray(imu.gyro_b_rps))
    ]
    p = tmp_path / "Raw Data.csv"
    p.write_text("\n".join(rows) + "\n")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = read_recording(p)
    np.testing.assert_allclose(r.imu.accel_b_mps2, imu.accel_b_mps2, atol=1e-8)
    np.testing.assert_allclose(r.imu.gyro_b_rps, imu.gyro_b_rps, atol=1e-8)


def test_iso_8601_time_columns(tmp_path, cli):
    """A time written as ISO 8601 date-times (pandas' ``to_csv`` of a DatetimeIndex, many
    loggers): read to the microsecond, UTC where no offset is written, an offset honoured
    (was "no time column with its unit"); a cell that is not one names the column."""
    from navtool.io import read_recording

    t0 = np.datetime64("2024-05-01T12:00:00", "ns").astype(np.int64)
    hdr = "timestamp,accel_x_mps2,accel_y_mps2,accel_z_mps2,gyro_x_rps,gyro_y_rps,gyro_z_rps\n"
    row = ",0.01,0.02,9.81,0.001,0.0,0.002\n"
    for stamp in (
        lambda s: f"2024-05-01 12:00:{s:06.3f}",
        lambda s: f"2024-05-01T12:00:{s:06.3f}Z",
        lambda s: f"2024-05-01T14:00:{s:06.3f}+02:00",
        lambda s: f"2024-05-01T07:00:{s:06.3f}-05:00",
    ):
        f = tmp_path / "imu.csv"
        f.write_text(hdr + "".join(stamp(i * 0.01) + row for i in range(500)))
        r = read_recording(f)
        np.testing.assert_array_equal(r.imu.t_ns, t0 + np.arange(500) * 10_000_000)
    assert "ISO 8601" in " ".join(r.provenance["notes"])
    f.write_text(hdr + "2024-05-01 12:00:00.000" + row + "yesterday" + row)
    res = cli("info", str(f))
    assert res.code == 2 and "imu.csv" in res.err and "timestamp" in res.err
    assert len(res.err.strip().splitlines()) == 1


def _imu_rows(n=3000):
    from navtool.sim import simulate

    rec = simulate("drive", seed=2, duration_s=30.0)
    t = (rec.imu.t_ns - rec.imu.t_ns[0])[:n] * 1e-9
    return t, np.asarray(rec.imu.accel_b_mps2)[:n], np.asarray(rec.imu.gyro_b_rps)[:n]


def test_a_preamble_and_a_row_of_units_are_read(tmp_path):
    """An export's notes before its header ('# Device: …' lines) and a row of units under
    it ('s, g, deg/s': LabVIEW's, a data logger's): both were 'its columns do not say what
    they are'. The notes are left out, the units read into the names (converted: g, deg/s);
    a mapping naming the bare columns still finds them; EuRoC's '#timestamp [ns]' header
    stays a header."""
    t, a, w = _imu_rows()
    G = 9.80665
    lines = ["# Device: ACME IMU-9000", "# Firmware 1.2, build 7", "time,ax,ay,az,gx,gy,gz",
             "s,g,g,g,deg/s,deg/s,deg/s"] + [
        f"{t[i]:.3f},{a[i, 0] / G:.6f},{a[i, 1] / G:.6f},{a[i, 2] / G:.6f},"
        f"{np.degrees(w[i, 0]):.5f},{np.degrees(w[i, 1]):.5f},{np.degrees(w[i, 2]):.5f}"
        for i in range(len(t))
    ]  # fmt: skip
    p = tmp_path / "imu.csv"
    p.write_text("\n".join(lines) + "\n")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        rec = navtool.load([p])
    assert len(rec.imu) == len(t)
    np.testing.assert_allclose(rec.imu.accel_b_mps2, a, atol=1e-5)
    np.testing.assert_allclose(rec.imu.gyro_b_rps, w, atol=1e-6)
    m = tmp_path / "m.toml"
    m.write_text('[csv]\ntime = { column = "time", unit = "s" }\n[csv.imu]\n'
                 'accel = { columns = ["ax", "ay", "az"], unit = "g" }\n'
                 'gyro = { columns = ["gx", "gy", "gz"], unit = "deg/s" }\n')  # fmt: skip
    rec = navtool.load([p], mapping=str(m))
    np.testing.assert_allclose(rec.imu.gyro_b_rps, w, atol=1e-6)
    e = tmp_path / "data.csv"  # EuRoC: its header is a '#' line
    e.write_text("#timestamp [ns],w_RS_S_x [rad s^-1],w_RS_S_y [rad s^-1],w_RS_S_z [rad s^-1],"
                 "a_RS_S_x [m s^-2],a_RS_S_y [m s^-2],a_RS_S_z [m s^-2]\n" + "".join(
                     f"{int(t[i] * 1e9) + 1403636579758555392},{w[i, 0]},{w[i, 1]},{w[i, 2]},"
                     f"{a[i, 0]},{a[i, 1]},{a[i, 2]}\n" for i in range(len(t))))  # fmt: skip
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        rec = navtool.load([e])
    np.testing.assert_allclose(rec.imu.accel_b_mps2, a, atol=1e-9)


def test_times_of_day_a_date_column_and_utf16_are_read(tmp_path):
    """A logger's clock as times of day ('14:02:11.250'), alone or beside a 'date' column,
    and a CSV saved as UTF-16 (Excel's "Unicode text"): 'its columns do not say what they
    are' / 'binary data of an unknown format'. Read: from midnight, as date-times, as
    text; a log past midnight goes on into the next day."""
    import datetime as dt

    t, a, w = _imu_rows(1000)
    t0 = dt.datetime(2024, 5, 3, 23, 59, 55)  # across midnight
    tod = [(t0 + dt.timedelta(seconds=float(s))).strftime("%H:%M:%S.%f")[:-3] for s in t]
    body = [f"{a[i, 0]},{a[i, 1]},{a[i, 2]},{w[i, 0]},{w[i, 1]},{w[i, 2]}" for i in range(len(t))]
    head = "accel_x_mps2,accel_y_mps2,accel_z_mps2,gyro_x_rps,gyro_y_rps,gyro_z_rps"
    (tmp_path / "tod.csv").write_text(
        f"time,{head}\n" + "".join(f"{c},{b}\n" for c, b in zip(tod, body))
    )
    days = [(t0 + dt.timedelta(seconds=float(s))).strftime("%Y-%m-%d") for s in t]
    (tmp_path / "dt.csv").write_text(
        f"date,time,{head}\n" + "".join(f"{d},{c},{b}\n" for d, c, b in zip(days, tod, body))
    )
    (tmp_path / "u16.csv").write_text(
        f"t_s,{head}\n" + "".join(f"{s:.3f},{b}\n" for s, b in zip(t, body)), encoding="utf-16"
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r1 = navtool.load([tmp_path / "tod.csv"])
        r2 = navtool.load([tmp_path / "dt.csv"])
        r3 = navtool.load([tmp_path / "u16.csv"])
    for r in (r1, r2, r3):
        assert len(r.imu) == len(t)
        np.testing.assert_allclose((r.imu.t_ns - r.imu.t_ns[0]) * 1e-9, t - t[0], atol=1e-6)
        np.testing.assert_allclose(r.imu.accel_b_mps2, a, atol=1e-9)
    assert r1.imu.t_ns[0] == (23 * 3600 + 59 * 60 + 55) * 1_000_000_000
    assert r2.imu.t_ns[0] == int(np.datetime64("2024-05-03T23:59:55", "ns").astype(np.int64))
