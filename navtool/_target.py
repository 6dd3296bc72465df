"""The code-generation target of navtool's shipped numba kernels (see ``navtool.jit``).

Set from ``navtool/__init__`` before numba is imported, because numba reads its target once
and the target is part of every cached kernel's key. No heavy imports here.
"""

from __future__ import annotations

import os
import platform
import sys

BASELINE_CPU = "generic"
BASELINE_FEATURES = "+64bit,+cmov,+cx8,+fxsr,+mmx,+sse,+sse2"
X86 = platform.machine().lower() in ("x86_64", "amd64")


def use_baseline() -> bool:
    """True where the shipped kernels apply (x86-64) and the user did not ask for a native
    build (``NAVTOOL_NATIVE_JIT=1``)."""
    return X86 and not os.environ.get("NAVTOOL_NATIVE_JIT")


def set_baseline_target() -> None:
    """Default numba's target to the baseline (an explicit NUMBA_CPU_NAME/FEATURES wins; too
    late once numba is imported: then the kernels compile as usual)."""
    if use_baseline() and "numba" not in sys.modules:
        os.environ.setdefault("NUMBA_CPU_NAME", BASELINE_CPU)
        os.environ.setdefault("NUMBA_CPU_FEATURES", BASELINE_FEATURES)
