"""Scoring a fusion against its own GNSS fixes where they were hidden (``--gnss-outage``).

A log without an independent reference can still be scored: mask windows of GNSS, fuse, and
compare the bridged solution with the fixes that were hidden. Drift of a window = largest
horizontal error at the hidden fixes / distance the fixes' track covers in it (the protocol of
``shared/data/css_canedge_car_mf4/scoring_windows.json``). The solution is taken at the GNSS
antenna (the estimated lever arm), so the fixes are compared with the point they measure.
"""

from __future__ import annotations

import numpy as np

from navtool.geodesy import geodetic_to_enu
from navtool.model import GnssFixes, Trajectory, seconds


def antenna_track(sol: Trajectory, t_state_ns: np.ndarray, lever_m: np.ndarray) -> np.ndarray:
    """ENU antenna positions at the solution's epochs: p + R_nv l_ant (l_ant: (N, 3) or (3,),
    vehicle frame, interpolated from the states' stamps)."""
    from scipy.spatial.transform import Rotation

    lev = np.asarray(lever_m, float)
    if lev.ndim == 2:
        lev = np.stack([np.interp(sol.t_ns, t_state_ns, lev[:, i]) for i in range(3)], axis=1)
    return np.asarray(sol.pos_n_m) + Rotation.from_quat(sol.quat_nb_xyzw).apply(lev)


def _at(t_ns: np.ndarray, sol_t: np.ndarray, pos: np.ndarray) -> np.ndarray:
    t = (t_ns - sol_t[0]).astype(float)
    ts = (sol_t - sol_t[0]).astype(float)
    return np.stack([np.interp(t, ts, pos[:, i]) for i in range(pos.shape[1])], axis=1)


def score_masked(
    sol: Trajectory,
    ant_pos: np.ndarray,
    gnss: GnssFixes,
    windows_s: list[tuple[float, float]],
    t0_ns: int,
    gnss_shift_s: float = 0.0,
    rms_span_s: tuple[float, float] | None = None,
) -> dict:
    """Per window (start s, duration s on the clock of ``t0_ns``): hidden fixes, distance,
    max horizontal error, drift %; and the horizontal RMS at the unmasked fixes inside
    ``rms_span_s``. ``gnss_shift_s`` is added to the fix stamps (their latency)."""
    ok = gnss.has_fix
    tg = seconds(gnss.t_ns, t0_ns) + gnss_shift_s
    enu = geodetic_to_enu(gnss.lat_deg, gnss.lon_deg, gnss.alt_m, sol.origin)
    t_ns = t0_ns + np.round(tg * 1e9).astype(np.int64)
    inside_any = np.zeros(len(tg), bool)
    rows = []
    for a, d in windows_s:
        m = ok & (tg >= a) & (tg < a + d)
        inside_any |= (tg >= a) & (tg < a + d)
        if m.sum() < 2:
            continue
        p = _at(t_ns[m], sol.t_ns, ant_pos)
        e = np.hypot(*(p[:, :2] - enu[m, :2]).T)
        dist = float(np.sum(np.hypot(*np.diff(enu[m, :2], axis=0).T)))
        rows.append(
            {
                "start_s": a,
                "duration_s": d,
                "fixes": int(m.sum()),
                "distance_m": dist,
                "max_error_m": float(e.max()),
                "end_error_m": float(e[-1]),
                "drift_pct": 100.0 * float(e.max()) / max(dist, 1e-9),
            }
        )
    out = {"windows": rows}
    if rows:
        d = [r["drift_pct"] for r in rows]
        out["drift_pct"] = {"median": float(np.median(d)), "max": float(np.max(d))}
    span = rms_span_s or (tg[ok].min(), tg[ok].max())
    m = ok & ~inside_any & (tg >= span[0]) & (tg <= span[1])
    m &= (t_ns >= sol.t_ns[0]) & (t_ns <= sol.t_ns[-1])
    if m.any():
        p = _at(t_ns[m], sol.t_ns, ant_pos)
        e = np.hypot(*(p[:, :2] - enu[m, :2]).T)
        out["rms_outside_m"] = float(np.sqrt(np.mean(e**2)))
        out["fixes_outside"] = int(m.sum())
    return out
