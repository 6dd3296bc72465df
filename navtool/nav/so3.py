"""Small SO(3) helpers on plain arrays for the Python side (the filter's compiled loops have
their own in ``navtool.nav.kernels``). Rotation matrices map body → navigation (``R_nb``)."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from navtool.nav.kernels import exp3 as _exp3_kernel


def horizontal_axes(up: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit axes (e1, e2) perpendicular to the unit vector ``up`` and to each other,
    right-handed about it (e1 × e2 = up): a horizontal plane's axes in a sensor's frame."""
    e1 = np.cross(up, [1.0, 0.0, 0.0] if abs(up[0]) < 0.9 else [0.0, 1.0, 0.0])
    e1 = e1 / np.linalg.norm(e1)
    return e1, np.cross(up, e1)


def level_rotation(f: np.ndarray) -> Rotation:
    """The roll-then-pitch rotation that takes body axes to a level frame (yaw 0), from the
    mean specific force ``f`` at rest (m/s², body frame): gravity compensation, thesis §10.1."""
    roll = np.arctan2(f[1], f[2])
    pitch = np.arctan2(-f[0], np.hypot(f[1], f[2]))
    return Rotation.from_euler("xy", [roll, pitch])


def exp3(phi) -> np.ndarray:
    """Rodrigues' formula for one rotation vector (3,) → (3, 3)."""
    return _exp3_kernel(np.asarray(phi, dtype=float))


def exp(phi: np.ndarray) -> np.ndarray:
    """Rodrigues' formula, batched over leading axes: (…, 3) → (…, 3, 3)."""
    phi = np.asarray(phi, dtype=float)
    th = np.linalg.norm(phi, axis=-1)[..., None, None]
    k = np.zeros(phi.shape[:-1] + (3, 3))
    k[..., 0, 1], k[..., 0, 2] = -phi[..., 2], phi[..., 1]
    k[..., 1, 0], k[..., 1, 2] = phi[..., 2], -phi[..., 0]
    k[..., 2, 0], k[..., 2, 1] = -phi[..., 1], phi[..., 0]
    small = th < 1e-8
    ths = np.where(small, 1.0, th)
    a = np.where(small, 1.0 - th**2 / 6, np.sin(ths) / ths)
    b = np.where(small, 0.5 - th**2 / 24, (1 - np.cos(ths)) / ths**2)
    return np.eye(3) + a * k + b * (k @ k)


def wrap(a):
    """Angle(s) wrapped to [−π, π)."""
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi
