"""navtool as a library: the functions under the CLI, for notebooks and pipelines.

    import navtool
    rec = navtool.load(["sample_logs/drive.mcap"])          # any supported input(s)
    res = navtool.fuse(rec)                                 # filter + smoother + self-checks
    res.write("out.mcap")                                   # the fused MCAP, as `navtool fuse`
    rep = navtool.report("out.mcap")                        # metrics, as `navtool report`
    rep.metrics["smoothed"]["horizontal"]["rms_m"]
    rep.write("report/")                                    # JSON, Markdown, JUnit, HTML, plots

Warnings go through Python's ``warnings`` module (category ``NavtoolWarning``) as well as
into ``res.warnings``; errors are ``navtool.NavtoolError`` subclasses with one-line messages.
The numbers are the CLI's: both call these functions' building blocks.
"""

from __future__ import annotations

import json
import warnings as _warnings
from collections.abc import Sequence
from pathlib import Path

from navtool.report.run import Report, report, report_files  # re-exported

# a calibrated mounting yaw this uncertain is said to be (deg; 1° costs 1.7 % of an outage)
MOUNTING_YAW_SIGMA_WARN_DEG = 5.0

__all__ = [
    "CALIBRATIONS",
    "NavtoolWarning",
    "Report",
    "calibrate",
    "calibrate_files",
    "calibration_summary",
    "fuse",
    "fuse_files",
    "fuse_metadata",
    "fuse_summary",
    "load",
    "report",
    "report_files",
]


class NavtoolWarning(UserWarning):
    """A result that may be wrong, or an input navtool had to interpret (see the text)."""


def _warn(msgs: Sequence[str]) -> None:
    for m in msgs:
        _warnings.warn(m, NavtoolWarning, stacklevel=3)


def read_inputs(
    inputs: Sequence[str | Path],
    mapping: str | Path | None = None,
    topics: Sequence[str] | None = None,
    msg_dirs: Sequence[str] | None = None,
    time: str | None = None,
    drop_invalid: bool = False,
    require: tuple[str, ...] = (),
    skip: tuple[str, ...] = (),
    dbc: Sequence[str | Path] | None = None,
    on_warning=None,
    window: tuple[float, float] | None = None,
    rate_hz: float | None = None,
    units: dict[str, str] | None = None,
):
    """The recording of a command's inputs (a ``.dbc`` among them is the CAN database, not
    a log); the readers' notes go to ``on_warning`` (default: ``NavtoolWarning``).
    ``rate_hz``: the rate of a CSV without a time column (a sample counter, or none).
    ``units`` (``--unit``): ``[units]`` entries over the mapping's (accel = "counts:2048"):
    the unit of the streams, and of CSV columns, whose own data do not say.
    ``window``: (start, end) s from the first IMU sample (or of the log's own clock, UNIX or
    GPS s, when start > 1e8): only the samples in it."""
    from navtool.io import Mapping, read_recording

    paths = [Path(p) for p in inputs]
    dbcs = tuple(str(p) for p in (dbc or ())) + tuple(
        str(p) for p in paths if p.suffix.lower() == ".dbc"
    )
    paths = [p for p in paths if p.suffix.lower() != ".dbc"]
    m = Mapping.load(mapping).with_topics(list(topics) if topics else None)
    m.skip = tuple(dict.fromkeys(m.skip + tuple(skip)))
    if rate_hz is not None:
        if not rate_hz > 0:
            from navtool.errors import ConfigError

            raise ConfigError(f"--rate-hz {rate_hz}: a rate in Hz above 0")
        m.rate_hz = float(rate_hz)
    if units:
        m.units = {**m.units, **units}
    if time:
        m.time = time
    if time or units:
        m._check()
    rec = read_recording(paths, m, tuple(msg_dirs or ()), drop_invalid, require, dbcs)
    if window is not None:
        rec = time_window(rec, window)
    say = on_warning or (lambda w: _warn([w]))
    for note in rec.provenance.get("notes", []):
        say(note)
    return rec


