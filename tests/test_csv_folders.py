"""A folder of one CSV per sensor, as phone apps export them (phyphox: Accelerometer.csv,
Gyroscope.csv, Magnetometer.csv, Location.csv, each with its own "Time (s)" from the
experiment's start and the unit in the column name; phyphox's documentation, "Export"),
written here from a simulated drive: the two halves of the IMU joined, the location's
accuracy (a 68 % radius) taken as its σ, the other sensors' files left out, fused."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from navtool.errors import ConfigError, TopicError
from navtool.io import read_recording
from navtool.sim import simulate

R68 = 1.515  # a circular normal's 68 % radius in σ per axis


def _write(path: Path, header: list[str], t_s: np.ndarray, cols: np.ndarray) -> None:
    rows = [",".join(f'"{h}"' for h in header)]
    rows += [",".join(f"{v:.9E}" for v in r) for r in np.c_[t_s, cols]]
    path.write_text("\n".join(rows) + "\n", encoding="utf-8")


def _export(out: Path, rec) -> Path:
    out.mkdir(parents=True, exist_ok=True)
    t0 = int(rec.imu.t_ns[0])
    imu = rec.imu
    ti = (np.asarray(imu.t_ns) - t0) * 1e-9
    xyz = ["x", "y", "z"]
    _write(out / "Accelerometer.csv", ["Time (s)"] + [f"Acceleration {a} (m/s^2)" for a in xyz],
           ti[::2], np.asarray(imu.accel_b_mps2)[::2])  # fmt: skip
    # the gyro on its own clock ticks: between the accelerometer's
    _write(out / "Gyroscope.csv", ["Time (s)"] + [f"Gyroscope {a} (rad/s)" for a in xyz],
           ti[1::2], np.asarray(imu.gyro_b_rps)[1::2])  # fmt: skip
    m = rec.mag
    _write(out / "Magnetometer.csv", ["Time (s)"] + [f"Magnetic field {a} (µT)" for a in xyz],
           (np.asarray(m.t_ns) - t0) * 1e-9, np.asarray(m.field_b_T) * 1e6)  # fmt: skip
    g = rec.gnss
    sig = np.sqrt(np.asarray(g.pos_cov_m2)[:, 0, 0])
    n = len(g)
    cols = np.c_[g.lat_deg, g.lon_deg, g.alt_m, np.zeros(n), np.zeros(n), R68 * sig,
                 np.sqrt(np.asarray(g.pos_cov_m2)[:, 2, 2])]  # fmt: skip
    _write(out / "Location.csv", ["Time (s)", "Latitude (°)", "Longitude (°)", "Height (m)",
           "Velocity (m/s)", "Direction (°)", "Horizontal Accuracy (m)",
           "Vertical Accuracy (m)"], (np.asarray(g.t_ns) - t0) * 1e-9, cols)  # fmt: skip
    _write(
        out / "Light.csv", ["Time (s)", "Illuminance (lx)"], ti[::100], np.ones((len(ti[::100]), 1))
    )
    return out


@pytest.fixture(scope="module")
def drive():
    return simulate("drive", seed=5, duration_s=90, n_outages=0)


def test_phyphox_folder_reads_as_one_log_and_fuses(tmp_path, drive):
    from navtool.geodesy import enu_to_geodetic, geodetic_to_enu
    from navtool.nav import fuse

    d = _export(tmp_path / "Drive 2026-12-25 10-00-00", drive)
    r = read_recording(d)
    # the faster file's stamps: the gyro joined onto the accelerometer's (interpolated; the
    # first and last accelerometer samples, outside the gyro's, left out)
    n = len(r.imu)
    assert n == len(drive.imu.t_ns[::2]) - 2
    np.testing.assert_allclose(r.imu.accel_b_mps2, drive.imu.accel_b_mps2[::2][1:-1], atol=1e-6)
    w = np.asarray(drive.imu.gyro_b_rps)[::2][1:-1]
    assert np.median(np.abs(r.imu.gyro_b_rps - w)) < 0.01  # rad/s: one tick's change, noise
    np.testing.assert_allclose(r.mag.field_b_T, drive.mag.field_b_T, rtol=1e-6)  # µT → T
    np.testing.assert_allclose(r.gnss.lat_deg, drive.gnss.lat_deg, atol=1e-8)
    sig = np.sqrt(np.asarray(r.gnss.pos_cov_m2)[:, 0, 0])
    np.testing.assert_allclose(sig, np.sqrt(np.asarray(drive.gnss.pos_cov_m2)[:, 0, 0]), rtol=1e-3)
    notes = " ".join(r.provenance.get("notes", []))
    assert "left out, no sensor columns navtool reads: Light.csv" in notes
    assert "68 % radius" in notes
    sol = fuse(r).solutions["fused"]
    pos = geodetic_to_enu(*enu_to_geodetic(sol.pos_n_m, r.origin), drive.origin)
    gt = drive.references["/ground_truth/odom"]
    # the stamps are from the first sample (phyphox's experiment time), the truth's epoch
    ref = np.stack([np.interp(sol.t_ns - sol.t_ns[0] + gt.t_ns[0], gt.t_ns, gt.pos_n_m[:, i])
                    for i in range(2)], 1)  # fmt: skip
    rms = float(np.sqrt(np.mean(np.sum((pos[:, :2] - ref) ** 2, axis=1))))
    assert rms < 1.0  # m; the fixes' σ is 2 m (measured 0.58)


def test_one_half_of_the_imu_or_a_file_without_sensors_refused(tmp_path, drive):
    d = _export(tmp_path / "e", drive)
    with pytest.raises(TopicError, match="imu stream has no gyro .* give the file or topic"):
        read_recording(d / "Accelerometer.csv")
    with pytest.raises(ConfigError, match="Light.csv: its columns do not say what they are"):
        read_recording(d / "Light.csv")
    for f in ("Accelerometer.csv", "Gyroscope.csv", "Magnetometer.csv", "Location.csv"):
        (d / f).unlink()
    with pytest.raises(ConfigError, match="Light.csv"):
        read_recording(d)  # nothing else in the folder: the file's own refusal


def test_phyphox_meta_time_puts_the_export_on_utc(tmp_path, drive):
    """phyphox's meta/time.csv gives each START's system time: the export's stamps (from the
    experiment's start) go onto UTC, a pause's later START shifting what follows it."""
    d = _export(tmp_path / "e", drive)
    rel = read_recording(d)
    (d / "meta").mkdir()
    t_start = 1_735_000_000.25  # Unix s
    (d / "meta" / "time.csv").write_text(
        '"event","experiment time","system time","system time text"\n'
        f'"START",0.000000000E0,{t_start:.3f},"2024-12-24 00:26:40.250 UTC+00:00"\n'
        f'"PAUSE",4.000000000E1,{t_start + 40:.3f},"…"\n'
        f'"START",4.000000000E1,{t_start + 70:.3f},"…"\n'
    )
    r = read_recording(d)
    t0 = round(t_start * 1e9)
    rel_t = np.asarray(rel.imu.t_ns)
    want = rel_t + t0 + np.where(rel_t >= 40_000_000_000, 30_000_000_000, 0)
    np.testing.assert_array_equal(np.asarray(r.imu.t_ns), want)
    assert "meta/time.csv" in " ".join(r.provenance["notes"])
