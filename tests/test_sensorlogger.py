"""Sensor Logger phone exports (directory or zip of per-sensor CSVs), written here from a
simulated drive in the app's documented units and axes (awesome-sensor-logger UNITS.md,
COORDINATES.md): read, the iPhone's reversed acceleration sign found by physics, fused."""

from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np
import pytest

from navtool.io import read_recording
from navtool.io.sniff import sniff
from navtool.sim import simulate

HACC_68 = 1.515  # the app's horizontalAccuracy: a 68 % radius, 1.515 σ per axis


def _export(out: Path, rec, platform: str = "android", mag: bool = True, meta: bool = True):
    """The export as the app writes it: ``time`` ns, ``seconds_elapsed``, columns z, y, x;
    Accelerometer = specific force − gravity, Gravity (the OS's low-passed estimate), both
    negated on iOS; µT; Location with a 68 % radius and negative = invalid."""
    out.mkdir(parents=True, exist_ok=True)
    imu = rec.imu
    t = np.asarray(imu.t_ns)
    f, w = np.asarray(imu.accel_b_mps2), np.asarray(imu.gyro_b_rps)
    k = 50
    c = np.cumsum(np.vstack([np.zeros((1, 3)), f]), axis=0)
    g = (c[k:] - c[:-k]) / k
    g = np.vstack([np.repeat(g[:1], k // 2, 0), g, np.repeat(g[-1:], len(f) - len(g) - k // 2, 0)])
    g = 9.80665 * g / np.linalg.norm(g, axis=1, keepdims=True)
    s = -1.0 if platform == "ios" else 1.0

    def write(name, cols, tt, header="z,y,x"):
        rows = [f"time,seconds_elapsed,{header}"]
        rows += [
            ",".join([str(int(a)), f"{(a - t[0]) * 1e-9:.6f}"] + [f"{v:.9g}" for v in r])
            for a, r in zip(tt, cols)
        ]
        (out / name).write_text("\n".join(rows) + "\n")

    write("Accelerometer.csv", s * (f - g)[:, ::-1], t)
    write("Gravity.csv", s * g[:, ::-1], t)
    write("Gyroscope.csv", w[:, ::-1], t)
    if mag:
        write("Magnetometer.csv", np.asarray(rec.mag.field_b_T)[:, ::-1] * 1e6, rec.mag.t_ns)
    fx = rec.gnss
    v = np.asarray(fx.vel_n_mps)
    sig = np.sqrt(np.asarray(fx.pos_cov_m2)[:, 0, 0])
    cols = np.c_[
        np.full(len(fx), -1.0),  # bearingAccuracy: invalid
        np.full(len(fx), 0.3),
        np.sqrt(np.asarray(fx.pos_cov_m2)[:, 2, 2]),
        HACC_68 * sig,
        np.hypot(v[:, 0], v[:, 1]),
        np.degrees(np.arctan2(v[:, 0], v[:, 1])) % 360,
        fx.alt_m, fx.lon_deg, fx.lat_deg,
    ]  # fmt: skip
    write(
        "Location.csv", cols, fx.t_ns,
        "bearingAccuracy,speedAccuracy,verticalAccuracy,horizontalAccuracy,speed,bearing,"
        "altitude,longitude,latitude",
    )  # fmt: skip
    if meta:
        (out / "Metadata.csv").write_text(
            f"version,device name,recording time,platform\n3,phone,2026-01-01_00-00-00,{platform}\n"
        )
    return out


@pytest.fixture(scope="module")
def drive():
    return simulate("drive", seed=3, duration_s=120, n_outages=0, gnss_vel_sigma_mps=0.2)


def _fused_error(rec, path: Path) -> float:
    from navtool.geodesy import enu_to_geodetic, geodetic_to_enu
    from navtool.nav import fuse

    r = read_recording(path)
    sol = fuse(r).solutions["fused"]
    # the export's ENU origin is its first fix; the truth's the simulator's
    pos = geodetic_to_enu(*enu_to_geodetic(sol.pos_n_m, r.origin), rec.origin)
    gt = rec.references["/ground_truth/odom"]
    ref = np.stack([np.interp(sol.t_ns, gt.t_ns, gt.pos_n_m[:, i]) for i in range(2)], 1)
    return float(np.sqrt(np.mean(np.sum((pos[:, :2] - ref) ** 2, axis=1))))


def test_android_export_reads_and_fuses(tmp_path, drive, cli):
    d = _export(tmp_path / "Drive-2026-01-01", drive)
    assert sniff(d) == "sensorlogger"
    r = read_recording(d)
    np.testing.assert_allclose(r.imu.accel_b_mps2, drive.imu.accel_b_mps2, atol=1e-5)
    np.testing.assert_allclose(r.imu.gyro_b_rps, drive.imu.gyro_b_rps, atol=1e-8)
    np.testing.assert_allclose(r.mag.field_b_T, drive.mag.field_b_T, atol=1e-12)  # µT → T
    np.testing.assert_allclose(r.gnss.lat_deg, drive.gnss.lat_deg, atol=1e-9)
    sig = np.sqrt(np.asarray(r.gnss.pos_cov_m2)[:, 0, 0])
    np.testing.assert_allclose(sig, np.sqrt(np.asarray(drive.gnss.pos_cov_m2)[:, 0, 0]), rtol=1e-3)
    assert _fused_error(drive, d) < 1.0  # m; the fixes' σ is 2 m (the simulated log: 0.72)
    r = cli("info", d)
    assert r.code == 0 and "Sensor Logger export" in r.err and "reversed" not in r.err


@pytest.mark.parametrize("mag", [True, False])
def test_iphone_export_sign_found_by_physics(tmp_path, drive, mag):
    """An iPhone's export ('Standardise Units & Frames' off) negates the acceleration on
    every axis, a reflection no mounting absorbs: found by the magnetic dip's sign, or
    without a magnetometer by the gyro turning against the GNSS course — the platform
    column left out so that only the physics can tell."""
    d = _export(tmp_path / "ios", drive, "ios", mag=mag, meta=False)
    r = read_recording(d)
    np.testing.assert_allclose(r.imu.accel_b_mps2, drive.imu.accel_b_mps2, atol=1e-5)
    note = " ".join(r.provenance.get("notes", []))
    assert ("magnetic field dip" if mag else "against the GNSS course") in note
    assert _fused_error(drive, d) < 1.0


def test_zip_export_and_incomplete_ones(tmp_path, drive, cli):
    d = _export(tmp_path / "e", drive)
    z = tmp_path / "Drive.zip"
    with zipfile.ZipFile(z, "w") as f:
        for p in sorted(d.iterdir()):
            f.write(p, f"Drive/{p.name}")
    assert sniff(z) == "sensorlogger"
    r = read_recording(z)
    assert len(r.imu) == len(drive.imu) and len(r.gnss) == len(drive.gnss)
    (d / "Gravity.csv").unlink()  # user acceleration alone: no gravity to add back
    r = cli("info", d)
    assert r.code == 2 and "no Gravity.csv" in r.err and len(r.err.strip().splitlines()) == 1
