"""The automatic step of each case of tests/test_stability.py at both step rules (docs/stability.md, "The
suite at the frequency step"): one JSON line per case and rule, with omega_max dt of the scene (host
estimate, warpdem.frequency) and the case's own numbers. Not a test (pytest does not collect it)::

    PYTHONPATH=$PWD python tests/stability_steps.py

The cases with an explicit dt, and those that build no solver, are not listed: the rule does not reach
them. The compression case between stiff platens (bench/stability.py, platen-contact-1000x) is added,
since the fast tests have no compression-through-contact case.
"""

from __future__ import annotations

import dataclasses
import json
import math
import sys
from pathlib import Path

import numpy as np
import warp as wp

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import test_stability as cases  # noqa: E402

from bench import stability as bench  # noqa: E402
from warpdem import Solver  # noqa: E402
from warpdem.frequency import estimate_frequency  # noqa: E402
from warpdem.materials import AGGREGATE_BASALT  # noqa: E402
from warpdem.scenes import basalt_dimer_lattice, landing_needle  # noqa: E402
from warpdem.solver import SimulationError  # noqa: E402

DEVICE = "cpu"
RULES = ("conservative", "frequency")


def _dt(state) -> float:
    return float(state.dt.numpy()[0])


def _omega_max(model, state, damping=cases.GAMMA) -> float:
    return estimate_frequency(model, state, damping).omega_max


def platen_bonds(rule: str) -> dict:
    """test_platen_bonds_1000x...: the reaction's oscillation about the series-spring force in the window
    of the test (steps 2700-3000) and late (19000-19300), against the numpy leap-frog of the same chain."""
    speed = 100 * cases.PAPER_TENSION_SPEED
    stiff = dataclasses.replace(cases.ELASTIC_BOND, wall_stiffness_factor=1000.0)
    model, state, (_, right) = cases._bonded_chain(DEVICE, 2, stiff, platen_speed=speed)
    solver = Solver(model, timestep=rule)
    solver.prepare(state)
    dt, omega_max = _dt(state), _omega_max(model, state)
    k_mortar = cases._axial_bond_stiffness(stiff, cases.R)
    k_wall = cases._axial_bond_stiffness(stiff, cases.R, 1000.0)
    k_total = 1.0 / (1.0 / k_mortar + 2.0 / k_wall)
    mass = cases._sphere_mass(cases.MORTAR_CA, cases.R)
    omega_axial = math.sqrt((k_wall + 2.0 * k_mortar) / mass)
    amplitude = k_wall * speed / omega_axial
    out = {"dt": dt, "omega_max_dt": omega_max * dt, "omega_axial_dt": omega_axial * dt}
    omega_d_dt = 2.0 * math.asin(0.5 * omega_axial * dt)
    out["undamped_leapfrog_amplitude_over_continuous"] = omega_axial * dt / math.sin(omega_d_dt)
    for start in (2700, 19_000):
        deviation = bench.reaction_deviation(solver, state, right, k_total * 2.0 * speed, start)
        reference = cases.leapfrog_chain_window(dt, k_mortar, k_wall, mass, speed, start)
        out[f"steps_{start}"] = {
            "half_range_over_amplitude": 0.5 * np.ptp(deviation) / amplitude,
            "midpoint_over_amplitude": 0.5 * (deviation.max() + deviation.min()) / amplitude,
            "numpy_leapfrog_half_range_over_amplitude": 0.5 * np.ptp(reference) / amplitude,
        }
    soft = dataclasses.replace(cases.ELASTIC_BOND, wall_stiffness_factor=10.0)
    soft_model, soft_state, _ = cases._bonded_chain(DEVICE, 2, soft, platen_speed=speed)
    Solver(soft_model, timestep=rule).prepare(soft_state)
    out["soft_chain_dt"] = _dt(soft_state)
    out["omega_axial_dt_at_soft_dt"] = omega_axial * _dt(soft_state)
    return out


def basalt_dimers(rule: str) -> dict:
    """test_basalt_stiff_bonds...: kinetic energy against its start."""
    basalt_bond = dataclasses.replace(
        cases.ELASTIC_BOND, youngs_modulus=AGGREGATE_BASALT.youngs_modulus, poisson_ratio=0.25
    )
    model, state = basalt_dimer_lattice(DEVICE, (2, 3, 3), basalt_bond, anchor="corner", radius=0.45e-3)
    solver = Solver(model, steps_per_block=100, timestep=rule)
    solver.prepare(state)
    dt, omega_max = _dt(state), _omega_max(model, state)
    kinetic0 = solver.kinetic_energy(state)
    energies = cases._kinetic_history(solver, state, 2000)
    return {
        "dt": dt,
        "omega_max_dt": omega_max * dt,
        "peak_kinetic_over_start": float(energies.max() / kinetic0),
        "end_kinetic_over_start": float(energies[-1] / kinetic0),
    }


