"""Report outputs: JSON metrics, Markdown summary, JUnit XML, self-contained HTML."""

from __future__ import annotations

import base64
import html
import json
import os
import tempfile
from pathlib import Path
from xml.sax.saxutils import escape

from navtool.report.thresholds import Check

ROWS = [
    ("horizontal.rms_m", "horiz. RMS [m]"),
    ("horizontal.cep95_m", "CEP95 [m]"),
    ("horizontal.max_m", "horiz. max [m]"),
    ("vertical.rms_m", "vert. RMS [m]"),
    ("heading.rms_deg", "heading RMS [deg]"),
    ("outage.drift_pct.median", "outage drift median [%]"),
    ("outage.drift_pct.max", "outage drift max [%]"),
    ("rpe.100m.rmse_m", "RPE 100 m (evo) [m]"),
    ("segment_error.mean_pct", "segment error [% of distance]"),
    ("consistency.nees_pos_mean", "NEES mean (2 dof: 2 expected)"),
    ("consistency.nees_in_band_fraction", "NEES in χ² 95 % band"),
]


def consistency_lines(metrics: dict) -> list[str]:
    """Verdicts of the χ² tests: NEES against the reference per solution, NIS per measurement
    (``navtool.nav.consistency``)."""
    out = []
    for s in metrics.get("solutions", []):
        c = metrics.get(s, {}).get("consistency", {})
        if "nees_verdict" in c:
            out.append(
                f"{s}: position NEES {c['nees_verdict']} (mean {c['nees_pos_mean']:.2f}, 2 "
                f"expected; {100 * c['nees_in_band_fraction']:.0f} % of epochs in the 95 % "
                "band, 95 % expected)"
            )
    for k, d in metrics.get("nis_consistency", {}).items():
        out.append(
            f"{k} innovations: {d['verdict']} (NIS mean {d['mean']:.2f}, {d['dof']} expected; "
            f"{100 * d['above_fraction']:.0f} % above / {100 * d['below_fraction']:.0f} % below "
            "the 95 % band, 2.5 % each expected)"
        )
    return out


def self_check_lines(metrics: dict) -> list[tuple[str, str, str]]:
    """(solution, verdict, detail) per solution's self-check (``navtool.nav.selfcheck``)."""
    out = []
    for name, r in metrics.get("self_checks", {}).items():
        bad = [c for c in r.get("checks", []) if not c.get("passed", True)]
        if bad:
            parts, last = [], None
            for c in bad:
                v = c.get("value")
                part = (
                    f"{c['check']} = {v:.3g} {c['unit']} (limit {c['limit']})"
                    if v is not None
                    else c["check"]
                )
                if c["cause"] != last:
                    part += f": {c['cause']}"
                    last = c["cause"]
                parts.append(part)
            detail = "; ".join(parts)
        else:
            detail = ", ".join(c["check"] for c in r.get("checks", [])) or "nothing to check"
        out.append((name, r.get("verdict", "n/a"), detail))
    return out


def atomic_write(path: Path, data: str | bytes) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    with os.fdopen(fd, "wb") as f:
        f.write(data.encode() if isinstance(data, str) else data)
    os.chmod(tmp, 0o644)
    os.replace(tmp, path)
    return path


def _get(d, dotted):
    for p in dotted.split("."):
        if not isinstance(d, dict) or p not in d:
            return None
        d = d[p]
    return d


def table(metrics: dict) -> list[list[str]]:
    sols = metrics.get("solutions", [])
    rows = [["metric"] + sols]
    for key, label in ROWS:
        vals = [_get(metrics.get(s, {}), key) for s in sols]
        if all(v is None for v in vals):
            continue
        rows.append([label] + ["–" if v is None else f"{v:.3g}" for v in vals])
    return rows


