"""Static-segment detection and saturation screening for calibration sessions.

The detector follows imu_tk (Tedaldi, Pretto & Menegatti, "A robust and easy to implement
method for IMU calibration without external equipments", ICRA 2014, §IV-A): the variance of
the accelerometer norm over a sliding window is compared with a threshold that is a multiple
of the variance seen in the quietest part of the log (the initial rest in imu_tk).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from navtool.errors import CalibrationError


@dataclass
class StaticSegments:
    segments: list[tuple[int, int]]  # [start, stop) sample indices
    window_s: float
    threshold: float  # on the windowed std of |accel|, m/s²
    noise_floor: float
    saturated: int  # samples excluded as saturated

    def describe(self) -> str:
        return (
            f"static detector: window {self.window_s:.2f} s, threshold {self.threshold:.4f} "
            f"m/s² (= 4 × noise floor {self.noise_floor:.4f} + 0.002), "
            f"{len(self.segments)} segments, {self.saturated} saturated samples excluded"
        )


def saturated_mask(x: np.ndarray, min_range: float = 0.0) -> np.ndarray:
    """(N,) bool: samples where an axis sits at the log's extreme value in a run (clipping).
    ``min_range``: the smallest full-scale range such a sensor has (in the data's units): an
    extreme below it is no clipping, however often a quantized signal repeats it (a static
    face in raw counts repeats its largest count many times)."""
    bad = np.zeros(len(x), bool)
    for i in range(x.shape[1]):
        a = x[:, i]
        for ext in (a.max(), a.min()):
            at = a == ext
            # a real signal rarely repeats its extreme
            if at.sum() >= 3 and abs(ext) > 0 and abs(ext) >= 0.98 * min_range:
                bad |= at
    return bad


# the smallest full scale of MEMS parts: ±2 g, ±125 °/s (a static pose never reaches them)
ACCEL_MIN_RANGE_MPS2 = 2 * 9.80665
GYRO_MIN_RANGE_RPS = np.radians(125.0)


def find_static(
    t_s: np.ndarray,
    accel: np.ndarray,
    gyro: np.ndarray | None = None,
    window_s: float = 0.5,
    min_len_s: float = 1.0,
    k: float = 4.0,
) -> StaticSegments:
    n = len(t_s)
    rate = (n - 1) / max(t_s[-1] - t_s[0], 1e-9)
    w = max(int(round(window_s * rate)), 3)
    sat = saturated_mask(accel, ACCEL_MIN_RANGE_MPS2)
    if gyro is not None:
        sat |= saturated_mask(gyro, GYRO_MIN_RANGE_RPS)
    # the spread of each axis, not of the norm: a pose change keeps |a| = g, and where the
    # motion between holds was cut out of a recording (a labelled session written hold by
    # hold) only the direction jumps
    a = np.asarray(accel, float)
    c1 = np.cumsum(np.vstack([np.zeros((1, 3)), a]), axis=0)
    c2 = np.cumsum(np.vstack([np.zeros((1, 3)), a**2]), axis=0)
    m = (c1[w:] - c1[:-w]) / w
    std = np.sqrt(np.maximum((c2[w:] - c2[:-w]) / w - m**2, 0).sum(axis=1))
    std = np.r_[std, np.full(n - len(std), std[-1] if len(std) else 0.0)]
    floor = float(np.percentile(std, 5))
    thr = k * floor + 0.002
    quiet = (std < thr) & ~sat
    if gyro is not None:
        g = np.linalg.norm(gyro - np.median(gyro[quiet], axis=0) if quiet.any() else gyro, axis=1)
        quiet &= g < max(float(np.percentile(g, 5)) * 6, 0.02)
    # a window is quiet only if every sample in it is: erode by the window length
    q = quiet.astype(int)
    c = np.cumsum(np.r_[0, q])
    full = (c[w:] - c[:-w]) == w
    quiet2 = np.zeros(n, bool)
    quiet2[: len(full)] = full
    edges = np.diff(np.r_[0, quiet2.astype(int), 0])
    starts = np.nonzero(edges == 1)[0]
    stops = np.nonzero(edges == -1)[0]
    min_len = int(min_len_s * rate)
    segs = [(int(a), int(b)) for a, b in zip(starts, stops) if b - a >= min_len]
    return StaticSegments(segs, window_s, thr, floor, int(sat.sum()))


def require_static(st: StaticSegments, what: str, at_least: int = 1) -> None:
    if len(st.segments) < at_least:
        raise CalibrationError(
            f"{what}: found {len(st.segments)} static segment(s) of ≥ 1 s, need {at_least}; "
            f"{st.describe()}; hold the sensor still for a few seconds in each pose"
        )
