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

__all__ = ["NavtoolWarning", "Report", "fuse", "load", "report", "fuse_metadata"]


class NavtoolWarning(UserWarning):
    """A result that may be wrong, or an input navtool had to interpret (see the text)."""


def _warn(msgs: Sequence[str]) -> None:
    for m in msgs:
        _warnings.warn(m, NavtoolWarning, stacklevel=3)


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
    from navtool.io import Mapping, read_recording

    if isinstance(paths, (str, Path)):
        paths = [paths]
    paths = [Path(p) for p in paths]
    dbcs = tuple(str(p) for p in dbc) + tuple(str(p) for p in paths if p.suffix.lower() == ".dbc")
    paths = [p for p in paths if p.suffix.lower() != ".dbc"]
    m = Mapping.load(mapping).with_topics(list(topics) if topics else None)
    if time:
        m.time = time
        m._check()
    rec = read_recording(paths, m, tuple(msg_dirs), drop_invalid, ("imu",), dbcs)
    _warn(rec.provenance.get("notes", []))
    return rec


def fuse(rec, config=None, calib=None, method: str = "ekf", smooth: bool = True):
    """Fuse a recording: ``navtool.nav.FuseResult`` with ``.solutions`` (trajectories),
    ``.states``, ``.checks`` (every solution's self-check verdict), ``.warnings`` and
    ``.write(path)``. ``config``: a ``FuseConfig`` or a TOML path; ``calib``: a
    ``Calibration`` or a JSON path."""
    from navtool.calib import Calibration
    from navtool.nav import FuseConfig
    from navtool.nav import fuse as run_fuse
    from navtool.nav.noise_cal import noise_from_calib

    cfg = config if isinstance(config, FuseConfig) else FuseConfig.load(config)
    cal = Calibration.load(calib) if isinstance(calib, (str, Path)) else calib
    if cal is not None:
        _warn(cal.check_source(rec.imu.topic, rec.imu.frame_id))
        cfg = noise_from_calib(cfg, cal)
    res = run_fuse(rec, cfg, cal, method=method, smooth=smooth)
    res.bind(rec, fuse_metadata(cfg, cal, smooth, rec), cal)
    _warn(res.warnings)
    return res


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

    def write(self, out_dir: str | Path) -> list[Path]:
        """metrics.json, summary.md, junit.xml, report.html and the plots in ``out_dir``."""
        from navtool.report import writers
        from navtool.report.plots import early_plots, figure_painters, report_plots

        out_dir = Path(out_dir)
        with figure_painters() as painters:
            early_plots(self._log, out_dir, painters)
            plots = report_plots(self._log, self.metrics, out_dir, painters)
        m, checks = self.metrics, self.checks
        return [
            writers.atomic_write(out_dir / "metrics.json", writers.metrics_json(m)),
            writers.atomic_write(out_dir / "summary.md", writers.markdown(m, checks)),
            writers.atomic_write(out_dir / "junit.xml", writers.junit(checks, m)),
            writers.atomic_write(out_dir / "report.html", writers.html_report(m, checks, plots)),
        ]

    def _repr_markdown_(self) -> str:  # a notebook shows the summary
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
    from navtool.io import Mapping, read_recording
    from navtool.io.readers.results import read_fused
    from navtool.report.metrics import all_metrics, calibration_figures, sensor_health
    from navtool.report.thresholds import evaluate

    if alignment not in ("none", "se3"):
        raise ConfigError(f"alignment {alignment}: use none or se3")
    log = read_fused(fused, reference, reference_origin, alignment, reference_file)
    m = all_metrics(log, alignment, reference_point)
    stored = log.meta.get("navtool.fuse", {}).get("sensors")
    if stored:  # measured by `fuse` on the streams it read
        m["sensors"] = json.loads(stored)
    else:  # a file of an older navtool: the copied input decoded again
        sensors = Mapping()
        sensors.skip = ("reference",)
        m["sensors"] = sensor_health(read_recording(fused, sensors))
    cal = calibration_figures(log.meta)
    if cal:
        m["calibration"] = cal
    return Report(Path(fused), m, evaluate(list(fail_if), m), log)
