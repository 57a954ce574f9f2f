"""The benchmark scripts run from a clean clone at smoke sizes (issue 6: CPU smoke sizes in CI), and
their JSON lines show the scene specialisation: no bond code in a granular scene, no clump code in a
sphere-only one."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parent.parent / "bench"


def _run(script: str, *args: str) -> list[dict]:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(BENCH.parent), os.environ.get("PYTHONPATH", "")]))
    done = subprocess.run(
        [sys.executable, script, *args], cwd=BENCH, env=env, capture_output=True, text=True, timeout=600
    )
    assert done.returncode == 0, done.stderr[-2000:]
    return [json.loads(line) for line in done.stdout.splitlines() if line.startswith("{")]


@pytest.mark.parametrize("clump_fraction, clumps", [("0", False), ("0.1", True)])
def test_engine_bench_line_and_specialisation(clump_fraction, clumps):
    (line,) = _run("bench_engine.py", "--device", "cpu", "--bodies", "300", "--steps", "20", "--warmup", "10",
                   "--clump-fraction", clump_fraction)  # fmt: skip
    for key in ("device", "particles", "contacts", "precision", "us_per_step", "particle_steps_per_s"):
        assert key in line
    assert line["us_per_step"] > 0 and line["particle_steps_per_s"] > 0
    assert line["bond_code_loaded"] is False  # a granular scene compiles no bond code
    assert line["clump_code_loaded"] is clumps  # a sphere-only scene compiles no clump code


def test_bond_bench_line():
    (line,) = _run(
        "bench_bonds.py", "--device", "cpu", "--particles", "500", "--steps", "20", "--warmup", "10"
    )
    assert line["bonds"] > line["particles"] and line["us_per_step"] > 0
    assert line["bond_code_loaded"] is True


def test_loading_bench_and_accuracy_sweep_smoke(tmp_path):
    """bench_loading.py times the full model on a specimen file; accuracy_sweep.py runs a reference and a
    cheaper setting and reports the error against the reference (small specimen, fast rate)."""
    from test_specimen_build import SMALL

    from warpdem.record import save_checkpoint
    from warpdem.specimen.build import build_specimen

    result = build_specimen(SMALL, seed=3, template_cache=str(tmp_path / "templates"), progress=False)
    path = tmp_path / "small.h5"
    save_checkpoint(path, result.model, result.state)
    (line,) = _run("bench_loading.py", "--device", "cpu", "--specimen", str(path), "--steps", "400",
                   "--warmup", "200", "--measure-every", "200", "--profile")  # fmt: skip
    assert line["bench"] == "loading-tension" and line["bonds"] > 0 and line["us_per_step"] > 0
    assert line["steps"] == 400 and line["bond_code_loaded"] and line["clump_code_loaded"]
    # the timed part's measurements (at steps 400 and 600) and their own wall time, a part of the whole
    assert line["measurements"] == 2
    assert 0 < line["measure_seconds"] < line["us_per_step"] * line["steps"] * 1e-6
    # the per-kernel profile names the step's kernels, and no kernel takes more than a whole step
    profile = line["kernel_us_per_step"]
    assert any("update_bonds" in k for k in profile) and any("pair_contact_forces" in k for k in profile)
    assert 0 < max(profile.values()) < 3 * line["us_per_step"]
    # omega_max of the same specimen in its tension set-up: the critical step lies above the automatic one
    # (the automatic rule is a bound), and the mode's shares add up
    (omega,) = _run("omega_max.py", "--device", "cpu", "--specimen", str(path), "--test", "tension",
                    "--steps", "100")  # fmt: skip
    assert omega["bench"] == "omega-max-tension" and omega["critical_over_auto"] > 1.0
    assert omega["specimen"] == str(path) and 0.0 < omega["top_bodies"][0]["share"] <= 1.0
    jsonl = tmp_path / "sweep.jsonl"
    lines = _run("accuracy_sweep.py", "--specimen", str(path), "--device", "cpu", "--test", "tension",
                 "--reference-rate", "8", "--quick", "--jsonl", str(jsonl))  # fmt: skip
    runs = [x for x in lines if x.get("bench") == "accuracy-sweep"]
    # tension's fast setting is its defaults, the reference: not run twice
    assert [r["change"] for r in runs] == [{}, {"rate": 4.0}, {"mass_scale": 10.0}, {"safety": 0.7},
                                           {"skin_factor": 0.4}]  # fmt: skip
    assert runs[0]["peak_stress_mpa_rel_error"] == 0.0
    # a 10x mass scale steps sqrt(10) x longer, so it takes fewer steps; how many fewer also depends on
    # where its peak falls (the run stops at 3 x the peak strain). dt is the one at the end of the run,
    # re-estimated as bonds failed (differently in the two runs): 2 %.
    mass = next(r for r in runs if r["change"] == {"mass_scale": 10.0})
    assert mass["dt"] == pytest.approx(10**0.5 * runs[0]["dt"], rel=0.02)
    assert mass["steps"] < runs[0]["steps"] / 2
    # 4x the platen speed: about 4x fewer steps (where the peak falls moves the end: 25 %)
    rate = next(r for r in runs if r["change"] == {"rate": 4.0})
    assert rate["rate_factor"] == 4 * runs[0]["rate_factor"]
    assert rate["steps"] == pytest.approx(runs[0]["steps"] / 4, rel=0.25)
    assert all(r["status"] == "finished" for r in runs)
    _run("accuracy_sweep.py", "--plot", str(tmp_path / "pareto.png"), "--jsonl", str(jsonl))
    assert (tmp_path / "pareto.png").stat().st_size > 10_000
    # the markdown table of the docs: one row per run, the reference without errors
    rows = _bench_module("accuracy_sweep").table(runs).splitlines()
    assert len(rows) == len(runs) + 2 and "| reference |" in rows[2] and rows[2].count("—") == 2
    # resume_identity.py: stopped after the peak and resumed in a new process with the host deciding
    # rebuilds, so that blocks are replayed from their snapshots (before and after the resume), the run
    # ends bit-identical to one run straight through (deterministic mode)
    (line,) = _run("resume_identity.py", "--specimen", str(path), "--device", "cpu", "--out",
                   str(tmp_path / "resume"), "--host-rebuilds")  # fmt: skip
    assert line["whole_stats"]["replayed_blocks"] > 0 and line["resumed_stats"]["replayed_blocks"] > 0
    assert line["series_identical"] and line["state_differ"] == [], line
    # fast_bodies.py on that run's last state: its census is nested (above the trigger speed is a subset
    # of above a third of it, of a tenth), every listed body is free and ordered by speed, and the trigger
    # speed is a quarter of the skin per 100-step block
    (fast,) = _run("fast_bodies.py", str(tmp_path / "resume" / "whole" / "results.h5"), "--top", "3")
    assert fast["trigger_speed_m_per_s"] == pytest.approx(0.25 * fast["skin_m"] / (100 * fast["dt"]))
    counts = [fast[k]["bodies"] for k in ("above_trigger", "above_third", "above_tenth")]
    assert counts == sorted(counts) and counts[-1] <= fast["free_bodies"]
    for k in ("above_trigger", "above_third", "above_tenth"):
        c = fast[k]
        assert c["free_flight"] <= c["loose"] <= c["bodies"] and c["outside_envelope"] <= c["bodies"]
    speeds = [b["speed_m_per_s"] for b in fast["fastest"]]
    assert len(speeds) == 3 and speeds == sorted(speeds, reverse=True) and speeds[0] > 0


def _bench_module(name: str):
    sys.path.insert(0, str(BENCH))
    try:
        return __import__(name)
    finally:
        sys.path.remove(str(BENCH))


def test_accuracy_sweep_runs_what_chooses_the_fast_setting_first():
    """Every test's reference, fast setting, rates and mass scales run before any safety or skin run (a
    sweep cut short by the device budget keeps what chooses --fast); compression's rate x 2 is its fast
    setting and tension's fast setting is its defaults (the reference): neither is run twice."""
    sweep = _bench_module("accuracy_sweep")
    order = sweep.run_order(["compression", "tension"], quick=False)
    kinds = [next(iter(change), "reference") for _, change in order]
    last_tier1 = max(i for i, k in enumerate(kinds) if k in ("reference", "fast", "rate", "mass_scale"))
    first_tier2 = min(i for i, k in enumerate(kinds) if k in ("safety", "skin_factor"))
    assert last_tier1 < first_tier2
    assert ("compression", {"rate": 2.0}) not in order and ("tension", {"rate": 2.0}) in order
    assert order.index(("compression", {})) < order.index(("compression", {"fast": True}))
    assert ("tension", {"fast": True}) not in order
    assert len(order) == len(set((t, json.dumps(c, sort_keys=True)) for t, c in order)) == 24


