"""Ensembles of loading tests (issue 18): N specimen seeds (optionally × a parameter grid) of one test
(concrete or mortar),
each member a resumable ``warpdem run`` in its own folder, on local processes or a Dask cluster, with
mean ± sd, the per-member table and all curves (docs/ensemble.md).

* :mod:`.spec`: :class:`EnsembleSpec` and its :class:`Member` runs;
* :mod:`.member`: one member in a process of its own (resume, lock, attempts record);
* :mod:`.runner`: :func:`run_ensemble` (local workers or Dask), :func:`run_members` (the members of
  several specs at once: the calibrator's three mortar tests) and :func:`evaluate` (one parameter
  point, for a calibration loop);
* :mod:`.aggregate`: statistics, table, ensemble.json / ensemble.csv, the curves figure;
* :mod:`.experiment`: seed sets of summary.json files per preset and test, their peaks against the
  experiment, and that figure;
* :mod:`.cli`: ``warpdem ensemble``.
"""

from .aggregate import METRICS, PointStats, metric_stats, summarise
from .member import MemberError, MemberResult
from .runner import EnsembleResult, Task, default_workers, evaluate, run_ensemble, run_members
from .spec import EnsembleSpec, Member, parse_seeds

__all__ = [
    "METRICS",
    "EnsembleResult",
    "EnsembleSpec",
    "Member",
    "MemberError",
    "MemberResult",
    "PointStats",
    "Task",
    "default_workers",
    "evaluate",
    "metric_stats",
    "parse_seeds",
    "run_ensemble",
    "run_members",
    "summarise",
]
