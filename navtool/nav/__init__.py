"""Batch navigation: error-state EKF + iterated RTS smoother (default), the thesis's method,
and the component solutions (dead reckoning, IMU-only). ``fuse(rec, cfg)`` is the entry point
(``navtool.nav.pipeline``). Its names are imported on first use: a user of a light module
(``navtool.nav.chi2`` in the report) does not load the compiled kernels."""

__all__ = ["FuseConfig", "FuseResult", "fuse"]


def __getattr__(name: str):
    if name == "FuseConfig":
        from navtool.nav.config import FuseConfig

        return FuseConfig
    if name in ("FuseResult", "fuse"):
        from navtool.nav import pipeline

        return getattr(pipeline, name)
    raise AttributeError(f"module 'navtool.nav' has no attribute {name!r}")
