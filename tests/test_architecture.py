"""Layering: the numerical packages load no file-format or plotting library, and the CLI's
help stays instant (heavy imports deferred)."""

import subprocess
import sys


def _loaded(stmt: str) -> set[str]:
    code = (
        f"import sys; {stmt}; "
        "print(','.join(m for m in ('rosbags', 'mcap', 'matplotlib') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return {m for m in out.stdout.strip().split(",") if m}


def test_nav_and_calib_load_no_io_or_plotting():
    assert _loaded("import navtool.nav, navtool.calib, navtool.calib.run, navtool.sim") == set()


def test_cli_help_loads_no_heavy_modules():
    assert _loaded("import navtool.cli") == set()


def test_dependencies_point_one_way():
    """calib may use nav (the odometer calibration runs the fusion), never the reverse; the
    numerical packages never import the CLI or the report."""
    import ast
    from pathlib import Path

    root = Path(__file__).parents[1] / "navtool"
    rules = {
        "nav": ("navtool.calib", "navtool.report", "navtool.cli", "navtool.batch"),
        "calib": ("navtool.cli", "navtool.batch"),
        "io": ("navtool.batch", "navtool.cli"),
        "report": ("navtool.batch", "navtool.cli"),
    }
    bad = []
    for pkg, banned in rules.items():
        for f in (root / pkg).rglob("*.py"):
            for node in ast.walk(ast.parse(f.read_text())):
                names = []
                if isinstance(node, ast.ImportFrom) and node.module:
                    names = [node.module]
                elif isinstance(node, ast.Import):
                    names = [a.name for a in node.names]
                bad += [f"{f.name}: {n}" for n in names if n.startswith(banned)]
    assert not bad, bad


def test_scipy_loads_without_numpys_unused_submodules():
    # navtool._lean_scipy: scipy's array-API clone of numpy made without importing f2py,
    # testing, ma… (0.13-0.2 s per command), every numpy name still reachable through it,
    # numpy's own namespace restored
    code = (
        "import sys, numpy as np; n = len(np.__all__); import navtool, scipy.spatial.transform; "
        "import scipy._lib.array_api_compat.numpy as xp; "
        "lazy = [m for m in ('numpy.f2py', 'numpy.testing', 'numpy.ma') if m in sys.modules]; "
        "print(lazy, len(np.__all__) == n, xp.ma is np.ma, xp.asarray is not None)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["[]", "True", "True", "True"]


def test_no_import_cycle_at_module_level():
    """No two navtool modules import each other (directly or around a loop) when they are
    imported: the command modules share their options through ``cli_common``. (Imports inside
    functions, made on first use to keep start-up light, are not import-time cycles.)"""
    import ast
    from pathlib import Path

    root = Path(__file__).parents[1] / "navtool"
    mods = {}
    for f in root.rglob("*.py"):
        parts = f.relative_to(root.parent).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        mods[name] = f

    def targets(cur, node):
        if isinstance(node, ast.ImportFrom):
            base = cur.split(".") if mods[cur].name == "__init__.py" else cur.split(".")[:-1]
            if node.level:
                mod = ".".join(base[: len(base) - node.level + 1] + [node.module or ""]).strip(".")
            else:
                mod = node.module or ""
            cands = [mod] + [f"{mod}.{a.name}" for a in node.names]
        else:
            cands = [a.name for a in node.names]
        return {c for c in cands if c in mods and c != cur}

    graph = {}
    for m, f in mods.items():
        body = ast.parse(f.read_text()).body
        nodes = [
            n
            for top in body
            if not isinstance(top, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef))
            for n in ast.walk(top)
        ]
        graph[m] = set().union(
            *(targets(m, n) for n in nodes if isinstance(n, (ast.Import, ast.ImportFrom)))
        )

    # Tarjan's strongly connected components: any with more than one module is a cycle
    index, low, stack, on, comps = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                comps.append(sorted(comp))

    for v in graph:
        if v not in index:
            visit(v)
    assert not comps, comps


def test_the_generated_reference_is_current():
    """docs/reference.md is generated from the code's schema; a key added, removed or
    re-documented without regenerating it fails here (``python -m navtool.reference_doc >
    docs/reference.md``)."""
    from pathlib import Path

    from navtool.reference_doc import render

    doc = Path(__file__).parents[1] / "docs" / "reference.md"
    assert doc.read_text() == render() + "\n"
    for key in ("time_base", "kind", "gnss_vertical_sigma_m", "counts:SCALE", "gps_week"):
        assert key in doc.read_text(), key