def needle(rule: str) -> dict:
    """test_needle_clump...: the first step (the needle touches the plane at zero overlap), then, at the
    frequency rule only, the same needle handed to a frequency-rule solver (re-estimating every 100 steps)
    after 100 conservative steps (one end in contact) and after 4000 (lying flat)."""
    pebbles, radius, gravity = 16, 0.5e-3, 1.0e4
    model, body = landing_needle(DEVICE, pebbles, radius=radius, gravity=gravity)
    state = model.state()
    try:
        Solver(model, damping=0.7, timestep=rule).prepare(state)
    except RuntimeError as exc:
        out = {"dt": None, "error": f"{type(exc).__name__}: {exc}"}
    else:
        out = {"dt": _dt(state)}
    if rule == "conservative":
        return out
    i = model.body_index(body)
    static_overlap = (
        model.body_mass.numpy()[i] * gravity / (pebbles * 0.5 * AGGREGATE_BASALT.normal_stiffness(radius))
    )
    for handover in (100, 4000):
        model, _ = landing_needle(DEVICE, pebbles, radius=radius, gravity=gravity)
        state = model.state()
        Solver(model, damping=0.7).advance(state, handover)
        conservative_dt = _dt(state)
        solver = Solver(model, damping=0.7, timestep=rule, frequency_every=100)
        dts = []
        try:
            solver.advance(state, 4000, callback=lambda s, done, dts=dts: dts.append(_dt(s)))
        except RuntimeError as exc:  # SimulationError included
            result = {"error": f"{type(exc).__name__} at step {state.step}: {str(exc)[:120]}"}
        else:
            z = state.particle_x.numpy()[:, 2]
            result = {
                "mean_overlap_over_closed_form": float(np.mean(radius - z) / static_overlap),
                "ptp_over_closed_form": float(np.ptp(z) / static_overlap),
            }
        out[f"after_{handover}_conservative_steps"] = {
            "conservative_dt": conservative_dt,
            "frequency_dt": sorted(set(dts)) if len(set(dts)) < 4 else [min(dts), max(dts)],
            **result,
        }
    return out


def prescribed_motion(rule: str) -> dict:
    """test_prescribed_motion...: the platen's step against the float64 spacing of its coordinate."""
    origin = (0.156, 0.0, 0.0)
    model, state, _ = cases._bonded_chain(DEVICE, 2, cases.ELASTIC_BOND, cases.PAPER_TENSION_SPEED, origin)
    Solver(model, timestep=rule).advance(state, 200)
    return {
        "dt": _dt(state),
        "platen_step_over_spacing": cases.PAPER_TENSION_SPEED * _dt(state) / float(np.spacing(origin[0])),
    }


def platen_contact(rule: str) -> dict:
    """bench/stability.py platen-contact-1000x: a bonded block compressed between unbonded platen spheres
    of E x 1 and x 1000 at 100x the paper's speed, 3000 steps: reaction / series closed form, and
    omega_max dt at the end (the platen contacts form after the first step)."""
    out = {}
    nz, columns, steps = 6, 9, 3000
    for factor in (1.0, 1000.0):
        speed = 100 * bench.PAPER_SPEED["compression"]
        model, state, top = bench._block_between_platens(DEVICE, factor, speed)
        solver = Solver(model, timestep=rule)
        try:
            solver.advance(state, steps)
        except SimulationError as exc:
            out[f"E_x{factor:g}"] = {"error": f"SimulationError at step {state.step}: {str(exc)[:120]}"}
            continue
        k_sphere = cases.MORTAR_CA.normal_stiffness(cases.R)
        k_contact = 1.0 / (1.0 / k_sphere + 1.0 / (k_sphere * factor))
        k_column = 1.0 / (
            (nz - 1) / cases._axial_bond_stiffness(cases.ELASTIC_BOND, cases.R) + 2.0 / k_contact
        )
        reaction = state.body_force.numpy()[top][:, 2].sum()
        out[f"E_x{factor:g}"] = {
            "dt": _dt(state),
            "omega_max_dt_at_end": _omega_max(model, state) * _dt(state),
            "reaction_over_closed_form": float(reaction / (columns * k_column * 2 * speed * state.time)),
        }
    out["dt"] = out["E_x1000"].get("dt")
    return out


def main() -> None:
    wp.config.quiet = True
    wp.init()
    for case in (platen_bonds, basalt_dimers, needle, prescribed_motion, platen_contact):
        for rule in RULES:
            print(json.dumps({"case": case.__name__, "rule": rule, **case(rule)}), flush=True)


if __name__ == "__main__":
    main()