def time_window(rec, window: tuple[float, float]):
    """``rec`` cut to ``window`` (see ``read_inputs``); a DataError when nothing is in it."""
    from navtool.errors import DataError
    from navtool.model import replace
    from navtool.nav.pipeline import ABSOLUTE_OUTAGE_S

    a, b = (float(x) for x in window)
    t0 = int(rec.imu.t_ns[0]) if rec.imu is not None and len(rec.imu) else rec.t0_ns
    span = (rec.t1_ns - t0) * 1e-9
    absolute = a > ABSOLUTE_OUTAGE_S
    lo = int(a * 1e9) if absolute else t0 + int(a * 1e9)
    hi = int(b * 1e9) if absolute else t0 + int(b * 1e9)
    out = rec.window(lo, hi)
    if b <= a or not any(len(v) for v in out.streams().values()):
        raise DataError(
            f"--time-window {a:g}:{b:g}: no samples in it (START:END in s from the first IMU "
            f"sample, END > START; the log spans 0–{span:.1f} s)"
        )
    # the clean-up report's gaps (s from the recording's first sample) on the window's clock
    old0, new0 = rec.t0_ns, out.t0_ns
    cleanup = []
    for c in rec.provenance.get("cleanup", []):
        gaps = [
            [round((old0 - new0) * 1e-9 + g, 3), d]
            for g, d in c.get("gaps", [])
            if lo <= old0 + g * 1e9 < hi
        ]
        cleanup.append({**c, "gaps": gaps})
    prov = {**rec.provenance, "cleanup": cleanup, "time_window_s": [a, b]}
    return replace(out, provenance=prov)


def load(
    paths: str | Path | Sequence[str | Path],
    mapping: str | Path | None = None,
    topics: Sequence[str] | None = None,
    msg_dirs: Sequence[str] = (),
    time: str | None = None,
    drop_invalid: bool = False,
    dbc: Sequence[str | Path] = (),
):
    """One recording (``navtool.model.Recording``) from one or more logs of any supported
    format, merged, cleaned and in SI/FLU/ENU. ``mapping``: a TOML file or a built-in name;
    ``topics``: ``["imu=/imu/data", "wheel=none"]`` overrides; ``time``: "header" or "log";
    ``dbc``: CAN databases. The readers' notes are issued as ``NavtoolWarning``."""
    if isinstance(paths, (str, Path)):
        paths = [paths]
    return read_inputs(paths, mapping, topics, msg_dirs, time, drop_invalid, ("imu",), (), dbc)


CALIBRATIONS = ("accel", "gyro", "mag", "noise", "odometer", "mounting")


def calibrate(
    kind: str,
    rec,
    *,
    gravity_mps2: float | None = None,
    latitude_deg: float | None = None,
    altitude_m: float = 0.0,
    turn_angle_deg: float | None = None,
    accel: dict | None = None,
    config=None,
):
    """One calibration of a recording (``navtool.calib.Calibration`` with one section, as
    ``navtool calibrate KIND`` writes it). ``kind``: accel (static poses, gravity
    ``gravity_mps2``, or normal gravity at ``latitude_deg``/``altitude_m``), gyro (bias; scale
    from turns of ``turn_angle_deg``, negative = clockwise, with the ``accel`` section used),
    mag, noise, odometer, mounting (``config``: the vehicle's FuseConfig or TOML). Warnings are
    issued as ``NavtoolWarning``; an unusable session raises ``CalibrationError``."""
    cal, warns = _calibration(kind, rec, gravity_mps2, latitude_deg, altitude_m,
                              turn_angle_deg, accel, config)  # fmt: skip
    _warn(warns)
    return cal


