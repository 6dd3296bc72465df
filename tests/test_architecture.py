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
