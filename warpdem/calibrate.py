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

:func:`evaluate` is the one place that runs the seeds (serially, or in local processes with
``workers``); a parallel ensemble runner can replace it.
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from pathlib import Path

import numpy as np

from .calibration import STRENGTH_KEYS, Calibration, load_calibration, save_calibration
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
        device: Warp device. workers: local processes for the runs (1: serial).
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
    workers: int = 1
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
        require_range("workers", self.workers, 1)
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


#: Written into a run's folder once it has finished: the job and its result, so that a calibration run
#: again into the same --out reuses every finished run of the same job instead of repeating it.
DONE_FILE = "calibrate_run.json"
#: Written into a run's folder when it starts: an attempt of this job cut short (Ctrl-C, the end of a
#: device call) continues from its results.h5 instead of starting again.
JOB_FILE = "calibrate_job.json"
#: A run's results.h5 is rewritten this often [s], so an attempt killed outright loses at most this much.
RUN_CHECKPOINT_SECONDS = 120.0
#: Statuses that end a run for good; anything else (``interrupted``) is not a result.
FINAL_STATUSES = ("finished", "not quasi-static", "unstable")


class RunInterrupted(Exception):
    """A mortar run stopped before it ended (a signal): its evaluation has no result, the run resumes."""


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


def _read_record(path: Path) -> dict:
    try:
        return json.loads(path.read_text())
    except (FileNotFoundError, json.JSONDecodeError):
        return {}


def _one_run(job: dict) -> dict:
    """One mortar test (a top-level function, so a process pool can pickle it). A run that finished
    before with this very job (:data:`DONE_FILE`) is not repeated; one of this job cut short continues
    from its results.h5; a folder of another job starts afresh.

    Raises:
        RunInterrupted: the run stopped on a signal (its results.h5 is kept for the next attempt).
    """
    import shutil

    from .loading.mortar import finish_report, run_mortar_test
    from .loading.run import RESULTS_FILE, LoadingRun

    out = Path(job["out_dir"])
    record = _read_record(out / DONE_FILE)
    if record.get("job") == job:
        return record["result"]
    t0 = time.perf_counter()
    if _read_record(out / JOB_FILE).get("job") == job and (out / RESULTS_FILE).exists():
        run = LoadingRun.resume(out, device=job["device"], checkpoint_seconds=RUN_CHECKPOINT_SECONDS)
        run.run(progress=False)
        s = finish_report(out, report=False)
    else:
        if out.exists():  # a run of another job
            shutil.rmtree(out)
        out.mkdir(parents=True)
        (out / JOB_FILE).write_text(json.dumps({"job": job}))
        s = run_mortar_test(
            job["test"], job["mortar"], job["out_dir"], scale=job["scale"], seed=job["seed"],
            calibration=Calibration.from_dict(job["calibration"]), rate_factor=job["rate_factor"],
            device=job["device"], max_steps=job["max_steps"], report=False,
            checkpoint_seconds=RUN_CHECKPOINT_SECONDS, stop_strain_factor=job["stop_strain_factor"],
            solver_options=SolverOptions(**job.get("solver", {})),
        )  # fmt: skip
    if s["status"] not in FINAL_STATUSES:
        raise RunInterrupted(f"{job['test']} seed {job['seed']}: {s['status']} ({s.get('stop_reason', '')})")
    result = {
        "test": job["test"],
        "seed": job["seed"],
        "peak_mpa": peak_of(s),
        "reached_peak": bool(s.get("reached_peak")),
        "peak_strain": s["peak_strain"],
        "status": s["status"],
        "particles": s["particles"],
        "wall_seconds": time.perf_counter() - t0,
    }
    done = out / DONE_FILE
    tmp = done.with_suffix(".tmp")
    tmp.write_text(json.dumps({"job": job, "result": result}))
    tmp.replace(done)  # atomic: a run killed while writing leaves no half record
    return result


def evaluate(calibration: Calibration, seeds, workers: int = 1, *, setup: CalibrationSetup, out_root) -> list:
    """Run the three mortar tests for each seed with ``calibration``; returns per-seed results
    ``[{"seed", "tension", "compression", "shear" (peaks [MPa]), "runs": [...]}]`` in ``seeds`` order.

    ``workers`` > 1 runs the (test, seed) jobs in that many local processes (spawned, each with its own
    Warp); 1 runs them here, one after another.
    """
    jobs = [
        {"test": t, "seed": int(s), "mortar": setup.mortar, "scale": setup.scale,
         "rate_factor": setup.rate_factor, "device": setup.device, "max_steps": setup.max_steps,
         "calibration": calibration.to_dict(), "stop_strain_factor": setup.stop_strain_factor,
         "mortar_surplus": MORTAR_ONLY_SURPLUS, "out_dir": str(Path(out_root) / f"{t}_s{s}")}
        for s in seeds for t in TESTS
    ]  # fmt: skip
    for job in jobs:  # the solver options only where given: a job at the defaults is one job either way
        if setup.solver:
            job["solver"] = dict(setup.solver)
    if workers > 1:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor

        with ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn")) as pool:
            runs = list(pool.map(_one_run, jobs))
    else:
        runs = [_one_run(j) for j in jobs]
    out = []
    for s in seeds:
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
    ``out_dir``; return the fit: ``history`` (one entry per evaluation), ``best``, file paths."""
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
    history: list = []
    history_file = out / "history.jsonl"
    history_file.write_text("")

    def write_best():
        """calibration.json of the best evaluation so far and the convergence plot (after every
        evaluation, so a calibration cut short keeps its best fit)."""
        best = min(history, key=lambda e: e["objective"])
        best_cal = _with(start, params, np.asarray(best["x"]), setup.mortar)
        solver = SolverOptions(**setup.solver)
        info = {
            "fitted_on": f"warpdem calibrate --mortar {setup.mortar}: mortar tension, compression and "
            f"short-beam shear at scale {setup.scale:g}, platen speed x {setup.rate_factor:g}, "
            f"timestep {solver.timestep} (safety {solver.safety:g}), "
            f"device {setup.device}",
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
        per_seed = evaluate(
            cal, setup.seeds, setup.workers, setup=setup, out_root=out / "runs" / f"eval_{k:02d}"
        )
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
