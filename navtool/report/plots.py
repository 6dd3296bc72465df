"""All figures (the only module importing matplotlib, with the Agg backend: no display)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from navtool.report.painters import Painters
from navtool.report.plots_errors import COLORS, fixed_layout, shade, thin


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    # an hour at 10 Hz is 36 000 points per line: merge the vertices closer than a pixel
    # (peaks kept) instead of drawing each
    matplotlib.rcParams["path.simplify"] = True
    matplotlib.rcParams["path.simplify_threshold"] = 1.0
    matplotlib.rcParams["agg.path.chunksize"] = 20000
    import matplotlib.pyplot as plt

    return plt


def fig_map(plt, log, metrics: dict):
    """The trajectories in ENU, GNSS outages in gold, fixes as dots."""
    ref = log.reference
    fig, ax = plt.subplots(figsize=(9, 7))
    if ref is not None:
        ax.plot(
            ref.pos_n_m[:, 0],
            ref.pos_n_m[:, 1],
            color="k",
            lw=2.5,
            alpha=0.35,
            label=f"reference ({log.reference_name.split(' ')[0]})",
        )
    for name, sol in log.solutions.items():
        j = thin(len(sol.t_ns), max_points=6000)
        ax.plot(
            sol.pos_n_m[j, 0],
            sol.pos_n_m[j, 1],
            color=COLORS.get(name),
            lw=1,
            label=name if name != "fused" else "fused (final)",
        )
    f = log.solutions["fused"]
    ts = (f.t_ns - log.t0_ns) * 1e-9
    for i, w in enumerate(log.outages):
        m = (ts >= w["start_s"]) & (ts <= w["end_s"])
        ax.plot(
            f.pos_n_m[m, 0],
            f.pos_n_m[m, 1],
            color="gold",
            lw=5,
            alpha=0.6,
            label="GNSS outage" if i == 0 else None,
            zorder=0,
        )
    g = getattr(log, "gnss", None)
    if g is not None and len(g.t_ns):
        ax.plot(g.pos_n_m[:, 0], g.pos_n_m[:, 1], ".", color="0.45", ms=1.5, label="GNSS fixes")
    ax.plot(*f.pos_n_m[0, :2], "g^", ms=9, label="start")
    ax.plot(*f.pos_n_m[-1, :2], "rs", ms=8, label="end")
    span = np.ptp(f.pos_n_m[:, :2], axis=0).max() * 0.6 + 20
    c = f.pos_n_m[:, :2].mean(axis=0)
    ax.set_xlim(c[0] - span, c[0] + span)
    ax.set_ylim(c[1] - span, c[1] + span)
    ax.set_aspect("equal")
    ax.set_xlabel("east [m]")
    ax.set_ylabel("north [m]")
    ax.set_title("Trajectories (ENU about the origin); off-scale solutions are clipped")
    ax.legend(loc="best", fontsize=8)
    ax.grid(alpha=0.3)
    fixed_layout(fig, left=1.0)
    return fig


def fig_horizontal_error(plt, log, metrics: dict):
    """Horizontal error against the reference over time, with the fused 3σ."""
    ref, t0 = log.reference, log.t0_ns
    if ref is None:
        return None
    from navtool.report.metrics import _interp

    fig, ax = plt.subplots(figsize=(10, 4))
    shade(ax, log.outages)
    for name in ("fused", "filter", "thesis"):
        if name not in log.solutions:
            continue
        s = log.solutions[name]
        p, _, _, ok = _interp(ref, s.t_ns)
        e = np.hypot(*(s.pos_n_m[:, :2] - p[:, :2]).T)
        tt = (s.t_ns - t0) * 1e-9
        j = np.flatnonzero(ok)
        j = j[thin(len(j), e[j])]
        ax.plot(tt[j], e[j], color=COLORS[name], lw=1, label=f"{name} error")
        if name == "fused" and s.pos_cov_m2 is not None:
            sd = np.sqrt(s.pos_cov_m2[:, 0, 0] + s.pos_cov_m2[:, 1, 1])
            j = thin(len(tt), sd)
            ax.fill_between(tt[j], 0, 3 * sd[j], color=COLORS[name], alpha=0.15, label="fused 3σ")
    ax.set_xlabel("time from start [s]")
    ax.set_ylabel("horizontal error [m]")
    top = [ln.get_ydata() for ln in ax.get_lines() if len(ln.get_ydata())]
    if top:  # every error up to its peak (the filter's included)
        ax.set_ylim(0, 1.05 * max(float(np.max(y)) for y in top))
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    ax.set_title("Horizontal position error vs reference")
    fixed_layout(fig)
    return fig


def fig_outage_drift(plt, log, metrics: dict):
    """Per GNSS outage and solution: largest error / distance, against u-blox's figures."""
    if log.reference is None:
        return None
    names = [n for n in log.solutions if metrics.get(n, {}).get("outage", {}).get("list")]
    if not names:
        return None
    fig, ax = plt.subplots(figsize=(9, 4))
    k = len(names)
    n_out = max(len(metrics[n]["outage"]["list"]) for n in names)
    for j, n in enumerate(names):
        d = [o["drift_pct"] or 0 for o in metrics[n]["outage"]["list"]]
        ax.bar(np.arange(len(d)) + j / (k + 1), d, width=1 / (k + 1), color=COLORS.get(n), label=n)
    ax.axhline(2, color="g", ls="--", label="u-blox with wheel ticks: 2 %")
    ax.axhline(10, color="r", ls="--", label="u-blox IMU-only: 10 %")
    ax.set_yscale("log")
    ax.set_xticks(np.arange(n_out) + 0.3)
    ax.set_xticklabels([f"outage {i + 1}" for i in range(n_out)])
    ax.set_ylabel("max horizontal error / distance [%]")
    ax.set_title("Drift during GNSS outages")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3, axis="y")
    fixed_layout(fig)
    return fig


