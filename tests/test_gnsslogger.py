"""Google GnssLogger logs (gnss_log_*.txt), written here from a simulated drive as the app
writes them (its LOGGING.md: record-type prefixes, '# Type,…' header lines, the Android
sensor frame, elapsedRealtimeNanos on every record, a 68 % accuracy radius): read, put on one
clock, fused with the phone in a cradle."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from navtool.io import read_recording
from navtool.io.sniff import sniff
from navtool.sim import simulate

BOOT_UTC_NS = 1_767_200_000_000_000_000  # the phone booted some hours before the drive
# a phone in a dashboard cradle, screen to the driver: x right, y up, z backwards (FLU body)
R_PHONE_BODY = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, 1.0], [-1.0, 0.0, 0.0]])
_HEAD = [
    "", "Header Description:", "", "Version: v3.0.6.4 Platform: 14 Manufacturer: Google Model: "
    "Pixel 7", "",
    "Raw,utcTimeMillis,TimeNanos,LeapSecond,TimeUncertaintyNanos,FullBiasNanos,BiasNanos", "",
    "UncalAccel,utcTimeMillis,elapsedRealtimeNanos,UncalAccelXMps2,UncalAccelYMps2,"
    "UncalAccelZMps2,BiasXMps2,BiasYMps2,BiasZMps2", "",
    "UncalGyro,utcTimeMillis,elapsedRealtimeNanos,UncalGyroXRadPerSec,UncalGyroYRadPerSec,"
    "UncalGyroZRadPerSec,DriftXRadPerSec,DriftYRadPerSec,DriftZRadPerSec", "",
    "UncalMag,utcTimeMillis,elapsedRealtimeNanos,UncalMagXMicroT,UncalMagYMicroT,"
    "UncalMagZMicroT,BiasXMicroT,BiasYMicroT,BiasZMicroT", "",
    "Fix,Provider,LatitudeDegrees,LongitudeDegrees,AltitudeMeters,SpeedMps,AccuracyMeters,"
    "BearingDegrees,UnixTimeMillis,SpeedAccuracyMps,BearingAccuracyDegrees,"
    "elapsedRealtimeNanos,VerticalAccuracyMeters,MockLocation", "",
]  # fmt: skip
HEADER = "".join(f"# {h}\n" for h in _HEAD)  # ('# ' lines end in a space, as the app's)
HARD_IRON_UT = np.array([213.8, 180.2, 5.45])  # a phone's own field (LOGGING.md's sample)


def _log(path: Path, rec, r_pb=R_PHONE_BODY, mock_at: int | None = None, ntp_ms: int = 0):
    """``rec`` as GnssLogger writes it; the gyro stamped 1.3 ms after the accelerometer (the
    sensors stamp apart), UncalMag with the phone's hard iron and the OS's estimate of it, an
    NLP fix between the GPS ones; ``ntp_ms``: the wall clock's error (utcTimeMillis)."""
    imu = rec.imu
    e = np.asarray(imu.t_ns) - BOOT_UTC_NS  # elapsedRealtimeNanos
    f = np.asarray(imu.accel_b_mps2) @ r_pb.T
    w = np.asarray(imu.gyro_b_rps) @ r_pb.T
    lines = [HEADER]
    for i in range(len(e)):
        u = (int(e[i]) + BOOT_UTC_NS) // 1_000_000 + ntp_ms
        lines.append(
            f"UncalAccel,{u},{int(e[i])},{f[i, 0]:.7g},{f[i, 1]:.7g},{f[i, 2]:.7g},0.0,0.0,0.0"
        )
        wi = np.interp(e[i] + 1.3e6, e, w[:, 0]), np.interp(e[i] + 1.3e6, e, w[:, 1]), np.interp(
            e[i] + 1.3e6, e, w[:, 2])  # fmt: skip
        lines.append(
            f"UncalGyro,{u},{int(e[i]) + 1_300_000},{wi[0]:.7g},{wi[1]:.7g},{wi[2]:.7g},1e-3,0,0"
        )
    m = np.asarray(rec.mag.field_b_T) @ r_pb.T * 1e6 + HARD_IRON_UT
    for i, t in enumerate(np.asarray(rec.mag.t_ns).tolist()):
        b = HARD_IRON_UT
        lines.append(f"UncalMag,{t // 1_000_000},{t - BOOT_UTC_NS},{m[i, 0]:.8g},{m[i, 1]:.8g},"
                     f"{m[i, 2]:.8g},{b[0]},{b[1]},{b[2]}")  # fmt: skip
    g = rec.gnss
    v = np.asarray(g.vel_n_mps)
    sig = np.sqrt(np.asarray(g.pos_cov_m2)[:, 0, 0])
    for i, t in enumerate(np.asarray(g.t_ns).tolist()):
        spd = float(np.hypot(v[i, 0], v[i, 1]))
        brg = f"{np.degrees(np.arctan2(v[i, 0], v[i, 1])) % 360:.6f}" if spd > 0.3 else ""
        mock = int(mock_at is not None and i == mock_at)
        lines.append(
            f"Fix,GPS,{g.lat_deg[i]:.10f},{g.lon_deg[i]:.10f},{g.alt_m[i]:.4f},{spd:.6f},"
            f"{1.515 * sig[i]:.4f},{brg},{t // 1_000_000},0.3,,{t - BOOT_UTC_NS},"
            f"{np.sqrt(g.pos_cov_m2[i][2, 2]):.4f},{mock}"
        )
        if i % 10 == 5:
            lines.append(f"Fix,NLP,{g.lat_deg[i] + 1e-3:.10f},{g.lon_deg[i]:.10f},0,0,25.0,,"
                         f"{t // 1_000_000},,,{t - BOOT_UTC_NS + 5_000_000},,0")  # fmt: skip
        lines.append(f"Status,{t // 1_000_000},18,0,1,1,,12.80,285.0,16.0,1,1,0,")
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.fixture(scope="module")
def drive():
    return simulate("drive", seed=3, duration_s=120, n_outages=0, gnss_vel_sigma_mps=0.2)


