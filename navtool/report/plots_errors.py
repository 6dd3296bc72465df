"""Error figures a navigation engineer reads first: errors along east/north/up with the
solution's 3σ, the cumulative distribution of the horizontal error, the position NEES over
time against its χ² band, a zoomed map of every GNSS outage, and the calibration states
(odometer scale, steering offset, mounting, lever arms) with their ±1σ bands. Called by
:func:`navtool.report.plots.report_plots`; matplotlib only through its ``plt``."""

from __future__ import annotations

import numpy as np

from navtool.report.metrics import _interp

COLORS = {
    "fused": "tab:blue",
    "filter": "tab:cyan",
    "dead_reckoning": "tab:red",
    "ins": "tab:orange",
    "thesis": "tab:purple",
}


def thin(n: int, y=None, max_points: int = 3000) -> np.ndarray:
    """Indices of at most ``max_points`` samples of ``n`` to draw: per bucket the first, and
    where ``y`` is given its minimum and maximum, so every peak stays on the figure (an hour
    at 10 Hz is 36 000 points a line; the page is 800-1400 px wide)."""
    if n <= max_points:
        return np.arange(n)
    k = max(max_points // 3, 1)
    edges = np.linspace(0, n, k + 1).astype(int)
    idx = [edges[:-1]]
    if y is not None:
        y = np.asarray(y, float)
        yy = np.where(np.isfinite(y), y, np.nan)
        lo = np.minimum.reduceat(np.nan_to_num(yy, nan=np.inf), edges[:-1])
        hi = np.maximum.reduceat(np.nan_to_num(yy, nan=-np.inf), edges[:-1])
        seg = np.repeat(np.arange(k), np.diff(edges))
        imin = np.flatnonzero(yy == lo[seg])
        imax = np.flatnonzero(yy == hi[seg])
        idx += [imin, imax]
    return np.unique(np.concatenate(idx + [[n - 1]]))


def fixed_layout(fig, *, left=0.85, right=0.25, bottom=0.55, top=0.4, hgap=0.2, wgap=0.7):
    """Margins and gaps in inches, converted to the figure's fractions. ``tight_layout``
    measures every tick label and title first (a third of the drawing time of the report);
    these figures have known labels, so fixed room is enough. A suptitle adds 0.3 in."""
    w, h = fig.get_size_inches()
    top += 0.3 if fig._suptitle is not None else 0.0
    axs = [a for a in fig.axes if a.get_subplotspec() is not None]
    rows, cols = axs[0].get_subplotspec().get_gridspec().get_geometry() if axs else (1, 1)
    ax_h = (h - top - bottom - (rows - 1) * hgap) / rows
    ax_w = (w - left - right - (cols - 1) * wgap) / cols
    fig.subplots_adjust(
        left=left / w,
        right=1 - right / w,
        bottom=bottom / h,
        top=1 - top / h,
        hspace=hgap / ax_h,
        wspace=wgap / ax_w,
    )


def shade(ax, outages):
    """GNSS outages as grey spans on a time axis."""
    for i, w in enumerate(outages):
        ax.axvspan(
            w["start_s"],
            w["end_s"],
            color="0.85",
            zorder=0,
            label="GNSS outage" if i == 0 else None,
        )


def _err(sol, ref):
    p, _, _, ok = _interp(ref, sol.t_ns)
    return np.asarray(sol.pos_n_m) - p, ok


def fig_enu_error(plt, log, metrics: dict):
    """Errors along east / north / up with the fused 3σ."""
    ref, t0 = log.reference, log.t0_ns
    if ref is None:
        return None
    sols = {n: s for n, s in log.solutions.items() if n in ("fused", "filter", "thesis")}
    fig, axs = plt.subplots(3, 1, figsize=(10, 6.5), sharex=True)
    for name, s in sols.items():
        e, ok = _err(s, ref)
        tt = (s.t_ns - t0) * 1e-9
        for k, a in enumerate(axs):
            j = np.flatnonzero(ok)
            j = j[thin(len(j), e[j, k])]
            a.plot(tt[j], e[j, k], color=COLORS[name], lw=0.8, label=f"{name}")
        if name == "fused" and s.pos_cov_m2 is not None:
            for k, a in enumerate(axs):
                sd = 3 * np.sqrt(np.asarray(s.pos_cov_m2)[:, k, k])
                j = thin(len(tt), sd)
                a.fill_between(
                    tt[j], -sd[j], sd[j], color=COLORS[name], alpha=0.12, label="fused ±3σ"
                )
    for a, lab in zip(axs, ("east", "north", "up")):
        shade(a, log.outages)
        a.set_ylabel(f"{lab} error [m]")
        a.grid(alpha=0.3)
    axs[0].legend(fontsize=8, ncol=4, loc="upper right")
    axs[-1].set_xlabel("time from start [s]")
    axs[0].set_title("Position error along east / north / up (solution − reference)")
    fixed_layout(fig)
    return fig


def fig_error_cdf(plt, log, metrics: dict):
    """The cumulative distribution of the horizontal error, per solution."""
    ref = log.reference
    if ref is None:
        return None
    fig, ax = plt.subplots(figsize=(8, 4))
    for name, s in log.solutions.items():
        if name == "ins":
            continue
        e, ok = _err(s, ref)
        h = np.sort(np.hypot(e[ok, 0], e[ok, 1]))
        if len(h) < 2:
            continue
        j = thin(len(h))
        ax.plot(h[j], (j + 1) / len(h), color=COLORS.get(name), label=name)
    for q in (0.5, 0.95):
        ax.axhline(q, color="0.5", ls=":", lw=1)
    ax.set_xscale("log")
    ax.set_xlabel("horizontal error [m]")
    ax.set_ylabel("fraction of epochs ≤")
    ax.set_title("Horizontal error CDF (dotted: CEP50, CEP95)")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3, which="both")
    fixed_layout(fig)
    return fig


