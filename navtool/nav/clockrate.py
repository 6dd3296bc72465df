"""An IMU clock running at another rate than the fixes', found from the fusion; the fixes
re-stamped onto it.

A logger whose clock is not disciplined to GPS time (a microcontroller's crystal or ceramic
resonator, a host clock without NTP) stamps the IMU and the wheels on its own time while the
fixes carry GPS time (or the reverse): their offset grows linearly, 0.3 s over 20 min at
250 ppm. The fusion's time-offset state is a constant (a receiver's latency), so it took the
mean offset and the fixes fell behind the solution along the track at one end of the log and
ahead of it at the other: simulated 20 min drives at 300 / 1000 ppm came out 1.2 / 4.0 m RMS
(0.26 m without), every self-check passing, nothing said.

Found in two steps, so a log without it pays nothing:

1. ``trend``: the fixes' along-track residuals about the fused path, as time ((z − p)·v/|v|²
   at speeds above 3 m/s), averaged per minute and regressed on time. The path itself leans
   toward the fixes (at 300 ppm the trend shows a third of the rate), so this only says
   whether to look (beyond 3 σ of the minute means' scatter).
2. ``rate_from_states``: a pass whose time-offset state may walk (3 ms/√s), its smoothed
   offset regressed on time: 283 / 948 ppm for 300 / 1000 ppm (σ ≈ 25–35 ppm). Taken where it
   is beyond 5 σ and 0.05 s over the log; the log is then fused with the fixes re-stamped
   (``logcheck.gnss_rate``) and the offset constant again (Kelly & Sukhatme 2010 model the
   offset between two clocks as constant; a skew is its first-order extension).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from navtool.geodesy import geodetic_to_enu
from navtool.model import Recording
from navtool.nav.logcheck import gnss_rate

MIN_LOG_S = 300.0  # shorter logs: the residuals' trend is their noise
MIN_SPEED_MPS = 3.0  # along-track time residuals below it are position noise over a crawl
BLOCK_S = 60.0  # the residuals are correlated over seconds (the receiver's slow error)
TREND_SIGMAS = 3.0
RATE_SIGMAS = 5.0
MIN_CHANGE_S = 0.05  # the offset's change over the log worth re-stamping for
MAX_PPM = 5000.0  # a ceramic resonator's 0.5 %: beyond it the "rate" is something else
ROUNDS = 2
RW_S_RTS = 6e-3  # the search pass's random walk on the time offset, s/√s


def along_track_lag(res, gnss) -> tuple[np.ndarray, np.ndarray] | None:
    """(t s, lag s) of the fixes along the fused path: how far each fix sits ahead of the
    path's position at its stamp, in seconds of the path's motion; None without fixes at
    speed."""
    sol = res.solutions.get("fused")
    if sol is None or gnss is None:
        return None
    ok = np.asarray(gnss.has_fix)
    if ok.sum() < 30:
        return None
    tg = np.asarray(gnss.t_ns, np.int64)[ok]
    z = geodetic_to_enu(gnss.lat_deg[ok], gnss.lon_deg[ok], gnss.alt_m[ok], res.origin)[:, :2]
    ts = np.asarray(sol.t_ns)
    inside = (tg >= ts[0]) & (tg <= ts[-1])
    tg, z = tg[inside], z[inside]
    p = np.stack([np.interp(tg, ts, sol.pos_n_m[:, i]) for i in range(2)], 1)
    v = np.stack([np.interp(tg, ts, sol.vel_n_mps[:, i]) for i in range(2)], 1)
    sp = np.hypot(*v.T)
    m = sp > MIN_SPEED_MPS
    if m.sum() < 30:
        return None
    lag = np.einsum("ij,ij->i", z[m] - p[m], v[m]) / sp[m] ** 2
    return (tg[m] - ts[0]) * 1e-9, lag


def trend(t: np.ndarray, lag: np.ndarray) -> tuple[float, float] | None:
    """(slope, its σ) of the per-minute means of ``lag`` against time (s/s), outliers beyond
    4 MAD of the fit left out; None with fewer than five minutes."""
    keep = np.ones(len(t), bool)
    for _ in range(3):
        c = np.polyfit(t[keep], lag[keep], 1)
        r = lag - np.polyval(c, t)
        s = 1.4826 * float(np.median(np.abs(r[keep])))
        keep = np.abs(r) <= 4.0 * max(s, 1e-3)
    b = (t // BLOCK_S).astype(int)
    ks = [k for k in np.unique(b[keep]) if (keep & (b == k)).sum() >= 5]
    if len(ks) < 5:
        return None
    tb = np.array([t[keep & (b == k)].mean() for k in ks])
    lb = np.array([lag[keep & (b == k)].mean() for k in ks])
    cb = np.polyfit(tb, lb, 1)
    rb = lb - np.polyval(cb, tb)
    sk = float(np.std(rb, ddof=2) / np.sqrt(np.sum((tb - tb.mean()) ** 2)))
    return float(cb[0]), sk


def rate_from_states(res) -> tuple[float, float, float] | None:
    """(rate s/s, its σ, the offset's change over the log s) from a pass whose time offset
    walks: its smoothed offset regressed on time, the σ from the offset's own σ a minute
    from either end."""
    st = res.states
    t = (np.asarray(st["t_ns"]) - int(st["t_ns"][0])) * 1e-9
    off = np.asarray(st["gnss_time_offset_s"], float)
    sd = np.asarray(st["sigma_gnss_time_offset_s"], float)
    if t[-1] < MIN_LOG_S:
        return None
    k = float(np.polyfit(t, off, 1)[0])
    i, j = np.searchsorted(t, 60.0), np.searchsorted(t, t[-1] - 60.0)
    sk = float(np.hypot(sd[i], sd[j]) / max(t[j] - t[i], 1.0))
    return k, sk, k * float(t[-1])


def _fits_better(a, b) -> bool:
    """The fixes fit ``b`` better than ``a``: fewer refused or down-weighted, and a smaller
    median normalized innovation."""

    def bad(r):
        c = r.counts.get("gnss", {})
        return c.get("rejected", 0) + c.get("downweighted", 0)

    def nis(r):
        n = r.nis.get("gnss")
        return float(np.median(np.asarray(n)[:, 1])) if n is not None and len(n) else np.inf

    return bad(b) <= bad(a) and nis(b) < nis(a)


def clock_rate(rec: Recording, cfg, res, run):
    """``res`` or, where the IMU's clock runs at another rate than the fixes' (module doc),
    the log fused again with the fixes re-stamped, and said. ``run(cfg)`` fuses ``rec`` with
    a config."""
    f = cfg.filter
    if f.gnss_clock_ppm != "auto" or rec.gnss is None or rec.imu is None:
        return res
    if rec.imu.duration_s < MIN_LOG_S or not res.counts.get("gnss", {}).get("used", 0):
        return res
    ppm, change, out = 0.0, 0.0, res
    for _ in range(ROUNDS):  # (a second round for what the first's estimate fell short by)
        # the fixes on the solution's clock: the IMU's (re-stamped as fused) or their own
        on_imu = f.time_base != "gnss" or not out.init.get("time_base", "").startswith("gnss")
        g = gnss_rate(rec, replace(cfg, filter=replace(f, gnss_clock_ppm=ppm))).gnss
        got = along_track_lag(out, g if on_imu else rec.gnss)
        tr = None if got is None else trend(*got)
        if tr is None or abs(tr[0]) <= TREND_SIGMAS * tr[1]:
            break
        fc = replace(f, gnss_clock_ppm=ppm)
        noise = replace(cfg.noise, gnss_time_offset_rw_s_rts=RW_S_RTS)
        est = rate_from_states(run(replace(cfg, filter=fc, noise=noise)))
        if est is None:
            break
        k, sk, d = est
        if abs(k) <= RATE_SIGMAS * sk or abs(d) < MIN_CHANGE_S:
            break
        if abs(ppm + k * 1e6) > MAX_PPM:
            break  # no clock runs so fast: the pass followed something else (a broken fusion)
        nxt = run(replace(cfg, filter=replace(f, gnss_clock_ppm=round(ppm + k * 1e6, 1))))
        if not _fits_better(out, nxt):
            break  # the re-stamped fixes do not fit better: not a clock
        ppm, change, out = round(ppm + k * 1e6, 1), change + d, nxt
    if out is res:
        return res
    topic = rec.gnss.topic or "gnss"
    out.warnings.insert(
        0,
        f"{topic}: the IMU's clock runs {ppm:+.0f} ppm against the fixes' (their time offset "
        f"moves {change:+.2f} s over the log: a logger clock not disciplined to GPS time, or "
        f"fixes stamped on another clock): the fixes re-stamped onto the IMU's; set [filter] "
        f"gnss_clock_ppm = {ppm:g} to fix it (0: leave the stamps)",
    )
    return out
