"""Fleets of logs: ``navtool batch`` runs calibrate → fuse → report on each log of a spec,
in worker processes on a local pool or as Ray tasks, and writes one verdict for the lot.

``spec`` (what to run), ``runner`` (cache, workers, engines), ``worker`` (one log, in its
own process), ``summary`` (thresholds, baseline, JSON/Markdown/JUnit/HTML).
"""

from navtool.batch.runner import run_batch
from navtool.batch.spec import LogJob, load_spec

__all__ = ["LogJob", "load_spec", "run_batch"]
