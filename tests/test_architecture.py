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
