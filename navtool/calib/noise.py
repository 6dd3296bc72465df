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


def allan(x: np.ndarray, rate: float, n_tau: int = 40) -> tuple[np.ndarray, np.ndarray]:
    """Overlapping Allan deviation of a rate signal (N, k): (tau s, adev (T, k))."""
    n = len(x)
    theta = np.cumsum(np.r_[np.zeros((1, x.shape[1])), x], axis=0) / rate
    m = np.unique(np.logspace(0, np.log10(max((n - 1) // 9, 2)), n_tau).astype(int))
    out = []
    for mm in m:
        d = theta[2 * mm :] - 2 * theta[mm:-mm] + theta[: -2 * mm]
        tau = mm / rate
        out.append(np.sqrt(np.mean(d**2, axis=0) / (2 * tau**2)))
    return m / rate, np.array(out)


def _line(tau, ad, slope):
    lt, la = np.log10(tau), np.log10(ad)
    loc = np.gradient(la, lt)
    sel = np.abs(loc - slope) < 0.15
    if sel.sum() < 2:
        return None
    b = np.mean(la[sel] - slope * lt[sel])
    return b, (float(tau[sel].min()), float(tau[sel].max()))


def noise_model(t_s: np.ndarray, accel: np.ndarray, gyro: np.ndarray) -> tuple[dict, list[str]]:
    dur = float(t_s[-1] - t_s[0])
    rate = (len(t_s) - 1) / dur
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
    for name, x, unit in (("gyro", gyro, "rps"), ("accel", accel, "mps2")):
        x = x - x.mean(axis=0)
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
        rel = 1.0 / np.sqrt(2.0 * np.maximum(len(x) / (tau * rate) - 1.0, 1.0))
        out[f"{name}_allan"] = {
            "tau_s": tau.tolist(),
            "adev": ad.tolist(),
            "adev_sigma": (ad * rel[:, None]).tolist(),
            "fits": fits,
        }
        if any(np.isnan(rrw)):
            warn.append(f"noise: {name} rate random walk not estimable from {dur:.0f} s")
    return out, warn
