"""IMU noise from a static log by Allan deviation (IEEE Std 952-1997, annex C; El-Sheimy, Hou
& Niu, "Analysis and modeling of inertial sensors using Allan variance", IEEE TIM 2008).

Per axis: overlapping Allan deviation on log-spaced cluster times; the white-noise density
(ARW/VRW) is read on the −½ slope line at τ = 1 s, bias instability as the minimum of the
curve divided by 0.664 (flicker floor), rate random walk on the +½ slope line at τ = 3 s.
Each line is fitted to the points where the local slope is within ±0.15 of its value.
"""

from __future__ import annotations

import numpy as np

from navtool.errors import CalibrationError


def allan(x, rate: float, n_tau: int = 40) -> tuple[np.ndarray, np.ndarray]:
    """Overlapping Allan deviation of a rate signal (N, k), or of several stretches of it
    (a list: each rest of a log with moves between them): (tau s, adev (T, k)). Over
    stretches the squared second differences are pooled at each τ from every stretch long
    enough for it (Allan variance is a mean over clusters: clusters from several
    uninterrupted records of one sensor estimate the same quantity)."""
    xs = [np.asarray(x)] if not isinstance(x, (list, tuple)) else [np.asarray(v) for v in x]
    n = max(len(v) for v in xs)
    m = np.unique(np.logspace(0, np.log10(max((n - 1) // 9, 2)), n_tau).astype(int))
    thetas = [np.cumsum(np.r_[np.zeros((1, v.shape[1])), v], axis=0) / rate for v in xs]
    out, taus = [], []
    for mm in m:
        tot, cnt = 0.0, 0
        for theta in thetas:
            if len(theta) <= 2 * mm:
                continue
            d = theta[2 * mm :] - 2 * theta[mm:-mm] + theta[: -2 * mm]
            tot = tot + np.sum(d**2, axis=0)
            cnt += len(d)
        if cnt == 0:
            continue
        tau = mm / rate
        out.append(np.sqrt(tot / cnt / (2 * tau**2)))
        taus.append(tau)
    return np.array(taus), np.array(out)


def _line(tau, ad, slope):
    lt, la = np.log10(tau), np.log10(ad)
    loc = np.gradient(la, lt)
    sel = np.abs(loc - slope) < 0.15
    if sel.sum() < 2:
        return None
    b = np.mean(la[sel] - slope * lt[sel])
    return b, (float(tau[sel].min()), float(tau[sel].max()))


def noise_model(t_s, accel, gyro) -> tuple[dict, list[str]]:
    """Noise figures of one rest (arrays) or of several (lists of arrays, one per rest)."""
    if not isinstance(t_s, (list, tuple)):
        t_s, accel, gyro = [t_s], [accel], [gyro]
    dur = float(sum(t[-1] - t[0] for t in t_s))
    rate = float(np.median([(len(t) - 1) / (t[-1] - t[0]) for t in t_s]))
    n_all = sum(len(t) for t in t_s)
    warn = []
    if dur < 5:
        raise CalibrationError(
            f"noise: the static stretch lasts {dur:.1f} s; Allan analysis needs at least 5 s "
            "(white noise only), ideally hours (bias instability, rate random walk)"
        )
    if dur < 3600:
        warn.append(
            f"noise: {dur / 60:.1f} min of data estimate white noise (ARW/VRW) well; "
            "bias instability needs ≳ 30 min and rate random walk ≳ 2 h: those figures "
            "are lower bounds or missing"
        )
    out: dict = {"duration_s": dur, "rate_hz": rate}
    for name, xs, unit in (("gyro", gyro, "rps"), ("accel", accel, "mps2")):
        x = [v - v.mean(axis=0) for v in xs]
        tau, ad = allan(x, rate)
        wn, bi, rrw, fits = [], [], [], []
        for k in range(3):
            a = _line(tau, ad[:, k], -0.5)
            b = _line(tau, ad[:, k], 0.5)
            wn.append(10 ** a[0] if a else float("nan"))  # value of the −½ line at τ = 1
            rrw.append(10 ** b[0] * np.sqrt(3) if b else float("nan"))  # K = σ(3)… IEEE 952
            bi.append(float(ad[:, k].min()) / 0.664)
            fits.append({"white": a[1] if a else None, "rrw": b[1] if b else None})
        key_w = "arw" if name == "gyro" else "vrw"
        out[f"{name}_{key_w}_{unit}_rthz"] = wn
        out[f"{name}_bias_instability_{unit}"] = bi
        out[f"{name}_rrw_{unit}_rts"] = rrw
        # 1-σ confidence of each point: δσ/σ = 1/√(2 (N/m − 1)) for N samples and m per
        # cluster (IEEE Std 952-1997 Annex C; El-Sheimy, Hou & Niu 2008, eq. 5)
        rel = 1.0 / np.sqrt(2.0 * np.maximum(n_all / (tau * rate) - 1.0, 1.0))
        out[f"{name}_allan"] = {
            "tau_s": tau.tolist(),
            "adev": ad.tolist(),
            "adev_sigma": (ad * rel[:, None]).tolist(),
            "fits": fits,
        }
        if any(np.isnan(rrw)):
            warn.append(f"noise: {name} rate random walk not estimable from {dur:.0f} s")
    return out, warn
