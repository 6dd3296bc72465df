"""A batch's verdict: thresholds per log and over the fleet, the comparison with a previous
batch, and the fleet summary as JSON, Markdown, JUnit and HTML (with a map of all tracks).

Thresholds use ``navtool report``'s grammar (``METRIC OP NUMBER``, failing when true):
a per-log name is a key of that log's ``metrics.json`` (``fused.outage.drift_pct.max``) or a
row figure (``row.wall_s``, ``row.warnings``: their count); a fleet name is
``fleet.<per-log name>.<median|mean|max|min>`` over the logs that have it, e.g.
``fleet.fused.horizontal.rms_m.median > 1``. A log that lacks a metric its threshold names
fails that threshold (a CI must not pass on a figure it did not get).
"""

from __future__ import annotations

import html
import json
from dataclasses import dataclass
from pathlib import Path
from xml.sax.saxutils import escape

import numpy as np

from navtool.report.thresholds import _OPS, lookup, parse
from navtool.report.writers import atomic_write

# figures compared with the baseline: larger is worse
REGRESSION_KEYS = ("drift_median_pct", "drift_max_pct", "rms_m")
_AGG = {"median": np.median, "mean": np.mean, "max": np.max, "min": np.min}


@dataclass
class Verdict:
    log: str  # log id, or "fleet"
    name: str  # the expression
    value: float | None
    failed: bool
    note: str = ""


def _value(row: dict, metrics: dict | None, name: str):
    if name.startswith("row."):
        v = row.get(name[4:])
        return len(v) if isinstance(v, list) else v
    return lookup(metrics or {}, name)


def validate(expr: str) -> None:
    """A malformed threshold fails before any log is run."""
    name = parse(expr)[0]
    if name.startswith("fleet."):
        inner, _, agg = name[len("fleet.") :].rpartition(".")
        if agg not in _AGG or not inner:
            from navtool.errors import ConfigError

            raise ConfigError(
                f"--fail-if '{expr}': a fleet threshold is "
                "fleet.<metric>.<median|mean|max|min>, e.g. fleet.fused.horizontal.rms_m.max > 2"
            )


def check_thresholds(rows: list[dict], exprs: list[str], metrics: dict[str, dict]) -> list[Verdict]:
    """Per-log thresholds (the batch's and each log's own ``fail_if``) and fleet ones."""
    out: list[Verdict] = []
    per_log = [e for e in exprs if not parse(e)[0].startswith("fleet.")]
    fleet = [e for e in exprs if parse(e)[0].startswith("fleet.")]
    for r in rows:
        if r["status"] != "ok":
            continue
        for e in per_log + list(r.get("fail_if") or ()):
            name, op, lim = parse(e)
            v = _value(r, metrics.get(r["id"]), name)
            if not isinstance(v, (int, float)) or isinstance(v, bool):
                out.append(Verdict(r["id"], e, None, True, f"this log has no metric '{name}'"))
                continue
            out.append(Verdict(r["id"], e, float(v), bool(_OPS[op](float(v), lim))))
    for e in fleet:
        validate(e)
        name, op, lim = parse(e)
        inner, _, agg = name[len("fleet.") :].rpartition(".")
        vals = [_value(r, metrics.get(r["id"]), inner) for r in rows if r["status"] == "ok"]
        vals = [float(v) for v in vals if isinstance(v, (int, float)) and not isinstance(v, bool)]
        if not vals:
            out.append(Verdict("fleet", e, None, True, f"no log has '{inner}'"))
            continue
        v = float(_AGG[agg](vals))
        out.append(Verdict("fleet", e, v, bool(_OPS[op](v, lim)), f"over {len(vals)} logs"))
    return out


def baseline_changes(rows: list[dict], prev_dir: Path, max_pct: float) -> list[Verdict]:
    """Per log in both batches: each of REGRESSION_KEYS may grow by ``max_pct`` % (and 1 mm /
    0.001 % in absolute terms, so a figure near zero does not flag noise)."""
    from navtool.errors import ConfigError

    p = Path(prev_dir) / "summary.json"
    try:
        prev = {r["id"]: r for r in json.loads(p.read_text())["logs"]}
    except (OSError, KeyError, TypeError, json.JSONDecodeError) as exc:
        raise ConfigError(f"--baseline {prev_dir}: no readable summary.json ({exc})") from exc
    out = []
    for r in rows:
        old = prev.get(r["id"])
        if old is None or r["status"] != "ok" or old.get("status") != "ok":
            continue
        for k in REGRESSION_KEYS:
            a, b = old.get(k), r.get(k)
            if a is None or b is None:
                continue
            limit = a * (1 + max_pct / 100) + 1e-3
            pct = 100 * (b - a) / a if a else 0.0
            out.append(
                Verdict(
                    r["id"],
                    f"{k} regression ≤ {max_pct:g} % (baseline {a:.4g})",
                    b,
                    b > limit,
                    f"{pct:+.1f} %",
                )
            )
    return out


