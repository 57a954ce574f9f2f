"""Run an ensemble's members on local processes or on a Dask distributed cluster, then aggregate.

Local (default): ``workers`` member processes at a time (each one thread). Default: one per core when
the members run on the CPU; :data:`GPU_MEMBERS_AT_ONCE` at a time on CUDA, where a 45k-particle
specimen alone leaves the GPU partly idle (docs/ensemble.md, "Local workers").

Dask (``scheduler``: an address such as ``tcp://host:8786``, or a ``distributed.Client``): one task per
member, submitted with ``pure=False`` (never deduplicated against an earlier submission) and
``retries=spec.retries`` (a failed member process is submitted again). A member whose worker is lost is
re-run by the scheduler on another worker (up to ``distributed.scheduler.allowed-failures`` times); in
both cases the new attempt resumes from the member's last results.h5. The ensemble folder must be on a
filesystem that every worker sees.
"""

from __future__ import annotations

import dataclasses
import os
import sys
import uuid
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path

from . import aggregate as agg
from .member import (
    FINAL,
    MemberError,
    MemberResult,
    check_config,
    clear_interrupt,
    interrupt_members,
    launch_member,
    read_record,
    result_of,
)
from .spec import EnsembleSpec, Member


@dataclass
class EnsembleResult:
    """The members (in the spec's order) and each grid point's statistics; see :mod:`.aggregate`."""

    spec: EnsembleSpec
    out_dir: Path
    members: list[MemberResult]
    points: list[agg.PointStats]

    def table(self) -> str:
        return agg.table(self.members, self.points)

    @property
    def complete(self) -> bool:
        """Every member finished."""
        return all(m.status == "finished" for m in self.members)


def _cpu_count() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


# Members at once on one GPU by default. Measured on an H200 (2026-12-21, full CA specimen, 45k
# particles): four tension runs at once finished 1.36x sooner than one after another in the bench
# (bench/concurrent_runs.py), about 1.17x in four whole paper-rate runs, about 1.3x for two compression runs.
GPU_MEMBERS_AT_ONCE = 4


def default_workers(spec: EnsembleSpec) -> int:
    """One member per core on the CPU; :data:`GPU_MEMBERS_AT_ONCE` on CUDA (module docstring)."""
    device = spec.device
    if device == "auto":
        import warp as wp

        wp.config.quiet = True
        wp.config.log_level = wp.LOG_WARNING  # Warp 1.x logs its start-up banner at INFO
        wp.init()
        device = "cuda" if wp.is_cuda_available() else "cpu"
    return _cpu_count() if device == "cpu" else GPU_MEMBERS_AT_ONCE


def _member_task(spec: EnsembleSpec, member: Member, root: str) -> MemberResult:
    """The Dask task of one member (module docstring). Runs in a worker thread; the simulation runs in a
    process of its own (:func:`~.member.launch_member`)."""
    result = launch_member(spec, member, root)
    if result.status == "interrupted":  # stopped by a signal on the worker's host: try again
        raise MemberError(f"{member.folder} was interrupted on its worker")
    return result


@dataclass(frozen=True)
class Task:
    """One member to run: its spec, the member and the folder its ``member.folder`` is relative to."""

    spec: EnsembleSpec
    member: Member
    root: Path

    @property
    def folder(self) -> Path:
        return self.root / self.member.folder


def _here(result: MemberResult, task: Task) -> MemberResult:
    """The result with its folder as this process names it (a Dask worker resolves the path itself, and a
    link there may name it otherwise)."""
    return dataclasses.replace(result, folder=task.folder)


def _run_local(tasks: list[Task], workers: int, on_done) -> dict:
    clear_interrupt()
    results = {}
    with ThreadPoolExecutor(max_workers=workers, thread_name_prefix="warpdem-member") as pool:
        futures = {pool.submit(launch_member, t.spec, t.member, t.root): t for t in tasks}
        try:
            for future in as_completed(futures):
                t = futures[future]
                try:
                    results[t.folder] = _here(future.result(), t)
                except MemberError as exc:
                    results[t.folder] = result_of(t.member, t.root, error=str(exc))
                on_done(results[t.folder])
        except KeyboardInterrupt:
            # Each running member gets one SIGINT (each runs in a process group of its own), writes its
            # results.h5 and stops; wait for them (the pool's threads start no queued member after the
            # cancel).
            print(
                "warpdem: interrupted; waiting for the running members to save their results.h5 ...",
                file=sys.stderr,
            )
            pool.shutdown(wait=False, cancel_futures=True)
            interrupt_members()
            pool.shutdown(wait=True)
            raise
    return results


def _run_dask(tasks: list[Task], scheduler, on_done) -> dict:
    try:
        from distributed import Client
        from distributed import as_completed as dask_completed
    except ImportError:
        raise ImportError(
            "warpdem ensemble --scheduler needs Dask distributed: pip install 'warpdem[cluster]'"
        ) from None
    client = scheduler if isinstance(scheduler, Client) else Client(scheduler)
    try:
        futures = {}
        for t in tasks:
            # A readable key, unique per submission: Dask treats equal keys as one task.
            name = f"{t.root.name}/{t.member.folder}".replace("/", "-")
            key = f"warpdem-member-{name}-{uuid.uuid4().hex[:8]}"
            f = client.submit(_member_task, t.spec, t.member, str(t.root), key=key, pure=False,
                              retries=t.spec.retries)  # fmt: skip
            futures[f] = t
        results = {}
        for future in dask_completed(list(futures)):
            t = futures[future]
            try:
                results[t.folder] = _here(future.result(), t)
            except Exception as exc:  # MemberError after the retries, KilledWorker, ...
                results[t.folder] = result_of(t.member, t.root, error=f"{type(exc).__name__}: {exc}")
            on_done(results[t.folder])
        return results
    finally:
        if client is not scheduler:
            client.close()


