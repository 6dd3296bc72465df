"""``navtool report`` as functions: the metrics of a fused MCAP against its reference
(``report``, a :class:`Report`), and every report file with the figures (``report_files``).
``navtool.api`` re-exports them."""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any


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
        from navtool.report.metrics import at_reference_point
        from navtool.report.plots import early_plots, figure_painters, report_plots

        out_dir = Path(out_dir)
        with figure_painters() as painters:
            early_plots(self._log, out_dir, painters)
            log = at_reference_point(self._log, self.metrics)
            self._plots = report_plots(log, self.metrics, out_dir, painters)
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
    from navtool.report.metrics import at_reference_point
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
        at = at_reference_point(log, m)  # (the errors the metrics are of)
        plots = report_plots(at, m, out_dir, painters)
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

        write_report_mcap(fused, write_mcap, at, m, plots, h)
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
