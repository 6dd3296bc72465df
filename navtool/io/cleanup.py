"""Time clean-up of one stream, reported and never silent.

What happens to a stream's samples before they become a model container:

1. Rows with NaN/inf in a required field, or a value beyond any physical range (``limits``:
   far beyond any sensor's, so only a damaged file or a unit wrong by orders of magnitude
   reaches them — one such sample would blow up the filter): an error naming the topic,
   count and first sample, unless ``drop_invalid`` is set; then they are dropped and counted.
2. Clock jumps backwards by more than ``max(1 s, 10 periods)``: an error (the log mixes
   clocks or was concatenated; use ``--time log`` or split the log). Smaller reorderings
   (late messages) are sorted and counted as ``out_of_order``.
3. A sensor stamped in batches (``batches``: a driver stamping each USB/serial read of k
   samples on its arrival, or a time column coarser than the rate — groups of k samples on
   one stamp, or microseconds apart, every period P) is re-stamped evenly, P/k apart, the
   last of each batch at its stamp; said. Otherwise exact duplicates (same stamp, same
   values) are removed; same stamp with different values keeps the first and counts
   ``duplicate_stamps``.
4. Gaps longer than 3× the median period are listed (they are not errors: outages are real).

``isolated_spikes`` finds an IMU's glitches (``read_recording`` drops them, with a note): one
or two samples far off the median of the five around them — a corrupted CAN frame or bus
error; a step or any sustained change moves the median with it and is kept.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from navtool.errors import DataError


@dataclass
class CleanupReport:
    topic: str
    count_in: int = 0
    count_out: int = 0
    out_of_order: int = 0
    duplicates_exact: int = 0
    duplicate_stamps: int = 0
    dropped_invalid: int = 0
    batched: tuple[int, float] | None = None  # (k samples a stamp, period s) re-stamped
    gaps: list[tuple[float, float]] = field(default_factory=list)  # (start s from t0, length s)

    @property
    def changed(self) -> bool:
        return bool(
            self.out_of_order
            or self.duplicates_exact
            or self.duplicate_stamps
            or self.dropped_invalid
            or self.batched
        )

    def summary(self) -> str:
        parts = [f"{self.count_in} in, {self.count_out} kept"]
        for name in ("out_of_order", "duplicates_exact", "duplicate_stamps", "dropped_invalid"):
            v = getattr(self, name)
            if v:
                parts.append(f"{name.replace('_', ' ')} {v}")
        if self.gaps:
            parts.append(f"{len(self.gaps)} gaps (longest {max(g[1] for g in self.gaps):.2f} s)")
        return f"{self.topic}: " + ", ".join(parts)

    def order_note(self) -> str:
        """What the clean-up did to the stream's order, for every command to say (silent
        outside ``ingest``, a CSV with every tenth stamp repeated lost 10 % of its IMU
        samples without a word); "" when nothing."""
        parts, batch = [], ""
        if self.batched:
            k, per = self.batched
            batch = (
                f"{self.topic}: its {self.count_in} samples come stamped in batches of {k} "
                f"every {per * 1e3:.3g} ms (a driver stamping each read on arrival, or a "
                f"coarse time column): re-stamped {per / k * 1e3:.3g} ms apart, the last of "
                "each batch at its stamp"
            )
        if self.out_of_order:
            parts.append(f"{self.out_of_order} out of time order, sorted")
        if self.duplicates_exact:
            parts.append(f"{self.duplicates_exact} exact copies dropped")
        if self.duplicate_stamps:
            parts.append(
                f"{self.duplicate_stamps} repeating another's stamp with other values, dropped"
            )
        if not parts:
            return batch
        return (
            (batch + "; ")
            * bool(batch)
            + f"{self.topic}: of {self.count_in} samples {'; '.join(parts)}: the recorder's "
            "stamps (a logger writing twice, a clock stepping back, a coarse time column) — "
            "check them"
        )

    def as_dict(self) -> dict:
        return {
            k: getattr(self, k)
            for k in (
                "topic",
                "count_in",
                "count_out",
                "out_of_order",
                "duplicates_exact",
                "duplicate_stamps",
                "dropped_invalid",
            )
        } | {"gaps": [[round(a, 3), round(b, 3)] for a, b in self.gaps]}


def clean(
    topic: str,
    t_ns: np.ndarray,
    values: dict[str, np.ndarray],
    required: list[str],
    drop_invalid: bool = False,
    t0_ns: int | None = None,
    limits: dict[str, tuple[float, str]] | None = None,
    batches: bool = False,
) -> tuple[np.ndarray, dict[str, np.ndarray], CleanupReport]:
    """Clean one stream; returns (t_ns, values, report). ``values`` arrays have N rows (SI
    units); ``limits``: {field: (largest plausible |value|, unit)}; ``batches``: look for
    batched stamps (a regularly sampled sensor: the IMU)."""
    t = np.asarray(t_ns, dtype=np.int64)
    rep = CleanupReport(topic=topic, count_in=len(t))
    vals = {k: np.asarray(v) for k, v in values.items()}
    if len(t) == 0:
        return t, vals, rep

    bad = np.zeros(len(t), bool)
    for k in required:
        a = vals[k].reshape(len(t), -1).astype(float)
        bad |= ~np.all(np.isfinite(a), axis=1)
    over = np.zeros(len(t), bool)
    worst = ""
    for k, (lim, unit) in (limits or {}).items():
        if k not in vals:
            continue
        a = vals[k].reshape(len(t), -1)
        if a.dtype.kind not in "fiu" or not a.size:
            continue
        # fmax/fmin skip NaN (handled above): a stream within range costs two reductions
        if (
            max(abs(float(np.fmax.reduce(a, axis=None))), abs(float(np.fmin.reduce(a, axis=None))))
            <= lim
        ):
            continue
        a = np.abs(a.astype(float))
        a[~np.isfinite(a)] = 0.0  # NaN rows: reported above
        o = np.any(a > lim, axis=1)
        if o.any() and not worst:
            worst = f"|{k}| up to {a.max():.3g} {unit}, limit {lim:.0e}"
        over |= o
    if over.any() and not drop_invalid:
        i = int(np.argmax(over))
        raise DataError(
            f"{topic}: {int(over.sum())} of {len(t)} samples have values beyond any physical "
            f"range ({worst}; first at sample {i}): "
            + (
                _latlon_hint(vals)
                or "a damaged file, or a unit wrong by orders of magnitude; fix the source (or "
                "map the field's unit) or pass --drop-invalid to drop them"
            )
        )
    if bad.any():
        if not drop_invalid:
            i = int(np.argmax(bad))
            raise DataError(
                f"{topic}: {int(bad.sum())} of {len(t)} samples have NaN/inf values "
                f"(first at sample {i}); fix the source or pass --drop-invalid to drop them"
            )
    bad |= over
    if bad.any():
        rep.dropped_invalid = int(bad.sum())
        t = t[~bad]
        vals = {k: v[~bad] for k, v in vals.items()}

    d = np.diff(t)
    if len(d) and (d < 0).any():
        pos = d[d > 0]
        period = float(np.median(pos)) if len(pos) else 1e9
        run_max = np.maximum.accumulate(t)
        back = run_max[:-1] - t[1:]
        limit = max(1e9, 10 * period)
        if back.max() > limit:
            i = int(np.argmax(back > limit)) + 1
            raise DataError(
                f"{topic}: time goes backwards by {back.max() * 1e-9:.3f} s at message {i} "
                f"(a clock jump, not late messages); use --time log to order by log time, "
                "or split the log at that point"
            )
        rep.out_of_order = int((back > 0).sum())
        order = np.argsort(t, kind="stable")
        t = t[order]
        vals = {k: v[order] for k, v in vals.items()}

    if batches and len(t) > 100:
        got = restamp_batches(t)
        if got is not None:
            t, rep.batched = got
    same = np.r_[False, np.diff(t) == 0]
    if same.any():
        idx = np.nonzero(same)[0]
        exact = np.ones(len(idx), bool)
        for v in vals.values():
            a = v.reshape(len(t), -1)
            if a.dtype.kind in "fc":
                exact &= np.all(
                    (a[idx] == a[idx - 1]) | (np.isnan(a[idx]) & np.isnan(a[idx - 1])), axis=1
                )
            else:
                exact &= np.all(a[idx] == a[idx - 1], axis=1)
        rep.duplicates_exact = int(exact.sum())
        rep.duplicate_stamps = int((~exact).sum())
        keep = ~same
        t = t[keep]
        vals = {k: v[keep] for k, v in vals.items()}

    if len(t) > 2:
        d = np.diff(t)
        period = float(np.median(d))
        ref = t[0] if t0_ns is None else t0_ns
        for i in np.nonzero(d > 3 * period)[0]:
            rep.gaps.append((float(t[i] - ref) * 1e-9, float(d[i]) * 1e-9))
    rep.count_out = len(t)
    return t, vals, rep


def restamp_batches(t: np.ndarray) -> tuple[np.ndarray, tuple[int, float]] | None:
    """Sorted stamps (int64 ns) that come in batches — runs of k stamps within a tenth of
    the batch period of each other, the runs a regular period P apart (≥ 80 % of them k
    long and P ± 20 %) — re-stamped P/k apart, each batch's last sample at its first stamp
    (stamped on arrival: its samples were taken before). (stamps, (k, P s)), or None for a
    stream that is not batched."""
    d = np.diff(t).astype(float)
    scale = float(np.percentile(d, 95))
    if scale <= 0:
        return None
    tiny = d < 0.1 * scale
    if tiny.mean() < 0.3:  # most steps are real ones: a sampled stream, not batches
        return None
    starts = np.r_[0, np.nonzero(~tiny)[0] + 1]
    sizes = np.diff(np.r_[starts, len(t)])
    vals, counts = np.unique(sizes[:-1], return_counts=True)
    k = int(vals[np.argmax(counts)])
    gp = np.diff(t[starts]).astype(float)
    period = float(np.median(gp))
    if k < 2 or np.mean(sizes[:-1] == k) < 0.8 or np.mean(np.abs(gp / period - 1) < 0.2) < 0.8:
        return None
    step = period / k
    g = np.repeat(np.arange(len(starts)), sizes)  # each sample's batch
    j = np.arange(len(t)) - starts[g]  # its place in the batch
    out = t[starts][g] - np.round((sizes[g] - 1 - j) * step).astype(np.int64)
    if np.any(np.diff(out) <= 0):  # batches overlapping once spread (irregular): leave them
        return None
    return out, (k, period * 1e-9)


# IMU glitch thresholds: a sample this far off the median of the 5 around it (10 ms at 100 Hz)
# is no motion. The real logs in tests/data (car, Husky, Jackal, PX4, VN-100 car, a hand-moved
# IMU) reach at most 11 m/s² and 1.05 rad/s off their local median.
SPIKE_ACCEL_MPS2 = 150.0
SPIKE_GYRO_RPS = 15.0


def isolated_spikes(x: np.ndarray, thr: float) -> np.ndarray:
    """Mask of the rows of ``x`` (N, ...) more than ``thr`` off the median of the five rows
    around them in any component (a running median of 5 passes a step and removes a spike
    of up to two samples: Tukey's smoother). Only rows that step by more than ``thr`` from a
    neighbour are candidates, so a clean stream costs one diff."""
    n = len(x)
    out = np.zeros(n, bool)
    if n < 5:
        return out
    a = np.asarray(x, float).reshape(n, -1)
    if float(a.max()) - float(a.min()) <= thr:  # no two values that far apart (one pass each)
        return out
    step = np.abs(np.diff(a, axis=0)).max(axis=1) > thr
    cand = np.zeros(n, bool)
    cand[1:] |= step
    cand[:-1] |= step
    idx = np.flatnonzero(cand)
    if len(idx):
        lo = np.clip(idx - 2, 0, n - 5)
        med = np.median(a[lo[:, None] + np.arange(5)], axis=1)
        out[idx] = (np.abs(a[idx] - med) > thr).any(axis=1)
    return out


def _latlon_hint(vals: dict) -> str:
    """What latitudes/longitudes beyond ±90/±180 are, when all of them look alike: NMEA's
    ddmm.mmmm (4504.2 for 45°04.2'), or the integer 1e-7 degrees of u-blox and PX4."""
    if "lat" not in vals or "lon" not in vals:
        return ""
    lat, lon = (np.abs(np.asarray(vals[k], float)) for k in ("lat", "lon"))
    ok = np.isfinite(lat) & np.isfinite(lon)
    lat, lon = lat[ok], lon[ok]
    if not len(lat):
        return ""
    if lat.max() < 9000 and lon.max() < 18000 and (lat % 100).max() < 60 and (lon % 100).max() < 60:
        return (
            "latitude/longitude look like NMEA's ddmm.mmmm (degrees × 100 + minutes): map "
            'them with unit = "ddmm" (a CSV column: lat = { column = ..., unit = "ddmm" })'
        )
    if 9e4 < lat.max() <= 9e8 and lon.max() <= 1.8e9:
        return (
            "latitude/longitude look like integer 1e-7 degrees (u-blox, PX4): map them with "
            'unit = "1e-7deg" (a CSV column: lat = { column = ..., unit = "1e-7deg" })'
        )
    return ""
