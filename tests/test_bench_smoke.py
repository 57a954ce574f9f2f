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
