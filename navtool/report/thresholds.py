"""``--fail-if`` thresholds: ``"METRIC OP NUMBER"`` over dotted metric names, e.g.
``"fused.outage.drift_pct.max > 2"``. A threshold *fails* when its expression is true."""

from __future__ import annotations

import operator
import re
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from navtool.errors import ConfigError

_OPS: dict[str, Callable[[float, float], bool]] = {
    ">": operator.gt,
    ">=": operator.ge,
    "<": operator.lt,
    "<=": operator.le,
    "==": operator.eq,
    "!=": operator.ne,
}
_EXPR = re.compile(
    r"^\s*([A-Za-z_][\w.\-]*)\s*(>=|<=|==|!=|>|<)\s*([-+]?[\d.]+(?:[eE][-+]?\d+)?)\s*$"
)


@dataclass
class Check:
    expr: str
    metric: str
    op: str
    limit: float
    value: float | None
    failed: bool


def lookup(metrics: dict, name: str):
    cur = metrics
    for part in name.split("."):
        if not isinstance(cur, dict) or part not in cur:
            return None
        cur = cur[part]
    return cur


def flatten(metrics: dict, prefix: str = "") -> dict[str, float]:
    out = {}
    for k, v in metrics.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(flatten(v, key + "."))
        elif isinstance(v, (int, float)) and not isinstance(v, bool):
            out[key] = float(v)
    return out


def parse(expr: str) -> tuple[str, str, float]:
    m = _EXPR.match(expr)
    if not m:
        raise ConfigError(
            f"--fail-if '{expr}': expected METRIC OP NUMBER, e.g. "
            '"fused.horizontal.rms_m > 1.5" (OP one of > >= < <= == !=)'
        )
    return m.group(1), m.group(2), float(m.group(3))


def evaluate(exprs: list[str], metrics: dict) -> list[Check]:
    parsed = [(e, *parse(e)) for e in exprs]  # all malformed ones fail before any runs
    checks = []
    for e, name, op, limit in parsed:
        v = lookup(metrics, name)
        if v is None or isinstance(v, dict):
            near = [k for k in flatten(metrics) if k.split(".")[0] == name.split(".")[0]][:8]
            raise ConfigError(
                f"--fail-if '{e}': no metric '{name}'"
                + (f"; e.g. {', '.join(near)}" if near else "")
            )
        v = float(v)
        checks.append(Check(e, name, op, limit, v, bool(_OPS[op](v, limit))))
    return checks


def check_cli(exprs: list[str], metrics: dict, echo: Callable[[str], None]) -> int:
    """Print each threshold's verdict; 0 when all hold, 1 when one fails."""
    checks = evaluate(exprs, metrics)
    for c in checks:
        echo(f"{'FAIL' if c.failed else 'ok  '} {c.expr}  (value {c.value:.6g})")
    return 1 if any(c.failed for c in checks) else 0


def baseline_checks(m: dict, baseline, pct: float) -> list[Check]:
    """A regression check per error figure (RMS, max, outage drift) against a previous
    metrics JSON: fails when the figure grew by more than ``pct`` percent."""
    import json

    from navtool.errors import ConfigError

    if baseline is None:
        return []
    try:
        old = flatten(json.loads(Path(baseline).read_text()))
    except (OSError, json.JSONDecodeError) as exc:
        raise ConfigError(f"--baseline {baseline}: cannot read metrics JSON ({exc})") from exc
    new = flatten(m)
    out = []
    for k, v in new.items():
        if (
            not (k.endswith(("rms_m", "max_m", "drift_pct.max", "drift_pct.median")))
            or k not in old
        ):
            continue
        limit = old[k] * (1 + pct / 100) + 1e-9
        out.append(
            Check(
                f"{k} regression ≤ {pct:g} % (baseline {old[k]:.4g})", k, ">", limit, v, v > limit
            )
        )
    return out
