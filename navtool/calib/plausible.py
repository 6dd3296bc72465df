"""Plausibility of a fitted sensor matrix: a fit that converged is not yet a right one.

MEMS datasheets bound what a calibration can find: sensitivity within a few percent of
nominal (MPU-6050: ±3 %, BMI160: ±1 %), cross-axis sensitivity ±2 % (misalignment ≤ 1–2°).
Bounds far wider than those (scale 0.8–1.25, cross-axis 0.1 of the axis's own scale) still
refuse the failures seen: a tumble fitted to poses whose moves were cut out of the
recording (entries of ±1100), raw counts without their nominal sensitivity (scale 0.0005).
"""

from __future__ import annotations

import numpy as np

from navtool.errors import CalibrationError

SCALE_RANGE = (0.8, 1.25)
MAX_CROSS = 0.1


def check_matrix(what: str, M, hint: str) -> None:
    """CalibrationError naming the implausible entry of ``M`` (calibrated = M @ raw) and
    what to do (``hint``)."""
    M = np.asarray(M, float)
    if not np.all(np.isfinite(M)):
        raise CalibrationError(f"{what}: the fit did not converge (non-finite matrix); {hint}")
    d = np.abs(np.diag(M))
    bad = [i for i in range(3) if not SCALE_RANGE[0] <= d[i] <= SCALE_RANGE[1]]
    if bad:
        i = bad[0]
        raise CalibrationError(
            f"{what}: implausible scale {M[i, i]:.4g} on {'xyz'[i]} (a calibrated sensor is "
            f"within {SCALE_RANGE[0]}–{SCALE_RANGE[1]} of nominal); {hint}"
        )
    off = np.abs(M - np.diag(np.diag(M))) / d[:, None]
    if off.max() > MAX_CROSS:
        i, j = np.unravel_index(int(np.argmax(off)), off.shape)
        raise CalibrationError(
            f"{what}: implausible cross-axis term {M[i, j]:.4g} ({'xyz'[i]} from {'xyz'[j]}; "
            f"more than {MAX_CROSS:g} of the axis's scale); {hint}"
        )
