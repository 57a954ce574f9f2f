"""The calibrator: fit bond parameters so that the modelled mortar tests match the measured mortar
strengths (issue 17; docs/calibration.md).

* Targets: σ_t, σ_c and c of the mortar group (:data:`~warpdem.specimen.mortar.MORTAR_TARGETS_MPA`),
  from the peaks of ``mortar-tension``, ``mortar-compression`` and ``mortar-shear``
  (:func:`~warpdem.loading.mortar.run_mortar_test`).
* Parameters: any of ``bond_radius_multiplier`` (λ̄) and the strength factors ``tensile``,
  ``compressive``, ``cohesion`` (:class:`~warpdem.calibration.Calibration`), fitted in log space
  (they are positive and the strengths respond multiplicatively).
* Residuals: r_k = ln(mean over seeds of the model's peak / target), one per test; objective
  J = mean r_k² (so sqrt(J) is the RMS relative miss, to first order). Every evaluation uses the **same
  seed set** (common random numbers): the specimens do not change between parameter sets, so the
  objective is a deterministic function of the parameters and its seed noise does not enter the steps.
* Optimisers: ``broyden`` (default) — a quasi-Newton root finder on the residual vector: a prior
  Jacobian (each macro strength proportional to its own bond strength, ∂r/∂ln f = 1 on the diagonal, and
  ∝ λ̄² for all three), least-squares steps capped at a factor 3 per iteration, and Broyden's rank-one
  update from each new evaluation; a step that raises J is not taken. One evaluation per iteration:
  an evaluation costs minutes (3 tests x seeds), which rules out the tens of evaluations of a simplex
  search. ``nelder-mead`` — scipy.optimize.minimize(method="Nelder-Mead") on J, for comparison.

:func:`evaluate` is the one place that runs the seeds: each evaluation is three ensembles
(:mod:`warpdem.ensemble`), one per mortar test over the seed set, whose members run together on local
processes (``workers``) or on a Dask cluster (``scheduler``), each resumable in its own folder.
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from pathlib import Path

import numpy as np

from .calibration import STRENGTH_KEYS, Calibration, load_calibration, save_calibration
from .ensemble.member import FINAL
from .solver import SolverOptions
from .specimen.mortar import MORTAR_GROUPS, MORTAR_ONLY_SURPLUS, MORTAR_TARGETS_MPA
from .validation import ValidationError, require_range

__all__ = [
    "DEFAULT_PARAMS",
    "PARAM_NAMES",
    "TESTS",
    "CalibrationSetup",
    "calibrate",
    "evaluate",
    "objective",
    "print_fit",
    "residuals",
]

#: Fittable parameters: λ̄ and the three strength factors.
PARAM_NAMES = ("bond_radius_multiplier",) + STRENGTH_KEYS
#: What ``warpdem calibrate`` fits by default (λ̄ stays concrete-CA's; docs/calibration.md says why).
DEFAULT_PARAMS = STRENGTH_KEYS
#: The three mortar tests, in residual order.
TESTS = ("tension", "compression", "shear")
#: The test whose peak each strength factor sets first (the prior Jacobian's diagonal).
_OWN_TEST = {"tensile": "tension", "compressive": "compression", "cohesion": "shear"}
#: Largest change of a parameter in one step: x 3 or / 3.
MAX_LOG_STEP = math.log(3.0)


@dataclasses.dataclass(frozen=True)
class CalibrationSetup:
    """What one calibration runs: mortar group, specimen scale, platen speed factor, seeds, parameters.

    Attributes:
        mortar: "MA" or "MB". scale: specimen scale in (0, 1]. rate_factor: platen speed factor > 0.
        seeds: specimen seeds (>= 1 of them), the same for every evaluation.
        params: fitted names of :data:`PARAM_NAMES`.
        device: Warp device. workers: local member processes at a time (>= 1; ``None``: one per core on
            the CPU, :data:`~warpdem.ensemble.runner.GPU_MEMBERS_AT_ONCE` on CUDA).
        scheduler: a Dask scheduler address (``tcp://host:8786``) or ``distributed.Client``: the runs go
            there instead of to local processes (not part of any run's identity).
        max_steps: cap on the loading steps of each run (``None``: the tests' own stop rule).
        stop_strain_factor: a run stops at this multiple of its peak strain once past the peak (the fit
            needs only the peak; the tests' own 3 x would triple the cost of the shear test).
        solver: :class:`~warpdem.solver.SolverOptions` fields of every run (e.g. ``{"timestep":
            "frequency", "safety": 0.5}``); empty: the solver's defaults. Part of each run's identity.
    """

    mortar: str = "MA"
    scale: float = 0.5
    rate_factor: float = 20.0
    seeds: tuple = (0, 1)
    params: tuple = DEFAULT_PARAMS
    device: str = "cpu"
    workers: int | None = None
    scheduler: object = None
    max_steps: int | None = None
    stop_strain_factor: float = 1.25
    solver: dict = dataclasses.field(default_factory=dict)

    def __post_init__(self):
        if self.mortar not in MORTAR_GROUPS:
            raise ValidationError(f"mortar = {self.mortar!r}; allowed: {', '.join(MORTAR_GROUPS)}")
        require_range("scale", self.scale, 0.0, 1.0, low_inclusive=False)
        require_range("rate_factor", self.rate_factor, 0.0, low_inclusive=False)
        if len(self.seeds) == 0:
            raise ValidationError("seeds = (); allowed: one or more integer seeds")
        bad = [p for p in self.params if p not in PARAM_NAMES]
        if bad or not self.params or len(set(self.params)) != len(self.params):
            raise ValidationError(f"params = {self.params!r}; allowed: distinct names of {list(PARAM_NAMES)}")
        if self.workers is not None:
            require_range("workers", self.workers, 1)
        if self.workers is not None and self.scheduler is not None:
            raise ValidationError(
                "workers applies to local runs; with a scheduler the cluster's workers run them"
            )
        if self.max_steps is not None:
            require_range("max_steps", self.max_steps, 1)
        require_range("stop_strain_factor", self.stop_strain_factor, 1.0, low_inclusive=False)
        try:
            SolverOptions(**self.solver)
        except TypeError as exc:  # an unknown field
            raise ValidationError(f"solver = {self.solver!r}: {exc}") from None
        object.__setattr__(self, "solver", dict(self.solver))
        object.__setattr__(self, "seeds", tuple(int(s) for s in self.seeds))
        object.__setattr__(self, "params", tuple(self.params))

    @property
    def targets(self) -> np.ndarray:
        """Measured strengths [MPa] in :data:`TESTS` order."""
        return np.array([MORTAR_TARGETS_MPA[self.mortar][t] for t in TESTS])


def _values(cal: Calibration) -> dict:
    return {"bond_radius_multiplier": cal.bond_radius_multiplier, **cal.strength_factors}


def _with(cal: Calibration, params: tuple, x: np.ndarray, name: str) -> Calibration:
    """``cal`` with the fitted parameters set to exp(x)."""
    values = _values(cal)
    values.update({p: float(math.exp(v)) for p, v in zip(params, x, strict=True)})
    return Calibration(name, cal.group, values["bond_radius_multiplier"],
                       {k: values[k] for k in STRENGTH_KEYS}, dict(cal.info))  # fmt: skip


#: Each mortar run rewrites its results.h5 this often [s], so a run killed outright loses at most this much.
RUN_CHECKPOINT_SECONDS = 120.0


class RunInterrupted(Exception):
    """A mortar run stopped before it ended (a signal): its evaluation has no result, the run resumes."""


class RunFailed(RuntimeError):
    """A mortar run's process failed (an exception, a crash, a lost worker after its retries)."""


def peak_of(summary: dict) -> float:
    """The strength [MPa] a mortar run gives the fit: its peak stress; for a run that ``max_steps`` stopped
    before it peaked, its largest stress (a lower bound of the peak, so a cap that comes early
    under-predicts instead of counting as a huge miss). NaN otherwise (an unstable run, no stress at
    all): the residuals count that as a huge miss."""
    if summary.get("reached_peak"):
        peak = summary.get("peak_stress_mpa")
        return float(peak) if peak is not None else math.nan
    capped = str(summary.get("stop_reason", "")).startswith("max_steps")
    largest = summary.get("max_stress_mpa")
    if summary.get("status") == "finished" and capped and largest is not None:
        return float(largest)
    return math.nan


def evaluation_specs(calibration_file, setup: CalibrationSetup) -> dict:
    """The ensembles of one evaluation: {test: EnsembleSpec of ``mortar-<test>`` over ``setup.seeds``},
    every member with the calibration in ``calibration_file``. What a run depends on (the size, rate, step
    rule, the mortar fill, the calibration's values) is in its member's configuration, so a folder is
    resumed only by the run it was started for."""
    from .ensemble import EnsembleSpec

    loading = {"rate_factor": setup.rate_factor, "stop_strain_factor": setup.stop_strain_factor}
    if setup.max_steps is not None:
        loading["max_steps"] = setup.max_steps
    specimen = {"scale": setup.scale, "calibration": str(calibration_file),
                "mortar_surplus": MORTAR_ONLY_SURPLUS}  # fmt: skip
    return {
        t: EnsembleSpec(
            f"mortar-{t}",
            preset=setup.mortar,
            seeds=setup.seeds,
            specimen=specimen,
            loading=loading,
            solver=dict(setup.solver),
            device=setup.device,
            usd=False,
            checkpoint_minutes=RUN_CHECKPOINT_SECONDS / 60.0,
        )  # fmt: skip
        for t in TESTS
    }


#: The record of what a calibration in --out fits (:func:`check_setup`).
SETUP_FILE = "calibrate_setup.json"
#: CalibrationSetup fields that do not change any run's result, so a calibration may go on with others.
_SETUP_NOT_IDENTITY = ("workers", "scheduler", "device")


def check_setup(out: Path, setup: CalibrationSetup, method: str, start: Calibration) -> None:
    """Refuse (ValidationError naming the settings) to go on in ``out`` with another calibration than the
    one started there: another group, seed set, size, rate, step cap, stop rule, timestep rule, fitted
    parameters, optimiser or start values; else record this one in ``out/calibrate_setup.json``. The
    iterations, workers, scheduler and device may change (the device is no part of a run's identity:
    warpdem.ensemble)."""
    fields = [f.name for f in dataclasses.fields(setup) if f.name not in _SETUP_NOT_IDENTITY]
    mine = {name: getattr(setup, name) for name in fields}
    mine.update(method=method, start=_values(start))
    mine = json.loads(json.dumps(mine))  # tuples as lists: the form the file reads back in
    path = Path(out) / SETUP_FILE
    if path.exists():
        saved = json.loads(path.read_text())
        differ = [f"{k} {saved.get(k)!r} (the folder's) against {mine.get(k)!r}"
                  for k in sorted(set(saved) | set(mine)) if saved.get(k) != mine.get(k)]  # fmt: skip
        if differ:
            raise ValidationError(
                f"{out} holds a calibration of another setup: {'; '.join(differ)}; give another --out "
                "(or the folder's settings)"
            )
        return
    path.write_text(json.dumps(mine, indent=2))


def _same_values(a: Calibration, b: Calibration) -> bool:
    """The same λ̄ and strength factors to 1e-12 (an evaluation's values are recomputed from the stored
    peaks on every call; another machine's libm may differ in the last bit)."""
    va, vb = _values(a), _values(b)
    return (
        a.group == b.group
        and va.keys() == vb.keys()
        and all(math.isclose(va[k], vb[k], rel_tol=1e-12) for k in va)
    )


def _run_record(test: str, member) -> dict:
    """What the fit keeps of one finished member (:class:`~warpdem.ensemble.MemberResult`)."""
    s = member.summary or {}
    return {
        "test": test,
        "seed": member.seed,
        "peak_mpa": peak_of(s) if s else math.nan,
        "reached_peak": bool(s.get("reached_peak")),
        "peak_strain": s.get("peak_strain"),
        "status": member.status,
        "particles": s.get("particles"),
        "wall_seconds": s.get("wall_seconds"),
        "folder": str(member.folder),
        # the device of the attempt that finished it (not part of its identity: a resumed call may differ)
        "device": member.attempts[-1].get("device") if member.attempts else None,
    }


def evaluate(calibration: Calibration, *, setup: CalibrationSetup, out_root, on_run=None) -> list:
    """Run the three mortar tests for each seed with ``calibration``; returns per-seed results
    ``[{"seed", "tension", "compression", "shear" (peaks [MPa]), "runs": [...]}]`` in ``setup.seeds``
    order.

    The runs are the members of :func:`evaluation_specs` (``out_root/<test>/seed_<n>``; the calibration
    in ``out_root/calibration.json``), run together by :func:`warpdem.ensemble.runner.run_members`: on
    ``setup.workers`` local processes or on the Dask cluster of ``setup.scheduler``. Finished runs are
    reused, interrupted ones resume. ``on_run(run, done, total)`` is called as each run ends (``run``:
    the fit's record of it).

    Raises:
        RunInterrupted: a run was stopped by a signal (it resumes on the next call).
        RunFailed: a run's process failed (its member.log says why).
    """
    from .ensemble.runner import Task, run_members

    out_root = Path(out_root).resolve()  # member processes and Dask workers get the folders as text
    out_root.mkdir(parents=True, exist_ok=True)
    cal_file = out_root / "calibration.json"
    if not cal_file.exists():
        save_calibration(calibration, cal_file)
    elif not _same_values(load_calibration(cal_file), calibration):
        # The setup is the folder's (check_setup), so the optimiser has proposed other values than it did
        # there (another warpdem version?): its runs are not this evaluation's.
        raise ValidationError(
            f"{cal_file} holds this evaluation's runs at other values ({_values(load_calibration(cal_file))}"
            f" against {_values(calibration)}); give another --out"
        )
    specs = evaluation_specs(cal_file, setup)
    tasks = [Task(spec, m, out_root / t) for t, spec in specs.items() for m in spec.members()]
    test_of = {t.folder: t.spec.test.removeprefix("mortar-") for t in tasks}

    def progress(done, total, member):
        if on_run is not None:
            on_run(_run_record(test_of[member.folder], member), done, total)

    members = run_members(tasks, workers=setup.workers, scheduler=setup.scheduler, progress=progress)
    runs = [_run_record(test_of[m.folder], m) for m in members]
    for r, m in zip(runs, members, strict=True):
        if m.status == "interrupted":
            raise RunInterrupted(f"{r['test']} seed {r['seed']}: {m.stop_reason or 'interrupted'}")
        if m.status in FINAL:  # its result is there, whatever came after (a crash at exit, a lost worker)
            if m.error:
                print(f"warpdem calibrate: {r['test']} seed {r['seed']} ended {m.status}, then: {m.error}")
            continue
        raise RunFailed(f"{r['test']} seed {r['seed']} ({m.folder}): {m.error or m.status}; "
                        f"see {Path(m.folder) / 'member.log'}")  # fmt: skip
    out = []
    for s in setup.seeds:
        mine = [r for r in runs if r["seed"] == int(s)]
        row = {"seed": int(s), "runs": mine}
        row.update({r["test"]: r["peak_mpa"] for r in mine})
        out.append(row)
    return out


def residuals(per_seed: list, targets_mpa) -> dict:
    """Residuals r_k = ln(mean peak / target) per test, the means [MPa] and the seed scatter (sample
    standard deviation over the mean; 0 with one seed)."""
    peaks = np.array([[row[t] for t in TESTS] for row in per_seed], dtype=float)
    peaks = np.where(np.isfinite(peaks) & (peaks > 0), peaks, 1e-3)  # a run without a peak: a huge miss
    mean = peaks.mean(axis=0)
    scatter = peaks.std(axis=0, ddof=1) / mean if len(peaks) > 1 else np.zeros(len(TESTS))
    r = np.log(mean / np.asarray(targets_mpa, dtype=float))
    return {"r": r, "mean_mpa": mean, "scatter": scatter}


def objective(r) -> float:
    """J = mean of the squared log residuals."""
    return float(np.mean(np.square(r)))


def _prior_jacobian(params: tuple) -> np.ndarray:
    """∂r/∂x of the prior: macro strength ∝ own bond strength; ∝ λ̄² (bond area) for all three."""
    jac = np.zeros((len(TESTS), len(params)))
    for j, p in enumerate(params):
        if p == "bond_radius_multiplier":
            jac[:, j] = 2.0
        else:
            jac[TESTS.index(_OWN_TEST[p]), j] = 1.0
    return jac


def calibrate(
    setup: CalibrationSetup,
    out_dir,
    iterations: int = 6,
    start: Calibration | None = None,
    method: str = "broyden",
    progress: bool = False,
) -> dict:
    """Fit ``setup.params``; write ``calibration.json``, ``history.jsonl``, ``convergence.png`` into
    ``out_dir``; return the fit: ``history`` (one entry per evaluation), ``best``, file paths.

    ``progress``: a line per finished run and per evaluation on stdout."""
    require_range("iterations", iterations, 0)
    if method not in ("broyden", "nelder-mead"):
        raise ValidationError(f"method = {method!r}; allowed: broyden, nelder-mead")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    start = load_calibration(start if start is not None else "concrete-CA")
    start = Calibration(setup.mortar, MORTAR_GROUPS[setup.mortar],
                        start.bond_radius_multiplier, dict(start.strength_factors))  # fmt: skip
    targets = setup.targets
    params = setup.params
    values = _values(start)
    x0 = np.log([values[p] for p in params])
    # Before any file in --out changes: a folder of another calibration is refused, not overwritten.
    check_setup(out, setup, method, start)
    history: list = []
    history_file = out / "history.jsonl"
    history_file.write_text("")

    def write_best():
        """calibration.json of the best evaluation so far and the convergence plot (after every
        evaluation, so a calibration cut short keeps its best fit)."""
        best = min(history, key=lambda e: e["objective"])
        best_cal = _with(start, params, np.asarray(best["x"]), setup.mortar)
        from .loading.protocol import loading_solver_options

        solver = loading_solver_options(**setup.solver)  # as the members ran
        info = {
            "fitted_on": f"warpdem calibrate --mortar {setup.mortar}: mortar tension, compression and "
            f"short-beam shear at scale {setup.scale:g}, platen speed x {setup.rate_factor:g}, "
            f"timestep {solver.timestep} (safety {solver.safety:g}), "
            f"device {', '.join(best.get('devices') or [setup.device])}",
            "fitted_params": list(params),
            "method": method,
            "evaluations": len(history),
            "targets_mpa": dict(zip(TESTS, targets.tolist(), strict=True)),
            "results_mpa": best["mean_mpa"],
            "residuals": best["residuals"],
            "seed_scatter": best["scatter"],
            "objective": best["objective"],
            "seeds": list(setup.seeds),
            "scale": setup.scale,
            "rate_factor": setup.rate_factor,
            "solver": dict(setup.solver),
            "date": time.strftime("%Y-%m-%d", time.gmtime()),
        }
        best_cal = dataclasses.replace(best_cal, info=info)
        cal_file = save_calibration(best_cal, out / "calibration.json")
        plot_convergence(history, out / "convergence.png", setup)
        return best_cal, cal_file

    def run_at(x, note: str) -> dict:
        k = len(history)
        cal = _with(start, params, x, setup.mortar)
        t0 = time.perf_counter()

        def on_run(run: dict, done: int, total: int):
            if progress:
                peak = "no peak" if not math.isfinite(run["peak_mpa"]) else f"{run['peak_mpa']:.2f} MPa"
                wall = f", {run['wall_seconds']:.0f} s" if run["wall_seconds"] is not None else ""
                print(f"[calibrate] eval {k}: {run['test']} seed {run['seed']}: {peak} ({run['status']}"
                      f"{wall}) [{done}/{total}]", flush=True)  # fmt: skip

        per_seed = evaluate(cal, setup=setup, out_root=out / "runs" / f"eval_{k:02d}", on_run=on_run)
        res = residuals(per_seed, targets)
        entry = {
            "evaluation": k,
            "note": note,
            "params": {p: float(math.exp(v)) for p, v in zip(params, x, strict=True)},
            "x": [float(v) for v in x],
            "per_seed": [{t: row[t] for t in ("seed",) + TESTS} for row in per_seed],
            "mean_mpa": dict(zip(TESTS, res["mean_mpa"].tolist(), strict=True)),
            "residuals": dict(zip(TESTS, res["r"].tolist(), strict=True)),
            "scatter": dict(zip(TESTS, res["scatter"].tolist(), strict=True)),
            "objective": objective(res["r"]),
            "wall_seconds": time.perf_counter() - t0,
            "devices": sorted({r["device"] for row in per_seed for r in row["runs"] if r.get("device")}),
        }
        history.append(entry)
        with history_file.open("a") as f:
            f.write(json.dumps(entry) + "\n")
        write_best()
        if progress:
            miss = ", ".join(f"{t} {m:.2f} MPa ({100 * (math.exp(r) - 1):+.0f} %)"
                             for t, m, r in zip(TESTS, res["mean_mpa"], res["r"], strict=True))  # fmt: skip
            pv = ", ".join(f"{p} {v:.3f}" for p, v in entry["params"].items())
            print(f"[calibrate] eval {k} ({note}): {pv} -> {miss}; J {entry['objective']:.4f} "
                  f"({entry['wall_seconds']:.0f} s)", flush=True)  # fmt: skip
        return entry

    if method == "broyden":
        entry = run_at(x0, "start")
        x, r, best = x0.copy(), np.array([entry["residuals"][t] for t in TESTS]), entry
        jac = _prior_jacobian(params)
        for it in range(iterations):
            step = -np.linalg.lstsq(jac, r, rcond=None)[0]
            big = float(np.max(np.abs(step)))
            if big > MAX_LOG_STEP:
                step *= MAX_LOG_STEP / big
            entry = run_at(x + step, f"broyden {it + 1}")
            r_new = np.array([entry["residuals"][t] for t in TESTS])
            jac += np.outer(r_new - r - jac @ step, step) / float(step @ step)  # Broyden's "good" update
            if entry["objective"] < best["objective"]:
                x, r, best = x + step, r_new, entry
                entry["accepted"] = True
            else:
                entry["accepted"] = False
    else:
        from scipy.optimize import minimize

        def fun(x):
            return run_at(np.asarray(x), "nelder-mead")["objective"]

        simplex = np.vstack([x0] + [x0 + 0.3 * np.eye(len(params))[j] for j in range(len(params))])
        minimize(fun, x0, method="Nelder-Mead",
                 options={"maxfev": max(iterations, 1) + len(params) + 1,
                          "initial_simplex": simplex})  # fmt: skip
        best = min(history, key=lambda e: e["objective"])
    best_cal, cal_file = write_best()
    plot_file = out / "convergence.png"
    return {"history": history, "best": best, "calibration": best_cal, "calibration_file": cal_file,
            "history_file": history_file, "plot_file": plot_file, "setup": setup}  # fmt: skip


def plot_convergence(history: list, path, setup: CalibrationSetup) -> Path:
    """Objective and the three relative misses per evaluation (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    k = np.arange(len(history))
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10.5, 4.0))
    obj = [e["objective"] for e in history]
    ax1.semilogy(k, obj, "o-", color="k", label="J (each evaluation)")
    ax1.semilogy(k, np.minimum.accumulate(obj), "--", color="#d62728", label="best so far")
    ax1.set_xlabel("evaluation")
    ax1.set_ylabel("J = mean ln(model/target)²")
    ax1.grid(alpha=0.3, which="both")
    ax1.legend(fontsize=8)
    for t, c in zip(TESTS, ("#d62728", "#2ca02c", "#1f77b4"), strict=True):
        ratio = np.array([math.exp(e["residuals"][t]) for e in history])
        miss = 100.0 * (ratio - 1.0)
        err = 100.0 * ratio * np.array([e["scatter"][t] for e in history])  # std over seeds, same units
        ax2.errorbar(k, miss, yerr=err, fmt="o-", color=c, capsize=3, label=t)
    ax2.axhline(0.0, color="k", lw=0.8)
    ax2.set_xlabel("evaluation")
    ax2.set_ylabel("model vs measured (%)")
    ax2.set_title("mean over seeds; bars: ± std over seeds", fontsize=9)
    for ax in (ax1, ax2):
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax2.grid(alpha=0.3)
    ax2.legend(fontsize=8)
    fig.suptitle(f"warpdem calibrate --mortar {setup.mortar} (scale {setup.scale:g}, rate x "
                 f"{setup.rate_factor:g}, seeds {list(setup.seeds)})", fontsize=10)  # fmt: skip
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return Path(path)


def print_fit(fit: dict) -> str:
    """The fit as text: parameters, then per test the target, the mean, the residual and the scatter."""
    best, cal = fit["best"], fit["calibration"]
    lines = [
        f"calibration {cal.name} (group {cal.group}): best of {len(fit['history'])} evaluations "
        f"(evaluation {best['evaluation']}), J = {best['objective']:.4g} "
        f"(start {fit['history'][0]['objective']:.4g})",
        f"  bond_radius_multiplier {cal.bond_radius_multiplier:.4g}; strength factors "
        + ", ".join(f"{k} {v:.4g}" for k, v in cal.strength_factors.items()),
        f"  {'test':<12} {'target MPa':>10} {'model MPa':>10} {'miss %':>8} {'seed scatter %':>15}",
    ]
    for t in TESTS:
        target = MORTAR_TARGETS_MPA[fit["setup"].mortar][t]
        lines.append(
            f"  {t:<12} {target:>10.3g} {best['mean_mpa'][t]:>10.3f} "
            f"{100 * (math.exp(best['residuals'][t]) - 1):>+8.1f} {100 * best['scatter'][t]:>15.1f}"
        )
    seeds = ", ".join(
        f"seed {row['seed']}: " + " / ".join(f"{row[t]:.2f}" for t in TESTS) for row in best["per_seed"]
    )
    lines.append(f"  per seed (tension / compression / shear MPa): {seeds}")
    return "\n".join(lines)
