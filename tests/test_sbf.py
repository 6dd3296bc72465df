"""Septentrio SBF logs: two real mosaic-X5 logs (pysbf2's test data, BSD licence: a
PVTGeodetic epoch with PosCovGeodetic/VelCovGeodetic, 58 PVTCartesian epochs with their ECEF
covariance) read against pysbf2's own decoding, and a simulated drive's fixes written with
pysbf2's SBFMessage, read back and fused; bad input is one line."""

from __future__ import annotations

import datetime as dt

import numpy as np
import pytest
from conftest import DATA, truth_rms

from navtool.errors import InputError
from navtool.io import read_recording, write_recording
from navtool.model import replace
from navtool.nav import fuse
from navtool.sim import simulate

SBF = DATA / "pysbf2_septentrio_x5"


def test_real_pvt_geodetic_epoch():
    """The X5's PVTGeodetic: 53.34405249°N 2.24668599°W (pysbf2's test values), its height
    above the ellipsoid, SBAS (mode 6), 36 satellites, at 14:07:09 UTC (GPS week 2367, TOW
    482847 s less 18 leap seconds); σ from PosCovGeodetic (east √0.0983 m², north √0.1618,
    up √0.4769), the velocity's from VelCovGeodetic."""
    r = read_recording(SBF / "x5_pvtgeod.sbf")
    g = r.gnss
    assert len(g) == 1
    assert g.lat_deg[0] == pytest.approx(53.34405249, abs=1e-8)
    assert g.lon_deg[0] == pytest.approx(-2.24668599, abs=1e-8)
    assert g.alt_m[0] == pytest.approx(131.18596542546626, abs=1e-6)
    assert int(g.status[0]) == 1 and int(g.num_sats[0]) == 36
    assert g.t_ns[0] == int(dt.datetime(2025, 5, 23, 14, 7, 9, tzinfo=dt.UTC).timestamp() * 1e9)
    # the reader's floor-free covariance (a metre-class fix: no RTK float floor)
    np.testing.assert_allclose(
        np.sqrt(np.diag(g.pos_cov_m2[0])),
        np.sqrt([0.09827368706464767, 0.16179977357387543, 0.47691863775253296]),
        rtol=1e-6,
    )
    assert g.pos_cov_m2[0][0, 1] == pytest.approx(0.014659467153251171, rel=1e-6)
    np.testing.assert_allclose(g.vel_n_mps[0], [-0.0007957226, 0.0012262271, 0.0004817132])
    assert g.vel_cov_m2ps2[0][1, 1] == pytest.approx(2.607271926535759e-05, rel=1e-6)


def test_real_pvt_cartesian_log():
    """58 s of PVTCartesian at 1 Hz (standalone, 14–15 satellites): positions from ECEF as
    navtool's own ECEF → geodetic gives them, the ECEF covariance rotated to ENU keeps its
    trace and its 2DRMS is the block's HAccuracy (9.43 m for the first epoch)."""
    from pysbf2 import SBFReader

    r = read_recording(SBF / "x5_pvtcart.sbf")
    g = r.gnss
    assert len(g) == 58 and np.all(np.diff(g.t_ns) == 1_000_000_000)
    with open(SBF / "x5_pvtcart.sbf", "rb") as f:
        first = next(m for _, m in SBFReader(f) if m.identity == "PVTCartesian")
    with open(SBF / "x5_pvtcart.sbf", "rb") as f:
        pc = next(m for _, m in SBFReader(f) if m.identity == "PosCovCartesian")
    from navtool.geodesy import ecef_to_geodetic

    lat, lon, h = ecef_to_geodetic(np.array([first.X, first.Y, first.Z]))
    assert g.lat_deg[0] == pytest.approx(float(lat), abs=1e-9)
    assert g.alt_m[0] == pytest.approx(float(h), abs=1e-4)
    c = g.pos_cov_m2[0]
    assert 2 * np.sqrt(c[0, 0] + c[1, 1]) == pytest.approx(first.HAccuracy, rel=0.01)
    assert np.trace(c) == pytest.approx(pc.Cov_xx + pc.Cov_yy + pc.Cov_zz, rel=1e-5)
    assert (g.status == 0).all() and set(g.num_sats.tolist()) == {14, 15}


