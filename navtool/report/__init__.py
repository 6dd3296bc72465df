"""Metrics, plots and report writers for fused logs.

``navtool.report(path)`` is also the library call (``navtool.api.report``): the package is
named like the function the API promises, so the package module itself is callable (a
``ModuleType`` subclass whose call is ``navtool.api.report``). Without it the first import of
``navtool.report.metrics`` would shadow the function with this package.
"""

import sys
import types


class _CallableModule(types.ModuleType):
    def __call__(self, *args, **kwargs):
        from navtool.api import report

        return report(*args, **kwargs)


sys.modules[__name__].__class__ = _CallableModule
