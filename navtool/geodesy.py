"""WGS-84 geodesy: geodetic ↔ ECEF ↔ local ENU tangent plane, normal gravity, Earth rate.

Formulas: NIMA TR8350.2 (WGS-84 constants, Somigliana normal gravity with the second-order
height correction, eq. 4-1 and 4-3); ECEF→geodetic by Bowring's method with one refinement
(sub-millimetre for terrestrial heights). The ENU frame is the tangent plane at ``Origin``;
it is Earth-fixed, so it rotates with the Earth at ``OMEGA_IE``.
"""

from __future__ import annotations

import numpy as np

from navtool.model import Origin

A = 6378137.0  # semi-major axis, m
F = 1 / 298.257223563
B = A * (1 - F)
E2 = F * (2 - F)  # first eccentricity squared
EP2 = E2 / (1 - E2)
OMEGA_IE = 7.292115e-5  # Earth rotation rate, rad/s
GM = 3.986004418e14
GAMMA_E = 9.7803253359  # normal gravity at the equator, m/s²
K_SOM = 0.00193185265241  # Somigliana constant
M_RATIO = OMEGA_IE**2 * A**2 * B / GM
G0_STANDARD = 9.80665


def geodetic_to_ecef(lat_deg, lon_deg, alt_m) -> np.ndarray:
    """(…) degrees, m → (…, 3) ECEF m."""
    lat = np.radians(lat_deg)
    lon = np.radians(lon_deg)
    s, c = np.sin(lat), np.cos(lat)
    n = A / np.sqrt(1 - E2 * s * s)
    h = np.asarray(alt_m, dtype=float)
    return np.stack(
        [(n + h) * c * np.cos(lon), (n + h) * c * np.sin(lon), (n * (1 - E2) + h) * s], axis=-1
    )


