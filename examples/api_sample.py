"""The sample drive through navtool's Python API (the README's "Python API" section): load,
fuse, check, write, report. Run from the repository: ``python examples/api_sample.py [OUT]``.
CI runs it (tests/test_api.py)."""

from __future__ import annotations

import sys
import warnings
from pathlib import Path

import navtool

out = Path(sys.argv[1] if len(sys.argv) > 1 else "out")
sample = Path(__file__).resolve().parent.parent / "sample_logs" / "drive.mcap"

with warnings.catch_warnings(record=True) as caught:  # NavtoolWarning: what may be wrong
    warnings.simplefilter("always", navtool.NavtoolWarning)
    rec = navtool.load([sample])
    res = navtool.fuse(rec)
for w in caught:
    print("warning:", w.message)
print("self-checks:", {k: v["verdict"] for k, v in res.checks.items()})
fused = res.write(out / "fused.mcap")
rep = navtool.report(fused)
h = rep.metrics["smoothed"]["horizontal"]
print(f"smoothed: horizontal RMS {h['rms_m']:.3f} m, max {h['max_m']:.3f} m")
for p in rep.write(out / "report"):
    print("wrote", p)

# a calibration from Python: the accelerometer's 12 parameters from the sample tumble
tumble = sample.parent / "tumble.mcap"
cal = navtool.calibrate("accel", navtool.load(tumble))
acc = cal.sections["accel"]
print(f"accel calibration: residual {acc['residual_rms_mps2']:.4f} m/s² ({acc['model']})")
print("wrote", cal.save(out / "calib.json"))