def fig_nees(plt, log, metrics: dict):
    """The fused position NEES over time against its χ² 95 % band."""
    ref, t0 = log.reference, log.t0_ns
    f = log.solutions["fused"]
    if ref is None or f.pos_cov_m2 is None:
        return None
    from navtool.nav import chi2

    e, ok = _err(f, ref)
    c = np.asarray(f.pos_cov_m2)[:, :2, :2]
    good = ok & np.all(np.isfinite(c.reshape(len(c), -1)), axis=1)
    if good.sum() <= 10:
        return None
    nees = np.einsum("ni,nij,nj->n", e[good, :2], np.linalg.inv(c[good]), e[good, :2])
    tt = (f.t_ns[good] - t0) * 1e-9
    fig, ax = plt.subplots(figsize=(10, 3.6))
    shade(ax, log.outages)
    i = thin(len(nees), np.log(np.maximum(nees, 1e-4)))  # every peak kept, ~3000 points
    ax.semilogy(tt[i], np.maximum(nees[i], 1e-4), lw=0.6, color="tab:blue", label="NEES (2 dof)")
    w = max(int(len(nees) / 100), 1)
    mean = np.convolve(nees, np.ones(w) / w, "same")
    i = thin(len(mean), mean)
    ax.semilogy(tt[i], mean[i], color="k", lw=1.2, label="running mean")
    lo, hi = float(chi2.ppf(0.025, 2)), float(chi2.ppf(0.975, 2))
    ax.axhspan(lo, hi, color="tab:green", alpha=0.12, label="χ² 95 % band")
    ax.axhline(2, color="tab:green", ls="--", lw=1, label="expected 2")
    ax.set_xlabel("time from start [s]")
    ax.set_ylabel("NEES")
    ax.set_title("Fused 2-D position NEES (above the band: overconfident)")
    ax.legend(fontsize=8, ncol=4, loc="upper right")
    ax.grid(alpha=0.3)
    fixed_layout(fig)
    return fig