# the unit mistakes that make a calibration's numbers meaningless (a tumble's gyro in deg/s
# fitted an identity matrix with a bias of 23 "rad/s"; a magnetometer in µT had its sphere
# refused as "too little coverage"): refused with the mapping fix, as the fusion does. Only
# the sure ones: a field far from the Earth's (a car's hard iron) is what a fit removes
_CALIBRATION_UNITS = {
    "accel": ("accelerometer",),
    "gyro": ("gyro",),
    "noise": ("accelerometer", "gyro"),
    "mag": ("magnetic field", "the magnetometer"),
    "mounting": ("accelerometer",),
}
_SURE = ("data look like", "no gravity in it", "reads 0 in every sample")


def _not_an_aircraft(rec) -> None:
    """A vehicle mounting is a ground vehicle's (gravity at rest, the forward acceleration
    along the speed): an aircraft's IMU is in its airframe's axes and its specific force
    follows its thrust, not its speed (a simulated flight was "does not follow the wheel
    speed's … slip or a noisy wheel speed")."""
    from navtool.errors import DataError
    from navtool.nav.kind import aerial_evidence

    said = (rec.metadata or {}).get("navtool.vehicle") or {}
    why = (
        f"{said.get('source', 'the log')} says it is a {said['kind']}"
        if said.get("kind") == "drone"
        else aerial_evidence(rec)
    )
    if why:
        raise DataError(
            f"mounting: the log is an aircraft's ({why}): its IMU is in the airframe's axes and "
            "its specific force follows its thrust, not its speed — there is no vehicle "
            "mounting to calibrate; set [vehicle] imu_mounting_rpy_deg only if the IMU sits "
            'rotated in the airframe (or, for a ground vehicle, [vehicle] kind = "car")'
        )


def _check_calibration_units(kind: str, rec) -> None:
    from navtool.errors import DataError
    from navtool.info import sanity_warnings

    subjects = _CALIBRATION_UNITS.get(kind, ())
    for w in sanity_warnings(rec) if subjects else ():
        body = w.split(": ", 1)[-1]
        if body.startswith(subjects) and any(m in body for m in _SURE):
            raise DataError(f"{w}; calibration stopped")