def fig_heading_speed_error(plt, log, metrics: dict):
    """The fused heading and speed error over time (a reference with attitude)."""
    ref, t0 = log.reference, log.t0_ns
    if ref is None or "heading" not in metrics.get("fused", {}):
        return None
    from scipy.spatial.transform import Rotation

    from navtool.report.metrics import _interp

    s = log.solutions["fused"]
    p, v, yaw_r, ok = _interp(ref, s.t_ns)
    yaw = np.unwrap(Rotation.from_quat(np.array(s.quat_nb_xyzw)).as_euler("ZYX")[:, 0])
    dy = np.degrees((yaw - yaw_r + np.pi) % (2 * np.pi) - np.pi)
    dv = np.linalg.norm(s.vel_n_mps, axis=1) - np.linalg.norm(v, axis=1)
    tt = (s.t_ns - t0) * 1e-9
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(10, 5), sharex=True)
    for a in (a1, a2):
        shade(a, log.outages)
        a.grid(alpha=0.3)
    j = np.flatnonzero(ok)
    j1, j2 = j[thin(len(j), dy[j])], j[thin(len(j), dv[j])]
    a1.plot(tt[j1], dy[j1], lw=0.8)
    a1.set_ylabel("heading error [deg]")
    a2.plot(tt[j2], dv[j2], lw=0.8)
    a2.set_ylabel("speed error [m/s]")
    a2.set_xlabel("time from start [s]")
    a1.set_title("Fused heading and speed error")
    fixed_layout(fig)
    return fig


