"""Batch navigation: error-state EKF + iterated RTS smoother (default), the thesis's method,
and the component solutions (dead reckoning, IMU-only). ``fuse(rec, cfg)`` is the entry point
(``navtool.nav.pipeline``)."""

from navtool.nav.config import FuseConfig
from navtool.nav.pipeline import FuseResult, fuse

__all__ = ["FuseConfig", "FuseResult", "fuse"]