def test_scaling_plot_reads_bench_lines_and_draws(tmp_path):
    """bench/plot_scaling.py groups cases by scene and device, sorted by size, skips the banner and the
    deterministic cases, and writes the log-log figure."""
    sys.path.insert(0, str(BENCH))
    try:
        import plot_scaling
    finally:
        sys.path.remove(str(BENCH))
    lines = tmp_path / "cases.jsonl"
    cases = [
        {"bench": "engine-granular", "device": "cpu", "particles": 4000, "us_per_step": 400.0},
        {"bench": "engine-granular", "device": "cpu", "particles": 1000, "us_per_step": 100.0},
        {
            "bench": "engine-granular",
            "device": "cpu",
            "particles": 2000,
            "us_per_step": 9.0,
            "deterministic": True,
        },
        {"bench": "bonds-block-tension", "device": "GPU X", "particles": 1000, "us_per_step": 50.0},
    ]
    lines.write_text("Warp 1.19.0 initialized:\n" + "".join(json.dumps(c) + "\n" for c in cases))
    series = plot_scaling.read_cases([str(lines)])
    assert series == {
        ("engine-granular", "cpu"): [(1000, 100.0), (4000, 400.0)],
        ("bonds-block-tension", "GPU X"): [(1000, 50.0)],
    }
    out = tmp_path / "scaling.png"
    plot_scaling.plot(series, str(out))
    assert out.stat().st_size > 10_000


def test_yade_stable_steps_smoke():
    """bench/yade_stable_steps.py on a small BCC cylinder: the default conservative step lies below the
    critical step 2 / (sqrt(1 + gamma) omega_max) of the scene (it is a bound), and the frequency rule's
    step is the safety factor times that critical step, rounded down to 2^-20 of the step."""
    (line,) = _run("yade_stable_steps.py", "--particles", "2000", "--diameter", "0.03", "--safety", "0.5")
    assert line["bench"] == "yade-stable-steps" and line["bonds"] > line["particles"]
    assert line["critical_over_conservative"] > 1.0
    critical = 2.0 / ((1.0 + line["damping"]) ** 0.5 * line["omega_max"])
    assert line["dt_critical_s"] == pytest.approx(critical, rel=1e-12)
    assert 0.5 * critical * (1 - 2.0**-19) <= line["dt_frequency_s"] <= 0.5 * critical