def aggregates(rows: list[dict]) -> dict:
    """Median / worst of the row figures, over all ok logs and per vehicle label."""
    keys = ("duration_s", "distance_km", "drift_median_pct", "drift_max_pct", "rms_m", "wall_s")

    def agg(rs):
        d = {"logs": len(rs)}
        for k in keys:
            v = [r[k] for r in rs if isinstance(r.get(k), (int, float))]
            if v:
                d[k] = {"median": float(np.median(v)), "max": float(np.max(v))}
        return d

    ok = [r for r in rows if r["status"] == "ok"]
    out = {"all": agg(ok)}
    vehicles = sorted({r["labels"].get("vehicle") for r in ok if r["labels"].get("vehicle")})
    if vehicles:
        out["per_vehicle"] = {
            v: agg([r for r in ok if r["labels"].get("vehicle") == v]) for v in vehicles
        }
    return out


def exit_code(rows: list[dict], verdicts: list[Verdict]) -> int:
    """2 when some log could not be processed, else 1 when a threshold failed, else 0."""
    if any(r["status"] != "ok" for r in rows):
        return 2
    return 1 if any(v.failed for v in verdicts) else 0


def summary_json(rows, verdicts, meta) -> str:
    doc = {
        **meta,
        "logs": rows,
        "aggregates": aggregates(rows),
        "checks": [v.__dict__ for v in verdicts],
        "exit_code": exit_code(rows, verdicts),
    }
    return json.dumps(doc, indent=1, default=lambda o: None)


def _fmt(v, spec=".3g") -> str:
    return "–" if v is None else format(v, spec)


def _table_rows(rows: list[dict]) -> tuple[list[str], list[list[str]]]:
    head = ["log", "vehicle", "status", "duration s", "km", "drift med %", "drift max %"]
    head += ["RMS outside outages m", "NEES", "warnings", "wall s", "error"]
    body = []
    for r in rows:
        body.append(
            [
                r["id"],
                r["labels"].get("vehicle", ""),
                r["status"] + (" (cached)" if r.get("cached") else ""),
                _fmt(r.get("duration_s"), ".0f"),
                _fmt(r.get("distance_km"), ".2f"),
                _fmt(r.get("drift_median_pct")),
                _fmt(r.get("drift_max_pct")),
                _fmt(r.get("rms_m")),
                r.get("nees_verdict") or "–",
                str(len(r.get("warnings") or [])),
                _fmt(r.get("wall_s"), ".1f"),
                r.get("error") or "",
            ]
        )
    return head, body


def markdown(rows, verdicts) -> str:
    head, body = _table_rows(rows)
    ok = sum(r["status"] == "ok" for r in rows)
    lines = [f"# navtool batch: {ok}/{len(rows)} logs processed", ""]
    lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    lines += ["| " + " | ".join(c.replace("|", "/") for c in b) + " |" for b in body]
    a = aggregates(rows)["all"]
    lines += [
        "",
        f"Over {a['logs']} logs: "
        + ", ".join(
            f"{k} median {v['median']:.3g} / worst {v['max']:.3g}"
            for k, v in a.items()
            if isinstance(v, dict)
        ),
    ]
    if verdicts:
        lines += ["", "## Checks", ""]
        for v in verdicts:
            mark = "FAIL" if v.failed else "ok"
            lines.append(f"- {mark} `{v.log}`: {v.name} (value {_fmt(v.value, '.4g')}) {v.note}")
    lines += ["", f"exit code {exit_code(rows, verdicts)}"]
    return "\n".join(lines) + "\n"


def junit(rows, verdicts) -> str:
    """One test case per log (processed) and one per threshold and log."""
    cases = []
    q = {'"': "&quot;"}
    for r in rows:
        body = ""
        if r["status"] != "ok":
            msg = escape(r["error"] or r["status"], q)
            body = f'<error message="{msg}">{escape(r["status"])}</error>'
        cases.append(
            f'  <testcase classname="navtool.batch.{escape(r["id"], q)}" name="processed" '
            f'time="{r.get("wall_s") or 0:.2f}">{body}</testcase>'
        )
    for v in verdicts:
        body = ""
        if v.failed:
            msg = f"value {_fmt(v.value, '.6g')} {v.note}".strip()
            body = f'<failure message="{escape(msg, q)}">{escape(v.name)}</failure>'
        cases.append(
            f'  <testcase classname="navtool.batch.{escape(v.log, q)}" '
            f'name="{escape(v.name, q)}">{body}</testcase>'
        )
    fails = sum(v.failed for v in verdicts)
    errs = sum(r["status"] != "ok" for r in rows)
    return (
        '<?xml version="1.0" encoding="UTF-8"?>\n'
        f'<testsuite name="navtool batch" tests="{len(cases)}" failures="{fails}" '
        f'errors="{errs}">\n' + "\n".join(cases) + "\n</testsuite>\n"
    )