def fig_states(plt, log, metrics: dict):
    """Gyro and accelerometer biases (and the odometer scale of older files) with ±1σ."""
    if log.reference is None or not log.states:
        return None
    from navtool.io.codecs.ros_msgs import STATE_LABELS

    v = np.asarray(log.states["values"])
    tt = (log.states["t_ns"] - log.t0_ns) * 1e-9
    # at most ~1200 epochs a line (a 10 in figure is 900 px wide), each bucket's extremes kept
    i = np.unique(np.concatenate([thin(len(tt), v[:, k], 1200) for k in range(6)]))
    v, tt = v[i], tt[i]
    # the odometer scale is in the calibration-states figure (with its σ) when stored
    with_odo = v.shape[1] <= STATE_LABELS.index("sigma_odo_scale")
    rows = 3 if with_odo else 2
    fig, axs = plt.subplots(rows, 1, figsize=(10, 7 if with_odo else 5), sharex=True)
    axs[0].plot(tt, np.degrees(v[:, 3:6]))
    axs[0].set_ylabel("gyro bias [deg/s]")
    axs[0].legend(["x", "y", "z"], fontsize=8)
    axs[1].plot(tt, v[:, 0:3])
    axs[1].set_ylabel("accel bias [m/s²]")
    if v.shape[1] > STATE_LABELS.index("sigma_gyro_bias_z_rps"):  # ±1σ bands if stored
        ga = STATE_LABELS.index("sigma_gyro_bias_x_rps")
        aa = STATE_LABELS.index("sigma_accel_bias_x_mps2")
        for k, c in enumerate(("tab:blue", "tab:orange", "tab:green")):
            g, sg = np.degrees(v[:, 3 + k]), np.degrees(v[:, ga + k])
            axs[0].fill_between(tt, g - sg, g + sg, color=c, alpha=0.2)
            a, sa = v[:, k], v[:, aa + k]
            axs[1].fill_between(tt, a - sa, a + sa, color=c, alpha=0.2)
    if with_odo:
        axs[2].plot(tt, v[:, 6], label="odometer scale")
        axs[2].set_ylabel("odometer scale [-]")
    axs[-1].set_xlabel("time from start [s]")
    for a in axs:
        a.grid(alpha=0.3)
    axs[0].set_title("Estimated sensor states (smoothed, ±1σ)")
    fixed_layout(fig)
    return fig


def fig_calibration(plt, log, metrics: dict):
    """The calibration the log carries: residuals before and after."""
    import json

    cal_raw = log.meta.get("navtool.calibration", {}).get("json")
    if log.reference is None or not cal_raw:
        return None
    cal = json.loads(cal_raw)
    items = []
    if "accel" in cal and "residual_before_mps2" in cal["accel"]:
        items.append(
            (
                "accel |‖a‖−g| per pose [m/s²]",
                np.abs(cal["accel"]["residual_before_mps2"]),
                np.abs(cal["accel"]["residual_per_pose_mps2"]),
            )
        )
    if "mag" in cal:
        items.append(
            (
                "mag norm spread [%]",
                [cal["mag"]["norm_spread_raw_pct"]],
                [cal["mag"]["norm_spread_after_pct"]],
            )
        )
    if not items:
        return None
    fig, axs = plt.subplots(1, len(items), figsize=(5 * len(items), 3.5), squeeze=False)
    for ax, (title, before, after) in zip(axs[0], items):
        x = np.arange(len(before))
        ax.bar(x - 0.2, before, 0.4, label="raw")
        ax.bar(x + 0.2, after, 0.4, label="calibrated")
        ax.set_title(title, fontsize=9)
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3, axis="y")
    fig.suptitle("Calibration applied to this log")
    fixed_layout(fig, left=0.6)
    return fig


def fig_innovations(plt, log, metrics: dict):
    """NIS/dof histograms per measurement (≈ 1 when the noise model is right)."""
    import json

    nis = json.loads(log.meta["navtool.fuse"].get("nis", "{}"))
    if log.reference is None or not nis:
        return None
    # at most three panels per row: readable on an 800 px page
    k = len(nis)
    cols = min(k, 3)
    rows = (k + cols - 1) // cols
    fig, axs = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.4 * rows), squeeze=False)
    for ax in axs.ravel()[k:]:
        ax.set_visible(False)
    for ax, (name, d) in zip(axs.ravel(), nis.items()):
        b = np.array(d["bins"])
        ax.stairs(d["hist"], b, fill=True, color="tab:blue")  # one artist, not a bar per bin
        ax.axvline(1.0, color="k", ls=":", lw=1)
        ax.set_title(f"{name}: mean NIS/dof {d['mean_per_dof']:.2f} (1 expected)", fontsize=11)
        ax.set_xlabel("NIS / dof")
        ax.set_ylabel("epochs")
    fig.suptitle("Innovation consistency (≈ 1 when the noise model is right)")
    fixed_layout(fig, left=0.75, hgap=0.75, wgap=0.75)
    return fig


