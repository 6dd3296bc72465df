"""Small SO(3) helpers on plain arrays (batched where marked), faster than per-call scipy in
the filter's inner loop. Rotation matrices map body → navigation (``R_nb``)."""

from __future__ import annotations

import math

import numpy as np


def skew3(v) -> np.ndarray:
    """(3,) → (3, 3) cross-product matrix (fast path for the filter loop)."""
    x, y, z = float(v[0]), float(v[1]), float(v[2])
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def exp3(phi) -> np.ndarray:
    """Rodrigues for one rotation vector (fast path for the filter loop)."""
    x, y, z = float(phi[0]), float(phi[1]), float(phi[2])
    th2 = x * x + y * y + z * z
    if th2 < 1e-16:
        a, b = 1.0 - th2 / 6.0, 0.5 - th2 / 24.0
    else:
        th = math.sqrt(th2)
        a, b = math.sin(th) / th, (1.0 - math.cos(th)) / th2
    return np.array(
        [
            [1.0 - b * (y * y + z * z), -a * z + b * x * y, a * y + b * x * z],
            [a * z + b * x * y, 1.0 - b * (x * x + z * z), -a * x + b * y * z],
            [-a * y + b * x * z, a * x + b * y * z, 1.0 - b * (x * x + y * y)],
        ]
    )


def cross3(a, b) -> np.ndarray:
    return np.array(
        [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
    )


def skew(v: np.ndarray) -> np.ndarray:
    """(3,) → (3, 3) or (N, 3) → (N, 3, 3) cross-product matrices."""
    v = np.asarray(v, dtype=float)
    s = np.zeros(v.shape[:-1] + (3, 3))
    s[..., 0, 1], s[..., 0, 2] = -v[..., 2], v[..., 1]
    s[..., 1, 0], s[..., 1, 2] = v[..., 2], -v[..., 0]
    s[..., 2, 0], s[..., 2, 1] = -v[..., 1], v[..., 0]
    return s


def exp(phi: np.ndarray) -> np.ndarray:
    """Rodrigues' formula; batched over leading axes. Exact for any angle."""
    phi = np.asarray(phi, dtype=float)
    th = np.linalg.norm(phi, axis=-1)[..., None, None]
    k = skew(phi)
    small = th < 1e-8
    ths = np.where(small, 1.0, th)
    a = np.where(small, 1.0 - th**2 / 6, np.sin(ths) / ths)
    b = np.where(small, 0.5 - th**2 / 24, (1 - np.cos(ths)) / ths**2)
    eye = np.broadcast_to(np.eye(3), k.shape)
    return eye + a * k + b * (k @ k)


def log(r: np.ndarray) -> np.ndarray:
    """Rotation vector of a rotation matrix (3, 3) → (3,), for angles below π."""
    c = np.clip((np.trace(r) - 1) / 2, -1.0, 1.0)
    th = np.arccos(c)
    w = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])
    if th < 1e-8:
        return 0.5 * w
    return th / (2 * np.sin(th)) * w


def right_jacobian(phi: np.ndarray) -> np.ndarray:
    """Right Jacobian of SO(3), batched; series form (|phi| ≪ 1 per IMU sample)."""
    k = skew(phi)
    eye = np.broadcast_to(np.eye(3), k.shape)
    return eye - 0.5 * k + (k @ k) / 6.0


def yaw_of(r: np.ndarray) -> np.ndarray:
    """Heading of the body x-axis in ENU (rad, CCW from east), batched."""
    return np.arctan2(r[..., 1, 0], r[..., 0, 0])


def wrap(a):
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi
