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
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

__all__ = [
    "NavtoolWarning",
    "Report",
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
):
    """The recording of a command's inputs (a ``.dbc`` among them is the CAN database, not
    a log); the readers' notes go to ``on_warning`` (default: ``NavtoolWarning``)."""
    from navtool.io import Mapping, read_recording

    paths = [Path(p) for p in inputs]
    dbcs = tuple(str(p) for p in (dbc or ())) + tuple(
        str(p) for p in paths if p.suffix.lower() == ".dbc"
    )
    paths = [p for p in paths if p.suffix.lower() != ".dbc"]
    m = Mapping.load(mapping).with_topics(list(topics) if topics else None)
    m.skip = tuple(dict.fromkeys(m.skip + tuple(skip)))
    if time:
        m.time = time
        m._check()
    rec = read_recording(paths, m, tuple(msg_dirs or ()), drop_invalid, require, dbcs)
    say = on_warning or (lambda w: _warn([w]))
    for note in rec.provenance.get("notes", []):
        say(note)
    return rec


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
    raw_copy = len(inputs) == 1 and copies_whole(inputs[0])
    if raw_copy and copy_inputs:
        keep_for_copy(inputs[0])  # a db3 bag read once, for the fusion and the copy
    # references are only copied into the output, never fused: not decoded when the copy is raw
    skip = ("reference",) if raw_copy or not copy_inputs else ()
    threading.Thread(target=warm_up, name="numba-warm-up", daemon=True).start()
    rec = read_inputs(
        inputs, mapping, topics, msg_dirs, time, drop_invalid, ("imu",), skip, dbc, say
    )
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
        f"  {k:<9} " + ", ".join(f"{a} {b}" for a, b in c.items()) for k, c in res.counts.items()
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


@dataclass
class Report:
    """Metrics of a fused log (``metrics``: the JSON `navtool report` writes), the self-check
    verdicts per solution (``verdicts``), and the threshold checks; ``write(dir)`` writes
    what `navtool report` writes."""

    path: Path
    metrics: dict
    checks: list = field(default_factory=list)
    _log: Any = None

    @property
    def verdicts(self) -> dict[str, str]:
        return {k: v.get("verdict", "n/a") for k, v in self.metrics.get("self_checks", {}).items()}

    def figures(self, out_dir: str | Path) -> dict[str, Path]:
        """The report's figures (trajectory map, errors, states, innovations …) as PNGs in
        ``out_dir``: {name: path}."""
        from navtool.report.plots import early_plots, figure_painters, report_plots

        out_dir = Path(out_dir)
        with figure_painters() as painters:
            early_plots(self._log, out_dir, painters)
            self._plots = report_plots(self._log, self.metrics, out_dir, painters)
        return dict(self._plots)

    def write(self, out_dir: str | Path) -> list[Path]:
        """metrics.json, summary.md, junit.xml, report.html and the plots in ``out_dir``."""
        from navtool.report import writers

        out_dir = Path(out_dir)
        plots = self.figures(out_dir)
        m, checks = self.metrics, self.checks
        return [
            writers.atomic_write(out_dir / "metrics.json", writers.metrics_json(m)),
            writers.atomic_write(out_dir / "summary.md", writers.markdown(m, checks)),
            writers.atomic_write(out_dir / "junit.xml", writers.junit(checks, m)),
            writers.atomic_write(out_dir / "report.html", writers.html_report(m, checks, plots)),
        ]

    def _repr_html_(self) -> str:
        """A notebook shows the HTML report, its figures inline (drawn once, into a
        temporary folder)."""
        import tempfile

        from navtool.report import writers

        if getattr(self, "_plots", None) is None:
            self._tmp = tempfile.TemporaryDirectory(prefix="navtool-report-")
            self.figures(self._tmp.name)
        return writers.html_report(self.metrics, self.checks, self._plots)

    def _repr_markdown_(self) -> str:  # where HTML is not shown: the summary
        from navtool.report import writers

        return writers.markdown(self.metrics, self.checks)


