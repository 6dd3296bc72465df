"""Fleets of logs: ``navtool batch`` runs calibrate → fuse → report on each log of a spec,
in worker processes on a local pool or as Ray tasks, and writes one verdict for the lot.

``spec`` (what to run), ``runner`` (cache, workers, engines), ``worker`` (one log, in its
own process), ``summary`` (thresholds, baseline, JSON/Markdown/JUnit/HTML), ``fleet`` (all of
it as one call).

``navtool.batch(spec, out_dir, ...)`` is that call (``navtool.batch.fleet.batch``): the
package module itself is callable, as ``navtool.report`` is (see there why).
"""

import sys
import types

from navtool.batch.runner import run_batch
from navtool.batch.spec import LogJob, load_spec

__all__ = ["BatchResult", "LogJob", "batch", "load_spec", "run_batch"]


class _CallableModule(types.ModuleType):
    def __call__(self, *args, **kwargs):
        from navtool.batch.fleet import batch

        return batch(*args, **kwargs)


sys.modules[__name__].__class__ = _CallableModule


def __getattr__(name: str):
    if name in ("batch", "BatchResult"):
        from navtool.batch import fleet

        return getattr(fleet, name)
    raise AttributeError(f"module 'navtool.batch' has no attribute {name!r}")