def markdown(metrics: dict, checks: list[Check]) -> str:
    out = [
        "# navtool report",
        "",
        f"Input: `{metrics.get('input', '?')}` ({metrics.get('fused_by', '')}); alignment: "
        f"{metrics.get('alignment', 'none')}",
        "",
        f"Reference: **{metrics.get('reference')}**",
        "",
        f"Time base: {metrics.get('time_base', 'imu')} (the clock the solutions are stamped on)",
        "",
    ]
    if metrics.get("note"):
        out += [f"Note: {metrics['note']}", ""]
    rows = table(metrics)
    if len(rows) > 1:  # (no reference: no metric to show)
        out.append("| " + " | ".join(rows[0]) + " |")
        out.append("|" + "---|" * len(rows[0]))
        out += ["| " + " | ".join(r) + " |" for r in rows[1:]]
        out.append("")
    if metrics.get("outages"):
        out.append(
            f"GNSS outages: {len(metrics['outages'])} (reference lines: u-blox 2 % with "
            "wheel ticks, 10 % IMU-only)"
        )
    cons = consistency_lines(metrics)
    if cons:
        out += ["", "Consistency (χ² tests):", ""] + [f"- {c}" for c in cons]
    sc = self_check_lines(metrics)
    if sc:
        out += ["", "Self-checks against the inputs (gyro, gravity, wheels, GNSS track):", ""]
        out += ["| solution | verdict | detail |", "|---|---|---|"]
        mark = {"pass": "✅ pass", "fail": "❌ fail", "n/a": "n/a"}
        out += [f"| {n} | {mark.get(v, v)} | {d} |" for n, v, d in sc]
    said = metrics.get("fusion_warnings") or []
    if said:
        out += ["", f"The fusion's warnings ({len(said)}):", ""] + [f"- {w}" for w in said]
    if checks:
        out += ["", "| threshold | value | result |", "|---|---|---|"]
        out += [
            f"| `{c.expr}` | {c.value:.4g} | {'❌ FAIL' if c.failed else '✅ ok'} |" for c in checks
        ]
    return "\n".join(out) + "\n"


def junit(checks: list[Check], metrics: dict | None = None) -> str:
    """A test case "report generated", one per χ² consistency verdict (NEES per solution, NIS
    per measurement: informative, they pass — gate on them with ``--fail-if``, e.g.
    ``fused.consistency.nees_in_band_fraction < 0.8``), one per solution's self-check (a
    failure for the fused solution's failed check: the log's result is wrong or unproven;
    the comparison solutions' verdicts as output), and one per threshold."""
    q = {chr(34): "&quot;"}
    cases = ['  <testcase classname="navtool.report" name="report generated"/>']
    for line in consistency_lines(metrics or {}):
        cases.append(
            f'  <testcase classname="navtool.consistency" name="{escape(line, q)}">'
            f"<system-out>{escape(line)}</system-out></testcase>"
        )
    fails = sum(c.failed for c in checks)
    # one case per solution's self-check; a failed one fails only for the solution the log
    # is judged by ("fused"): the others are for comparison (an unaided INS drifts)
    for name, verdict, detail in self_check_lines(metrics or {}):
        body = f"<system-out>{escape(detail)}</system-out>"
        if verdict == "fail" and name == "fused":
            fails += 1
            body = f'<failure message="{escape(detail, q)}">{escape(detail)}</failure>'
        elif verdict == "fail":
            note = "fail (not gated: a comparison solution): " + detail
            body = f"<system-out>{escape(note)}</system-out>"
        cases.append(
            f'  <testcase classname="navtool.self_check" name="{escape(name, q)}: {verdict}">'
            f"{body}</testcase>"
        )
    for c in checks:
        body = ""
        if c.failed:
            body = (
                f'<failure message="{escape(c.expr, q)}: value {c.value:.6g},'
                f' limit {c.limit:g}">{escape(c.metric)} = {c.value:.6g} '
                f"(fails if {escape(c.op)} {c.limit:g})</failure>"
            )
        cases.append(
            f'  <testcase classname="navtool.thresholds" name="{escape(c.expr, q)}">{body}'
            "</testcase>"
        )
    return (
        '<?xml version="1.0" encoding="UTF-8"?>\n'
        f'<testsuite name="navtool" tests="{len(cases)}" failures="{fails}">\n'
        + "\n".join(cases)
        + "\n</testsuite>\n"
    )