def test_gnsslogger_log_reads_on_one_clock(tmp_path, drive, cli):
    p = _log(tmp_path / "gnss_log_2026_01_01_10_00_00.txt", drive, mock_at=40, ntp_ms=350)
    assert sniff(p) == "gnsslogger"
    r = read_recording(p)
    # the IMU in the Android frame as written; the gyro brought to the accelerometer's stamps
    # (the first accelerometer row is before the first gyro row: left out)
    np.testing.assert_allclose(r.imu.accel_b_mps2, drive.imu.accel_b_mps2[1:] @ R_PHONE_BODY.T,
                               atol=2e-5)  # fmt: skip
    w0 = drive.imu.gyro_b_rps[1:] @ R_PHONE_BODY.T
    assert np.abs(r.imu.gyro_b_rps - w0)[5:-5].max() < 0.02  # 7 digits, 1.3 ms apart
    # on UTC by the fixes' own time (the wall clock's 350 ms NTP error not taken)
    np.testing.assert_array_equal(r.imu.t_ns, drive.imu.t_ns[1:])
    g = r.gnss
    assert len(g) == len(drive.gnss) - 1  # the NLP fixes and the mock one left out
    keep = np.arange(len(drive.gnss)) != 40
    np.testing.assert_array_equal(g.t_ns, drive.gnss.t_ns[keep])
    np.testing.assert_allclose(g.lat_deg, drive.gnss.lat_deg[keep], atol=1e-9)
    sig = np.sqrt(np.asarray(g.pos_cov_m2)[:, 0, 0])
    np.testing.assert_allclose(sig, np.sqrt(np.asarray(drive.gnss.pos_cov_m2)[keep, 0, 0]),
                               rtol=1e-3)  # the 68 % radius as 1.515 σ  # fmt: skip
    # the magnetometer less the OS's hard-iron estimate, in tesla
    np.testing.assert_allclose(r.mag.field_b_T, drive.mag.field_b_T @ R_PHONE_BODY.T, atol=1e-11)
    notes = " ".join(r.provenance["notes"])
    assert "GnssLogger log" in notes and "1 mock-location fixes left out" in notes, notes


def test_gnsslogger_phone_in_a_cradle_fuses(tmp_path, drive):
    """The phone upright in a cradle (its y axis up, screen backwards): the mounting found,
    the drive fused to within the fixes' σ."""
    from navtool.geodesy import enu_to_geodetic, geodetic_to_enu
    from navtool.nav import fuse

    p = _log(tmp_path / "gnss_log.txt", drive)
    r = read_recording(p)
    sol = fuse(r).solutions["fused"]
    pos = geodetic_to_enu(*enu_to_geodetic(sol.pos_n_m, r.origin), drive.origin)
    gt = drive.references["/ground_truth/odom"]
    ref = np.stack([np.interp(sol.t_ns, gt.t_ns, gt.pos_n_m[:, i]) for i in range(2)], 1)
    rms = float(np.sqrt(np.mean(np.sum((pos[:, :2] - ref) ** 2, axis=1))))
    assert rms < 1.0, rms  # the fixes' σ is 2 m
    # the output is the vehicle's attitude: its heading the truth's (the phone's −z forward)
    eul = Rotation.from_quat(gt.quat_nb_xyzw).as_euler("xyz")
    yaw_true = np.interp(sol.t_ns, gt.t_ns, np.unwrap(eul[:, 2]))
    fwd = Rotation.from_quat(sol.quat_nb_xyzw).apply([1.0, 0.0, 0.0])
    err = np.degrees(np.angle(np.exp(1j * (np.arctan2(fwd[:, 1], fwd[:, 0]) - yaw_true))))
    assert np.percentile(np.abs(err), 90) < 1.0, np.percentile(np.abs(err), 90)


def test_gnsslogger_bad_logs_are_one_line(tmp_path, cli):
    p = tmp_path / "raw_only.txt"
    p.write_text(HEADER + "Raw,1663707711608,32083712000000,18,,-1347710845896978382,0.8\n")
    r = cli("info", p)
    assert r.code == 2 and "without accelerometer, gyroscope or Fix rows" in r.err
    assert len(r.err.strip().splitlines()) == 1
    p = tmp_path / "nlp.txt"
    p.write_text(HEADER + "Fix,NLP,45.0,7.0,0,0,25.0,,1663712656000,,,445420306913617,,0\n")
    r = cli("info", p)
    assert r.code == 2 and len(r.err.strip().splitlines()) == 1, r.err
