"""navtool: offline ingest, calibration, fusion and reporting for vehicle navigation logs.

Conventions (read once, hold everywhere)
----------------------------------------
Units
    SI inside: m, s, m/s, m/s², rad, rad/s, tesla (as ``sensor_msgs/MagneticField``), m² for
    covariances. Other units (g, deg/s, µT, gauss, km/h, deg) are converted at the edges
    (``navtool.io``) only. Field names carry the unit where it helps: ``speed_mps``,
    ``accel_b_mps2``, ``field_b_T``.
Frames (ROS REP-103 / REP-105)
    ``b`` body/IMU: x forward, y left, z up (FLU). ``v`` vehicle: FLU at the rear-axle centre.
    ``n`` navigation: ENU (east, north, up) local tangent plane about a stated WGS-84 origin
    (``Origin``); it is Earth-fixed, so Earth rate and normal gravity are expressed in it.
    Geodetic coordinates are WGS-84 latitude/longitude in degrees, ellipsoidal height in m.
Rotations
    ``scipy.spatial.transform.Rotation``; quaternions stored as ``xyzw`` (scipy and ROS order).
    ``rot_nb`` maps body vectors into the navigation frame: ``v_n = rot_nb.apply(v_b)``.
Time
    Stored stamps are int64 nanoseconds (``t_ns``), as MCAP/ROS. Stamps may be epoch or
    relative (a log that starts at 47 s is fine). Float seconds exist only inside the math,
    relative to a reference stamp, via ``navtool.model.seconds``.
Names
    ``<quantity>_<frame>_<unit>``: ``pos_n_m``, ``vel_n_mps``, ``quat_nb_xyzw``.

Layout
------
``navtool.model`` owns the data containers; ``navtool.io`` is the only place that touches
files and third-party format libraries; ``navtool.calib``, ``navtool.nav`` and
``navtool.sim`` are plain numerical functions on those containers; ``navtool.report`` turns
results into metrics and plots (``navtool.report.plots`` is the only matplotlib user);
``navtool.cli`` is a thin typer layer; ``navtool.api`` (``navtool.load``, ``navtool.fuse``,
``navtool.report``) is the same work as a library.
"""

from navtool._target import set_baseline_target

set_baseline_target()  # before anything imports numba: see navtool.jit

from navtool._lean_scipy import install  # noqa: E402

install()  # scipy without numpy's unused lazy submodules: see navtool._lean_scipy

from navtool.errors import NavtoolError  # noqa: E402

__version__ = "0.1.0"
__all__ = [
    "NavtoolError",
    "NavtoolWarning",
    "Report",
    "__version__",
    "batch",
    "calibrate",
    "fuse",
    "load",
    "report",
]


def __getattr__(name: str):
    # the library API (``navtool.api``), imported on first use: ``import navtool`` stays light
    if name in ("load", "calibrate", "fuse", "report", "Report", "NavtoolWarning"):
        from navtool import api

        return getattr(api, name)
    if name == "batch":  # the package, callable: navtool.batch(spec, out_dir, ...)
        import navtool.batch

        return navtool.batch
    raise AttributeError(f"module 'navtool' has no attribute {name!r}")
