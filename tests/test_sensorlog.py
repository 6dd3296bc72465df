"""SensorLog (iOS) CSV exports: a simulated drive written as the app logs it — one row per
100 Hz tick, Core Motion's acceleration (minus the specific force, G) and rates, the raw
magnetometer (µT), the 1 Hz fixes repeated on every row, each sensor on the boot clock, the
row's local time with its UTC offset — read back and fused."""

from __future__ import annotations

from datetime import datetime, timedelta, timezone

import numpy as np
from conftest import truth_rms

from navtool.io import read_recording
from navtool.nav import fuse
from navtool.sim import simulate

G = 9.80665
HEAD = [
    "loggingTime(txt)", "loggingSample(N)", "locationTimestamp_since1970(s)",
    "locationLatitude(WGS84)", "locationLongitude(WGS84)", "locationAltitude(m)",
    "locationSpeed(m/s)", "locationCourse(°)", "locationVerticalAccuracy(m)",
    "locationHorizontalAccuracy(m)", "accelerometerTimestamp_sinceReboot(s)",
    "accelerometerAccelerationX(G)", "accelerometerAccelerationY(G)",
    "accelerometerAccelerationZ(G)", "gyroTimestamp_sinceReboot(s)", "gyroRotationX(rad/s)",
    "gyroRotationY(rad/s)", "gyroRotationZ(rad/s)", "magnetometerTimestamp_sinceReboot(s)",
    "magnetometerX(µT)", "magnetometerY(µT)", "magnetometerZ(µT)",
]  # fmt: skip


def _write(path, rec, boot_utc_s: float):
    imu, g, m = rec.imu, rec.gnss, rec.mag
    tz = timezone(timedelta(hours=1))  # the phone's local time, CET
    lines = [",".join(HEAD)]
    for i, t in enumerate(imu.t_ns.tolist()):
        ts = t / 1e9
        k = max(int(np.searchsorted(g.t_ns, t, side="right")) - 1, 0)  # the latest fix
        j = max(int(np.searchsorted(m.t_ns, t, side="right")) - 1, 0)
        sig = float(np.sqrt(g.pos_cov_m2[k][0, 0]))
        a = -imu.accel_b_mps2[i] / G  # Core Motion: minus the specific force
        w = imu.gyro_b_rps[i]
        f = m.field_b_T[j] * 1e6
        stamp = datetime.fromtimestamp(ts, tz).strftime("%Y-%m-%d %H:%M:%S.%f")[:-3] + " +0100"
        row = [stamp, i, f"{g.t_ns[k] / 1e9:.3f}", f"{g.lat_deg[k]:.9f}", f"{g.lon_deg[k]:.9f}",
               f"{g.alt_m[k]:.3f}", "-1", "-1", f"{2 * sig:.2f}", f"{1.515 * sig:.3f}",
               f"{ts - boot_utc_s:.6f}", *(f"{x:.7f}" for x in a), f"{ts - boot_utc_s:.6f}",
               *(f"{x:.7f}" for x in w), f"{m.t_ns[j] / 1e9 - boot_utc_s:.6f}",
               *(f"{x:.4f}" for x in f)]  # fmt: skip
        lines.append(",".join(str(x) for x in row))
    path.write_text("\n".join(lines) + "\n")


def test_sensorlog_csv_reads_and_fuses(tmp_path):
    """The IMU on UTC through loggingTime (to the text's millisecond), the specific force
    with its sign restored (the magnetic dip says so), the fixes once each at their own
    time with σ from the 68 % radius; fused as well as the drive's own streams. Without the
    reader it was "its columns do not say what they are"."""
    rec = simulate("drive", seed=5, duration_s=90, n_outages=0)
    boot = rec.imu.t_ns[0] / 1e9 - 3600.0  # booted an hour before
    p = tmp_path / "2026-01-01_sensorlog.csv"
    _write(p, rec, boot)
    r = read_recording(p)
    dt = (r.imu.t_ns - rec.imu.t_ns) * 1e-9
    assert np.abs(dt - np.median(dt)).max() < 1e-5 and abs(np.median(dt)) < 1e-3
    np.testing.assert_allclose(r.imu.accel_b_mps2, rec.imu.accel_b_mps2, atol=1e-5 * G)
    np.testing.assert_allclose(r.imu.gyro_b_rps, rec.imu.gyro_b_rps, atol=1e-6)
    assert len(r.gnss) == len(rec.gnss)
    np.testing.assert_array_equal(r.gnss.t_ns, rec.gnss.t_ns)
    np.testing.assert_allclose(r.gnss.pos_cov_m2[:, 0, 0], rec.gnss.pos_cov_m2[:, 0, 0], rtol=1e-3)
    assert len(r.mag) == len(rec.mag)
    notes = " ".join(r.provenance["notes"])
    assert "SensorLog export" in notes and "sign reversed" in notes
    from navtool.model import replace

    assert truth_rms(fuse(r), rec) < 1.2 * truth_rms(fuse(replace(rec, wheel=None)), rec) + 0.1