def _check_workers(workers, scheduler) -> None:
    from ..validation import ValidationError

    if workers is not None and scheduler is not None:
        raise ValidationError(
            "workers applies to local runs; with a scheduler the cluster's workers run them"
        )
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 1):
        raise ValidationError(f"workers = {workers!r} is out of range; allowed: an integer >= 1")


def run_members(tasks: list[Task], workers: int | None = None, scheduler=None, progress=None) -> list:
    """Run (or resume) the members of ``tasks``, of one spec or several (the calibrator runs its three
    mortar tests' seeds at once); return their :class:`~.member.MemberResult` in ``tasks`` order.

    Finished members are not run again; interrupted or killed ones resume from their results.h5. Before
    anything runs, a folder that holds another configuration's run stops them all.

    Args:
        tasks: :class:`Task` s; their roots are made absolute (member processes and Dask workers get
            them as text).
        workers: local member processes at a time (>= 1); default :func:`default_workers` of the first
            spec. Not with ``scheduler``.
        scheduler: a Dask scheduler address or ``distributed.Client``: submit the members there.
        progress: ``progress(done, total, member_result)`` after each member; ``None``: print a line.
    """
    _check_workers(workers, scheduler)
    tasks = [Task(t.spec, t.member, Path(t.root).resolve()) for t in tasks]
    total = len(tasks)
    results: dict[Path, MemberResult] = {}
    todo = []
    for t in tasks:
        check_config(t.folder, read_record(t.folder), t.member)
        r = result_of(t.member, t.root)
        if r.status in FINAL:
            results[t.folder] = r
        else:
            todo.append(t)
    state = {"done": len(results)}

    def on_done(result: MemberResult) -> None:
        state["done"] += 1
        if progress is not None:
            progress(state["done"], total, result)
        else:
            _print_progress(state["done"], total, result)

    if results and progress is None:
        print(f"warpdem ensemble: {len(results)} of {total} members already done")
    if todo:
        if scheduler is not None:
            results.update(_run_dask(todo, scheduler, on_done))
        else:
            n = min(workers or default_workers(todo[0].spec), len(todo))
            results.update(_run_local(todo, n, on_done))
    return [results[t.folder] for t in tasks]


def run_ensemble(
    spec: EnsembleSpec,
    out_dir,
    workers: int | None = None,
    scheduler=None,
    progress=None,
    curves: bool = True,
) -> EnsembleResult:
    """Run (or resume) every member of ``spec`` in ``out_dir`` and aggregate them.

    Finished members are not run again; interrupted or killed ones resume from their results.h5. Writes
    ``ensemble.json``, ``ensemble.csv`` and ``ensemble_curves.png`` into ``out_dir``.

    Args:
        spec: the ensemble.
        out_dir: its folder (members in ``out_dir/<member folder>``, see :class:`~.spec.Member`).
        workers, scheduler, progress: :func:`run_members`.
        curves: read the members' curves for the mean curve and the figure.
    """
    _check_workers(workers, scheduler)
    # Absolute: the members (and Dask workers, which must see the same path) get it as text.
    root = Path(out_dir).resolve()
    root.mkdir(parents=True, exist_ok=True)
    ordered = run_members([Task(spec, m, root) for m in spec.members()], workers, scheduler, progress)
    points = agg.aggregate(ordered, curves=curves)
    agg.write_json(root / "ensemble.json", spec.as_dict(), ordered, points)
    agg.write_csv(root / "ensemble.csv", ordered)
    if curves:
        title = (
            f"{spec.test}, {spec.as_dict()['preset'] if isinstance(spec.preset, str) else 'custom'}: "
            f"{len(spec.seeds)} seeds"
        )
        agg.plot_curves(root / "ensemble_curves.png", ordered, points, title)
    return EnsembleResult(spec, root, ordered, points)


def _print_progress(done: int, total: int, r: MemberResult) -> None:
    s = r.summary or {}
    peak = s.get("peak_stress_mpa")
    what = f"peak {peak:.3f} MPa" if isinstance(peak, float) else ""
    resumed = [a.get("resumed_from_step") for a in r.attempts if a.get("resumed_from_step")]
    extra = f", resumed from step {resumed[-1]}" if resumed else ""
    error = f": {r.error}" if r.error else ""
    print(f"[{done}/{total}] {r.name}: {r.status} {what}{extra}{error}", flush=True)


def evaluate(
    spec: EnsembleSpec, params: dict, out_dir, workers: int | None = None, scheduler=None, progress=None
) -> agg.PointStats:
    """The ensemble statistics of ``spec``'s seeds at one parameter point (for a calibration loop).

    ``params`` are build_specimen keywords, LoadingOptions or SolverOptions fields (as a grid's); they
    replace the spec's grid and its own values of them. The members run in
    ``out_dir/<point folder>/seed_<n>`` (a one-point grid), so evaluating a point twice reuses its
    finished members. Returns that point's
    :class:`~.aggregate.PointStats` (``metrics[name]["mean"|"sd"|"n"]``, the mean curve)."""
    import dataclasses

    point = dataclasses.replace(spec, grid={k: (v,) for k, v in params.items()})
    result = run_ensemble(point, out_dir, workers=workers, scheduler=scheduler, progress=progress)
    return result.points[0]
