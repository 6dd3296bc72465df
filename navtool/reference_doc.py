"""The configuration and mapping reference, generated from the code's own schema so it cannot
drift: ``python -m navtool.reference_doc > docs/reference.md`` (a test compares the file
with a fresh run).

Sources: the ``FuseConfig`` dataclasses (every key, its type and default; the comment of
``navtool/nav/config.py``'s documented example where it has one), the mapping's sections
and ``[units]`` keys (``navtool.io.mapping``), the canonical fields of ``[fields.STREAM]``
(``navtool.io.fields``), the unit names (``navtool.io.units``) and the CSV/CAN readers'
documented keys (their module docstrings).
"""

from __future__ import annotations

import re
from dataclasses import MISSING, fields


def _comments(doc: str) -> dict[tuple[str, str], str]:
    """(section, key) → the comment of ``key = value  # comment`` lines in a docstring's
    TOML example (continuation lines of a comment joined)."""
    out: dict[tuple[str, str], str] = {}
    section, last = "", None
    for line in doc.splitlines():
        s = line.strip()
        m = re.match(r"^\[([\w.]+)\]", s)
        if m:
            section, last = m.group(1), None
            continue
        m = re.match(r"^(\w+)\s*=\s*[^#]*?(?:#\s*(.*))?$", s)
        if m:
            last = (section, m.group(1))
            out[last] = (m.group(2) or "").strip()
            continue
        if s.startswith("#") and last is not None:
            out[last] = (out[last] + " " + s.lstrip("# ").strip()).strip()
        else:
            last = None
    return out


def _default(f) -> str:
    if f.default is not MISSING:
        v = f.default
    elif f.default_factory is not MISSING:  # type: ignore[misc]
        v = f.default_factory()  # type: ignore[misc]
    else:
        return "(required)"
    if isinstance(v, float):
        return f"{v:.6g}"
    if isinstance(v, str):
        return f'"{v}"'
    if isinstance(v, tuple):
        return "[" + ", ".join(f"{x:g}" if isinstance(x, float) else str(x) for x in v) + "]"
    return str(v).lower() if isinstance(v, bool) else str(v)


def render() -> str:
    from navtool.io import fields as fld
    from navtool.io import mapping as mp
    from navtool.io import units
    from navtool.io.readers import can_read, csv_read
    from navtool.nav import config as cfgmod

    notes = _comments(cfgmod.__doc__ or "")
    out = [
        "# navtool configuration and mapping reference",
        "",
        "Generated from the code (`python -m navtool.reference_doc > docs/reference.md`); "
        "every key navtool accepts is here, and any other key is an error naming the valid ones.",
        "",
        "## Vehicle/filter configuration (`--config FILE.toml`)",
        "",
    ]
    for sect, klass in (
        ("vehicle", cfgmod.VehicleConfig),
        ("noise", cfgmod.NoiseConfig),
        ("filter", cfgmod.FilterConfig),
    ):
        out += [f"### `[{sect}]`", "", "| key | type | default | meaning |", "|---|---|---|---|"]
        for f in fields(klass):
            t = str(f.type).replace("|", "or")
            note = notes.get((sect, f.name), "").replace("|", "/")
            out.append(f"| `{f.name}` | {t} | `{_default(f)}` | {note} |")
        out.append("")
    out += [
        "## Mapping files (`--mapping FILE.toml`)",
        "",
        "Sections: "
        + ", ".join(f"`{s}`" for s in ("time", "topics", "fields", "units", "axes", "csv", "can"))
        + ".",
        "",
        "Streams (`[topics]` keys, `--topic STREAM=TOPIC`): "
        + ", ".join(f"`{s}`" for s in mp.STREAMS)
        + '; a topic with or without its leading `/`; `""` or `none` switches a stream off.',
        "",
        "### `[units]`",
        "",
        "| key | quantity | units |",
        "|---|---|---|",
    ]
    for k, kind in mp.UNIT_KEYS.items():
        names = list(units._FACTORS[kind])
        if kind in units._COUNTS_PER:
            names.append(f"counts:SCALE (counts per {units._COUNTS_PER[kind]})")
        out.append(f"| `{k}` | {kind} | {', '.join(names)} |")
    out += ["", "### `[axes]`", "", "`imu`, `mag`: `flu` (REP-103, default) or `frd`.", ""]
    out += [
        "### `[fields.STREAM]` (custom message types)",
        "",
        "| stream | canonical fields |",
        "|---|---|",
    ]
    for s, ks in fld.KEYS.items():
        out.append(f"| `{s}` | {', '.join(f'`{k}`' for k in sorted(ks | fld.COMMON))} |")
    out += [
        "",
        'Per topic: `[fields.STREAM."topic"]`. A field is an attribute path, three scalar paths, a '
        "constant, or a table `{ path(s) = ..., scale = ... }`.",
        "",
        "### `[csv]` (from `navtool/io/readers/csv_read.py`)",
        "",
        "```toml",
        _toml_block(csv_read.__doc__ or ""),
        "```",
        "",
        "### `[can]` (from `navtool/io/readers/can_read.py`)",
        "",
        "```toml",
        _toml_block(can_read.__doc__ or ""),
        "```",
        "",
    ]
    return "\n".join(out)


def _toml_block(doc: str) -> str:
    """The indented TOML examples of a reader's docstring, dedented and joined."""
    lines, keep = [], False
    for line in doc.splitlines():
        if line.startswith("    "):
            lines.append(line[4:])
            keep = True
        elif keep and not line.strip():
            lines.append("")
    return "\n".join(lines).strip()


if __name__ == "__main__":
    print(render())