def _gps_week_tow_ms(t_ns: int) -> tuple[int, int]:
    s = t_ns / 1e9 - 315964800 + 18  # UTC → GPS seconds (18 leap seconds since 2017)
    return int(s // 604800), int(round((s % 604800) * 1000))


def test_simulated_drive_written_as_sbf_fuses_as_its_own_fixes(tmp_path):
    """A drive's fixes as PVTGeodetic + PosCovGeodetic blocks (pysbf2's own serializer), its
    IMU and wheels in an MCAP: fused together as well as the drive with its own fixes."""
    from pysbf2 import SBFMessage

    rec = simulate("drive", seed=5, duration_s=120, n_outages=0)
    g = rec.gnss
    blocks = []
    for i in range(len(g)):
        wn, tow = _gps_week_tow_ms(int(g.t_ns[i]))
        c = np.asarray(g.pos_cov_m2[i])
        # (no receiver velocity in the drive: the guide's "do not use", −2e10)
        v = np.asarray(g.vel_n_mps[i]) if g.vel_n_mps is not None else np.full(3, -2e10)
        blocks.append(SBFMessage("PVTGeodetic", TOW=tow, WNc=wn, Type=1, Error=0,
                                 Latitude=np.radians(g.lat_deg[i]),
                                 Longitude=np.radians(g.lon_deg[i]), Height=float(g.alt_m[i]),
                                 Ve=float(v[0]), Vn=float(v[1]), Vu=float(v[2]), NrSV=12,
                                 HAccuracy=3.0, VAccuracy=5.0).serialize())  # fmt: skip
        blocks.append(SBFMessage("PosCovGeodetic", TOW=tow, WNc=wn, Type=1, Error=0,
                                 Cov_latlat=c[1, 1], Cov_lonlon=c[0, 0], Cov_hgthgt=c[2, 2],
                                 Cov_latlon=c[0, 1]).serialize())  # fmt: skip
    (tmp_path / "rx.sbf").write_bytes(b"".join(blocks))
    imu = write_recording(replace(rec, gnss=None, references={}), tmp_path / "imu.mcap")
    r = read_recording([imu, tmp_path / "rx.sbf"])
    assert len(r.gnss) == len(g)
    np.testing.assert_allclose(r.gnss.lat_deg, g.lat_deg, atol=1e-9)
    np.testing.assert_array_equal(r.gnss.t_ns, g.t_ns)
    np.testing.assert_allclose(r.gnss.pos_cov_m2[:, 0, 0], g.pos_cov_m2[:, 0, 0], rtol=1e-5)
    assert truth_rms(fuse(r), rec) < 1.1 * truth_rms(fuse(rec), rec) + 0.05


def test_sbf_without_pvt_and_damaged_blocks(tmp_path, cli):
    from pysbf2 import SBFMessage

    p = tmp_path / "nopvt.sbf"
    p.write_bytes(b"".join(SBFMessage("DOP", TOW=1000, WNc=2300).serialize() for _ in range(3)))
    with pytest.raises(InputError, match="without PVTGeodetic/PVTCartesian.*DOP"):
        read_recording(p)
    good = (SBF / "x5_pvtcart.sbf").read_bytes()
    bad = bytearray(good)
    bad[500:520] = b"\xff" * 20  # a damaged block: skipped, counted
    (tmp_path / "bad.sbf").write_bytes(bytes(bad))
    r = read_recording(tmp_path / "bad.sbf")
    assert 50 <= len(r.gnss) < 58 and "damaged blocks skipped" in " ".join(r.provenance["notes"])
    assert r.gnss.vel_n_mps is not None
    r = cli("info", tmp_path / "nopvt.sbf")
    assert r.code == 2 and len(r.err.strip().splitlines()) == 1
