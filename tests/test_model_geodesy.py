import numpy as np
import pytest

from navtool.errors import DataError
from navtool.geodesy import (
    GravityField,
    ecef_to_geodetic,
    enu_to_geodetic,
    geodetic_to_ecef,
    geodetic_to_enu,
    normal_gravity,
)
from navtool.model import GnssFixes, ImuSamples, Origin


def test_imu_validation_and_read_only():
    t = np.arange(5, dtype=np.int64) * 10_000_000
    imu = ImuSamples(t, np.zeros((5, 3)), np.zeros((5, 3)))
    assert imu.rate_hz == pytest.approx(100.0)
    with pytest.raises(ValueError):
        imu.accel_b_mps2[0, 0] = 1.0
    with pytest.raises(DataError, match="strictly increasing"):
        ImuSamples(t[::-1], np.zeros((5, 3)), np.zeros((5, 3)))
    with pytest.raises(DataError, match="NaN"):
        ImuSamples(t, np.full((5, 3), np.nan), np.zeros((5, 3)))
    with pytest.raises(DataError, match="shape"):
        ImuSamples(t, np.zeros((5, 2)), np.zeros((5, 3)))
    with pytest.raises(DataError, match="integer"):
        ImuSamples(t.astype(float), np.zeros((5, 3)), np.zeros((5, 3)))


def test_gnss_nan_only_without_fix():
    t = np.arange(3, dtype=np.int64)
    cov = np.tile(np.eye(3), (3, 1, 1))
    g = GnssFixes(
        t,
        [45.0, np.nan, 45.0],
        [7.0, np.nan, 7.0],
        [0, np.nan, 0],
        cov,
        [0, -1, 0],
        num_sats=[8, 0, 3],
    )
    assert g.has_fix.tolist() == [True, False, False]  # < 4 satellites is no fix (thesis ch. 5)
    with pytest.raises(DataError):
        GnssFixes(t, [45.0, np.nan, 45.0], [7.0, 7.0, 7.0], [0, 0, 0], cov, [0, 0, 0])


def test_wgs84_known_values():
    # equator/prime meridian and the pole: textbook values
    np.testing.assert_allclose(geodetic_to_ecef(0.0, 0.0, 0.0), [6378137.0, 0, 0], atol=1e-6)
    np.testing.assert_allclose(geodetic_to_ecef(90.0, 0.0, 0.0), [0, 0, 6356752.314245], atol=1e-5)
    assert normal_gravity(0.0, 0.0) == pytest.approx(9.7803253359, abs=1e-9)
    assert normal_gravity(90.0, 0.0) == pytest.approx(9.8321849379, abs=1e-6)
    # free-air gradient ≈ -3.086e-6 s^-2
    assert (normal_gravity(45, 1000) - normal_gravity(45, 0)) / 1000 == pytest.approx(
        -3.086e-6, rel=2e-3
    )
    lat, lon, h = ecef_to_geodetic(geodetic_to_ecef(45.07, 7.68, 1234.5))
    assert (lat, lon, h) == pytest.approx((45.07, 7.68, 1234.5), abs=1e-6)


def test_enu_round_trip_and_gravity_direction():
    o = Origin(45.07, 7.68, 240.0)
    p = np.array([[3000.0, -5000.0, 20.0], [0.0, 0.0, 0.0], [-20000.0, 15000.0, -50.0]])
    lat, lon, h = enu_to_geodetic(p, o)
    np.testing.assert_allclose(geodetic_to_enu(lat, lon, h, o), p, atol=1e-6)
    # 1 km north is ~0.008993° of latitude at 45°
    lat1, _, _ = enu_to_geodetic(np.array([0.0, 1000.0, 0.0]), o)
    assert lat1 - 45.07 == pytest.approx(1000 / 111_132.0, rel=2e-3)
    g = GravityField(o)(p)
    # gravity tilts ~1.6 mrad per 10 km away from the origin, pointing back to it
    assert g[0, 0] < 0 and g[0, 1] > 0
    assert np.linalg.norm(g[0, :2]) / 9.8 == pytest.approx(np.hypot(3000, 5000) / 6.37e6, rel=0.01)
