"""Ensembles of loading tests (issue 18): N specimen seeds (optionally × a parameter grid) of one test,
each member a resumable ``warpdem run`` in its own folder, on local processes or a Dask cluster, with
mean ± sd, the per-member table and all curves (docs/ensemble.md).

* :mod:`.spec`: :class:`EnsembleSpec` and its :class:`Member` runs;
* :mod:`.member`: one member in a process of its own (resume, lock, attempts record);
* :mod:`.runner`: :func:`run_ensemble` (local workers or Dask) and :func:`evaluate` (one parameter
  point, for a calibration loop);
* :mod:`.aggregate`: statistics, table, ensemble.json / ensemble.csv, the curves figure;
* :mod:`.experiment`: seed sets of summary.json files per preset and test, their peaks against the
  experiment, and that figure;
* :mod:`.cli`: ``warpdem ensemble``.
"""

from .aggregate import METRICS, PointStats, metric_stats, summarise
from .member import MemberError, MemberResult
from .runner import EnsembleResult, default_workers, evaluate, run_ensemble
from .spec import EnsembleSpec, Member, parse_seeds

__all__ = [
    "METRICS",
    "EnsembleResult",
    "EnsembleSpec",
    "Member",
    "MemberError",
    "MemberResult",
    "PointStats",
    "default_workers",
    "evaluate",
    "metric_stats",
    "parse_seeds",
    "run_ensemble",
    "summarise",
]
