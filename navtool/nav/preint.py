"""IMU preintegration between filter epochs, vectorized over all epochs at once.

Between epochs i and j the strapdown increments ΔR, Δv, Δp (in the body frame at i) and their
Jacobians with respect to the accelerometer and gyro biases follow Forster, Carlone,
Dellaert & Scaramuzza, "On-Manifold Preintegration for Real-Time Visual-Inertial Odometry",
IEEE T-RO 2017, eq. 33–38 and appendix B (bias Jacobians). The loop runs over the position
inside an epoch (≈ IMU rate / epoch rate steps), each step a batched operation over every
epoch, so the cost is linear in log length with a small constant.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from navtool.nav.so3 import exp, right_jacobian, skew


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
    start = bounds[:-1]
    length = np.diff(bounds)
    ba = np.broadcast_to(ba, (m, 3))
    bg = np.broadcast_to(bg, (m, 3))
    dt_all = np.diff(t_s, append=t_s[-1])
    dR = np.broadcast_to(np.eye(3), (m, 3, 3)).copy()
    dv = np.zeros((m, 3))
    dp = np.zeros((m, 3))
    JR = np.zeros((m, 3, 3))
    Jva = np.zeros((m, 3, 3))
    Jvg = np.zeros((m, 3, 3))
    Jpa = np.zeros((m, 3, 3))
    Jpg = np.zeros((m, 3, 3))
    T = np.zeros(m)
    eye = np.eye(3)
    for j in range(int(length.max()) if m else 0):
        act = np.nonzero(j < length)[0]
        k = start[act] + j
        dt = dt_all[k]
        a = accel[k] - ba[act]
        w = gyro[k] - bg[act]
        R = dR[act]
        Ra = np.einsum("nij,nj->ni", R, a)
        dt1 = dt[:, None]
        dt2 = dt[:, None, None]
        dp[act] += dv[act] * dt1 + 0.5 * Ra * dt1**2
        ask = skew(a)
        RaskJ = R @ ask @ JR[act]
        Jpa[act] += Jva[act] * dt2 - 0.5 * R * dt2**2
        Jpg[act] += Jvg[act] * dt2 - 0.5 * RaskJ * dt2**2
        dv[act] += Ra * dt1
        Jva[act] -= R * dt2
        Jvg[act] -= RaskJ * dt2
        phi = w * dt1
        E = exp(phi)
        JR[act] = np.swapaxes(E, 1, 2) @ JR[act] - right_jacobian(phi) * dt2
        dR[act] = R @ E
        T[act] += dt
    # statistics for static detection
    idx = np.repeat(np.arange(m), length)
    cnt = np.maximum(length, 1)[:, None]
    sel = np.concatenate([np.arange(s, s + n) for s, n in zip(start, length)]) if m else []
    gm = np.zeros((m, 3))
    am = np.zeros((m, 3))
    np.add.at(gm, idx, gyro[sel])
    np.add.at(am, idx, accel[sel])
    gm /= cnt
    am /= cnt
    an = np.linalg.norm(accel[sel], axis=1)
    an_mean = np.bincount(idx, an, m) / cnt[:, 0]
    a_std = np.sqrt(np.maximum(np.bincount(idx, an**2, m) / cnt[:, 0] - an_mean**2, 0))
    gd = np.linalg.norm(gyro[sel] - gm[idx], axis=1)
    g_std = np.sqrt(np.bincount(idx, gd**2, m) / cnt[:, 0])
    del eye
    return Preintegrated(T, dR, dv, dp, JR, Jva, Jvg, Jpa, Jpg, gm, am, a_std, g_std)