def report(
    fused: str | Path,
    reference: str | None = None,
    reference_origin: tuple[float, float, float] | None = None,
    alignment: str = "none",
    reference_file: str | Path | None = None,
    reference_point: tuple[float, float, float] | None = None,
    fail_if: Sequence[str] = (),
) -> Report:
    """The metrics of a fused MCAP (the output of ``fuse(...).write`` or `navtool fuse`)."""
    from navtool.errors import ConfigError
    from navtool.io.readers.results import read_fused
    from navtool.report.thresholds import evaluate

    if alignment not in ("none", "se3"):
        raise ConfigError(f"alignment {alignment}: use none or se3")
    log = read_fused(fused, reference, reference_origin, alignment, reference_file)
    m = _metrics(log, fused, alignment, reference_point)
    return Report(Path(fused), m, evaluate(list(fail_if), m), log)


def report_files(
    fused: str | Path,
    out_dir: str | Path,
    baseline: str | Path | None = None,
    max_regression: float = 10.0,
    paths: dict | None = None,
    write_mcap: str | Path | None = None,
    **select,
) -> dict:
    """``navtool report``: metrics, plots and every report file of a fused MCAP; {"metrics",
    "checks" (thresholds and the baseline's regressions), "markdown", "written"}. The figure
    painters are forked first, so matplotlib loads while the log is read, and the early
    figures are drawn while the metrics are computed. ``paths``: json/markdown/junit/html
    file names other than the defaults in ``out_dir``; ``select``: ``report``'s reference,
    reference_origin, alignment, reference_file, reference_point and fail_if."""
    from navtool.errors import ConfigError
    from navtool.io.readers.results import read_fused
    from navtool.report import writers
    from navtool.report.plots import early_plots, figure_painters, report_plots
    from navtool.report.thresholds import baseline_checks, evaluate, parse

    alignment, fail_if = select.get("alignment", "none"), list(select.get("fail_if") or ())
    if alignment not in ("none", "se3"):
        raise ConfigError(f"--alignment {alignment}: use none or se3")
    for e in fail_if:
        parse(e)  # a malformed expression fails before any work
    if select.get("reference") and select.get("reference_file"):
        raise ConfigError("--reference and --reference-file: give one of them")
    out_dir, paths = Path(out_dir), {k: v for k, v in (paths or {}).items() if v}
    with figure_painters() as painters:
        log = read_fused(
            fused,
            select.get("reference"),
            select.get("reference_origin"),
            alignment,
            select.get("reference_file"),
        )
        early_plots(log, out_dir, painters)  # drawn while the metrics are computed
        m = _metrics(log, fused, alignment, select.get("reference_point"))
        checks = evaluate(fail_if, m) + baseline_checks(m, baseline, max_regression)
        plots = report_plots(log, m, out_dir, painters)
    md = writers.markdown(m, checks)
    written = [
        writers.atomic_write(paths.get("json", out_dir / "metrics.json"), writers.metrics_json(m)),
        writers.atomic_write(paths.get("markdown", out_dir / "summary.md"), md),
        writers.atomic_write(paths.get("junit", out_dir / "junit.xml"), writers.junit(checks, m)),
    ]
    h = writers.atomic_write(
        paths.get("html", out_dir / "report.html"), writers.html_report(m, checks, plots)
    )
    written.append(h)
    if write_mcap:
        from navtool.io.writers.report_out import write_report_mcap

        write_report_mcap(fused, write_mcap, log, m, plots, h)
    return {"metrics": m, "checks": checks, "markdown": md, "written": written}


def _metrics(log, fused, alignment: str, reference_point) -> dict:
    """The metrics JSON of a read fused log: every solution's against the reference, the
    input streams' health (stored by `fuse`, else decoded again), the calibration's."""
    from navtool.io import Mapping, read_recording
    from navtool.report.metrics import all_metrics, calibration_figures, sensor_health

    m = all_metrics(log, alignment, reference_point)
    stored = log.meta.get("navtool.fuse", {}).get("sensors")
    if stored:  # measured by `fuse` on the streams it read
        m["sensors"] = json.loads(stored)
    else:  # a file of an older navtool: the copied input decoded again
        sensors = Mapping()
        sensors.skip = ("reference",)  # the sensors' health only: references not decoded
        m["sensors"] = sensor_health(read_recording(fused, sensors))
    cal = calibration_figures(log.meta)
    if cal:
        m["calibration"] = cal
    return m