def fig_outage_zoom(plt, log, metrics: dict):
    """A zoomed map of every GNSS outage (the six longest)."""
    ref, t0 = log.reference, log.t0_ns
    if ref is None:
        return None
    f = log.solutions["fused"]
    outs = [w for w in log.outages if w["end_s"] > w["start_s"]]
    # the six longest, in time order
    outs = sorted(
        sorted(outs, key=lambda w: w["start_s"] - w["end_s"])[:6], key=lambda w: w["start_s"]
    )
    if not outs:
        return None
    cols = min(len(outs), 3)
    rows = (len(outs) + cols - 1) // cols
    fig, axs = plt.subplots(rows, cols, figsize=(4.2 * cols, 4 * rows), squeeze=False)
    for a in axs.ravel()[len(outs) :]:
        a.set_visible(False)
    tr = (ref.t_ns - t0) * 1e-9
    for a, w in zip(axs.ravel(), outs):
        lo, hi = w["start_s"] - 10, w["end_s"] + 10
        m = (tr >= lo) & (tr <= hi)
        a.plot(ref.pos_n_m[m, 0], ref.pos_n_m[m, 1], color="k", lw=2.5, alpha=0.35)
        for name in ("fused", "filter", "dead_reckoning"):
            s = log.solutions.get(name)
            if s is None:
                continue
            ts = (s.t_ns - t0) * 1e-9
            k = (ts >= lo) & (ts <= hi)
            a.plot(s.pos_n_m[k, 0], s.pos_n_m[k, 1], color=COLORS[name], lw=1, label=name)
        ts = (f.t_ns - t0) * 1e-9
        k = np.nonzero((ts >= w["start_s"]) & (ts <= w["end_s"]))[0]
        if len(k):
            a.plot(*f.pos_n_m[k[0], :2], "g^", ms=7)
            a.plot(*f.pos_n_m[k[-1], :2], "rs", ms=6)
        g = getattr(log, "gnss", None)
        if g is not None:
            tg = (g.t_ns - t0) * 1e-9
            kg = (tg >= lo) & (tg <= hi)
            a.plot(g.pos_n_m[kg, 0], g.pos_n_m[kg, 1], ".", color="0.4", ms=3)
        # framed on the reference and the fused path: a solution that drifted far (dead
        # reckoning) leaves the frame instead of shrinking the outage to a dot
        ts_f = (f.t_ns - t0) * 1e-9
        kf = (ts_f >= lo) & (ts_f <= hi)
        pts = np.r_[ref.pos_n_m[m, :2], f.pos_n_m[kf, :2]]
        if len(pts):
            c = 0.5 * (pts.min(axis=0) + pts.max(axis=0))
            half = 0.55 * max(float(np.ptp(pts, axis=0).max()), 10.0)
            a.set_xlim(c[0] - half, c[0] + half)
            a.set_ylim(c[1] - half, c[1] + half)
        a.set_aspect("equal", adjustable="box")
        a.set_title(f"outage {w['start_s']:.0f}–{w['end_s']:.0f} s", fontsize=10)
        a.tick_params(labelsize=7)
        a.grid(alpha=0.3)
    axs[0, 0].legend(fontsize=7, loc="best")
    fig.suptitle("GNSS outages (grey: reference, dots: fixes; ▲ start, ■ end of the outage)")
    fixed_layout(fig, left=0.7, hgap=0.6, wgap=0.7)
    return fig


def fig_calibration_states(plt, log, metrics: dict):
    """Odometer scale, steering offset, mounting, lever arms and the gyro's yaw-rate scale
    error with ±1σ (when stored)."""
    from navtool.io.codecs.ros_msgs import STATE_LABELS

    st = log.states
    if log.reference is None or not st or not len(st.get("values", [])):
        return None
    v = np.asarray(st["values"])
    if v.shape[1] <= STATE_LABELS.index("sigma_gyro_bias_z_rps"):
        return None  # an older fused file: no σ stored
    col = {k: i for i, k in enumerate(STATE_LABELS[: v.shape[1]])}
    tt = (st["t_ns"] - log.t0_ns) * 1e-9
    panels = [
        ("odometer scale [-]", ["odo_scale"], 1.0),
        ("steering offset [deg]", ["steering_offset_rad"], np.degrees(1.0)),
        ("mounting [deg]", ["mount_roll_rad", "mount_pitch_rad", "mount_yaw_rad"], np.degrees(1.0)),
        ("GNSS lever [m]", ["gnss_lever_x_m", "gnss_lever_y_m", "gnss_lever_z_m"], 1.0),
        ("IMU lever [m]", ["imu_lever_x_m", "imu_lever_y_m", "imu_lever_z_m"], 1.0),
        ("gyro yaw-rate scale error [%]", ["gyro_scale_error"], 100.0),
    ]
    panels = [p for p in panels if all(k in col for k in p[1])]
    fig, axs = plt.subplots(len(panels), 1, figsize=(10, 2.1 * len(panels)), sharex=True)
    for a, (title, keys, k) in zip(axs, panels):
        for key, c in zip(keys, ("tab:blue", "tab:orange", "tab:green")):
            x = v[:, col[key]] * k
            s = v[:, col["sigma_" + key]] * k
            i = thin(len(x), x, 1200)  # a 10 in figure is 900 px wide: peaks kept
            a.plot(tt[i], x[i], color=c, lw=1, label=key.split("_")[-2] if len(keys) > 1 else None)
            a.fill_between(tt[i], x[i] - s[i], x[i] + s[i], color=c, alpha=0.2)
        a.set_ylabel(title, fontsize=8)
        a.grid(alpha=0.3)
        if len(keys) > 1:
            a.legend(fontsize=7, ncol=3, loc="upper right")
    axs[-1].set_xlabel("time from start [s]")
    axs[0].set_title("Vehicle and mounting states with ±1σ (a band that stays wide: unobservable)")
    fixed_layout(fig)
    return fig
