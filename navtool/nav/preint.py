"""IMU preintegration between filter epochs, vectorized over all epochs at once.

Between epochs i and j the strapdown increments ΔR, Δv, Δp (in the body frame at i) and their
Jacobians with respect to the accelerometer and gyro biases follow Forster, Carlone,
Dellaert & Scaramuzza, "On-Manifold Preintegration for Real-Time Visual-Inertial Odometry",
IEEE T-RO 2017, eq. 33–38 and appendix B (bias Jacobians). The sample loop is compiled
(``navtool.nav.kernels.preint``); the cost is linear in log length.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from navtool.nav import kernels


@dataclass
class Preintegrated:
    """Per epoch interval (M,): T s, dR (M,3,3), dv, dp (M,3) and bias Jacobians (M,3,3)."""

    T: np.ndarray
    dR: np.ndarray
    dv: np.ndarray
    dp: np.ndarray
    JR_g: np.ndarray
    Jv_a: np.ndarray
    Jv_g: np.ndarray
    Jp_a: np.ndarray
    Jp_g: np.ndarray
    gyro_mean: np.ndarray  # (M, 3) mean raw rate (static detection, ZARU)
    accel_mean: np.ndarray
    accel_std: np.ndarray  # (M,) std of |accel| inside the interval
    gyro_std: np.ndarray


def preintegrate(
    t_s: np.ndarray,
    accel: np.ndarray,
    gyro: np.ndarray,
    bounds: np.ndarray,
    ba: np.ndarray,
    bg: np.ndarray,
) -> Preintegrated:
    """Preintegrate samples ``bounds[s] ≤ k < bounds[s+1]`` for every interval s.

    t_s: (N,) s; accel (N,3) m/s², gyro (N,3) rad/s, body frame; bounds (M+1,) indices;
    ba, bg: (M,3) or (3,) bias linearization points. Sample k acts over [t_k, t_{k+1}).
    """
    m = len(bounds) - 1
    accel = np.ascontiguousarray(accel, dtype=float)
    gyro = np.ascontiguousarray(gyro, dtype=float)
    bounds = np.asarray(bounds, np.int64)
    ba = np.ascontiguousarray(np.broadcast_to(ba, (m, 3)), dtype=float)
    bg = np.ascontiguousarray(np.broadcast_to(bg, (m, 3)), dtype=float)
    T, dR, dv, dp, JR, Jva, Jvg, Jpa, Jpg = kernels.preint(
        np.ascontiguousarray(t_s, dtype=float), accel, gyro, bounds, ba, bg
    )
    # statistics for static detection
    gm, am, a_std, g_std = kernels.interval_stats(accel, gyro, bounds)
    return Preintegrated(T, dR, dv, dp, JR, Jva, Jvg, Jpa, Jpg, gm, am, a_std, g_std)