def _calibration(
    kind,
    rec,
    gravity_mps2=None,
    latitude_deg=None,
    altitude_m=0.0,
    turn_angle_deg=None,
    accel=None,
    config=None,
):
    from navtool.calib import Calibration, vehicle
    from navtool.calib import run as cr
    from navtool.errors import ConfigError
    from navtool.geodesy import G0_STANDARD, normal_gravity
    from navtool.nav import FuseConfig
    from navtool.nav.standstill import without_false_wheels

    warns: list[str] = []
    _check_calibration_units(kind, rec)
    said: list[str] = []  # (each calibration returns its own warnings)
    rec = without_false_wheels(rec, said)
    if kind == "accel":
        g = gravity_mps2
        if g is None and latitude_deg is not None:
            g = float(normal_gravity(latitude_deg, altitude_m))
        name, sec, warns = cr.calibrate_accel(rec, g or G0_STANDARD)
    elif kind == "gyro":
        try:
            name, sec, warns = cr.calibrate_gyro(rec, turn_angle_deg, accel)
        except cr.NoRest:
            if turn_angle_deg:
                raise
            # a log that never stops (a drive cut while moving): the bias from the fusion
            cfg = config if isinstance(config, FuseConfig) else FuseConfig.load(config)
            name, sec = "gyro", vehicle.gyro_bias_from_drive(rec, cfg)
            warns.append(
                "gyro: the log never stands still: the bias is the fusion's estimate over the "
                "drive (σ in the JSON); a few seconds at rest measure it directly"
            )
    elif kind == "mag":
        name, sec, warns = cr.calibrate_mag(rec)
    elif kind == "noise":
        name, sec, warns = cr.calibrate_noise(rec)
    elif kind == "odometer":
        cfg = config if isinstance(config, FuseConfig) else FuseConfig.load(config)
        name, sec = "odometer", vehicle.odometer(rec, cfg)
    elif kind == "mounting":
        cfg = config if isinstance(config, FuseConfig) else FuseConfig.load(config)
        if cfg.vehicle.kind == "auto":  # (a configured kind is the user's word)
            _not_an_aircraft(rec)
        name, sec = "mounting", vehicle.mounting_from_drive(rec, cfg)
        sd = sec.get("yaw_sigma_deg", float("nan"))
        if sd > MOUNTING_YAW_SIGMA_WARN_DEG:  # (NaN, too few stretches to tell: no claim)
            warns.append(
                f"mounting: the yaw {sec['rpy_deg'][2]:.1f}° is uncertain: its straight "
                f"stretches disagree by ±{sd:.1f}° (jackknife over them); calibrate on a log "
                "with more straight speeding up and braking on level roads, or measure it"
            )
        if not sec["yaw_observed"]:
            warns.append(
                "mounting: the log never moves: roll/pitch from gravity; the yaw "
                f"({sec['rpy_deg'][2]:.1f}°: the IMU's x taken as forward) is not observed — "
                "calibrate on a drive with straight speeding up and braking, or measure it"
            )
        elif sec["static_samples"] < 100:
            warns.append(
                "mounting: no standstill in the log: roll/pitch from gravity while driving "
                "steadily straight (they carry the roads' mean grade and camber); for the "
                "best roll/pitch calibrate on a log with a stop on level ground"
            )
    else:
        raise ConfigError(f"calibration '{kind}': use one of {', '.join(CALIBRATIONS)}")
    warns = said + list(warns)
    source = {
        "inputs": [str(s) for s in rec.provenance.get("sources", [])],
        f"{name}_topics": rec.provenance.get("topics", {}),
        "imu_topic": rec.imu.topic if rec.imu is not None else "",
        "imu_frame": rec.imu.frame_id if rec.imu is not None else "",
    }
    return Calibration({name: sec}, source), list(warns)


def calibrate_files(
    kind: str,
    inputs: Sequence[str | Path],
    output: str | Path,
    *,
    accel_from: str | Path | None = None,
    read: dict | None = None,
    warn=None,
    **opts,
):
    """``navtool calibrate KIND``: read the session, calibrate (:func:`calibrate`'s keywords),
    merge the section into the calibration JSON ``output`` (written atomically); (the new
    section's Calibration, the recording). A gyro calibration uses the accel section of
    ``accel_from``, else of ``output`` when it exists. ``read``: :func:`read_inputs`'s
    keywords (mapping, topics, msg_dirs, time, drop_invalid, dbc); ``opts``: :func:`calibrate`'s
    (gravity_mps2, latitude_deg, altitude_m, turn_angle_deg, accel, config)."""
    from navtool.calib import Calibration

    say = warn or (lambda m: _warn([m]))
    output = Path(output)
    if kind == "gyro" and opts.get("accel") is None:
        src = accel_from or (output if output.exists() else None)
        if src is not None:
            opts["accel"] = Calibration.load(src).sections.get("accel")
    require = () if kind == "mag" else ("imu",)
    rec = read_inputs(inputs, require=require, on_warning=say, **(read or {}))
    new, warns = _calibration(kind, rec, **opts)  # an unknown keyword is a TypeError
    for w in warns:
        say(w)
    new.source["inputs"] = [str(i) for i in inputs]
    cal = Calibration.load(output).merged(new) if output.exists() else new
    cal.save(output)
    return new, rec