def html_report(metrics: dict, checks: list[Check], plots: dict[str, Path]) -> str:
    rows = table(metrics)
    t = "<table><tr>" + "".join(f"<th>{html.escape(c)}</th>" for c in rows[0]) + "</tr>"
    for r in rows[1:]:
        t += "<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in r) + "</tr>"
    t += "</table>"
    imgs = "".join(
        f'<h2>{html.escape(k.replace("_", " "))}</h2><img alt="{k}" src="data:image/png;base64,'
        f'{base64.b64encode(Path(p).read_bytes()).decode()}">'
        for k, p in plots.items()
    )
    ch = "".join(
        f"<li class='{'fail' if c.failed else 'ok'}'>{html.escape(c.expr)} — value "
        f"{c.value:.4g}: {'FAIL' if c.failed else 'ok'}</li>"
        for c in checks
    )
    cons = "".join(f"<li>{html.escape(c)}</li>" for c in consistency_lines(metrics))
    sc = "".join(
        f"<tr><td style='text-align:left'>{html.escape(n)}</td><td class="
        f"'{'fail' if v == 'fail' else 'ok'}'>{html.escape(v)}</td><td style='text-align:left'>"
        f"{html.escape(d)}</td></tr>"
        for n, v, d in self_check_lines(metrics)
    )
    sc = (
        f"<table><tr><th>solution</th><th>verdict</th><th>detail</th></tr>{sc}</table>"
        if sc
        else ""
    )
    outages = "".join(
        f"<li>{o['start_s']:.1f}–{o['end_s']:.1f} s: {html.escape(o.get('reason', ''))}</li>"
        for o in metrics.get("outages", [])
    )
    outages += outage_table(metrics)
    note = f"<p>Note: {html.escape(metrics['note'])}</p>" if metrics.get("note") else ""
    said = "".join(f"<li>{html.escape(w)}</li>" for w in metrics.get("fusion_warnings") or [])
    return f"""<!doctype html><html><head><meta charset="utf-8"><title>navtool report</title>
<style>body{{font-family:sans-serif;max-width:1000px;margin:auto}}table{{border-collapse:collapse}}
td,th{{border:1px solid #ccc;padding:3px 8px;text-align:right}}.fail{{color:#b00}}.ok{{color:#070}}
img{{max-width:100%}}.wide{{overflow-x:auto}}</style></head><body><h1>navtool report</h1>
<p>Input: <code>{html.escape(str(metrics.get("input", "?")))}</code>
({html.escape(str(metrics.get("fused_by", "")))}); alignment:
{html.escape(str(metrics.get("alignment", "none")))}</p>
<p>Reference: <b>{html.escape(str(metrics.get("reference")))}</b></p>
<p>Time base: {html.escape(str(metrics.get("time_base", "imu")))}</p>{note}{t}
<h2>Self-checks against the inputs</h2>{sc or "<p>none recorded</p>"}
<h2>Consistency (χ² tests)</h2><ul>{cons or "<li>no covariance to test</li>"}</ul>
<h2>GNSS outages</h2><ul>{outages or "<li>none</li>"}</ul>
<h2>The fusion's warnings</h2><ul>{said or "<li>none</li>"}</ul>
<h2>Thresholds</h2><ul>{ch or "<li>none given</li>"}</ul>{imgs}
<p><small>metrics_version {metrics.get("metrics_version")}</small></p></body></html>"""


def outage_table(metrics: dict) -> str:
    """Per GNSS outage: duration, distance, and per solution the error at its end, the
    largest error and the drift (largest error / distance)."""
    sols = [n for n in ("fused", "filter", "thesis") if n in metrics]  # fits 800 px
    lists = {n: (metrics[n].get("outage") or {}).get("list") or [] for n in sols}
    base = lists.get("fused") or []
    if not base:
        return ""
    head = "<tr><th>outage</th><th>start s</th><th>duration s</th><th>distance m</th>"
    head += "".join(
        f"<th>{html.escape(n)} end m</th><th>{html.escape(n)} max m</th>"
        f"<th>{html.escape(n)} drift %</th>"
        for n in sols
    )
    rows = ""
    for i, o in enumerate(base):
        rows += (
            f"<tr><td>{i + 1}</td><td>{o['start_s']:.1f}</td><td>{o['duration_s']:.1f}</td>"
            f"<td>{o['distance_m']:.0f}</td>"
        )
        for n in sols:
            q = lists[n][i] if i < len(lists[n]) else {}

            def f(k, spec=".2f", q=q):
                v = q.get(k)
                return "–" if v is None else format(v, spec)

            rows += f"<td>{f('end_error_m')}</td><td>{f('max_error_m')}</td>"
            rows += f"<td>{f('drift_pct', '.3g')}</td>"
        rows += "</tr>"
    return f'</ul><div class="wide"><table>{head}</tr>{rows}</table></div><ul>'


def metrics_json(metrics: dict) -> str:
    return json.dumps(metrics, indent=2, default=float)