def ecef_to_geodetic(xyz: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(…, 3) ECEF m → (lat_deg, lon_deg, alt_m)."""
    xyz = np.asarray(xyz, dtype=float)
    x, y, z = xyz[..., 0], xyz[..., 1], xyz[..., 2]
    p = np.hypot(x, y)
    lon = np.arctan2(y, x)
    th = np.arctan2(z * A, p * B)
    lat = np.arctan2(z + EP2 * B * np.sin(th) ** 3, p - E2 * A * np.cos(th) ** 3)
    for _ in range(2):  # refinement: Bowring's start is already µm-close near the surface
        s = np.sin(lat)
        n = A / np.sqrt(1 - E2 * s * s)
        h = p / np.cos(lat) - n
        lat = np.arctan2(z, p * (1 - E2 * n / (n + h)))
    s = np.sin(lat)
    n = A / np.sqrt(1 - E2 * s * s)
    h = p / np.cos(lat) - n
    return np.degrees(lat), np.degrees(lon), h


def rot_enu_ecef(lat_deg: float, lon_deg: float) -> np.ndarray:
    """3×3 matrix mapping ECEF vectors into the ENU frame at (lat, lon)."""
    la, lo = np.radians(lat_deg), np.radians(lon_deg)
    sl, cl, so, co = np.sin(la), np.cos(la), np.sin(lo), np.cos(lo)
    return np.array([[-so, co, 0.0], [-sl * co, -sl * so, cl], [cl * co, cl * so, sl]])


def geodetic_to_enu(lat_deg, lon_deg, alt_m, origin: Origin) -> np.ndarray:
    """Geodetic → (…, 3) ENU metres in the tangent plane at ``origin``. A point without a
    height (NaN: a 2-D fix) is placed at the origin's height with its up component NaN."""
    alt = np.asarray(alt_m, float)
    flat = ~np.isfinite(alt)
    if flat.any():
        alt = np.where(flat, origin.alt_m, alt)
    d = geodetic_to_ecef(lat_deg, lon_deg, alt) - geodetic_to_ecef(
        origin.lat_deg, origin.lon_deg, origin.alt_m
    )
    enu = d @ rot_enu_ecef(origin.lat_deg, origin.lon_deg).T
    if flat.any():
        enu[..., 2] = np.where(flat, np.nan, enu[..., 2])
    return enu


def enu_to_geodetic(pos_n_m: np.ndarray, origin: Origin):
    """(…, 3) ENU metres about ``origin`` → (lat_deg, lon_deg, alt_m)."""
    r = rot_enu_ecef(origin.lat_deg, origin.lon_deg)
    xyz = np.asarray(pos_n_m, dtype=float) @ r + geodetic_to_ecef(
        origin.lat_deg, origin.lon_deg, origin.alt_m
    )
    return ecef_to_geodetic(xyz)


# U.S. Standard Atmosphere 1976, troposphere (NOAA/NASA/USAF, 1976, eq. 33a): h = T₀/L
# (1 − (p/p₀)^(R L / g M)), T₀/L = 44 330.8 m, R L / (g M) = 0.190263
ISA_T0_OVER_L_M = 44330.8
ISA_EXPONENT = 0.190263
SEA_LEVEL_PA = 101325.0


def pressure_altitude_m(pressure_pa, p0_pa: float = SEA_LEVEL_PA) -> np.ndarray:
    """Height (m) above where the static pressure is ``p0_pa`` (Pa), standard atmosphere; a
    1 hPa change near sea level is ~8.4 m."""
    return ISA_T0_OVER_L_M * (1.0 - (np.asarray(pressure_pa, float) / p0_pa) ** ISA_EXPONENT)


def altitude_pressure_pa(height_m, p0_pa: float = SEA_LEVEL_PA) -> np.ndarray:
    """Static pressure (Pa) at ``height_m`` above where it is ``p0_pa``: the inverse."""
    h = np.asarray(height_m, float)
    return p0_pa * (1.0 - h / ISA_T0_OVER_L_M) ** (1.0 / ISA_EXPONENT)


def normal_gravity(lat_deg, alt_m) -> np.ndarray:
    """Magnitude of WGS-84 normal gravity (Somigliana + height correction), m/s²."""
    s2 = np.sin(np.radians(lat_deg)) ** 2
    g0 = GAMMA_E * (1 + K_SOM * s2) / np.sqrt(1 - E2 * s2)
    h = np.asarray(alt_m, dtype=float)
    return g0 * (1 - 2 / A * (1 + F + M_RATIO - 2 * F * s2) * h + 3 / A**2 * h * h)


def earth_rate_n(origin: Origin) -> np.ndarray:
    """Earth rotation vector (3,) rad/s expressed in the ENU frame at ``origin``."""
    la = np.radians(origin.lat_deg)
    return np.array([0.0, OMEGA_IE * np.cos(la), OMEGA_IE * np.sin(la)])


class GravityField:
    """Normal gravity vector in the fixed ENU frame at ``origin`` for positions near it.

    The vector points along minus the ellipsoid normal at the point, so its direction tilts
    by ~1.6 mrad per 10 km from the origin (a flat-Earth constant would not). Evaluated from
    a first-order expansion about the origin: exact to ~1e-7 m/s² within 50 km.
    """

    def __init__(self, origin: Origin):
        self.origin = origin
        g = float(normal_gravity(origin.lat_deg, origin.alt_m))
        self.g0 = g
        # local radii of curvature (meridian M, prime vertical N)
        s2 = np.sin(np.radians(origin.lat_deg)) ** 2
        n = A / np.sqrt(1 - E2 * s2)
        m = A * (1 - E2) / (1 - E2 * s2) ** 1.5
        self._rn = n + origin.alt_m
        self._rm = m + origin.alt_m
        dg_dh = -2 * g / A * (1 + F + M_RATIO - 2 * F * s2)
        self._dg_dh = dg_dh
        d = 1e-3
        self._dg_dn = float(
            normal_gravity(origin.lat_deg + d, origin.alt_m)
            - normal_gravity(origin.lat_deg - d, origin.alt_m)
        ) / (2 * np.radians(d) * m)

    def at(self, p) -> np.ndarray:
        """Scalar fast path of ``__call__`` for one (3,) position."""
        e, nn, u = float(p[0]), float(p[1]), float(p[2])
        h = u + 0.5 * (e * e / self._rn + nn * nn / self._rm)
        g = self.g0 + self._dg_dh * h + self._dg_dn * nn
        return np.array([-g * e / self._rn, -g * nn / self._rm, -g])

    def __call__(self, pos_n_m: np.ndarray) -> np.ndarray:
        p = np.asarray(pos_n_m, dtype=float)
        e, nn, u = p[..., 0], p[..., 1], p[..., 2]
        # the local vertical tilts outward: up ≈ (e/RN, n/RM, 1); the tangent plane rises
        # above the ellipsoid by d²/2R, which lowers gravity with height
        h = u + 0.5 * (e * e / self._rn + nn * nn / self._rm)
        g = self.g0 + self._dg_dh * h + self._dg_dn * nn
        gx = -g * e / self._rn
        gy = -g * nn / self._rm
        gz = -g * np.ones_like(u)
        return np.stack([gx, gy, gz], axis=-1)


def magnetic_declination_deg(
    lat_deg: float, lon_deg: float, alt_m: float, t_ns: int
) -> float | None:
    """Declination (deg, east positive) from the World Magnetic Model for the date of
    ``t_ns`` (epoch ns; relative stamps use the newest model's epoch). None when the model
    cannot be evaluated. WMM via pygeomag (NOAA NCEI coefficient files shipped with it)."""
    r = _wmm(lat_deg, lon_deg, alt_m, t_ns)
    return None if r is None else float(r.d)


def magnetic_inclination_deg(
    lat_deg: float, lon_deg: float, alt_m: float, t_ns: int
) -> float | None:
    """Inclination (dip, deg, positive when the field points below the horizon: the northern
    hemisphere) from the World Magnetic Model, as ``magnetic_declination_deg``."""
    r = _wmm(lat_deg, lon_deg, alt_m, t_ns)
    return None if r is None else float(r.i)


def _wmm(lat_deg: float, lon_deg: float, alt_m: float, t_ns: int):
    """pygeomag's WMM result at the place and date, or None."""
    try:
        from pygeomag import GeoMag
    except ImportError:  # pragma: no cover
        return None
    import datetime as _dt

    models = (
        (2015.0, "WMM_2010.COF"),
        (2020.0, "WMM_2015v2.COF"),
        (2025.0, "WMM_2020.COF"),
        (1e9, "WMM_2025.COF"),
    )
    if t_ns > 10**18:  # after 2001: an epoch stamp
        d = _dt.datetime.fromtimestamp(t_ns * 1e-9, tz=_dt.timezone.utc)
        year = d.year + (d.timetuple().tm_yday - 1) / 365.25
    else:
        year = 2025.0
    name = next(f for y, f in models if year < y)
    try:
        gm = GeoMag(coefficients_file=f"wmm/{name}")
        r = gm.calculate(
            glat=float(lat_deg),
            glon=float(lon_deg),
            alt=float(alt_m) / 1000.0,
            time=year,
            allow_date_outside_lifespan=True,
        )
        return r
    except Exception:  # an unusual date or coefficient file: the caller keeps its default
        return None
