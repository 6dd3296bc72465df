"""A calibration's noise section as the fusion's noise model (``calibrate noise`` →
``[noise]``): the measured densities and random walks replace the profile's."""

from __future__ import annotations

from dataclasses import replace

import numpy as np


def noise_from_calib(cfg, cal):
    """``cfg`` with the noise section of ``cal`` (a ``Calibration``) in its ``[noise]``:
    the largest axis of each figure (conservative), where it is finite."""
    n = cal.sections.get("noise")
    if not n:
        return cfg
    kw = {}
    for src, dst in (
        ("accel_vrw_mps2_rthz", "accel_nd_mps2_rthz"),
        ("gyro_arw_rps_rthz", "gyro_nd_rps_rthz"),
        ("accel_rrw_mps2_rts", "accel_bias_rw_mps2_rts"),
        ("gyro_rrw_rps_rts", "gyro_bias_rw_rps_rts"),
    ):
        v = np.array([x for x in np.atleast_1d(n.get(src) or []) if x is not None], float)
        v = v[np.isfinite(v)]
        if len(v):
            kw[dst] = float(np.max(v))
    return replace(cfg, noise=replace(cfg.noise, **kw)) if kw else cfg
