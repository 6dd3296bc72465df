"""Decoded-signal MDF files (no CAN frames: a bus log decoded once, or a measurement tool's
recording): the CANedge drive decoded with asammdf's own ``extract_bus_logging`` reads
sample for sample as the raw log; a simulated drive written as a measurement file with
asammdf (channels by name and unit) is taken without a mapping and fused against its truth;
bare channel names in a mapping; bad files."""

from __future__ import annotations

from datetime import datetime, timezone

import numpy as np
import pytest
from conftest import DATA

from navtool.errors import ConfigError, InputError
from navtool.io import Mapping
from navtool.io.recording import read_recording
from navtool.sim import simulate

asammdf = pytest.importorskip("asammdf")
CANEDGE = DATA / "css_canedge_car_mf4"


@pytest.fixture(scope="module")
def decoded(tmp_path_factory):
    raw = sorted(CANEDGE.glob("*.MF4"))[0]
    out = tmp_path_factory.mktemp("dec") / "decoded.mf4"
    mdf = asammdf.MDF(str(raw))
    dec = mdf.extract_bus_logging({"CAN": [(str(CANEDGE / "canmod-gps.dbc"), 0)]})
    dec.save(str(out), overwrite=True)
    mdf.close()
    dec.close()
    return raw, out


def test_decoded_canedge_log_reads_as_the_raw_one(decoded):
    """Was 'a CAN log needs its DBC': its channels are the DBC's signals already."""
    raw, dec = decoded
    a = read_recording(dec, Mapping.load(None))
    b = read_recording(raw, Mapping.load(None))
    for s in ("imu", "gnss"):
        sa, sb = getattr(a, s), getattr(b, s)
        assert len(sa) == len(sb) > 300, s
        np.testing.assert_array_equal(sa.t_ns, sb.t_ns)
    np.testing.assert_allclose(a.imu.accel_b_mps2, b.imu.accel_b_mps2, atol=1e-9)
    np.testing.assert_allclose(a.imu.gyro_b_rps, b.imu.gyro_b_rps, atol=1e-9)
    np.testing.assert_allclose(a.gnss.lat_deg, b.gnss.lat_deg, atol=1e-9)
    np.testing.assert_allclose(a.gnss.pos_cov_m2, b.gnss.pos_cov_m2, atol=1e-9)
    np.testing.assert_array_equal(a.gnss.status, b.gnss.status)
    assert "decoded MDF channels without a [can] mapping" in " ".join(a.provenance["notes"])
    # the built-in mapping's OBD speed is raw frames': named, not a traceback
    with pytest.raises(ConfigError, match="obd.speed is decoded from raw frames"):
        read_recording(dec, Mapping.load("canedge"))


def _measurement_file(path, rec):
    """A measurement tool's file: a group per ECU message, channels by name and unit."""
    t0 = int(rec.imu.t_ns[0])
    mdf = asammdf.MDF(version="4.10")
    mdf.header.start_time = datetime.fromtimestamp(t0 * 1e-9, timezone.utc)
    S = asammdf.Signal

    def rel(t):
        return (np.asarray(t, np.int64) - t0) * 1e-9

    ti, a, w = rel(rec.imu.t_ns), rec.imu.accel_b_mps2, np.degrees(rec.imu.gyro_b_rps)
    mdf.append([S(a[:, i], ti, name=f"Accel{x}", unit="m/s^2") for i, x in enumerate("XYZ")]
               + [S(w[:, i], ti, name=f"{n}Rate", unit="deg/s")
                  for i, n in enumerate(("Roll", "Pitch", "Yaw"))],
               acq_name="IMU_Data", comment="IMU_Data")  # fmt: skip
    tw = rel(rec.wheel.t_ns)
    mdf.append([S(rec.wheel.speed_mps * 3.6, tw, name="VehicleSpeed", unit="km/h"),
                S(np.full(len(tw), 1800.0), tw, name="EngineSpeed", unit="rpm")],
               acq_name="Chassis", comment="Chassis")  # fmt: skip
    g = rec.gnss
    tg = rel(g.t_ns)
    sig = np.sqrt(np.asarray(g.pos_cov_m2)[:, 0, 0])
    mdf.append([S(g.lat_deg, tg, name="Latitude", unit="deg"),
                S(g.lon_deg, tg, name="Longitude", unit="deg"),
                S(g.alt_m, tg, name="Altitude", unit="m"),
                S(sig, tg, name="PositionAccuracy", unit="m")],
               acq_name="GPS_Pos", comment="GPS_Pos")  # fmt: skip
    mdf.save(str(path), overwrite=True)
    mdf.close()
    return path