def calibration_summary(sec: dict) -> list[str]:
    """What ``navtool calibrate`` prints of a section: its figures, poses and rests."""
    out = []
    skip = ("allan", "windows", "residual_per", "residual_before", "turns", "poses", "stretches")
    for k, v in sec.items():
        if any(s in k for s in skip):
            continue
        out.append(f"  {k:<28} {json.dumps(v, default=float)[:110]}")
    for p in sec.get("poses", []):
        out.append(
            f"  pose {p['up']:>2} up  at {p['start_s']:7.2f} s for {p['length_s']:5.2f} s, "
            f"accel noise {p['accel_std_mps2']:.4f} m/s²"
        )
    for p in sec.get("stretches", []):
        w = p["window_s"]
        out.append(f"  rest {w[0]:8.1f}–{w[1]:8.1f} s ({p['length_s']:6.1f} s): {p['use']}")
    return out


def fuse(rec, config=None, calib=None, method: str = "ekf", smooth: bool = True):
    """Fuse a recording: ``navtool.nav.FuseResult`` with ``.solutions`` (trajectories),
    ``.states``, ``.checks`` (every solution's self-check verdict), ``.warnings`` and
    ``.write(path)``. ``config``: a ``FuseConfig`` or a TOML path; ``calib``: a
    ``Calibration`` or a JSON path."""
    from navtool.calib import Calibration
    from navtool.nav import FuseConfig
    from navtool.nav import fuse as run_fuse

    cfg = config if isinstance(config, FuseConfig) else FuseConfig.load(config)
    cal = Calibration.load(calib) if isinstance(calib, (str, Path)) else calib
    cfg = _with_calib(cfg, cal, rec, lambda w: _warn([w]))
    res = run_fuse(rec, cfg, cal, method=method, smooth=smooth)
    res.bind(rec, fuse_metadata(cfg, cal, smooth, rec), cal)
    _warn(res.warnings)
    return res


def _with_calib(cfg, cal, rec, say):
    """``cfg`` with a calibration's noise model, after warning when the calibration was made
    for another IMU (topic, frame)."""
    from navtool.nav.noise_cal import noise_from_calib

    if cal is None:
        return cfg
    for w in cal.check_source(rec.imu.topic, rec.imu.frame_id):
        say(w)
    return noise_from_calib(cfg, cal)


def fuse_files(
    inputs: Sequence[str | Path],
    output: str | Path,
    config=None,
    calib=None,
    method: str = "ekf",
    smooth: bool = True,
    copy_inputs: bool = True,
    mapping: str | None = None,
    topics: Sequence[str] | None = None,
    msg_dirs: Sequence[str] = (),
    time: str | None = None,
    drop_invalid: bool = False,
    dbc: Sequence[str | Path] = (),
    warn=None,
    window: tuple[float, float] | None = None,
    rate_hz: float | None = None,
    units: dict[str, str] | None = None,
):
    """``navtool fuse``: read the logs, fuse, write the fused MCAP; (result, recording).
    The work of a whole file at speed: a single MCAP/rosbag2/db3/ROS 1 input is copied topic
    by topic into the output while the log is fused (its references not decoded), numba's
    set-up runs on a thread while the log is read. ``warn``: a callback for each warning as
    it comes (default: ``NavtoolWarning``)."""
    import threading

    from navtool.calib import Calibration
    from navtool.errors import ConfigError
    from navtool.io.readers.containers import copies_whole, keep_for_copy
    from navtool.io.writers.fused_out import FusedOutput
    from navtool.nav import FuseConfig
    from navtool.nav import fuse as run_fuse
    from navtool.nav.kernels import warm_up
    from navtool.progress import task

    say = warn or (lambda m: _warn([m]))
    if method not in ("ekf", "thesis"):
        raise ConfigError(f"--method {method}: use ekf or thesis")
    cfg = config if isinstance(config, FuseConfig) else FuseConfig.load(config)
    cal = Calibration.load(calib) if isinstance(calib, (str, Path)) else calib
    inputs = [Path(p) for p in inputs]
    output = Path(output)
    # (a time window: the recording's windowed streams are copied, not the whole input)
    raw_copy = len(inputs) == 1 and window is None and copies_whole(inputs[0])
    if raw_copy and copy_inputs:
        keep_for_copy(inputs[0])  # a db3 bag read once, for the fusion and the copy
    # references are only copied into the output, never fused: not decoded when the copy is raw
    skip = ("reference",) if raw_copy or not copy_inputs else ()
    threading.Thread(target=warm_up, name="numba-warm-up", daemon=True).start()
    rec = read_inputs(
        inputs, mapping, topics, msg_dirs, time, drop_invalid, ("imu",), skip, dbc, say, window,
        rate_hz, units,
    )  # fmt: skip
    cfg = _with_calib(cfg, cal, rec, say)
    # the output opened first: the input is copied into it while the log is fused
    with FusedOutput(output, rec, copy_inputs) as out:
        with task("fusing (filter + smoother)"):
            res = run_fuse(rec, cfg, cal, method=method, smooth=smooth)
        for w in res.warnings:
            say(w)
        meta = fuse_metadata(cfg, cal, smooth, rec, [str(i) for i in inputs])
        with task(f"writing {output.name}"):
            out.write(res, meta, cal.to_json() if cal else None)
    res.bind(rec, meta, cal)
    return res, rec


