"""scipy imported without numpy's lazily loaded submodules it never uses.

Why: scipy (1.15 and later) vendors ``array_api_compat``, whose ``numpy`` namespace is a
clone of numpy made with ``from numpy import *`` and a ``getattr`` over ``dir(numpy)``. With
numpy 2, whose ``f2py``, ``testing``, ``ma``, ``random``, ``polynomial``… load on first
access, that clone imports all of them: 0.13-0.2 s on this machine, paid by every navtool
command (any scipy import gets there, ``scipy.spatial.transform`` included), for modules
neither navtool nor the array API use. Here the clone is made from what numpy has loaded
so far, and the rest stays reachable through a module ``__getattr__`` (PEP 562) that
defers to numpy, so ``xp.random`` and the like still work, loaded when first used.

Installed by ``navtool/__init__`` as an import hook for that one module: nothing is imported
ahead of time, and when scipy's layout differs (no such module, another loader) the hook
steps aside and scipy imports as usual.
"""

from __future__ import annotations

import importlib.abc
import importlib.machinery
import sys

TARGET = "scipy._lib.array_api_compat.numpy"


class _LeanClone(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path, target=None):
        if name != TARGET:
            return None
        spec = importlib.machinery.PathFinder.find_spec(name, path)
        loader = getattr(spec, "loader", None)
        if loader is None or not hasattr(loader, "exec_module"):
            return None
        spec.loader = _Loader(loader)
        return spec


class _Loader(importlib.abc.Loader):
    def __init__(self, inner):
        self.inner = inner

    def create_module(self, spec):
        return self.inner.create_module(spec)

    def exec_module(self, module) -> None:
        import numpy as np

        ns = np.__dict__
        saved_all, saved_dir = ns.get("__all__"), ns.get("__dir__")
        try:
            if saved_all is not None:
                ns["__all__"] = [n for n in saved_all if n in ns]
            ns["__dir__"] = lambda: list(ns)
            self.inner.exec_module(module)
        finally:
            if saved_all is not None:
                ns["__all__"] = saved_all
            if saved_dir is None:
                ns.pop("__dir__", None)
            else:
                ns["__dir__"] = saved_dir
        if "__getattr__" not in module.__dict__:
            module.__getattr__ = lambda attr: getattr(np, attr)


def install() -> None:
    """Put the hook first on ``sys.meta_path`` (once; a no-op once scipy is imported)."""
    if TARGET in sys.modules or any(isinstance(f, _LeanClone) for f in sys.meta_path):
        return
    sys.meta_path.insert(0, _LeanClone())