def report_figures() -> list[tuple[str, object]]:
    """(name, builder) of the report's figures in the page's order; a builder takes
    ``(plt, log, metrics)`` and returns a figure, or None when the log has nothing to show."""
    from navtool.report import plots_errors as pe

    return [
        ("trajectory_map", fig_map),
        ("horizontal_error", fig_horizontal_error),
        ("enu_error", pe.fig_enu_error),
        ("error_cdf", pe.fig_error_cdf),
        ("nees", pe.fig_nees),
        ("outage_zoom", pe.fig_outage_zoom),
        ("outage_drift", fig_outage_drift),
        ("heading_speed_error", fig_heading_speed_error),
        ("states", fig_states),
        ("calibration_states", pe.fig_calibration_states),
        ("calibration", fig_calibration),
        ("innovations", fig_innovations),
    ]


# the figures drawn from the log alone (their builders ignore the metrics): started while the
# metrics are computed (``Painters.early``)
LOG_ONLY = ("trajectory_map", "states", "calibration_states", "calibration", "innovations")


def figure_painters(processes: int | None = None) -> Painters:
    """The report's painters (``navtool.report.painters``), forked now: start them before
    reading the data, so that they import matplotlib meanwhile; ``early_plots`` lets those
    of ``LOG_ONLY`` start before the metrics exist."""
    return Painters(report_figures(), _plt, _draw, processes, early=LOG_ONLY)


def early_plots(log, out_dir: Path, painters: Painters) -> None:
    """Start the ``LOG_ONLY`` figures of ``log`` into ``out_dir`` (given to ``report_plots``
    later), before the metrics are computed."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    painters.early((log, {}), out_dir)


def report_plots(
    log, metrics: dict, out_dir: Path, painters: Painters | None = None
) -> dict[str, Path]:
    """The report's figures as PNGs in ``out_dir`` (name → path, in the page's order), drawn
    by ``painters`` (forked here when not given)."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    if painters is None:
        with figure_painters() as p:
            return p.draw((log, metrics), out_dir)
    return painters.draw((log, metrics), out_dir)


def _plain_log_axes(fig) -> None:
    """Log axes labelled 0.01, 1, 100 instead of matplotlib's 10⁻², 10⁰, 10²: read at a
    glance as metres, and no mathtext to lay out (a third of such a figure's drawing); minor
    ticks (and grid lines) at 2 and 5 of each decade, the 1-2-5 steps read at a glance, not
    at 2…9: an hour's errors span six decades, and each tick is an artist to lay out (half
    of the error CDF's drawing)."""
    from matplotlib.ticker import FuncFormatter, LogLocator

    plain = FuncFormatter(lambda v, _: f"{v:g}")
    for ax in fig.axes:
        for axis in (ax.xaxis, ax.yaxis):
            if axis.get_scale() == "log":
                axis.set_major_formatter(plain)
                axis.set_minor_locator(LogLocator(subs=(2.0, 5.0)))


def _draw(fig, path: Path) -> None:
    """Write one laid-out figure, atomically (a temporary file renamed)."""
    import os

    _plain_log_axes(fig)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    # zlib level 1: a quarter of the encoding time of the default 6, files ~15 % larger
    fig.savefig(tmp, dpi=90, format="png", pil_kwargs={"compress_level": 1})
    os.replace(tmp, path)


def _save(fig, path: Path) -> Path:
    _plain_log_axes(fig)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    import matplotlib.pyplot as plt

    plt.close(fig)
    return path