def track_map(rows: list[dict], outdir: Path) -> Path | None:
    """All fused tracks on one map (equirectangular lon/lat), coloured per vehicle."""
    tracks = []
    for r in rows:
        p = outdir / r["id"] / "track.json"
        if r["status"] == "ok" and p.exists():
            tracks.append((r, json.loads(p.read_text())))
    if not tracks:
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 6), dpi=110)
    for r, t in tracks:
        label = r["id"] + (f" ({r['labels']['vehicle']})" if r["labels"].get("vehicle") else "")
        ax.plot(t["lon"], t["lat"], lw=1.2, label=label)
        ax.plot(t["lon"][0], t["lat"][0], "o", ms=3, color="k")
    lat0 = float(np.median(np.concatenate([t["lat"] for _, t in tracks])))
    ax.set_aspect(1 / max(np.cos(np.radians(lat0)), 0.1))
    from matplotlib.ticker import MaxNLocator

    ax.xaxis.set_major_locator(MaxNLocator(4))
    ax.ticklabel_format(useOffset=False)
    ax.set_xlabel("longitude, deg")
    ax.set_ylabel("latitude, deg")
    ax.set_title("fused tracks (start ●)")
    if len(tracks) <= 20:
        ax.legend(fontsize=7, loc="best")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    out = outdir / "tracks.png"
    tmp = outdir / ".tracks.png.tmp.png"
    fig.savefig(tmp)
    plt.close(fig)
    tmp.replace(out)
    return out


def html_page(rows, verdicts, outdir: Path, map_png: Path | None) -> str:
    head, body = _table_rows(rows)
    t = "<table><tr>" + "".join(f"<th>{html.escape(c)}</th>" for c in head) + "</tr>"
    for r, b in zip(rows, body):
        cls = "ok" if r["status"] == "ok" else "bad"
        rep = outdir / r["id"] / "report" / "report.html"
        name = html.escape(b[0])
        if rep.exists():
            name = f'<a href="{html.escape(r["id"])}/report/report.html">{name}</a>'
        cells = [name] + [html.escape(c) for c in b[1:]]
        t += f'<tr class="{cls}">' + "".join(f"<td>{c}</td>" for c in cells) + "</tr>"
    t += "</table>"
    agg = aggregates(rows)
    a = "<table><tr><th>group</th><th>logs</th><th>figure</th><th>median</th><th>worst</th></tr>"
    groups = [("all", agg["all"])] + list((agg.get("per_vehicle") or {}).items())
    for g, d in groups:
        for k, v in d.items():
            if isinstance(v, dict):
                a += (
                    f"<tr><td>{html.escape(g)}</td><td>{d['logs']}</td><td>{k}</td>"
                    f"<td>{v['median']:.3g}</td><td>{v['max']:.3g}</td></tr>"
                )
    a += "</table>"
    checks = "".join(
        f'<li class="{"bad" if v.failed else "ok"}">{"FAIL" if v.failed else "ok"} '
        f"<code>{html.escape(v.log)}</code>: {html.escape(v.name)} (value "
        f"{_fmt(v.value, '.4g')}) {html.escape(v.note)}</li>"
        for v in verdicts
    )
    img = ""
    if map_png is not None:
        import base64

        img = '<img alt="fused tracks" style="max-width:100%" src="data:image/png;base64,'
        img += base64.b64encode(map_png.read_bytes()).decode() + '">'
    ok = sum(r["status"] == "ok" for r in rows)
    code = exit_code(rows, verdicts)
    return f"""<!DOCTYPE html><html><head><meta charset="utf-8"><title>navtool batch</title>
<meta name="viewport" content="width=device-width, initial-scale=1">
<style>body{{font-family:sans-serif;max-width:1200px;margin:auto;padding:0 8px}}
table{{border-collapse:collapse;font-size:13px;display:block;overflow-x:auto}}
td,th{{border:1px solid #ccc;padding:2px 6px;text-align:right}}
td:first-child,td:nth-child(2),td:nth-child(3),td:last-child{{text-align:left}}
tr.bad td{{background:#fde2e2}}li.bad{{color:#b00020}}</style></head><body>
<h1>navtool batch: {ok}/{len(rows)} logs processed, exit code {code}</h1>
<h2>Logs</h2>{t}<h2>Fleet</h2>{a}<h2>Checks</h2><ul>{checks or "<li>none given</li>"}</ul>
<h2>Tracks</h2>{img or "<p>no track</p>"}</body></html>
"""


def write_outputs(rows, verdicts, outdir: Path, meta: dict, formats: set[str]) -> list[Path]:
    out = []
    if "json" in formats:
        out.append(atomic_write(outdir / "summary.json", summary_json(rows, verdicts, meta)))
    if "markdown" in formats:
        out.append(atomic_write(outdir / "summary.md", markdown(rows, verdicts)))
    if "junit" in formats:
        out.append(atomic_write(outdir / "junit.xml", junit(rows, verdicts)))
    if "html" in formats:
        png = track_map(rows, outdir)
        out.append(atomic_write(outdir / "index.html", html_page(rows, verdicts, outdir, png)))
    return out