@pytest.fixture(scope="module")
def car(tmp_path_factory):
    rec = simulate("drive", seed=4, duration_s=90, n_outages=0)
    return rec, _measurement_file(tmp_path_factory.mktemp("meas") / "drive.mf4", rec)


def test_measurement_file_without_mapping_fuses(car):
    from navtool.geodesy import enu_to_geodetic, geodetic_to_enu
    from navtool.nav import fuse

    rec, path = car
    r = read_recording(path)
    np.testing.assert_array_equal(r.imu.t_ns, rec.imu.t_ns)
    np.testing.assert_allclose(r.imu.gyro_b_rps, rec.imu.gyro_b_rps, atol=1e-12)
    np.testing.assert_allclose(r.wheel.speed_mps, rec.wheel.speed_mps, atol=1e-9)  # km/h → m/s
    np.testing.assert_allclose(np.sqrt(r.gnss.pos_cov_m2[:, 0, 0]),
                               np.sqrt(rec.gnss.pos_cov_m2[:, 0, 0]), rtol=1e-9)  # fmt: skip
    notes = " ".join(r.provenance["notes"])
    assert "IMU_Data.AccelX" in notes and "Chassis.VehicleSpeed" in notes
    assert "EngineSpeed" not in notes  # rpm is no speed
    sol = fuse(r).solutions["fused"]
    pos = geodetic_to_enu(*enu_to_geodetic(sol.pos_n_m, r.origin), rec.origin)
    gt = rec.references["/ground_truth/odom"]
    ref = np.stack([np.interp(sol.t_ns, gt.t_ns, gt.pos_n_m[:, i]) for i in range(2)], 1)
    rms = float(np.sqrt(np.mean(np.sum((pos[:, :2] - ref) ** 2, axis=1))))
    assert rms < 1.0  # m; fixes of σ 2 m


def test_mapping_by_channel_names_and_bad_files(car, tmp_path, cli):
    rec, path = car
    m = tmp_path / "m.toml"
    m.write_text(
        '[can.imu]\naccel = ["AccelX", "AccelY", "AccelZ"]\n'
        'gyro = ["RollRate", "PitchRate", "YawRate"]\n[can.wheel]\nspeed = "VehicleSpeed"\n'
    )
    r = read_recording(path, Mapping.load(m))
    assert r.gnss is None and len(r.wheel) == len(rec.wheel)
    np.testing.assert_allclose(r.imu.accel_b_mps2, rec.imu.accel_b_mps2, atol=1e-12)
    m.write_text('[can.wheel]\nspeed = "Chassis.WheelSpeed"\n')
    with pytest.raises(
        ConfigError, match=r"no channel 'Chassis.WheelSpeed' .* Chassis.VehicleSpeed"
    ):
        read_recording(path, Mapping.load(m))
    # only an engine's channels: nothing says a sensor, the channels listed
    only = tmp_path / "engine.mf4"
    mdf = asammdf.MDF(version="4.10")
    mdf.append([asammdf.Signal(np.full(50, 900.0), np.arange(50) * 0.1, name="EngineSpeed",
                               unit="rpm")], acq_name="Engine")  # fmt: skip
    mdf.save(str(only), overwrite=True)
    mdf.close()
    with pytest.raises(ConfigError, match=r"decoded channels .* channels: Engine.EngineSpeed"):
        read_recording(only)
    cut = tmp_path / "cut.mf4"
    cut.write_bytes(path.read_bytes()[:5000])
    res = cli("info", str(cut))
    assert res.code == 2 and "cut.mf4" in res.err and "Traceback" not in res.err
    with pytest.raises(InputError):
        read_recording(cut)