def calibration_plots(name: str, sec: dict, rec, out_dir: Path) -> list[Path]:
    plt = _plt()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    out = []
    if name == "accel":
        fig, ax = plt.subplots(figsize=(8, 4))
        b = np.abs(sec["residual_before_mps2"])
        a = np.abs(sec["residual_per_pose_mps2"])
        x = np.arange(len(a))
        ax.bar(x - 0.2, b, 0.4, label="raw |‖a‖ − g|")
        ax.bar(x + 0.2, a, 0.4, label="calibrated")
        ax.set_yscale("log")
        ax.set_xlabel("static pose")
        ax.set_ylabel("norm residual [m/s²]")
        ax.legend()
        ax.set_title("Accelerometer residual per pose")
        out.append(_save(fig, out_dir / "accel_residuals.png"))
    if name == "mag" and rec.mag is not None:
        raw = np.array(rec.mag.field_b_T) * 1e6
        from navtool.calib.calfile import Calibration

        _, _, cal = Calibration({"mag": sec}).apply_imu(
            np.zeros((1, 3)), np.zeros((1, 3)), np.array(rec.mag.field_b_T)
        )
        cal = cal * 1e6
        fig, axs = plt.subplots(1, 3, figsize=(13, 4.5))
        r = (sec.get("field_T") or sec.get("horizontal_field_T") or 0) * 1e6
        th = np.linspace(0, 2 * np.pi, 200)
        hard = np.array([0.0 if v is None else v for v in sec["hard_iron_T"]]) * 1e6
        s_inv = np.linalg.inv(np.asarray(sec["soft_iron"]))
        for ax, (i, j, lab) in zip(axs, [(0, 1, "XY"), (0, 2, "XZ"), (1, 2, "YZ")]):
            ax.plot(raw[:, i], raw[:, j], ".", ms=1.5, label="raw")
            ax.plot(cal[:, i], cal[:, j], ".", ms=1.5, label="calibrated")
            if sec["mode"] == "2d" and lab != "XY":
                ax.set_title(f"{lab} [µT] (z not fitted: planar motion)")
                ax.grid(alpha=0.3)
                continue
            circ = np.zeros((len(th), 3))
            circ[:, i], circ[:, j] = r * np.cos(th), r * np.sin(th)
            ell = circ @ s_inv.T + hard  # the fitted model mapped back into raw data
            ax.plot(ell[:, i], ell[:, j], "r-", lw=1.2, label="fitted ellipse")
            ax.plot(r * np.cos(th), r * np.sin(th), "k--", lw=0.8, label="field circle")
            ax.set_aspect("equal")
            ax.set_title(f"{lab} [µT]")
            ax.grid(alpha=0.3)
        axs[0].legend(fontsize=8)
        fig.suptitle(
            f"Magnetometer ({sec['mode']}): norm spread {sec['norm_spread_raw_pct']:.1f}"
            f" % → {sec['norm_spread_after_pct']:.1f} %"
        )
        out.append(_save(fig, out_dir / "mag_projections.png"))
    if name == "noise":
        fig, axs = plt.subplots(1, 2, figsize=(12, 4.5))
        for ax, s in zip(axs, ("gyro", "accel")):
            al = sec[f"{s}_allan"]
            tau = np.array(al["tau_s"])
            ad = np.array(al["adev"])
            ax.loglog(tau, ad, label=["x", "y", "z"])
            key = "gyro_arw_rps_rthz" if s == "gyro" else "accel_vrw_mps2_rthz"
            unit = "rps" if s == "gyro" else "mps2"
            for k in range(3):
                n = sec[key][k]
                if n is not None and np.isfinite(n):
                    ax.loglog(
                        tau,
                        n / np.sqrt(tau),
                        "k:",
                        lw=0.8,
                        label="white noise (−½)" if k == 0 else None,
                    )
                rr = sec[f"{s}_rrw_{unit}_rts"][k]
                if rr is not None and np.isfinite(rr):
                    ax.loglog(
                        tau,
                        rr * np.sqrt(tau / 3),
                        "r:",
                        lw=0.8,
                        label="rate random walk (+½)" if k == 0 else None,
                    )
                bi = sec[f"{s}_bias_instability_{unit}"][k]
                ax.axhline(
                    bi * 0.664,
                    color="0.5",
                    lw=0.6,
                    ls="--",
                    label="bias instability floor" if k == 0 else None,
                )
            ax.legend(fontsize=7)
            ax.set_xlabel("τ [s]")
            ax.set_ylabel(f"Allan deviation [{'rad/s' if s == 'gyro' else 'm/s²'}]")
            ax.set_title(f"{s}: −½ slope lines = white noise")
            ax.grid(alpha=0.3, which="both")
        out.append(_save(fig, out_dir / "allan.png"))
    return out
