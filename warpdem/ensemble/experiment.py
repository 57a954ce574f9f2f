"""Seed sets of the uniaxial tests against the experiment: the peak stress of every seed, its mean ± sample
sd per (preset, test), and the experiment's peak where the run's summary carries one (``summary.json``'s
``experiment`` key: only Group CA compression has a measured curve in docs/spec.md §9), drawn as error
bars beside the experiment (docs/validation.md, "Seed scatter").

The input is ``warpdem run``'s summary.json files, or copies of them (docs/results/seeds_cpu_scale05/).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

from ..validation import ValidationError
from .aggregate import metric_stats

#: Panel order of the figure: compression and tension peaks differ tenfold, so each test has its own axis.
TESTS = ("compression", "tension")


@dataclass
class PeakSet:
    """The seeds of one preset and test: their peak stresses [MPa], mean ± sample sd [MPa], and the
    experiment's peak stress [MPa] (``None`` where the summaries carry none)."""

    preset: str
    test: str
    seeds: list = field(default_factory=list)
    peaks_mpa: list = field(default_factory=list)
    experiment_mpa: float | None = None
    left_out: dict = field(default_factory=dict)  # {seed: status} of runs that did not finish with a peak

    @property
    def stats(self) -> dict:
        """mean, sd (n − 1), rel_sd and n of the peaks (:func:`metric_stats`)."""
        return metric_stats(self.peaks_mpa)

    @property
    def mean_error(self) -> float | None:
        """(mean − experiment) / experiment, or ``None`` without an experiment or a mean."""
        mean = self.stats["mean"]
        if self.experiment_mpa is None or mean is None:
            return None
        return (mean - self.experiment_mpa) / self.experiment_mpa


def _experiment_peak(summary: dict) -> float | None:
    e = summary.get("experiment")
    return None if not e else float(e["peak_stress_mpa"])


def peak_sets(summaries: list[tuple[str, dict]]) -> list[PeakSet]:
    """Group ``(name, summary)`` pairs by (preset, test), ordered by test (:data:`TESTS`), then preset.

    A run counts when its status is ``finished`` and its ``peak_stress_mpa`` is a finite number;
    any other is listed in ``left_out``. A seed twice in one set (two runs of one specimen, e.g. under two
    timestep rules) or two different experiment values in one set is refused: the set would mean
    nothing."""
    sets: dict[tuple[str, str], PeakSet] = {}
    for name, s in summaries:
        for key in ("preset", "test", "seed"):
            if s.get(key) is None:
                raise ValidationError(f"{name}: summary has no '{key}' (a warpdem run summary.json needed)")
        if s["test"] not in TESTS:
            raise ValidationError(f"{name}: test '{s['test']}' is not one of {', '.join(TESTS)}")
        group = sets.setdefault((s["preset"], s["test"]), PeakSet(s["preset"], s["test"]))
        seed = int(s["seed"])
        if seed in group.seeds or seed in group.left_out:
            raise ValidationError(f"{name}: seed {seed} is already in the {s['preset']} {s['test']} set")
        peak = s.get("peak_stress_mpa")
        if s.get("status") != "finished" or not isinstance(peak, (int, float)) or not math.isfinite(peak):
            group.left_out[seed] = str(s.get("status"))
            continue
        experiment = _experiment_peak(s)
        if experiment is not None:
            if group.experiment_mpa is not None and experiment != group.experiment_mpa:
                raise ValidationError(
                    f"{name}: experiment peak {experiment} MPa differs from the set's "
                    f"{group.experiment_mpa} MPa"
                )
            group.experiment_mpa = experiment
        group.seeds.append(seed)
        group.peaks_mpa.append(float(peak))
    order = sorted(sets, key=lambda k: (TESTS.index(k[1]), k[0]))
    return [sets[k] for k in order]


def read_summaries(paths) -> list[tuple[str, dict]]:
    """``(file name, summary dict)`` of each JSON file in ``paths``, in the given order."""
    return [(Path(p).name, json.loads(Path(p).read_text())) for p in paths]


def plot_peaks(path, sets: list[PeakSet], title: str) -> None:
    """One panel per test: each seed's peak (dots), the mean ± sd (error bar) and the experiment's peak
    (a star, where known), with the mean's difference from the experiment in %."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tests = [t for t in TESTS if any(s.test == t for s in sets)]
    fig, axes = plt.subplots(1, len(tests), figsize=(3.2 * len(tests), 3.6), squeeze=False)
    for ax, test in zip(axes[0], tests, strict=True):
        group = [s for s in sets if s.test == test]
        shown_experiment = False
        for x, s in enumerate(group):
            st = s.stats
            n = len(s.peaks_mpa)
            # seeds spread a little sideways so that equal peaks stay visible
            offsets = [0.12 * (i - (n - 1) / 2) / max(n - 1, 1) for i in range(n)]
            ax.plot([x - 0.18 + o for o in offsets], s.peaks_mpa, "o", color="0.55", ms=4,
                    label="each seed" if x == 0 else None)  # fmt: skip
            if st["mean"] is not None:
                ax.errorbar(x, st["mean"], yerr=st["sd"] or 0.0, fmt="s", color="k", ms=5, capsize=4,
                            label="mean ± sd" if x == 0 else None)  # fmt: skip
            if s.experiment_mpa is not None:
                ax.plot(x + 0.18, s.experiment_mpa, "*", color="tab:red", ms=11,
                        label=None if shown_experiment else "experiment")  # fmt: skip
                shown_experiment = True
                # beside the star, which stands right of the mean
                ax.annotate(f"{100 * s.mean_error:+.1f} %", (x + 0.18, s.experiment_mpa), xytext=(8, -3),
                            textcoords="offset points", fontsize=7)  # fmt: skip
            elif st["mean"] is not None:
                ax.annotate("no experiment\nin the spec", (x, st["mean"]), xytext=(8, -6),
                            textcoords="offset points", fontsize=6.5, color="0.35")  # fmt: skip
        ax.set_xticks(range(len(group)))
        ax.set_xticklabels([f"{s.preset}\n{len(s.peaks_mpa)} seeds" for s in group], fontsize=8)
        ax.set_xlim(-0.6, len(group) - 0.4)
        top = max([p for s in group for p in s.peaks_mpa] + [s.experiment_mpa or 0.0 for s in group] + [1e-9])
        ax.set_ylim(0.0, 1.15 * top)
        ax.set_title(test, fontsize=9)
        ax.set_ylabel("peak stress (MPa)")
        ax.grid(axis="y", alpha=0.3)
        ax.legend(fontsize=7, loc="lower center")
    fig.suptitle(title, fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