def fuse_summary(res, rec, smooth: bool) -> list[str]:
    """What ``navtool fuse`` prints of a result: length, counts, outages, odometer."""
    import numpy as np

    f = res.solutions["fused"]
    dist = float(np.sum(np.linalg.norm(np.diff(f.pos_n_m[:, :2], axis=0), axis=1)))
    out = [
        f"fused {f.duration_s:.1f} s, {dist / 1000:.2f} km, {len(f)} epochs "
        f"({'smoothed' if smooth else 'causal filter'}); initial heading from "
        f"{res.init['heading_source']}"
    ]
    out += [
        f"  {k:<9} " + ", ".join(f"{a} {b}" for a, b in c.items())
        for k, c in res.counts.items()
        if k != "height" or any(c.values())  # (an aircraft's altimeter: said when it has one)
    ]
    out += [
        f"  GNSS outage {w['start_s']:.1f}–{w['end_s']:.1f} s ({w['reason']})" for w in res.outages
    ]
    st = res.states
    if res.counts.get("wheel", {}).get("used", 0):  # without wheels they are only the prior
        line = f"  odometer scale {st['odo_scale'][-1]:.4f} ± {st['sigma_odo_scale'][-1]:.4f}"
        if not res.counts.get("gnss", {}).get("used", 0):
            line += " (no GNSS: from the accelerometer in turns and speed changes)"
        if res.counts.get("yaw_rate", {}).get("used", 0) and rec.wheel.steering_rad is not None:
            line += (
                f", steering offset {np.degrees(st['steering_offset_rad'][-1]):.3f} ± "
                f"{np.degrees(st['sigma_steering_offset_rad'][-1]):.3f} deg"
            )
        out.append(line)
    return out


def fuse_figures(res) -> dict:
    """The figures ``navtool fuse --fail-if`` tests (``fuse.odo_scale`` …)."""
    import numpy as np

    st = res.states
    return {
        "odo_scale": float(st["odo_scale"][-1]),
        "steering_offset_deg": float(np.degrees(st["steering_offset_rad"][-1])),
        "outages": len(res.outages),
        "used": {k: v.get("used", 0) for k, v in res.counts.items()},
        "rejected": {k: v.get("rejected", 0) for k, v in res.counts.items()},
    }


def fuse_metadata(cfg, cal, smooth: bool, rec, inputs: Sequence[str] | None = None) -> dict:
    """What a fused MCAP records of its run (``navtool.fuse`` metadata beyond the result)."""
    from navtool.report.metrics import sensor_health

    return {
        "config": cfg.as_dict(),
        "calibration": cal.path if cal else "",
        "smoothed": str(smooth),
        "inputs": list(inputs) if inputs is not None else list(rec.provenance.get("sources", [])),
        # the input streams' health, for `report` (which then need not decode them again)
        "sensors": sensor_health(rec),
    }
